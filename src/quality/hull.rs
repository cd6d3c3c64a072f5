//! Convex hulls in 6-D by Quickhull (Barber, Dobkin & Huhdanpaa 1996) on joggled input, for
//! the Ferrari–Canny metric.
//!
//! Wrench clouds are degenerate by construction: each contact's cone-edge wrenches lie in one
//! 2-D plane, so the exact hull's facets hold many coplanar points. As with Qhull's `QJ`
//! option, every coordinate is first moved by a uniform random amount of at most 1e-10 of the
//! largest (from a fixed-seed generator, so the result is deterministic): the points are then
//! in general position, every facet is a simplex of 6 vertices with 6 neighbours (neighbour i
//! across from vertex i), and no facet merging is needed. If a check fails (a facet too thin
//! for its plane, or through the interior point; a visible region that is not a disc; a
//! nearest plane that cuts the hull, below) the hull is built again with other random moves,
//! then with larger ones.
//!
//! The joggle only chooses the facets. Their planes and the volume are then computed from the
//! points as given: the joggled hull's facets triangulate the exact hull's, except for slivers
//! that the joggle alone tilted across the exact hull's ridges, whose given vertices are
//! affinely dependent. Those are dropped, so the planes are the exact hull's (where the origin
//! is outside, a sliver's plane can pass farther from it than any facet's, which is why
//! Qhull's joggled ε there depends on the joggle), and the plane nearest the origin is checked
//! against every point. The points are also scaled by a power of two (exact) to a largest
//! coordinate in [0.5, 1), so that no product overflows and tolerances are absolute.

use nalgebra::Vector6;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Dimension of the hull.
const DIM: usize = 6;

type Point = [f64; DIM];

/// Absent facet or point.
const NONE: u32 = u32::MAX;

/// Joggle, relative to the largest coordinate: about Qhull's `QJ` default for such clouds
/// (30 000 times the distance rounding). A smaller one makes more slivers too thin for their
/// planes (at 1e-11, 330 of the fixture's 918 hulls are built twice or more; here 7), a larger
/// one is a coarser guide to the exact hull's facets.
const JOGGLE_RELATIVE: f64 = 1e-10;
/// Points closer than this in every coordinate (relative to the largest) are one point.
const COINCIDENT_RELATIVE: f64 = 0.1 * JOGGLE_RELATIVE;
/// Attempts at that joggle (each with other random moves) before it grows.
const JOGGLE_SAME_ATTEMPTS: u32 = 4;
/// Each further attempt multiplies the joggle by this...
const JOGGLE_GROWTH: f64 = 10.0;
/// ...this many times, to 1e-7 of the largest coordinate.
const JOGGLE_GROWTHS: u32 = 3;
/// Seed of the joggle generator (any fixed value: it makes the output deterministic).
const JOGGLE_SEED: u64 = 0x6a6f_6767_6c65;

/// Rounding of a point's distance to a facet plane, relative to the largest coordinate:
/// Qhull's bound for 6-D (`qh_distround`, about 6·√6 roundings of a coordinate), rounded up.
const DISTANCE_ROUNDING: f64 = 16.0 * f64::EPSILON;

/// Smallest pivot of a facet's plane, relative to the largest: below it the 6 points are
/// affinely dependent to working precision (a sliver thinner than a tenth of the joggle).
const PIVOT_RELATIVE_TOLERANCE: f64 = 1e-12;
/// The same for a facet's vertices as given: slivers across a ridge of the exact hull have
/// ratios of 1e-15 or less (rounding of the coordinates), facets of the exact hull 1e-6 or more
/// on the fixture's near-degenerate sets.
const EXACT_PIVOT_RELATIVE_TOLERANCE: f64 = 1e-12;
/// How far (relative to the largest coordinate) a point may be above the plane of the facet
/// nearest the origin, through given points, before that plane counts as cutting the hull
/// (beside its rounding, 16 ε over the pivot ratio).
const SUPPORT_TOLERANCE: f64 = 1e-12;

/// The planes and volume of a 6-D convex hull, in the input's coordinates.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Hull {
    /// Each facet's outward unit normal n and offset d: n·x + d = 0 on the facet, n·x + d > 0
    /// outside (input units). Facets of many points appear once per simplex of theirs.
    pub(crate) planes: Vec<(Vector6<f64>, f64)>,
    /// The origin's signed depth below the nearest facet plane, min over `planes` of −d,
    /// positive inside (input units). That plane is checked to have every point below it.
    pub(crate) origin_depth: f64,
    /// The hull's 6-D volume (input units to the sixth).
    pub(crate) volume: f64,
}

/// Why a hull could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum HullError {
    /// A coordinate is NaN or infinite (index of the point).
    NotFinite(usize),
    /// The points span fewer than 6 dimensions (to the tolerance) once joggled.
    Flat,
    /// Every joggle up to the largest failed the precision checks.
    Precision,
}

