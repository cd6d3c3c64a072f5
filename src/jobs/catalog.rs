//! Objects and hands by id: uploads (stored files plus their rows in the [`Store`]) and the
//! built-ins (the fixture hands and objects, addressed by file stem, e.g. `three_finger`,
//! `sphere`). Loads models on demand and keeps recently used ones, since jobs and quality
//! requests reuse the same few objects and hands.

use std::collections::{BTreeMap, HashMap};
use std::path::{Component, Path, PathBuf};
use std::sync::{Arc, Mutex};

use serde::Serialize;
use serde_json::Value;
use utoipa::ToSchema;

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::hand::{FileConfinement, HandLoadOptions, HandModel};
use crate::jobs::builtins::{HAND_EXTENSIONS, OBJECT_EXTENSIONS, files_by_stem};
use crate::mesh::{MeshFormat, MeshScale, ObjectModel, RawMesh, read_mesh_bytes};

use crate::store::{AssetDeletion, AssetKind, AssetRow, Store, now};

/// Models kept in memory per kind; the cache is emptied when it grows past this.
const CACHE_CAPACITY: usize = 32;

/// An object or hand as the API shows it.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Asset {
    /// Id (a built-in's id is its name).
    pub id: String,
    /// File name of the upload or built-in.
    pub name: String,
    /// `obj`, `stl`, `ply`, `urdf` or `mjcf`.
    pub format: String,
    /// Whether this is a built-in fixture.
    pub builtin: bool,
    /// Upload time (Unix time, s); absent for built-ins.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub created_at: Option<f64>,
    /// The `inspect-object` / `inspect-hand` report (absent in listings).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub report: Option<Value>,
}

/// Where an asset's file is and how to load it.
#[derive(Debug, Clone)]
struct Source {
    asset: Asset,
    path: PathBuf,
    root_link: Option<String>,
    /// Load the hand with what it cannot honour dropped.
    allow_unsupported: bool,
    /// The units an object upload is read at (1 for hands and built-ins).
    scale: MeshScale,
}

/// The scale an object upload's stored report states (metres per file unit); 1 for reports
/// written before uploads had units, and for hands.
fn stored_scale(report: &str) -> MeshScale {
    serde_json::from_str::<serde_json::Value>(report)
        .ok()
        .and_then(|r| r.get("scale").and_then(serde_json::Value::as_f64))
        .and_then(|s| MeshScale::new(Some(s), None).ok())
        .unwrap_or_default()
}

/// A mesh part of a hand upload: its name (the path the description uses, relative) and bytes.
#[derive(Debug, Clone)]
pub struct UploadedFile {
    /// Relative path, e.g. `meshes/finger.stl`.
    pub name: String,
    /// Contents.
    pub bytes: Vec<u8>,
}

/// The entry of `data_dir` that holds an upload stored as `file` (a row's relative path): the
/// file `objects/<id>.<ext>` itself, the directory `hands/<id>` of a hand.
fn upload_entry(data_dir: &Path, file: &str) -> Option<PathBuf> {
    let mut parts = Path::new(file).components();
    let (kind_dir, top) = (parts.next()?, parts.next()?);
    Some(data_dir.join(kind_dir.as_os_str()).join(top.as_os_str()))
}

/// Removes a file, or a directory with everything in it.
fn remove_entry(path: &Path) -> std::io::Result<()> {
    if path.is_dir() {
        std::fs::remove_dir_all(path)
    } else {
        std::fs::remove_file(path)
    }
}

/// Drops `id`'s model from a cache.
fn forget<T>(cache: &Mutex<HashMap<String, Arc<T>>>, id: &str) {
    cache.lock().unwrap_or_else(|p| p.into_inner()).remove(id);
}

/// Why [`Catalog::delete`] refused.
#[derive(Debug)]
pub enum DeleteRefusal {
    /// No such upload.
    Unknown,
    /// A built-in cannot be deleted.
    Builtin,
    /// Jobs that have not ended use it.
    InUse {
        /// How many.
        jobs: u64,
    },
    /// The store failed.
    Store(HoldfastError),
}

/// Objects and hands.
pub struct Catalog {
    store: Arc<Store>,
    builtin_objects: BTreeMap<String, PathBuf>,
    builtin_hands: BTreeMap<String, PathBuf>,
    objects: Mutex<HashMap<String, Arc<ObjectModel>>>,
    hands: Mutex<HashMap<String, Arc<HandModel>>>,
    builtin_reports: Mutex<HashMap<String, Value>>,
}

