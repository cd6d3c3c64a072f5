//! The hand driven as its file says (`MotorParams::file_actuation`): the file's actuators, in
//! MuJoCo's affine form ([`crate::hand::Actuator`]), instead of the protocol's motor on every
//! joint.
//!
//! - An actuator on a joint is part of that joint's motor. Without its force clamp, a
//!   joint's file forces are affine in q and q̇: Σ gear·(gain·ctrl + b₀ + b₁·gear·q +
//!   b₂·gear·q̇) from its actuators, plus its spring −k (q − springref), so the joint's Rapier
//!   motor is that PD: stiffness −Σ b₁ gear² + k, damping −Σ b₂ gear² + the file's damping,
//!   and the target where the force vanishes; its force limit is the sum of the actuators'
//!   (unlimited when one is). Constant-force actuators alone (b₁ = 0, no spring) push with
//!   their force through a spring so soft that its far target, re-aimed every step, leaves the
//!   force constant.
//! - An actuator on a fixed tendon pulls its length L = gear Σ cₖ qₖ: its force
//!   F = clamp(gain·ctrl + b₀ + b₁ L + b₂ L̇, force range) is recomputed every step and its
//!   joint torques gear cₖ F are added to the joints' motors (a shift of the target by τ/K
//!   where the motor has stiffness K, else a constant force), since one PD per joint cannot
//!   couple the joints as the tendon does. From v11 (`implicit_coupled_tendons`), a tendon
//!   whose joints all follow one leader through linear couplings (the 2F-85's and the
//!   linkage fixture's drivers) is an actuator on that leader's joint instead, with the same
//!   forces, and its stiffness and damping join the leader's implicit PD.
//! - Joints no actuator drives are passive: their spring, if any, and the file's damping.
//!   Followers of linear couplings are held to their leaders by the coupling, a constraint
//!   between the two coordinates (actuators on them still pull); followers of non-linear
//!   joint equalities keep the protocol's motor aimed at their leaders' targets; a loop's
//!   dependent joints are carried by the loop ([`JointDrive`]).
//! - Controls. The protocol's phases give joint targets (the squeeze's, the approach's
//!   waypoints); every actuator takes the control that makes it exert, at the grasp, the
//!   force `crate::hand`'s drive rule gives towards the targets ([`Actuator::force_towards`]):
//!   a servo's zero-force length is then the targets', a constant-force actuator matches the
//!   protocol's motor torques along its moment arms.

use rapier3d_f64::prelude::*;

use crate::hand::{Actuator, HandModel, JointDrive, JointKind, JointSpring, Transmission};
use crate::sim::protocol::ProtocolParams;

use super::Scene;
use super::joints::{DofMotor, joint_axis};

/// Stiffness of the spring a constant force rides on, re-aimed every step (N·m/rad or N/m):
/// within a step a joint moves milliradians, which changes the force by microneutons.
const CONSTANT_FORCE_STIFFNESS: f64 = 1e-3;

/// A joint's motor as the file drives it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct JointMotor {
    stiffness: f64,
    damping: f64,
    target: f64,
    /// Force or torque limit (N or N·m); ∞ when unlimited.
    max_force: f64,
    /// With no stiffness: a constant force (N or N·m) from constant-force actuators.
    constant: f64,
}

/// How the file drives the hand.
#[derive(Debug, Clone)]
pub(crate) struct FileDrive {
    /// Per configuration index: the joint's kind and spring.
    joints: Vec<(JointKind, Option<JointSpring>)>,
    actuators: Vec<Actuator>,
    /// The control of every actuator, from the current targets.
    controls: Vec<f64>,
    /// The configuration the drive was built at (the grasp).
    grasp: Vec<f64>,
    /// Per configuration index: whether the protocol's own motor keeps it (coupling followers).
    protocol_motor: Vec<bool>,
    /// Per configuration index: the file's joint damping (N·m·s/rad or N·s/m) or the protocol's.
    damping: Vec<f64>,
    /// The protocol's motor stiffness per joint, for constant-force controls.
    protocol_stiffness: Vec<f64>,
    /// The protocol's motor targets per joint, for the followers.
    targets: Vec<f64>,
}

