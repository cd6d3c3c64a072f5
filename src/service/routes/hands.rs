//! `/v1/hands`: upload a URDF or MJCF hand (raw body, or multipart with a `description` part
//! and `meshes` parts named by the paths the description uses), list hands, read one with its
//! inspect-hand report.

use axum::Json;
use axum::body::Bytes;
use axum::extract::{FromRequest, Multipart, Path, Request, State};
use axum::http::StatusCode;
use serde::Deserialize;
use utoipa::IntoParams;

use crate::jobs::catalog::{Asset, UploadedFile};
use crate::service::SharedState;
use crate::service::auth::Tenant;
use crate::service::problem::{ApiResult, Problem, ProblemDocument};
use crate::store::AssetKind;

use super::{
    FileBody, PageQuery, QueryOrProblem, body_or_problem, is_multipart, multipart_problem,
};

/// Query of a hand upload.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct HandQuery {
    /// File name of the description, e.g. `gripper.urdf` (default `hand.urdf` or `hand.xml`
    /// by the root element).
    pub name: Option<String>,
    /// Cut the hand out of a larger description: the subtree rooted at this link.
    pub root_link: Option<String>,
    /// Load a description whose mechanism has parts holdfast cannot honour (a spatial tendon,
    /// a tendon equality, a site actuator, a loop to a missing body, ...), each dropped with a
    /// warning in the report, instead of refusing it (422). Default false.
    pub allow_unsupported: Option<bool>,
}

/// `hand.urdf` for a `<robot>` document, else `hand.xml`.
fn default_name(description: &[u8]) -> String {
    let head = String::from_utf8_lossy(&description[..description.len().min(4096)]);
    if head.contains("<robot") {
        "hand.urdf".into()
    } else {
        "hand.xml".into()
    }
}

/// The multipart form of `POST /v1/hands` (documents the route; the handler reads the parts
/// itself).
#[derive(utoipa::ToSchema)]
pub struct HandUploadForm {
    /// The URDF or MJCF document.
    #[schema(value_type = FileBody)]
    pub description: Vec<u8>,
    /// The files the description refers to, each part's file name the path it uses.
    #[schema(value_type = Vec<FileBody>, required = false)]
    pub meshes: Vec<Vec<u8>>,
}

/// Upload a hand description.
#[utoipa::path(
    post,
    path = "/v1/hands",
    operation_id = "create_hand",
    tag = "hands",
    params(HandQuery),
    request_body(
        description = "The URDF or MJCF document as the body, or multipart/form-data with a \
            `description` part and any number of `meshes` parts whose file names are the paths \
            the description refers to (relative, or the part after `package://NAME/`)",
        content(
            (FileBody = "application/xml"),
            (HandUploadForm = "multipart/form-data")
        )
    ),
    responses(
        (status = 201, description = "Stored; the inspect-hand report", body = Asset),
        (status = 400, description = "Empty or malformed body", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 413, description = "Over max_body_bytes", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 422, description = "Not a usable hand (names the joint, link or geom)", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn create(
    State(state): State<SharedState>,
    tenant: Tenant,
    QueryOrProblem(query): QueryOrProblem<HandQuery>,
    request: Request,
) -> ApiResult<(StatusCode, Json<Asset>)> {
    let limit = state.limits.max_body_bytes;
    let mut description: Option<(String, Bytes)> = None;
    let mut meshes = Vec::new();
    if is_multipart(request.headers()) {
        let mut multipart = Multipart::from_request(request, &state)
            .await
            .map_err(|e| Problem::malformed(format!("malformed multipart body: {e}")))?;
        while let Some(field) = multipart
            .next_field()
            .await
            .map_err(|e| multipart_problem(&e, limit))?
        {
            let part = field.name().unwrap_or("").to_owned();
            let file_name = field.file_name().map(str::to_owned);
            let bytes = field
                .bytes()
                .await
                .map_err(|e| multipart_problem(&e, limit))?;
            match part.as_str() {
                "description" => {
                    let name = file_name
                        .or(query.name.clone())
                        .unwrap_or_else(|| default_name(&bytes));
                    description = Some((name, bytes));
                }
                "meshes" => meshes.push(UploadedFile {
                    name: file_name
                        .ok_or_else(|| Problem::invalid("every 'meshes' part needs a file name"))?,
                    bytes: bytes.to_vec(),
                }),
                other => {
                    return Err(Problem::invalid(format!(
                        "unknown part '{other}' (expected 'description' and 'meshes')"
                    )));
                }
            }
        }
    } else {
        let bytes = body_or_problem(Bytes::from_request(request, &state).await, limit)?;
        let name = query.name.clone().unwrap_or_else(|| default_name(&bytes));
        description = Some((name, bytes));
    }
    let (name, bytes) = description
        .ok_or_else(|| Problem::invalid("the multipart body has no 'description' part"))?;
    let root_link = query.root_link;
    let allow_unsupported = query.allow_unsupported.unwrap_or(false);
    let asset = state
        .compute(move |s| {
            Ok(s.catalog.add_hand(
                tenant.name(),
                &name,
                &bytes,
                &meshes,
                root_link,
                allow_unsupported,
            )?)
        })
        .await?;
    tracing::info!(hand = %asset.id, name = %asset.name, "hand stored");
    Ok((StatusCode::CREATED, Json(asset)))
}

/// List hands: built-ins (id = name) then uploads, without reports.
#[utoipa::path(
    get,
    path = "/v1/hands",
    operation_id = "list_hands",
    tag = "hands",
    params(PageQuery),
    responses(
        (status = 200, description = "One page of hands (a `Link: rel=\"next\"` header when more follow)", body = [Asset]),
        (status = 400, description = "Unknown cursor", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 422, description = "Over max_page_size", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn list(
    State(state): State<SharedState>,
    tenant: Tenant,
    QueryOrProblem(query): QueryOrProblem<PageQuery>,
) -> ApiResult<axum::response::Response> {
    super::list_assets(&state, AssetKind::Hand, tenant, query).await
}

/// One hand with its inspect-hand report.
#[utoipa::path(
    get,
    path = "/v1/hands/{id}",
    operation_id = "get_hand",
    tag = "hands",
    params(("id" = String, Path, description = "Hand id or built-in name")),
    responses(
        (status = 200, description = "The hand", body = Asset),
        (status = 404, description = "Unknown id", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn get(
    State(state): State<SharedState>,
    tenant: Tenant,
    Path(id): Path<String>,
) -> ApiResult<Json<Asset>> {
    super::get_asset(&state, AssetKind::Hand, tenant, id).await
}

/// Deletes an uploaded hand and frees its files; refused while a job that has not ended
/// uses it, and for the built-ins.
#[utoipa::path(
    delete,
    path = "/v1/hands/{id}",
    operation_id = "delete_hand",
    tag = "hands",
    params(("id" = String, Path, description = "Hand id")),
    responses(
        (status = 204, description = "Deleted"),
        (status = 404, description = "Unknown id", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 409, description = "Used by a job that has not ended, or a built-in", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn delete(
    State(state): State<SharedState>,
    tenant: Tenant,
    Path(id): Path<String>,
) -> ApiResult<StatusCode> {
    super::delete_asset(&state, AssetKind::Hand, tenant, id).await
}