/// The convex hull of `points` (any number, any finite coordinates).
pub(crate) fn convex_hull(points: &[Vector6<f64>]) -> Result<Hull, HullError> {
    if let Some(index) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(HullError::NotFinite(index));
    }
    if points.len() <= DIM {
        return Err(HullError::Flat);
    }
    let largest = points.iter().map(|p| p.amax()).fold(0.0, f64::max);
    if largest == 0.0 {
        return Err(HullError::Flat);
    }
    // 2^exponent ≥ largest > 2^(exponent-1); dividing by it is exact and leaves coordinates in
    // (-1, 1). Clamped so that the power itself is finite (subnormal inputs lose precision).
    let exponent = (largest.log2().floor() as i32 + 1).clamp(-1020, 1020);
    let scale = 2f64.powi(exponent);
    let scaled: Vec<Point> = points
        .iter()
        .map(|p| std::array::from_fn(|i| p[i] / scale))
        .collect();
    // Points closer than the joggle's tenth would be joggled into facets thinner than the
    // joggle, whose planes (from the given points) rounding orients at random; the first of
    // each such cluster is kept, which moves ε and the volume by less than that distance.
    // Quadratic, but wrench clouds have tens of points, and the hull costs far more.
    let mut order: Vec<usize> = Vec::with_capacity(scaled.len());
    for (index, point) in scaled.iter().enumerate() {
        let coincident = order.iter().any(|&kept| {
            scaled[kept]
                .iter()
                .zip(point)
                .all(|(a, b)| (a - b).abs() <= COINCIDENT_RELATIVE)
        });
        if !coincident {
            order.push(index);
        }
    }

    let original: Vec<Point> = order.iter().map(|&i| scaled[i]).collect();
    let mut builder = Builder::default();
    let mut joggle = JOGGLE_RELATIVE;
    for attempt in 0..JOGGLE_SAME_ATTEMPTS + JOGGLE_GROWTHS {
        let mut rng = ChaCha8Rng::seed_from_u64(JOGGLE_SEED + u64::from(attempt));
        builder.points.clear();
        builder.points.extend(
            original
                .iter()
                .map(|p| std::array::from_fn(|k| p[k] + joggle * rng.random_range(-1.0..=1.0))),
        );
        builder.joggle = joggle;
        let built = builder.build();
        let failure = match built.and_then(|()| builder.output(&original, scale, exponent)) {
            Ok(hull) => return Ok(hull),
            Err(failure) => failure,
        };
        match failure {
            Failure::Flat => return Err(HullError::Flat),
            Failure::Precision(check) => {
                tracing::debug!(attempt, joggle, check, "6-D hull: precision check failed");
                if attempt + 1 >= JOGGLE_SAME_ATTEMPTS {
                    joggle *= JOGGLE_GROWTH;
                }
            }
        }
    }
    Err(HullError::Precision)
}

/// Why one attempt stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Failure {
    Flat,
    /// Which precision check failed.
    Precision(&'static str),
}

/// One simplicial facet.
#[derive(Debug, Clone, Copy)]
struct Facet {
    vertices: [u32; DIM],
    /// `neighbours[i]` shares every vertex but `vertices[i]`.
    neighbours: [u32; DIM],
    /// Outward unit normal; the interior point is the coordinate origin.
    normal: Point,
    /// n·x + offset = 0 on the plane; negative (the origin is inside).
    offset: f64,
    /// First point of the outside set (points above this facet and no earlier one), linked
    /// through `Builder::next_outside`.
    outside: u32,
    furthest: u32,
    furthest_distance: f64,
    alive: bool,
    /// The step that last measured the apex's distance to this facet, and whether it was
    /// visible then.
    seen_in_step: u32,
    visible: bool,
    /// The step that made this facet.
    born_in_step: u32,
    /// The apex's signed distance to the plane, when `seen_in_step` measured it.
    apex_distance: f64,
}

/// A horizon ridge: a visible facet's vertices but the one in `slot`, across which lies a
/// hidden facet.
#[derive(Debug, Clone, Copy)]
struct HorizonRidge {
    visible: u32,
    slot: usize,
}

/// The working state, kept between attempts so that retries allocate little.
#[derive(Default)]
struct Builder {
    /// Joggled, scaled points, then shifted so the interior point is the origin.
    points: Vec<Point>,
    /// The interior point (centroid of the initial simplex) in scaled coordinates.
    interior: Point,
    /// Largest move of a coordinate by the joggle.
    joggle: f64,
    /// Rounding of a distance to a facet plane (scaled units): a point must be twice this
    /// above a facet to be outside it, and the interior point this far below every facet.
    tolerance: f64,
    facets: Vec<Facet>,
    free_facets: Vec<u32>,
    next_outside: Vec<u32>,
    pending: Vec<u32>,
    visible: Vec<u32>,
    horizon: Vec<HorizonRidge>,
    new_facets: Vec<u32>,
    orphans: Vec<u32>,
    reached: Vec<u32>,
    step: u32,
}

#[inline]
fn dot(a: &Point, b: &Point) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]
}

#[inline]
fn sub(a: &Point, b: &Point) -> Point {
    std::array::from_fn(|i| a[i] - b[i])
}

/// A hyperplane n·x + offset = 0 through 6 points.
struct Plane {
    /// Unit normal, oriented so that the coordinate origin is on the negative side.
    normal: Point,
    offset: f64,
    /// 5! times the 5-D volume of the simplex on the points (the generalised cross product's
    /// norm): the cone from the origin over it has 6-D volume |offset|·this / 6!.
    cross_norm: f64,
    /// Smallest pivot over largest: near 0 when the points are nearly affinely dependent.
    pivot_ratio: f64,
}

