//! `validate`: grasps from a file through a physics protocol.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use serde_json::Value;

use crate::error::{ErrorKind, Result};
use crate::jobs::{GraspsInput, ValidateOptions, validate_at_object_scales};

/// Arguments of `holdfast validate`.
#[derive(Debug, clap::Args)]
pub struct ValidateArgs {
    /// The hand, the object and the grasps.
    #[command(flatten)]
    pub input: super::GraspsOnObjectArgs,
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
    let input = &args.input;
    let hand = input.load_hand()?;
    let converted = super::convert::read_grasps(&hand, input.grasps_format, &input.grasps)?;
    let object_at = |scale: f64| input.object_at(scale).map(Arc::new);
    let cancel = AtomicBool::new(false);
    let bars = super::progress::PhaseProgress::on_stderr();
    let progress = |done: usize, total: usize| bars.update("validate", done, total);
    let validated = validate_at_object_scales(
        &hand,
        &object_at,
        &GraspsInput {
            grasps: &converted.grasps,
            format: input.grasps_format,
            warnings: &converted.warnings,
        },
        &protocol,
        &progress,
        &cancel,
    )
    // the object's own errors name the mesh file already
    .map_err(|e| e.in_file(&input.grasps))?;
    Ok(validated.document)
}
