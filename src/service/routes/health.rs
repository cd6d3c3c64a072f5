//! Operations: `/healthz` (the process answers), `/readyz` (store reachable, accepting jobs),
//! `/metrics` (Prometheus text) and `/openapi.json`.

use axum::Json;
use axum::extract::State;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

use crate::service::SharedState;
use crate::service::problem::{ApiResult, Problem, ProblemDocument};

/// Health and readiness body.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Health {
    /// `ok`, or `stopping` during shutdown.
    pub status: String,
    /// Jobs waiting to run.
    pub queued_jobs: usize,
    /// Jobs running.
    pub running_jobs: usize,
    /// The store that answered (`sqlite` or `postgres`); only `/readyz` asks it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub store: Option<String>,
}

fn health(state: &SharedState) -> Health {
    let stopping = state.stopping.load(std::sync::atomic::Ordering::Relaxed);
    Health {
        status: if stopping { "stopping" } else { "ok" }.into(),
        queued_jobs: state.queue.queued(),
        running_jobs: state.queue.running(),
        store: None,
    }
}

/// Liveness: answers from the async runtime without touching the store or the CPU pool.
#[utoipa::path(
    get,
    path = "/healthz",
    operation_id = "healthz",
    tag = "operations",
    responses((status = 200, description = "Alive", body = Health))
)]
pub async fn healthz(State(state): State<SharedState>) -> Json<Health> {
    Json(health(&state))
}

/// Readiness: the store answers and jobs are accepted (503 during shutdown).
#[utoipa::path(
    get,
    path = "/readyz",
    operation_id = "readyz",
    tag = "operations",
    responses(
        (status = 200, description = "Ready", body = Health),
        (status = 503, description = "Stopping or the store fails", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn readyz(State(state): State<SharedState>) -> ApiResult<Json<Health>> {
    state
        .blocking(|s| Ok(s.catalog.store().job_counts()?))
        .await
        .map_err(|p| {
            tracing::error!(detail = %p.detail, "readiness: the store does not answer");
            Problem::unavailable("the store does not answer")
        })?;
    if !state.queue.accepting() {
        return Err(Problem::unavailable("the service is shutting down"));
    }
    Ok(Json(Health {
        store: Some(state.catalog.store().backend().into()),
        ..health(&state)
    }))
}

/// Prometheus metrics (text exposition format).
#[utoipa::path(
    get,
    path = "/metrics",
    operation_id = "get_metrics",
    tag = "operations",
    responses((status = 200, description = "Prometheus text format", content_type = "text/plain", body = String))
)]
pub async fn metrics(State(state): State<SharedState>) -> ApiResult<Response> {
    let text = state
        .blocking(|s| {
            let store = s.catalog.store();
            let chunks = super::super::metrics::ChunkReading {
                totals: store.chunk_totals()?,
                by_worker: store.chunks_by_worker()?,
            };
            Ok(s.metrics.render(&store.job_counts()?, &chunks))
        })
        .await?;
    Ok((
        StatusCode::OK,
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
        )],
        text,
    )
        .into_response())
}

/// This service's OpenAPI 3.1 document.
#[utoipa::path(
    get,
    path = "/openapi.json",
    operation_id = "get_openapi",
    tag = "operations",
    responses((status = 200, description = "OpenAPI 3.1", body = Object))
)]
pub async fn openapi() -> Response {
    (
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        )],
        crate::service::openapi_json(),
    )
        .into_response()
}
