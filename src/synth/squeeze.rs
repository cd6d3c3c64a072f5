//! The balanced squeeze a grasp record carries: joint targets whose motors press the grasp's
//! contacts with forces that balance on the object, and the pregrasp opened from it.
//!
//! At the contacts (the object's surface points under the hand's contact points, inward
//! normals) the margin programme gives forces f̂ with G f̂ = 0 and the best friction margin
//! ([`crate::quality::margin_forces`]); they are scaled to the requested total normal force F.
//! A PD motor of stiffness K at rest against a blocked contact exerts τ = K (q_target − q), so
//! the targets that produce those forces are q + K⁻¹ Jᵀ f, taken in the free coordinates u of
//! the joint space (coupling followers and loop dependents move with the rest: τ_u = Aᵀ Jᵀ f
//! and K_u = Aᵀ K A, with A = ∂q/∂u). Contacts still apart from the surface (or in it) first
//! move onto it: the damped least-squares joint motion that changes each contact's distance
//! along its normal by −d. F is lowered until every motor stays within its share of its effort
//! limit; targets are then projected onto limits and tendons.
//!
//! Written for the hand's own actuators (`file_actuation`, as `six_axis_gravity/v10` drives a
//! hand whose file declares them), K is the drive's: each actuator exerts F = wᵀ Δq at the
//! grasp for target offsets Δq ([`crate::hand::Actuator::force_per_target`]) along its moment
//! arms a, so T = Σ a wᵀ, and the springs' torques τ_s at the grasp are held too:
//! (Aᵀ T A) Δu = Aᵀ (Jᵀ f − τ_s), with the two-joint tendons that carry a passive joint folded
//! into A. Where the actuators drive fewer freedoms than u has, the forces are first sought
//! among those the mechanism holds still: A′ᵀ (Jᵀ f − Σ aₑ Fₑ − τ_stops) = A′ᵀ τ_s for some
//! actuator forces Fₑ of the signs their force ranges allow (a tendon only pulls) and
//! reactions of the stops of joints at their limits, with the actuators exerting a real share
//! of the torque ([`crate::quality::margin_forces_constrained`]); the drive then presses
//! Jᵀ f − τ_stops. Without such forces Δu is the least-squares match (pseudo-inverse) and the
//! record says so. F is lowered until every actuator stays within its
//! share of its force range. The pregrasp moves every contact `pregrasp_clearance_m` off the
//! surface along its normal the same way.

use nalgebra::{DMatrix, DVector, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::grasp::GraspContact;
use crate::hand::{HandModel, JointDrive, JointKind, JointSpace, KinematicState};
use crate::quality::{
    Contact, ForceEqualities, MarginForces, WrenchScaling, margin_forces, margin_forces_constrained,
};

/// Standard gravity (m/s²), for the object's weight.
const GRAVITY_M_S2: f64 = 9.81;

/// A revolute joint this close to a limit (rad) rests on its stop: the stop can take joint
/// torque towards the range (about 1°: a 25 mm phalanx moves 0.5 mm to reach it).
pub const AT_LIMIT_RAD: f64 = 0.02;

/// A prismatic joint this close to a limit (m) rests on its stop.
pub const AT_LIMIT_M: f64 = 0.0005;

/// The least share of the contacts' joint torque an underactuated drive's one-signed
/// actuators must exert at its squeeze's forces ([`SqueezeDrive::joint_equilibrium`]):
/// forces the stops hold alone are internal ones that rigid statics allows but nothing
/// produces (a hand at rest on its stops does not squeeze).
const MIN_DRIVE_SHARE: f64 = 0.1;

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
    /// Write the targets for the hand's own actuators, as the validator's `file_actuation`
    /// drives a hand whose file declares them (`six_axis_gravity/v10` and later): the forces
    /// are those the actuators can exert through their moment arms, within their force and
    /// control ranges, with the joints' springs. Off, or for a hand without actuators, they
    /// are written for a motor of the stiffnesses above on every joint. A job that
    /// validates what it synthesizes sets this from its protocol
    /// (`jobs::squeeze_written_for`).
    pub file_actuation: bool,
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
            file_actuation: true,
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
    /// Whether the drive presses with exactly these forces: a motor on every joint, or
    /// actuators (with the stops of joints at their limits) whose reach the forces were
    /// chosen within. False where fewer actuators than freedoms cannot hold any balanced
    /// forces at these contacts: the targets are then the least-squares match, and the
    /// mechanism settles elsewhere.
    pub actuated_equilibrium: bool,
    /// How the object moves under the trials' loads while the squeeze holds it
    /// ([`LoadResponse`]); `None` where its solution is not finite.
    pub load: Option<LoadResponse>,
}

/// The object's predicted motion when a load of its weight pulls it along each of ±x, ±y,
/// ±z (as in the gravity trials) and the squeeze's motors and contacts hold it, from the
/// statics of the grasp's stiffness: the drive's stiffness T over the coordinates it moves
/// (joint springs included) and stiff contacts that stick
/// ([`LOAD_CONTACT_STIFFNESS_N_PER_M`]); the worst over the six directions (linear, so −w
/// moves the object by the opposite of w's motion). A grasp whose fingers give way under the load turns
/// the object in the trials: on the Shadow hand's servos (1 N·m/rad), 112 of 147 grasps
/// predicted to turn under 1° held, 5 of 28 above it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LoadResponse {
    /// Largest rotation of the object (degrees, small-angle).
    pub rotation_deg: f64,
    /// Largest displacement of its centre of mass (m).
    pub displacement_m: f64,
}

