//! The README's curl session against the real server, the CLI-identical result documents,
//! and every bad-input case (each a 4xx problem+json, the server serving on).

mod service_common;

use std::process::Command;
use std::time::Duration;

use serde_json::{Value, json};
use service_common::{Server, fixture, fixture_bytes};

/// Small and quick: 2 grasps, 100 sampler steps.
fn tiny_job(kind: &str, hand: &str, object: &str) -> Value {
    json!({"kind": kind, "hand": hand, "object": object, "count": 2, "seed": 3, "steps": 100})
}

#[test]
fn curl_session_uploads_runs_synthesize_and_validate_and_reads_the_success_rate() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    server.assert_healthy();
    assert_eq!(server.get("/readyz").status, 200);

    // Upload an object (raw body) and a hand (multipart, description part).
    let r = server.post(
        "/v1/objects?name=ball.obj",
        "model/obj",
        &fixture_bytes("objects/sphere.obj"),
    );
    assert_eq!(r.status, 201, "{}", r.body);
    let object = r.json();
    let object_id = object["id"].as_str().unwrap().to_string();
    assert_eq!(object["name"], "ball.obj");
    assert_eq!(object["builtin"], false);
    assert!(object["report"]["triangles"].as_u64().unwrap() > 100);
    assert_eq!(object["report"]["watertight"], true);

    let urdf = fixture_bytes("hands/three_finger.urdf");
    let r = server.post_multipart("/v1/hands", &[("description", "three_finger.urdf", &urdf)]);
    assert_eq!(r.status, 201, "{}", r.body);
    let hand = r.json();
    let hand_id = hand["id"].as_str().unwrap().to_string();
    assert_eq!(hand["format"], "urdf");
    assert!(hand["report"]["dof"].as_u64().unwrap() > 0);

    // Both are listed beside the built-ins and readable.
    let objects = server.get("/v1/objects").json();
    let ids: Vec<&str> = objects
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["id"].as_str().unwrap())
        .collect();
    assert!(
        ids.contains(&"sphere") && ids.contains(&"mug") && ids.contains(&object_id.as_str()),
        "{ids:?}"
    );
    assert_eq!(
        server.get(&format!("/v1/hands/{hand_id}")).json()["report"],
        hand["report"]
    );
    let builtin = server.get("/v1/hands/three_finger").json();
    assert_eq!(builtin["builtin"], true);
    assert_eq!(builtin["report"]["dof"], hand["report"]["dof"]);

    // Start the job, follow its events to the end.
    // A permissive filter (through `synth_params`) so both grasps are validated.
    let mut job = tiny_job("synthesize_and_validate", &hand_id, &object_id);
    job["synth_params"] = json!({"filter": {"max_force_closure": 1e9, "max_contact_distance": 1.0,
        "max_penetration": 1.0, "max_self_penetration": 1.0, "max_joint_violation": 1e9}});
    let id = server.submit(&job);
    let events = server.events(&id);
    let (last_name, last) = events.last().expect("at least the end event");
    assert_eq!(last_name, "end");
    assert_eq!(last["status"], "succeeded", "{last}");
    assert!(
        events.iter().any(|(_, e)| e["status"] == "running"),
        "{events:?}"
    );
    let dones: Vec<u64> = events
        .iter()
        .map(|(_, e)| e["progress"]["done"].as_u64().unwrap())
        .collect();
    assert!(
        dones.windows(2).all(|w| w[0] <= w[1]),
        "progress went back: {dones:?}"
    );
    assert_eq!(last["progress"]["done"], last["progress"]["total"]);
    assert_eq!(last["attempts"], 1);
    assert!(last["timings"]["running_s"].as_f64().unwrap() > 0.0);

    // The result: success rate and contact sets of the grasps that passed the filter.
    let result = server.get(&format!("/v1/jobs/{id}/result")).json();
    assert_eq!(result["validated"], "passed_filter");
    let grasps = result["synthesis"]["grasps"].as_array().unwrap();
    assert_eq!(grasps.len(), 2);
    let passed: Vec<u64> = grasps
        .iter()
        .enumerate()
        .filter(|(_, g)| g["passed_filter"] == true)
        .map(|(i, _)| i as u64)
        .collect();
    let validated: Vec<u64> = result["validated_grasps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert_eq!(validated, passed);
    assert_eq!(passed, vec![0, 1], "the permissive filter passes both");
    let sets = result["contact_sets"].as_array().unwrap();
    assert_eq!(sets.len(), passed.len());
    for set in sets {
        for c in set["contacts"].as_array().unwrap() {
            assert!(
                c["link"].is_string() && c["point"].as_array().unwrap().len() == 3,
                "{c}"
            );
        }
    }
    let held = sets.iter().filter(|s| s["success"] == true).count();
    let rate = result["success_rate"].as_f64().unwrap();
    let expected = if passed.is_empty() {
        0.0
    } else {
        held as f64 / passed.len() as f64
    };
    assert!(
        (rate - expected).abs() < 1e-12,
        "{rate} vs {held}/{}",
        passed.len()
    );
    assert_eq!(
        result["validation"]["summary"]["success_rate"],
        result["success_rate"]
    );
    assert_eq!(result["validation"]["summary"]["count"], passed.len());

    // The job list and metrics show it.
    let jobs = server.get("/v1/jobs").json();
    assert_eq!(jobs[0]["id"], id.as_str());
    let metrics = server.get("/metrics");
    assert!(
        metrics
            .body
            .contains("holdfast_jobs{state=\"succeeded\"} 1"),
        "{}",
        metrics.body
    );
    assert!(
        metrics.body.contains("holdfast_grasps_synthesized_total 2"),
        "{}",
        metrics.body
    );
    assert!(
        metrics.body.contains("route=\"/v1/jobs/{id}/result\""),
        "{}",
        metrics.body
    );
    // Request ids are echoed.
    assert!(server.get("/healthz").header("x-request-id").is_some());
    // A finished job cannot be cancelled.
    server.delete(&format!("/v1/jobs/{id}")).problem(409);
}

