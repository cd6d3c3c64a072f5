//! Hand models: URDF and MJCF loaders into one kinematic tree, forward kinematics,
//! point Jacobians, collision geometry, contact candidates and self-collision pairs.
//!
//! A [`HandModel`] is plain data: links (with collision shapes in the link frame), joints
//! (parent link → child link), couplings and precomputed surface points. Queries
//! ([`HandModel::forward_kinematics`], [`HandModel::point_jacobians`], ...) borrow it
//! immutably, so one model serves many threads.
//!
//! Conventions (SI units: m, rad, kg):
//! - Link frames are the frames the file defines (URDF link frame, MJCF body frame), so
//!   points given "in the link frame" by other tools (e.g. DexGraspNet's
//!   `contact_points.json`) mean the same here.
//! - The root pose passed to kinematics is the world pose of the root link frame; any pose
//!   the file gives the root itself (an MJCF root body's `pos`/`quat`) is not applied.
//! - The configuration vector `q` has one entry per movable joint, in
//!   [`HandModel::movable_joints`] order (depth-first from the root, children in file
//!   order). Mimic followers are entries of `q` too; see [`Coupling`] for how couplings are
//!   (and are not) applied.

mod assemble;
mod drive;
mod geometry;
mod joint_space;
mod kinematics;
mod loops;
mod mjcf;
mod report;
mod source;
mod surface;
mod unmodelled;
mod urdf;

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Unit, Vector3};
use serde::Serialize;

use crate::error::{ErrorKind, HoldfastError, Result};

pub use drive::JointDrive;
pub use geometry::{CollisionShape, ShapeKind};
pub use joint_space::JointSpace;
pub use kinematics::KinematicState;
pub use loops::{LoopConstraint, LoopKind};
pub use report::{HandReport, JointReport, LinkReport};
pub use source::{
    FileConfinement, MAX_INCLUDES, MAX_XML_DEPTH, MAX_XML_ELEMENTS, MAX_XML_TEXT_ATTRIBUTE_BYTES,
};
pub use surface::{Keypoint, SurfacePoint, load_contact_points_json, parse_contact_points_json};

/// The file format a hand was loaded from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum HandFormat {
    /// ROS Unified Robot Description Format.
    Urdf,
    /// MuJoCo XML.
    Mjcf,
}

/// Most links (URDF links, MJCF bodies) a hand description may have: a hand on an arm has
/// well under a hundred; the loaders and the self-collision pairs (n²/2) grow with it.
pub const MAX_LINKS: usize = 512;

/// Most joints a hand description may have.
pub const MAX_JOINTS: usize = 512;

/// Most collision shapes (geoms, URDF collisions) a hand description may have.
pub const MAX_COLLISION_SHAPES: usize = 4096;

/// Most triangles of one collision mesh of a hand (a scanned link has tens of thousands; each
/// is reduced to its convex hull, whose cost grows with the vertices).
pub const MAX_MESH_TRIANGLES: usize = 1_000_000;

/// Refuses a description with more than [`MAX_LINKS`] links, [`MAX_JOINTS`] joints or
/// [`MAX_COLLISION_SHAPES`] geoms, before any per-link work.
fn check_counts(links: usize, joints: usize, shapes: usize) -> Result<()> {
    for (what, count, max) in [
        ("links", links, MAX_LINKS),
        ("joints", joints, MAX_JOINTS),
        ("collision shapes", shapes, MAX_COLLISION_SHAPES),
    ] {
        if count > max {
            return Err(invalid(format!(
                "the description has {count} {what}; a hand may have at most {max}"
            )));
        }
    }
    Ok(())
}

