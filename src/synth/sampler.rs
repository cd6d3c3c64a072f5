//! One chain of the sampler (the seed's Algorithm 2) and its refinement.
//!
//! Annealing, step t = 0..steps: with probability ρ a Langevin proposal on H,
//! `x* = x − s·P∇E + s·σ·√(T/T₀)·ξ` with P the RMSProp preconditioner (per-coordinate
//! 1/√(mean ∇E²), so translation (m), rotation (rad) and joints (rad) each move by about s per
//! step whatever their units), ξ standard normal, the noise annealed with the temperature;
//! otherwise one contact slot is resampled among the allowed candidates not in use: with
//! probability `guided_switch_probability` weighted towards candidates touching and facing
//! the surface (estimated from the nearest object sample, no mesh query) and cancelling the
//! other contacts' normals (‖G n‖², sharper as T falls), else uniformly; a switch keeps the
//! configuration, so only its force-closure and distance terms are evaluated. With `attempts` > 1
//! a grasp anneals from several starts and refines only the lowest-energy end.
//! Either proposal is accepted with probability min(1, exp((E − E*)/T)) (plain Metropolis on
//! the energy, as the seed and DexGraspNet do: no proposal-density correction). The step size
//! and temperature decay geometrically (DexGraspNet: ×0.95 every 50 and 30 of 6 000 steps;
//! here the periods scale with `steps`). Refinement: `refine_steps` noise-free RMSProp steps
//! with contacts fixed and a step decaying linearly to a tenth, returning the lowest-energy
//! configuration met (a monotone line search stalls within a few steps on this non-smooth
//! energy: 1000 refinement steps changed nothing over 200). A grasp that still fails the filter
//! on force closure alone is then refined on the exact force-closure margin ([`MarginRefinement`]: the energy plus
//! a shortfall of the margin programme's s*, descended along its dual gradient) before a
//! restart is spent on it; on the benchmark (24 per case, seed 0) this rescued 4 of the
//! grasps three-finger, Allegro and Shadow failed, and refining every grasp on it moved no
//! hand's hold rate beyond noise (±3 of 256).

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::config::HandConfig;
use super::energy::{EnergyModel, EnergyScratch, EnergyTerms, MarginTerm};
use super::init::standard_normal;

/// Settings of the annealed sampler and the refinement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SamplerParams {
    /// Annealing steps per chain.
    pub steps: usize,
    /// Gradient-descent refinement steps with contacts fixed (at most; see `refine_patience`).
    pub refine_steps: usize,
    /// Refinement stops early once the lowest-energy configuration so far passes the
    /// acceptance filter and the lowest energy fell by less than `refine_tolerance` (relative)
    /// over the last `refine_patience` steps; 0 always runs `refine_steps`.
    pub refine_patience: usize,
    /// Relative energy decrease over `refine_patience` steps below which a passing grasp's
    /// refinement counts as stalled (dimensionless).
    pub refine_tolerance: f64,
    /// Annealing runs per grasp (≥ 1), each from its own start; only the lowest-energy one
    /// is refined and returned (costs `attempts × steps` evaluations; with 2 × 1500 instead
    /// of 1 × 3000 steps the pass rate stayed within noise on the box and mug fixtures).
    pub attempts: usize,
    /// A grasp whose refined result fails the acceptance filter is synthesized again from a
    /// new start (the chain's own random stream), up to this many times; the first passing
    /// result is returned, else the lowest-energy one. A failing grasp costs up to
    /// `1 + restarts` runs, so the pass rate rises to about 1 − (1 − p)^(1 + restarts) while
    /// passing grasps per second stay about the same; 0 disables.
    pub restarts: usize,
    /// Probability ρ of a Langevin move (else a contact switch).
    pub langevin_probability: f64,
    /// Initial step size s (m for translation, rad for rotation and joints, after RMSProp
    /// normalisation).
    pub step_size: f64,
    /// Step size multiplier per step period.
    pub step_decay: f64,
    /// Initial temperature T₀ (energy units).
    pub temperature: f64,
    /// Temperature multiplier per temperature period.
    pub temperature_decay: f64,
    /// Temperature period as a fraction of `steps` (DexGraspNet: 30 / 6000; default 0.01,
    /// so T ends at T₀·0.95¹⁰⁰ ≈ 0.006·T₀).
    pub temperature_period: f64,
    /// Step period as a fraction of `steps` (DexGraspNet: 50 / 6000; default 0.025, so the
    /// step ends at s·0.95⁴⁰ ≈ 0.13·s: short runs keep moving until refinement).
    pub step_period: f64,
    /// Langevin noise σ relative to the step size (dimensionless).
    pub noise: f64,
    /// RMSProp decay of the running mean of squared gradients.
    pub rmsprop_decay: f64,
    /// Probability that a contact switch draws among candidates near the surface and facing
    /// it (see `guided_switch_scale`) rather than uniformly.
    pub guided_switch_probability: f64,
    /// Height scale (m) of the guided switch: a candidate h above (or below) the surface is
    /// drawn with relative weight exp(−|h|/scale).
    pub guided_switch_scale: f64,
    /// How strongly a guided switch prefers candidates that cancel the other contacts'
    /// normals: the normal-cancellation residual ‖G n‖² enters the draw as
    /// exp(−cancellation·w_fc·‖G n‖²/T) (dimensionless; 0 ignores it).
    pub guided_switch_cancellation: f64,
    /// Whether a guided switch skips candidates on links another contact already uses (the
    /// uniform draw does not, so requests restricted to few links still work).
    pub distinct_contact_links: bool,
    /// The refinement on the exact force-closure margin that follows the estimate's.
    pub margin_refinement: MarginRefinement,
}

