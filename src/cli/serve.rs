//! `serve`, `openapi` and `healthcheck`: run the HTTP service, write its OpenAPI document,
//! probe a running service (the Docker HEALTHCHECK, since the slim image has no curl).

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::path::PathBuf;
use std::time::Duration;

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::service::auth::{Access, Tokens};
use crate::service::{Limits, ServiceConfig};
use crate::store::StoreLocation;

/// Log line format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object per line.
    Json,
}

/// Arguments of `holdfast serve`.
#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on (port 0: a free port; the bound address is printed on stdout).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Directory of the uploaded files and, with the SQLite store, its database (created if
    /// missing). Nodes that share a PostgreSQL store must mount the same directory.
    #[arg(long, default_value = "holdfast-data")]
    pub data_dir: PathBuf,
    /// Where the jobs and the uploads' rows live: `sqlite` (the file `holdfast.sqlite3` in
    /// the data dir) or a PostgreSQL connection string, `postgres://user:password@host:port/db`
    /// (the schema is created and migrated at start).
    #[arg(
        long,
        default_value = "sqlite",
        env = "HOLDFAST_STORE",
        hide_env_values = true
    )]
    pub store: String,
    /// Directory with the built-in `hands/` and `objects/` (default: the crate's fixtures when
    /// present, else `fixtures` next to the binary, else `../share/holdfast/fixtures`).
    #[arg(long)]
    pub fixtures_dir: Option<PathBuf>,
    /// Log line format.
    #[arg(long, value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
    /// With the SQLite store: jobs run at once (each spreads over every core). With a
    /// PostgreSQL store: chunk workers this server runs itself beside any `holdfast worker`
    /// (0: none, it only coordinates).
    #[arg(long, default_value_t = 1)]
    pub job_workers: usize,
    /// Quality requests computed at once (default: the number of cores).
    #[arg(long)]
    pub quality_concurrency: Option<usize>,
    /// Largest request body (bytes).
    #[arg(long, default_value_t = Limits::default().max_body_bytes)]
    pub max_body_bytes: usize,
    /// Most triangles in an uploaded mesh.
    #[arg(long, default_value_t = Limits::default().max_triangles)]
    pub max_triangles: usize,
    /// Most grasps one job synthesizes or validates.
    #[arg(long, default_value_t = Limits::default().max_grasps_per_job)]
    pub max_grasps_per_job: usize,
    /// Most steps of each descent per chain (annealing, both refinements).
    #[arg(long, default_value_t = Limits::default().max_sampler_steps)]
    pub max_sampler_steps: usize,
    /// Most jobs waiting to run.
    #[arg(long, default_value_t = Limits::default().max_queued_jobs)]
    pub max_queued_jobs: usize,
    /// Most contacts in a quality request.
    #[arg(long, default_value_t = Limits::default().max_quality_contacts)]
    pub max_quality_contacts: usize,
    /// Most job event streams (server-sent events) open at once.
    #[arg(long, default_value_t = Limits::default().max_event_streams)]
    pub max_event_streams: usize,
    /// Most connections open at once (more wait to be accepted; keep below the process's
    /// open-file limit).
    #[arg(long, default_value_t = Limits::default().max_connections)]
    pub max_connections: usize,
    /// Seconds without traffic after which a connection is closed.
    #[arg(long, default_value_t = Limits::default().idle_timeout_s)]
    pub idle_timeout_s: usize,
    /// Largest JSON body (jobs, quality requests), bytes.
    #[arg(long, default_value_t = Limits::default().max_json_bytes)]
    pub max_json_bytes: usize,
    /// Seconds a request's headers may take to arrive.
    #[arg(long, default_value_t = Limits::default().header_timeout_s)]
    pub header_timeout_s: usize,
    /// Seconds a request may take until its response starts (408 after).
    #[arg(long, default_value_t = Limits::default().request_timeout_s)]
    pub request_timeout_s: usize,
    /// Seconds one run of a job may take (the default and the cap of a request's
    /// `deadline_s`).
    #[arg(long, default_value_t = Limits::default().max_job_seconds)]
    pub max_job_seconds: usize,
    /// Bearer tokens: a file of lines 'TENANT SHA256HEX' (the token's SHA-256, e.g. from
    /// `printf %s TOKEN | sha256sum`). Every route but /healthz and /readyz then needs
    /// 'Authorization: Bearer TOKEN', and each tenant sees only its own uploads and jobs.
    #[arg(long, env = "HOLDFAST_AUTH_TOKENS")]
    pub auth_tokens: Option<PathBuf>,
    /// Without --auth-tokens, serve a non-loopback address anyway: anyone who reaches it
    /// can use the service, as one tenant.
    #[arg(
        long,
        env = "HOLDFAST_INSECURE_NO_AUTH",
        conflicts_with = "auth_tokens"
    )]
    pub insecure_no_auth: bool,
    /// An origin (e.g. https://lab.example) whose web pages may call the service; repeat
    /// for several. Without it no CORS headers are sent.
    #[arg(long = "cors-origin", value_name = "ORIGIN")]
    pub cors_origins: Vec<String>,
    /// Delete jobs (and their results) that ended longer ago than this, e.g. 30d or 12h
    /// (default: keep them).
    #[arg(long, value_parser = humantime::parse_duration)]
    pub job_retention: Option<Duration>,
    /// Run jobs on this process's threads instead of one child process per job (an abort
    /// inside a job then ends the server).
    #[arg(long)]
    pub jobs_in_process: bool,
    /// Address-space limit of each job's process (MiB; 0: none): an allocation beyond it ends
    /// that job, not the machine.
    #[arg(long, default_value_t = 8192)]
    pub max_job_memory_mb: u64,
}

