//! holdfast: grasp synthesis for any hand on any object, verified in physics.
//!
//! Layers (data flows one way): [`mesh`] and [`hand`] load and query geometry;
//! later layers (quality, synth, sim, service) build on them. Lower layers never
//! import higher ones. Units are SI throughout (m, kg, s, rad, N).

pub mod cli;
pub mod error;
pub mod grasp;
pub mod hand;
pub mod jobs;
pub mod math;
pub mod mesh;
pub mod quality;
pub mod render;
pub mod service;
pub mod sim;
pub mod store;
pub mod synth;

pub use error::{ErrorKind, HoldfastError, Result};
