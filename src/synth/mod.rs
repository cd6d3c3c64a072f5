//! Grasp synthesis: an energy with analytic gradients ([`energy`]), initialisation on the
//! object's inflated convex hull ([`init`]), an annealed Langevin sampler with contact
//! switching and a refinement ([`sampler`]), and the acceptance filter ([`filter`]).
//!
//! Entry point: [`synthesize`] runs `count` independent chains in parallel (rayon). Chain i's
//! randomness comes from a ChaCha8 generator seeded with the job seed on stream i, and results
//! are collected in chain order, so the output is identical for any number of threads.
//!
//! CLI/service use: deserialise [`SynthParams`] from JSON (every field has a default), call
//! [`synthesize`], write `{"hand", "object", "seed", "grasps": output.grasps,
//! "stats": output.stats}`; [`SynthOutput::metrics`] holds per-grasp measurements (same order).

pub mod config;
pub mod energy;
pub mod filter;
mod geometry;
pub mod init;
pub mod sampler;
pub mod squeeze;
pub mod summary;

use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use rand::SeedableRng;
use rand::seq::IndexedRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use config::HandConfig;
pub use energy::{
    ConfigurationTerms, EnergyModel, EnergyParams, EnergyScratch, EnergyTerms, EnergyWeights,
    MarginTerm,
};
pub use filter::{FilterParams, GraspMetrics};
pub use init::{Approach, InitParams};
pub use sampler::{
    ChainResult, ChainStart, MarginRefinement, MarginRefinementScope, SamplerParams,
};
pub use squeeze::{BalancedSqueeze, SqueezeParams, balanced_squeeze};
pub use summary::{Diversity, FilterFailures, RunSummary, summarize_run};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::grasp::GraspRecord;
use crate::hand::HandModel;
use crate::mesh::ObjectModel;

/// Largest number of grasps one call accepts.
pub const MAX_COUNT: usize = 1_000_000;

/// At most this many distinct hull starting points are spread by farthest-point sampling;
/// further chains reuse them (with their own random margin, tilt, roll and joints).
const MAX_HULL_POINTS: usize = 1024;

/// Everything a synthesis job needs besides the hand and the object. Every field has a
/// default, so `{}` is a valid JSON request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthParams {
    /// Number of grasps (chains), 1..=[`MAX_COUNT`].
    pub count: usize,
    /// Job seed: same seed ⇒ same grasps.
    pub seed: u64,
    /// Contacts per grasp.
    pub contacts: usize,
    /// Restrict contacts to candidates on these links (grasp types, e.g. thumb and index
    /// fingertips for a pinch). `None`: every candidate.
    pub contact_links: Option<Vec<String>>,
    /// Restrict contacts to these candidate indices (intersected with `contact_links`).
    pub contact_candidates: Option<Vec<usize>>,
    /// Sampler and refinement settings.
    pub sampler: SamplerParams,
    /// Energy settings.
    pub energy: EnergyParams,
    /// Initialisation settings.
    pub init: InitParams,
    /// Acceptance filter thresholds.
    pub filter: FilterParams,
    /// The balanced squeeze (and pregrasp) each record carries.
    pub squeeze: SqueezeParams,
}

impl Default for SynthParams {
    fn default() -> Self {
        Self {
            count: 64,
            seed: 0,
            contacts: 4,
            contact_links: None,
            contact_candidates: None,
            sampler: SamplerParams::default(),
            energy: EnergyParams::default(),
            init: InitParams::default(),
            filter: FilterParams::default(),
            squeeze: SqueezeParams::default(),
        }
    }
}

/// Summary of a synthesis run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthStats {
    /// Grasps requested.
    pub requested: usize,
    /// Grasps that passed the filter.
    pub passed_filter: usize,
    /// Wall-clock time (s).
    pub seconds: f64,
    /// Filter-passing grasps per second of wall-clock time (1/s).
    pub grasps_per_second: f64,
    /// Whether the run was cancelled (then `grasps` holds only the finished chains).
    pub cancelled: bool,
}

/// The result of [`synthesize`].
#[derive(Debug, Clone)]
pub struct SynthOutput {
    /// One grasp per finished chain, in chain order.
    pub grasps: Vec<GraspRecord>,
    /// Measurements of each grasp (same order).
    pub metrics: Vec<GraspMetrics>,
    /// Non-fatal remarks (e.g. an object much smaller or larger than the hand).
    pub warnings: Vec<String>,
    /// Summary.
    pub stats: SynthStats,
}

