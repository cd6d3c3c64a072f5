//! Exact force-closure metrics: closed forms, rank, box grasps, Q1 invariances, the
//! independent simplex check, input validation and degenerate sets.

use holdfast::ErrorKind;
use holdfast::quality::{
    Contact, ContactsInput, ForceEqualities, MARGIN_TOLERANCE, MAX_FRICTION_SEARCHED,
    QualityParams, QualityReport, WrenchScaling, evaluate_contacts, ferrari_canny,
    ferrari_canny_in_frames, force_closure_margin, force_closure_margin_gradient,
    friction_cone_frame, grasp_matrix, margin_forces, margin_forces_constrained, min_friction,
    simplex_force_closure, wrench_hull_metrics,
};
use nalgebra::{DMatrix, DVector, Matrix3, Point3, Rotation3, Vector3, Vector6};
use proptest::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Three contacts 120° apart at latitude `theta` (rad) on the unit sphere, inward normals.
fn latitude_triple(theta: f64) -> Vec<Contact> {
    (0..3)
        .map(|k| {
            let phi = std::f64::consts::TAU * k as f64 / 3.0;
            let p = Vector3::new(
                theta.cos() * phi.cos(),
                theta.cos() * phi.sin(),
                theta.sin(),
            );
            Contact {
                point: Point3::from(p),
                normal: -p,
            }
        })
        .collect()
}

fn unit_scaling() -> WrenchScaling {
    WrenchScaling::default()
}

#[test]
fn latitude_triple_min_friction_is_tan_theta() {
    for degrees in [20.0_f64, 30.0, 45.0] {
        let theta = degrees.to_radians();
        let mu_star = min_friction(&latitude_triple(theta), &unit_scaling())
            .unwrap()
            .expect("rank 6, so μ* is finite");
        assert!(
            (mu_star - theta.tan()).abs() < 1e-4,
            "θ = {degrees}°: μ* = {mu_star}, tan θ = {}",
            theta.tan()
        );
    }
}

#[test]
fn latitude_triple_margin_is_mu_minus_tan_theta() {
    for degrees in [0.0_f64, 20.0, 30.0, 45.0, 60.0] {
        let theta = degrees.to_radians();
        for mu in [0.0, 0.5, 1.2] {
            let s = force_closure_margin(&latitude_triple(theta), mu, &unit_scaling()).unwrap();
            assert!(
                (s - (mu - theta.tan())).abs() < 1e-6,
                "θ = {degrees}°, μ = {mu}: s* = {s}, expected {}",
                mu - theta.tan()
            );
        }
    }
}

#[test]
fn latitude_triple_closure_verdicts_at_mu_half() {
    let params = QualityParams {
        mu: 0.5,
        ..QualityParams::default()
    };
    let closed = evaluate_contacts(&latitude_triple(20f64.to_radians()), &params).unwrap();
    assert!(closed.force_closure && closed.margin > MARGIN_TOLERANCE);
    assert_eq!(closed.rank, 6);
    assert!(closed.epsilon_q1 > 0.0 && closed.hull_volume > 0.0);
    let open = evaluate_contacts(&latitude_triple(45f64.to_radians()), &params).unwrap();
    assert!(!open.force_closure);
    assert!((open.margin - (0.5 - 1.0)).abs() < 1e-6);
    // The polyhedral cone lies inside the circular one, so Q1 cannot see closure either.
    assert!(open.epsilon_q1 <= 0.0);
    assert!((open.min_friction.unwrap() - 1.0).abs() < 1e-4);
}

/// `force_closure` of `contacts` at friction `mu`, torque origin 0 and L = 1 m.
fn closes_at(contacts: &[Contact], mu: f64) -> bool {
    let params = QualityParams {
        mu,
        ..QualityParams::default()
    };
    evaluate_contacts(contacts, &params).unwrap().force_closure
}

