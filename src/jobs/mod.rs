//! Jobs, below the command line and the service: what `synthesize`, `validate`,
//! `synthesize_and_validate` and `quality` mean, in one place for both: the library
//! parameters built from the options, the runs, and the JSON document each writes (the
//! service's job result is byte for byte the CLI's output document); and the built-in
//! objects and hands ([`builtins`]).

pub mod builtins;
pub mod catalog;
pub mod parts;
pub mod request;
pub mod worker;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use utoipa::ToSchema;

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::grasp::GraspRecord;
use crate::grasp::formats::GraspFormat;
use crate::hand::HandModel;
use crate::mesh::ObjectModel;
use crate::quality::{ContactsInput, QualityParams, WrenchScaling, evaluate_contacts};
use crate::render::Measured;
use crate::sim::{
    GraspResult, ProtocolParams, SimContact, ValidationOutput, summarize, validate_grasps_on,
};
use crate::synth::SynthParams;

/// The synthesis options the CLI takes (`--count`, `--seed`, `--contacts`, `--steps`,
/// `--contact-links`); `None` keeps the base parameters' value.
#[derive(Debug, Clone, Default)]
pub struct SynthOptions {
    /// Number of grasps (one chain each).
    pub count: Option<usize>,
    /// Random seed.
    pub seed: Option<u64>,
    /// Contacts per grasp.
    pub contacts: Option<usize>,
    /// Sampler steps per chain.
    pub steps: Option<usize>,
    /// Links that may carry contacts.
    pub contact_links: Option<Vec<String>>,
}

impl SynthOptions {
    /// `base` (every other setting) with these options applied.
    pub fn apply(&self, mut base: SynthParams) -> SynthParams {
        if let Some(count) = self.count {
            base.count = count;
        }
        if let Some(seed) = self.seed {
            base.seed = seed;
        }
        if let Some(contacts) = self.contacts {
            base.contacts = contacts;
        }
        if let Some(steps) = self.steps {
            base.sampler.steps = steps;
        }
        if self.contact_links.is_some() {
            base.contact_links = self.contact_links.clone();
        }
        base
    }
}

/// The validation options the CLI takes: protocol name (any of [`crate::sim::known_protocols`],
/// optionally with `/vN`; the current version by default),
/// friction `mu` (dimensionless) and object `mass` (kg); `None` keeps the value the given
/// fields or the version's defaults set.
#[derive(Debug, Clone, Default)]
pub struct ValidateOptions {
    /// Protocol name: its kind, and the version whose defaults fill the fields not given.
    pub protocol: Option<String>,
    /// Coulomb friction of hand and object.
    pub mu: Option<f64>,
    /// Object mass (kg).
    pub mass: Option<f64>,
}

impl ValidateOptions {
    /// The parameters: the named version's defaults (the current version's without a name),
    /// then `fields` (any [`ProtocolParams`] fields, as a JSON object), the name's kind, then
    /// these options; checked ([`ProtocolParams::validate`]).
    pub fn apply(&self, fields: Option<&serde_json::Map<String, Value>>) -> Result<ProtocolParams> {
        let named = match &self.protocol {
            Some(name) => ProtocolParams::named(name)?,
            None => ProtocolParams::default(),
        };
        let kind = named.protocol;
        let mut params = match fields {
            Some(fields) => named.with_fields(fields)?,
            None => named,
        };
        if self.protocol.is_some() {
            params.protocol = kind;
        }
        if let Some(mu) = self.mu {
            params.contacts.friction = mu;
        }
        if let Some(mass) = self.mass {
            params.bodies.object_mass_kg = mass;
        }
        params.validate()?;
        Ok(params)
    }
}

/// The `holdfast validate` document: `{"protocol", "summary", "results"}`.
pub fn validation_document(output: &ValidationOutput) -> Value {
    serde_json::to_value(output).expect("validation outputs serialise")
}

/// Most distinct object scales in one validation: each is a model of its own to build
/// (DexGraspNet's files use five).
pub const MAX_OBJECT_SCALES: usize = 16;

/// Grasps to validate as read from a file in `format` (see [`crate::grasp::formats`]).
#[derive(Debug, Clone)]
pub struct GraspsInput<'a> {
    /// The grasps; each with an `object_scale` is validated on the object at that multiple.
    pub grasps: &'a [GraspRecord],
    /// The format they were read from.
    pub format: GraspFormat,
    /// What their conversion could not carry.
    pub warnings: &'a [String],
}

