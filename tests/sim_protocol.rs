//! Determinism (rerun, 1 vs 2 threads), `drop`, protocol versions (v3's equilibrium end against
//! v2's full trials), output shape, parameters and cancellation.

mod sim_common;

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use holdfast::ErrorKind;
use holdfast::sim::{
    BodyParams, CURRENT_VERSION, ContactParams, Direction, EarlyEndParams, FailureReason,
    IntegrationParams, MotorParams, Phase, ProtocolKind, ProtocolParams, SqueezeParams,
    SqueezeSource, StabilityParams, StandIn, TrialEnd, validate_grasps,
};
use sim_common::*;

fn jaw_batch() -> Vec<holdfast::grasp::GraspRecord> {
    vec![
        grasp(&jaw_root(0.0), &[("left_finger_joint", 0.02)]),
        grasp(&jaw_root(0.0), &[("left_finger_joint", 0.01)]),
        grasp(&jaw_root(0.005), &[("left_finger_joint", 0.0199)]),
        grasp(&jaw_root(-0.05), &[("left_finger_joint", 0.02)]),
    ]
}

#[test]
fn results_are_identical_across_reruns_and_thread_counts() {
    let h = hand("parallel_jaw.urdf");
    let o = object("box.stl");
    let grasps = jaw_batch();
    let params = ProtocolParams::default();
    let in_pool = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| serde_json::to_string(&run(&h, &o, &grasps, &params)).unwrap())
    };
    let one = in_pool(1);
    assert_eq!(one, in_pool(1), "rerun differs");
    assert_eq!(one, in_pool(2), "1 vs 2 threads differ");
}

#[test]
fn batch_output_has_the_documented_shape_in_input_order() {
    let h = hand("parallel_jaw.urdf");
    let o = object("box.stl");
    let out = run(&h, &o, &jaw_batch(), &ProtocolParams::default());
    let reasons: Vec<_> = out.results.iter().map(|r| r.failure_reason).collect();
    assert_eq!(
        reasons,
        [
            None,
            Some(FailureReason::Penetration),
            None,
            Some(FailureReason::LostContact)
        ]
    );
    let s = &out.summary;
    assert_eq!(s.count, 4);
    assert_eq!(s.success_rate, 0.5);
    assert_eq!(s.per_direction_hold_rate["+x"], 0.5);
    assert_eq!(s.failure_reasons["penetration"], 1);
    assert_eq!(s.failure_reasons["lost_contact"], 1);
    // By phase: the pre-check refused one, the other had no force-carrying contact at the
    // squeeze's end.
    assert_eq!(
        s.failure_phases,
        [("precheck".to_string(), 1), ("squeeze".to_string(), 1)].into()
    );
    assert_eq!(s.penetration.rejected, 1);
    let json: serde_json::Value = serde_json::to_value(&out).unwrap();
    assert_eq!(json["protocol"]["name"], "six_axis_gravity");
    assert_eq!(json["protocol"]["version"], CURRENT_VERSION);
    assert_eq!(json["protocol"]["parameters"]["friction"], 0.6);
    let trial = &json["results"][0]["trials"][0];
    for key in [
        "direction",
        "displacement_m",
        "rotation_deg",
        "held",
        "steps",
        "ended",
    ] {
        assert!(trial.get(key).is_some(), "{key} missing in {trial}");
    }
    let contact = &json["results"][0]["contacts"][0];
    for key in ["link", "point", "normal", "normal_force_n"] {
        assert!(contact.get(key).is_some(), "{key} missing in {contact}");
    }
    assert!(
        json["results"][0]["metrics"]["force_closure"]
            .as_bool()
            .unwrap()
    );
    // Round trip.
    let back: holdfast::sim::ValidationOutput = serde_json::from_value(json).unwrap();
    assert_eq!(back.results.len(), 4);
}

