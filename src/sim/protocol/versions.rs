//! The table of protocol versions. Each protocol is a base (its first version's every
//! parameter) and a list of versions, each the change from the one before; parsing, error
//! messages, the CLI's defaults and the docs iterate it. A version is added whenever a change of
//! defaults could alter a verdict, so every earlier one reproduces bit for bit by name. What each
//! change did to the study set's verdicts is in `docs/protocol-versions.md`.

use super::groups::*;
use super::{ProtocolKind, ProtocolParams};

/// One version: its number, the change from the one before (applied to that version's
/// parameters) and how to recognise it in a parameter set.
pub struct Version {
    /// `N` of `/vN`.
    pub number: u32,
    /// The change, in a line (error messages, docs).
    pub change: &'static str,
    /// Applies the change to the previous version's parameters.
    pub apply: fn(&mut ProtocolParams),
    /// Whether a parameter set carries this version's change (naming a custom set's version).
    pub marks: fn(&ProtocolParams) -> bool,
}

/// One protocol: its kind (the name in outputs) and its versions, oldest first.
pub struct Protocol {
    /// The protocol.
    pub kind: ProtocolKind,
    /// Every parameter of the first version.
    pub base: fn() -> ProtocolParams,
    /// Its versions, oldest first, numbered from 1.
    pub versions: &'static [Version],
}

/// Every protocol, in the order error messages list them.
pub const PROTOCOLS: &[Protocol] = &[
    Protocol {
        kind: ProtocolKind::SixAxisGravity,
        base: || gravity_v1(ProtocolKind::SixAxisGravity),
        versions: GRAVITY_VERSIONS,
    },
    Protocol {
        kind: ProtocolKind::Drop,
        base: || gravity_v1(ProtocolKind::Drop),
        versions: GRAVITY_VERSIONS,
    },
    Protocol {
        kind: ProtocolKind::DexGraspBench,
        base: dexgraspbench_v1,
        versions: ANCHOR_VERSIONS,
    },
    Protocol {
        kind: ProtocolKind::DexGraspNet,
        base: dexgraspnet_v1,
        versions: ANCHOR_VERSIONS,
    },
    Protocol {
        kind: ProtocolKind::Liu2021Drop,
        base: liu2021_drop_v1,
        versions: ANCHOR_VERSIONS,
    },
];

/// The anchors' protocols have one version each: their code as read (`docs/anchor-protocols.md`).
const ANCHOR_VERSIONS: &[Version] = &[Version {
    number: 1,
    change: "the anchor's protocol as its code states it (docs/anchor-protocols.md)",
    apply: |_| {},
    marks: |_| true,
}];

/// `six_axis_gravity/v8`'s parameters under `kind` (the anchors change what they state and
/// keep holdfast's own settings where they state nothing Rapier can use).
fn current_gravity(kind: ProtocolKind) -> ProtocolParams {
    let mut params = protocol(ProtocolKind::SixAxisGravity)
        .params(8)
        .expect("six_axis_gravity/v8 is in the table");
    params.protocol = kind;
    // An object the hand lets go of falls or is pushed for the whole trial (up to 87 m in
    // liu2021_drop's 4.2 s): the anchors have no speed check, and only links that explode
    // make their worlds unstable.
    params.stability.max_object_speed_m_s = 0.0;
    params.stability.bounds_radius_m = 1000.0;
    params
}