/// Synthesises `params.count` grasps of `hand` on `object`. `progress(done, total)` is called
/// after each finished chain (from worker threads); setting `cancel` stops the chains soon
/// after (the output then holds the chains that finished). Errors (`InvalidArgument`,
/// `InvalidHand`) on count 0 or above [`MAX_COUNT`], no usable contact candidates, unknown
/// contact links or indices, fewer candidates than contacts, nonsensical sampler settings,
/// or an object whose size is absurd for the hand (more than 50× smaller or larger: a unit
/// mistake).
pub fn synthesize(
    hand: &HandModel,
    object: &ObjectModel,
    params: &SynthParams,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<SynthOutput> {
    synthesize_chains(hand, object, params, 0..params.count, progress, cancel)
}

/// The chains `chains` (a range within `0..params.count`) of the job [`synthesize`] runs
/// with `params`: their grasps are those of the whole job's same chains, bit for bit, since
/// every chain draws from its own generator ([`chain_rng`]) and the job's setup depends on
/// `params` alone. A job split into ranges (chunks for several workers) and joined in order
/// gives the one-process grasps and metrics. `progress` counts within the range; the
/// stats describe the range. Errors as [`synthesize`], and on a range outside the job.
pub fn synthesize_chains(
    hand: &HandModel,
    object: &ObjectModel,
    params: &SynthParams,
    chains: std::ops::Range<usize>,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<SynthOutput> {
    ChainSetup::new(hand, object, params)?.synthesize(chains, progress, cancel)
}

/// What every chain of a job shares, built once ([`ChainSetup::new`]): the energy model
/// (surface samples and their grids), the approach, the initialisation's hull points, the
/// dense hand samples of the filter, the allowed contact candidates and the warnings. A worker
/// that runs several ranges of one job builds it once for them (it takes about as long as a
/// few chains); the grasps do not depend on it being shared.
pub struct ChainSetup<'a> {
    params: SynthParams,
    allowed: Vec<usize>,
    model: EnergyModel<'a>,
    approach: init::Approach,
    warnings: Vec<String>,
    hull: Vec<(nalgebra::Point3<f64>, nalgebra::Vector3<f64>)>,
    dense: Vec<Vec<nalgebra::Point3<f64>>>,
}

impl<'a> ChainSetup<'a> {
    /// The setup of the job `params` of `hand` on `object`; errors as [`synthesize`].
    pub fn new(
        hand: &'a HandModel,
        object: &'a ObjectModel,
        params: &SynthParams,
    ) -> Result<ChainSetup<'a>> {
        let allowed = allowed_candidates(hand, params)?;
        check_params(params)?;
        // The setup's independent parts side by side: the energy model (surface samples and
        // their grids), the object's query grid, and the initialisation's hull points.
        let (model, hull) = rayon::join(
            || EnergyModel::new(hand, object, &params.energy),
            || {
                object.prepare_queries();
                init::hull_points(object, params.count.min(MAX_HULL_POINTS), params.seed)
            },
        );
        let model = model?;
        let approach = init::approach(hand, &model.space, &allowed)?;
        let warnings = size_warnings(hand, object, &approach)?;
        let hull = hull?;
        let dense = filter::dense_hand_samples(&model);
        Ok(ChainSetup {
            params: params.clone(),
            allowed,
            model,
            approach,
            warnings,
            hull,
            dense,
        })
    }

    /// The parameters it was built for.
    pub fn params(&self) -> &SynthParams {
        &self.params
    }

    /// The hand.
    pub fn hand(&self) -> &'a HandModel {
        self.model.hand
    }

    /// The object.
    pub fn object(&self) -> &'a ObjectModel {
        self.model.object
    }

    /// Synthesizes `chains` (a range of `0..params.count`), as [`synthesize_chains`].
    pub fn synthesize(
        &self,
        chains: std::ops::Range<usize>,
        progress: &(dyn Fn(usize, usize) + Sync),
        cancel: &AtomicBool,
    ) -> Result<SynthOutput> {
        let start = Instant::now();
        let params = &self.params;
        if chains.start > chains.end || chains.end > params.count {
            return Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!(
                    "chains {}..{} are not within the job's {} chains",
                    chains.start, chains.end, params.count
                ),
            ));
        }
        let (model, allowed, hull, dense) = (&self.model, &self.allowed, &self.hull, &self.dense);
        let (hand, object) = (model.hand, model.object);
        let approach = &self.approach;
        let requested = chains.len();
        let done = AtomicUsize::new(0);
        let cancelled = || cancel.load(Ordering::Relaxed);

        let results: Vec<Option<(GraspRecord, GraspMetrics)>> = chains
            .into_par_iter()
            .map_init(EnergyScratch::default, |scratch, i| {
                if cancelled() {
                    return None;
                }
                let mut rng = chain_rng(params.seed, i);
                let mut start = |rng: &mut ChaCha8Rng| {
                    let config = init::initial_config(
                        hand,
                        object,
                        &model.space,
                        approach,
                        &hull[i % hull.len()],
                        &params.init,
                        rng,
                    );
                    let contacts: Vec<usize> =
                        allowed.sample(rng, params.contacts).copied().collect();
                    sampler::ChainStart { config, contacts }
                };
                let judge = |config: &HandConfig, contacts: &[usize], energy: &EnergyTerms| {
                    filter::verdict(
                        model,
                        dense,
                        (&params.filter, &params.squeeze),
                        config,
                        contacts,
                        energy,
                    )
                };
                let chain = sampler::run_chain(
                    model,
                    &params.sampler,
                    allowed,
                    &mut start,
                    &mut rng,
                    scratch,
                    &judge,
                    &cancelled,
                )?;
                let out = filter::finish(model, dense, &params.filter, &params.squeeze, &chain);
                progress(done.fetch_add(1, Ordering::Relaxed) + 1, requested);
                Some(out)
            })
            .collect();

        let (grasps, metrics): (Vec<_>, Vec<_>) = results.into_iter().flatten().unzip();
        let passed = grasps
            .iter()
            .filter(|g: &&GraspRecord| g.passed_filter == Some(true))
            .count();
        let seconds = start.elapsed().as_secs_f64();
        Ok(SynthOutput {
            stats: SynthStats {
                requested,
                passed_filter: passed,
                seconds,
                grasps_per_second: passed as f64 / seconds.max(1e-9),
                cancelled: cancel.load(Ordering::Relaxed),
            },
            grasps,
            metrics,
            warnings: self.warnings.clone(),
        })
    }
}

