//! The validation protocols and their parameters: every number has a default, can be set per
//! request, and is written into the output beside the protocol name and version.
//!
//! `six_axis_gravity` (DESIGN.md, "Validation protocol"):
//! 1. Pre-check: the hand's collision shapes may penetrate the object's simulation shape by at
//!    most `max_penetration_m` at the grasp pose, else `penetration`, not simulated.
//! 2. World: hand root fixed at the grasp pose, force-based PD motors ([`MotorParams`]), object
//!    dynamic with its mass ([`BodyParams`]), Coulomb friction and soft-finger contacts when
//!    `torsional_friction_m` is positive ([`ContactParams`]); Rapier steps of `dt_s` with
//!    `solver_iterations` substeps of `solver_pgs_iterations` passes ([`IntegrationParams`]).
//! 3. Squeeze ([`SqueezeParams`]): motor targets past the grasp pose, `settle_s` with the
//!    object held and no gravity, then `release_s` with it free, still without gravity.
//! 4. Six trials from the squeezed state ([`TrialParams`]): gravity along ±x, ±y, ±z of the
//!    object frame for at most `trial_s` each; a trial holds while the object moves less than
//!    `max_displacement_m` and turns less than `max_rotation_deg`. A trial fails at its first
//!    violation and ends early, held, once the object is at rest in the hand or its drift is
//!    bounded ([`EarlyEndParams`]).
//!
//! `drop` is the same with one −z trial of `drop_steps` steps, held while the vertical drop
//! stays under `max_drop_m`, run to its end. A world that explodes ends the grasp as
//! `unstable_simulation` ([`StabilityParams`]); the reported contact set merges the solver's
//! repeated points ([`ReportParams`]).
//!
//! Versions: [`versions`] is the table, each version the change from the one before; what each
//! change did to the verdicts is in `docs/protocol-versions.md`.

mod groups;
pub mod versions;

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::error::{ErrorKind, HoldfastError, Result};

pub use groups::{
    BodyParams, ContactParams, EarlyEndParams, IntegrationParams, MotorParams, ReportParams,
    SqueezeParams, StabilityParams, TrialParams,
};
use versions::{PROTOCOLS, protocol};

/// Which protocol to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProtocolKind {
    /// Pre-check, squeeze, release, six gravity trials (±x, ±y, ±z) of at most `trial_s`
    /// each, ending early at static equilibrium or with bounded drift.
    SixAxisGravity,
    /// Pre-check, squeeze, release, one trial with gravity along −z for `drop_steps` steps.
    Drop,
    /// DexGraspBench's MuJoCo evaluation (`docs/anchor-protocols.md`): the object free from
    /// the start, the hand driven pregrasp → grasp → squeeze, then a force of `gravity_m_s2`
    /// × the object's mass along ±x, ±y, ±z for `trial_s` each, the object's pose checked
    /// against its pose before the approach.
    #[serde(rename = "dexgraspbench")]
    DexGraspBench,
    /// DexGraspNet's Isaac Gym check: the hand starts at its squeezed pose (one Jᵀn step into
    /// the object), the object free with gravity on it alone along ±x, ±y, ±z for `trial_s`
    /// each; a direction holds while any hand–object contact remains at its end.
    #[serde(rename = "dexgraspnet")]
    DexGraspNet,
    /// The seed dissertation's PyBullet check (Liu 2021): the hand a static body at the grasp
    /// pose, the object free under gravity along −z for `drop_steps` steps; it holds while its
    /// vertical drop stays under `max_drop_characteristic_lengths` of its characteristic length.
    #[serde(rename = "liu2021_drop")]
    Liu2021Drop,
}

/// How a protocol's run goes from the grasp pose to its trials.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sequence {
    /// The squeeze on the object held fixed, then the release (`six_axis_gravity`, `drop`).
    SqueezeRelease,
    /// The object free from the start; the hand driven pregrasp → grasp → squeeze.
    Approach,
    /// The object free from the start; the hand starts at, and aims at, its squeezed pose.
    StartSqueezed,
    /// The object free from the start; the hand a static body at the grasp pose.
    StaticHand,
}

