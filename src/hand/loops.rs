//! Closed kinematic loops: a link of the tree held to another by a point-to-point (MJCF
//! `<equality><connect>`) or a rigid (`<equality><weld>`) constraint, as linkage grippers
//! (four-bar fingers, the Robotiq 2F-85's adaptive fingers) are built.
//!
//! The tree stays the configuration space; a loop is a residual r(q) = 0 on it (the two
//! anchor points' separation, m, and for a weld the rotation between the two frames, rad),
//! closed at the configuration the file defines (MuJoCo's qpos0, here q = the joints' `ref`).
//! A set of *dependent* joints is chosen once, at that configuration, whose columns of the
//! residual's Jacobian ∂r/∂q have full rank; every other joint is independent. Closing the
//! loops (Newton on r with the independent joints held) makes the dependents functions of the
//! rest, so the mechanism's degrees of freedom are the free joints less the Jacobian's rank,
//! and a gradient over all joints becomes one over the independent ones by the implicit
//! function theorem: ∂d/∂u = −C_d⁺ C_u.

use std::collections::HashSet;

use nalgebra::{DMatrix, DVector, Isometry3, Point3, UnitQuaternion, Vector3};
use serde::Serialize;

use super::{HandModel, JointKind, KinematicState};

/// How a loop holds its two links together.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LoopKind {
    /// A point of each link coincides (a ball joint; MJCF `connect`): 3 equations.
    Connect,
    /// The two links keep their relative pose (MJCF `weld`): 6 equations.
    Weld,
}

/// One closed loop of the mechanism.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopConstraint {
    /// The constraint's name in the file, if any.
    pub name: Option<String>,
    /// Point-to-point or rigid.
    pub kind: LoopKind,
    /// The first link (MJCF `body1`), index into [`HandModel::links`].
    pub link_a: usize,
    /// The second link (MJCF `body2`; the root link when the file names the world).
    pub link_b: usize,
    /// The anchor in `link_a`'s frame (m).
    pub anchor_a: Point3<f64>,
    /// The same point in `link_b`'s frame when the loop is closed (m).
    pub anchor_b: Point3<f64>,
    /// Orientation of `link_b`'s frame in `link_a`'s when closed (used by welds).
    pub rotation_ab: UnitQuaternion<f64>,
}

impl LoopKind {
    /// `connect` or `weld`, as reports write it.
    pub fn as_str(self) -> &'static str {
        match self {
            LoopKind::Connect => "connect",
            LoopKind::Weld => "weld",
        }
    }

    /// Equations of the residual.
    pub fn rows(self) -> usize {
        match self {
            LoopKind::Connect => 3,
            LoopKind::Weld => 6,
        }
    }
}

impl LoopConstraint {
    /// The loop between `link_a` and `link_b` closed at the link poses `poses` (any common
    /// frame): `anchor_a` in `link_a`'s frame; for a weld with `relative`, the pose of
    /// `link_b` in `link_a`'s frame the file gives instead of the one at `poses`.
    pub fn closed_at(
        name: Option<String>,
        kind: LoopKind,
        (link_a, link_b): (usize, usize),
        anchor_a: Point3<f64>,
        relative: Option<Isometry3<f64>>,
        poses: &[Isometry3<f64>],
    ) -> Self {
        let a_to_b = relative.unwrap_or_else(|| poses[link_a].inverse() * poses[link_b]);
        LoopConstraint {
            name,
            kind,
            link_a,
            link_b,
            anchor_a,
            anchor_b: a_to_b.inverse() * anchor_a,
            rotation_ab: a_to_b.rotation,
        }
    }

    /// The residual at `state` (rows as [`LoopKind::rows`]): the anchors' separation
    /// p_a − p_b (m), then for a weld the rotation vector of R_b (R_a R_ab)⁻¹ (rad).
    fn residual(&self, state: &KinematicState, out: &mut [f64]) {
        let (pa, pb) = (state.link_poses[self.link_a], state.link_poses[self.link_b]);
        let gap = pa * self.anchor_a - pb * self.anchor_b;
        out[..3].copy_from_slice(gap.as_slice());
        if self.kind == LoopKind::Weld {
            let error = pb.rotation * (pa.rotation * self.rotation_ab).inverse();
            out[3..6].copy_from_slice(error.scaled_axis().as_slice());
        }
    }

