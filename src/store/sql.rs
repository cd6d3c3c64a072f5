//! The two databases the store runs on, behind one small interface: statements written once
//! with `$1`, `$2`, … placeholders and values of four kinds ([`Value`]), executed on SQLite
//! (embedded, one file in the data dir) or PostgreSQL (shared by every node), each with its
//! schema and migrations.
//!
//! PostgreSQL is reached through the `postgres` crate, the blocking client over
//! `tokio-postgres`: the store's callers are blocking already (the HTTP layer runs them off
//! the async runtime, the job queue on its own threads), so an async interface would only
//! move the blocking elsewhere.

use std::sync::Mutex;

use postgres::types::{ToSql, Type};
use rusqlite::types::ValueRef;

use crate::error::{ErrorKind, HoldfastError, Result};

/// A statement's parameter or a column's value. Each kind carries its own null, so that a
/// null parameter still has the column's type (PostgreSQL checks it).
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// An integer (booleans as 0 and 1).
    Int(Option<i64>),
    /// A float.
    Real(Option<f64>),
    /// Text.
    Text(Option<String>),
}

impl Value {
    /// Text, or an error naming `column`.
    pub fn text(&self, column: &str) -> Result<String> {
        self.optional_text(column)?.ok_or_else(|| null_in(column))
    }

    /// Text or null.
    pub fn optional_text(&self, column: &str) -> Result<Option<String>> {
        match self {
            Value::Text(t) => Ok(t.clone()),
            Value::Int(None) | Value::Real(None) => Ok(None),
            other => Err(wrong_kind(column, other)),
        }
    }

    /// An integer, or an error naming `column`.
    pub fn int(&self, column: &str) -> Result<i64> {
        match self {
            Value::Int(Some(i)) => Ok(*i),
            Value::Int(None) | Value::Text(None) | Value::Real(None) => Err(null_in(column)),
            other => Err(wrong_kind(column, other)),
        }
    }

    /// A float (an integer widens), or an error naming `column`.
    pub fn real(&self, column: &str) -> Result<f64> {
        self.optional_real(column)?.ok_or_else(|| null_in(column))
    }

    /// A float or null.
    pub fn optional_real(&self, column: &str) -> Result<Option<f64>> {
        match self {
            Value::Real(r) => Ok(*r),
            Value::Int(i) => Ok(i.map(|i| i as f64)),
            Value::Text(None) => Ok(None),
            other => Err(wrong_kind(column, other)),
        }
    }
}

impl From<&str> for Value {
    fn from(v: &str) -> Self {
        Value::Text(Some(v.to_owned()))
    }
}

impl From<&String> for Value {
    fn from(v: &String) -> Self {
        Value::Text(Some(v.clone()))
    }
}

impl From<Option<&str>> for Value {
    fn from(v: Option<&str>) -> Self {
        Value::Text(v.map(str::to_owned))
    }
}

impl From<&Option<String>> for Value {
    fn from(v: &Option<String>) -> Self {
        Value::Text(v.clone())
    }
}

impl From<f64> for Value {
    fn from(v: f64) -> Self {
        Value::Real(Some(v))
    }
}

impl From<Option<f64>> for Value {
    fn from(v: Option<f64>) -> Self {
        Value::Real(v)
    }
}

impl From<i64> for Value {
    fn from(v: i64) -> Self {
        Value::Int(Some(v))
    }
}

impl From<u64> for Value {
    fn from(v: u64) -> Self {
        Value::Int(Some(i64::try_from(v).unwrap_or(i64::MAX)))
    }
}

impl From<u32> for Value {
    fn from(v: u32) -> Self {
        Value::Int(Some(i64::from(v)))
    }
}

impl From<bool> for Value {
    fn from(v: bool) -> Self {
        Value::Int(Some(i64::from(v)))
    }
}

fn null_in(column: &str) -> HoldfastError {
    HoldfastError::new(
        ErrorKind::Io,
        format!("database: column {column} is null where a value is required"),
    )
}

fn wrong_kind(column: &str, value: &Value) -> HoldfastError {
    HoldfastError::new(
        ErrorKind::Io,
        format!("database: column {column} holds {value:?}, not the kind the store reads"),
    )
}

fn sqlite_error(e: rusqlite::Error) -> HoldfastError {
    HoldfastError::new(ErrorKind::Io, format!("database: {e}"))
}

fn postgres_error(e: postgres::Error) -> HoldfastError {
    HoldfastError::new(ErrorKind::Io, format!("database (PostgreSQL): {e}"))
}

