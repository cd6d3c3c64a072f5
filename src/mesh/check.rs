//! Mesh checks and safe repairs, summarised in a [`MeshReport`] (the `inspect-object` JSON).
//!
//! Repairs, in order: weld duplicate vertices (bitwise or within a tolerance of
//! [`WELD_TOLERANCE`] × the bounding-box diagonal), drop degenerate faces (a repeated index, or
//! a height below the weld tolerance), drop duplicate faces, orient every edge-connected patch
//! consistently (breadth-first over manifold edges), and turn closed patches inside-out when
//! their signed volume says they are inverted. The report is computed on the repaired mesh;
//! `problems` says what could not be repaired.
//!
//! parry does the parts it has: duplicate-triangle removal and connected components
//! ([`TriMeshFlags`]). parry only merges bitwise-identical vertices and only drops
//! index-degenerate triangles, so welding within a tolerance and zero-area detection are ours,
//! as are boundary/non-manifold edge counts and the orientation fix (parry's half-edge
//! topology refuses inconsistent meshes instead of fixing them).

use std::collections::{HashMap, VecDeque};

use nalgebra::{Point3, Vector3};
use parry3d_f64::mass_properties::details::trimesh_signed_volume_and_center_of_mass;
use parry3d_f64::shape::{TriMesh, TriMeshFlags};
use serde::{Serialize, Serializer};

use super::load::RawMesh;
use crate::error::Result;
use crate::math::{from_parry_point, to_parry_point};

/// Vertices closer than this fraction of the bounding-box diagonal are the same vertex.
pub const WELD_TOLERANCE: f64 = 1e-7;

/// Above this many closed patches, nesting (cavities) is not analysed: every closed patch is
/// made to enclose positive volume.
const MAX_PATCHES_FOR_NESTING: usize = 32;

/// An axis-aligned bounding box (m). Serialised as `{"min": [x,y,z], "max": [x,y,z]}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BoundingBox {
    /// Minimum corner (m).
    #[serde(serialize_with = "point_as_array")]
    pub min: Point3<f64>,
    /// Maximum corner (m).
    #[serde(serialize_with = "point_as_array")]
    pub max: Point3<f64>,
}

impl BoundingBox {
    /// The box around `points` (all zero for no points).
    pub fn around<'a>(points: impl IntoIterator<Item = &'a Point3<f64>>) -> Self {
        let mut it = points.into_iter();
        let Some(first) = it.next() else {
            return Self {
                min: Point3::origin(),
                max: Point3::origin(),
            };
        };
        it.fold(
            Self {
                min: *first,
                max: *first,
            },
            |b, p| Self {
                min: b.min.inf(p),
                max: b.max.sup(p),
            },
        )
    }

    /// Length of the diagonal (m).
    pub fn diagonal(&self) -> f64 {
        (self.max - self.min).norm()
    }

    /// Its largest side (m): how far across the object is.
    pub fn largest_side(&self) -> f64 {
        (self.max - self.min).max()
    }

    /// Centre of the box (m).
    pub fn center(&self) -> Point3<f64> {
        nalgebra::center(&self.min, &self.max)
    }
}

fn point_as_array<S: Serializer>(p: &Point3<f64>, s: S) -> std::result::Result<S::Ok, S::Error> {
    [p.x, p.y, p.z].serialize(s)
}

