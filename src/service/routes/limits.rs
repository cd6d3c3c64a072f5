//! `GET /v1/limits`: every bound a request is checked against, with its value, so a client can
//! stay within them instead of learning them from 4xx answers.

use axum::Json;
use axum::extract::State;
use serde::Serialize;
use utoipa::ToSchema;

use crate::hand::{
    FileConfinement, MAX_COLLISION_SHAPES, MAX_INCLUDES, MAX_JOINTS, MAX_LINKS, MAX_MESH_TRIANGLES,
    MAX_XML_DEPTH, MAX_XML_ELEMENTS, MAX_XML_TEXT_ATTRIBUTE_BYTES,
};
use crate::quality::{
    CHARACTERISTIC_LENGTH_RANGE_M, MAX_CONE_EDGES, MAX_FRICTION, MAX_LEVER_ARM_LENGTHS,
};
use crate::service::routes::MAX_PAGE_SIZE;
use crate::service::{Limits, SharedState};
use crate::sim::{
    DENSITY_RANGE_KG_M3, DT_RANGE_S, MASS_RANGE_KG, MAX_APPROACH_S, MAX_APPROACH_WAYPOINTS,
    MAX_DROP_STEPS, MAX_GRAVITY_M_S2, MAX_PHASE_S, MAX_SOLVER_ITERATIONS, MAX_SUBSTEPS_PER_GRASP,
};
use crate::synth::MAX_OBJECT_SAMPLES;

/// One bound.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Limit {
    /// Its name, as problem documents give it in `limit` where they name one.
    pub name: &'static str,
    /// Its value, in `unit`.
    pub value: f64,
    /// `bytes`, `count`, `s`, `steps`, `levels`, `files`, `kg`, `kg/m³`, `m/s²`, `m` or
    /// `ratio` (dimensionless).
    pub unit: &'static str,
    /// What it bounds.
    pub bounds: &'static str,
    /// The `holdfast serve` flag that sets it; none for the bounds built into the library.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub flag: Option<&'static str>,
}

