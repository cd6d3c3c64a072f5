//! The balanced squeeze a grasp record carries: joint targets whose motors press the grasp's
//! contacts with forces that balance on the object, and the pregrasp opened from it.
//!
//! At the contacts (the object's surface points under the hand's contact points, inward
//! normals) the margin programme gives forces f̂ with G f̂ = 0 and the best friction margin
//! ([`crate::quality::margin_forces`]); they are scaled to the requested total normal force F.
//! A PD motor of stiffness K at rest against a blocked contact exerts τ = K (q_target − q), so
//! the targets that produce those forces are q + K⁻¹ Jᵀ f, taken in the free coordinates u of
//! the joint space (coupling followers move with their leaders: τ_u = Aᵀ Jᵀ f and
//! K_u = Aᵀ K A, with A = ∂q/∂u). Contacts still apart from the surface (or in it) first
//! move onto it: the damped least-squares joint motion that changes each contact's distance
//! along its normal by −d. F is lowered until every motor stays within its share of its effort
//! limit; targets are then projected onto limits and tendons. The pregrasp moves every contact
//! `pregrasp_clearance_m` off the surface along its normal the same way.

use nalgebra::{DMatrix, DVector, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::grasp::GraspContact;
use crate::hand::{HandModel, JointKind, JointSpace, KinematicState};
use crate::quality::{Contact, WrenchScaling, margin_forces};

/// Standard gravity (m/s²), for the object's weight.
const GRAVITY_M_S2: f64 = 9.81;

/// Damping of the least-squares contact motions (m², i.e. m/rad squared: a 2 cm lever arm).
const NORMAL_MOTION_DAMPING_M2: f64 = 4e-4;

/// How synthesis writes each record's `squeeze_joints` and `pregrasp_joints`. The motor
/// settings are those the targets are written for: the defaults are the validator's
/// (`six_axis_gravity/v8` and later); under other stiffnesses the forces scale but still balance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SqueezeParams {
    /// Whether records carry a balanced squeeze and its pregrasp.
    pub enabled: bool,
    /// Total normal force of the squeeze, in weights of the object (dimensionless, > 0).
    pub grip_weights: f64,
    /// The object's mass for its weight (kg).
    pub object_mass_kg: f64,
    /// Coulomb friction of the cones the forces stay inside (dimensionless).
    pub friction: f64,
    /// Motor stiffness of revolute joints (N·m/rad).
    pub revolute_stiffness_nm_per_rad: f64,
    /// Motor stiffness of prismatic joints (N/m).
    pub prismatic_stiffness_n_per_m: f64,
    /// Torque limit of revolute joints whose file gives no effort (N·m).
    pub revolute_max_torque_nm: f64,
    /// Force limit of prismatic joints whose file gives no effort (N).
    pub prismatic_max_force_n: f64,
    /// Share of each joint's effort limit the squeeze may use (0–1].
    pub effort_fraction: f64,
    /// How far the pregrasp moves each contact off the surface, along its normal (m).
    pub pregrasp_clearance_m: f64,
    /// Rigid bodies of the hand this close to the object (m) are the squeeze's contacts, each
    /// at its point closest to the surface.
    pub contact_distance_m: f64,
}

impl Default for SqueezeParams {
    fn default() -> Self {
        Self {
            enabled: true,
            grip_weights: 20.0,
            object_mass_kg: 0.1,
            friction: 0.6,
            revolute_stiffness_nm_per_rad: 2.0,
            prismatic_stiffness_n_per_m: 2000.0,
            revolute_max_torque_nm: 1.0,
            prismatic_max_force_n: 20.0,
            effort_fraction: 0.8,
            pregrasp_clearance_m: 0.01,
            contact_distance_m: 0.005,
        }
    }
}

/// Largest `pregrasp_clearance_m` and `contact_distance_m` (m): a hand's width, far beyond
/// any patch or opening.
pub const MAX_SQUEEZE_DISTANCE_M: f64 = 0.1;

