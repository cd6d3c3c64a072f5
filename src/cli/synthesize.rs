//! `synthesize`: grasps of a hand on an object.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use serde_json::Value;

use crate::error::Result;
use crate::mesh::ObjectModel;
use crate::service::commands::{SynthOptions, run_synthesis};
use crate::synth::SynthParams;

/// Arguments of `holdfast synthesize`.
#[derive(Debug, clap::Args)]
pub struct SynthesizeArgs {
    /// Hand description (URDF or MJCF).
    #[arg(long)]
    pub hand: PathBuf,
    /// Object mesh.
    #[arg(long)]
    pub object: PathBuf,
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
    /// Cut the hand out of a larger description at this link.
    #[arg(long)]
    pub root_link: Option<String>,
    /// Write the result here instead of stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Runs synthesis; the document holds the hand and object files, the seed, the grasps (with
/// their energy terms, contacts and filter verdicts), per-grasp metrics, warnings and stats.
pub fn synthesize(args: &SynthesizeArgs) -> Result<Value> {
    let hand = super::load_hand(&args.hand, args.root_link.as_deref())?;
    let object = ObjectModel::load(&args.object)?;
    let params = SynthOptions {
        count: Some(args.count),
        seed: Some(args.seed),
        contacts: Some(args.contacts),
        steps: args.steps,
        contact_links: args.contact_links.clone(),
    }
    .apply(SynthParams::default());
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
    let (doc, _) = run_synthesis(
        &args.hand.to_string_lossy(),
        &args.object.to_string_lossy(),
        &hand,
        &object,
        &params,
        &progress,
        &cancel,
    )?;
    Ok(doc)
}
