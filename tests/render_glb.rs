//! The `.glb` of a hand-built scene, read back with the `gltf` crate: structure (one root
//! `grasp` turning z up into y up, one named child per mesh), geometry (every triangle's
//! corners where the scene has them, flat unit normals along the winding), linear role
//! colours, the binary layout, and the errors for broken meshes.

use gltf::mesh::Mode;
use holdfast::ErrorKind;
use holdfast::render::glb::scene_glb;
use holdfast::render::{ContactArrow, MeshRole, Scene, SceneMesh};
use nalgebra::{Isometry3, Matrix4, Point3, Translation3, UnitQuaternion, Vector3};

/// A box of half extents `half` centred on its frame's origin, triangles counter-clockwise
/// seen from outside.
fn cuboid(half: Vector3<f64>) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
    // Vertex i has bit a of i set where its coordinate a is +half[a].
    let vertices: Vec<Point3<f64>> = (0..8)
        .map(|i| {
            Point3::from(Vector3::from_fn(|a, _| {
                if i >> a & 1 == 1 { half[a] } else { -half[a] }
            }))
        })
        .collect();
    let mut triangles = Vec::new();
    for a in 0..3 {
        let (u, v) = ((a + 1) % 3, (a + 2) % 3);
        for side in 0..2u32 {
            // The face's corners in a cycle around it.
            let quad = [(0, 0), (1, 0), (1, 1), (0, 1)]
                .map(|(bu, bv): (u32, u32)| side << a | bu << u | bv << v);
            for mut t in [[quad[0], quad[1], quad[2]], [quad[0], quad[2], quad[3]]] {
                let [p, q, r] = t.map(|i| vertices[i as usize]);
                let outward = ((q - p).cross(&(r - p))).dot(&(p.coords + q.coords + r.coords));
                if outward < 0.0 {
                    t.swap(1, 2);
                }
                triangles.push(t);
            }
        }
    }
    (vertices, triangles)
}

fn mesh(name: &str, role: MeshRole, pose: Isometry3<f64>, half: Vector3<f64>) -> SceneMesh {
    let (vertices, triangles) = cuboid(half);
    SceneMesh {
        name: name.to_owned(),
        role,
        pose,
        vertices,
        triangles,
    }
}

/// A 10 cm cube at the origin, two posed finger boxes and one contact (a tetrahedron).
fn scene() -> Scene {
    let link_a = Isometry3::from_parts(
        Translation3::new(0.08, 0.01, 0.02),
        UnitQuaternion::from_euler_angles(0.3, -0.7, 1.1),
    );
    let link_b = Isometry3::from_parts(
        Translation3::new(-0.07, -0.03, 0.06),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 2.0)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -0.4),
    );
    let contact_pose = Isometry3::from_parts(
        Translation3::new(0.05, 0.0, 0.01),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.5),
    );
    let contact = SceneMesh {
        name: "contact_0_link_a".to_owned(),
        role: MeshRole::Contact,
        pose: contact_pose,
        vertices: vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.01, 0.0, 0.0),
            Point3::new(0.0, 0.01, 0.0),
            Point3::new(0.0, 0.0, 0.01),
        ],
        triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    };
    Scene {
        meshes: vec![
            mesh(
                "link_a",
                MeshRole::HandLink,
                link_a,
                Vector3::new(0.01, 0.02, 0.03),
            ),
            mesh(
                "link_b",
                MeshRole::HandLink,
                link_b,
                Vector3::new(0.015, 0.01, 0.025),
            ),
            mesh(
                "object",
                MeshRole::Object,
                Isometry3::identity(),
                Vector3::new(0.05, 0.05, 0.05),
            ),
            contact,
        ],
        contacts: vec![ContactArrow {
            link: "link_a".to_owned(),
            point: Point3::new(0.05, 0.0, 0.01),
            direction: -Vector3::x(),
            force_n: Some(1.5),
        }],
        approach: -Vector3::x(),
        object_center: Point3::origin(),
        object_length: 0.1,
    }
}