impl std::fmt::Debug for Catalog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Catalog")
            .field("builtin_objects", &self.builtin_objects)
            .field("builtin_hands", &self.builtin_hands)
            .finish_non_exhaustive()
    }
}

fn hand_format(path: &Path) -> &'static str {
    match path.extension().and_then(|e| e.to_str()) {
        Some("urdf") => "urdf",
        _ => "mjcf",
    }
}

fn invalid(message: impl Into<String>) -> HoldfastError {
    HoldfastError::new(ErrorKind::InvalidArgument, message)
}

/// Longest component of an upload's file name (bytes): what common filesystems hold.
const MAX_NAME_COMPONENT_BYTES: usize = 255;

/// `name` as a safe relative path of a file: not empty, not absolute, no `..`, no control
/// characters (NUL among them), at least one real component, none over 255 bytes; so that
/// a name the filesystem would refuse is the client's 422, not a storage error.
fn safe_relative(name: &str) -> Result<PathBuf> {
    let path = Path::new(name);
    let ok = !name.is_empty()
        && !name.chars().any(char::is_control)
        && path
            .components()
            .all(|c| matches!(c, Component::Normal(_) | Component::CurDir))
        && path.components().any(|c| matches!(c, Component::Normal(_)))
        && path
            .components()
            .all(|c| c.as_os_str().len() <= MAX_NAME_COMPONENT_BYTES);
    if ok {
        Ok(path.to_path_buf())
    } else {
        Err(invalid(format!(
            "file name '{}' must be a relative path of a file, without '..' or control \
             characters, each part at most {MAX_NAME_COMPONENT_BYTES} bytes",
            name.escape_debug()
        )))
    }
}

/// Marks the temporary files [`write_file`] writes before renaming them into place.
const PARTIAL_MARK: &str = ".partial-";

/// Writes `bytes` to `path` durably: into a temporary file beside it, synced, renamed into
/// place, and the directory synced, so that after a crash the file is either absent or
/// whole (never a prefix), and present once this returns.
fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let parent = path.parent().unwrap_or_else(|| Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| HoldfastError::io(parent, &e))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy())
        .unwrap_or_default();
    let temporary = parent.join(format!(".{name}{PARTIAL_MARK}{}", new_id()));
    let written = std::fs::File::create(&temporary)
        .and_then(|mut file| {
            file.write_all(bytes)?;
            file.sync_all()
        })
        .and_then(|()| std::fs::rename(&temporary, path));
    if let Err(e) = written {
        let _ = std::fs::remove_file(&temporary);
        return Err(HoldfastError::io(path, &e));
    }
    sync_dir(parent)
}

/// Makes the files at `paths`, written since `root` was created, durable with every directory
/// from theirs up to `root`'s parent (which gains `root` itself as an entry).
fn sync_written(root: &Path, paths: &[PathBuf]) -> Result<()> {
    let mut dirs = std::collections::BTreeSet::new();
    for path in paths {
        std::fs::File::open(path)
            .and_then(|f| f.sync_all())
            .map_err(|e| HoldfastError::io(path, &e))?;
        let mut dir = path.parent();
        while let Some(d) = dir.filter(|d| d.starts_with(root)) {
            dirs.insert(d.to_path_buf());
            dir = d.parent();
        }
    }
    // Deepest first, so that each directory is synced after the entries below it.
    for dir in dirs.iter().rev() {
        sync_dir(dir)?;
    }
    sync_dir(root.parent().unwrap_or(root))
}

/// Makes a directory's entries (a rename, a new subdirectory) durable.
fn sync_dir(dir: &Path) -> Result<()> {
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|e| HoldfastError::io(dir, &e))
}

/// The model name of a hand description, else `fallback`.
fn hand_display_name(model: &HandModel, fallback: &str) -> String {
    if model.name.is_empty() {
        fallback.to_string()
    } else {
        model.name.clone()
    }
}