/// What holding means in a trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hold {
    /// The object moves less than `max_displacement_m` and turns less than `max_rotation_deg`.
    Pose,
    /// The object's centre of mass drops less than the drop limit.
    VerticalDrop,
    /// Some hand collision shape is within `contact_remains_m` of the object at the trial's end.
    Contact,
}

/// The squeeze targets' rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SqueezeRule {
    /// Each joint moves by its offset times the cosine between the velocity it gives the near
    /// links' closest points and the inward normals ([`SqueezeParams`]).
    Cosine,
    /// DexGraspNet's: q − Σ Jᵀn over the links within `squeeze_contact_distance_m`, J the
    /// positional Jacobian of the link's closest point, n the object's outward normal there.
    JacobianTranspose,
}

/// The shape of a protocol: what its kind fixes (its parameters set the numbers).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shape {
    /// Trial load directions: six (±x, ±y, ±z) or −z alone.
    pub six_directions: bool,
    /// How the run reaches its trials.
    pub sequence: Sequence,
    /// What holding means.
    pub hold: Hold,
    /// Whether the trial load is gravity on the whole world (the fingers weigh too) rather than
    /// a force of mass × `gravity_m_s2` on the object alone.
    pub load_on_hand: bool,
    /// The squeeze targets' rule (where there is a squeeze).
    pub squeeze_rule: SqueezeRule,
    /// Whether trials may end early ([`EarlyEndParams`]).
    pub early_ends: bool,
    /// Whether hold is measured from the object's pose before any simulation (else from the
    /// trial's start).
    pub measure_from_start: bool,
}

impl ProtocolKind {
    /// The protocol's name as written in outputs.
    pub fn name(self) -> &'static str {
        match self {
            ProtocolKind::SixAxisGravity => "six_axis_gravity",
            ProtocolKind::Drop => "drop",
            ProtocolKind::DexGraspBench => "dexgraspbench",
            ProtocolKind::DexGraspNet => "dexgraspnet",
            ProtocolKind::Liu2021Drop => "liu2021_drop",
        }
    }

    /// What this kind of protocol fixes.
    pub fn shape(self) -> Shape {
        let ours = Shape {
            six_directions: true,
            sequence: Sequence::SqueezeRelease,
            hold: Hold::Pose,
            load_on_hand: true,
            squeeze_rule: SqueezeRule::Cosine,
            early_ends: true,
            measure_from_start: false,
        };
        match self {
            ProtocolKind::SixAxisGravity => ours,
            ProtocolKind::Drop => Shape {
                six_directions: false,
                hold: Hold::VerticalDrop,
                early_ends: false,
                ..ours
            },
            ProtocolKind::DexGraspBench => Shape {
                sequence: Sequence::Approach,
                load_on_hand: false,
                early_ends: false,
                measure_from_start: true,
                ..ours
            },
            ProtocolKind::DexGraspNet => Shape {
                sequence: Sequence::StartSqueezed,
                hold: Hold::Contact,
                load_on_hand: false,
                squeeze_rule: SqueezeRule::JacobianTranspose,
                early_ends: false,
                ..ours
            },
            ProtocolKind::Liu2021Drop => Shape {
                six_directions: false,
                sequence: Sequence::StaticHand,
                hold: Hold::VerticalDrop,
                load_on_hand: false,
                early_ends: false,
                measure_from_start: true,
                ..ours
            },
        }
    }

    /// The current (newest) version of the protocol.
    pub fn version(self) -> u32 {
        protocol(self).current()
    }

    /// Parses a protocol name, optionally with a version suffix `/vN`. The kind only: the
    /// version is dropped ([`ProtocolParams::named`] honours it).
    pub fn parse(text: &str) -> Result<ProtocolKind> {
        parse_name(text).map(|(kind, _)| kind)
    }
}

