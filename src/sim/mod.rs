//! Physics validation in Rapier (rapier3d-f64 0.36): the protocols of [`protocol`] (their
//! rules, parameters and the table of versions), run on batches of grasps in parallel.
//!
//! Per grasp ([`validate_grasps`] runs them with rayon, one world per task, results in input
//! order and identical for any thread count):
//! 1. Pre-check: the deepest penetration of any hand collision shape into the object's
//!    simulation shape (its hull or convex decomposition; parry contact queries at the grasp
//!    pose). Deeper than `max_penetration_m` ⇒ `penetration`, not simulated.
//! 2. World: the object frame is the world frame; links joined by fixed joints form one rigid
//!    body; the hand's root link (and links welded to it) is fixed at the grasp pose, every
//!    subtree hanging from it (a finger) is a Rapier multibody on a fixed anchor there, one
//!    force-based PD motor per movable joint (coupling followers aim at the targets their
//!    leaders' targets imply; limited tendons and, on request, linear couplings are held);
//!    frictionless contacts between non-adjacent hand links apart at the grasp pose; the object
//!    is one dynamic body (compound of its convex hulls), sleeping disabled everywhere, Coulomb
//!    friction per contact point and, with `torsional_friction_m` > 0, torsional friction per
//!    contact patch (`soft_contact`).
//! 3. Squeeze: motor targets move past the grasp pose and the world settles without gravity,
//!    the object held in place so the fingers reach their forces without shoving it. No
//!    contact carrying force ⇒ `lost_contact`. Then the object is released and settles into
//!    the grasp, still without gravity; if it moves or turns past the hold thresholds
//!    meanwhile ⇒ `slipped` (phase `release`); if no contact carries force once it settled
//!    ⇒ `lost_contact` (phase `release`: the release pushed it off the hand). The contact set after the release (link, point,
//!    normal, forces, torsional moment) and its quality metrics are recorded.
//! 4. Trials, each from a clone of the squeezed world: gravity along ±x, ±y, ±z (object frame);
//!    a trial holds while the object stays within the hold limits, and ends early, held, once
//!    it is at rest in the hand or its drift is bounded. `drop` runs one −z trial. A world
//!    that explodes (a body quarantined by Rapier, out of bounds, or too fast) ⇒
//!    `unstable_simulation`.

pub mod protocol;
mod run;
mod world;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::grasp::GraspRecord;
use crate::hand::HandModel;
use crate::mesh::ObjectModel;
use crate::quality::QualityReport;

pub use protocol::{
    BodyParams, CURRENT_VERSION, ContactParams, EarlyEndParams, IntegrationParams, MotorParams,
    ProtocolHeader, ProtocolKind, ProtocolParams, ReportParams, SqueezeParams, StabilityParams,
    TrialParams, known_protocols, version_history,
};
pub use protocol::{
    DENSITY_RANGE_KG_M3, DT_RANGE_S, MASS_RANGE_KG, MAX_APPROACH_S, MAX_APPROACH_WAYPOINTS,
    MAX_DROP_STEPS, MAX_GRAVITY_M_S2, MAX_PHASE_S, MAX_SOLVER_ITERATIONS, MAX_SUBSTEPS_PER_GRASP,
};
pub use run::{Direction, Phase};

/// Why a grasp failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureReason {
    /// The pre-check found the hand deeper in the object than allowed; not simulated.
    Penetration,
    /// After the squeeze no hand contact carried force on the object.
    LostContact,
    /// The object moved or turned too far in a trial (`failed_trial` names the first).
    Slipped,
    /// A body became NaN/inf (Rapier quarantine) or left the bounding region.
    UnstableSimulation,
}

impl FailureReason {
    /// The reason as written in outputs (`penetration`, `lost_contact`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            FailureReason::Penetration => "penetration",
            FailureReason::LostContact => "lost_contact",
            FailureReason::Slipped => "slipped",
            FailureReason::UnstableSimulation => "unstable_simulation",
        }
    }
}

