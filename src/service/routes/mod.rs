//! HTTP routes, one file per resource. Handlers parse and check the request, call the
//! catalog, queue or library off the async runtime, and answer JSON or a problem document.

pub mod hands;
pub mod health;
pub mod jobs;
pub mod limits;
pub mod objects;
pub mod pictures;
pub mod quality;

use axum::Router;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::http::StatusCode;
use axum::routing::{get, post};
use serde::de::DeserializeOwned;

use super::SharedState;
use super::auth::Tenant;
use super::problem::{ApiResult, Problem};
use crate::jobs::catalog::Asset;
use crate::store::AssetKind;
use axum::Json;

/// Every route of the service.
pub fn routes() -> Router<SharedState> {
    Router::new()
        .route("/v1/objects", post(objects::create).get(objects::list))
        .route(
            "/v1/objects/{id}",
            get(objects::get).delete(objects::delete),
        )
        .route("/v1/hands", post(hands::create).get(hands::list))
        .route("/v1/hands/{id}", get(hands::get).delete(hands::delete))
        .route("/v1/jobs", post(jobs::create).get(jobs::list))
        .route("/v1/jobs/{id}", get(jobs::get).delete(jobs::cancel))
        .route("/v1/jobs/{id}/result", get(jobs::result))
        .route("/v1/jobs/{id}/events", get(jobs::events))
        .route("/v1/jobs/{id}/grasps/{file}", get(pictures::grasp_picture))
        .route("/v1/jobs/{id}/report", get(pictures::report))
        .route("/v1/quality", post(quality::quality))
        .route("/v1/limits", get(limits::get))
        .route("/healthz", get(health::healthz))
        .route("/readyz", get(health::readyz))
        .route("/metrics", get(health::metrics))
        .route("/openapi.json", get(health::openapi))
}

/// A query string parsed as `T`, or a 400 problem naming what is wrong with it (axum's own
/// rejection is plain text).
pub struct QueryOrProblem<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> axum::extract::FromRequestParts<S> for QueryOrProblem<T> {
    type Rejection = Problem;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        state: &S,
    ) -> std::result::Result<Self, Problem> {
        axum::extract::Query::<T>::from_request_parts(parts, state)
            .await
            .map(|q| Self(q.0))
            .map_err(|e| Problem::malformed(format!("bad query string: {}", e.body_text())))
    }
}

/// The 405 problem of a route that exists without the request's method.
pub async fn method_not_allowed(request: axum::extract::Request) -> Problem {
    Problem::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method_not_allowed",
        "method not allowed",
        format!(
            "{} does not take {}",
            request.uri().path(),
            request.method()
        ),
    )
}

/// Items a listing returns when the query gives no `limit`.
pub const DEFAULT_PAGE_SIZE: usize = 100;
/// Most items one listing returns: 422 `max_page_size` above it.
pub const MAX_PAGE_SIZE: usize = 1000;

/// Query of a listing: one page of at most `limit` items after the cursor `after`.
#[derive(Debug, Default, serde::Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct PageQuery {
    /// Items in this page (default 100, at most 1000).
    pub limit: Option<usize>,
    /// The id of the last item of the previous page (the `Link: rel="next"` header of a page
    /// gives the next page's address).
    pub after: Option<String>,
}

impl PageQuery {
    /// The page size, or the 422 of `max_page_size`.
    pub fn size(&self) -> ApiResult<usize> {
        match self.limit {
            None => Ok(DEFAULT_PAGE_SIZE),
            Some(0) => Err(Problem::invalid("'limit' must be at least 1")),
            Some(n) if n > MAX_PAGE_SIZE => Err(Problem::limit_exceeded(
                StatusCode::UNPROCESSABLE_ENTITY,
                "max_page_size",
                MAX_PAGE_SIZE as u64,
                format!("'limit' {n} is over the largest page, {MAX_PAGE_SIZE} items"),
            )),
            Some(n) => Ok(n),
        }
    }
}

