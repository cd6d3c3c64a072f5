//! The differentiable force-closure estimate: analytic gradient against central finite
//! differences, exact zero for a balanced spread configuration, variants and terms.

use holdfast::quality::{
    FcEstimateParams, FcEstimateTerms, FcVariant, WrenchScaling, fc_estimate, grasp_gram_matrix,
};
use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_vector(rng: &mut ChaCha8Rng, scale: f64) -> Vector3<f64> {
    Vector3::new(
        rng.random_range(-scale..scale),
        rng.random_range(-scale..scale),
        rng.random_range(-scale..scale),
    )
}

fn estimate(
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
    scaling: &WrenchScaling,
    params: &FcEstimateParams,
) -> FcEstimateTerms {
    fc_estimate(points, normals, None, scaling, params, None).unwrap()
}

/// Central differences of `f` over every coordinate of every point, step `h` (m).
fn finite_difference_gradient(
    points: &[Point3<f64>],
    h: f64,
    f: impl Fn(&[Point3<f64>]) -> f64,
) -> Vec<Vector3<f64>> {
    let mut moved = points.to_vec();
    (0..points.len())
        .map(|i| {
            Vector3::from_fn(|a, _| {
                moved[i][a] = points[i][a] + h;
                let plus = f(&moved);
                moved[i][a] = points[i][a] - h;
                let minus = f(&moved);
                moved[i][a] = points[i][a];
                (plus - minus) / (2.0 * h)
            })
        })
        .collect()
}

fn relative_error(analytic: &[Vector3<f64>], numeric: &[Vector3<f64>]) -> f64 {
    let diff: f64 = analytic
        .iter()
        .zip(numeric)
        .map(|(a, n)| (a - n).norm_squared())
        .sum();
    let norm: f64 = numeric.iter().map(|n| n.norm_squared()).sum();
    (diff / norm).sqrt()
}

/// Random contacts clustered within `spread` (m) of a point, random unit normals.
fn random_contacts(
    rng: &mut ChaCha8Rng,
    count: usize,
    spread: f64,
) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
    let centre = random_vector(rng, 0.05);
    let points = (0..count)
        .map(|_| Point3::from(centre + random_vector(rng, spread)))
        .collect();
    let normals = (0..count)
        .map(|_| random_vector(rng, 1.0).normalize())
        .collect();
    (points, normals)
}

#[test]
fn gradient_matches_finite_differences_with_active_hinge() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut hinge_active = 0;
    for trial in 0..40 {
        let count = 3 + trial % 4;
        // Small spreads relative to L keep some eigenvalues of G Gᵀ under ε.
        let spread = [0.01, 0.03, 0.08, 0.2][trial % 4];
        let (points, normals) = random_contacts(&mut rng, count, spread);
        let scaling = WrenchScaling {
            torque_origin: Point3::new(0.01, -0.02, 0.005),
            characteristic_length: 0.1,
        };
        let params = FcEstimateParams {
            variant: FcVariant::HingeAndCancellation,
            eigen_threshold: [0.01, 0.5, 2.0][trial % 3],
        };
        let mut gradient = vec![Vector3::zeros(); count];
        let terms = fc_estimate(
            &points,
            &normals,
            None,
            &scaling,
            &params,
            Some(&mut gradient),
        )
        .unwrap();
        if terms.eigen_hinge > 0.0 {
            hinge_active += 1;
        }
        let numeric = finite_difference_gradient(&points, 1e-6, |p| {
            estimate(p, &normals, &scaling, &params).total
        });
        let error = relative_error(&gradient, &numeric);
        assert!(
            error < 1e-5,
            "trial {trial}: relative error {error}, {terms:?}"
        );
    }
    assert!(
        hinge_active >= 20,
        "only {hinge_active} sets exercised the hinge"
    );
}