impl Catalog {
    /// The catalog over `store`, with built-ins from `fixtures_dir/objects` and
    /// `fixtures_dir/hands` (either may be absent).
    pub fn new(store: Arc<Store>, fixtures_dir: &Path) -> Catalog {
        Catalog {
            store,
            builtin_objects: files_by_stem(&fixtures_dir.join("objects"), &OBJECT_EXTENSIONS),
            builtin_hands: files_by_stem(&fixtures_dir.join("hands"), &HAND_EXTENSIONS),
            objects: Mutex::default(),
            hands: Mutex::default(),
            builtin_reports: Mutex::default(),
        }
    }

    /// Removes what an upload interrupted by a crash left: temporary files, and files or
    /// directories under `objects/` and `hands/` that no stored row names (the row is written
    /// last, so these were never answered 201). Returns how many entries it removed. Only the
    /// server calls it, at start, before it accepts uploads (a job's process, which opens the
    /// same store while uploads are written, must not).
    pub fn sweep_orphans(&self) -> Result<usize> {
        let data_dir = self.store.data_dir();
        let mut removed = 0;
        for (kind, dir) in [(AssetKind::Object, "objects"), (AssetKind::Hand, "hands")] {
            let dir = data_dir.join(dir);
            let Ok(entries) = std::fs::read_dir(&dir) else {
                continue;
            };
            let kept: std::collections::HashSet<PathBuf> = self
                .store
                .assets(kind)?
                .iter()
                .filter_map(|row| upload_entry(data_dir, &row.file))
                .collect();
            for entry in entries.flatten() {
                let path = entry.path();
                if kept.contains(&path) {
                    continue;
                }
                if remove_entry(&path).is_ok() {
                    removed += 1;
                }
            }
        }
        Ok(removed)
    }

    /// The store.
    pub fn store(&self) -> &Store {
        &self.store
    }

    fn builtins(&self, kind: AssetKind) -> &BTreeMap<String, PathBuf> {
        match kind {
            AssetKind::Object => &self.builtin_objects,
            AssetKind::Hand => &self.builtin_hands,
        }
    }

    fn source(&self, kind: AssetKind, id: &str) -> Result<Option<Source>> {
        if let Some(row) = self.store.asset(kind, id)? {
            return Ok(Some(Source {
                path: self.store.data_dir().join(&row.file),
                root_link: row.root_link.clone(),
                allow_unsupported: row.allow_unsupported,
                scale: stored_scale(&row.report),
                asset: asset_of_row(&row, None),
            }));
        }
        Ok(self.builtins(kind).get(id).map(|path| Source {
            asset: Asset {
                id: id.to_string(),
                name: path
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                format: match kind {
                    AssetKind::Object => path
                        .extension()
                        .map(|e| e.to_string_lossy().to_ascii_lowercase())
                        .unwrap_or_default(),
                    AssetKind::Hand => hand_format(path).to_string(),
                },
                builtin: true,
                created_at: None,
                report: None,
            },
            path: path.clone(),
            root_link: None,
            allow_unsupported: false,
            scale: MeshScale::default(),
        }))
    }

    /// Whether `tenant` (its stored name; the anonymous tenant is "") sees an object or hand `id`: a built-in, or one of its uploads.
    pub fn exists(&self, kind: AssetKind, id: &str, tenant: &str) -> Result<bool> {
        Ok(match self.store.asset(kind, id)? {
            Some(row) => row.tenant == tenant,
            None => self.builtins(kind).contains_key(id),
        })
    }

    /// At most `limit` assets `tenant` sees, without reports: the built-ins (by name), then
    /// its uploads (oldest first), resuming after the asset `after`; with whether more
    /// follow. `None` when `after` is neither a built-in nor one of the tenant's uploads.
    pub fn list(
        &self,
        kind: AssetKind,
        tenant: &str,
        after: Option<&str>,
        limit: usize,
    ) -> Result<Option<(Vec<Asset>, bool)>> {
        let builtins = self.builtins(kind);
        let (builtin_start, upload_after) = match after {
            None => (Some(None), None),
            Some(name) if builtins.contains_key(name) => (Some(Some(name)), None),
            Some(id) => (None, Some(id)),
        };
        let mut out = Vec::new();
        if let Some(start) = builtin_start {
            let names = builtins
                .keys()
                .filter(|name| start.is_none_or(|after| name.as_str() > after))
                .take(limit + 1);
            for name in names {
                if let Some(source) = self.source(kind, name)? {
                    out.push(source.asset);
                }
            }
        }
        if out.len() <= limit {
            let wanted = limit + 1 - out.len();
            let Some(rows) = self
                .store
                .tenant_assets(kind, tenant, upload_after, wanted)?
            else {
                return Ok(None);
            };
            out.extend(rows.iter().map(|row| asset_of_row(row, None)));
        }
        let more = out.len() > limit;
        out.truncate(limit);
        Ok(Some((out, more)))
    }

