//! The HTTP service (`holdfast serve`): objects and hands uploaded or built in, background
//! synthesis and validation jobs with progress, synchronous quality metrics, health, metrics
//! and the OpenAPI document. Routes live one file per resource in [`routes`]; the job queue
//! ([`queue`]) and the store ([`store`]) know nothing of HTTP; what the CLI and the service
//! share (parameters, runs and result documents) is [`crate::jobs`].
//!
//! CPU work never runs on the async runtime: jobs run on the queue's worker threads, quality
//! requests and store calls on the blocking pool behind a semaphore, so `/healthz` answers
//! while the machine is busy.

pub mod auth;
pub mod connections;
pub mod isolation;
pub mod metrics;
pub mod problem;
pub mod queue;
pub mod report;
pub mod routes;
pub mod work;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::{DefaultBodyLimit, MatchedPath, Request, State};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use tokio::sync::Semaphore;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::trace::TraceLayer;
use utoipa::OpenApi;

use crate::error::{ErrorKind, HoldfastError, Result};

use self::auth::Access;
use self::metrics::Metrics;
use self::problem::{ApiResult, Problem};
use self::queue::JobQueue;
use self::work::Runner;
use crate::jobs::catalog::Catalog;
use crate::store::{Store, StoreLocation};

/// Request header carrying the request id (set when the client sends none, echoed back).
pub const REQUEST_ID_HEADER: &str = "x-request-id";

pub use crate::jobs::Limits;

/// Everything `holdfast serve` is configured with.
#[derive(Debug, Clone)]
pub struct ServiceConfig {
    /// Address to listen on (port 0: any free port; the bound address is printed).
    pub addr: SocketAddr,
    /// Directory of the uploaded files (and of the SQLite database when `store` is SQLite).
    pub data_dir: PathBuf,
    /// Where the store's rows live: the SQLite file in `data_dir`, or a PostgreSQL server.
    pub store: StoreLocation,
    /// Directory holding `hands/` and `objects/` built-ins.
    pub fixtures_dir: PathBuf,
    /// With a SQLite store: jobs run at once (each uses every core through rayon). With a
    /// PostgreSQL store: chunk workers this server runs itself beside any `holdfast worker`
    /// (0: none; it then only coordinates).
    pub job_workers: usize,
    /// Quality requests computed at once.
    pub quality_concurrency: usize,
    /// Request limits.
    pub limits: Limits,
    /// Who may use the service (tokens, loopback only, or open).
    pub access: Access,
    /// Origins whose web pages may call the service (CORS); none: no CORS headers.
    pub cors_origins: Vec<String>,
    /// Jobs that ended longer ago than this are deleted with their results (`None`: kept).
    pub job_retention: Option<Duration>,
    /// Run each job in a child process started from this binary (`None`: on the worker
    /// threads of this process).
    pub job_program: Option<PathBuf>,
    /// Address-space limit of a job's process (bytes; `None`: unlimited).
    pub max_job_memory_bytes: Option<u64>,
}

/// Shared state of the handlers.
pub struct AppState {
    /// Objects and hands.
    pub catalog: Arc<Catalog>,
    /// The job queue.
    pub queue: JobQueue,
    /// Metrics.
    pub metrics: Arc<Metrics>,
    /// Limits.
    pub limits: Limits,
    /// Who may use the service.
    pub access: Access,
    /// Permits for synchronous CPU work (quality), each held by the work itself.
    pub cpu_permits: Arc<Semaphore>,
    /// Set once shutdown begins: `/readyz` fails, event streams end.
    pub stopping: AtomicBool,
    /// Job event streams open now.
    pub event_streams: Arc<std::sync::atomic::AtomicUsize>,
    /// Wakes event streams when shutdown begins.
    pub stop_signal: tokio::sync::watch::Sender<bool>,
    /// This server's own chunk workers (with a shared store).
    pub chunk_workers: ChunkWorkers,
}

/// Jobs a server with a shared store coordinates at once: each is a thread that mostly
/// waits on its chunks, so many cost little.
pub const COORDINATED_JOBS: usize = 16;