/// The 400 of a cursor that names nothing the caller can list.
pub fn unknown_cursor(after: Option<&str>) -> Problem {
    Problem::malformed(format!(
        "unknown cursor 'after={}': give the id of the last item of the previous page",
        after.unwrap_or_default()
    ))
}

/// A page of a listing at `path`: the items as a JSON array and, when more follow, a
/// `Link: <path?limit=N&after=LAST>; rel="next"` header (RFC 8288).
pub fn page<T: serde::Serialize>(
    path: &str,
    items: Vec<T>,
    last_id: Option<String>,
    limit: usize,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    let mut response = Json(items).into_response();
    if let Some(last) = last_id {
        let query = serde_urlencoded::to_string([("limit", limit.to_string()), ("after", last)])
            .expect("pairs of strings encode");
        if let Ok(link) =
            axum::http::HeaderValue::from_str(&format!("<{path}?{query}>; rel=\"next\""))
        {
            response
                .headers_mut()
                .insert(axum::http::header::LINK, link);
        }
    }
    response
}

/// One page of the objects or hands `tenant` sees (built-ins first), without reports.
pub async fn list_assets(
    state: &SharedState,
    kind: AssetKind,
    tenant: Tenant,
    query: PageQuery,
) -> ApiResult<axum::response::Response> {
    let limit = query.size()?;
    let (items, more) = state
        .blocking(move |s| {
            s.catalog
                .list(kind, tenant.name(), query.after.as_deref(), limit)?
                .ok_or_else(|| unknown_cursor(query.after.as_deref()))
        })
        .await?;
    let next = more.then(|| items.last().map(|a| a.id.clone())).flatten();
    let path = match kind {
        AssetKind::Object => "/v1/objects",
        AssetKind::Hand => "/v1/hands",
    };
    Ok(page(path, items, next, limit))
}

/// One object or hand with its report (loading a built-in's model the first time); 404 for
/// another tenant's.
pub async fn get_asset(
    state: &SharedState,
    kind: AssetKind,
    tenant: Tenant,
    id: String,
) -> ApiResult<Json<Asset>> {
    let asset = state
        .compute(move |s| {
            s.catalog
                .get(kind, &id, tenant.name())?
                .ok_or_else(|| Problem::not_found(kind.noun(), &id))
        })
        .await?;
    Ok(Json(asset))
}

/// Deletes an uploaded object or hand and its files: 204, 404 for an unknown id (or another
/// tenant's), 409 while a job that has not ended uses it or for a built-in.
pub async fn delete_asset(
    state: &SharedState,
    kind: AssetKind,
    tenant: Tenant,
    id: String,
) -> ApiResult<StatusCode> {
    use crate::jobs::catalog::DeleteRefusal;
    state
        .blocking(move |s| {
            s.catalog
                .delete(kind, &id, tenant.name())
                .map_err(|refusal| match refusal {
                    DeleteRefusal::Unknown => Problem::not_found(kind.noun(), &id),
                    DeleteRefusal::Builtin => {
                        Problem::conflict(format!("'{id}' is a built-in {}", kind.noun()))
                    }
                    DeleteRefusal::InUse { jobs } => Problem::conflict(format!(
                        "{} '{id}' is used by {jobs} job(s) that have not ended; cancel them or \
                     wait for them first",
                        kind.noun()
                    )),
                    DeleteRefusal::Store(e) => e.into(),
                })
        })
        .await?;
    Ok(StatusCode::NO_CONTENT)
}

/// The 413 problem of a body over `max_body_bytes`.
pub fn body_too_large(limit: usize) -> Problem {
    Problem::limit_exceeded(
        StatusCode::PAYLOAD_TOO_LARGE,
        "max_body_bytes",
        limit as u64,
        format!("the request body exceeds the limit of {limit} bytes"),
    )
}

