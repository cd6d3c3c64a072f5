//! One grasp through a protocol: pre-check, squeeze, release, trials, evidence. Each phase is a
//! function that returns its [`Failure`] (the reason and the [`Phase`]); [`validate_one`] runs
//! them in order and writes the result.

mod early_end;
mod evidence;
mod phase;
mod precheck;
mod squeeze;
mod trial;

use std::sync::atomic::AtomicBool;

use nalgebra::{Isometry3, Point3, UnitQuaternion};
use rapier3d_f64::prelude::PhysicsPipeline;

use crate::error::Result;
use crate::grasp::{Approach, GraspRecord};
use crate::hand::{HandModel, KinematicState};

use super::protocol::{ProtocolParams, Sequence};
use super::world::{ObjectBody, Scene, SelfContactFilter};
use super::{FailureReason, GraspResult, SqueezeSource, StandIn};

use evidence::{contact_metrics, sim_contact};
use phase::Failure;
pub use phase::{Direction, Phase};
pub(crate) use precheck::link_proximities;
use precheck::self_penetration;
use squeeze::{approach, opened_pregrasp, release, squeeze, squeeze_targets};
use trial::{TrialFrame, run_trial};

/// What the batch shares: the hand, the object's simulation body, and the scaling of the
/// quality metrics.
pub(crate) struct Context<'a> {
    pub hand: &'a HandModel,
    pub object: ObjectBody,
    pub characteristic_length: f64,
    pub params: &'a ProtocolParams,
    /// Set when the batch is cancelled; every step loop looks at it.
    pub cancel: &'a AtomicBool,
}

/// The trial directions of a protocol: six (±x, ±y, ±z) or −z alone.
pub(crate) fn trial_directions(params: &ProtocolParams) -> &'static [Direction] {
    if params.protocol.shape().six_directions {
        &Direction::ALL
    } else {
        &[Direction::MinusZ]
    }
}

/// A grasp as the phases need it: root pose, configuration, kinematic state and the links near
/// the object at the grasp pose, and the squeeze targets.
struct Posed {
    root: Isometry3<f64>,
    q: Vec<f64>,
    state: KinematicState,
    squeeze: Vec<f64>,
    /// The record's pregrasp, where it has one.
    pregrasp: Option<Vec<f64>>,
}

/// The world the trials start from, and the object pose they measure from (`None`: each
/// trial's start).
struct Start {
    scene: Scene,
    reference: Option<(Point3<f64>, UnitQuaternion<f64>)>,
}

/// The way to the trials: `Err` for bad input, `Ok(Err)` when the grasp failed on the way.
type Reached = Result<std::result::Result<Start, Failure>>;

/// Runs the protocol on one grasp. `Err` only for bad input (unknown joints) or cancellation.
pub(crate) fn validate_one(ctx: &Context, grasp: &GraspRecord) -> Result<GraspResult> {
    let (hand, params) = (ctx.hand, ctx.params);
    let (root, q) = grasp.configuration(hand)?;
    let Approach {
        pregrasp,
        squeeze: record_squeeze,
    } = grasp.approach(hand)?;
    let mut state = hand.new_state();
    hand.update_state(&root, &q, &mut state)?;
    let near = link_proximities(
        hand,
        &ctx.object.shape,
        &state.link_poses,
        params.squeeze.squeeze_contact_distance_m,
    );
    let mut result = GraspResult {
        success: false,
        failure_reason: None,
        failed_trial: None,
        max_penetration_m: near.iter().map(|p| -p.distance).fold(0.0_f64, f64::max),
        squeeze_targets: Vec::new(),
        squeezed_joints: Vec::new(),
        object_mass_kg: 0.0,
        trials: Vec::new(),
        contacts: Vec::new(),
        metrics: None,
        steps: 0,
        stand_ins: Vec::new(),
        squeeze_source: None,
        squeeze_imbalance: None,
        max_loop_gap_m: None,
    };
    // The anchors' protocols squeeze to the record's squeeze where it has one (the rule
    // stands in otherwise); `six_axis_gravity` and `drop` do from v9 on.
    let sequence = params.protocol.shape().sequence;
    let anchor_squeeze = matches!(sequence, Sequence::Approach | Sequence::StartSqueezed);
    let takes_record_squeeze =
        anchor_squeeze || (sequence == Sequence::SqueezeRelease && params.squeeze.record_squeeze);
    let squeeze = match record_squeeze {
        Some(targets) if takes_record_squeeze => {
            result.squeeze_source = Some(SqueezeSource::Record);
            targets
        }
        _ => {
            if anchor_squeeze {
                result.stand_ins.push(StandIn::SqueezeRule);
            }
            if sequence != Sequence::StaticHand {
                result.squeeze_source = Some(SqueezeSource::Rule);
            }
            squeeze_targets(hand, &state, &q, &near, params)
        }
    };
    let posed = Posed {
        root,
        q,
        state,
        squeeze,
        pregrasp,
    };
    let mut pipeline = PhysicsPipeline::new();
    let reached = match sequence {
        Sequence::SqueezeRelease => squeeze_and_release(ctx, &posed, &mut result, &mut pipeline),
        Sequence::Approach => approach_free_object(ctx, &posed, &mut result, &mut pipeline),
        Sequence::StartSqueezed | Sequence::StaticHand => start_free(ctx, &posed, &mut result),
    }?;
    let start = match reached {
        Ok(start) => start,
        Err(failure) => return Ok(failed(result, failure)),
    };
    if let Err(failure) = record_start(ctx, &start.scene, &posed, &mut result) {
        return Ok(failed(result, failure));
    }
    run_trials(ctx, &start, &mut result)?;
    result.success = result.failure_reason.is_none();
    Ok(result)
}

