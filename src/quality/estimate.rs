//! The differentiable force-closure estimate of Liu et al. (RA-L 2021) and its DexGraspNet
//! variant, with the analytic gradient with respect to the contact points.
//!
//! `FC = Σⱼ relu(ε − λⱼ(G Gᵀ))² + ‖G n‖²`: the eigenvalue hinge penalises contact sets that are
//! not spread enough to span all six wrench directions (it depends on the points only); the
//! normal-cancellation term `‖G n‖² = |Σ nᵢ|² + |Σ (pᵢ − c) × nᵢ / L|²` measures how far equal
//! unit normal forces are from balancing in force and torque. The estimate assumes zero friction
//! and equal contact force magnitudes; it is a smooth objective for optimisers, not a verdict
//! (use [`super::force_closure_margin`] for that).

use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};
use serde::{Deserialize, Serialize};

use super::grasp_matrix::{WrenchScaling, grasp_gram_matrix};
use crate::error::{ErrorKind, HoldfastError, Result};

/// The seed's hinge threshold ε on the eigenvalues of G Gᵀ (dimensionless).
pub const DEFAULT_EIGEN_THRESHOLD: f64 = 0.01;

/// Which terms the estimate sums.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FcVariant {
    /// Liu et al.: eigenvalue hinge plus normal cancellation.
    #[default]
    HingeAndCancellation,
    /// DexGraspNet: normal cancellation ‖G n‖² alone.
    CancellationOnly,
}

/// Settings of the estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FcEstimateParams {
    /// Which terms to sum.
    pub variant: FcVariant,
    /// Hinge threshold ε on the eigenvalues of G Gᵀ (dimensionless, G built with torques / L).
    pub eigen_threshold: f64,
}

impl Default for FcEstimateParams {
    fn default() -> Self {
        Self {
            variant: FcVariant::default(),
            eigen_threshold: DEFAULT_EIGEN_THRESHOLD,
        }
    }
}

/// The estimate's value split into its terms (all dimensionless).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FcEstimateTerms {
    /// `Σⱼ relu(ε − λⱼ(G Gᵀ))²`; 0 for [`FcVariant::CancellationOnly`].
    pub eigen_hinge: f64,
    /// `‖G n‖²`.
    pub normal_cancellation: f64,
    /// The sum of the terms above.
    pub total: f64,
}

/// The force-closure estimate of contacts at `points` (m) with unit `normals` (along the
/// contact force, i.e. into the object), and optionally its gradient (1/m) with respect to each
/// point, written into `gradient` (same length as `points`).
///
/// Normals: by default they are treated as constants with respect to the points. A caller whose
/// object model can differentiate its normal field passes `normal_jacobians` (one 3×3 matrix
/// `∂nᵢ/∂pᵢ` (1/m) per contact, in the same direction convention as `normals`); the gradient then
/// includes the normal-cancellation term's dependence on the normals (the eigenvalue hinge does
/// not depend on normals). Normals are used as given: pass unit vectors.
///
/// The eigenvalue hinge's gradient uses dλⱼ = vⱼᵀ dM vⱼ for the unit eigenvectors vⱼ of
/// M = G Gᵀ, which is exact for this spectral function even at repeated eigenvalues. For
/// ε < n (always with the default ε = 0.01) only the three small eigenvalues can be under ε;
/// they come from a 3×3 secular problem instead of a 6×6 eigendecomposition, and when its
/// Schur complement is positive definite (a 3×3 Cholesky succeeds) the hinge and its gradient
/// are exactly zero with no eigensolve at all. For ε ≥ n the 6×6 eigendecomposition is used.
///
/// Allocation-free. Errors (kind `InvalidArgument`) if the slices' lengths disagree, there are
/// no contacts or the scaling is invalid ([`WrenchScaling::validate`]: L outside
/// [`super::CHARACTERISTIC_LENGTH_RANGE_M`], a non-finite origin); non-finite points or normals are not checked here (hot
/// path) and give non-finite results.
pub fn fc_estimate(
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
    normal_jacobians: Option<&[Matrix3<f64>]>,
    scaling: &WrenchScaling,
    params: &FcEstimateParams,
    mut gradient: Option<&mut [Vector3<f64>]>,
) -> Result<FcEstimateTerms> {
    check_lengths(points, normals, normal_jacobians, gradient.as_deref())?;
    scaling.validate()?;
    let inv_l = 1.0 / scaling.characteristic_length;

    // Normal cancellation: F = Σ nᵢ, T = Σ r̃ᵢ × nᵢ.
    let mut force = Vector3::zeros();
    let mut torque = Vector3::zeros();
    for (p, n) in points.iter().zip(normals) {
        force += n;
        torque += scaling.scaled_arm(p).cross(n);
    }
    let normal_cancellation = force.norm_squared() + torque.norm_squared();
    if let Some(grad) = gradient.as_deref_mut() {
        for (i, (p, n)) in points.iter().zip(normals).enumerate() {
            // d|T|² = 2 T·(dp × n)/L = 2 (n × T)·dp / L.
            let mut g = n.cross(&torque) * (2.0 * inv_l);
            if let Some(jacobians) = normal_jacobians {
                // dn = J dp enters dF = dn and dT = r̃ × dn.
                let r = scaling.scaled_arm(p);
                g += jacobians[i].transpose() * ((force + torque.cross(&r)) * 2.0);
            }
            grad[i] = g;
        }
    }

    let eigen_hinge = match params.variant {
        FcVariant::CancellationOnly => 0.0,
        FcVariant::HingeAndCancellation => {
            eigen_hinge(points, scaling, params.eigen_threshold, gradient)
        }
    };
    Ok(FcEstimateTerms {
        eigen_hinge,
        normal_cancellation,
        total: eigen_hinge + normal_cancellation,
    })
}

