//! The service's persistent state: uploaded objects and hands (their files live under
//! `objects/` and `hands/` in the data dir) and every accepted job with its request, status,
//! progress, timings and result. The rows live in one SQLite database (`holdfast.sqlite3`
//! in the data dir, the embedded default) or on a PostgreSQL server that several nodes
//! share (`--store postgres://…`, [`StoreLocation`]); the same statements run on either
//! ([`sql`]).
//!
//! Every write is a committed transaction (SQLite with `synchronous = FULL`): a job row
//! exists on disk before its `202 Accepted` is sent. Calls block (file or network I/O): the
//! HTTP layer runs them off the async runtime.

pub mod chunks;
mod sql;

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::error::{ErrorKind, HoldfastError, Result};

pub use sql::redacted;
use sql::{Database, Session, Value};

/// Name of the database file inside the data dir.
pub const DATABASE_FILE: &str = "holdfast.sqlite3";

/// Where the store's rows live.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum StoreLocation {
    /// `holdfast.sqlite3` in the data dir.
    Sqlite,
    /// The PostgreSQL server of this connection string (`postgres://` or `postgresql://`).
    Postgres(String),
}

impl StoreLocation {
    /// `sqlite` (or nothing) for the embedded file, or a `postgres://` / `postgresql://`
    /// connection string. Anything else is refused with a message naming it.
    pub fn parse(text: &str) -> Result<StoreLocation> {
        let text = text.trim();
        if text.is_empty() || text == "sqlite" {
            Ok(StoreLocation::Sqlite)
        } else if text.starts_with("postgres://") || text.starts_with("postgresql://") {
            Ok(StoreLocation::Postgres(text.to_owned()))
        } else {
            Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!(
                    "--store must be `sqlite` or a postgres:// connection string, got `{}`",
                    redacted(text)
                ),
            ))
        }
    }
}

/// An uploaded object or hand as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct AssetRow {
    /// Opaque id.
    pub id: String,
    /// The upload's file name (or the description's model name for hands).
    pub name: String,
    /// `obj`, `stl`, `ply`, `urdf` or `mjcf`.
    pub format: String,
    /// The stored file, relative to the data dir.
    pub file: String,
    /// Cut applied when loading a hand (`HandLoadOptions::root_link`); `None` for objects.
    pub root_link: Option<String>,
    /// Whether the hand loads with the parts of its mechanism holdfast cannot honour dropped
    /// (`HandLoadOptions::allow_unsupported`); false for objects.
    pub allow_unsupported: bool,
    /// The inspect report (JSON text).
    pub report: String,
    /// Upload time (Unix time, s).
    pub created_at: f64,
    /// The tenant that uploaded it (empty on a server without tokens).
    pub tenant: String,
}

/// One job as stored (without its result document, which [`Store::job_result`] reads).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JobRow {
    /// Opaque id.
    pub id: String,
    /// `synthesize`, `validate` or `synthesize_and_validate`.
    pub kind: String,
    /// `queued`, `running`, `succeeded`, `failed`, `cancelled` or `interrupted`.
    pub status: String,
    /// Hand id or built-in name.
    pub hand: String,
    /// Object id or built-in name.
    pub object: String,
    /// The accepted request (JSON text).
    pub request: String,
    /// Progress units done when last stored.
    pub progress_done: u64,
    /// Progress units in total when last stored.
    pub progress_total: u64,
    /// How many times a worker started the job.
    pub attempts: u32,
    /// How many times a run was interrupted (shutdown or crash) and re-queued.
    pub interruptions: u32,
    /// Acceptance time (Unix time, s).
    pub created_at: f64,
    /// Start of the latest attempt (Unix time, s).
    pub started_at: Option<f64>,
    /// End of the job (Unix time, s).
    pub finished_at: Option<f64>,
    /// The problem document of a failed job (JSON text).
    pub error: Option<String>,
    /// The tenant that submitted it (empty on a server without tokens).
    pub tenant: String,
}

impl JobRow {
    /// A job accepted now: `queued`, no progress, no attempt yet; `total` progress units.
    pub fn queued(
        tenant: &str,
        id: String,
        kind: &str,
        hand: &str,
        object: &str,
        request: String,
        total: u64,
    ) -> JobRow {
        JobRow {
            id,
            kind: kind.to_owned(),
            status: "queued".into(),
            hand: hand.to_owned(),
            object: object.to_owned(),
            request,
            progress_done: 0,
            progress_total: total,
            attempts: 0,
            interruptions: 0,
            created_at: now(),
            started_at: None,
            finished_at: None,
            error: None,
            tenant: tenant.to_owned(),
        }
    }
}