/// How a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrialEnd {
    /// Held: the object reached static equilibrium in the hand before the cap (v3's
    /// equilibrium end, see [`ProtocolParams`]).
    AtRest,
    /// Held: the object still drifted, but no faster than before and so slowly that the
    /// drift, extrapolated with a safety factor over the rest of the cap, stays within the
    /// hold limits (v4's bounded-drift end, see [`ProtocolParams`]).
    DriftBounded,
    /// Held for the whole trial.
    FullTime,
    /// Not held: the object moved or turned past the hold thresholds.
    Violated,
    /// Not held: a body became NaN/inf or left the bounding region.
    Unstable,
}

/// One gravity trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialResult {
    /// Load direction in the object frame: `+x`, `-x`, `+y`, `-y`, `+z`, `-z`.
    pub direction: Direction,
    /// Displacement of the object's centre of mass from the squeezed state (m), at the end
    /// of the trial or when it stopped.
    pub displacement_m: f64,
    /// Rotation of the object from the squeezed state (degrees), likewise.
    pub rotation_deg: f64,
    /// Whether the object held (and the simulation stayed stable) for the whole trial.
    pub held: bool,
    /// Steps simulated (fewer than the trial's when it stopped at a violation or at rest).
    pub steps: usize,
    /// How the trial ended.
    pub ended: TrialEnd,
    /// Sum of all hand contact forces (normal + friction) on the object (N), averaged over
    /// the last tenth of the trial's steps (a tenth of the cap, ending where the trial
    /// ended at rest; 0 when it stopped at a violation early); in a held trial it balances
    /// gravity: ≈ −m·g.
    pub contact_force_n: [f64; 3],
}

/// A hand–object contact after the squeeze, from the solver's impulses (object frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimContact {
    /// Hand link name.
    pub link: String,
    /// Contact point (m), midway between the two surfaces.
    pub point: [f64; 3],
    /// Unit normal into the object (the direction of the normal force on it).
    pub normal: [f64; 3],
    /// Normal force on the object (N): normal impulse of the step / dt.
    pub normal_force_n: f64,
    /// Friction force on the object (N).
    pub friction_force_n: [f64; 3],
    /// Torsional friction moment on the object about `normal` (N·m, counter-clockwise about
    /// the normal into the object; at most `torsional_friction_m` × the normal force); absent
    /// with point contacts (`torsional_friction_m` = 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torsional_moment_nm: Option<f64>,
}

/// The verdict and evidence for one grasp.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspResult {
    /// All trials held.
    pub success: bool,
    /// Why not, when not.
    pub failure_reason: Option<FailureReason>,
    /// The first failing phase: a trial direction (`+x`, ...), `squeeze` or `release`.
    pub failed_trial: Option<Phase>,
    /// Deepest penetration of the hand into the object at the grasp pose (m; 0 if none).
    pub max_penetration_m: f64,
    /// Motor targets of the squeeze (rad or m, configuration order; empty if not simulated).
    pub squeeze_targets: Vec<f64>,
    /// Joint values after the squeeze and release (rad or m, configuration order).
    pub squeezed_joints: Vec<f64>,
    /// Mass of the simulated object (kg; 0 when not simulated).
    pub object_mass_kg: f64,
    /// Trials in protocol order (empty when not reached).
    pub trials: Vec<TrialResult>,
    /// Contacts carrying force after the squeeze and release (the trials' starting state).
    /// When the release fails: those at the end of the squeeze, the object still held fixed.
    /// Their forces need not balance (the imbalance shoves the freed object out), and a link
    /// pressed into the fixed object can carry a runaway of kilonewtons, solver output rather
    /// than a grip. Empty when the squeeze ends unstable or without contact.
    pub contacts: Vec<SimContact>,
    /// Quality metrics of the contact set (normals into the object, μ = the protocol's
    /// friction, torques about the object's centre of mass / its characteristic length).
    pub metrics: Option<QualityReport>,
    /// Simulation steps run for this grasp.
    pub steps: usize,
    /// What stood in for inputs the protocol expects in the grasp record and did not find
    /// there (the anchors' protocols; empty otherwise).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub stand_ins: Vec<StandIn>,
    /// Where the squeeze targets came from (absent when the protocol does not squeeze).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub squeeze_source: Option<SqueezeSource>,
    /// How unbalanced the squeeze left the held object: |Σ fᵢ| / Σ |fᵢ| over the hand's
    /// contact forces at the end of the squeeze, the object still fixed (dimensionless, 0 for
    /// forces that cancel, 1 for forces all one way). The release frees the object into that
    /// net force. Absent when the protocol holds no squeeze or it ends without contact.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub squeeze_imbalance: Option<f64>,
    /// The largest separation of the anchors of the hand's closed loops over every simulated
    /// step of the protocol, trials included (m). Absent for hands without loops and when
    /// nothing was simulated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_loop_gap_m: Option<f64>,
}

