//! The acceptance filter and the grasp record of a finished chain.
//!
//! The seed's eq. 5.12 (‖G c‖ < 0.5, Σ d² < 0.02, E_pen < 0.02) is stated in the units of a
//! normalised object; in metres, with objects of 5–20 cm, we check the quantities the
//! validation protocol and the targets care about directly:
//! - force-closure estimate FC ≤ 0.5 (the seed's ‖G c‖ < 0.5 bounds the normal-cancellation
//!   residual ‖G n‖; we allow ‖G n‖² ≤ 0.5, i.e. an unbalanced net normal force below ~0.7 of
//!   one contact's, with torques scaled by the object's characteristic length);
//! - every contact within 5 mm of the surface (|d(xᵢ)| ≤ 0.005 m: the seed's Σ d² < 0.02 at
//!   a 10 cm object scale allows about 7 mm per contact);
//! - max penetration ≤ 2 mm, measured densely (every object sample's depth in the hand and
//!   dense hand surface samples' depth in the object), well below the validation pre-check's
//!   5 mm;
//! - max self-penetration (keypoint depth) ≤ 2 mm and joint/tendon violation ≤ 0.01 rad.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

use super::config::HandConfig;
use super::energy::{EnergyModel, EnergyTerms, pair_depth};
use super::sampler::{ChainResult, Verdict};
use super::squeeze::{LoadResponse, SqueezeParams, balanced_squeeze, surface_contacts};
use crate::grasp::{GraspContact, GraspRecord};
use crate::math::farthest_point_sampling;
use crate::mesh::SurfaceQuery;
use crate::quality::{WrenchScaling, force_closure_margin};

/// Thresholds of the acceptance filter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FilterParams {
    /// Largest force-closure estimate (dimensionless).
    pub max_force_closure: f64,
    /// Largest |d| of any contact to the surface (m).
    pub max_contact_distance: f64,
    /// Largest penetration depth between hand and object (m).
    pub max_penetration: f64,
    /// Largest self-penetration depth (m).
    pub max_self_penetration: f64,
    /// Largest joint-limit plus tendon violation (rad or m).
    pub max_joint_violation: f64,
    /// Smallest force-closure margin of the contacts the squeeze presses
    /// ([`GraspMetrics::squeeze_margin`], N/N); `None`: not checked.
    pub min_squeeze_margin: Option<f64>,
    /// Largest rotation (degrees) the record's squeeze lets the object turn under a load of
    /// its weight along any axis ([`LoadResponse::rotation_deg`]); `None`: not checked (nor
    /// without a squeeze).
    pub max_load_rotation_deg: Option<f64>,
}

impl Default for FilterParams {
    fn default() -> Self {
        Self {
            max_force_closure: 0.5,
            max_contact_distance: 0.005,
            max_penetration: 0.002,
            max_self_penetration: 0.002,
            max_joint_violation: 0.01,
            min_squeeze_margin: Some(0.1),
            max_load_rotation_deg: Some(0.5),
        }
    }
}

/// Exact-ish measurements of a grasp, beside its energy (what the filter decides on).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GraspMetrics {
    /// Deepest penetration between hand geometry and object (m), dense samples.
    pub max_penetration: f64,
    /// Deepest self-penetration at the keypoints (m).
    pub max_self_penetration: f64,
    /// Mean |d| of the contacts to the surface (m).
    pub mean_contact_distance: f64,
    /// Largest |d| of a contact to the surface (m).
    pub max_contact_distance: f64,
    /// Force-closure estimate (dimensionless).
    pub force_closure: f64,
    /// Joint-limit plus tendon violation (rad or m).
    pub joint_violation: f64,
    /// Fraction of accepted annealing proposals.
    pub acceptance: f64,
    /// Annealing-plus-refinement runs the grasp took (1 + restarts after failing the filter).
    pub runs: usize,
    /// Force-closure margin s* of the contacts the squeeze presses (one per rigid body within
    /// the squeeze's contact distance) at its friction, N per N of mean normal force; `None`
    /// when they have no equilibrium (or no contact at all).
    #[serde(default)]
    pub squeeze_margin: Option<f64>,
    /// Total normal force of the record's balanced squeeze (N): the requested grip, or less
    /// where effort limits bind; `None` without one.
    #[serde(default)]
    pub squeeze_grip_n: Option<f64>,
    /// How the object moves under the trials' loads while the record's squeeze holds it;
    /// `None` without a squeeze.
    #[serde(default)]
    pub load_response: Option<LoadResponse>,
    /// Whether the grasp is the margin refinement's result (the estimate refinement's
    /// failed the filter and the exact margin's passed, or every grasp is refined on it).
    #[serde(default)]
    pub margin_refined: bool,
}

