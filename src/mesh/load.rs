//! Mesh readers: OBJ (tobj), STL ascii and binary (stl_io), PLY ascii and binary (ply-rs-bw).
//!
//! Every reader yields the same [`RawMesh`]: positions in the file's units (expected metres)
//! and triangles as vertex-index triples. Polygons are triangulated as fans. Nothing is repaired
//! here (see [`crate::mesh::check`]); the readers only guarantee that every index is in range
//! and every coordinate is finite, so that later stages can index without checking.

use std::io::Cursor;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use nalgebra::Point3;
use ply_rs_bw::ply::{DefaultElement, Property};

use crate::error::{ErrorKind, HoldfastError, Result};

/// A triangle mesh as read from a file, before any check or repair.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RawMesh {
    /// Vertex positions (m).
    pub vertices: Vec<Point3<f64>>,
    /// Triangles as indices into `vertices`, counter-clockwise seen from outside when the file
    /// is well oriented.
    pub triangles: Vec<[u32; 3]>,
}

impl RawMesh {
    /// The mesh with every coordinate multiplied by `scale`'s metres per file unit.
    pub fn scaled(&self, scale: super::MeshScale) -> RawMesh {
        let s = scale.metres_per_unit();
        RawMesh {
            vertices: self
                .vertices
                .iter()
                .map(|v| Point3::from(v.coords * s))
                .collect(),
            triangles: self.triangles.clone(),
        }
    }

    /// Checks that every triangle index is in range and every coordinate is finite, naming
    /// the first offending face or vertex (an `InvalidMesh` error otherwise).
    pub fn validate(&self) -> Result<()> {
        if let Some(i) = self
            .vertices
            .iter()
            .position(|v| !v.coords.iter().all(|c| c.is_finite()))
        {
            let v = self.vertices[i];
            return Err(HoldfastError::new(
                ErrorKind::InvalidMesh,
                format!(
                    "vertex {i} has a non-finite coordinate ({}, {}, {})",
                    v.x, v.y, v.z
                ),
            ));
        }
        let n = self.vertices.len();
        for (f, tri) in self.triangles.iter().enumerate() {
            if let Some(&bad) = tri.iter().find(|&&i| i as usize >= n) {
                return Err(HoldfastError::new(
                    ErrorKind::InvalidMesh,
                    format!("face {f} refers to vertex {bad} but the mesh has only {n} vertices"),
                ));
            }
        }
        Ok(())
    }
}

/// The mesh file formats we read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MeshFormat {
    /// Wavefront OBJ (text).
    Obj,
    /// STL, ascii or binary (detected from the content).
    Stl,
    /// Stanford PLY, ascii or binary (declared in its header).
    Ply,
}

impl MeshFormat {
    /// The format named by `path`'s extension (case-insensitive: `.obj`, `.stl`, `.ply`).
    pub fn from_path(path: &Path) -> Result<MeshFormat> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("obj") => Ok(MeshFormat::Obj),
            Some("stl") => Ok(MeshFormat::Stl),
            Some("ply") => Ok(MeshFormat::Ply),
            other => Err(HoldfastError::new(
                ErrorKind::Parse,
                format!(
                    "unknown mesh format {}: expected a .obj, .stl or .ply file",
                    match other {
                        Some(e) => format!("'.{e}'"),
                        None => "(no file extension)".to_string(),
                    }
                ),
            )
            .in_file(path)),
        }
    }

    /// Lower-case name of the format, as used in messages ("obj", "stl", "ply").
    pub fn name(self) -> &'static str {
        match self {
            MeshFormat::Obj => "obj",
            MeshFormat::Stl => "stl",
            MeshFormat::Ply => "ply",
        }
    }
}

/// Reads the mesh file at `path`, its format chosen by extension. Errors name the file.
pub fn read_mesh_file(path: &Path) -> Result<RawMesh> {
    let format = MeshFormat::from_path(path)?;
    let bytes = std::fs::read(path).map_err(|e| HoldfastError::io(path, &e))?;
    read_mesh_bytes(&bytes, format).map_err(|e| e.in_file(path))
}

