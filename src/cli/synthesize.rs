//! `synthesize`: grasps of a hand on an object.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use serde_json::Value;

use crate::error::Result;
use crate::jobs::{
    HeldTarget, SynthOptions, Target, ValidateOptions, run_synthesis, synthesize_and_validate,
    synthesize_until_held,
};

/// Arguments of `holdfast synthesize`.
#[derive(Debug, clap::Args)]
pub struct SynthesizeArgs {
    /// Hand description (URDF or MJCF).
    #[arg(long)]
    pub hand: PathBuf,
    /// Object mesh.
    #[arg(long)]
    pub object: PathBuf,
    /// The object file's units.
    #[command(flatten)]
    pub object_units: super::ObjectUnitsArgs,
    /// Number of grasps (one sampler chain each).
    #[arg(long, default_value_t = 64)]
    pub count: usize,
    /// Random seed: same seed, same grasps, for any thread count.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Contact points per grasp.
    #[arg(long, default_value_t = 4)]
    pub contacts: usize,
    /// Sampler steps per chain (default: the sampler's).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Only these links may carry contacts (comma-separated), e.g. for a pinch.
    #[arg(long, value_delimiter = ',')]
    pub contact_links: Option<Vec<String>>,
    /// JSON file with any synthesis settings (the service's `synth_params`: sampler, margin
    /// refinement, energy, initialisation, filter, squeeze; missing fields take their defaults;
    /// `--count`, `--seed`, `--contacts`, `--steps` and `--contact-links` override it).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// How to read the hand's description.
    #[command(flatten)]
    pub reading: super::HandReadingArgs,
    /// Write the result here instead of stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// How to print the result: `json` (the document) or `table` (a readable summary; the
    /// JSON still goes to `--out` when given).
    #[arg(long, value_enum, default_value_t = super::table::OutputFormat::Json)]
    pub format: super::table::OutputFormat,
    /// Also validate the grasps that pass the filter (the service's `synthesize_and_validate`).
    #[arg(long)]
    pub validate: bool,
    /// With `--validate`: `grasps` synthesizes `--count` grasps; `held` keeps synthesizing and
    /// validating in rounds until `--count` grasps have held or `--max-attempts` were tried.
    #[arg(long, value_enum, default_value_t = Target::Grasps, requires = "validate")]
    pub target: Target,
    /// With `--target held`: most grasps synthesized over all rounds [default: 10 × count].
    #[arg(long, requires = "validate")]
    pub max_attempts: Option<usize>,
    /// With `--validate`: the validation protocol (as `holdfast validate --protocol`).
    #[arg(long, requires = "validate")]
    pub protocol: Option<String>,
}

/// Runs synthesis; the document holds the hand and object files, the seed, the grasps (with
/// their energy terms, contacts and filter verdicts), per-grasp metrics, warnings and stats.
pub fn synthesize(args: &SynthesizeArgs) -> Result<Value> {
    let hand = super::load_hand(&args.hand, &args.reading)?;
    let object = args.object_units.load(&args.object)?;
    let params = SynthOptions {
        count: Some(args.count),
        seed: Some(args.seed),
        contacts: Some(args.contacts),
        steps: args.steps,
        contact_links: args.contact_links.clone(),
    }
    .apply(super::synth_params_file(args.params.as_deref())?);
    let bars = super::progress::PhaseProgress::on_stderr();
    let progress = |done: usize, total: usize| bars.update("synthesize", done, total);
    let cancel = AtomicBool::new(false);
    let (hand_label, object_label) = (args.hand.to_string_lossy(), args.object.to_string_lossy());
    if !args.validate {
        let doc = run_synthesis(
            &hand_label,
            &object_label,
            &hand,
            &object,
            &params,
            &progress,
            &cancel,
        )?;
        return Ok(doc);
    }
    let protocol = ValidateOptions {
        protocol: args.protocol.clone(),
        ..ValidateOptions::default()
    }
    .apply(None)?;
    let phase_progress = |phase: &str, done: usize, total: usize| bars.update(phase, done, total);
    match args.target {
        Target::Grasps => synthesize_and_validate(
            &hand_label,
            &object_label,
            &hand,
            &object,
            &params,
            &protocol,
            &phase_progress,
            &cancel,
        ),
        Target::Held => {
            let target = HeldTarget::new(args.count, args.max_attempts, usize::MAX);
            let mut doc = synthesize_until_held(
                &hand,
                &object,
                &params,
                &protocol,
                target,
                &phase_progress,
                &cancel,
            )?;
            doc["hand"] = Value::from(hand_label.as_ref());
            doc["object"] = Value::from(object_label.as_ref());
            Ok(doc)
        }
    }
}