/// Stiffness of a sticking contact in the load response (N/m): stiff beside the motors
/// (a 2 N·m/rad motor at a 5 cm lever is 800 N/m), so the joints take the compliance.
pub const LOAD_CONTACT_STIFFNESS_N_PER_M: f64 = 1e5;

/// One contact as the squeeze sees it: its link, the hand point (world, m), the inward normal,
/// and the signed distance from the surface (m, > 0 apart).
struct SqueezeContact {
    link: usize,
    hand_point: Point3<f64>,
    inward: Vector3<f64>,
    distance: f64,
}

/// A grasp as the squeeze sees it: its contacts, the free coordinates at `q`, the drive the
/// targets are written for and the coordinates that drive moves.
struct SqueezeProblem {
    contacts: Vec<SqueezeContact>,
    /// The contacts on the surface, inward normals (the margin programme's input).
    on_surface: Vec<Contact>,
    coords: FreeCoordinates,
    drive: SqueezeDrive,
    actuated_coordinates: Option<ActuatedCoordinates>,
    /// The requested total normal force (N).
    requested: f64,
}

impl SqueezeProblem {
    /// `None` without contacts or when one names an unknown link.
    fn new(
        hand: &HandModel,
        space: &JointSpace,
        q: &[f64],
        records: &[GraspContact],
        params: &SqueezeParams,
    ) -> Option<Self> {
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
        let coords = FreeCoordinates::new(hand, space, q);
        let drive = SqueezeDrive::new(hand, q, params);
        let actuated_coordinates = drive.actuated_coordinates(&coords);
        Some(Self {
            contacts,
            on_surface,
            coords,
            drive,
            actuated_coordinates,
            requested: params.grip_weights * params.object_mass_kg * GRAVITY_M_S2,
        })
    }

    /// Through fewer actuators than freedoms, the balanced forces with the best margin that
    /// the mechanism also holds still (joint torques its actuators and the stops of joints at
    /// their limits can exert, [`SqueezeDrive::joint_equilibrium`]), with the stops' torques
    /// per joint; `None` when the drive is not underactuated or no such forces lie strictly
    /// inside the cones.
    fn held_forces(
        &self,
        hand: &HandModel,
        state: &KinematicState,
        q: &[f64],
        friction: f64,
    ) -> Option<(MarginForces, Vec<f64>)> {
        let coordinates = self
            .actuated_coordinates
            .as_ref()
            .filter(|c| c.underactuated)?;
        let equilibrium = self.drive.joint_equilibrium(
            hand,
            state,
            q,
            &self.contacts,
            coordinates,
            self.requested,
        );
        margin_forces_constrained(
            &self.on_surface,
            friction,
            &WrenchScaling::default(),
            &equilibrium.equalities,
        )
        .ok()
        .flatten()
        .filter(|(s, _)| s.margin > 0.0)
        .map(|(s, unknowns)| (s, equilibrium.stop_torques(&unknowns)))
    }
}

/// The balanced squeeze of a grasp at joint values `q` (`state` its kinematics) with the
/// record contacts `records` (world frame = object frame). `None` when the contacts have no
/// balanced forces strictly inside their friction cones (s* ≤ 0), name an unknown link, or
/// no joint moves them: the validator then squeezes by its own rule. `center_of_mass`
/// (object frame, m) is where the trials' loads act ([`LoadResponse`]).
pub fn balanced_squeeze(
    hand: &HandModel,
    space: &JointSpace,
    state: &KinematicState,
    q: &[f64],
    records: &[GraspContact],
    params: &SqueezeParams,
    center_of_mass: &Point3<f64>,
) -> Option<BalancedSqueeze> {
    let problem = SqueezeProblem::new(hand, space, q, records, params)?;
    let actuated = problem.held_forces(hand, state, q, params.friction);
    let actuated_equilibrium = actuated.is_some() || problem.drive.diagonal.is_some();
    let (solution, stop_torque) = match actuated {
        Some(found) => found,
        None => (
            margin_forces(
                &problem.on_surface,
                params.friction,
                &WrenchScaling::default(),
            )
            .ok()??,
            vec![0.0; hand.dof()],
        ),
    };
    let SqueezeProblem {
        contacts,
        coords,
        drive,
        actuated_coordinates,
        requested,
        ..
    } = problem;
    if solution.margin <= 0.0 {
        return None;
    }
    // Joint torques per newton of grip: τ_q = (Jᵀ f̂ − τ_stops) / n (f̂ has mean normal force
    // 1 N): what the drive exerts, the joint stops taking the rest.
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
    for (t, stop) in torque_q[6..].iter_mut().zip(&stop_torque) {
        *t -= stop * per_newton;
    }
    let press = drive.press(&coords, actuated_coordinates.as_ref(), &torque_q[6..])?;
    let grip_n = drive.grip_within_bounds(&press, requested);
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
    let squeeze_motion = |k: usize| reach[k] + grip_n * press.per_newton[k] + press.passive[k];
    let mut squeeze = targets(&squeeze_motion);
    let intended: Vec<f64> = (0..hand.dof()).map(squeeze_motion).collect();
    drive.restore_forces(hand, space, q, &intended, &mut squeeze);
    let pregrasp = targets(&|k| open[k]);
    let forces: Vec<Vector3<f64>> = solution
        .forces
        .iter()
        .map(|f| f * (grip_n * per_newton))
        .collect();
    let stiff_coordinates = actuated_coordinates.as_ref().map_or(&coords.a, |c| &c.a);
    let load = load_response(
        &contact_jacobians(hand, state, &contacts),
        &drive.stiffness(hand),
        stiff_coordinates,
        &contacts,
        center_of_mass,
        params,
    );
    Some(BalancedSqueeze {
        squeeze,
        pregrasp,
        forces,
        grip_n,
        margin: solution.margin,
        actuated_equilibrium,
        load,
    })
}