/// Runs the CLI and parses its stdout.
fn cli(args: &[&str]) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_holdfast"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// `holdfast validate` of `grasps` with `extra` arguments: its document.
fn cli_validate(
    hand: &std::path::Path,
    object: &std::path::Path,
    grasps: &std::path::Path,
    extra: &[&str],
) -> Value {
    let mut args = vec![
        "validate",
        "--hand",
        hand.to_str().unwrap(),
        "--object",
        object.to_str().unwrap(),
        "--grasps",
        grasps.to_str().unwrap(),
    ];
    args.extend(extra);
    cli(&args)
}

/// Validate jobs take the datasets' `.npy` files (base64 in `grasp_files`) and give the
/// document `holdfast validate --grasps-format` gives on the same files, each grasp on the
/// object at its dataset scale; files for another hand, bad base64, and both lists at once
/// are 422s that say what is wrong, by file.
#[test]
fn validate_jobs_take_the_datasets_files_as_the_cli_does() {
    use base64::Engine as _;
    let b64 = |bytes: &[u8]| base64::engine::general_purpose::STANDARD.encode(bytes);
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &["--max-grasps-per-job", "8"]);
    let hand = fixture("hands/three_finger.urdf");
    let object = fixture("objects/sphere.obj");
    let local = |format: &str, grasps: &std::path::Path| {
        cli_validate(
            &hand,
            &object,
            grasps,
            &["--grasps-format", format, "--protocol", "drop/v1"],
        )
    };
    let job = |format: &str, files: &[Vec<u8>]| {
        json!({"kind": "validate", "hand": "three_finger", "object": "sphere",
            "grasps_format": format, "protocol": "drop/v1",
            "grasp_files": files.iter().map(|f| b64(f)).collect::<Vec<_>>()})
    };

    // DexGraspNet: one file of five records at the scales the file gives.
    let dexgraspnet = fixture_bytes("formats/dexgraspnet_three_finger.npy");
    let id = server.submit(&job("dexgraspnet", std::slice::from_ref(&dexgraspnet)));
    let status = server.wait_for(&id, &["succeeded"], Duration::from_secs(120));
    assert_eq!(status["progress"]["total"], 5, "{status}");
    let served = server.get(&format!("/v1/jobs/{id}/result")).json();
    let expected = local(
        "dexgraspnet",
        &fixture("formats/dexgraspnet_three_finger.npy"),
    );
    assert_eq!(served, expected);
    assert_eq!(served["results"].as_array().unwrap().len(), 5);
    assert_eq!(
        served["input"]["grasps_format"], "dexgraspnet",
        "{}",
        served["input"]
    );
    let scales = served["input"]["object_scales"].as_array().unwrap();
    assert!(
        !scales.is_empty() && !scales.contains(&json!(1.0)),
        "{}",
        served["input"]
    );
    // Its report draws the request's grasps (a validate result does not repeat them), each
    // on the object at its dataset scale.
    let page = server.get(&format!("/v1/jobs/{id}/report"));
    assert_eq!(page.status, 200, "{}", page.body);
    assert_eq!(page.body.matches("<img class=\"thumbnail\"").count(), 5);

    // BODex: DexGraspBench's per-grasp files (protocols 4 and 2) and BODex's raw output,
    // in order; the CLI reads the same files as a directory.
    let names = [
        "dexgraspbench_three_finger.npy",
        "dexgraspbench_three_finger_protocol2.npy",
        "bodex_raw_three_finger.npy",
    ];
    let files: Vec<Vec<u8>> = names
        .iter()
        .map(|n| fixture_bytes(&format!("formats/{n}")))
        .collect();
    let bodex_dir = dir.path().join("bodex");
    std::fs::create_dir(&bodex_dir).unwrap();
    for (k, bytes) in files.iter().enumerate() {
        std::fs::write(bodex_dir.join(format!("{k}.npy")), bytes).unwrap();
    }
    let id = server.submit(&job("bodex", &files));
    let status = server.wait_for(&id, &["succeeded"], Duration::from_secs(120));
    assert_eq!(status["progress"]["total"], 6, "{status}");
    let served = server.get(&format!("/v1/jobs/{id}/result")).json();
    assert_eq!(served, local("bodex", &bodex_dir));
    assert_eq!(served["results"].as_array().unwrap().len(), 6);

    // A file for another hand: the joints it lacks and the ones it has too many, at once.
    let p = server
        .post_json(
            "/v1/jobs",
            &json!({"kind": "validate", "hand": "parallel_jaw", "object": "sphere",
                "grasps_format": "dexgraspnet", "grasp_files": [b64(&dexgraspnet)]}),
        )
        .problem(422);
    assert_eq!(p["file"], "grasp_files[0]", "{p}");
    let detail = p["detail"].as_str().unwrap();
    for needle in ["unknown finger_a_distal_joint", "missing left_finger_joint"] {
        assert!(detail.contains(needle), "{needle}: {p}");
    }
    // Not base64; not a .npy; more grasps than the limit; both lists; files without a
    // format; a format without files.
    let mut bad = job("bodex", &files);
    bad["grasp_files"][1] = json!("not base64!");
    let p = server.post_json("/v1/jobs", &bad).problem(422);
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .contains("grasp_files[1] is not base64"),
        "{p}"
    );
    let p = server
        .post_json(
            "/v1/jobs",
            &job("dexgraspnet", &[b"{\"grasps\": []}".to_vec()]),
        )
        .problem(422);
    assert_eq!(p["file"], "grasp_files[0]", "{p}");
    let p = server
        .post_json(
            "/v1/jobs",
            &job("dexgraspnet", &[dexgraspnet.clone(), dexgraspnet.clone()]),
        )
        .problem(422);
    assert_eq!(p["limit"], "max_grasps_per_job", "{p}");
    assert!(
        p["detail"].as_str().unwrap().contains("grasp_files[1]"),
        "{p}"
    );
    let mut both = job("dexgraspnet", std::slice::from_ref(&dexgraspnet));
    both["grasps"] = json!([]);
    let p = server.post_json("/v1/jobs", &both).problem(422);
    assert!(p["detail"].as_str().unwrap().contains("'grasps'"), "{p}");
    let mut unformatted = job("dexgraspnet", std::slice::from_ref(&dexgraspnet));
    unformatted.as_object_mut().unwrap().remove("grasps_format");
    server.post_json("/v1/jobs", &unformatted).problem(422);
    let mut empty = job("bodex", &files);
    empty.as_object_mut().unwrap().remove("grasp_files");
    let p = server.post_json("/v1/jobs", &empty).problem(422);
    assert!(
        p["detail"].as_str().unwrap().contains("'grasp_files'"),
        "{p}"
    );
    server.assert_healthy();
}