impl Plane {
    /// By Gaussian elimination with complete pivoting of the 5 edge vectors from the first
    /// point; `None` if they are exactly dependent.
    fn through(points: &[Point; DIM]) -> Option<Self> {
        let base = points[0];
        let mut rows = [[0.0; DIM]; DIM - 1];
        for (row, p) in rows.iter_mut().zip(&points[1..]) {
            *row = sub(p, &base);
        }
        let mut columns: [usize; DIM] = std::array::from_fn(|i| i);
        let mut pivot_product = 1.0_f64;
        let (mut largest_pivot, mut smallest_pivot) = (0.0_f64, f64::INFINITY);
        for k in 0..DIM - 1 {
            let (mut pivot_row, mut pivot_column, mut pivot) = (k, k, 0.0_f64);
            for (r, row) in rows.iter().enumerate().skip(k) {
                for (c, &value) in row.iter().enumerate().skip(k) {
                    if value.abs() > pivot.abs() {
                        (pivot_row, pivot_column, pivot) = (r, c, value);
                    }
                }
            }
            if pivot == 0.0 {
                return None;
            }
            largest_pivot = largest_pivot.max(pivot.abs());
            smallest_pivot = smallest_pivot.min(pivot.abs());
            rows.swap(k, pivot_row);
            if pivot_column != k {
                for row in &mut rows {
                    row.swap(k, pivot_column);
                }
                columns.swap(k, pivot_column);
            }
            pivot_product *= pivot;
            let pivot_values = rows[k];
            for row in rows.iter_mut().skip(k + 1) {
                let factor = row[k] / pivot;
                for c in k + 1..DIM {
                    row[c] -= factor * pivot_values[c];
                }
            }
        }
        // Null vector in pivoted order with its free (last) component 1, by back substitution.
        let mut null = [0.0; DIM];
        null[DIM - 1] = 1.0;
        for k in (0..DIM - 1).rev() {
            let mut sum = 0.0;
            for c in k + 1..DIM {
                sum += rows[k][c] * null[c];
            }
            null[k] = -sum / rows[k][k];
        }
        let norm = dot(&null, &null).sqrt();
        let mut normal = [0.0; DIM];
        for (c, &column) in columns.iter().enumerate() {
            normal[column] = null[c] / norm;
        }
        let mut offset = -dot(&normal, &base);
        if offset > 0.0 {
            normal = normal.map(|c| -c);
            offset = -offset;
        }
        Some(Self {
            normal,
            offset,
            cross_norm: pivot_product.abs() * norm,
            pivot_ratio: smallest_pivot / largest_pivot,
        })
    }

    /// As [`Plane::through`], for a normal whose largest component is known to be near
    /// `free`: that component is set to 1 and the other five solved for by Gaussian
    /// elimination with partial pivoting, which skips complete pivoting's search. The pivot
    /// ratio is that of the 5×5 system.
    fn through_free(points: &[Point; DIM], free: usize) -> Option<Self> {
        const LAST: usize = DIM - 1;
        let base = points[0];
        // Rows: the edges from the first point, the free column swapped to the end, where it
        // is the right-hand side of the 5×5 system (negated).
        let mut rows = [[0.0; DIM]; DIM - 1];
        for (row, p) in rows.iter_mut().zip(&points[1..]) {
            *row = sub(p, &base);
            row.swap(free, LAST);
            row[LAST] = -row[LAST];
        }
        let mut inverse_pivots = [0.0; DIM - 1];
        let ok = eliminate::<0>(&mut rows, &mut inverse_pivots)
            && eliminate::<1>(&mut rows, &mut inverse_pivots)
            && eliminate::<2>(&mut rows, &mut inverse_pivots)
            && eliminate::<3>(&mut rows, &mut inverse_pivots)
            && eliminate::<4>(&mut rows, &mut inverse_pivots);
        if !ok {
            return None;
        }
        let mut normal = [0.0; DIM];
        normal[LAST] = 1.0;
        for k in (0..LAST).rev() {
            let mut sum = rows[k][LAST];
            for c in k + 1..LAST {
                sum -= rows[k][c] * normal[c];
            }
            normal[k] = sum * inverse_pivots[k];
        }
        normal.swap(free, LAST);
        let norm = dot(&normal, &normal).sqrt();
        let inverse_norm = 1.0 / norm;
        let mut normal = normal.map(|c| c * inverse_norm);
        let mut offset = -dot(&normal, &base);
        if offset > 0.0 {
            normal = normal.map(|c| -c);
            offset = -offset;
        }
        let (mut smallest, mut largest, mut product) = (f64::INFINITY, 0.0_f64, 1.0);
        for (k, row) in rows.iter().enumerate() {
            let pivot = row[k].abs();
            smallest = smallest.min(pivot);
            largest = largest.max(pivot);
            product *= pivot;
        }
        Some(Self {
            normal,
            offset,
            // The free component of the generalised cross product is the 5×5 determinant.
            cross_norm: product * norm,
            pivot_ratio: smallest / largest,
        })
    }
}

/// Step `K` of Gaussian elimination with partial pivoting on a 5×5 system with its
/// right-hand side as a sixth column; `false` on a zero pivot. Generic in `K` so that every
/// loop has constant bounds.
#[inline(always)]
fn eliminate<const K: usize>(
    rows: &mut [[f64; DIM]; DIM - 1],
    inverse_pivots: &mut [f64; DIM - 1],
) -> bool {
    let mut best = K;
    let mut best_value = rows[K][K].abs();
    for (r, row) in rows.iter().enumerate().skip(K + 1) {
        if row[K].abs() > best_value {
            best = r;
            best_value = row[K].abs();
        }
    }
    if best_value == 0.0 {
        return false;
    }
    rows.swap(K, best);
    let pivot_row = rows[K];
    let inverse = 1.0 / pivot_row[K];
    inverse_pivots[K] = inverse;
    for row in rows.iter_mut().skip(K + 1) {
        let factor = row[K] * inverse;
        for c in K + 1..DIM {
            row[c] -= factor * pivot_row[c];
        }
    }
    true
}

impl Builder {
    #[inline]
    fn distance(&self, facet: &Facet, point: u32) -> f64 {
        dot(&facet.normal, &self.points[point as usize]) + facet.offset
    }