/// How a run ended, as stored.
#[derive(Debug, Clone, PartialEq)]
pub enum JobEnd {
    /// Finished with this result document (JSON text).
    Succeeded(String),
    /// Failed with this problem document (JSON text).
    Failed(String),
    /// Cancelled by the client.
    Cancelled,
    /// Stopped by a shutdown: to be re-run at the next start.
    Interrupted,
}

/// The store: its database and the data dir that holds the uploads' files.
#[derive(Debug)]
pub struct Store {
    db: Database,
    data_dir: PathBuf,
}

/// The current Unix time (s).
pub fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

const JOB_COLUMNS: &str = "id, kind, status, hand, object, request, progress_done, \
    progress_total, attempts, interruptions, created_at, started_at, finished_at, error, tenant";

const JOB_COLUMN_NAMES: [&str; 15] = [
    "id",
    "kind",
    "status",
    "hand",
    "object",
    "request",
    "progress_done",
    "progress_total",
    "attempts",
    "interruptions",
    "created_at",
    "started_at",
    "finished_at",
    "error",
    "tenant",
];

fn job_row(row: &[Value]) -> Result<JobRow> {
    let [
        id,
        kind,
        status,
        hand,
        object,
        request,
        done,
        total,
        attempts,
        interruptions,
        created,
        started,
        finished,
        error,
        tenant,
    ] = row
    else {
        return Err(HoldfastError::new(
            ErrorKind::Io,
            format!("database: a job row has {} columns, not 15", row.len()),
        ));
    };
    let n = &JOB_COLUMN_NAMES;
    let count = |v: &Value, name: &str| v.int(name).map(|i| u64::try_from(i).unwrap_or(0));
    Ok(JobRow {
        id: id.text(n[0])?,
        kind: kind.text(n[1])?,
        status: status.text(n[2])?,
        hand: hand.text(n[3])?,
        object: object.text(n[4])?,
        request: request.text(n[5])?,
        progress_done: count(done, n[6])?,
        progress_total: count(total, n[7])?,
        attempts: count(attempts, n[8])? as u32,
        interruptions: count(interruptions, n[9])? as u32,
        created_at: created.real(n[10])?,
        started_at: started.optional_real(n[11])?,
        finished_at: finished.optional_real(n[12])?,
        error: error.optional_text(n[13])?,
        tenant: tenant.text(n[14])?,
    })
}

fn asset_row(row: &[Value]) -> Result<AssetRow> {
    let [
        id,
        name,
        format,
        file,
        root_link,
        report,
        created,
        tenant,
        allow_unsupported,
    ] = row
    else {
        return Err(HoldfastError::new(
            ErrorKind::Io,
            format!("database: an upload row has {} columns, not 9", row.len()),
        ));
    };
    Ok(AssetRow {
        id: id.text("id")?,
        name: name.text("name")?,
        format: format.text("format")?,
        file: file.text("file")?,
        root_link: root_link.optional_text("root_link")?,
        report: report.text("report")?,
        created_at: created.real("created_at")?,
        tenant: tenant.text("tenant")?,
        allow_unsupported: allow_unsupported.int("allow_unsupported")? != 0,
    })
}

/// The first row of `rows` read by `read`, if any.
fn first<T>(rows: Vec<Vec<Value>>, read: fn(&[Value]) -> Result<T>) -> Result<Option<T>> {
    rows.first().map(|r| read(r)).transpose()
}

/// The one integer a `COUNT(*)` query returns.
fn count(session: &mut dyn Session, sql: &str, params: &[Value]) -> Result<u64> {
    let rows = session.query(sql, params)?;
    let value = rows
        .first()
        .and_then(|r| r.first())
        .ok_or_else(|| HoldfastError::new(ErrorKind::Io, "database: a count returned no row"))?;
    Ok(u64::try_from(value.int("count")?).unwrap_or(0))
}

/// Which asset table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AssetKind {
    /// Object meshes.
    Object,
    /// Hand descriptions.
    Hand,
}

