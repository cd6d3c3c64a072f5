//! Force-closure contact points on an object alone (Liu et al., eq. 5.11 / fig. 5.6): k surface
//! points minimising the force-closure estimate, found by projected gradient descent from
//! several random surface starts, then scored with the exact metrics. Hand-agnostic grasp
//! planning starts from these.
//!
//! The seed minimises FC(x, O) + w Σ d(x_i, O); here every iterate is projected back onto the
//! surface, so the distance term is identically zero and needs no weight. Mesh normals are
//! constant over each facet, which would hide from the gradient how moving a point turns its
//! normal; the search therefore differentiates the object's normal field by central differences
//! with a step of [`NORMAL_SMOOTHING_FRACTION`] of L (off-surface normals are the signed-distance
//! gradient, so this sees the curvature a tessellated surface approximates and rounds box edges).
//! A backtracking line search on the true estimate keeps every accepted step a descent step.

use nalgebra::{Matrix3, Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{
    Contact, ContactRecord, ContactSet, FcEstimateParams, QualityParams, QualityReport,
    WrenchScaling, evaluate_set, fc_estimate, margin,
};
use crate::error::{ErrorKind, HoldfastError, Result};
use crate::mesh::ObjectModel;

/// Central-difference step for the normal field's Jacobian, as a fraction of L.
pub const NORMAL_SMOOTHING_FRACTION: f64 = 0.05;

/// Surface samples drawn to build random starts from.
const START_POOL: usize = 256;

/// Random candidate sets drawn per kept start; the lowest-estimate ones are kept.
const CANDIDATES_PER_START: usize = 32;

/// Settings of [`force_closure_contact_points`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactPointsParams {
    /// Independent descents (random starts) (≥ 1).
    pub restarts: usize,
    /// Gradient steps per descent (≥ 1).
    pub iterations: usize,
    /// The estimate minimised (variant and ε).
    pub estimate: FcEstimateParams,
    /// Friction coefficient μ for choosing between restarts and for the exact metrics.
    pub mu: f64,
    /// Friction-cone edges for Q1 (≥ 3).
    pub edges: usize,
}

impl Default for ContactPointsParams {
    fn default() -> Self {
        Self {
            restarts: 8,
            iterations: 200,
            estimate: FcEstimateParams::default(),
            mu: super::DEFAULT_FRICTION,
            edges: super::DEFAULT_CONE_EDGES,
        }
    }
}

/// The contact points found and their quality, as printed by `holdfast contact-points`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactPointsResult {
    /// Points on the surface (m) with unit normals into the object (the contact force
    /// directions).
    pub contacts: Vec<ContactRecord>,
    /// Exact metrics and the estimate of the contacts (torques about the centre of mass / L).
    pub quality: QualityReport,
    /// Largest |signed distance| of a returned point to the surface (m).
    pub max_surface_distance: f64,
    /// Which random start produced the contacts (0-based).
    pub restart: usize,
}

/// A contact set during the descent: points on the surface and inward normals.
#[derive(Clone)]
struct Iterate {
    points: Vec<Point3<f64>>,
    normals: Vec<Vector3<f64>>,
    value: f64,
}

struct Search<'a> {
    object: &'a ObjectModel,
    scaling: WrenchScaling,
    estimate: FcEstimateParams,
    smoothing: f64,
}

impl Search<'_> {
    /// Inward unit normal of the object's normal field at `p` (any point, on or off surface).
    fn inward_normal(&self, p: &Point3<f64>) -> Vector3<f64> {
        -self.object.query(p).normal.into_inner()
    }

    fn project(&self, p: &Point3<f64>) -> (Point3<f64>, Vector3<f64>) {
        let closest = self.object.query(p).closest_point;
        (closest, self.inward_normal(&closest))
    }

    fn iterate(&self, points: &[Point3<f64>]) -> Result<Iterate> {
        let (points, normals): (Vec<_>, Vec<_>) = points.iter().map(|p| self.project(p)).unzip();
        let value =
            fc_estimate(&points, &normals, None, &self.scaling, &self.estimate, None)?.total;
        Ok(Iterate {
            points,
            normals,
            value,
        })
    }

    fn normal_jacobian(&self, p: &Point3<f64>) -> Matrix3<f64> {
        let h = self.smoothing;
        let mut j = Matrix3::zeros();
        for a in 0..3 {
            let mut step = Vector3::zeros();
            step[a] = h;
            let column =
                (self.inward_normal(&(p + step)) - self.inward_normal(&(p - step))) / (2.0 * h);
            j.set_column(a, &column);
        }
        j
    }

    /// Projected gradient descent with a backtracking step from `start`.
    fn descend(&self, start: &[Point3<f64>], iterations: usize) -> Result<Iterate> {
        let l = self.scaling.characteristic_length;
        let mut current = self.iterate(start)?;
        let mut gradient = vec![Vector3::zeros(); start.len()];
        // Step length (m² per unit estimate) chosen so the first move is at most 0.1 L.
        let mut alpha = f64::NAN;
        for _ in 0..iterations {
            if current.value <= 1e-12 {
                break;
            }
            let jacobians: Vec<_> = current
                .points
                .iter()
                .map(|p| self.normal_jacobian(p))
                .collect();
            fc_estimate(
                &current.points,
                &current.normals,
                Some(&jacobians),
                &self.scaling,
                &self.estimate,
                Some(&mut gradient),
            )?;
            // Only the tangential part moves a point along the surface.
            for (g, n) in gradient.iter_mut().zip(&current.normals) {
                *g -= *n * n.dot(g);
            }
            let largest = gradient.iter().map(|g| g.norm()).fold(0.0, f64::max);
            if largest <= 0.0 {
                break;
            }
            if !alpha.is_finite() {
                alpha = 0.1 * l / largest;
            }
            let squared: f64 = gradient.iter().map(|g| g.norm_squared()).sum();
            let mut accepted = false;
            while alpha * largest > 1e-9 * l {
                let trial: Vec<_> = current
                    .points
                    .iter()
                    .zip(&gradient)
                    .map(|(p, g)| p - g * alpha)
                    .collect();
                let candidate = self.iterate(&trial)?;
                if candidate.value <= current.value - 1e-4 * alpha * squared {
                    current = candidate;
                    accepted = true;
                    alpha *= 1.5;
                    break;
                }
                alpha *= 0.5;
            }
            if !accepted {
                break;
            }
        }
        Ok(current)
    }
}

