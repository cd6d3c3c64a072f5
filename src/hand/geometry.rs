//! Collision shapes of hand links: primitives and convex hulls, their parry counterparts,
//! areas, signed distances and area-uniform surface sampling with outward normals.

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use parry3d_f64::shape::SharedShape;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::error::Result;
use crate::math::{from_parry_point, to_parry_point, to_parry_pose};

use super::invalid;

/// The geometry of a collision shape in its own frame (capsules and cylinders along local z).
#[derive(Debug, Clone, PartialEq)]
pub enum ShapeKind {
    /// Box with half extents along x, y, z (m).
    Box {
        /// Half extents (m).
        half_extents: Vector3<f64>,
    },
    /// Sphere.
    Sphere {
        /// Radius (m).
        radius: f64,
    },
    /// Capsule along local z: a segment from −half_length to +half_length dilated by radius.
    Capsule {
        /// Radius (m).
        radius: f64,
        /// Half length of the axis segment (m).
        half_length: f64,
    },
    /// Cylinder along local z.
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Half height (m).
        half_length: f64,
    },
    /// Convex hull of a mesh (or an approximated MJCF ellipsoid).
    ConvexMesh {
        /// Hull vertices (m).
        vertices: Vec<Point3<f64>>,
        /// Hull triangles, counter-clockwise seen from outside.
        triangles: Vec<[u32; 3]>,
        /// The mesh file it came from, if any.
        source: Option<PathBuf>,
    },
}

impl ShapeKind {
    /// The convex hull of `points` (m); `what` names the geometry in the error.
    pub fn convex_hull(
        points: &[Point3<f64>],
        source: Option<PathBuf>,
        what: &str,
    ) -> Result<ShapeKind> {
        let parry_points: Vec<_> = points.iter().map(to_parry_point).collect();
        let (vertices, triangles) = parry3d_f64::transformation::try_convex_hull(&parry_points)
            .map_err(|e| {
                invalid(format!(
                    "{what}: cannot build a convex hull of its {} points ({e:?})",
                    points.len()
                ))
            })?;
        Ok(ShapeKind::ConvexMesh {
            vertices: vertices.into_iter().map(from_parry_point).collect(),
            triangles,
            source,
        })
    }