/// The chunk workers a server with a shared store runs in threads of its own.
#[derive(Debug, Default)]
pub struct ChunkWorkers {
    stop: Arc<AtomicBool>,
    handles: std::sync::Mutex<Vec<std::thread::JoinHandle<()>>>,
}

impl ChunkWorkers {
    /// Starts `config.job_workers` worker loops on `catalog`'s store.
    fn start(catalog: &Arc<Catalog>, config: &ServiceConfig) -> Result<ChunkWorkers> {
        let workers = ChunkWorkers::default();
        let host = std::process::id();
        for index in 0..config.job_workers {
            let catalog = Arc::clone(catalog);
            let stop = Arc::clone(&workers.stop);
            let worker = crate::jobs::worker::WorkerConfig::new(
                format!("serve-{host}-{index}"),
                crate::jobs::worker::DEFAULT_LEASE_S,
                config.limits.clone(),
            );
            let handle = std::thread::Builder::new()
                .name(format!("holdfast-chunks-{index}"))
                .spawn(move || {
                    if let Err(e) =
                        crate::jobs::worker::run_worker(catalog.store(), &catalog, &worker, &stop)
                    {
                        tracing::error!(error = %e.message, "a chunk worker stopped");
                    }
                })
                .map_err(|e| {
                    HoldfastError::new(ErrorKind::Io, format!("cannot start a worker: {e}"))
                })?;
            workers
                .handles
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .push(handle);
        }
        Ok(workers)
    }

    /// Stops the loops (a chunk running is put back for another worker) and waits for them.
    pub fn shutdown(&self) {
        self.stop.store(true, Ordering::Relaxed);
        let handles = std::mem::take(&mut *self.handles.lock().unwrap_or_else(|p| p.into_inner()));
        for handle in handles {
            let _ = handle.join();
        }
    }
}

impl std::fmt::Debug for AppState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AppState")
            .field("limits", &self.limits)
            .finish_non_exhaustive()
    }
}

/// Handler state.
pub type SharedState = Arc<AppState>;

impl AppState {
    /// Opens the store at `config.store`, recovers its jobs and starts the workers.
    pub fn start(config: &ServiceConfig) -> Result<SharedState> {
        let store = Arc::new(Store::open_at(&config.store, &config.data_dir)?);
        let catalog = Arc::new(Catalog::new(Arc::clone(&store), &config.fixtures_dir));
        match catalog.sweep_orphans() {
            Ok(0) => {}
            Ok(removed) => tracing::info!(removed, "removed upload files without a stored row"),
            Err(e) => tracing::warn!(error = %e.message, "could not sweep the upload directories"),
        }
        let metrics = Arc::new(Metrics::default());
        // A shared store splits jobs into chunks that any worker on it claims.
        let chunked = store.backend() == "postgres";
        let runner = Runner {
            chunked,
            catalog: Arc::clone(&catalog),
            metrics: Arc::clone(&metrics),
            limits: config.limits.clone(),
            isolation: config
                .job_program
                .as_ref()
                .map(|program| isolation::Isolation {
                    program: program.clone(),
                    data_dir: config.data_dir.clone(),
                    store: config.store.clone(),
                    fixtures_dir: config.fixtures_dir.clone(),
                    max_memory_bytes: config.max_job_memory_bytes,
                }),
        };
        let chunk_workers = if chunked {
            ChunkWorkers::start(&catalog, config)?
        } else {
            ChunkWorkers::default()
        };
        let queue = JobQueue::start(
            store,
            Arc::new(runner),
            if chunked {
                COORDINATED_JOBS
            } else {
                config.job_workers
            },
            config.limits.max_queued_jobs,
        )?;
        Ok(Arc::new(AppState {
            catalog,
            queue,
            metrics,
            limits: config.limits.clone(),
            access: config.access.clone(),
            cpu_permits: Arc::new(Semaphore::new(config.quality_concurrency.max(1))),
            stopping: AtomicBool::new(false),
            event_streams: Arc::default(),
            stop_signal: tokio::sync::watch::channel(false).0,
            chunk_workers,
        }))
    }