#[test]
fn gradient_with_normal_jacobians_matches_finite_differences() {
    // Normals of a sphere of radius R about c as functions of the point: n(p) = −(p − c)/|p − c|
    // (inward), ∂n/∂p = −(I − n̂ n̂ᵀ)/|p − c|.
    let centre = Vector3::new(0.01, 0.0, -0.02);
    let normal_at = |p: &Point3<f64>| -(p.coords - centre).normalize();
    let jacobian_at = |p: &Point3<f64>| {
        let d = p.coords - centre;
        let u = d.normalize();
        -(Matrix3::identity() - u * u.transpose()) / d.norm()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for trial in 0..20 {
        let count = 3 + trial % 3;
        let points: Vec<_> = (0..count)
            .map(|_| Point3::from(centre + random_vector(&mut rng, 1.0).normalize() * 0.04))
            .collect();
        let scaling = WrenchScaling {
            torque_origin: Point3::from(centre),
            characteristic_length: 0.04,
        };
        let params = FcEstimateParams {
            eigen_threshold: 1.5,
            ..FcEstimateParams::default()
        };
        let normals: Vec<_> = points.iter().map(normal_at).collect();
        let jacobians: Vec<_> = points.iter().map(jacobian_at).collect();
        let mut gradient = vec![Vector3::zeros(); count];
        fc_estimate(
            &points,
            &normals,
            Some(&jacobians),
            &scaling,
            &params,
            Some(&mut gradient),
        )
        .unwrap();
        let numeric = finite_difference_gradient(&points, 1e-7, |p| {
            let n: Vec<_> = p.iter().map(normal_at).collect();
            estimate(p, &n, &scaling, &params).total
        });
        let error = relative_error(&gradient, &numeric);
        assert!(error < 1e-5, "trial {trial}: relative error {error}");
    }
}

#[test]
fn cancellation_only_variant_drops_the_hinge() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (points, normals) = random_contacts(&mut rng, 4, 0.01);
    let scaling = WrenchScaling::default();
    let full = estimate(&points, &normals, &scaling, &FcEstimateParams::default());
    let dexgraspnet = FcEstimateParams {
        variant: FcVariant::CancellationOnly,
        ..FcEstimateParams::default()
    };
    let mut gradient = vec![Vector3::zeros(); 4];
    let only = fc_estimate(
        &points,
        &normals,
        None,
        &scaling,
        &dexgraspnet,
        Some(&mut gradient),
    )
    .unwrap();
    assert!(
        full.eigen_hinge > 0.0,
        "clustered contacts must trigger the hinge"
    );
    assert_eq!(only.eigen_hinge, 0.0);
    assert_eq!(only.normal_cancellation, full.normal_cancellation);
    assert_eq!(only.total, only.normal_cancellation);
    assert_eq!(full.total, full.eigen_hinge + full.normal_cancellation);
    // ‖G n‖² written out: |Σ n|² + |Σ p × n|² (L = 1, origin 0).
    let force: Vector3<f64> = normals.iter().sum();
    let torque: Vector3<f64> = points
        .iter()
        .zip(&normals)
        .map(|(p, n)| p.coords.cross(n))
        .sum();
    assert!(
        (only.normal_cancellation - force.norm_squared() - torque.norm_squared()).abs() < 1e-12
    );
    let numeric = finite_difference_gradient(&points, 1e-6, |p| {
        estimate(p, &normals, &scaling, &dexgraspnet).total
    });
    assert!(relative_error(&gradient, &numeric) < 1e-5);
}

#[test]
fn hinge_equals_its_definition_from_eigenvalues() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (points, normals) = random_contacts(&mut rng, 5, 0.05);
    let scaling = WrenchScaling {
        torque_origin: Point3::origin(),
        characteristic_length: 0.2,
    };
    let params = FcEstimateParams {
        eigen_threshold: 0.8,
        ..FcEstimateParams::default()
    };
    let terms = estimate(&points, &normals, &scaling, &params);
    let eigenvalues = SymmetricEigen::new(grasp_gram_matrix(&points, &scaling)).eigenvalues;
    let expected: f64 = eigenvalues.iter().map(|l| (0.8 - l).max(0.0).powi(2)).sum();
    assert!(expected > 0.0);
    assert!((terms.eigen_hinge - expected).abs() < 1e-12);
}