    /// Short name of the kind: `box`, `sphere`, `capsule`, `cylinder`, `convex_mesh`.
    pub fn name(&self) -> &'static str {
        match self {
            ShapeKind::Box { .. } => "box",
            ShapeKind::Sphere { .. } => "sphere",
            ShapeKind::Capsule { .. } => "capsule",
            ShapeKind::Cylinder { .. } => "cylinder",
            ShapeKind::ConvexMesh { .. } => "convex_mesh",
        }
    }

    /// Surface area (m²).
    pub fn area(&self) -> f64 {
        match self {
            ShapeKind::Box { half_extents: h } => 8.0 * (h.x * h.y + h.y * h.z + h.z * h.x),
            ShapeKind::Sphere { radius } => 4.0 * PI * radius * radius,
            ShapeKind::Capsule {
                radius,
                half_length,
            } => 4.0 * PI * radius * radius + 4.0 * PI * radius * half_length,
            ShapeKind::Cylinder {
                radius,
                half_length,
            } => 2.0 * PI * radius * radius + 4.0 * PI * radius * half_length,
            ShapeKind::ConvexMesh {
                vertices,
                triangles,
                ..
            } => triangles
                .iter()
                .map(|t| triangle(vertices, t).2 * 0.5)
                .sum(),
        }
    }

    /// The parry shape and the rotation from our local frame to parry's (parry cylinders
    /// run along y, ours along z).
    fn to_parry(&self) -> (SharedShape, UnitQuaternion<f64>) {
        let identity = UnitQuaternion::identity();
        match self {
            ShapeKind::Box { half_extents: h } => (SharedShape::cuboid(h.x, h.y, h.z), identity),
            ShapeKind::Sphere { radius } => (SharedShape::ball(*radius), identity),
            ShapeKind::Capsule {
                radius,
                half_length,
            } => (SharedShape::capsule_z(*half_length, *radius), identity),
            ShapeKind::Cylinder {
                radius,
                half_length,
            } => (
                SharedShape::cylinder(*half_length, *radius),
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2),
            ),
            ShapeKind::ConvexMesh {
                vertices,
                triangles,
                ..
            } => {
                let points = vertices.iter().map(to_parry_point).collect();
                let shape = SharedShape::convex_mesh(points, triangles)
                    .or_else(|| {
                        SharedShape::convex_hull(
                            &vertices.iter().map(to_parry_point).collect::<Vec<_>>(),
                        )
                    })
                    // A hull built by `convex_hull` always converts; a ball keeps the
                    // type total for hand-built degenerate data.
                    .unwrap_or_else(|| SharedShape::ball(0.0));
                (shape, identity)
            }
        }
    }

    /// Appends `count` area-uniform surface samples `(point, outward unit normal)` in the
    /// shape's own frame.
    fn sample_surface(
        &self,
        rng: &mut ChaCha8Rng,
        count: usize,
        out: &mut Vec<(Point3<f64>, Vector3<f64>)>,
    ) {
        for _ in 0..count {
            out.push(self.sample_one(rng));
        }
    }

    fn sample_one(&self, rng: &mut ChaCha8Rng) -> (Point3<f64>, Vector3<f64>) {
        match self {
            ShapeKind::Box { half_extents: h } => {
                // Faces ±x, ±y, ±z have areas 4·h.y·h.z, 4·h.z·h.x, 4·h.x·h.y.
                let areas = [h.y * h.z, h.z * h.x, h.x * h.y];
                let axis = pick_weighted(rng, &areas);
                let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
                let mut p = Vector3::new(
                    h.x * (2.0 * rng.random::<f64>() - 1.0),
                    h.y * (2.0 * rng.random::<f64>() - 1.0),
                    h.z * (2.0 * rng.random::<f64>() - 1.0),
                );
                p[axis] = sign * h[axis];
                let mut n = Vector3::zeros();
                n[axis] = sign;
                (Point3::from(p), n)
            }
            ShapeKind::Sphere { radius } => {
                let n = random_unit(rng);
                (Point3::from(n * *radius), n)
            }
            ShapeKind::Capsule {
                radius,
                half_length,
            } => {
                let side = 4.0 * PI * radius * half_length;
                let caps = 4.0 * PI * radius * radius;
                if pick_weighted(rng, &[side, caps]) == 0 {
                    let (n, z) = cylinder_side(rng, *half_length);
                    (Point3::from(n * *radius + Vector3::z() * z), n)
                } else {
                    let n = random_unit(rng);
                    let centre = Vector3::z() * half_length.copysign(n.z);
                    (Point3::from(centre + n * *radius), n)
                }
            }
            ShapeKind::Cylinder {
                radius,
                half_length,
            } => {
                let side = 4.0 * PI * radius * half_length;
                let caps = 2.0 * PI * radius * radius;
                if pick_weighted(rng, &[side, caps]) == 0 {
                    let (n, z) = cylinder_side(rng, *half_length);
                    (Point3::from(n * *radius + Vector3::z() * z), n)
                } else {
                    // Uniform on a disc: r = R·√u.
                    let r = radius * rng.random::<f64>().sqrt();
                    let phi = TAU * rng.random::<f64>();
                    let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
                    (
                        Point3::new(r * phi.cos(), r * phi.sin(), sign * half_length),
                        Vector3::z() * sign,
                    )
                }
            }
            ShapeKind::ConvexMesh {
                vertices,
                triangles,
                ..
            } => {
                let areas: Vec<f64> = triangles.iter().map(|t| triangle(vertices, t).2).collect();
                let t = &triangles[pick_weighted(rng, &areas)];
                let (a, b, c) = (
                    vertices[t[0] as usize],
                    vertices[t[1] as usize],
                    vertices[t[2] as usize],
                );
                let (mut u, mut v) = (rng.random::<f64>(), rng.random::<f64>());
                if u + v > 1.0 {
                    (u, v) = (1.0 - u, 1.0 - v);
                }
                let p = a + (b - a) * u + (c - a) * v;
                (p, triangle(vertices, t).0)
            }
        }
    }
}

/// The convex hull of the mesh file `path` with its vertices scaled per axis by `scale`;
/// `what` names the geometry in errors. Meshes over [`super::MAX_MESH_TRIANGLES`] triangles
/// are refused.
pub(crate) fn load_mesh_hull(path: &Path, scale: &Vector3<f64>, what: &str) -> Result<ShapeKind> {
    let mesh = crate::mesh::read_mesh_file(path).map_err(|e| e.in_file(path))?;
    let max = super::MAX_MESH_TRIANGLES;
    if mesh.triangles.len() > max || mesh.vertices.len() > 3 * max {
        return Err(invalid(format!(
            "{what}: the collision mesh has {} triangles and {} vertices, over the limit of \
             {max} triangles (max_hand_mesh_triangles)",
            mesh.triangles.len(),
            mesh.vertices.len()
        ))
        .in_file(path));
    }
    let points: Vec<Point3<f64>> = mesh
        .vertices
        .iter()
        .map(|v| Point3::from(v.coords.component_mul(scale)))
        .collect();
    ShapeKind::convex_hull(&points, Some(path.to_path_buf()), what)
}