/// The most waypoints an approach leg may have (`dexgraspbench` uses 10).
pub const MAX_APPROACH_WAYPOINTS: usize = 1000;

/// The longest approach, both legs (s; `dexgraspbench` takes 0.8 s): a request cannot make the
/// approach run for hours.
pub const MAX_APPROACH_S: f64 = 10.0;

/// Longest squeeze (`settle_s`), release (`release_s`) or trial (`trial_s`) a protocol may
/// ask for (s of simulated time; the defaults are 0.1–1 s).
pub const MAX_PHASE_S: f64 = 30.0;

/// Smallest and largest time step (`dt_s`, s).
pub const DT_RANGE_S: [f64; 2] = [1e-4, 0.05];

/// Most substeps (`solver_iterations`) and solver passes (`solver_pgs_iterations`) per step.
pub const MAX_SOLVER_ITERATIONS: usize = 64;

/// Most steps of a drop trial (`drop_steps`).
pub const MAX_DROP_STEPS: usize = 100_000;

/// Most solver substeps one grasp's protocol may take, all phases and trials run to their
/// ends (the current six_axis_gravity takes 4 310, 17 240 for a hand with loops;
/// dexgraspbench/v1 13 152): the work a
/// protocol's settings can ask for per grasp, bounded before any simulation.
pub const MAX_SUBSTEPS_PER_GRASP: usize = 1_000_000;

/// Object masses a protocol accepts (kg): a milligram to a tonne.
pub const MASS_RANGE_KG: [f64; 2] = [1e-6, 1e3];
/// Densities a protocol accepts (kg/m³): an aerogel to well past osmium (22 590).
pub const DENSITY_RANGE_KG_M3: [f64; 2] = [1.0, 1e5];
/// Largest gravity a protocol accepts (m/s²), about 100 g.
pub const MAX_GRAVITY_M_S2: f64 = 1000.0;

/// The version [`ProtocolParams::default`] follows: `six_axis_gravity`'s newest.
pub const CURRENT_VERSION: u32 = 11;

/// Every parameter of a validation run. `Default` is the current version of
/// `six_axis_gravity`. In JSON the groups are flattened into one object (`{"friction": 0.6,
/// "dt_s": 0.0083, ...}`); fields missing from it take the current version's values, an
/// unknown field is an error naming it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Map<String, Value>")]
pub struct ProtocolParams {
    /// Which protocol runs.
    pub protocol: ProtocolKind,
    /// Object and hand-link mass.
    #[serde(flatten)]
    pub bodies: BodyParams,
    /// How hand and object touch: friction, soft-finger torsion, contact stiffness, speculative contacts.
    #[serde(flatten)]
    pub contacts: ContactParams,
    /// Time step, substeps and solver passes.
    #[serde(flatten)]
    pub integration: IntegrationParams,
    /// Joint motors, passive damping and couplings.
    #[serde(flatten)]
    pub motors: MotorParams,
    /// Pre-check, squeeze and release.
    #[serde(flatten)]
    pub squeeze: SqueezeParams,
    /// The trials and their hold limits.
    #[serde(flatten)]
    pub trials: TrialParams,
    /// When a held trial may end before its cap.
    #[serde(flatten)]
    pub early_ends: EarlyEndParams,
    /// When a world counts as exploded.
    #[serde(flatten)]
    pub stability: StabilityParams,
    /// How the reported contact set is merged.
    #[serde(flatten)]
    pub report: ReportParams,
}

impl Default for ProtocolParams {
    fn default() -> Self {
        Self::for_version(ProtocolKind::SixAxisGravity, CURRENT_VERSION)
            .expect("the current version is in the table")
    }
}