#[test]
fn job_results_are_the_documents_the_cli_writes() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let hand = fixture("hands/parallel_jaw.urdf");
    let object = fixture("objects/box.stl");

    let id = server.submit(&tiny_job("synthesize", "parallel_jaw", "box"));
    server.wait_for(&id, &["succeeded"], Duration::from_secs(120));
    let served = server.get(&format!("/v1/jobs/{id}/result")).json();
    let mut local = cli(&[
        "synthesize",
        "--hand",
        hand.to_str().unwrap(),
        "--object",
        object.to_str().unwrap(),
        "--count",
        "2",
        "--seed",
        "3",
        "--steps",
        "100",
    ]);
    local["hand"] = json!("parallel_jaw");
    local["object"] = json!("box");
    // No wall time in the document: the same job gives the same document on any machine.
    assert_eq!(served, local);
    assert!(
        served["stats"].get("seconds").is_none(),
        "{}",
        served["stats"]
    );

    // Validate those grasps: same document as `holdfast validate` on the same grasps.
    let grasps = served["grasps"].clone();
    let id = server.submit(
        &json!({"kind": "validate", "hand": "parallel_jaw", "object": "box",
        "grasps": grasps, "protocol": "drop/v1", "mu": 0.8}),
    );
    server.wait_for(&id, &["succeeded"], Duration::from_secs(120));
    let served = server.get(&format!("/v1/jobs/{id}/result")).json();
    let grasps_file = dir.path().join("grasps.json");
    std::fs::write(&grasps_file, json!({"grasps": grasps}).to_string()).unwrap();
    let local = cli_validate(
        &hand,
        &object,
        &grasps_file,
        &["--protocol", "drop/v1", "--mu", "0.8"],
    );
    assert_eq!(served, local);
    assert_eq!(served["protocol"]["name"], "drop");
    // `/v1` selects v1's integration settings, not just the protocol kind.
    assert_eq!(served["protocol"]["version"], 1, "{}", served["protocol"]);

    // Quality: same report as `holdfast quality`.
    let contacts = json!({"contacts": [
        {"point": [0.05, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0]},
        {"point": [-0.05, 0.0, 0.0], "normal": [1.0, 0.0, 0.0]},
        {"point": [0.0, 0.05, 0.0], "normal": [0.0, -1.0, 0.0]},
        {"point": [0.0, -0.05, 0.02], "normal": [0.0, 1.0, 0.0]}
    ]});
    let contacts_file = dir.path().join("contacts.json");
    std::fs::write(&contacts_file, contacts.to_string()).unwrap();
    let local = cli(&[
        "quality",
        "--contacts",
        contacts_file.to_str().unwrap(),
        "--object",
        object.to_str().unwrap(),
        "--mu",
        "0.5",
    ]);
    let mut request = contacts.clone();
    request["object"] = json!("box");
    request["mu"] = json!(0.5);
    let r = server.post_json("/v1/quality", &request);
    assert_eq!(r.status, 200, "{}", r.body);
    assert_eq!(r.json(), local);
}

