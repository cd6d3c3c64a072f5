//! `validate`: grasps from a file through a physics protocol.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use serde_json::Value;

use crate::error::{HoldfastError, Result};
use crate::grasp::parse_grasps;
use crate::hand::{HandLoadOptions, HandModel};
use crate::mesh::ObjectModel;
use crate::sim::{ProtocolKind, ProtocolParams, validate_grasps};

/// Arguments of `holdfast validate`.
pub struct ValidateArgs {
    /// Hand description.
    pub hand: PathBuf,
    /// Object mesh.
    pub object: PathBuf,
    /// File with a `grasps` list.
    pub grasps: PathBuf,
    /// Protocol name (`six_axis_gravity/v1`, `drop/v1`).
    pub protocol: String,
    /// Coulomb friction (dimensionless).
    pub mu: f64,
    /// Object mass (kg).
    pub mass: f64,
    /// Optional root link of the hand.
    pub root_link: Option<String>,
}

/// Runs the protocol on every grasp of the file; the output lists results in input order.
pub fn validate(args: &ValidateArgs) -> Result<Value> {
    let mut protocol = ProtocolParams::for_protocol(ProtocolKind::parse(&args.protocol)?);
    protocol.friction = args.mu;
    protocol.object_mass_kg = args.mass;
    protocol.validate()?;
    let hand = HandModel::load(
        &args.hand,
        &HandLoadOptions {
            root_link: args.root_link.clone(),
            ..HandLoadOptions::default()
        },
    )?;
    let object = ObjectModel::load(&args.object)?;
    let text =
        std::fs::read_to_string(&args.grasps).map_err(|e| HoldfastError::io(&args.grasps, &e))?;
    let grasps = parse_grasps(&text).map_err(|e| e.in_file(&args.grasps))?;
    let cancel = AtomicBool::new(false);
    let output = validate_grasps(&hand, &object, &grasps, &protocol, &|_, _| {}, &cancel)
        .map_err(|e| e.in_file(&args.grasps))?;
    Ok(serde_json::to_value(output).expect("results serialise"))
}