impl SimContact {
    /// The contact's force on the object (N): normal plus friction.
    pub fn force(&self) -> nalgebra::Vector3<f64> {
        nalgebra::Vector3::from(self.normal) * self.normal_force_n
            + nalgebra::Vector3::from(self.friction_force_n)
    }
}

/// |Σ fᵢ| / Σ |fᵢ| of `contacts`' forces; `None` when they carry no force.
pub fn net_force_ratio(contacts: &[SimContact]) -> Option<f64> {
    let total: f64 = contacts.iter().map(|c| c.force().norm()).sum();
    let net = contacts
        .iter()
        .fold(nalgebra::Vector3::zeros(), |sum, c| sum + c.force());
    (total > 0.0).then(|| net.norm() / total)
}

/// Where a result's squeeze targets came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SqueezeSource {
    /// The grasp record's `squeeze_joints` (synthesis writes a balanced squeeze there).
    Record,
    /// The protocol's squeeze rule from the grasp pose.
    Rule,
}

/// A rule that stands in for an input the protocol expects from the grasp record.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StandIn {
    /// No `squeeze_joints`: the protocol's squeeze rule from the grasp pose gave the squeeze.
    SqueezeRule,
    /// No `pregrasp_joints`: the grasp opened by the squeeze's offsets (2·grasp − squeeze).
    OpenedPregrasp,
}

/// Penetration statistics of the pre-check over a batch (m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PenetrationStats {
    /// Mean of the grasps' deepest penetration (m).
    pub mean_m: f64,
    /// Deepest penetration in the batch (m).
    pub max_m: f64,
    /// Grasps rejected by the pre-check.
    pub rejected: usize,
}

/// Batch summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BatchSummary {
    /// Number of grasps.
    pub count: usize,
    /// Fraction of grasps that succeeded (0–1; 0 for an empty batch).
    pub success_rate: f64,
    /// Per trial direction: the fraction of all grasps whose trial in that direction held
    /// (grasps that never reached the trials count as not held).
    pub per_direction_hold_rate: BTreeMap<String, f64>,
    /// Failed grasps counted by reason.
    pub failure_reasons: BTreeMap<String, usize>,
    /// Failed grasps counted by the phase that failed them: `precheck` (penetration),
    /// `approach`, `squeeze` (also no contact carrying force after it), `release`, or
    /// `trials` (any direction; `per_direction_hold_rate` splits them).
    #[serde(default)]
    pub failure_phases: BTreeMap<String, usize>,
    /// Pre-check penetration statistics.
    pub penetration: PenetrationStats,
    /// Mean number of force-carrying contacts after the squeeze.
    pub mean_contacts: f64,
    /// Total simulation steps.
    pub total_steps: usize,
}

/// The output of a validation run: `{"protocol", "summary", "results"}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValidationOutput {
    /// Protocol name, version and every parameter.
    pub protocol: ProtocolHeader,
    /// Batch summary.
    pub summary: BatchSummary,
    /// One result per input grasp, in input order.
    pub results: Vec<GraspResult>,
}

