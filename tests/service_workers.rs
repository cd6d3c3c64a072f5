//! One `serve` that only coordinates (`--job-workers 0`) and `holdfast worker` processes
//! sharing a real PostgreSQL store (`HOLDFAST_TEST_POSTGRES`, as in service_postgres.rs):
//! a job split into chunks gives the bytes of the same job on SQLite in one process, also
//! when a worker is killed in the middle of a chunk, and for a `target: "held"` job's rounds;
//! a cancellation stops every worker's chunk of the job at its next heartbeat.

mod service_common;

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use service_common::{Server, fresh_database};

/// A `holdfast worker` process (two chunks at once, claimed as `<name>/0` and `<name>/1`)
/// and the lines of its log.
struct Worker {
    child: Child,
    name: String,
    log: mpsc::Receiver<String>,
}

impl Worker {
    /// Starts worker `name` on `store` with a lease of `lease_s` seconds; waits until it
    /// claims.
    fn start(store: &str, data_dir: &std::path::Path, name: &str, lease_s: f64) -> Worker {
        let mut child = Command::new(env!("CARGO_BIN_EXE_holdfast"))
            .args(["worker", "--store", store, "--name", name, "--data-dir"])
            .arg(data_dir)
            .args(["--lease-seconds", &lease_s.to_string()])
            .env("RUST_LOG", "info")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("holdfast worker starts");
        let stdout = BufReader::new(child.stdout.take().unwrap());
        let first = stdout
            .lines()
            .next()
            .and_then(Result::ok)
            .unwrap_or_default();
        assert!(first.contains("claiming chunks"), "worker said {first:?}");
        let (tx, log) = mpsc::channel();
        let stderr = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        Worker {
            child,
            name: name.to_string(),
            log,
        }
    }