impl SqueezeParams {
    /// Checks every setting, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        let invalid = |m: String| Err(HoldfastError::new(ErrorKind::InvalidArgument, m));
        let positive = [
            ("squeeze.grip_weights", self.grip_weights),
            ("squeeze.object_mass_kg", self.object_mass_kg),
            (
                "squeeze.revolute_stiffness_nm_per_rad",
                self.revolute_stiffness_nm_per_rad,
            ),
            (
                "squeeze.prismatic_stiffness_n_per_m",
                self.prismatic_stiffness_n_per_m,
            ),
            (
                "squeeze.revolute_max_torque_nm",
                self.revolute_max_torque_nm,
            ),
            ("squeeze.prismatic_max_force_n", self.prismatic_max_force_n),
        ];
        super::require_positive(&positive)?;
        super::require_non_negative(&[("squeeze.friction", self.friction)])?;
        if !(self.effort_fraction > 0.0 && self.effort_fraction <= 1.0) {
            return invalid(format!(
                "squeeze.effort_fraction must be in (0, 1], got {}",
                self.effort_fraction
            ));
        }
        for (name, v) in [
            ("squeeze.pregrasp_clearance_m", self.pregrasp_clearance_m),
            ("squeeze.contact_distance_m", self.contact_distance_m),
        ] {
            if !(0.0..=MAX_SQUEEZE_DISTANCE_M).contains(&v) {
                return invalid(format!(
                    "{name} must be in [0, {MAX_SQUEEZE_DISTANCE_M}] m, got {v}"
                ));
            }
        }
        Ok(())
    }
}

/// The record contacts' points on the object's surface (the hand point moved by its signed
/// distance along the normal) with inward normals, as the margin programme takes them; `None`
/// for a zero normal.
pub(crate) fn surface_contacts(contacts: &[GraspContact]) -> Option<Vec<Contact>> {
    contacts
        .iter()
        .map(|c| {
            let outward = Vector3::from(c.normal).try_normalize(1e-12)?;
            Some(Contact {
                point: Point3::from(c.point) - outward * c.distance,
                normal: -outward,
            })
        })
        .collect()
}

/// A record's squeeze and pregrasp, with what they were computed from.
#[derive(Debug, Clone, PartialEq)]
pub struct BalancedSqueeze {
    /// Squeeze targets per joint (rad or m, [`HandModel::movable_joints`] order).
    pub squeeze: Vec<f64>,
    /// Pregrasp per joint (rad or m).
    pub pregrasp: Vec<f64>,
    /// The contact forces on the object the targets press with (N), one per contact.
    pub forces: Vec<Vector3<f64>>,
    /// Their total normal force (N): the requested grip, or less where effort limits bind.
    pub grip_n: f64,
    /// The friction margin s* of the contacts (N per N of mean normal force).
    pub margin: f64,
}

/// One contact as the squeeze sees it: its link, the hand point (world, m), the inward normal,
/// and the signed distance from the surface (m, > 0 apart).
struct SqueezeContact {
    link: usize,
    hand_point: Point3<f64>,
    inward: Vector3<f64>,
    distance: f64,
}

/// The balanced squeeze of a grasp at joint values `q` (`state` its kinematics) with the
/// record contacts `records` (world frame = object frame). `None` when the contacts have no
/// balanced forces strictly inside their friction cones (s* ≤ 0), name an unknown link, or
/// no joint moves them: the validator then squeezes by its own rule.
pub fn balanced_squeeze(
    hand: &HandModel,
    space: &JointSpace,
    state: &KinematicState,
    q: &[f64],
    records: &[GraspContact],
    params: &SqueezeParams,
) -> Option<BalancedSqueeze> {
    if records.is_empty() {
        return None;
    }
    let on_surface = surface_contacts(records)?;
    let contacts: Vec<SqueezeContact> = records
        .iter()
        .zip(&on_surface)
        .map(|(c, s)| {
            Some(SqueezeContact {
                link: hand.link_index(&c.link)?,
                hand_point: Point3::from(c.point),
                inward: s.normal,
                distance: c.distance,
            })
        })
        .collect::<Option<_>>()?;
    let solution =
        margin_forces(&on_surface, params.friction, &WrenchScaling::default()).ok()??;
    if solution.margin <= 0.0 {
        return None;
    }
    let coords = FreeCoordinates::new(hand, space, q);
    // Joint torques per newton of grip: τ_q = Jᵀ f̂ / n (f̂ has mean normal force 1 N).
    let per_newton = 1.0 / contacts.len() as f64;
    let mut torque_q = vec![0.0; hand.jacobian_cols()];
    for (c, f) in contacts.iter().zip(&solution.forces) {
        hand.add_jacobian_transpose(
            state,
            c.link,
            &c.hand_point,
            &(f * per_newton),
            &mut torque_q,
        );
    }
    let stiffness: Vec<f64> = (0..hand.dof())
        .map(|k| match hand.dof_joint(k).kind {
            JointKind::Prismatic => params.prismatic_stiffness_n_per_m,
            _ => params.revolute_stiffness_nm_per_rad,
        })
        .collect();
    let press_per_newton = coords.compliant_motion(&torque_q[6..], &stiffness)?;
    // Each motor's torque per newton of grip, K_k (A Δu)_k, against its share of its limit.
    let requested = params.grip_weights * params.object_mass_kg * GRAVITY_M_S2;
    let grip_n = (0..hand.dof()).fold(requested, |grip, k| {
        let torque = (stiffness[k] * press_per_newton[k]).abs();
        let joint = hand.dof_joint(k);
        let limit = joint.effort.unwrap_or(match joint.kind {
            JointKind::Prismatic => params.prismatic_max_force_n,
            _ => params.revolute_max_torque_nm,
        });
        if torque > 0.0 {
            grip.min(params.effort_fraction * limit / torque)
        } else {
            grip
        }
    });
    let to_surface: Vec<f64> = contacts.iter().map(|c| -c.distance).collect();
    let clearance: Vec<f64> = contacts
        .iter()
        .map(|c| params.pregrasp_clearance_m - c.distance)
        .collect();
    let reach = coords.normal_motion(hand, state, &contacts, &to_surface)?;
    let open = coords.normal_motion(hand, state, &contacts, &clearance)?;
    let targets = |motion: &dyn Fn(usize) -> f64| {
        let mut t: Vec<f64> = (0..hand.dof()).map(|k| q[k] + motion(k)).collect();
        space.project(&mut t);
        t
    };
    let squeeze = targets(&|k| reach[k] + grip_n * press_per_newton[k]);
    let pregrasp = targets(&|k| open[k]);
    Some(BalancedSqueeze {
        squeeze,
        pregrasp,
        forces: solution
            .forces
            .iter()
            .map(|f| f * (grip_n * per_newton))
            .collect(),
        grip_n,
        margin: solution.margin,
    })
}

