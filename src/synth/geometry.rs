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
    /// the link's own shape when it is one capsule or ball, else around the bounding box's
    /// longest axis; much tighter than the sphere for fingers.
    pub(crate) capsule: Vec<([Point3<f64>; 2], f64)>,
    /// Whether the link is one capsule or ball shape (its bounding capsule is exact).
    pub(crate) is_capsule: Vec<bool>,
}

impl HandGeometry {
    pub(crate) fn new(hand: &HandModel) -> Self {
        let mut shapes = Vec::with_capacity(hand.links.len());
        let mut sphere_center = Vec::with_capacity(hand.links.len());
        let mut sphere_radius = Vec::with_capacity(hand.links.len());
        let mut boxes = Vec::with_capacity(hand.links.len());
        let mut capsule = Vec::with_capacity(hand.links.len());
        let mut is_capsule = Vec::with_capacity(hand.links.len());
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
            // A link that is one capsule (or ball) is its own bounding capsule.
            let own = match link.shapes.as_slice() {
                [single] => exact_capsule(single),
                _ => None,
            };
            is_capsule.push(own.is_some());
            capsule.push(match own {
                Some(own) => own,
                None if entries.is_empty() => ([Point3::origin(); 2], 0.0),
                None => bounding_capsule(&mins, &maxs),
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
            is_capsule,
        }
    }

    /// Whether `p` (link frame) lies in the link's bounding box (a cheap test before
    /// [`HandGeometry::signed_distance_gradient`] for points that matter only inside).
    pub(crate) fn in_box(&self, link: usize, p: &Point3<f64>) -> bool {
        let (lo, hi) = &self.boxes[link];
        (0..3).all(|a| p[a] >= lo[a] && p[a] <= hi[a])
    }

    /// A test of world points against `link`'s bounding box at link pose `pose` that is cheaper
    /// than transforming them (it stops at the first axis outside) and never rejects a point
    /// that [`HandGeometry::in_box`] accepts after `pose.inverse() * p` (a 1 nm allowance covers
    /// the two computations' rounding).
    pub(crate) fn box_filter(&self, link: usize, pose: &Isometry3<f64>) -> BoxFilter {
        const ALLOWANCE: f64 = 1e-9;
        let (lo, hi) = &self.boxes[link];
        let rotation = pose.rotation.to_rotation_matrix();
        BoxFilter {
            axes: [0, 1, 2].map(|k| rotation.matrix().column(k).into_owned()),
            origin: Point3::from(pose.translation.vector),
            lo: lo.add_scalar(-ALLOWANCE),
            hi: hi.add_scalar(ALLOWANCE),
        }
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

/// A link's bounding box at one pose, slightly inflated, for [`BoxFilter::may_contain`].
pub(crate) struct BoxFilter {
    /// The link's axes in world coordinates.
    axes: [Vector3<f64>; 3],
    /// The link frame's origin in world coordinates (m).
    origin: Point3<f64>,
    /// Inflated box corners (link frame, m).
    lo: Vector3<f64>,
    hi: Vector3<f64>,
}

impl BoxFilter {
    /// Whether world point `p` may lie in the box (false: it certainly does not).
    #[inline]
    pub(crate) fn may_contain(&self, p: &Point3<f64>) -> bool {
        let offset = p - self.origin;
        (0..3).all(|k| {
            let x = self.axes[k].dot(&offset);
            x >= self.lo[k] && x <= self.hi[k]
        })
    }
}

/// The segment end points (link frame, m) and radius (m) of a capsule or ball shape.
fn exact_capsule(shape: &crate::hand::CollisionShape) -> Option<([Point3<f64>; 2], f64)> {
    let (shape, pose) = shape.parry_shape();
    if let Some(c) = shape.as_capsule() {
        let ends = [c.segment.a, c.segment.b].map(|e| pose * from_parry_point(e));
        Some((ends, c.radius))
    } else {
        let ball = shape.as_ball()?;
        let centre = pose * Point3::origin();
        Some(([centre; 2], ball.radius))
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

/// The grid points near one moving segment, kept between queries by
/// [`PointGrid::for_each_within_segment_near`] (empty until its first query).
#[derive(Debug, Clone, Default)]
pub(crate) struct SegmentNeighbourhood {
    /// End points (m) where the list was gathered.
    ends: Option<[Point3<f64>; 2]>,
    /// Reach and margin (m) it was gathered for.
    reach: f64,
    margin: f64,
    /// Slots (into the grid's sorted points) within reach + margin of `ends`, ascending.
    slots: Vec<u32>,
}

/// A segment with its direction and inverse squared length precomputed, for many distance
/// queries (m).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Segment {
    a: Point3<f64>,
    ab: Vector3<f64>,
    inv_len2: f64,
}

impl Segment {
    pub(crate) fn new(a: Point3<f64>, b: Point3<f64>) -> Self {
        let ab = b - a;
        let len2 = ab.norm_squared();
        Self {
            a,
            ab,
            inv_len2: if len2 > 0.0 { 1.0 / len2 } else { 0.0 },
        }
    }

    /// Squared distance (m²) from `p` to the segment.
    #[inline]
    pub(crate) fn distance_squared(&self, p: &Point3<f64>) -> f64 {
        let ap = p - self.a;
        let t = (ap.dot(&self.ab) * self.inv_len2).clamp(0.0, 1.0);
        (ap - self.ab * t).norm_squared()
    }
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

/// ⌊v⌋ as an index, without the libm call `f64::floor` compiles to on baseline x86-64
/// (a third of the grid scans' time); saturates far outside the index range.
#[inline]
fn floor_index(v: f64) -> isize {
    let t = v as isize;
    if (t as f64) > v { t - 1 } else { t }
}

/// The bounding box (m) of `points`; the origin for none.
fn bounds(points: &[Point3<f64>]) -> (Vector3<f64>, Vector3<f64>) {
    if points.is_empty() {
        return (Vector3::zeros(), Vector3::zeros());
    }
    points.iter().fold(
        (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        ),
        |(lo, hi), p| (lo.inf(&p.coords), hi.sup(&p.coords)),
    )
}

/// For every cell of a uniform grid over a point set's bounding box inflated by `radius`,
/// the points that can be nearest to some position in the cell, so that the nearest point
/// within `radius` of a position costs a handful of distance computations, not a search.
#[derive(Clone)]
pub(crate) struct NearestGrid {
    origin: Point3<f64>,
    cell: f64,
    dims: [usize; 3],
    radius: f64,
    /// A bound (m) on the distance from a position to its cell's centre.
    centre_reach: f64,
    /// Cell `c`'s candidates are `candidates[starts[c]..starts[c + 1]]`, nearest to the
    /// cell's centre first.
    starts: Vec<u32>,
    candidates: Vec<NearCandidate>,
}

/// A point that can be nearest to some position in a cell of a [`NearestGrid`].
#[derive(Clone, Copy)]
struct NearCandidate {
    /// Distance (m) from the cell's centre.
    centre_distance: f64,
    /// Point index.
    index: u32,
    /// Position in the cell's candidates in grid order, which breaks ties between equally
    /// near points (the first in grid order wins, as in a plain scan of the cell).
    rank: u32,
}

impl NearestGrid {
    /// Cells of edge about `cell` (m), at most `MAX_CELLS` of them (cells grow beyond).
    pub(crate) fn new(points: &[Point3<f64>], search: &PointGrid, cell: f64, radius: f64) -> Self {
        const MAX_CELLS: f64 = 1.0e6;
        let (mins, maxs) = bounds(points);
        let (mins, maxs) = (
            mins - Vector3::repeat(radius),
            maxs + Vector3::repeat(radius),
        );
        let extent = maxs - mins;
        let cell = cell.max((extent.x * extent.y * extent.z / MAX_CELLS).cbrt());
        let dims = [0, 1, 2].map(|a| (extent[a] / cell).ceil().max(1.0) as usize);
        let half_diagonal = 0.5 * 3f64.sqrt() * cell;
        let mut starts = Vec::with_capacity(dims[0] * dims[1] * dims[2] + 1);
        let mut candidates = Vec::new();
        starts.push(0);
        let mut near = Vec::new();
        for z in 0..dims[2] {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    let centre = Point3::from(
                        mins + Vector3::new(x as f64 + 0.5, y as f64 + 0.5, z as f64 + 0.5) * cell,
                    );
                    // Every position of the cell is within `half_diagonal` of the centre, so
                    // its nearest point is within d* + 2·half_diagonal of the centre, d* the
                    // centre's nearest distance; none matters beyond radius + half_diagonal.
                    let reach = radius + half_diagonal;
                    near.clear();
                    search.for_each_near(&centre, reach + half_diagonal, |i| {
                        let d = (points[i] - centre).norm();
                        if d <= reach + half_diagonal {
                            near.push((d, i as u32));
                        }
                    });
                    let nearest = near.iter().map(|n| n.0).fold(f64::INFINITY, f64::min);
                    if nearest <= reach {
                        let bound = nearest + 2.0 * half_diagonal;
                        let first = candidates.len();
                        candidates.extend(near.iter().filter(|n| n.0 <= bound).enumerate().map(
                            |(rank, n)| NearCandidate {
                                centre_distance: n.0,
                                index: n.1,
                                rank: rank as u32,
                            },
                        ));
                        candidates[first..].sort_unstable_by(|a, b| {
                            a.centre_distance
                                .total_cmp(&b.centre_distance)
                                .then(a.rank.cmp(&b.rank))
                        });
                    }
                    starts.push(candidates.len() as u32);
                }
            }
        }
        Self {
            origin: Point3::from(mins),
            cell,
            dims,
            radius,
            // Rounding in the cell index and the centre is far below the allowance.
            centre_reach: half_diagonal * (1.0 + 1e-9) + 1e-12,
            starts,
            candidates,
        }
    }

    /// The index of the point nearest to `x` and its squared distance (m²) if it lies within
    /// the grid's radius.
    #[inline]
    pub(crate) fn nearest(&self, points: &[Point3<f64>], x: &Point3<f64>) -> Option<(usize, f64)> {
        let mut index = 0;
        for a in (0..3).rev() {
            let c = floor_index((x[a] - self.origin[a]) / self.cell);
            if c < 0 || c >= self.dims[a] as isize {
                return None;
            }
            index = index * self.dims[a] + c as usize;
        }
        let cell = self.starts[index] as usize..self.starts[index + 1] as usize;
        // (squared distance, index, rank) of the nearest so far. Candidates come by distance
        // from the cell's centre, which is within `centre_reach` of `x`: once one is farther
        // from the centre than the best distance plus that, every later one is strictly
        // farther from `x` than the best.
        let mut best = (f64::INFINITY, 0usize, u32::MAX);
        let mut limit = f64::INFINITY;
        for c in &self.candidates[cell] {
            if c.centre_distance > limit {
                break;
            }
            let d2 = (points[c.index as usize] - x).norm_squared();
            if d2 < best.0 || (d2 == best.0 && c.rank < best.2) {
                best = (d2, c.index as usize, c.rank);
                limit = d2.sqrt() + self.centre_reach;
            }
        }
        (best.0 <= self.radius * self.radius).then_some((best.1, best.0))
    }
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
    /// The points in `indices` order (cell by cell), so that scans read them sequentially.
    sorted: Vec<Point3<f64>>,
    /// Occupied x-cell range `[first, last]` of each row `(z, y)` (`first > last`: empty).
    /// Surface samples fill a 2-D sheet of the 3-D grid, so most rows a query box covers are
    /// empty; skipping them before any interval arithmetic is most of a scan's saving.
    row_extent: Vec<[u16; 2]>,
    /// Occupied y-row range `[first, last]` of each z-slice (`first > last`: empty).
    slice_extent: Vec<[u16; 2]>,
}

impl PointGrid {
    /// A grid over `points` with cells of edge `cell` (m, > 0).
    pub(crate) fn new(points: &[Point3<f64>], cell: f64) -> Self {
        let (mins, maxs) = bounds(points);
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
            sorted: Vec::new(),
            row_extent: vec![[u16::MAX, 0]; dims[1] * dims[2]],
            slice_extent: vec![[u16::MAX, 0]; dims[2]],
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
        for &c in &cell_of {
            // Cell dims are at most 256, so the coordinates fit u16.
            let (x, row) = ((c % dims[0]) as u16, c / dims[0]);
            let (y, z) = ((row % dims[1]) as u16, row / dims[1]);
            let r = &mut grid.row_extent[row];
            *r = [r[0].min(x), r[1].max(x)];
            let sl = &mut grid.slice_extent[z];
            *sl = [sl[0].min(y), sl[1].max(y)];
        }
        grid.sorted = indices.iter().map(|&i| points[i as usize]).collect();
        grid.starts = starts;
        grid.indices = indices;
        grid
    }

    fn coord(&self, x: f64, axis: usize) -> isize {
        floor_index((x - self.origin[axis]) / self.cell)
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

    /// The inclusive cell index range overlapping the box `min..max`; `None` when the box
    /// misses the grid.
    fn cell_range(&self, min: &Point3<f64>, max: &Point3<f64>) -> Option<([usize; 3], [usize; 3])> {
        let mut lo = [0usize; 3];
        let mut hi = [0usize; 3];
        for a in 0..3 {
            let l = self.coord(min[a], a);
            let h = self.coord(max[a], a);
            if h < 0 || l >= self.dims[a] as isize {
                return None;
            }
            lo[a] = l.max(0) as usize;
            hi[a] = (h as usize).min(self.dims[a] - 1);
        }
        Some((lo, hi))
    }

    /// Calls `visit(i)` for a superset of the point indices within `reach` (m) of the segment
    /// `a`–`b`: per row of cells only the x-interval the reach-inflated segment covers in that
    /// row (a finger's capsule lies diagonally in its bounding box, which holds several times
    /// its volume).
    #[cfg(test)]
    pub(crate) fn for_each_near_segment(
        &self,
        a: &Point3<f64>,
        b: &Point3<f64>,
        reach: f64,
        mut visit: impl FnMut(usize),
    ) {
        self.segment_rows(a, b, reach, |start, end| {
            for &i in &self.indices[start..end] {
                visit(i as usize);
            }
        });
    }

    /// Calls `visit(i, point)`, in slot order, for the points of `near`: a list of the points
    /// within `reach + margin` (m) of the segment where it was last gathered. While neither
    /// end point has moved `margin` from there, every point within `reach` of `a`–`b` is on
    /// the list (the two segments' points at equal parameters lie less than `margin` apart),
    /// so the list is kept; otherwise it is gathered again here from the grid's rows. So the
    /// visited points include every point within `reach` of `a`–`b`, in slot order, and lie
    /// within `reach + 2·margin` of it; the caller tests them (a kept list and a fresh one
    /// give the same points within any distance below `reach`, in the same order).
    #[inline]
    pub(crate) fn for_each_kept_near_segment(
        &self,
        near: &mut SegmentNeighbourhood,
        a: &Point3<f64>,
        b: &Point3<f64>,
        reach: f64,
        margin: f64,
        mut visit: impl FnMut(usize, &Point3<f64>),
    ) {
        let margin2 = margin * margin;
        let valid = near.ends.is_some_and(|[na, nb]| {
            near.reach == reach
                && near.margin == margin
                && (a - na).norm_squared() < margin2
                && (b - nb).norm_squared() < margin2
        });
        if !valid {
            // Gathered a little wider than `reach + margin`, so that rounding in the distances
            // cannot drop a point the plain scan finds.
            let segment = Segment::new(*a, *b);
            let gather = reach + margin * (1.0 + 1e-9) + 1e-12;
            let gather2 = gather * gather;
            near.slots.clear();
            near.ends = Some([*a, *b]);
            near.reach = reach;
            near.margin = margin;
            let slots = &mut near.slots;
            self.segment_rows(a, b, gather, |start, end| {
                for (slot, p) in self.sorted[start..end].iter().enumerate() {
                    if segment.distance_squared(p) <= gather2 {
                        slots.push((start + slot) as u32);
                    }
                }
            });
        }
        for &slot in &near.slots {
            visit(
                self.indices[slot as usize] as usize,
                &self.sorted[slot as usize],
            );
        }
    }

    /// Calls `row(start, end)` with the slot range (into `indices`) of every row's x-interval
    /// the reach-inflated segment `a`–`b` covers.
    #[inline]
    fn segment_rows(
        &self,
        a: &Point3<f64>,
        b: &Point3<f64>,
        reach: f64,
        mut row_slots: impl FnMut(usize, usize),
    ) {
        let r = Vector3::repeat(reach);
        let Some((lo, hi)) = self.cell_range(&(a.inf(b) - r), &(a.sup(b) + r)) else {
            return;
        };
        let d = b - a;
        // Parameters t ∈ [0, 1] where the segment's coordinate `k` lies in the cell slab
        // `index` widened by the reach (and a rounding allowance).
        let slack = reach + 1e-9 * self.cell;
        let slab = |k: usize, index: usize, t: (f64, f64)| -> Option<(f64, f64)> {
            let from = self.origin[k] + index as f64 * self.cell - slack;
            let to = from + self.cell + 2.0 * slack;
            let (t0, t1) = if d[k] == 0.0 {
                if a[k] < from || a[k] > to {
                    return None;
                }
                t
            } else {
                let (u, v) = ((from - a[k]) / d[k], (to - a[k]) / d[k]);
                (t.0.max(u.min(v)), t.1.min(u.max(v)))
            };
            (t0 <= t1).then_some((t0, t1))
        };
        for z in lo[2]..=hi[2] {
            let [y_first, y_last] = self.slice_extent[z];
            let (y_lo, y_hi) = (lo[1].max(y_first as usize), hi[1].min(y_last as usize));
            if y_lo > y_hi {
                continue;
            }
            let Some(tz) = slab(2, z, (0.0, 1.0)) else {
                continue;
            };
            for y in y_lo..=y_hi {
                let [x_first, x_last] = self.row_extent[z * self.dims[1] + y];
                let (x_lo, x_hi) = (lo[0].max(x_first as usize), hi[0].min(x_last as usize));
                if x_lo > x_hi {
                    continue;
                }
                let Some((t0, t1)) = slab(1, y, tz) else {
                    continue;
                };
                let (x0, x1) = (a.x + d.x * t0, a.x + d.x * t1);
                let (xl, xh) = (
                    self.coord(x0.min(x1) - slack, 0),
                    self.coord(x0.max(x1) + slack, 0),
                );
                if xh < x_lo as isize || xl > x_hi as isize {
                    continue;
                }
                let (xl, xh) = (xl.max(x_lo as isize) as usize, (xh as usize).min(x_hi));
                let row = (z * self.dims[1] + y) * self.dims[0];
                row_slots(
                    self.starts[row + xl] as usize,
                    self.starts[row + xh + 1] as usize,
                );
            }
        }
    }

    /// Calls `visit(i)` for every point index in cells overlapping the box `lo..hi`
    /// (a superset of the points in the box).
    pub(crate) fn for_each_in_box(
        &self,
        min: &Point3<f64>,
        max: &Point3<f64>,
        mut visit: impl FnMut(usize),
    ) {
        let Some((lo, hi)) = self.cell_range(min, max) else {
            return;
        };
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

    /// `n` points on a Lissajous-like curve through a 10 × 8 × 6 cm box (m).
    fn curve_points(n: usize) -> Vec<Point3<f64>> {
        (0..n)
            .map(|i| {
                let t = i as f64 * 0.37;
                Point3::new(
                    t.sin() * 0.05,
                    (1.3 * t).cos() * 0.04,
                    (0.7 * t).sin() * 0.03,
                )
            })
            .collect()
    }

    /// The world-frame box filter keeps every point the link-frame box test accepts (also
    /// points on the box's faces and corners) and drops points clearly outside.
    #[test]
    fn box_filter_keeps_every_point_in_the_box() {
        let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let hand = HandModel::load(
            root.join("fixtures/hands/three_finger.urdf"),
            &crate::hand::HandLoadOptions::default(),
        )
        .unwrap();
        let geometry = HandGeometry::new(&hand);
        let mut seed = 3u64;
        let mut uniform = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut inside, mut dropped) = (0, 0);
        for link in (0..hand.links.len()).filter(|&l| geometry.has_shapes(l)) {
            let (lo, hi) = geometry.boxes[link];
            for _ in 0..200 {
                let axis = Vector3::new(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5);
                let pose = Isometry3::new(
                    Vector3::new(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5),
                    axis * 6.0,
                );
                let filter = geometry.box_filter(link, &pose);
                for k in 0..40 {
                    // Corners and face points exactly, then points in and around the box.
                    let local = Point3::from(Vector3::from_fn(|a, _| {
                        let u = uniform();
                        match k % 4 {
                            0 => [lo[a], hi[a]][(u * 2.0) as usize % 2],
                            1 if a == 0 => lo[a],
                            _ => lo[a] + (hi[a] - lo[a]) * (1.4 * u - 0.2),
                        }
                    }));
                    let world = pose * local;
                    if geometry.in_box(link, &(pose.inverse() * world)) {
                        inside += 1;
                        assert!(filter.may_contain(&world), "link {link}: {local:?} dropped");
                    } else if !filter.may_contain(&world) {
                        dropped += 1;
                    }
                }
            }
        }
        assert!(
            inside > 1000 && dropped > 1000,
            "inside {inside}, dropped {dropped}"
        );
    }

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
                assert!(Segment::new(a, b).distance_squared(&p).sqrt() <= radius * (1.0 + 1e-12));
            }
            // Tight: the middle of the box's longest edge lies on the capsule surface.
            let half = (maxs - mins) * 0.5;
            assert!(radius < half.norm());
        }
    }

    #[test]
    fn segment_scan_finds_every_point_near_the_segment_and_fewer_than_its_box() {
        let points = curve_points(4000);
        let grid = PointGrid::new(&points, 0.004);
        let (mut visited_segment, mut visited_box) = (0, 0);
        for (a, b) in [
            (
                Point3::new(-0.04, -0.03, -0.02),
                Point3::new(0.04, 0.03, 0.02),
            ),
            (Point3::new(0.01, -0.05, 0.0), Point3::new(0.01, 0.05, 0.0)),
            (Point3::new(0.0, 0.0, 0.0), Point3::new(0.0, 0.0, 0.0)),
            (Point3::new(0.3, 0.0, 0.0), Point3::new(0.4, 0.1, 0.0)),
        ] {
            let reach = 0.012;
            let mut found = Vec::new();
            grid.for_each_near_segment(&a, &b, reach, |i| {
                visited_segment += 1;
                if Segment::new(a, b).distance_squared(&points[i]) <= reach * reach {
                    found.push(i);
                }
            });
            let r = Vector3::repeat(reach);
            grid.for_each_in_box(&(a.inf(&b) - r), &(a.sup(&b) + r), |_| visited_box += 1);
            found.sort();
            let scan: Vec<usize> = (0..points.len())
                .filter(|&i| Segment::new(a, b).distance_squared(&points[i]) <= reach * reach)
                .collect();
            assert_eq!(found, scan);
        }
        assert!(
            2 * visited_segment < visited_box,
            "segment scan visits {visited_segment}, box scan {visited_box}"
        );
    }

    #[test]
    fn kept_segment_neighbourhood_lists_every_point_a_full_scan_finds() {
        let points = curve_points(4000);
        let grid = PointGrid::new(&points, 0.004);
        let (reach, margin) = (0.012, 0.002);
        let mut near = SegmentNeighbourhood::default();
        let (mut a, mut b) = (
            Point3::new(-0.04, -0.03, -0.02),
            Point3::new(0.0, 0.01, 0.02),
        );
        let (mut kept, mut gathered) = (0, 0);
        for k in 0..400 {
            // A walk with steps below and above the margin, and an occasional jump.
            let t = k as f64;
            let size = if k % 50 == 49 {
                0.03
            } else {
                0.0015 * (1.0 + (0.3 * t).sin())
            };
            let step = Vector3::new((1.7 * t).sin(), (2.3 * t).cos(), (0.9 * t).sin()) * size;
            a += step;
            b -= step * 0.5;
            // Every point in slot order, tested directly.
            let segment = Segment::new(a, b);
            let scan: Vec<usize> = (0..points.len())
                .filter(|&slot| segment.distance_squared(&grid.sorted[slot]) <= reach * reach)
                .map(|slot| grid.indices[slot] as usize)
                .collect();
            let before = near.ends;
            let mut listed = Vec::new();
            grid.for_each_kept_near_segment(&mut near, &a, &b, reach, margin, |i, p| {
                assert_eq!(*p, points[i]);
                assert!(
                    segment.distance_squared(p).sqrt() <= reach + 2.0 * margin + 1e-12,
                    "step {k}: point {i} listed though beyond reach + 2 margins"
                );
                if segment.distance_squared(p) <= reach * reach {
                    listed.push(i);
                }
            });
            // The points within reach, in the same order: sums over them round identically.
            assert_eq!(listed, scan, "step {k}");
            if near.ends == before {
                kept += 1;
            } else {
                gathered += 1;
            }
        }
        assert!(
            kept > 100 && gathered > 20,
            "kept {kept}, gathered {gathered}"
        );
    }

    #[test]
    fn nearest_grid_finds_the_nearest_point_within_its_radius() {
        let points = curve_points(800);
        let radius = 0.01;
        let nearest = NearestGrid::new(&points, &PointGrid::new(&points, 0.004), 0.004, radius);
        let (mut found, mut none) = (0, 0);
        for k in 0..3000 {
            let t = k as f64 * 0.731;
            let x = Point3::new(
                0.07 * (1.1 * t).sin(),
                0.06 * (0.9 * t).cos(),
                0.05 * (1.7 * t).sin(),
            );
            let brute = (0..points.len())
                .map(|i| (i, (points[i] - x).norm_squared()))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .filter(|(_, d2)| *d2 <= radius * radius);
            assert_eq!(nearest.nearest(&points, &x), brute, "at {x:?}");
            if brute.is_some() {
                found += 1;
            } else {
                none += 1;
            }
        }
        assert!(found > 300 && none > 300, "found {found}, none {none}");
        // A lattice and lattice-aligned queries: many exactly equal distances, where the
        // early exit must still find a nearest point.
        let lattice: Vec<Point3<f64>> = (0..1000)
            .map(|k| Point3::new((k % 10) as f64, (k / 10 % 10) as f64, (k / 100) as f64) * 0.002)
            .collect();
        let nearest = NearestGrid::new(&lattice, &PointGrid::new(&lattice, 0.004), 0.001, 0.004);
        let mut ties = 0;
        for k in 0..2000 {
            let x =
                Point3::new((k % 19) as f64, (k / 19 % 19) as f64, (k / 361 % 19) as f64) * 0.001;
            let brute = lattice
                .iter()
                .map(|p| (p - x).norm_squared())
                .fold(f64::INFINITY, f64::min);
            let (i, d2) = nearest.nearest(&lattice, &x).expect("inside the lattice");
            assert_eq!(d2, brute, "at {x:?}");
            assert_eq!((lattice[i] - x).norm_squared(), d2);
            ties += usize::from(
                lattice
                    .iter()
                    .filter(|p| (*p - x).norm_squared() == brute)
                    .count()
                    > 1,
            );
        }
        assert!(ties > 500, "only {ties} queries with tied nearest points");
    }

    #[test]
    fn grid_finds_exactly_the_points_a_scan_finds() {
        let points = curve_points(500);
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
