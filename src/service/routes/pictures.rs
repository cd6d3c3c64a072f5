//! Pictures of a job's grasps: `GET /v1/jobs/{id}/grasps/{k}.png` (four views),
//! `.../{k}.glb` (binary glTF) and `GET /v1/jobs/{id}/report` (an HTML page of them all).

use axum::extract::{Path, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::Value;
use utoipa::IntoParams;

use crate::jobs::request::{JobKind, JobRequest};
use crate::jobs::{ShownGrasp, shown_grasps};
use crate::render::{Scene, glb, raster};
use crate::service::auth::Tenant;
use crate::service::problem::{ApiResult, Problem, ProblemDocument};
use crate::service::report::{MAX_REPORT_THUMBNAILS, REPORT_TILE_PX, job_report_html};
use crate::service::{AppState, SharedState};
use crate::store::JobRow;

use super::QueryOrProblem;

/// Largest view a picture request may ask for (pixels per view; the PNG is twice as wide).
pub const MAX_TILE_PX: u32 = 1024;

/// Query of `GET /v1/jobs/{id}/grasps/{k}.png`.
#[derive(Debug, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct PictureQuery {
    /// Side of each of the four views (pixels, default 256, 16 to 1024).
    pub tile: Option<u32>,
}

/// `tenant`'s succeeded job `id`: its row and parsed result document.
fn succeeded_job(state: &AppState, id: &str, tenant: &Tenant) -> ApiResult<(JobRow, Value)> {
    let (row, text) = super::jobs::succeeded_job(state, id, tenant)?;
    let document = serde_json::from_str(&text)
        .map_err(|e| Problem::internal(format!("job {id}'s result does not parse: {e}")))?;
    Ok((row, document))
}

/// The grasps of a job's result, with what its validation measured.
fn job_grasps(state: &AppState, row: &JobRow, document: &Value) -> ApiResult<Vec<ShownGrasp>> {
    let validated = if row.kind == JobKind::Validate.name() {
        // A validate result does not repeat its grasps: they are the request's.
        let request: JobRequest = serde_json::from_str(&row.request)
            .map_err(|e| Problem::internal(format!("stored request does not parse: {e}")))?;
        let plan = request
            .plan(&state.limits)
            .map_err(|_| Problem::internal("the stored request no longer plans"))?;
        plan.grasps_for(&*state.catalog.hand(&row.hand)?)?.grasps
    } else {
        Vec::new()
    };
    Ok(shown_grasps(document, &validated)?)
}

/// The scene of one grasp: the job's hand, its object at the grasp's scale.
fn scene(state: &AppState, row: &JobRow, shown: &ShownGrasp) -> crate::error::Result<Scene> {
    let hand = state.catalog.hand(&row.hand)?;
    let object = state
        .catalog
        .object_at_scale(&row.object, shown.grasp.object_scale.unwrap_or(1.0))?;
    Scene::of_grasp(&hand, &object, &shown.grasp, shown.measured())
}

fn with_type(content_type: &'static str, body: impl IntoResponse) -> Response {
    (
        [(header::CONTENT_TYPE, HeaderValue::from_static(content_type))],
        body,
    )
        .into_response()
}

/// One grasp of a succeeded job as a picture: `{k}.png`, the posed hand's collision shapes
/// and the object from the front, the side, the top and along the approach (two views wide,
/// two high), contacts as arrows scaled by their measured force; or `{k}.glb`, the scene
/// as binary glTF 2.0 (hand links as named nodes, the object, contact arrows). `k` counts
/// the result's grasps from 0 (`synthesize_and_validate`: `synthesis.grasps`).
#[utoipa::path(
    get,
    path = "/v1/jobs/{id}/grasps/{file}",
    operation_id = "get_job_grasp_picture",
    tag = "jobs",
    params(
        ("id" = String, Path, description = "Job id"),
        ("file" = String, Path, description = "`{k}.png` or `{k}.glb`, k the grasp's index in the result", example = "0.png"),
        PictureQuery,
    ),
    responses(
        (status = 200, description = "The picture (`image/png`) or scene (`model/gltf-binary`)", content(
            (Vec<u8> = "image/png"),
            (Vec<u8> = "model/gltf-binary"),
        )),
        (status = 404, description = "Unknown job, grasp index or file type", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 409, description = "Not succeeded (yet)", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 422, description = "Tile outside 16 to 1024 pixels", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn grasp_picture(
    State(state): State<SharedState>,
    tenant: Tenant,
    Path((id, file)): Path<(String, String)>,
    QueryOrProblem(query): QueryOrProblem<PictureQuery>,
) -> ApiResult<Response> {
    let (index, extension) = file
        .rsplit_once('.')
        .and_then(|(k, ext)| Some((k.parse::<usize>().ok()?, ext.to_owned())))
        .filter(|(_, ext)| ext == "png" || ext == "glb")
        .ok_or_else(|| Problem::not_found("grasp picture (k.png or k.glb)", &file))?;
    let tile = query.tile.unwrap_or(256);
    if !(16..=MAX_TILE_PX).contains(&tile) {
        return Err(Problem::limit_exceeded(
            StatusCode::UNPROCESSABLE_ENTITY,
            "max_tile_px",
            MAX_TILE_PX as u64,
            format!("tile {tile} is not between 16 and {MAX_TILE_PX} pixels"),
        ));
    }
    let bytes = state
        .blocking(move |s| {
            let (row, document) = succeeded_job(s, &id, &tenant)?;
            let grasps = job_grasps(s, &row, &document)?;
            let count = grasps.len();
            let shown = grasps.into_iter().nth(index).ok_or_else(|| {
                Problem::not_found(&format!("grasp (the job has {count})"), &index.to_string())
            })?;
            let scene = scene(s, &row, &shown)?;
            Ok(match extension.as_str() {
                "png" => Picture::Png(raster::render_png(&scene, tile)?),
                _ => Picture::Glb(glb::scene_glb(&scene)?),
            })
        })
        .await?;
    Ok(match bytes {
        Picture::Png(bytes) => with_type("image/png", bytes),
        Picture::Glb(bytes) => with_type("model/gltf-binary", bytes),
    })
}

/// A drawn grasp.
enum Picture {
    Png(Vec<u8>),
    Glb(Vec<u8>),
}

/// A succeeded job as one HTML page: the summary (kind, hand, object, grasps validated and
/// held, protocol, run time), then per grasp a thumbnail of its four views (the first 64),
/// the verdict, the trial table and the contact set's metrics. Self-contained: inline CSS
/// and images, no scripts.
#[utoipa::path(
    get,
    path = "/v1/jobs/{id}/report",
    operation_id = "get_job_report",
    tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "The report page", content_type = "text/html", body = String),
        (status = 404, description = "Unknown id", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 409, description = "Not succeeded (yet)", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn report(
    State(state): State<SharedState>,
    tenant: Tenant,
    Path(id): Path<String>,
) -> ApiResult<Response> {
    let page = state
        .blocking(move |s| {
            let (row, document) = succeeded_job(s, &id, &tenant)?;
            let grasps = job_grasps(s, &row, &document)?;
            let thumbnails: Vec<std::result::Result<Vec<u8>, String>> = grasps
                .iter()
                .take(MAX_REPORT_THUMBNAILS)
                .map(|shown| {
                    scene(s, &row, shown)
                        .and_then(|scene| raster::render_png(&scene, REPORT_TILE_PX))
                        .map_err(|e| e.message)
                })
                .collect();
            Ok(job_report_html(&row, &document, &grasps, &thumbnails))
        })
        .await?;
    Ok(with_type("text/html; charset=utf-8", page))
}