/// The issue's sets (points on the unit sphere, normals inward, L = 1 m, torque origin 0), as
/// given (normals to 5 digits) and with the normals exactly −p, so that every normal line passes
/// through the torque origin and s*(0) = 0: there the old root search on s* reported μ* ≈ 2e-9.
/// Each with μ* found by a 1e-5 scan of the verdict (and the search, to 1e-7).
fn friction_regression_sets() -> Vec<(Vec<Contact>, f64)> {
    // (contacts as (point, normal), μ* as given, μ* with exact normals)
    type PointNormal = ([f64; 3], [f64; 3]);
    let sets: [(&[PointNormal], f64, f64); 2] = [
        (
            &[
                ([0.8513, -0.2702, 0.4498], [-0.85126, 0.27022, -0.44983]),
                ([0.1428, -0.9852, 0.0944], [-0.14275, 0.98525, -0.09439]),
                ([-0.0567, 0.0769, -0.9954], [0.05670, -0.07692, 0.99542]),
                ([-0.2188, -0.1448, 0.965], [0.21877, 0.14478, -0.96498]),
            ],
            0.059232,
            0.059211,
        ),
        (
            &[
                ([0.3319, -0.6781, 0.6558], [-0.33194, 0.67807, -0.65577]),
                ([-0.5752, -0.1523, -0.8037], [0.57517, 0.15229, 0.80373]),
                ([-0.5188, 0.7356, 0.4356], [0.51875, -0.73564, -0.43558]),
                ([-0.1892, -0.41, -0.8922], [0.18924, 0.40997, 0.89225]),
                ([-0.9751, -0.0765, -0.2082], [0.97509, 0.07655, 0.20820]),
            ],
            0.179807,
            0.179805,
        ),
    ];
    let mut out = Vec::new();
    for (contacts, given_mu, exact_mu) in sets {
        let given = contacts
            .iter()
            .map(|(p, n)| Contact {
                point: Point3::from(*p),
                normal: Vector3::from(*n),
            })
            .collect();
        let exact = contacts
            .iter()
            .map(|(p, _)| Contact {
                point: Point3::from(*p),
                normal: -Vector3::from(*p),
            })
            .collect();
        out.push((given, given_mu));
        out.push((exact, exact_mu));
    }
    out
}

#[test]
fn min_friction_is_where_closure_begins_on_the_regression_sets() {
    for (contacts, expected) in friction_regression_sets() {
        let mu_star = min_friction(&contacts, &unit_scaling())
            .unwrap()
            .expect("closure at large μ");
        assert!(
            (mu_star - expected).abs() < 1e-5,
            "μ* = {mu_star}, expected {expected}: {contacts:?}"
        );
        assert!(
            !closes_at(&contacts, 0.01),
            "closure at μ = 0.01: {contacts:?}"
        );
        assert!(!closes_at(&contacts, mu_star * (1.0 - 1e-3)));
        assert!(closes_at(&contacts, mu_star * (1.0 + 1e-3)));
        // The report at μ* itself: closure, and μ* the same.
        let params = QualityParams {
            mu: mu_star,
            ..QualityParams::default()
        };
        let report = evaluate_contacts(&contacts, &params).unwrap();
        assert!(report.force_closure && report.rank == 6, "{report:?}");
        assert_eq!(report.min_friction, Some(mu_star));
        // The margin is not monotone below μ* (s*(0) ≈ 0 > s*(0.02)), but the verdict is: on a
        // 0.002 grid (rank 6 throughout) it is false below μ* and true above.
        let s_zero = force_closure_margin(&contacts, 0.0, &unit_scaling()).unwrap();
        let s_low = force_closure_margin(&contacts, 0.02, &unit_scaling()).unwrap();
        assert!(s_low < s_zero, "s*(0) = {s_zero}, s*(0.02) = {s_low}");
        for k in 0..200 {
            let mu = 0.002 * k as f64;
            let s = force_closure_margin(&contacts, mu, &unit_scaling()).unwrap();
            assert_eq!(s > MARGIN_TOLERANCE, mu > mu_star, "μ = {mu}: s* = {s}");
        }
    }
}

/// 3–6 contacts on the unit sphere (`(point direction, normal tilt)`), inward normals tilted:
/// at most 6 contacts, so never frictionless closure (that needs 7), where μ* would be set by
/// MARGIN_TOLERANCE against solver noise in s* rather than by the geometry.
fn tilted_sphere_contacts() -> impl Strategy<Value = Vec<Contact>> {
    let contact = (
        prop::array::uniform3(-1.0..1.0f64),
        prop::array::uniform3(-0.3..0.3f64),
    )
        .prop_filter("a direction", |(p, _)| Vector3::from(*p).norm() > 0.1)
        .prop_map(|(p, tilt)| {
            let p = Vector3::from(p).normalize();
            Contact {
                point: Point3::from(p),
                normal: (-p + Vector3::from(tilt)).normalize(),
            }
        });
    prop::collection::vec(contact, 3..=6)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// μ* is the infimum of the μ at which `force_closure` holds: false just below (unless μ* is
    /// about MARGIN_TOLERANCE, its floor), true just above, and `None` exactly when there is no
    /// closure at MAX_FRICTION_SEARCHED.
    #[test]
    fn min_friction_is_the_infimum_of_closure(contacts in tilted_sphere_contacts()) {
        match min_friction(&contacts, &unit_scaling()).unwrap() {
            Some(mu_star) => {
                prop_assert!(mu_star > 0.0 && mu_star <= MAX_FRICTION_SEARCHED);
                if mu_star > 1e-6 {
                    prop_assert!(!closes_at(&contacts, mu_star * (1.0 - 1e-3)), "μ* = {}", mu_star);
                }
                prop_assert!(closes_at(&contacts, mu_star * (1.0 + 1e-3)), "μ* = {}", mu_star);
            }
            None => prop_assert!(!closes_at(&contacts, MAX_FRICTION_SEARCHED)),
        }
    }
}

