//! Generators for the object fixtures (household scale, metres) and the minimal writers that
//! store them, one format per object so every reader is exercised:
//!
//! | file           | shape                                   | format            |
//! |----------------|-----------------------------------------|-------------------|
//! | `sphere.obj`   | icosphere, r 0.04 m                     | OBJ               |
//! | `box.stl`      | 0.06 × 0.04 × 0.10 m                    | binary STL        |
//! | `cylinder.ply` | bottle, r 0.035 m, h 0.20 m             | binary PLY (f64)  |
//! | `mug.obj`      | hollow cup with bottom and handle       | OBJ               |
//! | `torus.stl`    | R 0.05 m, r 0.015 m                     | ascii STL         |
//! | `blob.ply`     | deterministically perturbed sphere      | ascii PLY (f32)   |
//! | `jack.obj`     | three crossed capsules, 8 cm            | OBJ               |
//! | `bracket.stl`  | L bracket of two bars, 8 × 7 cm         | binary STL        |
//! | `hammer.ply`   | handle under an off-centre head, 8 cm   | binary PLY (f32)  |
//! | `peanut.obj`   | two unequal fused ellipsoids, 8.4 cm    | OBJ               |
//!
//! The last four are the held-out multi-part set: unions of two or three convex parts (one
//! surface with concave seams, 6–9 cm across) that no tuning looked at.
//!
//! Every generated surface is closed, manifold and oriented outwards by construction (the
//! fixture tests check that `check_and_repair` has nothing to repair). Text formats store f32
//! values so a round trip through the readers (which parse f32) is exact.

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::{Point3, Vector3};
use ply_rs_bw::ply::{
    Addable, DefaultElement, ElementDef, Encoding, Ply, Property, PropertyDef, PropertyType,
    ScalarType,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::load::RawMesh;
use crate::error::{ErrorKind, HoldfastError, Result};

/// Radius of the fixture sphere (m).
pub const SPHERE_RADIUS: f64 = 0.04;
/// Icosphere subdivisions of the fixture sphere (5120 faces: volume and area within 0.3 %).
pub const SPHERE_SUBDIVISIONS: u32 = 4;
/// Edge lengths of the fixture box along x, y, z (m).
pub const BOX_SIZE: [f64; 3] = [0.06, 0.04, 0.10];
/// Radius of the fixture cylinder (bottle) (m).
pub const CYLINDER_RADIUS: f64 = 0.035;
/// Height of the fixture cylinder (bottle) (m).
pub const CYLINDER_HEIGHT: f64 = 0.20;
/// Major (centre-line) radius of the fixture torus (m).
pub const TORUS_MAJOR_RADIUS: f64 = 0.05;
/// Minor (tube) radius of the fixture torus (m).
pub const TORUS_MINOR_RADIUS: f64 = 0.015;
/// Mean radius of the fixture blob (m).
pub const BLOB_RADIUS: f64 = 0.05;

/// Pushes quad a-b-c-d (counter-clockwise seen from outside) as two triangles.
fn quad(triangles: &mut Vec<[u32; 3]>, a: u32, b: u32, c: u32, d: u32) {
    triangles.push([a, b, c]);
    triangles.push([a, c, d]);
}

/// Quads of a (columns × rows) grid of vertices `id(column, row)` (callers wrap indices for
/// closed directions), except the cells `skip` names. Counter-clockwise when the column
/// direction × the row direction points outwards.
fn grid_quads(
    triangles: &mut Vec<[u32; 3]>,
    columns: u32,
    rows: u32,
    id: impl Fn(u32, u32) -> u32,
    skip: impl Fn(u32, u32) -> bool,
) {
    for i in 0..columns {
        for j in 0..rows {
            if !skip(i, j) {
                quad(
                    triangles,
                    id(i, j),
                    id(i + 1, j),
                    id(i + 1, j + 1),
                    id(i, j + 1),
                );
            }
        }
    }
}

/// Icosphere of `radius` (m) centred at the origin: an icosahedron whose triangles are split
/// in four `subdivisions` times, vertices projected onto the sphere (20·4^n faces).
pub fn icosphere(radius: f64, subdivisions: u32) -> RawMesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut dirs: Vec<Vector3<f64>> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|v| Vector3::from(*v).normalize())
    .collect();
    let mut triangles: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut midpoints = std::collections::HashMap::new();
        let mut mid = |a: u32, b: u32, dirs: &mut Vec<Vector3<f64>>| -> u32 {
            *midpoints.entry((a.min(b), a.max(b))).or_insert_with(|| {
                dirs.push((dirs[a as usize] + dirs[b as usize]).normalize());
                dirs.len() as u32 - 1
            })
        };
        triangles = triangles
            .iter()
            .flat_map(|&[a, b, c]| {
                let ab = mid(a, b, &mut dirs);
                let bc = mid(b, c, &mut dirs);
                let ca = mid(c, a, &mut dirs);
                [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
            })
            .collect();
    }
    RawMesh {
        vertices: dirs.iter().map(|d| Point3::from(d * radius)).collect(),
        triangles,
    }
}