/// What [`Store::delete_asset`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum AssetDeletion {
    /// No upload has the id.
    Unknown,
    /// `jobs` jobs that have not ended use it; nothing was deleted.
    InUse {
        /// Jobs queued, running or interrupted that name it.
        jobs: u64,
    },
    /// The row is gone; its files are the caller's to remove.
    Deleted(AssetRow),
}

impl AssetKind {
    /// `object` or `hand`, as messages name it.
    pub fn noun(self) -> &'static str {
        match self {
            AssetKind::Object => "object",
            AssetKind::Hand => "hand",
        }
    }

    fn table(self) -> &'static str {
        match self {
            AssetKind::Object => "objects",
            AssetKind::Hand => "hands",
        }
    }

    /// The columns of how a hand is read (root link, allow_unsupported); constants for
    /// objects.
    fn reading_columns(self) -> [&'static str; 2] {
        match self {
            AssetKind::Object => ["NULL", "0"],
            AssetKind::Hand => ["root_link", "allow_unsupported"],
        }
    }

    /// `SELECT` of the columns [`asset_row`] reads, from this kind's table.
    fn select(self) -> String {
        let [root_link, allow_unsupported] = self.reading_columns();
        format!(
            "SELECT id, name, format, file, {root_link}, report, created_at, tenant, \
             {allow_unsupported} FROM {}",
            self.table()
        )
    }
}

impl Store {
    /// Opens (creating if needed) the SQLite store in `data_dir`.
    pub fn open(data_dir: &Path) -> Result<Store> {
        Store::open_at(&StoreLocation::Sqlite, data_dir)
    }

    /// Opens the store at `location`, its uploads' files in `data_dir` (created if needed):
    /// the SQLite file there, or a PostgreSQL server, migrated to the current schema. Every
    /// node that shares a PostgreSQL store must mount the same data dir.
    pub fn open_at(location: &StoreLocation, data_dir: &Path) -> Result<Store> {
        std::fs::create_dir_all(data_dir).map_err(|e| HoldfastError::io(data_dir, &e))?;
        let db = match location {
            StoreLocation::Sqlite => Database::open_sqlite(&data_dir.join(DATABASE_FILE))?,
            StoreLocation::Postgres(url) => Database::connect_postgres(url)?,
        };
        Ok(Store {
            db,
            data_dir: data_dir.to_path_buf(),
        })
    }