#[test]
fn two_contacts_never_reach_closure() {
    // Antipodal pair: the best two-finger grasp, yet torque about the line joining the contacts
    // needs a third contact.
    let contacts = [
        Contact {
            point: Point3::new(0.0, 0.0, 1.0),
            normal: Vector3::new(0.0, 0.0, -1.0),
        },
        Contact {
            point: Point3::new(0.0, 0.0, -1.0),
            normal: Vector3::new(0.0, 0.0, 1.0),
        },
    ];
    for mu in [0.5, 5.0, 100.0] {
        let params = QualityParams {
            mu,
            ..QualityParams::default()
        };
        let report = evaluate_contacts(&contacts, &params).unwrap();
        assert_eq!(report.rank, 5);
        assert!(!report.force_closure, "μ = {mu}");
        assert_eq!(report.min_friction, None);
        // Squeezing is still possible: the margin is finite (= μ, no tangential force needed).
        assert!((report.margin - mu).abs() < 1e-6);
        assert!(report.epsilon_q1 <= 0.0);
    }
}

/// The fixture box's dimensions (m): 0.06 × 0.04 × 0.10, centred on the origin.
const BOX_HALF: [f64; 3] = [0.03, 0.02, 0.05];

fn box_scaling() -> WrenchScaling {
    WrenchScaling {
        torque_origin: Point3::origin(),
        characteristic_length: Vector3::from(BOX_HALF).norm(),
    }
}

#[test]
fn antipodal_pair_plus_top_contact_on_box() {
    // Pair on the ±x faces, third contact on the +z face. The pair alone cannot resist torque
    // about x (rank 5). The top contact adds that torque through its own friction and is
    // balanced by the pair's friction, so the set is force closure for every μ > 0 but needs
    // friction to be: with normal forces (N, N, c), 2N + c = 3, the symmetric optimum balances
    // μN − c/2 = μc, giving s*(μ) = 3μ² / (1 + 3μ) (μ = 0.6: 27/70), and μ* = 0.
    let pair = [
        Contact {
            point: Point3::new(BOX_HALF[0], 0.0, 0.0),
            normal: Vector3::new(-1.0, 0.0, 0.0),
        },
        Contact {
            point: Point3::new(-BOX_HALF[0], 0.0, 0.0),
            normal: Vector3::new(1.0, 0.0, 0.0),
        },
    ];
    let top = Contact {
        point: Point3::new(0.0, 0.0, BOX_HALF[2]),
        normal: Vector3::new(0.0, 0.0, -1.0),
    };
    let params = QualityParams {
        mu: 0.6,
        scaling: box_scaling(),
        ..QualityParams::default()
    };
    let pair_report = evaluate_contacts(&pair, &params).unwrap();
    assert_eq!(pair_report.rank, 5);
    assert!(!pair_report.force_closure);

    let triple = [pair[0], pair[1], top];
    let report = evaluate_contacts(&triple, &params).unwrap();
    assert_eq!(report.rank, 6);
    assert!(report.force_closure);
    assert!(
        (report.margin - 27.0 / 70.0).abs() < 1e-6,
        "s* = {}",
        report.margin
    );
    for mu in [0.1, 0.3, 1.0] {
        let s = force_closure_margin(&triple, mu, &box_scaling()).unwrap();
        assert!(
            (s - 3.0 * mu * mu / (1.0 + 3.0 * mu)).abs() < 1e-6,
            "μ = {mu}"
        );
    }
    // s* > 0 for every μ > 0, so closure starts where s* reaches MARGIN_TOLERANCE: μ* ≈ 1.8e-4.
    let mu_star = report.min_friction.unwrap();
    assert!(mu_star < 1e-3, "μ* = {mu_star}");
    assert!(report.epsilon_q1 > 0.0);

    // Moving the top contact off the centre line towards +y leaves the pair's torque balance
    // intact but the top contact's normal force now twists the object about x, so more
    // friction is needed: the margin falls.
    let off_centre = Contact {
        point: Point3::new(0.0, 0.015, BOX_HALF[2]),
        ..top
    };
    let shifted = evaluate_contacts(&[pair[0], pair[1], off_centre], &params).unwrap();
    assert!(shifted.margin < report.margin);
}

fn random_sphere_contacts(rng: &mut ChaCha8Rng, count: usize) -> Vec<Contact> {
    (0..count)
        .map(|_| {
            let p = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize();
            // Inward normals tilted a little, as a hand's contacts would be.
            let tilt = Vector3::new(
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
            );
            Contact {
                point: Point3::from(p * 0.05),
                normal: (-p + tilt).normalize(),
            }
        })
        .collect()
}