/// The fixture sphere: [`icosphere`] of [`SPHERE_RADIUS`] with [`SPHERE_SUBDIVISIONS`].
pub fn sphere() -> RawMesh {
    icosphere(SPHERE_RADIUS, SPHERE_SUBDIVISIONS)
}

/// Axis-aligned box with edge lengths `size` (m), centred at the origin (8 vertices, 12 faces).
pub fn cuboid(size: [f64; 3]) -> RawMesh {
    let vertices = (0..8u32)
        .map(|i| {
            let corner = |bit: u32, k: usize| (f64::from((i >> bit) & 1) - 0.5) * size[k];
            Point3::new(corner(0, 0), corner(1, 1), corner(2, 2))
        })
        .collect();
    let mut triangles = Vec::with_capacity(12);
    // Vertex index bits: x = 1, y = 2, z = 4. Each face counter-clockwise from outside.
    for [a, b, c, d] in [
        [0, 2, 3, 1], // -z
        [4, 5, 7, 6], // +z
        [0, 1, 5, 4], // -y
        [2, 6, 7, 3], // +y
        [0, 4, 6, 2], // -x
        [1, 3, 7, 5], // +x
    ] {
        quad(&mut triangles, a, b, c, d);
    }
    RawMesh {
        vertices,
        triangles,
    }
}

/// Closed cylinder along z, centred at the origin: `segments` side quads and fan caps.
pub fn cylinder(radius: f64, height: f64, segments: u32) -> RawMesh {
    let mut vertices = Vec::with_capacity(2 * segments as usize + 2);
    for z in [-0.5 * height, 0.5 * height] {
        for i in 0..segments {
            let a = TAU * f64::from(i) / f64::from(segments);
            vertices.push(Point3::new(radius * a.cos(), radius * a.sin(), z));
        }
    }
    let (bottom_center, top_center) = (2 * segments, 2 * segments + 1);
    vertices.push(Point3::new(0.0, 0.0, -0.5 * height));
    vertices.push(Point3::new(0.0, 0.0, 0.5 * height));
    let mut triangles = Vec::with_capacity(4 * segments as usize);
    for i in 0..segments {
        let j = (i + 1) % segments;
        quad(&mut triangles, i, j, segments + j, segments + i);
        triangles.push([top_center, segments + i, segments + j]);
        triangles.push([bottom_center, j, i]);
    }
    RawMesh {
        vertices,
        triangles,
    }
}

