//! Grasp quality: everything that judges a set of contacts on an object.
//!
//! - [`fc_estimate`]: the differentiable force-closure estimate (Liu et al. / DexGraspNet) with its
//!   analytic gradient, allocation-free for optimiser inner loops.
//! - [`force_closure_margin`], [`min_friction`], [`ferrari_canny`]: exact metrics with Coulomb
//!   friction (cone programmes, 6-D hull), combined by [`evaluate_contacts`] into a
//!   [`QualityReport`].
//! - [`force_closure_contact_points`]: force-closure contact points on an object alone.
//!
//! Conventions: a contact's `normal` points into the object, along the force the contact
//! applies; torques are taken about [`WrenchScaling::torque_origin`] and divided by the
//! characteristic length L.
//!
//! Command-line use: `holdfast quality` parses a [`ContactsInput`], builds [`QualityParams`]
//! (μ, edges; L from the input, else the object's [`crate::mesh::ObjectModel::characteristic_length`],
//! else 1; torque origin the object's centre of mass, else the origin) and prints the
//! [`QualityReport`] of [`evaluate_contacts`] as JSON. `holdfast contact-points` prints the
//! [`ContactPointsResult`] of [`force_closure_contact_points`]. Both return
//! [`crate::HoldfastError`]s of kind `InvalidArgument` for bad input.

pub mod contact_points;
pub mod estimate;
pub mod grasp_matrix;
mod hull;
pub mod margin;
pub mod q1;
#[cfg(feature = "qhull-reference")]
pub mod qhull_reference;

use nalgebra::{DMatrix, DVector, Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

pub use contact_points::{ContactPointsParams, ContactPointsResult, force_closure_contact_points};
pub use estimate::{
    DEFAULT_EIGEN_THRESHOLD, FcEstimateParams, FcEstimateTerms, FcVariant, fc_estimate,
};
pub use grasp_matrix::{
    CHARACTERISTIC_LENGTH_RANGE_M, RANK_RELATIVE_TOLERANCE, WrenchScaling, cone_edge_forces,
    friction_cone_frame, grasp_gram_matrix, grasp_matrix, grasp_rank,
};
pub use margin::{MARGIN_TOLERANCE, MAX_FRICTION_SEARCHED, regular_simplex_wrenches};
pub use q1::{FerrariCanny, wrench_hull_metrics};

use crate::error::{ErrorKind, HoldfastError, Result};

/// Default Coulomb friction coefficient (dimensionless), the validation protocol's.
pub const DEFAULT_FRICTION: f64 = 0.6;
/// Default number of edges of the polyhedral friction cone used by Q1.
pub const DEFAULT_CONE_EDGES: usize = 8;

/// One contact on the object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Contact point (m), in the object's frame.
    pub point: Point3<f64>,
    /// Contact normal pointing into the object, along the contact force (unit after validation).
    pub normal: Vector3<f64>,
}

/// Settings of [`evaluate_contacts`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QualityParams {
    /// Coulomb friction coefficient μ (dimensionless, ≥ 0).
    pub mu: f64,
    /// Edges of the polyhedral friction cone for Q1 (≥ 3).
    pub edges: usize,
    /// Torque origin (m) and characteristic length L (m).
    pub scaling: WrenchScaling,
    /// Settings of the force-closure estimate reported beside the exact metrics.
    pub estimate: FcEstimateParams,
}

impl Default for QualityParams {
    fn default() -> Self {
        Self {
            mu: DEFAULT_FRICTION,
            edges: DEFAULT_CONE_EDGES,
            scaling: WrenchScaling::default(),
            estimate: FcEstimateParams::default(),
        }
    }
}

/// The quality of a contact set, as printed by `holdfast quality`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QualityReport {
    /// Force closure at μ: margin > [`MARGIN_TOLERANCE`] and rank G = 6.
    pub force_closure: bool,
    /// Margin s* (N per N of mean normal force, torques / L); −∞, serialised as `null`, when no
    /// equilibrium with positive normal forces exists.
    #[serde(with = "null_is_negative_infinity")]
    pub margin: f64,
    /// Minimum friction coefficient μ* for closure (dimensionless): the least μ at which
    /// `force_closure` holds (see [`min_friction`]); `None` (`null`) when infinite.
    pub min_friction: Option<f64>,
    /// Ferrari–Canny ε (N per N of normal force); ≤ 0 when the origin is outside the hull.
    pub epsilon_q1: f64,
    /// Volume of the 6-D wrench hull (dimensionless, torques / L).
    pub hull_volume: f64,
    /// The force-closure estimate FC (dimensionless), total of `fc_estimate_terms`.
    pub fc_estimate: f64,
    /// The estimate's terms.
    pub fc_estimate_terms: FcEstimateTerms,
    /// Rank of the grasp matrix G (0–6).
    pub rank: usize,
}

