//! Helpers shared by the simulation tests: fixtures, analytic grasps, assertions.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use holdfast::grasp::{GraspRecord, RootPose};
use holdfast::hand::{HandLoadOptions, HandModel};
use holdfast::mesh::ObjectModel;
use holdfast::sim::{
    GraspResult, ProtocolParams, ValidationOutput, link_object_distances, validate_grasps,
};
use nalgebra::{Isometry3, Vector3};

pub fn fixture(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures").join(rel)
}

pub fn hand(name: &str) -> HandModel {
    HandModel::load(fixture(&format!("hands/{name}")), &HandLoadOptions::default()).unwrap()
}

pub fn object(name: &str) -> ObjectModel {
    ObjectModel::load(&fixture(&format!("objects/{name}"))).unwrap()
}

pub fn grasp(root: &Isometry3<f64>, joints: &[(&str, f64)]) -> GraspRecord {
    GraspRecord {
        root: RootPose::from_isometry(root),
        joints: joints.iter().map(|(n, v)| (n.to_string(), *v)).collect::<BTreeMap<_, _>>(),
        contacts: vec![],
        energy: BTreeMap::new(),
        passed_filter: None,
    }
}

/// The jaw below the box (0.06 × 0.04 × 0.10 m, centred): fingers along +z overlap the box's
/// lower 3 cm and close on its ±y faces; `dz` shifts the hand along z.
pub fn jaw_root(dz: f64) -> Isometry3<f64> {
    Isometry3::translation(0.0, 0.0, -0.08 + dz)
}

pub fn run(
    hand: &HandModel,
    object: &ObjectModel,
    grasps: &[GraspRecord],
    params: &ProtocolParams,
) -> ValidationOutput {
    let start = std::time::Instant::now();
    let out = validate_grasps(hand, object, grasps, params, &|_, _| {}, &AtomicBool::new(false))
        .unwrap();
    eprintln!(
        "{} on {} grasp(s): {:.0} ms",
        hand.name,
        grasps.len(),
        start.elapsed().as_secs_f64() * 1e3
    );
    out
}

/// Some link touches the object (within 0.5 mm) and none penetrates beyond the pre-check.
pub fn assert_touching(hand: &HandModel, object: &ObjectModel, g: &GraspRecord) {
    let (root, q) = g.configuration(hand).unwrap();
    let d = link_object_distances(hand, object, &root, &q, 0.01).unwrap();
    let min = d.iter().map(|l| l.distance_m).fold(f64::INFINITY, f64::min);
    assert!(min < 5e-4, "nearest link is {min} m away: {d:?}");
    assert!(min > -ProtocolParams::default().max_penetration_m, "penetrates {min} m");
}

/// The smallest s in [0, s_max] at which a link whose name starts with `prefix` touches the
/// object, with `joints` at s·weight (others as in `base`).
pub fn close_until_touch(
    hand: &HandModel,
    object: &ObjectModel,
    root: &Isometry3<f64>,
    base: &[(&str, f64)],
    joints: &[(&str, f64)],
    prefix: &str,
    s_max: f64,
) -> f64 {
    let gap = |s: f64| {
        let mut all: Vec<(&str, f64)> = base.to_vec();
        all.extend(joints.iter().map(|(n, w)| (*n, w * s)));
        let (root, q) = grasp(root, &all).configuration(hand).unwrap();
        link_object_distances(hand, object, &root, &q, 0.05)
            .unwrap()
            .iter()
            .filter(|l| l.link.starts_with(prefix))
            .map(|l| l.distance_m)
            .fold(0.05, f64::min)
    };
    let mut lo = 0.0;
    let mut hi = lo;
    while gap(hi) > 0.0 {
        lo = hi;
        hi += 0.02;
        assert!(hi <= s_max, "{prefix} never reaches the object");
    }
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if gap(mid) > 0.0 { lo = mid } else { hi = mid }
    }
    hi
}

pub fn assert_holds(r: &GraspResult, what: &str) {
    for t in &r.trials {
        eprintln!(
            "{what} {}: displacement {:.3} mm, rotation {:.3}°, held {}",
            t.direction,
            t.displacement_m * 1e3,
            t.rotation_deg,
            t.held
        );
    }
    assert!(r.success, "{what}: {:?} on {:?}", r.failure_reason, r.failed_trial);
    assert_eq!(r.trials.len(), 6);
    assert!(r.trials.iter().all(|t| t.held));
}

/// Every `expected` prefix names at least one contact link; no contact on `forbidden` links.
pub fn assert_contact_links(r: &GraspResult, expected: &[&str], forbidden: &[&str]) {
    let links: Vec<&str> = r.contacts.iter().map(|c| c.link.as_str()).collect();
    for e in expected {
        assert!(links.iter().any(|l| l.starts_with(e)), "no contact on {e}*: {links:?}");
    }
    for f in forbidden {
        assert!(!links.contains(f), "unexpected contact on {f}: {links:?}");
    }
}

/// In every held trial the summed contact force (normal + friction) on the object balances
/// gravity: |F + m·g| ≤ 10 % of m·|g|. Prints the ratio F·(−ĝ) / (m |g|).
pub fn assert_force_balance(r: &GraspResult, g: f64, what: &str) {
    let weight = r.object_mass_kg * g;
    for t in &r.trials {
        let dir = direction(&t.direction);
        let f = Vector3::from(t.contact_force_n);
        let ratio = f.dot(&-dir) / weight;
        let residual = (f + dir * weight).norm() / weight;
        eprintln!("{what} {}: support ratio {ratio:.4}, residual {residual:.4}", t.direction);
        assert!(residual <= 0.1, "{what} {}: F = {f:?}, m g = {weight}", t.direction);
    }
}

pub fn direction(name: &str) -> Vector3<f64> {
    let v = holdfast::sim::SIX_DIRECTIONS
        .iter()
        .find(|(d, _)| *d == name)
        .unwrap()
        .1;
    Vector3::from(v)
}