/// What a mesh is and what was done to it: the `inspect-object` document.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MeshReport {
    /// Number of vertices after repair.
    pub vertices: usize,
    /// Number of triangles after repair.
    pub triangles: usize,
    /// Number of connected components (faces connected through shared vertices).
    pub components: usize,
    /// Every edge is shared by exactly two faces (the surface is closed and manifold).
    pub watertight: bool,
    /// Every edge shared by two faces runs in opposite directions in them.
    pub oriented: bool,
    /// Enclosed volume (m³), signed: positive for outward-facing triangles.
    pub volume: f64,
    /// Total triangle area (m²).
    pub surface_area: f64,
    /// Axis-aligned bounding box (m).
    pub bbox: BoundingBox,
    /// Centre of mass of the solid at uniform density (m).
    #[serde(serialize_with = "point_as_array")]
    pub center_of_mass: Point3<f64>,
    /// Largest distance from the centre of mass to the surface, i.e. to a vertex (m).
    pub characteristic_length: f64,
    /// Repairs applied, with counts.
    pub repairs: Vec<String>,
    /// Problems that remain after repair.
    pub problems: Vec<String>,
    /// Metres per file unit the coordinates were read with (1: the file is in metres).
    pub scale: f64,
    /// What may be wrong without being a defect of the mesh: a size outside
    /// [`crate::mesh::units::OBJECT_SIZE_RANGE_M`] (the file's units?).
    pub warnings: Vec<String>,
    /// Degenerate faces dropped (repeated index or zero area).
    pub degenerate_faces: usize,
    /// Edges with a single face (holes) after repair.
    pub boundary_edges: usize,
    /// Edges shared by more than two faces after repair.
    pub non_manifold_edges: usize,
}

/// A repaired mesh and its report.
#[derive(Debug, Clone)]
pub struct CheckedMesh {
    /// The mesh after the safe repairs.
    pub mesh: RawMesh,
    /// The report on `mesh`, listing the repairs made and the problems left.
    pub report: MeshReport,
}

/// [`check_and_repair`] of `raw` read at `scale` (its coordinates times the metres per file
/// unit), the report stating the scale.
pub fn check_and_repair_scaled(raw: &RawMesh, scale: super::MeshScale) -> Result<CheckedMesh> {
    let mut checked = check_and_repair(&raw.scaled(scale))?;
    checked.report.scale = scale.metres_per_unit();
    Ok(checked)
}