/// Options for loading a hand.
#[derive(Debug, Clone)]
pub struct HandLoadOptions {
    /// Cut the hand out of a larger description (an arm): the subtree rooted at this link
    /// (URDF link / MJCF body name) becomes the hand. `None`: the file must have one root.
    pub root_link: Option<String>,
    /// Extra directory searched first for mesh files (URDF `package://` and relative paths,
    /// MJCF mesh files).
    pub mesh_dir: Option<PathBuf>,
    /// Number of automatic contact candidates per link with collision geometry.
    pub candidates_per_link: usize,
    /// Number of penetration keypoints per link with collision geometry.
    pub keypoints_per_link: usize,
    /// Seed for surface sampling (candidates, keypoints): same seed ⇒ same points.
    pub seed: u64,
    /// Confine every file the description names to one directory, with byte caps (a
    /// client's upload); `None`: read local files freely (the command line).
    pub confinement: Option<FileConfinement>,
    /// Load descriptions whose mechanism (loops, couplings, actuation) has parts the loaders
    /// cannot honour, dropping those parts with a warning each, instead of refusing them.
    pub allow_unsupported: bool,
}

impl Default for HandLoadOptions {
    fn default() -> Self {
        Self {
            root_link: None,
            mesh_dir: None,
            candidates_per_link: 16,
            keypoints_per_link: 4,
            seed: 0,
            confinement: None,
            allow_unsupported: false,
        }
    }
}

/// Mass properties of a link.
#[derive(Debug, Clone, PartialEq)]
pub struct Inertial {
    /// Mass (kg).
    pub mass: f64,
    /// Pose of the inertial frame (centre of mass, principal or given axes) in the link frame (m).
    pub pose: Isometry3<f64>,
    /// Inertia tensor about the centre of mass in the inertial frame (kg·m²).
    pub inertia: Matrix3<f64>,
}

/// A rigid link of the hand.
#[derive(Debug, Clone)]
pub struct Link {
    /// Name as in the file (URDF link name, MJCF body name; MJCF bodies with several joints
    /// get intermediate links named `body/joint`).
    pub name: String,
    /// Collision shapes, posed in the link frame.
    pub shapes: Vec<CollisionShape>,
    /// Mass properties, if the file gives them.
    pub inertial: Option<Inertial>,
    /// Index of the joint whose child this link is (`None` for the root).
    pub parent_joint: Option<usize>,
}

/// The kind of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum JointKind {
    /// Rotation about the axis within `[lower, upper]` (rad).
    Revolute,
    /// Rotation about the axis without limits (rad).
    Continuous,
    /// Translation along the axis within `[lower, upper]` (m).
    Prismatic,
    /// No motion: the child is welded to the parent.
    Fixed,
}

impl JointKind {
    /// Whether the joint has a configuration variable.
    pub fn is_movable(self) -> bool {
        !matches!(self, JointKind::Fixed)
    }
}

/// A joint from a parent link to a child link.
///
/// Child link pose = parent pose · `origin` · motion(q) · `child_offset`, where motion(q)
/// is a rotation by q (rad) about `axis` (revolute/continuous) or a translation by q (m)
/// along `axis` (prismatic), both in the joint frame. URDF: `child_offset` is the identity.
/// MJCF: the joint frame sits at the joint anchor `pos`, `child_offset` moves back to the
/// body frame, and the joint's `ref` is folded into `origin` so that q is MuJoCo's qpos.
#[derive(Debug, Clone)]
pub struct Joint {
    /// Name as in the file (MJCF welds without a joint get `fixed:child_body`).
    pub name: String,
    /// Revolute, continuous, prismatic or fixed.
    pub kind: JointKind,
    /// Index of the parent link.
    pub parent: usize,
    /// Index of the child link.
    pub child: usize,
    /// Parent link frame → joint frame at q = 0 (m).
    pub origin: Isometry3<f64>,
    /// Unit axis in the joint frame (meaningless for fixed joints).
    pub axis: Unit<Vector3<f64>>,
    /// Joint frame after the motion → child link frame (m).
    pub child_offset: Isometry3<f64>,
    /// Lower limit (rad or m; −∞ when unlimited).
    pub lower: f64,
    /// Upper limit (rad or m; +∞ when unlimited).
    pub upper: f64,
    /// Effort limit (N·m or N), if given: URDF `<limit effort>`; MJCF the force limits of the
    /// actuators driving the joint (gear × `forcerange`, summed; none when one is unlimited).
    pub effort: Option<f64>,
    /// Velocity limit (rad/s or m/s), if given.
    pub velocity: Option<f64>,
    /// MJCF armature (kg·m² or kg), if given.
    pub armature: Option<f64>,
    /// Damping (N·m·s/rad or N·s/m), if given.
    pub damping: Option<f64>,
    /// Joint spring (MJCF `stiffness` and `springref`), if the file gives one.
    pub spring: Option<JointSpring>,
    /// Index of this joint's entry in the configuration vector (`None` for fixed joints).
    pub dof_index: Option<usize>,
}

