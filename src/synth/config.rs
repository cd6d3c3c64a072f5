//! The hand configuration H = (root translation, root rotation, joint values) and the
//! joint space it moves in: which joints are free, how couplings and limits are honoured.
//!
//! - Rotation is kept as a unit quaternion and moved by a world-frame rotation vector δ,
//!   R ← exp([δ]×)·R, the same coordinates as the root-rotation columns of the hand's point
//!   Jacobians, so gradients and steps agree without a parameterisation singularity.
//! - Mimic and joint-equality followers are not free: after every step they are recomputed
//!   from their leaders ([`HandModel::apply_couplings`]) and their gradient entries are
//!   chained into the leaders ([`JointSpace::chain_gradient`]).
//! - Joint limits of free joints are enforced by clamping after every step (projection);
//!   followers may leave their limits through their leader, which the `joints` energy term
//!   penalises.
//! - Fixed tendons (`a·q ∈ [lo, hi]`) are enforced by projecting the free joints onto the slab
//!   after every step, and any remaining violation is penalised by the `joints` energy term.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::grasp::RootPose;
use crate::hand::{Coupling, HandModel};

/// A hand configuration: root pose in the object frame and joint values.
#[derive(Debug, Clone, PartialEq)]
pub struct HandConfig {
    /// Root link origin in the object frame (m).
    pub translation: Vector3<f64>,
    /// Root link orientation in the object frame.
    pub rotation: UnitQuaternion<f64>,
    /// Joint values in [`HandModel::movable_joints`] order (rad or m).
    pub q: Vec<f64>,
}

impl HandConfig {
    /// The root pose as an isometry (object frame, m).
    pub fn root_pose(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.translation), self.rotation)
    }

    /// The root pose as a grasp record's [`RootPose`].
    pub fn root_record(&self) -> RootPose {
        RootPose::from_isometry(&self.root_pose())
    }

    /// Moves by `delta` (length 6 + dof): translation (m), world rotation vector (rad), joint
    /// increments (rad or m). Does not project; see [`JointSpace::project`].
    pub fn step(&mut self, delta: &[f64]) {
        self.translation += Vector3::new(delta[0], delta[1], delta[2]);
        let rotation = Vector3::new(delta[3], delta[4], delta[5]);
        self.rotation = UnitQuaternion::from_scaled_axis(rotation) * self.rotation;
        for (q, d) in self.q.iter_mut().zip(&delta[6..]) {
            *q += d;
        }
    }
}

/// A fixed tendon as a slab constraint on the joint vector.
#[derive(Debug, Clone)]
struct Tendon {
    terms: Vec<(usize, f64)>,
    range: [f64; 2],
}

/// How the configuration vector of one hand may move.
#[derive(Debug, Clone)]
pub struct JointSpace {
    /// Whether each joint is free (not a coupling follower).
    pub free: Vec<bool>,
    /// Lower and upper limits per joint (rad or m; ±∞ when unlimited).
    pub limits: Vec<[f64; 2]>,
    couplings: Vec<Coupling>,
    tendons: Vec<Tendon>,
}

impl JointSpace {
    /// The joint space of `hand`.
    pub fn new(hand: &HandModel) -> Self {
        let mut free = vec![true; hand.dof()];
        let mut tendons = Vec::new();
        for c in &hand.couplings {
            if let Some((f, _)) = c.follower_value(&hand.canonical_pose()) {
                free[f] = false;
            }
            if let Coupling::FixedTendon {
                terms,
                range: Some(range),
                ..
            } = c
                && terms.iter().any(|(_, a)| *a != 0.0)
            {
                tendons.push(Tendon {
                    terms: terms.clone(),
                    range: *range,
                });
            }
        }
        Self {
            free,
            limits: hand.joint_limits(),
            couplings: hand.couplings.clone(),
            tendons,
        }
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.free.len()
    }

    /// Recomputes followers from leaders, in coupling order.
    pub fn apply_couplings(&self, q: &mut [f64]) {
        for c in &self.couplings {
            if let Some((f, value)) = c.follower_value(q) {
                q[f] = value;
            }
        }
    }

    /// Projects `q` onto the constraints: free joints onto tendon slabs and into their limits
    /// (alternating a few times: exact for the disjoint tendons hands have), then followers
    /// from leaders.
    pub fn project(&self, q: &mut [f64]) {
        for _ in 0..3 {
            for t in &self.tendons {
                let length: f64 = t.terms.iter().map(|(i, a)| a * q[*i]).sum();
                let target = length.clamp(t.range[0], t.range[1]);
                let norm2: f64 = t
                    .terms
                    .iter()
                    .filter(|(i, _)| self.free[*i])
                    .map(|(_, a)| a * a)
                    .sum();
                if target != length && norm2 > 0.0 {
                    let scale = (target - length) / norm2;
                    for (i, a) in &t.terms {
                        if self.free[*i] {
                            q[*i] += a * scale;
                        }
                    }
                }
            }
            for (k, v) in q.iter_mut().enumerate() {
                if self.free[k] {
                    *v = v.clamp(self.limits[k][0], self.limits[k][1]);
                }
            }
        }
        self.apply_couplings(q);
    }

    /// Turns a gradient over every joint (entries `offset..offset + dof` of `grad`) into the
    /// gradient over the free joints: follower entries are chained into their leaders
    /// (reverse coupling order) and zeroed.
    pub fn chain_gradient(&self, q: &[f64], grad: &mut [f64], offset: usize) {
        for c in self.couplings.iter().rev() {
            let Some((follower, leader, slope)) = c.follower_slope(q) else {
                continue;
            };
            let g = std::mem::take(&mut grad[offset + follower]);
            if let Some(l) = leader {
                grad[offset + l] += g * slope;
            }
        }
    }

    /// The `joints` penalty (rad or m): limit violations of every joint plus the distance of
    /// `q` from each tendon slab, `max(lo − a·q, a·q − hi, 0)/‖a‖`. Adds its gradient (over
    /// every joint) to `grad[offset..]` scaled by `weight` when given.
    pub fn violation(&self, q: &[f64], mut grad: Option<(&mut [f64], usize, f64)>) -> f64 {
        let mut total = 0.0;
        for (k, (&v, [lo, hi])) in q.iter().zip(&self.limits).enumerate() {
            let slope = if v > *hi {
                total += v - hi;
                1.0
            } else if v < *lo {
                total += lo - v;
                -1.0
            } else {
                continue;
            };
            if let Some((g, offset, w)) = grad.as_mut() {
                g[*offset + k] += *w * slope;
            }
        }
        for t in &self.tendons {
            let length: f64 = t.terms.iter().map(|(i, a)| a * q[*i]).sum();
            let norm = t.terms.iter().map(|(_, a)| a * a).sum::<f64>().sqrt();
            let slope = if length > t.range[1] {
                total += (length - t.range[1]) / norm;
                1.0 / norm
            } else if length < t.range[0] {
                total += (t.range[0] - length) / norm;
                -1.0 / norm
            } else {
                continue;
            };
            if let Some((g, offset, w)) = grad.as_mut() {
                for (i, a) in &t.terms {
                    g[*offset + i] += *w * slope * a;
                }
            }
        }
        total
    }
}