/// Torus around z, centred at the origin, with `major_segments` × `minor_segments` quads.
pub fn torus(major: f64, minor: f64, major_segments: u32, minor_segments: u32) -> RawMesh {
    let (nu, nv) = (major_segments, minor_segments);
    let mut vertices = Vec::with_capacity((nu * nv) as usize);
    for i in 0..nu {
        let u = TAU * f64::from(i) / f64::from(nu);
        for j in 0..nv {
            let v = TAU * f64::from(j) / f64::from(nv);
            let ring = major + minor * v.cos();
            vertices.push(Point3::new(ring * u.cos(), ring * u.sin(), minor * v.sin()));
        }
    }
    let id = |i: u32, j: u32| (i % nu) * nv + (j % nv);
    let mut triangles = Vec::with_capacity(2 * (nu * nv) as usize);
    grid_quads(&mut triangles, nu, nv, id, |_, _| false);
    RawMesh {
        vertices,
        triangles,
    }
}

/// The fixture torus: [`TORUS_MAJOR_RADIUS`], [`TORUS_MINOR_RADIUS`], 40 × 16 quads.
pub fn fixture_torus() -> RawMesh {
    torus(TORUS_MAJOR_RADIUS, TORUS_MINOR_RADIUS, 40, 16)
}

/// The fixture bottle: [`CYLINDER_RADIUS`] × [`CYLINDER_HEIGHT`], 64 segments.
pub fn fixture_cylinder() -> RawMesh {
    cylinder(CYLINDER_RADIUS, CYLINDER_HEIGHT, 64)
}

