//! The datasets' grasp formats: files written the way DexGraspNet, DexGraspBench and BODex
//! write them (`scripts/write-dataset-records.py`, by NumPy) read to the values they hold;
//! holdfast → dataset → holdfast round trips; our files read back by NumPy itself.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use holdfast::grasp::formats::{read_bodex, read_dexgraspnet, write_bodex, write_dexgraspnet};
use holdfast::grasp::pickle::{PyValue, read_npy_objects, read_pickle};
use holdfast::grasp::{GraspRecord, RootPose};
use holdfast::hand::{HandLoadOptions, HandModel};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn hand(path: &Path) -> HandModel {
    HandModel::load(path, &HandLoadOptions::default()).unwrap()
}

fn three_finger() -> HandModel {
    hand(&repo().join("fixtures/hands/three_finger.urdf"))
}

fn shared(rel: &str) -> Option<PathBuf> {
    let p = repo().join("../shared/hands").join(rel);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("note: {} absent; test skipped", p.display());
        None
    }
}

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(repo().join("fixtures/formats").join(name)).unwrap()
}

fn expected() -> Value {
    serde_json::from_slice(&fixture("expected.json")).unwrap()
}

fn isometry(pose: &RootPose) -> Isometry3<f64> {
    pose.to_isometry().unwrap()
}

/// Position difference (m) and rotation angle (rad) between two poses.
fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm(),
        a.rotation.angle_to(&b.rotation),
    )
}

fn assert_pose_eq(a: &Isometry3<f64>, b: &Isometry3<f64>, tolerance: f64, context: &str) {
    let (position, angle) = pose_error(a, b);
    assert!(
        position <= tolerance && angle <= tolerance,
        "{context}: poses differ by {position:e} m, {angle:e} rad"
    );
}

fn assert_joints_eq(
    ours: &BTreeMap<String, f64>,
    theirs: &serde_json::Map<String, Value>,
    context: &str,
) {
    assert_eq!(ours.len(), theirs.len(), "{context}: {ours:?}");
    for (name, value) in theirs {
        let value = value.as_f64().unwrap();
        assert!(
            (ours[name] - value).abs() <= 1e-12,
            "{context}: {name} {} vs {value}",
            ours[name]
        );
    }
}

fn expected_frame(record: &Value) -> Isometry3<f64> {
    serde_json::from_value::<RootPose>(record["frame"].clone())
        .unwrap()
        .to_isometry()
        .unwrap()
}

#[test]
fn dexgraspnet_records_read_to_their_values() {
    let hand = three_finger();
    let converted = read_dexgraspnet(&hand, &fixture("dexgraspnet_three_finger.npy")).unwrap();
    let expected = expected();
    let records = expected["dexgraspnet_three_finger.npy"].as_array().unwrap();
    assert_eq!(converted.grasps.len(), records.len());
    for (k, (grasp, record)) in converted.grasps.iter().zip(records).enumerate() {
        let context = format!("grasp {k}");
        // The URDF's root link is the description frame: no offset.
        assert_pose_eq(
            &isometry(&grasp.root),
            &expected_frame(record),
            1e-12,
            &context,
        );
        assert_joints_eq(
            &grasp.joints,
            record["joints"].as_object().unwrap(),
            &context,
        );
        assert_eq!(grasp.object_scale, record["object_scale"].as_f64());
        assert_eq!(
            grasp.energy["total"],
            record["energy_total"].as_f64().unwrap()
        );
    }
    assert!(converted.warnings.iter().any(|w| w.contains("qpos_st")));
}

#[test]
fn dexgraspbench_records_read_to_their_values_in_protocols_2_and_4() {
    let hand = three_finger();
    let expected = expected();
    for file in [
        "dexgraspbench_three_finger.npy",
        "dexgraspbench_three_finger_protocol2.npy",
    ] {
        let converted = read_bodex(&hand, &fixture(file)).unwrap();
        let record = &expected[file][0];
        assert_eq!(converted.grasps.len(), 1, "{file}");
        let grasp = &converted.grasps[0];
        // float32 poses; the object's pose is composed in f64 on both sides.
        assert_pose_eq(&isometry(&grasp.root), &expected_frame(record), 1e-9, file);
        assert_joints_eq(&grasp.joints, record["joints"].as_object().unwrap(), file);
        assert_joints_eq(
            grasp.pregrasp_joints.as_ref().unwrap(),
            record["pregrasp_joints"].as_object().unwrap(),
            file,
        );
        assert_joints_eq(
            grasp.squeeze_joints.as_ref().unwrap(),
            record["squeeze_joints"].as_object().unwrap(),
            file,
        );
        // A NumPy float64 scalar in the file.
        assert_eq!(grasp.object_scale, Some(0.08), "{file}");
        // The three stages share the wrist: nothing is dropped.
        assert!(
            converted.warnings.is_empty(),
            "{file}: {:?}",
            converted.warnings
        );
    }
}