/// `Σⱼ relu(ε − λⱼ)²`, adding its gradient to `gradient` when given.
fn eigen_hinge(
    points: &[Point3<f64>],
    scaling: &WrenchScaling,
    threshold: f64,
    gradient: Option<&mut [Vector3<f64>]>,
) -> f64 {
    if threshold < points.len() as f64 {
        // Cauchy interlacing with the force block nI: the three largest eigenvalues are ≥ n,
        // so only the three small ones can lie under ε.
        return small_eigen_hinge(points, scaling, threshold, gradient);
    }
    let gram = grasp_gram_matrix(points, scaling);
    let eigen = SymmetricEigen::new(gram);
    let mut hinge = 0.0;
    let mut gradient = gradient;
    for (j, &lambda) in eigen.eigenvalues.iter().enumerate() {
        let gap = threshold - lambda;
        if gap <= 0.0 {
            continue;
        }
        hinge += gap * gap;
        if let Some(gradient) = gradient.as_deref_mut() {
            let v = eigen.eigenvectors.column(j);
            let force_part = Vector3::new(v[0], v[1], v[2]);
            let torque_part = Vector3::new(v[3], v[4], v[5]);
            add_hinge_gradient(points, scaling, gap, &force_part, &torque_part, gradient);
        }
    }
    hinge
}

/// Adds `∂(gap²)/∂pᵢ` for one eigenpair with unit eigenvector `v = (a, b)` of M = G Gᵀ.
fn add_hinge_gradient(
    points: &[Point3<f64>],
    scaling: &WrenchScaling,
    gap: f64,
    force_part: &Vector3<f64>,
    torque_part: &Vector3<f64>,
    gradient: &mut [Vector3<f64>],
) {
    let (a, b) = (force_part, torque_part);
    let ab = a.cross(b);
    let b2 = b.norm_squared();
    // vᵀMv = n|a|² + 2 Σ r̃ᵢ·(a × b) + Σ (|r̃ᵢ|²|b|² − (r̃ᵢ·b)²), so
    // ∂λ/∂pᵢ = 2 [(a × b) + |b|² r̃ᵢ − (r̃ᵢ·b) b] / L; d(gap²) = −2 gap dλ.
    let weight = -4.0 * gap / scaling.characteristic_length;
    for (g, p) in gradient.iter_mut().zip(points) {
        let r = scaling.scaled_arm(p);
        *g += (ab + r * b2 - b * r.dot(b)) * weight;
    }
}