/// The contacts' Jacobians: ∂xᵢ/∂q stacked (3n × dof), contact i in rows 3i..3i+3.
fn contact_jacobians(
    hand: &HandModel,
    state: &KinematicState,
    contacts: &[SqueezeContact],
) -> DMatrix<f64> {
    let dof = hand.dof();
    let mut j = DMatrix::zeros(3 * contacts.len(), dof);
    for (i, c) in contacts.iter().enumerate() {
        for axis in 0..3 {
            let mut column = vec![0.0; hand.jacobian_cols()];
            hand.add_jacobian_transpose(
                state,
                c.link,
                &c.hand_point,
                &Vector3::ith(axis, 1.0),
                &mut column,
            );
            j.row_mut(3 * i + axis)
                .copy_from(&DVector::from_column_slice(&column[6..]).transpose());
        }
    }
    j
}

/// [`LoadResponse`] of contacts with Jacobians `jacobians` (3n × dof), a drive of joint stiffness `stiffness` (dof × dof) over the
/// coordinates `a` = ∂q/∂u it moves. Minimises the potential
/// ½ δuᵀ Aᵀ T A δu + ½ k Σᵢ ‖Jᵢ A δu − (δt + δθ × rᵢ)‖² − wᵀ (δt, δθ) for each load w (the
/// weight at the centre of mass, rᵢ from it to contact i).
fn load_response(
    jacobians: &DMatrix<f64>,
    stiffness: &DMatrix<f64>,
    a: &DMatrix<f64>,
    contacts: &[SqueezeContact],
    center_of_mass: &Point3<f64>,
    params: &SqueezeParams,
) -> Option<LoadResponse> {
    let k = LOAD_CONTACT_STIFFNESS_N_PER_M;
    let n = contacts.len();
    let u = a.ncols();
    let j = jacobians * a;
    // Gᵀ: object motion (δt, δθ) to each contact point's motion, δt + δθ × rᵢ.
    let mut g_t = DMatrix::zeros(3 * n, 6);
    for (i, c) in contacts.iter().enumerate() {
        let r = c.hand_point - center_of_mass;
        for axis in 0..3 {
            g_t[(3 * i + axis, axis)] = 1.0;
        }
        let cross = r.cross_matrix();
        g_t.view_mut((3 * i, 3), (3, 3)).copy_from(&(-cross));
    }
    let size = u + 6;
    let mut system = DMatrix::zeros(size, size);
    let k_u = a.transpose() * stiffness * a;
    let k_u = (&k_u + k_u.transpose()) * 0.5;
    system
        .view_mut((0, 0), (u, u))
        .copy_from(&(k_u + j.transpose() * &j * k));
    let coupling = j.transpose() * &g_t * (-k);
    system.view_mut((0, u), (u, 6)).copy_from(&coupling);
    system
        .view_mut((u, 0), (6, u))
        .copy_from(&coupling.transpose());
    system
        .view_mut((u, u), (6, 6))
        .copy_from(&(g_t.transpose() * &g_t * k));
    // Coordinates nothing holds (a finger neither driven nor touching) take no load.
    let scale = (0..size).fold(0.0f64, |m, i| m.max(system[(i, i)]));
    for i in 0..size {
        system[(i, i)] += 1e-9 * scale;
    }
    let lu = system.lu();
    let weight = params.object_mass_kg * GRAVITY_M_S2;
    let mut worst = LoadResponse {
        rotation_deg: 0.0,
        displacement_m: 0.0,
    };
    for axis in 0..3 {
        let mut rhs = DVector::zeros(size);
        rhs[u + axis] = weight;
        let solution = lu.solve(&rhs)?;
        let motion = solution.rows(u, 6);
        if !motion.iter().all(|v| v.is_finite()) {
            return None;
        }
        worst.displacement_m = worst.displacement_m.max(motion.rows(0, 3).norm());
        worst.rotation_deg = worst
            .rotation_deg
            .max(motion.rows(3, 3).norm().to_degrees());
    }
    Some(worst)
}

/// A source of joint torque the squeeze's targets set: at rest at the grasp it exerts
/// F = wᵀ Δq (N or N·m) for target offsets Δq, along moment arms a (joint torques a F),
/// within `bounds`.
struct DriveElement {
    arms: Vec<(usize, f64)>,
    per_target: Vec<(usize, f64)>,
    bounds: [f64; 2],
}

impl DriveElement {
    /// The sign its force keeps (+1 or −1) when its bounds allow one sign only.
    fn force_sign(&self) -> Option<f64> {
        match self.bounds {
            [lo, _] if lo >= 0.0 => Some(1.0),
            [_, hi] if hi <= 0.0 => Some(-1.0),
            _ => None,
        }
    }

    /// Its force for target offsets `motion` (N or N·m).
    fn force(&self, motion: &[f64]) -> f64 {
        self.per_target.iter().map(|&(k, w)| w * motion[k]).sum()
    }
}

/// The coordinates the actuators move the hand in ([`SqueezeDrive::actuated_coordinates`]).
struct ActuatedCoordinates {
    /// A′ = ∂q/∂u′ (dof × u′).
    a: DMatrix<f64>,
    /// (A′ᵀ T A′)⁺ (u′ × u′).
    inverse: DMatrix<f64>,
    /// Whether the actuators miss some directions of u′ (A′ᵀ T A′ is singular).
    underactuated: bool,
}

