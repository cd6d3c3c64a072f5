//! Closed kinematic loops on the four-bar linkage gripper fixture: the mobility count, the
//! closure in forward kinematics, the closed form of a parallelogram, the gradient on the
//! constraint manifold, and the loader's refusal of loops it cannot build.

use std::path::PathBuf;

use holdfast::hand::{HandLoadOptions, HandModel, JointSpace, LoopKind};
use nalgebra::{Isometry3, Point3};

fn gripper_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/hands/linkage_gripper.xml")
}

fn gripper() -> HandModel {
    HandModel::load(gripper_path(), &HandLoadOptions::default()).unwrap()
}

/// Configuration index of the joint named `name`.
fn dof(hand: &HandModel, name: &str) -> usize {
    let joint = hand.joint_index(name).unwrap();
    hand.joints[joint].dof_index.unwrap()
}

/// A small deterministic generator in [0, 1).
fn uniform(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

/// Grübler–Kutzbach for a planar mechanism (every hinge axis parallel, as the test checks):
/// M = 3 (n − 1) − 2 j over the n links and j hinges, the loops' connects counted as hinges,
/// less one for each joint equality.
#[test]
fn the_reported_dof_is_the_mechanisms_mobility() {
    let hand = gripper();
    let mut state = hand.new_state();
    hand.update_state(&Isometry3::identity(), &hand.canonical_pose(), &mut state)
        .unwrap();
    let x = nalgebra::Vector3::x();
    for (k, axis) in state.joint_axes.iter().enumerate() {
        assert!(
            axis.cross(&x).norm() < 1e-12,
            "joint {k}'s axis {axis:?} is not along x: the mechanism is not planar"
        );
    }
    assert_eq!(hand.loops.len(), 2);
    assert!(hand.loops.iter().all(|l| l.kind == LoopKind::Connect));
    let links = hand.links.len();
    let hinges = hand.dof() + hand.loops.len();
    let equalities = hand
        .couplings
        .iter()
        .filter(|c| matches!(c, holdfast::hand::Coupling::JointEquality { .. }))
        .count();
    let mobility = 3 * (links - 1) - 2 * hinges - equalities;
    assert_eq!((links, hinges, equalities, mobility), (7, 8, 1, 1));
    assert_eq!(JointSpace::new(&hand).mobility(), mobility);
    let report = hand.report();
    assert_eq!(report.dof, mobility);
    assert_eq!(report.movable_joints, 6);
    assert_eq!(
        report.loops["dependent_joints"].as_array().unwrap().len(),
        4
    );
}

/// For random driver angles the projection closes both loops to under 1e-9 m, and the
/// parallelogram's closed form holds: each rocker turns with its driver and each finger
/// turns back by the same angle, so the pads stay parallel to the palm.
#[test]
fn the_loops_close_for_random_driver_values() {
    let hand = gripper();
    let space = JointSpace::new(&hand);
    let leader = dof(&hand, "left_driver_joint");
    assert!(space.free[leader]);
    let mut rng = 7;
    let mut state = hand.new_state();
    for _ in 0..50 {
        let mut q = hand.canonical_pose();
        let angle = 0.9 * uniform(&mut rng);
        q[leader] = angle;
        space.project(&mut q);
        hand.update_state(&Isometry3::identity(), &q, &mut state)
            .unwrap();
        let gap = hand.loop_gap(&state);
        assert!(gap < 1e-9, "loop gap {gap} m at driver {angle}");
        for side in ["left", "right"] {
            let driver = q[dof(&hand, &format!("{side}_driver_joint"))];
            let rocker = q[dof(&hand, &format!("{side}_rocker_joint"))];
            let finger = q[dof(&hand, &format!("{side}_finger_joint"))];
            assert!((driver - angle).abs() < 1e-12, "{side} driver {driver}");
            assert!((rocker - angle).abs() < 1e-9, "{side} rocker {rocker}");
            assert!((finger + angle).abs() < 1e-9, "{side} finger {finger}");
            let pad = state.link_poses[hand.link_index(&format!("{side}_finger")).unwrap()];
            assert!(
                pad.rotation.angle() < 1e-9
                    || (pad.rotation.angle() - std::f64::consts::PI).abs() < 1e-9
            );
        }
    }
}

/// The gradient chained onto the free joints is the derivative of a function of the closed
/// mechanism: here the height of a point on the right pad as the one free joint moves
/// (central differences through the projection).
#[test]
fn the_chained_gradient_is_the_derivative_on_the_constraint_manifold() {
    let hand = gripper();
    let space = JointSpace::new(&hand);
    let leader = dof(&hand, "left_driver_joint");
    let pad = hand.link_index("right_finger").unwrap();
    let point = Point3::new(0.0, -0.008, 0.04);
    let height = |q: &[f64]| {
        let mut state = hand.new_state();
        hand.update_state(&Isometry3::identity(), q, &mut state)
            .unwrap();
        (state.link_poses[pad] * point).y
    };
    for angle in [0.1, 0.45, 0.8] {
        let mut q = hand.canonical_pose();
        q[leader] = angle;
        space.project(&mut q);
        let mut state = hand.new_state();
        hand.update_state(&Isometry3::identity(), &q, &mut state)
            .unwrap();
        let mut grad = vec![0.0; hand.jacobian_cols()];
        let world = state.link_poses[pad] * point;
        hand.add_jacobian_transpose(&state, pad, &world, &nalgebra::Vector3::y(), &mut grad);
        space.chain_gradient(&q, &mut grad, 6);
        let h = 1e-6;
        let moved = |delta: f64| {
            let mut p = q.clone();
            p[leader] += delta;
            space.project(&mut p);
            height(&p)
        };
        let numeric = (moved(h) - moved(-h)) / (2.0 * h);
        assert!(
            (grad[6 + leader] - numeric).abs() < 1e-6,
            "at {angle}: chained {} vs numeric {numeric}",
            grad[6 + leader]
        );
        // The parallelogram moves the pad like the driver's tip: y falls by L·cos θ per rad.
        assert!((numeric + 0.06 * angle.cos()).abs() < 1e-6, "{numeric}");
        for k in 0..hand.dof() {
            if k != leader {
                assert_eq!(grad[6 + k], 0.0, "joint {k} is not free");
            }
        }
    }
}

/// A loop to a body the description does not have cannot be built: an error naming it,
/// unless unsupported parts may be dropped (then a warning).
#[test]
fn a_loop_to_a_missing_body_is_refused_unless_allowed() {
    let text = std::fs::read_to_string(gripper_path()).unwrap().replace(
        "<connect name=\"left_loop\" body1=\"left_finger\" body2=\"left_rocker\"",
        "<connect name=\"left_loop\" body1=\"left_finger\" body2=\"left_thumb\"",
    );
    let base = gripper_path().parent().unwrap().to_path_buf();
    let error = HandModel::from_mjcf_str(&text, &base, &HandLoadOptions::default()).unwrap_err();
    let message = error.to_string();
    assert!(
        message.contains("left_loop") && message.contains("left_thumb"),
        "{message}"
    );
    let allowed = HandModel::from_mjcf_str(
        &text,
        &base,
        &HandLoadOptions {
            allow_unsupported: true,
            ..HandLoadOptions::default()
        },
    )
    .unwrap();
    assert_eq!(allowed.loops.len(), 1);
    assert!(
        allowed.warnings.iter().any(|w| w.contains("left_thumb")),
        "{:?}",
        allowed.warnings
    );
}

/// Synthesis moves on the constraint manifold: every record's joints, squeeze and pregrasp,
/// read as written (not re-closed), keep both loops closed within 1e-9 m, and the passing
/// grasps touch the box with both pads.
#[test]
fn synthesized_grasps_satisfy_the_loops() {
    use holdfast::synth::{SynthParams, synthesize};
    let hand = gripper();
    let object = holdfast::mesh::ObjectModel::load(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/objects/box.stl"),
    )
    .unwrap();
    let params = SynthParams {
        count: 8,
        ..SynthParams::default()
    };
    let out = synthesize(
        &hand,
        &object,
        &params,
        &|_, _| {},
        &std::sync::atomic::AtomicBool::new(false),
    )
    .unwrap();
    // As written: each joint's value by name, no coupling or loop applied.
    let as_written = |joints: &std::collections::BTreeMap<String, f64>| {
        let mut q = vec![f64::NAN; hand.dof()];
        for (name, value) in joints {
            q[dof(&hand, name)] = *value;
        }
        assert!(q.iter().all(|v| v.is_finite()), "every joint is written");
        q
    };
    let mut state = hand.new_state();
    let mut passed = 0;
    for (i, g) in out.grasps.iter().enumerate() {
        let mut written = vec![("joints", as_written(&g.joints))];
        written.extend(
            g.squeeze_joints
                .as_ref()
                .map(|j| ("squeeze", as_written(j))),
        );
        written.extend(
            g.pregrasp_joints
                .as_ref()
                .map(|j| ("pregrasp", as_written(j))),
        );
        for (what, q) in written {
            hand.update_state(&Isometry3::identity(), &q, &mut state)
                .unwrap();
            let gap = hand.loop_gap(&state);
            assert!(gap < 1e-9, "grasp {i} {what}: loop gap {gap} m");
        }
        if g.passed_filter == Some(true) {
            passed += 1;
            let links: std::collections::BTreeSet<&str> =
                g.contacts.iter().map(|c| c.link.as_str()).collect();
            assert!(
                links.contains("left_finger") && links.contains("right_finger"),
                "grasp {i}: {links:?}"
            );
        }
    }
    assert!(passed >= 1, "no grasp passed the filter");
}
