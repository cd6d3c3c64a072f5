//! Binary glTF 2.0 (`.glb`) of a [`Scene`], for Blender and web viewers (three.js,
//! model-viewer).
//!
//! The file holds one scene whose only root node, `grasp`, carries the rotation from our
//! frame to glTF's: the scene is in the object frame, metres, z up, and glTF is y up, so
//! `grasp` turns −90° about x, which maps (x, y, z) to (x, z, −y). Every mesh of the scene
//! is a child node of `grasp`, named as the mesh, with the mesh's pose as its `translation`
//! and `rotation`, and its vertices in the mesh's own frame: read below the root, every
//! value of the file is in our own coordinates (object frame, m, z up), and a viewer that
//! applies the root shows the object standing the right way up.
//!
//! Each mesh has one triangle primitive with flat normals (three vertices of its own per
//! triangle: collision boxes and arrows look faceted, as they are) and the material of its
//! role (`hand`, `object` or `contact`), the role's colour as a linear base colour factor.
//! Meshes without triangles are left out.

use std::collections::BTreeMap;
use std::f64::consts::FRAC_1_SQRT_2;

use gltf_json as json;
use json::validation::{Checked::Valid, USize64};
use json::{Index, accessor, buffer, material, mesh};
use nalgebra::{Point3, Vector3};
use serde_json::json;

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::render::scene::{MeshRole, Scene, SceneMesh};

/// The rotation of the root node `grasp` (x, y, z, w): −90° about x, our z up onto glTF's
/// y up.
const Z_UP_TO_Y_UP: [f32; 4] = [-FRAC_1_SQRT_2 as f32, 0.0, 0.0, FRAC_1_SQRT_2 as f32];

/// Roughness of every material: matte, so that the shapes read by their shading.
const ROUGHNESS: f32 = 0.8;

/// Bytes of one triangle in the binary chunk: three vertices of a position and a normal
/// (3 × f32 each), and three u32 indices.
const BYTES_PER_TRIANGLE: u64 = 3 * (12 + 12) + 3 * 4;

/// The file header (magic, version, length) and the two chunk headers (length, type).
const HEADER_BYTES: u64 = 12;
const CHUNK_HEADER_BYTES: u64 = 8;