/// Reads a mesh of the given `format` from memory (the HTTP service's entry point).
///
/// Empty input gives `EmptyInput`; bytes that do not parse give `Parse` saying what is wrong;
/// out-of-range indices and non-finite coordinates give `InvalidMesh` naming the face or vertex.
pub fn read_mesh_bytes(bytes: &[u8], format: MeshFormat) -> Result<RawMesh> {
    if bytes.iter().all(|b| b.is_ascii_whitespace()) {
        return Err(HoldfastError::new(
            ErrorKind::EmptyInput,
            format!("the {} input is empty", format.name()),
        ));
    }
    let mesh = match format {
        MeshFormat::Obj => read_obj(bytes)?,
        MeshFormat::Stl => read_stl(bytes)?,
        MeshFormat::Ply => read_ply(bytes)?,
    };
    if mesh.vertices.is_empty() && mesh.triangles.is_empty() {
        return Err(HoldfastError::new(
            ErrorKind::EmptyInput,
            format!(
                "the {} input contains no vertices and no faces",
                format.name()
            ),
        ));
    }
    mesh.validate()?;
    Ok(mesh)
}

fn parse_error(message: impl Into<String>) -> HoldfastError {
    HoldfastError::new(ErrorKind::Parse, message)
}

/// Runs a third-party parser, turning a panic into a `Parse` error. The fuzz property test
/// (tests/mesh_load.rs) exercises every reader on arbitrary bytes; this guard is what keeps
/// a crate panic on some input we have not seen from taking the service down.
fn guarded<T>(what: &str, parse: impl FnOnce() -> T) -> Result<T> {
    catch_unwind(AssertUnwindSafe(parse))
        .map_err(|_| parse_error(format!("the {what} parser failed on malformed input")))
}

// ---------------------------------------------------------------- OBJ

fn read_obj(bytes: &[u8]) -> Result<RawMesh> {
    let options = tobj::LoadOptions {
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
        ..Default::default()
    };
    if let Some(error) = obj_index_beyond_range(bytes) {
        return Err(error);
    }
    let mut reader = Cursor::new(bytes);
    // Materials are irrelevant to geometry: every `mtllib` resolves to "no materials".
    let loaded = guarded("OBJ", || {
        tobj::load_obj_buf(&mut reader, &options, |_| {
            Ok((Vec::new(), Default::default()))
        })
    })?;
    let models = match loaded {
        Ok((models, _materials)) => models,
        Err(tobj::LoadError::FaceVertexOutOfBounds) => {
            return Err(obj_out_of_range_face(bytes));
        }
        Err(e) => return Err(parse_error(format!("OBJ does not parse: {e}"))),
    };
    let mut mesh = RawMesh::default();
    for model in models {
        let m = &model.mesh;
        let base = u32::try_from(mesh.vertices.len())
            .map_err(|_| parse_error("OBJ has more than 2^32 vertices"))?;
        mesh.vertices.extend(
            m.positions
                .chunks_exact(3)
                .map(|p| Point3::new(p[0], p[1], p[2])),
        );
        if m.indices.len() % 3 != 0 {
            return Err(parse_error(format!(
                "OBJ object '{}' does not triangulate ({} indices)",
                model.name,
                m.indices.len()
            )));
        }
        mesh.triangles.extend(
            m.indices
                .chunks_exact(3)
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
    }
    Ok(mesh)
}

/// Largest magnitude of an OBJ face index: no mesh has 2³² vertices, texture coordinates or
/// normals, and below it tobj's index arithmetic cannot overflow.
const MAX_OBJ_INDEX: i128 = u32::MAX as i128;

/// The first face index that tobj's arithmetic cannot take, as an error naming the face and
/// line: a magnitude beyond [`MAX_OBJ_INDEX`] (vertex, texture coordinate or normal), or a
/// relative (negative) texture or normal index reaching before the first one. tobj resolves
/// both unchecked: a normal index of (2⁶⁴ + 2)/3 wrapped past its bounds check and indexed out
/// of bounds inside it, and a relative one wrapped to near 2⁶⁴, which overflowed its index
/// arithmetic in debug builds (found by `holdfast fuzz`).
fn obj_index_beyond_range(bytes: &[u8]) -> Option<HoldfastError> {
    const KINDS: [(&str, &str, &str); 3] = [
        ("v", "vertex", "vertices"),
        ("vt", "texture", "texture coordinates"),
        ("vn", "normal", "normals"),
    ];
    let text = String::from_utf8_lossy(bytes);
    let mut face_index = 0usize;
    // Vertices, texture coordinates and normals defined so far (relative indices count back
    // from there).
    let mut defined = [0i128; 3];
    for (line_no, line) in text.lines().enumerate() {
        let mut tokens = line.split_whitespace();
        let keyword = tokens.next();
        if let Some(k) = KINDS.iter().position(|(key, _, _)| Some(*key) == keyword) {
            defined[k] += 1;
            continue;
        }
        if keyword != Some("f") {
            continue;
        }
        for token in tokens {
            for (k, component) in token.split('/').enumerate().take(3) {
                let (_, what, plural) = KINDS[k];
                let digits = component.trim_start_matches(['-', '+']);
                if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
                    continue;
                }
                let problem = match component.parse::<i128>() {
                    // Too many digits for i128 is out of range as well.
                    Err(_) => Some(format!("beyond the {MAX_OBJ_INDEX} a mesh can have")),
                    Ok(i) if i.abs() > MAX_OBJ_INDEX => {
                        Some(format!("beyond the {MAX_OBJ_INDEX} a mesh can have"))
                    }
                    // tobj resolves relative vertex indices with saturating arithmetic and
                    // reports them; those are named by `obj_out_of_range_face`.
                    Ok(i) if k > 0 && i < 0 && defined[k] + i < 0 => Some(format!(
                        "but only {} {plural} are defined before it",
                        defined[k]
                    )),
                    Ok(_) => None,
                };
                if let Some(problem) = problem {
                    return Some(HoldfastError::new(
                        ErrorKind::InvalidMesh,
                        format!(
                            "OBJ face {face_index} (line {}) has {what} index {component}, \
                             {problem}",
                            line_no + 1
                        ),
                    ));
                }
            }
        }
        face_index += 1;
    }
    None
}

