//! The validation protocols and their parameters: every number has a default, can be set per
//! request, and is written into the output beside the protocol name and version.

use serde::{Deserialize, Serialize};

use crate::error::{ErrorKind, HoldfastError, Result};

/// Which protocol to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProtocolKind {
    /// `six_axis_gravity/v1`: pre-check, squeeze, six one-second gravity trials (±x, ±y, ±z).
    SixAxisGravity,
    /// `drop/v1`: pre-check, squeeze, one trial with gravity along −z for `drop_steps` steps.
    Drop,
}

impl ProtocolKind {
    /// The protocol's name as written in outputs.
    pub fn name(self) -> &'static str {
        match self {
            ProtocolKind::SixAxisGravity => "six_axis_gravity",
            ProtocolKind::Drop => "drop",
        }
    }

    /// The protocol's version (bumped whenever a change could alter a verdict).
    pub fn version(self) -> u32 {
        1
    }

    /// Parses `six_axis_gravity`, `six_axis_gravity/v1`, `drop` or `drop/v1`.
    pub fn parse(text: &str) -> Result<ProtocolKind> {
        match text {
            "six_axis_gravity" | "six_axis_gravity/v1" => Ok(ProtocolKind::SixAxisGravity),
            "drop" | "drop/v1" => Ok(ProtocolKind::Drop),
            other => Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!("unknown protocol '{other}' (known: six_axis_gravity/v1, drop/v1)"),
            )),
        }
    }
}

/// Every parameter of a validation run. `Default` is the protocol as written in DESIGN.md;
/// fields missing from a JSON request take their defaults.
///
/// Squeeze rule: at the grasp pose, every hand link within `squeeze_contact_distance_m` of the
/// object contributes its closest point p and the object's outward normal n there. Each
/// actuated joint's target moves from the grasp value by `squeeze_*` times the cosine between
/// the velocity the joint gives p and −n (summed over the links the joint moves, clamped to
/// ±1): the Jᵀ(−n) direction, made unitless per joint. Coupling followers take the targets
/// their leaders' targets imply (mimic, joint equality, two-joint fixed tendons).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProtocolParams {
    /// Which protocol runs.
    pub protocol: ProtocolKind,
    /// Object mass (kg); ignored when `object_density_kg_m3` is set.
    pub object_mass_kg: f64,
    /// Uniform object density (kg/m³), overriding `object_mass_kg` when set.
    pub object_density_kg_m3: Option<f64>,
    /// Coulomb friction coefficient of hand and object colliders (dimensionless).
    pub friction: f64,
    /// Most vertices of each simulated convex hull of the object (0: no limit). A finer hull
    /// is replaced by the hull of a farthest-point subset of its vertices, which lies inside
    /// it (the pre-check measures against the same shape). Contact queries visit every hull
    /// vertex, so this bounds their cost. 512 shrinks the 2562-vertex fixture sphere (r = 40 mm)
    /// by at most 0.39 mm (volume −1 %); 256: 0.68 mm; 128: 1.34 mm.
    pub max_hull_vertices: usize,
    /// Pre-check: the grasp fails with `penetration` when any hand collision shape penetrates
    /// the object's convex decomposition deeper than this (m).
    pub max_penetration_m: f64,
    /// Links closer to the object than this at the grasp pose define the squeeze (m).
    pub squeeze_contact_distance_m: f64,
    /// Squeeze offset of revolute joint targets past the grasp pose (rad).
    pub squeeze_revolute_rad: f64,
    /// Squeeze offset of prismatic joint targets past the grasp pose (m).
    pub squeeze_prismatic_m: f64,
    /// Duration of the squeeze phase, object held, without gravity (s).
    pub settle_s: f64,
    /// Duration of the release phase: the object free, no gravity (s).
    pub release_s: f64,
    /// Duration of each gravity trial (s).
    pub trial_s: f64,
    /// Gravity magnitude during the trials (m/s²).
    pub gravity_m_s2: f64,
    /// A trial holds while the object's centre of mass moves less than this (m).
    pub max_displacement_m: f64,
    /// A trial holds while the object turns less than this (degrees).
    pub max_rotation_deg: f64,
    /// `drop/v1`: number of steps of the single −z trial.
    pub drop_steps: usize,
    /// `drop/v1`: success when the object's centre of mass drops less than this (m).
    pub max_drop_m: f64,
    /// Time step (s).
    pub dt_s: f64,
    /// Rapier solver substeps per step (`num_solver_iterations`).
    pub solver_iterations: usize,
    /// Contact natural frequency (Hz): stiff enough that fingers sink < 0.1 mm at 10 N.
    pub contact_frequency_hz: f64,
    /// Contact damping ratio (dimensionless, Rapier's convention).
    pub contact_damping_ratio: f64,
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
    /// Density of hand links whose file gives no inertial (kg/m³).
    pub link_density_kg_m3: f64,
    /// Mass given to hand links with neither inertial nor collision geometry (kg).
    pub massless_link_mass_kg: f64,
    /// The simulation is `unstable` when the object or a link leaves a ball of this radius
    /// around the object frame's origin (m), or Rapier quarantines a body (NaN/inf).
    pub bounds_radius_m: f64,
}