    /// `postgres` or `sqlite`: which database the store runs on.
    pub fn backend(&self) -> &'static str {
        match self.db {
            Database::Sqlite(_) => "sqlite",
            Database::Postgres(_) => "postgres",
        }
    }

    /// The data dir.
    pub fn data_dir(&self) -> &Path {
        &self.data_dir
    }

    /// Records an uploaded object or hand.
    pub fn insert_asset(&self, kind: AssetKind, row: &AssetRow) -> Result<()> {
        self.db
            .with(|c| match kind {
                AssetKind::Object => c.execute(
                    "INSERT INTO objects (id, name, format, file, report, created_at, tenant) \
                     VALUES ($1, $2, $3, $4, $5, $6, $7)",
                    &[
                        (&row.id).into(),
                        (&row.name).into(),
                        (&row.format).into(),
                        (&row.file).into(),
                        (&row.report).into(),
                        row.created_at.into(),
                        (&row.tenant).into(),
                    ],
                ),
                AssetKind::Hand => c.execute(
                    "INSERT INTO hands (id, name, format, file, root_link, report, created_at, \
                     tenant, allow_unsupported) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9)",
                    &[
                        (&row.id).into(),
                        (&row.name).into(),
                        (&row.format).into(),
                        (&row.file).into(),
                        (&row.root_link).into(),
                        (&row.report).into(),
                        row.created_at.into(),
                        (&row.tenant).into(),
                        row.allow_unsupported.into(),
                    ],
                ),
            })
            .map(|_| ())
    }

    /// The uploaded asset `id`, if any.
    pub fn asset(&self, kind: AssetKind, id: &str) -> Result<Option<AssetRow>> {
        let sql = format!("{} WHERE id = $1", kind.select());
        self.db
            .with(|c| first(c.query(&sql, &[id.into()])?, asset_row))
    }

    /// Deletes the row of `tenant`'s upload `id` unless a job that has not ended (queued,
    /// running or interrupted) names it; checked and deleted in one transaction. Another
    /// tenant's upload is [`AssetDeletion::Unknown`].
    pub fn delete_asset(&self, kind: AssetKind, id: &str, tenant: &str) -> Result<AssetDeletion> {
        let select = format!("{} WHERE id = $1 AND tenant = $2", kind.select());
        let uses = format!(
            "SELECT COUNT(*) FROM jobs WHERE {} = $1 AND status IN ('queued', 'running', \
             'interrupted')",
            kind.noun()
        );
        let delete = format!("DELETE FROM {} WHERE id = $1", kind.table());
        self.db.transaction(|tx| {
            let Some(row) = first(tx.query(&select, &[id.into(), tenant.into()])?, asset_row)?
            else {
                return Ok(AssetDeletion::Unknown);
            };
            let jobs = count(tx, &uses, &[id.into()])?;
            if jobs > 0 {
                return Ok(AssetDeletion::InUse { jobs });
            }
            tx.execute(&delete, &[id.into()])?;
            Ok(AssetDeletion::Deleted(row))
        })
    }

    /// Every uploaded asset of `kind` of every tenant, oldest first.
    pub fn assets(&self, kind: AssetKind) -> Result<Vec<AssetRow>> {
        let sql = format!("{} ORDER BY created_at, id", kind.select());
        self.db
            .with(|c| c.query(&sql, &[])?.iter().map(|r| asset_row(r)).collect())
    }

    /// At most `limit` of `tenant`'s uploads of `kind`, oldest first, after the upload
    /// `after` (from the first when `None`). Err when `after` is not one of the tenant's.
    pub fn tenant_assets(
        &self,
        kind: AssetKind,
        tenant: &str,
        after: Option<&str>,
        limit: usize,
    ) -> Result<Option<Vec<AssetRow>>> {
        let sql = format!(
            "{} WHERE tenant = $1 AND (created_at > $2 OR (created_at = $2 AND id > $3)) \
             ORDER BY created_at, id LIMIT $4",
            kind.select()
        );
        let start = match after {
            None => (f64::NEG_INFINITY, String::new()),
            Some(id) => match self.asset(kind, id)? {
                Some(row) if row.tenant == tenant => (row.created_at, row.id),
                _ => return Ok(None),
            },
        };
        self.db.with(|c| {
            c.query(
                &sql,
                &[
                    tenant.into(),
                    start.0.into(),
                    (&start.1).into(),
                    (limit as u64).into(),
                ],
            )?
            .iter()
            .map(|r| asset_row(r))
            .collect::<Result<Vec<_>>>()
            .map(Some)
        })
    }

    /// Records an accepted job (status `queued`) and commits.
    pub fn insert_job(&self, row: &JobRow) -> Result<()> {
        self.db
            .with(|c| {
                c.execute(
                    "INSERT INTO jobs (id, kind, status, hand, object, request, progress_total, \
                     created_at, tenant) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9)",
                    &[
                        (&row.id).into(),
                        (&row.kind).into(),
                        (&row.status).into(),
                        (&row.hand).into(),
                        (&row.object).into(),
                        (&row.request).into(),
                        row.progress_total.into(),
                        row.created_at.into(),
                        (&row.tenant).into(),
                    ],
                )
            })
            .map(|_| ())
    }

    /// The job `id`, if any.
    pub fn job(&self, id: &str) -> Result<Option<JobRow>> {
        let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = $1");
        self.db
            .with(|c| first(c.query(&sql, &[id.into()])?, job_row))
    }

    /// At most `limit` of `tenant`'s jobs, newest first, older than the job `before` (from
    /// the newest when `None`). `None` when `before` is not one of the tenant's jobs.
    pub fn jobs(
        &self,
        tenant: &str,
        before: Option<&str>,
        limit: usize,
    ) -> Result<Option<Vec<JobRow>>> {
        let sql = format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE tenant = $1 AND seq < $2 ORDER BY seq DESC \
             LIMIT $3"
        );
        self.db.with(|c| {
            let start: i64 = match before {
                None => i64::MAX,
                Some(id) => {
                    let rows = c.query(
                        "SELECT seq FROM jobs WHERE id = $1 AND tenant = $2",
                        &[id.into(), tenant.into()],
                    )?;
                    match rows.first().and_then(|r| r.first()) {
                        Some(seq) => seq.int("seq")?,
                        None => return Ok(None),
                    }
                }
            };
            c.query(&sql, &[tenant.into(), start.into(), (limit as u64).into()])?
                .iter()
                .map(|r| job_row(r))
                .collect::<Result<Vec<_>>>()
                .map(Some)
        })
    }

    /// Deletes every job that ended (succeeded, failed or cancelled) before `cutoff` (Unix
    /// time, s), with its result. Returns how many.
    pub fn delete_jobs_ended_before(&self, cutoff: f64) -> Result<usize> {
        self.db
            .with(|c| {
                c.execute(
                    "DELETE FROM chunks WHERE job IN (SELECT id FROM jobs WHERE status IN \
                     ('succeeded', 'failed', 'cancelled') AND finished_at < $1)",
                    &[cutoff.into()],
                )?;
                c.execute(
                    "DELETE FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled') \
                     AND finished_at < $1",
                    &[cutoff.into()],
                )
            })
            .map(|n| n as usize)
    }

    /// The result document (JSON text) of a succeeded job.
    pub fn job_result(&self, id: &str) -> Result<Option<String>> {
        self.db.with(|c| {
            let rows = c.query("SELECT result FROM jobs WHERE id = $1", &[id.into()])?;
            match rows.first().and_then(|r| r.first()) {
                Some(result) => result.optional_text("result"),
                None => Ok(None),
            }
        })
    }

    /// A worker starts the job: status `running`, one more attempt, start time now.
    pub fn mark_running(&self, id: &str) -> Result<()> {
        self.db
            .with(|c| {
                c.execute(
                    "UPDATE jobs SET status = 'running', attempts = attempts + 1, \
                     started_at = $2, progress_done = 0 WHERE id = $1",
                    &[id.into(), now().into()],
                )
            })
            .map(|_| ())
    }

    /// Stores how a run ended, with its last progress.
    pub fn finish_job(&self, id: &str, end: &JobEnd, done: u64, total: u64) -> Result<()> {
        let (status, result, error, finished) = match end {
            JobEnd::Succeeded(doc) => ("succeeded", Some(doc.as_str()), None, Some(now())),
            JobEnd::Failed(problem) => ("failed", None, Some(problem.as_str()), Some(now())),
            JobEnd::Cancelled => ("cancelled", None, None, Some(now())),
            JobEnd::Interrupted => ("interrupted", None, None, None),
        };
        let interrupted = u32::from(matches!(end, JobEnd::Interrupted));
        self.db
            .with(|c| {
                c.execute(
                    "UPDATE jobs SET status = $2, result = $3, error = $4, finished_at = $5, \
                     progress_done = $6, progress_total = $7, \
                     interruptions = interruptions + $8 WHERE id = $1",
                    &[
                        id.into(),
                        status.into(),
                        result.into(),
                        error.into(),
                        finished.into(),
                        done.into(),
                        total.into(),
                        interrupted.into(),
                    ],
                )
            })
            .map(|_| ())
    }

    /// A queued job is cancelled before it ran. Returns false if it was no longer queued.
    pub fn cancel_queued(&self, id: &str) -> Result<bool> {
        self.db
            .with(|c| {
                c.execute(
                    "UPDATE jobs SET status = 'cancelled', finished_at = $2 \
                     WHERE id = $1 AND status IN ('queued', 'interrupted')",
                    &[id.into(), now().into()],
                )
            })
            .map(|n| n == 1)
    }

    /// At startup: jobs left `running` by a process that died (a crash) become `interrupted`
    /// (one more interruption and crash), unless this is their second crash: then they are
    /// stored `failed` with `crashed_twice` (a problem document, JSON text), so that a job
    /// that takes the process down cannot do so on every start. Returns the ids of every job
    /// waiting to run (`queued` or `interrupted`), in acceptance order, and the number failed.
    pub fn recover(&self, crashed_twice: &str) -> Result<(Vec<String>, usize)> {
        self.db.transaction(|c| {
            let failed = c.execute(
                "UPDATE jobs SET status = 'failed', error = $1, finished_at = $2, \
                 interruptions = interruptions + 1, crashes = crashes + 1 \
                 WHERE status = 'running' AND crashes >= 1",
                &[crashed_twice.into(), now().into()],
            )?;
            c.execute(
                "UPDATE jobs SET status = 'interrupted', interruptions = interruptions + 1, \
                 crashes = crashes + 1 WHERE status = 'running'",
                &[],
            )?;
            let pending = c
                .query(
                    "SELECT id FROM jobs WHERE status IN ('queued', 'interrupted') ORDER BY seq",
                    &[],
                )?
                .iter()
                .map(|r| r[0].text("id"))
                .collect::<Result<_>>()?;
            Ok((pending, failed as usize))
        })
    }

    /// Number of jobs in each status.
    pub fn job_counts(&self) -> Result<Vec<(String, u64)>> {
        self.db.with(|c| {
            c.query("SELECT status, COUNT(*) FROM jobs GROUP BY status", &[])?
                .iter()
                .map(|r| {
                    Ok((
                        r[0].text("status")?,
                        u64::try_from(r[1].int("count")?).unwrap_or(0),
                    ))
                })
                .collect()
        })
    }
}