/// A collision shape posed in its link's frame.
#[derive(Debug, Clone)]
pub struct CollisionShape {
    /// Geometry in the shape's own frame.
    pub kind: ShapeKind,
    /// Shape frame in the link frame (m).
    pub pose: Isometry3<f64>,
    /// Name of the geometry in the file (MJCF geom name, URDF collision name), if any.
    pub name: Option<String>,
    parry: SharedShape,
    /// Link frame → parry shape frame.
    parry_pose: Isometry3<f64>,
}

impl CollisionShape {
    /// A shape of `kind` at `pose` in the link frame; rejects non-finite, negative or zero
    /// sizes, naming the geometry with `what`.
    pub fn new(
        kind: ShapeKind,
        pose: Isometry3<f64>,
        name: Option<String>,
        what: &str,
    ) -> Result<CollisionShape> {
        let sizes: Vec<f64> = match &kind {
            ShapeKind::Box { half_extents } => half_extents.iter().copied().collect(),
            ShapeKind::Sphere { radius } => vec![*radius],
            ShapeKind::Capsule {
                radius,
                half_length,
            } => vec![*radius, *half_length + *radius],
            ShapeKind::Cylinder {
                radius,
                half_length,
            } => vec![*radius, *half_length],
            ShapeKind::ConvexMesh { vertices, .. } => {
                if vertices
                    .iter()
                    .any(|v| !v.coords.iter().all(|c| c.is_finite()))
                {
                    return Err(invalid(format!("{what}: mesh has non-finite vertices")));
                }
                vec![]
            }
        };
        if let Some(bad) = sizes.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
            return Err(invalid(format!(
                "{what}: {} size {bad} must be a positive finite length (m)",
                kind.name()
            )));
        }
        if !(pose.translation.vector.iter().all(|c| c.is_finite())
            && pose.rotation.coords.iter().all(|c| c.is_finite()))
        {
            return Err(invalid(format!("{what}: pose is not finite")));
        }
        let (parry, rotation) = kind.to_parry();
        let parry_pose = pose * rotation;
        Ok(CollisionShape {
            kind,
            pose,
            name,
            parry,
            parry_pose,
        })
    }

    /// Surface area (m²).
    pub fn area(&self) -> f64 {
        self.kind.area()
    }

    /// The parry shape and its pose in the link frame (for collision queries and simulation).
    pub fn parry_shape(&self) -> (&SharedShape, &Isometry3<f64>) {
        (&self.parry, &self.parry_pose)
    }

    /// Signed distance (m) from `p` (link frame) to the shape surface: negative inside.
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let pose = to_parry_pose(&self.parry_pose);
        let proj = self.parry.project_point(&pose, to_parry_point(p), false);
        let d = (from_parry_point(proj.point) - p).norm();
        if proj.is_inside { -d } else { d }
    }

    /// Appends `count` area-uniform samples `(point, outward unit normal)` in the link frame.
    pub(crate) fn sample_surface(
        &self,
        rng: &mut ChaCha8Rng,
        count: usize,
        out: &mut Vec<(Point3<f64>, Vector3<f64>)>,
    ) {
        let start = out.len();
        self.kind.sample_surface(rng, count, out);
        for (p, n) in &mut out[start..] {
            *p = self.pose * *p;
            *n = self.pose.rotation * *n;
        }
    }
}

/// Outward unit normal, centroid and doubled area of triangle `t`.
fn triangle(vertices: &[Point3<f64>], t: &[u32; 3]) -> (Vector3<f64>, Point3<f64>, f64) {
    let (a, b, c) = (
        vertices[t[0] as usize],
        vertices[t[1] as usize],
        vertices[t[2] as usize],
    );
    let cross = (b - a).cross(&(c - a));
    let norm = cross.norm();
    let n = if norm > 0.0 {
        cross / norm
    } else {
        Vector3::z()
    };
    (
        n,
        Point3::from((a.coords + b.coords + c.coords) / 3.0),
        norm,
    )
}

