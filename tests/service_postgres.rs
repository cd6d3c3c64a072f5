//! `holdfast serve --store postgres://…` against a real PostgreSQL server (the one
//! `HOLDFAST_TEST_POSTGRES` names, e.g. `postgres://holdfast@127.0.0.1:55432/postgres`;
//! `.ci/run` starts a throwaway cluster from Debian's package and sets it; without it these
//! tests say so and pass): nothing accepted is lost across a crash, uploads included, and
//! the rows are the server's, not a file's.

mod service_common;

use std::time::Duration;

use serde_json::json;
use service_common::{Server, fixture_bytes, fresh_database};

/// A job long enough (a few seconds) to be caught running.
fn running_job(seed: u64) -> serde_json::Value {
    json!({"kind": "synthesize", "hand": "parallel_jaw", "object": "sphere", "count": 4, "steps": 1500, "seed": seed})
}

#[test]
fn a_postgres_store_keeps_jobs_and_uploads_across_a_crash() {
    let Some(url) = fresh_database() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let args = ["--store", url.as_str()];
    let server = Server::start(dir.path(), &args);
    let ready = server.get("/readyz").json();
    assert_eq!(ready["store"], "postgres", "{ready}");
    let upload = server.post(
        "/v1/objects?name=cube.stl",
        "model/stl",
        &fixture_bytes("objects/box.stl"),
    );
    assert_eq!(upload.status, 201, "{}", upload.body);
    let object = upload.json()["id"].as_str().unwrap().to_string();
    let id = server.submit(&running_job(7));
    let on_upload = server.submit(&json!({"kind": "synthesize", "hand": "parallel_jaw", "object": object, "count": 2, "steps": 100, "seed": 1}));
    server.wait_for(&id, &["running"], Duration::from_secs(30));
    server.kill();

    // The rows are on the server: a second process sees them before any restart.
    let mut client = postgres::Client::connect(&url, postgres::NoTls).unwrap();
    let status: String = client
        .query_one("SELECT status FROM jobs WHERE id = $1", &[&id])
        .unwrap()
        .get(0);
    assert_eq!(status, "running");
    let objects: i64 = client
        .query_one("SELECT COUNT(*) FROM objects WHERE id = $1", &[&object])
        .unwrap()
        .get(0);
    assert_eq!(objects, 1);

    let server = Server::start(dir.path(), &args);
    let done = server.wait_for(&id, &["succeeded"], Duration::from_secs(180));
    assert_eq!(
        (done["attempts"].as_u64(), done["interruptions"].as_u64()),
        (Some(2), Some(1)),
        "{done}"
    );
    let result = server.get(&format!("/v1/jobs/{id}/result")).json();
    assert_eq!(result["grasps"].as_array().unwrap().len(), 4);
    // A shared store's server coordinates several jobs at once: the second ran beside the
    // first, whole before the kill or run again after it.
    let second = server.wait_for(&on_upload, &["succeeded"], Duration::from_secs(60));
    assert_eq!(
        second["attempts"].as_u64(),
        second["interruptions"].as_u64().map(|n| n + 1),
        "{second}"
    );
}

#[test]
fn a_store_that_is_neither_sqlite_nor_postgres_is_refused_by_name() {
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_holdfast"))
        .args([
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--store",
            "mysql://root:secret@db/x",
        ])
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("--store"), "{stderr}");
    assert!(
        !stderr.contains("secret"),
        "the password is echoed: {stderr}"
    );
}

/// The database server drops the service's connection (as a restart or a failover would):
/// the next store calls open a new one, `/readyz` is ready again within seconds, and jobs are
/// accepted and run.
#[test]
fn a_dropped_postgres_connection_is_opened_again() {
    let Some(url) = fresh_database() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &["--store", url.as_str()]);
    assert_eq!(server.get("/readyz").status, 200);
    let database = url.rsplit_once('/').unwrap().1.to_string();
    let mut admin = postgres::Client::connect(&url, postgres::NoTls).unwrap();
    let dropped: i64 = admin
        .query_one(
            "SELECT COUNT(pg_terminate_backend(pid)) FROM pg_stat_activity \
             WHERE datname = $1 AND pid <> pg_backend_pid()",
            &[&database],
        )
        .unwrap()
        .get(0);
    assert!(dropped >= 1, "the service held no connection to {database}");
    let start = std::time::Instant::now();
    while server.get("/readyz").status != 200 {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "/readyz did not recover"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let id = server.submit(&json!({"kind": "synthesize", "hand": "parallel_jaw", "object": "box", "count": 2, "steps": 100, "seed": 3}));
    let done = server.wait_for(&id, &["succeeded"], Duration::from_secs(60));
    assert_eq!(done["attempts"], 1, "{done}");
}

/// The must-show load: 10 000 queued chunks claimed and completed by 8 worker loops, each on
/// its own connection, with no compute between; every chunk is taken once. Prints the rate
/// (chunks per second, loopback, this machine's 2 cores shared with the server).
#[test]
fn eight_worker_loops_claim_ten_thousand_chunks_once_each() {
    use holdfast::store::{Store, StoreLocation};
    let Some(url) = fresh_database() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let location = StoreLocation::Postgres(url);
    let store = Store::open_at(&location, dir.path()).unwrap();
    const CHUNKS: u64 = 10_000;
    store.insert_chunks("load", CHUNKS).unwrap();
    let start = std::time::Instant::now();
    let taken: Vec<u64> = std::thread::scope(|scope| {
        let loops: Vec<_> = (0..8)
            .map(|w| {
                let (location, dir) = (&location, dir.path());
                scope.spawn(move || {
                    let store = Store::open_at(location, dir).unwrap();
                    let owner = format!("loop-{w}");
                    let mut taken = 0u64;
                    while let Some(claim) = store.claim_chunk(&owner, 60.0).unwrap() {
                        assert!(store.complete_chunk(&claim, "r", 0).unwrap());
                        taken += 1;
                    }
                    taken
                })
            })
            .collect();
        loops.into_iter().map(|l| l.join().unwrap()).collect()
    });
    let seconds = start.elapsed().as_secs_f64();
    assert_eq!(taken.iter().sum::<u64>(), CHUNKS);
    assert!(store.chunk_claims("load").unwrap().iter().all(|&c| c == 1));
    let counts = store.chunk_counts("load").unwrap();
    assert_eq!((counts.total, counts.done), (CHUNKS, CHUNKS));
    eprintln!(
        "chunk load: {CHUNKS} claimed and completed by 8 loops in {seconds:.2} s: {:.0} chunks/s \
         (per loop: {taken:?})",
        CHUNKS as f64 / seconds
    );
}