impl FilterParams {
    /// Whether `metrics` pass.
    pub fn passes(&self, m: &GraspMetrics) -> bool {
        self.passes_geometry(m)
            && m.force_closure <= self.max_force_closure
            && self
                .min_squeeze_margin
                .is_none_or(|min| m.squeeze_margin.is_some_and(|s| s >= min))
            && (m.squeeze_grip_n.is_none() || self.passes_load(m))
    }

    /// Whether the load response of a grasp with a squeeze passes.
    pub(crate) fn passes_load(&self, m: &GraspMetrics) -> bool {
        self.load_rotation_passes(m.load_response.as_ref())
    }

    /// Whether a squeeze's `load` response passes (`None`: it has none).
    fn load_rotation_passes(&self, load: Option<&LoadResponse>) -> bool {
        self.max_load_rotation_deg
            .is_none_or(|max| load.is_some_and(|l| l.rotation_deg <= max))
    }

    /// Whether `metrics` pass every threshold but force closure's (the estimate and the
    /// squeeze margin).
    fn passes_geometry(&self, m: &GraspMetrics) -> bool {
        m.max_contact_distance <= self.max_contact_distance
            && m.max_penetration <= self.max_penetration
            && m.max_self_penetration <= self.max_self_penetration
            && m.joint_violation <= self.max_joint_violation
    }
}

/// s* of the contacts the squeeze presses, `touching` (see [`GraspMetrics::squeeze_margin`]),
/// at friction `mu`.
fn squeeze_margin(touching: &[GraspContact], mu: f64) -> Option<f64> {
    let contacts = surface_contacts(touching).filter(|c| !c.is_empty())?;
    force_closure_margin(&contacts, mu, &WrenchScaling::default())
        .ok()
        .filter(|s| s.is_finite())
}

/// Dense hand surface samples per link used to measure penetration into the object.
pub const PENETRATION_CHECK_SAMPLES_PER_LINK: usize = 128;

/// Hand surface samples (link, point in link frame) for the dense penetration check.
pub(crate) fn dense_hand_samples(model: &EnergyModel<'_>) -> Vec<Vec<Point3<f64>>> {
    (0..model.hand.links.len())
        .map(|l| {
            model
                .hand
                .surface_samples(l, PENETRATION_CHECK_SAMPLES_PER_LINK, 0xDE05E)
                .into_iter()
                .map(|s| s.point)
                .collect()
        })
        .collect()
}

