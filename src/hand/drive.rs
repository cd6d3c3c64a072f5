//! How the hand's own file drives it, in the terms the balanced squeeze and the validator's
//! file actuation share: what holds each configuration entry, and what force each actuator
//! exerts at a grasp when it is aimed at joint targets.
//!
//! The protocol's phases speak in joint targets (the squeeze's, the approach's waypoints).
//! An actuator aimed at targets t from the grasp q exerts, at q and at rest, a force
//! F = wᵀ (t − q) along its length:
//! - a servo (bias b₁ ≠ 0: a `position` actuator or a `general` one with a length bias)
//!   takes the control whose zero-force length is L(t), so F = −b₁ aᵀ (t − q) with a its
//!   moment arms;
//! - a constant-force actuator (b₁ = 0: `motor`, `velocity`) takes the force that best
//!   matches, along its moment arms, the torques the protocol's per-joint motors (stiffness
//!   K) would exert towards the targets: F = aᵀ K (t − q) / aᵀa.
//!
//! Both are clamped where the file says: the control to its range, the force to its range.

use super::{Actuator, Coupling, HandModel, Transmission};

/// What holds one configuration entry when the file's actuators drive the hand.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointDrive {
    /// An actuator's moment arm reaches it (on the joint, or a tendon over it).
    Actuated,
    /// Follower of a linear coupling (mimic, linear joint equality) and driven by no
    /// actuator: the coupling, held as a constraint, carries it.
    CoupledFollower,
    /// Follower of a non-linear joint equality: the protocol's motor aims it at the value its
    /// leader's target implies (a constraint between two coordinates is linear in Rapier).
    FollowerMotor,
    /// Set by a closed loop: the mechanism carries it.
    LoopDependent,
    /// The joint a limited fixed tendon's window holds (its most distal joint) and driven by
    /// no actuator. A tendon over two joints then carries it as a linear coupling
    /// ([`HandModel::tendon_couplings`]): a passive joint held only by a
    /// moving limit chatters against it.
    TendonHeld,
    /// Nothing drives it: its spring, if any, and its damping.
    Passive,
}

impl HandModel {
    /// Whether the file declares actuators to drive the hand with (else the protocol's
    /// motors drive every joint).
    pub fn drives_itself(&self) -> bool {
        !self.actuators.is_empty()
    }

    /// The joint of a limited fixed tendon's `terms` that its window holds: the one with a
    /// non-zero coefficient that comes last in the kinematic tree's topological order (index
    /// into `terms`).
    pub fn tendon_window_term(&self, terms: &[(usize, f64)]) -> Option<usize> {
        let depth = |k: usize| {
            let ji = self.movable_joints[k];
            self.topological_order.iter().position(|&j| j == ji)
        };
        terms
            .iter()
            .enumerate()
            .filter(|(_, (_, a))| *a != 0.0)
            .max_by_key(|(_, (k, _))| depth(*k))
            .map(|(i, _)| i)
    }

    /// What holds every configuration entry under the file's actuation (see [`JointDrive`]).
    pub fn joint_drives(&self) -> Vec<JointDrive> {
        let mut drives = vec![JointDrive::Passive; self.dof()];
        for &k in self.loop_dependent() {
            drives[k] = JointDrive::LoopDependent;
        }
        for f in self.couplings.iter().filter_map(Coupling::follower) {
            drives[f] = JointDrive::FollowerMotor;
        }
        for c in &self.couplings {
            if let Some((follower, ..)) = c.linear() {
                drives[follower] = JointDrive::CoupledFollower;
            }
        }
        for (terms, _) in self.limited_tendons() {
            if let Some(i) = self.tendon_window_term(terms) {
                let k = terms[i].0;
                if drives[k] == JointDrive::Passive {
                    drives[k] = JointDrive::TendonHeld;
                }
            }
        }
        for a in &self.actuators {
            for (k, arm) in a.moment_arms() {
                if arm != 0.0 && drives[k] != JointDrive::LoopDependent {
                    drives[k] = JointDrive::Actuated;
                }
            }
        }
        drives
    }