    fn build(&mut self) -> Result<(), Failure> {
        // The scaled coordinates are below 1 in magnitude, and at most 2 from the interior
        // point.
        self.tolerance = 2.0 * DISTANCE_ROUNDING;
        self.facets.clear();
        self.free_facets.clear();
        self.pending.clear();
        self.step = 0;
        self.next_outside.clear();
        self.next_outside.resize(self.points.len(), NONE);

        let simplex = self.initial_simplex()?;
        let interior: Point = std::array::from_fn(|i| {
            simplex
                .iter()
                .map(|&v| self.points[v as usize][i])
                .sum::<f64>()
                / 7.0
        });
        self.interior = interior;
        for p in &mut self.points {
            *p = sub(p, &interior);
        }

        // Facet k of the simplex omits vertex k; across its vertex j lies facet j.
        for k in 0..7 {
            let mut vertices = [0; DIM];
            let mut neighbours = [0; DIM];
            for (slot, j) in (0..7).filter(|&j| j != k).enumerate() {
                vertices[slot] = simplex[j];
                neighbours[slot] = j as u32;
            }
            let id = self.add_facet(vertices, neighbours, None)?;
            debug_assert_eq!(id, k as u32);
        }
        let mut in_simplex = vec![false; self.points.len()];
        for &v in &simplex {
            in_simplex[v as usize] = true;
        }
        for point in 0..self.points.len() as u32 {
            if in_simplex[point as usize] {
                continue;
            }
            for facet in 0..7 {
                let distance = self.distance(&self.facets[facet as usize], point);
                if distance > 2.0 * self.tolerance {
                    self.add_outside(facet, point, distance);
                    break;
                }
            }
        }
        self.pending
            .extend((0..7).filter(|&f| self.facets[f as usize].outside != NONE));

        let mut cursor = 0;
        while cursor < self.pending.len() {
            let facet = self.pending[cursor];
            cursor += 1;
            let f = &self.facets[facet as usize];
            if f.alive && f.outside != NONE {
                self.add_point(facet)?;
            }
        }
        Ok(())
    }

    /// Seven affinely independent points spanning a large simplex: the extremes of the widest
    /// coordinate, then each time the point farthest from the affine span of those chosen.
    fn initial_simplex(&self) -> Result<[u32; 7], Failure> {
        let points = &self.points;
        let mut best = (0.0, 0, 0, 0);
        for axis in 0..DIM {
            let (mut low, mut high) = (0, 0);
            for (i, p) in points.iter().enumerate() {
                if p[axis] < points[low][axis] {
                    low = i;
                }
                if p[axis] > points[high][axis] {
                    high = i;
                }
            }
            let width = points[high][axis] - points[low][axis];
            if width > best.0 {
                best = (width, axis, low, high);
            }
        }
        let (width, _, low, high) = best;
        if width <= 0.0 {
            return Err(Failure::Flat);
        }
        let mut simplex = [0u32; 7];
        simplex[0] = low as u32;
        simplex[1] = high as u32;
        let origin = points[low];
        // Orthonormal basis of the chosen points' directions from `origin`.
        let mut basis: Vec<Point> = Vec::with_capacity(DIM);
        let direction = sub(&points[high], &origin);
        let norm = dot(&direction, &direction).sqrt();
        basis.push(direction.map(|c| c / norm));
        for vertex in simplex.iter_mut().skip(2) {
            let mut farthest = (0.0, 0usize, [0.0; DIM]);
            for (i, p) in points.iter().enumerate() {
                let mut residual = sub(p, &origin);
                // Twice, for orthogonality to working precision.
                for _ in 0..2 {
                    for b in &basis {
                        let along = dot(&residual, b);
                        for (r, bc) in residual.iter_mut().zip(b) {
                            *r -= along * bc;
                        }
                    }
                }
                let distance = dot(&residual, &residual).sqrt();
                if distance > farthest.0 {
                    farthest = (distance, i, residual);
                }
            }
            // A span no thicker than the joggle is flat to this hull; the caller's flatness
            // test (on singular values) normally decides first.
            if farthest.0 <= 10.0 * self.joggle {
                return Err(Failure::Flat);
            }
            *vertex = farthest.1 as u32;
            basis.push(farthest.2.map(|c| c / farthest.0));
        }
        Ok(simplex)
    }

    /// Adds the facet on `vertices` (plane through them, oriented away from the origin),
    /// reusing a dead slot.
    fn add_facet(
        &mut self,
        vertices: [u32; DIM],
        neighbours: [u32; DIM],
        free_column: Option<usize>,
    ) -> Result<u32, Failure> {
        let (normal, offset) = self.hyperplane(&vertices, free_column)?;
        let facet = Facet {
            vertices,
            neighbours,
            normal,
            offset,
            outside: NONE,
            furthest: NONE,
            furthest_distance: 0.0,
            alive: true,
            seen_in_step: 0,
            visible: false,
            born_in_step: 0,
            apex_distance: 0.0,
        };
        Ok(match self.free_facets.pop() {
            Some(id) => {
                self.facets[id as usize] = facet;
                id
            }
            None => {
                self.facets.push(facet);
                (self.facets.len() - 1) as u32
            }
        })
    }

    /// The unit normal (pointing away from the origin) and offset of the hyperplane through
    /// the facet's vertices.
    fn hyperplane(
        &self,
        vertices: &[u32; DIM],
        free_column: Option<usize>,
    ) -> Result<(Point, f64), Failure> {
        let points = vertices.map(|v| self.points[v as usize]);
        let plane = match free_column {
            Some(free) => Plane::through_free(&points, free),
            None => Plane::through(&points),
        };
        let plane = plane
            .filter(|plane| plane.pivot_ratio > PIVOT_RELATIVE_TOLERANCE)
            .ok_or(Failure::Precision("degenerate facet"))?;
        // The origin (interior) must lie clearly inside.
        if plane.offset >= -self.tolerance {
            return Err(Failure::Precision("facet through the interior point"));
        }
        Ok((plane.normal, plane.offset))
    }

    fn add_outside(&mut self, facet: u32, point: u32, distance: f64) {
        let f = &mut self.facets[facet as usize];
        self.next_outside[point as usize] = f.outside;
        f.outside = point;
        if distance > f.furthest_distance {
            f.furthest_distance = distance;
            f.furthest = point;
        }
    }

