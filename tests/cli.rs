//! End-to-end tests of the `holdfast` binary: JSON on stdout for good input, exit code 2 and
//! a JSON error naming the problem on stderr for bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use holdfast::sim::ProtocolParams;
use serde_json::Value;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn shared_hands() -> Option<PathBuf> {
    let dir = repo().join("../shared/hands");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!(
            "note: {} absent, skipping shared-hand checks",
            dir.display()
        );
        None
    }
}

fn holdfast(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_holdfast"))
        .args(args)
        .output()
        .expect("the holdfast binary runs")
}

/// Runs a command that must succeed and returns its stdout as JSON.
fn json_ok(args: &[&str]) -> Value {
    let out = holdfast(args);
    assert!(
        out.status.success(),
        "{args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON document")
}

/// Runs a command that must fail with exit code 2 and returns the `error` object from stderr.
fn json_err(args: &[&str]) -> Value {
    let out = holdfast(args);
    assert_eq!(
        out.status.code(),
        Some(2),
        "{args:?} should exit 2; stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: Value = serde_json::from_slice(&out.stderr).unwrap_or_else(|e| {
        panic!(
            "stderr is not JSON ({e}): {}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    let error = doc["error"].clone();
    assert!(error["kind"].is_string(), "error.kind missing: {doc}");
    assert!(error["message"].is_string(), "error.message missing: {doc}");
    error
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> String {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    path.to_str().unwrap().to_owned()
}

#[test]
fn inspect_object_sphere_matches_analytic_volume_and_area() {
    let report = json_ok(&["inspect-object", "fixtures/objects/sphere.obj"]);
    let radius = 0.04_f64;
    let volume = report["volume"].as_f64().unwrap();
    let area = report["surface_area"].as_f64().unwrap();
    let analytic_volume = 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3);
    let analytic_area = 4.0 * std::f64::consts::PI * radius.powi(2);
    assert!(
        (volume / analytic_volume - 1.0).abs() < 0.01,
        "volume {volume}"
    );
    assert!((area / analytic_area - 1.0).abs() < 0.01, "area {area}");
    assert_eq!(report["watertight"], true);
    assert_eq!(report["oriented"], true);
    assert_eq!(report["components"], 1);
    for key in [
        "vertices",
        "triangles",
        "bbox",
        "center_of_mass",
        "characteristic_length",
        "repairs",
        "problems",
    ] {
        assert!(!report[key].is_null(), "key {key} missing");
    }
}

#[test]
fn inspect_object_repairs_an_inverted_mesh_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo().join("fixtures/objects/sphere.obj")).unwrap();
    // Reverse every face's winding: the solid turns inside out.
    let inverted: String = text
        .lines()
        .map(|line| match line.strip_prefix("f ") {
            Some(rest) => {
                let mut idx: Vec<&str> = rest.split_whitespace().collect();
                idx.reverse();
                format!("f {}\n", idx.join(" "))
            }
            None => format!("{line}\n"),
        })
        .collect();
    let path = write(dir.path(), "inverted.obj", inverted.as_bytes());
    let report = json_ok(&["inspect-object", &path]);
    assert!(report["volume"].as_f64().unwrap() > 0.0);
    let repairs = report["repairs"].to_string().to_lowercase();
    assert!(
        repairs.contains("orient") || repairs.contains("invert") || repairs.contains("revers"),
        "repairs do not mention the orientation fix: {repairs}"
    );
}

#[test]
fn every_fixture_loads() {
    for entry in std::fs::read_dir(repo().join("fixtures/objects")).unwrap() {
        let path = entry.unwrap().path();
        let report = json_ok(&["inspect-object", path.to_str().unwrap()]);
        assert!(
            report["volume"].as_f64().unwrap() > 0.0,
            "{}",
            path.display()
        );
        assert_eq!(report["watertight"], true, "{}", path.display());
    }
    for entry in std::fs::read_dir(repo().join("fixtures/hands")).unwrap() {
        let path = entry.unwrap().path();
        let report = json_ok(&["inspect-hand", path.to_str().unwrap()]);
        assert!(report["dof"].as_u64().unwrap() >= 1, "{}", path.display());
    }
}

#[test]
fn shared_hands_report_expected_dof() {
    let Some(hands) = shared_hands() else { return };
    for (file, dof) in [
        ("shadow_dexgraspnet/shadow_hand_wrist_free.xml", 22),
        ("allegro_right/right_hand.xml", 16),
    ] {
        let path = hands.join(file);
        let report = json_ok(&["inspect-hand", path.to_str().unwrap()]);
        assert_eq!(report["dof"], dof, "{file}");
        assert_eq!(report["format"], "mjcf", "{file}");
        for key in [
            "name",
            "links",
            "joints",
            "couplings",
            "contact_candidates",
            "self_collision_pairs",
            "warnings",
        ] {
            assert!(!report[key].is_null(), "{file}: key {key} missing");
        }
    }
}

#[test]
fn empty_mesh_file_is_refused_with_its_name() {
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), "empty.stl", b"");
    let error = json_err(&["inspect-object", &path]);
    assert!(error["file"].as_str().unwrap().ends_with("empty.stl"));
}

#[test]
fn truncated_binary_stl_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(repo().join("fixtures/objects/box.stl")).unwrap();
    let path = write(dir.path(), "truncated.stl", &bytes[..bytes.len() / 2]);
    let error = json_err(&["inspect-object", &path]);
    assert!(error["file"].as_str().unwrap().ends_with("truncated.stl"));
}

