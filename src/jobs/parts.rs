//! A synthesizing job's work in parts: a range of its chains, synthesized and (for
//! `synthesize_and_validate`) the grasps of it that passed the filter validated, so that
//! many workers can share one job. Chains are deterministic per (seed, chain) and a grasp's
//! validation depends on that grasp alone, so a part computed twice gives the same bytes, and
//! the document assembled from the parts in chain order is byte for byte the one a single
//! part of all the chains gives ([`assemble_synthesis`]).

use std::ops::Range;
use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::grasp::GraspRecord;
use crate::hand::HandModel;
use crate::mesh::ObjectModel;
use crate::sim::{
    GraspResult, ProtocolParams, ValidationOutput, summarize, validate_grasps,
    while_preparing_object,
};
use crate::synth::{ChainSetup, GraspMetrics, SynthParams};

use super::{ContactSet, VALIDATED_GRASPS, cancelled, squeeze_written_for, validation_document};

/// Chains per part when a job is split for several workers: about a second of Allegro
/// synthesis and validation per chain on one core, so a part is a few seconds of a worker's
/// cores, short enough that a lost lease costs little and long enough that claiming it
/// (about a millisecond) is noise.
pub const CHAINS_PER_PART: usize = 8;

/// Grasps per part of a validate job: a part of chains validates about 6 of its 8, so this
/// is about twice a synthesizing part's validation.
pub const GRASPS_PER_PART: usize = 16;

/// The chains (or grasps) of part `index` of a job of `count` split into parts of `per_part`.
pub fn part_range(count: usize, per_part: usize, index: usize) -> Range<usize> {
    let start = (index * per_part).min(count);
    start..(start + per_part).min(count)
}

/// How many parts of `per_part` chains a job of `count` chains has.
pub fn part_count(count: usize, per_part: usize) -> usize {
    count.div_ceil(per_part.max(1))
}

/// One part of a synthesizing job: its chains' grasps and metrics, and with validation the
/// results of those that passed the filter.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SynthesisPart {
    /// First chain of the part (index into the job's grasps).
    pub first_chain: usize,
    /// One grasp per chain of the part, in chain order.
    pub grasps: Vec<GraspRecord>,
    /// Their metrics.
    pub metrics: Vec<GraspMetrics>,
    /// The synthesis warnings (the same for every part of a job: they describe the hand and
    /// object).
    pub warnings: Vec<String>,
    /// With validation: the job's index of each grasp validated (those that passed the
    /// filter), and its result.
    pub validated: Vec<(usize, GraspResult)>,
}

/// The parameters a part's chains are synthesized with: `synth`, its squeeze written for
/// the drive of `protocol` when the part validates ([`squeeze_written_for`]).
pub fn part_params(synth: &SynthParams, protocol: Option<&ProtocolParams>) -> SynthParams {
    match protocol {
        Some(protocol) => squeeze_written_for(synth, protocol),
        None => synth.clone(),
    }
}

