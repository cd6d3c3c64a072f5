//! Nothing accepted is lost: a job running when the server is killed (a crash) or stopped
//! (SIGTERM) is completed after the next start on the same data dir, and queued jobs too.

mod service_common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::json;
use service_common::Server;

/// A job long enough (a few seconds) to be caught running.
fn running_job(seed: u64) -> serde_json::Value {
    json!({"kind": "synthesize", "hand": "parallel_jaw", "object": "sphere", "count": 4, "steps": 1500, "seed": seed})
}

fn small_job(seed: u64) -> serde_json::Value {
    json!({"kind": "synthesize", "hand": "parallel_jaw", "object": "box", "count": 2, "steps": 100, "seed": seed})
}

#[test]
fn a_job_running_at_a_crash_is_rerun_after_the_restart() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let id = server.submit(&running_job(1));
    let queued = server.submit(&small_job(1));
    server.wait_for(&id, &["running"], Duration::from_secs(30));
    server.kill();

    let server = Server::start(dir.path(), &[]);
    let job = server.get(&format!("/v1/jobs/{id}")).json();
    assert!(
        matches!(
            job["status"].as_str(),
            Some("interrupted") | Some("running")
        ),
        "{job}"
    );
    let done = server.wait_for(&id, &["succeeded"], Duration::from_secs(180));
    assert_eq!(
        (done["attempts"].as_u64(), done["interruptions"].as_u64()),
        (Some(2), Some(1)),
        "{done}"
    );
    let result = server.get(&format!("/v1/jobs/{id}/result")).json();
    assert_eq!(result["grasps"].as_array().unwrap().len(), 4);
    let queued = server.wait_for(&queued, &["succeeded"], Duration::from_secs(60));
    assert_eq!(queued["attempts"], 1);
}

#[test]
fn sigterm_interrupts_the_running_job_and_the_next_start_completes_it() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &["--log-format", "json"]);
    let id = server.submit(&running_job(2));
    let after = server.submit(&small_job(3));
    server.wait_for(&id, &["running"], Duration::from_secs(30));
    let status = server.terminate();
    assert!(status.success(), "exit {status:?}");

    let server = Server::start(dir.path(), &[]);
    let job = server.get(&format!("/v1/jobs/{id}")).json();
    assert!(
        matches!(
            job["status"].as_str(),
            Some("interrupted") | Some("running") | Some("succeeded")
        ),
        "{job}"
    );
    let done = server.wait_for(&id, &["succeeded"], Duration::from_secs(180));
    assert_eq!(done["interruptions"], 1, "{done}");
    assert_eq!(done["attempts"], 2, "{done}");
    assert_eq!(
        server.get(&format!("/v1/jobs/{id}/result")).json()["grasps"]
            .as_array()
            .unwrap()
            .len(),
        4
    );
    server.wait_for(&after, &["succeeded"], Duration::from_secs(60));
}

/// A job that takes the server down on every run (here: killed twice while it runs) is run
/// again after the first crash and stored `failed`, naming why, after the second: it cannot
/// keep the service down.
#[test]
fn a_job_running_at_two_crashes_is_failed_instead_of_run_a_third_time() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let id = server.submit(&running_job(2));
    server.wait_for(&id, &["running"], Duration::from_secs(30));
    server.kill();
    let server = Server::start(dir.path(), &[]);
    server.wait_for(&id, &["running"], Duration::from_secs(30));
    server.kill();
    let server = Server::start(dir.path(), &[]);
    let job = server.get(&format!("/v1/jobs/{id}")).json();
    assert_eq!(job["status"], "failed", "{job}");
    assert_eq!(
        (job["attempts"].as_u64(), job["interruptions"].as_u64()),
        (Some(2), Some(2)),
        "{job}"
    );
    assert!(
        job["error"].to_string().contains("not run a third time"),
        "{job}"
    );
    assert_eq!(job["error"]["kind"], "crashed", "{job}");
    // Other work goes on.
    let next = server.submit(&small_job(2));
    server.wait_for(&next, &["succeeded"], Duration::from_secs(60));
    // And later starts leave the failed job alone: never a third run.
    assert!(server.terminate().success());
    let server = Server::start(dir.path(), &[]);
    std::thread::sleep(Duration::from_millis(500));
    let again = server.get(&format!("/v1/jobs/{id}")).json();
    assert_eq!(
        (again["status"].as_str(), again["attempts"].as_u64()),
        (Some("failed"), Some(2)),
        "{again}"
    );
}