    /// The object or hand `id` with its report, or `None` (also for another tenant's).
    pub fn get(&self, kind: AssetKind, id: &str, tenant: &str) -> Result<Option<Asset>> {
        if let Some(row) = self.store.asset(kind, id)? {
            if row.tenant != tenant {
                return Ok(None);
            }
            let report = serde_json::from_str(&row.report).ok();
            return Ok(Some(asset_of_row(&row, report)));
        }
        let Some(mut source) = self.source(kind, id)? else {
            return Ok(None);
        };
        let cached = self
            .builtin_reports
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(&format!("{kind:?}/{id}"))
            .cloned();
        let report = match cached {
            Some(r) => r,
            None => {
                let report = match kind {
                    AssetKind::Object => serde_json::to_value(self.object(id)?.report()),
                    AssetKind::Hand => serde_json::to_value(self.hand(id)?.report()),
                }
                .expect("reports serialise");
                self.builtin_reports
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .insert(format!("{kind:?}/{id}"), report.clone());
                report
            }
        };
        source.asset.report = Some(report);
        Ok(Some(source.asset))
    }

    fn not_found(kind: AssetKind, id: &str) -> HoldfastError {
        invalid(format!("unknown {} '{id}'", kind.noun()))
    }

    /// The object model `id` (loaded once, then shared).
    pub fn object(&self, id: &str) -> Result<Arc<ObjectModel>> {
        if let Some(model) = self.cached(&self.objects, id) {
            return Ok(model);
        }
        let source = self
            .source(AssetKind::Object, id)?
            .ok_or_else(|| Self::not_found(AssetKind::Object, id))?;
        let model = Arc::new(ObjectModel::load_scaled(&source.path, source.scale)?);
        self.remember(&self.objects, id, &model);
        Ok(model)
    }

    /// The object model `id` at `factor` times its upload's scale (a dataset's object scale;
    /// loaded once per factor, then shared).
    pub fn object_at_scale(&self, id: &str, factor: f64) -> Result<Arc<ObjectModel>> {
        if factor == 1.0 {
            return self.object(id);
        }
        let key = format!("{id}@{factor:e}");
        if let Some(model) = self.cached(&self.objects, &key) {
            return Ok(model);
        }
        let source = self
            .source(AssetKind::Object, id)?
            .ok_or_else(|| Self::not_found(AssetKind::Object, id))?;
        let scale = MeshScale::new(Some(source.scale.metres_per_unit() * factor), None)?;
        let model = Arc::new(ObjectModel::load_scaled(&source.path, scale)?);
        self.remember(&self.objects, &key, &model);
        Ok(model)
    }

    /// The hand model `id` (loaded once, then shared).
    pub fn hand(&self, id: &str) -> Result<Arc<HandModel>> {
        if let Some(model) = self.cached(&self.hands, id) {
            return Ok(model);
        }
        let source = self
            .source(AssetKind::Hand, id)?
            .ok_or_else(|| Self::not_found(AssetKind::Hand, id))?;
        let upload_dir = source.path.parent().map(Path::to_path_buf);
        let model = Arc::new(HandModel::load(
            &source.path,
            &HandLoadOptions {
                root_link: source.root_link,
                allow_unsupported: source.allow_unsupported,
                // A client's upload reads only its own files; the built-ins are ours.
                confinement: upload_dir
                    .as_ref()
                    .filter(|_| !source.asset.builtin)
                    .map(FileConfinement::new),
                mesh_dir: upload_dir,
                ..HandLoadOptions::default()
            },
        )?);
        self.remember(&self.hands, id, &model);
        Ok(model)
    }