#[test]
fn simplex_check_agrees_with_margin_verdict() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let scaling = WrenchScaling {
        torque_origin: Point3::origin(),
        characteristic_length: 0.05,
    };
    let params = QualityParams {
        mu: 0.5,
        scaling,
        ..QualityParams::default()
    };
    let (mut closed, mut open) = (0, 0);
    while closed + open < 24 {
        let count = rng.random_range(2..6);
        let contacts = random_sphere_contacts(&mut rng, count);
        let report = evaluate_contacts(&contacts, &params).unwrap();
        if report.margin.abs() < 1e-3 {
            continue; // too close to the boundary for two solvers to agree on
        }
        let simplex = simplex_force_closure(&contacts, params.mu, &scaling).unwrap();
        assert_eq!(simplex, report.force_closure, "{contacts:?}: {report:?}");
        // Q1's inscribed polyhedral cones are stricter than the circular cones.
        if report.epsilon_q1 > 1e-9 {
            assert!(report.force_closure, "{report:?}");
        }
        if report.force_closure {
            closed += 1;
        } else {
            open += 1;
        }
    }
    assert!(closed >= 3 && open >= 3, "closed {closed}, open {open}");
}

fn four_finger_grasp() -> Vec<Contact> {
    let points = [
        Vector3::new(0.04, 0.01, 0.0),
        Vector3::new(-0.035, 0.02, 0.01),
        Vector3::new(0.0, -0.04, 0.01),
        Vector3::new(0.01, 0.0, 0.04),
    ];
    points
        .iter()
        .map(|p| Contact {
            point: Point3::from(*p),
            normal: -p.normalize(),
        })
        .collect()
}

fn four_finger_scaling() -> WrenchScaling {
    WrenchScaling {
        torque_origin: Point3::origin(),
        characteristic_length: 0.04,
    }
}

#[test]
fn q1_is_invariant_to_rotating_contacts_and_frames() {
    let contacts = four_finger_grasp();
    let scaling = four_finger_scaling();
    let frames: Vec<_> = contacts
        .iter()
        .map(|c| friction_cone_frame(&c.normal.normalize()))
        .collect();
    let reference = ferrari_canny_in_frames(&contacts, &frames, 0.6, 8, &scaling).unwrap();
    assert!(reference.epsilon > 0.0);
    let default_frames = ferrari_canny(&contacts, 0.6, 8, &scaling).unwrap();
    assert_eq!(default_frames, reference);
    for axis_angle in [
        Vector3::new(0.3, -1.1, 0.7),
        Vector3::new(std::f64::consts::PI, 0.0, 0.0),
        Vector3::new(0.0, 2.0, -0.5),
    ] {
        let rotation = Rotation3::new(axis_angle);
        let rotated: Vec<_> = contacts
            .iter()
            .map(|c| Contact {
                point: rotation * c.point,
                normal: rotation * c.normal,
            })
            .collect();
        let rotated_frames: Vec<_> = frames
            .iter()
            .map(|(t1, t2)| (rotation * t1, rotation * t2))
            .collect();
        let q1 = ferrari_canny_in_frames(&rotated, &rotated_frames, 0.6, 8, &scaling).unwrap();
        assert!((q1.epsilon - reference.epsilon).abs() < 1e-9 * reference.epsilon.max(1.0));
        assert!((q1.hull_volume - reference.hull_volume).abs() < 1e-9 * reference.hull_volume);
        // With each contact's default frame the 8-edge cones turn about their normals, which
        // moves ε by the order of the octagon's approximation error (its inscribed circle is
        // cos(π/8) of the cone's); that fraction serves as the tolerance.
        let default = ferrari_canny(&rotated, 0.6, 8, &scaling).unwrap();
        let bound = 1.0 - (std::f64::consts::PI / 8.0).cos();
        assert!((default.epsilon - reference.epsilon).abs() <= bound * reference.epsilon);
    }
}

#[test]
fn q1_and_volume_grow_with_friction() {
    let contacts = four_finger_grasp();
    let scaling = four_finger_scaling();
    let mut previous = ferrari_canny(&contacts, 0.05, 8, &scaling).unwrap();
    for mu in [0.1, 0.2, 0.4, 0.6, 0.8, 1.0, 1.5] {
        let q1 = ferrari_canny(&contacts, mu, 8, &scaling).unwrap();
        assert!(q1.epsilon >= previous.epsilon - 1e-12, "μ = {mu}");
        assert!(q1.hull_volume > previous.hull_volume, "μ = {mu}");
        previous = q1;
    }
    assert!(previous.epsilon > 0.0);
}

