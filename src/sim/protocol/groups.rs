//! The parameter groups of [`ProtocolParams`](super::ProtocolParams). Each group is flattened
//! into the one JSON object of a request's `protocol_params` (and a `--params` file); a field
//! left out takes the current version's value. The version history of these values is in
//! `docs/protocol-versions.md`.

use serde::{Deserialize, Serialize};

use super::ProtocolParams;

/// The object's and the hand links' mass.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BodyParams {
    /// Object mass (kg); ignored when `object_density_kg_m3` is set.
    pub object_mass_kg: f64,
    /// Uniform object density (kg/m³), overriding `object_mass_kg` when set.
    pub object_density_kg_m3: Option<f64>,
    /// Most vertices of each simulated convex hull of the object (0: no limit). A finer hull
    /// is replaced by the hull of a farthest-point subset of its vertices, which lies inside
    /// it (the pre-check measures against the same shape). Contact queries visit every hull
    /// vertex, so this bounds their cost. 512 shrinks the 2562-vertex fixture sphere (r = 40 mm)
    /// by at most 0.39 mm (volume −1 %); 256: 0.68 mm; 128: 1.34 mm.
    pub max_hull_vertices: usize,
    /// Density of hand links whose file gives no inertial (kg/m³).
    pub link_density_kg_m3: f64,
    /// Mass given to hand links with neither inertial nor collision geometry (kg).
    pub massless_link_mass_kg: f64,
}

/// How hand and object touch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ContactParams {
    /// Coulomb friction coefficient of hand and object colliders (dimensionless).
    pub friction: f64,
    /// Torsional friction of hand–object contacts (m; 0: point contacts): every contact
    /// patch resists a moment about its normal of up to this length times its normal force
    /// (MuJoCo's `condim 4` coefficient; GraspIt!'s soft finger; see `sim::soft_contact`).
    pub torsional_friction_m: f64,
    /// Contact natural frequency (Hz): stiff enough that fingers sink < 0.1 mm at 10 N.
    pub contact_frequency_hz: f64,
    /// Contact damping ratio (dimensionless, Rapier's convention).
    pub contact_damping_ratio: f64,
    /// The fastest the solver separates penetrating shapes (m/s; Rapier's
    /// `normalized_max_corrective_velocity` at a length unit of 1 m).
    pub max_corrective_velocity_m_s: f64,
    /// Speculative contact distance (m): Rapier builds contact constraints (zero-force until
    /// the gap would close within a step) for shape pairs closer than this. It must exceed the
    /// approach per step of bodies about to touch (a finger closing at 0.5 m/s moves 4.2 mm per
    /// 1/120 s step; a faster approach is caught a step late as a shallow penetration, which the
    /// soft contact pushes out).
    pub prediction_distance_m: f64,
    /// Soft-CCD look-ahead of the object and the moving hand links (m; 0: off): a pair of
    /// bodies closing faster than `prediction_distance_m` per step gets speculative contacts as
    /// far ahead as it moves in a step (speed × `dt_s`, each body's part capped at this), so
    /// fast links do not pass through each other or the object between two steps.
    pub ccd_prediction_m: f64,
}

/// Time integration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct IntegrationParams {
    /// Time step (s): collision detection, the hold checks and the contact read-out run once
    /// per step.
    pub dt_s: f64,
    /// Rapier solver substeps per step (`num_solver_iterations`); the substep `dt_s /
    /// solver_iterations` sets how stiff contacts and motors can act.
    pub solver_iterations: usize,
    /// Projected Gauss–Seidel passes over the constraints per substep
    /// (`num_internal_pgs_iterations`; dimensionless, ≥ 1).
    pub solver_pgs_iterations: usize,
    /// Substeps per step for a hand with closed loops (0: `solver_iterations`), and passes per
    /// substep (`loop_pgs_iterations`, 0: `solver_pgs_iterations`). A loop's joint carries
    /// the grip between two multibody links, and the solver's residual opens it under load
    /// and in impacts: the linkage gripper's grasps of four fixture objects (file actuation,
    /// 95 grasps) open their loops by up to 0.58 mm at 5 × 4, 0.75 mm (an impact; 0.080 mm
    /// otherwise) at 5 × 32, 0.13 mm at 10 × 16 and 0.072 mm at 20 × 8.
    pub loop_solver_iterations: usize,
    /// See `loop_solver_iterations`.
    pub loop_pgs_iterations: usize,
}

