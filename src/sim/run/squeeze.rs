//! The squeeze and the release: the motors press past the grasp pose on the object held
//! fixed, then the object is freed and settles into the grasp, without load.

use std::sync::atomic::AtomicBool;

use nalgebra::Vector3;
use rapier3d_f64::prelude::PhysicsPipeline;

use crate::hand::{HandModel, JointKind, JointSpace, KinematicState};
use crate::sim::protocol::{ProtocolParams, SqueezeRule};

use super::phase::{Failure, Phase, check_cancel};
use super::precheck::LinkProximity;
use crate::sim::world::Scene;

/// Squeeze targets by the protocol's rule ([`SqueezeRule`]) from the grasp `q` and the links
/// `near` the object there; coupling followers then follow their leaders (with
/// `enforce_tendons`, the targets are projected onto the tendons' ranges) and limits clamp
/// everything.
pub(crate) fn squeeze_targets(
    hand: &HandModel,
    state: &KinematicState,
    q: &[f64],
    near: &[LinkProximity],
    params: &ProtocolParams,
) -> Vec<f64> {
    let rule = params.protocol.shape().squeeze_rule;
    let mut steps = vec![0.0; hand.dof()];
    for p in near {
        let inward = -p.object_normal;
        for &k in &hand.link_chains[p.link] {
            let joint = hand.dof_joint(k);
            let axis = state.joint_axes[k];
            let velocity = match joint.kind {
                JointKind::Prismatic => axis,
                _ => axis.cross(&(p.point - state.joint_anchors[k])),
            };
            steps[k] += match rule {
                // the cosine between the point's velocity and the inward normal
                SqueezeRule::Cosine => {
                    let speed = velocity.norm();
                    if speed > 1e-9 {
                        velocity.dot(&inward) / speed
                    } else {
                        0.0
                    }
                }
                // one unit step of −Jᵀn: the point's velocity along the inward normal
                SqueezeRule::JacobianTranspose => velocity.dot(&inward),
            };
        }
    }
    let mut targets: Vec<f64> = (0..hand.dof())
        .map(|k| match rule {
            SqueezeRule::Cosine => {
                let offset = match hand.dof_joint(k).kind {
                    JointKind::Prismatic => params.squeeze.squeeze_prismatic_m,
                    _ => params.squeeze.squeeze_revolute_rad,
                };
                q[k] + offset * steps[k].clamp(-1.0, 1.0)
            }
            SqueezeRule::JacobianTranspose => q[k] + steps[k],
        })
        .collect();
    honour_couplings_and_limits(hand, &mut targets, params);
    targets
}

/// `targets` with coupling followers following their leaders (with `enforce_tendons`,
/// projected onto the tendons' ranges), every joint within its limits, and closed loops
/// closed over their dependent joints.
pub(crate) fn honour_couplings_and_limits(
    hand: &HandModel,
    targets: &mut [f64],
    params: &ProtocolParams,
) {
    if params.motors.enforce_tendons {
        JointSpace::new(hand).project(targets);
    } else {
        hand.apply_couplings(targets);
    }
    for (k, t) in targets.iter_mut().enumerate() {
        let j = hand.dof_joint(k);
        *t = t.clamp(j.lower, j.upper);
    }
    // Motors on a loop's joints aim at a pose the loop admits, or they fight its joint.
    hand.close_loops(targets);
}

/// The squeeze: `settle_steps` steps of the motors pressing towards their targets, the object
/// held, no gravity. Counts its steps into `steps`.
pub(crate) fn squeeze(
    scene: &mut Scene,
    pipeline: &mut PhysicsPipeline,
    params: &ProtocolParams,
    steps: &mut usize,
    cancel: &AtomicBool,
) -> crate::error::Result<Result<(), Failure>> {
    for step in 0..params.settle_steps() {
        check_cancel(cancel, step)?;
        *steps += 1;
        if !scene.step(pipeline, Vector3::zeros(), params) {
            return Ok(Err(Failure::unstable(Phase::Squeeze)));
        }
    }
    Ok(Ok(()))
}

/// The release: the object becomes dynamic and settles into the grasp for `release_steps`,
/// still without gravity. A grasp that cannot even hold it then (unbalanced forces shove it
/// out) has slipped. Counts its steps into `steps`.
pub(crate) fn release(
    scene: &mut Scene,
    pipeline: &mut PhysicsPipeline,
    params: &ProtocolParams,
    steps: &mut usize,
    cancel: &AtomicBool,
) -> crate::error::Result<Result<(), Failure>> {
    scene.release_object(params.squeeze.release_cold_start);
    let com0 = scene.object_com();
    let rot0 = scene.object_rotation();
    for step in 0..params.release_steps() {
        check_cancel(cancel, step)?;
        *steps += 1;
        if !scene.step(pipeline, Vector3::zeros(), params) {
            return Ok(Err(Failure::unstable(Phase::Release)));
        }
        if (scene.object_com() - com0).norm() >= params.trials.max_displacement_m
            || rot0.angle_to(&scene.object_rotation())
                >= params.trials.max_rotation_deg.to_radians()
        {
            return Ok(Err(Failure::slipped(Phase::Release)));
        }
    }
    Ok(Ok(()))
}

/// The stand-in pregrasp of a record without one: the grasp opened by the squeeze's offsets,
/// 2·q − squeeze (each joint as far from the grasp as the squeeze, the other way), coupled and
/// within limits.
pub(crate) fn opened_pregrasp(
    hand: &HandModel,
    q: &[f64],
    squeeze: &[f64],
    params: &ProtocolParams,
) -> Vec<f64> {
    let mut pregrasp: Vec<f64> = q.iter().zip(squeeze).map(|(g, s)| 2.0 * g - s).collect();
    honour_couplings_and_limits(hand, &mut pregrasp, params);
    pregrasp
}

/// The approach (`dexgraspbench`): for each leg (from, to), `approach_waypoints` waypoints
/// `from + (to − from)·w/W` (w = 1 … W), each held for `waypoint_steps`, the object free and no
/// load. Counts its steps into `steps`.
pub(crate) fn approach(
    scene: &mut Scene,
    pipeline: &mut PhysicsPipeline,
    legs: &[(&Vec<f64>, &Vec<f64>)],
    params: &ProtocolParams,
    steps: &mut usize,
    cancel: &AtomicBool,
) -> crate::error::Result<Result<(), Failure>> {
    let waypoints = params.squeeze.approach_waypoints;
    for (from, to) in legs {
        for w in 1..=waypoints {
            let share = w as f64 / waypoints as f64;
            let targets: Vec<f64> = from
                .iter()
                .zip(to.iter())
                .map(|(a, b)| a + (b - a) * share)
                .collect();
            scene.set_motor_targets(&targets);
            for step in 0..params.waypoint_steps() {
                check_cancel(cancel, step)?;
                *steps += 1;
                if !scene.step(pipeline, Vector3::zeros(), params) {
                    return Ok(Err(Failure::unstable(Phase::Approach)));
                }
            }
        }
    }
    Ok(Ok(()))
}