impl FileDrive {
    /// The drive of `hand` under `params` at the grasp `q` aiming at `targets`, each joint
    /// held as `drives` says (call it when [`drives_by_file`]).
    pub fn new(
        hand: &HandModel,
        drives: &[JointDrive],
        q: &[f64],
        targets: &[f64],
        params: &ProtocolParams,
    ) -> FileDrive {
        let protocol_motor = drives
            .iter()
            .map(|d| *d == JointDrive::FollowerMotor)
            .collect();
        let (damping, protocol_stiffness) = (0..hand.dof())
            .map(|k| {
                let joint = hand.dof_joint(k);
                match joint.kind {
                    JointKind::Prismatic => (
                        joint
                            .damping
                            .unwrap_or(params.motors.prismatic_joint_damping_ns_per_m),
                        params.motors.prismatic_stiffness_n_per_m,
                    ),
                    _ => (
                        joint
                            .damping
                            .unwrap_or(params.motors.revolute_joint_damping_nms_per_rad),
                        params.motors.revolute_stiffness_nm_per_rad,
                    ),
                }
            })
            .unzip();
        let mut drive = FileDrive {
            joints: (0..hand.dof())
                .map(|k| (hand.dof_joint(k).kind, hand.dof_joint(k).spring))
                .collect(),
            actuators: if params.motors.implicit_coupled_tendons {
                let couplings = hand.linear_couplings();
                hand.actuators
                    .iter()
                    .map(|a| a.on_coupled_leader(&couplings).unwrap_or_else(|| a.clone()))
                    .collect()
            } else {
                hand.actuators.clone()
            },
            controls: vec![0.0; hand.actuators.len()],
            grasp: q.to_vec(),
            protocol_motor,
            damping,
            protocol_stiffness,
            targets: targets.to_vec(),
        };
        drive.aim(targets);
        drive
    }

    /// Every actuator's control for the joint `targets` (see the module documentation).
    fn aim(&mut self, targets: &[f64]) {
        self.targets = targets.to_vec();
        for (a, control) in self.actuators.iter().zip(&mut self.controls) {
            let force = a.force_towards(&self.grasp, targets, &self.protocol_stiffness);
            *control = a.control_for(force, &self.grasp);
        }
    }

    /// The motor of configuration entry `k` (`None`: the protocol's own).
    fn joint_motor(&self, k: usize) -> Option<JointMotor> {
        if self.protocol_motor[k] {
            return None;
        }
        let mut motor = JointMotor {
            stiffness: 0.0,
            damping: 0.0,
            target: 0.0,
            max_force: 0.0,
            constant: 0.0,
        };
        // Σ stiffness·target, then divided by the stiffness.
        let mut pull = 0.0;
        for (a, &control) in self.actuators.iter().zip(&self.controls) {
            let Transmission::Joint(j) = a.transmission else {
                continue;
            };
            if j != k {
                continue;
            }
            let gear = a.gear;
            motor.stiffness -= a.bias[1] * gear * gear;
            motor.damping -= a.bias[2] * gear * gear;
            let constant = gear * (a.gain * control + a.bias[0]);
            if a.bias[1] != 0.0 {
                pull += constant;
            } else {
                motor.constant += constant;
            }
            motor.max_force += a.force_range.map_or(f64::INFINITY, |[lo, hi]| {
                lo.abs().max(hi.abs()) * gear.abs()
            });
        }
        if let Some(spring) = self.joints[k].1 {
            motor.stiffness += spring.stiffness;
            pull += spring.stiffness * spring.reference;
            motor.max_force = f64::INFINITY;
        }
        if motor.stiffness > 0.0 {
            motor.target = (pull + motor.constant) / motor.stiffness;
            motor.constant = 0.0;
        }
        Some(motor)
    }

    /// Sets every joint's motor as the file drives it (the protocol's followers keep theirs,
    /// aimed at the targets); passive joints get the file's damping.
    pub fn apply_motors(&self, joints: &mut MultibodyJointSet, motors: &[DofMotor]) {
        self.apply_motors_with(joints, motors, &vec![0.0; motors.len()], &self.grasp);
    }

    /// [`FileDrive::apply_motors`] with `extra` joint torques (N·m or N, the tendons') added
    /// to each joint's motor at joint values `q`: a shift of its target where it has
    /// stiffness, else a constant force.
    fn apply_motors_with(
        &self,
        joints: &mut MultibodyJointSet,
        motors: &[DofMotor],
        extra: &[f64],
        q: &[f64],
    ) {
        for (k, motor) in motors.iter().enumerate() {
            let kind = self.joints[k].0;
            let (axis, _) = joint_axis(kind);
            let (mb, id) = joints.get_mut(motor.handle).expect("motor joints exist");
            let link = mb.link_mut(id).expect("motor links exist");
            let Some(mut setting) = self.joint_motor(k) else {
                link.joint.data.motors[axis as usize].target_pos = self.targets[k];
                continue;
            };
            if setting.stiffness > 0.0 {
                setting.target += extra[k] / setting.stiffness;
            } else if extra[k] != 0.0 {
                // (the tendon's force is already within its range)
                setting.constant += extra[k];
                setting.max_force = f64::INFINITY;
            }
            let data = &mut link.joint.data;
            if setting.stiffness > 0.0 || setting.constant == 0.0 {
                data.set_motor_position(axis, setting.target, setting.stiffness, setting.damping);
                data.set_motor_max_force(axis, setting.max_force);
            } else {
                // A constant force c: a spring so soft (ε) that its target q + c/ε lies far
                // off, re-aimed every step; a stiff velocity motor saturated at c would fight
                // the loops' joints in the solver.
                let force = setting
                    .constant
                    .clamp(-setting.max_force, setting.max_force);
                let target = q[k] + force / CONSTANT_FORCE_STIFFNESS;
                data.set_motor_position(axis, target, CONSTANT_FORCE_STIFFNESS, 0.0);
                data.set_motor_max_force(axis, f64::INFINITY);
            }
            let dof = mb.link(id).expect("motor links exist").assembly_id();
            mb.damping_mut()[dof] = self.damping[k];
        }
    }