/// The JSON input of `holdfast quality`:
/// `{"contacts": [{"point": [x,y,z], "normal": [x,y,z]}], "characteristic_length": L?}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactsInput {
    /// The contacts (points in m, normals into the object).
    pub contacts: Vec<ContactRecord>,
    /// Characteristic length L (m); the caller defaults it (the object's, else 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub characteristic_length: Option<f64>,
}

/// One contact as JSON, in [`ContactsInput`] and in contact-point results.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactRecord {
    /// Contact point `[x, y, z]` (m).
    pub point: [f64; 3],
    /// Normal `[x, y, z]` into the object (any non-zero length; normalised on use).
    pub normal: [f64; 3],
}

impl ContactsInput {
    /// The contacts as library values (not yet validated: [`evaluate_contacts`] does that).
    pub fn to_contacts(&self) -> Vec<Contact> {
        self.contacts
            .iter()
            .map(|c| Contact {
                point: Point3::from(c.point),
                normal: Vector3::from(c.normal),
            })
            .collect()
    }
}

/// A validated contact set: unit normals, finite points, their cone frames and the scaling.
#[derive(Debug, Clone)]
pub(crate) struct ContactSet {
    pub(crate) points: Vec<Point3<f64>>,
    pub(crate) normals: Vec<Vector3<f64>>,
    pub(crate) frames: Vec<(Vector3<f64>, Vector3<f64>)>,
    pub(crate) scaling: WrenchScaling,
}

impl ContactSet {
    /// Checks every contact (naming the first bad one) and normalises the normals.
    pub(crate) fn new(contacts: &[Contact], scaling: &WrenchScaling) -> Result<Self> {
        scaling.validate()?;
        if contacts.is_empty() {
            return Err(invalid("at least 1 contact is needed, got 0"));
        }
        let mut points = Vec::with_capacity(contacts.len());
        let mut normals = Vec::with_capacity(contacts.len());
        for (i, c) in contacts.iter().enumerate() {
            if !c.point.coords.iter().all(|x| x.is_finite()) {
                return Err(invalid(format!(
                    "contact {i}: point {:?} is not finite",
                    c.point.coords.as_slice()
                )));
            }
            let length = c.normal.norm();
            if !(length.is_finite() && length > 1e-12) {
                return Err(invalid(format!(
                    "contact {i}: normal {:?} is zero or not finite",
                    c.normal.as_slice()
                )));
            }
            points.push(c.point);
            normals.push(c.normal / length);
        }
        let frames = normals.iter().map(friction_cone_frame).collect();
        Ok(Self {
            points,
            normals,
            frames,
            scaling: *scaling,
        })
    }

    pub(crate) fn len(&self) -> usize {
        self.points.len()
    }
}

/// Largest Coulomb friction coefficient accepted. Rubber on rubber is about 1–2, and μ = 1000
/// already means no slip at any angle; beyond it the cones' edges lose precision (a μ of
/// 1e300 overflows the wrench hull's arithmetic).
pub const MAX_FRICTION: f64 = 1000.0;

fn invalid(message: impl Into<String>) -> HoldfastError {
    HoldfastError::new(ErrorKind::InvalidArgument, message)
}

fn check_friction(mu: f64) -> Result<()> {
    if mu.is_finite() && (0.0..=MAX_FRICTION).contains(&mu) {
        Ok(())
    } else {
        Err(invalid(format!(
            "friction coefficient {mu:?} must be within 0 and {MAX_FRICTION}"
        )))
    }
}

/// Most edges of a polyhedral friction cone ([`QualityParams::edges`]): far finer than any
/// grasp metric needs (8 is the default), and it bounds the wrench hull's input (contacts ×
/// edges points) before any allocation.
pub const MAX_CONE_EDGES: usize = 256;

fn check_edges(edges: usize) -> Result<()> {
    if !(3..=MAX_CONE_EDGES).contains(&edges) {
        return Err(invalid(format!(
            "friction cones need 3 to {MAX_CONE_EDGES} edges, got {edges}"
        )));
    }
    Ok(())
}