/// Reads the flattened groups from one JSON object; each group takes its own fields (the
/// missing ones at their defaults), and a field no group has is refused by name.
impl TryFrom<Map<String, Value>> for ProtocolParams {
    type Error = String;

    fn try_from(fields: Map<String, Value>) -> std::result::Result<Self, String> {
        let known =
            serde_json::to_value(ProtocolParams::default()).expect("protocol parameters serialise");
        let known = known
            .as_object()
            .expect("protocol parameters are an object");
        if let Some(unknown) = fields.keys().find(|k| !known.contains_key(*k)) {
            let expected: Vec<&str> = known.keys().map(String::as_str).collect();
            return Err(format!(
                "unknown field `{unknown}`, expected one of {}",
                expected.join(", ")
            ));
        }
        let value = Value::Object(fields);
        fn group<T: serde::de::DeserializeOwned>(value: &Value) -> std::result::Result<T, String> {
            serde_json::from_value(value.clone()).map_err(|e| e.to_string())
        }
        Ok(Self {
            protocol: match value.get("protocol") {
                Some(kind) => {
                    serde_json::from_value(kind.clone()).map_err(|e| format!("protocol: {e}"))?
                }
                None => ProtocolKind::SixAxisGravity,
            },
            bodies: group(&value)?,
            contacts: group(&value)?,
            integration: group(&value)?,
            motors: group(&value)?,
            squeeze: group(&value)?,
            trials: group(&value)?,
            early_ends: group(&value)?,
            stability: group(&value)?,
            report: group(&value)?,
        })
    }
}

impl ProtocolParams {
    /// The defaults of `kind`, current version.
    pub fn for_protocol(kind: ProtocolKind) -> Self {
        Self::for_version(kind, kind.version()).expect("the current version is in the table")
    }

    /// The defaults of `kind` in `version`.
    pub fn for_version(kind: ProtocolKind, version: u32) -> Result<Self> {
        let entry = protocol(kind);
        entry.params(version).ok_or_else(|| {
            invalid(format!(
                "unknown version {version} of protocol {} (known: {})",
                kind.name(),
                entry.suffixes()
            ))
        })
    }

    /// These parameters with the fields of `fields` (a JSON object of any [`ProtocolParams`]
    /// fields, as a request or a `--params` file gives them) set; the others keep their values
    /// here. An unknown or ill-typed field is a `parse` error naming it.
    pub fn with_fields(&self, fields: &Map<String, Value>) -> Result<Self> {
        let mut doc = serde_json::to_value(self).expect("protocol parameters serialise");
        doc.as_object_mut()
            .expect("protocol parameters serialise as an object")
            .extend(fields.clone());
        serde_json::from_value(doc)
            .map_err(|e| HoldfastError::new(ErrorKind::Parse, format!("protocol parameters: {e}")))
    }

    /// The defaults of a protocol named `name` or `name/vN` (no suffix: the current version).
    pub fn named(text: &str) -> Result<Self> {
        let (kind, version) = parse_name(text)?;
        Self::for_version(kind, version)
    }

    /// The version whose settings these are: the newest of the protocol's versions whose
    /// change these parameters carry (any other parameters as set; the output lists them all).
    pub fn version(&self) -> u32 {
        protocol(self.protocol)
            .versions
            .iter()
            .rev()
            .find(|v| (v.marks)(self))
            .map_or(1, |v| v.number)
    }