#[test]
fn urdf_joint_with_unknown_parent_names_joint_and_link() {
    let dir = tempfile::tempdir().unwrap();
    let urdf = r#"<robot name="broken">
  <link name="base"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
  <link name="finger"><collision><geometry><sphere radius="0.01"/></geometry></collision></link>
  <joint name="finger_joint" type="revolute">
    <parent link="no_such_link"/><child link="finger"/>
    <axis xyz="1 0 0"/><limit lower="0" upper="1" effort="1" velocity="1"/>
  </joint>
</robot>"#;
    let path = write(dir.path(), "broken.urdf", urdf.as_bytes());
    let error = json_err(&["inspect-hand", &path]);
    let message = error["message"].as_str().unwrap();
    assert!(message.contains("finger_joint"), "{message}");
    assert!(message.contains("no_such_link"), "{message}");
    assert!(error["file"].as_str().unwrap().ends_with("broken.urdf"));
}

#[test]
fn mjcf_unknown_geom_type_names_the_geom() {
    let dir = tempfile::tempdir().unwrap();
    let mjcf = r#"<mujoco model="bad"><worldbody>
  <body name="palm"><geom name="palm_geom" type="box" size="0.05 0.01 0.05"/>
    <body name="finger" pos="0 0 0.05"><joint name="j" type="hinge" axis="1 0 0" range="0 1"/>
      <geom name="odd_geom" type="banana" size="0.01"/></body></body>
</worldbody></mujoco>"#;
    let path = write(dir.path(), "bad.xml", mjcf.as_bytes());
    let error = json_err(&["inspect-hand", &path]);
    let message = error["message"].as_str().unwrap();
    assert!(
        message.contains("banana") || message.contains("odd_geom"),
        "{message}"
    );
}

#[test]
fn mjcf_include_cycle_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    write(
        dir.path(),
        "a.xml",
        br#"<mujoco model="a"><include file="b.xml"/><worldbody><body name="p"><geom type="sphere" size="0.01"/></body></worldbody></mujoco>"#,
    );
    write(
        dir.path(),
        "b.xml",
        br#"<mujoco><include file="a.xml"/></mujoco>"#,
    );
    let path = dir.path().join("a.xml");
    let error = json_err(&["inspect-hand", path.to_str().unwrap()]);
    let message = error["message"].as_str().unwrap().to_lowercase();
    assert!(
        message.contains("cycle") || message.contains("recurs"),
        "{message}"
    );
}

#[test]
fn missing_file_is_refused() {
    let error = json_err(&["inspect-object", "fixtures/objects/no_such_object.obj"]);
    assert_eq!(error["kind"], "missing_file");
}

/// Three contacts 120° apart at latitude θ on the unit sphere, normals pointing inwards.
fn latitude_contacts(theta: f64) -> String {
    let contacts: Vec<Value> = (0..3)
        .map(|k| {
            let phi = 2.0 * std::f64::consts::PI * k as f64 / 3.0;
            let p = [
                theta.cos() * phi.cos(),
                theta.cos() * phi.sin(),
                theta.sin(),
            ];
            serde_json::json!({"point": p, "normal": [-p[0], -p[1], -p[2]]})
        })
        .collect();
    serde_json::json!({ "contacts": contacts }).to_string()
}

#[test]
fn quality_reproduces_the_three_contact_closed_form() {
    let dir = tempfile::tempdir().unwrap();
    let theta = 30f64.to_radians();
    let path = write(dir.path(), "c.json", latitude_contacts(theta).as_bytes());
    let report = json_ok(&["quality", "--contacts", &path, "--mu", "0.5"]);
    let mu_star = report["min_friction"].as_f64().unwrap();
    assert!((mu_star - theta.tan()).abs() < 1e-4, "mu* {mu_star}");
    let margin = report["margin"].as_f64().unwrap();
    assert!(
        (margin - (0.5 - theta.tan())).abs() < 1e-4,
        "margin {margin}"
    );
    assert_eq!(report["force_closure"], false);
    assert_eq!(report["rank"], 6);
    for key in [
        "epsilon_q1",
        "hull_volume",
        "fc_estimate",
        "fc_estimate_terms",
    ] {
        assert!(!report[key].is_null(), "key {key} missing");
    }
}

#[test]
fn quality_refuses_a_zero_normal_naming_the_contact() {
    let dir = tempfile::tempdir().unwrap();
    let text = r#"{"contacts": [{"point": [1, 0, 0], "normal": [-1, 0, 0]},
                                {"point": [-1, 0, 0], "normal": [0, 0, 0]}]}"#;
    let path = write(dir.path(), "c.json", text.as_bytes());
    let error = json_err(&["quality", "--contacts", &path]);
    assert!(
        error["message"].as_str().unwrap().contains("contact 1"),
        "{error}"
    );
    let error = json_err(&["quality", "--contacts", &path, "--mu", "-0.1"]);
    assert_eq!(error["kind"], "invalid_argument");
}

#[test]
fn contact_points_on_the_sphere_are_force_closure() {
    let doc = json_ok(&[
        "contact-points",
        "--object",
        "fixtures/objects/sphere.obj",
        "--count",
        "3",
        "--seed",
        "7",
    ]);
    assert_eq!(doc["contacts"].as_array().unwrap().len(), 3);
    assert_eq!(doc["quality"]["force_closure"], true, "{doc}");
    assert!(doc["max_surface_distance"].as_f64().unwrap() < 1e-4);
}