/// A buffered body, or the problem of the rejection (413 naming `max_body_bytes` when the
/// body is over the limit that [`axum::extract::DefaultBodyLimit`] sets).
pub fn body_or_problem(
    body: std::result::Result<Bytes, BytesRejection>,
    limit: usize,
) -> ApiResult<Bytes> {
    body.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            body_too_large(limit)
        } else {
            Problem::malformed(format!("cannot read the request body: {}", e.body_text()))
        }
    })
}

/// Whether the request is `multipart/form-data`.
pub fn is_multipart(headers: &axum::http::HeaderMap) -> bool {
    content_type(headers).starts_with("multipart/form-data")
}

/// The request's media type, lower case, without parameters (`""` when absent).
pub fn content_type(headers: &axum::http::HeaderMap) -> String {
    headers
        .get(axum::http::header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .map(|v| {
            v.split(';')
                .next()
                .unwrap_or("")
                .trim()
                .to_ascii_lowercase()
        })
        .unwrap_or_default()
}

/// The problem of a failed multipart read (413 when over the body limit).
pub fn multipart_problem(e: &axum::extract::multipart::MultipartError, limit: usize) -> Problem {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        body_too_large(limit)
    } else {
        Problem::malformed(format!("malformed multipart body: {}", e.body_text()))
    }
}

/// The OpenAPI schema of a file sent as the whole request body (or as one multipart part):
/// its bytes as they are. Only documents the routes; the handlers read the raw body.
#[derive(utoipa::ToSchema)]
#[schema(value_type = String, format = Binary)]
pub struct FileBody(pub Vec<u8>);

/// Reads and parses a JSON request body (see [`parse_json`]): at most `max_json_bytes` are
/// read (413 naming it past them), and the parse runs on the blocking pool, since a large
/// body is CPU work that would stall every request sharing the runtime's threads.
pub async fn json_body<T: DeserializeOwned + Send + 'static>(
    state: &SharedState,
    request: axum::extract::Request,
) -> ApiResult<T> {
    // A JSON route takes JSON only: a web page can post `text/plain` to a service on
    // localhost without asking, but not `application/json`.
    let media = content_type(request.headers());
    if media != "application/json" {
        return Err(Problem::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported_media_type",
            "unsupported media type",
            format!(
                "this route takes application/json, not {}",
                if media.is_empty() {
                    "a body without a Content-Type"
                } else {
                    media.as_str()
                }
            ),
        ));
    }
    let limit = state.limits.max_json_bytes.min(state.limits.max_body_bytes);
    let body = axum::body::to_bytes(request.into_body(), limit)
        .await
        .map_err(|_| {
            let name = if state.limits.max_json_bytes < state.limits.max_body_bytes {
                "max_json_bytes"
            } else {
                "max_body_bytes"
            };
            Problem::limit_exceeded(
                StatusCode::PAYLOAD_TOO_LARGE,
                name,
                limit as u64,
                format!("the JSON body exceeds the limit of {limit} bytes"),
            )
        })?;
    state.blocking(move |_| parse_json(&body)).await
}

/// Parses a JSON body: syntax errors are 400 `malformed_request`, well-formed JSON of the
/// wrong shape (unknown or missing fields, wrong types or ranges) is 422; both name the line
/// and column, and a wrong value names its field's path (`protocol_params.trial_s`).
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> ApiResult<T> {
    use serde_json::error::Category;
    let problem = |e: serde_json::Error, path: Option<String>| {
        let at = path.map_or_else(String::new, |p| format!("'{p}': "));
        match e.classify() {
            Category::Syntax | Category::Eof | Category::Io => {
                Problem::malformed(format!("malformed JSON: {e}"))
            }
            Category::Data => Problem::invalid(format!("invalid request: {at}{e}")),
        }
    };
    let mut reader = serde_json::Deserializer::from_slice(bytes);
    let value = serde_path_to_error::deserialize(&mut reader).map_err(|e| {
        let path = e.path().to_string();
        problem(e.into_inner(), (path != ".").then_some(path))
    })?;
    reader.end().map_err(|e| problem(e, None))?;
    Ok(value)
}
