//! `validate`: grasps from a file through a physics protocol.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use serde_json::Value;

use crate::error::{ErrorKind, Result};
use crate::grasp::formats::GraspFormat;
use crate::mesh::{MeshScale, ObjectModel};
use crate::service::commands::{GraspsInput, ValidateOptions, validate_at_object_scales};

/// Arguments of `holdfast validate`.
#[derive(Debug, clap::Args)]
pub struct ValidateArgs {
    /// Hand description (URDF or MJCF).
    #[arg(long)]
    pub hand: PathBuf,
    /// Object mesh.
    #[arg(long)]
    pub object: PathBuf,
    /// The object file's units.
    #[command(flatten)]
    pub object_units: super::ObjectUnitsArgs,
    /// The grasps: a JSON file with a `grasps` list of grasp records (e.g. `holdfast
    /// synthesize` output), or a dataset's file in `--grasps-format`. Grasps with an
    /// `object_scale` (the datasets' object scale) are validated on the object at that
    /// multiple of its units.
    #[arg(long)]
    pub grasps: PathBuf,
    /// Format of `--grasps`: holdfast, dexgraspnet or bodex (see `holdfast convert`).
    #[arg(long, value_parser = super::convert::parse_format, default_value = "holdfast")]
    pub grasps_format: GraspFormat,
    /// Protocol: a name, optionally with `/vN` [default: the current `six_axis_gravity`].
    #[arg(long, long_help = super::protocol_help())]
    pub protocol: Option<String>,
    /// Coulomb friction of hand and object (dimensionless) [default: 0.6, or the `--params`
    /// file's `friction`].
    #[arg(long, allow_negative_numbers = true)]
    pub mu: Option<f64>,
    /// Object mass (kg) [default: 0.1, or the `--params` file's `object_mass_kg`].
    #[arg(long, allow_negative_numbers = true)]
    pub mass: Option<f64>,
    /// JSON file with any protocol parameters (the service's `protocol_params`; missing fields
    /// take the defaults of `--protocol`'s version, which also sets the protocol kind; `--mu`,
    /// `--mass` override).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Cut the hand out of a larger description at this link.
    #[arg(long)]
    pub root_link: Option<String>,
    /// Write the result here instead of stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// How to print the result: `json` (the document) or `table` (a readable summary; the
    /// JSON still goes to `--out` when given).
    #[arg(long, value_enum, default_value_t = super::table::OutputFormat::Json)]
    pub format: super::table::OutputFormat,
}

/// Runs the protocol on every grasp of the file; the output lists results in input order.
pub fn validate(args: &ValidateArgs) -> Result<Value> {
    let fields: Option<serde_json::Map<String, Value>> = args
        .params
        .as_deref()
        .map(|path| super::read_json(path, "protocol parameters"))
        .transpose()?;
    let protocol = ValidateOptions {
        protocol: args.protocol.clone(),
        mu: args.mu,
        mass: args.mass,
    }
    .apply(fields.as_ref())
    .map_err(|e| match &args.params {
        // only the file's fields fail to parse; a bad --protocol, --mu or --mass is not the
        // file's fault
        Some(path) if e.kind == ErrorKind::Parse => e.in_file(path),
        _ => e,
    })?;
    let hand = super::load_hand_to_simulate(&args.hand, args.root_link.as_deref())?;
    let converted = super::convert::read_grasps(&hand, args.grasps_format, &args.grasps)?;
    let units = args.object_units.scale()?.metres_per_unit();
    let object_at = |scale: f64| {
        let mesh_scale = MeshScale::new(Some(units * scale), None)?;
        ObjectModel::load_scaled(&args.object, mesh_scale).map(Arc::new)
    };
    let cancel = AtomicBool::new(false);
    let bars = super::progress::PhaseProgress::on_stderr();
    let progress = |done: usize, total: usize| bars.update("validate", done, total);
    let validated = validate_at_object_scales(
        &hand,
        &object_at,
        &GraspsInput {
            grasps: &converted.grasps,
            format: args.grasps_format,
            warnings: &converted.warnings,
        },
        &protocol,
        &progress,
        &cancel,
    )
    // the object's own errors name the mesh file already
    .map_err(|e| e.in_file(&args.grasps))?;
    Ok(validated.document)
}