/// Synthesizes `chains` of the job `synth` and, with a `protocol`, validates those of them
/// that passed the filter (their squeeze written for the protocol's drive). Progress as
/// `progress("synthesize", chains done, chains)`, then `("validate", done, to validate)`; a
/// cancelled part is an error of kind `Cancelled`.
#[allow(clippy::too_many_arguments)]
pub fn synthesis_part(
    hand: &HandModel,
    object: &ObjectModel,
    synth: &SynthParams,
    protocol: Option<&ProtocolParams>,
    chains: Range<usize>,
    progress: &(dyn Fn(&'static str, usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<SynthesisPart> {
    beside_decomposition(object, protocol, || {
        let setup = ChainSetup::new(hand, object, &part_params(synth, protocol))?;
        chains_of_part(&setup, protocol, chains, progress, cancel)
    })
}

/// Runs `work`, with a `protocol` (a part that validates) while the object's decomposition
/// the validation needs is built beside it ([`while_preparing_object`]).
fn beside_decomposition<R: Send>(
    object: &ObjectModel,
    protocol: Option<&ProtocolParams>,
    work: impl FnOnce() -> R + Send,
) -> R {
    match protocol {
        Some(_) => while_preparing_object(object, work),
        None => work(),
    }
}

/// [`synthesis_part`] with the job's setup built already (for [`part_params`] of the same
/// job and protocol), as a worker that runs several parts of one job does.
pub fn synthesis_part_with(
    setup: &ChainSetup<'_>,
    protocol: Option<&ProtocolParams>,
    chains: Range<usize>,
    progress: &(dyn Fn(&'static str, usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<SynthesisPart> {
    beside_decomposition(setup.object(), protocol, || {
        chains_of_part(setup, protocol, chains, progress, cancel)
    })
}

/// The chains of a part, then the validation of those that passed.
fn chains_of_part(
    setup: &ChainSetup<'_>,
    protocol: Option<&ProtocolParams>,
    chains: Range<usize>,
    progress: &(dyn Fn(&'static str, usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<SynthesisPart> {
    let (hand, object) = (setup.hand(), setup.object());
    let first_chain = chains.start;
    let output = setup.synthesize(
        chains.clone(),
        &|done, total| progress("synthesize", done, total),
        cancel,
    )?;
    if output.stats.cancelled {
        return Err(cancelled());
    }
    let mut validated = Vec::new();
    if let Some(protocol) = protocol {
        let (indices, passing): (Vec<usize>, Vec<GraspRecord>) = output
            .grasps
            .iter()
            .enumerate()
            .filter(|(_, g)| g.passed_filter == Some(true))
            .map(|(i, g)| (first_chain + i, g.clone()))
            .unzip();
        progress("validate", 0, passing.len());
        let validation = validate_grasps(
            hand,
            object,
            &passing,
            protocol,
            &|done, total| progress("validate", done, total),
            cancel,
        )?;
        validated = indices.into_iter().zip(validation.results).collect();
    }
    Ok(SynthesisPart {
        first_chain,
        grasps: output.grasps,
        metrics: output.metrics,
        warnings: output.warnings,
        validated,
    })
}

fn malformed(message: String) -> HoldfastError {
    HoldfastError::new(ErrorKind::Parse, message)
}

/// The job's document from its parts in chain order, which must cover chains
/// `0..synth.count` without gap or overlap. Without a protocol, the `holdfast synthesize`
/// document: `{"hand", "object", "seed", "grasps", "metrics", "warnings", "stats":
/// {"requested", "passed_filter", "cancelled"}}` (wall time is the job's, not the
/// document's, so that the same job gives the same bytes on any machine). With one, the
/// `synthesize_and_validate` document: `{"synthesis": <that document>, "validation":
/// <validate document>, "validated": "passed_filter", "validated_grasps": [index into
/// synthesis.grasps], "success_rate", "contact_sets": [{"grasp", "success", "contacts"}]}`;
/// `success_rate` is over the validated grasps (0 when none passed the filter).
pub fn assemble_synthesis(
    hand_label: &str,
    object_label: &str,
    synth: &SynthParams,
    protocol: Option<&ProtocolParams>,
    parts: Vec<SynthesisPart>,
) -> Result<Value> {
    let mut grasps = Vec::with_capacity(synth.count);
    let mut metrics = Vec::with_capacity(synth.count);
    let mut validated = Vec::new();
    let mut warnings = None;
    for part in parts {
        if part.first_chain != grasps.len() || part.metrics.len() != part.grasps.len() {
            return Err(malformed(format!(
                "a part starting at chain {} with {} grasps and {} metrics does not follow \
                 chain {}",
                part.first_chain,
                part.grasps.len(),
                part.metrics.len(),
                grasps.len()
            )));
        }
        warnings.get_or_insert(part.warnings);
        grasps.extend(part.grasps);
        metrics.extend(part.metrics);
        validated.extend(part.validated);
    }
    if grasps.len() != synth.count {
        return Err(malformed(format!(
            "the parts hold {} of the job's {} chains",
            grasps.len(),
            synth.count
        )));
    }
    let passed_filter = grasps
        .iter()
        .filter(|g| g.passed_filter == Some(true))
        .count();
    let synthesis = json!({
        "hand": hand_label,
        "object": object_label,
        "seed": synth.seed,
        "grasps": grasps,
        "metrics": metrics,
        "warnings": warnings.unwrap_or_default(),
        "stats": {
            "requested": synth.count,
            "passed_filter": passed_filter,
            "cancelled": false,
        },
    });
    let Some(protocol) = protocol else {
        return Ok(synthesis);
    };
    let (indices, results): (Vec<usize>, Vec<GraspResult>) = validated.into_iter().unzip();
    let contact_sets: Vec<ContactSet> = indices
        .iter()
        .zip(&results)
        .map(|(&grasp, r)| ContactSet {
            grasp,
            success: r.success,
            contacts: r.contacts.clone(),
        })
        .collect();
    let validation = ValidationOutput {
        protocol: protocol.header(),
        summary: summarize(&results, protocol),
        results,
    };
    Ok(json!({
        "synthesis": synthesis,
        "validated": VALIDATED_GRASPS,
        "validated_grasps": indices,
        "success_rate": validation.summary.success_rate,
        "contact_sets": contact_sets,
        "validation": validation_document(&validation),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hand::HandLoadOptions;

    fn fixture() -> (HandModel, ObjectModel) {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures");
        let hand = HandModel::load(
            format!("{dir}/hands/three_finger.urdf"),
            &HandLoadOptions::default(),
        )
        .unwrap();
        let object =
            ObjectModel::load(std::path::Path::new(&format!("{dir}/objects/sphere.obj"))).unwrap();
        (hand, object)
    }

    /// Parts of 4 chains, run in any order and assembled in chain order, give the bytes of
    /// one part of all 10 chains, with and without validation; the validated grasps are
    /// there, by their job index. Parts that leave a gap, overlap or stop short are refused.
    #[test]
    fn parts_assembled_in_order_are_the_bytes_of_the_whole_job() {
        let (hand, object) = fixture();
        let synth = SynthParams {
            count: 10,
            seed: 5,
            ..SynthParams::default()
        };
        let protocol = ProtocolParams::default();
        let cancel = AtomicBool::new(false);
        let part = |protocol: Option<&ProtocolParams>, chains: Range<usize>| {
            synthesis_part(
                &hand,
                &object,
                &synth,
                protocol,
                chains,
                &|_, _, _| {},
                &cancel,
            )
            .unwrap()
        };
        // A part travels through the store as JSON text.
        let stored = |p: SynthesisPart| -> SynthesisPart {
            serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap()
        };
        for protocol in [None, Some(&protocol)] {
            let whole = assemble_synthesis("h", "o", &synth, protocol, vec![part(protocol, 0..10)])
                .unwrap()
                .to_string();
            let count = part_count(synth.count, 4);
            assert_eq!(count, 3);
            let mut parts: Vec<SynthesisPart> = (0..count)
                .rev()
                .map(|i| stored(part(protocol, part_range(synth.count, 4, i))))
                .collect();
            parts.reverse();
            assert_eq!(parts[2].grasps.len(), 2);
            let assembled = assemble_synthesis("h", "o", &synth, protocol, parts.clone())
                .unwrap()
                .to_string();
            assert_eq!(assembled, whole, "protocol {protocol:?}");
            if protocol.is_some() {
                let doc: Value = serde_json::from_str(&whole).unwrap();
                let validated = doc["validated_grasps"].as_array().unwrap();
                assert!(!validated.is_empty(), "no grasp passed the filter");
                assert!(validated.iter().any(|i| i.as_u64().unwrap() >= 4), "{doc}");
            }
            let mut gap = parts.clone();
            gap.remove(1);
            assert!(assemble_synthesis("h", "o", &synth, protocol, gap).is_err());
            let mut short = parts.clone();
            short.pop();
            assert!(assemble_synthesis("h", "o", &synth, protocol, short).is_err());
            let mut twice = parts.clone();
            twice.insert(1, parts[0].clone());
            assert!(assemble_synthesis("h", "o", &synth, protocol, twice).is_err());
        }
    }
}
