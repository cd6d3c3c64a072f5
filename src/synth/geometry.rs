//! Geometric helpers of the energy: signed distances with analytic gradients for hand shapes
//! and the object, link bounding spheres, and a uniform grid over object surface samples so
//! that a link only looks at the samples near it.

use nalgebra::{Isometry3, Matrix3, Point3, UnitQuaternion, Vector3};
use parry3d_f64::query::PointQueryWithLocation;
use parry3d_f64::shape::{SharedShape, TrianglePointLocation};

use crate::hand::HandModel;
use crate::math::{from_parry_point, to_parry_point};
use crate::mesh::ObjectModel;

/// One collision shape of a link, ready for point queries in the link frame.
#[derive(Clone)]
struct LinkShape {
    shape: SharedShape,
    /// Link frame → parry shape frame.
    to_shape: Isometry3<f64>,
    /// Parry shape frame → link frame rotation (for gradients).
    to_link: UnitQuaternion<f64>,
}

/// The collision geometry of every link with its bounding sphere (link frame).
#[derive(Clone)]
pub(crate) struct HandGeometry {
    shapes: Vec<Vec<LinkShape>>,
    /// Bounding sphere centre of each link (link frame, m); meaningless without shapes.
    pub(crate) sphere_center: Vec<Point3<f64>>,
    /// Bounding sphere radius of each link (m); 0 without shapes.
    pub(crate) sphere_radius: Vec<f64>,
    /// Link-frame bounding box of each link (m).
    boxes: Vec<(Vector3<f64>, Vector3<f64>)>,
    /// Bounding capsule of each link (link frame): segment end points (m) and radius (m),
    /// around the bounding box's longest axis; much tighter than the sphere for fingers.
    pub(crate) capsule: Vec<([Point3<f64>; 2], f64)>,
}

impl HandGeometry {
    pub(crate) fn new(hand: &HandModel) -> Self {
        let mut shapes = Vec::with_capacity(hand.links.len());
        let mut sphere_center = Vec::with_capacity(hand.links.len());
        let mut sphere_radius = Vec::with_capacity(hand.links.len());
        let mut boxes = Vec::with_capacity(hand.links.len());
        let mut capsule = Vec::with_capacity(hand.links.len());
        for link in &hand.links {
            let mut mins = Vector3::repeat(f64::INFINITY);
            let mut maxs = Vector3::repeat(f64::NEG_INFINITY);
            let mut entries = Vec::with_capacity(link.shapes.len());
            for s in &link.shapes {
                let (shape, pose) = s.parry_shape();
                let aabb = shape.compute_aabb(&crate::math::to_parry_pose(pose));
                mins = mins.inf(&from_parry_point(aabb.mins).coords);
                maxs = maxs.sup(&from_parry_point(aabb.maxs).coords);
                entries.push(LinkShape {
                    shape: shape.clone(),
                    to_shape: pose.inverse(),
                    to_link: pose.rotation,
                });
            }
            if entries.is_empty() {
                sphere_center.push(Point3::origin());
                sphere_radius.push(0.0);
            } else {
                sphere_center.push(Point3::from((mins + maxs) * 0.5));
                sphere_radius.push((maxs - mins).norm() * 0.5);
            }
            capsule.push(if entries.is_empty() {
                ([Point3::origin(); 2], 0.0)
            } else {
                bounding_capsule(&mins, &maxs)
            });
            shapes.push(entries);
            boxes.push((mins, maxs));
        }
        Self {
            shapes,
            sphere_center,
            sphere_radius,
            boxes,
            capsule,
        }
    }

    /// Whether `p` (link frame) lies in the link's bounding box (a cheap test before
    /// [`HandGeometry::signed_distance_gradient`] for points that matter only inside).
    pub(crate) fn in_box(&self, link: usize, p: &Point3<f64>) -> bool {
        let (lo, hi) = &self.boxes[link];
        (0..3).all(|a| p[a] >= lo[a] && p[a] <= hi[a])
    }

    /// Whether `link` has collision geometry.
    pub(crate) fn has_shapes(&self, link: usize) -> bool {
        !self.shapes[link].is_empty()
    }