/// Settings of the refinement on the exact margin: after the estimate's refinement, descent on
/// the energy plus `weight · max(0, target − s*)`, with s* the margin programme's optimum at the
/// contacts and its dual gradient (a bilevel step: the lower level finds the best balanced
/// forces, the upper level moves the hand along ∂s*/∂H). Contacts stay fixed; its result is
/// kept only if it passes the filter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MarginRefinement {
    /// Descent steps at most (0 disables the stage).
    pub steps: usize,
    /// Which grasps it refines.
    pub grasps: MarginRefinementScope,
    /// Friction coefficient μ of the margin programme (dimensionless).
    pub friction: f64,
    /// Margin s* (N/N) at which the penalty vanishes; the stage stops early once its best
    /// configuration reaches it and passes the filter.
    pub target: f64,
    /// Weight of the shortfall (dimensionless, as the energy's weights).
    pub weight: f64,
}

/// Which grasps [`MarginRefinement`] refines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MarginRefinementScope {
    /// Only those whose estimate refinement fails the filter on force closure alone (the
    /// estimate or the squeeze's margin; a rescue before a restart): one failing on contact
    /// distance or penetration is not what the margin's gradient mends, and refining those
    /// too cost 12–25 % more synthesis CPU for one more passing grasp in 192 (Allegro and
    /// Shadow, four fixtures, 24 each).
    Failing,
    /// Every grasp (passing ones keep the refined pose only if it still passes).
    All,
}

impl MarginRefinement {
    /// The energy's shortfall term these settings descend on.
    pub fn term(&self) -> MarginTerm {
        MarginTerm {
            friction: self.friction,
            target: self.target,
            weight: self.weight,
        }
    }
}

impl Default for MarginRefinement {
    fn default() -> Self {
        Self {
            steps: 200,
            grasps: MarginRefinementScope::Failing,
            friction: crate::quality::DEFAULT_FRICTION,
            target: 0.3,
            weight: 2.0,
        }
    }
}

impl Default for SamplerParams {
    fn default() -> Self {
        Self {
            // 2 000 steps with up to 2 restarts: 14 % less CPU per passing grasp than 3 000
            // with 1 at the same pass rates (synth_eval 64, every fixture and shared hand).
            steps: 2000,
            refine_steps: 1000,
            refine_patience: 50,
            refine_tolerance: 0.01,
            attempts: 1,
            restarts: 2,
            langevin_probability: 0.85,
            step_size: 0.005,
            step_decay: 0.95,
            temperature: 18.0,
            temperature_decay: 0.95,
            temperature_period: 0.01,
            step_period: 0.025,
            noise: 1.0,
            rmsprop_decay: 0.98,
            guided_switch_probability: 0.9,
            guided_switch_scale: 0.005,
            guided_switch_cancellation: 1.0,
            distinct_contact_links: true,
            margin_refinement: MarginRefinement::default(),
        }
    }
}

