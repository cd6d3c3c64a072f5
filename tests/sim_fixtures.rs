//! `six_axis_gravity` (current version, v7) on the fixture hands: analytic known-good grasps
//! hold with contacts on the expected links and contact forces that balance gravity; known-bad
//! grasps fail for the right reason; v3's equilibrium end and v4's bounded-drift end shorten
//! held trials without changing their verdict; v5's cold release keeps the squeeze's
//! impulses against the fixed object out of the free one.

mod sim_common;

use holdfast::hand::{Coupling, HandLoadOptions, HandModel};
use holdfast::sim::{BodyParams, FailureReason, Phase, ProtocolParams, ReportParams, TrialEnd};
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
    // Two jaws pressing alike: the squeeze's forces on the held box nearly cancel.
    let imbalance = r.squeeze_imbalance.expect("measured after the squeeze");
    assert!(imbalance < 0.05, "squeeze imbalance {imbalance}");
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
    let out = run(&h, &o, &[g], &ProtocolParams::default());
    let r = &out.results[0];
    assert_eq!(r.failure_reason, Some(FailureReason::Slipped), "{r:?}");
    // It presses alone: nothing opposes it, so the released box is shoved out of the grasp.
    assert_eq!(r.failed_trial, Some(Phase::Release));
    assert_eq!(
        out.summary.failure_phases,
        [("release".to_string(), 1)].into()
    );
    assert!(!r.contacts.is_empty());
    assert!(
        r.contacts.iter().all(|c| c.link == "left_finger"),
        "{:?}",
        r.contacts
    );
    // One finger's forces all push one way: the imbalance the release frees it into.
    let imbalance = r.squeeze_imbalance.expect("measured after the squeeze");
    assert!(imbalance > 0.9, "squeeze imbalance {imbalance}");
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
        bodies: BodyParams {
            object_mass_kg: 10.0,
            ..Default::default()
        },
        ..ProtocolParams::default()
    };
    let r = &run(&h, &o, &[g], &params).results[0];
    assert_eq!(r.failure_reason, Some(FailureReason::Slipped), "{r:?}");
    assert!((r.object_mass_kg - 10.0).abs() < 1e-9);
    // The squeeze itself still made contact: it is the trials that fail.
    assert!(!r.contacts.is_empty());
    let held = r.trials.iter().filter(|t| t.held).count();
    assert!(held < 6);
    // v3's equilibrium end never rescues a slipping trial: each failed one ran to its violation.
    for t in r.trials.iter().filter(|t| !t.held) {
        assert_eq!(t.ended, TrialEnd::Violated, "{t:?}");
        assert!(
            t.displacement_m >= params.trials.max_displacement_m
                || t.rotation_deg >= params.trials.max_rotation_deg,
            "{t:?}"
        );
    }
}