/// A mug: a cup (outer radius 0.04 m, wall 5 mm, height 0.095 m, bottom 8 mm, standing on
/// z = 0) with a handle on +x. The handle is a half-ring tube (centre-line radius 22.5 mm,
/// 10.4 × 10 mm section) whose two ends are the boundaries of two holes cut in the outer wall,
/// so the surface is one closed, oriented genus-1 manifold (the handle hole is a real tunnel).
pub fn mug() -> RawMesh {
    const SEGMENTS: u32 = 48;
    const OUTER_RADIUS: f64 = 0.04;
    const INNER_RADIUS: f64 = 0.035;
    const ROW_HEIGHT: f64 = 0.005;
    const ROWS: u32 = 19; // height 0.095 m
    const INNER_ROWS: u32 = 12;
    const BOTTOM: f64 = 0.008;
    // Holes: cells between angle indices 47..1 and rows 13..15 (upper) and 4..6 (lower).
    const UPPER_ROWS: [u32; 3] = [13, 14, 15];
    const HANDLE_STEPS: u32 = 24;
    let height = f64::from(ROWS) * ROW_HEIGHT;
    let angle = |i: u32| TAU * f64::from(i % SEGMENTS) / f64::from(SEGMENTS);

    let mut vertices = Vec::new();
    let outer = |i: u32, j: u32| j * SEGMENTS + (i % SEGMENTS);
    for j in 0..=ROWS {
        for i in 0..SEGMENTS {
            let a = angle(i);
            let z = f64::from(j) * ROW_HEIGHT;
            vertices.push(Point3::new(
                OUTER_RADIUS * a.cos(),
                OUTER_RADIUS * a.sin(),
                z,
            ));
        }
    }
    let inner_base = vertices.len() as u32;
    let inner = |i: u32, k: u32| inner_base + k * SEGMENTS + (i % SEGMENTS);
    for k in 0..=INNER_ROWS {
        let z = height - (height - BOTTOM) * f64::from(k) / f64::from(INNER_ROWS);
        for i in 0..SEGMENTS {
            let a = angle(i);
            vertices.push(Point3::new(
                INNER_RADIUS * a.cos(),
                INNER_RADIUS * a.sin(),
                z,
            ));
        }
    }
    let outer_bottom_center = vertices.len() as u32;
    vertices.push(Point3::origin());
    let inner_bottom_center = vertices.len() as u32;
    vertices.push(Point3::new(0.0, 0.0, BOTTOM));

    let is_hole = |i: u32, j: u32| {
        (i == SEGMENTS - 1 || i == 0) && (UPPER_ROWS[..2].contains(&j) || [4, 5].contains(&j))
    };
    let mut triangles = Vec::new();
    grid_quads(&mut triangles, SEGMENTS, ROWS, outer, is_hole);
    grid_quads(&mut triangles, SEGMENTS, INNER_ROWS, inner, |_, _| false);
    for i in 0..SEGMENTS {
        quad(
            &mut triangles,
            outer(i, ROWS),
            outer(i + 1, ROWS),
            inner(i + 1, 0),
            inner(i, 0),
        );
        triangles.push([outer_bottom_center, outer(i + 1, 0), outer(i, 0)]);
        triangles.push([
            inner_bottom_center,
            inner(i, INNER_ROWS),
            inner(i + 1, INNER_ROWS),
        ]);
    }

    // The upper hole's boundary loop, as (angle index, row).
    let m = SEGMENTS - 1;
    let [r0, r1, r2] = UPPER_ROWS;
    let upper_loop = [
        (m, r0),
        (0, r0),
        (1, r0),
        (1, r1),
        (1, r2),
        (0, r2),
        (m, r2),
        (m, r1),
    ];
    let upper_center = f64::from(r1) * ROW_HEIGHT;
    let lower_row = |j: u32| ROWS - j; // mirrors rows 13..15 onto 6..4
    let lower_center = f64::from(lower_row(r1)) * ROW_HEIGHT;
    let handle_radius = 0.5 * (upper_center - lower_center);
    let handle_center_z = 0.5 * (upper_center + lower_center);
    // Section coordinates of each loop vertex: a along y, b along the centre-line normal.
    let section: Vec<(f64, f64)> = upper_loop
        .iter()
        .map(|&(i, j)| {
            (
                OUTER_RADIUS * angle(i).sin(),
                f64::from(j) * ROW_HEIGHT - upper_center,
            )
        })
        .collect();
    let mut rings: Vec<Vec<u32>> = vec![upper_loop.iter().map(|&(i, j)| outer(i, j)).collect()];
    for s in 1..HANDLE_STEPS {
        let phi = FRAC_PI_2 - PI * f64::from(s) / f64::from(HANDLE_STEPS);
        let ring = section
            .iter()
            .map(|&(a, b)| {
                vertices.push(Point3::new(
                    OUTER_RADIUS + (handle_radius + b) * phi.cos(),
                    a,
                    handle_center_z + (handle_radius + b) * phi.sin(),
                ));
                vertices.len() as u32 - 1
            })
            .collect();
        rings.push(ring);
    }
    rings.push(
        upper_loop
            .iter()
            .map(|&(i, j)| outer(i, lower_row(j)))
            .collect(),
    );
    let n = upper_loop.len();
    for w in rings.windows(2) {
        for k in 0..n {
            let k1 = (k + 1) % n;
            quad(&mut triangles, w[0][k], w[0][k1], w[1][k1], w[1][k]);
        }
    }
    // The grid vertex at the centre of each hole belongs to no face.
    without_unreferenced_vertices(RawMesh {
        vertices,
        triangles,
    })
}

/// Drops vertices no triangle uses, re-indexing the triangles.
fn without_unreferenced_vertices(mesh: RawMesh) -> RawMesh {
    let mut new_index = vec![u32::MAX; mesh.vertices.len()];
    let mut vertices = Vec::with_capacity(mesh.vertices.len());
    let triangles = mesh
        .triangles
        .iter()
        .map(|t| {
            t.map(|i| {
                if new_index[i as usize] == u32::MAX {
                    new_index[i as usize] = vertices.len() as u32;
                    vertices.push(mesh.vertices[i as usize]);
                }
                new_index[i as usize]
            })
        })
        .collect();
    RawMesh {
        vertices,
        triangles,
    }
}

