//! The joint space a hand's configuration moves in: which joints are free, how couplings,
//! limits and fixed tendons are honoured (synthesis moves in it; the validator projects its
//! squeeze targets onto it).
//!
//! - Mimic and joint-equality followers are not free: after every step they are recomputed
//!   from their leaders ([`HandModel::apply_couplings`]) and their gradient entries are
//!   chained into the leaders ([`JointSpace::chain_gradient`]).
//! - Joint limits of free joints are enforced by clamping after every step (projection);
//!   followers may leave their limits through their leader, which the `joints` energy term
//!   penalises.
//! - Fixed tendons (`a·q ∈ [lo, hi]`) are enforced by projecting the free joints onto the slab
//!   after every step, and any remaining violation is penalised by the `joints` energy term.
//! - Closed loops ([`super::LoopConstraint`]) make some joints dependent: they are not free,
//!   every projection ends by closing the loops over them (the others held), and their
//!   gradient entries are chained into the other joints through the loops' Jacobian, so a
//!   step in the free joints moves the mechanism along its constraint manifold.

use std::sync::Arc;

use nalgebra::DMatrix;

use super::loops::numerical_rank;
use super::{Coupling, HandModel};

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
    /// The hand, kept to close its loops (`None` without loops).
    loops: Option<Arc<HandModel>>,
    /// Independent degrees of freedom.
    mobility: usize,
    /// Degrees of freedom the file's actuators drive (`None`: it declares none).
    actuated: Option<usize>,
}

impl JointSpace {
    /// The joint space of `hand`.
    pub fn new(hand: &HandModel) -> Self {
        let mut free = vec![true; hand.dof()];
        for f in hand.couplings.iter().filter_map(Coupling::follower) {
            free[f] = false;
        }
        let tendons = hand
            .limited_tendons()
            .map(|(terms, range)| Tendon {
                terms: terms.to_vec(),
                range,
            })
            .collect();
        let mut space = Self {
            free,
            limits: hand.joint_limits(),
            couplings: hand.couplings.clone(),
            tendons,
            loops: None,
            mobility: 0,
            actuated: None,
        };
        let at = hand.canonical_pose();
        if let Some(closure) = hand.loop_closure() {
            for &k in &closure.dependent {
                space.free[k] = false;
            }
            space.loops = Some(Arc::new(hand.clone()));
        }
        space.mobility = space.free_count_without_loops() - space.loop_rank(hand, &at);
        space.actuated = (!hand.actuators.is_empty()).then(|| space.actuated_rank(hand, &at));
        space
    }

    /// The rank of the actuators' moment arms over the free joints at `q` (loops and
    /// couplings chained): how many independent motions they drive.
    fn actuated_rank(&self, hand: &HandModel, q: &[f64]) -> usize {
        let mut arms = DMatrix::zeros(hand.actuators.len(), hand.dof());
        for (i, a) in hand.actuators.iter().enumerate() {
            let mut row = vec![0.0; hand.dof()];
            for (k, arm) in a.moment_arms() {
                row[k] += arm;
            }
            self.chain_gradient(q, &mut row, 0);
            arms.row_mut(i).copy_from_slice(&row);
        }
        numerical_rank(&arms)
    }

    /// Degrees of freedom the file's actuators drive (`None` when it declares no actuator:
    /// the protocol then drives every joint).
    pub fn actuated(&self) -> Option<usize> {
        self.actuated
    }

    /// Free joints before the loops take their dependents.
    fn free_count_without_loops(&self) -> usize {
        let dependent = self
            .loops
            .as_ref()
            .map_or(0, |hand| hand.loop_dependent().len());
        self.free.iter().filter(|&&f| f).count() + dependent
    }

    /// The rank of the loops' Jacobian over the joints couplings leave free, at `q`.
    fn loop_rank(&self, hand: &HandModel, q: &[f64]) -> usize {
        if hand.loops.is_empty() {
            return 0;
        }
        let mut state = hand.new_state();
        hand.update_state(&nalgebra::Isometry3::identity(), q, &mut state)
            .expect("the configuration has the hand's dof");
        let c = hand.loop_jacobian(&state);
        let mut over_free = DMatrix::zeros(c.nrows(), c.ncols());
        for (i, mut row) in over_free.row_iter_mut().enumerate() {
            let mut entries: Vec<f64> = c.row(i).iter().copied().collect();
            self.chain_couplings(q, &mut entries, 0);
            row.copy_from_slice(&entries);
        }
        numerical_rank(&over_free)
    }

    /// Independent degrees of freedom of the mechanism: free joints (not coupling followers)
    /// less the rank of the loops' constraints on them. Fixed tendons with a range bound the
    /// motion without removing a freedom.
    pub fn mobility(&self) -> usize {
        self.mobility
    }

    /// Closes the loops ([`HandModel::close_loops`]).
    fn close_loops(&self, q: &mut [f64]) {
        if let Some(hand) = &self.loops {
            hand.close_loops(q);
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
        self.close_loops(q);
    }

    /// Turns a gradient over every joint (entries `offset..offset + dof` of `grad`) into the
    /// gradient over the free joints: loop dependents' entries are chained into the other
    /// joints, then follower entries into their leaders (reverse coupling order); both are
    /// zeroed.
    pub fn chain_gradient(&self, q: &[f64], grad: &mut [f64], offset: usize) {
        if let Some((hand, closure)) = self
            .loops
            .as_ref()
            .and_then(|h| Some((h, h.loop_closure()?)))
        {
            closure.chain_gradient(hand, q, grad, offset);
        }
        self.chain_couplings(q, grad, offset);
    }

    /// The coupling part of [`JointSpace::chain_gradient`].
    fn chain_couplings(&self, q: &[f64], grad: &mut [f64], offset: usize) {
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
