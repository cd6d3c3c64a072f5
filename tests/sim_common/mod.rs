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
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

pub fn fixture(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(rel)
}

pub fn hand(name: &str) -> HandModel {
    HandModel::load(
        fixture(&format!("hands/{name}")),
        &HandLoadOptions::default(),
    )
    .unwrap()
}

pub fn object(name: &str) -> ObjectModel {
    ObjectModel::load(&fixture(&format!("objects/{name}"))).unwrap()
}

pub fn grasp(root: &Isometry3<f64>, joints: &[(&str, f64)]) -> GraspRecord {
    GraspRecord {
        root: RootPose::from_isometry(root),
        joints: joints
            .iter()
            .map(|(n, v)| (n.to_string(), *v))
            .collect::<BTreeMap<_, _>>(),
        contacts: vec![],
        energy: BTreeMap::new(),
        passed_filter: None,
        pregrasp_joints: None,
        squeeze_joints: None,
        object_scale: None,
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
    let out = validate_grasps(
        hand,
        object,
        grasps,
        params,
        &|_, _| {},
        &AtomicBool::new(false),
    )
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
    let d =
        link_object_distances(hand, object, &root, &q, 0.01, &ProtocolParams::default()).unwrap();
    let min = d.iter().map(|l| l.distance_m).fold(f64::INFINITY, f64::min);
    assert!(min < 5e-4, "nearest link is {min} m away: {d:?}");
    assert!(
        min > -ProtocolParams::default().squeeze.max_penetration_m,
        "penetrates {min} m"
    );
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
        link_object_distances(hand, object, &root, &q, 0.05, &ProtocolParams::default())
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
    assert!(
        r.success,
        "{what}: {:?} on {:?}",
        r.failure_reason, r.failed_trial
    );
    assert_eq!(r.trials.len(), 6);
    assert!(r.trials.iter().all(|t| t.held));
}

/// Every `expected` prefix names at least one contact link; no contact on `forbidden` links.
pub fn assert_contact_links(r: &GraspResult, expected: &[&str], forbidden: &[&str]) {
    let links: Vec<&str> = r.contacts.iter().map(|c| c.link.as_str()).collect();
    for e in expected {
        assert!(
            links.iter().any(|l| l.starts_with(e)),
            "no contact on {e}*: {links:?}"
        );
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
        let dir = direction(t.direction);
        let f = Vector3::from(t.contact_force_n);
        let ratio = f.dot(&-dir) / weight;
        let residual = (f + dir * weight).norm() / weight;
        eprintln!(
            "{what} {}: support ratio {ratio:.4}, residual {residual:.4}",
            t.direction
        );
        assert!(
            residual <= 0.1,
            "{what} {}: F = {f:?}, m g = {weight}",
            t.direction
        );
    }
}

pub fn direction(direction: holdfast::sim::Direction) -> Vector3<f64> {
    Vector3::from(direction.vector())
}

/// The analytic three-finger grasp: cylinder axis along the hand's x (object z), centre 4 cm
/// above the palm face, proximal links turned in until they touch it.
pub fn three_finger_cylinder_grasp(
    h: &holdfast::hand::HandModel,
    o: &holdfast::mesh::ObjectModel,
) -> holdfast::grasp::GraspRecord {
    // Hand x → object z, hand y → object x, hand z → object y.
    let r =
        Rotation3::from_matrix_unchecked(Matrix3::new(0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0));
    let zc = 0.04;
    let root = Isometry3::from_parts(
        Translation3::new(0.0, -zc, 0.0),
        UnitQuaternion::from_rotation_matrix(&r),
    );
    // Closed form: the proximal inner face touches the circle when 0.05 cos θ − zc sin θ = 0.043.
    let (a, b) = (0.05_f64, zc);
    let theta = (0.043 / a.hypot(b)).acos() - b.atan2(a);
    let joints: Vec<(&str, f64)> = ["finger_a", "finger_b", "finger_c"]
        .iter()
        .flat_map(|f| {
            [
                (leak(format!("{f}_proximal_joint")), theta),
                (leak(format!("{f}_medial_joint")), 0.0),
            ]
        })
        .collect();
    let g = grasp(&root, &joints);
    assert_touching(h, o, &g);
    g
}

/// The analytic five-finger grasp: sphere centre in front of the palm (−y), fingers curled
/// (MCP = PIP = DIP) and the thumb flexed until each touches it.
pub fn five_finger_sphere_grasp(
    h: &holdfast::hand::HandModel,
    o: &holdfast::mesh::ObjectModel,
) -> holdfast::grasp::GraspRecord {
    let centre = Vector3::new(0.0, -0.011 - 0.040 - 0.001, 0.085);
    let root = Isometry3::translation(-centre.x, -centre.y, -centre.z);
    let mut joints: Vec<(&str, f64)> = vec![];
    for f in ["ff", "mf", "rf", "lf"] {
        let names = [
            leak(format!("{f}_mcp")),
            leak(format!("{f}_pip")),
            leak(format!("{f}_dip")),
        ];
        let s = close_until_touch(h, o, &root, &joints, &names.map(|n| (n, 1.0)), f, 1.4);
        joints.extend(names.map(|n| (n, s)));
    }
    let names = [("th_mcp", 1.0), ("th_ip", 1.0)];
    let s = close_until_touch(h, o, &root, &joints, &names, "th_", 1.3);
    joints.extend(names.map(|(n, w)| (n, w * s)));
    let g = grasp(&root, &joints);
    assert_touching(h, o, &g);
    g
}

fn leak(s: String) -> &'static str {
    Box::leak(s.into_boxed_str())
}