/// v3 against v2 on two known-good fixture grasps: the same squeeze (contacts, joints), the same
/// verdict, every trial held; in v3 trials end at rest before the 1 s cap (the jaw's box is
/// motionless within 0.2 s), each within the creep margin the rule demands, with contact forces
/// that still balance gravity, and the grasp takes fewer steps. v4 ends no trial later than v3.
#[test]
fn equilibrium_end_shortens_held_trials_with_the_same_verdict() {
    let v2 = ProtocolParams::named("six_axis_gravity/v2").unwrap();
    let v3 = ProtocolParams::named("six_axis_gravity/v3").unwrap();
    let v4 = ProtocolParams::named("six_axis_gravity/v4").unwrap();
    let jaw = hand("parallel_jaw.urdf");
    let three = hand("three_finger.urdf");
    let (box_, cylinder) = (object("box.stl"), object("cylinder.ply"));
    let cases = [
        (
            "jaw/box",
            &jaw,
            &box_,
            grasp(&jaw_root(0.0), &[("left_finger_joint", 0.02)]),
        ),
        (
            "three_finger/cylinder",
            &three,
            &cylinder,
            three_finger_cylinder_grasp(&three, &cylinder),
        ),
    ];
    for (what, h, o, g) in cases {
        let r2 = &run(h, o, std::slice::from_ref(&g), &v2).results[0];
        let r3 = &run(h, o, std::slice::from_ref(&g), &v3).results[0];
        assert_holds(r2, what);
        assert_holds(r3, what);
        assert_eq!(r3.contacts, r2.contacts, "{what}");
        assert_eq!(r3.squeezed_joints, r2.squeezed_joints, "{what}");
        assert!(r2.trials.iter().all(|t| t.ended == TrialEnd::FullTime));
        let cap = v3.trial_steps();
        let at_rest: Vec<_> = r3
            .trials
            .iter()
            .filter(|t| t.ended == TrialEnd::AtRest)
            .collect();
        assert!(!at_rest.is_empty(), "{what}: {:?}", r3.trials);
        for t in &at_rest {
            assert!(t.steps < cap, "{what} {t:?}");
            assert!(t.steps as f64 * v3.integration.dt_s >= v3.early_ends.rest_min_s - 1e-12);
            let remaining = (cap - t.steps) as f64 * v3.integration.dt_s;
            assert!(
                t.displacement_m + v3.early_ends.rest_linear_speed_m_s * remaining
                    < v3.trials.max_displacement_m
            );
            assert!(
                t.rotation_deg + v3.early_ends.rest_angular_speed_deg_s * remaining
                    < v3.trials.max_rotation_deg
            );
        }
        assert_force_balance(r3, 9.81, what);
        assert!(r3.steps < r2.steps, "{what}: {} vs {}", r3.steps, r2.steps);
        // v4 adds the bounded-drift end: never later than v3, the same verdict, and a
        // drift-bounded trial has measured its drift over two windows.
        let r4 = &run(h, o, std::slice::from_ref(&g), &v4).results[0];
        assert_holds(r4, what);
        assert_eq!(r4.contacts, r2.contacts, "{what}");
        for (t3, t4) in r3.trials.iter().zip(&r4.trials) {
            assert!(t4.steps <= t3.steps, "{what}: {t3:?} vs {t4:?}");
            if t4.ended == TrialEnd::DriftBounded {
                assert!(t4.steps >= 2 * v4.drift_window_steps() && t4.steps < cap);
            } else {
                assert_eq!(t4, t3, "{what}");
            }
        }
        assert_force_balance(r4, 9.81, what);
        eprintln!(
            "{what}: {} steps in v2, {} in v3, {} in v4",
            r2.steps, r3.steps, r4.steps
        );
    }
}

/// The reported contact set merges the solver's repeated points: on the five-finger sphere
/// grasp the merged set is smaller, carries the same total force, has no two contacts of one
/// link within the merge distance and angle, and with point contacts (v7) the simulation
/// (every trial) is unchanged. (With soft-finger contacts the merged contacts are also the
/// patches that carry torsional friction, so merging is part of the simulation there.)
#[test]
fn merged_contact_set_reports_each_touching_point_once() {
    let h = hand("five_finger.xml");
    let o = object("sphere.obj");
    let g = five_finger_sphere_grasp(&h, &o);
    let merged_params = ProtocolParams::named("six_axis_gravity/v7").unwrap();
    let raw_params = ProtocolParams {
        report: ReportParams {
            contact_merge_distance_m: 0.0,
            ..merged_params.report.clone()
        },
        ..merged_params.clone()
    };
    let merged = &run(&h, &o, std::slice::from_ref(&g), &merged_params).results[0];
    let raw = &run(&h, &o, std::slice::from_ref(&g), &raw_params).results[0];
    assert_eq!(merged.trials, raw.trials);
    assert_eq!(merged.success, raw.success);
    assert!(
        merged.contacts.len() < raw.contacts.len(),
        "{} merged vs {} raw contacts",
        merged.contacts.len(),
        raw.contacts.len()
    );
    let total = |contacts: &[holdfast::sim::SimContact]| {
        contacts.iter().fold(nalgebra::Vector3::zeros(), |sum, c| {
            sum + nalgebra::Vector3::from(c.normal) * c.normal_force_n
                + nalgebra::Vector3::from(c.friction_force_n)
        })
    };
    let (f_merged, f_raw) = (total(&merged.contacts), total(&raw.contacts));
    assert!((f_merged - f_raw).norm() < 1e-9, "{f_merged} vs {f_raw}");
    let min_cosine = merged_params
        .report
        .contact_merge_angle_deg
        .to_radians()
        .cos();
    for (i, a) in merged.contacts.iter().enumerate() {
        for b in &merged.contacts[i + 1..] {
            let apart = (nalgebra::Vector3::from(a.point) - nalgebra::Vector3::from(b.point))
                .norm()
                > merged_params.report.contact_merge_distance_m;
            let turned = nalgebra::Vector3::from(a.normal).dot(&nalgebra::Vector3::from(b.normal))
                < min_cosine;
            assert!(a.link != b.link || apart || turned, "{a:?} and {b:?}");
        }
    }
}