/// The node's transform as a matrix.
fn matrix(node: &gltf::Node) -> Matrix4<f64> {
    let m = node.transform().matrix(); // column-major
    Matrix4::from_fn(|r, c| f64::from(m[c][r]))
}

fn root_node(document: &gltf::Document) -> gltf::Node<'_> {
    let scene = document.default_scene().expect("a default scene");
    let roots: Vec<_> = scene.nodes().collect();
    assert_eq!(roots.len(), 1, "one root node");
    roots.into_iter().next().unwrap()
}

/// The node named `name` below the root.
fn child<'a>(document: &'a gltf::Document, name: &str) -> gltf::Node<'a> {
    root_node(document)
        .children()
        .find(|n| n.name() == Some(name))
        .unwrap_or_else(|| panic!("no node {name}"))
}

/// A triangle's three corners, or their three normals.
type Corners = [Point3<f64>; 3];
type CornerNormals = [Vector3<f64>; 3];

/// The document and its buffers, as a viewer loads a `.glb`: parsed and validated, each
/// buffer the file's BIN chunk, at least as long as the document says (what `gltf`'s
/// `import` checks, without the image codecs its `import` feature builds).
fn import(glb: &[u8]) -> (gltf::Document, Vec<Vec<u8>>) {
    let gltf = gltf::Gltf::from_slice(glb).expect("parses and validates");
    let blob = gltf.blob.clone();
    let document = gltf.document;
    let buffers: Vec<Vec<u8>> = document
        .buffers()
        .map(|buffer| {
            assert!(
                matches!(buffer.source(), gltf::buffer::Source::Bin),
                "buffer {} is not the BIN chunk",
                buffer.index()
            );
            let data = blob.clone().expect("a BIN chunk");
            assert!(
                data.len() >= buffer.length(),
                "BIN chunk shorter than its buffer"
            );
            data
        })
        .collect();
    (document, buffers)
}

/// The corners of each triangle of the node's mesh (node-local), and each corner's normal.
fn triangles(node: &gltf::Node, buffers: &[Vec<u8>]) -> (Vec<Corners>, Vec<CornerNormals>) {
    let mesh = node.mesh().expect("a mesh");
    let primitives: Vec<_> = mesh.primitives().collect();
    assert_eq!(primitives.len(), 1);
    let primitive = &primitives[0];
    assert_eq!(primitive.mode(), Mode::Triangles);
    let reader = primitive.reader(|b| Some(&buffers[b.index()][..]));
    let positions: Vec<[f32; 3]> = reader.read_positions().expect("positions").collect();
    let normals: Vec<[f32; 3]> = reader.read_normals().expect("normals").collect();
    assert_eq!(positions.len(), normals.len());
    let indices: Vec<u32> = reader.read_indices().expect("indices").into_u32().collect();
    assert_eq!(indices.len() % 3, 0);
    let point = |i: u32| Point3::from(positions[i as usize].map(f64::from));
    let normal = |i: u32| Vector3::from(normals[i as usize].map(f64::from));
    let corners = indices
        .chunks(3)
        .map(|t| [point(t[0]), point(t[1]), point(t[2])])
        .collect();
    let corner_normals = indices
        .chunks(3)
        .map(|t| [normal(t[0]), normal(t[1]), normal(t[2])])
        .collect();
    (corners, corner_normals)
}