/// A passive spring on a joint: torque (or force) −stiffness · (q − reference).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JointSpring {
    /// Stiffness (N·m/rad or N/m, > 0).
    pub stiffness: f64,
    /// The joint value the spring pulls towards (rad or m, configuration units).
    pub reference: f64,
}

/// What an actuator pulls on: a joint, or a fixed tendon's length Σ cₖ qₖ.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Transmission {
    /// One joint (configuration index).
    Joint(usize),
    /// A fixed tendon: its name and (configuration index, coefficient) terms (m or rad per
    /// unit of the joint).
    Tendon {
        /// The tendon's name in the file.
        name: Option<String>,
        /// Its terms.
        terms: Vec<(usize, f64)>,
    },
}

/// An actuator as the file states it, in MuJoCo's affine form: along its length
/// L = gear · (joint value or tendon length), it exerts
/// F = gain · ctrl + bias[0] + bias[1] · L + bias[2] · L̇, clamped to `force_range`, and the
/// joints feel gear · ∂(length)/∂q · F. A `<position>` servo is gain kp and bias
/// [0, −kp, −kv]; a `<motor>` gain 1 and no bias; a `<velocity>` gain kv and bias [0, 0, −kv].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Actuator {
    /// Name in the file.
    pub name: Option<String>,
    /// `motor`, `position`, `velocity` or `general`, as the file wrote it.
    pub kind: &'static str,
    /// What it drives.
    pub transmission: Transmission,
    /// Gear (dimensionless: length per unit of the transmission).
    pub gear: f64,
    /// Gain on the control (N or N·m per unit of ctrl).
    pub gain: f64,
    /// Bias terms: constant (N), per unit of length (N/m or N·m/rad), per unit of length
    /// rate (N·s/m or N·m·s/rad).
    pub bias: [f64; 3],
    /// Range of the control, when limited.
    pub ctrl_range: Option<[f64; 2]>,
    /// Range of the force (N or N·m along the length), when limited.
    pub force_range: Option<[f64; 2]>,
}

impl Actuator {
    /// Its moment arms: ∂L/∂q per configuration index, (index, arm).
    pub fn moment_arms(&self) -> Vec<(usize, f64)> {
        match &self.transmission {
            Transmission::Joint(k) => vec![(*k, self.gear)],
            Transmission::Tendon { terms, .. } => {
                terms.iter().map(|&(k, c)| (k, c * self.gear)).collect()
            }
        }
    }
}

/// A coupling between joints, kept as the file states it. Joint references are indices into
/// the configuration vector (see [`HandModel::movable_joints`]).
///
/// How couplings are applied:
/// - [`Coupling::Mimic`] and [`Coupling::JointEquality`] with a leader determine their
///   follower: [`HandModel::joint_vector`], [`HandModel::canonical_pose`] and
///   [`HandModel::apply_couplings`] compute followers from leaders.
/// - Forward kinematics and Jacobians use `q` as given, every entry (followers included)
///   independently; a caller that wants the coupled motion applies
///   [`HandModel::apply_couplings`] first and chains follower columns into leaders.
/// - [`Coupling::FixedTendon`] is a constraint on a linear combination (reported, never
///   enforced here; check it with [`Coupling::violation`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Coupling {
    /// URDF `<mimic>`: `q[follower] = multiplier · q[leader] + offset`.
    Mimic {
        /// Configuration index of the follower joint.
        follower: usize,
        /// Configuration index of the leader joint.
        leader: usize,
        /// Multiplier (unitless for like joints).
        multiplier: f64,
        /// Offset (rad or m).
        offset: f64,
    },
    /// MJCF `<tendon><fixed>`: length `Σ coefᵢ · q[jointᵢ]`, within `range` when limited.
    FixedTendon {
        /// Tendon name, if any.
        name: Option<String>,
        /// `(configuration index, coefficient)` terms (coefficient in m/rad for hinges).
        terms: Vec<(usize, f64)>,
        /// Length range (m) when the tendon is limited.
        range: Option<[f64; 2]>,
    },
    /// MJCF `<equality><joint>`: `q[follower] − ref_f = Σₖ polycoef[k] · (q[leader] − ref_l)ᵏ`,
    /// or `q[follower] = ref_f + polycoef[0]` without a leader.
    JointEquality {
        /// Equality name, if any.
        name: Option<String>,
        /// Configuration index of `joint1` (the constrained joint).
        follower: usize,
        /// Configuration index of `joint2`, if given.
        leader: Option<usize>,
        /// Polynomial coefficients a0..a4.
        polycoef: [f64; 5],
        /// Reference positions `[ref_follower, ref_leader]` (rad or m).
        refs: [f64; 2],
    },
}