/// The filter's verdict on the grasp `config` with contacts at candidate indices `contacts`
/// and energy terms `energy`: cheap necessary conditions on the energy terms first (joints,
/// Σ|d| ≤ contacts × the largest allowed |d|), then the measurements [`finish`] records, the
/// contacts' distances (four mesh queries, the commonest failure) before the dense
/// penetration, then force closure (the estimate, then the squeeze's margin, a cone
/// programme), and last the balanced squeeze's turn under the trials' loads. A grasp that
/// fails only on force closure is [`Verdict::FailsOnClosure`], the case the margin
/// refinement is for; one that turns too far is [`Verdict::FailsOnLoad`].
pub(crate) fn verdict(
    model: &EnergyModel<'_>,
    dense: &[Vec<Point3<f64>>],
    (filter, squeeze): (&FilterParams, &SqueezeParams),
    config: &HandConfig,
    contacts: &[usize],
    energy: &EnergyTerms,
) -> Verdict {
    if !(energy.joints <= filter.max_joint_violation
        && energy.distance <= contacts.len() as f64 * filter.max_contact_distance)
    {
        return Verdict::FailsOnGeometry;
    }
    let poses = link_poses(model, config);
    let contacts = contact_records(model, &poses, contacts);
    if contacts
        .iter()
        .any(|c| c.distance.abs() > filter.max_contact_distance)
    {
        return Verdict::FailsOnGeometry;
    }
    let depths = penetration_depths(model, dense, &poses);
    let metrics = metrics_of(&contacts, depths, energy, 0.0);
    if !filter.passes_geometry(&metrics) {
        return Verdict::FailsOnGeometry;
    }
    if metrics.force_closure > filter.max_force_closure {
        return Verdict::FailsOnClosure;
    }
    // The squeeze's contacts only when everything else passes.
    let judges_load = squeeze.enabled && filter.max_load_rotation_deg.is_some();
    if filter.min_squeeze_margin.is_none() && !judges_load {
        return Verdict::Passes;
    }
    let touching = touching_contacts(model, dense, &poses, squeeze.contact_distance_m);
    if let Some(min) = filter.min_squeeze_margin
        && squeeze_margin(&touching, squeeze.friction).is_none_or(|s| s < min)
    {
        return Verdict::FailsOnClosure;
    }
    if judges_load {
        let mut state = model.hand.new_state();
        model
            .hand
            .update_state(&config.root_pose(), &config.q, &mut state)
            .expect("configuration has the hand's dof");
        let balanced = balanced_squeeze(
            model.hand,
            &model.space,
            &state,
            &config.q,
            &touching,
            squeeze,
            &model.object.center_of_mass(),
        );
        // Without a squeeze the record has none to judge, as in `FilterParams::passes`.
        if let Some(b) = balanced
            && !filter.load_rotation_passes(b.load.as_ref())
        {
            return Verdict::FailsOnLoad;
        }
    }
    Verdict::Passes
}

/// The filter's measurements of a grasp (and its contacts as recorded): dense penetration,
/// self-penetration at the keypoints, contact distances; force closure and joints from
/// `energy`; `acceptance` as given.
fn measure(
    model: &EnergyModel<'_>,
    dense: &[Vec<Point3<f64>>],
    poses: &[Isometry3<f64>],
    contact_indices: &[usize],
    energy: &EnergyTerms,
    acceptance: f64,
) -> (GraspMetrics, Vec<GraspContact>) {
    let contacts = contact_records(model, poses, contact_indices);
    let depths = penetration_depths(model, dense, poses);
    let metrics = metrics_of(&contacts, depths, energy, acceptance);
    (metrics, contacts)
}

/// The link poses of `config` (world frame).
fn link_poses(model: &EnergyModel<'_>, config: &HandConfig) -> Vec<Isometry3<f64>> {
    let mut poses = Vec::new();
    model
        .hand
        .forward_kinematics(&config.root_pose(), &config.q, &mut poses)
        .expect("configuration has the hand's dof");
    poses
}

/// Samples of one rigid body's contact patch within this depth (m) of its closest one.
const PATCH_DEPTH_M: f64 = 0.001;

/// Points per rigid body's contact patch: enough for a flat pad to resist a moment.
const PATCH_POINTS: usize = 4;

