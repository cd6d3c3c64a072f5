//! Qhull's Ferrari–Canny ε and hull volume: [`QhullMode::Joggled`] as Q1 computed them before
//! [`super::hull`] (what `benches/quality.rs` times against), and [`QhullMode::Merged`], the
//! exact hull's facets. `examples/q1_reference.rs` recorded both in
//! `fixtures/quality/q1_reference.json`. Only with the `qhull-reference` feature, whose
//! `qhull` crate generates its bindings with bindgen and so needs libclang.

use nalgebra::{Matrix6, Vector6};
use qhull::Qh;

use super::q1::{FerrariCanny, cone_edge_wrenches, is_flat};
use super::{Contact, ContactSet, WrenchScaling, check_edges, check_friction};
use crate::error::{ErrorKind, HoldfastError, Result};

/// How Qhull meets the coplanar points of wrench clouds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QhullMode {
    /// Joggled input (`QJ`), merged facets (`Qt`) if that fails: Q1 before [`super::hull`].
    /// Facets are the joggled points' simplices; where the origin is outside the hull, those
    /// tilted across the exact hull's ridges by the joggle alone can set ε.
    Joggled,
    /// Merged facets, triangulated (`Qt`): the exact hull's facets, three times slower.
    Merged,
}

/// [`super::ferrari_canny`] with Qhull's hull.
pub fn ferrari_canny(
    contacts: &[Contact],
    mu: f64,
    edges: usize,
    scaling: &WrenchScaling,
    mode: QhullMode,
) -> Result<FerrariCanny> {
    check_friction(mu)?;
    check_edges(edges)?;
    let set = ContactSet::new(contacts, scaling)?;
    wrench_hull_metrics(&cone_edge_wrenches(&set, &set.frames, mu, edges), mode)
}

/// [`super::wrench_hull_metrics`] with Qhull's hull.
pub fn wrench_hull_metrics(wrenches: &[Vector6<f64>], mode: QhullMode) -> Result<FerrariCanny> {
    let centroid = wrenches.iter().sum::<Vector6<f64>>() / wrenches.len().max(1) as f64;
    if is_flat(wrenches, &centroid) {
        return Ok(FerrariCanny::DEGENERATE);
    }
    let coords: Vec<f64> = wrenches.iter().flat_map(|w| w.iter().copied()).collect();
    // Joggled input (QJ): Qhull perturbs the coordinates by about 1e-11 of their range, so
    // every facet is a 6-vertex simplex (needed for the volume) and no facet merging is needed;
    // three times faster than merged facets in 6-D (each contact's edge wrenches are coplanar),
    // with ε and the volume unchanged to ~1e-10. Exact merged facets (Qt) are the fallback.
    let hull = match mode {
        QhullMode::Joggled => build_hull(&coords, &["QJ"]).or_else(|first| {
            tracing::debug!(%first, "qhull with joggled input failed; retrying with merged facets");
            build_hull(&coords, &["Qt"])
        })?,
        QhullMode::Merged => build_hull(&coords, &["Qt"])?,
    };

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