/// A synthesized Allegro grasp on the box (study grasp 10) whose thumb base, which barely
/// yields along the contact normal, starts 1.5 mm inside the object: against the box held
/// fixed for the squeeze that contact's impulses run away to kilonewtons. v4 warm-starts the
/// released box with them and fires it out of the hand (33 mm and 28° in its first free step:
/// "slipped" in the release); v5 and v6 release cold and the grasp holds every trial within a few
/// millimetres, as it does in v4 at 32 substeps (1.5 mm, 2°). Needs `../shared/hands`.
#[test]
fn cold_release_keeps_squeeze_impulses_against_the_fixed_object_out_of_the_free_one() {
    let Some(h) = shared_hand("allegro_right/right_hand.xml") else {
        return;
    };
    let o = object("box.stl");
    let grasps = [study_grasp(ALLEGRO_BOX_GRASP)];
    let v4 = ProtocolParams::named("six_axis_gravity/v4").unwrap();
    let warm = &run(&h, &o, &grasps, &v4).results[0];
    assert_eq!(
        warm.failure_reason,
        Some(FailureReason::Slipped),
        "{warm:?}"
    );
    assert_eq!(warm.failed_trial, Some(Phase::Release));
    // The evidence of the failed release is the squeezed contact set, with the runaway.
    let strongest = warm
        .contacts
        .iter()
        .max_by(|a, b| a.normal_force_n.total_cmp(&b.normal_force_n))
        .unwrap();
    assert!(
        strongest.link == "th_base" && strongest.normal_force_n > 1000.0,
        "{strongest:?}"
    );
    // (v9: the protocol's motors, as in v5; v10 drives the hand by its own servos)
    let v9 = ProtocolParams::named("six_axis_gravity/v9").unwrap();
    let cold = &run(&h, &o, &grasps, &v9).results[0];
    assert_holds(cold, "allegro/box 10");
    for t in &cold.trials {
        assert!(t.displacement_m < 0.003 && t.rotation_deg < 4.0, "{t:?}");
    }
    // After the release the contacts carry forces of a grasp, not of the runaway.
    let total: f64 = cold.contacts.iter().map(|c| c.normal_force_n).sum();
    assert!(total < 100.0, "{total} N");
}

/// Shadow's distal joints hang on tendons (0.00705·J0 − 0.00805·J1 within ±1 mm). In study
/// grasp 4 on the box, v6 (tendons ignored) aims the first finger 1.6 mm past its tendon's
/// range and the squeeze leaves it 0.75 mm past; v7 (to v9) projects the targets onto every
/// range and holds the tendons in simulation (within 0.01 mm), and the grasp holds every
/// trial. Needs `../shared/hands`.
#[test]
fn shadow_tendons_hold_from_v7() {
    let Some(h) = shared_hand("shadow_dexgraspnet/shadow_hand_wrist_free.xml") else {
        return;
    };
    let o = object("box.stl");
    let tendon_excess = |q: &[f64]| {
        h.couplings
            .iter()
            .filter(|c| matches!(c, Coupling::FixedTendon { .. }))
            .map(|c| c.violation(q))
            .fold(0.0, f64::max)
    };
    let g = study_grasp(SHADOW_BOX_GRASP);
    let v6 = &run(
        &h,
        &o,
        std::slice::from_ref(&g),
        &ProtocolParams::named("six_axis_gravity/v6").unwrap(),
    )
    .results[0];
    assert!(tendon_excess(&v6.squeeze_targets) > 1.5e-3, "{v6:?}");
    assert!(tendon_excess(&v6.squeezed_joints) > 5e-4, "{v6:?}");
    let v9 = ProtocolParams::named("six_axis_gravity/v9").unwrap();
    let v7 = &run(&h, &o, std::slice::from_ref(&g), &v9).results[0];
    assert!(tendon_excess(&v7.squeeze_targets) < 1e-12, "{v7:?}");
    assert!(tendon_excess(&v7.squeezed_joints) < 1e-5, "{v7:?}");
    assert_holds(v7, "shadow/box 4");
    // Driven as its file says (v10), the distal joints have no actuator: each tendon carries
    // its J0 with J1 as a coupling, which holds the length within its range too.
    let v10 = &run(&h, &o, &[g], &ProtocolParams::default()).results[0];
    assert!(tendon_excess(&v10.squeeze_targets) < 1e-12, "{v10:?}");
    assert!(tendon_excess(&v10.squeezed_joints) < 1e-5, "{v10:?}");
}

