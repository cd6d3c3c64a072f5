//! The grasp energy E(H, c) and its analytic gradient with respect to the configuration H
//! (root translation, root rotation vector, free joints) through the hand's point Jacobians.
//!
//! E = w_fc FC + w_dis Σᵢ |d(xᵢ)| + w_pen E_pen + w_spen E_spen + w_joints E_joints + w_prior E_prior
//! - FC: the quality module's force-closure estimate over the contact points xᵢ with normals
//!   into the object at their projections; the normals' Jacobians (from the object's closest
//!   feature) enter the gradient, so it is exact, not a frozen-normal approximation.
//! - Σ|d(xᵢ)|: contact distance (m) to the object surface.
//! - E_pen (m): Σ over object surface samples of their depth inside the hand (union of link
//!   shapes), plus Σ over hand penetration keypoints of their depth inside the object. Pruned:
//!   each link only looks at the object samples in the grid cells its world bounding capsule
//!   covers (a uniform grid over the samples, cells about one sample apart, scanned row by
//!   row over the capsule's extent; a link that is one capsule is its own bound), and keeps
//!   the list of samples within its capsule plus half a sample spacing until its capsule axis
//!   moves that far, so most sampler steps test a short list, not grid rows (the same samples
//!   in the same order: results are bit-identical), and a keypoint is queried against the mesh only when the
//!   tangent plane of its nearest sample (a per-cell candidate list) does not put it clearly
//!   outside, or, far from every sample, when the centre of its link's bounding sphere lies
//!   inside the object.
//! - E_spen (m): Σ over self-collision pairs with overlapping bounding spheres of each link's
//!   keypoint depths inside the other link.
//! - E_joints (rad or m): joint-limit violations plus tendon-slab distances ([`JointSpace::violation`]).
//! - E_prior (dimensionless): Σ over free bounded joints of ((q − mid)/range)², a weak pull to
//!   the middle of the joint range.

use nalgebra::{Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use super::config::HandConfig;
use super::geometry::{
    HandGeometry, NearestGrid, PointGrid, Segment, SegmentNeighbourhood,
    object_distance_with_normal_jacobian,
};
use crate::error::{ErrorKind, HoldfastError, Result};
use crate::hand::{HandModel, JointSpace, KinematicState};
use crate::mesh::ObjectModel;
use crate::quality::{
    Contact, FcEstimateParams, FcVariant, WrenchScaling, fc_estimate, force_closure_margin_gradient,
};

/// Weights of the energy terms (dimensionless multipliers; each term's unit is in
/// [`EnergyTerms`]). Defaults: DexGraspNet's 1 / 100 / 100 / 10 / 1 with penetration
/// raised to 300 (with 100, fingers sank > 2 mm into the mug fixture) and a weak prior.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnergyWeights {
    /// Force-closure estimate.
    pub force_closure: f64,
    /// Contact distance Σ|d| (per m).
    pub distance: f64,
    /// Penetration (per m).
    pub penetration: f64,
    /// Self-penetration (per m).
    pub self_penetration: f64,
    /// Joint-limit and tendon violation (per rad).
    pub joints: f64,
    /// Pose prior.
    pub prior: f64,
}

impl Default for EnergyWeights {
    fn default() -> Self {
        Self {
            force_closure: 1.0,
            distance: 100.0,
            penetration: 300.0,
            self_penetration: 10.0,
            joints: 1.0,
            prior: 0.01,
        }
    }
}

/// Settings of the energy model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnergyParams {
    /// Term weights.
    pub weights: EnergyWeights,
    /// Object surface samples (farthest-point) tested against the hand (DexGraspNet: 2000).
    pub object_samples: usize,
    /// Which force-closure estimate to use.
    pub fc_variant: FcVariant,
}

impl Default for EnergyParams {
    fn default() -> Self {
        Self {
            weights: EnergyWeights::default(),
            object_samples: 2000,
            fc_variant: FcVariant::HingeAndCancellation,
        }
    }
}

/// The value of every energy term (unweighted) and the weighted total.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct EnergyTerms {
    /// Force-closure estimate (dimensionless).
    pub force_closure: f64,
    /// Σ|d(xᵢ)| over contacts (m).
    pub distance: f64,
    /// Penetration depth sum (m).
    pub penetration: f64,
    /// Self-penetration depth sum (m).
    pub self_penetration: f64,
    /// Joint-limit and tendon violation (rad or m).
    pub joints: f64,
    /// Pose prior (dimensionless).
    pub prior: f64,
    /// Weighted sum (dimensionless).
    pub total: f64,
}