    /// Runs `f` (store access, model loading) on the blocking pool.
    pub async fn blocking<T, F>(self: &Arc<Self>, f: F) -> ApiResult<T>
    where
        T: Send + 'static,
        F: FnOnce(&AppState) -> ApiResult<T> + Send + 'static,
    {
        let state = Arc::clone(self);
        tokio::task::spawn_blocking(move || f(&state))
            .await
            .map_err(|e| Problem::internal(format!("a blocking task failed: {e}")))?
    }

    /// Runs CPU-bound `f` on the blocking pool once one of the CPU permits is free. The
    /// permit moves into the work: a client that disconnects drops this future, not the
    /// work already running, so the permit is released only when the work ends.
    pub async fn compute<T, F>(self: &Arc<Self>, f: F) -> ApiResult<T>
    where
        T: Send + 'static,
        F: FnOnce(&AppState) -> ApiResult<T> + Send + 'static,
    {
        let permit = Arc::clone(&self.cpu_permits)
            .acquire_owned()
            .await
            .map_err(|_| Problem::unavailable("the service is shutting down"))?;
        self.blocking(move |state| {
            let _held = permit;
            f(state)
        })
        .await
    }
}

/// The OpenAPI 3.1 document of the service.
#[derive(OpenApi)]
#[openapi(
    info(
        title = "holdfast",
        description = "Grasp synthesis for any hand on any object, verified in physics. \
            Errors are RFC 9457 problem documents (application/problem+json)."
    ),
    paths(
        routes::objects::create,
        routes::objects::list,
        routes::objects::get,
        routes::objects::delete,
        routes::hands::create,
        routes::hands::list,
        routes::hands::get,
        routes::hands::delete,
        routes::jobs::create,
        routes::jobs::list,
        routes::jobs::get,
        routes::jobs::cancel,
        routes::jobs::result,
        routes::jobs::events,
        routes::pictures::grasp_picture,
        routes::pictures::report,
        routes::quality::quality,
        routes::limits::get,
        routes::health::healthz,
        routes::health::readyz,
        routes::health::metrics,
        routes::health::openapi,
    ),
    components(schemas(
        problem::ProblemDocument,
        crate::jobs::catalog::Asset,
        crate::jobs::request::JobRequest,
        crate::jobs::request::JobKind,
        routes::jobs::JobStatus,
        routes::jobs::JobProgress,
        routes::quality::QualityRequest,
        routes::health::Health,
        routes::limits::Limit,
        routes::FileBody,
        routes::objects::ObjectUploadForm,
        routes::hands::HandUploadForm,
    )),
    tags(
        (name = "objects", description = "Object meshes (OBJ, STL, PLY)"),
        (name = "hands", description = "Hand descriptions (URDF, MJCF)"),
        (name = "jobs", description = "Background synthesis and validation"),
        (name = "quality", description = "Exact force-closure metrics"),
        (name = "operations", description = "Health, readiness, metrics, limits, this document"),
    )
)]
pub struct ApiDoc;

/// The OpenAPI document as written to `api/openapi.json` (pretty JSON, trailing newline).
pub fn openapi_json() -> String {
    ApiDoc::openapi()
        .to_pretty_json()
        .expect("the OpenAPI document serialises")
        + "\n"
}

/// Records the request in the metrics under its route template (not the raw path, so ids do
/// not multiply the series).
async fn record_metrics(
    State(state): State<SharedState>,
    request: Request,
    next: Next,
) -> Response {
    let start = Instant::now();
    let method = request.method().as_str().to_owned();
    let route = request
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_owned(), |p| p.as_str().to_owned());
    let response = next.run(request).await;
    state.metrics.request(
        &method,
        &route,
        response.status().as_u16(),
        start.elapsed().as_secs_f64(),
    );
    response
}

fn panic_response(_: Box<dyn std::any::Any + Send + 'static>) -> Response {
    Problem::internal("the request handler panicked").into_response()
}

async fn not_found(request: Request) -> Problem {
    Problem::new(
        axum::http::StatusCode::NOT_FOUND,
        "not_found",
        "no such route",
        format!("no route {} {}", request.method(), request.uri().path()),
    )
}

