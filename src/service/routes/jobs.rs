//! `/v1/jobs`: submit a job (202 once it is stored), follow it (status, server-sent progress
//! events), read its result (the document the CLI writes), cancel it.

use std::convert::Infallible;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use axum::Json;
use axum::extract::{Path, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use futures_util::Stream;
use serde::Serialize;
use serde_json::Value;
use utoipa::ToSchema;

use crate::grasp::formats::GraspFormat;
use crate::jobs::catalog::new_id;
use crate::jobs::request::{JobRequest, Rejection};
use crate::service::auth::Tenant;
use crate::service::problem::{ApiResult, Problem, ProblemDocument};
use crate::service::queue::{CancelOutcome, SubmitError};
use crate::service::work::check_references;
use crate::service::{AppState, SharedState};
use crate::store::{JobRow, now};

use super::{PageQuery, QueryOrProblem, json_body, page, unknown_cursor};

/// How far a job is, in units of its current phase's scale: chains for `synthesize`, grasps
/// for `validate`; `synthesize_and_validate` counts its chains, then adds the validated grasps.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct JobProgress {
    /// Units done.
    pub done: u64,
    /// Units in total (so far known).
    pub total: u64,
    /// `synthesize` or `validate` while running.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub phase: Option<String>,
}

/// When a job was accepted, started and ended, and how long it waited and ran.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct JobTimings {
    /// Acceptance (Unix time, s).
    pub created_at: f64,
    /// Start of the latest attempt (Unix time, s).
    pub started_at: Option<f64>,
    /// End (Unix time, s).
    pub finished_at: Option<f64>,
    /// Time from acceptance to the latest start, or to now while waiting (s).
    pub queued_s: f64,
    /// Running time of the latest attempt, so far while running (s).
    pub running_s: Option<f64>,
}

/// A job's state.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct JobStatus {
    /// Job id.
    pub id: String,
    /// `synthesize`, `validate` or `synthesize_and_validate`.
    pub kind: String,
    /// `queued`, `running`, `succeeded`, `failed`, `cancelled` or `interrupted` (stopped by a
    /// restart; it runs again).
    pub status: String,
    /// Progress.
    pub progress: JobProgress,
    /// Hand id or built-in name.
    pub hand: String,
    /// Object id or built-in name.
    pub object: String,
    /// Times a worker started it.
    pub attempts: u32,
    /// Times a run was interrupted by a shutdown or crash and re-queued.
    pub interruptions: u32,
    /// Whether a cancellation was requested while it runs.
    pub cancel_requested: bool,
    /// Timings.
    pub timings: JobTimings,
    /// Why it failed (a problem document).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub error: Option<Value>,
    /// Where the result is, once succeeded.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub result: Option<String>,
}

/// Whether `status` is final.
fn is_final(status: &str) -> bool {
    matches!(status, "succeeded" | "failed" | "cancelled")
}

fn status_of(state: &AppState, row: JobRow) -> JobStatus {
    let live = state.queue.live(&row.id);
    let running = row.status == "running";
    let (progress, cancel_requested) = match live {
        Some(((done, total, phase), cancel)) if running => (
            JobProgress {
                done,
                total,
                phase: (!phase.is_empty()).then(|| phase.to_owned()),
            },
            cancel,
        ),
        _ => (
            JobProgress {
                done: row.progress_done,
                total: row.progress_total,
                phase: None,
            },
            false,
        ),
    };
    let t = now();
    let timings = JobTimings {
        created_at: row.created_at,
        started_at: row.started_at,
        finished_at: row.finished_at,
        queued_s: row.started_at.unwrap_or(t) - row.created_at,
        running_s: row
            .started_at
            .map(|s| row.finished_at.unwrap_or(if running { t } else { s }) - s),
    };
    JobStatus {
        result: (row.status == "succeeded").then(|| format!("/v1/jobs/{}/result", row.id)),
        error: row
            .error
            .as_deref()
            .and_then(|e| serde_json::from_str(e).ok()),
        id: row.id,
        kind: row.kind,
        status: row.status,
        progress,
        hand: row.hand,
        object: row.object,
        attempts: row.attempts,
        interruptions: row.interruptions,
        cancel_requested,
        timings,
    }
}