/// `holdfast validate` arguments for the parallel-jaw fixture on the box with the grasps in
/// `grasps_path`, then `extra`.
fn validate_jaw_on_box(grasps_path: &str, extra: &[&str]) -> Vec<String> {
    [
        "validate",
        "--hand",
        "fixtures/hands/parallel_jaw.urdf",
        "--object",
        "fixtures/objects/box.stl",
        "--grasps",
        grasps_path,
    ]
    .iter()
    .chain(extra)
    .map(|a| a.to_string())
    .collect()
}

/// Writes two jaw grasps of the box into `dir` and returns the file's path: fingers along +z
/// overlap the box's lower 3 cm and touch its ±y faces (box 0.04 m in y); the second grasp is
/// the same 5 cm lower, the fingers ending below the box.
fn jaw_near_and_far(dir: &Path) -> String {
    let grasps = serde_json::json!({"grasps": [
        {"root": {"position": [0.0, 0.0, -0.08], "quat_wxyz": [1.0, 0.0, 0.0, 0.0]},
         "joints": {"left_finger_joint": 0.02}},
        {"root": {"position": [0.0, 0.0, -0.13], "quat_wxyz": [1.0, 0.0, 0.0, 0.0]},
         "joints": {"left_finger_joint": 0.02}}
    ]});
    write(dir, "grasps.json", grasps.to_string().as_bytes())
}