/// v1 and v2 differ only in the step (1/240 s vs 1/120 s) and the contact prediction: the same
/// 1/960 s substep, the same verdicts on the jaw batch (a grasp, a penetration, a grasp 5 mm
/// off centre, a lost contact), v2 in half the steps; v3 only in the equilibrium end, which v1
/// and v2 do not have, v4 only in the bounded-drift end, which v1–v3 do not have, v5 only in
/// the cold release, v6 only in two solver passes per substep, v7 only in holding tendons, v8
/// only in soft-finger contacts, v10 only in driving the hand as its file says, v11 only in
/// driving tendons over coupled joints through their leader; each output names its version.
#[test]
fn protocol_versions_name_their_integration_and_agree_on_the_jaw_batch() {
    let v1 = ProtocolParams::named("six_axis_gravity/v1").unwrap();
    let v2 = ProtocolParams::named("six_axis_gravity/v2").unwrap();
    let v3 = ProtocolParams::named("six_axis_gravity/v3").unwrap();
    let v4 = ProtocolParams::named("six_axis_gravity/v4").unwrap();
    let v5 = ProtocolParams::named("six_axis_gravity/v5").unwrap();
    let v6 = ProtocolParams::named("six_axis_gravity/v6").unwrap();
    let v7 = ProtocolParams::named("six_axis_gravity/v7").unwrap();
    let v8 = ProtocolParams::named("six_axis_gravity/v8").unwrap();
    let v9 = ProtocolParams::named("six_axis_gravity/v9").unwrap();
    let v10 = ProtocolParams::named("six_axis_gravity/v10").unwrap();
    let v11 = ProtocolParams::named("six_axis_gravity/v11").unwrap();
    assert_eq!(CURRENT_VERSION, 11);
    assert_eq!(ProtocolParams::named("six_axis_gravity").unwrap(), v11);
    assert_eq!(v11, ProtocolParams::default());
    assert_eq!(
        v10,
        ProtocolParams {
            motors: MotorParams {
                implicit_coupled_tendons: false,
                ..v11.motors.clone()
            },
            ..v11.clone()
        }
    );
    assert!(v11.motors.implicit_coupled_tendons && v11.header().version == 11);
    assert!(!v10.motors.implicit_coupled_tendons);
    assert_eq!(
        v9,
        ProtocolParams {
            motors: MotorParams {
                file_actuation: false,
                ..v10.motors.clone()
            },
            integration: IntegrationParams {
                loop_solver_iterations: 0,
                loop_pgs_iterations: 0,
                ..v10.integration.clone()
            },
            ..v10.clone()
        }
    );
    assert!(v10.motors.file_actuation && v10.header().version == 10);
    assert!(!v9.motors.file_actuation && v9.header().version == 9);
    assert_eq!(
        v8,
        ProtocolParams {
            squeeze: SqueezeParams {
                record_squeeze: false,
                ..v9.squeeze.clone()
            },
            ..v9.clone()
        }
    );
    assert!(v9.squeeze.record_squeeze && v9.header().version == 9);
    assert!(!v8.squeeze.record_squeeze && v8.header().version == 8);
    assert_eq!(
        v7,
        ProtocolParams {
            contacts: ContactParams {
                torsional_friction_m: 0.0,
                ..v8.contacts.clone()
            },
            integration: IntegrationParams {
                solver_iterations: 8,
                solver_pgs_iterations: 2,
                ..v8.integration.clone()
            },
            ..v8.clone()
        }
    );
    assert!(v8.contacts.torsional_friction_m > 0.0 && v8.header().version == 8);
    assert_eq!(
        v6,
        ProtocolParams {
            motors: MotorParams {
                enforce_tendons: false,
                ..v7.motors.clone()
            },
            ..v7.clone()
        }
    );
    assert_eq!((v7.motors.enforce_tendons, v7.header().version), (true, 7));
    assert!(!v1.motors.enforce_tendons && !v5.motors.enforce_tendons);
    assert_eq!(
        v5,
        ProtocolParams {
            integration: IntegrationParams {
                solver_pgs_iterations: 1,
                ..v6.integration.clone()
            },
            ..v6.clone()
        }
    );
    assert_eq!(
        (v6.integration.solver_pgs_iterations, v6.header().version),
        (2, 6)
    );
    assert_eq!(
        v4,
        ProtocolParams {
            squeeze: SqueezeParams {
                release_cold_start: false,
                ..v5.squeeze.clone()
            },
            stability: StabilityParams {
                max_object_speed_m_s: 0.0,
                ..v5.stability.clone()
            },
            ..v5.clone()
        }
    );
    assert_eq!(v5.header().version, 5);
    assert!(
        !v1.squeeze.release_cold_start
            && !v2.squeeze.release_cold_start
            && !v3.squeeze.release_cold_start
    );
    assert_eq!(
        v3,
        ProtocolParams {
            early_ends: EarlyEndParams {
                drift_window_s: 0.0,
                ..v4.early_ends.clone()
            },
            ..v4.clone()
        }
    );
    assert_eq!((v4.drift_window_steps(), v4.header().version), (24, 4));
    assert_eq!(
        (
            v1.early_ends.drift_window_s,
            v2.early_ends.drift_window_s,
            v3.early_ends.drift_window_s
        ),
        (0.0, 0.0, 0.0)
    );
    assert_eq!(
        (v1.early_ends.rest_window_s, v2.early_ends.rest_window_s),
        (0.0, 0.0)
    );
    assert_eq!(
        v2,
        ProtocolParams {
            early_ends: EarlyEndParams {
                rest_window_s: 0.0,
                ..v3.early_ends.clone()
            },
            ..v3.clone()
        }
    );
    assert_eq!(v3.rest_window_steps(), 6);
    assert_eq!(v3.header().version, 3);
    assert_eq!(
        (v1.integration.dt_s, v1.integration.solver_iterations),
        (1.0 / 240.0, 4)
    );
    assert_eq!(
        (
            v1.contacts.prediction_distance_m,
            v1.contacts.ccd_prediction_m
        ),
        (0.02, 0.0)
    );
    let substep = |p: &ProtocolParams| p.integration.dt_s / p.integration.solver_iterations as f64;
    assert!((substep(&v1) - substep(&v2)).abs() < 1e-15);
    assert_eq!((v1.header().version, v2.header().version), (1, 2));
    let drop_v1 = ProtocolParams::named("drop/v1").unwrap();
    assert_eq!(drop_v1.protocol, ProtocolKind::Drop);
    assert_eq!(drop_v1.header().version, 1);
    for bad in [
        "six_axis_gravity/v12",
        "six_axis_gravity/v0",
        "six_axis_gravity/",
        "drop/2",
        "shake/v1",
    ] {
        let err = ProtocolParams::named(bad).unwrap_err();
        assert!(err.message.contains(bad), "{bad}: {}", err.message);
    }
    assert!(ProtocolParams::for_version(ProtocolKind::Drop, 12).is_err());

    let h = hand("parallel_jaw.urdf");
    let o = object("box.stl");
    let grasps = jaw_batch();
    let (out1, out2) = (run(&h, &o, &grasps, &v1), run(&h, &o, &grasps, &v2));
    let verdicts = |out: &holdfast::sim::ValidationOutput| {
        out.results
            .iter()
            .map(|r| (r.success, r.failure_reason))
            .collect::<Vec<_>>()
    };
    assert_eq!(verdicts(&out1), verdicts(&out2));
    assert_eq!(out1.summary.total_steps, 2 * out2.summary.total_steps);
    let moved = |out: &holdfast::sim::ValidationOutput| {
        out.results[0]
            .trials
            .iter()
            .map(|t| t.displacement_m)
            .fold(0.0, f64::max)
    };
    assert!(moved(&out1) < 2e-3 && moved(&out2) < 2e-3);
}