/// tobj reports an out-of-range face index without saying where; find the offending `f` line.
fn obj_out_of_range_face(bytes: &[u8]) -> HoldfastError {
    let text = String::from_utf8_lossy(bytes);
    let mut vertex_count: i64 = 0;
    let mut face_index = 0usize;
    for (line_no, line) in text.lines().enumerate() {
        let mut tokens = line.split_whitespace();
        match tokens.next() {
            Some("v") => vertex_count += 1,
            Some("f") => {
                for token in tokens {
                    let Some(Ok(i)) = token.split('/').next().map(str::parse::<i64>) else {
                        continue;
                    };
                    // OBJ indices are 1-based; negative ones count back from the last vertex.
                    let resolved = if i < 0 { vertex_count + i } else { i - 1 };
                    if resolved < 0 || resolved >= vertex_count {
                        return HoldfastError::new(
                            ErrorKind::InvalidMesh,
                            format!(
                                "OBJ face {face_index} (line {}) refers to vertex {i} but only \
                                 {vertex_count} vertices are defined before it",
                                line_no + 1
                            ),
                        );
                    }
                }
                face_index += 1;
            }
            _ => {}
        }
    }
    HoldfastError::new(
        ErrorKind::InvalidMesh,
        "OBJ face refers to a vertex index out of range",
    )
}

// ---------------------------------------------------------------- STL

const STL_HEADER_BYTES: usize = 84;
const STL_TRIANGLE_BYTES: usize = 50;

fn read_stl(bytes: &[u8]) -> Result<RawMesh> {
    if bytes.starts_with(b"solid") {
        match read_stl_ascii(bytes) {
            Ok(mesh) => Ok(mesh),
            // Some binary writers start their 80-byte header with "solid" too.
            Err(ascii_err) => match binary_stl_size(bytes) {
                Ok(_) => read_stl_binary(bytes),
                Err(_) => Err(ascii_err),
            },
        }
    } else {
        read_stl_binary(bytes)
    }
}

