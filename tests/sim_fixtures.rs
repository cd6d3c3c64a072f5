//! `six_axis_gravity/v1` on the fixture hands: analytic known-good grasps hold with contacts on
//! the expected links and contact forces that balance gravity; known-bad grasps fail for the
//! right reason.

mod sim_common;

use holdfast::sim::{FailureReason, ProtocolParams};
use nalgebra::Isometry3;
use sim_common::*;

#[test]
fn parallel_jaw_squeezing_the_box_holds_with_mimic_honoured() {
    let h = hand("parallel_jaw.urdf");
    let o = object("box.stl");
    let g = grasp(&jaw_root(0.0), &[("left_finger_joint", 0.02)]);
    assert_touching(&h, &o, &g);
    let out = run(&h, &o, &[g], &ProtocolParams::default());
    let r = &out.results[0];
    assert_holds(r, "jaw/box");
    assert_contact_links(r, &["left_finger", "right_finger"], &["palm"]);
    assert_force_balance(r, 9.81, "jaw/box");
    // The follower (right) joint tracks the leader through its coupled motor target.
    assert!(
        (r.squeezed_joints[0] - r.squeezed_joints[1]).abs() < 2e-4,
        "{:?}",
        r.squeezed_joints
    );
    assert!(
        r.squeezed_joints[0] < 0.02,
        "fingers closed past the faces: {:?}",
        r.squeezed_joints
    );
    // Each jaw presses with the PD force k·(q − target) ≈ 2000 N/m × 5 mm = 10 N.
    for link in ["left_finger", "right_finger"] {
        let f: f64 = r
            .contacts
            .iter()
            .filter(|c| c.link == link)
            .map(|c| c.normal_force_n)
            .sum();
        assert!((f - 10.0).abs() < 1.5, "{link} presses with {f} N");
    }
    assert!(r.metrics.as_ref().unwrap().force_closure);
}

#[test]
fn three_finger_around_the_cylinder_holds() {
    let h = hand("three_finger.urdf");
    let o = object("cylinder.ply");
    let g = three_finger_cylinder_grasp(&h, &o);
    let out = run(&h, &o, &[g], &ProtocolParams::default());
    let r = &out.results[0];
    assert_holds(r, "three_finger/cylinder");
    assert_contact_links(r, &["finger_a_", "finger_b_", "finger_c_"], &[]);
    assert_force_balance(r, 9.81, "three_finger/cylinder");
}

#[test]
fn five_finger_enveloping_the_sphere_holds() {
    let h = hand("five_finger.xml");
    let o = object("sphere.obj");
    let g = five_finger_sphere_grasp(&h, &o);
    let out = run(&h, &o, &[g], &ProtocolParams::default());
    let r = &out.results[0];
    assert_holds(r, "five_finger/sphere");
    assert_contact_links(r, &["th_", "ff_", "mf_"], &[]);
    assert_force_balance(r, 9.81, "five_finger/sphere");
}

#[test]
fn hand_five_centimetres_away_loses_contact() {
    let h = hand("parallel_jaw.urdf");
    let o = object("box.stl");
    let g = grasp(&jaw_root(-0.05), &[("left_finger_joint", 0.02)]);
    let r = &run(&h, &o, &[g], &ProtocolParams::default()).results[0];
    assert_eq!(r.failure_reason, Some(FailureReason::LostContact), "{r:?}");
    assert!(r.contacts.is_empty() && r.trials.is_empty());
}

#[test]
fn single_fingertip_touching_slips() {
    // The jaw shifted along −y so that only the left finger touches the box's +y face.
    let h = hand("parallel_jaw.urdf");
    let o = object("box.stl");
    let root = Isometry3::translation(0.0, -0.03, -0.08);
    let g = grasp(&root, &[("left_finger_joint", 0.05)]);
    assert_touching(&h, &o, &g);
    let r = &run(&h, &o, &[g], &ProtocolParams::default()).results[0];
    assert_eq!(r.failure_reason, Some(FailureReason::Slipped), "{r:?}");
    // It presses alone: nothing opposes it, so the released box is shoved out of the grasp.
    assert_eq!(r.failed_trial.as_deref(), Some("release"));
    assert!(!r.contacts.is_empty());
    assert!(
        r.contacts.iter().all(|c| c.link == "left_finger"),
        "{:?}",
        r.contacts
    );
}

#[test]
fn deeply_penetrating_pose_fails_the_pre_check_without_simulating() {
    let h = hand("parallel_jaw.urdf");
    let o = object("box.stl");
    // Jaws 1 cm inside the box faces.
    let g = grasp(&jaw_root(0.0), &[("left_finger_joint", 0.01)]);
    let r = &run(&h, &o, &[g], &ProtocolParams::default()).results[0];
    assert_eq!(r.failure_reason, Some(FailureReason::Penetration));
    assert!(
        (r.max_penetration_m - 0.01).abs() < 1e-3,
        "{}",
        r.max_penetration_m
    );
    assert_eq!(r.steps, 0);
    assert!(r.trials.is_empty());
}

#[test]
fn object_a_hundred_times_heavier_slips() {
    let h = hand("parallel_jaw.urdf");
    let o = object("box.stl");
    let g = grasp(&jaw_root(0.0), &[("left_finger_joint", 0.02)]);
    // 10 kg: friction 2 × 0.6 × 10 N = 12 N cannot carry 98 N.
    let params = ProtocolParams {
        object_mass_kg: 10.0,
        ..ProtocolParams::default()
    };
    let r = &run(&h, &o, &[g], &params).results[0];
    assert_eq!(r.failure_reason, Some(FailureReason::Slipped), "{r:?}");
    assert!((r.object_mass_kg - 10.0).abs() < 1e-9);
    // The squeeze itself still made contact: it is the trials that fail.
    assert!(!r.contacts.is_empty());
    let held = r.trials.iter().filter(|t| t.held).count();
    assert!(held < 6);
}
