//! Nothing accepted is lost: a job running when the server is killed (a crash) or stopped
//! (SIGTERM) is completed after the next start on the same data dir, and queued jobs too.

mod service_common;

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
    // Other work goes on.
    let next = server.submit(&small_job(2));
    server.wait_for(&next, &["succeeded"], Duration::from_secs(60));
}