/// Most object surface samples of the penetration term (`energy.object_samples`; DexGraspNet
/// uses 2 000): bounds the samples' memory and the farthest-point sampling before any work.
pub const MAX_OBJECT_SAMPLES: usize = 100_000;

/// Upper bound on `sampler.restarts`: beyond it a hopeless request would only burn time.
pub const MAX_RESTARTS: usize = 16;

/// The random generator of chain `index` of job `seed`.
pub fn chain_rng(seed: u64, index: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index as u64);
    rng
}

/// Candidate indices the request allows, sorted, checked against the contact count.
pub fn allowed_candidates(hand: &HandModel, params: &SynthParams) -> Result<Vec<usize>> {
    let invalid = |m: String| HoldfastError::new(ErrorKind::InvalidArgument, m);
    if hand.contact_candidates.is_empty() {
        return Err(HoldfastError::new(
            ErrorKind::InvalidHand,
            format!(
                "hand '{}' has no contact candidates (no collision geometry, or 0 candidates \
                 per link requested)",
                hand.name
            ),
        ));
    }
    let mut allowed: Vec<usize> = (0..hand.contact_candidates.len()).collect();
    if let Some(links) = &params.contact_links {
        let mut wanted = HashSet::new();
        for name in links {
            let link = hand.resolve_link_name(name)?;
            if !hand.contact_candidates.iter().any(|c| c.link == link) {
                return Err(invalid(format!(
                    "contact link '{name}' has no contact candidates (no collision geometry)"
                )));
            }
            wanted.insert(link);
        }
        allowed.retain(|&c| wanted.contains(&hand.contact_candidates[c].link));
    }
    if let Some(indices) = &params.contact_candidates {
        if let Some(bad) = indices
            .iter()
            .find(|&&i| i >= hand.contact_candidates.len())
        {
            return Err(invalid(format!(
                "contact candidate index {bad} is out of range (hand '{}' has {})",
                hand.name,
                hand.contact_candidates.len()
            )));
        }
        let wanted: HashSet<usize> = indices.iter().copied().collect();
        allowed.retain(|c| wanted.contains(c));
    }
    if params.contacts == 0 {
        return Err(invalid("contacts must be at least 1".into()));
    }
    if allowed.len() < params.contacts {
        return Err(invalid(format!(
            "{} contacts requested but only {} contact candidates are allowed",
            params.contacts,
            allowed.len()
        )));
    }
    Ok(allowed)
}

impl SynthParams {
    /// Checks every setting that does not need the hand or the object (count, sampler,
    /// squeeze, filter, initialisation), naming the first bad one; [`synthesize`] checks them
    /// again.
    pub fn validate(&self) -> Result<()> {
        check_params(self)
    }
}