#[test]
fn bodex_raw_output_reads_every_grasp() {
    let hand = three_finger();
    let converted = read_bodex(&hand, &fixture("bodex_raw_three_finger.npy")).unwrap();
    let expected = expected();
    let records = expected["bodex_raw_three_finger.npy"].as_array().unwrap();
    assert_eq!(converted.grasps.len(), 4);
    for (k, (grasp, record)) in converted.grasps.iter().zip(records).enumerate() {
        let context = format!("grasp {k}");
        assert_pose_eq(
            &isometry(&grasp.root),
            &expected_frame(record),
            1e-9,
            &context,
        );
        assert_joints_eq(
            &grasp.joints,
            record["joints"].as_object().unwrap(),
            &context,
        );
    }
}

/// Random grasps of `hand` with every independent joint, a pregrasp, a squeeze and a scale.
fn random_grasps(hand: &HandModel, count: usize, seed: u64) -> Vec<GraspRecord> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let joints = |rng: &mut ChaCha8Rng| {
        let mut q: Vec<f64> = (0..hand.dof())
            .map(|_| rng.random_range(-0.5..1.5))
            .collect();
        hand.apply_couplings(&mut q);
        (0..hand.dof())
            .map(|k| (hand.dof_joint(k).name.clone(), q[k]))
            .collect::<BTreeMap<_, _>>()
    };
    (0..count)
        .map(|_| {
            let axis = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let root = Isometry3::from_parts(
                Vector3::from_fn(|_, _| rng.random_range(-0.2..0.2)).into(),
                UnitQuaternion::from_scaled_axis(axis * 3.0),
            );
            GraspRecord {
                root: RootPose::from_isometry(&root),
                joints: joints(&mut rng),
                contacts: Vec::new(),
                energy: BTreeMap::from([("total".to_owned(), rng.random_range(0.0..5.0))]),
                passed_filter: None,
                pregrasp_joints: Some(joints(&mut rng)),
                squeeze_joints: Some(joints(&mut rng)),
                object_scale: Some(rng.random_range(0.05..0.2)),
            }
        })
        .collect()
}

fn assert_round_trip(hand: &HandModel, before: &[GraspRecord], after: &[GraspRecord], what: &str) {
    assert_eq!(before.len(), after.len());
    for (k, (a, b)) in before.iter().zip(after).enumerate() {
        let context = format!("{what}, grasp {k}");
        assert_pose_eq(&isometry(&a.root), &isometry(&b.root), 1e-9, &context);
        for stage in [
            (&a.joints, &b.joints),
            (
                a.pregrasp_joints.as_ref().unwrap(),
                b.pregrasp_joints.as_ref().expect("a pregrasp"),
            ),
            (
                a.squeeze_joints.as_ref().unwrap(),
                b.squeeze_joints.as_ref().expect("a squeeze"),
            ),
        ] {
            for k in 0..hand.dof() {
                let name = &hand.dof_joint(k).name;
                assert!(
                    (stage.0[name] - stage.1[name]).abs() <= 1e-9,
                    "{context}: {name} {} vs {}",
                    stage.0[name],
                    stage.1[name]
                );
            }
        }
        assert_eq!(a.object_scale, b.object_scale, "{context}");
    }
}