/// The acceptance filter's verdict on a configuration, as the sampler acts on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Every threshold is met.
    Passes,
    /// Everything but force closure (the estimate or the squeeze's margin) is met: the
    /// margin refinement's case ([`MarginRefinementScope::Failing`]).
    FailsOnClosure,
    /// A geometric threshold fails (contact distance, penetration, joints): restart.
    FailsOnGeometry,
    /// Everything else is met but the squeeze would let the object turn too far under the
    /// trials' loads ([`super::FilterParams::max_load_rotation_deg`]): restart, as the
    /// margin does not measure stiffness.
    FailsOnLoad,
}

/// What one chain ends with.
#[derive(Debug, Clone)]
pub struct ChainResult {
    /// Final configuration.
    pub config: HandConfig,
    /// Final contact candidate indices.
    pub contacts: Vec<usize>,
    /// Final energy terms.
    pub energy: EnergyTerms,
    /// Accepted annealing proposals / annealing steps.
    pub acceptance: f64,
    /// Annealing-plus-refinement runs it took (1 + the restarts used).
    pub runs: usize,
    /// Whether the result is the margin refinement's (else the estimate refinement's).
    pub margin_refined: bool,
}

/// Where a chain starts.
#[derive(Debug, Clone)]
pub struct ChainStart {
    /// Initial configuration (couplings satisfied).
    pub config: HandConfig,
    /// Initial contact candidate indices (distinct, among the allowed ones).
    pub contacts: Vec<usize>,
}

/// Runs one chain: `params.attempts` annealing runs from starts drawn by `start`, switching
/// contacts among `allowed` candidate indices, then the refinement of the lowest-energy one,
/// which stops early when it stalls on a configuration `judge` passes (the acceptance
/// filter's [`Verdict`] on configuration, contacts, energy terms), and the margin refinement
/// of a result that fails on force closure alone; all again from a new start, up to
/// `params.restarts` times, while the result fails. `None` if `cancelled` turns true.
#[allow(clippy::too_many_arguments)]
pub fn run_chain(
    model: &EnergyModel<'_>,
    params: &SamplerParams,
    allowed: &[usize],
    start: &mut dyn FnMut(&mut ChaCha8Rng) -> ChainStart,
    rng: &mut ChaCha8Rng,
    scratch: &mut EnergyScratch,
    judge: &dyn Fn(&HandConfig, &[usize], &EnergyTerms) -> Verdict,
    cancelled: &dyn Fn() -> bool,
) -> Option<ChainResult> {
    let mut lowest: Option<ChainResult> = None;
    for run in 1..=1 + params.restarts {
        let (mut result, passed) = run_once(
            model, params, allowed, start, rng, scratch, judge, cancelled,
        )?;
        result.runs = run;
        if passed {
            return Some(result);
        }
        if lowest
            .as_ref()
            .is_none_or(|l| result.energy.total < l.energy.total)
        {
            lowest = Some(result);
        }
    }
    lowest.map(|l| ChainResult {
        runs: 1 + params.restarts,
        ..l
    })
}