    /// Rejects non-finite, negative or zero values where they make no sense, naming the field.
    pub fn validate(&self) -> Result<()> {
        let (b, c, i, m, s, t, e, st, r) = (
            &self.bodies,
            &self.contacts,
            &self.integration,
            &self.motors,
            &self.squeeze,
            &self.trials,
            &self.early_ends,
            &self.stability,
            &self.report,
        );
        // (name, value, whether 0 is allowed)
        let positive = [
            ("object_mass_kg", b.object_mass_kg, false),
            ("link_density_kg_m3", b.link_density_kg_m3, false),
            ("massless_link_mass_kg", b.massless_link_mass_kg, false),
            ("friction", c.friction, true),
            ("torsional_friction_m", c.torsional_friction_m, true),
            ("contact_frequency_hz", c.contact_frequency_hz, false),
            ("contact_damping_ratio", c.contact_damping_ratio, true),
            (
                "max_corrective_velocity_m_s",
                c.max_corrective_velocity_m_s,
                false,
            ),
            ("prediction_distance_m", c.prediction_distance_m, false),
            ("ccd_prediction_m", c.ccd_prediction_m, true),
            ("dt_s", i.dt_s, false),
            (
                "revolute_stiffness_nm_per_rad",
                m.revolute_stiffness_nm_per_rad,
                true,
            ),
            (
                "revolute_damping_nms_per_rad",
                m.revolute_damping_nms_per_rad,
                true,
            ),
            ("revolute_max_torque_nm", m.revolute_max_torque_nm, true),
            (
                "prismatic_stiffness_n_per_m",
                m.prismatic_stiffness_n_per_m,
                true,
            ),
            (
                "prismatic_damping_ns_per_m",
                m.prismatic_damping_ns_per_m,
                true,
            ),
            ("prismatic_max_force_n", m.prismatic_max_force_n, true),
            (
                "revolute_joint_damping_nms_per_rad",
                m.revolute_joint_damping_nms_per_rad,
                true,
            ),
            (
                "prismatic_joint_damping_ns_per_m",
                m.prismatic_joint_damping_ns_per_m,
                true,
            ),
            ("max_penetration_m", s.max_penetration_m, true),
            (
                "squeeze_contact_distance_m",
                s.squeeze_contact_distance_m,
                true,
            ),
            ("squeeze_revolute_rad", s.squeeze_revolute_rad, true),
            ("squeeze_prismatic_m", s.squeeze_prismatic_m, true),
            ("settle_s", s.settle_s, true),
            ("release_s", s.release_s, true),
            ("trial_s", t.trial_s, false),
            ("gravity_m_s2", t.gravity_m_s2, true),
            ("max_displacement_m", t.max_displacement_m, false),
            ("max_rotation_deg", t.max_rotation_deg, false),
            ("max_drop_m", t.max_drop_m, false),
            (
                "max_drop_characteristic_lengths",
                t.max_drop_characteristic_lengths,
                true,
            ),
            ("check_interval_s", t.check_interval_s, true),
            ("contact_remains_m", t.contact_remains_m, false),
            ("approach_waypoint_s", s.approach_waypoint_s, false),
            ("rest_window_s", e.rest_window_s, true),
            ("rest_min_s", e.rest_min_s, true),
            ("rest_linear_speed_m_s", e.rest_linear_speed_m_s, true),
            ("rest_angular_speed_deg_s", e.rest_angular_speed_deg_s, true),
            ("drift_window_s", e.drift_window_s, true),
            ("bounds_radius_m", st.bounds_radius_m, false),
            ("max_object_speed_m_s", st.max_object_speed_m_s, true),
            ("max_link_speed_m_s", st.max_link_speed_m_s, true),
            ("contact_merge_distance_m", r.contact_merge_distance_m, true),
            ("contact_merge_angle_deg", r.contact_merge_angle_deg, true),
        ];
        for (name, value, zero_allowed) in positive {
            let ok = value.is_finite() && (value > 0.0 || (zero_allowed && value == 0.0));
            if !ok {
                return Err(invalid(format!(
                    "protocol parameter {name} = {value:?} must be finite and {}",
                    if zero_allowed { "≥ 0" } else { "> 0" }
                )));
            }
        }
        if let Some(rho) = b.object_density_kg_m3
            && !(rho.is_finite() && rho > 0.0)
        {
            return Err(invalid(format!(
                "protocol parameter object_density_kg_m3 = {rho:?} must be finite and > 0"
            )));
        }
        // Physical ranges: values past them describe nothing a hand grasps (a 10³⁰⁰ kg
        // object "held" is a numerical artefact, not a verdict).
        let physical = [
            ("object_mass_kg", Some(b.object_mass_kg), MASS_RANGE_KG),
            (
                "object_density_kg_m3",
                b.object_density_kg_m3,
                DENSITY_RANGE_KG_M3,
            ),
            (
                "link_density_kg_m3",
                Some(b.link_density_kg_m3),
                DENSITY_RANGE_KG_M3,
            ),
            (
                "friction",
                Some(c.friction),
                [0.0, crate::quality::MAX_FRICTION],
            ),
            (
                "gravity_m_s2",
                Some(t.gravity_m_s2),
                [0.0, MAX_GRAVITY_M_S2],
            ),
        ];
        for (name, value, [low, high]) in physical {
            if let Some(value) = value
                && !(low..=high).contains(&value)
            {
                return Err(invalid(format!(
                    "protocol parameter {name} = {value:e} must be within {low:e} and {high:e}"
                )));
            }
        }
        if !(e.drift_safety_factor.is_finite() && e.drift_safety_factor >= 1.0) {
            return Err(invalid(format!(
                "protocol parameter drift_safety_factor = {:?} must be finite and ≥ 1",
                e.drift_safety_factor
            )));
        }
        if !(1..=MAX_APPROACH_WAYPOINTS).contains(&s.approach_waypoints) {
            return Err(invalid(format!(
                "protocol parameter approach_waypoints = {} must be within 1..={MAX_APPROACH_WAYPOINTS}",
                s.approach_waypoints
            )));
        }
        let approach_s = 2.0 * s.approach_waypoints as f64 * s.approach_waypoint_s;
        if approach_s > MAX_APPROACH_S {
            return Err(invalid(format!(
                "protocol parameters approach_waypoints × approach_waypoint_s give an approach of \
                 {approach_s:?} s (both legs); at most {MAX_APPROACH_S} s"
            )));
        }
        for (name, value) in [
            ("solver_iterations", i.solver_iterations),
            ("solver_pgs_iterations", i.solver_pgs_iterations),
        ] {
            if !(1..=MAX_SOLVER_ITERATIONS).contains(&value) {
                return Err(invalid(format!(
                    "protocol parameter {name} = {value} must be within 1..={MAX_SOLVER_ITERATIONS}"
                )));
            }
        }
        for (name, value) in [
            ("loop_solver_iterations", i.loop_solver_iterations),
            ("loop_pgs_iterations", i.loop_pgs_iterations),
        ] {
            if value > MAX_SOLVER_ITERATIONS {
                return Err(invalid(format!(
                    "protocol parameter {name} = {value} must be within 0..={MAX_SOLVER_ITERATIONS}"
                )));
            }
        }
        if !self.protocol.shape().six_directions && !(1..=MAX_DROP_STEPS).contains(&t.drop_steps) {
            return Err(invalid(format!(
                "protocol parameter drop_steps = {} must be within 1..={MAX_DROP_STEPS}",
                t.drop_steps
            )));
        }
        for (name, value) in [
            ("settle_s", s.settle_s),
            ("release_s", s.release_s),
            ("trial_s", t.trial_s),
        ] {
            if value > MAX_PHASE_S {
                return Err(invalid(format!(
                    "protocol parameter {name} = {value:?} s is more than the {MAX_PHASE_S} s a \
                     phase may last"
                )));
            }
        }
        let [dt_min, dt_max] = DT_RANGE_S;
        if !(dt_min..=dt_max).contains(&i.dt_s) {
            return Err(invalid(format!(
                "protocol parameter dt_s = {:?} must be within {dt_min}..={dt_max} s",
                i.dt_s
            )));
        }
        self.check_substeps(false)
    }