    /// Deletes `tenant`'s upload `id` and frees its files, unless a job that has not ended
    /// uses it (409) or it is a built-in (409); 404 for an unknown id or another tenant's.
    pub fn delete(&self, kind: AssetKind, id: &str, tenant: &str) -> Result<(), DeleteRefusal> {
        if self.builtins(kind).contains_key(id) {
            return Err(DeleteRefusal::Builtin);
        }
        let row = match self
            .store
            .delete_asset(kind, id, tenant)
            .map_err(DeleteRefusal::Store)?
        {
            AssetDeletion::Unknown => return Err(DeleteRefusal::Unknown),
            AssetDeletion::InUse { jobs } => return Err(DeleteRefusal::InUse { jobs }),
            AssetDeletion::Deleted(row) => row,
        };
        match kind {
            AssetKind::Object => forget(&self.objects, id),
            AssetKind::Hand => forget(&self.hands, id),
        }
        if let Some(entry) = upload_entry(self.store.data_dir(), &row.file)
            && let Err(e) = remove_entry(&entry)
        {
            tracing::warn!(error = %e, id, "a deleted upload's files stay until the next start");
        }
        Ok(())
    }

    fn cached<T>(&self, cache: &Mutex<HashMap<String, Arc<T>>>, id: &str) -> Option<Arc<T>> {
        cache
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(id)
            .cloned()
    }

    fn remember<T>(&self, cache: &Mutex<HashMap<String, Arc<T>>>, id: &str, model: &Arc<T>) {
        let mut cache = cache.lock().unwrap_or_else(|p| p.into_inner());
        if cache.len() >= CACHE_CAPACITY {
            cache.clear();
        }
        cache.insert(id.to_string(), Arc::clone(model));
    }

    /// Parses an uploaded mesh, refusing more than `max_triangles` triangles (the error is
    /// returned as `Err(Ok(triangles))` so the caller can name the limit).
    pub fn parse_mesh(
        bytes: &[u8],
        format: MeshFormat,
        name: &str,
        max_triangles: usize,
    ) -> std::result::Result<RawMesh, std::result::Result<usize, HoldfastError>> {
        let raw = read_mesh_bytes(bytes, format).map_err(|e| Err(e.in_file(name)))?;
        if raw.triangles.len() > max_triangles {
            return Err(Ok(raw.triangles.len()));
        }
        Ok(raw)
    }

    /// Stores an uploaded mesh already parsed as `raw`, whose coordinates are in units of
    /// `scale`: checks that it makes an object (refusing meshes that enclose no volume),
    /// writes the file as sent, records the row with its report, which states the scale every
    /// later load reads the file at.
    pub fn add_object(
        &self,
        tenant: &str,
        name: &str,
        format: MeshFormat,
        bytes: &[u8],
        (raw, scale): (&RawMesh, MeshScale),
    ) -> Result<Asset> {
        let model = ObjectModel::from_raw_scaled(raw, scale).map_err(|e| e.in_file(name))?;
        let report = model.report().clone();
        let id = new_id();
        let file = format!("objects/{id}.{}", format.name());
        write_file(&self.store.data_dir().join(&file), bytes)?;
        let row = AssetRow {
            id: id.clone(),
            name: name.to_string(),
            format: format.name().to_string(),
            file,
            root_link: None,
            allow_unsupported: false,
            report: serde_json::to_string(&report).expect("reports serialise"),
            created_at: now(),
            tenant: tenant.to_string(),
        };
        self.store.insert_asset(AssetKind::Object, &row)?;
        self.remember(&self.objects, &id, &Arc::new(model));
        Ok(asset_of_row(
            &row,
            Some(serde_json::to_value(&report).expect("reports serialise")),
        ))
    }