/// An irregular blob: an icosphere (1280 faces) of mean radius [`BLOB_RADIUS`] whose radius is
/// modulated by low-order polynomial noise in the direction, from a fixed seed (7).
pub fn blob() -> RawMesh {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let terms: Vec<(Vector3<f64>, f64, i32)> = (0..6)
        .map(|k| {
            let axis = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize();
            (axis, rng.random_range(-0.12..0.12), 2 + k % 2)
        })
        .collect();
    let mut mesh = icosphere(1.0, 3);
    for v in &mut mesh.vertices {
        let d = v.coords;
        let bump: f64 = terms
            .iter()
            .map(|(axis, amp, power)| amp * d.dot(axis).powi(*power))
            .sum();
        *v = Point3::from(d * BLOB_RADIUS * (1.0 + bump));
    }
    mesh
}

/// A convex part of a [`star_union`] object (m).
#[derive(Debug, Clone, Copy)]
pub enum Part {
    /// Axis-aligned box between two corners.
    Cuboid([f64; 3], [f64; 3]),
    /// Ellipsoid: centre and semi-axes along x, y, z.
    Ellipsoid([f64; 3], [f64; 3]),
    /// Capsule: segment end points and radius.
    Capsule([f64; 3], [f64; 3], f64),
}

impl Part {
    fn contains(&self, p: &Point3<f64>) -> bool {
        match *self {
            Part::Cuboid(lo, hi) => (0..3).all(|a| p[a] >= lo[a] && p[a] <= hi[a]),
            Part::Ellipsoid(c, r) => {
                (0..3).map(|a| ((p[a] - c[a]) / r[a]).powi(2)).sum::<f64>() <= 1.0
            }
            Part::Capsule(a, b, r) => {
                let (a, b) = (Point3::from(a), Point3::from(b));
                let ab = b - a;
                let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
                (p - (a + ab * t)).norm() <= r
            }
        }
    }
}

/// The surface of a union of convex parts that each contain the origin, so the union is
/// star-shaped about it: a subdivided icosphere whose every vertex is moved along its
/// direction to where the ray from the origin leaves the union (bisection to 1e-7 m; for
/// convex parts containing the origin that is the largest of the parts' exit distances). The
/// result is one closed, outward-oriented surface with the parts' concave seams, which the
/// vertex spacing rounds off.
pub fn star_union(parts: &[Part], subdivisions: u32) -> RawMesh {
    let mut mesh = icosphere(1.0, subdivisions);
    for v in &mut mesh.vertices {
        let direction = v.coords;
        let exit = parts
            .iter()
            .map(|part| {
                debug_assert!(
                    part.contains(&Point3::origin()),
                    "{part:?} misses the origin"
                );
                let (mut inside, mut outside) = (0.0, 1.0);
                while outside - inside > 1e-7 {
                    let mid = 0.5 * (inside + outside);
                    if part.contains(&Point3::from(direction * mid)) {
                        inside = mid;
                    } else {
                        outside = mid;
                    }
                }
                inside
            })
            .fold(0.0, f64::max);
        *v = Point3::from(direction * exit);
    }
    mesh
}

/// Icosphere subdivisions of the multi-part fixtures (5120 faces, vertices about 2 mm apart).
const MULTI_PART_SUBDIVISIONS: u32 = 4;

/// A jack: three orthogonal capsules of radius 11 mm, 8 cm tip to tip, offset from each other
/// so that no two share an axis line (thin, non-convex, no flat face).
pub fn jack() -> RawMesh {
    star_union(
        &[
            Part::Capsule([-0.029, 0.004, 0.0], [0.029, 0.004, 0.0], 0.011),
            Part::Capsule([0.0, -0.029, -0.004], [0.0, 0.029, -0.004], 0.011),
            Part::Capsule([0.004, 0.0, -0.024], [0.004, 0.0, 0.024], 0.011),
        ],
        MULTI_PART_SUBDIVISIONS,
    )
}