/// Where statements run: a connection, or a transaction on one.
pub trait Session {
    /// Runs `sql` with `params`; the number of rows it changed.
    fn execute(&mut self, sql: &str, params: &[Value]) -> Result<u64>;
    /// Runs the query `sql` with `params`; its rows, each a list of column values.
    fn query(&mut self, sql: &str, params: &[Value]) -> Result<Vec<Vec<Value>>>;
}

/// `sql` with each `$n` placeholder written `?n`, as SQLite numbers them (the store's
/// statements have no `$` elsewhere).
fn sqlite_placeholders(sql: &str) -> String {
    sql.replace('$', "?")
}

fn sqlite_params(params: &[Value]) -> Vec<rusqlite::types::Value> {
    use rusqlite::types::Value as V;
    params
        .iter()
        .map(|p| match p {
            Value::Int(Some(i)) => V::Integer(*i),
            Value::Real(Some(r)) => V::Real(*r),
            Value::Text(Some(t)) => V::Text(t.clone()),
            Value::Int(None) | Value::Real(None) | Value::Text(None) => V::Null,
        })
        .collect()
}

struct SqliteSession<'a>(&'a rusqlite::Connection);

impl Session for SqliteSession<'_> {
    fn execute(&mut self, sql: &str, params: &[Value]) -> Result<u64> {
        let params = sqlite_params(params);
        self.0
            .execute(
                &sqlite_placeholders(sql),
                rusqlite::params_from_iter(params.iter()),
            )
            .map(|n| n as u64)
            .map_err(sqlite_error)
    }

    fn query(&mut self, sql: &str, params: &[Value]) -> Result<Vec<Vec<Value>>> {
        let params = sqlite_params(params);
        let mut statement = self
            .0
            .prepare(&sqlite_placeholders(sql))
            .map_err(sqlite_error)?;
        let columns = statement.column_count();
        let rows = statement
            .query_map(rusqlite::params_from_iter(params.iter()), |row| {
                (0..columns)
                    .map(|i| {
                        Ok(match row.get_ref(i)? {
                            ValueRef::Null => Value::Text(None),
                            ValueRef::Integer(i) => Value::Int(Some(i)),
                            ValueRef::Real(r) => Value::Real(Some(r)),
                            ValueRef::Text(t) | ValueRef::Blob(t) => {
                                Value::Text(Some(String::from_utf8_lossy(t).into_owned()))
                            }
                        })
                    })
                    .collect::<rusqlite::Result<Vec<Value>>>()
            })
            .map_err(sqlite_error)?;
        rows.collect::<rusqlite::Result<Vec<_>>>()
            .map_err(sqlite_error)
    }
}

fn postgres_params(params: &[Value]) -> Vec<Box<dyn ToSql + Sync>> {
    params
        .iter()
        .map(|p| -> Box<dyn ToSql + Sync> {
            match p {
                Value::Int(i) => Box::new(*i),
                Value::Real(r) => Box::new(*r),
                Value::Text(t) => Box::new(t.clone()),
            }
        })
        .collect()
}

fn postgres_value(row: &postgres::Row, i: usize) -> Result<Value> {
    let column = &row.columns()[i];
    let get_error = |e: postgres::Error| postgres_error(e);
    Ok(match *column.type_() {
        Type::INT8 => Value::Int(row.try_get::<_, Option<i64>>(i).map_err(get_error)?),
        Type::INT4 => Value::Int(
            row.try_get::<_, Option<i32>>(i)
                .map_err(get_error)?
                .map(i64::from),
        ),
        Type::FLOAT8 => Value::Real(row.try_get::<_, Option<f64>>(i).map_err(get_error)?),
        Type::BOOL => Value::Int(
            row.try_get::<_, Option<bool>>(i)
                .map_err(get_error)?
                .map(i64::from),
        ),
        Type::TEXT | Type::VARCHAR => {
            Value::Text(row.try_get::<_, Option<String>>(i).map_err(get_error)?)
        }
        ref other => {
            return Err(HoldfastError::new(
                ErrorKind::Io,
                format!(
                    "database (PostgreSQL): column {} has type {other}, which the store does \
                     not read",
                    column.name()
                ),
            ));
        }
    })
}

struct PostgresSession<'a, C: postgres::GenericClient>(&'a mut C);

