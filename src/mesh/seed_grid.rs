//! A coarse uniform grid that seeds parry's BVH point projection with a distance bound.
//!
//! parry's `find_best` is a depth-first BVH search that prunes a node only once its AABB is
//! farther than the best triangle found so far. Started unbounded, it descends into whatever
//! child is nearest first and, from deep inside or far outside the mesh, expands many nodes
//! before its bound gets tight. Any one triangle's distance is an upper bound on the minimum,
//! so handing parry the distance to a triangle known to be close (the one closest to the
//! centre of the grid cell holding the query point) prunes from the first node on.
//!
//! The answer does not change: with a bound strictly above the true minimum, the triangle
//! parry returns (the first one at the minimum distance in its traversal order) is never
//! pruned, and the traversal order does not depend on the bound.

use parry3d_f64::math::Vector;
use parry3d_f64::query::{PointProjection, PointQuery, PointQueryWithLocation};
use parry3d_f64::shape::{TriMesh, TrianglePointLocation};
use rayon::prelude::*;

/// Cells along the longest axis of the inflated bounding box. 32 keeps the slack of the bound
/// (at most the cell diagonal) small against household-object features while building in a
/// few tens of milliseconds for a 10 000-triangle mesh.
const CELLS_ON_LONGEST_AXIS: f64 = 32.0;

/// The grid covers the bounding box grown by this fraction of its longest side on every side,
/// so points just outside the object (where hands are) get a seed from their own cell.
const MARGIN_FRACTION: f64 = 0.25;

/// Relative slack added to the bound so that rounding can never make it fall below the
/// distance parry computes for the same triangle (which would prune the answer).
const BOUND_RELATIVE_SLACK: f64 = 1e-9;

/// parry's projection result with the triangle index and the feature the point landed on.
pub(crate) type Projection = (PointProjection, (u32, TrianglePointLocation));

/// Per cell of a uniform grid, the index of the triangle closest to the cell centre.
#[derive(Debug, Clone)]
pub(crate) struct SeedGrid {
    /// Centre of cell (0, 0, 0) (m).
    first_centre: Vector,
    /// Reciprocal of the cell side (1/m).
    inverse_cell: f64,
    /// Cells along x, y, z.
    cells: [usize; 3],
    /// Triangle index per cell, x fastest.
    seeds: Vec<u32>,
    /// Added to every bound so that a zero distance still admits its triangle (m).
    absolute_slack: f64,
}

impl SeedGrid {
    /// Builds the grid over the bounding box of `trimesh`, one exact (unbounded) projection
    /// per cell centre.
    pub(crate) fn new(trimesh: &TriMesh) -> Self {
        let aabb = trimesh.local_aabb();
        let extent = aabb.maxs - aabb.mins;
        let longest = extent.max_element().max(f64::MIN_POSITIVE);
        let margin = MARGIN_FRACTION * longest;
        let cell = (longest + 2.0 * margin) / CELLS_ON_LONGEST_AXIS;
        let count = |e: f64| (((e + 2.0 * margin) / cell).ceil() as usize).max(1);
        let cells = [count(extent.x), count(extent.y), count(extent.z)];
        // Centre the grid on the box so the margin is even on every axis.
        let span = Vector::new(cells[0] as f64, cells[1] as f64, cells[2] as f64) * cell;
        let first_centre = (aabb.mins + aabb.maxs - span) * 0.5 + Vector::splat(0.5 * cell);
        // Slices in parallel (one exact projection per cell centre, about 0.6 G instructions
        // for a 32³ grid), concatenated in order: the grid does not depend on the threads.
        let slices: Vec<Vec<u32>> = (0..cells[2])
            .into_par_iter()
            .map(|k| {
                let mut slice = Vec::with_capacity(cells[0] * cells[1]);
                for j in 0..cells[1] {
                    for i in 0..cells[0] {
                        let centre =
                            first_centre + Vector::new(i as f64, j as f64, k as f64) * cell;
                        let (_, (triangle, _)) =
                            trimesh.project_local_point_and_get_location(centre, false);
                        slice.push(triangle);
                    }
                }
                slice
            })
            .collect();
        let seeds = slices.concat();
        Self {
            first_centre,
            inverse_cell: 1.0 / cell,
            cells,
            seeds,
            absolute_slack: f64::EPSILON * longest,
        }
    }

    /// Bytes held on the heap plus the struct itself.
    pub(crate) fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Self>() + self.seeds.capacity() * std::mem::size_of::<u32>()
    }

    /// The seed triangle for `point`: that of the cell holding it, clamped to the grid (any
    /// triangle gives a valid bound; clamping only loosens it).
    fn seed(&self, point: Vector) -> u32 {
        let local = (point - self.first_centre) * self.inverse_cell;
        // `as usize` saturates (negative and NaN give 0), then clamp to the last cell.
        let index = |x: f64, n: usize| ((x + 0.5) as usize).min(n - 1);
        let i = index(local.x, self.cells[0]);
        let j = index(local.y, self.cells[1]);
        let k = index(local.z, self.cells[2]);
        self.seeds[i + self.cells[0] * (j + self.cells[1] * k)]
    }

    /// parry's projection of `point` onto the surface of `trimesh` (`solid = false`), identical
    /// to `trimesh.project_local_point_and_get_location(point, false)` but bounded by the
    /// distance to the seed triangle. `trimesh` must be the mesh the grid was built from.
    pub(crate) fn project(&self, trimesh: &TriMesh, point: Vector) -> Projection {
        let seed = trimesh.triangle(self.seed(point));
        let bound = (seed.project_local_point(point, false).point - point).length();
        let max_dist = bound * (1.0 + BOUND_RELATIVE_SLACK) + self.absolute_slack;
        trimesh
            .project_local_point_and_get_location_with_max_dist(point, false, max_dist)
            // Only a non-finite point finds nothing within the bound; let parry answer it.
            .unwrap_or_else(|| trimesh.project_local_point_and_get_location(point, false))
    }
}