/// A request whose response has not started within `request_timeout_s` (a body trickled in,
/// or work that outlasts it) is answered 408; work already handed to the CPU pool finishes
/// under its permit.
async fn request_deadline(
    State(state): State<SharedState>,
    request: Request,
    next: Next,
) -> Response {
    let seconds = state.limits.request_timeout_s;
    match tokio::time::timeout(Duration::from_secs(seconds as u64), next.run(request)).await {
        Ok(response) => response,
        Err(_) => Problem::limit_exceeded(
            axum::http::StatusCode::REQUEST_TIMEOUT,
            "request_timeout_s",
            seconds as u64,
            format!("the request took longer than {seconds} s"),
        )
        .into_response(),
    }
}

/// A body sent compressed (`Content-Encoding` other than `identity`) is answered 415 with
/// `Accept-Encoding: identity` (RFC 7694) and never decoded: the size limits count the bytes
/// received, and a 60 kB gzip expands to gigabytes. Up to `max_body_bytes` of it are read and
/// dropped first, so that the client, still sending, reads the answer instead of a reset.
async fn refuse_content_encoding(
    State(state): State<SharedState>,
    request: Request,
    next: Next,
) -> Response {
    use axum::http::header::{ACCEPT_ENCODING, CONTENT_ENCODING, HeaderValue};
    use futures_util::StreamExt;
    let encodings: Vec<String> = request
        .headers()
        .get_all(CONTENT_ENCODING)
        .iter()
        .flat_map(|v| {
            String::from_utf8_lossy(v.as_bytes())
                .split(',')
                .map(|e| e.trim().to_ascii_lowercase())
                .filter(|e| !e.is_empty() && e != "identity")
                .collect::<Vec<_>>()
        })
        .collect();
    if encodings.is_empty() {
        return next.run(request).await;
    }
    let mut unread = state.limits.max_body_bytes;
    let mut body = request.into_body().into_data_stream();
    while let Some(Ok(chunk)) = body.next().await {
        match unread.checked_sub(chunk.len()) {
            Some(left) => unread = left,
            None => break,
        }
    }
    let mut response = Problem::new(
        axum::http::StatusCode::UNSUPPORTED_MEDIA_TYPE,
        "unsupported_content_encoding",
        "unsupported content encoding",
        format!(
            "bodies are taken uncompressed; Content-Encoding '{}' is not accepted",
            encodings.join(", ")
        ),
    )
    .into_response();
    response
        .headers_mut()
        .insert(ACCEPT_ENCODING, HeaderValue::from_static("identity"));
    response
}