    /// The anchors' separation at `state` (m).
    fn gap(&self, state: &KinematicState) -> f64 {
        let (pa, pb) = (state.link_poses[self.link_a], state.link_poses[self.link_b]);
        (pa * self.anchor_a - pb * self.anchor_b).norm()
    }
}

impl HandModel {
    /// Equations of all loops (3 per connect, 6 per weld).
    pub fn loop_rows(&self) -> usize {
        self.loops.iter().map(|l| l.kind.rows()).sum()
    }

    /// The stacked residual of the loops at `state` (m, and rad for welds' rotations).
    pub fn loop_residual(&self, state: &KinematicState) -> DVector<f64> {
        let mut r = DVector::zeros(self.loop_rows());
        let mut row = 0;
        for l in &self.loops {
            l.residual(state, &mut r.as_mut_slice()[row..row + l.kind.rows()]);
            row += l.kind.rows();
        }
        r
    }

    /// The largest separation of a loop's anchors at `state` (m; 0 without loops).
    pub fn loop_gap(&self, state: &KinematicState) -> f64 {
        self.loops.iter().map(|l| l.gap(state)).fold(0.0, f64::max)
    }

    /// ∂r/∂q at `state` (rows as [`HandModel::loop_residual`], one column per joint): the
    /// difference of the two anchors' point Jacobians, and of the two links' angular
    /// Jacobians for welds (to first order the rotation vector moves with ω_b − ω_a).
    pub fn loop_jacobian(&self, state: &KinematicState) -> DMatrix<f64> {
        let mut c = DMatrix::zeros(self.loop_rows(), self.dof());
        let mut row = 0;
        for l in &self.loops {
            let sides = [(l.link_a, l.anchor_a, 1.0), (l.link_b, l.anchor_b, -1.0)];
            for (link, anchor_in_link, sign) in sides {
                let anchor = state.link_poses[link] * anchor_in_link;
                for &k in &self.link_chains[link] {
                    let axis = state.joint_axes[k];
                    let (linear, angular) = match self.dof_joint(k).kind {
                        JointKind::Prismatic => (axis, Vector3::zeros()),
                        _ => (axis.cross(&(anchor - state.joint_anchors[k])), axis),
                    };
                    for i in 0..3 {
                        c[(row + i, k)] += sign * linear[i];
                        if l.kind == LoopKind::Weld {
                            c[(row + 3 + i, k)] -= sign * angular[i];
                        }
                    }
                }
            }
            row += l.kind.rows();
        }
        c
    }
}

/// Residual below which a loop counts as closed (m or rad): far under any tolerance a
/// protocol or a test asks for.
const CLOSED: f64 = 1e-12;

/// Most Newton iterations of one closure.
const MAX_NEWTON_ITERATIONS: usize = 50;

/// Relative singular value below which a direction of ∂r/∂q counts as absent.
const RANK_TOLERANCE: f64 = 1e-9;

/// The rank of `m` (singular values above [`RANK_TOLERANCE`] × the largest, or 1).
pub(crate) fn numerical_rank(m: &DMatrix<f64>) -> usize {
    // (nalgebra's SVD does not converge on NaN)
    if m.is_empty() || !m.iter().all(|v| v.is_finite()) {
        return 0;
    }
    let values = m.clone().svd(false, false).singular_values;
    let largest = values.max().max(1.0);
    values
        .iter()
        .filter(|&&s| s > RANK_TOLERANCE * largest)
        .count()
}

/// How the loops of one hand are closed: the dependent joints.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct LoopClosure {
    /// Configuration indices of the dependent joints.
    pub dependent: Vec<usize>,
}

