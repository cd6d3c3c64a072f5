//! The service's persistent state: one SQLite database (`holdfast.sqlite3`) in the data dir
//! holding uploaded objects and hands (their files live under `objects/` and `hands/` beside
//! it), and every accepted job with its request, status, progress, timings and result.
//!
//! Every write is a committed transaction (`synchronous = FULL`): a job row exists on disk
//! before its `202 Accepted` is sent. Calls block (file I/O): the HTTP layer runs them off the
//! async runtime.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{SystemTime, UNIX_EPOCH};

use rusqlite::{Connection, OptionalExtension, Row, params};

use crate::error::{ErrorKind, HoldfastError, Result};

/// Name of the database file inside the data dir.
pub const DATABASE_FILE: &str = "holdfast.sqlite3";

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS objects (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    format TEXT NOT NULL,
    file TEXT NOT NULL,
    report TEXT NOT NULL,
    created_at REAL NOT NULL,
    tenant TEXT NOT NULL DEFAULT ''
);
CREATE TABLE IF NOT EXISTS hands (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    format TEXT NOT NULL,
    file TEXT NOT NULL,
    root_link TEXT,
    report TEXT NOT NULL,
    created_at REAL NOT NULL,
    tenant TEXT NOT NULL DEFAULT '',
    allow_unsupported INTEGER NOT NULL DEFAULT 0
);
CREATE TABLE IF NOT EXISTS jobs (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    kind TEXT NOT NULL,
    status TEXT NOT NULL,
    hand TEXT NOT NULL,
    object TEXT NOT NULL,
    request TEXT NOT NULL,
    progress_done INTEGER NOT NULL DEFAULT 0,
    progress_total INTEGER NOT NULL DEFAULT 0,
    attempts INTEGER NOT NULL DEFAULT 0,
    interruptions INTEGER NOT NULL DEFAULT 0,
    crashes INTEGER NOT NULL DEFAULT 0,
    created_at REAL NOT NULL,
    started_at REAL,
    finished_at REAL,
    error TEXT,
    result TEXT,
    tenant TEXT NOT NULL DEFAULT ''
);
CREATE INDEX IF NOT EXISTS jobs_by_status ON jobs (status);
";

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

/// The SQLite store and the data dir it lives in.
#[derive(Debug)]
pub struct Store {
    conn: Mutex<Connection>,
    data_dir: PathBuf,
}

/// The current Unix time (s).
pub fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

fn db_error(e: rusqlite::Error) -> HoldfastError {
    HoldfastError::new(ErrorKind::Io, format!("database: {e}"))
}

const JOB_COLUMNS: &str = "id, kind, status, hand, object, request, progress_done, \
    progress_total, attempts, interruptions, created_at, started_at, finished_at, error, tenant";

fn job_row(row: &Row<'_>) -> rusqlite::Result<JobRow> {
    Ok(JobRow {
        id: row.get(0)?,
        kind: row.get(1)?,
        status: row.get(2)?,
        hand: row.get(3)?,
        object: row.get(4)?,
        request: row.get(5)?,
        progress_done: row.get(6)?,
        progress_total: row.get(7)?,
        attempts: row.get(8)?,
        interruptions: row.get(9)?,
        created_at: row.get(10)?,
        started_at: row.get(11)?,
        finished_at: row.get(12)?,
        error: row.get(13)?,
        tenant: row.get(14)?,
    })
}