#[test]
fn bad_input_gets_problem_documents_and_the_server_keeps_serving() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(
        dir.path(),
        &[
            "--max-triangles",
            "500",
            "--max-body-bytes",
            "2000000",
            "--max-queued-jobs",
            "2",
        ],
    );

    // Not a mesh: PNG bytes declared as STL, and text as OBJ.
    let png = b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR\0\0\0\x10\0\0\0\x10\x08\x06\0\0\0\x1f\xf3\xffa";
    let p = server.post("/v1/objects", "model/stl", png).problem(422);
    assert_eq!(p["kind"], "parse");
    assert_eq!(p["file"], "object.stl");
    // OBJ readers skip unknown lines: prose holds no vertices and no faces.
    let p = server
        .post(
            "/v1/objects?name=notes.obj",
            "model/obj",
            b"hello world\nthis is not a mesh\n",
        )
        .problem(400);
    assert_eq!(
        (p["kind"].as_str(), p["file"].as_str()),
        (Some("empty_input"), Some("notes.obj"))
    );
    server.assert_healthy();
    // An out-of-range face index is named.
    let p = server
        .post(
            "/v1/objects",
            "model/obj",
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
        )
        .problem(422);
    assert!(p["detail"].as_str().unwrap().contains("face 0"), "{p}");
    server
        .post("/v1/objects", "model/obj", b"   \n")
        .problem(400);
    server.post("/v1/objects", "image/png", png).problem(415);
    server
        .post_multipart("/v1/objects", &[("other", "x.obj", b"v 0 0 0")])
        .problem(422);

    // Over the triangle limit (the torus has thousands).
    let p = server
        .post(
            "/v1/objects",
            "model/stl",
            &fixture_bytes("objects/torus.stl"),
        )
        .problem(413);
    assert_eq!(p["limit"], "max_triangles");
    assert_eq!(p["limit_value"], 500);
    // Over the body limit.
    let p = server
        .post("/v1/objects", "model/stl", &vec![b' '; 2_000_001])
        .problem(413);
    assert_eq!(p["limit"], "max_body_bytes");
    server.assert_healthy();

    // Hands: a joint with an unknown parent is named; a missing mesh is named by its upload path.
    let bad = br#"<robot name="r"><link name="a"/><link name="b"/>
        <joint name="j1" type="revolute"><parent link="nope"/><child link="b"/>
        <axis xyz="0 0 1"/><limit lower="0" upper="1" effort="1" velocity="1"/></joint></robot>"#;
    let p = server
        .post("/v1/hands?name=arm.urdf", "application/xml", bad)
        .problem(422);
    let detail = p["detail"].as_str().unwrap();
    assert!(detail.contains("j1") && detail.contains("nope"), "{p}");
    assert_eq!(p["file"], "arm.urdf");
    let missing = br#"<robot name="r"><link name="a"><collision><geometry>
        <mesh filename="package://r/meshes/palm.stl"/></geometry></collision></link></robot>"#;
    let p = server
        .post("/v1/hands?name=r.urdf", "application/xml", missing)
        .problem(422);
    assert!(
        p["detail"].as_str().unwrap().contains("meshes/palm.stl"),
        "{p}"
    );
    assert!(
        !p["detail"]
            .as_str()
            .unwrap()
            .contains(dir.path().to_str().unwrap()),
        "{p}"
    );
    server
        .post("/v1/hands", "application/xml", b"")
        .problem(400);

    // Jobs: unknown hand, malformed JSON, wrong shape, absurd parameters.
    let p = server
        .post_json(
            "/v1/jobs",
            &tiny_job("synthesize", "no_such_hand", "sphere"),
        )
        .problem(422);
    assert!(
        p["detail"].as_str().unwrap().contains("no_such_hand"),
        "{p}"
    );
    server
        .post_json(
            "/v1/jobs",
            &tiny_job("synthesize", "three_finger", "no_such_object"),
        )
        .problem(422);
    let p = server
        .post(
            "/v1/jobs",
            "application/json",
            b"{\"kind\": \"synthesize\", \"hand\": ",
        )
        .problem(400);
    assert!(
        p["detail"].as_str().unwrap().contains("malformed JSON"),
        "{p}"
    );
    server
        .post_json(
            "/v1/jobs",
            &json!({"kind": "dance", "hand": "three_finger", "object": "sphere"}),
        )
        .problem(422);
    server
        .post_json(
            "/v1/jobs",
            &json!({"kind": "synthesize", "hand": "three_finger", "object": "sphere", "colour": 1}),
        )
        .problem(422);
    let mut absurd = tiny_job("synthesize", "three_finger", "sphere");
    absurd["count"] = json!(1_000_000_000u64);
    let p = server.post_json("/v1/jobs", &absurd).problem(422);
    assert_eq!(p["limit"], "max_grasps_per_job");
    absurd["count"] = json!(0);
    server.post_json("/v1/jobs", &absurd).problem(422);
    absurd["count"] = json!(2);
    absurd["steps"] = json!(1_000_000_000u64);
    assert_eq!(
        server.post_json("/v1/jobs", &absurd).problem(422)["limit"],
        "max_sampler_steps"
    );
    let mut bad_mu = tiny_job("synthesize_and_validate", "three_finger", "sphere");
    bad_mu["mu"] = json!(-1.0);
    assert!(
        server.post_json("/v1/jobs", &bad_mu).problem(422)["detail"]
            .as_str()
            .unwrap()
            .contains("friction")
    );
    // A misspelt protocol parameter is refused by name at submission.
    let mut bad_params = tiny_job("synthesize_and_validate", "three_finger", "sphere");
    bad_params["protocol_params"] = json!({"frictoin": 0.8});
    assert!(
        server.post_json("/v1/jobs", &bad_params).problem(422)["detail"]
            .as_str()
            .unwrap()
            .contains("frictoin")
    );
    // An approach of the anchor protocol that would run for hours is refused at submission.
    let mut long_approach = tiny_job("synthesize_and_validate", "three_finger", "sphere");
    long_approach["protocol"] = json!("dexgraspbench/v1");
    long_approach["protocol_params"] = json!({"approach_waypoints": 1_000_000_000u64});
    assert!(
        server.post_json("/v1/jobs", &long_approach).problem(422)["detail"]
            .as_str()
            .unwrap()
            .contains("approach_waypoints")
    );
    // The squeeze's settings are bounded at submission, by name.
    for (squeeze, name) in [
        (json!({"grip_weights": -1.0}), "squeeze.grip_weights"),
        (
            json!({"contact_distance_m": 1e9}),
            "squeeze.contact_distance_m",
        ),
        (json!({"effort_fraction": 2.0}), "squeeze.effort_fraction"),
    ] {
        let mut job = tiny_job("synthesize_and_validate", "parallel_jaw", "box");
        job["synth_params"] = json!({ "squeeze": squeeze });
        let detail = server.post_json("/v1/jobs", &job).problem(422)["detail"].clone();
        assert!(detail.as_str().unwrap().contains(name), "{detail}");
    }
    // A held target is for synthesize_and_validate, and its attempts are bounded.
    let mut held_synth = tiny_job("synthesize", "parallel_jaw", "box");
    held_synth["target"] = json!("held");
    assert!(
        server.post_json("/v1/jobs", &held_synth).problem(422)["detail"]
            .as_str()
            .unwrap()
            .contains("synthesize_and_validate")
    );
    let mut few = tiny_job("synthesize_and_validate", "parallel_jaw", "box");
    few["target"] = json!("held");
    few["max_attempts"] = json!(1);
    assert!(
        server.post_json("/v1/jobs", &few).problem(422)["detail"]
            .as_str()
            .unwrap()
            .contains("max_attempts")
    );
    few["max_attempts"] = json!(1_000_000_000u64);
    assert_eq!(
        server.post_json("/v1/jobs", &few).problem(422)["limit"],
        "max_grasps_per_job"
    );
    let mut bad_links = tiny_job("synthesize", "three_finger", "sphere");
    bad_links["contact_links"] = json!(["tentacle"]);
    assert!(
        server.post_json("/v1/jobs", &bad_links).problem(422)["detail"]
            .as_str()
            .unwrap()
            .contains("tentacle")
    );
    server
        .post_json(
            "/v1/jobs",
            &json!({"kind": "validate", "hand": "three_finger", "object": "sphere"}),
        )
        .problem(422);
    let p = server
        .post_json(
            "/v1/jobs",
            &json!({"kind": "validate", "hand": "three_finger", "object": "sphere",
        "grasps": [{"root": {"position": [0, 0], "quat_wxyz": [1, 0, 0, 0]}, "joints": {}}]}),
        )
        .problem(422);
    assert!(p["detail"].as_str().unwrap().starts_with("grasp 0:"), "{p}");

    // Quality: a zero normal is named; unknown object.
    let p = server
        .post_json(
            "/v1/quality",
            &json!({"contacts": [{"point": [0, 0, 0], "normal": [0, 0, 0]}]}),
        )
        .problem(422);
    assert!(p["detail"].as_str().unwrap().contains("contact 0"), "{p}");
    server
        .post_json("/v1/quality", &json!({"contacts": [], "object": "nothing"}))
        .problem(422);
    // Sizes that once aborted the process on a terabyte allocation are refused up front.
    let four = json!([
        {"point": [0.04, 0, 0], "normal": [-1, 0, 0]},
        {"point": [-0.04, 0, 0], "normal": [1, 0, 0]},
        {"point": [0, 0.04, 0], "normal": [0, -1, 0]},
        {"point": [0, -0.04, 0], "normal": [0, 1, 0]}
    ]);
    let p = server
        .post_json(
            "/v1/quality",
            &json!({"contacts": four, "edges": 20_000_000_000u64}),
        )
        .problem(422);
    assert!(p["detail"].as_str().unwrap().contains("edges"), "{p}");
    let mut samples = tiny_job("synthesize", "three_finger", "sphere");
    samples["synth_params"] = json!({"energy": {"object_samples": 4_000_000_000u64}});
    let p = server.post_json("/v1/jobs", &samples).problem(422);
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .contains("energy.object_samples"),
        "{p}"
    );
    let mut margin_steps = tiny_job("synthesize", "three_finger", "sphere");
    margin_steps["synth_params"] =
        json!({"sampler": {"margin_refinement": {"steps": 1_000_000_000_000u64}}});
    let p = server.post_json("/v1/jobs", &margin_steps).problem(422);
    assert_eq!(p["limit"], "max_sampler_steps");
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .contains("sampler.margin_refinement.steps"),
        "{p}"
    );
    assert_eq!(server.get("/healthz").status, 200, "the service survived");

    // Unknown ids and routes.
    server.get("/v1/jobs/nope").problem(404);
    server.get("/v1/objects/nope").problem(404);
    server.get("/v1/nothing").problem(404);

    // Queue limit: one long job running, two waiting, the next is refused with 429.
    let mut long = tiny_job("synthesize", "three_finger", "sphere");
    long["count"] = json!(64);
    long["steps"] = json!(20_000);
    let running = server.submit(&long);
    server.wait_for(&running, &["running"], Duration::from_secs(30));
    let waiting: Vec<String> = (0..2).map(|_| server.submit(&long)).collect();
    let p = server.post_json("/v1/jobs", &long).problem(429);
    assert_eq!(p["limit"], "max_queued_jobs");
    assert_eq!(p["limit_value"], 2);
    // The result of an unfinished job is a conflict; cancelling works for waiting and running.
    server
        .get(&format!("/v1/jobs/{running}/result"))
        .problem(409);
    assert_eq!(
        server.delete(&format!("/v1/jobs/{}", waiting[0])).json()["status"],
        "cancelled"
    );
    assert_eq!(
        server.delete(&format!("/v1/jobs/{running}")).json()["cancel_requested"],
        true
    );
    server.wait_for(&running, &["cancelled"], Duration::from_secs(30));
    server.delete(&format!("/v1/jobs/{}", waiting[1]));
    server.wait_for(&waiting[1], &["cancelled"], Duration::from_secs(30));
    server.assert_healthy();
    let metrics = server.get("/metrics").body;
    assert!(metrics.contains("status=\"422\""), "{metrics}");
    assert!(
        metrics.contains("holdfast_jobs{state=\"cancelled\"} 3"),
        "{metrics}"
    );
}

