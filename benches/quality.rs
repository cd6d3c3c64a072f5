//! Grasp-quality timings: the force-closure estimate with its gradient (target ≤ 1 µs for 4–5
//! contacts), the margin cone programme (target ≤ 100 µs for 4 contacts; also up to the 64 of
//! a squeeze's patches), μ* and Q1.
//!
//! Run: `cargo bench --bench quality -- --warm-up-time 1 --measurement-time 3`. With
//! `--features qhull-reference` (needs libclang) Q1 is also timed with Qhull's hull
//! (`ferrari_canny_q1_qhull`) on the same sets, for the ratio in one run. `q1_reference_sets`
//! times Q1 on all 1 000 sets of `fixtures/quality/q1_reference.json` (2–6 contacts, 4–12 cone
//! edges, closure and open, near-degenerate ones), likewise with Qhull beside it.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use holdfast::quality::{
    Contact, FcEstimateParams, WrenchScaling, fc_estimate, ferrari_canny, force_closure_margin,
    min_friction,
};
use nalgebra::{Point3, Vector3};

/// `count` contacts spread over a sphere of radius 0.04 m (golden-angle spiral), inward
/// normals tilted slightly so the estimate's gradient is not trivially zero.
fn spread_contacts(count: usize) -> Vec<Contact> {
    let golden = std::f64::consts::PI * (3.0 - 5.0_f64.sqrt());
    (0..count)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / count as f64;
            let r = (1.0 - z * z).sqrt();
            let phi = golden * i as f64;
            let direction = Vector3::new(r * phi.cos(), r * phi.sin(), z);
            Contact {
                point: Point3::from(direction * 0.04),
                normal: (-direction + Vector3::new(0.05, -0.03, 0.02)).normalize(),
            }
        })
        .collect()
}

/// `count` contacts clustered on a cap of half-angle 0.08 rad of the same sphere, as early in
/// a synthesis run: torques about the cap's axis are weak, so some eigenvalues of G Gᵀ fall
/// under the default ε = 0.01 and the eigendecomposition path runs.
fn clustered_contacts(count: usize) -> Vec<Contact> {
    let golden = std::f64::consts::PI * (3.0 - 5.0_f64.sqrt());
    (0..count)
        .map(|i| {
            let polar = 0.08 * ((i as f64 + 0.5) / count as f64).sqrt();
            let phi = golden * i as f64;
            let direction = Vector3::new(
                polar.sin() * phi.cos(),
                polar.sin() * phi.sin(),
                polar.cos(),
            );
            Contact {
                point: Point3::from(direction * 0.04),
                normal: (-direction + Vector3::new(0.05, -0.03, 0.02)).normalize(),
            }
        })
        .collect()
}

fn scaling() -> WrenchScaling {
    WrenchScaling {
        torque_origin: Point3::origin(),
        characteristic_length: 0.04,
    }
}

fn estimate(c: &mut Criterion) {
    let mut group = c.benchmark_group("fc_estimate_with_gradient");
    for count in [4, 5] {
        // ε = 0.01 with spread contacts: the Cholesky test proves the hinge zero. Clustered
        // contacts put some eigenvalues under ε = 0.01 (the realistic active case, solved by
        // the 3×3 secular problem); ε = 10 ≥ n puts all six under the hinge, which takes the
        // full 6×6 eigendecomposition.
        let cases = [
            ("hinge_inactive", spread_contacts(count), 0.01),
            ("hinge_active_clustered", clustered_contacts(count), 0.01),
            ("hinge_all_six_full_eigen", spread_contacts(count), 10.0),
        ];
        for (name, contacts, eigen_threshold) in cases {
            let points: Vec<_> = contacts.iter().map(|c| c.point).collect();
            let normals: Vec<_> = contacts.iter().map(|c| c.normal).collect();
            let mut gradient = vec![Vector3::zeros(); count];
            let scaling = scaling();
            let params = FcEstimateParams {
                eigen_threshold,
                ..FcEstimateParams::default()
            };
            let terms = fc_estimate(&points, &normals, None, &scaling, &params, None).unwrap();
            assert_eq!(
                terms.eigen_hinge > 0.0,
                name != "hinge_inactive",
                "{name}/{count}: {terms:?}"
            );
            group.bench_function(BenchmarkId::new(name, count), |b| {
                b.iter(|| {
                    fc_estimate(
                        black_box(&points),
                        black_box(&normals),
                        None,
                        &scaling,
                        &params,
                        Some(&mut gradient),
                    )
                    .unwrap()
                })
            });
        }
    }
    group.finish();
}