/// An L bracket: two 25 × 24 mm bars, 8 and 7 cm long, meeting at a right angle.
pub fn bracket() -> RawMesh {
    star_union(
        &[
            Part::Cuboid([-0.012, -0.012, -0.012], [0.068, 0.013, 0.012]),
            Part::Cuboid([-0.012, -0.012, -0.012], [0.013, 0.058, 0.012]),
        ],
        MULTI_PART_SUBDIVISIONS,
    )
}

/// A hammer-like tool: a handle (capsule r 12 mm, 7.1 cm) under a head (box 8 × 2.6 × 2.6 cm)
/// set off-centre on it.
pub fn hammer() -> RawMesh {
    star_union(
        &[
            Part::Capsule([0.0, -0.056, 0.0], [0.0, 0.003, 0.0], 0.012),
            Part::Cuboid([-0.05, -0.006, -0.013], [0.03, 0.02, 0.013]),
        ],
        MULTI_PART_SUBDIVISIONS,
    )
}

/// A peanut: two unequal overlapping ellipsoids (8.4 cm long) with a waist between them.
pub fn peanut() -> RawMesh {
    star_union(
        &[
            Part::Ellipsoid([-0.02, 0.0, 0.0], [0.025, 0.024, 0.022]),
            Part::Ellipsoid([0.018, 0.002, 0.0], [0.021, 0.02, 0.019]),
        ],
        MULTI_PART_SUBDIVISIONS,
    )
}

/// One fixture: its file name and generated mesh.
pub struct ObjectFixture {
    /// File name under the fixture directory (its extension picks the reader).
    pub file_name: &'static str,
    /// The generated mesh (m).
    pub mesh: RawMesh,
}

/// All object fixtures, in a fixed order.
pub fn object_fixtures() -> Vec<ObjectFixture> {
    vec![
        ObjectFixture {
            file_name: "sphere.obj",
            mesh: sphere(),
        },
        ObjectFixture {
            file_name: "box.stl",
            mesh: cuboid(BOX_SIZE),
        },
        ObjectFixture {
            file_name: "cylinder.ply",
            mesh: fixture_cylinder(),
        },
        ObjectFixture {
            file_name: "mug.obj",
            mesh: mug(),
        },
        ObjectFixture {
            file_name: "torus.stl",
            mesh: fixture_torus(),
        },
        ObjectFixture {
            file_name: "blob.ply",
            mesh: blob(),
        },
        ObjectFixture {
            file_name: "jack.obj",
            mesh: jack(),
        },
        ObjectFixture {
            file_name: "bracket.stl",
            mesh: bracket(),
        },
        ObjectFixture {
            file_name: "hammer.ply",
            mesh: hammer(),
        },
        ObjectFixture {
            file_name: "peanut.obj",
            mesh: peanut(),
        },
    ]
}

/// The bytes of one fixture file.
pub fn fixture_bytes(fixture: &ObjectFixture) -> Result<Vec<u8>> {
    let m = &fixture.mesh;
    Ok(match fixture.file_name {
        "box.stl" | "bracket.stl" => binary_stl(m)?,
        "hammer.ply" => ply(m, Encoding::BinaryLittleEndian, ScalarType::Float)?,
        "torus.stl" => ascii_stl(m, "torus").into_bytes(),
        "cylinder.ply" => ply(m, Encoding::BinaryLittleEndian, ScalarType::Double)?,
        "blob.ply" => ply(m, Encoding::Ascii, ScalarType::Float)?,
        name => obj(m, name).into_bytes(),
    })
}

/// Writes every object fixture into `dir` (created if missing); returns the paths written.
pub fn write_object_fixtures(dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| HoldfastError::io(dir, &e))?;
    object_fixtures()
        .iter()
        .map(|f| {
            let path = dir.join(f.file_name);
            std::fs::write(&path, fixture_bytes(f)?).map_err(|e| HoldfastError::io(&path, &e))?;
            Ok(path)
        })
        .collect()
}

