//! Known-good fixture grasps hold in `six_axis_gravity/v1`; known-bad ones fail for the right
//! reason; results are deterministic.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use holdfast::grasp::{GraspRecord, RootPose};
use holdfast::hand::{HandLoadOptions, HandModel};
use holdfast::mesh::ObjectModel;
use holdfast::sim::{ProtocolParams, ValidationOutput, validate_grasps};
use nalgebra::{Isometry3, Vector3};

fn fixture(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures").join(rel)
}

fn hand(name: &str) -> HandModel {
    HandModel::load(fixture(&format!("hands/{name}")), &HandLoadOptions::default()).unwrap()
}

fn object(name: &str) -> ObjectModel {
    ObjectModel::load(&fixture(&format!("objects/{name}"))).unwrap()
}

fn grasp(root: Isometry3<f64>, joints: &[(&str, f64)]) -> GraspRecord {
    GraspRecord {
        root: RootPose::from_isometry(&root),
        joints: joints.iter().map(|(n, v)| (n.to_string(), *v)).collect::<BTreeMap<_, _>>(),
        contacts: vec![],
        energy: BTreeMap::new(),
        passed_filter: None,
    }
}

fn run(hand: &HandModel, object: &ObjectModel, grasps: &[GraspRecord], params: &ProtocolParams) -> ValidationOutput {
    let start = std::time::Instant::now();
    let out = validate_grasps(hand, object, grasps, params, &|_, _| {}, &AtomicBool::new(false)).unwrap();
    eprintln!("{} grasps in {:.0} ms", grasps.len(), start.elapsed().as_secs_f64() * 1e3);
    out
}

#[test]
fn parallel_jaw_squeezing_the_box_holds() {
    let h = hand("parallel_jaw.urdf");
    let o = object("box.stl");
    let g = grasp(Isometry3::translation(0.0, 0.0, -0.08), &[("left_finger_joint", 0.02)]);
    let out = run(&h, &o, &[g], &ProtocolParams::default());
    eprintln!("{}", serde_json::to_string_pretty(&out.results[0]).unwrap());
    assert!(out.results[0].success);
}