/// Index drawn with probability proportional to `weights` (non-negative, not all zero).
pub(crate) fn pick_weighted(rng: &mut ChaCha8Rng, weights: &[f64]) -> usize {
    let total: f64 = weights.iter().sum();
    let mut r = rng.random::<f64>() * total;
    for (i, w) in weights.iter().enumerate() {
        if r < *w {
            return i;
        }
        r -= w;
    }
    weights.iter().rposition(|w| *w > 0.0).unwrap_or(0)
}

/// Uniform random unit vector (uniform z, uniform azimuth: Archimedes).
fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    let z = 2.0 * rng.random::<f64>() - 1.0;
    let phi = TAU * rng.random::<f64>();
    let r = (1.0 - z * z).max(0.0).sqrt();
    Vector3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Radial unit normal and height of a uniform point on a cylinder side of half height `h`.
fn cylinder_side(rng: &mut ChaCha8Rng, h: f64) -> (Vector3<f64>, f64) {
    let phi = TAU * rng.random::<f64>();
    let z = h * (2.0 * rng.random::<f64>() - 1.0);
    (Vector3::new(phi.cos(), phi.sin(), 0.0), z)
}

/// Vertices of an ellipsoid's inscribed polyhedron (latitude/longitude grid), used to
/// approximate MJCF ellipsoids by a convex hull.
pub(crate) fn ellipsoid_points(radii: Vector3<f64>) -> Vec<Point3<f64>> {
    const RINGS: usize = 12;
    const SEGMENTS: usize = 24;
    let mut points = vec![
        Point3::new(0.0, 0.0, radii.z),
        Point3::new(0.0, 0.0, -radii.z),
    ];
    for i in 1..RINGS {
        let theta = PI * i as f64 / RINGS as f64;
        for j in 0..SEGMENTS {
            let phi = TAU * j as f64 / SEGMENTS as f64;
            points.push(Point3::new(
                radii.x * theta.sin() * phi.cos(),
                radii.y * theta.sin() * phi.sin(),
                radii.z * theta.cos(),
            ));
        }
    }
    points
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn shapes() -> Vec<ShapeKind> {
        vec![
            ShapeKind::Box {
                half_extents: Vector3::new(0.01, 0.02, 0.03),
            },
            ShapeKind::Sphere { radius: 0.02 },
            ShapeKind::Capsule {
                radius: 0.01,
                half_length: 0.02,
            },
            ShapeKind::Cylinder {
                radius: 0.01,
                half_length: 0.02,
            },
            ShapeKind::convex_hull(
                &ellipsoid_points(Vector3::new(0.01, 0.02, 0.03)),
                None,
                "ellipsoid",
            )
            .unwrap(),
        ]
    }

    /// Samples lie on the surface (signed distance 0) and the normal is the outward
    /// gradient of the signed distance (stepping along it increases the distance by the step).
    #[test]
    fn samples_lie_on_surface_with_outward_normals() {
        let pose = Isometry3::new(Vector3::new(0.1, -0.2, 0.05), Vector3::new(0.3, -0.4, 0.9));
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for kind in shapes() {
            let shape = CollisionShape::new(kind.clone(), pose, None, "test").unwrap();
            let mut samples = Vec::new();
            shape.sample_surface(&mut rng, 200, &mut samples);
            for (p, n) in &samples {
                assert!(shape.signed_distance(p).abs() < 1e-9, "{kind:?}");
                assert!((n.norm() - 1.0).abs() < 1e-12);
                let step = 1e-4;
                let outside = shape.signed_distance(&(p + n * step));
                assert!((outside - step).abs() < 2e-5, "{} {outside}", kind.name());
            }
        }
    }

    /// Analytic areas of the primitives, and the hull's area approaches the ellipsoid's.
    #[test]
    fn areas_match_closed_forms() {
        let s = shapes();
        assert!((s[0].area() - 8.0 * (0.0002 + 0.0006 + 0.0003)).abs() < 1e-15);
        assert!((s[1].area() - 4.0 * PI * 4e-4).abs() < 1e-15);
        assert!((s[2].area() - (4.0 * PI * 1e-4 + 4.0 * PI * 2e-4)).abs() < 1e-15);
        assert!((s[3].area() - (2.0 * PI * 1e-4 + 4.0 * PI * 2e-4)).abs() < 1e-15);
        // Knud Thomsen's approximation of the ellipsoid area (±1.1 %).
        let (a, b, c): (f64, f64, f64) = (0.01, 0.02, 0.03);
        let p = 1.6075;
        let approx =
            4.0 * PI * (((a * b).powf(p) + (a * c).powf(p) + (b * c).powf(p)) / 3.0).powf(1.0 / p);
        assert!((s[4].area() / approx - 1.0).abs() < 0.03);
    }
}