fn round_trips(hand: &HandModel, seed: u64) {
    let grasps = random_grasps(hand, 24, seed);
    let npy = write_dexgraspnet(hand, &grasps).unwrap();
    let back = read_dexgraspnet(hand, &npy).unwrap();
    assert_round_trip(
        hand,
        &grasps,
        &back.grasps,
        "holdfast → dexgraspnet → holdfast",
    );
    let (files, warnings) = write_bodex(hand, &grasps, "objects/mug").unwrap();
    assert!(warnings.is_empty(), "{warnings:?}");
    let back: Vec<GraspRecord> = files
        .iter()
        .flat_map(|file| read_bodex(hand, file).unwrap().grasps)
        .collect();
    assert_round_trip(hand, &grasps, &back, "holdfast → bodex → holdfast");
}

#[test]
fn holdfast_round_trips_through_both_formats_to_1e_9() {
    round_trips(&three_finger(), 1);
    round_trips(&hand(&repo().join("fixtures/hands/five_finger.xml")), 2);
}

#[test]
fn shared_hands_round_trip_with_their_root_offsets() {
    let Some(allegro) = shared("allegro_right/right_hand.xml") else {
        return;
    };
    let allegro = hand(&allegro);
    // Menagerie's palm is turned by quat="0 1 0 1" in the file's world frame.
    let expected = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(0.0, 1.0, 0.0, 1.0));
    assert!(allegro.root_offset.rotation.angle_to(&expected) < 1e-12);
    round_trips(&allegro, 3);
    if let Some(shadow) = shared("shadow_dexgraspnet/shadow_hand_wrist_free.xml") {
        let shadow = hand(&shadow);
        assert_eq!(shadow.root_offset, Isometry3::identity());
        round_trips(&shadow, 4);
    }
    // The dataset frame is the file's world frame: the palm sits at the root offset in it.
    let grasps = random_grasps(&allegro, 1, 5);
    let npy = write_dexgraspnet(&allegro, &grasps).unwrap();
    let array = read_npy_objects(&npy).unwrap();
    let holdfast::grasp::pickle::Elements::Objects(records) = array.elements else {
        panic!("object array")
    };
    let qpos = records[0].get("qpos").unwrap();
    let angle = |name: &str| qpos.get(name).unwrap().as_f64().unwrap();
    let frame =
        nalgebra::Rotation3::from_euler_angles(angle("WRJRx"), angle("WRJRy"), angle("WRJRz"));
    let palm = isometry(&grasps[0].root).rotation;
    let composed = UnitQuaternion::from_rotation_matrix(&frame) * allegro.root_offset.rotation;
    assert!(composed.angle_to(&palm) < 1e-9);
}

#[test]
fn joint_names_that_do_not_match_are_listed() {
    let hand = three_finger();
    let mut grasps = random_grasps(&hand, 1, 6);
    let value = grasps[0].joints.remove("finger_a_medial_joint").unwrap();
    grasps[0].joints.insert("finger_z_joint".to_owned(), value);
    // Written by name through the DexGraspNet layout, as another tool would.
    let record = PyValue::dict([
        ("scale", PyValue::Float(0.1)),
        (
            "qpos",
            PyValue::Dict(
                grasps[0]
                    .joints
                    .iter()
                    .map(|(k, v)| (PyValue::Str(k.clone()), PyValue::Float(*v)))
                    .chain(
                        ["WRJTx", "WRJTy", "WRJTz", "WRJRx", "WRJRy", "WRJRz"]
                            .iter()
                            .map(|k| (PyValue::Str((*k).to_owned()), PyValue::Float(0.0))),
                    )
                    .collect(),
            ),
        ),
    ]);
    let npy = holdfast::grasp::pickle::write_npy_objects(&[1], vec![record]).unwrap();
    let error = read_dexgraspnet(&hand, &npy).unwrap_err();
    assert!(
        error.message.contains("grasp 0")
            && error.message.contains("unknown finger_z_joint")
            && error.message.contains("missing finger_a_medial_joint"),
        "{}",
        error.message
    );
}