/// A reference hand from `../shared/hands` (`rel` below it), when that directory is present
/// beside the repository (as in CI); `None` otherwise.
pub fn shared_hand(rel: &str) -> Option<HandModel> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/hands")
        .join(rel);
    if !path.exists() {
        eprintln!("skipped: {} not present", path.display());
        return None;
    }
    Some(HandModel::load(&path, &HandLoadOptions::default()).unwrap())
}

/// Allegro (`allegro_right/right_hand.xml`) on the fixture box: grasp 10 of the validation
/// study (synthesized). Its thumb base starts 1.5 mm inside the box; in v5 and v6 it holds all six
/// trials within 1.3 mm and 2.3° (228 steps).
pub const ALLEGRO_BOX_GRASP: &str = r#"{"grasps": [{"root": {"position": [0.020905110869470417,
    0.04757272543082651, 0.010987301047865237], "quat_wxyz": [-0.5685723239949965,
    0.2810904953807489, -0.25643438221706094, 0.7293524891371029]}, "joints": {"ffj0": 0.0,
    "ffj1": 0.706999999992244, "ffj2": 0.7677236803199529, "ffj3": 0.6957884302476874,
    "mfj0": -0.001498120237179408, "mfj1": 0.582877144654321, "mfj2": 0.7623904469139182,
    "mfj3": 0.691514980548429, "rfj0": 0.3484944858649792, "rfj1": 1.0180249984358123,
    "rfj2": 0.6010865051020752, "rfj3": 1.0469899586549067, "thj0": 0.9651093653860192,
    "thj1": 0.04651562851739934, "thj2": 0.6466922583745804,
    "thj3": 0.7527014018454532}}]}"#;

/// Shadow (`shadow_dexgraspnet/shadow_hand_wrist_free.xml`) on the fixture sphere: grasp 5 of
/// the validation study (synthesized); in v5 it holds all six trials within 1.5 mm and 2.9°
/// (331 steps).
pub const SHADOW_SPHERE_GRASP: &str = r#"{"grasps": [{"root": {"position": [0.03472727763453937,
    -0.12693938813562106, 0.017528622029897065], "quat_wxyz": [0.39137177249418004,
    -0.6300130562819308, 0.1478299136126359, 0.6542614165991631]}, "joints": {
    "robot0:FFJ0": 0.6587745585812456, "robot0:FFJ1": 0.6810686103264498,
    "robot0:FFJ2": 0.15139709050581995, "robot0:FFJ3": 0.2933863379217475,
    "robot0:LFJ0": 0.7854637218287644, "robot0:LFJ1": 0.7245125061525648,
    "robot0:LFJ2": 0.7971391341817684, "robot0:LFJ3": 0.058196111432562966,
    "robot0:LFJ4": 0.6887807812149446, "robot0:MFJ0": 0.47586957907393385,
    "robot0:MFJ1": 0.3833104320086284, "robot0:MFJ2": 0.548297595525144,
    "robot0:MFJ3": 0.3322876949637903, "robot0:RFJ0": 0.7855096170218948,
    "robot0:RFJ1": 0.76142896668284, "robot0:RFJ2": 0.8072468461766688,
    "robot0:RFJ3": 0.11845419000612939, "robot0:THJ0": -0.23030593001386884,
    "robot0:THJ1": 0.047655122891619994, "robot0:THJ2": 0.19715240608073295,
    "robot0:THJ3": 0.7075877888994111, "robot0:THJ4": -0.0524363596313959}}]}"#;

/// Shadow on the fixture box: grasp 4 of the validation study (synthesized); its squeeze bends
/// the first finger's distal joint past what the tendon allows when tendons are ignored (v6).
pub const SHADOW_BOX_GRASP: &str = r#"{"grasps": [{"root": {"position": [0.1773946917587208, -0.0033626027084311633,
    -0.03869992876557462], "quat_wxyz": [-0.7039297483248945, -0.03349405358701934,
    0.6623688054370215, 0.2542216029008716]}, "joints": {"robot0:FFJ0": 0.8562062280667634,
    "robot0:FFJ1": 0.6256216034621964, "robot0:FFJ2": 0.7444088009313583, "robot0:FFJ3":
    0.10649468764389891, "robot0:LFJ0": 0.7854855448185561, "robot0:LFJ1": 0.7857049036746239,
    "robot0:LFJ2": 0.7857957337237148, "robot0:LFJ3": 0.00015732972812580785, "robot0:LFJ4":
    0.39234367893200955, "robot0:MFJ0": 0.054877384154097306, "robot0:MFJ1": 0.17228392028402312,
    "robot0:MFJ2": 0.03717795440483247, "robot0:MFJ3": 0.21927331759820604, "robot0:RFJ0":
    4.821659088593089e-05, "robot0:RFJ1": 0.04767029501749828, "robot0:RFJ2": 0.23915091589612084,
    "robot0:RFJ3": 0.16099489494502345, "robot0:THJ0": -0.7858118222410834, "robot0:THJ1":
    -1.5683461280815505e-05, "robot0:THJ2": -0.00021803426659286918, "robot0:THJ3":
    0.6107503280578787, "robot0:THJ4": 0.00015865918328863466}}]}"#;

/// The one grasp record of a study-grasp document.
pub fn study_grasp(document: &str) -> GraspRecord {
    holdfast::grasp::parse_grasps(document).unwrap().remove(0)
}
