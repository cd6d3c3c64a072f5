//! Conversions between our math (nalgebra, f64) and parry's glam-based types.
//! Kept in one place so no other module spells them out.

use nalgebra::{Isometry3, Matrix3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::math::{Matrix, Pose, Rotation, Vector};

/// nalgebra point → parry vector.
pub fn to_parry_point(p: &Point3<f64>) -> Vector {
    Vector::new(p.x, p.y, p.z)
}

/// nalgebra vector → parry vector.
pub fn to_parry_vector(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

/// parry vector → nalgebra point.
pub fn from_parry_point(v: Vector) -> Point3<f64> {
    Point3::new(v.x, v.y, v.z)
}

/// parry vector → nalgebra vector.
pub fn from_parry_vector(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

/// nalgebra isometry → parry pose.
pub fn to_parry_pose(iso: &Isometry3<f64>) -> Pose {
    let q = iso.rotation.quaternion();
    let rotation = Rotation::from_xyzw(q.i, q.j, q.k, q.w);
    Pose::from_parts(to_parry_vector(&iso.translation.vector), rotation)
}

/// parry pose → nalgebra isometry.
pub fn from_parry_pose(pose: &Pose) -> Isometry3<f64> {
    let r = pose.rotation;
    Isometry3::from_parts(
        Translation3::from(from_parry_vector(pose.translation)),
        UnitQuaternion::new_normalize(Quaternion::new(r.w, r.x, r.y, r.z)),
    )
}

/// parry 3×3 matrix → nalgebra matrix.
pub fn from_parry_matrix(m: &Matrix) -> Matrix3<f64> {
    Matrix3::from_column_slice(&m.to_cols_array())
}

/// Two unit tangents `(t1, t2)` completing the unit vector `n` to a right-handed orthonormal
/// basis `(t1, t2, n)`. Deterministic and continuous except where `n.z = -1` flips branch
/// (Duff et al., "Building an orthonormal basis, revisited", JCGT 2017). `n` must be unit.
pub fn tangent_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let sign = 1.0_f64.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    let t1 = Vector3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x);
    let t2 = Vector3::new(b, sign + n.y * n.y * a, -n.y);
    (t1, t2)
}

/// Indices of `k` entries of `pool` (at most its length) spread by greedy farthest-point
/// sampling of their positions `point` (m): first the one farthest from the centroid, then
/// each time the one farthest from those chosen.
pub fn farthest_point_sampling<T>(
    pool: &[T],
    point: impl Fn(&T) -> Point3<f64>,
    k: usize,
) -> Vec<usize> {
    if pool.is_empty() || k == 0 {
        return Vec::new();
    }
    let points: Vec<Point3<f64>> = pool.iter().map(point).collect();
    let centroid = points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len() as f64;
    let first = argmax(points.iter().map(|p| (p.coords - centroid).norm_squared()));
    let mut chosen = vec![first];
    let mut nearest: Vec<f64> = points
        .iter()
        .map(|p| (p - points[first]).norm_squared())
        .collect();
    while chosen.len() < k.min(points.len()) {
        let next = argmax(nearest.iter().copied());
        chosen.push(next);
        for (d, p) in nearest.iter_mut().zip(&points) {
            *d = d.min((p - points[next]).norm_squared());
        }
    }
    chosen
}

/// Index of the first largest value (0 when empty).
fn argmax(values: impl Iterator<Item = f64>) -> usize {
    values
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |best, (i, v)| {
            if v > best.1 { (i, v) } else { best }
        })
        .0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_round_trip_preserves_point_transform() {
        let iso = Isometry3::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.4, 0.5, -0.6));
        let pose = to_parry_pose(&iso);
        let p = Point3::new(0.01, 0.02, -0.03);
        let via_parry = from_parry_point(pose * to_parry_point(&p));
        assert!((via_parry - iso * p).norm() < 1e-12);
        let back = from_parry_pose(&pose);
        assert!((back.translation.vector - iso.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&iso.rotation) < 1e-12);
    }

    #[test]
    fn matrix_conversion_keeps_row_column_layout() {
        let m = Matrix::from_cols_array(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
        let n = from_parry_matrix(&m);
        // Column 1, row 0 of the parry matrix is its 4th column-major entry.
        assert_eq!(n[(0, 1)], 4.0);
        assert_eq!(n[(2, 0)], 3.0);
        let v = Vector::new(0.5, -1.0, 2.0);
        let mv = from_parry_vector(m * v);
        assert!((mv - n * from_parry_vector(v)).norm() < 1e-12);
    }

    #[test]
    fn tangent_basis_is_right_handed_orthonormal() {
        for n in [
            Vector3::new(0.3, -0.4, 0.866),
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(-0.6, 0.0, -0.8),
        ] {
            let n = n.normalize();
            let (t1, t2) = tangent_basis(&n);
            assert!((t1.norm() - 1.0).abs() < 1e-12 && (t2.norm() - 1.0).abs() < 1e-12);
            assert!(
                t1.dot(&n).abs() < 1e-12 && t2.dot(&n).abs() < 1e-12 && t1.dot(&t2).abs() < 1e-12
            );
            assert!((t1.cross(&t2) - n).norm() < 1e-12);
        }
    }
}