/// The stores the store's tests run on: SQLite in a temporary dir, and PostgreSQL in a fresh
/// database when `HOLDFAST_TEST_POSTGRES` names a server that lets the test create one
/// (`postgres://user@host:port/postgres`; `.ci/run` starts a throwaway cluster and sets it).
#[cfg(test)]
pub(crate) mod test_places {
    use super::{Store, StoreLocation};
    use crate::error::Result;

    /// One store to open (and reopen, as a restarted process would).
    pub struct Place {
        location: StoreLocation,
        dir: tempfile::TempDir,
    }

    impl Place {
        /// Opens the store.
        pub fn open(&self) -> Result<Store> {
            Store::open_at(&self.location, self.dir.path())
        }
    }

    /// SQLite, and PostgreSQL when the environment names a server.
    pub fn places() -> Vec<Place> {
        let mut out = vec![Place {
            location: StoreLocation::Sqlite,
            dir: tempfile::tempdir().unwrap(),
        }];
        match std::env::var("HOLDFAST_TEST_POSTGRES") {
            Ok(admin) => out.push(Place {
                location: StoreLocation::Postgres(fresh_database(&admin)),
                dir: tempfile::tempdir().unwrap(),
            }),
            Err(_) if std::env::var_os("HOLDFAST_REQUIRE_POSTGRES").is_some() => {
                panic!("HOLDFAST_REQUIRE_POSTGRES is set but HOLDFAST_TEST_POSTGRES is not")
            }
            Err(_) => {
                eprintln!("HOLDFAST_TEST_POSTGRES unset: the store's PostgreSQL runs skipped")
            }
        }
        out
    }