/// The free coordinates u of the joint space at `q` (coupling leaders and uncoupled joints)
/// and A = ∂q/∂u.
struct FreeCoordinates {
    /// Indices of the free joints.
    free: Vec<usize>,
    /// A (dof × free).
    a: DMatrix<f64>,
}

impl FreeCoordinates {
    fn new(hand: &HandModel, space: &JointSpace, q: &[f64]) -> Self {
        let free: Vec<usize> = (0..hand.dof()).filter(|&k| space.free[k]).collect();
        let mut a = DMatrix::zeros(hand.dof(), free.len());
        // Row k of A is the chained gradient of q_k: Aᵀ e_k.
        for k in 0..hand.dof() {
            let mut row = vec![0.0; hand.dof()];
            row[k] = 1.0;
            space.chain_gradient(q, &mut row, 0);
            for (column, &l) in free.iter().enumerate() {
                a[(k, column)] = row[l];
            }
        }
        Self { free, a }
    }

    /// The joint motion A Δu of compliant motors under joint torques `torque` (per joint):
    /// Δu = (Aᵀ K A)⁻¹ Aᵀ τ. `None` when no free joint carries stiffness.
    fn compliant_motion(&self, torque: &[f64], stiffness: &[f64]) -> Option<Vec<f64>> {
        let k = DMatrix::from_diagonal(&DVector::from_column_slice(stiffness));
        let k_u = self.a.transpose() * k * &self.a;
        let tau_u = self.a.transpose() * DVector::from_column_slice(torque);
        let du = k_u.cholesky()?.solve(&tau_u);
        Some((&self.a * du).as_slice().to_vec())
    }

    /// The smallest joint motion A Δu (damped least squares in u) that moves each contact
    /// `displacement[i]` (m) along its outward normal: positive values move it off the object.
    fn normal_motion(
        &self,
        hand: &HandModel,
        state: &KinematicState,
        contacts: &[SqueezeContact],
        displacement: &[f64],
    ) -> Option<Vec<f64>> {
        // Row i: ∂(outward·xᵢ)/∂u = Aᵀ Jᵢᵀ(−inward), over the free coordinates.
        let mut b = DMatrix::zeros(contacts.len(), self.free.len());
        for (i, c) in contacts.iter().enumerate() {
            let mut row = vec![0.0; hand.jacobian_cols()];
            hand.add_jacobian_transpose(state, c.link, &c.hand_point, &(-c.inward), &mut row);
            let row_q = DVector::from_column_slice(&row[6..]);
            b.row_mut(i)
                .copy_from(&(self.a.transpose() * row_q).transpose());
        }
        // Damping (m²): a contact whose joints barely move it along its normal (lever arms
        // well under 2 cm, or the palm, which none moves) asks for little joint motion
        // instead of a swing.
        let gram = &b * b.transpose()
            + DMatrix::identity(contacts.len(), contacts.len()) * NORMAL_MOTION_DAMPING_M2;
        let weights = gram
            .cholesky()?
            .solve(&DVector::from_column_slice(displacement));
        let du = b.transpose() * weights;
        Some((&self.a * du).as_slice().to_vec())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hand::HandLoadOptions;
    use nalgebra::Isometry3;

    /// The jaw fixture with both fingers `opening` m from the centre plane: the hand, its
    /// joint space, its kinematics and its joint values.
    fn jaw_at(opening: f64) -> (HandModel, JointSpace, KinematicState, Vec<f64>) {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/fixtures/hands/parallel_jaw.urdf"
        );
        let hand = HandModel::load(path, &HandLoadOptions::default()).unwrap();
        let space = JointSpace::new(&hand);
        let q = vec![opening, opening];
        let mut state = hand.new_state();
        hand.update_state(&Isometry3::identity(), &q, &mut state)
            .unwrap();
        (hand, space, state, q)
    }

