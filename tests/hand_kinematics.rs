//! Forward kinematics against hand-computed poses, point Jacobians against central finite
//! differences of FK for every hand, and configuration helpers (by-name vectors, couplings).

use std::collections::HashMap;
use std::f64::consts::FRAC_PI_2;
use std::path::PathBuf;

use holdfast::ErrorKind;
use holdfast::hand::{Coupling, HandLoadOptions, HandModel};
use nalgebra::{DMatrix, Isometry3, Matrix3xX, Point3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn all_hand_paths() -> Vec<PathBuf> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(repo().join("fixtures/hands"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| matches!(p.extension().and_then(|e| e.to_str()), Some("urdf" | "xml")))
        .collect();
    paths.sort();
    for rel in [
        "shadow_dexgraspnet/shadow_hand_wrist_free.xml",
        "allegro_right/right_hand.xml",
    ] {
        let p = repo().join("../shared/hands").join(rel);
        if p.exists() {
            paths.push(p);
        } else {
            eprintln!("note: {} absent; skipped", p.display());
        }
    }
    paths
}

fn assert_close(a: Vector3<f64>, b: Vector3<f64>, tol: f64, what: &str) {
    assert!((a - b).norm() < tol, "{what}: {a:?} vs {b:?}");
}

const PLANAR_ARM: &str = r#"<robot name="planar">
  <link name="base"><collision><geometry><sphere radius="0.05"/></geometry></collision></link>
  <link name="upper"/>
  <link name="fore"/>
  <link name="tip"><collision><geometry><sphere radius="0.01"/></geometry></collision></link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="upper"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper"/><child link="fore"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="wrist" type="fixed">
    <parent link="fore"/><child link="tip"/><origin xyz="0.2 0 0" rpy="0 0 1.5707963267948966"/>
  </joint>
</robot>"#;

#[test]
fn planar_arm_fk_matches_hand_computed_positions() {
    let hand = HandModel::from_urdf_str(PLANAR_ARM, ".", &HandLoadOptions::default()).unwrap();
    assert_eq!(hand.dof(), 2);
    let tip = hand.link_index("tip").unwrap();
    let fore = hand.link_index("fore").unwrap();
    let mut poses = Vec::new();
    let root = Isometry3::translation(1.0, 0.0, 0.0);
    // Shoulder at 90°: the upper arm points along +y; elbow at −90°: the forearm along +x.
    hand.forward_kinematics(&root, &[FRAC_PI_2, -FRAC_PI_2], &mut poses)
        .unwrap();
    assert_close(
        poses[fore].translation.vector,
        Vector3::new(1.0, 0.3, 0.1),
        1e-12,
        "fore",
    );
    assert_close(
        poses[tip].translation.vector,
        Vector3::new(1.2, 0.3, 0.1),
        1e-12,
        "tip",
    );
    // The tip frame is yawed 90° by its fixed joint: its x axis points along +y.
    assert_close(
        poses[tip].rotation * Vector3::x(),
        Vector3::y(),
        1e-12,
        "tip x axis",
    );
    hand.forward_kinematics(&root, &[FRAC_PI_2, 0.0], &mut poses)
        .unwrap();
    assert_close(
        poses[tip].translation.vector,
        Vector3::new(1.0, 0.5, 0.1),
        1e-12,
        "tip",
    );
    // Wrong length is an error, not a panic.
    let err = hand
        .forward_kinematics(&root, &[0.0], &mut poses)
        .unwrap_err();
    assert_eq!(err.kind, ErrorKind::InvalidArgument);
}

const MJCF_CHAIN: &str = r#"<mujoco model="chain">
  <worldbody>
    <body name="base" pos="5 5 5">
      <geom type="sphere" size="0.02"/>
      <body name="b1" pos="0.1 0 0" euler="0 0 90">
        <joint name="j1" axis="0 0 1" range="-180 180"/>
        <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.01"/>
        <body name="b2" pos="0.2 0 0" quat="0.7071067811865476 0 0 0.7071067811865476">
          <joint name="j2" pos="0.05 0 0" axis="0 0 1" range="-180 180"/>
          <geom type="box" size="0.01 0.01 0.01"/>
          <body name="b3" pos="0.1 0 0">
            <joint name="j3" axis="0 0 1" ref="90" range="-180 180"/>
            <geom type="sphere" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>"#;

#[test]
fn mjcf_chain_fk_matches_hand_computed_positions() {
    let hand = HandModel::from_mjcf_str(MJCF_CHAIN, ".", &HandLoadOptions::default()).unwrap();
    let (b1, b2, b3) = (
        hand.link_index("b1").unwrap(),
        hand.link_index("b2").unwrap(),
        hand.link_index("b3").unwrap(),
    );
    let mut poses = Vec::new();
    let id = Isometry3::identity();
    // q = MuJoCo qpos; j3 at its ref (90°) reproduces the pose as written. The root body's
    // own pos (5 5 5) is replaced by the root pose.
    let half_pi = FRAC_PI_2;
    hand.forward_kinematics(&id, &[0.0, 0.0, half_pi], &mut poses)
        .unwrap();
    assert_close(
        poses[b1].translation.vector,
        Vector3::new(0.1, 0.0, 0.0),
        1e-12,
        "b1",
    );
    assert_close(
        poses[b2].translation.vector,
        Vector3::new(0.1, 0.2, 0.0),
        1e-12,
        "b2",
    );
    // b2 is turned 180° about z: b3 sits 0.1 m along −x of it.
    assert_close(
        poses[b3].translation.vector,
        Vector3::new(0.0, 0.2, 0.0),
        1e-12,
        "b3",
    );
    // j1 = 90°: b1 turned 180°, b2 at b1 + 0.2 along −x.
    hand.forward_kinematics(&id, &[half_pi, 0.0, half_pi], &mut poses)
        .unwrap();
    assert_close(
        poses[b2].translation.vector,
        Vector3::new(-0.1, 0.0, 0.0),
        1e-12,
        "b2'",
    );
    // j2 = 90° about its anchor 0.05 m along b2's x: b2's origin moves to
    // b2₀ + R180·(p − R90·p) = (0.1, 0.2) + R180·(0.05, −0.05) = (0.05, 0.25).
    hand.forward_kinematics(&id, &[0.0, half_pi, half_pi], &mut poses)
        .unwrap();
    assert_close(
        poses[b2].translation.vector,
        Vector3::new(0.05, 0.25, 0.0),
        1e-12,
        "b2''",
    );
    // The capsule fromto (0,0,0)–(0.2,0,0) becomes a capsule along x centred at 0.1.
    let capsule = &hand.links[b1].shapes[0];
    assert_close(
        capsule.pose.translation.vector,
        Vector3::new(0.1, 0.0, 0.0),
        1e-12,
        "fromto",
    );
    assert_close(
        capsule.pose.rotation * Vector3::z(),
        Vector3::x(),
        1e-12,
        "fromto axis",
    );
}

/// Random configuration: uniform within limits (±π where unlimited), couplings ignored.
fn random_q(hand: &HandModel, rng: &mut ChaCha8Rng) -> Vec<f64> {
    hand.joint_limits()
        .iter()
        .map(|&[lo, hi]| {
            let (lo, hi) = (lo.max(-3.0), hi.min(3.0));
            lo + (hi - lo) * rng.random::<f64>()
        })
        .collect()
}

fn random_root(rng: &mut ChaCha8Rng) -> Isometry3<f64> {
    let mut v = || 2.0 * rng.random::<f64>() - 1.0;
    Isometry3::new(
        Vector3::new(v(), v(), v()) * 0.3,
        Vector3::new(v(), v(), v()) * 2.0,
    )
}

/// World positions of all candidates for (root translation offset, root rotation vector,
/// joint values).
fn candidate_positions(
    hand: &HandModel,
    root: &Isometry3<f64>,
    q: &[f64],
    poses: &mut Vec<Isometry3<f64>>,
) -> Vec<Point3<f64>> {
    hand.forward_kinematics(root, q, poses).unwrap();
    hand.contact_candidates
        .iter()
        .map(|c| poses[c.link] * c.point)
        .collect()
}

#[test]
fn point_jacobians_equal_finite_differences_for_every_hand() {
    let h = 1e-6;
    for path in all_hand_paths() {
        let hand = HandModel::load(&path, &HandLoadOptions::default()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut state = hand.new_state();
        let mut jac = DMatrix::zeros(0, 0);
        let mut poses = Vec::new();
        for _ in 0..3 {
            let root = random_root(&mut rng);
            let q = random_q(&hand, &mut rng);
            hand.update_state(&root, &q, &mut state).unwrap();
            let points = hand.contact_candidates.iter().map(|c| (c.link, c.point));
            hand.point_jacobians(&state, points, &mut jac);
            assert_eq!(
                jac.shape(),
                (3 * hand.contact_candidates.len(), 6 + hand.dof())
            );
            for col in 0..6 + hand.dof() {
                let perturbed = |sign: f64| {
                    let mut root = root;
                    let mut q = q.clone();
                    match col {
                        0..3 => root.translation.vector[col] += sign * h,
                        3..6 => {
                            let delta = Vector3::ith(col - 3, sign * h);
                            root.rotation = UnitQuaternion::new(delta) * root.rotation;
                        }
                        _ => q[col - 6] += sign * h,
                    }
                    candidate_positions(&hand, &root, &q, &mut Vec::new())
                };
                let (plus, minus) = (perturbed(1.0), perturbed(-1.0));
                for i in 0..plus.len() {
                    let fd = (plus[i] - minus[i]) / (2.0 * h);
                    let analytic = jac.fixed_view::<3, 1>(3 * i, col).into_owned();
                    assert!(
                        (fd - analytic).norm() < 1e-6,
                        "{} column {col} point {i}: fd {fd:?} vs {analytic:?}",
                        path.display()
                    );
                }
            }
            // The single-point API and Jᵀf accumulation agree with the batch.
            let c = hand.contact_candidates[hand.contact_candidates.len() / 2];
            let i = hand.contact_candidates.len() / 2;
            let mut single = Matrix3xX::zeros(6 + hand.dof());
            hand.point_jacobian(&state, c.link, &c.point, &mut single);
            assert!((&single - jac.rows(3 * i, 3)).norm() < 1e-12);
            let force = Vector3::new(0.3, -1.2, 0.7);
            let mut grad = vec![0.0; 6 + hand.dof()];
            let world = candidate_positions(&hand, &root, &q, &mut poses)[i];
            hand.add_jacobian_transpose(&state, c.link, &world, &force, &mut grad);
            let expected = single.transpose() * force;
            for (g, e) in grad.iter().zip(expected.iter()) {
                assert!((g - e).abs() < 1e-12);
            }
        }
    }
}

#[test]
fn joint_vector_fills_canonical_values_and_mimic_followers() {
    let path = repo().join("fixtures/hands/parallel_jaw.urdf");
    let hand = HandModel::load(&path, &HandLoadOptions::default()).unwrap();
    let q = hand
        .joint_vector(&HashMap::from([("left_finger_joint".to_string(), 0.03)]))
        .unwrap();
    let right = hand.joints[hand.joint_index("right_finger_joint").unwrap()]
        .dof_index
        .unwrap();
    assert_eq!(q[right], 0.03);
    assert_eq!(hand.joint_map(&q)["left_finger_joint"], 0.03);
    // An explicit follower value is kept.
    let q = hand
        .joint_vector(&HashMap::from([
            ("left_finger_joint".to_string(), 0.03),
            ("right_finger_joint".to_string(), 0.01),
        ]))
        .unwrap();
    assert_eq!(q[right], 0.01);
    let err = hand
        .joint_vector(&HashMap::from([("no_such_joint".to_string(), 0.0)]))
        .unwrap_err();
    assert_eq!(err.kind, ErrorKind::InvalidArgument);
    assert!(err.message.contains("no_such_joint"), "{}", err.message);
}

#[test]
fn five_finger_couplings_follow_and_constrain() {
    let path = repo().join("fixtures/hands/five_finger.xml");
    let hand = HandModel::load(&path, &HandLoadOptions::default()).unwrap();
    let dof = |name: &str| {
        hand.joints[hand.joint_index(name).unwrap()]
            .dof_index
            .unwrap()
    };
    let q = hand
        .joint_vector(&HashMap::from([
            ("ff_pip".to_string(), 0.7),
            ("rf_pip".to_string(), 0.5),
        ]))
        .unwrap();
    // Equality: ff_dip (joint1) follows ff_pip (joint2).
    assert!((q[dof("ff_dip")] - 0.7).abs() < 1e-12);
    // Tendons are constraints: reported, not applied.
    assert_eq!(q[dof("rf_dip")], 0.0);
    let tendon = hand
        .couplings
        .iter()
        .find(|c| matches!(c, Coupling::FixedTendon { name: Some(n), .. } if n == "rf_dip_pip"))
        .unwrap();
    assert!((tendon.violation(&q) - 0.49).abs() < 1e-12);
}

/// `Coupling::linear` gives `q_f = c·q_l + d` for mimics and first-order equalities (with their
/// reference positions folded into d) and nothing for tendons, pinned or quadratic equalities.
#[test]
fn linear_couplings_are_mimics_and_first_order_equalities() {
    let mimic = Coupling::Mimic {
        follower: 1,
        leader: 0,
        multiplier: -2.0,
        offset: 0.1,
    };
    assert_eq!(mimic.linear(), Some((1, 0, -2.0, 0.1)));
    let equality = |leader: Option<usize>, polycoef: [f64; 5]| Coupling::JointEquality {
        name: None,
        follower: 2,
        leader,
        polycoef,
        refs: [0.3, 0.5],
    };
    // q2 − 0.3 = 0.2 + 1.5·(q0 − 0.5)  ⇔  q2 = 1.5·q0 + (0.3 + 0.2 − 0.75)
    let (f, l, c, d) = equality(Some(0), [0.2, 1.5, 0.0, 0.0, 0.0])
        .linear()
        .unwrap();
    assert_eq!((f, l, c), (2, 0, 1.5));
    assert!((d - (-0.25)).abs() < 1e-15, "{d}");
    let q = [0.9, 0.0, 1.5 * 0.9 - 0.25];
    assert!(equality(Some(0), [0.2, 1.5, 0.0, 0.0, 0.0]).violation(&q) < 1e-15);
    assert_eq!(equality(Some(0), [0.0, 1.0, 0.4, 0.0, 0.0]).linear(), None);
    assert_eq!(equality(None, [0.2, 0.0, 0.0, 0.0, 0.0]).linear(), None);
    let tendon = Coupling::FixedTendon {
        name: None,
        terms: vec![(0, 1.0), (1, -1.0)],
        range: Some([-0.01, 0.01]),
    };
    assert_eq!(tendon.linear(), None);
    // The five-finger fixture's equalities are linear: ff_dip = ff_pip.
    let hand = HandModel::load(
        repo().join("fixtures/hands/five_finger.xml"),
        &HandLoadOptions::default(),
    )
    .unwrap();
    let dof = |name: &str| {
        hand.joints[hand.joint_index(name).unwrap()]
            .dof_index
            .unwrap()
    };
    let linear: Vec<_> = hand.couplings.iter().filter_map(Coupling::linear).collect();
    assert!(
        linear.contains(&(dof("ff_dip"), dof("ff_pip"), 1.0, 0.0)),
        "{linear:?}"
    );
    assert_eq!(linear.len(), 2);
}

#[test]
fn mjcf_body_with_two_joints_gets_an_intermediate_link() {
    let xml = r#"<mujoco><compiler angle="radian"/><worldbody><body name="base">
        <geom type="sphere" size="0.01"/>
        <body name="knuckle" pos="0 0 0.1">
          <joint name="abd" axis="0 1 0" range="-0.5 0.5"/>
          <joint name="flex" axis="1 0 0" range="0 1.5"/>
          <geom type="capsule" fromto="0 0 0 0 0 0.04" size="0.008"/>
        </body></body></worldbody></mujoco>"#;
    let hand = HandModel::from_mjcf_str(xml, ".", &HandLoadOptions::default()).unwrap();
    assert_eq!(hand.dof(), 2);
    assert!(hand.link_index("knuckle/abd").is_some());
    let knuckle = hand.link_index("knuckle").unwrap();
    let mut poses = Vec::new();
    // flex = 90° about x (applied after abd): the finger's z axis points along −y.
    hand.forward_kinematics(&Isometry3::identity(), &[0.0, FRAC_PI_2], &mut poses)
        .unwrap();
    assert_close(
        poses[knuckle].rotation * Vector3::z(),
        -Vector3::y(),
        1e-12,
        "flex",
    );
    // abd = 90° about y then flex: MuJoCo composes in body order.
    hand.forward_kinematics(&Isometry3::identity(), &[FRAC_PI_2, FRAC_PI_2], &mut poses)
        .unwrap();
    let expected = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), FRAC_PI_2)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2);
    assert!(poses[knuckle].rotation.angle_to(&expected) < 1e-12);
}