/// [`holdfast`] with owned arguments.
fn holdfast_owned(args: &[String]) -> Output {
    holdfast(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

#[test]
fn validate_holds_the_jaw_on_the_box_and_drops_it_from_afar() {
    let dir = tempfile::tempdir().unwrap();
    let grasps_path = jaw_near_and_far(dir.path());
    let out_path = dir.path().join("validation.json");
    let out = holdfast_owned(&validate_jaw_on_box(
        &grasps_path,
        &["--out", out_path.to_str().unwrap()],
    ));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: Value = serde_json::from_slice(&std::fs::read(&out_path).unwrap()).unwrap();
    assert_eq!(doc["protocol"]["name"], "six_axis_gravity");
    assert_eq!(doc["summary"]["count"], 2);
    assert_eq!(doc["summary"]["success_rate"], 0.5);
    let results = doc["results"].as_array().unwrap();
    assert_eq!(results[0]["success"], true, "{}", results[0]);
    assert_eq!(results[0]["trials"].as_array().unwrap().len(), 6);
    let links: Vec<&str> = results[0]["contacts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["link"].as_str().unwrap())
        .collect();
    assert!(
        links.contains(&"left_finger") && links.contains(&"right_finger"),
        "{links:?}"
    );
    assert_eq!(results[1]["success"], false);
    assert_eq!(results[1]["failure_reason"], "lost_contact");
}

/// `--format table` prints the summary a person reads (one line per grasp, the verdict and
/// the failure's phase) while `--out` still receives the JSON document; with stderr not a
/// terminal no progress bar is drawn.
#[test]
fn validate_prints_a_table_and_still_writes_the_json() {
    let dir = tempfile::tempdir().unwrap();
    let grasps_path = jaw_near_and_far(dir.path());
    let out_path = dir.path().join("validation.json");
    let out = holdfast_owned(&validate_jaw_on_box(
        &grasps_path,
        &["--format", "table", "--out", out_path.to_str().unwrap()],
    ));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // stderr is a pipe here, not a terminal: no progress bars.
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("1 of 2 grasps held (50 %)"), "{text}");
    assert!(text.contains("by phase: squeeze 1"), "{text}");
    let rows: Vec<&str> = text.lines().filter(|l| l.starts_with(['0', '1'])).collect();
    assert_eq!(rows.len(), 2, "{text}");
    assert!(
        rows[0].contains("yes") && rows[1].contains("lost_contact"),
        "{text}"
    );
    let doc: Value = serde_json::from_slice(&std::fs::read(&out_path).unwrap()).unwrap();
    assert_eq!(doc["summary"]["success_rate"], 0.5);
}

/// The anchors' protocols run by name: the header names them, the jaw's grasp on the box holds
/// under `dexgraspbench/v1` and `dexgraspnet/v1` (saying which rules stood in for the record's
/// missing pregrasp and squeeze), and the same grasp 5 cm lower fails under both.
#[test]
fn validate_runs_the_anchor_protocols_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let grasps_path = jaw_near_and_far(dir.path());
    for (protocol, stand_ins) in [
        (
            "dexgraspbench/v1",
            serde_json::json!(["squeeze_rule", "opened_pregrasp"]),
        ),
        ("dexgraspnet/v1", serde_json::json!(["squeeze_rule"])),
    ] {
        let args = validate_jaw_on_box(&grasps_path, &["--protocol", protocol]);
        let doc = json_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
        let (name, version) = protocol.split_once("/v").unwrap();
        assert_eq!(doc["protocol"]["name"], name);
        assert_eq!(doc["protocol"]["version"], version.parse::<u64>().unwrap());
        let results = doc["results"].as_array().unwrap();
        assert_eq!(results[0]["success"], true, "{protocol}: {}", results[0]);
        assert_eq!(results[0]["stand_ins"], stand_ins, "{protocol}");
        assert_eq!(results[1]["success"], false, "{protocol}: {}", results[1]);
    }
}

#[test]
fn validate_refuses_an_unknown_protocol_and_a_bad_grasp_file() {
    let dir = tempfile::tempdir().unwrap();
    let grasps_path = write(dir.path(), "grasps.json", br#"{"grasps": [{"root": {}}]}"#);
    let error = |protocol: &str| {
        let args = validate_jaw_on_box(&grasps_path, &["--protocol", protocol]);
        json_err(&args.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let error_unknown = error("wiggle/v9");
    assert!(
        error_unknown["message"]
            .as_str()
            .unwrap()
            .contains("wiggle/v9")
    );
    let error = error("six_axis_gravity/v1");
    assert!(
        error["message"].as_str().unwrap().starts_with("grasp 0:"),
        "{error}"
    );
}

#[test]
fn validate_takes_protocol_parameters_from_a_file() {
    let dir = tempfile::tempdir().unwrap();
    // The jaw 5 cm below the box: no contact after the squeeze, so the run is short.
    let grasps = serde_json::json!({"grasps": [
        {"root": {"position": [0.0, 0.0, -0.13], "quat_wxyz": [1.0, 0.0, 0.0, 0.0]},
         "joints": {"left_finger_joint": 0.02}}
    ]});
    let grasps_path = write(dir.path(), "grasps.json", grasps.to_string().as_bytes());
    let params_path = write(
        dir.path(),
        "params.json",
        br#"{"friction": 0.8, "object_mass_kg": 0.3, "solver_iterations": 4, "dt_s": 0.0125}"#,
    );
    let args = validate_jaw_on_box(&grasps_path, &["--params", &params_path, "--mass", "0.2"]);
    let doc = json_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let parameters = &doc["protocol"]["parameters"];
    // The file's values where no flag is given, the flag's where one is, defaults elsewhere.
    assert_eq!(parameters["friction"], 0.8, "{parameters}");
    assert_eq!(parameters["object_mass_kg"], 0.2);
    assert_eq!(parameters["solver_iterations"], 4);
    assert_eq!(parameters["dt_s"], 0.0125);
    assert_eq!(parameters["max_rotation_deg"], 15.0);
    assert_eq!(doc["results"][0]["failure_reason"], "lost_contact");
    // The squeeze is 0.25 s: 20 steps of 12.5 ms.
    assert_eq!(doc["results"][0]["steps"], 20, "{}", doc["results"][0]);

    // Fields the file leaves out take the defaults of --protocol's version.
    let v5 = validate_jaw_on_box(
        &grasps_path,
        &[
            "--params",
            &params_path,
            "--protocol",
            "six_axis_gravity/v5",
        ],
    );
    let doc = json_ok(&v5.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(doc["protocol"]["version"], 5, "{}", doc["protocol"]);
    assert_eq!(doc["protocol"]["parameters"]["solver_pgs_iterations"], 1);
    assert_eq!(doc["protocol"]["parameters"]["friction"], 0.8);

    // A bad flag beside a good file is the flag's error, not the file's.
    let args = validate_jaw_on_box(&grasps_path, &["--params", &params_path, "--mu", "-1"]);
    let error = json_err(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(
        error["message"].as_str().unwrap().contains("friction"),
        "{error}"
    );
    assert!(error["file"].is_null(), "{error}");

    let bad = write(dir.path(), "bad.json", br#"{"solver_iteratons": 4}"#);
    let args = validate_jaw_on_box(&grasps_path, &["--params", &bad]);
    let error = json_err(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(error["kind"], "parse", "{error}");
    let message = error["message"].as_str().unwrap();
    assert!(message.contains("solver_iteratons"), "{error}");
    assert!(
        error["file"].as_str().unwrap().ends_with("bad.json"),
        "{error}"
    );
}

#[test]
fn synthesize_writes_grasp_records_that_validate_reads() {
    let dir = tempfile::tempdir().unwrap();
    let grasps_path = dir.path().join("grasps.json");
    let args = [
        "synthesize",
        "--hand",
        "fixtures/hands/three_finger.urdf",
        "--object",
        "fixtures/objects/sphere.obj",
        "--count",
        "2",
        "--steps",
        "40",
        "--seed",
        "3",
        "--out",
        grasps_path.to_str().unwrap(),
    ];
    let out = holdfast(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let first = std::fs::read(&grasps_path).unwrap();
    let doc: Value = serde_json::from_slice(&first).unwrap();
    assert_eq!(doc["seed"], 3);
    assert_eq!(doc["stats"]["requested"], 2);
    let grasps = doc["grasps"].as_array().unwrap();
    assert_eq!(grasps.len(), 2);
    for grasp in grasps {
        assert_eq!(grasp["contacts"].as_array().unwrap().len(), 4);
        assert!(grasp["energy"]["total"].as_f64().unwrap().is_finite());
        assert!(grasp["passed_filter"].is_boolean());
    }
    // Same seed, same grasps (the timing in `stats` aside).
    let again = holdfast(&args);
    assert!(again.status.success());
    let doc2: Value = serde_json::from_slice(&std::fs::read(&grasps_path).unwrap()).unwrap();
    assert_eq!(doc["grasps"], doc2["grasps"]);
    // The synthesize output is a valid validate input.
    let validation = json_ok(&[
        "validate",
        "--hand",
        "fixtures/hands/three_finger.urdf",
        "--object",
        "fixtures/objects/sphere.obj",
        "--grasps",
        grasps_path.to_str().unwrap(),
    ]);
    assert_eq!(validation["summary"]["count"], 2);
}

/// `holdfast bench` of the parallel-jaw fixture with `args` added.
fn jaw_bench(args: &[&str]) -> Value {
    let hand = repo().join("fixtures/hands/parallel_jaw.urdf");
    let mut full = vec!["bench", "--hands", hand.to_str().unwrap()];
    full.extend_from_slice(args);
    json_ok(&full)
}

#[test]
fn bench_reports_synthesis_and_validation_of_each_case() {
    let report = jaw_bench(&["--count", "3", "--steps", "150", "--objects", "box,sphere"]);
    let cases = report["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 2, "{report}");
    for (case, object) in cases.iter().zip(["box", "sphere"]) {
        assert_eq!(case["hand"], "parallel_jaw");
        assert_eq!(case["object"], object);
        let synthesis = &case["synthesis"];
        assert_eq!(synthesis["requested"], 3, "{case}");
        assert_eq!(synthesis["finished"], 3, "{case}");
        let passed = synthesis["passed_filter"].as_u64().unwrap();
        let rate = synthesis["pass_rate"].as_f64().unwrap();
        assert!((rate - passed as f64 / 3.0).abs() < 1e-12, "{case}");
        // Every failing grasp exceeds at least one threshold.
        let failures: u64 = synthesis["failures"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum();
        assert!(failures >= 3 - passed, "{case}");
        // Only the filter-passing grasps are validated.
        let validation = &case["validation"];
        assert_eq!(validation["validated"].as_u64(), Some(passed), "{case}");
        let succeeded = validation["succeeded"].as_u64().unwrap();
        assert!(succeeded <= passed, "{case}");
        if passed > 0 {
            let success = validation["success_rate"].as_f64().unwrap();
            assert!(
                (success - succeeded as f64 / passed as f64).abs() < 1e-12,
                "{case}"
            );
        }
    }
    assert_eq!(report["settings"]["steps"], 150);
}

#[test]
fn bench_counts_the_simulation_steps_of_the_validated_grasps() {
    let report = jaw_bench(&["--count", "4", "--objects", "box"]);
    let validation = &report["cases"][0]["validation"];
    let succeeded = validation["succeeded"].as_u64().unwrap();
    assert!(succeeded > 0, "{report}");
    // A success runs the squeeze, the release and six trials of at least `rest_min_s`; no
    // grasp runs more than the squeeze, the release and six trials to their cap.
    let protocol = ProtocolParams::default();
    let phases = (protocol.settle_steps() + protocol.release_steps()) as u64;
    let min_trial = protocol.rest_min_steps() as u64;
    let max_trial = protocol.trial_steps() as u64;
    let steps = validation["steps"].as_u64().unwrap();
    let validated = validation["validated"].as_u64().unwrap();
    assert!(
        steps >= succeeded * (phases + 6 * min_trial),
        "{validation}"
    );
    assert!(
        steps <= validated * (phases + 6 * max_trial),
        "{validation}"
    );
    let seconds = validation["seconds"].as_f64().unwrap();
    let rate = validation["steps_per_second"].as_f64().unwrap();
    assert!(
        (rate * seconds - steps as f64).abs() <= 1e-9 * steps as f64,
        "{validation}"
    );
}

/// `--protocols` validates the same filter-passing grasps under each protocol: one
/// `validation_by_protocol` entry per name (the first also as `validation`) and the successes
/// side by side in `success_table`.
#[test]
fn bench_runs_protocols_side_by_side_on_the_same_grasps() {
    let names = ["six_axis_gravity/v8", "dexgraspbench/v1", "dexgraspnet/v1"];
    let report = jaw_bench(&[
        "--count",
        "3",
        "--steps",
        "150",
        "--objects",
        "box",
        "--protocols",
        &names.join(","),
    ]);
    assert_eq!(report["settings"]["protocols"], serde_json::json!(names));
    let case = &report["cases"][0];
    let by_protocol = case["validation_by_protocol"].as_object().unwrap();
    assert_eq!(by_protocol.len(), 3, "{case}");
    let validated = case["synthesis"]["passed_filter"].as_u64().unwrap();
    let row = &report["success_table"]["parallel_jaw/box"];
    assert_eq!(row["validated"], validated, "{report}");
    for name in names {
        let doc = &by_protocol[name];
        assert_eq!(doc["protocol"], name);
        assert_eq!(doc["validated"], validated);
        assert_eq!(row[name], doc["succeeded"], "{report}");
    }
    assert_eq!(case["validation"], by_protocol[names[0]]);
    let err = json_err(&["bench", "--count", "1", "--protocols", "dexgraspbench/v2"]);
    assert!(
        err["message"]
            .as_str()
            .unwrap()
            .contains("dexgraspbench/v2"),
        "{err}"
    );
}

#[test]
fn bench_refuses_an_unknown_object_name() {
    let error = json_err(&["bench", "--objects", "teapot", "--count", "1"]);
    assert_eq!(error["kind"], "missing_file", "{error}");
    assert!(
        error["message"].as_str().unwrap().contains("\"teapot\""),
        "{error}"
    );
}

/// `synthesize --validate --target held` returns `--count` grasps that held, each with its
/// contact set, and the same bytes with one thread as with two.
#[test]
fn synthesize_until_held_returns_count_held_grasps_at_any_thread_count() {
    let run = |threads: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_holdfast"))
            .env("RAYON_NUM_THREADS", threads)
            .args([
                "synthesize",
                "--hand",
                repo()
                    .join("fixtures/hands/parallel_jaw.urdf")
                    .to_str()
                    .unwrap(),
                "--object",
                repo().join("fixtures/objects/box.stl").to_str().unwrap(),
                "--count",
                "3",
                "--steps",
                "300",
                "--validate",
                "--target",
                "held",
            ])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        out.stdout
    };
    let one = run("1");
    assert_eq!(one, run("2"), "1 and 2 threads differ");
    let doc: Value = serde_json::from_slice(&one).unwrap();
    assert_eq!(doc["held"], 3, "{doc}");
    assert_eq!(doc["grasps"].as_array().unwrap().len(), 3);
    let sets = doc["contact_sets"].as_array().unwrap();
    assert_eq!(sets.len(), 3);
    assert!(sets.iter().all(|s| s["success"] == true));
    let rounds = doc["rounds"].as_array().unwrap();
    let attempts: u64 = rounds.iter().map(|r| r["attempts"].as_u64().unwrap()).sum();
    assert_eq!(doc["attempts"].as_u64(), Some(attempts));
    assert!(attempts <= 30, "at most 10 attempts per grasp: {attempts}");
    // Every returned grasp passed the filter and carries its balanced squeeze.
    for g in doc["grasps"].as_array().unwrap() {
        assert_eq!(g["passed_filter"], true);
        assert!(g["squeeze_joints"].is_object(), "{g}");
    }
}

/// `synthesize --params` applies a job's `synth_params` from a file: a filter no grasp can pass
/// fails every grasp the defaults let through, and a bad or unknown setting is an error naming
/// the file and the field.
#[test]
fn synthesize_reads_synthesis_settings_from_a_params_file() {
    let dir = tempfile::tempdir().unwrap();
    let run = |settings: &str| {
        let path = dir.path().join("synth.json");
        std::fs::write(&path, settings).unwrap();
        let args = [
            "synthesize",
            "--hand",
            "fixtures/hands/three_finger.urdf",
            "--object",
            "fixtures/objects/sphere.obj",
            "--count",
            "3",
            "--steps",
            "300",
            "--params",
            path.to_str().unwrap(),
        ];
        let passed = |doc: &Value| {
            doc["grasps"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|g| g["passed_filter"] == true)
                .count()
        };
        (args.map(String::from), passed)
    };
    let (args, passed) = run(r#"{"filter": {"max_penetration": 0.002}}"#);
    let lenient = json_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(passed(&lenient) > 0, "no grasp passed the default filter");
    let (args, passed) = run(r#"{"filter": {"max_contact_distance": 0.0}}"#);
    let strict = json_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(passed(&strict), 0);
    assert_eq!(strict["grasps"].as_array().unwrap().len(), 3);
    for (settings, named) in [
        (r#"{"sampler": {"step_size": -1.0}}"#, "sampler.step_size"),
        (r#"{"samplr": {}}"#, "samplr"),
    ] {
        let (args, _) = run(settings);
        let error = json_err(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(
            error["message"].as_str().unwrap().contains(named),
            "{error}"
        );
        assert!(
            error["file"].as_str().unwrap().ends_with("synth.json"),
            "{error}"
        );
    }
}

/// The mug fixture written in millimetres (every coordinate × 1000), as CAD tools export it.
fn mug_in_millimetres(dir: &Path) -> String {
    let text = std::fs::read_to_string(repo().join("fixtures/objects/mug.obj")).unwrap();
    let scaled: String = text
        .lines()
        .map(|line| match line.strip_prefix("v ") {
            Some(rest) => {
                let mm: Vec<String> = rest
                    .split_whitespace()
                    .map(|c| format!("{:?}", c.parse::<f64>().unwrap() * 1000.0))
                    .collect();
                format!("v {}\n", mm.join(" "))
            }
            None => format!("{line}\n"),
        })
        .collect();
    write(dir, "mug_mm.obj", scaled.as_bytes())
}

#[test]
fn a_mesh_in_millimetres_reads_in_metres_with_units_or_scale_and_warns_without() {
    let dir = tempfile::tempdir().unwrap();
    let path = mug_in_millimetres(dir.path());
    let metres = json_ok(&["inspect-object", "fixtures/objects/mug.obj"]);
    // Read as metres, the 10.75 cm mug is 107.5 m across: the report warns and names the flag.
    let unscaled = json_ok(&["inspect-object", &path]);
    assert_eq!(unscaled["scale"], 1.0);
    let warning = unscaled["warnings"][0].as_str().unwrap();
    assert!(
        warning.contains("107.5000 m across") && warning.contains("--units mm"),
        "{warning}"
    );
    for flags in [["--units", "mm"], ["--scale", "0.001"]] {
        let report = json_ok(&["inspect-object", &path, flags[0], flags[1]]);
        assert_eq!(report["scale"], 0.001, "{flags:?}");
        assert_eq!(report["warnings"], serde_json::json!([]), "{flags:?}");
        for corner in ["min", "max"] {
            for axis in 0..3 {
                let got = report["bbox"][corner][axis].as_f64().unwrap();
                let want = metres["bbox"][corner][axis].as_f64().unwrap();
                assert!(
                    (got - want).abs() < 1e-12,
                    "{flags:?} {corner}[{axis}]: {got} vs {want}"
                );
            }
        }
        let volume = report["volume"].as_f64().unwrap();
        let want = metres["volume"].as_f64().unwrap();
        assert!(
            (volume / want - 1.0).abs() < 1e-9,
            "{flags:?}: {volume} m³ vs {want}"
        );
    }
    let error = json_err(&["inspect-object", &path, "--scale", "1e9"]);
    assert!(
        error["message"]
            .as_str()
            .unwrap()
            .contains("must be within"),
        "{error}"
    );
    // Both flags at once, or an unknown unit, are refused by the command line itself.
    for flags in [
        vec!["--units", "mm", "--scale", "0.001"],
        vec!["--units", "in"],
    ] {
        let mut args = vec!["inspect-object", path.as_str()];
        args.extend(flags.iter().copied());
        let out = holdfast(&args);
        assert!(!out.status.success(), "{flags:?} accepted");
    }
}

/// The verdicts of `holdfast validate` on the jaw's box grasps in `grasps_path`, read in
/// `format`.
fn jaw_verdicts(grasps_path: &str, format: &str) -> Vec<Value> {
    let doc = json_ok(
        &validate_jaw_on_box(grasps_path, &["--grasps-format", format])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    doc["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| serde_json::json!([r["success"], r["failure_reason"]]))
        .collect()
}

/// `holdfast convert` to DexGraspNet's and BODex's files and back: `validate` reads each
/// format and gives the same verdicts, and the round trip keeps the records.
#[test]
fn converted_grasps_validate_to_the_same_verdicts() {
    let dir = tempfile::tempdir().unwrap();
    // The jaw's grasps with the squeeze the rule gives them, so that every format carries it
    // (BODex's records always have one).
    let rule = json_ok(
        &validate_jaw_on_box(&jaw_near_and_far(dir.path()), &[])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    let mut grasps: Value =
        serde_json::from_slice(&std::fs::read(jaw_near_and_far(dir.path())).unwrap()).unwrap();
    for (grasp, result) in grasps["grasps"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .zip(rule["results"].as_array().unwrap())
    {
        let targets = &result["squeeze_targets"];
        grasp["squeeze_joints"] = serde_json::json!({
            "left_finger_joint": targets[0], "right_finger_joint": targets[1]
        });
        grasp["pregrasp_joints"] = serde_json::json!({"left_finger_joint": 0.04});
    }
    let holdfast_path = write(dir.path(), "squeezed.json", grasps.to_string().as_bytes());
    let reference = jaw_verdicts(&holdfast_path, "holdfast");
    assert_eq!(reference[0][0], true, "{reference:?}");
    assert_eq!(reference[1][0], false, "{reference:?}");
    let convert = |from: &str, to: &str, input: &str, output: &Path| {
        json_ok(&[
            "convert",
            "--from",
            from,
            "--to",
            to,
            "--hand",
            "fixtures/hands/parallel_jaw.urdf",
            "--object",
            "fixtures/objects/box.stl",
            input,
            output.to_str().unwrap(),
        ])
    };
    let dexgraspnet = dir.path().join("box.npy");
    let summary = convert("holdfast", "dexgraspnet", &holdfast_path, &dexgraspnet);
    assert_eq!(summary["grasps"], 2, "{summary}");
    assert_eq!(
        jaw_verdicts(dexgraspnet.to_str().unwrap(), "dexgraspnet"),
        reference
    );
    let bodex = dir.path().join("bodex");
    let summary = convert("holdfast", "bodex", &holdfast_path, &bodex);
    assert_eq!(summary["files_written"], 2, "{summary}");
    assert_eq!(summary["warnings"], serde_json::json!([]), "{summary}");
    assert!(bodex.join("0.npy").is_file() && bodex.join("1.npy").is_file());
    assert_eq!(jaw_verdicts(bodex.to_str().unwrap(), "bodex"), reference);
    let back = dir.path().join("back.json");
    convert("bodex", "holdfast", bodex.to_str().unwrap(), &back);
    let original: Value = serde_json::from_slice(&std::fs::read(&holdfast_path).unwrap()).unwrap();
    let back: Value = serde_json::from_slice(&std::fs::read(&back).unwrap()).unwrap();
    for (a, b) in original["grasps"]
        .as_array()
        .unwrap()
        .iter()
        .zip(back["grasps"].as_array().unwrap())
    {
        for k in 0..3 {
            let (x, y) = (
                a["root"]["position"][k].as_f64().unwrap(),
                b["root"]["position"][k].as_f64().unwrap(),
            );
            assert!((x - y).abs() < 1e-12, "{a} {b}");
        }
        let (x, y) = (
            a["joints"]["left_finger_joint"].as_f64().unwrap(),
            b["joints"]["left_finger_joint"].as_f64().unwrap(),
        );
        assert!((x - y).abs() < 1e-12);
        assert_eq!(b["object_scale"], 1.0);
        assert_eq!(a["squeeze_joints"], b["squeeze_joints"]);
    }
    // A bad name is refused with the names: the URDF's joint is unknown to the five-finger hand.
    let error = json_err(&[
        "convert",
        "--from",
        "holdfast",
        "--to",
        "dexgraspnet",
        "--hand",
        "fixtures/hands/five_finger.xml",
        &holdfast_path,
        dexgraspnet.to_str().unwrap(),
    ]);
    let message = error["message"].as_str().unwrap();
    assert!(
        message.contains("unknown joint 'left_finger_joint'"),
        "{error}"
    );
}

/// A record's `object_scale` is applied: the near grasp on the box at twice its size puts the
/// fingers inside it, which the pre-check refuses.
#[test]
fn validate_applies_each_grasps_object_scale() {
    let dir = tempfile::tempdir().unwrap();
    let grasps = serde_json::json!({"grasps": [
        {"root": {"position": [0.0, 0.0, -0.08], "quat_wxyz": [1.0, 0.0, 0.0, 0.0]},
         "joints": {"left_finger_joint": 0.02}, "object_scale": 1.0},
        {"root": {"position": [0.0, 0.0, -0.08], "quat_wxyz": [1.0, 0.0, 0.0, 0.0]},
         "joints": {"left_finger_joint": 0.02}, "object_scale": 2.0}
    ]});
    let path = write(dir.path(), "scaled.json", grasps.to_string().as_bytes());
    let doc = json_ok(
        &validate_jaw_on_box(&path, &[])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    let results = doc["results"].as_array().unwrap();
    assert_eq!(results[0]["success"], true, "{}", results[0]);
    assert_eq!(results[1]["success"], false, "{}", results[1]);
    assert_eq!(
        results[1]["failure_reason"], "penetration",
        "{}",
        results[1]
    );
    assert_eq!(
        doc["input"]["object_scales"],
        serde_json::json!([1.0, 2.0]),
        "{doc}"
    );
}

/// `render` and `export` of a synthesized, validated grasp: a PNG of four views with the
/// object's colour in it and the arrows' colour (one per measured contact), a GLB with one
/// node per link and per contact; a grasp index past the file is an error naming the count.
#[test]
fn render_and_export_draw_a_validated_grasp() {
    let dir = tempfile::tempdir().unwrap();
    let doc = dir.path().join("jaw.json");
    let written = holdfast(&[
        "synthesize",
        "--hand",
        "fixtures/hands/parallel_jaw.urdf",
        "--object",
        "fixtures/objects/box.stl",
        "--count",
        "4",
        "--validate",
        "--out",
        doc.to_str().unwrap(),
    ]);
    assert!(written.status.success());
    let document: Value = serde_json::from_slice(&std::fs::read(&doc).unwrap()).unwrap();
    let set = &document["contact_sets"][0];
    let index = set["grasp"]
        .as_u64()
        .expect("a validated grasp")
        .to_string();
    let contacts = set["contacts"].as_array().unwrap().len();
    let args = |command: &str, out: &Path| -> Vec<String> {
        [
            command,
            "--hand",
            "fixtures/hands/parallel_jaw.urdf",
            "--object",
            "fixtures/objects/box.stl",
            "--grasps",
            doc.to_str().unwrap(),
            "--index",
            &index,
            "--out",
            out.to_str().unwrap(),
        ]
        .map(str::to_owned)
        .to_vec()
    };
    let png_path = dir.path().join("grasp.png");
    let mut render = args("render", &png_path);
    render.extend(["--tile".to_owned(), "64".to_owned()]);
    let out = holdfast_owned(&render);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["contacts"], contacts, "{summary}");
    let decoder = png::Decoder::new(std::io::Cursor::new(std::fs::read(&png_path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut rgb = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut rgb).unwrap();
    assert_eq!((info.width, info.height), (130, 130));
    let count_of = |base: [u8; 3]| {
        rgb.chunks_exact(3)
            .filter(|p| {
                let k = (p[0] as f64 + p[1] as f64 + p[2] as f64)
                    / (base[0] as f64 + base[1] as f64 + base[2] as f64);
                (0..3).all(|i| (p[i] as f64 - k * base[i] as f64).abs() <= 3.0)
            })
            .count()
    };
    let object = count_of(holdfast::render::MeshRole::Object.color());
    let hand = count_of(holdfast::render::MeshRole::HandLink.color());
    let arrows = count_of(holdfast::render::MeshRole::Contact.color());
    assert!(
        object > 200 && hand > 200,
        "object {object}, hand {hand} pixels"
    );
    assert_eq!(
        arrows > 0,
        contacts > 0,
        "{arrows} arrow pixels for {contacts} contacts"
    );

    let glb_path = dir.path().join("grasp.glb");
    let out = holdfast_owned(&args("export", &glb_path));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let gltf = gltf::Gltf::open(&glb_path).unwrap();
    let names: Vec<&str> = gltf.nodes().filter_map(|n| n.name()).collect();
    for link in ["palm", "left_finger", "right_finger", "object"] {
        assert!(names.contains(&link), "{link} not in {names:?}");
    }
    let arrows = names.iter().filter(|n| n.starts_with("contact_")).count();
    assert_eq!(arrows, contacts, "{names:?}");

    let mut past = args("render", &png_path);
    past[8] = "4".to_owned();
    let out = holdfast_owned(&past);
    assert_eq!(out.status.code(), Some(2));
    let error: Value = serde_json::from_slice(&out.stderr).unwrap();
    assert!(
        error["error"]["message"]
            .as_str()
            .unwrap()
            .contains("holds 4 grasps"),
        "{error}"
    );
}