    /// A new empty database on the server of `admin`; its connection string.
    pub fn fresh_database(admin: &str) -> String {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        let name = format!(
            "holdfast_test_{}_{}_{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .subsec_nanos()
        );
        let mut client = postgres::Client::connect(admin, postgres::NoTls)
            .expect("HOLDFAST_TEST_POSTGRES names a server that accepts connections");
        client
            .batch_execute(&format!("CREATE DATABASE {name}"))
            .unwrap();
        let (server, _) = admin
            .rsplit_once('/')
            .expect("HOLDFAST_TEST_POSTGRES ends in /database");
        format!("{server}/{name}")
    }
}

#[cfg(test)]
mod tests {
    use super::sql::SQLITE_SCHEMA as SCHEMA;
    use super::*;
    use rusqlite::Connection;

    fn job(id: &str) -> JobRow {
        JobRow::queued(
            "",
            id.into(),
            "synthesize",
            "three_finger",
            "sphere",
            "{}".into(),
            4,
        )
    }

    #[test]
    fn running_jobs_become_interrupted_and_are_requeued_in_order_after_reopening() {
        for place in super::test_places::places() {
            {
                let store = place.open().unwrap();
                for id in ["a", "b", "c", "d"] {
                    store.insert_job(&job(id)).unwrap();
                }
                store.mark_running("a").unwrap();
                store.mark_running("b").unwrap();
                store
                    .finish_job("b", &JobEnd::Succeeded("{\"x\":1}".into()), 4, 4)
                    .unwrap();
                assert!(store.cancel_queued("d").unwrap());
                assert!(!store.cancel_queued("b").unwrap());
            }
            let store = place.open().unwrap();
            assert_eq!(
                store.recover("{}").unwrap(),
                (vec!["a".into(), "c".into()], 0)
            );
            let a = store.job("a").unwrap().unwrap();
            assert_eq!(
                (a.status.as_str(), a.attempts, a.interruptions),
                ("interrupted", 1, 1)
            );
            assert_eq!(store.job_result("b").unwrap().as_deref(), Some("{\"x\":1}"));
            assert_eq!(store.job("d").unwrap().unwrap().status, "cancelled");
            let mut counts = store.job_counts().unwrap();
            counts.sort();
            assert_eq!(
                counts,
                vec![
                    ("cancelled".into(), 1),
                    ("interrupted".into(), 1),
                    ("queued".into(), 1),
                    ("succeeded".into(), 1)
                ]
            );
        }
    }