/// Where the hand touches the object at link poses `poses`: for every rigid body (links
/// welded together) with dense surface samples within `max_distance` of the surface, its
/// contact patch (the samples within [`PATCH_DEPTH_M`] of its closest one), as up to
/// [`PATCH_POINTS`] record contacts spread over it. These are the patches a simulator
/// presses, whichever candidates the energy used.
pub(crate) fn touching_contacts(
    model: &EnergyModel<'_>,
    dense: &[Vec<Point3<f64>>],
    poses: &[Isometry3<f64>],
    max_distance: f64,
) -> Vec<GraspContact> {
    let hand = model.hand;
    let groups = hand.rigid_groups();
    let mut near: Vec<Vec<(usize, Point3<f64>, SurfaceQuery)>> = vec![Vec::new(); hand.links.len()];
    for (link, pose) in poses.iter().enumerate() {
        if !model.geometry.has_shapes(link) {
            continue;
        }
        let center = pose * model.geometry.sphere_center[link];
        if model.object.signed_distance(&center) > model.geometry.sphere_radius[link] + max_distance
        {
            continue;
        }
        for p in &dense[link] {
            let x = pose * p;
            let query = model.object.query(&x);
            if query.signed_distance <= max_distance {
                near[groups[link]].push((link, x, query));
            }
        }
    }
    let mut contacts = Vec::new();
    for samples in near.iter().filter(|s| !s.is_empty()) {
        let closest = samples
            .iter()
            .map(|(_, _, q)| q.signed_distance)
            .fold(f64::INFINITY, f64::min);
        let patch: Vec<_> = samples
            .iter()
            .filter(|(_, _, q)| q.signed_distance <= closest + PATCH_DEPTH_M)
            .collect();
        for i in farthest_point_sampling(&patch, |(_, x, _)| *x, PATCH_POINTS) {
            let (link, x, q) = patch[i];
            contacts.push(GraspContact {
                link: hand.links[*link].name.clone(),
                point: [x.x, x.y, x.z],
                normal: [q.normal.x, q.normal.y, q.normal.z],
                distance: q.signed_distance,
            });
        }
    }
    contacts
}

/// The contacts at candidate indices `contact_indices` as recorded: link, point, the object's
/// normal and signed distance there.
fn contact_records(
    model: &EnergyModel<'_>,
    poses: &[Isometry3<f64>],
    contact_indices: &[usize],
) -> Vec<GraspContact> {
    let hand = model.hand;
    contact_indices
        .iter()
        .map(|&c| {
            let cand = &hand.contact_candidates[c];
            let x = poses[cand.link] * cand.point;
            let q = model.object.query(&x);
            GraspContact {
                link: hand.links[cand.link].name.clone(),
                point: [x.x, x.y, x.z],
                normal: [q.normal.x, q.normal.y, q.normal.z],
                distance: q.signed_distance,
            }
        })
        .collect()
}

/// Deepest penetration between hand and object (every object sample's depth in the hand, dense
/// hand surface samples' depth in the object) and deepest self-penetration at the keypoints
/// (m), at link poses `poses`.
fn penetration_depths(
    model: &EnergyModel<'_>,
    dense: &[Vec<Point3<f64>>],
    poses: &[Isometry3<f64>],
) -> (f64, f64) {
    let object = model.object;
    let mut max_penetration: f64 = 0.0;
    let mut max_self: f64 = 0.0;
    for (link, pose) in poses.iter().enumerate() {
        if !model.geometry.has_shapes(link) {
            continue;
        }
        let inverse = pose.inverse();
        let center = pose * model.geometry.sphere_center[link];
        let radius = model.geometry.sphere_radius[link];
        if object.signed_distance(&center) > radius {
            continue;
        }
        for s in model.object_samples() {
            if (s - center).norm() <= radius
                && let Some((sd, _)) = model
                    .geometry
                    .signed_distance_gradient(link, &(inverse * s))
            {
                max_penetration = max_penetration.max(-sd);
            }
        }
        for p in &dense[link] {
            let x = pose * p;
            if model.maybe_inside(&x) != Some(false) {
                max_penetration = max_penetration.max(-object.signed_distance(&x));
            }
        }
    }
    for &(a, b) in &model.self_pairs {
        pair_depth(
            &model.geometry,
            &model.keypoints,
            poses,
            a,
            b,
            |_, _, _, _, depth| {
                max_self = max_self.max(depth);
            },
        );
    }
    (max_penetration, max_self)
}

/// The grasp metrics from its recorded contacts, penetration depths (m) and energy terms.
fn metrics_of(
    contacts: &[GraspContact],
    (max_penetration, max_self_penetration): (f64, f64),
    energy: &EnergyTerms,
    acceptance: f64,
) -> GraspMetrics {
    let distances: Vec<f64> = contacts.iter().map(|c| c.distance.abs()).collect();
    GraspMetrics {
        max_penetration,
        max_self_penetration,
        mean_contact_distance: distances.iter().sum::<f64>() / distances.len().max(1) as f64,
        max_contact_distance: distances.iter().copied().fold(0.0, f64::max),
        force_closure: energy.force_closure,
        joint_violation: energy.joints,
        acceptance,
        runs: 1,
        squeeze_margin: None,
        squeeze_grip_n: None,
        load_response: None,
        margin_refined: false,
    }
}