#[test]
fn hand_upload_with_mesh_parts_resolves_package_paths() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let urdf = br#"<robot name="paddle">
        <link name="base"><collision><geometry><mesh filename="package://paddle/meshes/block.stl"/></geometry></collision></link>
        <link name="finger"><collision><geometry><box size="0.01 0.01 0.04"/></geometry></collision></link>
        <joint name="j" type="revolute"><parent link="base"/><child link="finger"/><origin xyz="0 0 0.05"/>
        <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#;
    let block = fixture_bytes("objects/box.stl");
    let r = server.post_multipart(
        "/v1/hands?root_link=base",
        &[
            ("description", "paddle.urdf", urdf),
            ("meshes", "meshes/block.stl", &block),
        ],
    );
    assert_eq!(r.status, 201, "{}", r.body);
    let hand = r.json();
    assert_eq!(hand["name"], "paddle");
    assert_eq!(hand["report"]["dof"], 1);
    let base = hand["report"]["links"]
        .as_array()
        .unwrap()
        .iter()
        .find(|l| l["name"] == "base")
        .unwrap()
        .clone();
    assert_eq!(base["collision_shapes"], 1, "{base}");
    // Unsafe part names are refused.
    let p = server
        .post_multipart(
            "/v1/hands",
            &[
                ("description", "p.urdf", urdf),
                ("meshes", "../escape.stl", &block),
            ],
        )
        .problem(422);
    assert!(p["detail"].as_str().unwrap().contains(".."), "{p}");
    assert!(!dir.path().join("escape.stl").exists());
}

