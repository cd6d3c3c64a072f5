//! Attacks on the real `holdfast serve` binary: hand uploads with nesting that overflowed the
//! parser's stack, includes of devices and secrets, mesh paths out of the upload; protocols
//! that would simulate for days; XML entity and gzip bombs, enormous names and element
//! counts, 1 000 half-open connections, 500 event subscribers, 60 MB JSON jobs, absurd
//! numbers, names that are not UTF-8 and hostile dataset files (pickles). After each the
//! answer is a 4xx problem that names the problem and reveals nothing of the server's
//! files, and the server still answers
//! (for the later ones: alive, `/healthz` within 100 ms, and a job accepted before them
//! completes).

mod service_common;

use serde_json::json;
use service_common::{Server, fixture_bytes};

/// A job whose validation runs for minutes: six trials of 30 s at 1 ms steps with no early
/// end, 900 000 substeps for each grasp of the parallel jaw that holds the box.
fn long_validation_job() -> serde_json::Value {
    json!({"kind": "synthesize_and_validate", "hand": "parallel_jaw", "object": "box",
        "count": 4, "seed": 0,
        "protocol_params": {"trial_s": 30.0, "dt_s": 0.001, "solver_iterations": 5,
            "rest_window_s": 0.0, "drift_window_s": 0.0}})
}

/// An MJCF hand of one sphere-geom body holding `inner` (which may be empty).
fn mjcf_hand(before: &str, inner: &str) -> String {
    format!(
        "<mujoco model=\"h\">{before}<worldbody><body name=\"palm\"><geom type=\"sphere\" \
         size=\"0.01\"/><body name=\"f\"><joint name=\"j\" type=\"hinge\" range=\"0 1\"/>\
         <geom type=\"capsule\" size=\"0.005 0.02\"/>{inner}</body></body></worldbody></mujoco>"
    )
}

fn detail(problem: &serde_json::Value) -> String {
    problem["detail"].as_str().unwrap_or_default().to_string()
}

#[test]
fn deep_nesting_is_refused_before_any_parser_recurses() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let levels = 20_000;
    let deep = mjcf_hand(
        "",
        &format!("{}{}", "<body>".repeat(levels), "</body>".repeat(levels)),
    );
    let p = server
        .post(
            "/v1/hands?name=deep.xml",
            "application/xml",
            deep.as_bytes(),
        )
        .problem(422);
    assert!(detail(&p).contains("deeper than 256"), "{p}");
    server.assert_healthy();
    // The same in a URDF, whose reader recurses too.
    let urdf = format!(
        "<robot name=\"r\"><link name=\"a\">{}{}</link></robot>",
        "<x>".repeat(levels),
        "</x>".repeat(levels)
    );
    let p = server
        .post(
            "/v1/hands?name=deep.urdf",
            "application/xml",
            urdf.as_bytes(),
        )
        .problem(422);
    assert!(detail(&p).contains("deeper than 256"), "{p}");
    server.assert_healthy();
}

#[test]
fn includes_and_mesh_files_stay_inside_the_upload() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    // A device, a secret and a path that does not exist get one and the same answer.
    let mut answers = Vec::new();
    for target in ["/dev/zero", "/etc/shadow", "/etc/passwd", "/nope/none.xml"] {
        let hand = mjcf_hand(&format!("<include file=\"{target}\"/>"), "");
        let p = server
            .post("/v1/hands?name=h.xml", "application/xml", hand.as_bytes())
            .problem(422);
        let message = detail(&p);
        assert!(message.contains("outside its upload"), "{target}: {p}");
        answers.push(message.replace(target, "TARGET"));
        server.assert_healthy();
    }
    assert!(answers.windows(2).all(|w| w[0] == w[1]), "{answers:?}");
    // Mesh files and directories by absolute path or `..`, visual or collision.
    for (before, geom) in [
        (
            "<asset><mesh name=\"m\" file=\"/etc/passwd\"/></asset>",
            "<geom type=\"mesh\" mesh=\"m\"/>",
        ),
        (
            "<asset><mesh name=\"m\" file=\"../../objects/x.stl\"/></asset>",
            "<geom type=\"mesh\" mesh=\"m\" contype=\"0\" conaffinity=\"0\"/>",
        ),
        (
            "<compiler meshdir=\"/etc\"/><asset><mesh name=\"m\" file=\"passwd\"/></asset>",
            "<geom type=\"mesh\" mesh=\"m\"/>",
        ),
    ] {
        let hand = mjcf_hand(before, geom);
        let p = server
            .post("/v1/hands?name=h.xml", "application/xml", hand.as_bytes())
            .problem(422);
        assert!(detail(&p).contains("outside its upload"), "{before}: {p}");
    }
    // URDF: another client's upload through `package://` and `..`, and visual meshes at
    // existing and missing absolute paths, all answered alike.
    let object = server.post(
        "/v1/objects?name=box.stl",
        "model/stl",
        &fixture_bytes("objects/box.stl"),
    );
    assert_eq!(object.status, 201, "{}", object.body);
    let id = object.json()["id"].as_str().unwrap().to_string();
    let stored: Vec<_> = walk(dir.path())
        .into_iter()
        .filter(|p| p.to_string_lossy().contains(&id))
        .collect();
    assert!(
        !stored.is_empty(),
        "the object's file is somewhere in the data dir"
    );
    let mut answers = Vec::new();
    for mesh in [
        format!("package://p/../../objects/{id}.stl"),
        format!("../../objects/{id}.stl"),
        "file:///etc/passwd".to_string(),
        "/etc/passwd".to_string(),
        "/etc/nope".to_string(),
    ] {
        for element in ["collision", "visual"] {
            let urdf = format!(
                "<robot name=\"r\"><link name=\"a\"><{element}><geometry><mesh \
                 filename=\"{mesh}\"/></geometry></{element}><collision><geometry><box \
                 size=\"0.01 0.01 0.01\"/></geometry></collision></link></robot>"
            );
            let p = server
                .post("/v1/hands?name=r.urdf", "application/xml", urdf.as_bytes())
                .problem(422);
            let message = detail(&p);
            assert!(message.contains("outside its upload"), "{mesh}: {p}");
            answers.push(message.replace(&mesh, "MESH"));
        }
    }
    assert!(answers.windows(2).all(|w| w[0] == w[1]), "{answers:?}");
    server.assert_healthy();
}

#[test]
fn includes_inside_the_upload_still_load() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let hand = mjcf_hand(
        "<include file=\"parts/assets.xml\"/>",
        "<geom type=\"mesh\" mesh=\"m\"/>",
    );
    let assets = b"<mujoco><asset><mesh name=\"m\" file=\"meshes/block.stl\"/></asset></mujoco>";
    let block = fixture_bytes("objects/box.stl");
    let r = server.post_multipart(
        "/v1/hands",
        &[
            ("description", "hand.xml", hand.as_bytes()),
            ("meshes", "parts/assets.xml", assets),
            ("meshes", "meshes/block.stl", &block),
        ],
    );
    assert_eq!(r.status, 201, "{}", r.body);
    let report = &r.json()["report"];
    assert_eq!(report["dof"], 1, "{report}");
}

/// Every file under `dir`.
fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut files = Vec::new();
    let mut pending = vec![dir.to_path_buf()];
    while let Some(d) = pending.pop() {
        for entry in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let path = entry.path();
            if path.is_dir() {
                pending.push(path);
            } else {
                files.push(path);
            }
        }
    }
    files
}