impl Coupling {
    /// The joint the coupling determines (mimic and joint-equality followers); `None` for
    /// fixed tendons.
    pub fn follower(&self) -> Option<usize> {
        match self {
            Coupling::Mimic { follower, .. } | Coupling::JointEquality { follower, .. } => {
                Some(*follower)
            }
            Coupling::FixedTendon { .. } => None,
        }
    }

    /// The follower this coupling determines and its value from `q`, if it determines one.
    pub fn follower_value(&self, q: &[f64]) -> Option<(usize, f64)> {
        match self {
            Coupling::Mimic { .. } => self
                .linear()
                .map(|(follower, leader, coeff, offset)| (follower, coeff * q[leader] + offset)),
            Coupling::JointEquality {
                follower,
                leader,
                polycoef,
                refs,
                ..
            } => {
                let x = leader.map_or(0.0, |l| q[l] - refs[1]);
                let poly = polycoef.iter().rev().fold(0.0, |acc, c| acc * x + c);
                Some((*follower, refs[0] + poly))
            }
            Coupling::FixedTendon { .. } => None,
        }
    }

    /// For a coupling that determines a follower: `(follower, leader, d follower / d leader)`
    /// at `q` (the leader is `None` for an equality that pins its joint to a constant; the
    /// slope is then 0). `None` for fixed tendons.
    pub fn follower_slope(&self, q: &[f64]) -> Option<(usize, Option<usize>, f64)> {
        match self {
            Coupling::Mimic { .. } => self
                .linear()
                .map(|(follower, leader, coeff, _)| (follower, Some(leader), coeff)),
            Coupling::JointEquality {
                follower,
                leader,
                polycoef,
                refs,
                ..
            } => {
                let x = leader.map_or(0.0, |l| q[l] - refs[1]);
                // d/dx Σ a_k x^k.
                let slope = (1..5)
                    .rev()
                    .fold(0.0, |acc, k| acc * x + k as f64 * polycoef[k]);
                Some((*follower, *leader, slope))
            }
            Coupling::FixedTendon { .. } => None,
        }
    }

    /// For a coupling that ties its follower linearly to a leader,
    /// `q[follower] = coeff · q[leader] + offset`: `(follower, leader, coeff, offset)` (offset in
    /// rad or m). `None` for fixed tendons, equalities without a leader and polynomial
    /// equalities of degree two or more.
    pub fn linear(&self) -> Option<(usize, usize, f64, f64)> {
        match self {
            Coupling::Mimic {
                follower,
                leader,
                multiplier,
                offset,
            } => Some((*follower, *leader, *multiplier, *offset)),
            Coupling::JointEquality {
                follower,
                leader: Some(leader),
                polycoef,
                refs,
                ..
            } if polycoef[2..].iter().all(|&c| c == 0.0) => Some((
                *follower,
                *leader,
                polycoef[1],
                refs[0] + polycoef[0] - polycoef[1] * refs[1],
            )),
            _ => None,
        }
    }

    /// How far `q` is from satisfying the coupling (rad or m for joint couplings, m for
    /// tendons; 0 when satisfied).
    pub fn violation(&self, q: &[f64]) -> f64 {
        match self {
            Coupling::FixedTendon { terms, range, .. } => {
                let length: f64 = terms.iter().map(|(i, c)| c * q[*i]).sum();
                range.map_or(0.0, |[lo, hi]| (lo - length).max(length - hi).max(0.0))
            }
            _ => self
                .follower_value(q)
                .map_or(0.0, |(f, value)| (q[f] - value).abs()),
        }
    }