    /// Adds the farthest outside point of `start` to the hull: removes the facets it sees and
    /// cones the horizon to it.
    fn add_point(&mut self, start: u32) -> Result<(), Failure> {
        self.step += 1;
        let step = self.step;
        let apex = self.facets[start as usize].furthest;

        // The visible facets: connected to `start`, the apex above each.
        self.visible.clear();
        self.horizon.clear();
        {
            let f = &mut self.facets[start as usize];
            f.seen_in_step = step;
            f.visible = true;
            f.apex_distance = f.furthest_distance;
        }
        self.visible.push(start);
        let mut next = 0;
        while next < self.visible.len() {
            let facet = self.visible[next];
            next += 1;
            for slot in 0..DIM {
                let neighbour = self.facets[facet as usize].neighbours[slot];
                let n = &self.facets[neighbour as usize];
                let visible = if n.seen_in_step == step {
                    n.visible
                } else {
                    let distance = self.distance(n, apex);
                    // Within rounding of the plane the apex would make a new facet coplanar
                    // with this one, which only merging could mend: joggle again instead.
                    let visible = distance > 0.0;
                    let n = &mut self.facets[neighbour as usize];
                    n.seen_in_step = step;
                    n.visible = visible;
                    n.apex_distance = distance;
                    if visible {
                        self.visible.push(neighbour);
                    }
                    visible
                };
                if !visible {
                    self.horizon.push(HorizonRidge {
                        visible: facet,
                        slot,
                    });
                }
            }
        }
        if self.horizon.is_empty() {
            return Err(Failure::Precision("empty horizon"));
        }

        // The cone from the apex over the horizon. A visible facet's neighbour across a horizon
        // ridge becomes the new facet there, which is how `link_new_facets` finds them; the
        // visible facets are freed only after that.
        self.new_facets.clear();
        for h in 0..self.horizon.len() {
            let HorizonRidge { visible, slot } = self.horizon[h];
            let v = &self.facets[visible as usize];
            let hidden = v.neighbours[slot];
            let mut vertices = [apex; DIM];
            let mut r = 1;
            for (i, &vertex) in v.vertices.iter().enumerate() {
                if i != slot {
                    vertices[r] = vertex;
                    r += 1;
                }
            }
            let hidden_slot = self.facets[hidden as usize]
                .neighbours
                .iter()
                .position(|&x| x == visible)
                .ok_or(Failure::Precision("one-sided neighbour"))?;
            // The new plane is in the pencil of the visible and hidden facets' planes, and
            // passes through the apex: its largest normal component marks the column to free.
            let h = &self.facets[hidden as usize];
            let (above, below) = (v.apex_distance, -h.apex_distance);
            let estimate: Point =
                std::array::from_fn(|i| above * h.normal[i] + below * v.normal[i]);
            let mut free = 0;
            for i in 1..DIM {
                if estimate[i].abs() > estimate[free].abs() {
                    free = i;
                }
            }
            let neighbours = [hidden, NONE, NONE, NONE, NONE, NONE];
            let id = self.add_facet(vertices, neighbours, Some(free))?;
            self.facets[id as usize].born_in_step = step;
            self.facets[hidden as usize].neighbours[hidden_slot] = id;
            self.facets[visible as usize].neighbours[slot] = id;
            self.new_facets.push(id);
        }
        self.link_new_facets()?;

        // The visible facets' outside points, shared out among the new facets.
        self.orphans.clear();
        for &facet in &self.visible {
            let f = &mut self.facets[facet as usize];
            f.alive = false;
            let mut point = f.outside;
            while point != NONE {
                if point != apex {
                    self.orphans.push(point);
                }
                point = self.next_outside[point as usize];
            }
            self.free_facets.push(facet);
        }
        self.redistribute();
        Ok(())
    }

    fn redistribute(&mut self) {
        for i in 0..self.orphans.len() {
            let point = self.orphans[i];
            for j in 0..self.new_facets.len() {
                let facet = self.new_facets[j];
                let distance = self.distance(&self.facets[facet as usize], point);
                if distance > 2.0 * self.tolerance {
                    self.add_outside(facet, point, distance);
                    break;
                }
            }
        }
        for &facet in &self.new_facets {
            if self.facets[facet as usize].outside != NONE {
                self.pending.push(facet);
            }
        }
    }

    /// Joins the new facets to one another. New facet (apex, ridge r of visible facet V) meets,
    /// across from its ridge vertex x, the new facet on the apex and the 4-vertex subridge
    /// s = r − x: turning about s from V through visible facets, the first ridge crossed into
    /// a new facet is that facet's. Every new facet must be linked once per subridge, and all
    /// of them connected (the horizon is one boundary), or the visible set was not a disc.
    fn link_new_facets(&mut self) -> Result<(), Failure> {
        let step = self.step;
        for h in 0..self.horizon.len() {
            let HorizonRidge { visible, slot } = self.horizon[h];
            let facet = self.facets[visible as usize].neighbours[slot];
            let turn_start = self.facets[visible as usize].vertices[slot];
            for j in 1..DIM {
                if self.facets[facet as usize].neighbours[j] != NONE {
                    continue;
                }
                let x = self.facets[facet as usize].vertices[j];
                // Cross V's ridge without x; `through` is the vertex of the crossed ridge not
                // in s.
                let (mut previous, mut through) = (visible, turn_start);
                let mut current = self.neighbour_without(visible, x)?;
                let mut turns = 0;
                while self.facets[current as usize].born_in_step != step {
                    turns += 1;
                    if turns > self.visible.len() {
                        return Err(Failure::Precision("subridge without a new facet"));
                    }
                    let c = &self.facets[current as usize];
                    let entry = c
                        .neighbours
                        .iter()
                        .position(|&n| n == previous)
                        .ok_or(Failure::Precision("one-sided neighbour"))?;
                    let far = c.vertices[entry];
                    let next = self.neighbour_without(current, through)?;
                    (previous, through, current) = (current, far, next);
                }
                // `current` is the new facet on the apex, s and `through`.
                let other = &mut self.facets[current as usize];
                let back = other
                    .vertices
                    .iter()
                    .position(|&v| v == through)
                    .ok_or(Failure::Precision("subridge mismatch"))?;
                if other.neighbours[back] != NONE {
                    return Err(Failure::Precision("subridge on more than two new facets"));
                }
                other.neighbours[back] = facet;
                self.facets[facet as usize].neighbours[j] = current;
            }
        }
        // Connectedness, through the links just made.
        self.reached.clear();
        let first = self.new_facets[0];
        self.facets[first as usize].seen_in_step = step;
        self.reached.push(first);
        let mut next = 0;
        while next < self.reached.len() {
            let facet = self.reached[next];
            next += 1;
            for slot in 1..DIM {
                let neighbour = self.facets[facet as usize].neighbours[slot];
                let n = &mut self.facets[neighbour as usize];
                if n.seen_in_step != step {
                    n.seen_in_step = step;
                    self.reached.push(neighbour);
                }
            }
        }
        if self.reached.len() != self.new_facets.len() {
            return Err(Failure::Precision("horizon in pieces"));
        }
        Ok(())
    }

