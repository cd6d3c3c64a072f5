//! `synthesize`: grasps of a hand on an object.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use serde_json::{Value, json};

use crate::error::Result;
use crate::hand::{HandLoadOptions, HandModel};
use crate::mesh::ObjectModel;
use crate::synth::{SynthParams, synthesize as run_synthesis};

/// Arguments of `holdfast synthesize`.
pub struct SynthesizeArgs {
    /// Hand description.
    pub hand: PathBuf,
    /// Object mesh.
    pub object: PathBuf,
    /// Number of grasps.
    pub count: usize,
    /// Random seed.
    pub seed: u64,
    /// Contacts per grasp.
    pub contacts: usize,
    /// Sampler steps per chain, if not the default.
    pub steps: Option<usize>,
    /// Links allowed to carry contacts.
    pub contact_links: Option<Vec<String>>,
    /// Optional root link of the hand.
    pub root_link: Option<String>,
}

/// Runs synthesis; the document holds the hand and object files, the seed, the grasps (with
/// their energy terms, contacts and filter verdicts), per-grasp metrics, warnings and stats.
pub fn synthesize(args: &SynthesizeArgs) -> Result<Value> {
    let hand = HandModel::load(
        &args.hand,
        &HandLoadOptions {
            root_link: args.root_link.clone(),
            ..HandLoadOptions::default()
        },
    )?;
    let object = ObjectModel::load(&args.object)?;
    let mut params = SynthParams {
        count: args.count,
        seed: args.seed,
        contacts: args.contacts,
        contact_links: args.contact_links.clone(),
        ..SynthParams::default()
    };
    if let Some(steps) = args.steps {
        params.sampler.steps = steps;
    }
    let show_progress = std::io::stderr().is_terminal();
    let progress = |done: usize, total: usize| {
        if show_progress {
            let mut err = std::io::stderr().lock();
            let _ = write!(err, "\rsynthesize: {done}/{total} chains");
            if done == total {
                let _ = writeln!(err);
            }
        }
    };
    let cancel = AtomicBool::new(false);
    let output = run_synthesis(&hand, &object, &params, &progress, &cancel)?;
    Ok(json!({
        "hand": args.hand,
        "object": args.object,
        "seed": args.seed,
        "grasps": output.grasps,
        "metrics": output.metrics,
        "warnings": output.warnings,
        "stats": output.stats,
    }))
}