/// One annealing-plus-refinement run of [`run_chain`], and whether its result passes.
#[allow(clippy::too_many_arguments)]
fn run_once(
    model: &EnergyModel<'_>,
    params: &SamplerParams,
    allowed: &[usize],
    start: &mut dyn FnMut(&mut ChaCha8Rng) -> ChainStart,
    rng: &mut ChaCha8Rng,
    scratch: &mut EnergyScratch,
    judge: &dyn Fn(&HandConfig, &[usize], &EnergyTerms) -> Verdict,
    cancelled: &dyn Fn() -> bool,
) -> Option<(ChainResult, bool)> {
    let mut best: Option<Annealed> = None;
    for _ in 0..params.attempts {
        let first = start(rng);
        let annealed = anneal(model, params, allowed, first, rng, scratch, cancelled)?;
        if best
            .as_ref()
            .is_none_or(|b| annealed.energy.total < b.energy.total)
        {
            best = Some(annealed);
        }
    }
    let Annealed {
        mut config,
        contacts,
        mut energy,
        mut grad,
        mut ema,
        accepted,
    } = best.expect("at least one attempt");
    let n = model.coordinates();
    let free = free_coordinates(model);
    let mut delta = vec![0.0; n];
    let step_period = ((params.step_period * params.steps as f64).round() as usize).max(1);

    // Refinement: noise-free RMSProp descent with contacts fixed and a decaying step,
    // keeping the lowest-energy configuration met (the energy is non-smooth — |d| kinks,
    // discrete samples — so a monotone line search stalls within a few steps).
    let start_step = params.step_size * params.step_decay.powi((params.steps / step_period) as i32);
    let mut best = (config.clone(), energy);
    // Lowest energy at the last stall check; a stalled refinement of a passing grasp stops
    // (the filter runs only then, and only once per configuration found passing or not).
    let mut checked_total = energy.total;
    let mut stopped_passing = false;
    for t in 0..params.refine_steps {
        if t % 64 == 0 && cancelled() {
            return None;
        }
        if params.refine_patience > 0 && t > 0 && t % params.refine_patience == 0 {
            let stalled =
                best.1.total > checked_total - params.refine_tolerance * checked_total.abs();
            checked_total = best.1.total;
            if stalled && judge(&best.0, &contacts, &best.1) == Verdict::Passes {
                stopped_passing = true;
                break;
            }
        }
        let step = start_step * (1.0 - 0.9 * t as f64 / params.refine_steps as f64);
        let moment = (&mut ema[..], params.rmsprop_decay);
        descend(model, &mut config, &grad, moment, (&free, step), &mut delta);
        energy = model.evaluate(&config, &contacts, scratch, Some(&mut grad));
        if energy.total < best.1.total {
            best = (config.clone(), energy);
        }
    }
    let (mut config, mut energy) = best;
    // A refinement that stopped early has just measured its result passing.
    let verdict = if stopped_passing {
        Verdict::Passes
    } else {
        judge(&config, &contacts, &energy)
    };
    let mut passed = verdict == Verdict::Passes;
    let mut margin_refined = false;
    let stage = &params.margin_refinement;
    let wanted = match stage.grasps {
        MarginRefinementScope::Failing => verdict == Verdict::FailsOnClosure,
        MarginRefinementScope::All => true,
    };
    if stage.steps > 0
        && wanted
        && let Some(refined) = refine_on_margin(
            model,
            stage,
            params.rmsprop_decay,
            (&config, &contacts),
            (ema, start_step),
            scratch,
            judge,
            cancelled,
        )?
    {
        (config, energy) = refined;
        passed = true;
        margin_refined = true;
    }
    Some((
        ChainResult {
            config,
            contacts,
            energy,
            acceptance: if params.steps > 0 {
                accepted as f64 / params.steps as f64
            } else {
                0.0
            },
            runs: 1,
            margin_refined,
        },
        passed,
    ))
}