/// The squeeze's joint motion: per newton of grip, and at zero grip (what the springs need
/// to be held at the grasp), rad or m per configuration entry.
struct Press {
    per_newton: Vec<f64>,
    passive: Vec<f64>,
}

/// The joint equilibrium of a hand at rest at a grasp ([`SqueezeDrive::joint_equilibrium`]).
struct JointEquilibrium {
    equalities: ForceEqualities,
    /// Index of the first stop reaction among the unknowns (the drive's forces come first).
    first_stop: usize,
    /// The joints at a limit, with the sign of the torque their stop exerts.
    stops: Vec<(usize, f64)>,
    dof: usize,
}

impl JointEquilibrium {
    /// The joint torques of the stops (per joint, N·m or N per N of mean normal force) at
    /// the programme's `unknowns`.
    fn stop_torques(&self, unknowns: &[f64]) -> Vec<f64> {
        let mut torques = vec![0.0; self.dof];
        for (s, &(k, sign)) in self.stops.iter().enumerate() {
            torques[k] += sign * unknowns[self.first_stop + s].max(0.0);
        }
        torques
    }
}

/// What the squeeze's targets drive: a motor of the protocol's stiffness on every joint, or
/// the hand's own actuators ([`crate::hand::JointDrive`]).
struct SqueezeDrive {
    elements: Vec<DriveElement>,
    /// The motors' stiffnesses when every joint has its own.
    diagonal: Option<Vec<f64>>,
    /// Two-joint limited tendons whose window joint nothing drives: the file's actuation
    /// carries that joint with the other, `(follower, leader, coefficient)`
    /// ([`HandModel::tendon_couplings`]).
    tendon_coupled: Vec<(usize, usize, f64)>,
    /// The springs' joint torques at the grasp (N·m or N).
    spring_torque: Vec<f64>,
}

impl SqueezeDrive {
    fn new(hand: &HandModel, q: &[f64], params: &SqueezeParams) -> Self {
        let stiffness: Vec<f64> = (0..hand.dof())
            .map(|k| match hand.dof_joint(k).kind {
                JointKind::Prismatic => params.prismatic_stiffness_n_per_m,
                _ => params.revolute_stiffness_nm_per_rad,
            })
            .collect();
        let limit = |k: usize| {
            let joint = hand.dof_joint(k);
            joint.effort.unwrap_or(match joint.kind {
                JointKind::Prismatic => params.prismatic_max_force_n,
                _ => params.revolute_max_torque_nm,
            })
        };
        let share = |[lo, hi]: [f64; 2]| [lo * params.effort_fraction, hi * params.effort_fraction];
        // A joint's own motor: arm 1, the protocol's stiffness, its share of ±its limit.
        let joint_motor = |k: usize| DriveElement {
            arms: vec![(k, 1.0)],
            per_target: vec![(k, stiffness[k])],
            bounds: share([-limit(k), limit(k)]),
        };
        if !(params.file_actuation && hand.drives_itself()) {
            let elements = (0..hand.dof()).map(joint_motor).collect();
            return Self {
                elements,
                diagonal: Some(stiffness),
                tendon_coupled: Vec::new(),
                spring_torque: vec![0.0; hand.dof()],
            };
        }
        let drives = hand.joint_drives();
        let mut elements: Vec<DriveElement> = hand
            .actuators
            .iter()
            .map(|a| DriveElement {
                arms: a.moment_arms(),
                per_target: a.force_per_target(&stiffness),
                bounds: share(a.force_bounds()),
            })
            .collect();
        for (k, drive) in drives.iter().enumerate() {
            if *drive == JointDrive::FollowerMotor {
                elements.push(joint_motor(k));
            }
        }
        Self {
            elements,
            diagonal: None,
            tendon_coupled: hand.tendon_couplings(&drives),
            spring_torque: (0..hand.dof())
                .map(|k| {
                    hand.dof_joint(k)
                        .spring
                        .map_or(0.0, |s| -s.stiffness * (q[k] - s.reference))
                })
                .collect(),
        }
    }

    /// The drive's joint stiffness at rest at the grasp, T = Σₑ aₑ wₑᵀ plus the joints'
    /// springs (dof × dof, N·m/rad or N/m).
    fn stiffness(&self, hand: &HandModel) -> DMatrix<f64> {
        let dof = hand.dof();
        let mut t = self.torque_per_target(dof);
        if self.diagonal.is_none() {
            for k in 0..dof {
                if let Some(spring) = hand.dof_joint(k).spring {
                    t[(k, k)] += spring.stiffness;
                }
            }
        }
        t
    }

    /// The drive's joint torques per target offset at rest at the grasp, T = Σₑ aₑ wₑᵀ
    /// (dof × dof).
    fn torque_per_target(&self, dof: usize) -> DMatrix<f64> {
        let mut t = DMatrix::zeros(dof, dof);
        for e in &self.elements {
            for &(i, arm) in &e.arms {
                for &(j, w) in &e.per_target {
                    t[(i, j)] += arm * w;
                }
            }
        }
        t
    }

