//! The object model: a checked, repaired mesh behind parry's BVH, answering the geometric
//! questions synthesis and simulation ask (signed distance, closest point, outward normal),
//! plus surface sampling, mass properties and a cached convex decomposition.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::sync::OnceLock;

use nalgebra::{Matrix3, Point3, Unit, Vector3};
use parry3d_f64::mass_properties::MassProperties as ParryMassProperties;
use parry3d_f64::shape::{TriMesh, TriMeshFlags, TrianglePointLocation};
use parry3d_f64::transformation::vhacd::{VHACD, VHACDParameters};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::check::{BoundingBox, MeshReport, check_and_repair, triangle_area};
use super::load::{RawMesh, read_mesh_file};
use super::seed_grid::{Projection, SeedGrid};
use super::units::MeshScale;
use crate::error::{ErrorKind, HoldfastError, Result};
use crate::math::{from_parry_matrix, from_parry_point, from_parry_vector, to_parry_point};

/// Below this distance (as a fraction of the characteristic length) a point counts as on the
/// surface, and the normal comes from the closest feature's pseudo-normal instead of the
/// (numerically meaningless) direction to the closest point.
const ON_SURFACE_FRACTION: f64 = 1e-9;

/// The answer to a point query against the object surface (object frame, m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceQuery {
    /// Signed distance to the surface (m): negative inside, positive outside.
    pub signed_distance: f64,
    /// The closest point on the surface (m).
    pub closest_point: Point3<f64>,
    /// Outward unit normal, equal to the gradient of the signed distance at the query point
    /// (away from the surface and the medial axis). Its derivative is not provided: callers
    /// treat it as piecewise constant.
    pub normal: Unit<Vector3<f64>>,
    /// Index of the triangle the closest point lies on.
    pub triangle: u32,
}

/// A point on the surface with its outward unit normal (object frame, m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceSample {
    /// Point on the surface (m).
    pub point: Point3<f64>,
    /// Outward unit normal of the triangle the point lies on.
    pub normal: Unit<Vector3<f64>>,
}

/// How heavy the object is: a total mass or a uniform density.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MassSpec {
    /// Total mass (kg).
    Mass(f64),
    /// Uniform density (kg/m³).
    Density(f64),
}

/// Rigid-body mass properties in the object frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassProperties {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass (m).
    pub center_of_mass: Point3<f64>,
    /// Inertia tensor about the centre of mass, in object-frame axes (kg·m²).
    pub inertia: Matrix3<f64>,
}

/// One convex piece of a convex decomposition, in the object frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvexPart {
    /// Hull vertices (m).
    pub vertices: Vec<Point3<f64>>,
    /// Hull triangles, indices into `vertices`, facing outwards.
    pub triangles: Vec<[u32; 3]>,
}

/// VHACD settings used by [`ObjectModel::convex_decomposition`]: a 64³ voxel grid resolves a
/// mug handle (its hole spans several voxels at household scale) while staying well under a
/// second per object; concavity 0.0025 of the bbox splits the handle from the cup.
pub fn simulation_vhacd_parameters() -> VHACDParameters {
    VHACDParameters {
        resolution: 64,
        concavity: 0.0025,
        max_convex_hulls: 32,
        ..VHACDParameters::default()
    }
}

/// A checked object mesh with its BVH, ready for queries. `Send + Sync`: share it freely.
pub struct ObjectModel {
    trimesh: TriMesh,
    /// Distance bounds that keep parry's BVH search short; answers are unchanged. Built on
    /// the first query (about 0.6 G instructions for a 32³ grid): models that are only
    /// sampled, like the initialisation's convex hull, never pay for it.
    seed_grid: OnceLock<SeedGrid>,
    report: MeshReport,
    /// Cumulative triangle areas (m²), for area-weighted sampling.
    area_cdf: Vec<f64>,
    convex_parts: OnceLock<Vec<ConvexPart>>,
}

impl std::fmt::Debug for ObjectModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ObjectModel")
            .field("report", &self.report)
            .finish_non_exhaustive()
    }
}

impl ObjectModel {
    /// Reads, checks and repairs the mesh file at `path`. Errors name the file.
    pub fn load(path: &Path) -> Result<Self> {
        Self::load_scaled(path, MeshScale::default())
    }

    /// [`ObjectModel::load`] of a file whose coordinates are in units of `scale` (metres per
    /// file unit).
    pub fn load_scaled(path: &Path, scale: MeshScale) -> Result<Self> {
        let raw = read_mesh_file(path)?;
        Self::from_raw_scaled(&raw, scale).map_err(|e| e.in_file(path))
    }