/// The declared triangle count of a binary STL, checked against the byte count.
fn binary_stl_size(bytes: &[u8]) -> Result<usize> {
    if bytes.len() < STL_HEADER_BYTES {
        return Err(parse_error(format!(
            "binary STL is {} bytes, shorter than its {STL_HEADER_BYTES}-byte header",
            bytes.len()
        )));
    }
    let declared = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
    let held = (bytes.len() - STL_HEADER_BYTES) / STL_TRIANGLE_BYTES;
    if held < declared {
        return Err(parse_error(format!(
            "binary STL declares {declared} triangles but holds {held} (truncated file?)"
        )));
    }
    Ok(declared)
}

fn read_stl_binary(bytes: &[u8]) -> Result<RawMesh> {
    binary_stl_size(bytes)?;
    // stl_io sniffs "solid" at the start to pick ascii; blank the header so it reads binary.
    let mut patched = bytes.to_vec();
    patched[..80].fill(0);
    run_stl_io(&patched, "binary")
}

fn read_stl_ascii(bytes: &[u8]) -> Result<RawMesh> {
    // stl_io requires "solid " with a space; a bare "solid" line is valid STL as well.
    if matches!(bytes.get(5), None | Some(b'\n' | b'\r')) {
        let mut patched = b"solid ".to_vec();
        patched.extend_from_slice(&bytes[5..]);
        return run_stl_io(&patched, "ascii");
    }
    run_stl_io(bytes, "ascii")
}

fn run_stl_io(bytes: &[u8], flavour: &str) -> Result<RawMesh> {
    let mut reader = Cursor::new(bytes);
    let indexed = guarded("STL", || stl_io::read_stl(&mut reader))?
        .map_err(|e| parse_error(format!("{flavour} STL does not parse: {e}")))?;
    let vertices = indexed
        .vertices
        .iter()
        .map(|v| Point3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])))
        .collect();
    let triangles = indexed
        .faces
        .iter()
        .map(|f| f.vertices.map(|i| i as u32))
        .collect();
    Ok(RawMesh {
        vertices,
        triangles,
    })
}

// ---------------------------------------------------------------- PLY

fn read_ply(bytes: &[u8]) -> Result<RawMesh> {
    let parser = ply_rs_bw::parser::Parser::<DefaultElement>::new();
    let mut reader = Cursor::new(bytes);
    let ply = guarded("PLY", || parser.read_ply(&mut reader))?
        .map_err(|e| parse_error(format!("PLY does not parse: {e}")))?;
    let Some(vertex_elements) = ply.payload.get("vertex") else {
        return Err(parse_error("PLY has no 'vertex' element"));
    };
    let mut mesh = RawMesh {
        vertices: Vec::with_capacity(vertex_elements.len()),
        triangles: Vec::new(),
    };
    for (i, v) in vertex_elements.iter().enumerate() {
        let coord = |name: &str| -> Result<f64> {
            v.get(name).and_then(ply_scalar).ok_or_else(|| {
                parse_error(format!(
                    "PLY vertex {i} has no numeric scalar property '{name}'"
                ))
            })
        };
        mesh.vertices
            .push(Point3::new(coord("x")?, coord("y")?, coord("z")?));
    }
    let faces = ply.payload.get("face").map(Vec::as_slice).unwrap_or(&[]);
    for (f, face) in faces.iter().enumerate() {
        let list = face
            .get("vertex_indices")
            .or_else(|| face.get("vertex_index"))
            .ok_or_else(|| {
                parse_error(format!(
                    "PLY face {f} has no 'vertex_indices' or 'vertex_index' list"
                ))
            })?;
        let indices = ply_index_list(list).ok_or_else(|| {
            HoldfastError::new(
                ErrorKind::InvalidMesh,
                format!("PLY face {f} has a negative or non-integer vertex index"),
            )
        })?;
        if indices.len() < 3 {
            return Err(HoldfastError::new(
                ErrorKind::InvalidMesh,
                format!("PLY face {f} has only {} vertices", indices.len()),
            ));
        }
        // Fan triangulation: exact for convex polygons, which is what mesh files hold.
        for k in 1..indices.len() - 1 {
            mesh.triangles
                .push([indices[0], indices[k], indices[k + 1]]);
        }
    }
    Ok(mesh)
}