#[test]
fn protocols_that_would_simulate_for_days_are_refused_at_submission() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    for (fields, named) in [
        (json!({"settle_s": 1e7}), "settle_s"),
        (json!({"trial_s": 86400.0}), "trial_s"),
        (json!({"release_s": 1e300}), "release_s"),
        (json!({"dt_s": 1e-9}), "dt_s"),
        (
            json!({"solver_iterations": 1_000_000u64}),
            "solver_iterations",
        ),
        (
            json!({"solver_pgs_iterations": 1_000_000u64}),
            "solver_pgs_iterations",
        ),
        // Each within its own bound, together over the per-grasp budget.
        (
            json!({"trial_s": 30.0, "dt_s": 1e-4, "solver_iterations": 64}),
            "substeps per grasp",
        ),
    ] {
        let job = json!({"kind": "synthesize_and_validate", "hand": "three_finger",
            "object": "sphere", "count": 2, "seed": 3, "steps": 100, "protocol_params": fields});
        let p = server.post_json("/v1/jobs", &job).problem(422);
        assert!(detail(&p).contains(named), "{fields}: {p}");
    }
    let drop = json!({"kind": "synthesize_and_validate", "hand": "three_finger",
        "object": "sphere", "count": 2, "protocol": "drop/v5",
        "protocol_params": {"drop_steps": 1_000_000_000u64}});
    let p = server.post_json("/v1/jobs", &drop).problem(422);
    assert!(detail(&p).contains("drop_steps"), "{p}");
    server.assert_healthy();
}

/// A job deep in a long trial stops at its next step check when cancelled: the protocol's
/// step loops look at the flag, not only the gaps between trials.
#[test]
fn a_cancelled_job_stops_inside_a_long_trial() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    // Minutes of work without the checks inside the trials.
    let job = long_validation_job();
    let id = server.submit(&job);
    let started = std::time::Instant::now();
    loop {
        let status = server.get(&format!("/v1/jobs/{id}")).json();
        if status["progress"]["phase"] == "validate" {
            break;
        }
        assert!(
            status["status"] == "queued" || status["status"] == "running",
            "{status}"
        );
        assert!(
            started.elapsed().as_secs() < 60,
            "never reached validation: {status}"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // Well inside the first grasp's trials.
    std::thread::sleep(std::time::Duration::from_millis(500));
    let cancelled_at = std::time::Instant::now();
    server.delete(&format!("/v1/jobs/{id}"));
    let job = server.wait_for(&id, &["cancelled"], std::time::Duration::from_secs(20));
    assert_eq!(job["status"], "cancelled", "{job}");
    let took = cancelled_at.elapsed().as_secs_f64();
    assert!(took < 10.0, "cancellation took {took} s");
    server.assert_healthy();
}

#[test]
fn hands_with_thousands_of_links_or_geoms_are_refused_by_count() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    // A 5 000-link chain (the kinematic tree is walked link by link); under the element
    // bound, so the link count refuses it. (Longer ones stop at the element bound first.)
    let links = 5_000;
    let mut urdf = String::from("<robot name=\"r\">");
    for i in 0..links {
        urdf += &format!(
            "<link name=\"l{i}\"><collision><geometry><sphere radius=\"0.01\"/></geometry>\
             </collision></link>"
        );
    }
    for i in 1..links {
        urdf += &format!(
            "<joint name=\"j{i}\" type=\"revolute\"><parent link=\"l{}\"/><child \
             link=\"l{i}\"/><axis xyz=\"0 0 1\"/><limit lower=\"0\" upper=\"1\" effort=\"1\" \
             velocity=\"1\"/></joint>",
            i - 1
        );
    }
    urdf += "</robot>";
    let p = server
        .post(
            "/v1/hands?name=chain.urdf",
            "application/xml",
            urdf.as_bytes(),
        )
        .problem(422);
    assert!(detail(&p).contains("5000 links"), "{p}");
    // One body with 20 000 geoms.
    let geoms = "<geom type=\"sphere\" size=\"0.01\"/>".repeat(20_000);
    let hand = mjcf_hand("", &geoms);
    let p = server
        .post("/v1/hands?name=g.xml", "application/xml", hand.as_bytes())
        .problem(422);
    assert!(detail(&p).contains("collision shapes"), "{p}");
    server.assert_healthy();
}

/// `GET /v1/limits` lists the bounds the server checks, with the values its flags set.
#[test]
fn the_limits_route_lists_every_bound_with_its_value() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &["--max-sampler-steps", "1234"]);
    let limits = server.get("/v1/limits").json();
    let value = |name: &str| {
        limits
            .as_array()
            .unwrap()
            .iter()
            .find(|l| l["name"] == name)
            .unwrap_or_else(|| panic!("{name} missing: {limits}"))
            .clone()
    };
    assert_eq!(value("max_sampler_steps")["value"], 1234.0);
    assert_eq!(value("max_sampler_steps")["flag"], "--max-sampler-steps");
    assert_eq!(
        value("max_xml_depth")["value"],
        holdfast::hand::MAX_XML_DEPTH as f64
    );
    assert!(value("max_xml_depth").get("flag").is_none());
    assert_eq!(
        value("max_substeps_per_grasp")["value"],
        holdfast::sim::MAX_SUBSTEPS_PER_GRASP as f64
    );
    assert_eq!(
        value("max_lever_arm_lengths")["value"],
        holdfast::quality::MAX_LEVER_ARM_LENGTHS
    );
    assert_eq!(value("max_object_mass_kg")["unit"], "kg");
    // The flag's value is the one enforced.
    let job = json!({"kind": "synthesize", "hand": "three_finger", "object": "sphere",
        "count": 1, "steps": 1235});
    let p = server.post_json("/v1/jobs", &job).problem(422);
    assert_eq!(p["limit"], "max_sampler_steps", "{p}");
    for limit in limits.as_array().unwrap() {
        assert!(limit["value"].as_f64().unwrap() > 0.0, "{limit}");
        assert!(!limit["bounds"].as_str().unwrap().is_empty(), "{limit}");
    }
}

/// Every rejection is a problem document, also those axum would answer in plain text, and a
/// JSON route takes only JSON (a web page can post `text/plain` cross-site without asking).
#[test]
fn rejections_are_problem_documents_and_json_routes_take_only_json() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let job = json!({"kind": "synthesize", "hand": "three_finger", "object": "sphere", "count": 1})
        .to_string();
    for media in ["text/plain", "application/x-www-form-urlencoded", ""] {
        let p = server.post("/v1/jobs", media, job.as_bytes()).problem(415);
        assert!(detail(&p).contains("application/json"), "{media}: {p}");
    }
    let p = server
        .post("/v1/quality", "text/plain", b"{\"contacts\": []}")
        .problem(415);
    assert!(detail(&p).contains("text/plain"), "{p}");
    // A query string of the wrong shape, and a method a route does not take.
    let p = server
        .post(
            "/v1/objects?name=a.stl&name=b.stl&x[=",
            "model/stl",
            b"solid",
        )
        .problem(400);
    assert!(detail(&p).contains("query"), "{p}");
    let p = server.delete("/v1/objects").problem(405);
    assert!(detail(&p).contains("DELETE"), "{p}");
    server.assert_healthy();
}

/// Event streams are capped: past `--max-event-streams` a new one is a 429 naming the limit,
/// and a closed stream frees its slot.
#[test]
fn event_streams_are_capped_and_closing_one_frees_its_slot() {
    use std::io::{Read, Write};
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &["--max-event-streams", "2"]);
    // A job that runs for minutes, so its streams stay open.
    let job = long_validation_job();
    let id = server.submit(&job);
    let authority = server
        .url("")
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .to_string();
    let open_stream = || {
        let mut stream = std::net::TcpStream::connect(&authority).unwrap();
        write!(
            stream,
            "GET /v1/jobs/{id}/events HTTP/1.1\r\nHost: {authority}\r\nAccept: text/event-stream\r\n\r\n"
        )
        .unwrap();
        let mut head = [0u8; 64];
        let n = stream.read(&mut head).unwrap();
        let status = String::from_utf8_lossy(&head[..n]).to_string();
        (stream, status)
    };
    let (first, status) = open_stream();
    assert!(status.starts_with("HTTP/1.1 200"), "{status}");
    let (_second, status) = open_stream();
    assert!(status.starts_with("HTTP/1.1 200"), "{status}");
    let p = server.get(&format!("/v1/jobs/{id}/events")).problem(429);
    assert_eq!(p["limit"], "max_event_streams", "{p}");
    drop(first);
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    loop {
        let (_third, status) = open_stream();
        if status.starts_with("HTTP/1.1 200") {
            break;
        }
        assert!(status.contains("429"), "{status}");
        assert!(
            std::time::Instant::now() < deadline,
            "the closed stream's slot never freed"
        );
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
    server.delete(&format!("/v1/jobs/{id}"));
    server.assert_healthy();
}