impl Default for ProtocolParams {
    fn default() -> Self {
        Self {
            protocol: ProtocolKind::SixAxisGravity,
            object_mass_kg: 0.1,
            object_density_kg_m3: None,
            friction: 0.6,
            max_hull_vertices: 512,
            max_penetration_m: 0.005,
            squeeze_contact_distance_m: 0.01,
            squeeze_revolute_rad: 0.2,
            squeeze_prismatic_m: 0.005,
            settle_s: 0.25,
            release_s: 0.1,
            trial_s: 1.0,
            gravity_m_s2: 9.81,
            max_displacement_m: 0.02,
            max_rotation_deg: 15.0,
            drop_steps: 1000,
            max_drop_m: 0.02,
            dt_s: 1.0 / 240.0,
            solver_iterations: 4,
            contact_frequency_hz: 240.0,
            contact_damping_ratio: 10.0,
            revolute_stiffness_nm_per_rad: 2.0,
            revolute_damping_nms_per_rad: 0.02,
            revolute_max_torque_nm: 1.0,
            prismatic_stiffness_n_per_m: 2000.0,
            prismatic_damping_ns_per_m: 40.0,
            prismatic_max_force_n: 20.0,
            use_file_effort_limits: true,
            link_density_kg_m3: 1000.0,
            massless_link_mass_kg: 0.005,
            bounds_radius_m: 10.0,
        }
    }
}

impl ProtocolParams {
    /// The defaults of `kind`.
    pub fn for_protocol(kind: ProtocolKind) -> Self {
        Self {
            protocol: kind,
            ..Self::default()
        }
    }

    /// Rejects non-finite, negative or zero values where they make no sense, naming the field.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("friction", self.friction, true),
            ("object_mass_kg", self.object_mass_kg, false),
            ("max_penetration_m", self.max_penetration_m, true),
            (
                "squeeze_contact_distance_m",
                self.squeeze_contact_distance_m,
                true,
            ),
            ("squeeze_revolute_rad", self.squeeze_revolute_rad, true),
            ("squeeze_prismatic_m", self.squeeze_prismatic_m, true),
            ("settle_s", self.settle_s, true),
            ("release_s", self.release_s, true),
            ("trial_s", self.trial_s, false),
            ("gravity_m_s2", self.gravity_m_s2, true),
            ("max_displacement_m", self.max_displacement_m, false),
            ("max_rotation_deg", self.max_rotation_deg, false),
            ("max_drop_m", self.max_drop_m, false),
            ("dt_s", self.dt_s, false),
            ("contact_frequency_hz", self.contact_frequency_hz, false),
            ("contact_damping_ratio", self.contact_damping_ratio, true),
            (
                "revolute_stiffness_nm_per_rad",
                self.revolute_stiffness_nm_per_rad,
                true,
            ),
            (
                "revolute_damping_nms_per_rad",
                self.revolute_damping_nms_per_rad,
                true,
            ),
            ("revolute_max_torque_nm", self.revolute_max_torque_nm, true),
            (
                "prismatic_stiffness_n_per_m",
                self.prismatic_stiffness_n_per_m,
                true,
            ),
            (
                "prismatic_damping_ns_per_m",
                self.prismatic_damping_ns_per_m,
                true,
            ),
            ("prismatic_max_force_n", self.prismatic_max_force_n, true),
            ("link_density_kg_m3", self.link_density_kg_m3, false),
            ("massless_link_mass_kg", self.massless_link_mass_kg, false),
            ("bounds_radius_m", self.bounds_radius_m, false),
        ];
        for (name, value, zero_allowed) in positive {
            let ok = value.is_finite() && (value > 0.0 || (zero_allowed && value == 0.0));
            if !ok {
                return Err(invalid(format!(
                    "protocol parameter {name} = {value} must be finite and {}",
                    if zero_allowed { "≥ 0" } else { "> 0" }
                )));
            }
        }
        if let Some(rho) = self.object_density_kg_m3
            && !(rho.is_finite() && rho > 0.0)
        {
            return Err(invalid(format!(
                "protocol parameter object_density_kg_m3 = {rho} must be finite and > 0"
            )));
        }
        if self.solver_iterations == 0 {
            return Err(invalid("protocol parameter solver_iterations must be ≥ 1"));
        }
        if self.protocol == ProtocolKind::Drop && self.drop_steps == 0 {
            return Err(invalid("protocol parameter drop_steps must be ≥ 1"));
        }
        Ok(())
    }

    /// Steps of the squeeze phase (at least one).
    pub fn settle_steps(&self) -> usize {
        ((self.settle_s / self.dt_s).round() as usize).max(1)
    }

    /// Steps of the release phase (zero when `release_s` is 0).
    pub fn release_steps(&self) -> usize {
        (self.release_s / self.dt_s).round() as usize
    }

    /// Steps of one gravity trial (at least one).
    pub fn trial_steps(&self) -> usize {
        match self.protocol {
            ProtocolKind::SixAxisGravity => ((self.trial_s / self.dt_s).round() as usize).max(1),
            ProtocolKind::Drop => self.drop_steps,
        }
    }

    /// The output header: `{name, version, parameters}`.
    pub fn header(&self) -> ProtocolHeader {
        ProtocolHeader {
            name: self.protocol.name().to_string(),
            version: self.protocol.version(),
            parameters: self.clone(),
        }
    }
}

/// The protocol as written into every output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProtocolHeader {
    /// Protocol name (`six_axis_gravity`, `drop`).
    pub name: String,
    /// Protocol version.
    pub version: u32,
    /// Every parameter used.
    pub parameters: ProtocolParams,
}

fn invalid(message: impl Into<String>) -> HoldfastError {
    HoldfastError::new(ErrorKind::InvalidArgument, message)
}
