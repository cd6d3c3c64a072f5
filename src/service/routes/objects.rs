//! `/v1/objects`: upload a mesh (raw OBJ/STL/PLY body, or multipart with a `mesh` part), list
//! objects (built-ins first), read one with its inspect-object report.

use axum::Json;
use axum::body::Bytes;
use axum::extract::{FromRequest, Multipart, Path, Request, State};
use axum::http::StatusCode;
use serde::Deserialize;
use utoipa::IntoParams;

use crate::jobs::catalog::{Asset, Catalog};
use crate::mesh::{MeshFormat, MeshScale, MeshUnits};
use crate::service::SharedState;
use crate::service::auth::Tenant;
use crate::service::problem::{ApiResult, Problem, ProblemDocument};
use crate::store::AssetKind;

use super::{
    FileBody, PageQuery, QueryOrProblem, body_or_problem, content_type, is_multipart,
    multipart_problem,
};

/// Query of a raw upload.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct UploadQuery {
    /// File name of the upload (its extension may give the format), e.g. `cup.stl`.
    pub name: Option<String>,
    /// Mesh format `obj`, `stl` or `ply` (overrides the content type).
    pub format: Option<String>,
    /// Units of the mesh's coordinates: `m` (default), `cm` or `mm`.
    pub units: Option<String>,
    /// Metres per unit of the mesh's coordinates (e.g. 0.001 for millimetres); give this or
    /// `units`.
    pub scale: Option<f64>,
}

impl UploadQuery {
    /// The scale `units` or `scale` give (1 without either).
    fn mesh_scale(&self) -> Result<MeshScale, Problem> {
        let units = self
            .units
            .as_deref()
            .map(MeshUnits::parse)
            .transpose()
            .map_err(Problem::from)?;
        MeshScale::new(self.scale, units).map_err(Problem::from)
    }
}

fn format_named(name: &str) -> Option<MeshFormat> {
    match name.to_ascii_lowercase().as_str() {
        "obj" => Some(MeshFormat::Obj),
        "stl" => Some(MeshFormat::Stl),
        "ply" => Some(MeshFormat::Ply),
        _ => None,
    }
}

/// The format a media type names (`model/obj`, `model/stl`, `application/sla`, `model/x-ply`, ...).
fn format_of_media_type(media: &str) -> Option<MeshFormat> {
    match media {
        "model/obj" | "text/x-obj" | "application/x-tgif" => Some(MeshFormat::Obj),
        "model/stl"
        | "model/x.stl-binary"
        | "model/x.stl-ascii"
        | "application/sla"
        | "application/vnd.ms-pki.stl" => Some(MeshFormat::Stl),
        "model/ply" | "model/x-ply" | "application/ply" | "text/x-ply" => Some(MeshFormat::Ply),
        _ => None,
    }
}

fn format_of_name(name: &str) -> Option<MeshFormat> {
    MeshFormat::from_path(std::path::Path::new(name)).ok()
}

fn unknown_format(what: &str) -> Problem {
    Problem::new(
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
        "unsupported_media_type",
        "unknown mesh format",
        format!(
            "cannot tell the mesh format of {what}: send Content-Type model/obj, model/stl or \
             model/x-ply, a ?format=obj|stl|ply, or a file name ending in .obj, .stl or .ply"
        ),
    )
}

/// The mesh bytes, their file name and format from a raw or multipart request.
async fn read_upload(
    state: &SharedState,
    query: UploadQuery,
    request: Request,
) -> ApiResult<(Bytes, String, MeshFormat)> {
    let limit = state.limits.max_body_bytes;
    let forced = match &query.format {
        Some(f) => Some(format_named(f).ok_or_else(|| {
            Problem::invalid(format!("unknown format '{f}' (known: obj, stl, ply)"))
        })?),
        None => None,
    };
    if is_multipart(request.headers()) {
        let mut multipart = Multipart::from_request(request, state)
            .await
            .map_err(|e| Problem::malformed(format!("malformed multipart body: {e}")))?;
        while let Some(field) = multipart
            .next_field()
            .await
            .map_err(|e| multipart_problem(&e, limit))?
        {
            if field.name() != Some("mesh") {
                continue;
            }
            let name = field
                .file_name()
                .map(str::to_owned)
                .or(query.name.clone())
                .unwrap_or_else(|| "mesh".to_owned());
            let media = field.content_type().map(str::to_ascii_lowercase);
            let format = forced
                .or_else(|| format_of_name(&name))
                .or_else(|| media.as_deref().and_then(format_of_media_type))
                .ok_or_else(|| unknown_format(&format!("part 'mesh' ({name})")))?;
            let bytes = field
                .bytes()
                .await
                .map_err(|e| multipart_problem(&e, limit))?;
            return Ok((bytes, name, format));
        }
        return Err(Problem::invalid(
            "the multipart body has no part named 'mesh'",
        ));
    }
    let media = content_type(request.headers());
    let format = forced
        .or_else(|| format_of_media_type(&media))
        .or_else(|| query.name.as_deref().and_then(format_of_name))
        .ok_or_else(|| unknown_format(&format!("a body of type '{media}'")))?;
    let bytes = body_or_problem(Bytes::from_request(request, state).await, limit)?;
    let name = query
        .name
        .unwrap_or_else(|| format!("object.{}", format.name()));
    Ok((bytes, name, format))
}