/// From v9 `six_axis_gravity` squeezes to a record's `squeeze_joints` and says so; without
/// them, and in v8 with them, its rule gives the squeeze.
#[test]
fn a_record_with_a_squeeze_is_validated_with_it() {
    let jaw = hand("parallel_jaw.urdf");
    let boxed = object("box.stl");
    let plain = grasp(&jaw_root(0.0), &[("left_finger_joint", 0.02)]);
    let mut recorded = plain.clone();
    recorded.squeeze_joints = Some([("left_finger_joint".to_string(), 0.016)].into());
    let v9 = ProtocolParams::named("six_axis_gravity/v9").unwrap();
    let v8 = ProtocolParams::named("six_axis_gravity/v8").unwrap();
    let out = run(&jaw, &boxed, &[recorded.clone(), plain.clone()], &v9);
    let (own, rule) = (&out.results[0], &out.results[1]);
    assert_holds(own, "jaw/box with the record's squeeze");
    assert_eq!(own.squeeze_targets, [0.016, 0.016]);
    assert_eq!(own.squeeze_source, Some(SqueezeSource::Record));
    assert_holds(rule, "jaw/box by the rule");
    assert_eq!(rule.squeeze_source, Some(SqueezeSource::Rule));
    assert_ne!(rule.squeeze_targets, own.squeeze_targets);
    let old = &run(&jaw, &boxed, &[recorded], &v8).results[0];
    assert_eq!(old.squeeze_source, Some(SqueezeSource::Rule));
    assert_eq!(old.squeeze_targets, rule.squeeze_targets);
}