    /// [`ProtocolParams::validate`] for a hand with closed loops (`looped`) or without: a
    /// hand with loops takes `loop_solver_iterations` substeps a step, which must fit the
    /// per-grasp budget too.
    pub fn validate_for_hand(&self, looped: bool) -> Result<()> {
        self.validate()?;
        if looped {
            self.check_substeps(true)?;
        }
        Ok(())
    }

    fn check_substeps(&self, looped: bool) -> Result<()> {
        let substeps = self.substeps_per_grasp_of(looped);
        if substeps > MAX_SUBSTEPS_PER_GRASP {
            let per_step = if looped {
                "loop_solver_iterations, for a hand with loops"
            } else {
                "solver_iterations"
            };
            return Err(invalid(format!(
                "the protocol takes {substeps} solver substeps per grasp (phases × steps × \
                 {per_step}); at most {MAX_SUBSTEPS_PER_GRASP}"
            )));
        }
        Ok(())
    }

    /// Solver substeps of one grasp's protocol at most: every phase and trial run to its end
    /// (a hand without loops; see [`ProtocolParams::substeps_per_grasp_of`]).
    pub fn substeps_per_grasp(&self) -> usize {
        self.substeps_per_grasp_of(false)
    }

    /// [`ProtocolParams::substeps_per_grasp`] for a hand with closed loops (`looped`) or
    /// without.
    pub fn substeps_per_grasp_of(&self, looped: bool) -> usize {
        let directions = if self.protocol.shape().six_directions {
            6
        } else {
            1
        };
        let approach = 2 * self.squeeze.approach_waypoints * self.waypoint_steps();
        let steps =
            approach + self.settle_steps() + self.release_steps() + directions * self.trial_steps();
        let i = &self.integration;
        let substeps = if looped && i.loop_solver_iterations > 0 {
            i.loop_solver_iterations
        } else {
            i.solver_iterations
        };
        steps.saturating_mul(substeps)
    }