/// The margin refinement ([`MarginRefinement`]) from `config`: noise-free RMSProp descent
/// (continuing the statistics `ema`, step decaying linearly from `start_step` to a tenth) on
/// the energy plus the margin shortfall, keeping the lowest objective met. Every
/// `MARGIN_CHECK_PERIOD` steps, a new best that reaches the target is offered to `judge`,
/// and the first that passes is returned; at the end the best is offered if it is new.
/// `Some(None)` when nothing it found passes; `None` when cancelled.
#[allow(clippy::too_many_arguments)]
fn refine_on_margin(
    model: &EnergyModel<'_>,
    stage: &MarginRefinement,
    rmsprop_decay: f64,
    (config, contacts): (&HandConfig, &[usize]),
    (mut ema, start_step): (Vec<f64>, f64),
    scratch: &mut EnergyScratch,
    judge: &dyn Fn(&HandConfig, &[usize], &EnergyTerms) -> Verdict,
    cancelled: &dyn Fn() -> bool,
) -> Option<Option<(HandConfig, EnergyTerms)>> {
    const MARGIN_CHECK_PERIOD: usize = 25;
    let term = stage.term();
    let n = model.coordinates();
    let free = free_coordinates(model);
    let mut config = config.clone();
    let mut grad = vec![0.0; n];
    let mut delta = vec![0.0; n];
    let mut evaluate = |config: &HandConfig, grad: &mut [f64]| {
        let energy = model.evaluate(config, contacts, scratch, Some(&mut *grad));
        let (margin, penalty) =
            model.margin_shortfall(config, contacts, &term, scratch, Some(grad));
        (energy, margin, energy.total + penalty)
    };
    let (energy, margin, objective) = evaluate(&config, &mut grad);
    // (configuration, energy, margin, objective) of the best met, and whether `judge` has
    // judged it (the start is the estimate refinement's result, already judged).
    let mut best = (config.clone(), energy, margin, objective);
    let mut judged = true;
    for t in 0..stage.steps {
        if t % 64 == 0 && cancelled() {
            return None;
        }
        if t > 0 && t % MARGIN_CHECK_PERIOD == 0 && !judged && best.2 >= stage.target {
            judged = true;
            if judge(&best.0, contacts, &best.1) == Verdict::Passes {
                return Some(Some((best.0, best.1)));
            }
        }
        let step = start_step * (1.0 - 0.9 * t as f64 / stage.steps as f64);
        let moment = (&mut ema[..], rmsprop_decay);
        descend(model, &mut config, &grad, moment, (&free, step), &mut delta);
        let (energy, margin, objective) = evaluate(&config, &mut grad);
        if objective < best.3 {
            best = (config.clone(), energy, margin, objective);
            judged = false;
        }
    }
    Some(
        (!judged && judge(&best.0, contacts, &best.1) == Verdict::Passes)
            .then_some((best.0, best.1)),
    )
}

/// Which of the energy's coordinates move: the root's six and the free joints (coupling
/// followers move with their leaders).
fn free_coordinates(model: &EnergyModel<'_>) -> Vec<bool> {
    (0..model.coordinates())
        .map(|k| k < 6 || model.space.free[k - 6])
        .collect()
}

/// One noise-free RMSProp step of the refinements: `ema` (the running mean of squared
/// gradients, decay `decay`) takes in `grad`, the `free` coordinates move by
/// −step·g/√ema, and the joints are projected back into the hand's joint space.
fn descend(
    model: &EnergyModel<'_>,
    config: &mut HandConfig,
    grad: &[f64],
    (ema, decay): (&mut [f64], f64),
    (free, step): (&[bool], f64),
    delta: &mut [f64],
) {
    for k in 0..grad.len() {
        ema[k] = decay * ema[k] + (1.0 - decay) * grad[k] * grad[k];
        delta[k] = if free[k] {
            -step * grad[k] / (ema[k].sqrt() + 1e-12)
        } else {
            0.0
        };
    }
    config.step(delta);
    model.space.project(&mut config.q);
}

/// An annealing run's end state, with the RMSProp statistics refinement continues from.
struct Annealed {
    config: HandConfig,
    contacts: Vec<usize>,
    energy: EnergyTerms,
    grad: Vec<f64>,
    ema: Vec<f64>,
    accepted: usize,
}