    /// Whether any actuator pulls a tendon (applied each step).
    pub fn has_tendons(&self) -> bool {
        self.actuators
            .iter()
            .any(|a| matches!(a.transmission, Transmission::Tendon { .. }))
    }

    /// The joint torques of the tendon actuators at joint values `q` and rates `rates`
    /// (per configuration index, N·m or N).
    fn tendon_torques(&self, q: &[f64], rates: &[f64]) -> Vec<f64> {
        let mut torques = vec![0.0; q.len()];
        for (a, &control) in self.actuators.iter().zip(&self.controls) {
            if !matches!(a.transmission, Transmission::Tendon { .. }) {
                continue;
            }
            let arms = a.moment_arms();
            let length: f64 = arms.iter().map(|&(k, arm)| arm * q[k]).sum();
            let rate: f64 = arms.iter().map(|&(k, arm)| arm * rates[k]).sum();
            let mut force = a.gain * control + a.bias[0] + a.bias[1] * length + a.bias[2] * rate;
            if let Some([lo, hi]) = a.force_range {
                force = force.clamp(lo, hi);
            }
            for (k, arm) in arms {
                torques[k] += arm * force;
            }
        }
        torques
    }
}

/// Whether the file's actuators drive `hand` under `params` (`file_actuation` on and the
/// file declares actuators); linear couplings are then held as constraints.
pub(crate) fn drives_by_file(hand: &HandModel, params: &ProtocolParams) -> bool {
    params.motors.file_actuation && hand.drives_itself()
}

impl Scene {
    /// Re-aims the file's actuators at joint `targets`; false when the protocol drives the
    /// hand itself.
    pub(super) fn aim_file_drive(&mut self, targets: &[f64]) -> bool {
        let Some(drive) = &mut self.file_drive else {
            return false;
        };
        drive.aim(targets);
        drive.apply_motors(&mut self.sets.multibody_joints, &self.motors);
        true
    }

    /// Adds the tendon actuators' joint torques for the coming step to the joints' motors
    /// (Rapier's implicit motors carry them; the torques follow the joints step by step).
    pub(super) fn apply_tendon_torques(&mut self) {
        let Some(drive) = self.file_drive.as_ref().filter(|d| d.has_tendons()) else {
            return;
        };
        let q = self.joint_values();
        let torques = drive.tendon_torques(&q, &self.joint_rates());
        drive.apply_motors_with(&mut self.sets.multibody_joints, &self.motors, &torques, &q);
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::*;
    use super::*;
    use crate::sim::world::ObjectBody;

    /// The tendon gripper in the air, its motor pulling the flexor with the force F that
    /// matches the protocol's torques towards targets 2 mrad past the grasp (F ≈ 0.41 N; the
    /// fingertips stay 2 cm apart): every joint settles where its spring balances the tendon,
    /// k (q − 0) = r F, so q = r F / k for the pulley radii r of 12, 9 and 6 mm and
    /// k = 0.02 N·m/rad.
    #[test]
    fn a_tendon_motor_curls_a_sprung_finger_to_its_closed_form_pose() {
        let hand = fixture_hand("tendon_gripper.xml");
        let object = fixture_object("box.stl");
        let params = ProtocolParams {
            motors: crate::sim::MotorParams {
                file_actuation: true,
                ..Default::default()
            },
            ..ProtocolParams::default()
        };
        let body = ObjectBody::new(&object, &params).unwrap();
        let root = nalgebra::Isometry3::translation(0.0, 0.0, 0.5);
        let q = vec![0.0; hand.dof()];
        let targets = vec![0.002; hand.dof()];
        let mut scene = Scene::build(&hand, &body, &root, &q, &targets, &params).unwrap();
        // F = aᵀ K (targets − q) / aᵀa with a the radii and K the protocol's 2 N·m/rad.
        let radii = [0.012, 0.009, 0.006, 0.012, 0.009, 0.006];
        let force =
            2.0 * 0.002 * radii.iter().sum::<f64>() / radii.iter().map(|r| r * r).sum::<f64>();
        let mut pipeline = PhysicsPipeline::new();
        for _ in 0..960 {
            assert!(scene.step(&mut pipeline, nalgebra::Vector3::zeros(), &params));
        }
        let settled = scene.joint_values();
        let names = [
            "right_proximal_joint",
            "right_middle_joint",
            "right_distal_joint",
            "left_proximal_joint",
            "left_middle_joint",
            "left_distal_joint",
        ];
        for (name, radius) in names.iter().zip(radii) {
            let k = hand.joints[hand.joint_index(name).unwrap()]
                .dof_index
                .unwrap();
            let expected = radius * force / 0.02;
            assert!(
                (settled[k] - expected).abs() < 0.02 * expected,
                "{name}: {} rad, expected {expected} (F = {force} N)",
                settled[k]
            );
        }
    }
}