    /// The joint motion whose drive torques, at rest against the blocked contacts, are the
    /// joint torques `torque` per newton of grip (and hold the springs at zero grip). With a
    /// motor on every joint it is exact; through fewer actuators than free coordinates it is
    /// the least-squares match over the motions they can drive (the fingers then settle
    /// where the mechanism balances). `None` when nothing drives the contacts.
    fn press(
        &self,
        coords: &FreeCoordinates,
        actuated: Option<&ActuatedCoordinates>,
        torque: &[f64],
    ) -> Option<Press> {
        if let Some(stiffness) = &self.diagonal {
            return Some(Press {
                per_newton: coords.compliant_motion(torque, stiffness)?,
                passive: vec![0.0; torque.len()],
            });
        }
        let ActuatedCoordinates { a, inverse, .. } = actuated?;
        let motion = |joint_torque: DVector<f64>| {
            (a * (inverse * (a.transpose() * joint_torque)))
                .as_slice()
                .to_vec()
        };
        let per_newton = motion(DVector::from_column_slice(torque));
        let passive = motion(-DVector::from_column_slice(&self.spring_torque));
        Some(Press {
            per_newton,
            passive,
        })
    }

    /// The coordinates the actuators move the hand in (`None` with a motor on every joint, or
    /// when no actuator moves any): A′ = ∂q/∂u′, the free coordinates less the
    /// tendon-coupled followers, which move with their leaders; the pseudo-inverse of the
    /// drive torques per target offset in them, (A′ᵀ T A′)⁺ with T = Σ a wᵀ; and whether
    /// that is singular (the drive cannot exert every joint torque over u′).
    fn actuated_coordinates(&self, coords: &FreeCoordinates) -> Option<ActuatedCoordinates> {
        if self.diagonal.is_some() {
            return None;
        }
        let followers: Vec<usize> = self.tendon_coupled.iter().map(|c| c.0).collect();
        let columns: Vec<usize> = (0..coords.free.len())
            .filter(|&c| !followers.contains(&coords.free[c]))
            .collect();
        let mut a = coords.a.select_columns(&columns);
        for &(follower, leader, coefficient) in &self.tendon_coupled {
            let row = a.row(leader) * coefficient;
            a.row_mut(follower).copy_from(&row);
        }
        let t_u = a.transpose() * self.torque_per_target(coords.a.nrows()) * &a;
        let largest = t_u.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if t_u.is_empty() || largest == 0.0 {
            return None;
        }
        let tolerance = 1e-9 * largest;
        let svd = t_u.svd(true, true);
        let underactuated = svd.singular_values.iter().any(|&v| v <= tolerance);
        let inverse = svd.pseudo_inverse(tolerance).ok()?;
        Some(ActuatedCoordinates {
            a,
            inverse,
            underactuated,
        })
    }

    /// The joint equilibrium of the hand at rest at the grasp, over the coordinates u′, as
    /// equalities on the margin programme's forces f (mean normal force 1 N, so the springs'
    /// torques scale by n / `grip_n`): A′ᵀ (Jᵀ f − Σₑ aₑ Fₑ − Σₖ σₖ λₖ eₖ) = A′ᵀ τ_springs.
    /// The unknowns are every drive element's force Fₑ (≥ 0 or ≤ 0 where its bounds have one
    /// sign) and the reaction λₖ ≥ 0 of each joint within [`AT_LIMIT_RAD`] (or
    /// [`AT_LIMIT_M`]) of a limit, σₖ = +1 at its lower limit and −1 at its upper. Each row
    /// is scaled to unit norm.
    fn joint_equilibrium(
        &self,
        hand: &HandModel,
        state: &KinematicState,
        q: &[f64],
        contacts: &[SqueezeContact],
        coordinates: &ActuatedCoordinates,
        grip_n: f64,
    ) -> JointEquilibrium {
        let dof = hand.dof();
        let jt = contact_jacobians(hand, state, contacts).transpose();
        let stops: Vec<(usize, f64)> = (0..dof)
            .filter_map(|k| {
                let joint = hand.dof_joint(k);
                let near = match joint.kind {
                    JointKind::Prismatic => AT_LIMIT_M,
                    _ => AT_LIMIT_RAD,
                };
                if q[k] - joint.lower <= near {
                    Some((k, 1.0))
                } else if joint.upper - q[k] <= near {
                    Some((k, -1.0))
                } else {
                    None
                }
            })
            .collect();
        // Joint torques per unit of each unknown, with its sign condition.
        let mut columns = DMatrix::zeros(dof, self.elements.len() + stops.len());
        let mut nonnegative = Vec::with_capacity(columns.ncols());
        for (e, element) in self.elements.iter().enumerate() {
            let sign = element.force_sign();
            for &(k, arm) in &element.arms {
                columns[(k, e)] -= arm * sign.unwrap_or(1.0);
            }
            nonnegative.push(sign.is_some());
        }
        for (s, &(k, sign)) in stops.iter().enumerate() {
            columns[(k, self.elements.len() + s)] = -sign;
            nonnegative.push(true);
        }
        let a_t = coordinates.a.transpose();
        let mut forces = &a_t * jt;
        let mut unknowns = &a_t * columns;
        let springs = &a_t * DVector::from_column_slice(&self.spring_torque);
        let mut rhs: Vec<f64> = springs
            .iter()
            .map(|t| t * contacts.len() as f64 / grip_n)
            .collect();
        // The drive's share: Σₑ ‖A′ᵀ aₑ‖ Fₑ − slack = MIN_DRIVE_SHARE · T over the one-signed
        // actuators, slack ≥ 0, with T the mean joint torque (over u′) of one contact's unit
        // normal force.
        let mean_contact_torque = contacts
            .iter()
            .enumerate()
            .map(|(i, c)| (forces.columns(3 * i, 3) * c.inward).norm())
            .sum::<f64>()
            / contacts.len() as f64;
        let signed: Vec<usize> = (0..self.elements.len())
            .filter(|&e| nonnegative[e])
            .collect();
        if !signed.is_empty() && mean_contact_torque > 0.0 {
            let rows = forces.nrows();
            let columns = unknowns.ncols();
            forces = forces.insert_row(rows, 0.0);
            unknowns = unknowns.insert_row(rows, 0.0).insert_column(columns, 0.0);
            for &e in &signed {
                unknowns[(rows, e)] = unknowns.column(e).norm();
            }
            unknowns[(rows, columns)] = -1.0;
            nonnegative.push(true);
            rhs.push(MIN_DRIVE_SHARE * mean_contact_torque);
        }
        for (r, value) in rhs.iter_mut().enumerate() {
            let norm = (forces.row(r).norm_squared() + unknowns.row(r).norm_squared()).sqrt();
            if norm > 0.0 {
                forces.row_mut(r).scale_mut(1.0 / norm);
                unknowns.row_mut(r).scale_mut(1.0 / norm);
                *value /= norm;
            }
        }
        JointEquilibrium {
            equalities: ForceEqualities {
                forces,
                unknowns,
                nonnegative,
                rhs,
            },
            first_stop: self.elements.len(),
            stops,
            dof,
        }
    }