#[test]
fn hull_metrics_of_a_cube_are_its_half_width_and_volume() {
    // The 64 vertices of [-1, 1]⁶: every facet is at distance 1, the volume is 2⁶ (to the
    // ~1e-10 relative that Qhull's joggled input allows).
    let cube: Vec<Vector6<f64>> = (0..64u32)
        .map(|bits| Vector6::from_fn(|i, _| if bits >> i & 1 == 1 { 1.0 } else { -1.0 }))
        .collect();
    let q1 = wrench_hull_metrics(&cube).unwrap();
    assert!((q1.epsilon - 1.0).abs() < 1e-9, "ε = {}", q1.epsilon);
    assert!(
        (q1.hull_volume - 64.0).abs() < 1e-6,
        "volume = {}",
        q1.hull_volume
    );
    // Shifted by 1.5 along the first axis the origin is 0.5 outside the facet x₁ = 0.5.
    let shifted: Vec<_> = cube.iter().map(|w| w + Vector6::x() * 1.5).collect();
    let q1 = wrench_hull_metrics(&shifted).unwrap();
    assert!((q1.epsilon + 0.5).abs() < 1e-9, "ε = {}", q1.epsilon);
    assert!((q1.hull_volume - 64.0).abs() < 1e-6);
    // A cube flat in the sixth coordinate has no 6-D volume.
    let flat: Vec<_> = cube
        .iter()
        .map(|w| Vector6::new(w[0], w[1], w[2], w[3], w[4], 0.0))
        .collect();
    let q1 = wrench_hull_metrics(&flat).unwrap();
    assert_eq!((q1.epsilon, q1.hull_volume), (0.0, 0.0));
}

#[test]
fn coincident_contacts_are_degenerate_not_errors() {
    let point = Point3::new(0.01, 0.02, 0.03);
    let contacts: Vec<_> = [
        Vector3::new(1.0, 0.0, 0.0),
        Vector3::new(-1.0, 0.1, 0.0),
        Vector3::new(0.0, 1.0, -0.2),
        Vector3::new(0.0, -1.0, 0.0),
    ]
    .iter()
    .map(|n| Contact { point, normal: *n })
    .collect();
    let report = evaluate_contacts(&contacts, &QualityParams::default()).unwrap();
    assert!(!report.force_closure);
    assert_eq!(report.rank, 3);
    assert_eq!(report.epsilon_q1, 0.0);
    assert_eq!(report.hull_volume, 0.0);
    assert_eq!(report.min_friction, None);

    // All normals equal too: no squeezing equilibrium at all, margin −∞ (null in JSON).
    let same: Vec<_> = (0..3)
        .map(|_| Contact {
            point,
            normal: Vector3::z(),
        })
        .collect();
    let report = evaluate_contacts(&same, &QualityParams::default()).unwrap();
    assert!(!report.force_closure);
    assert_eq!(report.margin, f64::NEG_INFINITY);
    let json = serde_json::to_value(&report).unwrap();
    assert!(json["margin"].is_null() && json["min_friction"].is_null());
    let back: QualityReport = serde_json::from_value(json).unwrap();
    assert_eq!(back, report);

    // One contact is valid input, never closure.
    let single = evaluate_contacts(&same[..1], &QualityParams::default()).unwrap();
    assert!(!single.force_closure);
    assert_eq!(single.rank, 3);
}

#[test]
fn valid_degenerate_sets_always_give_a_report() {
    // Coincident, collinear and coplanar contacts with random normals, 1 to 8 of them: every
    // one is valid input, so every one must give a report (never an error), and a set without
    // six independent wrench directions is never force closure.
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let direction = |rng: &mut ChaCha8Rng| {
        Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        )
    };
    for trial in 0..60 {
        let count = 1 + trial % 8;
        let anchor = direction(&mut rng) * 0.05;
        let axis = direction(&mut rng).normalize();
        let other = axis.cross(&direction(&mut rng)).normalize();
        let contacts: Vec<_> = (0..count)
            .map(|k| {
                let t = rng.random_range(-0.05..0.05);
                let u = rng.random_range(-0.05..0.05);
                let offset = match trial % 3 {
                    0 => Vector3::zeros(),
                    1 => axis * t,
                    _ => axis * t + other * u,
                };
                // Every other set reuses one normal for all contacts.
                let normal = if trial % 2 == 0 && k > 0 {
                    axis
                } else {
                    direction(&mut rng)
                };
                Contact {
                    point: Point3::from(anchor + offset),
                    normal,
                }
            })
            .collect();
        let report = evaluate_contacts(
            &contacts,
            &QualityParams {
                scaling: WrenchScaling {
                    torque_origin: Point3::origin(),
                    characteristic_length: 0.05,
                },
                ..QualityParams::default()
            },
        )
        .unwrap_or_else(|e| panic!("trial {trial}: {e}"));
        if report.rank < 6 {
            assert!(!report.force_closure, "trial {trial}: {report:?}");
            assert_eq!(report.min_friction, None);
        }
        if trial % 3 == 0 {
            assert!(report.rank <= 3 && report.hull_volume == 0.0, "{report:?}");
        }
    }
}