    /// Linear couplings `(follower, leader, coefficient, offset)`: q_f = c q_l + d.
    pub fn linear_couplings(&self) -> Vec<(usize, usize, f64, f64)> {
        self.couplings.iter().filter_map(Coupling::linear).collect()
    }

    /// The limited fixed tendons over two joints whose window joint nothing else drives
    /// (`drives`, [`JointDrive::TendonHeld`]), as linear couplings `(follower, leader,
    /// coefficient)` that keep the tendon's length (a_f q_f + a_l q_l constant: the
    /// coefficient is −a_l / a_f; the length is the grasp's): how the file's actuation holds
    /// such a joint (the tendon passes its load to the other joint, as a tendon does, where a
    /// limit on the distal joint alone would not).
    pub fn tendon_couplings(&self, drives: &[JointDrive]) -> Vec<(usize, usize, f64)> {
        self.limited_tendons()
            .filter_map(|(terms, _)| {
                let held = self.tendon_window_term(terms)?;
                let (follower, a_follower) = terms[held];
                if terms.len() != 2 || drives[follower] != JointDrive::TendonHeld {
                    return None;
                }
                let (leader, a_leader) = terms[1 - held];
                Some((follower, leader, -a_leader / a_follower))
            })
            .collect()
    }
}

impl Actuator {
    /// A tendon actuator whose joints all move with one leader through the linear
    /// `couplings` (`(follower, leader, coefficient, offset)`, [`HandModel::linear_couplings`];
    /// chains followed to their root) as the same actuator on that leader's joint: its length
    /// gear Σ cₖ qₖ is then gear α q_l + gear Σ cₖ dₖ with α = Σ cₖ Cₖ (qₖ = Cₖ q_l + dₖ), so
    /// the gear becomes gear α and the constant length moves into the bias b₀. The same
    /// forces at every coupled configuration, but a simulator can hold its stiffness and
    /// damping implicitly on one joint (explicit, a stiff servo's damping flips the joints
    /// step by step). `None` for any other actuator.
    pub fn on_coupled_leader(&self, couplings: &[(usize, usize, f64, f64)]) -> Option<Actuator> {
        let Transmission::Tendon { terms, .. } = &self.transmission else {
            return None;
        };
        // q_k = scale · q_root + offset, following the couplings to the root.
        let root_of = |mut k: usize| {
            let (mut scale, mut offset) = (1.0, 0.0);
            for _ in 0..=couplings.len() {
                let Some(&(_, leader, c, d)) = couplings.iter().find(|cp| cp.0 == k) else {
                    return Some((k, scale, offset));
                };
                // q_k = scale (c q_leader + d) + offset.
                offset += scale * d;
                scale *= c;
                k = leader;
            }
            None
        };
        let mut root = None;
        let (mut alpha, mut constant) = (0.0, 0.0);
        for &(k, coefficient) in terms {
            let (r, scale, offset) = root_of(k)?;
            if root.is_some_and(|root| root != r) {
                return None;
            }
            root = Some(r);
            alpha += coefficient * scale;
            constant += coefficient * offset;
        }
        let root = root?;
        if terms.len() < 2 || alpha == 0.0 {
            return None;
        }
        let mut bias = self.bias;
        bias[0] += self.bias[1] * self.gear * constant;
        Some(Actuator {
            transmission: Transmission::Joint(root),
            gear: self.gear * alpha,
            bias,
            ..self.clone()
        })
    }

    /// Its length L = Σ aₖ qₖ at joint values `q` (m or rad).
    pub fn length(&self, q: &[f64]) -> f64 {
        self.moment_arms().iter().map(|&(k, arm)| arm * q[k]).sum()
    }

    /// Whether it is a servo (its force depends on its length: bias b₁ ≠ 0).
    pub fn is_servo(&self) -> bool {
        self.bias[1] != 0.0
    }