impl EnergyTerms {
    /// `(name, value)` of every term and `total`, as the grasp record's energy map names them.
    pub fn named(&self) -> [(&'static str, f64); 7] {
        [
            ("force_closure", self.force_closure),
            ("distance", self.distance),
            ("penetration", self.penetration),
            ("self_penetration", self.self_penetration),
            ("joints", self.joints),
            ("prior", self.prior),
            ("total", self.total),
        ]
    }
}

/// The exact-margin term of the sampler's margin refinement ([`EnergyModel::margin_shortfall`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarginTerm {
    /// Coulomb friction coefficient μ of the margin programme (dimensionless).
    pub friction: f64,
    /// Margin s* (N/N) at and above which the penalty is zero.
    pub target: f64,
    /// Penalty per unit of shortfall (dimensionless, as the energy's weights).
    pub weight: f64,
}

/// s* below which [`EnergyModel::margin_shortfall`] is flat (N/N).
const MARGIN_SHORTFALL_FLOOR: f64 = -1.0;

/// Everything the energy needs about one hand and one object, precomputed once per job and
/// shared (read-only) by all chains.
pub struct EnergyModel<'a> {
    /// The hand.
    pub hand: &'a HandModel,
    /// The object.
    pub object: &'a ObjectModel,
    /// Term weights (public so tests and callers can switch terms on and off).
    pub weights: EnergyWeights,
    /// How the joints move.
    pub space: JointSpace,
    pub(crate) geometry: HandGeometry,
    /// Object surface samples (object frame, m).
    pub(crate) samples: Vec<Point3<f64>>,
    /// Outward unit normals of the samples.
    sample_normals: Vec<Vector3<f64>>,
    /// Self-collision pairs that do not already overlap in the canonical pose (pairs that
    /// do, e.g. a thumb base sunk into the palm, are the hand's design, not a collision).
    pub(crate) self_pairs: Vec<(usize, usize)>,
    grid: PointGrid,
    /// Nearest sample within two sample spacings, by cell.
    nearest: NearestGrid,
    /// Typical distance between neighbouring samples (m).
    sample_spacing: f64,
    /// Penetration keypoints per link (link frame, m).
    pub(crate) keypoints: Vec<Vec<Point3<f64>>>,
    scaling: WrenchScaling,
    fc_params: FcEstimateParams,
    prior_mid: Vec<f64>,
    prior_inv_range: Vec<f64>,
    /// Distinguishes this model from every other one of the process (scratch buffers keep
    /// sample lists that belong to one model).
    id: u64,
}

/// The last [`EnergyModel`] id handed out (0: none).
static LAST_MODEL_ID: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// How far (in sample spacings) a link's bounding capsule axis may move before its list of
/// nearby object samples is gathered again.
const NEIGHBOURHOOD_MARGIN: f64 = 0.5;

/// The energy terms that depend on the configuration only, not on the contacts
/// (penetration, self-penetration, joints, prior; unweighted, units as in [`EnergyTerms`]),
/// with their weighted gradient before couplings are chained into leaders.
#[derive(Debug, Clone, Default)]
pub struct ConfigurationTerms {
    penetration: f64,
    self_penetration: f64,
    joints: f64,
    prior: f64,
    grad: Vec<f64>,
    has_grad: bool,
}

/// Per-thread buffers of the energy evaluation (no allocation after the first call).
#[derive(Debug, Clone, Default)]
pub struct EnergyScratch {
    /// Kinematic state of the last evaluation.
    pub state: KinematicState,
    grad: Vec<f64>,
    points: Vec<Point3<f64>>,
    normals: Vec<Vector3<f64>>,
    normal_jacobians: Vec<Matrix3<f64>>,
    point_gradients: Vec<Vector3<f64>>,
    /// Deepest link per object sample: (depth, link, outward gradient in world), valid where
    /// `stamp == generation`.
    deepest: Vec<(f64, usize, Vector3<f64>)>,
    stamp: Vec<u32>,
    touched: Vec<usize>,
    generation: u32,
    sphere_world: Vec<Point3<f64>>,
    /// The contact-independent terms of the last [`EnergyModel::evaluate`].
    configuration: ConfigurationTerms,
    /// Per link, the object samples near its bounding capsule's axis, and the
    /// [`EnergyModel::id`] they belong to.
    sample_neighbourhoods: Vec<SegmentNeighbourhood>,
    neighbourhoods_model: u64,
}

