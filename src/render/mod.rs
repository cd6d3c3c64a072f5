//! Pictures of grasps: the posed hand's collision shapes, the object and the contacts as one
//! [`Scene`] of triangle meshes, drawn as a PNG by a small software rasterizer (no GPU, no
//! display) and written as binary glTF for Blender and web viewers.

pub mod glb;
pub mod raster;
pub mod scene;

pub use scene::{ContactArrow, Measured, MeshRole, Scene, SceneMesh};