/// `six_axis_gravity` and `drop`: the pre-check at the grasp pose, the squeeze on the object
/// held fixed, the release.
fn squeeze_and_release(
    ctx: &Context,
    posed: &Posed,
    result: &mut GraspResult,
    pipeline: &mut PhysicsPipeline,
) -> Reached {
    let (hand, params) = (ctx.hand, ctx.params);
    if let Err(failure) = penetration_check(result, 0.0, params) {
        return Ok(Err(failure));
    }
    result.squeeze_targets = posed.squeeze.clone();
    let mut scene = Scene::build(
        hand,
        &ctx.object,
        &posed.root,
        &posed.q,
        &posed.squeeze,
        params,
    )?;
    let squeezed = squeeze(&mut scene, pipeline, params, &mut result.steps, ctx.cancel)?;
    note_loop_gap(result, &scene);
    if let Err(failure) = squeezed {
        return Ok(Err(failure));
    }
    // Evidence if the release fails; replaced by the released contact set otherwise.
    result.contacts = scene
        .contacts(params)
        .iter()
        .map(|c| sim_contact(hand, c, params))
        .collect();
    if result.contacts.is_empty() {
        return Ok(Err(Failure::without_phase(FailureReason::LostContact)));
    }
    result.squeeze_imbalance = crate::sim::net_force_ratio(&result.contacts);
    let released = release(&mut scene, pipeline, params, &mut result.steps, ctx.cancel)?;
    note_loop_gap(result, &scene);
    if let Err(failure) = released {
        return Ok(Err(failure));
    }
    Ok(Ok(Start {
        scene,
        reference: None,
    }))
}

/// `dexgraspbench`: the pre-check at the pregrasp (hand–object and hand–hand), then the hand
/// driven pregrasp → grasp → squeeze with the object free; hold is measured from the object's
/// pose before the approach.
fn approach_free_object(
    ctx: &Context,
    posed: &Posed,
    result: &mut GraspResult,
    pipeline: &mut PhysicsPipeline,
) -> Reached {
    let (hand, params) = (ctx.hand, ctx.params);
    let pregrasp = match &posed.pregrasp {
        Some(pregrasp) => pregrasp.clone(),
        None => {
            result.stand_ins.push(StandIn::OpenedPregrasp);
            opened_pregrasp(hand, &posed.q, &posed.squeeze, params)
        }
    };
    let mut at_pregrasp = hand.new_state();
    hand.update_state(&posed.root, &pregrasp, &mut at_pregrasp)?;
    result.max_penetration_m =
        link_proximities(hand, &ctx.object.shape, &at_pregrasp.link_poses, 0.0)
            .iter()
            .map(|p| -p.distance)
            .fold(0.0_f64, f64::max);
    let apart_at_grasp = SelfContactFilter::new(hand, &posed.state.link_poses);
    let self_depth = self_penetration(hand, &at_pregrasp.link_poses, &apart_at_grasp);
    if let Err(failure) = penetration_check(result, self_depth, params) {
        return Ok(Err(failure));
    }
    result.squeeze_targets = posed.squeeze.clone();
    let mut scene = Scene::build(hand, &ctx.object, &posed.root, &pregrasp, &pregrasp, params)?;
    scene.release_object(false);
    let reference = (scene.object_com(), scene.object_rotation());
    let legs = [(&pregrasp, &posed.q), (&posed.q, &posed.squeeze)];
    let approached = approach(
        &mut scene,
        pipeline,
        &legs,
        params,
        &mut result.steps,
        ctx.cancel,
    )?;
    note_loop_gap(result, &scene);
    if let Err(failure) = approached {
        return Ok(Err(failure));
    }
    Ok(Ok(Start {
        scene,
        reference: Some(reference),
    }))
}