/// Every bound, those `serve` sets first.
pub fn limits(limits: &Limits) -> Vec<Limit> {
    let served = |name, value: usize, unit, bounds, flag| Limit {
        name,
        value: value as f64,
        unit,
        bounds,
        flag: Some(flag),
    };
    let fixed = |name, value: f64, unit, bounds| Limit {
        name,
        value,
        unit,
        bounds,
        flag: None,
    };
    let confinement = FileConfinement::new("");
    vec![
        served(
            "max_body_bytes",
            limits.max_body_bytes,
            "bytes",
            "a request body (413)",
            "--max-body-bytes",
        ),
        served(
            "max_json_bytes",
            limits.max_json_bytes,
            "bytes",
            "a JSON request body: jobs, quality requests (413)",
            "--max-json-bytes",
        ),
        served(
            "max_triangles",
            limits.max_triangles,
            "count",
            "triangles of an uploaded mesh (413)",
            "--max-triangles",
        ),
        served(
            "max_grasps_per_job",
            limits.max_grasps_per_job,
            "count",
            "grasps a job synthesizes or validates (422)",
            "--max-grasps-per-job",
        ),
        served(
            "max_sampler_steps",
            limits.max_sampler_steps,
            "steps",
            "annealing, estimate-refinement and margin-refinement steps of a chain, each (422)",
            "--max-sampler-steps",
        ),
        served(
            "max_queued_jobs",
            limits.max_queued_jobs,
            "count",
            "jobs waiting to run (429)",
            "--max-queued-jobs",
        ),
        served(
            "max_quality_contacts",
            limits.max_quality_contacts,
            "count",
            "contacts of a quality request (422)",
            "--max-quality-contacts",
        ),
        served(
            "max_event_streams",
            limits.max_event_streams,
            "count",
            "job event streams open at once (429)",
            "--max-event-streams",
        ),
        served(
            "max_connections",
            limits.max_connections,
            "count",
            "connections open at once (more wait to be accepted)",
            "--max-connections",
        ),
        served(
            "idle_timeout_s",
            limits.idle_timeout_s,
            "s",
            "time without traffic after which a connection is closed",
            "--idle-timeout-s",
        ),
        served(
            "header_timeout_s",
            limits.header_timeout_s,
            "s",
            "time a request's headers may take to arrive (the connection is closed)",
            "--header-timeout-s",
        ),
        served(
            "request_timeout_s",
            limits.request_timeout_s,
            "s",
            "time a request may take until its response starts (408)",
            "--request-timeout-s",
        ),
        served(
            "max_job_seconds",
            limits.max_job_seconds,
            "s",
            "one run of a job, and a request's deadline_s (422; a run past it fails)",
            "--max-job-seconds",
        ),
        fixed(
            "max_page_size",
            MAX_PAGE_SIZE as f64,
            "count",
            "items of one listing page, ?limit= (422)",
        ),
        fixed(
            "max_cone_edges",
            MAX_CONE_EDGES as f64,
            "count",
            "friction-cone edges of Q1 (422)",
        ),
        fixed(
            "max_object_samples",
            MAX_OBJECT_SAMPLES as f64,
            "count",
            "energy.object_samples (422)",
        ),
        fixed(
            "max_xml_depth",
            MAX_XML_DEPTH as f64,
            "levels",
            "element nesting of a hand description (422)",
        ),
        fixed(
            "max_xml_elements",
            MAX_XML_ELEMENTS as f64,
            "count",
            "elements of a hand description, its includes counted (422)",
        ),
        fixed(
            "max_xml_text_attribute_bytes",
            MAX_XML_TEXT_ATTRIBUTE_BYTES as f64,
            "bytes",
            "a name, reference or path attribute of a hand description (422)",
        ),
        fixed(
            "max_includes",
            MAX_INCLUDES as f64,
            "files",
            "MJCF includes of a hand description (422)",
        ),
        fixed(
            "max_links",
            MAX_LINKS as f64,
            "count",
            "links of a hand description (422)",
        ),
        fixed(
            "max_joints",
            MAX_JOINTS as f64,
            "count",
            "joints of a hand description (422)",
        ),
        fixed(
            "max_collision_shapes",
            MAX_COLLISION_SHAPES as f64,
            "count",
            "collision shapes of a hand description (422)",
        ),
        fixed(
            "max_hand_mesh_triangles",
            MAX_MESH_TRIANGLES as f64,
            "count",
            "triangles of one collision mesh of a hand (422)",
        ),
        fixed(
            "max_hand_file_bytes",
            confinement.max_file_bytes as f64,
            "bytes",
            "each file an uploaded hand reads (422)",
        ),
        fixed(
            "max_hand_total_bytes",
            confinement.max_total_bytes as f64,
            "bytes",
            "all files an uploaded hand reads (422)",
        ),
        fixed(
            "max_phase_s",
            MAX_PHASE_S,
            "s",
            "settle_s, release_s and trial_s of a protocol, each (422)",
        ),
        fixed(
            "min_dt_s",
            DT_RANGE_S[0],
            "s",
            "the protocol's dt_s, from below (422)",
        ),
        fixed(
            "max_dt_s",
            DT_RANGE_S[1],
            "s",
            "the protocol's dt_s, from above (422)",
        ),
        fixed(
            "max_solver_iterations",
            MAX_SOLVER_ITERATIONS as f64,
            "count",
            "solver_iterations and solver_pgs_iterations, each (422)",
        ),
        fixed(
            "max_drop_steps",
            MAX_DROP_STEPS as f64,
            "steps",
            "drop_steps of the drop protocols (422)",
        ),
        fixed(
            "max_approach_waypoints",
            MAX_APPROACH_WAYPOINTS as f64,
            "count",
            "approach_waypoints per leg (422)",
        ),
        fixed(
            "max_approach_s",
            MAX_APPROACH_S,
            "s",
            "the approach, both legs (422)",
        ),
        fixed(
            "max_substeps_per_grasp",
            MAX_SUBSTEPS_PER_GRASP as f64,
            "steps",
            "solver substeps of one grasp's protocol, all phases (422)",
        ),
        fixed(
            "min_object_mass_kg",
            MASS_RANGE_KG[0],
            "kg",
            "a job's mass and the protocol's object_mass_kg, from below (422)",
        ),
        fixed(
            "max_object_mass_kg",
            MASS_RANGE_KG[1],
            "kg",
            "a job's mass and the protocol's object_mass_kg, from above (422)",
        ),
        fixed(
            "min_density_kg_m3",
            DENSITY_RANGE_KG_M3[0],
            "kg/m³",
            "object_density_kg_m3 and link_density_kg_m3, from below (422)",
        ),
        fixed(
            "max_density_kg_m3",
            DENSITY_RANGE_KG_M3[1],
            "kg/m³",
            "object_density_kg_m3 and link_density_kg_m3, from above (422)",
        ),
        fixed(
            "max_gravity_m_s2",
            MAX_GRAVITY_M_S2,
            "m/s²",
            "the protocol's gravity_m_s2 (422)",
        ),
        fixed(
            "max_friction",
            MAX_FRICTION,
            "ratio",
            "a job's or quality request's mu and the protocol's friction (422)",
        ),
        fixed(
            "min_characteristic_length_m",
            CHARACTERISTIC_LENGTH_RANGE_M[0],
            "m",
            "a quality request's characteristic_length, from below (422)",
        ),
        fixed(
            "max_characteristic_length_m",
            CHARACTERISTIC_LENGTH_RANGE_M[1],
            "m",
            "a quality request's characteristic_length, from above (422)",
        ),
        fixed(
            "max_lever_arm_lengths",
            MAX_LEVER_ARM_LENGTHS,
            "ratio",
            "a quality contact's distance from the torque origin, in characteristic lengths (422)",
        ),
    ]
}

/// Every bound a request is checked against, with the `serve` flag that sets it if any.
#[utoipa::path(
    get,
    path = "/v1/limits",
    operation_id = "get_limits",
    tag = "operations",
    responses((status = 200, description = "The bounds", body = [Limit]))
)]
pub async fn get(State(state): State<SharedState>) -> Json<Vec<Limit>> {
    Json(limits(&state.limits))
}
