//! RFC 9457 problem details: every error the service answers is an `application/problem+json`
//! body `{"type", "title", "status", "detail", ...}`. Library errors keep their message (which
//! names the file, face, joint or link, as the CLI prints it) as `detail`, their kind as `kind`
//! and their file as `file`; an exceeded limit adds `limit` (its name) and `limit_value`.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

use crate::error::{ErrorKind, HoldfastError};

/// Media type of problem bodies.
pub const PROBLEM_JSON: &str = "application/problem+json";

/// A problem details answer: boxed, so results carrying one stay small.
#[derive(Debug, Clone)]
pub struct Problem(pub Box<ProblemDocument>);

impl std::ops::Deref for Problem {
    type Target = ProblemDocument;

    fn deref(&self) -> &ProblemDocument {
        &self.0
    }
}

impl Serialize for Problem {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        self.0.serialize(serializer)
    }
}

/// A problem details body (RFC 9457) with holdfast's extension members.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ProblemDocument {
    /// URI naming the problem type: `urn:holdfast:problem:<slug>`.
    #[serde(rename = "type")]
    pub type_uri: String,
    /// Short summary of the problem type.
    pub title: String,
    /// HTTP status code.
    pub status: u16,
    /// What went wrong in this occurrence, naming the offending element.
    pub detail: String,
    /// holdfast error kind (`parse`, `invalid_mesh`, `invalid_hand`, ...) for library errors.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<String>)]
    pub kind: Option<ErrorKind>,
    /// The (uploaded or built-in) file the problem concerns.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    /// Name of the limit that was exceeded (e.g. `max_triangles`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub limit: Option<String>,
    /// The configured value of that limit (bytes, triangles, grasps or jobs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub limit_value: Option<u64>,
}

/// Longest `detail` a problem carries (bytes): messages quote what the client sent, and a
/// 60 MB name must not come back as a 60 MB answer.
pub const MAX_DETAIL_BYTES: usize = 2048;

/// `detail` cut to [`MAX_DETAIL_BYTES`] at a character boundary, saying how much was cut.
fn bounded_detail(mut detail: String) -> String {
    if detail.len() <= MAX_DETAIL_BYTES {
        return detail;
    }
    let mut end = MAX_DETAIL_BYTES;
    while !detail.is_char_boundary(end) {
        end -= 1;
    }
    let cut = detail.len() - end;
    detail.truncate(end);
    detail.push_str(&format!("… ({cut} more bytes)"));
    detail
}

impl Problem {
    /// A problem of type `slug` with `status`, `title` and `detail` (cut to
    /// [`MAX_DETAIL_BYTES`]).
    pub fn new(
        status: StatusCode,
        slug: &str,
        title: impl Into<String>,
        detail: impl Into<String>,
    ) -> Self {
        Self(Box::new(ProblemDocument {
            type_uri: format!("urn:holdfast:problem:{slug}"),
            title: title.into(),
            status: status.as_u16(),
            detail: bounded_detail(detail.into()),
            kind: None,
            file: None,
            limit: None,
            limit_value: None,
        }))
    }

    /// 404: no resource `what` (object, hand, job) with this id or name.
    pub fn not_found(what: &str, id: &str) -> Self {
        Self::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("unknown {what}"),
            format!("no {what} with id or name '{id}'"),
        )
    }

    /// 400: the body is not well-formed (JSON syntax, multipart framing).
    pub fn malformed(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::BAD_REQUEST,
            "malformed_request",
            "malformed request",
            detail,
        )
    }

    /// 422: the body is well-formed but its content is unusable.
    pub fn invalid(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_argument",
            "invalid argument",
            detail,
        )
    }

    /// 409: the request conflicts with the resource's state (e.g. the result of a running job).
    pub fn conflict(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::CONFLICT, "conflict", "conflict", detail)
    }

    /// 503: the service is shutting down or not ready.
    pub fn unavailable(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "unavailable",
            "service unavailable",
            detail,
        )
    }

    /// 500: a fault of the service itself (storage, a worker that died).
    pub fn internal(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "internal error",
            detail,
        )
    }

    /// The limit `name` (configured value `value`) was exceeded: 413 for sizes of the request
    /// (body, triangles), 422 for the size of the work asked for (grasps, steps), 429 for the
    /// queue.
    pub fn limit_exceeded(
        status: StatusCode,
        name: &str,
        value: u64,
        detail: impl Into<String>,
    ) -> Self {
        let mut problem = Self::new(status, "limit_exceeded", "limit exceeded", detail);
        problem.0.limit = Some(name.to_string());
        problem.0.limit_value = Some(value);
        problem
    }

    /// The problem of a library error: 4xx by kind (500 for `io`: a fault of the service's own
    /// storage), the message as `detail`, the error's file as `file` (the catalog names
    /// uploads by their upload names, not their storage paths).
    pub fn from_error(error: &HoldfastError) -> Self {
        let (status, title) = match error.kind {
            ErrorKind::EmptyInput => (StatusCode::BAD_REQUEST, "empty input"),
            ErrorKind::Parse => (StatusCode::UNPROCESSABLE_ENTITY, "unparseable input"),
            ErrorKind::InvalidMesh => (StatusCode::UNPROCESSABLE_ENTITY, "invalid mesh"),
            ErrorKind::InvalidHand => (StatusCode::UNPROCESSABLE_ENTITY, "invalid hand"),
            ErrorKind::MissingFile => (StatusCode::UNPROCESSABLE_ENTITY, "missing file"),
            ErrorKind::InvalidArgument => (StatusCode::UNPROCESSABLE_ENTITY, "invalid argument"),
            ErrorKind::Cancelled => (StatusCode::CONFLICT, "cancelled"),
            ErrorKind::Crashed => (StatusCode::INTERNAL_SERVER_ERROR, "job crashed the server"),
            // The work asked for did not fit in the time the request (or the server) allows.
            ErrorKind::DeadlineExceeded => (StatusCode::UNPROCESSABLE_ENTITY, "deadline exceeded"),
            ErrorKind::Io => (StatusCode::INTERNAL_SERVER_ERROR, "storage error"),
        };
        let slug = serde_json::to_value(error.kind)
            .ok()
            .and_then(|v| v.as_str().map(str::to_owned))
            .unwrap_or_else(|| "error".to_string());
        let mut problem = Self::new(status, &slug, title, error.message.clone());
        problem.0.kind = Some(error.kind);
        problem.0.file = error.file.as_ref().map(|f| f.display().to_string());
        problem
    }

    /// What a client sees of this problem. A 500's detail and file are the server's own
    /// (storage paths, database messages): they go to the log, in the request's span (so
    /// under its `x-request-id`), and the body says only that. A job's crash record is about
    /// the job and stays as it is.
    pub fn for_client(mut self) -> Self {
        if self.status != StatusCode::INTERNAL_SERVER_ERROR.as_u16()
            || self.kind == Some(ErrorKind::Crashed)
        {
            return self;
        }
        tracing::error!(detail = %self.detail, file = ?self.file, "internal error");
        self.0.detail = INTERNAL_DETAIL.to_string();
        self.0.file = None;
        self
    }

    /// The HTTP status of this problem.
    pub fn status_code(&self) -> StatusCode {
        StatusCode::from_u16(self.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR)
    }
}