/// The scene as a binary glTF 2.0 file: a 12-byte header, a JSON chunk and, unless no mesh
/// has triangles, a BIN chunk holding every mesh's positions, normals and indices.
///
/// Meshes without triangles are skipped. Errors (`InvalidArgument`, naming the mesh): a
/// mesh with a non-finite vertex or pose (or one beyond f32's range), a triangle with an
/// index out of range; and a scene too big for a `.glb`, whose lengths are u32.
pub fn scene_glb(scene: &Scene) -> Result<Vec<u8>> {
    let meshes: Vec<&SceneMesh> = scene
        .meshes
        .iter()
        .filter(|m| !m.triangles.is_empty())
        .collect();
    for mesh in &meshes {
        check_mesh(mesh)?;
    }
    // Known before writing anything, so that a huge scene is refused before it is copied.
    let bin_len = bin_length(meshes.iter().map(|m| m.triangles.len()))?;

    let mut root = json::Root {
        asset: json::Asset {
            generator: Some("holdfast".to_owned()),
            version: "2.0".to_owned(),
            ..Default::default()
        },
        ..Default::default()
    };

    let roles = [MeshRole::HandLink, MeshRole::Object, MeshRole::Contact];
    let mut materials = BTreeMap::new();
    for role in roles {
        if meshes.iter().any(|m| m.role == role) {
            let index = root.push(role_material(role));
            materials.insert(role_name(role), index);
        }
    }

    let mut bin = Vec::with_capacity(bin_len);
    let mut children = Vec::with_capacity(meshes.len());
    for mesh in &meshes {
        let primitive = write_primitive(&mut root, &mut bin, mesh)?;
        let primitive = mesh::Primitive {
            material: materials.get(role_name(mesh.role)).copied(),
            ..primitive
        };
        let mesh_index = root.push(json::Mesh {
            primitives: vec![primitive],
            name: Some(mesh.name.clone()),
            weights: None,
            extensions: None,
            extras: Default::default(),
        });
        let t = mesh.pose.translation.vector;
        let q = mesh.pose.rotation.coords; // (i, j, k, w): glTF's (x, y, z, w)
        children.push(root.push(json::Node {
            name: Some(mesh.name.clone()),
            mesh: Some(mesh_index),
            translation: Some([t.x as f32, t.y as f32, t.z as f32]),
            rotation: Some(json::scene::UnitQuaternion([
                q.x as f32, q.y as f32, q.z as f32, q.w as f32,
            ])),
            ..Default::default()
        }));
    }
    debug_assert_eq!(bin.len(), bin_len);

    let grasp = root.push(json::Node {
        name: Some("grasp".to_owned()),
        // glTF forbids an empty `children` array.
        children: (!children.is_empty()).then_some(children),
        rotation: Some(json::scene::UnitQuaternion(Z_UP_TO_Y_UP)),
        ..Default::default()
    });
    let scene_index = root.push(json::Scene {
        nodes: vec![grasp],
        name: Some("grasp".to_owned()),
        extensions: None,
        extras: Default::default(),
    });
    root.scene = Some(scene_index);
    // A buffer of no bytes is invalid: an empty scene has none, and no BIN chunk.
    if !bin.is_empty() {
        root.push(json::Buffer {
            byte_length: USize64::from(bin.len()),
            name: None,
            uri: None,
            extensions: None,
            extras: Default::default(),
        });
    }

    let mut json_chunk = serde_json::to_vec(&root).map_err(json_error)?;
    pad(&mut json_chunk, b' ');
    pad(&mut bin, 0);

    let mut total = HEADER_BYTES + CHUNK_HEADER_BYTES + json_chunk.len() as u64;
    if !bin.is_empty() {
        total += CHUNK_HEADER_BYTES + bin.len() as u64;
    }
    let total = u32::try_from(total).map_err(|_| too_big(total))?;
    let mut glb = Vec::with_capacity(total as usize);
    glb.extend_from_slice(b"glTF");
    glb.extend_from_slice(&2u32.to_le_bytes());
    glb.extend_from_slice(&total.to_le_bytes());
    // Both chunk lengths are below `total`, which fits a u32.
    glb.extend_from_slice(&(json_chunk.len() as u32).to_le_bytes());
    glb.extend_from_slice(b"JSON");
    glb.extend_from_slice(&json_chunk);
    if !bin.is_empty() {
        glb.extend_from_slice(&(bin.len() as u32).to_le_bytes());
        glb.extend_from_slice(b"BIN\0");
        glb.extend_from_slice(&bin);
    }
    Ok(glb)
}

fn json_error(err: serde_json::Error) -> HoldfastError {
    HoldfastError::new(
        ErrorKind::InvalidArgument,
        format!("cannot write the glTF document: {err}"),
    )
}

fn too_big(bytes: u64) -> HoldfastError {
    HoldfastError::new(
        ErrorKind::InvalidArgument,
        format!(
            "the scene needs {bytes} bytes of glTF, more than a .glb holds ({} bytes)",
            u32::MAX
        ),
    )
}

/// Refuses what would write a broken file: NaN (JSON has none) or out-of-range values.
fn check_mesh(mesh: &SceneMesh) -> Result<()> {
    let invalid = |what: String| {
        HoldfastError::new(
            ErrorKind::InvalidArgument,
            format!("mesh '{}': {what}", mesh.name),
        )
    };
    // f32 is what the file stores: a finite f64 beyond its range would become infinite.
    let finite = |x: f64| (x as f32).is_finite();
    let pose = &mesh.pose;
    if !pose
        .translation
        .vector
        .iter()
        .chain(pose.rotation.coords.iter())
        .all(|&x| finite(x))
    {
        return Err(invalid("its pose is not finite".to_owned()));
    }
    if let Some(k) = mesh
        .vertices
        .iter()
        .position(|v| !v.iter().all(|&x| finite(x)))
    {
        return Err(invalid(format!(
            "vertex {k} is not finite: {:?}",
            mesh.vertices[k]
        )));
    }
    let count = mesh.vertices.len();
    for (k, triangle) in mesh.triangles.iter().enumerate() {
        if let Some(&i) = triangle.iter().find(|&&i| i as usize >= count) {
            return Err(invalid(format!(
                "triangle {k} refers to vertex {i}, of {count} vertices"
            )));
        }
    }
    Ok(())
}