/// The distinct object scales of `grasps` in order of first use (1 for a grasp without
/// one; `[1]` for no grasps) and the slot of each grasp's; an error names the grasp of a scale
/// that is not a positive number, or the one past [`MAX_OBJECT_SCALES`].
pub fn object_scales(grasps: &[GraspRecord]) -> Result<(Vec<f64>, Vec<usize>)> {
    let mut scales: Vec<f64> = Vec::new();
    let mut object_of = Vec::with_capacity(grasps.len());
    for (index, grasp) in grasps.iter().enumerate() {
        let scale = grasp.object_scale.unwrap_or(1.0);
        if !(scale.is_finite() && scale > 0.0) {
            return Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!("grasp {index}: object_scale {scale} is not a positive number"),
            ));
        }
        let slot = match scales.iter().position(|&s| s == scale) {
            Some(slot) => slot,
            None if scales.len() == MAX_OBJECT_SCALES => {
                return Err(HoldfastError::new(
                    ErrorKind::InvalidArgument,
                    format!(
                        "grasp {index}: more than {MAX_OBJECT_SCALES} distinct object_scale \
                         values in one validation; split the grasps by scale"
                    ),
                ));
            }
            None => {
                scales.push(scale);
                scales.len() - 1
            }
        };
        object_of.push(slot);
    }
    if scales.is_empty() {
        scales.push(1.0);
    }
    Ok((scales, object_of))
}