    /// [`ObjectModel::from_raw`] of coordinates in units of `scale` (metres per file unit);
    /// the report states the scale.
    pub fn from_raw_scaled(raw: &RawMesh, scale: MeshScale) -> Result<Self> {
        let mut model = Self::from_raw(&raw.scaled(scale))?;
        model.report.scale = scale.metres_per_unit();
        Ok(model)
    }

    /// Checks and repairs `raw` and builds the model. Refuses (`InvalidMesh`) a mesh with no
    /// triangles or that encloses no volume. An open mesh is accepted; its report says the
    /// sign of the signed distance is unreliable near its holes.
    pub fn from_raw(raw: &RawMesh) -> Result<Self> {
        let checked = check_and_repair(raw)?;
        let report = checked.report;
        if report.triangles == 0 {
            let why = if report.degenerate_faces > 0 {
                format!(
                    "the mesh has no triangles left after dropping {} degenerate faces",
                    report.degenerate_faces
                )
            } else {
                "the mesh has no triangles".to_string()
            };
            return Err(HoldfastError::new(ErrorKind::InvalidMesh, why));
        }
        if report.problems.iter().any(|p| p.starts_with("zero volume")) || report.volume <= 0.0 {
            return Err(HoldfastError::new(
                ErrorKind::InvalidMesh,
                format!(
                    "the mesh encloses no positive volume ({:e} m³): it is flat or an open, \
                     inward-facing surface ({} boundary edges)",
                    report.volume, report.boundary_edges
                ),
            ));
        }
        let mesh = checked.mesh;
        // ORIENTED: pseudo-normals at vertices and edges make inside/outside exact for a closed
        // oriented mesh (Baerentzen & Aanaes).
        let trimesh = TriMesh::with_flags(
            mesh.vertices.iter().map(to_parry_point).collect(),
            mesh.triangles.clone(),
            TriMeshFlags::ORIENTED,
        )
        .map_err(|e| HoldfastError::new(ErrorKind::InvalidMesh, e.to_string()))?;
        let mut total = 0.0;
        let area_cdf = mesh
            .triangles
            .iter()
            .map(|t| {
                total += triangle_area(&mesh.vertices, t);
                total
            })
            .collect();
        Ok(Self {
            trimesh,
            seed_grid: OnceLock::new(),
            report,
            area_cdf,
            convex_parts: OnceLock::new(),
        })
    }

    /// The check report of the repaired mesh.
    pub fn report(&self) -> &MeshReport {
        &self.report
    }

    /// The repaired mesh as parry holds it (object frame, m).
    pub fn trimesh(&self) -> &TriMesh {
        &self.trimesh
    }