    /// A job that crashes the process runs again after the first crash, and is stored failed
    /// after the second instead of running a third time; a graceful interruption between
    /// them does not count as a crash.
    #[test]
    fn a_job_running_at_two_crashes_is_failed_not_run_a_third_time() {
        for place in super::test_places::places() {
            let crash_and_reopen = |id: &str| {
                let store = place.open().unwrap();
                store.mark_running(id).unwrap();
                drop(store);
                place
                    .open()
                    .unwrap()
                    .recover("{\"title\":\"crashed twice\"}")
                    .unwrap()
            };
            place.open().unwrap().insert_job(&job("a")).unwrap();
            assert_eq!(crash_and_reopen("a"), (vec!["a".to_string()], 0));
            {
                let store = place.open().unwrap();
                store.mark_running("a").unwrap();
                store.finish_job("a", &JobEnd::Interrupted, 1, 4).unwrap();
                assert_eq!(store.recover("{}").unwrap(), (vec!["a".to_string()], 0));
            }
            assert_eq!(crash_and_reopen("a"), (vec![], 1));
            let store = place.open().unwrap();
            let a = store.job("a").unwrap().unwrap();
            assert_eq!(
                (a.status.as_str(), a.attempts, a.interruptions),
                ("failed", 3, 3)
            );
            assert_eq!(a.error.as_deref(), Some("{\"title\":\"crashed twice\"}"));
            assert!(a.finished_at.is_some());
        }
    }

    /// A store written before the crash count and the tenants opens, gains the columns, and
    /// recovers; its rows belong to the anonymous tenant.
    #[test]
    fn a_store_without_the_crash_count_or_tenants_is_migrated() {
        let dir = tempfile::tempdir().unwrap();
        {
            let conn = Connection::open(dir.path().join(DATABASE_FILE)).unwrap();
            let old_schema = SCHEMA
                .replace("    crashes INTEGER NOT NULL DEFAULT 0,\n", "")
                .replace(",\n    allow_unsupported INTEGER NOT NULL DEFAULT 0", "")
                .replace(",\n    tenant TEXT NOT NULL DEFAULT ''", "");
            assert!(!old_schema.contains("tenant"));
            assert!(!old_schema.contains("allow_unsupported"));
            conn.execute_batch(&old_schema).unwrap();
            conn.execute(
                "INSERT INTO objects (id, name, format, file, report, created_at) \
                 VALUES ('o1', 'cup.stl', 'stl', 'objects/o1.stl', '{}', 1.0)",
                [],
            )
            .unwrap();
            conn.execute(
                "INSERT INTO hands (id, name, format, file, root_link, report, created_at) \
                 VALUES ('h1', 'jaw', 'urdf', 'hands/h1/jaw.urdf', NULL, '{}', 1.0)",
                [],
            )
            .unwrap();
            let columns: Vec<String> = conn
                .prepare("SELECT name FROM pragma_table_info('jobs')")
                .unwrap()
                .query_map([], |r| r.get(0))
                .unwrap()
                .collect::<rusqlite::Result<_>>()
                .unwrap();
            assert!(columns.contains(&"attempts".to_string()));
            assert!(!columns.contains(&"crashes".to_string()));
        }
        let store = Store::open(dir.path()).unwrap();
        store.insert_job(&job("a")).unwrap();
        store.mark_running("a").unwrap();
        assert_eq!(store.recover("{}").unwrap(), (vec!["a".to_string()], 0));
        let object = store.asset(AssetKind::Object, "o1").unwrap().unwrap();
        assert_eq!(object.tenant, "");
        let hand = store.asset(AssetKind::Hand, "h1").unwrap().unwrap();
        assert!(!hand.allow_unsupported);
        assert_eq!(store.job("a").unwrap().unwrap().tenant, "");
    }