fn check_params(params: &SynthParams) -> Result<()> {
    let invalid = |m: String| Err(HoldfastError::new(ErrorKind::InvalidArgument, m));
    if params.count == 0 {
        return invalid("count must be at least 1".into());
    }
    if params.count > MAX_COUNT {
        return invalid(format!(
            "count {} exceeds the maximum of {MAX_COUNT} grasps per call",
            params.count
        ));
    }
    let s = &params.sampler;
    let positive = [
        ("sampler.step_size", s.step_size),
        ("sampler.temperature", s.temperature),
        ("sampler.step_decay", s.step_decay),
        ("sampler.temperature_decay", s.temperature_decay),
        ("sampler.temperature_period", s.temperature_period),
        ("sampler.step_period", s.step_period),
    ];
    require_positive(&positive)?;
    let m = &s.margin_refinement;
    require_non_negative(&[
        ("sampler.refine_tolerance", s.refine_tolerance),
        ("sampler.noise", s.noise),
        ("sampler.margin_refinement.friction", m.friction),
        ("sampler.margin_refinement.weight", m.weight),
    ])?;
    if s.attempts == 0 {
        return invalid("sampler.attempts must be at least 1".into());
    }
    if s.restarts > MAX_RESTARTS {
        return invalid(format!(
            "sampler.restarts must be at most {MAX_RESTARTS}, got {}",
            s.restarts
        ));
    }
    let unit = [
        ("sampler.langevin_probability", s.langevin_probability),
        ("sampler.rmsprop_decay", s.rmsprop_decay),
    ];
    for (name, v) in unit {
        if !(0.0..=1.0).contains(&v) {
            return invalid(format!("{name} must be in [0, 1], got {v:?}"));
        }
    }
    if !m.target.is_finite() {
        return invalid(format!(
            "sampler.margin_refinement.target must be finite, got {:?}",
            m.target
        ));
    }
    let samples = params.energy.object_samples;
    if !(1..=MAX_OBJECT_SAMPLES).contains(&samples) {
        return invalid(format!(
            "energy.object_samples must be 1 to {MAX_OBJECT_SAMPLES}, got {samples}"
        ));
    }
    params.squeeze.validate()?;
    if let Some(min) = params.filter.min_squeeze_margin
        && !min.is_finite()
    {
        return invalid(format!(
            "filter.min_squeeze_margin must be finite, got {min:?}"
        ));
    }
    if let Some(max) = params.filter.max_load_rotation_deg
        && !(max.is_finite() && max > 0.0)
    {
        return invalid(format!(
            "filter.max_load_rotation_deg must be finite and positive, got {max:?}"
        ));
    }
    let i = &params.init;
    if !(i.distance_min >= 0.0 && i.distance_max >= i.distance_min && i.distance_max.is_finite()) {
        return invalid(format!(
            "init distances must satisfy 0 ≤ distance_min ≤ distance_max, got {:?} and {:?}",
            i.distance_min, i.distance_max
        ));
    }
    Ok(())
}

/// Checks that every named setting is finite and positive, naming the first that is not.
pub(crate) fn require_positive(settings: &[(&str, f64)]) -> Result<()> {
    match settings.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
        Some((name, v)) => Err(HoldfastError::new(
            ErrorKind::InvalidArgument,
            format!("{name} must be finite and positive, got {v:?}"),
        )),
        None => Ok(()),
    }
}

/// Checks that every named setting is finite and ≥ 0, naming the first that is not.
pub(crate) fn require_non_negative(settings: &[(&str, f64)]) -> Result<()> {
    match settings.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
        Some((name, v)) => Err(HoldfastError::new(
            ErrorKind::InvalidArgument,
            format!("{name} must be finite and ≥ 0, got {v:?}"),
        )),
        None => Ok(()),
    }
}

/// Refuses an object more than 50× smaller or larger than the hand (a unit mistake such as a
/// mesh in millimetres); warns beyond 10×.
fn size_warnings(
    hand: &HandModel,
    object: &ObjectModel,
    approach: &Approach,
) -> Result<Vec<String>> {
    let object_size = object.characteristic_length();
    let hand_size = approach.reach;
    let ratio = object_size / hand_size;
    let describe = format!(
        "object characteristic length {object_size:.4} m vs hand '{}' reach {hand_size:.4} m",
        hand.name
    );
    if !(1.0 / 50.0..=50.0).contains(&ratio) {
        return Err(HoldfastError::new(
            ErrorKind::InvalidArgument,
            format!(
                "{describe}: the object is {ratio:.3}× the hand's size; is the mesh in the wrong unit (mm instead of m)?"
            ),
        ));
    }
    if !(1.0 / 10.0..=10.0).contains(&ratio) {
        return Ok(vec![format!(
            "{describe}: the object is {ratio:.3}× the hand's size; grasps may be poor"
        )]);
    }
    Ok(Vec::new())
}