/// Checks `raw`, applies the safe repairs and reports on the result.
///
/// Fails only if `raw` has out-of-range indices or non-finite coordinates (`InvalidMesh`);
/// every other defect is repaired or listed in `problems`.
pub fn check_and_repair(raw: &RawMesh) -> Result<CheckedMesh> {
    raw.validate()?;
    let mut repairs = Vec::new();
    let mut problems = Vec::new();

    let referenced: Vec<bool> = {
        let mut r = vec![false; raw.vertices.len()];
        raw.triangles
            .iter()
            .flatten()
            .for_each(|&i| r[i as usize] = true);
        r
    };
    let diagonal = BoundingBox::around(
        raw.vertices
            .iter()
            .zip(&referenced)
            .filter(|(_, r)| **r)
            .map(|(v, _)| v),
    )
    .diagonal();
    let tolerance = WELD_TOLERANCE * diagonal;

    let unreferenced = referenced.iter().filter(|r| !**r).count();
    if unreferenced > 0 {
        repairs.push(format!("dropped {unreferenced} vertices used by no face"));
    }
    let (vertices, triangles, merged) = weld(raw, &referenced, tolerance);
    if merged > 0 {
        repairs.push(format!("merged {merged} duplicate vertices"));
    }

    let before = triangles.len();
    let triangles: Vec<[u32; 3]> = triangles
        .into_iter()
        .filter(|t| !is_degenerate(&vertices, t, tolerance))
        .collect();
    let degenerate_faces = before - triangles.len();
    if degenerate_faces > 0 {
        repairs.push(format!(
            "dropped {degenerate_faces} degenerate faces (repeated vertex or zero area)"
        ));
    }

    if triangles.is_empty() {
        problems.push("the mesh has no triangles".to_string());
        let mesh = RawMesh {
            vertices: Vec::new(),
            triangles: Vec::new(),
        };
        let report = MeshReport {
            vertices: 0,
            triangles: 0,
            components: 0,
            watertight: false,
            oriented: false,
            volume: 0.0,
            surface_area: 0.0,
            bbox: BoundingBox::around([]),
            center_of_mass: Point3::origin(),
            characteristic_length: 0.0,
            repairs,
            problems,
            scale: 1.0,
            warnings: Vec::new(),
            degenerate_faces,
            boundary_edges: 0,
            non_manifold_edges: 0,
        };
        return Ok(CheckedMesh { mesh, report });
    }

    // parry: duplicate faces (any vertex order) and vertex-connected components. The mesh is
    // already welded, so the exact merge parry performs alongside is a no-op.
    let before = triangles.len();
    let trimesh = TriMesh::with_flags(
        vertices.iter().map(to_parry_point).collect(),
        triangles,
        TriMeshFlags::DELETE_DUPLICATE_TRIANGLES | TriMeshFlags::CONNECTED_COMPONENTS,
    )
    .expect("non-empty index buffer");
    let components = trimesh
        .connected_components()
        .map_or(1, |c| c.num_connected_components());
    let vertices: Vec<Point3<f64>> = trimesh
        .vertices()
        .iter()
        .map(|&v| from_parry_point(v))
        .collect();
    let mut triangles = trimesh.indices().to_vec();
    let duplicates = before - triangles.len();
    if duplicates > 0 {
        repairs.push(format!("dropped {duplicates} duplicate faces"));
    }

    let edges = EdgeMap::new(&triangles);
    let orientation = orient(&vertices, &mut triangles, &edges);
    repairs.extend(orientation.repairs);
    problems.extend(orientation.problems);

    let edges = EdgeMap::new(&triangles);
    let boundary_edges = edges.faces.values().filter(|f| f.len() == 1).count();
    let non_manifold_edges = edges.faces.values().filter(|f| f.len() > 2).count();
    let watertight = boundary_edges == 0 && non_manifold_edges == 0;
    let oriented = edges.consistently_oriented(&triangles);
    if boundary_edges > 0 {
        problems.push(format!(
            "not watertight: {boundary_edges} boundary edges (holes); inside/outside and the \
             sign of the signed distance are unreliable near them"
        ));
    }
    if non_manifold_edges > 0 {
        problems.push(format!(
            "{non_manifold_edges} non-manifold edges (shared by more than two faces)"
        ));
    }

    let parry_vertices: Vec<_> = vertices.iter().map(to_parry_point).collect();
    let (volume, com) = trimesh_signed_volume_and_center_of_mass(&parry_vertices, &triangles);
    let surface_area: f64 = triangles.iter().map(|t| triangle_area(&vertices, t)).sum();
    let bbox = BoundingBox::around(&vertices);
    let diagonal = bbox.diagonal();
    // An open or flat surface has no meaningful centroid of volume: fall back to the surface's.
    let center_of_mass = if volume.abs() > zero_volume(diagonal) {
        from_parry_point(com)
    } else {
        surface_centroid(&vertices, &triangles)
    };
    let characteristic_length = vertices
        .iter()
        .map(|v| (v - center_of_mass).norm())
        .fold(0.0, f64::max);

    if volume.abs() <= zero_volume(diagonal) {
        problems.push("zero volume: the surface encloses nothing (flat or open)".to_string());
    } else if volume < 0.0 {
        problems.push(format!(
            "negative volume {volume:e} m³: the faces point inwards and the mesh is not closed, \
             so the orientation could not be fixed"
        ));
    }
    let warnings = super::units::size_warning(bbox.largest_side())
        .into_iter()
        .collect();

    let report = MeshReport {
        vertices: vertices.len(),
        triangles: triangles.len(),
        components,
        watertight,
        oriented,
        volume,
        surface_area,
        bbox,
        center_of_mass,
        characteristic_length,
        repairs,
        problems,
        scale: 1.0,
        warnings,
        degenerate_faces,
        boundary_edges,
        non_manifold_edges,
    };
    Ok(CheckedMesh {
        mesh: RawMesh {
            vertices,
            triangles,
        },
        report,
    })
}

/// Volumes at or below this (m³) count as zero for a mesh of the given diagonal (m).
fn zero_volume(diagonal: f64) -> f64 {
    1e-9 * diagonal.powi(3)
}