/// The hinge over the three small eigenvalues of M = G Gᵀ = [[nI, Sᵀ], [S, T]] (S = [s]×,
/// s = Σ r̃ᵢ), valid when ε < n so the three large ones (≥ n) cannot contribute.
///
/// An eigenpair λ < n, v = (a, b) satisfies a = s × b / (n − λ) and the 3×3 secular problem
/// T_c b = λ B(λ) b, where T_c = Σ (|qᵢ|²I − qᵢqᵢᵀ) is the second moment of the arms about
/// their centroid (qᵢ = r̃ᵢ − s/n) and B(λ) = I + SSᵀ/(n(n − λ)) is positive definite with the
/// closed-form inverse square root W = ŝŝᵀ + (I − ŝŝᵀ)/√(1 + κ), κ = |s|²/(n(n − λ)). So the
/// j-th small eigenvalue is the fixed point λ = μⱼ(λ) of the j-th eigenvalue of the 3×3
/// C(λ) = W T_c W. μⱼ does not increase with λ (B grows with λ), so λ − μⱼ(λ) is increasing:
/// λⱼ < ε exactly when μⱼ(ε) < ε, which is when the Schur complement T_c − ε B(ε) is not
/// positive definite (one 3×3 Cholesky decides the common inactive case). A safeguarded
/// Newton iteration from ε then converges in one or two 3×3 eigensolves per active eigenvalue,
/// to the precision of the eigensolver. That replaces the 6×6 eigendecomposition, which cost
/// ten times the rest of the estimate.
fn small_eigen_hinge(
    points: &[Point3<f64>],
    scaling: &WrenchScaling,
    threshold: f64,
    gradient: Option<&mut [Vector3<f64>]>,
) -> f64 {
    let secular = SecularProblem::new(points, scaling);
    if is_positive_definite(&secular.schur_complement(threshold)) {
        return 0.0;
    }
    let at_threshold = secular.solve(threshold, None);
    let mut gradient = gradient;
    let mut hinge = 0.0;
    for j in 0..3 {
        // The solve at ε is coarse: its eigenvalues are within `error_bound` (Weyl).
        if at_threshold.values[j] >= threshold + at_threshold.error_bound {
            continue;
        }
        let (lambda, solution) = secular.fixed_point(j, threshold, &at_threshold);
        let gap = threshold - lambda;
        if gap <= 0.0 {
            continue;
        }
        hinge += gap * gap;
        if let Some(gradient) = gradient.as_deref_mut() {
            let (force_part, torque_part) = secular.eigenvector(&solution, j);
            add_hinge_gradient(points, scaling, gap, &force_part, &torque_part, gradient);
        }
    }
    hinge
}

/// Jacobi stops once the off-diagonal norm is below this fraction of the matrix norm. The
/// solve at ε only classifies and starts Newton, so it may be coarse. The solves that give the
/// hinge's eigenvalues leave an error of about the square of this: the hinge is a spectral
/// function, so residual off-diagonal δ changes it by O(δ²) even inside eigenvalue clusters.
const COARSE_OFF_DIAGONAL: f64 = 1e-6;
/// The accurate solves' off-diagonal tolerance (relative to the matrix norm).
const FINE_OFF_DIAGONAL: f64 = 1e-9;
/// Newton stops only once its last step in λ (dimensionless) is below this, so that the
/// eigenvector of the last solve is that of the converged λ to about 1e-7.
const EIGENVECTOR_STEP: f64 = 1e-6;

/// The 3×3 secular problem of [`small_eigen_hinge`], written in an orthonormal frame
/// R = [e₁ e₂ ŝ] whose third axis is ŝ: there W = diag(w, w, 1) and C(λ) = W T′ W with the
/// fixed T′ = Rᵀ T_c R, so each solve only rescales T′.
struct SecularProblem {
    /// n, the number of contacts.
    count: f64,
    /// |s| with s = Σ r̃ᵢ.
    arm_sum_norm: f64,
    /// R (columns e₁, e₂, ŝ; the identity when s = 0).
    frame: Matrix3<f64>,
    /// T′ = Rᵀ T_c R, the arms' second moment about their centroid in the frame.
    central_moment: Matrix3<f64>,
}

/// At one λ: the sorted eigenvalues μⱼ(λ) of C(λ) with their unit eigenvectors yⱼ in the
/// frame (the columns of `basis`), and the slopes dμⱼ/dλ = −μⱼ bⱼᵀ B′(λ) bⱼ of the generalized
/// eigenvectors bⱼ = W yⱼ (bᵀ B b = 1).
#[derive(Clone, Copy)]
struct SecularSolution {
    /// The λ solved at.
    at: f64,
    values: [f64; 3],
    /// A bound on the eigenvalues' error: the off-diagonal norm left by the Jacobi sweeps.
    error_bound: f64,
    basis: Matrix3<f64>,
    slopes: [f64; 3],
}