    /// Signed distance from `p` to the surface (m): negative inside, positive outside.
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let (proj, _) = self.project(p);
        let d = (from_parry_point(proj.point) - p).norm();
        if proj.is_inside { -d } else { d }
    }

    /// Signed distance, closest point, outward normal and triangle for `p` (m).
    pub fn query(&self, p: &Point3<f64>) -> SurfaceQuery {
        let (proj, (triangle, location)) = self.project(p);
        let closest_point = from_parry_point(proj.point);
        let offset = p - closest_point;
        let d = offset.norm();
        let sign = if proj.is_inside { -1.0 } else { 1.0 };
        let normal = if d > ON_SURFACE_FRACTION * self.report.characteristic_length {
            // The gradient of ±|p − c|: away from the surface outside, towards it inside.
            Unit::new_unchecked(offset * (sign / d))
        } else {
            self.feature_normal(triangle, location)
        };
        SurfaceQuery {
            signed_distance: sign * d,
            closest_point,
            normal,
            triangle,
        }
    }

    /// parry's surface projection of `p` with its inside flag from the pseudo-normals,
    /// exactly as `TriMesh::project_local_point_and_get_location(p, false)` answers it.
    fn project(&self, p: &Point3<f64>) -> Projection {
        self.seed_grid().project(&self.trimesh, to_parry_point(p))
    }

    /// Builds the query acceleration grid now (in parallel) rather than on the first query:
    /// callers about to query from several threads avoid all but one of them waiting for it.
    pub fn prepare_queries(&self) {
        self.seed_grid();
    }

    fn seed_grid(&self) -> &SeedGrid {
        self.seed_grid.get_or_init(|| SeedGrid::new(&self.trimesh))
    }

    /// Bytes the query acceleration grid holds (for memory budgeting).
    pub fn query_grid_bytes(&self) -> usize {
        self.seed_grid().memory_bytes()
    }

    /// The outward (pseudo-)normal of the face, edge or vertex a projection landed on.
    fn feature_normal(&self, triangle: u32, location: TrianglePointLocation) -> Unit<Vector3<f64>> {
        let face = self.face_normal(triangle);
        let Some(pseudo) = self.trimesh.pseudo_normals() else {
            return face;
        };
        let n = match location {
            TrianglePointLocation::OnEdge(i, _) => pseudo
                .edges_pseudo_normal
                .get(triangle as usize)
                .map(|e| e[i as usize]),
            TrianglePointLocation::OnVertex(i) => {
                let v = self.trimesh.indices()[triangle as usize][i as usize];
                pseudo.vertices_pseudo_normal.get(v as usize).copied()
            }
            TrianglePointLocation::OnFace(..) | TrianglePointLocation::OnSolid => None,
        };
        n.and_then(|n| Unit::try_new(from_parry_vector(n), 1e-12))
            .unwrap_or(face)
    }

    fn face_normal(&self, triangle: u32) -> Unit<Vector3<f64>> {
        self.trimesh
            .triangle(triangle)
            .normal()
            .map(|n| Unit::new_normalize(from_parry_vector(n)))
            .unwrap_or_else(Vector3::z_axis)
    }

    /// Centre of mass of the solid at uniform density (m).
    pub fn center_of_mass(&self) -> Point3<f64> {
        self.report.center_of_mass
    }

    /// Largest distance from the centre of mass to the surface (m).
    pub fn characteristic_length(&self) -> f64 {
        self.report.characteristic_length
    }

    /// Axis-aligned bounding box (m).
    pub fn bounding_box(&self) -> BoundingBox {
        self.report.bbox
    }

    /// `count` points drawn uniformly over the surface area, deterministic from `seed`.
    pub fn sample_surface(&self, count: usize, seed: u64) -> Vec<SurfaceSample> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let total = self.area_cdf.last().copied().unwrap_or(0.0);
        (0..count)
            .map(|_| {
                let target = rng.random::<f64>() * total;
                let t = self
                    .area_cdf
                    .partition_point(|&c| c <= target)
                    .min(self.area_cdf.len() - 1) as u32;
                let tri = self.trimesh.triangle(t);
                // Uniform on the triangle: fold the unit square onto it.
                let (mut u, mut v) = (rng.random::<f64>(), rng.random::<f64>());
                if u + v > 1.0 {
                    (u, v) = (1.0 - u, 1.0 - v);
                }
                let point = tri.a + (tri.b - tri.a) * u + (tri.c - tri.a) * v;
                SurfaceSample {
                    point: from_parry_point(point),
                    normal: self.face_normal(t),
                }
            })
            .collect()
    }

    /// `count` well-spread surface points: farthest-point sampling from an area-weighted pool
    /// of 10 × `count` points (as DexGraspNet selects its penetration samples), deterministic
    /// from `seed`. Costs O(count² × 10).
    pub fn sample_surface_farthest_point(&self, count: usize, seed: u64) -> Vec<SurfaceSample> {
        let pool = self.sample_surface(count.saturating_mul(10), seed);
        if pool.len() <= count {
            return pool;
        }
        let points: Vec<Point3<f64>> = pool.iter().map(|s| s.point).collect();
        farthest_point_order(&points, count)
            .into_iter()
            .map(|i| pool[i])
            .collect()
    }

    /// Mass, centre of mass and inertia about it (kg, m, kg·m²) for a given mass or density.
    pub fn mass_properties(&self, spec: MassSpec) -> MassProperties {
        let density = match spec {
            MassSpec::Density(rho) => rho,
            MassSpec::Mass(m) => m / self.report.volume,
        };
        let mp = ParryMassProperties::from_trimesh(
            density,
            self.trimesh.vertices(),
            self.trimesh.indices(),
        );
        MassProperties {
            mass: mp.mass(),
            center_of_mass: from_parry_point(mp.local_com),
            inertia: from_parry_matrix(&mp.reconstruct_inertia_matrix()),
        }
    }

    /// Convex decomposition for simulation ([`simulation_vhacd_parameters`]), computed on first
    /// call and cached: later calls are free.
    pub fn convex_decomposition(&self) -> &[ConvexPart] {
        self.convex_parts
            .get_or_init(|| self.convex_decomposition_with(&simulation_vhacd_parameters()))
    }

    /// Convex decomposition with explicit VHACD parameters (not cached).
    pub fn convex_decomposition_with(&self, params: &VHACDParameters) -> Vec<ConvexPart> {
        let vertices = self.trimesh.vertices();
        let indices = self.trimesh.indices();
        let decomposition = VHACD::decompose(params, vertices, indices, true);
        // Exact hulls (clipped input triangles) are tighter; parry asserts when a part has no
        // surface voxel, so fall back to the voxel hulls in that case.
        let hulls = catch_unwind(AssertUnwindSafe(|| {
            decomposition.compute_exact_convex_hulls(vertices, indices)
        }))
        .unwrap_or_else(|_| decomposition.compute_convex_hulls(params.convex_hull_downsampling));
        hulls
            .into_iter()
            .filter(|(_, t)| !t.is_empty())
            .map(|(v, t)| ConvexPart {
                vertices: v.into_iter().map(from_parry_point).collect(),
                triangles: t,
            })
            .collect()
    }
}