#[test]
fn balanced_spread_configuration_scores_exactly_zero() {
    // Six contacts at ±x, ±y, ±z of a sphere of radius R = L about the torque origin, normals
    // inward: normals cancel in force and in torque (each arm is parallel to its normal), and
    // G Gᵀ = diag(6, 6, 6, 4, 4, 4) keeps every eigenvalue above ε, so FC is exactly 0.
    let radius = 0.04;
    let centre = Point3::new(0.1, -0.2, 0.3);
    let axes = [
        Vector3::x(),
        -Vector3::x(),
        Vector3::y(),
        -Vector3::y(),
        Vector3::z(),
        -Vector3::z(),
    ];
    let points: Vec<_> = axes.iter().map(|a| centre + a * radius).collect();
    let normals: Vec<_> = axes.iter().map(|a| -a).collect();
    let scaling = WrenchScaling {
        torque_origin: centre,
        characteristic_length: radius,
    };
    let mut gradient = vec![Vector3::repeat(f64::NAN); 6];
    let terms = fc_estimate(
        &points,
        &normals,
        None,
        &scaling,
        &FcEstimateParams::default(),
        Some(&mut gradient),
    )
    .unwrap();
    assert_eq!(terms.eigen_hinge, 0.0);
    assert_eq!(terms.normal_cancellation, 0.0);
    assert_eq!(terms.total, 0.0);
    assert!(gradient.iter().all(|g| g.norm() == 0.0));
    let eigenvalues = SymmetricEigen::new(grasp_gram_matrix(&points, &scaling)).eigenvalues;
    assert!(eigenvalues.min() > 3.99);
}

#[test]
fn mismatched_lengths_are_errors() {
    let points = [Point3::origin(); 3];
    let normals = [Vector3::z(); 2];
    let scaling = WrenchScaling::default();
    let params = FcEstimateParams::default();
    let err = fc_estimate(&points, &normals, None, &scaling, &params, None).unwrap_err();
    assert!(
        err.message.contains("2 normals for 3 contact points"),
        "{}",
        err.message
    );
    let err = fc_estimate(&[], &[], None, &scaling, &params, None).unwrap_err();
    assert!(err.message.contains("at least 1 contact"));
    let mut short = [Vector3::zeros(); 1];
    let normals = [Vector3::z(); 3];
    let err =
        fc_estimate(&points, &normals, None, &scaling, &params, Some(&mut short)).unwrap_err();
    assert!(err.message.contains("1 gradient slots"));
}

/// `Σⱼ relu(ε − λⱼ)²` from nalgebra's 6×6 eigendecomposition of G Gᵀ: the definition, computed
/// independently of the estimate's 3×3 secular path.
fn hinge_by_definition(points: &[Point3<f64>], scaling: &WrenchScaling, threshold: f64) -> f64 {
    SymmetricEigen::new(grasp_gram_matrix(points, scaling))
        .eigenvalues
        .iter()
        .map(|l| (threshold - l).max(0.0).powi(2))
        .sum()
}

/// Degenerate and symmetric contact sets (m) that exercise repeated and zero eigenvalues.
fn degenerate_sets() -> Vec<(&'static str, Vec<Point3<f64>>)> {
    let triad = |radius: f64, height: f64| -> Vec<Point3<f64>> {
        (0..3)
            .map(|k| {
                let phi = std::f64::consts::TAU * k as f64 / 3.0;
                Point3::new(radius * phi.cos(), radius * phi.sin(), height)
            })
            .collect()
    };
    vec![
        ("one contact", vec![Point3::new(0.02, -0.01, 0.03)]),
        ("all on one point", vec![Point3::new(0.02, 0.01, -0.03); 4]),
        (
            "two contacts",
            vec![Point3::new(0.03, 0.0, 0.0), Point3::new(-0.01, 0.02, 0.01)],
        ),
        (
            "three collinear",
            (0..3)
                .map(|k| Point3::new(0.01 * k as f64, 0.02, 0.005 * k as f64))
                .collect(),
        ),
        // Arm sum s = 0: the secular problem's frame degenerates to the identity.
        (
            "pair symmetric about the origin",
            vec![
                Point3::new(0.004, 0.001, -0.002),
                Point3::new(-0.004, -0.001, 0.002),
            ],
        ),
        // Equal eigenvalues of the centroidal second moment (rotational symmetry).
        ("triad in a plane", triad(0.01, 0.0)),
        ("triad above the origin", triad(0.005, 0.03)),
        (
            "square",
            vec![
                Point3::new(0.01, 0.01, 0.02),
                Point3::new(-0.01, 0.01, 0.02),
                Point3::new(-0.01, -0.01, 0.02),
                Point3::new(0.01, -0.01, 0.02),
            ],
        ),
    ]
}