    /// The neighbour of `facet` across from its vertex `vertex`.
    #[inline]
    fn neighbour_without(&self, facet: u32, vertex: u32) -> Result<u32, Failure> {
        let f = &self.facets[facet as usize];
        let slot = f
            .vertices
            .iter()
            .position(|&v| v == vertex)
            .ok_or(Failure::Precision("subridge mismatch"))?;
        Ok(f.neighbours[slot])
    }

    /// The planes, the origin's depth and the volume, back in the input's coordinates (the
    /// scaled space is the input divided by `scale` = 2^`exponent`), from the points as they
    /// were before the joggle: the joggled hull gives the facets' vertices, the given points
    /// their planes. A facet whose given vertices are affinely dependent is an artefact of the
    /// joggle (a sliver across a ridge of the exact hull) and has no plane of its own; the
    /// others' planes are those of the exact hull's facets. The one nearest the origin must
    /// have every point below it, or this joggle misled and the attempt fails.
    fn output(&self, original: &[Point], scale: f64, exponent: i32) -> Result<Hull, Failure> {
        let mut planes = Vec::with_capacity(self.facets.len());
        // (index in `planes`, depth of the input's origin, pivot ratio) of the nearest plane.
        let mut nearest = (usize::MAX, f64::INFINITY, 0.0);
        let mut volume = 0.0;
        for f in self.facets.iter().filter(|f| f.alive) {
            let vertices = f
                .vertices
                .map(|v| sub(&original[v as usize], &self.interior));
            // Free the joggled normal's largest component: a facet of the exact hull has about
            // that normal, so its 5×5 system is well conditioned; a sliver's given vertices are
            // dependent, so every 5×5 system of theirs is singular.
            let mut free = 0;
            for i in 1..DIM {
                if f.normal[i].abs() > f.normal[free].abs() {
                    free = i;
                }
            }
            let Some(plane) = Plane::through_free(&vertices, free) else {
                continue;
            };
            // The cone from the interior point over the facet, counted negative if the given
            // points turn it inside out (the joggle moved a point across a facet of the exact
            // hull), so that the cones still add up to the hull.
            let same_side = dot(&plane.normal, &f.normal) >= 0.0;
            let cone = -plane.offset * plane.cross_norm;
            volume += if same_side { cone } else { -cone };
            if plane.pivot_ratio <= EXACT_PIVOT_RELATIVE_TOLERANCE || !same_side {
                continue;
            }
            // n·(x/scale − interior) + offset = 0  ⇔  n·x + scale·(offset − n·interior) = 0,
            // and the input's origin is −interior here.
            let origin_offset = plane.offset - dot(&plane.normal, &self.interior);
            if -origin_offset < nearest.1 {
                nearest = (planes.len(), -origin_offset, plane.pivot_ratio);
            }
            planes.push((Vector6::from(plane.normal), scale * origin_offset));
        }
        let (index, depth, pivot_ratio) = nearest;
        let Some(&(normal, offset)) = planes.get(index) else {
            return Err(Failure::Precision("no facet of the exact hull"));
        };
        // Rounding of the plane grows as its vertices near dependence.
        let slack = SUPPORT_TOLERANCE + 16.0 * f64::EPSILON / pivot_ratio;
        let normal: Point = normal.into();
        let offset = offset / scale;
        if original.iter().any(|p| dot(&normal, p) + offset > slack) {
            return Err(Failure::Precision("nearest plane not supporting"));
        }
        volume /= 720.0;
        // scale⁶, in two steps so that an intermediate does not overflow first.
        let volume = volume * 2f64.powi(3 * exponent) * 2f64.powi(3 * exponent);
        Ok(Hull {
            planes,
            origin_depth: depth * scale,
            volume,
        })
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Point3, Vector3};

    use super::*;
    use crate::quality::q1::cone_edge_wrenches;
    use crate::quality::{Contact, ContactSet, WrenchScaling};

    /// The origin's depth, which is the least over the planes.
    fn min_depth(hull: &Hull) -> f64 {
        let least = hull
            .planes
            .iter()
            .map(|(_, d)| -d)
            .fold(f64::INFINITY, f64::min);
        assert_eq!(hull.origin_depth, least);
        least
    }

    /// Every plane's normal is unit and no point is outside it by more than `slack`.
    fn assert_contains(hull: &Hull, points: &[Vector6<f64>], slack: f64) {
        assert!(!hull.planes.is_empty());
        for (normal, offset) in &hull.planes {
            assert!((normal.norm() - 1.0).abs() < 1e-12);
            for p in points {
                let distance = normal.dot(p) + offset;
                assert!(distance <= slack, "{p:?} is {distance:e} outside a facet");
            }
        }
    }