/// Runs `work` (typically the synthesis of the grasps about to be validated) while the
/// object's convex decomposition, which [`validate_grasps`] needs for a non-convex object and
/// `object` caches, is computed beside it on the rayon pool: the decomposition runs on one
/// core, so on its own it leaves the others idle, and beside parallel work it costs little
/// wall time. `work`'s result does not depend on it.
pub fn while_preparing_object<R: Send>(object: &ObjectModel, work: impl FnOnce() -> R + Send) -> R {
    rayon::join(work, || world::prepare_decomposition(object)).0
}

/// Validates `grasps` of `hand` on `object` with `protocol`, in parallel on the current rayon
/// pool (install a pool to choose the thread count; results do not depend on it).
/// `progress(done, total)` is called after each grasp; setting `cancel` stops the batch with
/// an error of kind [`ErrorKind::Cancelled`]. Errors name the grasp for bad records (unknown
/// joints) and reject invalid parameters.
pub fn validate_grasps(
    hand: &HandModel,
    object: &ObjectModel,
    grasps: &[GraspRecord],
    protocol: &ProtocolParams,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<ValidationOutput> {
    let object_of = vec![0; grasps.len()];
    validate_grasps_on(
        hand,
        &[object],
        &object_of,
        grasps,
        protocol,
        progress,
        cancel,
    )
}

/// [`validate_grasps`] for grasps made on different objects (the datasets' differently
/// scaled copies of one mesh): grasp `i` is validated on `objects[object_of[i]]`. One summary
/// over all of them, results in input order.
pub fn validate_grasps_on(
    hand: &HandModel,
    objects: &[&ObjectModel],
    object_of: &[usize],
    grasps: &[GraspRecord],
    protocol: &ProtocolParams,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<ValidationOutput> {
    protocol.validate_for_hand(!hand.loops.is_empty())?;
    assert_eq!(object_of.len(), grasps.len(), "one object index per grasp");
    let contexts = objects
        .iter()
        .map(|object| {
            Ok(run::Context {
                hand,
                object: world::ObjectBody::new(object, protocol)?,
                characteristic_length: object.characteristic_length(),
                params: protocol,
                cancel,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let done = AtomicUsize::new(0);
    let results: Vec<GraspResult> = grasps
        .par_iter()
        .zip(object_of)
        .enumerate()
        .map(|(i, (grasp, &object))| {
            if cancel.load(Ordering::Relaxed) {
                return Err(cancelled());
            }
            let result = run::validate_one(&contexts[object], grasp).map_err(|e| {
                if e.kind == ErrorKind::Cancelled {
                    e
                } else {
                    HoldfastError::new(e.kind, format!("grasp {i}: {}", e.message))
                }
            })?;
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, grasps.len());
            Ok(result)
        })
        .collect::<Result<_>>()?;
    Ok(ValidationOutput {
        protocol: protocol.header(),
        summary: summarize(&results, protocol),
        results,
    })
}

/// The nearest point of a hand link to the object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkDistance {
    /// Hand link name.
    pub link: String,
    /// Signed distance between link and object (m); negative: penetration depth.
    pub distance_m: f64,
    /// Nearest point on the link surface (m, object frame).
    pub point: [f64; 3],
    /// Outward unit normal of the object there.
    pub object_normal: [f64; 3],
}

/// Distances of the hand links closer than `max_distance` (m) to the object at root pose
/// `root` and configuration `q`, measured as the pre-check of `protocol` measures penetration
/// (hand collision shapes against the object's simulation shape).
pub fn link_object_distances(
    hand: &HandModel,
    object: &ObjectModel,
    root: &nalgebra::Isometry3<f64>,
    q: &[f64],
    max_distance: f64,
    protocol: &ProtocolParams,
) -> Result<Vec<LinkDistance>> {
    let mut poses = Vec::new();
    hand.forward_kinematics(root, q, &mut poses)?;
    let shape = world::object_compound(object, protocol.bodies.max_hull_vertices)?;
    Ok(run::link_proximities(hand, &shape, &poses, max_distance)
        .into_iter()
        .map(|p| LinkDistance {
            link: hand.links[p.link].name.clone(),
            distance_m: p.distance,
            point: p.point.into(),
            object_normal: p.object_normal.into(),
        })
        .collect())
}

pub(crate) fn cancelled() -> HoldfastError {
    HoldfastError::new(ErrorKind::Cancelled, "validation cancelled")
}

/// The phase that failed a grasp that did not hold, as [`BatchSummary::failure_phases`]
/// names it.
fn failure_phase(result: &GraspResult) -> &'static str {
    match (result.failed_trial, result.failure_reason) {
        (Some(Phase::Trial(_)), _) => "trials",
        (Some(phase), _) => phase.as_str(),
        (None, Some(FailureReason::Penetration)) => "precheck",
        // Checked at the squeeze's end: no contact carries force.
        (None, Some(FailureReason::LostContact)) => "squeeze",
        (None, Some(reason)) => reason.as_str(),
        (None, None) => "unknown",
    }
}

/// The batch summary of `results`.
pub fn summarize(results: &[GraspResult], protocol: &ProtocolParams) -> BatchSummary {
    let count = results.len();
    let rate = |n: usize| {
        if count == 0 {
            0.0
        } else {
            n as f64 / count as f64
        }
    };
    let per_direction_hold_rate = run::trial_directions(protocol)
        .iter()
        .map(|d| {
            let held = results
                .iter()
                .filter(|r| r.trials.iter().any(|t| t.direction == *d && t.held))
                .count();
            (d.as_str().to_string(), rate(held))
        })
        .collect();
    let mut failure_reasons = BTreeMap::new();
    for reason in results.iter().filter_map(|r| r.failure_reason) {
        *failure_reasons
            .entry(reason.as_str().to_string())
            .or_insert(0) += 1;
    }
    let mut failure_phases = BTreeMap::new();
    for result in results.iter().filter(|r| !r.success) {
        *failure_phases
            .entry(failure_phase(result).to_string())
            .or_insert(0) += 1;
    }
    let penetrations = results.iter().map(|r| r.max_penetration_m);
    BatchSummary {
        count,
        success_rate: rate(results.iter().filter(|r| r.success).count()),
        per_direction_hold_rate,
        failure_reasons,
        failure_phases,
        penetration: PenetrationStats {
            mean_m: if count == 0 {
                0.0
            } else {
                penetrations.clone().sum::<f64>() / count as f64
            },
            max_m: penetrations.fold(0.0, f64::max),
            rejected: results
                .iter()
                .filter(|r| r.failure_reason == Some(FailureReason::Penetration))
                .count(),
        },
        mean_contacts: if count == 0 {
            0.0
        } else {
            results.iter().map(|r| r.contacts.len()).sum::<usize>() as f64 / count as f64
        },
        total_steps: results.iter().map(|r| r.steps).sum(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn contact(normal: [f64; 3], force_n: f64, friction: [f64; 3]) -> SimContact {
        SimContact {
            link: "l".into(),
            point: [0.0; 3],
            normal,
            normal_force_n: force_n,
            friction_force_n: friction,
            torsional_moment_nm: None,
        }
    }

    #[test]
    fn net_force_ratio_is_zero_for_opposed_forces_and_one_for_aligned_ones() {
        let opposed = [
            contact([1.0, 0.0, 0.0], 2.0, [0.0; 3]),
            contact([-1.0, 0.0, 0.0], 2.0, [0.0; 3]),
        ];
        assert!(net_force_ratio(&opposed).unwrap() < 1e-15);
        let alone = [contact([0.0, 1.0, 0.0], 3.0, [0.0, 0.0, 0.5])];
        assert!((net_force_ratio(&alone).unwrap() - 1.0).abs() < 1e-15);
        // 3 N along x and 4 N along y: |(3, 4)| / (3 + 4) = 5 / 7.
        let right_angle = [
            contact([1.0, 0.0, 0.0], 3.0, [0.0; 3]),
            contact([0.0, 1.0, 0.0], 4.0, [0.0; 3]),
        ];
        assert!((net_force_ratio(&right_angle).unwrap() - 5.0 / 7.0).abs() < 1e-15);
        assert_eq!(
            net_force_ratio(&[contact([1.0, 0.0, 0.0], 0.0, [0.0; 3])]),
            None
        );
    }
}