/// `drop` runs the held box for all 1000 steps, in v8 as in v2 (neither the equilibrium nor the
/// bounded-drift end applies to it), and drops the heavy box at its first violation.
#[test]
fn drop_protocol_holds_the_box_and_drops_the_heavy_one() {
    let h = hand("parallel_jaw.urdf");
    let o = object("box.stl");
    let g = grasp(&jaw_root(0.0), &[("left_finger_joint", 0.02)]);
    let params = ProtocolParams::for_protocol(ProtocolKind::Drop);
    assert_eq!(params, ProtocolParams::named("drop/v11").unwrap());
    let out = run(&h, &o, std::slice::from_ref(&g), &params);
    let r = &out.results[0];
    assert!(r.success, "{r:?}");
    assert_eq!(r.trials.len(), 1);
    assert_eq!(r.trials[0].direction, Direction::MinusZ);
    assert_eq!(r.trials[0].steps, 1000);
    assert_eq!(r.trials[0].ended, TrialEnd::FullTime);
    // drop/v7 is drop/v2 with the cold release, two solver passes and tendons held (the jaw
    // has none).
    let v2 = ProtocolParams {
        squeeze: SqueezeParams {
            release_cold_start: true,
            ..ProtocolParams::named("drop/v2").unwrap().squeeze.clone()
        },
        integration: IntegrationParams {
            solver_pgs_iterations: 2,
            ..ProtocolParams::named("drop/v2")
                .unwrap()
                .integration
                .clone()
        },
        motors: MotorParams {
            enforce_tendons: true,
            ..ProtocolParams::named("drop/v2").unwrap().motors.clone()
        },
        ..ProtocolParams::named("drop/v2").unwrap()
    };
    let drop_v7 = ProtocolParams::named("drop/v7").unwrap();
    assert_eq!(
        run(&h, &o, std::slice::from_ref(&g), &v2).results,
        run(&h, &o, std::slice::from_ref(&g), &drop_v7).results
    );
    let heavy = ProtocolParams {
        bodies: BodyParams {
            object_mass_kg: 10.0,
            ..params.bodies.clone()
        },
        ..params
    };
    let r = &run(&h, &o, &[g], &heavy).results[0];
    assert_eq!(r.failure_reason, Some(FailureReason::Slipped));
    assert_eq!(r.trials[0].ended, TrialEnd::Violated);
    assert!(r.trials[0].steps < 1000, "stops at the first violation");
}