    fn factorial(n: u32) -> f64 {
        (1..=n).map(f64::from).product()
    }

    fn cube(low: f64, high: f64) -> Vec<Vector6<f64>> {
        (0..64u32)
            .map(|bits| Vector6::from_fn(|i, _| if bits >> i & 1 == 1 { high } else { low }))
            .collect()
    }

    #[test]
    fn cross_polytope_has_inradius_one_over_root_six() {
        let mut points = Vec::new();
        for axis in 0..DIM {
            for sign in [1.0, -1.0] {
                let mut p = Vector6::zeros();
                p[axis] = sign;
                points.push(p);
            }
        }
        let hull = convex_hull(&points).unwrap();
        // 2⁶ facets, one per orthant, each 1/√6 from the centre; volume 2⁶/6!.
        assert_eq!(hull.planes.len(), 64);
        for (normal, offset) in &hull.planes {
            assert!((offset + 1.0 / 6f64.sqrt()).abs() < 1e-12, "{offset}");
            assert!(
                normal
                    .iter()
                    .all(|c| (c.abs() - 1.0 / 6f64.sqrt()).abs() < 1e-12)
            );
        }
        assert!((hull.volume - 64.0 / factorial(6)).abs() < 1e-12 * hull.volume);
        assert_contains(&hull, &points, 1e-12);
    }

    #[test]
    fn simplex_facets_and_volume() {
        // The corner simplex 0, e1..e6 (volume 1/6!) scaled by 3 and shifted by 0.25 along
        // every axis, so that the origin lies outside its facets x_i = 0.25.
        let shift = Vector6::repeat(0.25);
        let mut points = vec![shift];
        for axis in 0..DIM {
            let mut p = Vector6::zeros();
            p[axis] = 3.0;
            points.push(p + shift);
        }
        let hull = convex_hull(&points).unwrap();
        assert_eq!(hull.planes.len(), 7);
        assert!((hull.volume - 3f64.powi(6) / factorial(6)).abs() < 1e-12 * hull.volume);
        // Signed depths of the origin: −0.25 for the six facets x_i = 0.25, 4.5/√6 for the
        // slanted one, Σx = 3 + 1.5.
        let mut depths: Vec<f64> = hull.planes.iter().map(|(_, d)| -d).collect();
        depths.sort_by(f64::total_cmp);
        for d in &depths[..6] {
            assert!((d + 0.25).abs() < 1e-12, "{depths:?}");
        }
        assert!((depths[6] - 4.5 / 6f64.sqrt()).abs() < 1e-12, "{depths:?}");
        assert_eq!(min_depth(&hull), depths[0]);
    }

    #[test]
    fn interior_and_duplicate_points_change_nothing() {
        // The cube [-1, 1]⁶ (facets of 32 coplanar points), each corner twice, and 500 random
        // points inside it, some within 1e-3 of a face.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut points = cube(-1.0, 1.0);
        points.extend(cube(-1.0, 1.0));
        for _ in 0..500 {
            points.push(Vector6::from_fn(|_, _| rng.random_range(-0.999..0.999)));
        }
        let hull = convex_hull(&points).unwrap();
        assert!(
            (min_depth(&hull) - 1.0).abs() < 1e-12,
            "{}",
            min_depth(&hull)
        );
        assert!((hull.volume - 64.0).abs() < 1e-12 * 64.0, "{}", hull.volume);
        assert_contains(&hull, &points, 1e-12);
        // Every plane is a cube face's: no interior point and no sliver sets one.
        for (normal, offset) in &hull.planes {
            assert!((normal.amax() - 1.0).abs() < 1e-12 && (offset + 1.0).abs() < 1e-12);
        }
        let cube_only = convex_hull(&cube(-1.0, 1.0)).unwrap();
        assert_eq!(
            cube_only.volume.to_bits(),
            convex_hull(&cube(-1.0, 1.0)).unwrap().volume.to_bits()
        );
        assert!((cube_only.volume - hull.volume).abs() < 1e-12 * 64.0);
    }

    #[test]
    fn nearly_coincident_points_are_one_point() {
        // Beside each corner of the cube, another within 1e-12 (not exactly equal, so not
        // merged): ε and the volume move by no more than that.
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut points = cube(-1.0, 1.0);
        for corner in cube(-1.0, 1.0) {
            points.push(corner + Vector6::from_fn(|_, _| rng.random_range(-1e-12..1e-12)));
        }
        let hull = convex_hull(&points).unwrap();
        assert!(
            (min_depth(&hull) - 1.0).abs() < 1e-11,
            "{}",
            min_depth(&hull)
        );
        assert!((hull.volume - 64.0).abs() < 1e-10 * 64.0, "{}", hull.volume);
        assert_contains(&hull, &points, 1e-11);
    }