/// The force-closure margin s* (N per N of mean normal force) at friction `mu`; see the
/// [`margin`] module docs for the programme, its normalisation (s* = μ − tan θ for three contacts
/// at latitude θ on a sphere) and bounds. −∞ when no equilibrium with positive normal force
/// exists. Closure needs s* > [`MARGIN_TOLERANCE`] and rank G = 6 (see [`grasp_rank`]).
pub fn force_closure_margin(contacts: &[Contact], mu: f64, scaling: &WrenchScaling) -> Result<f64> {
    check_friction(mu)?;
    margin::margin_of(&ContactSet::new(contacts, scaling)?, mu)
}

/// The force-closure margin s* (N per N of mean normal force) at friction `mu` and its gradient
/// with respect to the contact points (1/m), written to `gradient` (one entry per contact),
/// from the margin programme's optimal dual variables (no finite differences). Normals must
/// be unit; when a normal field depends on the point (`normal_jacobians[i]` = ∂nᵢ/∂pᵢ, as in
/// [`fc_estimate`]), its share `Jᵢᵀ ∂s*/∂nᵢ` is included. Returns −∞ (and a zero gradient)
/// when no equilibrium with positive normal force exists, where s* has no gradient.
pub fn force_closure_margin_gradient(
    contacts: &[Contact],
    normal_jacobians: Option<&[Matrix3<f64>]>,
    mu: f64,
    scaling: &WrenchScaling,
    gradient: &mut [Vector3<f64>],
) -> Result<f64> {
    check_friction(mu)?;
    let lengths_match = gradient.len() == contacts.len()
        && normal_jacobians.is_none_or(|j| j.len() == contacts.len());
    if !lengths_match {
        return Err(invalid(format!(
            "margin gradient: {} contacts, {} gradient entries, {} normal Jacobians",
            contacts.len(),
            gradient.len(),
            normal_jacobians.map_or(0, <[_]>::len)
        )));
    }
    gradient.fill(Vector3::zeros());
    let Some(solution) = margin::margin_gradient(&ContactSet::new(contacts, scaling)?, mu)? else {
        return Ok(f64::NEG_INFINITY);
    };
    for (i, g) in gradient.iter_mut().enumerate() {
        *g = solution.points[i];
        if let Some(jacobians) = normal_jacobians {
            *g += jacobians[i].transpose() * solution.normals[i];
        }
    }
    Ok(solution.margin)
}

/// Contact forces that balance (G f = 0) with the best friction margin: the optimum of the
/// margin programme behind [`force_closure_margin`].
#[derive(Debug, Clone, PartialEq)]
pub struct MarginForces {
    /// s* (N per N of mean normal force).
    pub margin: f64,
    /// The force on the object at each contact (N), mean normal force 1 N.
    pub forces: Vec<Vector3<f64>>,
}

impl MarginForces {
    /// From s* and the forces stacked 3 per contact.
    fn from_stacked((margin, f): (f64, DVector<f64>)) -> Self {
        Self {
            margin,
            forces: f
                .as_slice()
                .chunks_exact(3)
                .map(Vector3::from_column_slice)
                .collect(),
        }
    }
}

/// The forces at which the margin programme reaches s* at friction `mu`; `None` when no
/// equilibrium with positive normal force exists (s* = −∞).
pub fn margin_forces(
    contacts: &[Contact],
    mu: f64,
    scaling: &WrenchScaling,
) -> Result<Option<MarginForces>> {
    check_friction(mu)?;
    let solution = margin::margin_forces(&ContactSet::new(contacts, scaling)?, mu)?;
    Ok(solution.map(MarginForces::from_stacked))
}

/// Linear equalities on a margin programme's forces beyond balance, `forces · f + unknowns · x
/// = rhs`: f the contacts' forces stacked (3 per contact, scaled to a mean normal force of
/// 1 N), x further unknowns, each free or ≥ 0. E.g. a hand's joint equilibrium, where x are
/// its actuators' forces and the reactions of joints at their limits.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceEqualities {
    /// Coefficients of f (rows × 3n).
    pub forces: DMatrix<f64>,
    /// Coefficients of x (rows × unknowns).
    pub unknowns: DMatrix<f64>,
    /// Per unknown, whether it is held ≥ 0 (else free).
    pub nonnegative: Vec<bool>,
    /// Right-hand sides (one per row).
    pub rhs: Vec<f64>,
}