/// The hand's joints: one force-based PD motor per movable joint, and its couplings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MotorParams {
    /// PD stiffness of revolute joint motors (N·m/rad).
    pub revolute_stiffness_nm_per_rad: f64,
    /// PD damping of revolute joint motors (N·m·s/rad).
    pub revolute_damping_nms_per_rad: f64,
    /// Revolute motor torque limit when the hand file gives no effort (N·m).
    pub revolute_max_torque_nm: f64,
    /// PD stiffness of prismatic joint motors (N/m).
    pub prismatic_stiffness_n_per_m: f64,
    /// PD damping of prismatic joint motors (N·s/m).
    pub prismatic_damping_ns_per_m: f64,
    /// Prismatic motor force limit when the hand file gives no effort (N).
    pub prismatic_max_force_n: f64,
    /// Whether the hand file's effort limits cap the motors (else the defaults above do).
    pub use_file_effort_limits: bool,
    /// Passive damping of every revolute joint, beside its motor's (N·m·s/rad; Rapier's
    /// multibody default). The hand file's joint damping and armature are not used: they
    /// belong with its actuator gains, which the protocol replaces by its own motors.
    pub revolute_joint_damping_nms_per_rad: f64,
    /// Passive damping of every prismatic joint, beside its motor's (N·s/m; Rapier's default).
    pub prismatic_joint_damping_ns_per_m: f64,
    /// Whether limited fixed tendons hold: the squeeze targets are projected onto every
    /// tendon's length range, and in simulation each tendon's most distal joint is limited,
    /// before every step, to the interval the tendon leaves it at the other joints' values.
    /// Rapier's multibody couplings are equalities, so that limit pushes the distal joint
    /// alone, where a tendon would also load the others.
    pub enforce_tendons: bool,
    /// Whether mimic joints and first-order joint equalities are held as constraints between
    /// the two coordinates (the fingers they tie then share a multibody) instead of by the
    /// follower's motor alone. Set it together with `solver_pgs_iterations` ≥ 4: the coupled
    /// loop (finger, object, finger, coupling) converges poorly at two passes.
    pub constrain_couplings: bool,
    /// Drive the hand as its file says: each declared actuator (on a joint or a fixed
    /// tendon, with its gain, bias and ranges) instead of the protocol's motor on every joint;
    /// joints no actuator drives are passive, held by their springs and the file's damping
    /// (coupling followers keep following their leaders). Hands whose file declares no
    /// actuator keep the protocol's motors. See `sim/world/actuation.rs`.
    pub file_actuation: bool,
    /// Under `file_actuation`, a tendon actuator whose joints all follow one leader through
    /// linear couplings drives that leader as a joint actuator
    /// ([`crate::hand::Actuator::on_coupled_leader`]: the same forces at every coupled
    /// configuration), so its stiffness and damping are the leader's implicit PD, not a
    /// torque recomputed once per step: a stiff servo's damping applied explicitly flips
    /// light joints between their limits step by step (the Robotiq 2F-85's kv 10 on drivers
    /// of 5 g·m²).
    pub implicit_coupled_tendons: bool,
}