    /// Configuration indices this coupling names.
    pub fn joints(&self) -> Vec<usize> {
        match self {
            Coupling::Mimic {
                follower, leader, ..
            } => vec![*follower, *leader],
            Coupling::FixedTendon { terms, .. } => terms.iter().map(|(i, _)| *i).collect(),
            Coupling::JointEquality {
                follower, leader, ..
            } => std::iter::once(*follower).chain(*leader).collect(),
        }
    }
}

/// A hand: kinematic tree, collision geometry, couplings and surface points.
#[derive(Debug, Clone)]
pub struct HandModel {
    /// Model name (URDF robot name, MJCF model name, else the file stem).
    pub name: String,
    /// Source format.
    pub format: HandFormat,
    /// The file the hand was loaded from, if any.
    pub file: Option<PathBuf>,
    /// All links; `links[root]` is the root.
    pub links: Vec<Link>,
    /// All joints.
    pub joints: Vec<Joint>,
    /// Index of the root link.
    pub root: usize,
    /// Pose of the root link in the description's own world frame (m): an MJCF root body's
    /// `pos` and `quat` (Menagerie's Allegro palm is turned by `quat="0 1 0 1"`), the identity
    /// for URDF and for a subtree cut out with `root_link`. Grasp records give the root
    /// link's pose; the datasets' formats give the description frame's (see
    /// [`crate::grasp::formats`]).
    pub root_offset: Isometry3<f64>,
    /// Joint indices in topological order (every joint after the joint of its parent link).
    pub topological_order: Vec<usize>,
    /// Joint indices of the movable joints; position k is entry k of the configuration vector.
    pub movable_joints: Vec<usize>,
    /// Couplings between joints.
    pub couplings: Vec<Coupling>,
    /// Closed kinematic loops (MJCF `connect` and `weld` equalities between bodies).
    pub loops: Vec<LoopConstraint>,
    /// Their dependent joints, chosen once when the hand is assembled.
    pub(crate) loop_closure: Option<loops::LoopClosure>,
    /// The actuators the file declares (empty for URDF, whose joints the protocol drives).
    pub actuators: Vec<Actuator>,
    /// Link index pairs `(a, b)`, `a < b`, that may collide with each other.
    pub self_collision_pairs: Vec<(usize, usize)>,
    /// Contact candidates on the collision surface (automatic or user-supplied).
    pub contact_candidates: Vec<SurfacePoint>,
    /// Penetration keypoints on the collision surface.
    pub penetration_keypoints: Vec<Keypoint>,
    /// Problems that did not stop loading (missing visual meshes, references to unknown
    /// joints, approximated shapes).
    pub warnings: Vec<String>,
    /// Movable configuration indices on the path root → link, for each link (root first).
    pub(crate) link_chains: Vec<Vec<usize>>,
}