    /// Through the hand's own actuators, gives back to each the force its target offsets
    /// `intended` (rad or m per joint) asked of it and the joint limits clipped from
    /// `targets`: an actuator whose arms span several joints (a tendon) reads its force from
    /// all of their targets, so what a curled joint's limit removes is moved onto its joints
    /// that have room, along its gradient w. A motor on every joint keeps the clipped
    /// targets (the stop takes that joint's share).
    fn restore_forces(
        &self,
        hand: &HandModel,
        space: &JointSpace,
        q: &[f64],
        intended: &[f64],
        targets: &mut [f64],
    ) {
        if self.diagonal.is_some() {
            return;
        }
        for element in &self.elements {
            // Two passes: a shifted target may itself reach a limit.
            for _ in 0..2 {
                let motion: Vec<f64> = (0..hand.dof()).map(|k| targets[k] - q[k]).collect();
                let missing = element.force(intended) - element.force(&motion);
                let room: Vec<(usize, f64)> = element
                    .per_target
                    .iter()
                    .copied()
                    .filter(|&(k, w)| {
                        let joint = hand.dof_joint(k);
                        let up = missing * w > 0.0;
                        w != 0.0
                            && if up {
                                targets[k] < joint.upper
                            } else {
                                targets[k] > joint.lower
                            }
                    })
                    .collect();
                let norm2: f64 = room.iter().map(|(_, w)| w * w).sum();
                if missing.abs() <= 1e-12 * element.force(intended).abs().max(1e-9) || norm2 == 0.0
                {
                    break;
                }
                for (k, w) in room {
                    targets[k] += missing * w / norm2;
                }
                space.project(targets);
            }
        }
    }

    /// The largest grip (N) up to `requested` at which every element stays within its
    /// bounds (never below 0).
    fn grip_within_bounds(&self, press: &Press, requested: f64) -> f64 {
        self.elements.iter().fold(requested, |grip, e| {
            let per_newton = e.force(&press.per_newton);
            let passive = e.force(&press.passive);
            let bound = if per_newton > 0.0 {
                (e.bounds[1] - passive) / per_newton
            } else if per_newton < 0.0 {
                (e.bounds[0] - passive) / per_newton
            } else {
                return grip;
            };
            grip.min(bound.max(0.0))
        })
    }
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
    use nalgebra::{Isometry3, Point3, Vector3};

    /// The balanced squeeze with the loads acting at the origin (the tests that do not look
    /// at the load response).
    fn squeeze_at_origin(
        hand: &HandModel,
        space: &JointSpace,
        state: &KinematicState,
        q: &[f64],
        contacts: &[GraspContact],
        params: &SqueezeParams,
    ) -> Option<BalancedSqueeze> {
        balanced_squeeze(hand, space, state, q, contacts, params, &Point3::origin())
    }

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
        let b = squeeze_at_origin(&hand, &space, &state, &q, &contacts, &params).unwrap();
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