#[test]
fn hostile_pickles_are_errors_that_say_why() {
    // A global that would run code in Python.
    let os_system = b"\x80\x02cos\nsystem\nq\x00X\x02\x00\x00\x00lsq\x01\x85q\x02Rq\x03.";
    let error = read_pickle(os_system).unwrap_err();
    assert!(error.message.contains("os.system"), "{}", error.message);
    // Truncated at every length: an error, never a panic.
    let file = fixture("dexgraspbench_three_finger.npy");
    for end in 0..file.len() {
        assert!(read_npy_objects(&file[..end]).is_err(), "{end}");
    }
    // A memo reference repeated until it would claim gigabytes.
    let mut bomb = b"\x80\x02]q\x00(".to_vec();
    bomb.extend(std::iter::repeat_n(b"K\x01".as_slice(), 1000).flatten());
    bomb.extend(b"e");
    for _ in 0..16 {
        // [x, x] of the list so far (memo 0), doubling its size each time.
        bomb.extend(b"q\x00](h\x00h\x00e");
    }
    bomb.extend(b"0.");
    let error = read_pickle(&bomb).unwrap_err();
    assert!(
        error.message.contains("expands") || error.message.contains("stack"),
        "{}",
        error.message
    );
    // Containers nested a million deep (tuples of tuples, of a list; marks in marks):
    // refused at the 65th level, before dropping or copying them could recurse that deep.
    for (start, step) in [
        (b")".as_slice(), b"\x85".as_slice()),
        (b"]", b"\x85"),
        (b"", b"("),
    ] {
        let mut deep = b"\x80\x02".to_vec();
        deep.extend(start);
        deep.extend(std::iter::repeat_n(step, 1_000_000).flatten());
        deep.extend(b".");
        let error = read_pickle(&deep).unwrap_err();
        assert!(
            error.message.contains("nested deeper") || error.message.contains("stack too deep"),
            "{}",
            error.message
        );
    }
    // A NumPy scalar of a 16-byte dtype (found by `holdfast fuzz --target npy`: it sliced
    // past an 8-byte word).
    let mut wide =
        b"\x80\x02cnumpy.core.multiarray\nscalar\ncnumpy\ndtype\nX\x03\x00\x00\x00f16".to_vec();
    wide.extend(b"\x89\x88\x87RC\x10");
    wide.extend([0u8; 16]);
    wide.extend(b"\x86R.");
    let error = read_pickle(&wide).unwrap_err();
    assert!(error.message.contains("f16"), "{}", error.message);
    // Headers nested deep (found by `holdfast fuzz --target npy`: npyz's literal parser
    // takes time exponential in the depth) are refused before they are parsed.
    let mut nested = b"\x93NUMPY\x01\x00".to_vec();
    let header = format!("{{'descr':{}", "{".repeat(110));
    nested.extend((header.len() as u16).to_le_bytes());
    nested.extend(header.as_bytes());
    let started = std::time::Instant::now();
    let error = read_npy_objects(&nested).unwrap_err();
    assert!(error.message.contains("nests deeper"), "{}", error.message);
    assert!(started.elapsed().as_secs_f64() < 1.0);
    // Not an object array.
    let mut numbers = Vec::new();
    numbers.extend(b"\x93NUMPY\x01\x00");
    let header = "{'descr': '<f8', 'fortran_order': False, 'shape': (2,), }";
    let padded = format!("{header:<117}\n");
    numbers.extend((padded.len() as u16).to_le_bytes());
    numbers.extend(padded.as_bytes());
    numbers.extend([0u8; 16]);
    let error = read_npy_objects(&numbers).unwrap_err();
    assert!(error.message.contains("<f8"), "{}", error.message);
}