/// Connections that send nothing hold their slot only until the idle timeout: with every
/// slot taken by silent clients, a real request waits for them to be closed, then is served,
/// and the silent ones find their connection closed.
#[test]
fn silent_connections_are_closed_and_free_their_slots() {
    use std::io::Read;
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(
        dir.path(),
        &["--max-connections", "4", "--idle-timeout-s", "1"],
    );
    let authority = server
        .url("")
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .to_string();
    let silent: Vec<std::net::TcpStream> = (0..8)
        .map(|_| std::net::TcpStream::connect(&authority).unwrap())
        .collect();
    let started = std::time::Instant::now();
    server.assert_healthy();
    let waited = started.elapsed().as_secs_f64();
    assert!(waited < 10.0, "healthz waited {waited} s");
    // The first four were accepted, idled out and closed by the server.
    for mut stream in silent.into_iter().take(4) {
        stream
            .set_read_timeout(Some(std::time::Duration::from_secs(10)))
            .unwrap();
        let mut buf = [0u8; 16];
        match stream.read(&mut buf) {
            Ok(0) => {}
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => {}
            other => panic!("a silent connection was not closed by the server: {other:?}"),
        }
    }
}

/// An upload a job still needs cannot be deleted; once the job has ended it can, and its
/// files go with it. Built-ins cannot be deleted.
#[test]
fn uploads_are_deleted_only_when_no_job_needs_them() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let r = server.post(
        "/v1/objects?name=box.stl",
        "model/stl",
        &fixture_bytes("objects/box.stl"),
    );
    assert_eq!(r.status, 201, "{}", r.body);
    let id = r.json()["id"].as_str().unwrap().to_string();
    let files = || {
        walk(dir.path())
            .into_iter()
            .filter(|p| p.to_string_lossy().contains(&id))
            .count()
    };
    assert_eq!(files(), 1);
    let mut job = long_validation_job();
    job["object"] = json!(id);
    let job_id = server.submit(&job);
    let p = server.delete(&format!("/v1/objects/{id}")).problem(409);
    assert!(detail(&p).contains("1 job"), "{p}");
    server.delete(&format!("/v1/jobs/{job_id}"));
    server.wait_for(&job_id, &["cancelled"], std::time::Duration::from_secs(30));
    assert_eq!(server.delete(&format!("/v1/objects/{id}")).status, 204);
    assert_eq!(files(), 0, "the upload's file is gone");
    server.get(&format!("/v1/objects/{id}")).problem(404);
    server.delete(&format!("/v1/objects/{id}")).problem(404);
    server.delete("/v1/objects/sphere").problem(409);
    server.delete("/v1/hands/three_finger").problem(409);
    // A hand upload's whole directory goes.
    let urdf = fixture_bytes("hands/three_finger.urdf");
    let r = server.post("/v1/hands?name=t.urdf", "application/xml", &urdf);
    assert_eq!(r.status, 201, "{}", r.body);
    let hand = r.json()["id"].as_str().unwrap().to_string();
    assert_eq!(server.delete(&format!("/v1/hands/{hand}")).status, 204);
    assert!(
        walk(dir.path())
            .iter()
            .all(|p| !p.to_string_lossy().contains(&hand)),
        "the hand's directory is gone"
    );
    server.assert_healthy();
}

// ---------------------------------------------------------------------------------------
// Bombs, floods, absurd numbers and names (issue 20). After each attack the process is
// alive, the answer is the right 4xx, `/healthz` answers within 100 ms, and a job accepted
// before the attacks still completes.

/// A job of a few seconds, submitted before an attack: it must still complete after it.
fn witness_job() -> serde_json::Value {
    json!({"kind": "synthesize", "hand": "parallel_jaw", "object": "sphere", "count": 4,
        "steps": 1500, "seed": 20})
}

/// Waits for the witness to succeed in its first run: the attacks neither failed it nor took
/// the server down (a restart would count a second attempt).
fn assert_witness_completes(server: &Server, id: &str) {
    let job = server.wait_for(id, &["succeeded"], std::time::Duration::from_secs(180));
    assert_eq!(job["attempts"], 1, "{job}");
    let result = server.get(&format!("/v1/jobs/{id}/result")).json();
    assert_eq!(result["grasps"].as_array().unwrap().len(), 4, "{result}");
}

/// Asserts the server's peak memory stays under `mib` MiB.
fn assert_peak_memory_under(server: &Server, mib: u64, after: &str) {
    if let Some(peak) = server.peak_rss_mib() {
        assert!(peak < mib, "peak memory {peak} MiB after {after}");
    }
}

/// A "billion laughs" document type: `&lol9;` expands to 10⁹ `lol`s (3 GB).
fn billion_laughs(root: &str) -> String {
    let mut dtd = format!("<?xml version=\"1.0\"?><!DOCTYPE {root} [<!ENTITY lol0 \"lol\">");
    for level in 1..10 {
        dtd += &format!(
            "<!ENTITY lol{level} \"{}\">",
            format!("&lol{};", level - 1).repeat(10)
        );
    }
    dtd + "]>"
}

#[test]
fn xml_entity_bombs_and_enormous_descriptions_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = Server::start(dir.path(), &[]);
    let witness = server.submit(&witness_job());
    let baseline = server.peak_rss_mib().unwrap_or(0);
    let mjcf_named = |name: &str| {
        "<mujoco model=\"h\"><worldbody><body name=\"NAME\"><geom type=\"sphere\" \
         size=\"0.01\"/><body name=\"f\"><joint name=\"j\" type=\"hinge\" range=\"0 1\"/><geom \
         type=\"capsule\" size=\"0.005 0.02\"/></body></body></worldbody></mujoco>"
            .replace("NAME", name)
    };
    let urdf_named = |name: &str, extra: &str| {
        format!(
            "<robot name=\"r\"><link name=\"{name}\"><collision><geometry><box size=\"0.01 0.01 \
             0.01\"/></geometry></collision></link>{extra}</robot>"
        )
    };

    // Billion laughs, in both formats, and an external entity naming a secret: no document
    // type is expanded, so none of them gets anywhere.
    let bomb = billion_laughs("mujoco") + &mjcf_named("&lol9;");
    let p = server
        .post(
            "/v1/hands?name=bomb.xml",
            "application/xml",
            bomb.as_bytes(),
        )
        .problem(422);
    assert!(detail(&p).contains("DTD"), "{p}");
    server.assert_alive_and_fast("an MJCF entity bomb");
    let bomb = billion_laughs("robot") + &urdf_named("&lol9;", "");
    let p = server
        .post(
            "/v1/hands?name=bomb.urdf",
            "application/xml",
            bomb.as_bytes(),
        )
        .problem(422);
    assert!(detail(&p).contains("does not parse"), "{p}");
    server.assert_alive_and_fast("a URDF entity bomb");
    for (root, hand) in [
        ("mujoco", mjcf_named("&secret;")),
        ("robot", urdf_named("&secret;", "")),
    ] {
        let xxe = format!(
            "<?xml version=\"1.0\"?><!DOCTYPE {root} [<!ENTITY secret SYSTEM \
             \"file:///etc/passwd\">]>{hand}"
        );
        let r = server.post("/v1/hands?name=x.xml", "application/xml", xxe.as_bytes());
        let p = r.problem(422);
        assert!(!r.body.contains("root:"), "{p}");
    }
    assert_peak_memory_under(&server, baseline + 256, "entity bombs");

    // A 50 MB name: refused by its length, and the answer does not repeat it.
    let huge = "n".repeat(50 << 20);
    for (name, hand) in [
        ("huge.xml", mjcf_named(&huge)),
        ("huge.urdf", urdf_named(&huge, "")),
    ] {
        let r = server.post(
            &format!("/v1/hands?name={name}"),
            "application/xml",
            hand.as_bytes(),
        );
        let p = r.problem(422);
        assert!(
            detail(&p).contains("attribute 'name'") && detail(&p).contains("at most 4096"),
            "{name}: {p}"
        );
        assert!(
            r.body.len() < 1024,
            "{name}: a {} byte answer",
            r.body.len()
        );
        server.assert_alive_and_fast("a 50 MB attribute");
    }
    drop(huge);

    // 15 million sibling elements (60 MB): refused by count before a parser keeps them.
    let siblings = "<a/>".repeat(15_000_000);
    for (name, hand) in [
        ("many.urdf", urdf_named("palm", &siblings)),
        (
            "many.xml",
            mjcf_hand("", "").replace("</worldbody>", &format!("</worldbody>{siblings}")),
        ),
    ] {
        let p = server
            .post(
                &format!("/v1/hands?name={name}"),
                "application/xml",
                hand.as_bytes(),
            )
            .problem(422);
        assert!(
            detail(&p).contains("more than 100000 elements"),
            "{name}: {p}"
        );
        server.assert_alive_and_fast("15 million sibling elements");
    }
    drop(siblings);
    // The includes count together: two files of 60 000 elements each.
    let part = format!("<mujoco>{}</mujoco>", "<custom/>".repeat(60_000));
    let hand = mjcf_hand(
        "<include file=\"a.xml\"/><include file=\"b.xml\"/>",
        &"<site/>".repeat(10),
    );
    let p = server
        .post_multipart(
            "/v1/hands",
            &[
                ("description", "hand.xml", hand.as_bytes()),
                ("meshes", "a.xml", part.as_bytes()),
                ("meshes", "b.xml", part.as_bytes()),
            ],
        )
        .problem(422);
    assert!(
        detail(&p).contains("its includes have more than 100000 elements"),
        "{p}"
    );
    // The parsers used to take 1.2 GB (MJCF) and 9 GB (URDF) for these.
    assert_peak_memory_under(&server, baseline + 512, "enormous descriptions");
    server.assert_alive_and_fast("includes of 60 000 elements each");
    // Nothing of the refused uploads is kept.
    assert_eq!(server.get("/v1/hands").json().as_array().unwrap().len(), 5);
    assert_witness_completes(&server, &witness);
}