    /// Steps of `seconds` at `dt_s`, rounded.
    fn steps(&self, seconds: f64) -> usize {
        (seconds / self.integration.dt_s).round() as usize
    }

    /// Steps of the squeeze phase (at least one).
    pub fn settle_steps(&self) -> usize {
        self.steps(self.squeeze.settle_s).max(1)
    }

    /// Steps of the release phase (zero when `release_s` is 0).
    pub fn release_steps(&self) -> usize {
        self.steps(self.squeeze.release_s)
    }

    /// Steps of one trial (at least one): `drop_steps` for the protocols of one −z trial.
    pub fn trial_steps(&self) -> usize {
        if self.protocol.shape().six_directions {
            self.steps(self.trials.trial_s).max(1)
        } else {
            self.trials.drop_steps
        }
    }

    /// Steps between two hold checks of a trial (1: every step).
    pub fn check_steps(&self) -> usize {
        self.steps(self.trials.check_interval_s).max(1)
    }

    /// Steps each approach waypoint's targets are held.
    pub fn waypoint_steps(&self) -> usize {
        self.steps(self.squeeze.approach_waypoint_s).max(1)
    }

    /// Steps of the bounded-drift end's window (0: no bounded-drift end; else at least one).
    pub fn drift_window_steps(&self) -> usize {
        if self.early_ends.drift_window_s > 0.0 {
            self.steps(self.early_ends.drift_window_s).max(1)
        } else {
            0
        }
    }

    /// The earliest step at which a trial may end early (`rest_min_s`).
    pub fn rest_min_steps(&self) -> usize {
        self.steps(self.early_ends.rest_min_s)
    }

    /// Steps of the equilibrium end's window W (0: no equilibrium end; else at least one).
    pub fn rest_window_steps(&self) -> usize {
        if self.early_ends.rest_window_s > 0.0 {
            self.steps(self.early_ends.rest_window_s).max(1)
        } else {
            0
        }
    }

