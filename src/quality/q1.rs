//! The Ferrari–Canny metric ε (Q1) and the volume of the grasp wrench space.
//!
//! Each contact's friction cone is approximated by `edges` edge forces with unit normal force;
//! their wrenches (torques / L) are hulled in 6-D with Qhull. ε is the smallest signed distance
//! from the origin to a facet plane: positive when the origin is inside the hull (the radius of
//! the largest wrench ball every direction of which the grasp resists with unit total normal
//! force per contact), ≤ 0 when it is outside. A hull that is flat in 6-D (too few or
//! coincident contacts) has ε = 0 and volume 0.

use nalgebra::{Matrix6, Vector3, Vector6};
use qhull::Qh;

use super::ContactSet;
use super::grasp_matrix::cone_edge_forces;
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
    const DEGENERATE: Self = Self {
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

fn is_flat(wrenches: &[Vector6<f64>], centroid: &Vector6<f64>) -> bool {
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
pub fn wrench_hull_metrics(wrenches: &[Vector6<f64>]) -> Result<FerrariCanny> {
    let centroid = wrenches.iter().sum::<Vector6<f64>>() / wrenches.len().max(1) as f64;
    if is_flat(wrenches, &centroid) {
        return Ok(FerrariCanny::DEGENERATE);
    }
    let coords: Vec<f64> = wrenches.iter().flat_map(|w| w.iter().copied()).collect();
    // Joggled input (QJ): Qhull perturbs the coordinates by about 1e-11 of their range, so
    // every facet is a 6-vertex simplex (needed for the volume) and no facet merging is needed;
    // three times faster than merged facets in 6-D (each contact's edge wrenches are coplanar),
    // with ε and the volume unchanged to ~1e-10. Exact merged facets (Qt) are the fallback.
    let hull = build_hull(&coords, &["QJ"]).or_else(|first| {
        tracing::debug!(%first, "qhull with joggled input failed; retrying with merged facets");
        build_hull(&coords, &["Qt"])
    })?;

    let mut epsilon = f64::INFINITY;
    let mut volume = 0.0;
    for facet in hull.facets() {
        // Facet plane: normal·x + offset = 0 with the normal pointing out of the hull, so the
        // origin's signed distance inside the hull is −offset.
        epsilon = epsilon.min(-facet.offset());
        let Some(vertices) = facet.vertices() else {
            continue;
        };
        let mut simplex = Matrix6::zeros();
        let mut count = 0;
        for (column, vertex) in vertices.iter().enumerate().take(6) {
            let Some(point) = vertex.point() else {
                continue;
            };
            simplex.set_column(column, &(Vector6::from_column_slice(point) - centroid));
            count += 1;
        }
        if count == 6 {
            // The cone from the interior centroid over a simplicial facet.
            volume += simplex.determinant().abs() / 720.0;
        }
    }
    if !epsilon.is_finite() {
        return Ok(FerrariCanny::DEGENERATE);
    }
    Ok(FerrariCanny {
        epsilon,
        hull_volume: volume,
    })
}

fn build_hull(coords: &[f64], options: &[&str]) -> Result<Qh<'static>> {
    let to_error = |e: &dyn std::fmt::Display| {
        HoldfastError::new(
            ErrorKind::InvalidArgument,
            format!("6-D convex hull of the contact wrenches failed: {e}"),
        )
    };
    Qh::builder()
        .qhull_args(options)
        .map_err(|e| to_error(&e))?
        .build_managed(6, coords.to_vec())
        .map_err(|e| to_error(&e))
}