    /// Signed distance (m) from `p` (link frame) to the union of the link's shapes and its
    /// gradient (link frame, unit); `None` without shapes or exactly on the surface.
    pub(crate) fn signed_distance_gradient(
        &self,
        link: usize,
        p: &Point3<f64>,
    ) -> Option<(f64, Vector3<f64>)> {
        let mut best: Option<(f64, Vector3<f64>)> = None;
        for s in &self.shapes[link] {
            let local = s.to_shape * p;
            let proj = s.shape.project_local_point(to_parry_point(&local), false);
            let offset = local - from_parry_point(proj.point);
            let d = offset.norm();
            let sd = if proj.is_inside { -d } else { d };
            if best.is_some_and(|(b, _)| b <= sd) {
                continue;
            }
            if d <= 0.0 {
                // Exactly on the surface: the gradient is undefined; penalties are zero there.
                best = Some((0.0, Vector3::zeros()));
                continue;
            }
            // ∇(±|p − c|) = ±(p − c)/|p − c|: outward both inside and outside.
            let grad = s.to_link * (offset * (if proj.is_inside { -1.0 } else { 1.0 } / d));
            best = Some((sd, grad));
        }
        best
    }
}

/// The capsule around the box `mins..maxs` whose segment runs along the box's longest axis
/// through its centre, spanning that axis, with radius the half diagonal of the other two:
/// every point of the box is within the radius of the segment.
fn bounding_capsule(mins: &Vector3<f64>, maxs: &Vector3<f64>) -> ([Point3<f64>; 2], f64) {
    let half = (maxs - mins) * 0.5;
    let centre = Point3::from((mins + maxs) * 0.5);
    let axis = half.imax();
    let along = Vector3::ith(axis, half[axis]);
    let radius = (half.norm_squared() - half[axis] * half[axis])
        .max(0.0)
        .sqrt();
    ([centre - along, centre + along], radius)
}

/// Squared distance (m²) from `p` to the segment `a`–`b`.
pub(crate) fn segment_distance_squared(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - a - ab * t).norm_squared()
}

/// Signed distance (m), outward normal (its gradient) and the normal's Jacobian ∂n/∂p (1/m)
/// of the object at `p`. The normal of a point off the surface is ±(p − c)/|p − c| for the
/// closest point c on a face, edge or vertex; its Jacobian is ±(I − n nᵀ)(I − ∂c/∂p)/d with
/// ∂c/∂p = I − (face normal)(face normal)ᵀ on a face (so the Jacobian vanishes), e eᵀ on an edge
/// with unit direction e, and 0 at a vertex.
pub(crate) fn object_distance_with_normal_jacobian(
    object: &ObjectModel,
    p: &Point3<f64>,
) -> (f64, Vector3<f64>, Matrix3<f64>) {
    let (proj, (triangle, location)) = object
        .trimesh()
        .project_local_point_and_get_location(to_parry_point(p), false);
    let offset = p - from_parry_point(proj.point);
    let d = offset.norm();
    let sign = if proj.is_inside { -1.0 } else { 1.0 };
    if d <= 1e-9 * object.characteristic_length() {
        // On the surface: the object model's feature normal, locally constant.
        return (
            sign * d,
            object.query(p).normal.into_inner(),
            Matrix3::zeros(),
        );
    }
    let n = offset * (sign / d);
    let tri = object.trimesh().triangle(triangle);
    let vertices = [tri.a, tri.b, tri.c].map(from_parry_point);
    let free = match location {
        TrianglePointLocation::OnFace(..) | TrianglePointLocation::OnSolid => {
            return (sign * d, n, Matrix3::zeros());
        }
        TrianglePointLocation::OnEdge(i, _) => {
            let (a, b) = match i {
                0 => (0, 1),
                1 => (1, 2),
                _ => (0, 2),
            };
            let e = (vertices[b] - vertices[a]).normalize();
            Matrix3::identity() - e * e.transpose()
        }
        TrianglePointLocation::OnVertex(_) => Matrix3::identity(),
    };
    let jacobian = (Matrix3::identity() - n * n.transpose()) * free * (sign / d);
    (sign * d, n, jacobian)
}

/// A uniform grid over points (object surface samples), cells stored contiguously.
#[derive(Clone)]
pub(crate) struct PointGrid {
    origin: Point3<f64>,
    cell: f64,
    dims: [usize; 3],
    /// Cell `c`'s point indices are `indices[starts[c]..starts[c + 1]]`.
    starts: Vec<u32>,
    indices: Vec<u32>,
}