fn asset_row(row: &Row<'_>) -> rusqlite::Result<AssetRow> {
    Ok(AssetRow {
        id: row.get(0)?,
        name: row.get(1)?,
        format: row.get(2)?,
        file: row.get(3)?,
        root_link: row.get(4)?,
        report: row.get(5)?,
        created_at: row.get(6)?,
        tenant: row.get(7)?,
        allow_unsupported: row.get(8)?,
    })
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

/// Adds `column` to `table` unless it is there (a migration of a store from an earlier
/// version; SQLite has no `ADD COLUMN IF NOT EXISTS`).
fn add_missing_column(
    conn: &Connection,
    table: &str,
    column: &str,
    declaration: &str,
) -> rusqlite::Result<()> {
    let present = conn
        .prepare("SELECT 1 FROM pragma_table_info(?1) WHERE name = ?2")?
        .exists(params![table, column])?;
    if !present {
        conn.execute_batch(&format!(
            "ALTER TABLE {table} ADD COLUMN {column} {declaration}"
        ))?;
    }
    Ok(())
}

impl Store {
    /// Opens (creating if needed) the store in `data_dir`.
    pub fn open(data_dir: &Path) -> Result<Store> {
        std::fs::create_dir_all(data_dir).map_err(|e| HoldfastError::io(data_dir, &e))?;
        let path = data_dir.join(DATABASE_FILE);
        let conn = Connection::open(&path).map_err(|e| db_error(e).in_file(&path))?;
        conn.execute_batch(
            "PRAGMA journal_mode = WAL; PRAGMA synchronous = FULL; PRAGMA busy_timeout = 5000;",
        )
        .map_err(db_error)?;
        conn.execute_batch(SCHEMA).map_err(db_error)?;
        // Stores made by earlier versions lack the columns added since.
        for (table, column, declaration) in [
            ("jobs", "crashes", "INTEGER NOT NULL DEFAULT 0"),
            ("jobs", "tenant", "TEXT NOT NULL DEFAULT ''"),
            ("objects", "tenant", "TEXT NOT NULL DEFAULT ''"),
            ("hands", "tenant", "TEXT NOT NULL DEFAULT ''"),
            ("hands", "allow_unsupported", "INTEGER NOT NULL DEFAULT 0"),
        ] {
            add_missing_column(&conn, table, column, declaration).map_err(db_error)?;
        }
        conn.execute_batch(
            "CREATE INDEX IF NOT EXISTS jobs_by_tenant ON jobs (tenant, seq); \
             CREATE INDEX IF NOT EXISTS jobs_by_end ON jobs (finished_at);",
        )
        .map_err(db_error)?;
        Ok(Store {
            conn: Mutex::new(conn),
            data_dir: data_dir.to_path_buf(),
        })
    }

    /// The data dir.
    pub fn data_dir(&self) -> &Path {
        &self.data_dir
    }

    fn with<T>(&self, f: impl FnOnce(&Connection) -> rusqlite::Result<T>) -> Result<T> {
        let conn = self.conn.lock().unwrap_or_else(|p| p.into_inner());
        f(&conn).map_err(db_error)
    }

    /// Records an uploaded object or hand.
    pub fn insert_asset(&self, kind: AssetKind, row: &AssetRow) -> Result<()> {
        self.with(|c| match kind {
            AssetKind::Object => c.execute(
                "INSERT INTO objects (id, name, format, file, report, created_at, tenant) \
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
                params![
                    row.id,
                    row.name,
                    row.format,
                    row.file,
                    row.report,
                    row.created_at,
                    row.tenant
                ],
            ),
            AssetKind::Hand => c.execute(
                "INSERT INTO hands (id, name, format, file, root_link, report, created_at, \
                 tenant, allow_unsupported) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
                params![
                    row.id,
                    row.name,
                    row.format,
                    row.file,
                    row.root_link,
                    row.report,
                    row.created_at,
                    row.tenant,
                    row.allow_unsupported
                ],
            ),
        })
        .map(|_| ())
    }

    /// The uploaded asset `id`, if any.
    pub fn asset(&self, kind: AssetKind, id: &str) -> Result<Option<AssetRow>> {
        let sql = format!("{} WHERE id = ?1", kind.select());
        self.with(|c| c.query_row(&sql, [id], asset_row).optional())
    }

    /// Deletes the row of `tenant`'s upload `id` unless a job that has not ended (queued,
    /// running or interrupted) names it; checked and deleted in one transaction. Another
    /// tenant's upload is [`AssetDeletion::Unknown`].
    pub fn delete_asset(&self, kind: AssetKind, id: &str, tenant: &str) -> Result<AssetDeletion> {
        let select = format!("{} WHERE id = ?1 AND tenant = ?2", kind.select());
        let uses = format!(
            "SELECT COUNT(*) FROM jobs WHERE {} = ?1 AND status IN ('queued', 'running', \
             'interrupted')",
            kind.noun()
        );
        let delete = format!("DELETE FROM {} WHERE id = ?1", kind.table());
        let mut conn = self.conn.lock().unwrap_or_else(|p| p.into_inner());
        (|| {
            let tx = conn.transaction()?;
            let Some(row) = tx.query_row(&select, [id, tenant], asset_row).optional()? else {
                return Ok(AssetDeletion::Unknown);
            };
            let jobs: u64 = tx.query_row(&uses, [id], |r| r.get(0))?;
            if jobs > 0 {
                return Ok(AssetDeletion::InUse { jobs });
            }
            tx.execute(&delete, [id])?;
            tx.commit()?;
            Ok(AssetDeletion::Deleted(row))
        })()
        .map_err(db_error)
    }

    /// Every uploaded asset of `kind` of every tenant, oldest first.
    pub fn assets(&self, kind: AssetKind) -> Result<Vec<AssetRow>> {
        let sql = format!("{} ORDER BY created_at, id", kind.select());
        self.with(|c| c.prepare(&sql)?.query_map([], asset_row)?.collect())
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
            "{} WHERE tenant = ?1 AND (created_at, id) > (?2, ?3) ORDER BY created_at, id \
             LIMIT ?4",
            kind.select()
        );
        let start = match after {
            None => (f64::NEG_INFINITY, String::new()),
            Some(id) => match self.asset(kind, id)? {
                Some(row) if row.tenant == tenant => (row.created_at, row.id),
                _ => return Ok(None),
            },
        };
        self.with(|c| {
            c.prepare(&sql)?
                .query_map(params![tenant, start.0, start.1, limit as i64], asset_row)?
                .collect::<rusqlite::Result<Vec<_>>>()
                .map(Some)
        })
    }

    /// Records an accepted job (status `queued`) and commits.
    pub fn insert_job(&self, row: &JobRow) -> Result<()> {
        self.with(|c| {
            c.execute(
                "INSERT INTO jobs (id, kind, status, hand, object, request, progress_total, \
                 created_at, tenant) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
                params![
                    row.id,
                    row.kind,
                    row.status,
                    row.hand,
                    row.object,
                    row.request,
                    row.progress_total,
                    row.created_at,
                    row.tenant
                ],
            )
        })
        .map(|_| ())
    }

    /// The job `id`, if any.
    pub fn job(&self, id: &str) -> Result<Option<JobRow>> {
        let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?1");
        self.with(|c| c.query_row(&sql, [id], job_row).optional())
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
            "SELECT {JOB_COLUMNS} FROM jobs WHERE tenant = ?1 AND seq < ?2 ORDER BY seq DESC \
             LIMIT ?3"
        );
        self.with(|c| {
            let start: i64 = match before {
                None => i64::MAX,
                Some(id) => match c
                    .query_row(
                        "SELECT seq FROM jobs WHERE id = ?1 AND tenant = ?2",
                        [id, tenant],
                        |r| r.get(0),
                    )
                    .optional()?
                {
                    Some(seq) => seq,
                    None => return Ok(None),
                },
            };
            c.prepare(&sql)?
                .query_map(params![tenant, start, limit as i64], job_row)?
                .collect::<rusqlite::Result<Vec<_>>>()
                .map(Some)
        })
    }

    /// Deletes every job that ended (succeeded, failed or cancelled) before `cutoff` (Unix
    /// time, s), with its result. Returns how many.
    pub fn delete_jobs_ended_before(&self, cutoff: f64) -> Result<usize> {
        self.with(|c| {
            c.execute(
                "DELETE FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled') \
                 AND finished_at < ?1",
                [cutoff],
            )
        })
    }

    /// The result document (JSON text) of a succeeded job.
    pub fn job_result(&self, id: &str) -> Result<Option<String>> {
        self.with(|c| {
            c.query_row("SELECT result FROM jobs WHERE id = ?1", [id], |r| r.get(0))
                .optional()
                .map(Option::flatten)
        })
    }

    /// A worker starts the job: status `running`, one more attempt, start time now.
    pub fn mark_running(&self, id: &str) -> Result<()> {
        self.with(|c| {
            c.execute(
                "UPDATE jobs SET status = 'running', attempts = attempts + 1, started_at = ?2, \
                 progress_done = 0 WHERE id = ?1",
                params![id, now()],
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
        let interrupted = matches!(end, JobEnd::Interrupted) as u32;
        self.with(|c| {
            c.execute(
                "UPDATE jobs SET status = ?2, result = ?3, error = ?4, finished_at = ?5, \
                 progress_done = ?6, progress_total = ?7, interruptions = interruptions + ?8 \
                 WHERE id = ?1",
                params![
                    id,
                    status,
                    result,
                    error,
                    finished,
                    done,
                    total,
                    interrupted
                ],
            )
        })
        .map(|_| ())
    }

    /// A queued job is cancelled before it ran. Returns false if it was no longer queued.
    pub fn cancel_queued(&self, id: &str) -> Result<bool> {
        self.with(|c| {
            c.execute(
                "UPDATE jobs SET status = 'cancelled', finished_at = ?2 \
                 WHERE id = ?1 AND status IN ('queued', 'interrupted')",
                params![id, now()],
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
        self.with(|c| {
            let failed = c.execute(
                "UPDATE jobs SET status = 'failed', error = ?1, finished_at = ?2, \
                 interruptions = interruptions + 1, crashes = crashes + 1 \
                 WHERE status = 'running' AND crashes >= 1",
                params![crashed_twice, now()],
            )?;
            c.execute(
                "UPDATE jobs SET status = 'interrupted', interruptions = interruptions + 1, \
                 crashes = crashes + 1 WHERE status = 'running'",
                [],
            )?;
            let pending = c
                .prepare(
                    "SELECT id FROM jobs WHERE status IN ('queued', 'interrupted') ORDER BY seq",
                )?
                .query_map([], |r| r.get(0))?
                .collect::<rusqlite::Result<_>>()?;
            Ok((pending, failed))
        })
    }

    /// Number of jobs in each status.
    pub fn job_counts(&self) -> Result<Vec<(String, u64)>> {
        self.with(|c| {
            c.prepare("SELECT status, COUNT(*) FROM jobs GROUP BY status")?
                .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?
                .collect()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let dir = tempfile::tempdir().unwrap();
        {
            let store = Store::open(dir.path()).unwrap();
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
        let store = Store::open(dir.path()).unwrap();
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

    /// A job that crashes the process runs again after the first crash, and is stored failed
    /// after the second instead of running a third time; a graceful interruption between
    /// them does not count as a crash.
    #[test]
    fn a_job_running_at_two_crashes_is_failed_not_run_a_third_time() {
        let dir = tempfile::tempdir().unwrap();
        let crash_and_reopen = |id: &str| {
            let store = Store::open(dir.path()).unwrap();
            store.mark_running(id).unwrap();
            drop(store);
            Store::open(dir.path())
                .unwrap()
                .recover("{\"title\":\"crashed twice\"}")
                .unwrap()
        };
        Store::open(dir.path())
            .unwrap()
            .insert_job(&job("a"))
            .unwrap();
        assert_eq!(crash_and_reopen("a"), (vec!["a".to_string()], 0));
        {
            let store = Store::open(dir.path()).unwrap();
            store.mark_running("a").unwrap();
            store.finish_job("a", &JobEnd::Interrupted, 1, 4).unwrap();
            assert_eq!(store.recover("{}").unwrap(), (vec!["a".to_string()], 0));
        }
        assert_eq!(crash_and_reopen("a"), (vec![], 1));
        let store = Store::open(dir.path()).unwrap();
        let a = store.job("a").unwrap().unwrap();
        assert_eq!(
            (a.status.as_str(), a.attempts, a.interruptions),
            ("failed", 3, 3)
        );
        assert_eq!(a.error.as_deref(), Some("{\"title\":\"crashed twice\"}"));
        assert!(a.finished_at.is_some());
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
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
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

    /// Pages of a tenant's jobs, newest first, cover each of its jobs once and none of
    /// another tenant's; uploads page oldest first.
    #[test]
    fn pages_walk_a_tenants_rows_once_each() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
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

    /// Retention deletes the jobs that ended before the cutoff and keeps those still to run.
    #[test]
    fn retention_deletes_only_jobs_that_ended_before_the_cutoff() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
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