/// DexGraspBench (JYChen18/DexGraspBench, `src/task/eval_func/fc_mocap.py`, `base.py`,
/// `config/task/eval.yaml`, MuJoCo 3.3.2): object mass 0.1 kg; friction 0.6 and torsional
/// 0.02 m (condim 4); position actuators kp 5 N·m/rad without kv, Shadow's force range ±3 N·m;
/// pregrasp → grasp → squeeze in 10 waypoints of 10 steps of 4 ms each way; gravity off and a
/// force of 10 m/s² × the mass along ±x, ±y, ±z for 2 s each, the pose checked every 0.2 s;
/// success while the object stays within 5 cm and 15° of its pose before the approach; fails
/// with more than 1 cm of penetration at the pregrasp. Rapier steps of 8 ms (a waypoint is 5
/// of them) with 8 substeps of four passes stand in for MuJoCo's 4 ms implicit steps.
fn dexgraspbench_v1() -> ProtocolParams {
    let mut p = current_gravity(ProtocolKind::DexGraspBench);
    p.bodies.object_mass_kg = 0.1;
    p.contacts.friction = 0.6;
    p.contacts.torsional_friction_m = 0.02;
    (p.integration.dt_s, p.integration.solver_iterations) = (0.008, 8);
    p.motors.revolute_stiffness_nm_per_rad = 5.0;
    p.motors.revolute_damping_nms_per_rad = 0.0;
    p.motors.revolute_max_torque_nm = 3.0;
    p.squeeze.max_penetration_m = 0.01;
    (p.squeeze.approach_waypoints, p.squeeze.approach_waypoint_s) = (10, 0.04);
    p.trials.trial_s = 2.0;
    p.trials.gravity_m_s2 = 10.0;
    (p.trials.max_displacement_m, p.trials.max_rotation_deg) = (0.05, 15.0);
    p.trials.check_interval_s = 0.2;
    p
}

/// DexGraspNet (PKU-EPIC/DexGraspNet, `grasp_generation/scripts/validate_grasps.py`,
/// `utils/isaac_validator.py`, Isaac Gym): the hand's joints one step of q − Σ Jᵀn from the
/// grasp for the links within 1 mm of the object, that pose both the start and the PD target
/// (stiffness 1000, damping 0); friction 3.0; object density 500 kg/m³; gravity 9.8 m/s² on the
/// object alone (the hand's gravity is off) in six directions, 100 steps of 1/60 s each (200
/// PhysX substeps of 1/120 s); a direction holds while any hand–object contact remains (PhysX
/// makes contacts within the two shapes' 0.01 m contact offsets: 0.02 m). Its penetration
/// filter (E_pen < 1 mm, the summed depth of 2000 object points in the hand) stands as the
/// deepest penetration at most 1 mm. Rapier steps of 1/120 s with 8 substeps of four passes.
fn dexgraspnet_v1() -> ProtocolParams {
    let mut p = current_gravity(ProtocolKind::DexGraspNet);
    p.bodies.object_density_kg_m3 = Some(500.0);
    p.contacts.friction = 3.0;
    p.contacts.torsional_friction_m = 0.0;
    (p.integration.dt_s, p.integration.solver_iterations) = (1.0 / 120.0, 8);
    p.motors.revolute_stiffness_nm_per_rad = 1000.0;
    p.motors.revolute_damping_nms_per_rad = 0.0;
    p.motors.revolute_max_torque_nm = 1000.0;
    p.squeeze.max_penetration_m = 0.001;
    p.squeeze.squeeze_contact_distance_m = 0.001;
    p.trials.trial_s = 100.0 / 60.0;
    p.trials.gravity_m_s2 = 9.8;
    p.trials.contact_remains_m = 0.02;
    p
}

/// The seed dissertation's drop (Liu et al., RA-L 2021; PyBullet scripts of
/// tengyu-liu/TouchFilter `ForceClosure/`): the hand a static body at the grasp pose, gravity
/// (0, 0, −10) on the object, 1000 steps of PyBullet's default 1/240 s; success while the
/// object's vertical drop stays under 0.3 object units, the object mesh normalized to the unit
/// sphere (DeepSDF), read here as 0.3 characteristic lengths. Friction 0.25 (PyBullet's default
/// lateral friction 0.5 per body, combined by product). Rapier steps of 1/240 s with 4 substeps
/// of four passes.
fn liu2021_drop_v1() -> ProtocolParams {
    let mut p = current_gravity(ProtocolKind::Liu2021Drop);
    p.contacts.friction = 0.25;
    p.contacts.torsional_friction_m = 0.0;
    (p.integration.dt_s, p.integration.solver_iterations) = (1.0 / 240.0, 4);
    p.trials.drop_steps = 1000;
    p.trials.gravity_m_s2 = 10.0;
    p.trials.max_drop_characteristic_lengths = 0.3;
    p
}