    /// ∂F/∂t: how its force at the grasp grows with each joint's target (N or N·m per rad
    /// or m), `(configuration index, gradient)`; `stiffness` is the protocol's motor
    /// stiffness per configuration entry (for constant-force actuators).
    pub fn force_per_target(&self, stiffness: &[f64]) -> Vec<(usize, f64)> {
        let arms = self.moment_arms();
        if self.is_servo() {
            arms.iter()
                .map(|&(k, arm)| (k, -self.bias[1] * arm))
                .collect()
        } else {
            let norm2: f64 = arms.iter().map(|(_, arm)| arm * arm).sum();
            if norm2 == 0.0 {
                return Vec::new();
            }
            arms.iter()
                .map(|&(k, arm)| (k, stiffness[k] * arm / norm2))
                .collect()
        }
    }

    /// The force it exerts at rest at the grasp `q` aimed at `targets` (before its clamps).
    pub fn force_towards(&self, q: &[f64], targets: &[f64], stiffness: &[f64]) -> f64 {
        self.force_per_target(stiffness)
            .iter()
            .map(|&(k, w)| w * (targets[k] - q[k]))
            .sum()
    }

    /// The control that makes it exert `force` at rest at joint values `q`, within its
    /// control range.
    pub fn control_for(&self, force: f64, q: &[f64]) -> f64 {
        let wanted = (force - self.bias[0] - self.bias[1] * self.length(q)) / self.gain;
        match self.ctrl_range {
            Some([lo, hi]) => wanted.clamp(lo, hi),
            None => wanted,
        }
    }