    fn contact(link: &str, y: f64, outward_y: f64, distance: f64) -> GraspContact {
        GraspContact {
            link: link.into(),
            point: [0.0, y, 0.03],
            normal: [0.0, outward_y, 0.0],
            distance,
        }
    }

    /// The jaw's fingers on the faces y = ±0.02 m of a box (the right finger mimics the left):
    /// the forces are ±F/2 along the normals (they balance, no tangential part, s* = μ), the
    /// shared coordinate closes by F / (2K), and the pregrasp opens it by the clearance
    /// (damped: 2c / (2 + λ)).
    #[test]
    fn a_parallel_jaw_squeezes_in_closed_form() {
        let (hand, space, state, q) = jaw_at(0.02);
        let contacts = [
            contact("left_finger", 0.02, 1.0, 0.0),
            contact("right_finger", -0.02, -1.0, 0.0),
        ];
        let params = SqueezeParams::default();
        let b = balanced_squeeze(&hand, &space, &state, &q, &contacts, &params).unwrap();
        let grip = 20.0 * 0.1 * 9.81;
        assert!((b.grip_n - grip).abs() < 1e-12, "grip {}", b.grip_n);
        assert!((b.margin - 0.6).abs() < 1e-6, "margin {}", b.margin);
        let net: Vector3<f64> = b.forces.iter().sum();
        assert!(net.norm() < 1e-6 * grip, "net force {net:?}");
        for (f, sign) in b.forces.iter().zip([-1.0, 1.0]) {
            assert!(
                (f - Vector3::y() * (sign * grip / 2.0)).norm() < 1e-6 * grip,
                "{f:?}"
            );
        }
        let close = grip / (2.0 * params.prismatic_stiffness_n_per_m);
        for target in &b.squeeze {
            assert!(
                (target - (0.02 - close)).abs() < 1e-9,
                "squeeze {:?}",
                b.squeeze
            );
        }
        let open = 2.0 * params.pregrasp_clearance_m / (2.0 + NORMAL_MOTION_DAMPING_M2);
        for target in &b.pregrasp {
            assert!(
                (target - (0.02 + open)).abs() < 1e-9,
                "pregrasp {:?}",
                b.pregrasp
            );
        }
    }

    /// Fingers 2 mm off the faces first close the gap, then press as before; an effort limit
    /// below the grip's share lowers the grip to what the motors may give, still balanced.
    #[test]
    fn the_squeeze_closes_gaps_and_honours_effort_limits() {
        let (mut hand, space, state, q) = jaw_at(0.022);
        let contacts = [
            contact("left_finger", 0.022, 1.0, 0.002),
            contact("right_finger", -0.022, -1.0, 0.002),
        ];
        let params = SqueezeParams::default();
        let free = balanced_squeeze(&hand, &space, &state, &q, &contacts, &params).unwrap();
        let reach = 2.0 * 0.002 / (2.0 + NORMAL_MOTION_DAMPING_M2);
        let close = free.grip_n / (2.0 * params.prismatic_stiffness_n_per_m);
        assert!((free.squeeze[0] - (0.022 - reach - close)).abs() < 1e-9);
        // Each finger's motor presses F/2 and may give 0.8 × 1 N: the grip falls to 1.6 N.
        for j in hand
            .joints
            .iter_mut()
            .filter(|j| j.kind == JointKind::Prismatic)
        {
            j.effort = Some(1.0);
        }
        let limited = balanced_squeeze(&hand, &space, &state, &q, &contacts, &params).unwrap();
        assert!(
            (limited.grip_n - 2.0 * 0.8).abs() < 1e-9,
            "grip {}",
            limited.grip_n
        );
        let net: Vector3<f64> = limited.forces.iter().sum();
        assert!(net.norm() < 1e-6, "net force {net:?}");
    }

    /// One finger alone cannot balance: no squeeze (the validator's rule stands in).
    #[test]
    fn an_unbalanced_contact_set_has_no_squeeze() {
        let (hand, space, state, q) = jaw_at(0.02);
        let contacts = [contact("left_finger", 0.02, 1.0, 0.0)];
        assert!(
            balanced_squeeze(
                &hand,
                &space,
                &state,
                &q,
                &contacts,
                &SqueezeParams::default()
            )
            .is_none()
        );
    }
}