/// The CORS policy of `origins`: none without them (browsers then refuse cross-origin
/// reads), else those origins may call every route with a token.
fn cors(origins: &[String]) -> Result<Option<tower_http::cors::CorsLayer>> {
    use axum::http::{HeaderName, HeaderValue, Method, header};
    if origins.is_empty() {
        return Ok(None);
    }
    let allowed = origins
        .iter()
        .map(|o| {
            HeaderValue::from_str(o.trim_end_matches('/')).map_err(|_| {
                HoldfastError::new(
                    ErrorKind::InvalidArgument,
                    format!("--cors-origin '{o}' is not a valid origin"),
                )
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let request_id = HeaderName::from_static(REQUEST_ID_HEADER);
    Ok(Some(
        tower_http::cors::CorsLayer::new()
            .allow_origin(allowed)
            .allow_methods([Method::GET, Method::POST, Method::DELETE])
            .allow_headers([
                header::AUTHORIZATION,
                header::CONTENT_TYPE,
                request_id.clone(),
            ])
            .expose_headers([header::LOCATION, header::LINK, request_id])
            .max_age(Duration::from_secs(600)),
    ))
}

/// The router with every route and layer (request ids, tracing, CORS, authentication,
/// request deadline, compressed bodies refused, metrics, body limit, panics as 500 problems).
pub fn router(state: SharedState, cors_origins: &[String]) -> Result<Router> {
    let request_id = axum::http::HeaderName::from_static(REQUEST_ID_HEADER);
    let trace = TraceLayer::new_for_http().make_span_with(|request: &Request| {
        let id = request
            .headers()
            .get(REQUEST_ID_HEADER)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("-");
        tracing::info_span!("request", method = %request.method(), path = %request.uri().path(), request_id = %id)
    });
    let mut app = routes::routes()
        .fallback(not_found)
        .method_not_allowed_fallback(routes::method_not_allowed)
        .route_layer(middleware::from_fn_with_state(
            Arc::clone(&state),
            record_metrics,
        ))
        .layer(DefaultBodyLimit::max(state.limits.max_body_bytes))
        .layer(middleware::from_fn_with_state(
            Arc::clone(&state),
            refuse_content_encoding,
        ))
        .layer(middleware::from_fn_with_state(
            Arc::clone(&state),
            request_deadline,
        ))
        .layer(middleware::from_fn_with_state(
            Arc::clone(&state),
            auth::authenticate,
        ));
    // Outside authentication: a browser's preflight carries no token.
    if let Some(cors) = cors(cors_origins)? {
        app = app.layer(cors);
    }
    Ok(app
        .layer(CatchPanicLayer::custom(panic_response))
        .layer(trace)
        .layer(PropagateRequestIdLayer::new(request_id.clone()))
        .layer(SetRequestIdLayer::new(request_id, MakeRequestUuid))
        .with_state(state))
}

/// How long running jobs, then open requests, may take to stop after shutdown began (each).
const DRAIN_TIMEOUT: Duration = Duration::from_secs(10);

/// Runs the service until SIGTERM or Ctrl-C: binds, prints `holdfast listening on http://ADDR`
/// on stdout, serves; on the signal stops accepting connections and jobs, interrupts the
/// running jobs (stored `interrupted`, re-run at the next start) and drains requests, each
/// for at most [`DRAIN_TIMEOUT`], and returns.
pub fn serve(config: &ServiceConfig) -> Result<()> {
    config.access.check_address(config.addr.ip())?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("holdfast-http")
        .build()
        .map_err(|e| HoldfastError::new(ErrorKind::Io, format!("cannot start the runtime: {e}")))?;
    runtime.block_on(serve_async(config))
}

/// Deletes, every so often, the jobs that ended more than `retention` ago.
async fn retain_jobs(state: SharedState, retention: Duration) {
    let period = (retention / 10).clamp(Duration::from_secs(1), Duration::from_secs(60));
    loop {
        tokio::time::sleep(period).await;
        let cutoff = crate::store::now() - retention.as_secs_f64();
        match state
            .blocking(move |s| Ok(s.catalog.store().delete_jobs_ended_before(cutoff)?))
            .await
        {
            Ok(0) => {}
            Ok(deleted) => tracing::info!(deleted, ?retention, "deleted jobs past their retention"),
            Err(p) => tracing::warn!(detail = %p.detail, "could not delete old jobs"),
        }
    }
}

/// Descriptors kept free beside the connections: the store, uploads, job pipes, logs.
const SPARE_DESCRIPTORS: u64 = 256;

/// The connection cap the process can hold: raises the soft open-file limit to the hard one
/// (many systems start at 1 024) and lowers `wanted` to fit under it, saying so.
fn connection_cap(wanted: usize) -> usize {
    #[cfg(unix)]
    {
        let files = rlimit::increase_nofile_limit(u64::MAX).unwrap_or(1024);
        let fits = files.saturating_sub(SPARE_DESCRIPTORS).max(1) as usize;
        if fits < wanted {
            tracing::warn!(
                wanted,
                open_file_limit = files,
                max_connections = fits,
                "the open-file limit holds fewer connections than --max-connections"
            );
            return fits;
        }
    }
    wanted
}

async fn serve_async(config: &ServiceConfig) -> Result<()> {
    use axum::serve::Listener;
    let state = AppState::start(config)?;
    let app = router(Arc::clone(&state), &config.cors_origins)?;
    let listener = tokio::net::TcpListener::bind(config.addr)
        .await
        .map_err(|e| {
            HoldfastError::new(
                ErrorKind::Io,
                format!("cannot listen on {}: {e}", config.addr),
            )
        })?;
    let local = listener
        .local_addr()
        .map_err(|e| HoldfastError::new(ErrorKind::Io, format!("no local address: {e}")))?;
    let mut listener = connections::CappedListener::new(
        listener,
        connection_cap(config.limits.max_connections),
        Duration::from_secs(config.limits.idle_timeout_s as u64),
    );
    println!("holdfast listening on http://{local}");
    let access = config.access.describe();
    if matches!(config.access, Access::Tokens(_)) {
        tracing::info!(addr = %local, data_dir = %config.data_dir.display(), %access, "listening");
    } else {
        tracing::warn!(addr = %local, data_dir = %config.data_dir.display(), %access, "listening");
    }
    if let Some(retention) = config.job_retention {
        tokio::spawn(retain_jobs(Arc::clone(&state), retention));
    }

    let header_timeout = Duration::from_secs(config.limits.header_timeout_s as u64);
    let connections = hyper_util::server::graceful::GracefulShutdown::new();
    let mut stop = std::pin::pin!(crate::jobs::worker::termination());
    loop {
        tokio::select! {
            (stream, _) = listener.accept() => {
                let service = hyper_util::service::TowerToHyperService::new(app.clone());
                let connection = hyper::server::conn::http1::Builder::new()
                    .timer(hyper_util::rt::TokioTimer::new())
                    .header_read_timeout(header_timeout)
                    .serve_connection(hyper_util::rt::TokioIo::new(stream), service);
                let connection = connections.watch(connection);
                tokio::spawn(async move {
                    if let Err(e) = connection.await {
                        tracing::debug!(error = %e, "connection ended with an error");
                    }
                });
            }
            () = &mut stop => break,
        }
    }
    drop(listener);
    tracing::info!("shutdown: refusing new jobs, interrupting running ones");
    state.stopping.store(true, Ordering::SeqCst);
    state.stop_signal.send_replace(true);
    let queue_state = Arc::clone(&state);
    let _ = tokio::task::spawn_blocking(move || {
        queue_state.queue.shutdown(DRAIN_TIMEOUT);
        queue_state.chunk_workers.shutdown();
    })
    .await;
    tokio::select! {
        () = connections.shutdown() => {},
        () = tokio::time::sleep(DRAIN_TIMEOUT) => {
            tracing::warn!("shutdown: requests still open after {DRAIN_TIMEOUT:?}, closing");
        }
    }
    tracing::info!("stopped");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A quality request whose client goes away keeps its CPU permit until its work ends, so
    /// disconnecting clients cannot start more work than there are permits.
    #[test]
    fn a_dropped_request_keeps_its_permit_until_the_work_ends() {
        let data = tempfile::tempdir().unwrap();
        let config = ServiceConfig {
            addr: "127.0.0.1:0".parse().unwrap(),
            data_dir: data.path().to_path_buf(),
            store: StoreLocation::Sqlite,
            fixtures_dir: std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures"),
            job_workers: 1,
            quality_concurrency: 1,
            limits: Limits::default(),
            access: Access::Loopback,
            cors_origins: Vec::new(),
            job_retention: None,
            job_program: None,
            max_job_memory_bytes: None,
        };
        let state = AppState::start(&config).unwrap();
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()
            .unwrap();
        let (release, wait) = std::sync::mpsc::channel::<()>();
        let (started, has_started) = std::sync::mpsc::channel::<()>();
        runtime.block_on(async {
            let work = state.compute(move |_| {
                started.send(()).unwrap();
                wait.recv().unwrap();
                Ok(())
            });
            // The client disconnects once the work runs: its future is dropped.
            let dropped = tokio::time::timeout(std::time::Duration::from_millis(200), work).await;
            assert!(dropped.is_err(), "the work cannot have finished");
        });
        has_started.recv().unwrap();
        assert_eq!(
            state.cpu_permits.available_permits(),
            0,
            "the work still holds it"
        );
        release.send(()).unwrap();
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while state.cpu_permits.available_permits() == 0 {
            assert!(
                std::time::Instant::now() < deadline,
                "the permit never came back"
            );
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
    }
}