/// The annealed sampler from `start`.
fn anneal(
    model: &EnergyModel<'_>,
    params: &SamplerParams,
    allowed: &[usize],
    start: ChainStart,
    rng: &mut ChaCha8Rng,
    scratch: &mut EnergyScratch,
    cancelled: &dyn Fn() -> bool,
) -> Option<Annealed> {
    let ChainStart {
        mut config,
        mut contacts,
    } = start;
    let n = model.coordinates();
    let free = free_coordinates(model);
    let mut grad = vec![0.0; n];
    let mut energy = model.evaluate(&config, &contacts, scratch, Some(&mut grad));
    // The current configuration's contact-independent terms: a contact switch keeps the
    // configuration, so it only recomputes force closure and contact distance.
    let mut configuration_terms = scratch.configuration_terms().clone();
    let mut ema: Vec<f64> = grad.iter().map(|g| g * g).collect();
    let mut proposal_grad = vec![0.0; n];
    let mut delta = vec![0.0; n];
    let temperature_period =
        ((params.temperature_period * params.steps as f64).round() as usize).max(1);
    let step_period = ((params.step_period * params.steps as f64).round() as usize).max(1);
    let mut accepted = 0usize;
    let mut poses = Vec::new();
    let mut weights = Vec::new();

    for t in 0..params.steps {
        if t % 64 == 0 && cancelled() {
            return None;
        }
        let temperature = params.temperature
            * params
                .temperature_decay
                .powi((t / temperature_period) as i32);
        let step = params.step_size * params.step_decay.powi((t / step_period) as i32);
        let mut proposal = config.clone();
        let mut proposal_contacts = contacts.clone();
        let langevin =
            rng.random::<f64>() < params.langevin_probability || allowed.len() <= contacts.len();
        if langevin {
            let noise = params.noise * (temperature / params.temperature).sqrt();
            for k in 0..n {
                ema[k] = params.rmsprop_decay * ema[k]
                    + (1.0 - params.rmsprop_decay) * grad[k] * grad[k];
                delta[k] = if free[k] {
                    -step * grad[k] / (ema[k].sqrt() + 1e-12) + step * noise * standard_normal(rng)
                } else {
                    0.0
                };
            }
            proposal.step(&delta);
            model.space.project(&mut proposal.q);
        } else {
            let slot = rng.random_range(0..contacts.len());
            proposal_contacts[slot] = if rng.random::<f64>() < params.guided_switch_probability {
                guided_candidate(
                    model,
                    params,
                    allowed,
                    &config,
                    (&contacts, slot),
                    temperature,
                    &mut poses,
                    &mut weights,
                    rng,
                )
            } else {
                None
            }
            .unwrap_or_else(|| {
                loop {
                    let c = allowed[rng.random_range(0..allowed.len())];
                    if !contacts.contains(&c) {
                        break c;
                    }
                }
            });
        }
        let proposal_energy = if langevin {
            model.evaluate(
                &proposal,
                &proposal_contacts,
                scratch,
                Some(&mut proposal_grad),
            )
        } else {
            model.evaluate_contacts_of(
                &proposal,
                &proposal_contacts,
                &configuration_terms,
                scratch,
                Some(&mut proposal_grad),
            )
        };
        let accept = proposal_energy.total.is_finite()
            && (proposal_energy.total <= energy.total
                || rng.random::<f64>()
                    < ((energy.total - proposal_energy.total) / temperature).exp());
        if accept {
            if langevin {
                configuration_terms.clone_from(scratch.configuration_terms());
            }
            config = proposal;
            contacts = proposal_contacts;
            energy = proposal_energy;
            std::mem::swap(&mut grad, &mut proposal_grad);
            accepted += 1;
        }
    }

    Some(Annealed {
        config,
        contacts,
        energy,
        grad,
        ema,
        accepted,
    })
}