/// The multipart form of `POST /v1/objects` (documents the route; the handler reads the
/// parts itself).
#[derive(utoipa::ToSchema)]
pub struct ObjectUploadForm {
    /// The mesh file; its file name (`.obj`, `.stl`, `.ply`) or Content-Type gives the format.
    #[schema(value_type = FileBody)]
    pub mesh: Vec<u8>,
}

/// Upload an object mesh.
#[utoipa::path(
    post,
    path = "/v1/objects",
    operation_id = "create_object",
    tag = "objects",
    params(UploadQuery),
    request_body(
        description = "The mesh file as the body (Content-Type model/obj, model/stl or model/x-ply), \
            or multipart/form-data with a `mesh` part",
        content(
            (FileBody = "model/obj"),
            (FileBody = "model/stl"),
            (FileBody = "model/x-ply"),
            (ObjectUploadForm = "multipart/form-data")
        )
    ),
    responses(
        (status = 201, description = "Stored; the inspect-object report", body = Asset),
        (status = 400, description = "Empty or malformed body", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 413, description = "Over max_body_bytes or max_triangles", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 415, description = "Unknown mesh format", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 422, description = "Not a usable mesh (names the face or vertex)", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn create(
    State(state): State<SharedState>,
    tenant: Tenant,
    QueryOrProblem(query): QueryOrProblem<UploadQuery>,
    request: Request,
) -> ApiResult<(StatusCode, Json<Asset>)> {
    // A bad scale is answered after the body is read (bounded), so the client reads the 422
    // instead of a reset.
    let scale = query.mesh_scale();
    let (bytes, name, format) = read_upload(&state, query, request).await?;
    let scale = scale?;
    let asset = state
        .compute(move |s| {
            let max = s.limits.max_triangles;
            let raw = Catalog::parse_mesh(&bytes, format, &name, max).map_err(|e| match e {
                Ok(triangles) => Problem::limit_exceeded(
                    StatusCode::PAYLOAD_TOO_LARGE,
                    "max_triangles",
                    max as u64,
                    format!("{name} has {triangles} triangles, over the limit of {max}"),
                ),
                Err(e) => Problem::from(e),
            })?;
            Ok(s.catalog
                .add_object(tenant.name(), &name, format, &bytes, (&raw, scale))?)
        })
        .await?;
    tracing::info!(object = %asset.id, name = %asset.name, "object stored");
    Ok((StatusCode::CREATED, Json(asset)))
}

/// List objects: built-ins (id = name) then uploads, without reports.
#[utoipa::path(
    get,
    path = "/v1/objects",
    operation_id = "list_objects",
    tag = "objects",
    params(PageQuery),
    responses(
        (status = 200, description = "One page of objects (a `Link: rel=\"next\"` header when more follow)", body = [Asset]),
        (status = 400, description = "Unknown cursor", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 422, description = "Over max_page_size", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn list(
    State(state): State<SharedState>,
    tenant: Tenant,
    QueryOrProblem(query): QueryOrProblem<PageQuery>,
) -> ApiResult<axum::response::Response> {
    super::list_assets(&state, AssetKind::Object, tenant, query).await
}

/// One object with its inspect-object report.
#[utoipa::path(
    get,
    path = "/v1/objects/{id}",
    operation_id = "get_object",
    tag = "objects",
    params(("id" = String, Path, description = "Object id or built-in name")),
    responses(
        (status = 200, description = "The object", body = Asset),
        (status = 404, description = "Unknown id", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn get(
    State(state): State<SharedState>,
    tenant: Tenant,
    Path(id): Path<String>,
) -> ApiResult<Json<Asset>> {
    super::get_asset(&state, AssetKind::Object, tenant, id).await
}

/// Deletes an uploaded object and frees its files; refused while a job that has not ended
/// uses it, and for the built-ins.
#[utoipa::path(
    delete,
    path = "/v1/objects/{id}",
    operation_id = "delete_object",
    tag = "objects",
    params(("id" = String, Path, description = "Object id")),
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
    super::delete_asset(&state, AssetKind::Object, tenant, id).await
}
