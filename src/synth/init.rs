//! Initialisation: the palm near the object surface, facing it (DexGraspNet's inflated convex
//! hull), joints jittered around a slightly closed canonical pose.
//!
//! The hand's approach direction is derived from its geometry alone: with every free joint
//! at the middle of its range (a half-closed hand), the centroid of the allowed contact
//! candidates is the hand's *grasp centre* (root frame); the approach axis is the unit vector
//! from the root origin to it. For a humanoid hand this points out of the palm and along the
//! fingers, for a gripper between its fingers — the direction the hand moves to enclose an
//! object. A chain starts with the grasp centre on the object's convex hull inflated outward
//! by a random margin, the approach axis pointing at the closest object point (deviated by a
//! random tilt, with a uniformly random roll about it).

use std::f64::consts::TAU;

use nalgebra::{Point3, Unit, UnitQuaternion, Vector3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::config::HandConfig;
use crate::error::{ErrorKind, HoldfastError, Result};
use crate::hand::{HandModel, JointSpace};
use crate::math::from_parry_point;
use crate::mesh::{ObjectModel, RawMesh};

/// Settings of the initialisation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InitParams {
    /// Smallest hull inflation, as a fraction of the hand's reach (root → grasp centre).
    pub distance_min: f64,
    /// Largest hull inflation, as a fraction of the hand's reach.
    pub distance_max: f64,
    /// Largest tilt of the approach axis away from the surface direction (rad).
    pub max_tilt: f64,
    /// Start joints this fraction of the way from the canonical pose to mid-range.
    pub closure: f64,
    /// Joint jitter: standard deviation as a fraction of each joint's range.
    pub joint_jitter: f64,
}

impl Default for InitParams {
    fn default() -> Self {
        Self {
            distance_min: 0.0,
            distance_max: 0.2,
            max_tilt: std::f64::consts::FRAC_PI_6,
            closure: 0.2,
            joint_jitter: 0.1,
        }
    }
}

/// The hand's approach geometry (root frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    /// Grasp centre: centroid of the allowed candidates at mid-range joints (m, root frame).
    pub centre: Point3<f64>,
    /// Unit approach axis, root origin → grasp centre (root frame).
    pub axis: Unit<Vector3<f64>>,
    /// Distance root origin → grasp centre (m).
    pub reach: f64,
}

/// Mid-range joint values (free bounded joints; others canonical), couplings applied.
pub fn mid_range_pose(hand: &HandModel, space: &JointSpace) -> Vec<f64> {
    let mut q = hand.canonical_pose();
    for (k, v) in q.iter_mut().enumerate() {
        let [lo, hi] = space.limits[k];
        if space.free[k] && lo.is_finite() && hi.is_finite() {
            *v = 0.5 * (lo + hi);
        }
    }
    space.apply_couplings(&mut q);
    q
}

/// The approach geometry of `hand` for contacts among `allowed` candidate indices. Falls
/// back to the negated mean candidate normal when the centroid sits at the root origin.
pub fn approach(hand: &HandModel, space: &JointSpace, allowed: &[usize]) -> Result<Approach> {
    let q = mid_range_pose(hand, space);
    let mut poses = Vec::new();
    hand.forward_kinematics(&nalgebra::Isometry3::identity(), &q, &mut poses)?;
    let n = allowed.len() as f64;
    let centre = Point3::from(
        allowed
            .iter()
            .map(|&c| {
                (poses[hand.contact_candidates[c].link] * hand.contact_candidates[c].point).coords
            })
            .sum::<Vector3<f64>>()
            / n,
    );
    let reach = centre.coords.norm();
    let axis = Unit::try_new(centre.coords, 1e-6)
        .or_else(|| {
            let mean_normal: Vector3<f64> = allowed
                .iter()
                .map(|&c| {
                    poses[hand.contact_candidates[c].link].rotation
                        * hand.contact_candidates[c].normal
                })
                .sum();
            Unit::try_new(-mean_normal, 1e-9)
        })
        .ok_or_else(|| {
            HoldfastError::new(
                ErrorKind::InvalidHand,
                format!(
                    "hand '{}': cannot derive an approach direction (contact candidates centred \
                     on the root with cancelling normals)",
                    hand.name
                ),
            )
        })?;
    Ok(Approach {
        centre,
        axis,
        reach: reach.max(1e-3),
    })
}