#[test]
fn bad_parameters_and_protocol_names_are_refused_by_name() {
    let h = hand("parallel_jaw.urdf");
    let o = object("box.stl");
    let bench = ProtocolParams::named("dexgraspbench/v1").unwrap();
    let approach = |waypoints: usize, waypoint_s: f64| ProtocolParams {
        squeeze: SqueezeParams {
            approach_waypoints: waypoints,
            approach_waypoint_s: waypoint_s,
            ..bench.squeeze.clone()
        },
        ..bench.clone()
    };
    // 2 legs × 1000 waypoints × 5 ms = 10 s is the longest approach a request may ask for
    assert!(approach(1000, 0.005).validate().is_ok());
    for (params, field) in [
        (approach(0, 0.04), "approach_waypoints"),
        (approach(1001, 0.001), "approach_waypoints"),
        (approach(10, 0.6), "approach_waypoint_s"),
        (approach(1000, 0.0051), "approach_waypoint_s"),
        (
            ProtocolParams {
                integration: IntegrationParams {
                    dt_s: 0.0,
                    ..Default::default()
                },
                ..ProtocolParams::default()
            },
            "dt_s",
        ),
        (
            ProtocolParams {
                early_ends: EarlyEndParams {
                    rest_linear_speed_m_s: -0.001,
                    ..Default::default()
                },
                ..ProtocolParams::default()
            },
            "rest_linear_speed_m_s",
        ),
        (
            ProtocolParams {
                integration: IntegrationParams {
                    solver_pgs_iterations: 0,
                    ..Default::default()
                },
                ..ProtocolParams::default()
            },
            "solver_pgs_iterations",
        ),
        (
            ProtocolParams {
                contacts: ContactParams {
                    max_corrective_velocity_m_s: 0.0,
                    ..Default::default()
                },
                ..ProtocolParams::default()
            },
            "max_corrective_velocity_m_s",
        ),
    ] {
        let err =
            validate_grasps(&h, &o, &[], &params, &|_, _| {}, &AtomicBool::new(false)).unwrap_err();
        assert!(err.message.contains(field), "{field}: {}", err.message);
    }
    assert!(ProtocolKind::parse("drop/v1").is_ok());
    assert_eq!(
        ProtocolKind::parse("six_axis_gravity/v2").unwrap(),
        ProtocolKind::SixAxisGravity
    );
    let err = ProtocolKind::parse("shake").unwrap_err();
    assert!(err.message.contains("shake"));
    let unknown: Result<ProtocolParams, _> = serde_json::from_str(r#"{"frictoin": 1.0}"#);
    assert!(unknown.is_err(), "misspelt parameters are refused");
    let partial: ProtocolParams = serde_json::from_str(r#"{"friction": 1.0}"#).unwrap();
    assert_eq!(partial.bodies.object_mass_kg, 0.1);
    // An unknown joint names the grasp.
    let g = grasp(&jaw_root(0.0), &[("no_such_joint", 0.02)]);
    let err = validate_grasps(
        &h,
        &o,
        &[g],
        &ProtocolParams::default(),
        &|_, _| {},
        &AtomicBool::new(false),
    )
    .unwrap_err();
    assert!(
        err.message.starts_with("grasp 0:") && err.message.contains("no_such_joint"),
        "{}",
        err.message
    );
}

#[test]
fn progress_is_reported_and_cancellation_stops_the_batch() {
    let h = hand("parallel_jaw.urdf");
    let o = object("box.stl");
    let grasps = jaw_batch();
    let calls = AtomicUsize::new(0);
    let out = validate_grasps(
        &h,
        &o,
        &grasps,
        &ProtocolParams::default(),
        &|done, total| {
            assert!(done <= total && total == 4);
            calls.fetch_add(1, Ordering::Relaxed);
        },
        &AtomicBool::new(false),
    )
    .unwrap();
    assert_eq!(out.results.len(), 4);
    assert_eq!(calls.load(Ordering::Relaxed), 4);
    let cancel = AtomicBool::new(true);
    let err = validate_grasps(
        &h,
        &o,
        &grasps,
        &ProtocolParams::default(),
        &|_, _| {},
        &cancel,
    )
    .unwrap_err();
    assert_eq!(err.kind, ErrorKind::Cancelled);
}

/// A synthesized three-finger grasp of the box on which rapier3d 0.36.1 panics (a multibody
/// motor impulse clamped between NaN bounds) when stepped with 6 substeps of v5's one solver
/// pass per step: the batch
/// still returns, the grasp failing as `unstable_simulation`, and the same request gives the
/// same answer twice. With v5's 8 substeps of one solver pass its squeeze diverges instead:
/// link speeds go from about 20 m/s to 10¹⁰ m/s in one step and then overflow, while every
/// link stays within 10 cm (their poses follow bounded joint coordinates) and Rapier
/// quarantines nothing. The link speed check ends it as `unstable_simulation` in the squeeze
/// (before the check it was reported as `lost_contact`); with the speed limit off the overflow
/// still ends it there. In v6 and v7 (two solver passes) it does not diverge, and slips; with
/// the scissors' mimic held as a constraint (`constrain_couplings`) it diverges again.
#[test]
fn a_panic_or_a_diverging_squeeze_inside_rapier_is_an_unstable_simulation() {
    let h = hand("three_finger.urdf");
    let o = object("box.stl");
    let record = r#"{"grasps": [{"joints": {"finger_a_distal_joint": 0.5368469088264769,
        "finger_a_medial_joint": 0.7428053382527747, "finger_a_proximal_joint": 0.22600347531006507,
        "finger_b_distal_joint": 0.449985387005711, "finger_b_medial_joint": 0.5122992169149052,
        "finger_b_proximal_joint": -0.1288225947938057, "finger_b_scissor": -0.34774167578958637,
        "finger_c_distal_joint": 0.5579802556763855, "finger_c_medial_joint": 0.382418617924671,
        "finger_c_proximal_joint": 0.24012117653602327, "finger_c_scissor": 0.34774167578958637},
        "root": {"position": [-0.023095638777559678, 0.0255080923036914, -0.03614238189835851],
        "quat_wxyz": [0.5994883242637525, 0.6626028119702588, -0.3226430026260245, 0.3122062707522267]}}]}"#;
    let grasps = holdfast::grasp::parse_grasps(record).unwrap();
    let v5 = ProtocolParams::named("six_axis_gravity/v5").unwrap();
    let six = ProtocolParams {
        integration: IntegrationParams {
            solver_iterations: 6,
            ..v5.integration.clone()
        },
        ..v5.clone()
    };
    let out = run(&h, &o, &grasps, &six);
    let r = &out.results[0];
    assert_eq!(
        r.failure_reason,
        Some(FailureReason::UnstableSimulation),
        "{r:?}"
    );
    assert_eq!(out, run(&h, &o, &grasps, &six));
    let no_speed_limit = ProtocolParams {
        stability: StabilityParams {
            max_link_speed_m_s: 0.0,
            ..v5.stability.clone()
        },
        ..v5.clone()
    };
    for params in [v5, no_speed_limit] {
        let r = &run(&h, &o, &grasps, &params).results[0];
        assert_eq!(
            (r.failure_reason, r.failed_trial),
            (
                Some(FailureReason::UnstableSimulation),
                Some(Phase::Squeeze)
            ),
            "{r:?}"
        );
        assert!(
            r.steps < params.settle_steps() && r.contacts.is_empty(),
            "{r:?}"
        );
    }
    // v6's second solver pass keeps this squeeze from diverging (the grasp then slips: in the
    // release or in a trial, depending on the build's rounding); so does v7, the same for a
    // hand without tendons, and v8's four passes
    let v7 = ProtocolParams::named("six_axis_gravity/v7").unwrap();
    let r = &run(&h, &o, &grasps, &v7).results[0];
    assert_eq!(r.failure_reason, Some(FailureReason::Slipped), "{r:?}");
    let r = &run(&h, &o, &grasps, &ProtocolParams::default()).results[0];
    assert_ne!(
        r.failure_reason,
        Some(FailureReason::UnstableSimulation),
        "{r:?}"
    );
    // Holding the scissors' mimic as a constraint: the first substep's push out of the 2 mm
    // penetration swings finger b's scissor 0.13 rad past its limit (uncoupled too), the
    // coupling passes that to finger c, and the squeeze diverges again
    let constrained = ProtocolParams {
        motors: MotorParams {
            constrain_couplings: true,
            ..v7.motors.clone()
        },
        ..v7.clone()
    };
    let r = &run(&h, &o, &grasps, &constrained).results[0];
    assert_eq!(
        (r.failure_reason, r.failed_trial),
        (
            Some(FailureReason::UnstableSimulation),
            Some(Phase::Squeeze)
        ),
        "{r:?}"
    );
}