/// `count` contact points on `object` forming a force-closure grasp where one exists: the
/// lowest-estimate sets among random surface subsets (deterministic from `seed`) start
/// `params.restarts` projected gradient descents on the force-closure estimate; the result with
/// the largest exact margin at μ (ties: lowest estimate) is returned with its metrics. Torques
/// are taken about the object's centre of mass and divided by its characteristic length.
/// Errors (`InvalidArgument`) when `count` is 0 or a setting is out of range.
pub fn force_closure_contact_points(
    object: &ObjectModel,
    count: usize,
    seed: u64,
    params: &ContactPointsParams,
) -> Result<ContactPointsResult> {
    if count == 0 {
        return Err(HoldfastError::new(
            ErrorKind::InvalidArgument,
            "contact points: count must be at least 1",
        ));
    }
    if params.restarts == 0 || params.iterations == 0 {
        return Err(HoldfastError::new(
            ErrorKind::InvalidArgument,
            format!(
                "contact points: restarts ({}) and iterations ({}) must be at least 1",
                params.restarts, params.iterations
            ),
        ));
    }
    let quality_params = QualityParams {
        mu: params.mu,
        edges: params.edges,
        scaling: WrenchScaling {
            torque_origin: object.center_of_mass(),
            characteristic_length: object.characteristic_length(),
        },
        estimate: params.estimate,
    };
    super::check_friction(params.mu)?;
    super::check_edges(params.edges)?;
    quality_params.scaling.validate()?;
    let search = Search {
        object,
        scaling: quality_params.scaling,
        estimate: params.estimate,
        smoothing: NORMAL_SMOOTHING_FRACTION * quality_params.scaling.characteristic_length,
    };

    let starts = random_starts(&search, count, seed, params.restarts)?;
    let mut best: Option<(f64, f64, usize, ContactSet)> = None;
    for (restart, start) in starts.iter().enumerate() {
        let result = search.descend(start, params.iterations)?;
        let contacts: Vec<Contact> = result
            .points
            .iter()
            .zip(&result.normals)
            .map(|(p, n)| Contact {
                point: *p,
                normal: *n,
            })
            .collect();
        let set = ContactSet::new(&contacts, &quality_params.scaling)?;
        let margin = margin::margin_of(&set, params.mu)?;
        let better = match &best {
            None => true,
            Some((m, v, _, _)) => margin > *m + 1e-9 || (margin >= *m - 1e-9 && result.value < *v),
        };
        if better {
            best = Some((margin, result.value, restart, set));
        }
    }
    let (_, _, restart, set) = best.expect("at least one restart ran");
    let quality = evaluate_set(&set, &quality_params)?;
    let max_surface_distance = set
        .points
        .iter()
        .map(|p| object.signed_distance(p).abs())
        .fold(0.0, f64::max);
    Ok(ContactPointsResult {
        contacts: set
            .points
            .iter()
            .zip(&set.normals)
            .map(|(p, n)| ContactRecord {
                point: p.coords.into(),
                // + 0.0 turns −0.0 into 0.0 for tidy JSON.
                normal: n.map(|x| x + 0.0).into(),
            })
            .collect(),
        quality,
        max_surface_distance,
        restart,
    })
}

/// `restarts` starting sets: the lowest-estimate of `CANDIDATES_PER_START × restarts` random
/// `count`-subsets of a surface sample pool.
fn random_starts(
    search: &Search,
    count: usize,
    seed: u64,
    restarts: usize,
) -> Result<Vec<Vec<Point3<f64>>>> {
    let pool = search.object.sample_surface(START_POOL.max(count), seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
    let mut candidates = Vec::with_capacity(CANDIDATES_PER_START * restarts);
    for _ in 0..CANDIDATES_PER_START * restarts {
        let points: Vec<_> = (0..count)
            .map(|_| pool[rng.random_range(0..pool.len())].point)
            .collect();
        let value = search.iterate(&points)?.value;
        candidates.push((value, points));
    }
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(candidates
        .into_iter()
        .take(restarts)
        .map(|(_, p)| p)
        .collect())
}