/// Validates `range` of `input`'s grasps, each on the object at its `object_scale`:
/// `object_at` gives the object at a scale, called once per distinct scale of the range in
/// order of first use. The scales of all the grasps are checked first, so that every range
/// of a bad input fails as the whole does. Progress counts the range's grasps.
pub fn validate_grasp_range(
    hand: &HandModel,
    object_at: &dyn Fn(f64) -> Result<Arc<ObjectModel>>,
    input: &GraspsInput<'_>,
    range: std::ops::Range<usize>,
    protocol: &ProtocolParams,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<Vec<GraspResult>> {
    object_scales(input.grasps)?;
    let grasps = input.grasps.get(range.clone()).ok_or_else(|| {
        HoldfastError::new(
            ErrorKind::InvalidArgument,
            format!(
                "grasps {}..{} of {}: not a range of the input",
                range.start,
                range.end,
                input.grasps.len()
            ),
        )
    })?;
    let (scales, object_of) = object_scales(grasps)?;
    let objects = scales
        .iter()
        .map(|&scale| object_at(scale))
        .collect::<Result<Vec<_>>>()?;
    let object_refs: Vec<&ObjectModel> = objects.iter().map(Arc::as_ref).collect();
    let output = validate_grasps_on(
        hand,
        &object_refs,
        &object_of,
        grasps,
        protocol,
        progress,
        cancel,
    )?;
    Ok(output.results)
}

/// The validation of all of `input`'s grasps from their `results` in input order:
/// [`validation_document`]'s, with an `input` entry (`grasps_format`, `object_scales`,
/// `warnings`) when the grasps came from a dataset's format or at another scale.
pub fn assemble_validation(
    input: &GraspsInput<'_>,
    protocol: &ProtocolParams,
    results: Vec<GraspResult>,
) -> Result<ValidationOutputDocument> {
    if results.len() != input.grasps.len() {
        return Err(HoldfastError::new(
            ErrorKind::Parse,
            format!(
                "{} results for {} grasps to validate",
                results.len(),
                input.grasps.len()
            ),
        ));
    }
    let (scales, _) = object_scales(input.grasps)?;
    let output = ValidationOutput {
        protocol: protocol.header(),
        summary: summarize(&results, protocol),
        results,
    };
    let mut document = validation_document(&output);
    if input.format != GraspFormat::Holdfast || scales != [1.0] {
        document["input"] = json!({
            "grasps_format": input.format.name(),
            "object_scales": scales,
            "warnings": input.warnings,
        });
    }
    Ok(ValidationOutputDocument { output, document })
}

/// Validates each grasp of `input` on the object at its `object_scale` (1 without one):
/// [`validate_grasp_range`] of all of them, then [`assemble_validation`].
pub fn validate_at_object_scales(
    hand: &HandModel,
    object_at: &dyn Fn(f64) -> Result<Arc<ObjectModel>>,
    input: &GraspsInput<'_>,
    protocol: &ProtocolParams,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<ValidationOutputDocument> {
    let results = validate_grasp_range(
        hand,
        object_at,
        input,
        0..input.grasps.len(),
        protocol,
        progress,
        cancel,
    )?;
    assemble_validation(input, protocol, results)
}

/// A validation's output and its document.
#[derive(Debug)]
pub struct ValidationOutputDocument {
    /// What the protocol found.
    pub output: ValidationOutput,
    /// [`validation_document`] of it, with the `input` entry.
    pub document: Value,
}

/// One grasp of a result document as its picture and the report show it.
#[derive(Debug, Clone)]
pub struct ShownGrasp {
    /// The grasp record.
    pub grasp: GraspRecord,
    /// The validation's full result, where the document has it (validate documents and
    /// `synthesize_and_validate`'s validated grasps).
    pub result: Option<GraspResult>,
    /// The contacts the validation measured (also from a `target: "held"` contact set).
    pub contacts: Vec<SimContact>,
    /// Whether it held, when validated.
    pub success: Option<bool>,
}

impl ShownGrasp {
    /// What the validation measured, for [`crate::render::Scene::of_grasp`].
    pub fn measured(&self) -> Option<Measured<'_>> {
        self.success.map(|_| Measured {
            contacts: &self.contacts,
            squeezed_joints: self
                .result
                .as_ref()
                .map_or(&[][..], |r| &r.squeezed_joints[..]),
        })
    }
}

/// The grasps of any result document this module writes, in document order: a
/// `synthesize` document's grasps; a validate document's `results` beside `validated` (the
/// grasps it validated, which the document does not repeat); `synthesize_and_validate`'s
/// synthesized grasps with the results of those it validated; a `target: "held"`
/// document's held grasps with their contact sets.
pub fn shown_grasps(document: &Value, validated: &[GraspRecord]) -> Result<Vec<ShownGrasp>> {
    fn parse<T: serde::de::DeserializeOwned>(value: &Value, what: &str) -> Result<T> {
        T::deserialize(value)
            .map_err(|e| HoldfastError::new(ErrorKind::Parse, format!("the result's {what}: {e}")))
    }
    let plain = |grasp: GraspRecord| ShownGrasp {
        grasp,
        result: None,
        contacts: Vec::new(),
        success: None,
    };
    let with_result = |grasp: GraspRecord, result: GraspResult| ShownGrasp {
        grasp,
        contacts: result.contacts.clone(),
        success: Some(result.success),
        result: Some(result),
    };
    if let Some(synthesis) = document.get("synthesis") {
        let grasps: Vec<GraspRecord> = parse(&synthesis["grasps"], "synthesis.grasps")?;
        let indices: Vec<usize> = parse(&document["validated_grasps"], "validated_grasps")?;
        let results: Vec<GraspResult> =
            parse(&document["validation"]["results"], "validation.results")?;
        let mut shown: Vec<ShownGrasp> = grasps.into_iter().map(plain).collect();
        for (index, result) in indices.into_iter().zip(results) {
            let entry = shown.get_mut(index).ok_or_else(|| {
                HoldfastError::new(
                    ErrorKind::Parse,
                    format!("validated grasp {index} is not a synthesized grasp"),
                )
            })?;
            *entry = with_result(entry.grasp.clone(), result);
        }
        return Ok(shown);
    }
    if let Some(results) = document.get("results") {
        let results: Vec<GraspResult> = parse(results, "results")?;
        if results.len() != validated.len() {
            return Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!(
                    "{} results for {} grasps: the validation is of other grasps",
                    results.len(),
                    validated.len()
                ),
            ));
        }
        return Ok(validated
            .iter()
            .cloned()
            .zip(results)
            .map(|(g, r)| with_result(g, r))
            .collect());
    }
    let grasps: Vec<GraspRecord> = parse(&document["grasps"], "grasps")?;
    let sets: Vec<ContactSet> = match document.get("contact_sets") {
        Some(sets) => parse(sets, "contact_sets")?,
        None => Vec::new(),
    };
    let mut shown: Vec<ShownGrasp> = grasps.into_iter().map(plain).collect();
    for set in sets {
        let count = shown.len();
        let entry = shown.get_mut(set.grasp).ok_or_else(|| {
            HoldfastError::new(
                ErrorKind::Parse,
                format!("contact set of grasp {} of {count}", set.grasp),
            )
        })?;
        entry.contacts = set.contacts;
        entry.success = Some(set.success);
    }
    Ok(shown)
}