impl<C: postgres::GenericClient> Session for PostgresSession<'_, C> {
    fn execute(&mut self, sql: &str, params: &[Value]) -> Result<u64> {
        let boxed = postgres_params(params);
        let refs: Vec<&(dyn ToSql + Sync)> = boxed.iter().map(|b| b.as_ref()).collect();
        self.0.execute(sql, &refs).map_err(postgres_error)
    }

    fn query(&mut self, sql: &str, params: &[Value]) -> Result<Vec<Vec<Value>>> {
        let boxed = postgres_params(params);
        let refs: Vec<&(dyn ToSql + Sync)> = boxed.iter().map(|b| b.as_ref()).collect();
        let rows = self.0.query(sql, &refs).map_err(postgres_error)?;
        rows.iter()
            .map(|row| (0..row.len()).map(|i| postgres_value(row, i)).collect())
            .collect()
    }
}

/// An open database.
pub enum Database {
    /// The embedded SQLite file.
    Sqlite(Mutex<rusqlite::Connection>),
    /// A PostgreSQL server.
    Postgres(Box<Postgres>),
}

/// A PostgreSQL connection and how to open it again when the server drops it (a restart, a
/// failover, an administrator's `pg_terminate_backend`).
pub struct Postgres {
    client: Mutex<postgres::Client>,
    /// The connection string (never printed: it may hold a password).
    url: String,
}

impl Postgres {
    /// Runs `f` on the connection, first opening a new one if the server closed the last.
    fn on_client<T>(&self, f: impl FnOnce(&mut postgres::Client) -> Result<T>) -> Result<T> {
        let mut client = self.client.lock().unwrap_or_else(|p| p.into_inner());
        if client.is_closed() {
            tracing::warn!(store = %redacted(&self.url), "the PostgreSQL connection closed; reconnecting");
            *client = connect(&self.url)?;
        }
        f(&mut client)
    }
}

fn connect(url: &str) -> Result<postgres::Client> {
    postgres::Client::connect(url, postgres::NoTls).map_err(|e| {
        HoldfastError::new(
            ErrorKind::Io,
            format!(
                "database (PostgreSQL): cannot connect to {}: {e}",
                redacted(url)
            ),
        )
    })
}

impl std::fmt::Debug for Database {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Database::Sqlite(_) => "Database::Sqlite",
            Database::Postgres(_) => "Database::Postgres",
        })
    }
}

impl Database {
    /// Opens (creating if needed) the SQLite database at `path` with its schema.
    pub fn open_sqlite(path: &std::path::Path) -> Result<Database> {
        let conn = rusqlite::Connection::open(path).map_err(|e| sqlite_error(e).in_file(path))?;
        conn.execute_batch(
            "PRAGMA journal_mode = WAL; PRAGMA synchronous = FULL; PRAGMA busy_timeout = 5000;",
        )
        .map_err(sqlite_error)?;
        conn.execute_batch(SQLITE_SCHEMA).map_err(sqlite_error)?;
        // Stores made by earlier versions lack the columns added since.
        for (table, column, declaration) in [
            ("jobs", "crashes", "INTEGER NOT NULL DEFAULT 0"),
            ("jobs", "tenant", "TEXT NOT NULL DEFAULT ''"),
            ("objects", "tenant", "TEXT NOT NULL DEFAULT ''"),
            ("hands", "tenant", "TEXT NOT NULL DEFAULT ''"),
            ("hands", "allow_unsupported", "INTEGER NOT NULL DEFAULT 0"),
        ] {
            add_missing_column(&conn, table, column, declaration).map_err(sqlite_error)?;
        }
        conn.execute_batch(SQLITE_INDEXES).map_err(sqlite_error)?;
        conn.execute_batch(SQLITE_CHUNKS).map_err(sqlite_error)?;
        for (column, declaration) in [
            ("progress", "INTEGER NOT NULL DEFAULT 0"),
            ("error", "TEXT"),
            ("spec", "TEXT"),
        ] {
            add_missing_column(&conn, "chunks", column, declaration).map_err(sqlite_error)?;
        }
        Ok(Database::Sqlite(Mutex::new(conn)))
    }

    /// Connects to the PostgreSQL server of `url` (`postgres://user:password@host:port/db`)
    /// and brings its schema to the current version ([`POSTGRES_MIGRATIONS`]), one node at a
    /// time (an advisory lock), so that nodes starting together migrate once.
    pub fn connect_postgres(url: &str) -> Result<Database> {
        off_runtime(|| Database::connect_postgres_here(url))
    }