/// Measures the chain's final grasp and builds its record.
pub(crate) fn finish(
    model: &EnergyModel<'_>,
    dense: &[Vec<Point3<f64>>],
    filter: &FilterParams,
    squeeze: &SqueezeParams,
    chain: &ChainResult,
) -> (GraspRecord, GraspMetrics) {
    let hand = model.hand;
    let mut state = hand.new_state();
    hand.update_state(&chain.config.root_pose(), &chain.config.q, &mut state)
        .expect("configuration has the hand's dof");
    let poses = &state.link_poses;
    let (mut metrics, contacts) = measure(
        model,
        dense,
        poses,
        &chain.contacts,
        &chain.energy,
        chain.acceptance,
    );
    metrics.runs = chain.runs;
    metrics.margin_refined = chain.margin_refined;
    let touching = touching_contacts(model, dense, poses, squeeze.contact_distance_m);
    metrics.squeeze_margin = squeeze_margin(&touching, squeeze.friction);
    let energy: BTreeMap<String, f64> = chain
        .energy
        .named()
        .iter()
        .map(|(k, v)| (k.to_string(), *v))
        .collect();
    let joints = hand.joint_map(&chain.config.q).into_iter().collect();
    let balanced = squeeze.enabled.then(|| {
        balanced_squeeze(
            hand,
            &model.space,
            &state,
            &chain.config.q,
            &touching,
            squeeze,
            &model.object.center_of_mass(),
        )
    });
    let as_map = |q: &[f64]| hand.joint_map(q).into_iter().collect();
    let (pregrasp_joints, squeeze_joints) = match balanced.flatten() {
        Some(b) => {
            metrics.squeeze_grip_n = Some(b.grip_n);
            metrics.load_response = b.load;
            (Some(as_map(&b.pregrasp)), Some(as_map(&b.squeeze)))
        }
        None => (None, None),
    };
    let record = GraspRecord {
        root: chain.config.root_record(),
        joints,
        contacts,
        energy,
        passed_filter: Some(filter.passes(&metrics)),
        pregrasp_joints,
        squeeze_joints,
        object_scale: None,
    };
    (record, metrics)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::SynthParams;

    fn metrics(grip: Option<f64>, rotation_deg: Option<f64>) -> GraspMetrics {
        GraspMetrics {
            squeeze_margin: Some(0.3),
            squeeze_grip_n: grip,
            load_response: rotation_deg.map(|rotation_deg| LoadResponse {
                rotation_deg,
                displacement_m: 1e-4,
            }),
            ..metrics_of(&[], (0.0, 0.0), &EnergyTerms::default(), 0.5)
        }
    }

    /// A grasp with a squeeze passes while its predicted turn is at most the maximum, fails
    /// above it or without a prediction; a record without a squeeze has none to judge.
    #[test]
    fn the_filter_judges_the_squeezes_turn_under_load() {
        let filter = FilterParams::default();
        let max = filter.max_load_rotation_deg.unwrap();
        assert!(filter.passes(&metrics(Some(19.6), Some(max))));
        assert!(!filter.passes(&metrics(Some(19.6), Some(max * 1.01))));
        assert!(!filter.passes(&metrics(Some(19.6), None)));
        assert!(filter.passes(&metrics(None, None)));
        let unchecked = FilterParams {
            max_load_rotation_deg: None,
            ..filter
        };
        assert!(unchecked.passes(&metrics(Some(19.6), Some(max * 10.0))));
    }

    /// A maximum that is not a positive number is refused, naming the setting.
    #[test]
    fn a_maximum_turn_that_is_not_positive_is_refused() {
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let mut params = SynthParams::default();
            params.filter.max_load_rotation_deg = Some(bad);
            let error = params.validate().unwrap_err().to_string();
            assert!(error.contains("filter.max_load_rotation_deg"), "{error}");
        }
    }
}