/// A cancelled-run error (what [`synthesize`] signals with `stats.cancelled`).
fn cancelled() -> HoldfastError {
    HoldfastError::new(ErrorKind::Cancelled, "the job was cancelled")
}

/// Runs synthesis and returns its document ([`parts::assemble_synthesis`] without a
/// protocol). A cancelled run is an error of kind `Cancelled` (the partial output is dropped).
pub fn run_synthesis(
    hand_label: &str,
    object_label: &str,
    hand: &HandModel,
    object: &ObjectModel,
    params: &SynthParams,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<Value> {
    let part = parts::synthesis_part(
        hand,
        object,
        params,
        None,
        0..params.count,
        &|_, done, total| progress(done, total),
        cancel,
    )?;
    parts::assemble_synthesis(hand_label, object_label, params, None, vec![part])
}

/// `synth` with its balanced squeeze written for the drive `protocol` validates with: the
/// hand's own actuators where the protocol drives the hand as its file says
/// (`file_actuation`, `six_axis_gravity/v10` and later), else the protocol's per-joint motors. A
/// squeeze written for one drive and pressed by the other gives other forces (v9 with
/// records written for file actuation: Allegro held 80 of 171 grasps, 129 with its own).
pub fn squeeze_written_for(synth: &SynthParams, protocol: &ProtocolParams) -> SynthParams {
    let mut params = synth.clone();
    params.squeeze.file_actuation = protocol.motors.file_actuation;
    params
}

/// Which synthesized grasps `synthesize_and_validate` validates: those that passed the
/// synthesis filter (the others are known not to be grasps).
pub const VALIDATED_GRASPS: &str = "passed_filter";

/// One validated grasp's contact set in a `synthesize_and_validate` result.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ContactSet {
    /// Index of the grasp in `synthesis.grasps`.
    pub grasp: usize,
    /// Whether it held through the protocol.
    pub success: bool,
    /// The contacts of the settled, squeezed grasp (points in the object frame, m; forces in N).
    pub contacts: Vec<crate::sim::SimContact>,
}

/// Synthesizes, then validates the grasps that passed the filter: the document of
/// [`parts::assemble_synthesis`] with `protocol`, of one part of all the chains.
#[allow(clippy::too_many_arguments)]
pub fn synthesize_and_validate(
    hand_label: &str,
    object_label: &str,
    hand: &HandModel,
    object: &ObjectModel,
    synth: &SynthParams,
    protocol: &ProtocolParams,
    progress: &(dyn Fn(&'static str, usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<Value> {
    let part = parts::synthesis_part(
        hand,
        object,
        synth,
        Some(protocol),
        0..synth.count,
        progress,
        cancel,
    )?;
    parts::assemble_synthesis(hand_label, object_label, synth, Some(protocol), vec![part])
}

/// What `count` counts in `synthesize_and_validate` (the CLI's `--target`, the job's
/// `target`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Target {
    /// Synthesized grasps (one round).
    Grasps,
    /// Grasps that held: rounds of synthesis and validation until `count` have held or
    /// `max_attempts` were synthesized.
    Held,
}

/// What a `synthesize_and_validate` run stops at: `count` grasps that held, or
/// `max_attempts` synthesized grasps (chains), whichever comes first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HeldTarget {
    /// Grasps that must hold.
    pub count: usize,
    /// Most grasps synthesized over all rounds.
    pub max_attempts: usize,
}

impl HeldTarget {
    /// Attempts per grasp asked for when `max_attempts` is not given.
    pub const DEFAULT_ATTEMPTS_PER_HELD: usize = 10;

    /// `count` held grasps within `max_attempts`, by default
    /// [`Self::DEFAULT_ATTEMPTS_PER_HELD`] × `count` but at most `cap`.
    pub fn new(count: usize, max_attempts: Option<usize>, cap: usize) -> Self {
        Self {
            count,
            max_attempts: max_attempts.unwrap_or(
                Self::DEFAULT_ATTEMPTS_PER_HELD
                    .saturating_mul(count)
                    .min(cap),
            ),
        }
    }
}