/// Welds referenced vertices closer than `tolerance` (spatial hash with cells of that size,
/// so a vertex's match is in one of the 27 surrounding cells). Returns the welded vertices,
/// re-indexed triangles and the number of vertices merged away.
fn weld(
    raw: &RawMesh,
    referenced: &[bool],
    tolerance: f64,
) -> (Vec<Point3<f64>>, Vec<[u32; 3]>, usize) {
    let cell_size = if tolerance > 0.0 { tolerance } else { 1.0 };
    let cell = |p: &Point3<f64>| p.coords.map(|c| (c / cell_size).floor() as i64);
    let mut grid: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
    let mut new_index = vec![u32::MAX; raw.vertices.len()];
    let mut vertices: Vec<Point3<f64>> = Vec::new();
    let mut merged = 0;
    for (i, p) in raw.vertices.iter().enumerate() {
        if !referenced[i] {
            continue;
        }
        let c = cell(p);
        let found = (-1..=1)
            .flat_map(|dx| (-1..=1).flat_map(move |dy| (-1..=1).map(move |dz| [dx, dy, dz])))
            // Cells of coordinates beyond i64's range of cells saturate (a mesh of one point
            // welds with cell size 1 m): saturate their neighbours too instead of overflowing.
            .filter_map(|[dx, dy, dz]| {
                grid.get(&[
                    c.x.saturating_add(dx),
                    c.y.saturating_add(dy),
                    c.z.saturating_add(dz),
                ])
            })
            .flatten()
            .copied()
            .find(|&id| (vertices[id as usize] - p).norm() <= tolerance);
        new_index[i] = match found {
            Some(id) => {
                merged += 1;
                id
            }
            None => {
                let id = vertices.len() as u32;
                vertices.push(*p);
                grid.entry([c.x, c.y, c.z]).or_default().push(id);
                id
            }
        };
    }
    let triangles = raw
        .triangles
        .iter()
        .map(|t| t.map(|i| new_index[i as usize]))
        .collect();
    (vertices, triangles, merged)
}

/// A face is degenerate if it repeats a vertex or its height over its longest edge is below
/// `tolerance` (its vertices are collinear to within the weld tolerance).
fn is_degenerate(vertices: &[Point3<f64>], t: &[u32; 3], tolerance: f64) -> bool {
    if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
        return true;
    }
    let [a, b, c] = t.map(|i| vertices[i as usize]);
    let longest = (b - a).norm().max((c - b).norm()).max((a - c).norm());
    let twice_area = (b - a).cross(&(c - a)).norm();
    twice_area <= tolerance * longest || twice_area == 0.0
}

/// Area of triangle `t` (m²).
pub(crate) fn triangle_area(vertices: &[Point3<f64>], t: &[u32; 3]) -> f64 {
    let [a, b, c] = t.map(|i| vertices[i as usize]);
    0.5 * (b - a).cross(&(c - a)).norm()
}

fn surface_centroid(vertices: &[Point3<f64>], triangles: &[[u32; 3]]) -> Point3<f64> {
    let mut sum = Vector3::zeros();
    let mut area = 0.0;
    for t in triangles {
        let [a, b, c] = t.map(|i| vertices[i as usize].coords);
        let w = triangle_area(vertices, t);
        sum += w * (a + b + c) / 3.0;
        area += w;
    }
    if area > 0.0 {
        Point3::from(sum / area)
    } else {
        BoundingBox::around(vertices).center()
    }
}

/// Undirected edge → the faces using it.
struct EdgeMap {
    faces: HashMap<(u32, u32), Vec<u32>>,
}

impl EdgeMap {
    fn new(triangles: &[[u32; 3]]) -> Self {
        let mut faces: HashMap<(u32, u32), Vec<u32>> =
            HashMap::with_capacity(triangles.len() * 3 / 2);
        for (f, t) in triangles.iter().enumerate() {
            for k in 0..3 {
                faces
                    .entry(undirected(t[k], t[(k + 1) % 3]))
                    .or_default()
                    .push(f as u32);
            }
        }
        Self { faces }
    }