/// The anchors' protocols run by name (their parameters in `docs/anchor-protocols.md`), and a
/// known-good grasp holds under each while the hand 5 cm away from the object fails under
/// each: `dexgraspbench/v1` pushes the object away (10 m/s² × its mass) from a hand it never
/// touched, `dexgraspnet/v1` finds no hand–object contact after its 100 steps, and
/// `liu2021_drop/v1` lets it fall past 0.3 characteristic lengths. Which rule stood in for a
/// record's missing pregrasp and squeeze is reported, and a record's own are used.
#[test]
fn anchor_protocols_hold_a_known_grasp_and_fail_a_hand_that_misses() {
    let jaw = hand("parallel_jaw.urdf");
    let three = hand("three_finger.urdf");
    let (boxed, cylinder) = (object("box.stl"), object("cylinder.ply"));
    let jaw_grasp = |dz: f64| grasp(&jaw_root(dz), &[("left_finger_joint", 0.02)]);
    // dexgraspbench: the jaw on the box's ±y faces, its pregrasp and squeeze stood in for
    let bench = ProtocolParams::named("dexgraspbench/v1").unwrap();
    assert_eq!(
        (bench.protocol, bench.header().version),
        (ProtocolKind::DexGraspBench, 1)
    );
    let held = &run(&jaw, &boxed, &[jaw_grasp(0.0)], &bench).results[0];
    assert_holds(held, "dexgraspbench jaw/box");
    assert_eq!(
        held.stand_ins,
        [StandIn::SqueezeRule, StandIn::OpenedPregrasp]
    );
    // approach 2 × 10 waypoints × 5 steps, then 6 trials of 2 s at 8 ms
    assert_eq!(held.steps, 100 + 6 * 250);
    let mut recorded = jaw_grasp(0.0);
    recorded.pregrasp_joints = Some([("left_finger_joint".to_string(), 0.03)].into());
    recorded.squeeze_joints = Some([("left_finger_joint".to_string(), 0.017)].into());
    let own = &run(&jaw, &boxed, &[recorded], &bench).results[0];
    assert_holds(own, "dexgraspbench jaw/box with the record's approach");
    assert!(own.stand_ins.is_empty());
    assert_eq!(own.squeeze_targets, [0.017, 0.017]);
    let missed = &run(&jaw, &boxed, &[jaw_grasp(-0.05)], &bench).results[0];
    assert_eq!(
        missed.failure_reason,
        Some(FailureReason::Slipped),
        "{missed:?}"
    );
    assert!(
        missed
            .trials
            .iter()
            .all(|t| !t.held && t.displacement_m >= 0.05)
    );
    // dexgraspnet: the three-finger hand around the cylinder
    let net = ProtocolParams::named("dexgraspnet/v1").unwrap();
    let g = three_finger_cylinder_grasp(&three, &cylinder);
    let held = &run(&three, &cylinder, std::slice::from_ref(&g), &net).results[0];
    assert_holds(held, "dexgraspnet three_finger/cylinder");
    assert_eq!(held.stand_ins, [StandIn::SqueezeRule]);
    assert_eq!(held.steps, 6 * 200);
    let missed = &run(&jaw, &boxed, &[jaw_grasp(-0.05)], &net).results[0];
    assert_eq!(
        missed.failure_reason,
        Some(FailureReason::Slipped),
        "{missed:?}"
    );
    // every direction runs its 200 steps; the box falls onto the palm below it along −z, which
    // keeps a contact: only that direction holds
    assert!(missed.trials.iter().all(|t| t.steps == 200));
    let held: Vec<Direction> = missed
        .trials
        .iter()
        .filter(|t| t.held)
        .map(|t| t.direction)
        .collect();
    assert_eq!(held, [Direction::MinusZ], "{missed:?}");
    // liu2021_drop: a static hand holds what it cradles: the box standing on the jaw's palm
    let liu = ProtocolParams::named("liu2021_drop/v1").unwrap();
    let on_palm = jaw_grasp(0.03);
    let held = &run(&jaw, &boxed, std::slice::from_ref(&on_palm), &liu).results[0];
    assert!(held.success, "{held:?}");
    assert_eq!((held.trials.len(), held.steps), (1, 1000));
    assert!(held.trials[0].displacement_m < 0.003, "{held:?}");
    let missed = &run(&jaw, &boxed, &[jaw_grasp(-0.05)], &liu).results[0];
    assert_eq!(
        missed.failure_reason,
        Some(FailureReason::Slipped),
        "{missed:?}"
    );
    let limit = 0.3 * boxed.characteristic_length();
    assert!(missed.trials[0].displacement_m >= limit && missed.trials[0].steps < 1000);
}

