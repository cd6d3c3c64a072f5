//! Reader robustness: `read_mesh_bytes` never panics, whatever the bytes, and always either
//! yields a mesh whose indices are in range and coordinates finite, or an error.

use holdfast::mesh::{MeshFormat, RawMesh, read_mesh_bytes};
use proptest::prelude::*;

const FORMATS: [MeshFormat; 3] = [MeshFormat::Obj, MeshFormat::Stl, MeshFormat::Ply];

/// Small valid files of every flavour, to mutate.
fn valid_files() -> Vec<(MeshFormat, Vec<u8>)> {
    let obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n".to_vec();
    let ascii_stl = b"solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n\
vertex 0 1 0\nendloop\nendfacet\nfacet normal 0 0 1\nouter loop\nvertex 1 0 0\nvertex 1 1 0\n\
vertex 0 1 0\nendloop\nendfacet\nendsolid t\n"
        .to_vec();
    let mut binary_stl = vec![0u8; 80];
    binary_stl.extend_from_slice(&2u32.to_le_bytes());
    for tri in [
        [0.0f32, 0., 0., 1., 0., 0., 0., 1., 0.],
        [1., 0., 0., 1., 1., 0., 0., 1., 0.],
    ] {
        binary_stl.extend(std::iter::repeat_n(0u8, 12));
        for c in tri {
            binary_stl.extend_from_slice(&c.to_le_bytes());
        }
        binary_stl.extend_from_slice(&[0, 0]);
    }
    let ascii_ply =
        b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n\
property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n\
0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n4 0 1 2 3\n"
            .to_vec();
    let mut binary_ply = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\n\
property double x\nproperty double y\nproperty double z\nelement face 1\n\
property list uchar uint vertex_indices\nend_header\n"
        .to_vec();
    for c in [0.0f64, 0., 0., 1., 0., 0., 0., 1., 0.] {
        binary_ply.extend_from_slice(&c.to_le_bytes());
    }
    binary_ply.push(3);
    for i in [0u32, 1, 2] {
        binary_ply.extend_from_slice(&i.to_le_bytes());
    }
    vec![
        (MeshFormat::Obj, obj),
        (MeshFormat::Stl, ascii_stl),
        (MeshFormat::Stl, binary_stl),
        (MeshFormat::Ply, ascii_ply),
        (MeshFormat::Ply, binary_ply),
    ]
}

fn assert_well_formed(mesh: &RawMesh) {
    let n = mesh.vertices.len() as u32;
    assert!(mesh.triangles.iter().flatten().all(|&i| i < n));
    assert!(
        mesh.vertices
            .iter()
            .all(|v| v.coords.iter().all(|c| c.is_finite()))
    );
}

#[test]
fn valid_seed_files_read() {
    for (format, bytes) in valid_files() {
        let mesh =
            read_mesh_bytes(&bytes, format).unwrap_or_else(|e| panic!("{format:?}: {}", e.message));
        assert!(!mesh.triangles.is_empty(), "{format:?}");
        assert_well_formed(&mesh);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        for format in FORMATS {
            if let Ok(mesh) = read_mesh_bytes(&bytes, format) {
                assert_well_formed(&mesh);
            }
        }
    }

    #[test]
    fn mutated_valid_files_never_panic(
        which in 0usize..5,
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>(), 0u8..3), 1..8),
    ) {
        let (format, mut bytes) = valid_files().swap_remove(which);
        for (at, byte, op) in edits {
            if bytes.is_empty() {
                break;
            }
            let i = at.index(bytes.len());
            match op {
                0 => bytes[i] = byte,
                1 => bytes.truncate(i),
                _ => bytes.insert(i, byte),
            }
        }
        if let Ok(mesh) = read_mesh_bytes(&bytes, format) {
            assert_well_formed(&mesh);
        }
    }
}