    /// Its log lines so far.
    fn lines(&self) -> Vec<String> {
        self.log.try_iter().collect()
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The must-show job: 96 grasps of the three-finger hand on the sphere, synthesized and
/// validated (12 chunks of 8 chains).
fn job_of_96(steps: u64) -> Value {
    json!({"kind": "synthesize_and_validate", "hand": "three_finger", "object": "sphere",
           "count": 96, "seed": 11, "steps": steps})
}

/// The rows of `job`'s chunks: (index, status, lease owner, claims).
fn chunks(db: &mut postgres::Client, job: &str) -> Vec<(i64, String, Option<String>, i64)> {
    db.query(
        "SELECT idx, status, lease_owner, claims FROM chunks WHERE job = $1 ORDER BY idx",
        &[&job],
    )
    .unwrap()
    .iter()
    .map(|r| (r.get(0), r.get(1), r.get(2), r.get(3)))
    .collect()
}

/// Waits until `ready` holds of `job`'s chunks (panics after `timeout`).
fn wait_chunks(
    db: &mut postgres::Client,
    job: &str,
    timeout: Duration,
    ready: impl Fn(&[(i64, String, Option<String>, i64)]) -> bool,
) -> Vec<(i64, String, Option<String>, i64)> {
    let deadline = Instant::now() + timeout;
    loop {
        let rows = chunks(db, job);
        if ready(&rows) {
            return rows;
        }
        assert!(Instant::now() < deadline, "chunks stuck: {rows:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn three_workers_give_the_one_process_bytes_also_when_one_is_killed_mid_chunk() {
    let Some(url) = fresh_database() else {
        return;
    };
    let job = job_of_96(300);
    let sqlite_dir = tempfile::tempdir().unwrap();
    let alone = Server::start(sqlite_dir.path(), &[]);
    let id = alone.submit(&job);
    alone.wait_for(&id, &["succeeded"], Duration::from_secs(600));
    let expected = alone.get(&format!("/v1/jobs/{id}/result")).body;
    let held_job = json!({"kind": "synthesize_and_validate", "hand": "three_finger",
        "object": "sphere", "count": 20, "seed": 4, "steps": 300, "target": "held"});
    let held_id = alone.submit(&held_job);
    alone.wait_for(&held_id, &["succeeded"], Duration::from_secs(600));
    let held_expected = alone.get(&format!("/v1/jobs/{held_id}/result")).body;
    drop(alone);

    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &["--store", &url, "--job-workers", "0"]);
    let mut workers: Vec<Worker> = (1..=3)
        .map(|i| Worker::start(&url, dir.path(), &format!("w{i}"), 2.0))
        .collect();
    let id = server.submit(&job);
    let mut db = postgres::Client::connect(&url, postgres::NoTls).unwrap();
    // Kill w1 while it holds a chunk that is not done.
    let held_by = |r: &(i64, String, Option<String>, i64), worker: &str| {
        r.2.as_deref()
            .is_some_and(|owner| owner.starts_with(&format!("{worker}/")))
    };
    let rows = wait_chunks(&mut db, &id, Duration::from_secs(120), |rows| {
        rows.iter().any(|r| r.1 == "claimed" && held_by(r, "w1"))
    });
    let killed = rows
        .iter()
        .find(|r| r.1 == "claimed" && held_by(r, "w1"))
        .unwrap()
        .0;
    let w1 = workers.remove(0);
    assert_eq!(w1.name, "w1");
    drop(w1);
    let done = server.wait_for(&id, &["succeeded"], Duration::from_secs(600));
    assert_eq!(done["attempts"], 1, "{done}");
    assert_eq!(
        (&done["progress"]["done"], &done["progress"]["total"]),
        (&json!(96), &json!(96)),
        "{done}"
    );
    let result = server.get(&format!("/v1/jobs/{id}/result")).body;
    assert!(
        result == expected,
        "the chunked result differs from the one-process result ({} and {} bytes)",
        result.len(),
        expected.len()
    );
    let rows = chunks(&mut db, &id);
    assert_eq!(rows.len(), 12, "{rows:?}");
    assert!(rows.iter().all(|r| r.1 == "done"), "{rows:?}");
    let again = &rows[killed as usize];
    assert_eq!(
        again.3, 2,
        "the killed worker's chunk claimed twice: {rows:?}"
    );
    assert!(!held_by(again, "w1"), "{rows:?}");
    let stored: i64 = db
        .query_one(
            "SELECT COUNT(*) FROM chunks WHERE job = $1 AND idx = $2 AND result IS NOT NULL",
            &[&id, &killed],
        )
        .unwrap()
        .get(0);
    assert_eq!(stored, 1);
    let doc: Value = serde_json::from_str(&result).unwrap();
    assert_eq!(doc["synthesis"]["grasps"].as_array().unwrap().len(), 96);
    // A `target: "held"` job runs its rounds as chunks too, into the same bytes.
    let held_id = server.submit(&held_job);
    server.wait_for(&held_id, &["succeeded"], Duration::from_secs(600));
    let held = server.get(&format!("/v1/jobs/{held_id}/result")).body;
    assert!(held == held_expected, "the held job's result differs");
    let held_chunks = chunks(&mut db, &held_id);
    assert!(held_chunks.len() >= 3, "{held_chunks:?}");
    // The other workers did the rest: each stored chunks.
    for worker in &workers {
        assert!(
            rows.iter().any(|r| held_by(r, &worker.name)),
            "{} stored no chunk: {rows:?}",
            worker.name
        );
    }
}

#[test]
fn a_cancelled_job_stops_every_workers_chunk_at_the_next_heartbeat() {
    let Some(url) = fresh_database() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &["--store", &url, "--job-workers", "0"]);
    let workers: Vec<Worker> = (1..=3)
        .map(|i| Worker::start(&url, dir.path(), &format!("c{i}"), 2.0))
        .collect();
    // Long chunks (about ten seconds each): cancelled well inside them.
    let id = server.submit(&job_of_96(20_000));
    let mut db = postgres::Client::connect(&url, postgres::NoTls).unwrap();
    // Every worker holds a chunk of the job.
    wait_chunks(&mut db, &id, Duration::from_secs(120), |rows| {
        workers.iter().all(|w| {
            rows.iter().any(|r| {
                r.1 == "claimed"
                    && r.2
                        .as_deref()
                        .is_some_and(|o| o.starts_with(&format!("{}/", w.name)))
            })
        })
    });
    // Past the job's setup (built once per worker loop, a fraction of a second), in the chains.
    std::thread::sleep(Duration::from_millis(1500));
    let cancel = server.delete(&format!("/v1/jobs/{id}"));
    assert!(cancel.status < 300, "{}", cancel.body);
    let cancelled_at = Instant::now();
    let end = server.wait_for(&id, &["cancelled"], Duration::from_secs(10));
    assert_eq!(end["status"], "cancelled");
    // Each worker logs its chunk's end: stopped, within a heartbeat (0.5 s) and a step.
    for worker in &workers {
        let mut seen = Vec::new();
        loop {
            seen.extend(worker.lines());
            if seen
                .iter()
                .any(|l| l.contains("chunk ended") && l.contains("Stopped"))
            {
                break;
            }
            assert!(
                cancelled_at.elapsed() < Duration::from_secs(3),
                "{} did not stop its chunk within 3 s: {seen:?}",
                worker.name
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    let stopped_in = cancelled_at.elapsed();
    let rows = chunks(&mut db, &id);
    assert!(rows.iter().all(|r| r.1 == "cancelled"), "{rows:?}");
    eprintln!("every worker stopped within {stopped_in:?} of the cancellation");
}

/// A job past its deadline fails `deadline_exceeded` with the progress its chunks made, and
/// its chunks are cancelled, so the workers go on to the next job, which succeeds.
#[test]
fn a_deadline_stops_a_jobs_chunks_on_every_worker() {
    let Some(url) = fresh_database() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &["--store", &url, "--job-workers", "0"]);
    let _workers: Vec<Worker> = (1..=2)
        .map(|i| Worker::start(&url, dir.path(), &format!("d{i}"), 2.0))
        .collect();
    let mut job = job_of_96(20_000);
    job["deadline_s"] = json!(3.0);
    let id = server.submit(&job);
    let end = server.wait_for(&id, &["failed"], Duration::from_secs(60));
    assert_eq!(end["error"]["kind"], "deadline_exceeded", "{end}");
    let mut db = postgres::Client::connect(&url, postgres::NoTls).unwrap();
    let rows = chunks(&mut db, &id);
    assert!(
        rows.iter().all(|r| r.1 == "cancelled" || r.1 == "done"),
        "{rows:?}"
    );
    let next = server.submit(&json!({"kind": "synthesize", "hand": "three_finger",
        "object": "sphere", "count": 4, "seed": 1, "steps": 100}));
    server.wait_for(&next, &["succeeded"], Duration::from_secs(30));
}