/// A synthesized Shadow grasp enveloping the sphere (study grasp 5) holds every trial, the
/// thumb opposing at least two fingers, with contact forces that balance gravity. Needs
/// `../shared/hands`.
#[test]
fn synthesized_shadow_grasp_on_the_sphere_holds() {
    let Some(h) = shared_hand("shadow_dexgraspnet/shadow_hand_wrist_free.xml") else {
        return;
    };
    let o = object("sphere.obj");
    let r = &run(
        &h,
        &o,
        &[study_grasp(SHADOW_SPHERE_GRASP)],
        &ProtocolParams::default(),
    )
    .results[0];
    assert_holds(r, "shadow/sphere 5");
    assert_force_balance(r, 9.81, "shadow/sphere 5");
    let fingers: std::collections::BTreeSet<&str> = r
        .contacts
        .iter()
        // Shadow links are named `robot0:<finger><segment>`, fingers ff, mf, rf, lf, th.
        .map(|c| &c.link.trim_start_matches("robot0:")[..2])
        .collect();
    assert!(
        fingers.contains("th") && fingers.len() >= 3,
        "{:?}",
        r.contacts.iter().map(|c| &c.link).collect::<Vec<_>>()
    );
}

/// The parallel jaw's pad edges pinch the fixture sphere 1 cm below its centre (the pads' top
/// edges at z = −1 cm): the pinch line runs 1 cm from the centre of mass, so gravity along ±x
/// turns the sphere about it with 0.1 kg × 9.81 m/s² × 1 cm ≈ 0.01 N·m. Two point contacts
/// resist no torque about the line between them: in `six_axis_gravity/v7` the sphere turns
/// past 15° (while it moves less than 2 cm) and the grasp slips; with v8's soft fingers
/// (2 × 5 mm × ≈ 10 N ≈ 0.1 N·m) it holds, turning less than 1° in every trial.
#[test]
fn a_pinched_sphere_turns_with_point_contacts_and_holds_with_soft_fingers() {
    let h = hand("parallel_jaw.urdf");
    let o = object("sphere.obj");
    let below = 0.01;
    // the 512-vertex hull's radius at the pads' top edges
    let reach = (0.0396_f64.powi(2) - below * below).sqrt();
    let g = grasp(
        &Isometry3::translation(0.0, 0.0, -0.06 - below),
        &[("left_finger_joint", reach)],
    );
    let v7 = &run(
        &h,
        &o,
        std::slice::from_ref(&g),
        &ProtocolParams::named("six_axis_gravity/v7").unwrap(),
    )
    .results[0];
    assert_eq!(v7.failure_reason, Some(FailureReason::Slipped), "{v7:?}");
    let turned = v7.trials.iter().find(|t| !t.held).unwrap();
    assert!(
        turned.rotation_deg >= 15.0 && turned.displacement_m < 0.02,
        "v7 {}: {}° {} m",
        turned.direction,
        turned.rotation_deg,
        turned.displacement_m
    );
    let v8 = &run(&h, &o, std::slice::from_ref(&g), &ProtocolParams::default()).results[0];
    assert_holds(v8, "parallel_jaw/sphere pinched below its centre");
    for t in &v8.trials {
        assert!(
            t.rotation_deg < 1.0,
            "v8 {}: {}°",
            t.direction,
            t.rotation_deg
        );
    }
    assert!(v8.contacts.iter().all(|c| c.torsional_moment_nm.is_some()));
}

