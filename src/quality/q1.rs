//! The Ferrari–Canny metric ε (Q1) and the volume of the grasp wrench space.
//!
//! Each contact's friction cone is approximated by `edges` edge forces with unit normal force;
//! their wrenches (torques / L) are hulled in 6-D ([`super::hull`]). ε is the smallest signed distance
//! from the origin to a facet plane: positive when the origin is inside the hull (the radius of
//! the largest wrench ball every direction of which the grasp resists with unit total normal
//! force per contact), ≤ 0 when it is outside. A hull that is flat in 6-D (too few or
//! coincident contacts) has ε = 0 and volume 0.

use nalgebra::{Matrix6, Vector3, Vector6};

use super::ContactSet;
use super::grasp_matrix::cone_edge_forces;
use super::hull::{HullError, convex_hull};
use crate::error::{ErrorKind, HoldfastError, Result};

/// Singular values of the centred wrench cloud below this fraction of the largest mean the hull
/// is flat in 6-D.
const FLAT_RELATIVE_TOLERANCE: f64 = 1e-9;

/// The Ferrari–Canny metric and the hull volume.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FerrariCanny {
    /// ε (N per N of normal force): the signed distance from the origin to the nearest hull facet.
    pub epsilon: f64,
    /// Volume of the 6-D wrench hull (N⁶ per N⁶ of normal force, torques divided by L).
    pub hull_volume: f64,
}

impl FerrariCanny {
    pub(crate) const DEGENERATE: Self = Self {
        epsilon: 0.0,
        hull_volume: 0.0,
    };
}

/// The cone-edge wrenches of a validated set, in the cone frames `frames`.
pub(crate) fn cone_edge_wrenches(
    set: &ContactSet,
    frames: &[(Vector3<f64>, Vector3<f64>)],
    mu: f64,
    edges: usize,
) -> Vec<Vector6<f64>> {
    let mut wrenches = Vec::with_capacity(set.len() * edges);
    for ((p, n), frame) in set.points.iter().zip(&set.normals).zip(frames) {
        wrenches.extend(cone_edge_forces(n, frame, mu, edges).map(|f| set.scaling.wrench(p, &f)));
    }
    wrenches
}

pub(crate) fn is_flat(wrenches: &[Vector6<f64>], centroid: &Vector6<f64>) -> bool {
    if wrenches.len() < 7 {
        return true;
    }
    // R of a QR factorisation of the centred cloud (one row per wrench), by Givens rotations:
    // its singular values are the cloud's to working precision. The scatter matrix's
    // eigenvalues would square them and resolve only ~1e-8 of the largest, so exactly flat
    // clouds (two contacts, coincident contacts) passed for 6-D ones on rounding noise.
    let mut r = Matrix6::<f64>::zeros();
    for w in wrenches {
        let mut row = w - centroid;
        for k in 0..6 {
            let (diagonal, entry) = (r[(k, k)], row[k]);
            if entry == 0.0 {
                continue;
            }
            let length = diagonal.hypot(entry);
            let (cos, sin) = (diagonal / length, entry / length);
            r[(k, k)] = length;
            for j in k + 1..6 {
                let (upper, lower) = (r[(k, j)], row[j]);
                r[(k, j)] = cos * upper + sin * lower;
                row[j] = cos * lower - sin * upper;
            }
        }
    }
    let singular_values = r.singular_values();
    singular_values.min() <= FLAT_RELATIVE_TOLERANCE * singular_values.max()
}

/// ε (signed distance from the origin to the nearest facet plane, positive inside) and volume of
/// the convex hull of `wrenches` (any 6-D points); ε = 0 and volume 0 when the hull is flat.
/// Errors (kind `InvalidArgument`) on a NaN or infinite coordinate, and if the hull fails its
/// precision checks at every joggle.
pub fn wrench_hull_metrics(wrenches: &[Vector6<f64>]) -> Result<FerrariCanny> {
    if let Some(index) = wrenches
        .iter()
        .position(|w| !w.iter().all(|c| c.is_finite()))
    {
        return Err(hull_error(format!(
            "wrench {index} {:?} is not finite",
            wrenches[index].as_slice()
        )));
    }
    // Divided by a power of two (exact) so that the centroid and the QR cannot overflow.
    let largest = wrenches.iter().map(|w| w.amax()).fold(0.0, f64::max);
    let scale = if largest > 0.0 {
        2f64.powi((largest.log2().floor() as i32).clamp(-1020, 1020))
    } else {
        1.0
    };
    let scaled: Vec<Vector6<f64>> = wrenches.iter().map(|w| w / scale).collect();
    let centroid = scaled.iter().sum::<Vector6<f64>>() / scaled.len().max(1) as f64;
    if is_flat(&scaled, &centroid) {
        return Ok(FerrariCanny::DEGENERATE);
    }
    let hull = match convex_hull(wrenches) {
        Ok(hull) => hull,
        // Flat to the joggle, though not to the singular values.
        Err(HullError::Flat) => return Ok(FerrariCanny::DEGENERATE),
        Err(HullError::NotFinite(index)) => {
            return Err(hull_error(format!("wrench {index} is not finite")));
        }
        Err(HullError::Precision) => {
            return Err(hull_error(
                "6-D convex hull of the contact wrenches failed its precision checks at every \
                 joggle"
                    .to_owned(),
            ));
        }
    };
    Ok(FerrariCanny {
        epsilon: hull.origin_depth,
        hull_volume: hull.volume,
    })
}

fn hull_error(message: String) -> HoldfastError {
    HoldfastError::new(ErrorKind::InvalidArgument, message)
}