/// CRC-32 (zlib's) of `len` zero bytes, by squaring the zero-appending operator (zlib's
/// `crc32_combine`) instead of running over them.
fn crc32_of_zeros(len: u64) -> u32 {
    fn times(matrix: &[u32; 32], mut vector: u32) -> u32 {
        let mut sum = 0;
        let mut row = 0;
        while vector != 0 {
            if vector & 1 != 0 {
                sum ^= matrix[row];
            }
            vector >>= 1;
            row += 1;
        }
        sum
    }
    fn square(matrix: &[u32; 32]) -> [u32; 32] {
        std::array::from_fn(|n| times(matrix, matrix[n]))
    }
    // The operator of one zero bit, then of two and four.
    let mut odd = [0u32; 32];
    odd[0] = 0xedb8_8320;
    for (n, row) in odd.iter_mut().enumerate().skip(1) {
        *row = 1 << (n - 1);
    }
    let mut odd = square(&square(&odd));
    let mut register = 0xffff_ffff_u32;
    let mut len = len;
    while len != 0 {
        let even = square(&odd);
        if len & 1 != 0 {
            register = times(&even, register);
        }
        len >>= 1;
        if len == 0 {
            break;
        }
        odd = square(&even);
        if len & 1 != 0 {
            register = times(&odd, register);
        }
        len >>= 1;
    }
    !register
}

/// A gzip member of `len` zero bytes: one literal zero, then back-references of 258 bytes at
/// distance 1 in a fixed-Huffman block (13 bits each: 1 GiB in 6.8 MB).
fn gzip_of_zeros(len: u64) -> Vec<u8> {
    struct Bits {
        out: Vec<u8>,
        bit: u32,
    }
    impl Bits {
        /// `count` bits of `value`, least significant first (deflate's header fields).
        fn lsb(&mut self, value: u32, count: u32) {
            for i in 0..count {
                if self.bit == 0 {
                    self.out.push(0);
                }
                *self.out.last_mut().unwrap() |= (((value >> i) & 1) as u8) << self.bit;
                self.bit = (self.bit + 1) % 8;
            }
        }
        /// A Huffman code of `count` bits, most significant first.
        fn code(&mut self, code: u32, count: u32) {
            for i in (0..count).rev() {
                self.lsb((code >> i) & 1, 1);
            }
        }
    }
    let mut bits = Bits {
        out: vec![0x1f, 0x8b, 8, 0, 0, 0, 0, 0, 0, 0xff],
        bit: 0,
    };
    bits.lsb(1, 1); // the final block
    bits.lsb(1, 2); // fixed Huffman codes
    let literal_zero = |bits: &mut Bits| bits.code(0x30, 8);
    literal_zero(&mut bits);
    let matches = (len - 1) / 258;
    for _ in 0..matches {
        bits.code(0xc5, 8); // length 258 (code 285)
        bits.code(0, 5); // distance 1
    }
    for _ in 0..(len - 1) % 258 {
        literal_zero(&mut bits);
    }
    bits.code(0, 7); // end of block
    let mut out = bits.out;
    out.extend_from_slice(&crc32_of_zeros(len).to_le_bytes());
    out.extend_from_slice(&(len as u32).to_le_bytes());
    out
}

/// CRC-32 (zlib's) of `bytes`, bit by bit.
fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = 0xffff_ffff_u32;
    for &byte in bytes {
        crc ^= u32::from(byte);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xedb8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

#[test]
fn the_zero_crc_matches_a_direct_computation() {
    for len in [0, 1, 2, 7, 258, 1000, 4097] {
        assert_eq!(crc32_of_zeros(len as u64), crc32(&vec![0; len]), "{len}");
    }
    assert_eq!(crc32(b"123456789"), 0xcbf4_3926);

    // The well-known CRC-32 of one zero byte.
    assert_eq!(crc32_of_zeros(1), 0xd202_ef8d);
}

/// No route decodes `Content-Encoding: gzip`: a gzip bomb (1 GiB of zeros in 6.8 MB) is
/// refused 415 with `Accept-Encoding: identity` before its bytes are read, and the server's
/// memory never holds the gigabyte.
#[test]
fn a_gzip_bomb_is_not_expanded() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = Server::start(dir.path(), &[]);
    let witness = server.submit(&witness_job());
    let baseline = server.peak_rss_mib().unwrap_or(0);
    let bomb = gzip_of_zeros(1 << 30);
    assert!(bomb.len() < 7 << 20, "{}", bomb.len());
    let agent = service_common::agent();
    for (path, media) in [
        ("/v1/jobs", "application/json"),
        ("/v1/quality", "application/json"),
        ("/v1/objects?name=bomb.stl", "model/stl"),
        ("/v1/hands?name=bomb.urdf", "application/xml"),
    ] {
        let mut response = agent
            .post(&server.url(path))
            .header("content-type", media)
            .header("content-encoding", "gzip")
            .send(&bomb[..])
            .expect("the request is answered");
        let status = response.status().as_u16();
        let accepted = response
            .headers()
            .get("accept-encoding")
            .map(|v| v.to_str().unwrap().to_owned());
        let body = response.body_mut().read_to_string().unwrap();
        assert_eq!(status, 415, "{path}: {body}");
        assert_eq!(accepted.as_deref(), Some("identity"), "{path}");
        let problem: serde_json::Value = serde_json::from_str(&body).unwrap();
        assert_eq!(problem["status"], 415, "{path}: {problem}");
        assert!(
            detail(&problem).contains("Content-Encoding 'gzip'"),
            "{problem}"
        );
        server.assert_alive_and_fast(&format!("a gzip bomb to {path}"));
    }
    // Also a gzip-encoded job that would be valid decoded is refused: not decoded.
    let job = json!({"kind": "synthesize", "hand": "three_finger", "object": "sphere", "count": 1});
    let small = {
        // A stored (uncompressed) deflate block holds the JSON as it is.
        let text = job.to_string().into_bytes();
        let mut out = vec![0x1f, 0x8b, 8, 0, 0, 0, 0, 0, 0, 0xff, 1];
        out.extend_from_slice(&(text.len() as u16).to_le_bytes());
        out.extend_from_slice(&(!(text.len() as u16)).to_le_bytes());
        out.extend_from_slice(&text);
        out.extend_from_slice(&crc32(&text).to_le_bytes());
        out.extend_from_slice(&(text.len() as u32).to_le_bytes());
        out
    };
    for encoding in ["gzip", "identity, gzip", "br"] {
        let p = server
            .send(
                "POST",
                "/v1/jobs",
                &[
                    ("content-type", "application/json"),
                    ("content-encoding", encoding),
                ],
                &small,
            )
            .problem(415);
        assert_eq!(
            p["type"], "urn:holdfast:problem:unsupported_content_encoding",
            "{p}"
        );
    }
    // `identity` is no encoding: the same job sent as itself is accepted.
    let r = server.send(
        "POST",
        "/v1/jobs",
        &[
            ("content-type", "application/json"),
            ("content-encoding", "identity"),
        ],
        job.to_string().as_bytes(),
    );
    assert_eq!(r.status, 202, "{}", r.body);
    assert_peak_memory_under(&server, baseline + 256, "gzip bombs");
    assert_eq!(
        server.get("/v1/objects").json().as_array().unwrap().len(),
        10
    );
    assert_witness_completes(&server, &witness);
}