/// A contact candidate for slot `slot` of `contacts`, drawn with probability
/// ∝ exp(−|h|/scale)·max(0, −n_c·n_o)·exp(−w_fc‖G n‖²/T) among the allowed ones not in use
/// (nor, with `distinct_contact_links`, on a link another contact uses),
/// where h is the candidate's height above the object surface, n_c and n_o the candidate's
/// and the object's outward normals (both estimated from the nearest object sample), and
/// ‖G n‖² the normal-cancellation residual of the contacts with the candidate in the slot (the
/// others' normals from the object at their positions): candidates that touch the surface,
/// face it and oppose the other contacts' pushes, sharper as the temperature T falls. `None`
/// when no candidate is near the surface and facing it (the caller then draws uniformly).
#[allow(clippy::too_many_arguments)]
fn guided_candidate(
    model: &EnergyModel<'_>,
    params: &SamplerParams,
    allowed: &[usize],
    config: &HandConfig,
    (contacts, slot): (&[usize], usize),
    temperature: f64,
    poses: &mut Vec<nalgebra::Isometry3<f64>>,
    weights: &mut Vec<f64>,
    rng: &mut ChaCha8Rng,
) -> Option<usize> {
    let hand = model.hand;
    hand.forward_kinematics(&config.root_pose(), &config.q, poses)
        .expect("configuration has the hand's dof");
    let position = |c: usize| {
        let cand = &hand.contact_candidates[c];
        poses[cand.link] * cand.point
    };
    // G n of the other contacts, normals into the object (as the estimate takes them).
    let others: nalgebra::Vector6<f64> = contacts
        .iter()
        .enumerate()
        .filter(|&(i, _)| i != slot)
        .map(|(_, &c)| {
            let x = position(c);
            model.unit_wrench(&x, &-model.object.query(&x).normal.into_inner())
        })
        .sum();
    let sharpness = params.guided_switch_cancellation * model.weights.force_closure / temperature;
    // Log-weights first (−∞ for excluded candidates), shifted by their maximum so that the
    // sharp late-annealing weights do not all underflow.
    weights.clear();
    for &c in allowed {
        let cand = &hand.contact_candidates[c];
        let pose = &poses[cand.link];
        let x = pose * cand.point;
        // Two contacts on one link add little spread (the hinge) and often push the same
        // way; with this off, 37–54 of 64 grasps per case had two contacts on one link.
        let shares_link = params.distinct_contact_links
            && contacts
                .iter()
                .enumerate()
                .any(|(i, &o)| i != slot && hand.contact_candidates[o].link == cand.link);
        let log_weight = match model.nearest_sample_plane(&x) {
            Some((height, n)) if !contacts.contains(&c) && !shares_link => {
                let facing = -(pose.rotation * cand.normal).dot(&n);
                let residual = (others + model.unit_wrench(&x, &-n)).norm_squared();
                facing.max(0.0).ln()
                    - height.abs() / params.guided_switch_scale
                    - sharpness * residual
            }
            _ => f64::NEG_INFINITY,
        };
        weights.push(log_weight);
    }
    let top = weights.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if top == f64::NEG_INFINITY {
        return None;
    }
    let mut total = 0.0;
    for w in weights.iter_mut() {
        *w = (*w - top).exp();
        total += *w;
    }
    if total <= 0.0 {
        return None;
    }
    let mut pick = rng.random::<f64>() * total;
    for (&c, &w) in allowed.iter().zip(weights.iter()) {
        if w > 0.0 {
            if pick < w {
                return Some(c);
            }
            pick -= w;
        }
    }
    allowed
        .iter()
        .zip(weights.iter())
        .rev()
        .find(|(_, w)| **w > 0.0)
        .map(|(c, _)| *c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hand::{HandLoadOptions, HandModel};
    use crate::mesh::ObjectModel;
    use crate::synth::{EnergyParams, InitParams, chain_rng, init};

    /// The three-finger fixture hand and the fixture sphere.
    fn three_finger_and_sphere() -> (HandModel, ObjectModel) {
        let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let hand = HandModel::load(
            root.join("fixtures/hands/three_finger.urdf"),
            &HandLoadOptions::default(),
        )
        .unwrap();
        let object = ObjectModel::load(&root.join("fixtures/objects/sphere.obj")).unwrap();
        (hand, object)
    }

    /// The margin refinement climbs the exact margin: from annealed three-finger grasps on the
    /// sphere whose candidate contacts have s* below the target, the best configuration it
    /// reaches has a higher s* with the shortfall weighted than the same descent with weight 0
    /// (the energy alone also moves s*, so only the difference shows the dual gradient at
    /// work; with its sign flipped the difference turns negative).
    #[test]
    fn margin_refinement_raises_the_exact_margin() {
        let (hand, object) = three_finger_and_sphere();
        let model = EnergyModel::new(&hand, &object, &EnergyParams::default()).unwrap();
        let allowed: Vec<usize> = (0..hand.contact_candidates.len()).collect();
        let approach = init::approach(&hand, &model.space, &allowed).unwrap();
        let hull = init::hull_points(&object, 8, 3).unwrap();
        let params = SamplerParams {
            steps: 300,
            ..SamplerParams::default()
        };
        let weighted = MarginRefinement {
            target: 0.6,
            weight: 5.0,
            ..MarginRefinement::default()
        };
        let mut scratch = EnergyScratch::default();
        let mut gains = Vec::new();
        for (i, hull_point) in hull.iter().enumerate() {
            let mut rng = chain_rng(21, i);
            let config = init::initial_config(
                &hand,
                &object,
                &model.space,
                &approach,
                hull_point,
                &InitParams::default(),
                &mut rng,
            );
            let contacts: Vec<usize> = allowed[..3].iter().map(|c| c + 7 * i % 5).collect();
            let start = ChainStart { config, contacts };
            let annealed = anneal(
                &model,
                &params,
                &allowed,
                start,
                &mut rng,
                &mut scratch,
                &|| false,
            )
            .unwrap();
            let margin_of = |config: &HandConfig| {
                let mut own = EnergyScratch::default();
                let term = weighted.term();
                model.evaluate(config, &annealed.contacts, &mut own, None);
                model
                    .margin_shortfall(config, &annealed.contacts, &term, &mut own, None)
                    .0
            };
            let before = margin_of(&annealed.config);
            if !(before > -0.9 && before < weighted.target - 0.1) {
                continue;
            }
            // `judge` refuses everything, so the stage ends on its best configuration and
            // offers it: `seen` is that configuration's s*.
            let best_margin = |stage: &MarginRefinement| {
                let seen = std::cell::Cell::new(f64::NAN);
                let judge = |config: &HandConfig, _: &[usize], _: &EnergyTerms| {
                    seen.set(margin_of(config));
                    Verdict::FailsOnClosure
                };
                let refined = refine_on_margin(
                    &model,
                    stage,
                    params.rmsprop_decay,
                    (&annealed.config, &annealed.contacts),
                    (annealed.ema.clone(), params.step_size * 0.1),
                    &mut EnergyScratch::default(),
                    &judge,
                    &|| false,
                );
                assert_eq!(refined, Some(None));
                seen.get()
            };
            let unweighted = MarginRefinement {
                weight: 0.0,
                ..weighted
            };
            gains.push(best_margin(&weighted) - best_margin(&unweighted));
        }
        assert!(
            gains.len() >= 3,
            "only {} grasps below the target",
            gains.len()
        );
        let mean = gains.iter().sum::<f64>() / gains.len() as f64;
        assert!(
            mean > 0.01 && gains.iter().all(|&g| g > -0.005),
            "s* gained {mean} on average over the energy alone: {gains:?}"
        );
    }

    /// Guided switches return unused allowed candidates that face the surface, and are much
    /// nearer to it than uniformly drawn ones.
    #[test]
    fn guided_switch_prefers_candidates_near_and_facing_the_surface() {
        let (hand, object) = three_finger_and_sphere();
        let model = EnergyModel::new(&hand, &object, &EnergyParams::default()).unwrap();
        let params = SamplerParams::default();
        let allowed: Vec<usize> = (0..hand.contact_candidates.len()).collect();
        let approach = init::approach(&hand, &model.space, &allowed).unwrap();
        let hull = init::hull_points(&object, 4, 3).unwrap();
        let (mut poses, mut weights) = (Vec::new(), Vec::new());
        let height = |poses: &[nalgebra::Isometry3<f64>], c: usize| {
            let cand = &hand.contact_candidates[c];
            object
                .signed_distance(&(poses[cand.link] * cand.point))
                .abs()
        };
        let (mut guided, mut uniform) = (Vec::new(), Vec::new());
        for (i, hull_point) in hull.iter().enumerate() {
            let mut rng = chain_rng(5, i);
            let mut config = init::initial_config(
                &hand,
                &object,
                &model.space,
                &approach,
                hull_point,
                &InitParams::default(),
                &mut rng,
            );
            // Grasp centre on the surface, so that some candidates touch it.
            let centre = config.rotation * approach.centre.coords + config.translation;
            config.translation += hull_point.0.coords - centre;
            let contacts = vec![allowed[0], allowed[1]];
            for _ in 0..50 {
                let Some(c) = guided_candidate(
                    &model,
                    &params,
                    &allowed,
                    &config,
                    (&contacts, 0),
                    params.temperature,
                    &mut poses,
                    &mut weights,
                    &mut rng,
                ) else {
                    continue;
                };
                assert!(!contacts.contains(&c) && allowed.contains(&c));
                let cand = &hand.contact_candidates[c];
                let x = poses[cand.link] * cand.point;
                let (_, n) = model.nearest_sample_plane(&x).expect("near the surface");
                assert!((poses[cand.link].rotation * cand.normal).dot(&n) < 0.0);
                guided.push(height(&poses, c));
                uniform.push(height(&poses, allowed[rng.random_range(0..allowed.len())]));
            }
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        assert!(guided.len() >= 100, "guided draws: {}", guided.len());
        assert!(
            mean(&guided) < 0.5 * mean(&uniform),
            "guided {} m vs uniform {} m",
            mean(&guided),
            mean(&uniform)
        );
    }
}