    /// The forces it may exert (N or N·m): its force range, unbounded where the file sets
    /// none. (Its control range bounds the force where a servo's target lies beyond it; the
    /// targets' projection onto the joint limits stands in for that.)
    pub fn force_bounds(&self) -> [f64; 2] {
        self.force_range
            .unwrap_or([f64::NEG_INFINITY, f64::INFINITY])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hand::HandLoadOptions;

    fn fixture(name: &str) -> HandModel {
        let path = format!("{}/fixtures/hands/{name}", env!("CARGO_MANIFEST_DIR"));
        HandModel::load(&path, &HandLoadOptions::default()).unwrap()
    }

    /// A tendon over joints that follow one leader (through a chain of couplings with
    /// offsets) becomes an actuator on the leader with the same length and force at every
    /// coupled configuration; a tendon over independent joints (the tendon gripper's) stays.
    #[test]
    fn a_tendon_over_coupled_joints_acts_on_their_leader() {
        let servo = Actuator {
            name: None,
            kind: "general",
            transmission: Transmission::Tendon {
                name: None,
                terms: vec![(0, 0.5), (1, 0.5), (2, -0.2)],
            },
            gear: 2.0,
            gain: 0.3,
            bias: [0.1, -100.0, -10.0],
            ctrl_range: Some([0.0, 255.0]),
            force_range: Some([-5.0, 5.0]),
        };
        // q1 = 1.5 q0 + 0.1, q2 = −2 q1 + 0.3 (a chain), q3 free.
        let couplings = [(1, 0, 1.5, 0.1), (2, 1, -2.0, 0.3)];
        let on_leader = servo.on_coupled_leader(&couplings).unwrap();
        assert_eq!(on_leader.transmission, Transmission::Joint(0));
        let force = |a: &Actuator, q: &[f64], rate: &[f64]| {
            let rate: f64 = a.moment_arms().iter().map(|&(k, arm)| arm * rate[k]).sum();
            a.gain * 40.0 + a.bias[0] + a.bias[1] * a.length(q) + a.bias[2] * rate
        };
        for q0 in [-0.3, 0.0, 0.2, 0.7] {
            let q1 = 1.5 * q0 + 0.1;
            let q = [q0, q1, -2.0 * q1 + 0.3, 0.9];
            let rate = [0.4, 0.6, -1.2, 5.0];
            let (original, moved) = (force(&servo, &q, &rate), force(&on_leader, &q, &rate));
            assert!(
                (original - moved).abs() < 1e-12,
                "{original} N against {moved} N"
            );
        }
        let unrelated = [(3, 0, 1.0, 0.0)];
        assert!(servo.on_coupled_leader(&unrelated).is_none());
        let gripper = fixture("tendon_gripper.xml");
        let couplings = gripper.linear_couplings();
        assert!(gripper.actuators[0].on_coupled_leader(&couplings).is_none());
        let linkage = fixture("linkage_gripper.xml");
        let couplings = linkage.linear_couplings();
        assert!(matches!(
            linkage.actuators[0].on_coupled_leader(&couplings),
            Some(Actuator {
                transmission: Transmission::Joint(_),
                ..
            })
        ));
    }

    /// A servo's control from `control_for` of its own force towards the targets is the one
    /// whose zero-force length is the targets': −(b₀ + b₁ L(t)) / gain.
    #[test]
    fn a_servo_aimed_at_targets_rests_at_their_length() {
        let hand = fixture("linkage_gripper.xml");
        let servo = &hand.actuators[0];
        assert!(servo.is_servo());
        let stiffness = vec![2.0; hand.dof()];
        let q = hand.canonical_pose();
        let mut targets = q.clone();
        for t in targets.iter_mut() {
            *t -= 0.05;
        }
        let force = servo.force_towards(&q, &targets, &stiffness);
        let control = servo.control_for(force, &q);
        let rest = -(servo.bias[0] + servo.bias[1] * servo.length(&targets)) / servo.gain;
        let expected = match servo.ctrl_range {
            Some([lo, hi]) => rest.clamp(lo, hi),
            None => rest,
        };
        assert!(
            (control - expected).abs() < 1e-12,
            "{control} vs {expected}"
        );
        // −b₁ aᵀ(t − q): both drivers' arms 0.5, each target 0.05 rad closer.
        let arms: f64 = servo.moment_arms().iter().map(|(_, a)| a).sum();
        assert!(
            (force - servo.bias[1] * arms * 0.05).abs() < 1e-12,
            "{force}"
        );
    }

    /// What holds each joint: the linkage's actuated drivers, its loop-set fingers and
    /// rockers; the tendon gripper's every joint is on the flexor.
    #[test]
    fn joint_drives_name_what_holds_each_joint() {
        let hand = fixture("linkage_gripper.xml");
        let drives = hand.joint_drives();
        for (k, drive) in drives.iter().enumerate() {
            let name = &hand.dof_joint(k).name;
            let expected = if name.contains("driver") {
                JointDrive::Actuated
            } else {
                JointDrive::LoopDependent
            };
            assert_eq!(*drive, expected, "{name}");
        }
        let tendon = fixture("tendon_gripper.xml");
        let drives = tendon.joint_drives();
        assert!(
            drives.iter().all(|d| *d == JointDrive::Actuated),
            "{drives:?}"
        );
    }

    /// A constant-force motor's force towards targets is the protocol's torques projected on
    /// its moment arms; its bounds are its force range.
    #[test]
    fn a_tendon_motor_pulls_with_the_protocols_torques_along_its_arms() {
        let hand = fixture("tendon_gripper.xml");
        let motor = &hand.actuators[0];
        assert!(!motor.is_servo());
        let stiffness = vec![2.0; hand.dof()];
        let q = vec![0.0; hand.dof()];
        let targets = vec![0.01; hand.dof()];
        let arms = motor.moment_arms();
        let along: f64 = arms.iter().map(|(_, a)| a * 2.0 * 0.01).sum();
        let norm2: f64 = arms.iter().map(|(_, a)| a * a).sum();
        let force = motor.force_towards(&q, &targets, &stiffness);
        assert!((force - along / norm2).abs() < 1e-12);
        assert_eq!(motor.force_bounds(), [0.0, 30.0]);
    }
}