/// Opens `count` connections that stop short of a request: every other one sends nothing,
/// the rest half a request line. Each connect gives up after `patience` (a full accept
/// queue drops the handshake); returns the connections made.
fn half_open_connections(
    authority: &str,
    count: usize,
    patience: std::time::Duration,
) -> Vec<std::net::TcpStream> {
    use std::io::Write;
    let address: std::net::SocketAddr = authority.parse().unwrap();
    let threads = 100;
    let handles: Vec<_> = (0..threads)
        .map(|t| {
            std::thread::spawn(move || {
                (t..count)
                    .step_by(threads)
                    .filter_map(|i| {
                        let mut stream =
                            std::net::TcpStream::connect_timeout(&address, patience).ok()?;
                        if i % 2 == 1 {
                            stream.write_all(b"GET /healthz HTTP/1.1\r\nHo").ok()?;
                        }
                        Some(stream)
                    })
                    .collect::<Vec<_>>()
            })
        })
        .collect();
    handles
        .into_iter()
        .flat_map(|h| h.join().unwrap())
        .collect()
}

/// Open descriptors of process `pid` (Linux), if known.
fn open_descriptors(pid: u32) -> Option<usize> {
    Some(std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count())
}

/// 1 000 clients that connect and stop (nothing sent, or half a request line) do not stall
/// the server an operator sized for them (`--max-connections 2048`): it holds all of them
/// and still answers new clients at once.
#[test]
fn a_thousand_half_open_connections_do_not_stall_a_server_sized_for_them() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = Server::start(dir.path(), &["--max-connections", "2048"]);
    let witness = server.submit(&witness_job());
    let held = half_open_connections(
        &server.authority(),
        1000,
        std::time::Duration::from_secs(10),
    );
    assert_eq!(held.len(), 1000, "every connect succeeded");
    // The server accepted them (they are not waiting in the kernel's queue).
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    while let Some(open) = open_descriptors(server.pid()) {
        if open > 1000 {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the server holds {open} descriptors"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    server.assert_alive_and_fast("1000 half-open connections");
    // Real work goes on beside them.
    assert_eq!(server.get("/v1/limits").status, 200);
    let job = server.submit(&json!({"kind": "synthesize", "hand": "parallel_jaw",
        "object": "box", "count": 1, "steps": 50}));
    assert_witness_completes(&server, &witness);
    server.wait_for(&job, &["succeeded"], std::time::Duration::from_secs(60));
    server.assert_alive_and_fast("1000 half-open connections and two jobs");
    drop(held);
}

/// With the default cap (512 connections, 60 s idle timeout) the same 1 000 half-open
/// connections hold every slot, the rest fill the kernel's accept queue, and a new client
/// waits until the silent ones idle out.
#[test]
fn a_thousand_half_open_connections_do_not_stall_the_default_server() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = Server::start(dir.path(), &[]);
    let held = half_open_connections(
        &server.authority(),
        1000,
        std::time::Duration::from_millis(250),
    );
    assert!(held.len() >= 512, "{} connected", held.len());
    let fresh: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(std::time::Duration::from_secs(2)))
        .build()
        .into();
    let answered = fresh
        .get(&server.url("/healthz"))
        .call()
        .map(|r| r.status());
    assert!(
        matches!(answered, Ok(s) if s == 200),
        "/healthz with 1000 half-open connections: {answered:?}"
    );
    server.assert_alive_and_fast("1000 half-open connections");
    drop(held);
}

/// 500 clients subscribe to one job's events against the default cap of 256: the first 256
/// are served, the others get 429 problems naming the limit; `/healthz` stays fast, the job
/// completes and every served stream sees its end.
#[test]
fn five_hundred_event_subscribers_get_256_streams_and_244_refusals() {
    use std::io::Write;
    let dir = tempfile::tempdir().unwrap();
    let mut server = Server::start(dir.path(), &[]);
    // The followed job waits behind a long one until the streams are open.
    let blocker = server.submit(&long_validation_job());
    let followed = server.submit(&witness_job());
    let authority = server.authority();
    let mut served = Vec::new();
    let mut refused = 0;
    for _ in 0..500 {
        let mut stream = std::net::TcpStream::connect(&authority).unwrap();
        stream
            .set_read_timeout(Some(std::time::Duration::from_secs(60)))
            .unwrap();
        write!(
            stream,
            "GET /v1/jobs/{followed}/events HTTP/1.1\r\nHost: {authority}\r\nAccept: \
             text/event-stream\r\n\r\n"
        )
        .unwrap();
        let head = service_common::read_head(&mut stream);
        match head.status {
            200 => {
                assert!(head.head.contains("text/event-stream"), "{}", head.head);
                served.push((stream, head.rest));
            }
            429 => {
                assert!(
                    head.head.contains("application/problem+json"),
                    "{}",
                    head.head
                );
                let body = service_common::read_body(&mut stream, head);
                let p: serde_json::Value = serde_json::from_str(&body).unwrap();
                assert_eq!(p["limit"], "max_event_streams", "{p}");
                assert_eq!(p["limit_value"], 256, "{p}");
                refused += 1;
            }
            other => panic!("status {other}: {}", head.head),
        }
    }
    assert_eq!((served.len(), refused), (256, 244));
    server.assert_alive_and_fast("500 event subscribers");
    server.delete(&format!("/v1/jobs/{blocker}"));
    assert_witness_completes(&server, &followed);
    // Each served stream ends with the job's final status.
    for (mut stream, mut seen) in served {
        let mut buf = [0u8; 8192];
        let end = loop {
            let text = String::from_utf8_lossy(&seen).to_string();
            // The whole end event: up to its blank line.
            if let Some(at) = text.find("event: end\n")
                && let Some(length) = text[at..].find("\n\n")
                && let Some(line) = text[at..at + length]
                    .lines()
                    .find(|l| l.starts_with("data: "))
            {
                break serde_json::from_str::<serde_json::Value>(&line[6..]).unwrap();
            }
            let n = std::io::Read::read(&mut stream, &mut buf).expect("the stream reads");
            assert!(n > 0, "the stream closed before its end event: {text}");
            seen.extend_from_slice(&buf[..n]);
        };
        assert_eq!(end["status"], "succeeded", "{end}");
        assert_eq!(end["id"], followed.as_str());
    }
    server.assert_alive_and_fast("500 event subscribers and their job's end");
}

/// Four contacts around the origin that make a force closure with friction.
fn four_contacts() -> serde_json::Value {
    json!([
        {"point": [0.05, 0, 0], "normal": [-1, 0, 0]},
        {"point": [-0.05, 0, 0], "normal": [1, 0, 0]},
        {"point": [0, 0.05, 0], "normal": [0, -1, 0]},
        {"point": [0, -0.05, 0], "normal": [0, 1, 0]},
    ])
}

