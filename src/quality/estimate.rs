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
/// M = G Gᵀ, which is exact for this spectral function even at repeated eigenvalues. When
/// M − εI is positive definite (a Cholesky factorisation succeeds) the hinge and its gradient
/// are exactly zero and the eigendecomposition is skipped.
///
/// Allocation-free. Errors (kind `InvalidArgument`) if the slices' lengths disagree, there are
/// no contacts or L is not positive; non-finite points or normals are not checked here (hot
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
    if scaling.characteristic_length.is_nan() || scaling.characteristic_length <= 0.0 {
        return Err(HoldfastError::new(
            ErrorKind::InvalidArgument,
            format!(
                "force-closure estimate: characteristic length {} m must be positive",
                scaling.characteristic_length
            ),
        ));
    }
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
    let gram = grasp_gram_matrix(points, scaling);
    let shifted = gram - nalgebra::Matrix6::identity() * threshold;
    if shifted.cholesky().is_some() {
        return 0.0;
    }
    let Some(gradient) = gradient else {
        // The value alone needs no eigenvectors.
        return gram
            .symmetric_eigenvalues()
            .iter()
            .map(|&lambda| (threshold - lambda).max(0.0).powi(2))
            .sum();
    };
    let eigen = SymmetricEigen::new(gram);
    let inv_l = 1.0 / scaling.characteristic_length;
    let mut hinge = 0.0;
    for (j, &lambda) in eigen.eigenvalues.iter().enumerate() {
        let gap = threshold - lambda;
        if gap <= 0.0 {
            continue;
        }
        hinge += gap * gap;
        let v = eigen.eigenvectors.column(j);
        let a = Vector3::new(v[0], v[1], v[2]);
        let b = Vector3::new(v[3], v[4], v[5]);
        let ab = a.cross(&b);
        let b2 = b.norm_squared();
        // vᵀMv = n|a|² + 2 Σ r̃ᵢ·(a × b) + Σ (|r̃ᵢ|²|b|² − (r̃ᵢ·b)²), so
        // ∂λ/∂pᵢ = 2 [(a × b) + |b|² r̃ᵢ − (r̃ᵢ·b) b] / L; d(gap²) = −2 gap dλ.
        let weight = -4.0 * gap * inv_l;
        for (g, p) in gradient.iter_mut().zip(points) {
            let r = scaling.scaled_arm(p);
            *g += (ab + r * b2 - b * r.dot(&b)) * weight;
        }
    }
    hinge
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