/// A job of some five seconds: still running when the uploads around it are cut off.
fn crash_job() -> serde_json::Value {
    json!({"kind": "synthesize", "hand": "parallel_jaw", "object": "sphere", "count": 4, "steps": 3000, "seed": 9})
}

/// An upload the server answered 201: its kind (`objects` or `hands`), id, report and the
/// files it must have stored.
#[derive(Debug)]
struct Stored {
    kind: &'static str,
    id: String,
    report: serde_json::Value,
    files: Files,
}

/// The files an upload stores: path relative to its entry (an object's own file is named by
/// its extension), bytes.
type Files = Vec<(String, Vec<u8>)>;

/// What one uploading thread sends: the upload `n` of thread `t` (every body unique), as
/// `(kind, path, content type, body, files it stores)`.
fn upload(t: usize, n: usize) -> (&'static str, String, String, Vec<u8>, Files) {
    let tag = format!("{t}-{n}");
    match t % 3 {
        // An OBJ mesh, its first line unique.
        0 => {
            let mut obj = format!("# upload {tag}\n").into_bytes();
            obj.extend_from_slice(&service_common::fixture_bytes("objects/sphere.obj"));
            let file = ("obj".to_string(), obj.clone());
            (
                "objects",
                format!("/v1/objects?name=u{tag}.obj"),
                "model/obj".into(),
                obj,
                vec![file],
            )
        }
        // A URDF hand, a comment after its root unique.
        1 => {
            let mut urdf = service_common::fixture_bytes("hands/parallel_jaw.urdf");
            urdf.extend_from_slice(format!("\n<!-- upload {tag} -->\n").as_bytes());
            let name = format!("u{tag}.urdf");
            let file = (name.clone(), urdf.clone());
            (
                "hands",
                format!("/v1/hands?name={name}"),
                "application/xml".into(),
                urdf,
                vec![file],
            )
        }
        // A multipart MJCF hand with a mesh file, the binary STL's header unique.
        _ => {
            let hand = format!(
                "<mujoco model=\"h{tag}\"><asset><mesh name=\"m\" file=\"meshes/block.stl\"/>\
                 </asset><worldbody><body name=\"palm\"><geom type=\"mesh\" mesh=\"m\"/><body \
                 name=\"f\"><joint name=\"j\" type=\"hinge\" range=\"0 1\"/><geom \
                 type=\"capsule\" size=\"0.005 0.02\"/></body></body></worldbody></mujoco>"
            )
            .into_bytes();
            let mut stl = service_common::fixture_bytes("objects/box.stl");
            let header = format!("upload {tag}");
            stl[..80].fill(b' ');
            stl[..header.len()].copy_from_slice(header.as_bytes());
            let boundary = "crash-test-boundary";
            let mut body = Vec::new();
            for (part, file, bytes) in [
                ("description", "hand.xml", &hand),
                ("meshes", "meshes/block.stl", &stl),
            ] {
                body.extend_from_slice(
                    format!(
                        "--{boundary}\r\nContent-Disposition: form-data; name=\"{part}\"; \
                         filename=\"{file}\"\r\n\r\n"
                    )
                    .as_bytes(),
                );
                body.extend_from_slice(bytes);
                body.extend_from_slice(b"\r\n");
            }
            body.extend_from_slice(format!("--{boundary}--\r\n").as_bytes());
            (
                "hands",
                "/v1/hands".into(),
                format!("multipart/form-data; boundary={boundary}"),
                body,
                vec![("hand.xml".into(), hand), ("meshes/block.stl".into(), stl)],
            )
        }
    }
}

/// The files under the upload entry `entry` (an object's file, a hand's directory), by path
/// relative to it (an object's own file is named by its extension alone).
fn entry_files(entry: &Path) -> Files {
    if entry.is_file() {
        let ext = entry.extension().unwrap().to_string_lossy().to_string();
        return vec![(ext, std::fs::read(entry).unwrap())];
    }
    let mut files = Vec::new();
    let mut pending = vec![entry.to_path_buf()];
    while let Some(dir) = pending.pop() {
        for e in std::fs::read_dir(&dir).unwrap().flatten() {
            let path = e.path();
            if path.is_dir() {
                pending.push(path);
            } else {
                let rel = path
                    .strip_prefix(entry)
                    .unwrap()
                    .to_string_lossy()
                    .to_string();
                files.push((rel, std::fs::read(&path).unwrap()));
            }
        }
    }
    files.sort();
    files
}