#[test]
fn bad_inputs_name_the_contact() {
    let good = latitude_triple(0.3);
    let params = QualityParams::default();
    let expect_error = |contacts: &[Contact], params: &QualityParams, needle: &str| {
        let err = evaluate_contacts(contacts, params).unwrap_err();
        assert_eq!(err.kind, ErrorKind::InvalidArgument);
        assert!(
            err.message.contains(needle),
            "{:?} lacks {needle:?}",
            err.message
        );
    };
    expect_error(&[], &params, "at least 1 contact");
    let mut zero_normal = good.clone();
    zero_normal[1].normal = Vector3::zeros();
    expect_error(&zero_normal, &params, "contact 1: normal");
    let mut nan_normal = good.clone();
    nan_normal[2].normal = Vector3::new(f64::NAN, 0.0, 1.0);
    expect_error(&nan_normal, &params, "contact 2: normal");
    let mut bad_point = good.clone();
    bad_point[0].point = Point3::new(0.0, f64::INFINITY, 0.0);
    expect_error(&bad_point, &params, "contact 0: point");
    for mu in [-0.1, f64::NAN, f64::INFINITY] {
        let p = QualityParams { mu, ..params };
        expect_error(&good, &p, "friction coefficient");
    }
    for edges in [2, 257, 20_000_000_000] {
        let p = QualityParams { edges, ..params };
        expect_error(&good, &p, "need 3 to 256 edges");
    }
    for characteristic_length in [0.0, 1e-300, 1e300, f64::NAN] {
        let p = QualityParams {
            scaling: WrenchScaling {
                characteristic_length,
                ..WrenchScaling::default()
            },
            ..params
        };
        expect_error(&good, &p, "characteristic length");
    }
    // A finite but absurd lever arm: refused naming the contact, where it overflowed the hull.
    let mut far_point = good.clone();
    far_point[1].point = Point3::new(1e300, 0.0, 0.0);
    expect_error(
        &far_point,
        &params,
        "contact 1: point [1e300, 0.0, 0.0] is 1e300",
    );
    // The bound is in characteristic lengths: the same set scaled by 100 with L scaled alike
    // is the same grasp and is scored.
    let scaled: Vec<Contact> = good
        .iter()
        .map(|c| Contact {
            point: Point3::from(c.point.coords * 100.0),
            normal: c.normal,
        })
        .collect();
    let p = QualityParams {
        scaling: WrenchScaling {
            characteristic_length: 100.0 * params.scaling.characteristic_length,
            ..WrenchScaling::default()
        },
        ..params
    };
    let (unscaled, rescaled) = (
        evaluate_contacts(&good, &params).unwrap(),
        evaluate_contacts(&scaled, &p).unwrap(),
    );
    assert!((unscaled.margin - rescaled.margin).abs() < 1e-9);
}

#[test]
fn json_input_and_report_keys() {
    let input: ContactsInput = serde_json::from_str(
        r#"{"contacts": [
            {"point": [0.9397, 0.0, 0.342], "normal": [-0.9397, 0.0, -0.342]},
            {"point": [-0.4698, 0.8138, 0.342], "normal": [0.4698, -0.8138, -0.342]},
            {"point": [-0.4698, -0.8138, 0.342], "normal": [0.4698, 0.8138, -0.342]}
        ], "characteristic_length": 1.0}"#,
    )
    .unwrap();
    assert_eq!(input.characteristic_length, Some(1.0));
    let report = evaluate_contacts(&input.to_contacts(), &QualityParams::default()).unwrap();
    assert!(report.force_closure);
    let json = serde_json::to_value(&report).unwrap();
    let mut keys: Vec<_> = json.as_object().unwrap().keys().cloned().collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "epsilon_q1",
            "fc_estimate",
            "fc_estimate_terms",
            "force_closure",
            "hull_volume",
            "margin",
            "min_friction",
            "rank"
        ]
    );
    assert!(
        serde_json::from_str::<ContactsInput>(r#"{"contacts": [{"point": [0,0,0]}]}"#).is_err()
    );
}

/// The unit sphere's inward normal field at `p` and its Jacobian ∂n/∂p = −(I − n̂n̂ᵀ)/|p|.
fn sphere_normal_field(p: &Point3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
    let radius = p.coords.norm();
    let outward = p.coords / radius;
    (
        -outward,
        -(Matrix3::identity() - outward * outward.transpose()) / radius,
    )
}

/// s*(θ) = μ − tan θ for the latitude triple, so moving all three contacts up the sphere (with
/// their normals) changes s* at −sec²θ per radian: the dual gradient, summed along the
/// latitude tangents, must give it.
#[test]
fn margin_gradient_matches_the_latitude_closed_form() {
    for degrees in [10.0_f64, 25.0, 40.0] {
        let theta = degrees.to_radians();
        let contacts = latitude_triple(theta);
        let jacobians: Vec<Matrix3<f64>> = contacts
            .iter()
            .map(|c| sphere_normal_field(&c.point).1)
            .collect();
        let mut gradient = vec![Vector3::zeros(); 3];
        let mu = 0.8;
        let s = force_closure_margin_gradient(
            &contacts,
            Some(&jacobians),
            mu,
            &unit_scaling(),
            &mut gradient,
        )
        .unwrap();
        assert!((s - (mu - theta.tan())).abs() < 1e-6);
        let rate: f64 = contacts
            .iter()
            .zip(&gradient)
            .map(|(c, g)| {
                let p = c.point.coords;
                // d p / dθ at fixed longitude on the unit sphere.
                let up = Vector3::new(
                    -theta.sin() * p.x / theta.cos(),
                    -theta.sin() * p.y / theta.cos(),
                    theta.cos(),
                );
                g.dot(&up)
            })
            .sum();
        let expected = -1.0 / theta.cos().powi(2);
        assert!(
            (rate - expected).abs() < 1e-5,
            "θ = {degrees}°: ds*/dθ = {rate}, expected {expected}"
        );
    }
}

