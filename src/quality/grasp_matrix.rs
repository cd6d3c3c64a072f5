//! The grasp matrix G (6×3n), its Gram matrix G Gᵀ, contact wrenches and friction-cone frames.
//!
//! Convention: contact `i` at point pᵢ applying force fᵢ produces the wrench
//! `(fᵢ, (pᵢ − c) × fᵢ / L)` where `c` is the torque origin and `L` the characteristic length,
//! so that forces and torques are both in newtons and the metrics do not depend on the unit of
//! length. G stacks these maps: `G f = Σᵢ (fᵢ, (pᵢ − c) × fᵢ / L)`.

use nalgebra::{DMatrix, Matrix3, Matrix6, Point3, SymmetricEigen, Vector3, Vector6};

use crate::error::{ErrorKind, HoldfastError, Result};

/// Eigenvalues of G Gᵀ at or below this fraction of the largest one count as zero for the rank
/// (i.e. singular values of G below 1e-5 of the largest).
pub const RANK_RELATIVE_TOLERANCE: f64 = 1e-10;

/// Smallest and largest characteristic length L (m): a grain of dust to a building. Past
/// them the torque rows of G are 10¹⁰ times smaller or larger than the force rows and no
/// metric computed from them means anything.
pub const CHARACTERISTIC_LENGTH_RANGE_M: [f64; 2] = [1e-6, 1e3];

/// Where torques are taken and how they are scaled to force units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WrenchScaling {
    /// Point about which torques are taken (m), usually the object's centre of mass.
    pub torque_origin: Point3<f64>,
    /// Characteristic length L (m) dividing torques; the object's, or 1 without an object.
    pub characteristic_length: f64,
}

impl Default for WrenchScaling {
    fn default() -> Self {
        Self {
            torque_origin: Point3::origin(),
            characteristic_length: 1.0,
        }
    }
}

impl WrenchScaling {
    /// Checks that the origin is finite and L within [`CHARACTERISTIC_LENGTH_RANGE_M`].
    pub fn validate(&self) -> Result<()> {
        if !self.torque_origin.coords.iter().all(|c| c.is_finite()) {
            return Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!(
                    "torque origin {:?} is not finite",
                    self.torque_origin.coords.as_slice()
                ),
            ));
        }
        let l = self.characteristic_length;
        let [low, high] = CHARACTERISTIC_LENGTH_RANGE_M;
        if !(low..=high).contains(&l) {
            return Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!("characteristic length {l:?} m must be within {low:e} and {high:e} m"),
            ));
        }
        Ok(())
    }

    /// The contact point's lever arm divided by L, `(p − c) / L` (dimensionless).
    #[inline]
    pub fn scaled_arm(&self, point: &Point3<f64>) -> Vector3<f64> {
        // One division and three products instead of three divisions: this sits in the
        // force-closure estimate's inner loops.
        (point - self.torque_origin) * (1.0 / self.characteristic_length)
    }

    /// The wrench `(f, (p − c) × f / L)` (N, N) of force `f` (N) applied at `point` (m).
    #[inline]
    pub fn wrench(&self, point: &Point3<f64>, force: &Vector3<f64>) -> Vector6<f64> {
        let torque = self.scaled_arm(point).cross(force);
        Vector6::new(force.x, force.y, force.z, torque.x, torque.y, torque.z)
    }
}

/// The grasp matrix G (6×3n, dimensionless) of contacts at `points` (m): column block `i` is
/// `[I; [(pᵢ − c)/L]×]`.
pub fn grasp_matrix(points: &[Point3<f64>], scaling: &WrenchScaling) -> DMatrix<f64> {
    let mut g = DMatrix::zeros(6, 3 * points.len());
    for (i, p) in points.iter().enumerate() {
        g.fixed_view_mut::<3, 3>(0, 3 * i)
            .copy_from(&Matrix3::identity());
        g.fixed_view_mut::<3, 3>(3, 3 * i)
            .copy_from(&scaling.scaled_arm(p).cross_matrix());
    }
    g
}