    /// True when every edge with two faces is traversed once in each direction and no edge
    /// has more than two faces.
    fn consistently_oriented(&self, triangles: &[[u32; 3]]) -> bool {
        self.faces
            .iter()
            .all(|(&(a, b), faces)| match faces.as_slice() {
                [_] => true,
                [f, g] => {
                    runs_forward(&triangles[*f as usize], a, b)
                        != runs_forward(&triangles[*g as usize], a, b)
                }
                _ => false,
            })
    }
}

fn undirected(a: u32, b: u32) -> (u32, u32) {
    if a < b { (a, b) } else { (b, a) }
}

/// Whether triangle `t` traverses the edge as a → b.
fn runs_forward(t: &[u32; 3], a: u32, b: u32) -> bool {
    (0..3).any(|k| t[k] == a && t[(k + 1) % 3] == b)
}

struct OrientationOutcome {
    repairs: Vec<String>,
    problems: Vec<String>,
}

/// Orients each edge-connected patch consistently and closed patches outwards, flipping faces
/// of `triangles` in place.
fn orient(
    vertices: &[Point3<f64>],
    triangles: &mut [[u32; 3]],
    edges: &EdgeMap,
) -> OrientationOutcome {
    let n = triangles.len();
    let mut patch_of = vec![u32::MAX; n];
    // flip[f]: face f must be reversed to agree with its patch's seed face.
    let mut flip = vec![false; n];
    let mut patches: Vec<Vec<u32>> = Vec::new();
    let mut non_orientable = 0usize;
    let mut queue = VecDeque::new();
    for seed in 0..n {
        if patch_of[seed] != u32::MAX {
            continue;
        }
        let id = patches.len() as u32;
        let mut members = vec![seed as u32];
        patch_of[seed] = id;
        queue.push_back(seed as u32);
        let mut conflict = false;
        while let Some(f) = queue.pop_front() {
            let t = triangles[f as usize];
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                // Only manifold edges propagate orientation.
                let [g0, g1] = edges.faces[&undirected(a, b)][..] else {
                    continue;
                };
                let g = if g0 == f { g1 } else { g0 };
                // After applying flips, f runs a→b (xor its flip); g must run b→a.
                let g_forward = runs_forward(&triangles[g as usize], a, b);
                let g_flip = g_forward ^ flip[f as usize];
                if patch_of[g as usize] == u32::MAX {
                    patch_of[g as usize] = id;
                    flip[g as usize] = g_flip;
                    members.push(g);
                    queue.push_back(g);
                } else if flip[g as usize] != g_flip {
                    conflict = true;
                }
            }
        }
        if conflict {
            non_orientable += 1;
        }
        patches.push(members);
    }

    // Per patch: closed ones get the orientation giving the right volume sign, open ones the
    // orientation most of their faces already had (fewest changes).
    let closed: Vec<bool> = patches
        .iter()
        .map(|members| {
            members.iter().all(|&f| {
                let t = triangles[f as usize];
                (0..3).all(|k| edges.faces[&undirected(t[k], t[(k + 1) % 3])].len() == 2)
            })
        })
        .collect();
    let oriented_faces = |members: &[u32], flip: &[bool]| -> Vec<[u32; 3]> {
        members
            .iter()
            .map(|&f| {
                let t = triangles[f as usize];
                if flip[f as usize] {
                    [t[1], t[0], t[2]]
                } else {
                    t
                }
            })
            .collect()
    };
    let patch_faces: Vec<Vec<[u32; 3]>> =
        patches.iter().map(|m| oriented_faces(m, &flip)).collect();
    let volumes: Vec<f64> = patch_faces
        .iter()
        .map(|f| signed_volume(vertices, f))
        .collect();
    let closed_ids: Vec<usize> = (0..patches.len()).filter(|&p| closed[p]).collect();
    let analyse_nesting = closed_ids.len() > 1 && closed_ids.len() <= MAX_PATCHES_FOR_NESTING;

    let mut inverted_faces = 0usize;
    let mut inverted_patches = 0usize;
    let mut made_consistent = 0usize;
    for (p, members) in patches.iter().enumerate() {
        let reverse_patch = if closed[p] {
            // A closed patch inside an odd number of others bounds a cavity: negative volume.
            let depth = if analyse_nesting {
                let probe = centroid(vertices, &patch_faces[p][0]);
                closed_ids
                    .iter()
                    .filter(|&&q| q != p)
                    .filter(|&&q| winding_number(vertices, &patch_faces[q], &probe).abs() > 0.5)
                    .count()
            } else {
                0
            };
            let wanted_positive = depth % 2 == 0;
            volumes[p] != 0.0 && (volumes[p] > 0.0) != wanted_positive
        } else {
            let flipped = members.iter().filter(|&&f| flip[f as usize]).count();
            2 * flipped > members.len()
        };
        let changed = members
            .iter()
            .filter(|&&f| flip[f as usize] != reverse_patch)
            .count();
        for &f in members {
            if flip[f as usize] != reverse_patch {
                let t = &mut triangles[f as usize];
                t.swap(0, 1);
            }
        }
        if closed[p] && changed == members.len() {
            inverted_faces += changed;
            inverted_patches += 1;
        } else {
            made_consistent += changed;
        }
    }

    let mut repairs = Vec::new();
    if made_consistent > 0 {
        repairs.push(format!(
            "flipped {made_consistent} faces to make the orientation consistent"
        ));
    }
    if inverted_faces > 0 {
        repairs.push(if inverted_patches == patches.len() {
            format!("reversed orientation of all {inverted_faces} faces: the mesh was inside-out")
        } else {
            format!(
                "reversed orientation of {inverted_faces} faces in {inverted_patches} inside-out \
                 closed parts"
            )
        });
    }
    let mut problems = Vec::new();
    if non_orientable > 0 {
        problems.push(format!(
            "cannot orient consistently: {non_orientable} parts are non-orientable (Möbius-like)"
        ));
    }
    OrientationOutcome { repairs, problems }
}