/// The linkage gripper with the Robotiq 2F-85's servo (kp 100 and kv 10 on the tendon over
/// both drivers, ±5 N) and armature: the same known-good pinch holds under v11. The tendon's
/// joints all follow one driver, so the drive holds its stiffness and damping implicitly on
/// that driver; applied explicitly step by step (v10), kv 10 on drivers of 5 g·m² flipped them
/// between the pinch and their open limit every step and the pads lost the box.
#[test]
fn a_stiff_tendon_servo_over_coupled_drivers_squeezes_without_flipping() {
    let text = std::fs::read_to_string(fixture("hands/linkage_gripper.xml"))
        .unwrap()
        .replace(
            r#"kp="2" kv="0.1" ctrlrange="0 0.9" forcerange="-1 1""#,
            r#"kp="100" kv="10" ctrlrange="0 0.9" forcerange="-5 5""#,
        )
        .replace(r#"armature="0.0005""#, r#"armature="0.005""#);
    assert!(text.contains(r#"kv="10""#) && text.contains(r#"armature="0.005""#));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("stiff_linkage_gripper.xml");
    std::fs::write(&path, text).unwrap();
    let h = HandModel::load(&path, &HandLoadOptions::default()).unwrap();
    let o = object("box.stl");
    let g = linkage_pinch(0.02);
    let out = run(&h, &o, std::slice::from_ref(&g), &ProtocolParams::default());
    let r = &out.results[0];
    assert_holds(r, "stiff linkage/box");
    assert_contact_links(r, &["left_finger", "right_finger"], &["palm"]);
    let driver = r.squeezed_joints[h.joints[h.joint_index("left_driver_joint").unwrap()]
        .dof_index
        .unwrap()];
    let pinch = ((0.057 - 0.02) / 0.06_f64).asin();
    assert!(
        (driver - pinch).abs() < 0.02,
        "driver at {driver} rad after the squeeze, the pinch at {pinch}"
    );
}

/// A grasp synthesized for the underactuated tendon gripper on the sphere (seed 0, one of the
/// grasps that held): the distal phalanges curled over the sphere pull it onto the palm, one
/// motor on the flexor and every joint on its spring. It holds in every trial under v11 with
/// the palm among its contacts; the same grasp of a 5 kg sphere, heavier than the 30 N flexor
/// can carry by friction, holds in the release and slips in the trials.
#[test]
fn an_enveloping_grasp_of_the_tendon_gripper_holds_and_a_heavy_sphere_slips() {
    let h = hand("tendon_gripper.xml");
    let o = object("sphere.obj");
    let joints = |values: [f64; 6]| -> std::collections::BTreeMap<String, f64> {
        ["left_distal", "left_middle", "left_proximal"]
            .iter()
            .chain(&["right_distal", "right_middle", "right_proximal"])
            .zip(values)
            .map(|(name, v)| (format!("{name}_joint"), v))
            .collect()
    };
    let mut g = grasp(&Isometry3::identity(), &[]);
    g.root = holdfast::grasp::RootPose {
        position: [
            -0.010354543939367883,
            0.01783326555762589,
            0.06218453729186704,
        ],
        quat_wxyz: [
            -0.08287413565380145,
            0.28636878662892995,
            -0.9414608379199825,
            0.15740484855083228,
        ],
    };
    g.joints = joints([
        0.6647355218187244,
        0.06383867685146079,
        0.2413931359122967,
        0.7219412272108411,
        0.414787242812296,
        0.13067818057060726,
    ]);
    g.squeeze_joints = Some(joints([
        0.7222108972388492,
        0.14946023201969075,
        0.3877566995876093,
        0.7822596034011852,
        0.4699213120813567,
        0.27589354259314397,
    ]));
    let r = &run(&h, &o, std::slice::from_ref(&g), &ProtocolParams::default()).results[0];
    assert_holds(r, "tendon gripper/sphere");
    assert!(
        r.contacts.iter().any(|c| c.link == "palm"),
        "{:?}",
        r.contacts
    );
    let heavy = ProtocolParams {
        bodies: BodyParams {
            object_mass_kg: 5.0,
            ..Default::default()
        },
        ..ProtocolParams::default()
    };
    let r = &run(&h, &o, &[g], &heavy).results[0];
    assert_eq!(r.failure_reason, Some(FailureReason::Slipped), "{r:?}");
    assert!(!r.trials.is_empty() && r.trials.iter().any(|t| !t.held));
}

/// The linkage gripper's pads (inner faces 57 mm − 60 mm · sin θ off the centre plane) on the
/// box's faces y = ±2 cm: the drivers at θ = asin(37/60). Only the drivers are given; the
/// loops set the fingers and the rockers.
fn linkage_pinch(opening_m: f64) -> holdfast::grasp::GraspRecord {
    let driver = ((0.057 - opening_m) / 0.06_f64).asin();
    // The pads' centres 30 mm past the drivers' tips, on the box's centre.
    let root = Isometry3::translation(0.0, 0.0, -(0.03 + 0.06 * driver.cos() + 0.03));
    grasp(
        &root,
        &[
            ("left_driver_joint", driver),
            ("right_driver_joint", driver),
        ],
    )
}

/// A known-good pinch of the box by the four-bar linkage gripper holds every trial with both
/// loops held by the simulation within 0.1 mm, the pads the only contacts and the mechanism
/// still a parallelogram after the squeeze (each finger turned back by its driver's angle):
/// with the protocol's motor on every joint (v9) and driven as its file says (v10: one
/// position servo on the tendon over both drivers, the rockers on their springs, the drivers'
/// equality a constraint; v11: that servo on the leading driver). Opened 2 cm wider the same
/// gripper touches nothing and loses contact.
#[test]
fn linkage_gripper_pinching_the_box_holds_with_its_loops_closed() {
    let h = hand("linkage_gripper.xml");
    let o = object("box.stl");
    let g = linkage_pinch(0.02);
    assert_touching(&h, &o, &g);
    for version in [
        "six_axis_gravity/v9",
        "six_axis_gravity/v10",
        "six_axis_gravity/v11",
    ] {
        let params = ProtocolParams::named(version).unwrap();
        let out = run(&h, &o, std::slice::from_ref(&g), &params);
        let r = &out.results[0];
        assert_holds(r, &format!("linkage/box, {version}"));
        // The grip passes through the loops' joints, which the solver holds to within its
        // residual: v10 integrates hands with loops in 20 substeps of 8 passes.
        let gap = r
            .max_loop_gap_m
            .expect("a hand with loops reports their gap");
        assert!(gap < 1e-4, "loop gap {gap} m under {version}");
        assert_contact_links(r, &["left_finger", "right_finger"], &["palm"]);
        assert_force_balance(r, 9.81, "linkage/box");
        let joint = |name: &str| {
            r.squeezed_joints[h.joints[h.joint_index(name).unwrap()].dof_index.unwrap()]
        };
        for side in ["left", "right"] {
            let driver = joint(&format!("{side}_driver_joint"));
            let finger = joint(&format!("{side}_finger_joint"));
            let rocker = joint(&format!("{side}_rocker_joint"));
            assert!(
                (finger + driver).abs() < 2e-3,
                "{version} {side}: finger {finger}, driver {driver}"
            );
            assert!(
                (rocker - driver).abs() < 2e-3,
                "{version} {side}: rocker {rocker}, driver {driver}"
            );
        }
        // The drivers' joint equality is a constraint under file actuation (v9's follower
        // motor lets them differ by 5 mrad).
        let drivers = joint("left_driver_joint") - joint("right_driver_joint");
        if !version.ends_with("v9") {
            assert!(
                drivers.abs() < 1e-4,
                "{version}: drivers differ by {drivers} rad"
            );
        }
    }

    let open = run(&h, &o, &[linkage_pinch(0.04)], &ProtocolParams::default());
    assert_eq!(
        open.results[0].failure_reason,
        Some(FailureReason::LostContact),
        "{:?}",
        open.results[0]
    );
}