#[test]
fn secular_hinge_matches_the_full_eigendecomposition() {
    // With ε below the contact count the estimate solves a 3×3 secular problem instead of the
    // 6×6 eigendecomposition; with ε ≥ n it falls back to the 6×6 one. Both must equal the
    // definition, on random sets and on degenerate ones with repeated or zero eigenvalues.
    let scaling = WrenchScaling {
        torque_origin: Point3::new(0.002, -0.001, 0.0),
        characteristic_length: 0.05,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let mut sets = degenerate_sets();
    for trial in 0..30 {
        let count = 1 + trial % 6;
        let spread = [0.002, 0.01, 0.03][trial % 3];
        sets.push(("random", random_contacts(&mut rng, count, spread).0));
    }
    let mut active = 0;
    for (name, points) in &sets {
        let n = points.len() as f64;
        for threshold in [0.01, 0.3, 0.9 * n, n + 0.5] {
            let normals = vec![Vector3::z(); points.len()];
            let params = FcEstimateParams {
                variant: FcVariant::HingeAndCancellation,
                eigen_threshold: threshold,
            };
            let expected = hinge_by_definition(points, &scaling, threshold);
            let mut gradient = vec![Vector3::zeros(); points.len()];
            let terms = fc_estimate(
                points,
                &normals,
                None,
                &scaling,
                &params,
                Some(&mut gradient),
            )
            .unwrap();
            let value_only = estimate(points, &normals, &scaling, &params).eigen_hinge;
            assert!(
                (terms.eigen_hinge - expected).abs() <= 1e-12 * expected.max(1e-4),
                "{name}, n {n}, ε {threshold}: hinge {} vs definition {expected}",
                terms.eigen_hinge
            );
            assert_eq!(
                value_only, terms.eigen_hinge,
                "{name}: value-only path differs"
            );
            if expected > 0.0 {
                active += 1;
            }
            let hinge_only =
                |p: &[Point3<f64>]| estimate(p, &normals, &scaling, &params).eigen_hinge;
            let step = 1e-7;
            let numeric = finite_difference_gradient(points, step, hinge_only);
            // The cancellation term with normals along z contributes (n × T)·2/L: remove it by
            // differencing the hinge alone against the full gradient minus the cancellation's.
            let mut cancellation = vec![Vector3::zeros(); points.len()];
            fc_estimate(
                points,
                &normals,
                None,
                &scaling,
                &FcEstimateParams {
                    variant: FcVariant::CancellationOnly,
                    ..params
                },
                Some(&mut cancellation),
            )
            .unwrap();
            let hinge_gradient: Vec<_> = gradient
                .iter()
                .zip(&cancellation)
                .map(|(g, c)| g - c)
                .collect();
            let scale: f64 = numeric.iter().map(|g| g.norm_squared()).sum::<f64>().sqrt();
            let difference: f64 = hinge_gradient
                .iter()
                .zip(&numeric)
                .map(|(a, b)| (a - b).norm_squared())
                .sum::<f64>()
                .sqrt();
            // Central differences carry rounding noise of about eps·value/step.
            let noise = 100.0 * f64::EPSILON * (expected + 1.0) / step;
            assert!(
                difference <= 1e-5 * scale + noise,
                "{name}, n {n}, ε {threshold}: gradient off by {difference} (scale {scale})"
            );
        }
    }
    assert!(active >= 100, "only {active} cases had an active hinge");
}