impl SecularProblem {
    fn new(points: &[Point3<f64>], scaling: &WrenchScaling) -> Self {
        let count = points.len() as f64;
        // One pass: sums of the arms relative to the first contact (a pivot, so that the
        // centring below cancels only at the scale of the contacts' spread, not of their
        // distance from the torque origin), then T_c = Σ J(uᵢ) − J(Σ uᵢ)/n with
        // J(u) = |u|²I − uuᵀ.
        let pivot = scaling.scaled_arm(&points[0]);
        let mut relative_sum = Vector3::zeros();
        let mut relative_moment = Matrix3::zeros();
        for p in &points[1..] {
            let u = scaling.scaled_arm(p) - pivot;
            relative_sum += u;
            relative_moment += Matrix3::identity() * u.norm_squared() - u * u.transpose();
        }
        let central_moment = relative_moment
            - (Matrix3::identity() * relative_sum.norm_squared()
                - relative_sum * relative_sum.transpose())
                / count;
        let arm_sum = pivot * count + relative_sum;
        let arm_sum_norm = arm_sum.norm();
        let frame = if arm_sum_norm > 0.0 {
            let direction = arm_sum / arm_sum_norm;
            let (e1, e2) = crate::math::tangent_basis(&direction);
            Matrix3::from_columns(&[e1, e2, direction])
        } else {
            Matrix3::identity()
        };
        Self {
            count,
            arm_sum_norm,
            frame,
            central_moment: frame.transpose() * central_moment * frame,
        }
    }

    /// κ(λ) = |s|² / (n (n − λ)).
    fn kappa(&self, lambda: f64) -> f64 {
        self.arm_sum_norm * self.arm_sum_norm / (self.count * (self.count - lambda))
    }

    /// K(λ) = T′ − λ B(λ) in the frame, with B(λ) = diag(1 + κ, 1 + κ, 1).
    fn schur_complement(&self, lambda: f64) -> Matrix3<f64> {
        let kappa = self.kappa(lambda);
        let mut k = self.central_moment;
        k[(0, 0)] -= lambda * (1.0 + kappa);
        k[(1, 1)] -= lambda * (1.0 + kappa);
        k[(2, 2)] -= lambda;
        k
    }

    /// W's first two diagonal entries, w = 1/√(1 + κ).
    fn whitening(&self, lambda: f64) -> f64 {
        1.0 / (1.0 + self.kappa(lambda)).sqrt()
    }

    /// Solves at λ; `start` is an orthogonal basis that nearly diagonalises C(λ) (the
    /// eigenvectors at a nearby λ), which saves Jacobi sweeps.
    fn solve(&self, lambda: f64, start: Option<&Matrix3<f64>>) -> SecularSolution {
        let w = self.whitening(lambda);
        let scale = [w, w, 1.0];
        let c = Matrix3::from_fn(|i, k| self.central_moment[(i, k)] * scale[i] * scale[k]);
        let (values, basis, tolerance) = match start {
            None => {
                let (values, basis) =
                    symmetric_eigen3(&c, &Matrix3::identity(), COARSE_OFF_DIAGONAL);
                (values, basis, COARSE_OFF_DIAGONAL)
            }
            Some(start) => {
                let near_diagonal = start.transpose() * c * start;
                let (values, basis) = symmetric_eigen3(&near_diagonal, start, FINE_OFF_DIAGONAL);
                (values, basis, FINE_OFF_DIAGONAL)
            }
        };
        let mut order = [0, 1, 2];
        for (x, y) in [(0, 1), (1, 2), (0, 1)] {
            if values[order[y]] < values[order[x]] {
                order.swap(x, y);
            }
        }
        // B′ = κ′ diag(1, 1, 0) with κ′ = κ / (n − λ), and b = W y.
        let kappa_slope = self.kappa(lambda) / (self.count - lambda);
        let mut sorted = SecularSolution {
            at: lambda,
            values: [0.0; 3],
            // Only the coarse solve's bound is used (to classify); skip the norm otherwise.
            error_bound: if start.is_none() {
                tolerance * c.norm()
            } else {
                0.0
            },
            basis: Matrix3::zeros(),
            slopes: [0.0; 3],
        };
        for (slot, &k) in order.iter().enumerate() {
            let y = basis.column(k);
            sorted.values[slot] = values[k];
            sorted.basis.set_column(slot, &y);
            sorted.slopes[slot] = -values[k] * kappa_slope * w * w * (y[0] * y[0] + y[1] * y[1]);
        }
        sorted
    }