fn exact(c: &mut Criterion) {
    let scaling = scaling();
    let mut group = c.benchmark_group("exact_metrics");
    for count in [3, 4, 5] {
        let contacts = spread_contacts(count);
        group.bench_function(BenchmarkId::new("margin_socp", count), |b| {
            b.iter(|| force_closure_margin(black_box(&contacts), 0.6, &scaling).unwrap())
        });
        group.bench_function(BenchmarkId::new("min_friction", count), |b| {
            b.iter(|| min_friction(black_box(&contacts), &scaling).unwrap())
        });
        group.bench_function(BenchmarkId::new("ferrari_canny_q1", count), |b| {
            b.iter(|| ferrari_canny(black_box(&contacts), 0.6, 8, &scaling).unwrap())
        });
        #[cfg(feature = "qhull-reference")]
        {
            use holdfast::quality::qhull_reference::{self, QhullMode};
            // The same ε to 1e-9, or the two are not timing the same thing.
            let ours = ferrari_canny(&contacts, 0.6, 8, &scaling).unwrap();
            let qhull =
                qhull_reference::ferrari_canny(&contacts, 0.6, 8, &scaling, QhullMode::Joggled)
                    .unwrap();
            assert!(
                (ours.epsilon - qhull.epsilon).abs() <= 1e-9,
                "{ours:?} {qhull:?}"
            );
            group.bench_function(BenchmarkId::new("ferrari_canny_q1_qhull", count), |b| {
                b.iter(|| {
                    let contacts = black_box(&contacts);
                    qhull_reference::ferrari_canny(contacts, 0.6, 8, &scaling, QhullMode::Joggled)
                        .unwrap()
                })
            });
        }
    }
    // The patches a squeeze presses: up to four points on each of 16 rigid bodies.
    for count in [8, 16, 32, 64] {
        let contacts = spread_contacts(count);
        group.bench_function(BenchmarkId::new("margin_socp", count), |b| {
            b.iter(|| force_closure_margin(black_box(&contacts), 0.6, &scaling).unwrap())
        });
    }
    group.finish();
}

/// The reference fixture's sets: (contacts, μ, cone edges, scaling).
fn reference_sets() -> Vec<(Vec<Contact>, f64, usize, WrenchScaling)> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/quality/q1_reference.json"
    );
    let fixture: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let number = |v: &serde_json::Value| v.as_f64().unwrap();
    fixture["sets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|set| {
            let contacts = set["contacts"]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| {
                    let c: Vec<f64> = c.as_array().unwrap().iter().map(number).collect();
                    Contact {
                        point: Point3::new(c[0], c[1], c[2]),
                        normal: Vector3::new(c[3], c[4], c[5]),
                    }
                })
                .collect();
            let origin: Vec<f64> = set["origin"]
                .as_array()
                .unwrap()
                .iter()
                .map(number)
                .collect();
            let scaling = WrenchScaling {
                torque_origin: Point3::new(origin[0], origin[1], origin[2]),
                characteristic_length: number(&set["length"]),
            };
            (
                contacts,
                number(&set["mu"]),
                set["edges"].as_u64().unwrap() as usize,
                scaling,
            )
        })
        .collect()
}

fn reference_sets_q1(c: &mut Criterion) {
    let sets = reference_sets();
    let mut group = c.benchmark_group("q1_reference_sets");
    group.bench_function("ferrari_canny_q1", |b| {
        b.iter(|| {
            for (contacts, mu, edges, scaling) in &sets {
                black_box(ferrari_canny(black_box(contacts), *mu, *edges, scaling).unwrap());
            }
        })
    });
    #[cfg(feature = "qhull-reference")]
    {
        use holdfast::quality::qhull_reference::{self, QhullMode};
        group.bench_function("ferrari_canny_q1_qhull", |b| {
            b.iter(|| {
                for (contacts, mu, edges, scaling) in &sets {
                    black_box(
                        qhull_reference::ferrari_canny(
                            black_box(contacts),
                            *mu,
                            *edges,
                            scaling,
                            QhullMode::Joggled,
                        )
                        .unwrap(),
                    );
                }
            })
        });
    }
    group.finish();
}

criterion_group!(benches, estimate, exact, reference_sets_q1);
criterion_main!(benches);