/// Central differences of s* agree with the dual gradient on random grasps of four contacts
/// (the null-space form of the programme) and nine (the sparse form),
/// with fixed normals (points' share alone) and with normals following the sphere (the
/// normals' share through their Jacobians), torques scaled about an off-centre origin.
#[test]
fn margin_gradient_matches_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let scaling = WrenchScaling {
        torque_origin: Point3::new(0.004, -0.003, 0.002),
        characteristic_length: 0.05,
    };
    let mu = 0.6;
    let margin = |contacts: &[Contact]| force_closure_margin(contacts, mu, &scaling).unwrap();
    let h = 1e-6;
    let mut checked = 0;
    while checked < 12 {
        // Four contacts, as synthesis uses, and nine, which the sparse form of the
        // programme solves (a squeeze's patches).
        let count = if checked % 2 == 0 { 4 } else { 9 };
        let contacts = random_sphere_contacts(&mut rng, count);
        if margin(&contacts) < 0.05 {
            continue;
        }
        checked += 1;
        for follow_sphere in [false, true] {
            let on_sphere = |contacts: &mut [Contact]| {
                if follow_sphere {
                    for c in contacts.iter_mut() {
                        // The sphere of radius 0.05 the points lie on: same field, scaled.
                        let (n, _) = sphere_normal_field(&Point3::from(c.point.coords / 0.05));
                        c.normal = n;
                    }
                }
            };
            let mut base = contacts.clone();
            on_sphere(&mut base);
            let jacobians: Vec<Matrix3<f64>> = base
                .iter()
                .map(|c| sphere_normal_field(&Point3::from(c.point.coords / 0.05)).1 / 0.05)
                .collect();
            let mut gradient = vec![Vector3::zeros(); count];
            force_closure_margin_gradient(
                &base,
                follow_sphere.then_some(&jacobians[..]),
                mu,
                &scaling,
                &mut gradient,
            )
            .unwrap();
            for (i, dual) in gradient.iter().enumerate() {
                for (axis, &dual) in dual.iter().enumerate() {
                    let shifted = |sign: f64| {
                        let mut moved = base.clone();
                        moved[i].point[axis] += sign * h;
                        on_sphere(&mut moved);
                        margin(&moved)
                    };
                    let numeric = (shifted(1.0) - shifted(-1.0)) / (2.0 * h);
                    assert!(
                        (numeric - dual).abs() < 1e-3 * (1.0 + numeric.abs()),
                        "set {checked}, sphere normals {follow_sphere}, contact {i}, axis {axis}: \
                         numeric {numeric}, dual {dual}"
                    );
                }
            }
        }
    }
}

/// No equilibrium (one contact): s* = −∞ and the gradient is zero, not garbage.
#[test]
fn margin_gradient_of_an_infeasible_set_is_zero() {
    let contacts = &latitude_triple(0.3)[..1];
    let mut gradient = vec![Vector3::new(1.0, 1.0, 1.0)];
    let s =
        force_closure_margin_gradient(contacts, None, 0.6, &unit_scaling(), &mut gradient).unwrap();
    assert_eq!(s, f64::NEG_INFINITY);
    assert_eq!(gradient[0], Vector3::zeros());
    let mut short = vec![];
    assert!(
        force_closure_margin_gradient(contacts, None, 0.6, &unit_scaling(), &mut short).is_err()
    );
}

