//! One trial from the squeezed state: a load along one direction until the trial's end, a
//! violation of the hold limits, or an early end.

use std::collections::VecDeque;
use std::sync::atomic::AtomicBool;

use nalgebra::{Point3, UnitQuaternion, Vector3};
use rapier3d_f64::prelude::PhysicsPipeline;

use crate::sim::protocol::{Hold, ProtocolParams};
use crate::sim::world::Scene;
use crate::sim::{TrialEnd, TrialResult};

use super::early_end::EarlyEnd;
use super::phase::{Direction, check_cancel};

pub(crate) struct TrialRun {
    pub result: TrialResult,
    pub steps: usize,
    pub unstable: bool,
    /// The world where the trial ended.
    pub end: Scene,
}

/// Where a trial measures the object's motion from, and the drop limit of the protocols that
/// limit the vertical drop (m).
pub(crate) struct TrialFrame {
    /// The object's centre of mass and orientation the hold limits are measured from (the
    /// trial's start, or the object's pose before any simulation).
    pub reference: Option<(Point3<f64>, UnitQuaternion<f64>)>,
    /// The vertical drop limit (m).
    pub max_drop_m: f64,
}

/// One trial from the squeezed snapshot: the load along `direction` (gravity on the world, or a
/// force on the object alone: [`Shape`](crate::sim::protocol::Shape)) until the trial's end,
/// until the hold criterion is violated at a check (then the trial has failed and stops), or
/// until an early end holds it: the object at rest or its drift bounded.
pub(crate) fn run_trial(
    squeezed: &Scene,
    direction: Direction,
    params: &ProtocolParams,
    frame: &TrialFrame,
    cancel: &AtomicBool,
) -> crate::error::Result<TrialRun> {
    let shape = params.protocol.shape();
    let dir = Vector3::from(direction.vector());
    let mut scene = squeezed.clone();
    let mut pipeline = PhysicsPipeline::new();
    let (com0, rot0) = frame
        .reference
        .unwrap_or_else(|| (scene.object_com(), scene.object_rotation()));
    let load = dir * params.trials.gravity_m_s2;
    let gravity = if shape.load_on_hand {
        load
    } else {
        scene.push_object(load * scene.object_mass());
        Vector3::zeros()
    };
    let max_rotation = params.trials.max_rotation_deg.to_radians();
    let check_steps = params.check_steps();
    let total_steps = params.trial_steps();
    // The support force is averaged over the last tenth of the trial: single steps carry
    // stick–slip noise that averages out.
    let average_steps = (total_steps / 10).max(1);
    let average_from = total_steps - average_steps;
    let mut support = Vector3::zeros();
    let mut support_steps = 0usize;
    let mut early = EarlyEnd::new(params, total_steps, com0, rot0);
    // With an early end the trial may end at any step: the last tenth's forces are
    // kept in a ring.
    let mut recent_support: VecDeque<Vector3<f64>> = VecDeque::new();
    let mut steps = 0;
    let mut ended = TrialEnd::FullTime;
    let (mut displacement, mut rotation) = (0.0, 0.0);
    for step in 0..total_steps {
        check_cancel(cancel, step)?;
        steps += 1;
        if !scene.step(&mut pipeline, gravity, params) {
            ended = TrialEnd::Unstable;
            break;
        }
        let com = scene.object_com();
        let rot = scene.object_rotation();
        let moved = com - com0;
        displacement = moved.norm();
        rotation = rot0.angle_to(&rot);
        let last = step + 1 == total_steps;
        let violated = (steps % check_steps == 0 || last)
            && match shape.hold {
                Hold::Pose => {
                    displacement >= params.trials.max_displacement_m || rotation >= max_rotation
                }
                // the vertical drop of the centre of mass
                Hold::VerticalDrop => -moved.z >= frame.max_drop_m,
                Hold::Contact => last && !scene.hand_within(params.trials.contact_remains_m),
            };
        if violated {
            ended = TrialEnd::Violated;
            break;
        }
        let record_support = step >= average_from || early.enabled();
        if record_support {
            let force = scene.support_force();
            if step >= average_from {
                support += force;
                support_steps += 1;
            }
            if early.enabled() {
                if recent_support.len() == average_steps {
                    recent_support.pop_front();
                }
                recent_support.push_back(force);
            }
        }
        if let Some(end) = early.end_at(steps, com, rot, displacement, rotation) {
            ended = end;
            break;
        }
    }
    let contact_force = if matches!(ended, TrialEnd::AtRest | TrialEnd::DriftBounded) {
        recent_support.iter().sum::<Vector3<f64>>() / recent_support.len().max(1) as f64
    } else {
        support / support_steps.max(1) as f64
    };
    let held = matches!(
        ended,
        TrialEnd::AtRest | TrialEnd::DriftBounded | TrialEnd::FullTime
    );
    Ok(TrialRun {
        result: TrialResult {
            direction,
            displacement_m: displacement,
            rotation_deg: rotation.to_degrees(),
            held,
            steps,
            ended,
            contact_force_n: contact_force.into(),
        },
        steps,
        unstable: ended == TrialEnd::Unstable,
        end: scene,
    })
}