/// The job body `{kind, hand, object}` plus `fields` (raw JSON text, so numbers beyond any
/// Rust type can be written).
fn job_text(kind: &str, fields: &str) -> String {
    format!(
        "{{\"kind\": \"{kind}\", \"hand\": \"three_finger\", \"object\": \"sphere\", {fields}}}"
    )
}

/// Finite but absurd numbers are refused at submission with a 422, and nothing is queued.
#[test]
fn absurd_numbers_are_refused_with_422s() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = Server::start(dir.path(), &[]);
    let witness = server.submit(&witness_job());
    let sv = "synthesize_and_validate";
    // (kind, fields, what the detail names)
    let cases = [
        (sv, "\"count\": 1, \"mu\": -1", Some("friction")),
        (sv, "\"count\": 1, \"mass\": -1", Some("object_mass_kg")),
        (sv, "\"count\": 1, \"mass\": 0", Some("object_mass_kg")),
        (
            sv,
            "\"count\": 1, \"protocol_params\": {\"dt_s\": 1e-300}",
            // Named as written, not as 300 digits of zeros.
            Some("dt_s = 1e-300 must be within"),
        ),
        (
            sv,
            "\"count\": 1, \"protocol_params\": {\"gravity_m_s2\": -1e300}",
            Some("gravity_m_s2"),
        ),
        (
            sv,
            "\"count\": 1, \"protocol_params\": {\"trial_s\": 1e300}",
            Some("trial_s"),
        ),
        (
            "synthesize",
            "\"count\": 100000000",
            Some("max_grasps_per_job"),
        ),
        ("synthesize", "\"count\": 0", Some("count")),
        ("synthesize", "\"count\": 1, \"steps\": 1e9", None),
        (
            "synthesize",
            "\"count\": 1, \"steps\": 1000000000",
            Some("steps"),
        ),
        (
            "synthesize",
            "\"count\": 1, \"contacts\": 0",
            Some("contacts"),
        ),
        // Out of the field's type (the test below checks that the field is named).
        ("synthesize", "\"count\": 1e300", None),
        ("synthesize", "\"count\": -1", None),
        (
            "synthesize",
            "\"count\": 1, \"seed\": 18446744073709551616",
            None,
        ),
        ("synthesize", "\"count\": 1, \"seed\": -1", None),
        ("synthesize", "\"count\": 1, \"contacts\": 1e300", None),
        ("synthesize", "\"count\": 1, \"steps\": -5", None),
    ];
    for (kind, fields, named) in cases {
        let body = job_text(kind, fields);
        let p = server
            .post("/v1/jobs", "application/json", body.as_bytes())
            .problem(422);
        if let Some(named) = named {
            assert!(
                detail(&p).contains(named) || p["limit"] == named,
                "{body}: {p}"
            );
        }
    }
    // /v1/quality: friction and cone edges.
    for (fields, named) in [
        (json!({"mu": -1}), "friction"),
        (json!({"edges": 1_000_000_000_000u64}), "edges"),
        (json!({"edges": u64::MAX}), "edges"),
        (json!({"edges": 2}), "edges"),
        (
            json!({"characteristic_length": -1.0}),
            "characteristic length",
        ),
        (
            json!({"characteristic_length": 1e300}),
            "characteristic length 1e300 m must be within",
        ),
    ] {
        let mut request = fields.clone();
        request["contacts"] = four_contacts();
        let p = server.post_json("/v1/quality", &request).problem(422);
        assert!(detail(&p).contains(named), "{fields}: {p}");
    }
    let p = server
        .post(
            "/v1/quality",
            "application/json",
            format!("{{\"contacts\": {}, \"edges\": 1e300}}", four_contacts()).as_bytes(),
        )
        .problem(422);
    assert!(detail(&p).contains("expected usize"), "{p}");
    server.assert_alive_and_fast("absurd numbers");
    // Only the witness was queued.
    assert_eq!(server.get("/v1/jobs").json().as_array().unwrap().len(), 1);
    assert_witness_completes(&server, &witness);
}

/// An object of 10³⁰⁰ kg or 10⁻³⁰⁰ kg, friction, density or gravity of 10³⁰⁰: within no
/// physical reading, so refused at submission naming the parameter (as negative values
/// are), not simulated into a "held" result.
#[test]
fn astronomical_mass_and_friction_are_refused_naming_the_parameter() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    for (fields, named) in [
        ("\"count\": 1, \"mass\": 1e300", "object_mass_kg"),
        ("\"count\": 1, \"mass\": 1e-300", "object_mass_kg"),
        ("\"count\": 1, \"mu\": 1e300", "friction"),
        (
            "\"count\": 1, \"protocol_params\": {\"object_density_kg_m3\": 1e300}",
            "object_density_kg_m3",
        ),
        (
            "\"count\": 1, \"protocol_params\": {\"gravity_m_s2\": 1e300}",
            "gravity_m_s2",
        ),
    ] {
        let body = job_text("synthesize_and_validate", fields);
        let r = server.post("/v1/jobs", "application/json", body.as_bytes());
        let p = r.problem(422);
        assert!(detail(&p).contains(named), "{body}: {p}");
    }
    let request = json!({"contacts": four_contacts(), "mu": 1e300});
    let p = server.post_json("/v1/quality", &request).problem(422);
    assert!(detail(&p).contains("friction"), "{p}");
    assert!(!detail(&p).contains("Qhull"), "{p}");
}

/// A value of the wrong type or range for its field (a count of 10³⁰⁰, a negative seed) is
/// a 422 that names the field, as every other refusal does.
#[test]
fn out_of_type_numbers_are_refused_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    for (fields, named) in [
        ("\"count\": 1e300", "count"),
        ("\"count\": -1", "count"),
        ("\"count\": 1, \"seed\": 18446744073709551616", "seed"),
        ("\"count\": 1, \"seed\": -1", "seed"),
        ("\"count\": 1, \"contacts\": 1e300", "contacts"),
        ("\"count\": 1, \"steps\": -5", "steps"),
    ] {
        let body = job_text("synthesize", fields);
        let p = server
            .post("/v1/jobs", "application/json", body.as_bytes())
            .problem(422);
        assert!(detail(&p).contains(named), "{body}: {p}");
    }
    let body = format!("{{\"contacts\": {}, \"edges\": 1e300}}", four_contacts());
    let p = server
        .post("/v1/quality", "application/json", body.as_bytes())
        .problem(422);
    assert!(detail(&p).contains("edges"), "{p}");
}

/// A multipart body of `(part name, file name bytes, content)` parts: file names may be any
/// bytes, as a client can send them.
fn raw_multipart(parts: &[(&str, &[u8], &[u8])]) -> (String, Vec<u8>) {
    let boundary = "holdfast-raw-boundary-31c9";
    let mut body = Vec::new();
    for (name, file, bytes) in parts {
        body.extend_from_slice(
            format!("--{boundary}\r\nContent-Disposition: form-data; name=\"{name}\"; filename=\"")
                .as_bytes(),
        );
        body.extend_from_slice(file);
        body.extend_from_slice(b"\"\r\nContent-Type: application/octet-stream\r\n\r\n");
        body.extend_from_slice(bytes);
        body.extend_from_slice(b"\r\n");
    }
    body.extend_from_slice(format!("--{boundary}--\r\n").as_bytes());
    (format!("multipart/form-data; boundary={boundary}"), body)
}