impl EnergyScratch {
    /// The contact-independent terms of the last [`EnergyModel::evaluate`] with this scratch.
    pub fn configuration_terms(&self) -> &ConfigurationTerms {
        &self.configuration
    }
}

impl<'a> EnergyModel<'a> {
    /// Precomputes samples, grid, bounding spheres and keypoints. Errors if the hand has no
    /// collision geometry or `object_samples` is 0 or above [`super::MAX_OBJECT_SAMPLES`].
    pub fn new(
        hand: &'a HandModel,
        object: &'a ObjectModel,
        params: &EnergyParams,
    ) -> Result<Self> {
        if !(1..=super::MAX_OBJECT_SAMPLES).contains(&params.object_samples) {
            return Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!(
                    "object_samples must be 1 to {}, got {}",
                    super::MAX_OBJECT_SAMPLES,
                    params.object_samples
                ),
            ));
        }
        let geometry = HandGeometry::new(hand);
        if !(0..hand.links.len()).any(|l| geometry.has_shapes(l)) {
            return Err(HoldfastError::new(
                ErrorKind::InvalidHand,
                format!("hand '{}' has no collision geometry", hand.name),
            ));
        }
        let surface = object.sample_surface_farthest_point(params.object_samples, 0x000B_1EC7);
        let samples: Vec<Point3<f64>> = surface.iter().map(|s| s.point).collect();
        let sample_normals: Vec<Vector3<f64>> =
            surface.iter().map(|s| s.normal.into_inner()).collect();
        // Farthest-point samples cover the surface about uniformly: spacing ≈ 2·√(A/(πN))
        // doubled for safety.
        let sample_spacing = 4.0
            * (object.report().surface_area / (std::f64::consts::PI * samples.len() as f64)).sqrt();
        // Cells one `sample_spacing` wide (about two neighbouring-sample distances): samples
        // fill a 2-D sheet of the 3-D grid, so a scan pays per row of cells about as much as
        // per sample; half this edge cost Allegro 334k instructions per evaluation, this edge
        // 258k, 1.5× it 262k (fixed benchmark configuration).
        let grid = PointGrid::new(&samples, sample_spacing);
        let nearest = NearestGrid::new(&samples, &grid, 0.5 * sample_spacing, 2.0 * sample_spacing);
        let mut keypoints = vec![Vec::new(); hand.links.len()];
        for k in &hand.penetration_keypoints {
            keypoints[k.link].push(k.point);
        }
        let space = JointSpace::new(hand);
        let (prior_mid, prior_inv_range) = space
            .limits
            .iter()
            .zip(&space.free)
            .map(|([lo, hi], free)| {
                if *free && lo.is_finite() && hi.is_finite() && hi > lo {
                    (0.5 * (lo + hi), 1.0 / (hi - lo))
                } else {
                    (0.0, 0.0)
                }
            })
            .unzip();
        let self_pairs = {
            let mut poses = Vec::new();
            hand.forward_kinematics(
                &nalgebra::Isometry3::identity(),
                &hand.canonical_pose(),
                &mut poses,
            )?;
            hand.self_collision_pairs
                .iter()
                .copied()
                .filter(|&(a, b)| {
                    pair_depth(&geometry, &keypoints, &poses, a, b, |_, _, _, _, _| {}) <= 0.0
                })
                .collect()
        };
        Ok(Self {
            hand,
            object,
            weights: params.weights,
            space,
            geometry,
            samples,
            sample_normals,
            self_pairs,
            grid,
            nearest,
            sample_spacing,
            keypoints,
            scaling: WrenchScaling {
                torque_origin: object.center_of_mass(),
                characteristic_length: object.characteristic_length(),
            },
            fc_params: FcEstimateParams {
                variant: params.fc_variant,
                ..FcEstimateParams::default()
            },
            prior_mid,
            prior_inv_range,
            id: LAST_MODEL_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
        })
    }

    /// Number of gradient coordinates: 3 translation + 3 rotation + dof.
    pub fn coordinates(&self) -> usize {
        6 + self.hand.dof()
    }

    /// The energy of `config` with contacts at candidate indices `contacts`; when `grad` is
    /// given (length [`EnergyModel::coordinates`]) it receives ∂E/∂H over translation (1/m),
    /// world rotation vector (1/rad) and joints (zero for coupling followers, whose influence
    /// is chained into their leaders). `config.q` must satisfy the couplings. Afterwards
    /// [`EnergyScratch::configuration_terms`] holds the terms that do not depend on the
    /// contacts, for [`EnergyModel::evaluate_contacts_of`].
    pub fn evaluate(
        &self,
        config: &HandConfig,
        contacts: &[usize],
        scratch: &mut EnergyScratch,
        grad: Option<&mut [f64]>,
    ) -> EnergyTerms {
        let want_grad = grad.is_some();
        self.hand
            .update_state(&config.root_pose(), &config.q, &mut scratch.state)
            .expect("configuration has the hand's dof");
        let n = self.coordinates();
        let mut part = std::mem::take(&mut scratch.configuration);
        part.grad.clear();
        part.grad.resize(n, 0.0);
        part.has_grad = want_grad;
        part.penetration = self.penetration(scratch, want_grad.then_some(&mut part.grad));
        part.self_penetration = self.self_penetration(scratch, want_grad.then_some(&mut part.grad));
        let w = self.weights;
        let q = &config.q;
        part.joints = self
            .space
            .violation(q, want_grad.then_some((&mut part.grad[..], 6, w.joints)));
        part.prior = 0.0;
        for (k, &v) in q.iter().enumerate() {
            let u = (v - self.prior_mid[k]) * self.prior_inv_range[k];
            part.prior += u * u;
            part.grad[6 + k] += w.prior * 2.0 * u * self.prior_inv_range[k];
        }
        let terms = self.with_contact_terms(config, contacts, &part, scratch, grad);
        scratch.configuration = part;
        terms
    }

    /// The energy of `config` with contacts `contacts` given the terms of `config` that do not
    /// depend on the contacts (from [`EnergyScratch::configuration_terms`] after an
    /// [`EnergyModel::evaluate`] of the same `config`): only force closure and contact
    /// distance are computed, and the result is bit-identical to a full evaluation. A contact
    /// switch of the sampler costs this much, a small part of a full evaluation. `grad` needs
    /// `part` evaluated with a gradient.
    pub fn evaluate_contacts_of(
        &self,
        config: &HandConfig,
        contacts: &[usize],
        part: &ConfigurationTerms,
        scratch: &mut EnergyScratch,
        grad: Option<&mut [f64]>,
    ) -> EnergyTerms {
        assert!(
            grad.is_none() || part.has_grad,
            "configuration terms were evaluated without a gradient"
        );
        self.hand
            .update_state(&config.root_pose(), &config.q, &mut scratch.state)
            .expect("configuration has the hand's dof");
        self.with_contact_terms(config, contacts, part, scratch, grad)
    }

    /// Contact terms at the state in `scratch`, combined with `part` (see
    /// [`EnergyModel::evaluate`]).
    fn with_contact_terms(
        &self,
        config: &HandConfig,
        contacts: &[usize],
        part: &ConfigurationTerms,
        scratch: &mut EnergyScratch,
        grad: Option<&mut [f64]>,
    ) -> EnergyTerms {
        let w = self.weights;
        let want_grad = grad.is_some();
        scratch.grad.clear();
        scratch.grad.resize(self.coordinates(), 0.0);
        let mut terms = EnergyTerms {
            penetration: part.penetration,
            self_penetration: part.self_penetration,
            joints: part.joints,
            prior: part.prior,
            ..EnergyTerms::default()
        };
        self.contact_terms(contacts, scratch, want_grad, &mut terms);
        terms.total = w.force_closure * terms.force_closure
            + w.distance * terms.distance
            + w.penetration * terms.penetration
            + w.self_penetration * terms.self_penetration
            + w.joints * terms.joints
            + w.prior * terms.prior;
        if let Some(grad) = grad {
            for (g, p) in scratch.grad.iter_mut().zip(&part.grad) {
                *g += p;
            }
            self.space.chain_gradient(&config.q, &mut scratch.grad, 6);
            grad.copy_from_slice(&scratch.grad);
        }
        terms
    }

    /// Force closure and contact distance, with their gradients added to `scratch.grad`.
    fn contact_terms(
        &self,
        contacts: &[usize],
        scratch: &mut EnergyScratch,
        want_grad: bool,
        terms: &mut EnergyTerms,
    ) {
        let hand = self.hand;
        let w = self.weights;
        scratch.points.clear();
        scratch.normals.clear();
        scratch.normal_jacobians.clear();
        for &c in contacts {
            let cand = &hand.contact_candidates[c];
            let x = scratch.state.link_poses[cand.link] * cand.point;
            let (d, normal, jacobian) = object_distance_with_normal_jacobian(self.object, &x);
            terms.distance += d.abs();
            if want_grad {
                let force = normal * (w.distance * d.signum());
                hand.add_jacobian_transpose(
                    &scratch.state,
                    cand.link,
                    &x,
                    &force,
                    &mut scratch.grad,
                );
            }
            scratch.points.push(x);
            // The estimate wants normals along the contact force: into the object.
            scratch.normals.push(-normal);
            scratch.normal_jacobians.push(-jacobian);
        }
        if contacts.is_empty() {
            return;
        }
        scratch.point_gradients.clear();
        scratch
            .point_gradients
            .resize(contacts.len(), Vector3::zeros());
        let fc = fc_estimate(
            &scratch.points,
            &scratch.normals,
            Some(&scratch.normal_jacobians),
            &self.scaling,
            &self.fc_params,
            want_grad.then_some(&mut scratch.point_gradients[..]),
        )
        .expect("contact buffers have matching lengths and L > 0");
        terms.force_closure = fc.total;
        if want_grad {
            for (i, &c) in contacts.iter().enumerate() {
                let link = hand.contact_candidates[c].link;
                let force = scratch.point_gradients[i] * w.force_closure;
                hand.add_jacobian_transpose(
                    &scratch.state,
                    link,
                    &scratch.points[i],
                    &force,
                    &mut scratch.grad,
                );
            }
        }
    }

    /// The exact force-closure margin s* (N/N) of the contacts of the last evaluation with
    /// `scratch` (which must be of `config` with these `contacts`), at `term.friction`, and
    /// the shortfall penalty `term.weight · max(0, term.target − max(s*, −1))`; when `grad`
    /// is given, the penalty's gradient over H is added to it (dual gradient of s* through
    /// the contact points, their normals' Jacobians and the hand's point Jacobians; couplings
    /// chained as in [`EnergyModel::evaluate`]). Below s* = −1 (and at −∞, no equilibrium) the
    /// penalty is flat: the estimate's gradient has to bring the contacts round first.
    pub fn margin_shortfall(
        &self,
        config: &HandConfig,
        contacts: &[usize],
        term: &MarginTerm,
        scratch: &mut EnergyScratch,
        grad: Option<&mut [f64]>,
    ) -> (f64, f64) {
        let on_object: Vec<Contact> = scratch
            .points
            .iter()
            .zip(&scratch.normals)
            .map(|(point, normal)| Contact {
                point: *point,
                normal: *normal,
            })
            .collect();
        scratch.point_gradients.clear();
        scratch
            .point_gradients
            .resize(on_object.len(), Vector3::zeros());
        let margin = force_closure_margin_gradient(
            &on_object,
            Some(&scratch.normal_jacobians),
            term.friction,
            &self.scaling,
            &mut scratch.point_gradients,
        )
        .unwrap_or(f64::NEG_INFINITY);
        let floored = margin.max(MARGIN_SHORTFALL_FLOOR);
        let penalty = term.weight * (term.target - floored).max(0.0);
        if let Some(grad) = grad
            && penalty > 0.0
            && margin > MARGIN_SHORTFALL_FLOOR
        {
            scratch.grad.clear();
            scratch.grad.resize(self.coordinates(), 0.0);
            for (i, &c) in contacts.iter().enumerate() {
                let link = self.hand.contact_candidates[c].link;
                let force = scratch.point_gradients[i] * -term.weight;
                self.hand.add_jacobian_transpose(
                    &scratch.state,
                    link,
                    &scratch.points[i],
                    &force,
                    &mut scratch.grad,
                );
            }
            self.space.chain_gradient(&config.q, &mut scratch.grad, 6);
            for (g, extra) in grad.iter_mut().zip(&scratch.grad) {
                *g += extra;
            }
        }
        (margin, penalty)
    }

    /// Object samples inside the hand and hand keypoints inside the object (m).
    fn penetration(&self, scratch: &mut EnergyScratch, mut grad: Option<&mut Vec<f64>>) -> f64 {
        let hand = self.hand;
        let weight = self.weights.penetration;
        let links = hand.links.len();
        scratch
            .deepest
            .resize(self.samples.len(), (0.0, 0, Vector3::zeros()));
        scratch.stamp.resize(self.samples.len(), 0);
        scratch.generation = scratch.generation.wrapping_add(1);
        if scratch.generation == 0 {
            scratch.stamp.fill(0);
            scratch.generation = 1;
        }
        let generation = scratch.generation;
        scratch.touched.clear();
        scratch.sphere_world.clear();
        if scratch.neighbourhoods_model != self.id {
            scratch.neighbourhoods_model = self.id;
            scratch.sample_neighbourhoods.clear();
        }
        scratch
            .sample_neighbourhoods
            .resize_with(links, SegmentNeighbourhood::default);
        // Half a sample spacing: a sampler step moves a link by well under that late in a
        // chain, and the lists stay short.
        let margin = NEIGHBOURHOOD_MARGIN * self.sample_spacing;
        for link in 0..links {
            let pose = &scratch.state.link_poses[link];
            let center = pose * self.geometry.sphere_center[link];
            scratch.sphere_world.push(center);
            if !self.geometry.has_shapes(link) {
                continue;
            }
            let ([a, b], radius) = self.geometry.capsule[link];
            let (a, b) = (pose * a, pose * b);
            let inverse = pose.inverse();
            // A sample can be inside only within the link's capsule and its box. A capsule
            // link is tested against its capsule; for others the capsule is loose around the
            // box (and, near a touching link, around much of the surface), so the box is
            // tested, first by a filter cheaper than the transform.
            let capsule = Segment::new(a, b);
            let radius2 = radius * radius;
            let box_filter =
                (!self.geometry.is_capsule[link]).then(|| self.geometry.box_filter(link, pose));
            let EnergyScratch {
                deepest,
                stamp,
                touched,
                sample_neighbourhoods,
                ..
            } = scratch;
            let near = &mut sample_neighbourhoods[link];
            self.grid
                .for_each_kept_near_segment(near, &a, &b, radius, margin, |i, s| {
                    let may_be_inside = match &box_filter {
                        Some(filter) => filter.may_contain(s),
                        None => capsule.distance_squared(s) <= radius2,
                    };
                    if !may_be_inside {
                        return;
                    }
                    let local = inverse * s;
                    if !self.geometry.in_box(link, &local) {
                        return;
                    }
                    let Some((sd, g)) = self.geometry.signed_distance_gradient(link, &local) else {
                        return;
                    };
                    if sd >= 0.0 {
                        return;
                    }
                    let depth = -sd;
                    if stamp[i] != generation {
                        stamp[i] = generation;
                        touched.push(i);
                        deepest[i] = (depth, link, pose.rotation * g);
                    } else if depth > deepest[i].0 {
                        deepest[i] = (depth, link, pose.rotation * g);
                    }
                });
        }
        let mut total = 0.0;
        for &i in &scratch.touched {
            let (depth, link, g) = scratch.deepest[i];
            total += depth;
            if let Some(grad) = grad.as_deref_mut() {
                // The sample is fixed; the link moving by Jv moves it by −Jv in link terms:
                // ∂depth/∂H = Jᵀ ∇sd (world).
                hand.add_jacobian_transpose(
                    &scratch.state,
                    link,
                    &self.samples[i],
                    &(g * weight),
                    grad,
                );
            }
        }
        // Hand keypoints inside the object. A keypoint within two sample spacings of the
        // surface is queried unless the nearest sample's tangent plane puts it clearly
        // outside; one farther away is inside only if its link lies inside, which one query
        // of the link's sphere centre decides (only for links whose sphere is in the box).
        let bbox = self.object.bounding_box();
        for link in 0..links {
            if self.keypoints[link].is_empty() {
                continue;
            }
            let c = scratch.sphere_world[link];
            let mut link_inside = None;
            let mut centre_inside = || {
                *link_inside.get_or_insert_with(|| {
                    (0..3).all(|a| c[a] >= bbox.min[a] && c[a] <= bbox.max[a])
                        && self.object.signed_distance(&c) < 0.0
                })
            };
            let pose = scratch.state.link_poses[link];
            for k in &self.keypoints[link] {
                let x = pose * k;
                let query = match self.maybe_inside(&x) {
                    Some(false) => continue,
                    Some(true) => true,
                    None => centre_inside(),
                };
                if !query {
                    continue;
                }
                let query = self.object.query(&x);
                if query.signed_distance < 0.0 {
                    total -= query.signed_distance;
                    if let Some(grad) = grad.as_deref_mut() {
                        let force = -query.normal.into_inner() * weight;
                        hand.add_jacobian_transpose(&scratch.state, link, &x, &force, grad);
                    }
                }
            }
        }
        total
    }

    /// Keypoints of each link of a self-collision pair inside the other link (m).
    fn self_penetration(&self, scratch: &EnergyScratch, mut grad: Option<&mut Vec<f64>>) -> f64 {
        let hand = self.hand;
        let weight = self.weights.self_penetration;
        let mut total = 0.0;
        let EnergyScratch {
            state,
            sphere_world,
            ..
        } = scratch;
        for &(a, b) in &self.self_pairs {
            let reach = self.geometry.sphere_radius[a] + self.geometry.sphere_radius[b];
            if (sphere_world[a] - sphere_world[b]).norm_squared() > reach * reach {
                continue;
            }
            total += pair_depth(
                &self.geometry,
                &self.keypoints,
                &state.link_poses,
                a,
                b,
                |from, into, x, g, _| {
                    if let Some(grad) = grad.as_deref_mut() {
                        // depth = −sd(x relative to `into`): x moves with `from`, the
                        // surface with `into`.
                        let g = g * weight;
                        hand.add_jacobian_transpose(state, from, x, &(-g), grad);
                        hand.add_jacobian_transpose(state, into, x, &g, grad);
                    }
                },
            );
        }
        total
    }

    /// Whether world point `x` may be inside the object, judged cheaply from the nearest
    /// object sample's tangent plane: points more than a quarter sample spacing above it are
    /// outside (exact for convex regions, and for concave ones with radii of curvature above
    /// about two sample spacings). Points with no sample within two spacings count as
    /// possibly inside only if their link was found deep (the caller decides).
    pub(crate) fn maybe_inside(&self, x: &Point3<f64>) -> Option<bool> {
        self.nearest_sample_plane(x)
            .map(|(height, _)| height < 0.25 * self.sample_spacing)
    }

    /// The height (m) of world point `x` above the tangent plane of its nearest object sample
    /// and that sample's outward normal, if a sample lies within two sample spacings (a cheap
    /// signed-distance estimate near the surface: grid lookups only, no mesh query).
    pub(crate) fn nearest_sample_plane(&self, x: &Point3<f64>) -> Option<(f64, Vector3<f64>)> {
        let (i, _) = self.nearest.nearest(&self.samples, x)?;
        let n = self.sample_normals[i];
        Some(((x - self.samples[i]).dot(&n), n))
    }

    /// The wrench (dimensionless, torque over the object's characteristic length) of a unit
    /// force along `normal` at world point `x` (m): a contact's column of G n.
    pub(crate) fn unit_wrench(
        &self,
        x: &Point3<f64>,
        normal: &Vector3<f64>,
    ) -> nalgebra::Vector6<f64> {
        self.scaling.wrench(x, normal)
    }

    /// Object surface samples used by the penetration term (object frame, m).
    pub fn object_samples(&self) -> &[Point3<f64>] {
        &self.samples
    }
}