    /// The unit eigenvector (a, b) of M from `solution`'s j-th eigenvector y at λ (a solve at
    /// the converged eigenvalue): b = R W y and a = s × b / (n − λ), normalised together.
    fn eigenvector(&self, solution: &SecularSolution, j: usize) -> (Vector3<f64>, Vector3<f64>) {
        let lambda = solution.at;
        let w = self.whitening(lambda);
        let y = solution.basis.column(j);
        let b = Vector3::new(w * y[0], w * y[1], y[2]);
        // ŝ × b in the frame, where ŝ is the third axis.
        let a = Vector3::new(-b[1], b[0], 0.0) * (self.arm_sum_norm / (self.count - lambda));
        let norm = (a.norm_squared() + b.norm_squared()).sqrt();
        (self.frame * a / norm, self.frame * b / norm)
    }

    /// The fixed point λ = μⱼ(λ) below `threshold` (given μⱼ(threshold) < threshold) and the
    /// solve it was found with: Newton's method on g(λ) = λ − μⱼ(λ) from λ = ε, kept inside the
    /// bracket [μⱼ(ε), ε] that shrinks with the sign of g.
    fn fixed_point(
        &self,
        j: usize,
        threshold: f64,
        at_threshold: &SecularSolution,
    ) -> (f64, SecularSolution) {
        let (mut low, mut high) = (
            (at_threshold.values[j] - at_threshold.error_bound).max(0.0),
            threshold,
        );
        let mut lambda = threshold;
        let mut solution = *at_threshold;
        let mut previous: Option<(f64, f64)> = None;
        for _ in 0..60 {
            let g = lambda - solution.values[j];
            let slope = 1.0 - solution.slopes[j];
            let step = -g / slope;
            // Quadratic convergence: the error after this step is about |g″/(2g′)| step²
            // (g′ ≥ 1), with g″ estimated from the slopes of the last two iterates; ×100 for
            // safety.
            let curvature = previous
                .map(|(at, previous_slope)| (slope - previous_slope).abs() / (lambda - at).abs())
                .unwrap_or(f64::INFINITY);
            let expected_error = 50.0 * curvature * step * step;
            let tolerance = 1e-16 * threshold;
            let newton = lambda + step;
            // Stop when the next λ is exact to rounding and this solve's eigenvector, which the
            // gradient uses, is within about |step| / n of the converged one. The first
            // iterate is the coarse solve at ε: never stop on it.
            let converged = step.abs() <= tolerance
                || (expected_error <= tolerance && step.abs() <= EIGENVECTOR_STEP);
            if previous.is_some() && converged {
                return (newton.clamp(low, high), solution);
            }
            // Newton leaving the bracket by more than rounding falls back to bisection.
            let next = if newton >= low - tolerance && newton <= high + tolerance {
                newton.clamp(low, high)
            } else {
                0.5 * (low + high)
            };
            previous = Some((lambda, slope));
            lambda = next;
            solution = self.solve(lambda, Some(&solution.basis));
            if lambda - solution.values[j] < 0.0 {
                low = lambda;
            } else {
                high = lambda;
            }
        }
        (lambda, solution)
    }
}

/// Whether the symmetric 3×3 `k` is positive definite: Sylvester's criterion as the pivots
/// of an LDLᵀ factorisation, all positive (what a Cholesky factorisation decides, without
/// computing the factor).
fn is_positive_definite(k: &Matrix3<f64>) -> bool {
    let d1 = k[(0, 0)];
    if d1.is_nan() || d1 <= 0.0 {
        return false;
    }
    let l10 = k[(1, 0)] / d1;
    let l20 = k[(2, 0)] / d1;
    let d2 = k[(1, 1)] - l10 * k[(1, 0)];
    if d2.is_nan() || d2 <= 0.0 {
        return false;
    }
    let l21 = (k[(2, 1)] - l20 * k[(1, 0)]) / d2;
    let d3 = k[(2, 2)] - l20 * k[(2, 0)] - l21 * l21 * d2;
    d3 > 0.0
}