/// Synthesis writes its squeeze for the validator's motors, friction and object mass: the
/// defaults of both agree, so the forces it computes are the ones the protocol's motors press.
#[test]
fn the_synthesized_squeeze_is_written_for_the_protocols_motors() {
    let squeeze = holdfast::synth::SqueezeParams::default();
    let protocol = ProtocolParams::default();
    let motors = &protocol.motors;
    assert_eq!(
        (
            squeeze.revolute_stiffness_nm_per_rad,
            squeeze.prismatic_stiffness_n_per_m,
            squeeze.revolute_max_torque_nm,
            squeeze.prismatic_max_force_n,
        ),
        (
            motors.revolute_stiffness_nm_per_rad,
            motors.prismatic_stiffness_n_per_m,
            motors.revolute_max_torque_nm,
            motors.prismatic_max_force_n,
        )
    );
    assert!(motors.use_file_effort_limits);
    assert_eq!(squeeze.friction, protocol.contacts.friction);
    assert_eq!(squeeze.object_mass_kg, protocol.bodies.object_mass_kg);
}

/// One jaw finger pressing one face of the box 1 mm, the other finger 2 cm off the opposite
/// face: the squeeze ends touching (the object is held), and the release pushes the box off
/// the finger, a few millimetres in its 0.1 s, far less than the 2 cm that would be a slip.
/// The grasp lost its contact in the release, and the summary says so.
#[test]
fn a_contact_the_release_lets_go_of_is_lost_in_the_release() {
    let h = hand("parallel_jaw.urdf");
    let o = object("box.stl");
    // The hand 1 cm along +y, open 3 cm: the right finger on the face y = −0.02 m.
    let shifted = nalgebra::Isometry3::translation(0.0, 0.01, 0.0) * jaw_root(0.0);
    let mut one_finger = grasp(&shifted, &[("left_finger_joint", 0.03)]);
    one_finger.squeeze_joints = Some(
        [("left_finger_joint".to_string(), 0.029)]
            .into_iter()
            .collect(),
    );
    let out = run(&h, &o, &[one_finger], &ProtocolParams::default());
    let r = &out.results[0];
    assert_eq!(r.failure_reason, Some(FailureReason::LostContact), "{r:?}");
    assert_eq!(r.failed_trial, Some(Phase::Release), "{r:?}");
    assert_eq!(
        out.summary.failure_phases["release"], 1,
        "{:?}",
        out.summary
    );
}

/// Grasps validated in ranges (the chunks several workers would run) give the results the
/// whole batch gives them, byte for byte: each grasp's world is its own.
#[test]
fn grasps_validated_in_ranges_match_the_whole_batch() {
    let h = hand("parallel_jaw.urdf");
    let o = object("box.stl");
    let grasps = jaw_batch();
    let params = ProtocolParams::default();
    let whole = run(&h, &o, &grasps, &params);
    let mut joined = Vec::new();
    for range in [0..1, 1..3, 3..4] {
        joined.extend(run(&h, &o, &grasps[range], &params).results);
    }
    assert_eq!(
        serde_json::to_string(&joined).unwrap(),
        serde_json::to_string(&whole.results).unwrap()
    );
}