fn ply_scalar(p: &Property) -> Option<f64> {
    match *p {
        Property::Float(x) => Some(f64::from(x)),
        Property::Double(x) => Some(x),
        Property::Char(x) => Some(f64::from(x)),
        Property::UChar(x) => Some(f64::from(x)),
        Property::Short(x) => Some(f64::from(x)),
        Property::UShort(x) => Some(f64::from(x)),
        Property::Int(x) => Some(f64::from(x)),
        Property::UInt(x) => Some(f64::from(x)),
        _ => None,
    }
}

fn ply_index_list(p: &Property) -> Option<Vec<u32>> {
    fn signed<T: Copy + TryInto<u32>>(v: &[T]) -> Option<Vec<u32>> {
        v.iter().map(|&i| i.try_into().ok()).collect()
    }
    match p {
        Property::ListChar(v) => signed(v),
        Property::ListUChar(v) => signed(v),
        Property::ListShort(v) => signed(v),
        Property::ListUShort(v) => signed(v),
        Property::ListInt(v) => signed(v),
        Property::ListUInt(v) => Some(v.clone()),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TETRA_OBJ: &str =
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

    #[test]
    fn obj_tetrahedron_reads_four_faces() {
        let m = read_mesh_bytes(TETRA_OBJ.as_bytes(), MeshFormat::Obj).unwrap();
        assert_eq!(m.vertices.len(), 4);
        assert_eq!(m.triangles.len(), 4);
    }

    #[test]
    fn obj_quad_is_triangulated() {
        let obj = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";
        let m = read_mesh_bytes(obj.as_bytes(), MeshFormat::Obj).unwrap();
        assert_eq!(m.triangles.len(), 2);
    }

    #[test]
    fn obj_out_of_range_names_face_and_line() {
        let obj = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 7\n";
        let e = read_mesh_bytes(obj.as_bytes(), MeshFormat::Obj).unwrap_err();
        assert_eq!(e.kind, ErrorKind::InvalidMesh);
        assert!(
            e.message.contains("face 1") && e.message.contains("line 5"),
            "{}",
            e.message
        );
    }

    /// A normal index whose triple wraps to u64::MAX passed tobj's bounds check and panicked
    /// inside it (caught as "the OBJ parser failed"); it is refused naming the face.
    #[test]
    fn obj_index_that_overflows_tobj_names_face_and_line() {
        let huge = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvn 0 0 1\nf 1 2 4\n\
                    f 1//6148914691236517206 2//1 3//1\n";
        let e = read_mesh_bytes(huge.as_bytes(), MeshFormat::Obj).unwrap_err();
        assert_eq!(e.kind, ErrorKind::InvalidMesh);
        assert!(
            e.message
                .contains("face 1 (line 7) has normal index 6148914691236517206"),
            "{}",
            e.message
        );
        let beyond_i128 = TETRA_OBJ.replace("f 1 3 2", &format!("f 1/{} 3 2", "9".repeat(60)));
        let e = read_mesh_bytes(beyond_i128.as_bytes(), MeshFormat::Obj).unwrap_err();
        assert!(
            e.message.contains("face 0 (line 5) has texture index"),
            "{}",
            e.message
        );
        let before_first = TETRA_OBJ.replace("f 1 3 2", "vn 0 0 1\nf 1//-2 3//1 2//1");
        let e = read_mesh_bytes(before_first.as_bytes(), MeshFormat::Obj).unwrap_err();
        assert!(
            e.message.contains(
                "face 0 (line 6) has normal index -2, but only 1 normals are defined before it"
            ),
            "{}",
            e.message
        );
        // Negative indices within range still count back from the last vertex.
        let relative = TETRA_OBJ.replace("f 2 3 4", "vn 0 0 1\nf -3//-1 -2//-1 -1//1");
        assert_eq!(
            read_mesh_bytes(relative.as_bytes(), MeshFormat::Obj)
                .unwrap()
                .triangles
                .len(),
            4
        );
    }

    #[test]
    fn empty_and_blank_inputs_are_empty_input() {
        for format in [MeshFormat::Obj, MeshFormat::Stl, MeshFormat::Ply] {
            for bytes in [&b""[..], b"  \n\t"] {
                let e = read_mesh_bytes(bytes, format).unwrap_err();
                assert_eq!(e.kind, ErrorKind::EmptyInput);
            }
        }
        let e = read_mesh_bytes(b"# only a comment\n", MeshFormat::Obj).unwrap_err();
        assert_eq!(e.kind, ErrorKind::EmptyInput);
    }

    #[test]
    fn truncated_binary_stl_says_declared_and_held() {
        let mut bytes = vec![0u8; 80];
        bytes.extend_from_slice(&12u32.to_le_bytes());
        bytes.extend(std::iter::repeat_n(0u8, 3 * 50 + 7));
        let e = read_mesh_bytes(&bytes, MeshFormat::Stl).unwrap_err();
        assert_eq!(e.kind, ErrorKind::Parse);
        assert!(
            e.message.contains("declares 12 triangles but holds 3"),
            "{}",
            e.message
        );
    }

    #[test]
    fn binary_stl_with_solid_header_and_bare_solid_ascii_both_read() {
        let tri = stl_io::Triangle {
            normal: stl_io::Normal::new([0.0, 0.0, 1.0]),
            vertices: [
                stl_io::Vertex::new([0.0, 0.0, 0.0]),
                stl_io::Vertex::new([1.0, 0.0, 0.0]),
                stl_io::Vertex::new([0.0, 1.0, 0.0]),
            ],
        };
        let mut bytes = Vec::new();
        stl_io::write_stl(&mut bytes, [tri].iter()).unwrap();
        bytes[..6].copy_from_slice(b"solid ");
        let m = read_mesh_bytes(&bytes, MeshFormat::Stl).unwrap();
        assert_eq!(m.triangles.len(), 1);

        let ascii = "solid\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n\
                     vertex 0 1 0\nendloop\nendfacet\nendsolid\n";
        let m = read_mesh_bytes(ascii.as_bytes(), MeshFormat::Stl).unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2]]);
    }

    #[test]
    fn non_finite_binary_stl_vertex_is_named() {
        let tri = stl_io::Triangle {
            normal: stl_io::Normal::new([0.0, 0.0, 1.0]),
            vertices: [
                stl_io::Vertex::new([0.0, 0.0, 0.0]),
                stl_io::Vertex::new([f32::NAN, 0.0, 0.0]),
                stl_io::Vertex::new([0.0, 1.0, 0.0]),
            ],
        };
        let mut bytes = Vec::new();
        stl_io::write_stl(&mut bytes, [tri].iter()).unwrap();
        let e = read_mesh_bytes(&bytes, MeshFormat::Stl).unwrap_err();
        assert_eq!(e.kind, ErrorKind::InvalidMesh);
        assert!(e.message.contains("vertex 1"), "{}", e.message);
    }

    #[test]
    fn ply_ascii_polygon_fan_and_bad_index() {
        let ply = "ply\nformat ascii 1.0\nelement vertex 4\nproperty double x\nproperty double y\n\
                   property double z\nelement face 1\nproperty list uchar int vertex_indices\n\
                   end_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";
        let m = read_mesh_bytes(ply.as_bytes(), MeshFormat::Ply).unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        let bad = ply.replace("4 0 1 2 3", "3 0 1 9");
        let e = read_mesh_bytes(bad.as_bytes(), MeshFormat::Ply).unwrap_err();
        assert_eq!(e.kind, ErrorKind::InvalidMesh);
        assert!(e.message.contains("face 0"), "{}", e.message);
    }

    #[test]
    fn unknown_extension_is_a_clear_parse_error() {
        let e = MeshFormat::from_path(Path::new("thing.dae")).unwrap_err();
        assert_eq!(e.kind, ErrorKind::Parse);
        assert!(e.message.contains(".dae"));
        assert_eq!(
            MeshFormat::from_path(Path::new("A.STL")).unwrap(),
            MeshFormat::Stl
        );
    }
}