/// Starting points on the object's convex hull: well-spread (farthest-point) surface samples
/// of the hull with its outward face normals, object frame.
pub fn hull_points(
    object: &ObjectModel,
    count: usize,
    seed: u64,
) -> Result<Vec<(Point3<f64>, Vector3<f64>)>> {
    let points: Vec<_> = object.trimesh().vertices().to_vec();
    let (vertices, triangles) =
        parry3d_f64::transformation::try_convex_hull(&points).map_err(|e| {
            HoldfastError::new(
                ErrorKind::InvalidMesh,
                format!("cannot build the object's convex hull for initialisation: {e:?}"),
            )
        })?;
    let hull = ObjectModel::from_raw(&RawMesh {
        vertices: vertices.into_iter().map(from_parry_point).collect(),
        triangles,
    })?;
    Ok(hull
        .sample_surface_farthest_point(count, seed)
        .into_iter()
        .map(|s| (s.point, s.normal.into_inner()))
        .collect())
}

/// A standard normal sample (Box–Muller).
pub(crate) fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
}

/// The starting configuration of one chain from hull point `(point, outward normal)`.
pub fn initial_config(
    hand: &HandModel,
    object: &ObjectModel,
    space: &JointSpace,
    approach: &Approach,
    hull_point: &(Point3<f64>, Vector3<f64>),
    params: &InitParams,
    rng: &mut ChaCha8Rng,
) -> HandConfig {
    let margin = approach.reach
        * (params.distance_min + (params.distance_max - params.distance_min) * rng.random::<f64>());
    let p = hull_point.0 + hull_point.1 * margin;
    // Face the closest object point (the hull normal where the hull touches the object).
    let towards = Unit::try_new(object.query(&p).closest_point - p, 1e-9)
        .unwrap_or_else(|| Unit::new_normalize(-hull_point.1));
    // Tilt about a random axis perpendicular to `towards`, then roll about it.
    let (t1, t2) = crate::math::tangent_basis(&towards);
    let phi = TAU * rng.random::<f64>();
    let tilt_axis = Unit::new_normalize(t1 * phi.cos() + t2 * phi.sin());
    let tilt = params.max_tilt * rng.random::<f64>();
    let direction = UnitQuaternion::from_axis_angle(&tilt_axis, tilt) * towards;
    let align =
        UnitQuaternion::rotation_between_axis(&approach.axis, &direction).unwrap_or_else(|| {
            // Antiparallel: half a turn about any perpendicular axis.
            let (perp, _) = crate::math::tangent_basis(&approach.axis);
            UnitQuaternion::from_axis_angle(&Unit::new_normalize(perp), std::f64::consts::PI)
        });
    let roll = UnitQuaternion::from_axis_angle(&direction, TAU * rng.random::<f64>());
    let rotation = roll * align;
    let translation = p.coords - rotation * approach.centre.coords;

    let canonical = hand.canonical_pose();
    let mid = mid_range_pose(hand, space);
    let mut q = canonical.clone();
    for k in 0..q.len() {
        if !space.free[k] {
            continue;
        }
        let [lo, hi] = space.limits[k];
        let range = if lo.is_finite() && hi.is_finite() {
            hi - lo
        } else {
            1.0
        };
        q[k] = canonical[k]
            + params.closure * (mid[k] - canonical[k])
            + params.joint_jitter * range * standard_normal(rng);
    }
    space.project(&mut q);
    // Back off along the approach so that no contact candidate reaches past the hull point:
    // open fingers that point along the approach would otherwise start deep in the object.
    let mut poses = Vec::new();
    let root = nalgebra::Isometry3::from_parts(translation.into(), rotation);
    hand.forward_kinematics(&root, &q, &mut poses)
        .expect("configuration has the hand's dof");
    let overshoot = hand
        .contact_candidates
        .iter()
        .map(|c| (poses[c.link] * c.point - p).dot(&direction))
        .fold(0.0, f64::max);
    HandConfig {
        translation: translation - direction.into_inner() * overshoot,
        rotation,
        q,
    }
}