/// The Gram matrix G Gᵀ (6×6, dimensionless) without forming G: with r̃ᵢ = (pᵢ − c)/L,
/// `[[n I, −Σ[r̃ᵢ]×], [Σ[r̃ᵢ]×, Σ(|r̃ᵢ|² I − r̃ᵢ r̃ᵢᵀ)]]`. No heap allocation.
pub fn grasp_gram_matrix(points: &[Point3<f64>], scaling: &WrenchScaling) -> Matrix6<f64> {
    let mut arm_sum = Vector3::zeros();
    let mut second_moment = Matrix3::zeros();
    for p in points {
        let r = scaling.scaled_arm(p);
        arm_sum += r;
        second_moment += Matrix3::identity() * r.norm_squared() - r * r.transpose();
    }
    let cross = arm_sum.cross_matrix();
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(Matrix3::identity() * points.len() as f64));
    m.fixed_view_mut::<3, 3>(3, 0).copy_from(&cross);
    m.fixed_view_mut::<3, 3>(0, 3).copy_from(&cross.transpose());
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&second_moment);
    m
}

/// Rank of G and the smallest eigenvalue of G Gᵀ (dimensionless), with
/// [`RANK_RELATIVE_TOLERANCE`]. Force closure needs rank 6.
pub fn grasp_rank(points: &[Point3<f64>], scaling: &WrenchScaling) -> (usize, f64) {
    let eigenvalues = SymmetricEigen::new(grasp_gram_matrix(points, scaling)).eigenvalues;
    let largest = eigenvalues.max();
    let smallest = eigenvalues.min();
    let threshold = RANK_RELATIVE_TOLERANCE * largest.max(f64::MIN_POSITIVE);
    let rank = eigenvalues.iter().filter(|&&l| l > threshold).count();
    (rank, smallest)
}

/// The friction-cone frame of a contact: two unit tangents `(t1, t2)` with `(t1, t2, n)`
/// right-handed. Deterministic in the normal alone (see [`crate::math::tangent_basis`]), so a
/// polyhedral cone built on it turns about the normal when the whole grasp is rotated.
pub fn friction_cone_frame(normal: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    crate::math::tangent_basis(normal)
}

/// The `edges` edge forces (N) of the polyhedral friction cone with unit normal force:
/// `n + μ (cos φₖ t1 + sin φₖ t2)`, φₖ = 2πk/edges. `edges` is at least 3.
pub fn cone_edge_forces(
    normal: &Vector3<f64>,
    frame: &(Vector3<f64>, Vector3<f64>),
    mu: f64,
    edges: usize,
) -> impl Iterator<Item = Vector3<f64>> + use<> {
    let (t1, t2) = *frame;
    let normal = *normal;
    (0..edges).map(move |k| {
        let phi = std::f64::consts::TAU * k as f64 / edges as f64;
        normal + (t1 * phi.cos() + t2 * phi.sin()) * mu
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gram_matrix_equals_g_times_g_transpose() {
        let points = [
            Point3::new(0.1, -0.2, 0.3),
            Point3::new(-0.4, 0.5, 0.05),
            Point3::new(0.2, 0.2, -0.1),
        ];
        let scaling = WrenchScaling {
            torque_origin: Point3::new(0.01, 0.02, -0.03),
            characteristic_length: 0.3,
        };
        let g = grasp_matrix(&points, &scaling);
        let dense = &g * g.transpose();
        let closed = grasp_gram_matrix(&points, &scaling);
        for r in 0..6 {
            for c in 0..6 {
                assert!((dense[(r, c)] - closed[(r, c)]).abs() < 1e-12);
            }
        }
        let f = nalgebra::DVector::from_fn(9, |i, _| (i as f64 * 0.7).sin());
        let via_g = &g * &f;
        let mut via_wrench = Vector6::zeros();
        for (i, p) in points.iter().enumerate() {
            via_wrench += scaling.wrench(p, &Vector3::new(f[3 * i], f[3 * i + 1], f[3 * i + 2]));
        }
        assert!((via_wrench - Vector6::from_column_slice(via_g.as_slice())).norm() < 1e-12);
    }

    #[test]
    fn two_contacts_have_rank_five() {
        let points = [Point3::new(0.0, 0.0, 1.0), Point3::new(0.0, 0.0, -1.0)];
        let (rank, smallest) = grasp_rank(&points, &WrenchScaling::default());
        assert_eq!(rank, 5);
        assert!(smallest.abs() < 1e-12);
    }
}