    /// Under a load of its weight W, a box pinched by the jaw at y = ±0.02 m (centre of mass
    /// on the line between the contacts) moves by the stiffnesses in series: the coupled
    /// fingers cannot follow it, so the contacts alone give way, W / (2k); two independent
    /// fingers follow it along y against their motors K, W (K + k) / (2 K k). It does not
    /// turn. With the centre of mass 1 cm off that line, the load across it turns the box
    /// about the line, which only the contacts' twist could resist: far past the trials' 15°.
    #[test]
    fn a_pinch_gives_way_by_its_stiffnesses_in_series() {
        let (mut hand, _, state, q) = jaw_at(0.02);
        let contacts = [
            contact("left_finger", 0.02, 1.0, 0.0),
            contact("right_finger", -0.02, -1.0, 0.0),
        ];
        let params = SqueezeParams::default();
        let weight = params.object_mass_kg * GRAVITY_M_S2;
        let (k, motor) = (
            LOAD_CONTACT_STIFFNESS_N_PER_M,
            params.prismatic_stiffness_n_per_m,
        );
        let on_line = Point3::new(0.0, 0.0, 0.03);
        let response = |hand: &HandModel, center: &Point3<f64>| {
            let space = JointSpace::new(hand);
            balanced_squeeze(hand, &space, &state, &q, &contacts, &params, center)
                .unwrap()
                .load
                .unwrap()
        };
        let coupled = response(&hand, &on_line);
        let expected = weight / (2.0 * k);
        assert!(
            (coupled.displacement_m - expected).abs() < 1e-6 * expected,
            "{coupled:?} against {expected}"
        );
        assert!(coupled.rotation_deg < 1e-6, "{coupled:?}");
        hand.couplings.clear();
        let independent = response(&hand, &on_line);
        let expected = weight * (motor + k) / (2.0 * motor * k);
        assert!(
            (independent.displacement_m - expected).abs() < 1e-6 * expected,
            "{independent:?} against {expected}"
        );
        assert!(independent.rotation_deg < 1e-6, "{independent:?}");
        let off_line = response(&hand, &Point3::new(0.0, 0.0, 0.04));
        assert!(off_line.rotation_deg > 1e3, "{off_line:?}");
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
        let free = squeeze_at_origin(&hand, &space, &state, &q, &contacts, &params).unwrap();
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
        let limited = squeeze_at_origin(&hand, &space, &state, &q, &contacts, &params).unwrap();
        assert!(
            (limited.grip_n - 2.0 * 0.8).abs() < 1e-9,
            "grip {}",
            limited.grip_n
        );
        let net: Vector3<f64> = limited.forces.iter().sum();
        assert!(net.norm() < 1e-6, "net force {net:?}");
    }