/// `dexgraspnet` and `liu2021_drop`: the pre-check at the grasp pose, then the world as it
/// starts: the hand at its squeezed pose aiming there, or static at the grasp pose; the object
/// free.
fn start_free(ctx: &Context, posed: &Posed, result: &mut GraspResult) -> Reached {
    let params = ctx.params;
    if let Err(failure) = penetration_check(result, 0.0, params) {
        return Ok(Err(failure));
    }
    let start_q = if params.protocol.shape().sequence == Sequence::StaticHand {
        &posed.q
    } else {
        result.squeeze_targets = posed.squeeze.clone();
        &posed.squeeze
    };
    let mut scene = Scene::build(ctx.hand, &ctx.object, &posed.root, start_q, start_q, params)?;
    scene.release_object(false);
    let reference = (scene.object_com(), scene.object_rotation());
    Ok(Ok(Start {
        scene,
        reference: Some(reference),
    }))
}

/// The evidence of the trials' start: the object's mass, the joints and, after a squeeze or an
/// approach, the contact set and its metrics (without a contact our protocol's grasp has failed;
/// the anchors' own criterion decides theirs, in their trials).
fn record_start(
    ctx: &Context,
    start: &Scene,
    posed: &Posed,
    result: &mut GraspResult,
) -> std::result::Result<(), Failure> {
    let (hand, params) = (ctx.hand, ctx.params);
    let sequence = params.protocol.shape().sequence;
    result.object_mass_kg = start.object_mass();
    result.squeezed_joints = match sequence {
        Sequence::StaticHand => posed.q.clone(),
        _ => start.joint_values(),
    };
    if matches!(sequence, Sequence::SqueezeRelease | Sequence::Approach) {
        let raw = start.contacts(params);
        result.contacts = raw.iter().map(|c| sim_contact(hand, c, params)).collect();
        // The squeeze ended touching (checked there): the release let go of the object.
        if raw.is_empty() && sequence == Sequence::SqueezeRelease {
            return Err(Failure::lost_contact(Phase::Release));
        }
        if !raw.is_empty() {
            result.metrics = contact_metrics(&raw, start.object_com(), ctx);
        }
    }
    Ok(())
}

/// The trials, each from a clone of the start; the first that fails names the failure. The
/// protocols that start without a squeeze report the contacts that held the object at the end
/// of its −z trial (under its weight).
fn run_trials(ctx: &Context, start: &Start, result: &mut GraspResult) -> Result<()> {
    let (hand, params) = (ctx.hand, ctx.params);
    let without_squeeze = matches!(
        params.protocol.shape().sequence,
        Sequence::StartSqueezed | Sequence::StaticHand
    );
    let frame = TrialFrame {
        reference: start.reference,
        max_drop_m: match params.trials.max_drop_characteristic_lengths {
            l if l > 0.0 => l * ctx.characteristic_length,
            _ => params.trials.max_drop_m,
        },
    };
    for &direction in trial_directions(params) {
        let trial = run_trial(&start.scene, direction, params, &frame, ctx.cancel)?;
        result.steps += trial.steps;
        note_loop_gap(result, &trial.end);
        if !trial.result.held && result.failure_reason.is_none() {
            let phase = Phase::Trial(direction);
            let failure = if trial.unstable {
                Failure::unstable(phase)
            } else {
                Failure::slipped(phase)
            };
            result.failure_reason = Some(failure.reason);
            result.failed_trial = failure.phase;
        }
        if without_squeeze && direction == Direction::MinusZ && !trial.unstable {
            let raw = trial.end.contacts(params);
            result.contacts = raw.iter().map(|c| sim_contact(hand, c, params)).collect();
            result.metrics = contact_metrics(&raw, trial.end.object_com(), ctx);
        }
        result.trials.push(trial.result);
    }
    Ok(())
}

/// The pre-check: the hand's deepest penetration into the object (`result.max_penetration_m`)
/// or, where the protocol checks it, `self_depth` between hand links (m), beyond
/// `max_penetration_m` ⇒ `penetration`.
fn penetration_check(
    result: &GraspResult,
    self_depth: f64,
    params: &ProtocolParams,
) -> std::result::Result<(), Failure> {
    if result.max_penetration_m.max(self_depth) > params.squeeze.max_penetration_m {
        Err(Failure::without_phase(FailureReason::Penetration))
    } else {
        Ok(())
    }
}

/// Folds the largest loop gap `scene` has seen into `result` (hands with loops only).
fn note_loop_gap(result: &mut GraspResult, scene: &Scene) {
    if !scene.loops.is_empty() {
        let gap = result
            .max_loop_gap_m
            .unwrap_or(0.0)
            .max(scene.max_loop_gap_m);
        result.max_loop_gap_m = Some(gap);
    }
}

/// `result` failed by `failure`.
fn failed(mut result: GraspResult, failure: Failure) -> GraspResult {
    result.failure_reason = Some(failure.reason);
    result.failed_trial = failure.phase;
    result
}