    fn connect_postgres_here(url: &str) -> Result<Database> {
        let mut client = connect(url)?;
        migrate_postgres(&mut client)?;
        Ok(Database::Postgres(Box::new(Postgres {
            client: Mutex::new(client),
            url: url.to_owned(),
        })))
    }

    /// Runs `f` on the database, each statement committed on its own.
    pub fn with<T: Send>(&self, f: impl FnOnce(&mut dyn Session) -> Result<T> + Send) -> Result<T> {
        match self {
            Database::Sqlite(conn) => {
                let conn = conn.lock().unwrap_or_else(|p| p.into_inner());
                f(&mut SqliteSession(&conn))
            }
            Database::Postgres(pg) => {
                off_runtime(|| pg.on_client(|client| f(&mut PostgresSession(client))))
            }
        }
    }

    /// Runs `f` in one transaction, committed when it returns `Ok` (rolled back otherwise).
    pub fn transaction<T: Send>(
        &self,
        f: impl FnOnce(&mut dyn Session) -> Result<T> + Send,
    ) -> Result<T> {
        match self {
            Database::Sqlite(conn) => {
                let mut conn = conn.lock().unwrap_or_else(|p| p.into_inner());
                let tx = conn.transaction().map_err(sqlite_error)?;
                let out = f(&mut SqliteSession(&tx))?;
                tx.commit().map_err(sqlite_error)?;
                Ok(out)
            }
            Database::Postgres(pg) => off_runtime(|| {
                pg.on_client(|client| {
                    let mut tx = client.transaction().map_err(postgres_error)?;
                    let out = f(&mut PostgresSession(&mut tx))?;
                    tx.commit().map_err(postgres_error)?;
                    Ok(out)
                })
            }),
        }
    }
}

/// Runs `f` here, or on a thread of its own when this thread belongs to a tokio runtime:
/// the blocking PostgreSQL client drives its connection with a runtime of its own, which
/// tokio refuses to start inside another.
fn off_runtime<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    if tokio::runtime::Handle::try_current().is_err() {
        return f();
    }
    std::thread::scope(|scope| match scope.spawn(f).join() {
        Ok(out) => out,
        Err(panic) => std::panic::resume_unwind(panic),
    })
}

/// `url` without its password, for messages.
pub fn redacted(url: &str) -> String {
    match (url.find("://"), url.rfind('@')) {
        (Some(scheme), Some(at)) if at > scheme => {
            let credentials = &url[scheme + 3..at];
            match credentials.find(':') {
                Some(colon) => format!(
                    "{}{}:***{}",
                    &url[..scheme + 3],
                    &credentials[..colon],
                    &url[at..]
                ),
                None => url.to_owned(),
            }
        }
        _ => url.to_owned(),
    }
}

pub(super) const SQLITE_SCHEMA: &str = "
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

const SQLITE_INDEXES: &str = "CREATE INDEX IF NOT EXISTS jobs_by_tenant ON jobs (tenant, seq); \
     CREATE INDEX IF NOT EXISTS jobs_by_end ON jobs (finished_at);";

/// The chunks of jobs split for many workers ([`super::chunks`]), on SQLite.
const SQLITE_CHUNKS: &str = "
CREATE TABLE IF NOT EXISTS chunks (
    job TEXT NOT NULL,
    idx INTEGER NOT NULL,
    status TEXT NOT NULL,
    lease_owner TEXT,
    lease_until REAL,
    claims INTEGER NOT NULL DEFAULT 0,
    result TEXT,
    queued_at REAL NOT NULL,
    PRIMARY KEY (job, idx)
);
CREATE INDEX IF NOT EXISTS chunks_queued ON chunks (status, queued_at, job, idx);
CREATE INDEX IF NOT EXISTS chunks_leased ON chunks (status, lease_until);
";

/// Adds `column` to `table` unless it is there (a migration of a store from an earlier
/// version; SQLite has no `ADD COLUMN IF NOT EXISTS`).
fn add_missing_column(
    conn: &rusqlite::Connection,
    table: &str,
    column: &str,
    declaration: &str,
) -> rusqlite::Result<()> {
    let present = conn
        .prepare("SELECT 1 FROM pragma_table_info(?1) WHERE name = ?2")?
        .exists(rusqlite::params![table, column])?;
    if !present {
        conn.execute_batch(&format!(
            "ALTER TABLE {table} ADD COLUMN {column} {declaration}"
        ))?;
    }
    Ok(())
}