impl ForceEqualities {
    /// Equalities on the forces alone, `forces · f = rhs`.
    pub fn on_forces(forces: DMatrix<f64>, rhs: Vec<f64>) -> Self {
        let rows = forces.nrows();
        Self {
            forces,
            unknowns: DMatrix::zeros(rows, 0),
            nonnegative: Vec::new(),
            rhs,
        }
    }
}

/// [`margin_forces`] with the forces also satisfying `equalities` (for some values of their
/// unknowns); `None` when no balanced forces meet them. With the forces, the unknowns' values
/// at the optimum.
pub fn margin_forces_constrained(
    contacts: &[Contact],
    mu: f64,
    scaling: &WrenchScaling,
    equalities: &ForceEqualities,
) -> Result<Option<(MarginForces, Vec<f64>)>> {
    check_friction(mu)?;
    let e = equalities;
    let rows = e.rhs.len();
    if e.forces.ncols() != 3 * contacts.len()
        || e.forces.nrows() != rows
        || e.unknowns.nrows() != rows
        || e.nonnegative.len() != e.unknowns.ncols()
    {
        return Err(invalid(format!(
            "constrained margin: {} contacts, force rows {}×{}, unknown rows {}×{}, {} signs, \
             {} right-hand sides",
            contacts.len(),
            e.forces.nrows(),
            e.forces.ncols(),
            e.unknowns.nrows(),
            e.unknowns.ncols(),
            e.nonnegative.len(),
            rows
        )));
    }
    if e.forces
        .iter()
        .chain(e.unknowns.iter())
        .chain(&e.rhs)
        .any(|v| !v.is_finite())
    {
        return Err(invalid(
            "constrained margin: a non-finite coefficient".to_string(),
        ));
    }
    let solution = margin::margin_forces_with_equalities(
        &ContactSet::new(contacts, scaling)?,
        mu,
        equalities,
    )?;
    Ok(solution.map(|(margin, f, unknowns)| (MarginForces::from_stacked((margin, f)), unknowns)))
}

/// The minimum friction coefficient μ* (dimensionless) for force closure: the infimum of the μ
/// at which [`evaluate_contacts`] reports `force_closure` (rank G = 6 and s*(μ) >
/// [`MARGIN_TOLERANCE`]; the verdict is monotone in μ, s* is not where negative), found by a
/// safeguarded search on that verdict to a relative 1e-7. The value returned is itself a μ at
/// which the set is closure. `None` when infinite (rank G < 6, no equilibrium, or no closure at
/// [`MAX_FRICTION_SEARCHED`]).
pub fn min_friction(contacts: &[Contact], scaling: &WrenchScaling) -> Result<Option<f64>> {
    let set = ContactSet::new(contacts, scaling)?;
    let (rank, _) = grasp_rank(&set.points, scaling);
    margin::min_friction_of(&set, rank)
}

/// Boyd & Wegbreit's force-closure verdict, independent of the margin programme: whether forces
/// inside the friction cones (μ) resist each of the 7 vertices of a regular wrench simplex.
pub fn simplex_force_closure(
    contacts: &[Contact],
    mu: f64,
    scaling: &WrenchScaling,
) -> Result<bool> {
    check_friction(mu)?;
    margin::simplex_verdict(&ContactSet::new(contacts, scaling)?, mu)
}

/// Ferrari–Canny ε and hull volume with `edges`-edge cones in the deterministic frames of
/// [`friction_cone_frame`].
pub fn ferrari_canny(
    contacts: &[Contact],
    mu: f64,
    edges: usize,
    scaling: &WrenchScaling,
) -> Result<FerrariCanny> {
    let set = ContactSet::new(contacts, scaling)?;
    ferrari_canny_of(&set, &set.frames, mu, edges)
}

/// Ferrari–Canny ε and hull volume with the polyhedral cones laid in caller-given tangent frames
/// (`frames[i] = (t1, t2)`, unit, orthogonal to contact i's normal). Rotating contacts and
/// frames together leaves ε and the volume unchanged; with the default frames they change by
/// at most the polyhedral approximation's error (cones turn about their normals).
pub fn ferrari_canny_in_frames(
    contacts: &[Contact],
    frames: &[(Vector3<f64>, Vector3<f64>)],
    mu: f64,
    edges: usize,
    scaling: &WrenchScaling,
) -> Result<FerrariCanny> {
    let set = ContactSet::new(contacts, scaling)?;
    if frames.len() != set.len() {
        return Err(invalid(format!(
            "{} cone frames for {} contacts",
            frames.len(),
            set.len()
        )));
    }
    for (i, ((t1, t2), n)) in frames.iter().zip(&set.normals).enumerate() {
        let orthonormal = (t1.norm() - 1.0).abs() < 1e-9
            && (t2.norm() - 1.0).abs() < 1e-9
            && t1.dot(t2).abs() < 1e-9
            && t1.dot(n).abs() < 1e-9
            && t2.dot(n).abs() < 1e-9;
        if !orthonormal {
            return Err(invalid(format!(
                "contact {i}: cone frame is not two orthonormal tangents of the normal"
            )));
        }
    }
    ferrari_canny_of(&set, frames, mu, edges)
}