fn linear(c: u8) -> f64 {
    let c = f64::from(c) / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

#[test]
fn the_file_parses_and_has_one_named_child_per_mesh_in_order() {
    let scene = scene();
    let glb = scene_glb(&scene).unwrap();
    gltf::Gltf::from_slice(&glb).expect("parses and validates");
    let (document, buffers) = import(&glb);
    assert_eq!(buffers.len(), 1);
    assert_eq!(document.scenes().count(), 1);
    let root = root_node(&document);
    assert_eq!(root.name(), Some("grasp"));
    assert!(root.mesh().is_none());
    let children: Vec<_> = root.children().collect();
    let names: Vec<_> = children.iter().map(|n| n.name()).collect();
    let expected: Vec<_> = scene.meshes.iter().map(|m| Some(m.name.as_str())).collect();
    assert_eq!(names, expected);
    for node in &children {
        assert_eq!(node.mesh().unwrap().name(), node.name());
        assert!(node.children().next().is_none());
    }
    // Nothing else: the root and its children are all the nodes.
    assert_eq!(document.nodes().count(), scene.meshes.len() + 1);
    let asset = &document.as_json().asset;
    assert_eq!(asset.version, "2.0");
    assert_eq!(asset.generator.as_deref(), Some("holdfast"));
}

#[test]
fn positions_are_the_scene_vertices_and_normals_follow_the_winding() {
    let scene = scene();
    let glb = scene_glb(&scene).unwrap();
    let (document, buffers) = import(&glb);
    for mesh in &scene.meshes {
        let node = child(&document, &mesh.name);
        let transform = matrix(&node);
        let (corners, normals) = triangles(&node, &buffers);
        let world: Vec<Point3<f64>> = mesh.world_vertices().collect();
        assert_eq!(corners.len(), mesh.triangles.len(), "{}", mesh.name);
        for (k, (read, triangle)) in corners.iter().zip(&mesh.triangles).enumerate() {
            for (corner, &i) in read.iter().zip(triangle) {
                let placed = transform.transform_point(corner);
                let error = (placed - world[i as usize]).norm();
                assert!(error < 1e-6, "{} triangle {k}: off by {error} m", mesh.name);
            }
        }
        for (k, (read, normal)) in corners.iter().zip(&normals).enumerate() {
            let face = (read[1] - read[0]).cross(&(read[2] - read[0])).normalize();
            for n in normal {
                assert!((n.norm() - 1.0).abs() < 1e-5, "{} triangle {k}", mesh.name);
                assert!(
                    n.dot(&face) > 0.9999,
                    "{} triangle {k}: {n} vs {face}",
                    mesh.name
                );
            }
        }
        // The accessor's bounds are those of the positions.
        let bounds = node
            .mesh()
            .unwrap()
            .primitives()
            .next()
            .unwrap()
            .bounding_box();
        for k in 0..3 {
            let lo = corners
                .iter()
                .flatten()
                .map(|p| p[k])
                .fold(f64::MAX, f64::min);
            let hi = corners
                .iter()
                .flatten()
                .map(|p| p[k])
                .fold(f64::MIN, f64::max);
            assert_eq!(f64::from(bounds.min[k]), lo, "{}", mesh.name);
            assert_eq!(f64::from(bounds.max[k]), hi, "{}", mesh.name);
        }
    }
}

#[test]
fn materials_are_the_linearised_role_colours() {
    let scene = scene();
    let glb = scene_glb(&scene).unwrap();
    let (document, _) = import(&glb);
    // One per role present.
    assert_eq!(document.materials().count(), 3);
    for mesh in &scene.meshes {
        let node = child(&document, &mesh.name);
        let material = node.mesh().unwrap().primitives().next().unwrap().material();
        let expected_name = match mesh.role {
            MeshRole::HandLink => "hand",
            MeshRole::Object => "object",
            MeshRole::Contact => "contact",
        };
        assert_eq!(material.name(), Some(expected_name), "{}", mesh.name);
        assert!(material.double_sided());
        let pbr = material.pbr_metallic_roughness();
        let factor = pbr.base_color_factor();
        let [r, g, b] = mesh.role.color().map(linear);
        for (got, want) in factor.iter().zip([r, g, b, 1.0]) {
            assert!(
                (f64::from(*got) - want).abs() < 1e-6,
                "{}: {factor:?}",
                mesh.name
            );
        }
        assert_eq!(pbr.metallic_factor(), 0.0);
        assert!((pbr.roughness_factor() - 0.8).abs() < 1e-6);
    }
    // Linear, not sRGB: the object's orange green channel (150) is 0.305, not 0.588.
    let object = child(&document, "object");
    let factor = object
        .mesh()
        .unwrap()
        .primitives()
        .next()
        .unwrap()
        .material();
    let green = factor.pbr_metallic_roughness().base_color_factor()[1];
    assert!((green - 0.3049873).abs() < 1e-5, "{green}");
}

#[test]
fn the_root_turns_z_up_into_y_up() {
    let scene = scene();
    let glb = scene_glb(&scene).unwrap();
    let (document, buffers) = import(&glb);
    let root = matrix(&root_node(&document));
    for mesh in &scene.meshes {
        let node = child(&document, &mesh.name);
        let full = root * matrix(&node);
        let (corners, _) = triangles(&node, &buffers);
        let world: Vec<Point3<f64>> = mesh.world_vertices().collect();
        for (read, triangle) in corners.iter().zip(&mesh.triangles) {
            for (corner, &i) in read.iter().zip(triangle) {
                let shown = full.transform_point(corner);
                let ours = world[i as usize];
                // glTF (x, y, z) = ours (x, z, -y).
                let expected = Point3::new(ours.x, ours.z, -ours.y);
                assert!(
                    (shown - expected).norm() < 1e-6,
                    "{}: {shown} vs {expected}",
                    mesh.name
                );
            }
        }
    }
    // The object's top (highest z) is the highest y on screen.
    let object = scene.meshes.iter().find(|m| m.name == "object").unwrap();
    let node = child(&document, "object");
    let full = root * matrix(&node);
    let (corners, _) = triangles(&node, &buffers);
    let corners: Vec<Point3<f64>> = corners.into_iter().flatten().collect();
    let top_z = object
        .world_vertices()
        .map(|v| v.z)
        .fold(f64::MIN, f64::max);
    let top = corners
        .iter()
        .find(|c| (c.z - top_z).abs() < 1e-9)
        .expect("a corner at the object's top");
    let top_y = full.transform_point(top).y;
    for c in &corners {
        assert!(full.transform_point(c).y <= top_y + 1e-9);
    }
    assert!((top_y - top_z).abs() < 1e-6);
}

#[test]
fn the_header_length_is_the_file_length_and_chunks_are_aligned() {
    let glb = scene_glb(&scene()).unwrap();
    let word = |at: usize| u32::from_le_bytes(glb[at..at + 4].try_into().unwrap()) as usize;
    assert_eq!(&glb[0..4], b"glTF");
    assert_eq!(word(4), 2);
    assert_eq!(word(8), glb.len());
    let json_len = word(12);
    assert_eq!(&glb[16..20], b"JSON");
    assert_eq!(json_len % 4, 0);
    let json_bytes = &glb[20..20 + json_len];
    let text = std::str::from_utf8(json_bytes).unwrap();
    let document: serde_json::Value = serde_json::from_str(text.trim_end_matches(' ')).unwrap();
    let bin_at = 20 + json_len;
    let bin_len = word(bin_at);
    assert_eq!(&glb[bin_at + 4..bin_at + 8], b"BIN\0");
    assert_eq!(bin_len % 4, 0);
    assert_eq!(
        bin_at + 8 + bin_len,
        glb.len(),
        "the BIN chunk ends the file"
    );
    let buffer_len = document["buffers"][0]["byteLength"].as_u64().unwrap() as usize;
    assert!(buffer_len <= bin_len && bin_len - buffer_len < 4);
    for view in document["bufferViews"].as_array().unwrap() {
        let offset = view["byteOffset"].as_u64().unwrap_or(0);
        assert_eq!(offset % 4, 0, "{view}");
        let end = offset + view["byteLength"].as_u64().unwrap();
        assert!(end as usize <= buffer_len, "{view}");
        let target = view["target"].as_u64().unwrap();
        assert!(target == 34962 || target == 34963, "{view}");
    }
    for mesh in document["meshes"].as_array().unwrap() {
        let primitive = &mesh["primitives"][0];
        let indices = &document["accessors"][primitive["indices"].as_u64().unwrap() as usize];
        assert_eq!(indices["componentType"], 5125);
        assert_eq!(indices["type"], "SCALAR");
        let view = &document["bufferViews"][indices["bufferView"].as_u64().unwrap() as usize];
        assert_eq!(view["target"], 34963);
        for attribute in ["POSITION", "NORMAL"] {
            let accessor = &document["accessors"]
                [primitive["attributes"][attribute].as_u64().unwrap() as usize];
            assert_eq!(accessor["componentType"], 5126);
            assert_eq!(accessor["type"], "VEC3");
            let view = &document["bufferViews"][accessor["bufferView"].as_u64().unwrap() as usize];
            assert_eq!(view["target"], 34962);
        }
        let position =
            &document["accessors"][primitive["attributes"]["POSITION"].as_u64().unwrap() as usize];
        assert!(position["min"].is_array() && position["max"].is_array());
    }
}

#[test]
fn meshes_without_triangles_are_left_out() {
    let mut scene = scene();
    scene.meshes.insert(
        1,
        SceneMesh {
            name: "empty_link".to_owned(),
            role: MeshRole::HandLink,
            pose: Isometry3::identity(),
            vertices: vec![Point3::origin()],
            triangles: Vec::new(),
        },
    );
    let glb = scene_glb(&scene).unwrap();
    let (document, _) = import(&glb);
    let names: Vec<_> = root_node(&document)
        .children()
        .map(|n| n.name().unwrap().to_owned())
        .collect();
    assert_eq!(names, ["link_a", "link_b", "object", "contact_0_link_a"]);

    // A scene with nothing to draw is still a valid file (no buffer, no BIN chunk).
    scene.meshes.retain(|m| m.triangles.is_empty());
    let glb = scene_glb(&scene).unwrap();
    let (document, buffers) = import(&glb);
    assert!(buffers.is_empty());
    assert_eq!(root_node(&document).name(), Some("grasp"));
    assert_eq!(root_node(&document).children().count(), 0);
    assert_eq!(
        u32::from_le_bytes(glb[8..12].try_into().unwrap()) as usize,
        glb.len()
    );
}

#[test]
fn a_nan_vertex_is_an_error_naming_its_mesh() {
    let mut scene = scene();
    scene.meshes[1].vertices[3].y = f64::NAN;
    let err = scene_glb(&scene).unwrap_err();
    assert_eq!(err.kind, ErrorKind::InvalidArgument);
    assert!(err.message.contains("link_b"), "{err}");
    assert!(err.message.contains("vertex 3"), "{err}");

    // So is a vertex beyond f32's range, which the file would store as infinite.
    let mut scene = self::scene();
    scene.meshes[2].vertices[0].x = 1e300;
    let err = scene_glb(&scene).unwrap_err();
    assert!(err.message.contains("object"), "{err}");

    let mut scene = self::scene();
    scene.meshes[0].pose.translation.vector.z = f64::INFINITY;
    let err = scene_glb(&scene).unwrap_err();
    assert_eq!(err.kind, ErrorKind::InvalidArgument);
    assert!(err.message.contains("link_a"), "{err}");
}

#[test]
fn an_out_of_range_index_is_an_error_naming_its_mesh() {
    let mut scene = scene();
    let last = scene.meshes.len() - 1;
    scene.meshes[last].triangles[2][1] = 4;
    let err = scene_glb(&scene).unwrap_err();
    assert_eq!(err.kind, ErrorKind::InvalidArgument);
    assert!(err.message.contains("contact_0_link_a"), "{err}");
    assert!(err.message.contains("triangle 2"), "{err}");
}