/// Our files load in NumPy with the values we wrote (CI sets `HOLDFAST_REQUIRE_NUMPY=1` and
/// installs NumPy; elsewhere the test notes its absence).
#[test]
fn numpy_loads_what_we_write() {
    let required = std::env::var_os("HOLDFAST_REQUIRE_NUMPY").is_some();
    let probe = std::process::Command::new("python3")
        .args(["-c", "import numpy"])
        .output();
    if !probe.is_ok_and(|o| o.status.success()) {
        assert!(!required, "numpy is not installed (pip install numpy)");
        eprintln!("note: numpy not installed; our .npy files were not loaded by it");
        return;
    }
    let hand = three_finger();
    let grasps = random_grasps(&hand, 3, 7);
    let dir = tempfile::tempdir().unwrap();
    let dexgraspnet = dir.path().join("dexgraspnet.npy");
    std::fs::write(&dexgraspnet, write_dexgraspnet(&hand, &grasps).unwrap()).unwrap();
    let (files, _) = write_bodex(&hand, &grasps, "objects/mug").unwrap();
    let bodex = dir.path().join("0.npy");
    std::fs::write(&bodex, &files[0]).unwrap();
    let script = r#"
import json, sys
import numpy as np
records = np.load(sys.argv[1], allow_pickle=True)
bench = np.load(sys.argv[2], allow_pickle=True).item()
print(json.dumps({
    "dexgraspnet": [{"scale": r["scale"], "qpos": r["qpos"], "energy": r["energy"]} for r in records],
    "grasp_qpos": bench["grasp_qpos"].tolist(),
    "dtype": str(bench["grasp_qpos"].dtype),
    "obj_pose": bench["obj_pose"].tolist(),
    "obj_path": bench["obj_path"],
    "obj_scale": bench["obj_scale"],
}))
"#;
    let out = std::process::Command::new("python3")
        .arg("-c")
        .arg(script)
        .arg(&dexgraspnet)
        .arg(&bodex)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let loaded: Value = serde_json::from_slice(&out.stdout).unwrap();
    let records = loaded["dexgraspnet"].as_array().unwrap();
    assert_eq!(records.len(), 3);
    for (grasp, record) in grasps.iter().zip(records) {
        assert_eq!(record["scale"].as_f64(), grasp.object_scale);
        assert_eq!(
            record["energy"].as_f64(),
            grasp.energy.get("total").copied()
        );
        for (name, value) in &grasp.joints {
            assert_eq!(record["qpos"][name].as_f64(), Some(*value), "{name}");
        }
        assert_eq!(record["qpos"].as_object().unwrap().len(), hand.dof() + 6);
    }
    assert_eq!(loaded["dtype"], "float64");
    let grasp_qpos: Vec<f64> = serde_json::from_value(loaded["grasp_qpos"].clone()).unwrap();
    assert_eq!(grasp_qpos.len(), 7 + hand.dof());
    let root = isometry(&grasps[0].root);
    assert!((grasp_qpos[0] - root.translation.x).abs() < 1e-15);
    assert_eq!(
        loaded["obj_pose"],
        serde_json::json!([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    );
    assert_eq!(loaded["obj_path"], "objects/mug");
    assert_eq!(loaded["obj_scale"].as_f64(), grasps[0].object_scale);
}

/// The root link's offset in the description frame: an MJCF root body's `pos` and `quat`;
/// none when the root body has joints (the world is the root) or when a subtree is cut out.
#[test]
fn root_offset_is_the_root_bodys_pose_in_the_file() {
    let mjcf = |root_attributes: &str, root_joint: &str| {
        format!(
            r#"<mujoco><worldbody>
              <body name="palm" {root_attributes}>{root_joint}
                <geom type="box" size="0.03 0.01 0.04"/>
                <body name="finger" pos="0 0 0.05">
                  <joint name="knuckle" axis="1 0 0" range="0 1.5"/>
                  <geom type="capsule" size="0.008" fromto="0 0 0 0 0 0.04"/>
                </body>
              </body></worldbody></mujoco>"#
        )
    };
    let load = |text: &str, root_link: Option<&str>| {
        let options = HandLoadOptions {
            root_link: root_link.map(str::to_owned),
            ..HandLoadOptions::default()
        };
        HandModel::from_mjcf_str(text, ".", &options).unwrap()
    };
    let turned = load(&mjcf(r#"pos="0.1 0 0.2" quat="0 1 0 1""#, ""), None);
    let expected = Isometry3::from_parts(
        Vector3::new(0.1, 0.0, 0.2).into(),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(0.0, 1.0, 0.0, 1.0)),
    );
    assert_pose_eq(&turned.root_offset, &expected, 1e-15, "turned palm");
    let plain = load(&mjcf("", ""), None);
    assert_eq!(plain.root_offset, Isometry3::identity());
    let cut = load(&mjcf(r#"quat="0 1 0 1""#, ""), Some("finger"));
    assert_eq!(cut.root_offset, Isometry3::identity());
    let free_palm = load(
        &mjcf(
            r#"quat="0 1 0 1""#,
            r#"<joint name="slide" type="slide" axis="0 0 1"/>"#,
        ),
        None,
    );
    assert_eq!(free_palm.links[free_palm.root].name, "world");
    assert_eq!(free_palm.root_offset, Isometry3::identity());
}