    /// The output header: `{name, version, parameters}`.
    pub fn header(&self) -> ProtocolHeader {
        ProtocolHeader {
            name: self.protocol.name().to_string(),
            version: self.version(),
            parameters: self.clone(),
        }
    }
}

/// The protocol as written into every output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProtocolHeader {
    /// Protocol name (`six_axis_gravity`, `drop`, ...).
    pub name: String,
    /// Protocol version.
    pub version: u32,
    /// Every parameter used.
    pub parameters: ProtocolParams,
}

/// Every protocol with each of its versions and what it changed, one line each (help texts).
pub fn version_history() -> String {
    PROTOCOLS
        .iter()
        .flat_map(|p| {
            p.versions
                .iter()
                .map(move |v| format!("{}/v{}: {}", p.kind.name(), v.number, v.change))
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every protocol name with its versions, as messages and help texts list them.
pub fn known_protocols() -> String {
    PROTOCOLS
        .iter()
        .map(|p| {
            format!(
                "{} ({}; without a suffix: v{})",
                p.kind.name(),
                p.suffixes(),
                p.current()
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// `name[/vN]` → (kind, version; the current one when not given).
fn parse_name(text: &str) -> Result<(ProtocolKind, u32)> {
    let (name, suffix) = match text.split_once('/') {
        Some((name, suffix)) => (name, Some(suffix)),
        None => (text, None),
    };
    let entry = PROTOCOLS
        .iter()
        .find(|p| p.kind.name() == name)
        .ok_or_else(|| unknown_protocol(text))?;
    let version = match suffix {
        None => entry.current(),
        Some(suffix) => suffix
            .strip_prefix('v')
            .and_then(|n| n.parse::<u32>().ok())
            .filter(|n| entry.versions.iter().any(|v| v.number == *n))
            .ok_or_else(|| unknown_protocol(text))?,
    };
    Ok((entry.kind, version))
}

fn unknown_protocol(text: &str) -> HoldfastError {
    invalid(format!(
        "unknown protocol '{text}' (known: {})",
        known_protocols()
    ))
}

fn invalid(message: impl Into<String>) -> HoldfastError {
    HoldfastError::new(ErrorKind::InvalidArgument, message)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bounds refuse absurd requests, not the protocols themselves: every version of every
    /// protocol validates and takes under a fortieth of the per-grasp substep budget (v10's
    /// drop of a hand with loops, 20 substeps a step, takes the most: 22 840).
    #[test]
    fn every_version_is_within_the_bounds() {
        for protocol in PROTOCOLS {
            for version in protocol.versions {
                let name = format!("{}/v{}", protocol.kind.name(), version.number);
                let params = ProtocolParams::named(&name).unwrap();
                params
                    .validate()
                    .unwrap_or_else(|e| panic!("{name}: {}", e.message));
                params
                    .validate_for_hand(true)
                    .unwrap_or_else(|e| panic!("{name}: {}", e.message));
                let substeps = params.substeps_per_grasp_of(true);
                assert!(
                    substeps <= MAX_SUBSTEPS_PER_GRASP / 40,
                    "{name}: {substeps}"
                );
            }
        }
        // 20 substeps a step for a hand with loops instead of 5
        let current = ProtocolParams::default();
        assert_eq!(current.substeps_per_grasp(), 4_310);
        assert_eq!(current.substeps_per_grasp_of(true), 17_240);
        // A budget a jaw's request fits can be too much for a hand with loops.
        let long = ProtocolParams {
            trials: TrialParams {
                trial_s: 30.0,
                ..current.trials.clone()
            },
            integration: IntegrationParams {
                dt_s: 0.001,
                ..current.integration.clone()
            },
            ..current.clone()
        };
        long.validate().unwrap();
        let refused = long.validate_for_hand(true).unwrap_err();
        assert!(
            refused.message.contains("loop_solver_iterations"),
            "{}",
            refused.message
        );
    }
}