/// Logs to stderr at `RUST_LOG`'s level (info by default), in `format`.
pub fn init_logging(format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    // A second initialisation (tests calling in-process) keeps the first subscriber.
    let _ = match format {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => builder.json().flatten_event(true).try_init(),
    };
}

/// Runs the service until SIGTERM or Ctrl-C.
pub fn serve(args: &ServeArgs) -> Result<()> {
    init_logging(args.log_format);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let config = ServiceConfig {
        addr: args.addr,
        data_dir: args.data_dir.clone(),
        store: StoreLocation::parse(&args.store)?,
        fixtures_dir: args
            .fixtures_dir
            .clone()
            .unwrap_or_else(super::default_fixtures_dir),
        job_workers: args.job_workers,
        quality_concurrency: args.quality_concurrency.unwrap_or(cores),
        limits: Limits {
            max_body_bytes: args.max_body_bytes,
            max_triangles: args.max_triangles,
            max_grasps_per_job: args.max_grasps_per_job,
            max_sampler_steps: args.max_sampler_steps,
            max_queued_jobs: args.max_queued_jobs,
            max_quality_contacts: args.max_quality_contacts,
            max_event_streams: args.max_event_streams,
            max_connections: args.max_connections,
            idle_timeout_s: args.idle_timeout_s,
            max_json_bytes: args.max_json_bytes,
            header_timeout_s: args.header_timeout_s,
            request_timeout_s: args.request_timeout_s,
            max_job_seconds: args.max_job_seconds,
        },
        access: match (&args.auth_tokens, args.insecure_no_auth) {
            (Some(file), _) => Access::Tokens(Tokens::load(file)?),
            (None, true) => Access::Open,
            (None, false) => Access::Loopback,
        },
        cors_origins: args.cors_origins.clone(),
        job_retention: args.job_retention,
        job_program: if args.jobs_in_process {
            None
        } else {
            Some(std::env::current_exe().map_err(|e| {
                HoldfastError::new(
                    ErrorKind::Io,
                    format!("cannot find this program to run jobs with: {e}"),
                )
            })?)
        },
        max_job_memory_bytes: (args.max_job_memory_mb > 0).then_some(args.max_job_memory_mb << 20),
    };
    crate::service::serve(&config)
}

/// Writes the OpenAPI document to `out`, or prints it.
pub fn openapi(out: Option<&std::path::Path>) -> Result<()> {
    let text = crate::service::openapi_json();
    match out {
        Some(path) => std::fs::write(path, text).map_err(|e| HoldfastError::io(path, &e)),
        None => {
            print!("{text}");
            Ok(())
        }
    }
}

/// `GET /healthz` on `addr` with a plain HTTP/1.1 request; Ok when it answers 200 in `timeout`.
pub fn healthcheck(addr: &str, timeout: Duration) -> Result<()> {
    let fail = |m: String| HoldfastError::new(ErrorKind::Io, format!("healthcheck {addr}: {m}"));
    let target = addr
        .to_socket_addrs()
        .map_err(|e| fail(e.to_string()))?
        .next()
        .ok_or_else(|| fail("no address".into()))?;
    let mut stream =
        TcpStream::connect_timeout(&target, timeout).map_err(|e| fail(e.to_string()))?;
    stream
        .set_read_timeout(Some(timeout))
        .and_then(|()| stream.set_write_timeout(Some(timeout)))
        .map_err(|e| fail(e.to_string()))?;
    write!(
        stream,
        "GET /healthz HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .map_err(|e| fail(e.to_string()))?;
    let mut response = String::new();
    stream
        .read_to_string(&mut response)
        .map_err(|e| fail(e.to_string()))?;
    let status_line = response.lines().next().unwrap_or("");
    if status_line.split_whitespace().nth(1) == Some("200") {
        Ok(())
    } else {
        Err(fail(format!("answered '{status_line}'")))
    }
}