/// The protocol of `kind` in the table.
pub fn protocol(kind: ProtocolKind) -> &'static Protocol {
    PROTOCOLS
        .iter()
        .find(|p| p.kind == kind)
        .expect("every kind is in the table")
}

impl Protocol {
    /// The newest version.
    pub fn current(&self) -> u32 {
        self.versions.last().map_or(1, |v| v.number)
    }

    /// The parameters of version `number`, if it exists.
    pub fn params(&self, number: u32) -> Option<ProtocolParams> {
        let mut params = (self.base)();
        if number == 1 {
            return Some(params);
        }
        for version in self.versions.iter().skip(1) {
            (version.apply)(&mut params);
            if version.number == number {
                return Some(params);
            }
        }
        None
    }

    /// `/v1, /v2, …` as listed in messages.
    pub fn suffixes(&self) -> String {
        self.versions
            .iter()
            .map(|v| format!("/v{}", v.number))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// v1's integration: (dt (s), substeps, prediction distance (m), soft-CCD look-ahead (m)).
const V1_INTEGRATION: (f64, usize, f64, f64) = (1.0 / 240.0, 4, 0.02, 0.0);

fn integration(p: &ProtocolParams) -> (f64, usize, f64, f64) {
    (
        p.integration.dt_s,
        p.integration.solver_iterations,
        p.contacts.prediction_distance_m,
        p.contacts.ccd_prediction_m,
    )
}

/// `six_axis_gravity` and `drop` share their versions: `drop/vN` is `six_axis_gravity/vN` with
/// one −z trial of `drop_steps`, to which the early ends do not apply.
const GRAVITY_VERSIONS: &[Version] = &[
    Version {
        number: 1,
        change: "dt 1/240 s, 4 substeps, prediction 0.02 m, no soft CCD; every trial to its end",
        apply: |_| {},
        marks: |_| true,
    },
    Version {
        number: 2,
        change: "dt 1/120 s with 8 substeps (the same 1/960 s substep), prediction 5 mm, soft CCD 2 cm",
        apply: |p| {
            (p.integration.dt_s, p.integration.solver_iterations) = (1.0 / 120.0, 8);
            (
                p.contacts.prediction_distance_m,
                p.contacts.ccd_prediction_m,
            ) = (0.005, 0.02);
        },
        marks: |p| integration(p) != V1_INTEGRATION,
    },
    Version {
        number: 3,
        change: "six_axis_gravity trials end held once the object is at rest (rest_window_s 0.05; drop runs to its end)",
        apply: |p| p.early_ends.rest_window_s = 0.05,
        marks: |p| p.early_ends.rest_window_s > 0.0,
    },
    Version {
        number: 4,
        change: "six_axis_gravity trials end held once the object's drift is bounded (drift_window_s 0.2)",
        apply: |p| p.early_ends.drift_window_s = 0.2,
        marks: |p| p.early_ends.drift_window_s > 0.0,
    },
    Version {
        number: 5,
        change: "the release starts its contacts cold; objects faster than 10 m/s are unstable",
        apply: |p| {
            p.squeeze.release_cold_start = true;
            p.stability.max_object_speed_m_s = 10.0;
        },
        marks: |p| p.squeeze.release_cold_start,
    },
    Version {
        number: 6,
        change: "two solver passes per substep (solver_pgs_iterations 2)",
        apply: |p| p.integration.solver_pgs_iterations = 2,
        marks: |p| p.integration.solver_pgs_iterations > 1,
    },
    Version {
        number: 7,
        change: "limited fixed tendons hold (enforce_tendons)",
        apply: |p| p.motors.enforce_tendons = true,
        marks: |p| p.motors.enforce_tendons,
    },
    Version {
        number: 8,
        change: "soft-finger contacts (torsional_friction_m 0.005); 5 substeps (1/600 s) of four solver passes",
        apply: |p| {
            p.contacts.torsional_friction_m = 0.005;
            (
                p.integration.solver_iterations,
                p.integration.solver_pgs_iterations,
            ) = (5, 4);
        },
        marks: |p| p.contacts.torsional_friction_m > 0.0,
    },
    Version {
        number: 9,
        change: "the squeeze is the record's squeeze_joints where it has them (synthesis writes a balanced squeeze)",
        apply: |p| p.squeeze.record_squeeze = true,
        marks: |p| p.squeeze.record_squeeze,
    },
    Version {
        number: 10,
        change: "the hand is driven as its file says (file_actuation): its actuators, springs and damping, linear couplings held as constraints; hands with loops in 20 substeps of 8 passes",
        apply: |p| {
            p.motors.file_actuation = true;
            p.integration.loop_solver_iterations = 20;
            p.integration.loop_pgs_iterations = 8;
        },
        marks: |p| p.motors.file_actuation,
    },
    Version {
        number: 11,
        change: "a tendon actuator over joints that follow one leader drives that leader, its stiffness and damping implicit (implicit_coupled_tendons)",
        apply: |p| p.motors.implicit_coupled_tendons = true,
        marks: |p| p.motors.implicit_coupled_tendons,
    },
];

/// Every parameter of `six_axis_gravity/v1` (or `drop/v1`).
fn gravity_v1(kind: ProtocolKind) -> ProtocolParams {
    let (dt_s, solver_iterations, prediction_distance_m, ccd_prediction_m) = V1_INTEGRATION;
    ProtocolParams {
        protocol: kind,
        bodies: BodyParams {
            object_mass_kg: 0.1,
            object_density_kg_m3: None,
            max_hull_vertices: 512,
            link_density_kg_m3: 1000.0,
            massless_link_mass_kg: 0.005,
        },
        contacts: ContactParams {
            friction: 0.6,
            torsional_friction_m: 0.0,
            contact_frequency_hz: 240.0,
            contact_damping_ratio: 10.0,
            max_corrective_velocity_m_s: 3.0,
            prediction_distance_m,
            ccd_prediction_m,
        },
        integration: IntegrationParams {
            dt_s,
            solver_iterations,
            solver_pgs_iterations: 1,
            loop_solver_iterations: 0,
            loop_pgs_iterations: 0,
        },
        motors: MotorParams {
            revolute_stiffness_nm_per_rad: 2.0,
            revolute_damping_nms_per_rad: 0.02,
            revolute_max_torque_nm: 1.0,
            prismatic_stiffness_n_per_m: 2000.0,
            prismatic_damping_ns_per_m: 40.0,
            prismatic_max_force_n: 20.0,
            use_file_effort_limits: true,
            revolute_joint_damping_nms_per_rad: 0.1,
            prismatic_joint_damping_ns_per_m: 0.0,
            enforce_tendons: false,
            constrain_couplings: false,
            file_actuation: false,
            implicit_coupled_tendons: false,
        },
        squeeze: SqueezeParams {
            max_penetration_m: 0.005,
            squeeze_contact_distance_m: 0.01,
            squeeze_revolute_rad: 0.2,
            squeeze_prismatic_m: 0.005,
            settle_s: 0.25,
            release_s: 0.1,
            release_cold_start: false,
            record_squeeze: false,
            approach_waypoints: 10,
            approach_waypoint_s: 0.04,
        },
        trials: TrialParams {
            trial_s: 1.0,
            gravity_m_s2: 9.81,
            max_displacement_m: 0.02,
            max_rotation_deg: 15.0,
            drop_steps: 1000,
            max_drop_m: 0.02,
            max_drop_characteristic_lengths: 0.0,
            check_interval_s: 0.0,
            contact_remains_m: 0.02,
        },
        early_ends: EarlyEndParams {
            rest_window_s: 0.0,
            rest_min_s: 0.2,
            rest_linear_speed_m_s: 0.001,
            rest_angular_speed_deg_s: 2.0,
            drift_window_s: 0.0,
            drift_safety_factor: 4.0,
        },
        stability: StabilityParams {
            bounds_radius_m: 10.0,
            max_object_speed_m_s: 0.0,
            max_link_speed_m_s: 1000.0,
        },
        report: ReportParams {
            contact_merge_distance_m: 0.001,
            contact_merge_angle_deg: 5.0,
        },
    }
}