impl From<HoldfastError> for Problem {
    fn from(error: HoldfastError) -> Self {
        Self::from_error(&error)
    }
}

/// The detail of every 500 a client sees ([`Problem::for_client`]).
pub const INTERNAL_DETAIL: &str = "the service failed on its side; its log has the details under \
     this response's x-request-id";

impl IntoResponse for Problem {
    fn into_response(self) -> Response {
        let problem = self.for_client();
        let body = serde_json::to_vec(&*problem.0).expect("problems serialise");
        let mut response = (problem.status_code(), body).into_response();
        response
            .headers_mut()
            .insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
        response
    }
}

/// Result of a handler: a response or a problem.
pub type ApiResult<T> = std::result::Result<T, Problem>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn library_errors_map_to_4xx_and_keep_message_and_file() {
        let err = HoldfastError::new(ErrorKind::InvalidMesh, "face 7 refers to vertex 99")
            .in_file("cube.obj");
        let p = Problem::from_error(&err);
        assert_eq!(p.status, 422);
        assert_eq!(p.type_uri, "urn:holdfast:problem:invalid_mesh");
        assert_eq!(p.detail, "face 7 refers to vertex 99");
        assert_eq!(p.file.as_deref(), Some("cube.obj"));
        assert_eq!(
            Problem::from_error(&HoldfastError::new(ErrorKind::EmptyInput, "empty")).status,
            400
        );
        assert_eq!(
            Problem::from_error(&HoldfastError::new(ErrorKind::Io, "disk")).status,
            500
        );
    }

    /// A 500 reaches the client without the server's paths or database messages; 4xx
    /// problems keep their detail and file.
    #[test]
    fn internal_details_stay_in_the_log() {
        let err = HoldfastError::new(ErrorKind::Io, "database: disk I/O error at /srv/data/x.db")
            .in_file("/srv/data/holdfast.db");
        let p = Problem::from_error(&err).for_client();
        assert_eq!(p.status, 500);
        assert_eq!(p.detail, INTERNAL_DETAIL);
        assert!(p.file.is_none());
        let body = serde_json::to_string(&p).unwrap();
        assert!(
            !body.contains("/srv") && !body.contains("database"),
            "{body}"
        );
        let invalid = HoldfastError::new(ErrorKind::InvalidMesh, "face 7").in_file("cube.obj");
        let p = Problem::from_error(&invalid).for_client();
        assert_eq!(
            (p.detail.as_str(), p.file.as_deref()),
            ("face 7", Some("cube.obj"))
        );
    }

    #[test]
    fn limit_problems_name_the_limit() {
        let p = Problem::limit_exceeded(StatusCode::TOO_MANY_REQUESTS, "max_queued_jobs", 64, "x");
        let v = serde_json::to_value(&p).unwrap();
        assert_eq!(v["limit"], "max_queued_jobs");
        assert_eq!(v["limit_value"], 64);
        assert_eq!(v["status"], 429);
        assert!(v.get("kind").is_none());
    }

    #[test]
    fn long_details_are_cut_at_a_character_boundary() {
        let short = Problem::invalid("unknown hand 'x'");
        assert_eq!(short.detail, "unknown hand 'x'");
        let long = Problem::invalid(format!("unknown hand '{}'", "é".repeat(1_000_000)));
        assert!(
            long.detail.len() < MAX_DETAIL_BYTES + 64,
            "{}",
            long.detail.len()
        );
        assert!(long.detail.starts_with("unknown hand 'éé"));
        assert!(
            long.detail.ends_with(" more bytes)"),
            "{}",
            &long.detail[2000..]
        );
    }
}