    /// Stores an uploaded hand: the description under `name` and its meshes in a directory
    /// of their own, then loads it (meshes resolve there) and, once it loads, makes the files
    /// durable before the row is written. On a load error nothing is kept; the error names
    /// files by their upload names.
    pub fn add_hand(
        &self,
        tenant: &str,
        name: &str,
        description: &[u8],
        meshes: &[UploadedFile],
        root_link: Option<String>,
        allow_unsupported: bool,
    ) -> Result<Asset> {
        let text = std::str::from_utf8(description).map_err(|e| {
            HoldfastError::new(
                ErrorKind::Parse,
                format!("the hand description is not UTF-8 text: {e}"),
            )
            .in_file(name)
        })?;
        if text.trim().is_empty() {
            return Err(
                HoldfastError::new(ErrorKind::EmptyInput, "the hand description is empty")
                    .in_file(name),
            );
        }
        let id = new_id();
        let dir_rel = format!("hands/{id}");
        let dir = self.store.data_dir().join(&dir_rel);
        let file_name = safe_relative(name)?;
        let keep = || -> Result<(HandModel, PathBuf)> {
            // Written plainly first: the loader reads the files where the description names
            // them, and a hand it refuses should cost no fsync. A crash before the row leaves
            // a directory without one, which the next start sweeps.
            let mut written = Vec::with_capacity(meshes.len() + 1);
            for (rel, bytes) in meshes
                .iter()
                .map(|m| (safe_relative(&m.name), &m.bytes[..]))
                .chain(std::iter::once((Ok(file_name.clone()), description)))
            {
                let path = dir.join(rel?);
                let parent = path.parent().unwrap_or(&dir);
                std::fs::create_dir_all(parent).map_err(|e| HoldfastError::io(parent, &e))?;
                std::fs::write(&path, bytes).map_err(|e| HoldfastError::io(&path, &e))?;
                written.push(path);
            }
            let path = dir.join(&file_name);
            let model = HandModel::load(
                &path,
                &HandLoadOptions {
                    root_link: root_link.clone(),
                    allow_unsupported,
                    mesh_dir: Some(dir.clone()),
                    confinement: Some(FileConfinement::new(&dir)),
                    ..HandLoadOptions::default()
                },
            )?;
            sync_written(&dir, &written)?;
            Ok((model, path))
        };
        let (model, path) = match keep() {
            Ok(v) => v,
            Err(e) => {
                let _ = std::fs::remove_dir_all(&dir);
                return Err(relabel(e, &dir, self.store.data_dir(), name));
            }
        };
        let report = model.report();
        let row = AssetRow {
            id: id.clone(),
            name: hand_display_name(&model, name),
            format: hand_format(&path).to_string(),
            file: format!("{dir_rel}/{}", file_name.display()),
            root_link,
            allow_unsupported,
            report: serde_json::to_string(&report).expect("reports serialise"),
            created_at: now(),
            tenant: tenant.to_string(),
        };
        self.store.insert_asset(AssetKind::Hand, &row)?;
        self.remember(&self.hands, &id, &Arc::new(model));
        Ok(asset_of_row(
            &row,
            Some(serde_json::to_value(&report).expect("reports serialise")),
        ))
    }
}

/// An error about files in the upload directory `dir`, with paths shown relative to it (as
/// the client named them; other paths in the data dir relative to that) and `name` as the
/// file when none is set.
fn relabel(mut error: HoldfastError, dir: &Path, data_dir: &Path, name: &str) -> HoldfastError {
    for prefix in [dir, data_dir] {
        error.message = error.message.replace(&format!("{}/", prefix.display()), "");
    }
    error.file = Some(
        error
            .file
            .as_deref()
            .and_then(|f| f.strip_prefix(dir).ok())
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from(name)),
    );
    error
}

fn asset_of_row(row: &AssetRow, report: Option<Value>) -> Asset {
    Asset {
        id: row.id.clone(),
        name: row.name.clone(),
        format: row.format.clone(),
        builtin: false,
        created_at: Some(row.created_at),
        report,
    }
}

