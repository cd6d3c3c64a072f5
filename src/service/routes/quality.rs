//! `POST /v1/quality`: exact force-closure metrics of a contact set, as `holdfast quality`
//! computes them. Computed on the blocking pool behind the CPU permits, so a burst of quality
//! requests queues there instead of starving the runtime.

use axum::Json;
use axum::extract::{Request, State};
use axum::http::StatusCode;
use serde::Deserialize;
use serde_json::Value;
use utoipa::ToSchema;

use crate::jobs::quality_document;
use crate::quality::{ContactRecord, ContactsInput, DEFAULT_CONE_EDGES, DEFAULT_FRICTION};
use crate::service::SharedState;
use crate::service::problem::{ApiResult, Problem, ProblemDocument};

use super::json_body;

/// `POST /v1/quality` body: the `holdfast quality` contacts file plus its options.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({
    "contacts": [
        {"point": [0.05, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0]},
        {"point": [-0.025, 0.0433, 0.0], "normal": [0.5, -0.866, 0.0]},
        {"point": [-0.025, -0.0433, 0.0], "normal": [0.5, 0.866, 0.0]}
    ],
    "characteristic_length": 0.05, "mu": 0.6
}))]
pub struct QualityRequest {
    /// Contacts `{"point": [x, y, z] (m), "normal": [x, y, z]}`, normals into the object.
    #[schema(value_type = Vec<Object>)]
    pub contacts: Vec<ContactRecord>,
    /// Characteristic length L (m; default: the object's, else 1).
    #[serde(default)]
    pub characteristic_length: Option<f64>,
    /// Object id or built-in name: supplies L and the torque origin (its centre of mass).
    #[serde(default)]
    pub object: Option<String>,
    /// Coulomb friction coefficient (default 0.6).
    #[serde(default)]
    pub mu: Option<f64>,
    /// Friction-cone edges for the Ferrari–Canny metric (default 8).
    #[serde(default)]
    pub edges: Option<usize>,
}

/// Exact metrics of a contact set.
#[utoipa::path(
    post,
    path = "/v1/quality",
    operation_id = "compute_quality",
    tag = "quality",
    request_body = QualityRequest,
    responses(
        (status = 200, description = "force_closure, margin, min_friction, epsilon_q1, hull_volume, fc_estimate, rank (as `holdfast quality`)", body = Object),
        (status = 400, description = "Malformed JSON", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 415, description = "Not application/json", body = ProblemDocument, content_type = "application/problem+json"),
        (status = 422, description = "Invalid contacts (names the contact) or unknown object", body = ProblemDocument, content_type = "application/problem+json"),
    )
)]
pub async fn quality(
    State(state): State<SharedState>,
    tenant: crate::service::auth::Tenant,
    request: Request,
) -> ApiResult<Json<Value>> {
    let req: QualityRequest = json_body(&state, request).await?;
    let max = state.limits.max_quality_contacts;
    if req.contacts.len() > max {
        return Err(Problem::limit_exceeded(
            StatusCode::UNPROCESSABLE_ENTITY,
            "max_quality_contacts",
            max as u64,
            format!("{} contacts exceed the limit of {max}", req.contacts.len()),
        ));
    }
    let doc = state
        .compute(move |s| {
            let object = match &req.object {
                Some(id) => {
                    if !s
                        .catalog
                        .exists(crate::store::AssetKind::Object, id, tenant.name())?
                    {
                        return Err(Problem::invalid(format!("unknown object '{id}'")));
                    }
                    Some(s.catalog.object(id)?)
                }
                None => None,
            };
            let input = ContactsInput {
                contacts: req.contacts,
                characteristic_length: req.characteristic_length,
            };
            Ok(quality_document(
                &input,
                object.as_deref(),
                req.mu.unwrap_or(DEFAULT_FRICTION),
                req.edges.unwrap_or(DEFAULT_CONE_EDGES),
            )?)
        })
        .await?;
    Ok(Json(doc))
}