/// The status of `tenant`'s job `id`; 404 for another tenant's. A running job's comes from
/// memory, others' from the store (blocking).
fn load_status(state: &AppState, id: &str, tenant: &Tenant) -> ApiResult<JobStatus> {
    Ok(status_of(state, owned_row(state, id, tenant)?))
}

/// `tenant`'s job `id`: a running job's row from memory, others' from the store (blocking);
/// 404 for an unknown id or another tenant's.
fn owned_row(state: &AppState, id: &str, tenant: &Tenant) -> ApiResult<JobRow> {
    let row = match state.queue.running_row(id) {
        Some(row) => row,
        None => state
            .catalog
            .store()
            .job(id)?
            .ok_or_else(|| Problem::not_found("job", id))?,
    };
    if row.tenant != tenant.name() {
        return Err(Problem::not_found("job", id));
    }
    Ok(row)
}

/// `tenant`'s job `id` once it has succeeded: its row and result document (404 for an
/// unknown id or another tenant's; 409, with the reason it failed if it did, before then).
pub(super) fn succeeded_job(
    state: &AppState,
    id: &str,
    tenant: &Tenant,
) -> ApiResult<(JobRow, String)> {
    let row = owned_row(state, id, tenant)?;
    if row.status != "succeeded" {
        let why = row
            .error
            .as_deref()
            .and_then(|e| serde_json::from_str::<Value>(e).ok())
            .and_then(|e| e["detail"].as_str().map(|d| format!(": {d}")))
            .unwrap_or_default();
        return Err(Problem::conflict(format!(
            "job {id} is {}{why}; no result",
            row.status
        )));
    }
    let text = state
        .catalog
        .store()
        .job_result(id)?
        .ok_or_else(|| Problem::internal(format!("job {id} succeeded but has no result")))?;
    Ok((row, text))
}

fn rejection_problem(r: Rejection) -> Problem {
    match r {
        Rejection::Invalid(e) => e.into(),
        Rejection::Limit {
            name,
            value,
            detail,
        } => Problem::limit_exceeded(StatusCode::UNPROCESSABLE_ENTITY, name, value, detail),
    }
}

