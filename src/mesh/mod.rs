//! Objects: mesh loading (OBJ, STL, PLY), checks and safe repairs, the object model
//! (signed distance, closest point, normals), surface sampling, mass properties and
//! convex decomposition.

pub mod check;
pub mod load;
pub mod model;
pub mod primitives;
mod seed_grid;
pub mod units;

pub use check::{BoundingBox, CheckedMesh, MeshReport, check_and_repair, check_and_repair_scaled};
pub use load::{MeshFormat, RawMesh, read_mesh_bytes, read_mesh_file};
pub use model::{
    ConvexPart, MassProperties, MassSpec, ObjectModel, SurfaceQuery, SurfaceSample,
    simulation_vhacd_parameters,
};
pub use primitives::write_object_fixtures;
pub use units::{MeshScale, MeshUnits};