/// Seed of round `round` of [`synthesize_until_held`]: the request's seed for the first, then
/// one stream apart per round.
fn round_seed(seed: u64, round: usize) -> u64 {
    seed.wrapping_add((round as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// The rounds of a `target: "held"` run: what the next round synthesizes, and what the
/// rounds done held. Round r synthesizes with [`round_seed`]`(seed, r)` as many chains as the
/// held grasps still missing need at the rate held so far (at least the number missing, at
/// most the attempts left) and validates the ones that pass the filter; every outcome is
/// deterministic, so the rounds and the result are the same at any thread count and however
/// a round's chains are split among workers.
#[derive(Debug, Clone)]
pub struct HeldRounds {
    synth: SynthParams,
    protocol: ProtocolParams,
    target: HeldTarget,
    held: Vec<(GraspRecord, ContactSet)>,
    attempts: usize,
    passed: usize,
    validated: usize,
    succeeded: usize,
    rounds: Vec<Value>,
}

impl HeldRounds {
    /// No round done yet.
    pub fn new(synth: &SynthParams, protocol: &ProtocolParams, target: HeldTarget) -> Self {
        Self {
            synth: synth.clone(),
            protocol: protocol.clone(),
            target,
            held: Vec::new(),
            attempts: 0,
            passed: 0,
            validated: 0,
            succeeded: 0,
            rounds: Vec::new(),
        }
    }

    /// The synthesis parameters of the next round (its chains `0..count`, validated with
    /// [`Self::protocol`]), or `None` when `count` held or the attempts are spent.
    pub fn next_round(&self) -> Option<SynthParams> {
        let target = self.target;
        if self.held.len() >= target.count || self.attempts >= target.max_attempts {
            return None;
        }
        let missing = target.count - self.held.len();
        // The rate held so far, floored so that one bad round cannot ask for a huge one.
        let rate = if self.attempts == 0 {
            1.0
        } else {
            (self.held.len() as f64 / self.attempts as f64).max(0.05)
        };
        let batch = ((missing as f64 / rate).ceil() as usize)
            .max(missing)
            .min(target.max_attempts - self.attempts);
        Some(SynthParams {
            count: batch,
            seed: round_seed(self.synth.seed, self.rounds.len()),
            ..self.synth.clone()
        })
    }

    /// The protocol the rounds validate with.
    pub fn protocol(&self) -> &ProtocolParams {
        &self.protocol
    }

    /// Grasps held so far (at most `count`).
    pub fn held(&self) -> usize {
        self.held.len()
    }

    /// Takes the round `params` (from [`Self::next_round`]) as its parts, in chain order.
    pub fn add_round(&mut self, params: &SynthParams, parts: Vec<parts::SynthesisPart>) {
        let before = self.held.len();
        let mut passing = 0;
        for part in parts {
            passing += part
                .grasps
                .iter()
                .filter(|g| g.passed_filter == Some(true))
                .count();
            for (index, result) in part.validated {
                self.validated += 1;
                self.succeeded += usize::from(result.success);
                let grasp = part.grasps.get(index - part.first_chain);
                if let (true, Some(grasp)) = (result.success, grasp)
                    && self.held.len() < self.target.count
                {
                    let set = ContactSet {
                        grasp: self.held.len(),
                        success: true,
                        contacts: result.contacts,
                    };
                    self.held.push((grasp.clone(), set));
                }
            }
        }
        self.attempts += params.count;
        self.passed += passing;
        self.rounds.push(json!({
            "seed": params.seed,
            "attempts": params.count,
            "passed_filter": passing,
            "held": self.held.len() - before,
        }));
    }

    /// The document: `{"target": "held", "count", "max_attempts", "attempts",
    /// "passed_filter", "validated", "succeeded" (all that held, also past `count`), "held"
    /// (those returned), "held_per_attempt", "success_rate" (succeeded over validated),
    /// "rounds": [{"seed", "attempts", "passed_filter", "held"}], "grasps": [the first
    /// `count` held records, in round and chain order], "contact_sets": [{"grasp",
    /// "success", "contacts"}], "protocol"}`.
    pub fn document(self) -> Value {
        let (grasps, contact_sets): (Vec<GraspRecord>, Vec<ContactSet>) =
            self.held.into_iter().unzip();
        let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
        json!({
            "target": "held",
            "count": self.target.count,
            "max_attempts": self.target.max_attempts,
            "attempts": self.attempts,
            "passed_filter": self.passed,
            "validated": self.validated,
            "succeeded": self.succeeded,
            "held": grasps.len(),
            "held_per_attempt": ratio(grasps.len(), self.attempts),
            "success_rate": ratio(self.succeeded, self.validated),
            "rounds": self.rounds,
            "protocol": self.protocol.header(),
            "grasps": grasps,
            "contact_sets": contact_sets,
        })
    }
}

/// Synthesizes and validates in [`HeldRounds`] until `target.count` grasps held or
/// `target.max_attempts` were synthesized, each round one part of all its chains; the
/// document is [`HeldRounds::document`]'s. `progress("held", held, count)` after every round.
#[allow(clippy::too_many_arguments)]
pub fn synthesize_until_held(
    hand: &HandModel,
    object: &ObjectModel,
    synth: &SynthParams,
    protocol: &ProtocolParams,
    target: HeldTarget,
    progress: &(dyn Fn(&'static str, usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<Value> {
    let mut rounds = HeldRounds::new(synth, protocol, target);
    progress("held", 0, target.count);
    while let Some(params) = rounds.next_round() {
        let part = parts::synthesis_part(
            hand,
            object,
            &params,
            Some(protocol),
            0..params.count,
            &|_, _, _| {},
            cancel,
        )?;
        rounds.add_round(&params, vec![part]);
        progress("held", rounds.held(), target.count);
    }
    Ok(rounds.document())
}

/// Exact metrics of a contact set as `holdfast quality` computes them: L from the input, else
/// the object's characteristic length, else 1 m; torques about the object's centre of mass,
/// else the origin; friction `mu` (dimensionless) and `edges` friction-cone edges.
pub fn quality_document(
    input: &ContactsInput,
    object: Option<&ObjectModel>,
    mu: f64,
    edges: usize,
) -> Result<Value> {
    let characteristic_length = input
        .characteristic_length
        .or(object.map(ObjectModel::characteristic_length))
        .unwrap_or(1.0);
    let torque_origin = object
        .map(ObjectModel::center_of_mass)
        .unwrap_or_else(nalgebra::Point3::origin);
    let params = QualityParams {
        mu,
        edges,
        scaling: WrenchScaling {
            torque_origin,
            characteristic_length,
        },
        ..QualityParams::default()
    };
    let report = evaluate_contacts(&input.to_contacts(), &params)?;
    Ok(serde_json::to_value(report).expect("reports serialise"))
}

/// Limits on what one request may ask; exceeding one is a problem naming it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Limits {
    /// Largest request body (bytes): 413 `max_body_bytes`.
    pub max_body_bytes: usize,
    /// Most triangles in an uploaded mesh: 413 `max_triangles`.
    pub max_triangles: usize,
    /// Most grasps a job synthesizes or validates: 422 `max_grasps_per_job`.
    pub max_grasps_per_job: usize,
    /// Most steps of each descent per chain (annealing, the estimate refinement, the margin
    /// refinement): 422 `max_sampler_steps`.
    pub max_sampler_steps: usize,
    /// Most jobs waiting to run: 429 `max_queued_jobs`.
    pub max_queued_jobs: usize,
    /// Most contacts in a quality request: 422 `max_quality_contacts`.
    pub max_quality_contacts: usize,
    /// Most job event streams open at once: 429 `max_event_streams` (each holds a
    /// connection and wakes on every progress change).
    pub max_event_streams: usize,
    /// Most connections open at once; more wait to be accepted.
    pub max_connections: usize,
    /// A connection with no traffic for this long (s) is closed.
    pub idle_timeout_s: usize,
    /// Largest JSON body (bytes; jobs and quality requests): 413 `max_json_bytes`. Parsed
    /// JSON takes several times its text in memory, so this is well below `max_body_bytes`.
    pub max_json_bytes: usize,
    /// Longest time (s) a request's headers may take to arrive.
    pub header_timeout_s: usize,
    /// Longest time (s) a request may take until its response starts (bodies included):
    /// 408 `request_timeout_s` after it.
    pub request_timeout_s: usize,
    /// Longest time (s) one run of a job may take, and the largest `deadline_s` a request may
    /// set: 422 `max_job_seconds`.
    pub max_job_seconds: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_body_bytes: 64 << 20,
            max_triangles: 1_000_000,
            max_grasps_per_job: 4096,
            max_sampler_steps: 100_000,
            max_queued_jobs: 256,
            max_quality_contacts: 64,
            max_event_streams: 256,
            max_connections: 4096,
            idle_timeout_s: 60,
            max_json_bytes: 16 << 20,
            header_timeout_s: 10,
            request_timeout_s: 300,
            max_job_seconds: 6 * 3600,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{BodyParams, ContactParams};
    use crate::synth::synthesize;

    fn fields(doc: Value) -> serde_json::Map<String, Value> {
        doc.as_object().expect("an object").clone()
    }

    /// A job that synthesizes and validates writes each record's squeeze for the drive its
    /// protocol presses with: the five-finger fixture's own servos under v10, v9's motor on
    /// every joint under v9 (its DIP followers then have motors of their own, so the two
    /// squeezes differ).
    #[test]
    fn a_validating_job_writes_the_squeeze_for_its_protocols_drive() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures");
        let hand = HandModel::load(
            format!("{dir}/hands/five_finger.xml"),
            &crate::hand::HandLoadOptions::default(),
        )
        .unwrap();
        let object =
            ObjectModel::load(std::path::Path::new(&format!("{dir}/objects/sphere.obj"))).unwrap();
        let synth = SynthParams {
            count: 3,
            ..SynthParams::default()
        };
        let cancel = AtomicBool::new(false);
        let squeezes = |doc: &Value| -> Vec<Value> {
            doc["synthesis"]["grasps"]
                .as_array()
                .unwrap()
                .iter()
                .map(|g| g["squeeze_joints"].clone())
                .collect()
        };
        let mut by_version = Vec::new();
        for version in ["six_axis_gravity/v9", "six_axis_gravity/v10"] {
            let protocol = ProtocolParams::named(version).unwrap();
            let doc = synthesize_and_validate(
                "h",
                "o",
                &hand,
                &object,
                &synth,
                &protocol,
                &|_, _, _| {},
                &cancel,
            )
            .unwrap();
            let written = synthesize(
                &hand,
                &object,
                &squeeze_written_for(&synth, &protocol),
                &|_, _| {},
                &cancel,
            )
            .unwrap();
            let expected: Vec<Value> = written
                .grasps
                .iter()
                .map(|g| serde_json::to_value(&g.squeeze_joints).unwrap())
                .collect();
            assert_eq!(squeezes(&doc), expected, "{version}");
            by_version.push(expected);
        }
        assert!(by_version[0].iter().any(|s| !s.is_null()));
        assert_ne!(by_version[0], by_version[1]);
    }

    /// Fields not given take the named version's defaults, not the current version's; the name
    /// sets the kind; the options override the fields; a misspelt field is refused by name.
    #[test]
    fn given_fields_fill_in_from_the_named_version() {
        let v5 = ValidateOptions {
            protocol: Some("six_axis_gravity/v5".into()),
            mu: None,
            mass: Some(0.3),
        };
        let given = fields(json!({"friction": 0.8, "object_mass_kg": 0.2, "protocol": "drop"}));
        let params = v5.apply(Some(&given)).unwrap();
        assert_eq!(
            params,
            ProtocolParams {
                contacts: ContactParams {
                    friction: 0.8,
                    ..ProtocolParams::named("six_axis_gravity/v5")
                        .unwrap()
                        .contacts
                        .clone()
                },
                bodies: BodyParams {
                    object_mass_kg: 0.3,
                    ..ProtocolParams::named("six_axis_gravity/v5")
                        .unwrap()
                        .bodies
                        .clone()
                },
                ..ProtocolParams::named("six_axis_gravity/v5").unwrap()
            }
        );
        assert_eq!(params.version(), 5);
        let unnamed = ValidateOptions::default();
        let drop = unnamed
            .apply(Some(&fields(json!({"protocol": "drop"}))))
            .unwrap();
        assert_eq!(drop, ProtocolParams::named("drop").unwrap());
        assert_eq!(unnamed.apply(None).unwrap(), ProtocolParams::default());
        let err = v5
            .apply(Some(&fields(json!({"frictoin": 0.8}))))
            .unwrap_err();
        assert_eq!(err.kind, crate::error::ErrorKind::Parse);
        assert!(err.message.contains("frictoin"), "{}", err.message);
        let err = v5
            .apply(Some(&fields(json!({"solver_pgs_iterations": 0}))))
            .unwrap_err();
        assert!(
            err.message.contains("solver_pgs_iterations"),
            "{}",
            err.message
        );
    }
}