/// Σ depth of `a`'s keypoints inside `b` and of `b`'s inside `a` (m) for link poses `poses`;
/// `on_hit(from, into, x_world, outward gradient of into's distance at x (world), depth (m))`
/// is called for every penetrating keypoint.
pub(crate) fn pair_depth(
    geometry: &HandGeometry,
    keypoints: &[Vec<Point3<f64>>],
    poses: &[nalgebra::Isometry3<f64>],
    a: usize,
    b: usize,
    mut on_hit: impl FnMut(usize, usize, &Point3<f64>, Vector3<f64>, f64),
) -> f64 {
    let mut total = 0.0;
    for (from, into) in [(a, b), (b, a)] {
        if !geometry.has_shapes(into) {
            continue;
        }
        let from_to_into = poses[into].inverse() * poses[from];
        for k in &keypoints[from] {
            let local = from_to_into * k;
            // Outside the link's bounding box means outside every shape: no depth.
            if !geometry.in_box(into, &local) {
                continue;
            }
            if let Some((sd, g)) = geometry.signed_distance_gradient(into, &local)
                && sd < 0.0
            {
                total -= sd;
                on_hit(
                    from,
                    into,
                    &(poses[from] * k),
                    poses[into].rotation * g,
                    -sd,
                );
            }
        }
    }
    total
}