fn centroid(vertices: &[Point3<f64>], t: &[u32; 3]) -> Point3<f64> {
    let [a, b, c] = t.map(|i| vertices[i as usize].coords);
    Point3::from((a + b + c) / 3.0)
}

/// Signed volume enclosed by `faces` (m³), positive when they face outwards.
fn signed_volume(vertices: &[Point3<f64>], faces: &[[u32; 3]]) -> f64 {
    faces
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| vertices[i as usize].coords);
            a.dot(&b.cross(&c)) / 6.0
        })
        .sum()
}

/// Generalised winding number of the closed surface `faces` at `p` (±1 inside, 0 outside),
/// from the triangles' solid angles (Van Oosterom–Strackee).
fn winding_number(vertices: &[Point3<f64>], faces: &[[u32; 3]], p: &Point3<f64>) -> f64 {
    let total: f64 = faces
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| vertices[i as usize] - p);
            let (la, lb, lc) = (a.norm(), b.norm(), c.norm());
            let numerator = a.dot(&b.cross(&c));
            let denominator = la * lb * lc + a.dot(&b) * lc + b.dot(&c) * la + c.dot(&a) * lb;
            2.0 * numerator.atan2(denominator)
        })
        .sum();
    total / (4.0 * std::f64::consts::PI)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    /// Set of faces as sorted index triples, for tests comparing meshes regardless of vertex order.
    fn face_set(m: &RawMesh) -> HashSet<[u32; 3]> {
        m.triangles
            .iter()
            .map(|t| {
                let mut s = *t;
                s.sort_unstable();
                s
            })
            .collect()
    }

    /// Unit cube, outward, 8 shared vertices.
    fn cube() -> RawMesh {
        let vertices = (0..8)
            .map(|i| Point3::new((i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64))
            .collect();
        let triangles = vec![
            [0, 2, 1],
            [1, 2, 3], // z = 0
            [4, 5, 6],
            [5, 7, 6], // z = 1
            [0, 1, 4],
            [1, 5, 4], // y = 0
            [2, 6, 3],
            [3, 6, 7], // y = 1
            [0, 4, 2],
            [2, 4, 6], // x = 0
            [1, 3, 5],
            [3, 7, 5], // x = 1
        ];
        RawMesh {
            vertices,
            triangles,
        }
    }

    #[test]
    fn clean_cube_needs_no_repair() {
        let c = check_and_repair(&cube()).unwrap();
        let r = &c.report;
        assert!(r.repairs.is_empty(), "{:?}", r.repairs);
        assert!(r.watertight && r.oriented);
        assert_eq!((r.vertices, r.triangles, r.components), (8, 12, 1));
        assert!((r.volume - 1.0).abs() < 1e-12);
        assert!((r.surface_area - 6.0).abs() < 1e-12);
        assert!((r.center_of_mass - Point3::new(0.5, 0.5, 0.5)).norm() < 1e-12);
        assert!((r.characteristic_length - 0.75f64.sqrt()).abs() < 1e-12);
        // Scale: a 1 m cube has a 1.73 m diagonal, plausible.
        assert!(r.problems.is_empty(), "{:?}", r.problems);
    }

    #[test]
    fn a_few_flipped_faces_are_made_consistent() {
        let mut m = cube();
        m.triangles[3].swap(1, 2);
        m.triangles[7].swap(0, 2);
        let c = check_and_repair(&m).unwrap();
        assert!(c.report.oriented && c.report.watertight);
        assert_eq!(
            c.report.repairs,
            vec!["flipped 2 faces to make the orientation consistent"]
        );
        assert!((c.report.volume - 1.0).abs() < 1e-12);
    }

    #[test]
    fn cavity_shell_keeps_its_inward_orientation() {
        // A hollow cube: outer unit cube and an inner, inward-facing small cube.
        let outer = cube();
        let mut m = outer.clone();
        let base = m.vertices.len() as u32;
        m.vertices.extend(
            outer
                .vertices
                .iter()
                .map(|p| Point3::from(p.coords * 0.5 + Vector3::repeat(0.25))),
        );
        m.triangles.extend(
            outer
                .triangles
                .iter()
                .map(|t| [t[1] + base, t[0] + base, t[2] + base]),
        );
        let c = check_and_repair(&m).unwrap();
        assert!(c.report.repairs.is_empty(), "{:?}", c.report.repairs);
        assert_eq!(c.report.components, 2);
        assert!((c.report.volume - (1.0 - 0.125)).abs() < 1e-12);
    }

    /// Far coordinates put a vertex in a saturated cell (i64::MAX), and its neighbour cells
    /// overflowed (a panic in debug builds, a wrapped lookup in release; found by `holdfast
    /// fuzz` in a binary STL of three triangles at 1.3e36).
    #[test]
    fn far_vertices_weld_without_overflowing_their_cells() {
        let far = RawMesh {
            vertices: vec![Point3::new(1.3e36, 1.3e36, 1.3e36); 3],
            triangles: vec![[0, 1, 2]; 3],
        };
        let checked = check_and_repair(&far).unwrap();
        // One point: the three faces weld to nothing and are dropped.
        assert_eq!(checked.report.degenerate_faces, 3);
        assert!(checked.mesh.triangles.is_empty());
        let mut spread = cube();
        spread.vertices[0] = Point3::new(-1e300, 1e300, -1e300);
        spread.vertices[1] = Point3::new(1e300, -1e300, 1e300);
        check_and_repair(&spread).unwrap();
    }

    #[test]
    fn near_duplicate_vertices_weld_and_duplicates_drop() {
        let mut m = cube();
        // Split vertex 7 into a copy 1e-9 away used by one face; add a duplicate face.
        m.vertices.push(Point3::new(1.0, 1.0, 1.0 + 1e-9));
        m.triangles[11] = [3, 8, 5];
        m.triangles.push([6, 4, 5]);
        let c = check_and_repair(&m).unwrap();
        assert!(
            c.report
                .repairs
                .contains(&"merged 1 duplicate vertices".to_string()),
            "{:?}",
            c.report.repairs
        );
        assert!(
            c.report
                .repairs
                .contains(&"dropped 1 duplicate faces".to_string()),
            "{:?}",
            c.report.repairs
        );
        assert!(c.report.watertight);
        assert_eq!(face_set(&c.mesh).len(), 12);
    }
}