/// Names that are not UTF-8. A name is a label, never a path of ours (uploads are stored by
/// id), so an upload named by invalid bytes is accepted with each invalid sequence shown as
/// U+FFFD, the same in every later answer; a description whose own text is not UTF-8, or a
/// mesh part that cannot be named, is a 4xx problem.
#[test]
fn names_that_are_not_utf8_are_replaced_or_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = Server::start(dir.path(), &[]);
    let witness = server.submit(&witness_job());
    let stl = fixture_bytes("objects/box.stl");
    let urdf = fixture_bytes("hands/parallel_jaw.urdf");

    // `?name=` percent-encoding invalid UTF-8.
    let r = server.post("/v1/objects?name=%FF%FE.stl", "model/stl", &stl);
    assert_eq!(r.status, 201, "{}", r.body);
    let object = r.json();
    assert_eq!(object["name"], "\u{FFFD}\u{FFFD}.stl", "{object}");
    let id = object["id"].as_str().unwrap();
    assert_eq!(
        server.get(&format!("/v1/objects/{id}")).json()["name"],
        object["name"]
    );
    // Stored under its id, whatever its name.
    let stored = dir.path().join(format!("objects/{id}.stl"));
    assert_eq!(std::fs::read(&stored).unwrap(), stl);
    let r = server.post("/v1/hands?name=%FF%FE.urdf", "application/xml", &urdf);
    assert_eq!(r.status, 201, "{}", r.body);
    server.assert_alive_and_fast("a query name of invalid UTF-8");

    // A multipart part whose file name is not UTF-8: the name is dropped, so without a
    // format the mesh cannot be told (415); with one, it is stored under the part's name.
    let (media, body) = raw_multipart(&[("mesh", b"\xff\xfe.stl", &stl)]);
    let p = server.post("/v1/objects", &media, &body).problem(415);
    assert!(detail(&p).contains("mesh format"), "{p}");
    let r = server.post("/v1/objects?format=stl", &media, &body);
    assert_eq!(r.status, 201, "{}", r.body);
    assert_eq!(r.json()["name"], "mesh");
    // A hand's mesh part must be named by the path the description uses.
    let (media, body) = raw_multipart(&[
        ("description", b"h.urdf", &urdf),
        ("meshes", b"meshes/\xff.stl", &stl),
    ]);
    let p = server.post("/v1/hands", &media, &body).problem(422);
    assert!(detail(&p).contains("file name"), "{p}");
    server.assert_alive_and_fast("multipart file names of invalid UTF-8");

    // A description with invalid UTF-8 in a body name, and one whose character reference
    // names no character.
    let mut hand = mjcf_hand("", "").into_bytes();
    let at = hand.windows(6).position(|w| w == b"\"palm\"").unwrap() + 3;
    hand.splice(at..at, *b"\xff\xfe");
    let p = server
        .post("/v1/hands?name=h.xml", "application/xml", &hand)
        .problem(422);
    assert_eq!(p["kind"], "parse", "{p}");
    assert!(detail(&p).contains("not UTF-8"), "{p}");
    let hand = mjcf_hand("", "").replace("\"palm\"", "\"pa&#0;lm\"");
    let p = server
        .post("/v1/hands?name=h.xml", "application/xml", hand.as_bytes())
        .problem(422);
    assert_eq!(p["kind"], "parse", "{p}");
    server.assert_alive_and_fast("descriptions with names of invalid UTF-8");
    // Nothing refused was kept: one object and one hand of the query names, one object of
    // the multipart format.
    assert_eq!(
        server.get("/v1/objects").json().as_array().unwrap().len(),
        12
    );
    assert_eq!(server.get("/v1/hands").json().as_array().unwrap().len(), 6);
    assert_witness_completes(&server, &witness);
}

/// A hand's description is stored under the file name the client gives (its includes are
/// relative to it), so a name the filesystem cannot hold (a NUL byte, 300 bytes, `.`) must
/// be refused as the client's mistake, naming it, not fail as a storage error.
#[test]
fn hand_file_names_the_filesystem_refuses_are_4xx() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = Server::start(dir.path(), &[]);
    let urdf = fixture_bytes("hands/parallel_jaw.urdf");
    let long = format!("{}.urdf", "a".repeat(300));
    for name in ["a%00b.urdf", long.as_str(), "."] {
        let r = server.post(&format!("/v1/hands?name={name}"), "application/xml", &urdf);
        let p = r.problem(422);
        assert!(detail(&p).contains("file name"), "{name}: {p}");
        server.assert_alive_and_fast("a hand file name the filesystem refuses");
    }
}

/// POSTs `body` (declared `content_length` bytes, more than it may send) on a raw connection
/// from a writer thread, reading the answer meanwhile: a server that refuses early stops
/// reading, which would make a client that only writes first fail.
fn raw_post(server: &Server, path: &str, media: &str, content_length: usize) -> (u16, String) {
    use std::io::Write;
    let mut stream = std::net::TcpStream::connect(server.authority()).unwrap();
    stream
        .set_read_timeout(Some(std::time::Duration::from_secs(120)))
        .unwrap();
    write!(
        stream,
        "POST {path} HTTP/1.1\r\nHost: localhost\r\nContent-Type: {media}\r\nContent-Length: \
         {content_length}\r\n\r\n"
    )
    .unwrap();
    let mut writer = stream.try_clone().unwrap();
    let sending = std::thread::spawn(move || {
        let chunk = vec![b' '; 1 << 20];
        let mut sent = 0;
        while sent < content_length {
            let n = chunk.len().min(content_length - sent);
            if writer.write_all(&chunk[..n]).is_err() {
                break;
            }
            sent += n;
        }
    });
    let head = service_common::read_head(&mut stream);
    let status = head.status;
    let body = service_common::read_body(&mut stream, head);
    drop(stream);
    sending.join().unwrap();
    (status, body)
}

/// JSON bodies as large as any body (64 MiB instead of the default 16 MiB), so that the
/// parsing of 60 MB of JSON itself is attacked, not only the cap in front of it.
const JSON_AS_LARGE_AS_BODIES: [&str; 2] = ["--max-json-bytes", "67108864"];

/// With the default JSON cap a 60 MB job is a 413 naming `max_json_bytes`, answered after
/// at most the cap was read.
#[test]
fn a_sixty_megabyte_job_is_refused_by_the_json_cap() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = Server::start(dir.path(), &[]);
    let baseline = server.peak_rss_mib().unwrap_or(0);
    for path in ["/v1/jobs", "/v1/quality"] {
        let (status, body) = raw_post(&server, path, "application/json", 60_000_000);
        assert_eq!(status, 413, "{path}: {body}");
        let p: serde_json::Value = serde_json::from_str(&body).unwrap();
        assert_eq!(p["limit"], "max_json_bytes", "{p}");
        assert_eq!(p["limit_value"], 16 << 20, "{p}");
        server.assert_alive_and_fast(&format!("a 60 MB JSON body to {path}"));
    }
    assert_peak_memory_under(&server, baseline + 256, "60 MB JSON bodies");
}

/// A 60 MB job (under the 64 MiB body limit, with JSON allowed as large): 60 000 grasps to
/// validate, refused by the grasps-per-job limit at once without the server holding much
/// more than the body; and a body over the limit is a 413 naming it.
#[test]
fn a_sixty_megabyte_job_is_refused_by_its_limit() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = Server::start(dir.path(), &JSON_AS_LARGE_AS_BODIES);
    let witness = server.submit(&witness_job());
    let baseline = server.peak_rss_mib().unwrap_or(0);
    let grasp = json!({"hand": "three_finger", "object": "sphere",
        "root_pose": {"position": [0.0, 0.0, 0.1], "quat_wxyz": [1.0, 0.0, 0.0, 0.0]},
        "joints": {"note": "x".repeat(900)}});
    let grasps = vec![grasp; 60_000];
    let body = json!({"kind": "validate", "hand": "three_finger", "object": "sphere",
        "grasps": grasps})
    .to_string();
    drop(grasps);
    assert!(
        body.len() > 60_000_000 && body.len() < 64 << 20,
        "{}",
        body.len()
    );
    let p = server
        .post("/v1/jobs", "application/json", body.as_bytes())
        .problem(422);
    assert_eq!(p["limit"], "max_grasps_per_job", "{p}");
    assert!(detail(&p).contains("60000 grasps"), "{p}");
    drop(body);
    assert_peak_memory_under(&server, baseline + 512, "a 60 MB job");
    server.assert_alive_and_fast("a 60 MB job");
    // Over the body limit, on every body route.
    for (path, media) in [
        ("/v1/jobs", "application/json"),
        ("/v1/quality", "application/json"),
        ("/v1/objects?name=big.stl", "model/stl"),
        ("/v1/hands?name=big.urdf", "application/xml"),
    ] {
        let (status, body) = raw_post(&server, path, media, 70 << 20);
        assert_eq!(status, 413, "{path}: {body}");
        let p: serde_json::Value = serde_json::from_str(&body).unwrap();
        assert_eq!(p["limit"], "max_body_bytes", "{p}");
        assert_eq!(p["limit_value"], 64 << 20, "{p}");
        server.assert_alive_and_fast(&format!("a 70 MB body to {path}"));
    }
    assert_peak_memory_under(&server, baseline + 512, "70 MB bodies");
    assert_witness_completes(&server, &witness);
}