    #[test]
    fn random_clouds_are_contained_and_independent_of_order() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for count in [7, 8, 12, 30, 80, 200] {
            let points: Vec<Vector6<f64>> = (0..count)
                .map(|_| Vector6::from_fn(|_, _| rng.random_range(-1.0..1.0)))
                .collect();
            let hull = convex_hull(&points).unwrap();
            assert_contains(&hull, &points, 1e-12);
            // Each plane passes through 6 of the points (it is a facet, not any supporting
            // plane).
            for (normal, offset) in &hull.planes {
                let on = points
                    .iter()
                    .filter(|p| (normal.dot(p) + offset).abs() < 1e-12)
                    .count();
                assert_eq!(on, 6, "{count} points");
            }
            let mut reversed = points.clone();
            reversed.reverse();
            let other = convex_hull(&reversed).unwrap();
            assert_eq!(hull.planes.len(), other.planes.len());
            assert!(
                (hull.volume - other.volume).abs() < 1e-12 * hull.volume,
                "{count}"
            );
            assert!(
                (min_depth(&hull) - min_depth(&other)).abs() < 1e-12,
                "{count}"
            );
        }
    }

    #[test]
    fn scale_is_exact_over_the_whole_range() {
        let points = cube(-0.5, 1.0);
        let reference = convex_hull(&points).unwrap();
        assert!((min_depth(&reference) - 0.5).abs() < 1e-12);
        for scale in [1e-300, 1e-20, 3.0, 1e20, 1e300] {
            let scaled: Vec<_> = points.iter().map(|p| p * scale).collect();
            let hull = convex_hull(&scaled).unwrap();
            let depth = min_depth(&hull) / scale;
            assert!((depth - 0.5).abs() < 1e-12, "{scale}: {depth}");
            if scale == 3.0 {
                assert!((hull.volume - 1.5f64.powi(6) * 3f64.powi(6)).abs() < 1e-9 * hull.volume);
            }
        }
    }

    #[test]
    fn bad_and_flat_inputs_are_errors_not_panics() {
        let mut points = cube(-1.0, 1.0);
        points[4][2] = f64::NAN;
        assert_eq!(convex_hull(&points), Err(HullError::NotFinite(4)));
        points[4][2] = f64::NEG_INFINITY;
        assert_eq!(convex_hull(&points), Err(HullError::NotFinite(4)));
        assert_eq!(convex_hull(&[]), Err(HullError::Flat));
        assert_eq!(convex_hull(&points[5..11]), Err(HullError::Flat));
        assert_eq!(convex_hull(&[Vector6::zeros(); 20]), Err(HullError::Flat));
        assert_eq!(
            convex_hull(&[Vector6::repeat(1.0); 20]),
            Err(HullError::Flat)
        );
        // The cube on a 5-D hyperplane of 6-D.
        let flat: Vec<_> = cube(-1.0, 1.0)
            .iter()
            .map(|p| Vector6::new(p[0], p[1], p[2], p[3], p[4], 0.5 * p[0] - p[2]))
            .collect();
        assert_eq!(convex_hull(&flat), Err(HullError::Flat));
    }

    /// A small wrench cloud: `count` contacts on a sphere, `edges`-edge cones, plus the
    /// cloud's brute-force ε (over every 6 points whose plane supports them all).
    fn wrench_cloud(rng: &mut ChaCha8Rng, count: usize, edges: usize) -> Vec<Vector6<f64>> {
        let contacts: Vec<Contact> = (0..count)
            .map(|_| {
                let d = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0)).normalize();
                let tilt = Vector3::from_fn(|_, _| rng.random_range(-0.4..0.4));
                Contact {
                    point: Point3::from(d * 0.05),
                    normal: -d + tilt,
                }
            })
            .collect();
        let scaling = WrenchScaling {
            characteristic_length: 0.05,
            ..WrenchScaling::default()
        };
        let set = ContactSet::new(&contacts, &scaling).unwrap();
        cone_edge_wrenches(&set, &set.frames, rng.random_range(0.2..1.0), edges)
    }

    /// The least signed depth of the origin over every hyperplane through 6 affinely
    /// independent points of `points` that has all of them on one side: the exact hull's
    /// facet planes, whatever their number of points.
    fn brute_force_min_depth(points: &[Vector6<f64>]) -> f64 {
        let centroid = points.iter().sum::<Vector6<f64>>() / points.len() as f64;
        let shifted: Vec<Point> = points.iter().map(|p| (p - centroid).into()).collect();
        let n = shifted.len();
        let mut best = f64::INFINITY;
        let mut chosen = [0usize; DIM];
        // Every increasing 6-tuple of indices.
        fn next(chosen: &mut [usize; DIM], n: usize) -> bool {
            for i in (0..DIM).rev() {
                if chosen[i] < n - DIM + i {
                    chosen[i] += 1;
                    for j in i + 1..DIM {
                        chosen[j] = chosen[j - 1] + 1;
                    }
                    return true;
                }
            }
            false
        }
        for (i, c) in chosen.iter_mut().enumerate() {
            *c = i;
        }
        loop {
            let vertices = chosen.map(|i| shifted[i]);
            if let Some(plane) = Plane::through(&vertices)
                && plane.pivot_ratio > 1e-9
                && shifted
                    .iter()
                    .all(|p| dot(&plane.normal, p) + plane.offset <= 1e-12)
            {
                // Depth of the origin, at −centroid in these coordinates.
                let depth = -(plane.offset - dot(&plane.normal, &centroid.into()));
                best = best.min(depth);
            }
            if !next(&mut chosen, n) {
                return best;
            }
        }
    }

    #[test]
    fn epsilon_matches_brute_force_on_wrench_clouds() {
        // Three contacts with 4 to 8 cone edges: closure and open sets, each cone's wrenches
        // coplanar, exact facets of many points.
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let (mut inside, mut outside) = (0, 0);
        for edges in [4, 4, 5, 5, 6, 6, 6, 8, 8] {
            let cloud = wrench_cloud(&mut rng, 3, edges);
            let hull = convex_hull(&cloud).unwrap();
            let depth = min_depth(&hull);
            let expected = brute_force_min_depth(&cloud);
            assert!(
                (depth - expected).abs() < 1e-12,
                "{edges} edges: {depth} vs {expected}"
            );
            assert_contains(&hull, &cloud, 1e-12);
            if depth > 0.0 {
                inside += 1;
            } else {
                outside += 1;
            }
        }
        assert!(
            inside >= 2 && outside >= 2,
            "inside {inside}, outside {outside}"
        );
    }

    #[test]
    fn same_input_same_output_on_any_thread() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let cloud = wrench_cloud(&mut rng, 5, 8);
        let reference = convex_hull(&cloud).unwrap();
        let results: Vec<Hull> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..4)
                .map(|_| scope.spawn(|| convex_hull(&cloud).unwrap()))
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        for hull in results {
            assert_eq!(hull, reference);
        }
    }
}
