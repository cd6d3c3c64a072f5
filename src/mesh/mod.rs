//! Objects: mesh loading (OBJ, STL, PLY), checks and safe repairs, the object model
//! (signed distance, closest point, normals), surface sampling, mass properties and
//! convex decomposition.

pub mod check;
pub mod load;

pub use check::{BoundingBox, CheckedMesh, MeshReport, check_and_repair};
pub use load::{MeshFormat, RawMesh, read_mesh_bytes, read_mesh_file};