    /// Through the linkage gripper's one tendon servo (arms 0.5 on each driver, kp 2, force
    /// ±1 N·m), the squeeze's servo force F does the contacts' and the rocker springs'
    /// virtual work along the mechanism's one freedom, F δL = Σ fᵢ·δxᵢ + Σ k (q − q₀) δq
    /// (loops closed, drivers tied), and the grip falls until F is 0.8 of its force range.
    #[test]
    fn through_a_tendon_servo_the_squeeze_does_the_contacts_virtual_work() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/fixtures/hands/linkage_gripper.xml"
        );
        let hand = HandModel::load(path, &HandLoadOptions::default()).unwrap();
        let space = JointSpace::new(&hand);
        let drivers: Vec<usize> = ["left_driver_joint", "right_driver_joint"]
            .iter()
            .map(|n| hand.joints[hand.joint_index(n).unwrap()].dof_index.unwrap())
            .collect();
        let pose_at = |driver: f64| {
            let mut q = vec![0.0; hand.dof()];
            for &k in &drivers {
                q[k] = driver;
            }
            hand.close_loops(&mut q);
            q
        };
        let q = pose_at(0.3);
        let mut state = hand.new_state();
        hand.update_state(&Isometry3::identity(), &q, &mut state)
            .unwrap();
        let on_pad = Point3::new(0.0, -0.004, 0.03);
        let points_at = |q: &[f64]| {
            let mut poses = Vec::new();
            hand.forward_kinematics(&Isometry3::identity(), q, &mut poses)
                .unwrap();
            ["right_finger", "left_finger"]
                .map(|name| poses[hand.link_index(name).unwrap()] * on_pad)
        };
        let points = points_at(&q);
        let contacts: Vec<GraspContact> = ["right_finger", "left_finger"]
            .iter()
            .zip(&points)
            .map(|(link, p)| GraspContact {
                link: link.to_string(),
                point: [p.x, p.y, p.z],
                normal: [0.0, p.y.signum(), 0.0],
                distance: 0.0,
            })
            .collect();
        let params = SqueezeParams::default();
        assert!(params.file_actuation);
        let b = squeeze_at_origin(&hand, &space, &state, &q, &contacts, &params).unwrap();
        let servo = &hand.actuators[0];
        let force = servo.force_towards(&q, &b.squeeze, &vec![2.0; hand.dof()]);
        assert!(
            (force.abs() - 0.8).abs() < 1e-9,
            "servo force {force} N·m, grip {} N",
            b.grip_n
        );
        let step = 1e-6;
        let moved = pose_at(0.3 + step);
        let along = servo.length(&moved) - servo.length(&q);
        let work: f64 = points_at(&moved)
            .iter()
            .zip(&points)
            .zip(&b.forces)
            .map(|((after, before), f)| f.dot(&(after - before)))
            .sum::<f64>()
            + (0..hand.dof())
                .filter_map(|k| {
                    let spring = hand.dof_joint(k).spring?;
                    Some(spring.stiffness * (q[k] - spring.reference) * (moved[k] - q[k]))
                })
                .sum::<f64>();
        assert!(
            (force * along - work).abs() < 1e-5 * work.abs(),
            "F δL = {} J, Σ f·δx = {work} J",
            force * along
        );
    }

    /// The tendon gripper at joint values `q`, touching at `touches` (link, distance along
    /// the phalanx in m) on the phalanges' inner sides (local −y, outward normal +y): its
    /// balanced squeeze, and Jᵀ f of its forces (per Jacobian column).
    fn tendon_grasp(q: &[f64], touches: &[(&str, f64)]) -> (HandModel, BalancedSqueeze, Vec<f64>) {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/fixtures/hands/tendon_gripper.xml"
        );
        let hand = HandModel::load(path, &HandLoadOptions::default()).unwrap();
        let space = JointSpace::new(&hand);
        let mut state = hand.new_state();
        hand.update_state(&Isometry3::identity(), q, &mut state)
            .unwrap();
        let mut poses = Vec::new();
        hand.forward_kinematics(&Isometry3::identity(), q, &mut poses)
            .unwrap();
        let contacts: Vec<GraspContact> = touches
            .iter()
            .map(|&(link, along)| {
                let pose = poses[hand.link_index(link).unwrap()];
                let p = pose * Point3::new(0.0, -0.008, along);
                let outward = pose.rotation * Vector3::y();
                GraspContact {
                    link: link.to_string(),
                    point: [p.x, p.y, p.z],
                    normal: [outward.x, outward.y, outward.z],
                    distance: 0.0,
                }
            })
            .collect();
        let b = squeeze_at_origin(
            &hand,
            &space,
            &state,
            q,
            &contacts,
            &SqueezeParams::default(),
        )
        .unwrap();
        let mut torque = vec![0.0; hand.jacobian_cols()];
        for (c, f) in contacts.iter().zip(&b.forces) {
            let link = hand.link_index(&c.link).unwrap();
            hand.add_jacobian_transpose(&state, link, &Point3::from(c.point), f, &mut torque);
        }
        (hand, b, torque)
    }

    /// The tendon gripper has six freedoms and one motor: the squeeze's motor force is the
    /// least-squares match, F = aᵀ (Jᵀ f − τ_springs) / aᵀa over the flexor's moment arms a,
    /// of the joint torques its contact forces need; where no balanced forces at these
    /// contacts lie in the motor's reach, the record says so.
    #[test]
    fn through_one_tendon_motor_the_squeeze_is_the_least_squares_match() {
        let q = vec![0.1; 6];
        // Each finger's middle and distal phalanx touch.
        let touches = [
            ("right_middle", 0.012),
            ("right_distal", 0.012),
            ("left_middle", 0.012),
            ("left_distal", 0.012),
        ];
        let (hand, b, torque) = tendon_grasp(&q, &touches);
        let needed: Vec<f64> = (0..hand.dof())
            .map(|k| {
                let spring = hand.dof_joint(k).spring.unwrap();
                torque[6 + k] + spring.stiffness * (q[k] - spring.reference)
            })
            .collect();
        let motor = &hand.actuators[0];
        let arms = motor.moment_arms();
        let norm2: f64 = arms.iter().map(|(_, a)| a * a).sum();
        let matched: f64 = arms.iter().map(|&(k, a)| a * needed[k]).sum::<f64>() / norm2;
        let force = motor.force_towards(&q, &b.squeeze, &vec![2.0; hand.dof()]);
        assert!(
            (force - matched).abs() < 1e-6 * matched.abs().max(1.0),
            "motor {force} N, least squares {matched} N"
        );
        let residual: f64 = arms
            .iter()
            .map(|&(k, a)| (needed[k] - a * force).powi(2))
            .sum::<f64>()
            .sqrt();
        assert_eq!(
            b.actuated_equilibrium,
            residual < 1e-6,
            "residual {residual} N·m"
        );
    }

    /// The tendon gripper's fingers curled shut at their middle and distal joints' upper
    /// limits, touching the object with their proximal phalanges only: the stops take the
    /// flexor's pull on the curled joints, so the mechanism holds still, and the motor's force
    /// is the one that balances the proximal joints exactly (not a least-squares match).
    /// A hair short of the limits nothing holds the curled joints: no equilibrium.
    #[test]
    fn stops_hold_what_the_tendon_pulls_past_the_contacts() {
        // Proximal joints at 0.3 rad, the others curled (right then left, proximal to distal:
        // the file's order, checked below).
        let curled = |curl: f64| [0.3, curl, curl, 0.3, curl, curl];
        let touches = [
            ("right_proximal", 0.015),
            ("right_proximal", 0.03),
            ("left_proximal", 0.015),
            ("left_proximal", 0.03),
        ];
        let q = curled(1.6);
        let (hand, b, torque) = tendon_grasp(&q, &touches);
        assert!(b.actuated_equilibrium);
        for (k, &value) in q.iter().enumerate() {
            let proximal = hand.dof_joint(k).name.ends_with("proximal_joint");
            assert_eq!(value == 0.3, proximal, "joint order");
        }
        let motor = &hand.actuators[0];
        let force = motor.force_towards(&q, &b.squeeze, &vec![2.0; hand.dof()]);
        assert!(force > 0.0, "the flexor pulls: {force} N");
        for (k, arm) in motor.moment_arms() {
            let spring = hand.dof_joint(k).spring.unwrap();
            let needed = torque[6 + k] + spring.stiffness * (q[k] - spring.reference);
            if hand.dof_joint(k).name.ends_with("proximal_joint") {
                assert!(
                    (needed - arm * force).abs() < 1e-6 * needed.abs().max(1e-3),
                    "{}: contacts and spring need {needed} N·m, the flexor gives {}",
                    hand.dof_joint(k).name,
                    arm * force
                );
            } else {
                // No contact beyond the proximal phalanx: the pull exceeds what the spring
                // needs, and the stop takes the rest.
                assert!(torque[6 + k].abs() < 1e-12, "{}", torque[6 + k]);
                assert!(
                    arm * force > needed,
                    "pull {} N·m, spring {needed}",
                    arm * force
                );
            }
        }
        let (_, short, _) = tendon_grasp(&curled(1.5), &touches);
        assert!(!short.actuated_equilibrium);
    }

    /// One finger alone cannot balance: no squeeze (the validator's rule stands in).
    #[test]
    fn an_unbalanced_contact_set_has_no_squeeze() {
        let (hand, space, state, q) = jaw_at(0.02);
        let contacts = [contact("left_finger", 0.02, 1.0, 0.0)];
        assert!(
            squeeze_at_origin(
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