/// Further equalities on the margin programme's forces: on three contacts 120° apart on the
/// equator, balance leaves every vertical force equal and summing to zero, so "contact 0
/// pushes up by 0.1 N" has no solution and "by 0 N" leaves the optimum (s* = μ, normal forces
/// 1 N); "contact 0 presses with 1.2 N" is met exactly, still balanced, at a margin below μ
/// (the others' unequal share needs tangential force).
#[test]
fn margin_forces_meet_further_equalities_or_none() {
    let contacts = latitude_triple(0.0);
    let mu = 0.5;
    let scaling = unit_scaling();
    let row = |entries: &[(usize, f64)]| {
        let mut m = DMatrix::zeros(1, 9);
        for &(c, v) in entries {
            m[(0, c)] = v;
        }
        m
    };
    let up = row(&[(2, 1.0)]);
    assert!(
        margin_forces_constrained(&contacts, mu, &scaling, &on(&up, 0.1))
            .unwrap()
            .is_none()
    );
    let (level, _) = margin_forces_constrained(&contacts, mu, &scaling, &on(&up, 0.0))
        .unwrap()
        .unwrap();
    let free = margin_forces(&contacts, mu, &scaling).unwrap().unwrap();
    assert!((level.margin - mu).abs() < 1e-6 && (free.margin - mu).abs() < 1e-6);
    for (f, c) in level.forces.iter().zip(&contacts) {
        assert!((f.dot(&c.normal) - 1.0).abs() < 1e-6, "{f:?}");
    }
    let n0 = &contacts[0].normal;
    let pressing = row(&[(0, n0.x), (1, n0.y), (2, n0.z)]);
    let (unequal, _) = margin_forces_constrained(&contacts, mu, &scaling, &on(&pressing, 1.2))
        .unwrap()
        .unwrap();
    assert!((unequal.forces[0].dot(n0) - 1.2).abs() < 1e-7);
    let stacked = DVector::from_iterator(9, unequal.forces.iter().flat_map(|f| f.iter().copied()));
    let points: Vec<Point3<f64>> = contacts.iter().map(|c| c.point).collect();
    let wrench = grasp_matrix(&points, &scaling) * stacked;
    assert!(wrench.norm() < 1e-7, "net wrench {wrench:?}");
    assert!(
        unequal.margin > 0.0 && unequal.margin < mu - 1e-3,
        "s* = {}",
        unequal.margin
    );
    let mismatched = DMatrix::zeros(1, 6);
    assert!(margin_forces_constrained(&contacts, mu, &scaling, &on(&mismatched, 0.0)).is_err());
}

/// Extra unknowns in the equalities: "contact 0's normal force plus x is 1.2 N" with x ≥ 0
/// only bounds that force by 1.2 N, so the free optimum stands (s* = μ, 1 N each) with
/// x = 0.2; with x ≤ 0 (its column negated) the force is held at 1.2 N or more, and the best
/// margin is the one of exactly 1.2 N; "contact 0 pushes up by 0.1 N plus a free x" is
/// feasible, with x = 0.1.
#[test]
fn further_equalities_with_signed_unknowns() {
    let contacts = latitude_triple(0.0);
    let mu = 0.5;
    let scaling = unit_scaling();
    let n0 = contacts[0].normal;
    let mut pressing = DMatrix::zeros(1, 9);
    for a in 0..3 {
        pressing[(0, a)] = n0[a];
    }
    let with_unknown =
        |forces: &DMatrix<f64>, column: f64, nonnegative: bool, rhs: f64| ForceEqualities {
            forces: forces.clone(),
            unknowns: DMatrix::from_element(1, 1, column),
            nonnegative: vec![nonnegative],
            rhs: vec![rhs],
        };
    let (at_most, x) = margin_forces_constrained(
        &contacts,
        mu,
        &scaling,
        &with_unknown(&pressing, 1.0, true, 1.2),
    )
    .unwrap()
    .unwrap();
    assert!(
        (at_most.margin - mu).abs() < 1e-6,
        "s* = {}",
        at_most.margin
    );
    assert!((x[0] - 0.2).abs() < 1e-6, "x = {x:?}");
    let (at_least, x) = margin_forces_constrained(
        &contacts,
        mu,
        &scaling,
        &with_unknown(&pressing, -1.0, true, 1.2),
    )
    .unwrap()
    .unwrap();
    let (exactly, _) = margin_forces_constrained(&contacts, mu, &scaling, &on(&pressing, 1.2))
        .unwrap()
        .unwrap();
    assert!(at_least.forces[0].dot(&n0) >= 1.2 - 1e-7);
    assert!(
        (at_least.margin - exactly.margin).abs() < 1e-6 && exactly.margin < mu - 1e-3,
        "s* {} against {} at exactly 1.2 N",
        at_least.margin,
        exactly.margin
    );
    assert!(x[0] >= -1e-9);
    let mut up = DMatrix::zeros(1, 9);
    up[(0, 2)] = 1.0;
    let (free, x) =
        margin_forces_constrained(&contacts, mu, &scaling, &with_unknown(&up, 1.0, false, 0.1))
            .unwrap()
            .unwrap();
    assert!(
        (free.margin - mu).abs() < 1e-6 && (x[0] - 0.1).abs() < 1e-6,
        "{x:?}"
    );
    let unsigned = ForceEqualities {
        nonnegative: vec![],
        ..with_unknown(&up, 1.0, false, 0.1)
    };
    assert!(margin_forces_constrained(&contacts, mu, &scaling, &unsigned).is_err());
}

/// Equalities on the forces alone: `row · f = rhs`.
fn on(row: &DMatrix<f64>, rhs: f64) -> ForceEqualities {
    ForceEqualities::on_forces(row.clone(), vec![rhs])
}