/// 60 MB of small JSON values where the request takes a short list or a few parameters:
/// 15 million contact links, 20 million empty objects in `protocol_params`. Refused without
/// the server taking gigabytes for them.
#[test]
fn sixty_megabytes_of_small_json_values_are_refused_without_exhausting_memory() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = Server::start(dir.path(), &JSON_AS_LARGE_AS_BODIES);
    let baseline = server.peak_rss_mib().unwrap_or(0);
    let links = job_text(
        "synthesize",
        &format!(
            "\"count\": 1, \"contact_links\": [{}]",
            vec!["\"a\""; 15_000_000].join(",")
        ),
    );
    let params = job_text(
        "synthesize_and_validate",
        &format!(
            "\"count\": 1, \"protocol_params\": {{\"x\": [{}]}}",
            vec!["{}"; 20_000_000].join(",")
        ),
    );
    for body in [links, params] {
        assert!(body.len() > 60_000_000, "{}", body.len());
        server
            .post("/v1/jobs", "application/json", body.as_bytes())
            .problem(422);
        assert_peak_memory_under(&server, baseline + 512, "60 MB of small values");
        server.assert_alive_and_fast("60 MB of small values");
    }
}

/// A refusal names the offending value, but not all 60 MB of it: the problem stays small.
#[test]
fn problems_do_not_echo_megabytes_of_the_request() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &JSON_AS_LARGE_AS_BODIES);
    let huge = "h".repeat(60_000_000);
    for job in [
        json!({"kind": "synthesize", "hand": huge, "object": "sphere", "count": 1}),
        json!({"kind": "synthesize", "hand": "three_finger", "object": "sphere", "count": 1,
            "contact_links": [huge]}),
    ] {
        let r = server.post_json("/v1/jobs", &job);
        r.problem(422);
        assert!(r.body.len() < 64 << 10, "a {} byte problem", r.body.len());
    }
}

/// Parsing a large JSON body is CPU work; done on the async runtime it stalls every other
/// request. With two such bodies in flight (as many as the test machine has cores),
/// `/healthz` still answers within 100 ms.
#[test]
fn large_json_bodies_are_parsed_off_the_async_runtime() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &JSON_AS_LARGE_AS_BODIES);
    let body = std::sync::Arc::new(job_text(
        "synthesize",
        &format!(
            "\"count\": 1, \"contact_links\": [{}]",
            vec!["\"a\""; 15_000_000].join(",")
        ),
    ));
    let url = server.url("/v1/jobs");
    let senders: Vec<_> = (0..2)
        .map(|_| {
            let (body, url) = (std::sync::Arc::clone(&body), url.clone());
            std::thread::spawn(move || {
                let r = service_common::agent()
                    .post(&url)
                    .header("content-type", "application/json")
                    .send(body.as_bytes());
                r.map(|r| r.status().as_u16()).unwrap_or(0)
            })
        })
        .collect();
    // Until both are answered, measure (the bodies take a moment to send).
    std::thread::sleep(std::time::Duration::from_millis(500));
    // Three requests at once, each on its own connection: a stalled runtime delays all of
    // them, a noisy machine rarely all three.
    let health = server.url("/healthz");
    let best_of_3_at_once = || {
        let rounds: Vec<_> = (0..3)
            .map(|_| {
                let health = health.clone();
                std::thread::spawn(move || {
                    let fresh: ureq::Agent = ureq::Agent::config_builder()
                        .timeout_global(Some(std::time::Duration::from_secs(60)))
                        .build()
                        .into();
                    let started = std::time::Instant::now();
                    let answered = fresh.get(&health).call();
                    assert!(answered.is_ok(), "{answered:?}");
                    started.elapsed()
                })
            })
            .collect();
        rounds.into_iter().map(|r| r.join().unwrap()).min().unwrap()
    };
    let mut worst_best = std::time::Duration::ZERO;
    while senders.iter().any(|s| !s.is_finished()) {
        worst_best = worst_best.max(best_of_3_at_once());
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    for sender in senders {
        assert_eq!(sender.join().unwrap(), 422);
    }
    assert!(
        worst_best < std::time::Duration::from_millis(100),
        "/healthz took {worst_best:?} (best of 3) while two large bodies were parsed"
    );
}

/// `pickle` as the body of an object-array `.npy` of shape `()` (what `np.save` of a dict
/// writes), base64 as a validate job's `grasp_files` take it.
fn npy_base64(pickle: &[u8]) -> String {
    use base64::Engine as _;
    let header = "{'descr': '|O', 'fortran_order': False, 'shape': (), }";
    let padded = format!("{header:<117}\n");
    let mut file = b"\x93NUMPY\x01\x00".to_vec();
    file.extend((padded.len() as u16).to_le_bytes());
    file.extend(padded.as_bytes());
    file.extend(pickle);
    base64::engine::general_purpose::STANDARD.encode(file)
}

/// Hostile dataset files in a validate job: a pickle that would run `os.system`, a memo
/// bomb doubling to gigabytes, tuples nested a million deep, ten million values, and
/// 70 000 empty files. Each is a 4xx that says why; the server stays small and serving.
#[test]
fn hostile_grasp_files_are_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = Server::start(dir.path(), &JSON_AS_LARGE_AS_BODIES);
    let witness = server.submit(&witness_job());
    let baseline = server.peak_rss_mib().unwrap_or(0);
    let job = |files: serde_json::Value| {
        json!({"kind": "validate", "hand": "three_finger", "object": "sphere",
            "grasps_format": "bodex", "grasp_files": files})
    };
    let os_system = b"\x80\x02cos\nsystem\nq\x00X\x02\x00\x00\x00lsq\x01\x85q\x02Rq\x03.".to_vec();
    let mut memo_bomb = b"\x80\x02]q\x00(".to_vec();
    memo_bomb.extend(std::iter::repeat_n(b"K\x01".as_slice(), 1000).flatten());
    memo_bomb.extend(b"e");
    for _ in 0..24 {
        memo_bomb.extend(b"q\x00](h\x00h\x00e");
    }
    memo_bomb.extend(b"0.");
    let mut deep = b"\x80\x02)".to_vec();
    deep.extend(std::iter::repeat_n(b'\x85', 1_000_000));
    deep.extend(b".");
    let mut many = b"\x80\x02](".to_vec();
    many.extend(std::iter::repeat_n(b"K\x01".as_slice(), 10_000_000).flatten());
    many.extend(b"e.");
    for (what, pickle, needle) in [
        ("os.system", os_system, "os.system"),
        ("a memo bomb", memo_bomb, "expands"),
        ("tuples a million deep", deep, "nested deeper"),
        ("ten million values", many, "values"),
    ] {
        let p = server
            .post_json("/v1/jobs", &job(json!([npy_base64(&pickle)])))
            .problem(422);
        assert_eq!(p["file"], "grasp_files[0]", "{what}: {p}");
        assert!(detail(&p).contains(needle), "{what}: {p}");
        server.assert_alive_and_fast(what);
    }
    let empties = vec![""; 70_000];
    let p = server
        .post_json("/v1/jobs", &job(json!(empties)))
        .problem(422);
    assert!(detail(&p).contains("more than 65536 grasp files"), "{p}");
    server.assert_alive_and_fast("70 000 empty files");
    assert_peak_memory_under(&server, baseline + 512, "hostile grasp files");
    assert_witness_completes(&server, &witness);
}