/// The first `count` indices of farthest-point sampling over `points`: index 0, then again
/// and again the point farthest from those chosen (the lowest index among equally far ones).
/// Exactly the plain O(count × points) scan's choice, but each step only updates the points
/// whose distance to the chosen set can shrink: those within the current largest distance of
/// the new point, found in a slab of the points sorted by x, with the running maxima kept
/// per block of 64 sorted points (about a sixth of the plain scan's work for 2 000 of
/// 20 000 points on a sphere).
fn farthest_point_order(points: &[Point3<f64>], count: usize) -> Vec<usize> {
    const BLOCK: usize = 64;
    let n = points.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| points[a].x.total_cmp(&points[b].x).then(a.cmp(&b)));
    let xs: Vec<f64> = order.iter().map(|&i| points[i].x).collect();
    // Squared distance to the chosen set, by sorted position.
    let mut nearest = vec![f64::INFINITY; n];
    // Per block: (largest squared distance, lowest original index attaining it).
    let best_of = |nearest: &[f64], block: usize| {
        let range = block * BLOCK..((block + 1) * BLOCK).min(n);
        range.fold((f64::NEG_INFINITY, usize::MAX), |best, s| {
            pick_farther(best, (nearest[s], order[s]))
        })
    };
    let mut block_best: Vec<(f64, usize)> = (0..n.div_ceil(BLOCK))
        .map(|b| best_of(&nearest, b))
        .collect();
    let mut chosen = Vec::with_capacity(count);
    let (mut next, mut largest) = (0usize, f64::INFINITY);
    for _ in 0..count.min(n) {
        chosen.push(next);
        let c = points[next];
        // Points farther than `largest` (≥ every current distance) cannot get closer.
        let (lo, hi) = if largest.is_finite() {
            let r = largest.sqrt() * (1.0 + 1e-12);
            (
                xs.partition_point(|&x| x < c.x - r),
                xs.partition_point(|&x| x <= c.x + r),
            )
        } else {
            (0, n)
        };
        for s in lo..hi {
            let d = (points[order[s]] - c).norm_squared();
            if d < nearest[s] {
                nearest[s] = d;
            }
        }
        if lo < hi {
            let touched = lo / BLOCK..=(hi - 1) / BLOCK;
            for (best, block) in block_best[touched.clone()].iter_mut().zip(touched) {
                *best = best_of(&nearest, block);
            }
        }
        (largest, next) = block_best
            .iter()
            .fold((f64::NEG_INFINITY, usize::MAX), |best, &b| {
                pick_farther(best, b)
            });
    }
    chosen
}

/// The farther of two (squared distance, index) candidates, the lower index on a tie.
fn pick_farther(a: (f64, usize), b: (f64, usize)) -> (f64, usize) {
    if b.0 > a.0 || (b.0 == a.0 && b.1 < a.1) {
        b
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn object_model_is_send_and_sync() {
        assert_send_sync::<ObjectModel>();
    }

    /// The plain farthest-point scan: every point's distance updated at every step.
    fn plain_farthest_point_order(points: &[Point3<f64>], count: usize) -> Vec<usize> {
        let mut nearest = vec![f64::INFINITY; points.len()];
        let mut chosen = Vec::new();
        let mut next = 0;
        for _ in 0..count {
            chosen.push(next);
            let c = points[next];
            let mut best = (0usize, -1.0f64);
            for (i, p) in points.iter().enumerate() {
                nearest[i] = nearest[i].min((p - c).norm_squared());
                if nearest[i] > best.1 {
                    best = (i, nearest[i]);
                }
            }
            next = best.0;
        }
        chosen
    }

    #[test]
    fn pruned_farthest_point_order_equals_the_plain_scan() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        // Random points in a flat box, and a lattice with duplicates (ties everywhere).
        let random: Vec<Point3<f64>> = (0..3000)
            .map(|_| {
                Point3::new(
                    rng.random::<f64>() * 0.1,
                    rng.random::<f64>() * 0.05,
                    rng.random::<f64>() * 0.01,
                )
            })
            .collect();
        let lattice: Vec<Point3<f64>> = (0..1200)
            .map(|i| Point3::new((i % 10) as f64, ((i / 10) % 6) as f64, (i % 7) as f64) * 0.01)
            .collect();
        for (points, count) in [(&random, 300), (&random, 3000), (&lattice, 400)] {
            assert_eq!(
                farthest_point_order(points, count),
                plain_farthest_point_order(points, count)
            );
        }
    }
}