/// Submit a job.
#[utoipa::path(
    post,
    path = "/v1/jobs",
    operation_id = "create_job",
    tag = "jobs",
    request_body = JobRequest,
    responses(
        (status = 202, description = "Stored and queued", body = JobStatus),
        (status = 400, description = "Malformed JSON", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 415, description = "Not application/json", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 413, description = "Over max_body_bytes", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 422, description = "Invalid parameters, unknown hand or object, grasp files whose joints the hand does not have (the problem lists the unknown and the missing ones), or over max_grasps_per_job / max_sampler_steps", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 429, description = "max_queued_jobs jobs are waiting", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 503, description = "Shutting down", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn create(
    State(state): State<SharedState>,
    tenant: Tenant,
    request: Request,
) -> ApiResult<Response> {
    let job: JobRequest = json_body(&state, request).await?;
    let status = state
        .blocking(move |s| {
            // Planning parses the grasps of a validate job: CPU work, off the runtime too.
            let plan = job.plan(&s.limits).map_err(rejection_problem)?;
            check_references(&job, &s.catalog, &tenant)?;
            if plan.grasps_format != GraspFormat::Holdfast {
                // Joint names are checked against the hand now, so that a file for another
                // hand is a 422 naming the joints rather than a failed job.
                plan.grasps_for(&*s.catalog.hand(&job.hand)?)?;
            }
            let row = JobRow::queued(
                tenant.name(),
                new_id(),
                job.kind.name(),
                &job.hand,
                &job.object,
                serde_json::to_string(&job).expect("requests serialise"),
                plan.total,
            );
            let row = s.queue.submit(row).map_err(|e| match e {
                SubmitError::QueueFull { max_queued } => Problem::limit_exceeded(
                    StatusCode::TOO_MANY_REQUESTS,
                    "max_queued_jobs",
                    max_queued as u64,
                    format!("{max_queued} jobs are already waiting; retry later"),
                ),
                SubmitError::ShuttingDown => Problem::unavailable("the service is shutting down"),
                SubmitError::Store(e) => e.into(),
            })?;
            load_status(s, &row.id, &tenant)
        })
        .await?;
    tracing::info!(job = %status.id, kind = %status.kind, "job accepted");
    let location =
        HeaderValue::from_str(&format!("/v1/jobs/{}", status.id)).expect("ids are header-safe");
    Ok((
        StatusCode::ACCEPTED,
        [(header::LOCATION, location)],
        Json(status),
    )
        .into_response())
}

/// List jobs, newest first, one page at a time.
#[utoipa::path(
    get,
    path = "/v1/jobs",
    operation_id = "list_jobs",
    tag = "jobs",
    params(PageQuery),
    responses(
        (status = 200, description = "One page of jobs, newest first (a `Link: rel=\"next\"` header when more follow)", body = [JobStatus]),
        (status = 400, description = "Unknown cursor", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 422, description = "Over max_page_size", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn list(
    State(state): State<SharedState>,
    tenant: Tenant,
    QueryOrProblem(query): QueryOrProblem<PageQuery>,
) -> ApiResult<Response> {
    let limit = query.size()?;
    let (jobs, more) = state
        .blocking(move |s| {
            let mut rows = s
                .catalog
                .store()
                .jobs(tenant.name(), query.after.as_deref(), limit + 1)?
                .ok_or_else(|| unknown_cursor(query.after.as_deref()))?;
            let more = rows.len() > limit;
            rows.truncate(limit);
            Ok((
                rows.into_iter()
                    .map(|row| status_of(s, row))
                    .collect::<Vec<_>>(),
                more,
            ))
        })
        .await?;
    let next = more.then(|| jobs.last().map(|j| j.id.clone())).flatten();
    Ok(page("/v1/jobs", jobs, next, limit))
}

/// A job's status, progress and timings.
#[utoipa::path(
    get,
    path = "/v1/jobs/{id}",
    operation_id = "get_job",
    tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "The job", body = JobStatus),
        (status = 404, description = "Unknown id", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn get(
    State(state): State<SharedState>,
    tenant: Tenant,
    Path(id): Path<String>,
) -> ApiResult<Json<JobStatus>> {
    Ok(Json(
        state
            .blocking(move |s| load_status(s, &id, &tenant))
            .await?,
    ))
}

/// Cancel a job: a waiting job ends `cancelled` at once, a running one soon after (the
/// sampler and simulator check the flag).
#[utoipa::path(
    delete,
    path = "/v1/jobs/{id}",
    operation_id = "cancel_job",
    tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "Cancelled, or cancellation requested (`cancel_requested`)", body = JobStatus),
        (status = 404, description = "Unknown id", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 409, description = "Already finished", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn cancel(
    State(state): State<SharedState>,
    tenant: Tenant,
    Path(id): Path<String>,
) -> ApiResult<Json<JobStatus>> {
    let status = state
        .blocking(move |s| {
            let before = load_status(s, &id, &tenant)?;
            match s.queue.cancel(&id)? {
                CancelOutcome::NotActive if is_final(&before.status) => Err(Problem::conflict(
                    format!("job {id} already ended ({})", before.status),
                )),
                _ => load_status(s, &id, &tenant),
            }
        })
        .await?;
    Ok(Json(status))
}

/// The result document of a succeeded job: exactly what the CLI writes for the same command
/// (`synthesize`, `validate`; `synthesize_and_validate` nests both).
#[utoipa::path(
    get,
    path = "/v1/jobs/{id}/result",
    operation_id = "get_job_result",
    tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "The result document", body = Object),
        (status = 404, description = "Unknown id", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 409, description = "Not succeeded (yet)", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn result(
    State(state): State<SharedState>,
    tenant: Tenant,
    Path(id): Path<String>,
) -> ApiResult<Response> {
    let text = state
        .blocking(move |s| succeeded_job(s, &id, &tenant).map(|(_, text)| text))
        .await?;
    Ok((
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        )],
        text,
    )
        .into_response())
}

/// What a new event must differ in (timings change at every read).
type EventKey = (String, JobProgress, u32, bool);

fn event_key(s: &JobStatus) -> EventKey {
    (
        s.status.clone(),
        s.progress.clone(),
        s.attempts,
        s.cancel_requested,
    )
}

/// One open event stream, counted in [`crate::service::AppState::event_streams`] until it is
/// dropped (the stream ends or the client goes away).
struct StreamSlot(Arc<AtomicUsize>);

impl StreamSlot {
    /// A slot, or the 429 of `max_event_streams` when every one is taken.
    fn take(state: &SharedState) -> ApiResult<Self> {
        let max = state.limits.max_event_streams;
        let counter = Arc::clone(&state.event_streams);
        counter
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |open| {
                (open < max).then_some(open + 1)
            })
            .map_err(|_| {
                Problem::limit_exceeded(
                    StatusCode::TOO_MANY_REQUESTS,
                    "max_event_streams",
                    max as u64,
                    format!("{max} event streams are open; retry later or poll the job"),
                )
            })?;
        Ok(Self(counter))
    }
}

impl Drop for StreamSlot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

/// Least time between two progress events of one stream.
const EVENT_INTERVAL: Duration = Duration::from_millis(100);

/// Server-sent events following a job: `status` events carrying the job status whenever it
/// changes, then one `end` event with the final status, after which the stream closes.
#[utoipa::path(
    get,
    path = "/v1/jobs/{id}/events",
    operation_id = "job_events",
    tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "text/event-stream of `status` events (data: JobStatus JSON) and a final `end` event", content_type = "text/event-stream", body = String),
        (status = 404, description = "Unknown id", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 429, description = "max_event_streams streams are open", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn events(
    State(state): State<SharedState>,
    tenant: Tenant,
    Path(id): Path<String>,
) -> ApiResult<Sse<impl Stream<Item = Result<Event, Infallible>>>> {
    let (key, owner) = (id.clone(), tenant.clone());
    state
        .blocking(move |s| load_status(s, &key, &owner))
        .await?;
    let open = StreamSlot::take(&state)?;
    let changes = state.queue.changes().subscribe();
    let stop = state.stop_signal.subscribe();
    let stream = futures_util::stream::unfold(
        (
            state,
            id,
            changes,
            stop,
            None::<EventKey>,
            false,
            (open, tenant),
        ),
        |(state, id, mut changes, mut stop, last, ended, open)| async move {
            if ended {
                return None;
            }
            loop {
                let (key, tenant) = (id.clone(), open.1.clone());
                // A running job's status is read from memory, without the blocking pool.
                let status = match state.queue.running_row(&key) {
                    Some(_) => load_status(&state, &key, &tenant).ok()?,
                    None => state
                        .blocking(move |s| load_status(s, &key, &tenant))
                        .await
                        .ok()?,
                };
                let key = event_key(&status);
                if last.as_ref() != Some(&key) {
                    let done = is_final(&status.status);
                    let event = Event::default()
                        .event(if done { "end" } else { "status" })
                        .json_data(&status)
                        .ok()?;
                    tokio::time::sleep(if done { Duration::ZERO } else { EVENT_INTERVAL }).await;
                    return Some((Ok(event), (state, id, changes, stop, Some(key), done, open)));
                }
                tokio::select! {
                    changed = changes.changed() => if changed.is_err() { return None; },
                    _ = stop.changed() => return None,
                    () = tokio::time::sleep(Duration::from_secs(5)) => {},
                }
            }
        },
    );
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}