fn f32s(p: &Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

fn unit_normal(m: &RawMesh, t: &[u32; 3]) -> [f32; 3] {
    let [a, b, c] = t.map(|i| m.vertices[i as usize]);
    let n = (b - a).cross(&(c - a)).normalize();
    [n.x as f32, n.y as f32, n.z as f32]
}

fn obj(m: &RawMesh, name: &str) -> String {
    let mut s = format!("# holdfast object fixture {name} (metres), see src/mesh/primitives.rs\n");
    for v in &m.vertices {
        let [x, y, z] = f32s(v);
        let _ = writeln!(s, "v {x} {y} {z}");
    }
    for t in &m.triangles {
        let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    s
}

fn ascii_stl(m: &RawMesh, name: &str) -> String {
    let mut s = format!("solid {name}\n");
    for t in &m.triangles {
        let [nx, ny, nz] = unit_normal(m, t);
        let _ = writeln!(s, "facet normal {nx} {ny} {nz}\nouter loop");
        for &i in t {
            let [x, y, z] = f32s(&m.vertices[i as usize]);
            let _ = writeln!(s, "vertex {x} {y} {z}");
        }
        s.push_str("endloop\nendfacet\n");
    }
    let _ = writeln!(s, "endsolid {name}");
    s
}

fn binary_stl(m: &RawMesh) -> Result<Vec<u8>> {
    let triangles: Vec<stl_io::Triangle> = m
        .triangles
        .iter()
        .map(|t| stl_io::Triangle {
            normal: stl_io::Normal::new(unit_normal(m, t)),
            vertices: t.map(|i| stl_io::Vertex::new(f32s(&m.vertices[i as usize]))),
        })
        .collect();
    let mut bytes = Vec::new();
    stl_io::write_stl(&mut bytes, triangles.iter()).map_err(write_error)?;
    Ok(bytes)
}

fn ply(m: &RawMesh, encoding: Encoding, scalar: ScalarType) -> Result<Vec<u8>> {
    let mut ply = Ply::<DefaultElement>::new();
    ply.header.encoding = encoding;
    ply.header
        .comments
        .push("holdfast object fixture (metres), see src/mesh/primitives.rs".to_string());
    let mut vertex = ElementDef::new("vertex".to_string());
    for axis in ["x", "y", "z"] {
        vertex.properties.add(PropertyDef::new(
            axis.to_string(),
            PropertyType::Scalar(scalar.clone()),
        ));
    }
    ply.header.elements.add(vertex);
    let mut face = ElementDef::new("face".to_string());
    face.properties.add(PropertyDef::new(
        "vertex_indices".to_string(),
        PropertyType::List(ScalarType::UChar, ScalarType::UInt),
    ));
    ply.header.elements.add(face);
    let value = |c: f64| match scalar {
        ScalarType::Double => Property::Double(c),
        _ => Property::Float(c as f32),
    };
    let vertices = m
        .vertices
        .iter()
        .map(|v| {
            let mut e = DefaultElement::new();
            e.insert("x".to_string(), value(v.x));
            e.insert("y".to_string(), value(v.y));
            e.insert("z".to_string(), value(v.z));
            e
        })
        .collect();
    ply.payload.insert("vertex".to_string(), vertices);
    let faces = m
        .triangles
        .iter()
        .map(|t| {
            let mut e = DefaultElement::new();
            e.insert("vertex_indices".to_string(), Property::ListUInt(t.to_vec()));
            e
        })
        .collect();
    ply.payload.insert("face".to_string(), faces);
    let mut bytes = Vec::new();
    ply_rs_bw::writer::Writer::new()
        .write_ply(&mut bytes, &mut ply)
        .map_err(write_error)?;
    Ok(bytes)
}

fn write_error(e: impl std::fmt::Display) -> HoldfastError {
    HoldfastError::new(ErrorKind::Io, format!("cannot encode mesh: {e}"))
}