impl PointGrid {
    /// A grid over `points` with cells of edge `cell` (m, > 0).
    pub(crate) fn new(points: &[Point3<f64>], cell: f64) -> Self {
        let mut mins = Vector3::repeat(f64::INFINITY);
        let mut maxs = Vector3::repeat(f64::NEG_INFINITY);
        for p in points {
            mins = mins.inf(&p.coords);
            maxs = maxs.sup(&p.coords);
        }
        if points.is_empty() {
            mins = Vector3::zeros();
            maxs = Vector3::zeros();
        }
        let dims = [0, 1, 2].map(|a| (((maxs[a] - mins[a]) / cell).floor() as usize + 1).min(256));
        let cell = (0..3)
            .map(|a| (maxs[a] - mins[a]) / dims[a] as f64)
            .fold(cell, f64::max);
        let origin = Point3::from(mins);
        let mut grid = Self {
            origin,
            cell,
            dims,
            starts: Vec::new(),
            indices: Vec::new(),
        };
        let count = dims[0] * dims[1] * dims[2];
        let cell_of: Vec<usize> = points.iter().map(|p| grid.cell_index(p)).collect();
        let mut starts = vec![0u32; count + 1];
        for &c in &cell_of {
            starts[c + 1] += 1;
        }
        for c in 0..count {
            starts[c + 1] += starts[c];
        }
        let mut fill = starts.clone();
        let mut indices = vec![0u32; points.len()];
        for (i, &c) in cell_of.iter().enumerate() {
            indices[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        grid.starts = starts;
        grid.indices = indices;
        grid
    }

    fn coord(&self, x: f64, axis: usize) -> isize {
        ((x - self.origin[axis]) / self.cell).floor() as isize
    }

    fn cell_index(&self, p: &Point3<f64>) -> usize {
        let c = [0, 1, 2].map(|a| self.coord(p[a], a).clamp(0, self.dims[a] as isize - 1) as usize);
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// Calls `visit(i)` for every point index in cells overlapping the cube of half edge
    /// `radius` around `center` (a superset of the points within `radius`).
    pub(crate) fn for_each_near(
        &self,
        center: &Point3<f64>,
        radius: f64,
        visit: impl FnMut(usize),
    ) {
        let r = Vector3::repeat(radius);
        self.for_each_in_box(&(center - r), &(center + r), visit);
    }

    /// Calls `visit(i)` for every point index in cells overlapping the box `lo..hi`
    /// (a superset of the points in the box).
    pub(crate) fn for_each_in_box(
        &self,
        min: &Point3<f64>,
        max: &Point3<f64>,
        mut visit: impl FnMut(usize),
    ) {
        let mut lo = [0usize; 3];
        let mut hi = [0usize; 3];
        for a in 0..3 {
            let l = self.coord(min[a], a);
            let h = self.coord(max[a], a);
            if h < 0 || l >= self.dims[a] as isize {
                return;
            }
            lo[a] = l.max(0) as usize;
            hi[a] = (h as usize).min(self.dims[a] - 1);
        }
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                let row = (z * self.dims[1] + y) * self.dims[0];
                let start = self.starts[row + lo[0]] as usize;
                let end = self.starts[row + hi[0] + 1] as usize;
                for &i in &self.indices[start..end] {
                    visit(i as usize);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounding_capsule_contains_its_box() {
        for (mins, maxs) in [
            (
                Vector3::new(-0.01, -0.02, -0.005),
                Vector3::new(0.03, 0.01, 0.004),
            ),
            (Vector3::new(0.0, 0.0, 0.0), Vector3::new(0.01, 0.01, 0.01)),
            (
                Vector3::new(-0.05, 0.0, -0.01),
                Vector3::new(-0.04, 0.09, 0.0),
            ),
        ] {
            let ([a, b], radius) = bounding_capsule(&mins, &maxs);
            for corner in 0..8 {
                let p = Point3::from(Vector3::from_fn(|k, _| {
                    if corner >> k & 1 == 1 {
                        maxs[k]
                    } else {
                        mins[k]
                    }
                }));
                assert!(segment_distance_squared(&p, &a, &b).sqrt() <= radius * (1.0 + 1e-12));
            }
            // Tight: the middle of the box's longest edge lies on the capsule surface.
            let half = (maxs - mins) * 0.5;
            assert!(radius < half.norm());
        }
    }

    #[test]
    fn grid_finds_exactly_the_points_a_scan_finds() {
        let points: Vec<Point3<f64>> = (0..500)
            .map(|i| {
                let t = i as f64 * 0.37;
                Point3::new(
                    t.sin() * 0.05,
                    (1.3 * t).cos() * 0.04,
                    (0.7 * t).sin() * 0.03,
                )
            })
            .collect();
        let grid = PointGrid::new(&points, 0.01);
        for center in [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.04, -0.03, 0.02),
            Point3::new(0.2, 0.0, 0.0),
        ] {
            let radius = 0.015;
            let mut found = Vec::new();
            grid.for_each_near(&center, radius, |i| {
                if (points[i] - center).norm() <= radius {
                    found.push(i);
                }
            });
            found.sort();
            let scan: Vec<usize> = (0..points.len())
                .filter(|&i| (points[i] - center).norm() <= radius)
                .collect();
            assert_eq!(found, scan);
        }
    }
}