    #[test]
    fn assets_round_trip() {
        for place in super::test_places::places() {
            let store = place.open().unwrap();
            let row = AssetRow {
                id: "h1".into(),
                name: "gripper".into(),
                format: "urdf".into(),
                file: "hands/h1/gripper.urdf".into(),
                root_link: Some("palm".into()),
                allow_unsupported: true,
                report: "{}".into(),
                created_at: 1.5,
                tenant: "lab-a".into(),
            };
            store.insert_asset(AssetKind::Hand, &row).unwrap();
            assert_eq!(
                store.asset(AssetKind::Hand, "h1").unwrap(),
                Some(row.clone())
            );
            assert_eq!(store.assets(AssetKind::Hand).unwrap(), vec![row.clone()]);
            assert_eq!(store.asset(AssetKind::Object, "h1").unwrap(), None);
            assert_eq!(
                store
                    .tenant_assets(AssetKind::Hand, "lab-a", None, 10)
                    .unwrap(),
                Some(vec![row])
            );
            assert_eq!(
                store
                    .tenant_assets(AssetKind::Hand, "lab-b", None, 10)
                    .unwrap(),
                Some(vec![])
            );
            // Another tenant's id is no cursor, and its upload cannot be deleted.
            assert_eq!(
                store
                    .tenant_assets(AssetKind::Hand, "lab-b", Some("h1"), 10)
                    .unwrap(),
                None
            );
            assert_eq!(
                store.delete_asset(AssetKind::Hand, "h1", "lab-b").unwrap(),
                AssetDeletion::Unknown
            );
        }
    }

    /// Pages of a tenant's jobs, newest first, cover each of its jobs once and none of
    /// another tenant's; uploads page oldest first.
    #[test]
    fn pages_walk_a_tenants_rows_once_each() {
        for place in super::test_places::places() {
            let store = place.open().unwrap();
            for i in 0..7 {
                let tenant = if i % 3 == 2 { "b" } else { "a" };
                let mut row = job(&format!("j{i}"));
                row.tenant = tenant.into();
                store.insert_job(&row).unwrap();
                store
                    .insert_asset(
                        AssetKind::Object,
                        &AssetRow {
                            id: format!("o{i}"),
                            name: "m.stl".into(),
                            format: "stl".into(),
                            file: format!("objects/o{i}.stl"),
                            root_link: None,
                            allow_unsupported: false,
                            report: "{}".into(),
                            // Equal times: the id breaks the tie.
                            created_at: (i / 2) as f64,
                            tenant: tenant.into(),
                        },
                    )
                    .unwrap();
            }
            let mut seen = Vec::new();
            let mut cursor: Option<String> = None;
            loop {
                let page = store.jobs("a", cursor.as_deref(), 2).unwrap().unwrap();
                if page.is_empty() {
                    break;
                }
                cursor = page.last().map(|r| r.id.clone());
                seen.extend(page.into_iter().map(|r| r.id));
            }
            assert_eq!(seen, ["j6", "j4", "j3", "j1", "j0"]);
            let mut seen = Vec::new();
            let mut cursor: Option<String> = None;
            loop {
                let page = store
                    .tenant_assets(AssetKind::Object, "a", cursor.as_deref(), 2)
                    .unwrap()
                    .unwrap();
                if page.is_empty() {
                    break;
                }
                cursor = page.last().map(|r| r.id.clone());
                seen.extend(page.into_iter().map(|r| r.id));
            }
            assert_eq!(seen, ["o0", "o1", "o3", "o4", "o6"]);
            assert_eq!(store.jobs("b", Some("j0"), 2).unwrap(), None);
        }
    }

    /// Retention deletes the jobs that ended before the cutoff and keeps those still to run.
    #[test]
    fn retention_deletes_only_jobs_that_ended_before_the_cutoff() {
        for place in super::test_places::places() {
            let store = place.open().unwrap();
            for id in ["old", "new", "waiting", "running"] {
                store.insert_job(&job(id)).unwrap();
            }
            for id in ["old", "new", "running"] {
                store.mark_running(id).unwrap();
            }
            store
                .finish_job("old", &JobEnd::Succeeded("{}".into()), 4, 4)
                .unwrap();
            let cutoff = now() + 1e-3;
            std::thread::sleep(std::time::Duration::from_millis(20));
            store
                .finish_job("new", &JobEnd::Failed("{}".into()), 1, 4)
                .unwrap();
            assert_eq!(store.delete_jobs_ended_before(cutoff).unwrap(), 1);
            assert!(store.job("old").unwrap().is_none());
            assert_eq!(store.job_result("old").unwrap(), None);
            for id in ["new", "waiting", "running"] {
                assert!(store.job(id).unwrap().is_some(), "{id}");
            }
        }
    }
}