/// Pre-check, squeeze and release.
///
/// Squeeze rule: at the grasp pose, every hand link within `squeeze_contact_distance_m` of the
/// object contributes its closest point p and the object's outward normal n there. Each
/// actuated joint's target moves from the grasp value by `squeeze_*` times the cosine between
/// the velocity the joint gives p and −n (summed over the links the joint moves, clamped to
/// ±1): the Jᵀ(−n) direction, made unitless per joint. Mimic and joint-equality followers take
/// the targets their leaders' targets imply; with `enforce_tendons` the targets are first
/// projected onto the ranges of limited fixed tendons (the smallest change of each tendon's
/// joints, as synthesis projects its poses). Joint limits clamp every target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SqueezeParams {
    /// Pre-check: the grasp fails with `penetration` when any hand collision shape penetrates
    /// the object's simulation shape deeper than this at the grasp pose (m).
    pub max_penetration_m: f64,
    /// Links closer to the object than this at the grasp pose define the squeeze (m).
    pub squeeze_contact_distance_m: f64,
    /// Squeeze offset of revolute joint targets past the grasp pose (rad).
    pub squeeze_revolute_rad: f64,
    /// Squeeze offset of prismatic joint targets past the grasp pose (m).
    pub squeeze_prismatic_m: f64,
    /// Duration of the squeeze phase, object held fixed, without gravity (s).
    pub settle_s: f64,
    /// Duration of the release phase: the object free, no gravity (s).
    pub release_s: f64,
    /// Whether the object's first free step starts its contacts from zero impulse instead of
    /// from the impulses that pressed the fingers against it while it was fixed (a link that
    /// cannot yield accumulates thousands of newtons against a fixed body, which warm-starting
    /// would fire into the free one).
    pub release_cold_start: bool,
    /// Whether `six_axis_gravity` and `drop` squeeze to the record's `squeeze_joints` where it
    /// has them (the rule above otherwise); the anchors' protocols always do.
    pub record_squeeze: bool,
    /// Approach (`dexgraspbench`): waypoints of each leg, pregrasp → grasp and grasp → squeeze,
    /// the targets moved linearly, the first one already a waypoint's share of the way (at most
    /// `MAX_APPROACH_WAYPOINTS`, and both legs together at most `MAX_APPROACH_S` long).
    pub approach_waypoints: usize,
    /// Approach: how long each waypoint's targets are held (s).
    pub approach_waypoint_s: f64,
}

/// The trials and what holding means.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrialParams {
    /// Duration of each gravity trial (s): with an early end, its cap.
    pub trial_s: f64,
    /// Gravity magnitude during the trials (m/s²).
    pub gravity_m_s2: f64,
    /// A trial holds while the object's centre of mass moves less than this (m).
    pub max_displacement_m: f64,
    /// A trial holds while the object turns less than this (degrees).
    pub max_rotation_deg: f64,
    /// `drop`: number of steps of the single −z trial.
    pub drop_steps: usize,
    /// `drop`: success when the object's centre of mass drops less than this (m).
    pub max_drop_m: f64,
    /// When positive, the drop limit instead: this many of the object's characteristic length
    /// (the largest distance from its centre of mass to its surface; `liu2021_drop`'s 0.3 object
    /// units of a mesh normalized to the unit sphere).
    pub max_drop_characteristic_lengths: f64,
    /// Hold checks every this long (s; 0: every step). A trial that violates the limits
    /// between two checks and comes back holds.
    pub check_interval_s: f64,
    /// `dexgraspnet`: a trial holds when some hand collision shape is within this of the object
    /// at its end (m).
    pub contact_remains_m: f64,
}