/// `target: "held"`: the job synthesizes and validates in rounds until `count` grasps held,
/// and its progress counts held grasps.
#[test]
fn a_held_target_job_returns_count_held_grasps() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let mut job = tiny_job("synthesize_and_validate", "parallel_jaw", "box");
    job["target"] = json!("held");
    (job["seed"], job["steps"]) = (json!(0), json!(300));
    let id = server.submit(&job);
    let events = server.events(&id);
    let (_, last) = events.last().expect("the end event");
    assert_eq!(last["status"], "succeeded", "{last}");
    assert_eq!(last["progress"]["done"], 2, "{last}");
    assert_eq!(last["progress"]["total"], 2, "{last}");
    let result = server.get(&format!("/v1/jobs/{id}/result")).json();
    assert_eq!(result["target"], "held");
    assert_eq!(result["held"], 2, "{result}");
    assert_eq!(result["grasps"].as_array().unwrap().len(), 2);
    assert!(result["attempts"].as_u64().unwrap() <= result["max_attempts"].as_u64().unwrap());
    assert!(
        result["contact_sets"]
            .as_array()
            .unwrap()
            .iter()
            .all(|c| c["success"] == true && !c["contacts"].as_array().unwrap().is_empty())
    );
    assert_eq!(result["hand"], "parallel_jaw");
}