fn ferrari_canny_of(
    set: &ContactSet,
    frames: &[(Vector3<f64>, Vector3<f64>)],
    mu: f64,
    edges: usize,
) -> Result<FerrariCanny> {
    check_friction(mu)?;
    check_edges(edges)?;
    q1::wrench_hull_metrics(&q1::cone_edge_wrenches(set, frames, mu, edges))
}

/// Every metric of `contacts` at `params`: force closure, s*, μ*, Q1, hull volume, the estimate
/// and the rank. Errors (kind `InvalidArgument`, naming the contact) on no contacts, zero or
/// non-finite normals, non-finite points, μ < 0 or non-finite, edges outside
/// 3..=[`MAX_CONE_EDGES`], L outside [`CHARACTERISTIC_LENGTH_RANGE_M`], a contact farther
/// than [`MAX_LEVER_ARM_LENGTHS`] from the torque origin; degenerate but valid sets
/// (coincident contacts, too few contacts) give `force_closure: false`.
pub fn evaluate_contacts(contacts: &[Contact], params: &QualityParams) -> Result<QualityReport> {
    check_friction(params.mu)?;
    check_edges(params.edges)?;
    let set = ContactSet::new(contacts, &params.scaling)?;
    check_lever_arms(&set)?;
    evaluate_set(&set, params)
}

/// Farthest a contact of a scored set may lie from the torque origin, in characteristic
/// lengths. A contact 10³ L away touches no object of size L, and lever arms past it (a point
/// at 10³⁰⁰ m) overflow the wrench hull's arithmetic into a precision failure.
pub const MAX_LEVER_ARM_LENGTHS: f64 = 1e3;

/// Refuses a set with a contact farther than [`MAX_LEVER_ARM_LENGTHS`] from the torque origin,
/// naming it.
fn check_lever_arms(set: &ContactSet) -> Result<()> {
    for (i, point) in set.points.iter().enumerate() {
        // Scaled by its largest coordinate first: |(10³⁰⁰, 0, 0)|² overflows.
        let arm = set.scaling.scaled_arm(point);
        let largest = arm.amax();
        let arm = if largest > 0.0 {
            largest * (arm / largest).norm()
        } else {
            0.0
        };
        if arm.is_nan() || arm > MAX_LEVER_ARM_LENGTHS {
            return Err(invalid(format!(
                "contact {i}: point {:?} is {arm:e} characteristic lengths ({:?} m) from the \
                 torque origin; at most {MAX_LEVER_ARM_LENGTHS:e}",
                point.coords.as_slice(),
                set.scaling.characteristic_length
            )));
        }
    }
    Ok(())
}

pub(crate) fn evaluate_set(set: &ContactSet, params: &QualityParams) -> Result<QualityReport> {
    let (rank, _) = grasp_rank(&set.points, &set.scaling);
    let margin = margin::margin_of(set, params.mu)?;
    let min_friction = margin::min_friction_of(set, rank)?;
    let q1 = ferrari_canny_of(set, &set.frames, params.mu, params.edges)?;
    let terms = fc_estimate(
        &set.points,
        &set.normals,
        None,
        &set.scaling,
        &params.estimate,
        None,
    )?;
    Ok(QualityReport {
        force_closure: rank == 6 && margin > MARGIN_TOLERANCE,
        margin,
        min_friction,
        epsilon_q1: q1.epsilon,
        hull_volume: q1.hull_volume,
        fc_estimate: terms.total,
        fc_estimate_terms: terms,
        rank,
    })
}

/// Serialises −∞ as `null` and reads `null` back as −∞ (JSON has no infinities).
mod null_is_negative_infinity {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(value: &f64, serializer: S) -> Result<S::Ok, S::Error> {
        if value.is_finite() {
            serializer.serialize_f64(*value)
        } else {
            serializer.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(deserializer)?.unwrap_or(f64::NEG_INFINITY))
    }
}