/// The early ends of a `six_axis_gravity` trial (`drop` trials run to their end).
///
/// Equilibrium end. Let W = `rest_window_s` (n = W / `dt_s` steps), x(k) and R(k) the object's
/// centre of mass and orientation after step k (k = 0: the squeezed start), its drift speeds at
/// step k v(k) = |x(k) − x(k−n)| / W and ω(k) = ∠(R(k−n), R(k)) / W (the net motion over the
/// window: the solver's contact jitter averages out). The object is calm at step k when v(k) ≤
/// `rest_linear_speed_m_s` and ω(k) ≤ `rest_angular_speed_deg_s`. The trial ends held
/// (`at_rest`) after the first step k with t = k·`dt_s` ≥ `rest_min_s`, the object calm at each
/// of the last n steps, and the current displacement d(k) and rotation r(k) plus creep at the
/// rest speeds for the rest of the cap within the hold limits: d(k) + v_rest·(`trial_s` − t) <
/// `max_displacement_m`, r(k) + ω_rest·(`trial_s` − t) < `max_rotation_deg`.
///
/// Bounded-drift end. Let D = `drift_window_s` (m = D / `dt_s` steps), u(k) = |x(k) − x(k−m)| / D
/// and φ(k) = ∠(R(k−m), R(k)) / D the drift speeds over the last window, u(k−m), φ(k−m) over the
/// window before. The trial ends held (`drift_bounded`) after the first step k ≥ 2m (and t ≥
/// `rest_min_s`) at which, with F = `drift_safety_factor`, the drift is not speeding up (u(k) ≤
/// u(k−m) + v_rest, φ(k) ≤ φ(k−m) + ω_rest) and F times the faster of the two drifts for the rest
/// of the cap stays within the limits: d(k) + F·max(u(k), u(k−m))·(`trial_s` − t) <
/// `max_displacement_m`, likewise for r(k).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EarlyEndParams {
    /// Equilibrium end: the window W (s; 0: no equilibrium end).
    pub rest_window_s: f64,
    /// The earliest time a trial may end early (s).
    pub rest_min_s: f64,
    /// Equilibrium end: the object's centre of mass drifts no faster than this (m/s).
    pub rest_linear_speed_m_s: f64,
    /// Equilibrium end: the object turns no faster than this (degrees/s).
    pub rest_angular_speed_deg_s: f64,
    /// Bounded-drift end: the window D over which the drift is measured, twice in a row (s;
    /// 0: no bounded-drift end).
    pub drift_window_s: f64,
    /// Bounded-drift end: the drift, times this factor, extrapolated over the rest of the cap
    /// must stay within the hold limits (dimensionless, ≥ 1).
    pub drift_safety_factor: f64,
}

/// When a world counts as `unstable_simulation` (besides a body Rapier quarantines for a
/// non-finite pose or velocity, and a panic inside Rapier's step).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StabilityParams {
    /// The object or a link leaves a ball of this radius around the object frame's origin (m).
    pub bounds_radius_m: f64,
    /// The object moves faster than this (m/s; 0: no speed check). Held objects creep at mm/s
    /// and slipping ones leave the hold limits at under 2 m/s.
    pub max_object_speed_m_s: f64,
    /// A point of a hand link moves faster than this (m/s: the link's centre-of-mass speed plus
    /// its angular speed times its reach, the farthest point of its colliders from its centre
    /// of mass); with 0 only non-finite link velocities count. A multibody link's pose follows
    /// its joint coordinates, which stay bounded while its velocity diverges, so neither
    /// `bounds_radius_m` nor Rapier's quarantine catches a diverging finger.
    pub max_link_speed_m_s: f64,
}

/// The reported contact set (and the patches of soft-finger contacts).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ReportParams {
    /// Solver contacts of the same link closer than this to the first contact of a group (m)
    /// and with normals within `contact_merge_angle_deg` of it are reported, and scored, as one
    /// contact (0: no merging): Rapier's solver reports touching points two or three times
    /// over. Merging changes only the report and its quality metrics, and with soft-finger
    /// contacts the patches that carry torsional friction.
    pub contact_merge_distance_m: f64,
    /// The largest angle between the normals of merged contacts (degrees).
    pub contact_merge_angle_deg: f64,
}

/// `Default` of every group: the current version's values.
macro_rules! current_version_default {
    ($($group:ident . $field:ident),* $(,)?) => {$(
        impl Default for $group {
            fn default() -> Self {
                ProtocolParams::default().$field
            }
        }
    )*};
}

current_version_default!(
    BodyParams.bodies,
    ContactParams.contacts,
    IntegrationParams.integration,
    MotorParams.motors,
    SqueezeParams.squeeze,
    TrialParams.trials,
    EarlyEndParams.early_ends,
    StabilityParams.stability,
    ReportParams.report,
);