impl LoopClosure {
    /// The closure of `hand`'s loops with dependents chosen at `at`: joints that neither
    /// follow nor lead a coupling nor take part in a tendon, passive ones without a spring
    /// first, the most distal first; each is taken when its Jacobian column adds to the rank
    /// of those taken. `None` without loops; an error (the reason) when those joints cannot
    /// close every direction the loops constrain.
    pub fn new(hand: &HandModel, at: &[f64]) -> Option<std::result::Result<Self, String>> {
        if hand.loops.is_empty() {
            return None;
        }
        let coupled: HashSet<usize> = hand.couplings.iter().flat_map(|c| c.joints()).collect();
        let mut preference: Vec<usize> = (0..hand.dof()).filter(|k| !coupled.contains(k)).collect();
        preference.sort_by_key(|&k| (hand.dof_joint(k).spring.is_some(), std::cmp::Reverse(k)));
        let mut state = KinematicState::default();
        hand.update_state(&Isometry3::identity(), at, &mut state)
            .expect("the configuration has the hand's dof");
        let c = hand.loop_jacobian(&state);
        if !c.iter().all(|v| v.is_finite()) {
            return Some(Err(
                "the loops' Jacobian is not finite at the hand's zero pose".to_string(),
            ));
        }
        let full_rank = numerical_rank(&c);
        let mut dependent: Vec<usize> = Vec::new();
        for &k in &preference {
            if dependent.len() == full_rank {
                break;
            }
            let mut trial = dependent.clone();
            trial.push(k);
            if numerical_rank(&c.select_columns(&trial)) == trial.len() {
                dependent = trial;
            }
        }
        if dependent.len() < full_rank {
            return Some(Err(format!(
                "the loops constrain {full_rank} directions, but joints outside couplings and \
                 tendons can close only {}",
                dependent.len()
            )));
        }
        dependent.sort_unstable();
        Some(Ok(LoopClosure { dependent }))
    }

    /// Closes the loops: Gauss–Newton on the residual over the dependent joints, every other
    /// joint held. Returns the largest anchor separation left (m): 0 to rounding when the
    /// independent joints admit a closed mechanism, the least-squares gap otherwise.
    pub fn close(&self, hand: &HandModel, q: &mut [f64]) -> f64 {
        let mut state = KinematicState::default();
        for _ in 0..MAX_NEWTON_ITERATIONS {
            state_at(hand, q, &mut state);
            let r = hand.loop_residual(&state);
            if r.amax() < CLOSED {
                break;
            }
            let c_d = hand.loop_jacobian(&state).select_columns(&self.dependent);
            let normal = c_d.transpose() * &c_d;
            let damping = 1e-12 * normal.trace().max(1e-12);
            let n = self.dependent.len();
            let Some(cholesky) = (normal + DMatrix::identity(n, n) * damping).cholesky() else {
                break;
            };
            let step = cholesky.solve(&(c_d.transpose() * &r));
            if !step.iter().all(|s| s.is_finite()) {
                break;
            }
            for (i, &k) in self.dependent.iter().enumerate() {
                q[k] -= step[i];
            }
        }
        state_at(hand, q, &mut state);
        hand.loop_gap(&state)
    }

    /// Chains the dependents' entries of a gradient over every joint (`grad[offset..]`) into
    /// the other joints, ∂d/∂u = −C_d⁺ C_u, and zeroes them.
    pub fn chain_gradient(&self, hand: &HandModel, q: &[f64], grad: &mut [f64], offset: usize) {
        let mut state = KinematicState::default();
        state_at(hand, q, &mut state);
        let c = hand.loop_jacobian(&state);
        let c_d = c.select_columns(&self.dependent);
        let g_d = DVector::from_iterator(
            self.dependent.len(),
            self.dependent.iter().map(|&k| grad[offset + k]),
        );
        let Some(cholesky) = (c_d.transpose() * &c_d).cholesky() else {
            return;
        };
        // y = C_d (C_dᵀ C_d)⁻¹ g_d, so that g_u −= C_uᵀ y.
        let y = &c_d * cholesky.solve(&g_d);
        for k in 0..hand.dof() {
            if self.dependent.contains(&k) {
                grad[offset + k] = 0.0;
            } else {
                grad[offset + k] -= c.column(k).dot(&y);
            }
        }
    }
}

/// `state` at `q`, the root at the identity (the loops do not depend on the root pose).
fn state_at(hand: &HandModel, q: &[f64], state: &mut KinematicState) {
    hand.update_state(&Isometry3::identity(), q, state)
        .expect("the configuration has the hand's dof");
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A Jacobian with a NaN (a body pose gone non-finite) has rank 0 at once: nalgebra's SVD
    /// would iterate on it forever.
    #[test]
    fn the_rank_of_a_non_finite_matrix_is_zero() {
        let mut m = DMatrix::identity(3, 3);
        assert_eq!(numerical_rank(&m), 3);
        m[(1, 2)] = f64::NAN;
        assert_eq!(numerical_rank(&m), 0);
    }
}