/// The entries of `objects/` and `hands/` in the data dir.
fn upload_entries(data: &Path) -> BTreeSet<PathBuf> {
    ["objects", "hands"]
        .iter()
        .flat_map(|kind| {
            std::fs::read_dir(data.join(kind))
                .into_iter()
                .flatten()
                .flatten()
        })
        .map(|e| e.path())
        .collect()
}

/// `kill -9` while four clients upload objects and hands (raw and multipart) and jobs are
/// submitted, with a job running: after the restart every upload answered 201 is listed with
/// its report and the very bytes sent, nothing listed is partial, what no row names is swept,
/// every job answered 202 is there and completes, and the running one ran exactly twice.
#[test]
fn a_kill_during_uploads_and_a_running_job_loses_nothing_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let running = server.submit(&crash_job());
    server.wait_for(&running, &["running"], Duration::from_secs(30));

    let base = server.base.clone();
    let stored = Arc::new(Mutex::new(Vec::<Stored>::new()));
    // Every body sent, answered or not, by kind: an unanswered one may be stored too.
    let sent = Arc::new(Mutex::new(Vec::<(&'static str, Files)>::new()));
    let uploaders: Vec<_> = (0..4)
        .map(|t| {
            let (base, stored, sent) = (base.clone(), Arc::clone(&stored), Arc::clone(&sent));
            std::thread::spawn(move || {
                let agent = service_common::agent();
                for n in 0.. {
                    let (kind, path, media, body, files) = upload(t, n);
                    sent.lock().unwrap().push((kind, files.clone()));
                    let answer = agent
                        .post(&format!("{base}{path}"))
                        .header("content-type", &media)
                        .send(&body[..]);
                    let Ok(mut response) = answer else { return };
                    let Ok(text) = response.body_mut().read_to_string() else {
                        return;
                    };
                    if response.status().as_u16() == 201 {
                        let asset: serde_json::Value = serde_json::from_str(&text).unwrap();
                        stored.lock().unwrap().push(Stored {
                            kind,
                            id: asset["id"].as_str().unwrap().to_string(),
                            report: asset["report"].clone(),
                            files,
                        });
                    } else {
                        panic!("upload {t}-{n}: {text}");
                    }
                }
            })
        })
        .collect();
    let accepted_jobs = Arc::new(Mutex::new(Vec::<String>::new()));
    let submitter = {
        let (base, accepted_jobs) = (base.clone(), Arc::clone(&accepted_jobs));
        std::thread::spawn(move || {
            let agent = service_common::agent();
            for seed in 100..110 {
                let answer = agent
                    .post(&format!("{base}/v1/jobs"))
                    .header("content-type", "application/json")
                    .send(small_job(seed).to_string());
                let Ok(mut response) = answer else { return };
                let Ok(text) = response.body_mut().read_to_string() else {
                    return;
                };
                assert_eq!(response.status().as_u16(), 202, "{text}");
                let status: serde_json::Value = serde_json::from_str(&text).unwrap();
                accepted_jobs
                    .lock()
                    .unwrap()
                    .push(status["id"].as_str().unwrap().to_string());
                std::thread::sleep(Duration::from_millis(50));
            }
        })
    };
    // Cut them off once a dozen uploads are in.
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while stored.lock().unwrap().len() < 12 {
        assert!(std::time::Instant::now() < deadline, "uploads too slow");
        std::thread::sleep(Duration::from_millis(10));
    }
    let at_kill = server.get(&format!("/v1/jobs/{running}")).json();
    assert_eq!(at_kill["status"], "running", "{at_kill}");
    server.kill();
    for uploader in uploaders {
        uploader.join().unwrap();
    }
    submitter.join().unwrap();
    let stored = std::mem::take(&mut *stored.lock().unwrap());
    let sent = std::mem::take(&mut *sent.lock().unwrap());
    let accepted_jobs = std::mem::take(&mut *accepted_jobs.lock().unwrap());

    // What a crash mid-upload leaves, beside whatever this one did.
    let data = dir.path();
    std::fs::create_dir_all(data.join("hands/0123abcd")).unwrap();
    std::fs::write(data.join("objects/0123abcd.obj"), b"v 0 0 0\n").unwrap();
    std::fs::write(data.join("objects/.u.obj.partial-1"), b"v 0 0").unwrap();
    std::fs::write(data.join("hands/0123abcd/hand.urdf"), b"<robot").unwrap();
    let before = upload_entries(data);

    let server = Server::start(data, &[]);
    // Every 201'd upload is listed, with its report and its bytes.
    let listed = |kind: &str| -> BTreeSet<String> {
        server
            .get(&format!("/v1/{kind}"))
            .json()
            .as_array()
            .unwrap()
            .iter()
            .filter(|a| a["builtin"] == false)
            .map(|a| a["id"].as_str().unwrap().to_string())
            .collect()
    };
    let (objects, hands) = (listed("objects"), listed("hands"));
    for upload in &stored {
        let ids = if upload.kind == "objects" {
            &objects
        } else {
            &hands
        };
        assert!(
            ids.contains(&upload.id),
            "{} {} lost",
            upload.kind,
            upload.id
        );
        let asset = server
            .get(&format!("/v1/{}/{}", upload.kind, upload.id))
            .json();
        assert_eq!(asset["report"], upload.report, "{}", upload.id);
        let entry = if upload.kind == "objects" {
            data.join(format!("objects/{}.obj", upload.id))
        } else {
            data.join(format!("hands/{}", upload.id))
        };
        let mut expected = upload.files.clone();
        expected.sort();
        assert!(
            entry_files(&entry) == expected,
            "{} {}: stored bytes differ",
            upload.kind,
            upload.id
        );
    }
    // Nothing listed is partial: each listed upload holds exactly the files of one body sent.
    let entries: BTreeSet<PathBuf> = objects
        .iter()
        .map(|id| data.join(format!("objects/{id}.obj")))
        .chain(hands.iter().map(|id| data.join(format!("hands/{id}"))))
        .collect();
    for entry in &entries {
        let mut files = entry_files(entry);
        files.sort();
        assert!(
            sent.iter().any(|(_, sent)| {
                let mut sent = sent.clone();
                sent.sort();
                sent == files
            }),
            "{} holds files no client sent whole",
            entry.display()
        );
    }
    // What no row names is gone, and only that.
    let after = upload_entries(data);
    assert_eq!(
        after, entries,
        "the upload directories hold exactly the listed uploads"
    );
    let swept: Vec<_> = before.difference(&after).collect();
    assert!(swept.len() >= 3, "{swept:?}");
    assert!(
        after
            .iter()
            .all(|p| !p.to_string_lossy().contains(".partial-"))
    );
    eprintln!(
        "{} uploads answered 201, {} listed, {} entries swept",
        stored.len(),
        entries.len(),
        swept.len()
    );

    // Every 202'd job is there and completes; the running one ran twice, the others once.
    let done = server.wait_for(&running, &["succeeded"], Duration::from_secs(300));
    assert_eq!(
        (done["attempts"].as_u64(), done["interruptions"].as_u64()),
        (Some(2), Some(1)),
        "{done}"
    );
    assert!(!accepted_jobs.is_empty());
    for id in &accepted_jobs {
        let job = server.wait_for(id, &["succeeded"], Duration::from_secs(300));
        assert_eq!(job["attempts"], 1, "{job}");
    }
}

/// A hand uploaded with `allow_unsupported` (its spatial tendon dropped with a warning; without
/// the option the upload is a 422 naming it) is read the same way after a restart: a job on it
/// loads it again from the store and succeeds.
#[test]
fn a_hand_loaded_with_allow_unsupported_is_read_the_same_way_after_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let jaw = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/hands/tendon_gripper.xml"),
    )
    .unwrap()
    .replace(
        "<tendon>",
        "<tendon><spatial name=\"cable\"><site site=\"tip\"/></spatial>",
    );
    let refused = server
        .post(
            "/v1/hands?name=cable.xml",
            "application/xml",
            jaw.as_bytes(),
        )
        .problem(422);
    assert!(
        refused["detail"].as_str().unwrap().contains("<spatial>"),
        "{refused}"
    );
    let r = server.post(
        "/v1/hands?name=cable.xml&allow_unsupported=true",
        "application/xml",
        jaw.as_bytes(),
    );
    assert_eq!(r.status, 201, "{}", r.body);
    let hand = r.json();
    let warnings = hand["report"]["warnings"].as_array().unwrap();
    assert!(
        warnings
            .iter()
            .any(|w| w.as_str().unwrap().contains("dropped (allow_unsupported)")),
        "{warnings:?}"
    );
    server.kill();

    let server = Server::start(dir.path(), &[]);
    let id = server.submit(
        &json!({"kind": "synthesize", "hand": hand["id"], "object": "sphere",
        "count": 1, "steps": 50, "seed": 1}),
    );
    server.wait_for(&id, &["succeeded"], Duration::from_secs(60));
}