/// `POST /v1/objects?units=mm` reads a millimetre mesh in metres and says so; without units
/// the report warns and names the parameter; a bad unit or scale is a 422 naming it.
#[test]
fn an_upload_in_millimetres_is_read_in_metres() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let text = String::from_utf8(fixture_bytes("objects/sphere.obj")).unwrap();
    let mm: String = text
        .lines()
        .map(|line| match line.strip_prefix("v ") {
            Some(rest) => {
                let c: Vec<String> = rest
                    .split_whitespace()
                    .map(|c| format!("{:?}", c.parse::<f64>().unwrap() * 1000.0))
                    .collect();
                format!("v {}\n", c.join(" "))
            }
            None => format!("{line}\n"),
        })
        .collect();
    let metres = server.get("/v1/objects/sphere").json()["report"].clone();
    let r = server.post(
        "/v1/objects?name=ball_mm.obj&units=mm",
        "model/obj",
        mm.as_bytes(),
    );
    assert_eq!(r.status, 201, "{}", r.body);
    let report = r.json()["report"].clone();
    assert_eq!(report["scale"], 0.001);
    assert_eq!(report["warnings"], serde_json::json!([]));
    let (got, want) = (
        report["characteristic_length"].as_f64().unwrap(),
        metres["characteristic_length"].as_f64().unwrap(),
    );
    assert!((got - want).abs() < 1e-12, "{got} vs {want}");
    let id = r.json()["id"].as_str().unwrap().to_string();
    assert_eq!(
        server.get(&format!("/v1/objects/{id}")).json()["report"]["scale"],
        0.001
    );
    let unscaled = server.post("/v1/objects?name=ball_mm.obj", "model/obj", mm.as_bytes());
    assert_eq!(unscaled.status, 201, "{}", unscaled.body);
    let warning = unscaled.json()["report"]["warnings"][0].clone();
    assert!(warning.as_str().unwrap().contains("?units="), "{warning}");
    for query in ["units=inch", "scale=0", "scale=1e9", "units=mm&scale=1"] {
        let p = server
            .post(
                &format!("/v1/objects?name=b.obj&{query}"),
                "model/obj",
                mm.as_bytes(),
            )
            .problem(422);
        let detail = p["detail"].as_str().unwrap();
        assert!(
            detail.contains("units") || detail.contains("scale"),
            "{query}: {detail}"
        );
    }
}
