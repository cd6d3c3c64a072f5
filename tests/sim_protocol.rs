//! Determinism (rerun, 1 vs 2 threads), `drop/v1`, output shape, parameters and cancellation.

mod sim_common;

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use holdfast::ErrorKind;
use holdfast::sim::{FailureReason, ProtocolKind, ProtocolParams, validate_grasps};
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
    assert_eq!(s.penetration.rejected, 1);
    let json: serde_json::Value = serde_json::to_value(&out).unwrap();
    assert_eq!(json["protocol"]["name"], "six_axis_gravity");
    assert_eq!(json["protocol"]["version"], 1);
    assert_eq!(json["protocol"]["parameters"]["friction"], 0.6);
    let trial = &json["results"][0]["trials"][0];
    for key in ["direction", "displacement_m", "rotation_deg", "held"] {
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

#[test]
fn drop_protocol_holds_the_box_and_drops_the_heavy_one() {
    let h = hand("parallel_jaw.urdf");
    let o = object("box.stl");
    let g = grasp(&jaw_root(0.0), &[("left_finger_joint", 0.02)]);
    let params = ProtocolParams::for_protocol(ProtocolKind::Drop);
    let r = &run(&h, &o, std::slice::from_ref(&g), &params).results[0];
    assert!(r.success, "{r:?}");
    assert_eq!(r.trials.len(), 1);
    assert_eq!(r.trials[0].direction, "-z");
    assert_eq!(r.trials[0].steps, 1000);
    let heavy = ProtocolParams {
        object_mass_kg: 10.0,
        ..params
    };
    let r = &run(&h, &o, &[g], &heavy).results[0];
    assert_eq!(r.failure_reason, Some(FailureReason::Slipped));
    assert!(r.trials[0].steps < 1000, "stops at the first violation");
}

#[test]
fn bad_parameters_and_protocol_names_are_refused_by_name() {
    let h = hand("parallel_jaw.urdf");
    let o = object("box.stl");
    let params = ProtocolParams {
        dt_s: 0.0,
        ..ProtocolParams::default()
    };
    let err =
        validate_grasps(&h, &o, &[], &params, &|_, _| {}, &AtomicBool::new(false)).unwrap_err();
    assert!(err.message.contains("dt_s"), "{}", err.message);
    assert!(ProtocolKind::parse("drop/v1").is_ok());
    let err = ProtocolKind::parse("shake").unwrap_err();
    assert!(err.message.contains("shake"));
    let unknown: Result<ProtocolParams, _> = serde_json::from_str(r#"{"frictoin": 1.0}"#);
    assert!(unknown.is_err(), "misspelt parameters are refused");
    let partial: ProtocolParams = serde_json::from_str(r#"{"friction": 1.0}"#).unwrap();
    assert_eq!(partial.object_mass_kg, 0.1);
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