/// Length of the BIN chunk for meshes of these triangle counts, or an error if the file
/// would be too big for the u32 lengths of a `.glb` (checked arithmetic: no overflow even
/// for absurd counts).
fn bin_length(triangle_counts: impl IntoIterator<Item = usize>) -> Result<usize> {
    let mut bytes: u64 = 0;
    for count in triangle_counts {
        bytes = (count as u64)
            .checked_mul(BYTES_PER_TRIANGLE)
            .and_then(|b| bytes.checked_add(b))
            .unwrap_or(u64::MAX);
    }
    // The headers are counted here too; the JSON chunk is checked once it is written.
    let total = bytes.saturating_add(HEADER_BYTES + 2 * CHUNK_HEADER_BYTES);
    if total > u64::from(u32::MAX) {
        return Err(too_big(total));
    }
    Ok(bytes as usize)
}

/// Appends the mesh's positions, normals and indices to `bin` (one buffer view each) and
/// returns the primitive that reads them (material not set).
fn write_primitive(
    root: &mut json::Root,
    bin: &mut Vec<u8>,
    mesh: &SceneMesh,
) -> Result<mesh::Primitive> {
    let mut positions = Vec::with_capacity(3 * mesh.triangles.len());
    let mut normals = Vec::with_capacity(3 * mesh.triangles.len());
    for triangle in &mesh.triangles {
        let [a, b, c] = triangle.map(|i| mesh.vertices[i as usize]);
        let normal = face_normal(a, b, c);
        for p in [a, b, c] {
            positions.push([p.x as f32, p.y as f32, p.z as f32]);
            normals.push(normal);
        }
    }
    let mut min = [f32::INFINITY; 3];
    let mut max = [f32::NEG_INFINITY; 3];
    for p in &positions {
        for k in 0..3 {
            min[k] = min[k].min(p[k]);
            max[k] = max[k].max(p[k]);
        }
    }
    // Flat shading: the corners of each triangle are vertices of their own, in order.
    let count = positions.len();
    let indices: Vec<u32> = (0..count as u32).collect();

    let position_view = push_view(root, bin, floats(&positions), buffer::Target::ArrayBuffer)?;
    let normal_view = push_view(root, bin, floats(&normals), buffer::Target::ArrayBuffer)?;
    let index_view = push_view(
        root,
        bin,
        indices.iter().flat_map(|i| i.to_le_bytes()),
        buffer::Target::ElementArrayBuffer,
    )?;

    let vec3 = |view, bounds: Option<([f32; 3], [f32; 3])>| -> Result<json::Accessor> {
        Ok(json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64::from(count),
            component_type: Valid(accessor::GenericComponentType(accessor::ComponentType::F32)),
            type_: Valid(accessor::Type::Vec3),
            // POSITION must carry its bounds (viewers frame the model with them).
            min: bounds.map(|(min, _)| json!(min)),
            max: bounds.map(|(_, max)| json!(max)),
            normalized: false,
            name: None,
            sparse: None,
            extensions: None,
            extras: Default::default(),
        })
    };
    let position_accessor = root.push(vec3(position_view, Some((min, max)))?);
    let normal_accessor = root.push(vec3(normal_view, None)?);
    let index_accessor = root.push(json::Accessor {
        buffer_view: Some(index_view),
        byte_offset: None,
        count: USize64::from(count),
        component_type: Valid(accessor::GenericComponentType(accessor::ComponentType::U32)),
        type_: Valid(accessor::Type::Scalar),
        min: None,
        max: None,
        normalized: false,
        name: None,
        sparse: None,
        extensions: None,
        extras: Default::default(),
    });

    Ok(mesh::Primitive {
        attributes: BTreeMap::from([
            (Valid(mesh::Semantic::Positions), position_accessor),
            (Valid(mesh::Semantic::Normals), normal_accessor),
        ]),
        extensions: None,
        extras: Default::default(),
        indices: Some(index_accessor),
        material: None,
        mode: Valid(mesh::Mode::Triangles),
        targets: None,
    })
}

