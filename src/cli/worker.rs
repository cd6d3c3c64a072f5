//! `holdfast worker`: a stateless process that claims chunks of the jobs in a shared store,
//! runs them with every core and stores their parts, until SIGTERM or Ctrl-C (a chunk it
//! holds then is put back for another worker).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::jobs::Limits;
use crate::jobs::catalog::Catalog;
use crate::jobs::worker::{WorkerConfig, run_worker, termination};
use crate::store::{Store, StoreLocation, redacted};

use super::serve::{LogFormat, init_logging};

/// Arguments of `holdfast worker`.
#[derive(Debug, clap::Args)]
pub struct WorkerArgs {
    /// The shared store: a PostgreSQL connection string, `postgres://user:password@host:port/db`
    /// (as the server's `--store`).
    #[arg(long, env = "HOLDFAST_STORE", hide_env_values = true)]
    pub store: String,
    /// The upload directory the server writes (the same directory, mounted on every node).
    #[arg(long, default_value = "holdfast-data")]
    pub data_dir: PathBuf,
    /// Directory with the built-in `hands/` and `objects/` (as the server's).
    #[arg(long)]
    pub fixtures_dir: Option<PathBuf>,
    /// The name this worker claims chunks under (default: host name and process id).
    #[arg(long)]
    pub name: Option<String>,
    /// Chunks run at once, sharing the cores: the last chains of one chunk leave cores idle
    /// that the other's fill (one at a time took 1.10–1.29 times a single process's wall
    /// time on 2 cores; two, 1.05). Each claims as `<name>/<k>`.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..=64))]
    pub chunks_at_once: u64,
    /// How long a claimed chunk stays this worker's without a heartbeat (s): a killed
    /// worker's chunk is claimed again this long after it died.
    #[arg(long, default_value_t = crate::jobs::worker::DEFAULT_LEASE_S)]
    pub lease_seconds: f64,
    /// Most grasps a job may synthesize or validate (as the server's limit).
    #[arg(long, default_value_t = Limits::default().max_grasps_per_job)]
    pub max_grasps_per_job: usize,
    /// Most steps of each descent per chain (as the server's limit).
    #[arg(long, default_value_t = Limits::default().max_sampler_steps)]
    pub max_sampler_steps: usize,
    /// Longest run of one job (s, as the server's limit).
    #[arg(long, default_value_t = Limits::default().max_job_seconds)]
    pub max_job_seconds: usize,
    /// Log line format.
    #[arg(long, value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
}

/// Runs the worker until SIGTERM or Ctrl-C.
pub fn worker(args: &WorkerArgs) -> Result<()> {
    init_logging(args.log_format);
    let location = StoreLocation::parse(&args.store)?;
    if !matches!(location, StoreLocation::Postgres(_)) {
        return Err(HoldfastError::new(
            ErrorKind::InvalidArgument,
            "--store: a worker needs the shared store, postgres://…; with the SQLite store \
             the server runs its jobs itself",
        ));
    }
    if !(args.lease_seconds.is_finite() && (1.0..=3600.0).contains(&args.lease_seconds)) {
        return Err(HoldfastError::new(
            ErrorKind::InvalidArgument,
            format!(
                "--lease-seconds {} must be between 1 and 3600",
                args.lease_seconds
            ),
        ));
    }
    let store = Arc::new(Store::open_at(&location, &args.data_dir)?);
    let catalog = Catalog::new(
        Arc::clone(&store),
        &args
            .fixtures_dir
            .clone()
            .unwrap_or_else(super::default_fixtures_dir),
    );
    let name = args.name.clone().unwrap_or_else(default_name);
    let config = WorkerConfig::new(
        name.clone(),
        args.lease_seconds,
        Limits {
            max_grasps_per_job: args.max_grasps_per_job,
            max_sampler_steps: args.max_sampler_steps,
            max_job_seconds: args.max_job_seconds,
            ..Limits::default()
        },
    );
    let stop = Arc::new(AtomicBool::new(false));
    let signal_stop = Arc::clone(&stop);
    std::thread::Builder::new()
        .name("holdfast-signals".into())
        .spawn(move || {
            let runtime = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build();
            if let Ok(runtime) = runtime {
                runtime.block_on(termination());
                signal_stop.store(true, Ordering::Relaxed);
            }
        })
        .map_err(|e| HoldfastError::new(ErrorKind::Io, format!("cannot start a thread: {e}")))?;
    tracing::info!(worker = %name, store = %redacted(&args.store), "worker started");
    // A line on stdout that scripts wait for, as `serve` prints its address.
    println!("holdfast worker {name} claiming chunks");
    let stored = std::thread::scope(|scope| {
        let loops: Vec<_> = (0..args.chunks_at_once)
            .map(|k| {
                let config = WorkerConfig {
                    name: format!("{name}/{k}"),
                    ..config.clone()
                };
                let (store, catalog, stop) = (&store, &catalog, &stop);
                scope.spawn(move || {
                    let run = run_worker(store, catalog, &config, stop);
                    if run.is_err() {
                        // A loop that cannot reach the store stops the others too.
                        stop.store(true, Ordering::Relaxed);
                    }
                    run
                })
            })
            .collect();
        let mut stored = 0;
        let mut failure = None;
        for handle in loops {
            match handle.join() {
                Ok(Ok(n)) => stored += n,
                Ok(Err(e)) => failure = Some(e),
                Err(_) => {
                    stop.store(true, Ordering::Relaxed);
                    failure = Some(HoldfastError::new(ErrorKind::Io, "a chunk loop panicked"));
                }
            }
        }
        failure.map_or(Ok(stored), Err)
    })?;
    tracing::info!(worker = %name, chunks = stored, "worker stopped");
    Ok(())
}

/// `<host>-<pid>`: unique among the workers of a store while the process lives.
fn default_name() -> String {
    let host = std::fs::read_to_string("/etc/hostname")
        .ok()
        .map(|h| h.trim().to_owned())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "worker".to_owned());
    format!("{host}-{}", std::process::id())
}