/// Eigenvalues (unsorted) of the symmetric 3×3 `matrix` = Bᵀ A B and the unit eigenvectors
/// of A (columns, in the same order), for an orthogonal `basis` B, by cyclic Jacobi rotations
/// accumulated onto B. Hand-written because nalgebra's general tridiagonal QR costs about
/// three times as much at this size, and this sits in the optimiser's inner loop; Jacobi is
/// also accurate for clustered eigenvalues and fast from a nearly diagonalising basis.
fn symmetric_eigen3(
    matrix: &Matrix3<f64>,
    basis: &Matrix3<f64>,
    off_diagonal_tolerance: f64,
) -> ([f64; 3], Matrix3<f64>) {
    let mut a = [[0.0; 3]; 3];
    for (i, row) in a.iter_mut().enumerate() {
        for (k, entry) in row.iter_mut().enumerate() {
            *entry = matrix[(i, k)];
        }
    }
    let mut v = [[0.0; 3]; 3];
    for (i, row) in v.iter_mut().enumerate() {
        for (k, entry) in row.iter_mut().enumerate() {
            *entry = basis[(i, k)];
        }
    }
    let scale_squared = matrix.norm_squared();
    for _sweep in 0..12 {
        jacobi_rotation(&mut a, &mut v, 0, 1, 2);
        jacobi_rotation(&mut a, &mut v, 0, 2, 1);
        jacobi_rotation(&mut a, &mut v, 1, 2, 0);
        let off_squared = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
        if off_squared <= off_diagonal_tolerance.powi(2) * scale_squared {
            break;
        }
    }
    (
        [a[0][0], a[1][1], a[2][2]],
        Matrix3::new(
            v[0][0], v[0][1], v[0][2], v[1][0], v[1][1], v[1][2], v[2][0], v[2][1], v[2][2],
        ),
    )
}

/// One Jacobi rotation in the (p, q) plane that zeroes `a[p][q]`, accumulated into the
/// eigenvector columns `v`; r is the third index. t = tan of the rotation angle is the
/// smaller root of t² + 2θt − 1 = 0, computed without cancellation.
#[inline(always)]
fn jacobi_rotation(a: &mut [[f64; 3]; 3], v: &mut [[f64; 3]; 3], p: usize, q: usize, r: usize) {
    let apq = a[p][q];
    let difference = a[q][q] - a[p][p];
    // Once |a_pq| is below rounding of the diagonal gap the rotation changes nothing.
    if apq.abs() <= 1e-18 * difference.abs() {
        return;
    }
    let twice = 2.0 * apq;
    // Entries are dimensionless and of order one: the plain square root cannot overflow.
    let radius = (difference * difference + twice * twice).sqrt();
    let t = twice / (difference + difference.signum() * radius);
    let c = 1.0 / (t * t + 1.0).sqrt();
    let s = t * c;
    a[p][p] -= t * apq;
    a[q][q] += t * apq;
    a[p][q] = 0.0;
    a[q][p] = 0.0;
    let (arp, arq) = (a[r][p], a[r][q]);
    let new_rp = c * arp - s * arq;
    let new_rq = s * arp + c * arq;
    a[r][p] = new_rp;
    a[p][r] = new_rp;
    a[r][q] = new_rq;
    a[q][r] = new_rq;
    for row in v.iter_mut() {
        let (vkp, vkq) = (row[p], row[q]);
        row[p] = c * vkp - s * vkq;
        row[q] = s * vkp + c * vkq;
    }
}

fn check_lengths(
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
    normal_jacobians: Option<&[Matrix3<f64>]>,
    gradient: Option<&[Vector3<f64>]>,
) -> Result<()> {
    let n = points.len();
    let mismatch = |what: &str, len: usize| {
        Err(HoldfastError::new(
            ErrorKind::InvalidArgument,
            format!("force-closure estimate: {len} {what} for {n} contact points"),
        ))
    };
    if n == 0 {
        return Err(HoldfastError::new(
            ErrorKind::InvalidArgument,
            "force-closure estimate: at least 1 contact is needed, got 0",
        ));
    }
    if normals.len() != n {
        return mismatch("normals", normals.len());
    }
    if let Some(j) = normal_jacobians
        && j.len() != n
    {
        return mismatch("normal Jacobians", j.len());
    }
    if let Some(g) = gradient
        && g.len() != n
    {
        return mismatch("gradient slots", g.len());
    }
    Ok(())
}