/// The unit normal of a counter-clockwise triangle; a degenerate triangle (no area, drawn as
/// nothing) gets +z, since glTF wants every normal of unit length.
fn face_normal(a: Point3<f64>, b: Point3<f64>, c: Point3<f64>) -> [f32; 3] {
    let n = (b - a)
        .cross(&(c - a))
        .try_normalize(0.0)
        .filter(|n| n.iter().all(|x| x.is_finite()))
        .unwrap_or_else(Vector3::z);
    [n.x as f32, n.y as f32, n.z as f32]
}

/// Little-endian bytes of f32 triples.
fn floats(values: &[[f32; 3]]) -> impl Iterator<Item = u8> + '_ {
    values.iter().flatten().flat_map(|x| x.to_le_bytes())
}

/// Appends `bytes` to `bin` at a 4-byte aligned offset and pushes the buffer view of them.
fn push_view(
    root: &mut json::Root,
    bin: &mut Vec<u8>,
    bytes: impl Iterator<Item = u8>,
    target: buffer::Target,
) -> Result<Index<buffer::View>> {
    // Accessors of f32 and u32 must start on a multiple of 4 bytes.
    pad(bin, 0);
    let offset = bin.len();
    bin.extend(bytes);
    let length = bin.len() - offset;
    Ok(root.push(buffer::View {
        buffer: Index::new(0),
        byte_length: USize64::from(length),
        byte_offset: Some(USize64::from(offset)),
        byte_stride: None,
        target: Some(Valid(target)),
        name: None,
        extensions: None,
        extras: Default::default(),
    }))
}

/// Pads `bytes` with `fill` to a multiple of 4 bytes (glb chunks and accessors need it).
fn pad(bytes: &mut Vec<u8>, fill: u8) {
    bytes.resize(bytes.len().next_multiple_of(4), fill);
}

/// The material's name in the file.
fn role_name(role: MeshRole) -> &'static str {
    match role {
        MeshRole::HandLink => "hand",
        MeshRole::Object => "object",
        MeshRole::Contact => "contact",
    }
}

/// The role's opaque, matte, double-sided material (double-sided because an open object
/// mesh seen from inside would otherwise vanish).
fn role_material(role: MeshRole) -> json::Material {
    let [r, g, b] = role.color().map(srgb_to_linear);
    json::Material {
        double_sided: true,
        pbr_metallic_roughness: material::PbrMetallicRoughness {
            base_color_factor: material::PbrBaseColorFactor([r, g, b, 1.0]),
            metallic_factor: material::StrengthFactor(0.0),
            roughness_factor: material::StrengthFactor(ROUGHNESS),
            ..Default::default()
        },
        name: Some(role_name(role).to_owned()),
        ..Default::default()
    }
}

/// An 8-bit sRGB channel as a linear factor: glTF's colour factors are linear, so the file's
/// colours match the PNG's only once decoded.
fn srgb_to_linear(c: u8) -> f32 {
    let c = f64::from(c) / 255.0;
    let linear = if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    };
    linear as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scene_too_big_for_u32_lengths_is_refused() {
        let fits = (u64::from(u32::MAX) - 28) / BYTES_PER_TRIANGLE;
        assert_eq!(
            bin_length([fits as usize]).unwrap(),
            (fits * BYTES_PER_TRIANGLE) as usize
        );
        let err = bin_length([fits as usize, 1]).unwrap_err();
        assert_eq!(err.kind, ErrorKind::InvalidArgument);
        assert!(err.message.contains("more than a .glb holds"), "{err}");
        assert!(bin_length([usize::MAX, usize::MAX]).is_err());
    }

    #[test]
    fn srgb_decoding_matches_the_standard_curve() {
        assert_eq!(srgb_to_linear(0), 0.0);
        assert_eq!(srgb_to_linear(255), 1.0);
        // sRGB 50% grey is about 21.4% linear light.
        assert!((srgb_to_linear(128) - 0.2158605).abs() < 1e-6);
        assert!((srgb_to_linear(10) - 10.0 / 255.0 / 12.92).abs() < 1e-7);
    }
}