impl HandModel {
    /// Loads a hand from a file: `.urdf` → URDF, `.xml`/`.mjcf` → MJCF, otherwise by the
    /// root element (`<robot>` or `<mujoco>`). Meshes resolve relative to the file's directory.
    pub fn load(path: impl AsRef<Path>, opts: &HandLoadOptions) -> Result<HandModel> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| HoldfastError::io(path, &e))?;
        let base_dir = path.parent().unwrap_or_else(|| Path::new("."));
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        let format = match ext.as_deref() {
            Some("urdf") => HandFormat::Urdf,
            Some("xml") | Some("mjcf") => sniff_format(&text).unwrap_or(HandFormat::Mjcf),
            _ => sniff_format(&text).ok_or_else(|| {
                HoldfastError::new(
                    ErrorKind::Parse,
                    format!(
                        "{} is neither URDF (<robot>) nor MJCF (<mujoco>)",
                        path.display()
                    ),
                )
            })?,
        };
        let result = match format {
            HandFormat::Urdf => urdf::load(&text, base_dir, Some(path), opts),
            HandFormat::Mjcf => mjcf::load(&text, base_dir, Some(path), opts),
        };
        result.map_err(|e| e.in_file(path))
    }

    /// Loads a URDF hand from a string; meshes resolve against `base_dir`.
    pub fn from_urdf_str(
        text: &str,
        base_dir: impl AsRef<Path>,
        opts: &HandLoadOptions,
    ) -> Result<HandModel> {
        urdf::load(text, base_dir.as_ref(), None, opts)
    }

    /// Loads an MJCF hand from a string; `<include>` and meshes resolve against `base_dir`.
    pub fn from_mjcf_str(
        text: &str,
        base_dir: impl AsRef<Path>,
        opts: &HandLoadOptions,
    ) -> Result<HandModel> {
        mjcf::load(text, base_dir.as_ref(), None, opts)
    }

    /// The rigid body of every link (index as in `links`): links joined by fixed joints form
    /// one, named by its link nearest the root.
    pub fn rigid_groups(&self) -> Vec<usize> {
        rigid_groups(&self.links, &self.joints)
    }

    /// The limited fixed tendons with a non-zero coefficient: their `(configuration index,
    /// coefficient)` terms and length range `[lo, hi]` (m).
    pub fn limited_tendons(&self) -> impl Iterator<Item = (&[(usize, f64)], [f64; 2])> {
        self.couplings.iter().filter_map(|c| match c {
            Coupling::FixedTendon {
                terms,
                range: Some(range),
                ..
            } if terms.iter().any(|(_, a)| *a != 0.0) => Some((terms.as_slice(), *range)),
            _ => None,
        })
    }

    /// Number of movable joints (length of the configuration vector).
    pub fn dof(&self) -> usize {
        self.movable_joints.len()
    }

    /// Index of the link named `name`.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    /// Index of the joint named `name`.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// The movable joint at configuration index `k`.
    pub fn dof_joint(&self, k: usize) -> &Joint {
        &self.joints[self.movable_joints[k]]
    }

    /// Lower and upper limits of every configuration entry (rad or m; ±∞ when unlimited).
    pub fn joint_limits(&self) -> Vec<[f64; 2]> {
        self.movable_joints
            .iter()
            .map(|&j| [self.joints[j].lower, self.joints[j].upper])
            .collect()
    }
}

/// `<robot>` → URDF, `<mujoco>` → MJCF, judged by the first element of the text.
fn sniff_format(text: &str) -> Option<HandFormat> {
    let mut rest = text;
    loop {
        let start = rest.find('<')?;
        rest = &rest[start + 1..];
        if rest.starts_with('?') || rest.starts_with('!') {
            continue;
        }
        let name: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':')
            .collect();
        return match name.as_str() {
            "robot" => Some(HandFormat::Urdf),
            "mujoco" => Some(HandFormat::Mjcf),
            _ => None,
        };
    }
}

/// Shorthand for an [`ErrorKind::InvalidHand`] error.
fn invalid(message: impl Into<String>) -> HoldfastError {
    HoldfastError::new(ErrorKind::InvalidHand, message)
}

/// Rejects a non-finite number in the description of `what`.
fn finite(value: f64, what: impl FnOnce() -> String) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(invalid(format!("{} is not a finite number", what())))
    }
}

/// A unit axis from a file, rejecting zero or non-finite vectors (naming the joint).
fn unit_axis(v: Vector3<f64>, joint: &str) -> Result<Unit<Vector3<f64>>> {
    let norm = v.norm();
    if !norm.is_finite() || norm < 1e-12 {
        return Err(invalid(format!(
            "joint '{joint}' has an invalid axis [{}, {}, {}]",
            v.x, v.y, v.z
        )));
    }
    Ok(Unit::new_unchecked(v / norm))
}

/// Group id per link: links joined by fixed joints form one rigid body, named by its link
/// nearest the root. `joints` must be in topological order (as a [`HandModel`]'s are).
pub(crate) fn rigid_groups(links: &[Link], joints: &[Joint]) -> Vec<usize> {
    let mut group: Vec<usize> = (0..links.len()).collect();
    for j in joints {
        if j.kind == JointKind::Fixed {
            group[j.child] = group[j.parent];
        }
    }
    group
}