/// A fresh opaque id (a random UUID without dashes).
pub fn new_id() -> String {
    uuid::Uuid::new_v4().simple().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unsafe_upload_names_are_refused() {
        assert!(safe_relative("meshes/finger.stl").is_ok());
        let long = format!("{}.stl", "a".repeat(300));
        for bad in [
            "../x.stl",
            "/etc/passwd",
            "",
            "a/../../b",
            ".",
            "./",
            "a\0b.urdf",
            &long,
        ] {
            assert!(safe_relative(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn relabel_shows_upload_names() {
        let dir = Path::new("/data/hands/abc");
        let e = HoldfastError::new(
            ErrorKind::MissingFile,
            "link 'tip': mesh not found, tried /data/hands/abc/meshes/tip.stl, /data/hands/tip.stl",
        )
        .in_file("/data/hands/abc/hand.urdf");
        let e = relabel(e, dir, Path::new("/data"), "hand.urdf");
        assert_eq!(
            e.message,
            "link 'tip': mesh not found, tried meshes/tip.stl, hands/tip.stl"
        );
        assert_eq!(e.file.as_deref(), Some(Path::new("hand.urdf")));
    }

    /// What a crash mid-upload leaves (temporary files, files and directories without a row)
    /// is removed at the next start; every stored upload keeps its bytes.
    #[test]
    fn orphaned_upload_files_are_swept_at_start() {
        let data = tempfile::tempdir().unwrap();
        let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
        let store = Arc::new(Store::open(data.path()).unwrap());
        let catalog = Catalog::new(Arc::clone(&store), &fixtures);
        let stl = std::fs::read(fixtures.join("objects/box.stl")).unwrap();
        let raw = Catalog::parse_mesh(&stl, MeshFormat::Stl, "box.stl", 1_000_000).unwrap();
        let object = catalog
            .add_object(
                "",
                "box.stl",
                MeshFormat::Stl,
                &stl,
                (&raw, MeshScale::default()),
            )
            .unwrap();
        let urdf = std::fs::read(fixtures.join("hands/three_finger.urdf")).unwrap();
        let hand = catalog
            .add_hand("", "three_finger.urdf", &urdf, &[], None, false)
            .unwrap();
        let orphans = [
            data.path().join("objects/0123.stl"),
            data.path().join(format!("objects/.x.stl{PARTIAL_MARK}1")),
            data.path().join("hands/0123/hand.urdf"),
        ];
        for orphan in &orphans {
            std::fs::create_dir_all(orphan.parent().unwrap()).unwrap();
            std::fs::write(orphan, b"half an upload").unwrap();
        }
        drop(catalog);
        let catalog = Catalog::new(Arc::clone(&store), &fixtures);
        assert_eq!(catalog.sweep_orphans().unwrap(), orphans.len());
        for orphan in &orphans {
            assert!(!orphan.exists(), "{} survived", orphan.display());
        }
        assert!(!data.path().join("hands/0123").exists());
        let object_row = store.asset(AssetKind::Object, &object.id).unwrap().unwrap();
        assert_eq!(
            std::fs::read(data.path().join(object_row.file)).unwrap(),
            stl
        );
        let hand_row = store.asset(AssetKind::Hand, &hand.id).unwrap().unwrap();
        assert_eq!(
            std::fs::read(data.path().join(hand_row.file)).unwrap(),
            urdf
        );
        assert!(catalog.hand(&hand.id).is_ok());
    }

    /// An upload in millimetres keeps its scale: a catalog opened afresh on the same store
    /// (as after a restart) reads the stored file at the scale its row's report states.
    #[test]
    fn an_object_upload_is_reloaded_at_its_scale() {
        let data = tempfile::tempdir().unwrap();
        let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
        let store = Arc::new(Store::open(data.path()).unwrap());
        let catalog = Catalog::new(Arc::clone(&store), &fixtures);
        let stl = std::fs::read(fixtures.join("objects/box.stl")).unwrap();
        let metres = Catalog::parse_mesh(&stl, MeshFormat::Stl, "box.stl", 1_000_000).unwrap();
        let millimetres = RawMesh {
            vertices: metres.vertices.iter().map(|v| v * 1000.0).collect(),
            triangles: metres.triangles.clone(),
        };
        let mut obj = String::new();
        for v in &millimetres.vertices {
            obj += &format!("v {:?} {:?} {:?}\n", v.x, v.y, v.z);
        }
        for [a, b, c] in &millimetres.triangles {
            obj += &format!("f {} {} {}\n", a + 1, b + 1, c + 1);
        }
        let parsed =
            Catalog::parse_mesh(obj.as_bytes(), MeshFormat::Obj, "box_mm.obj", 1_000_000).unwrap();
        let scale = MeshScale::new(None, Some(crate::mesh::MeshUnits::Mm)).unwrap();
        let object = catalog
            .add_object(
                "",
                "box_mm.obj",
                MeshFormat::Obj,
                obj.as_bytes(),
                (&parsed, scale),
            )
            .unwrap();
        let stated = object.report.as_ref().unwrap();
        assert_eq!(stated["scale"], 0.001);
        drop(catalog);
        let reopened = Catalog::new(Arc::clone(&store), &fixtures);
        let model = reopened.object(&object.id).unwrap();
        let builtin = reopened.object("box").unwrap();
        assert_eq!(model.report().scale, 0.001);
        let (got, want) = (model.report().bbox, builtin.report().bbox);
        assert!((got.max - want.max).norm() < 1e-12 && (got.min - want.min).norm() < 1e-12);
        assert!((model.report().volume / builtin.report().volume - 1.0).abs() < 1e-9);
    }
}