/// PostgreSQL's schema, one migration per version in order: a server at version n runs
/// those after n, each in the transaction that records it. Integers are `BIGINT` and times
/// `DOUBLE PRECISION` (Unix seconds), the kinds [`Value`] reads.
pub const POSTGRES_MIGRATIONS: &[&str] = &[
    "
CREATE TABLE objects (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    format TEXT NOT NULL,
    file TEXT NOT NULL,
    report TEXT NOT NULL,
    created_at DOUBLE PRECISION NOT NULL,
    tenant TEXT NOT NULL DEFAULT ''
);
CREATE TABLE hands (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    format TEXT NOT NULL,
    file TEXT NOT NULL,
    root_link TEXT,
    report TEXT NOT NULL,
    created_at DOUBLE PRECISION NOT NULL,
    tenant TEXT NOT NULL DEFAULT '',
    allow_unsupported BIGINT NOT NULL DEFAULT 0
);
CREATE TABLE jobs (
    seq BIGSERIAL PRIMARY KEY,
    id TEXT NOT NULL UNIQUE,
    kind TEXT NOT NULL,
    status TEXT NOT NULL,
    hand TEXT NOT NULL,
    object TEXT NOT NULL,
    request TEXT NOT NULL,
    progress_done BIGINT NOT NULL DEFAULT 0,
    progress_total BIGINT NOT NULL DEFAULT 0,
    attempts BIGINT NOT NULL DEFAULT 0,
    interruptions BIGINT NOT NULL DEFAULT 0,
    crashes BIGINT NOT NULL DEFAULT 0,
    created_at DOUBLE PRECISION NOT NULL,
    started_at DOUBLE PRECISION,
    finished_at DOUBLE PRECISION,
    error TEXT,
    result TEXT,
    tenant TEXT NOT NULL DEFAULT ''
);
CREATE INDEX jobs_by_status ON jobs (status);
CREATE INDEX jobs_by_tenant ON jobs (tenant, seq);
CREATE INDEX jobs_by_end ON jobs (finished_at);
",
    "
CREATE TABLE chunks (
    job TEXT NOT NULL,
    idx BIGINT NOT NULL,
    status TEXT NOT NULL,
    lease_owner TEXT,
    lease_until DOUBLE PRECISION,
    claims BIGINT NOT NULL DEFAULT 0,
    result TEXT,
    queued_at DOUBLE PRECISION NOT NULL,
    PRIMARY KEY (job, idx)
);
CREATE INDEX chunks_queued ON chunks (status, queued_at, job, idx);
CREATE INDEX chunks_leased ON chunks (status, lease_until);
",
    "
ALTER TABLE chunks ADD COLUMN progress BIGINT NOT NULL DEFAULT 0;
ALTER TABLE chunks ADD COLUMN error TEXT;
ALTER TABLE chunks ADD COLUMN spec TEXT;
",
];

/// Key of the advisory lock under which a node migrates (any constant the other users of
/// the database do not take).
const MIGRATION_LOCK: i64 = 0x686f_6c64_6661_7374; // "holdfast"

fn migrate_postgres(client: &mut postgres::Client) -> Result<()> {
    let mut tx = client.transaction().map_err(postgres_error)?;
    tx.execute("SELECT pg_advisory_xact_lock($1)", &[&MIGRATION_LOCK])
        .map_err(postgres_error)?;
    tx.batch_execute(
        "CREATE TABLE IF NOT EXISTS holdfast_schema (version BIGINT NOT NULL, \
         applied_at DOUBLE PRECISION NOT NULL)",
    )
    .map_err(postgres_error)?;
    let current: i64 = tx
        .query_one("SELECT COALESCE(MAX(version), 0) FROM holdfast_schema", &[])
        .map_err(postgres_error)?
        .get(0);
    let known = POSTGRES_MIGRATIONS.len() as i64;
    if current > known {
        return Err(HoldfastError::new(
            ErrorKind::Io,
            format!(
                "database (PostgreSQL): its schema is at version {current}, newer than this \
                 binary's {known}; upgrade holdfast"
            ),
        ));
    }
    for (index, migration) in POSTGRES_MIGRATIONS
        .iter()
        .enumerate()
        .skip(current as usize)
    {
        tx.batch_execute(migration).map_err(postgres_error)?;
        tx.execute(
            "INSERT INTO holdfast_schema (version, applied_at) VALUES ($1, $2)",
            &[&(index as i64 + 1), &super::now()],
        )
        .map_err(postgres_error)?;
    }
    tx.commit().map_err(postgres_error)
}
