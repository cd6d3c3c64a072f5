//! Who may use the service and for how long, against the real `holdfast serve` binary:
//! bearer tokens and tenants, the loopback-only default and its `Host` check, CORS, listing
//! pages, job deadlines and retention.

mod service_common;

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use service_common::{Reply, Server, fixture_bytes};
use sha2::{Digest, Sha256};

const TOKEN_A: &str = "token-of-lab-a-0123456789";
const TOKEN_B: &str = "token-of-lab-b-9876543210";

fn sha256_hex(token: &str) -> String {
    Sha256::digest(token.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// A server whose token file names tenants `lab-a` and `lab-b`.
fn server_with_tenants(dir: &std::path::Path, extra: &[&str]) -> Server {
    let tokens = dir.join("tokens");
    std::fs::write(
        &tokens,
        format!(
            "# tenant sha256(token)\nlab-a {}\nlab-b {}\n",
            sha256_hex(TOKEN_A),
            sha256_hex(TOKEN_B)
        ),
    )
    .unwrap();
    let data = dir.join("data");
    let mut args = vec!["--auth-tokens", tokens.to_str().unwrap()];
    args.extend_from_slice(extra);
    Server::start(&data, &args)
}

/// A request as the holder of `token`.
fn call(server: &Server, token: &str, method: &str, path: &str) -> Reply {
    let bearer = format!("Bearer {token}");
    server.send(method, path, &[("authorization", &bearer)], &[])
}

fn post_as(server: &Server, token: &str, path: &str, content_type: &str, body: &[u8]) -> Reply {
    let bearer = format!("Bearer {token}");
    server.send(
        "POST",
        path,
        &[("authorization", &bearer), ("content-type", content_type)],
        body,
    )
}

fn ids(list: &Value) -> Vec<String> {
    list.as_array()
        .unwrap()
        .iter()
        .map(|item| item["id"].as_str().unwrap().to_string())
        .collect()
}

/// The job's status once it ended, read with `token` if given (panics after 120 s).
fn wait_ended(server: &Server, token: Option<&str>, id: &str) -> Value {
    let deadline = Instant::now() + Duration::from_secs(120);
    let path = format!("/v1/jobs/{id}");
    loop {
        let job = match token {
            Some(token) => call(server, token, "GET", &path),
            None => server.get(&path),
        }
        .json();
        if matches!(
            job["status"].as_str(),
            Some("succeeded" | "failed" | "cancelled")
        ) {
            return job;
        }
        assert!(Instant::now() < deadline, "job stuck: {job}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// One HTTP/1.1 request written by hand (headers a client library would not send), the
/// response read until the server closes.
fn raw_request(server: &Server, request: &str) -> String {
    let address = server.base.trim_start_matches("http://");
    let mut stream = std::net::TcpStream::connect(address).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    stream.write_all(request.as_bytes()).unwrap();
    let mut response = String::new();
    let _ = stream.read_to_string(&mut response);
    response
}

#[test]
fn tokens_are_required_and_name_the_tenant() {
    let dir = tempfile::tempdir().unwrap();
    let server = server_with_tenants(dir.path(), &[]);
    // Probes need no token.
    assert_eq!(server.get("/healthz").status, 200);
    assert_eq!(server.get("/readyz").status, 200);
    for path in ["/v1/objects", "/v1/jobs", "/v1/limits", "/metrics", "/nope"] {
        let r = server.get(path);
        let p = r.problem(401);
        assert_eq!(p["type"], "urn:holdfast:problem:unauthorized", "{path}");
        assert_eq!(
            r.header("www-authenticate"),
            Some("Bearer realm=\"holdfast\"")
        );
    }
    let r = call(&server, "not-a-token", "GET", "/v1/objects");
    r.problem(401);
    assert!(
        r.header("www-authenticate")
            .unwrap()
            .contains("invalid_token")
    );
    // The hash in the file is not a token, and a token in another scheme is not read.
    call(&server, &sha256_hex(TOKEN_A), "GET", "/v1/objects").problem(401);
    let basic = format!("Basic {TOKEN_A}");
    server
        .send("GET", "/v1/objects", &[("authorization", &basic)], &[])
        .problem(401);
    assert_eq!(call(&server, TOKEN_A, "GET", "/v1/objects").status, 200);
    assert_eq!(call(&server, TOKEN_B, "GET", "/v1/limits").status, 200);
}

/// Tenant B cannot see, read, use, delete or cancel anything tenant A uploaded or submitted:
/// every such request is the 404 of an id that does not exist. Built-ins are everyone's.
#[test]
fn a_tenant_sees_nothing_of_another_tenants_uploads_and_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let server = server_with_tenants(dir.path(), &[]);
    let stl = fixture_bytes("objects/box.stl");
    let object = post_as(
        &server,
        TOKEN_A,
        "/v1/objects?name=box.stl",
        "model/stl",
        &stl,
    );
    assert_eq!(object.status, 201, "{}", object.body);
    let object = object.json()["id"].as_str().unwrap().to_string();
    let urdf = fixture_bytes("hands/parallel_jaw.urdf");
    let hand = post_as(
        &server,
        TOKEN_A,
        "/v1/hands?name=jaw.urdf",
        "application/xml",
        &urdf,
    );
    assert_eq!(hand.status, 201, "{}", hand.body);
    let hand = hand.json()["id"].as_str().unwrap().to_string();
    let job = json!({"kind": "synthesize", "hand": hand, "object": object, "count": 2,
        "seed": 0, "steps": 20});
    let submitted = post_as(
        &server,
        TOKEN_A,
        "/v1/jobs",
        "application/json",
        job.to_string().as_bytes(),
    );
    assert_eq!(submitted.status, 202, "{}", submitted.body);
    let job_id = submitted.json()["id"].as_str().unwrap().to_string();

    // A sees its own, and the built-ins.
    let a_objects = ids(&call(&server, TOKEN_A, "GET", "/v1/objects").json());
    assert!(a_objects.contains(&object) && a_objects.contains(&"box".to_string()));
    assert!(ids(&call(&server, TOKEN_A, "GET", "/v1/hands").json()).contains(&hand));
    assert!(ids(&call(&server, TOKEN_A, "GET", "/v1/jobs").json()).contains(&job_id));
    assert_eq!(
        call(&server, TOKEN_A, "GET", &format!("/v1/objects/{object}")).status,
        200
    );

    // B sees the built-ins and nothing of A's.
    let b_objects = ids(&call(&server, TOKEN_B, "GET", "/v1/objects").json());
    assert!(b_objects.contains(&"box".to_string()), "{b_objects:?}");
    assert!(!b_objects.contains(&object));
    assert!(!ids(&call(&server, TOKEN_B, "GET", "/v1/hands").json()).contains(&hand));
    assert!(ids(&call(&server, TOKEN_B, "GET", "/v1/jobs").json()).is_empty());
    for (method, path) in [
        ("GET", format!("/v1/objects/{object}")),
        ("GET", format!("/v1/hands/{hand}")),
        ("DELETE", format!("/v1/objects/{object}")),
        ("DELETE", format!("/v1/hands/{hand}")),
        ("GET", format!("/v1/jobs/{job_id}")),
        ("GET", format!("/v1/jobs/{job_id}/result")),
        ("GET", format!("/v1/jobs/{job_id}/events")),
        ("DELETE", format!("/v1/jobs/{job_id}")),
    ] {
        let p = call(&server, TOKEN_B, method, &path).problem(404);
        assert_eq!(
            p["type"], "urn:holdfast:problem:not_found",
            "{method} {path}"
        );
    }
    // B cannot use A's uploads in a job or a quality request either.
    let p = post_as(
        &server,
        TOKEN_B,
        "/v1/jobs",
        "application/json",
        job.to_string().as_bytes(),
    )
    .problem(422);
    assert!(
        p["detail"].as_str().unwrap().contains("unknown hand"),
        "{p}"
    );
    let quality = json!({"object": object, "contacts": [
        {"point": [0.03, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0]},
        {"point": [-0.03, 0.0, 0.0], "normal": [1.0, 0.0, 0.0]}]});
    post_as(
        &server,
        TOKEN_B,
        "/v1/quality",
        "application/json",
        quality.to_string().as_bytes(),
    )
    .problem(422);

    // A's job ran untouched by B's cancel, and A can still delete its object once it ended.
    let ended = wait_ended(&server, Some(TOKEN_A), &job_id);
    assert_eq!(ended["status"], "succeeded", "{ended}");
    assert_eq!(
        call(
            &server,
            TOKEN_A,
            "GET",
            &format!("/v1/jobs/{job_id}/result")
        )
        .status,
        200
    );
    assert_eq!(
        call(&server, TOKEN_A, "DELETE", &format!("/v1/objects/{object}")).status,
        204
    );
}

/// Listings come in pages linked by `Link: rel="next"`, which together hold every item once.
#[test]
fn listings_are_pages_linked_by_their_next_cursor() {
    let dir = tempfile::tempdir().unwrap();
    let server = server_with_tenants(dir.path(), &[]);
    let mut submitted = Vec::new();
    for seed in 0..5 {
        let job = json!({"kind": "synthesize", "hand": "parallel_jaw", "object": "box",
            "count": 1, "seed": seed, "steps": 5});
        let r = post_as(
            &server,
            TOKEN_A,
            "/v1/jobs",
            "application/json",
            job.to_string().as_bytes(),
        );
        assert_eq!(r.status, 202, "{}", r.body);
        submitted.push(r.json()["id"].as_str().unwrap().to_string());
    }
    let mut seen = Vec::new();
    let mut path = "/v1/jobs?limit=2".to_string();
    let mut pages = 0;
    loop {
        let r = call(&server, TOKEN_A, "GET", &path);
        assert_eq!(r.status, 200, "{}", r.body);
        let page = ids(&r.json());
        assert!(page.len() <= 2);
        seen.extend(page);
        pages += 1;
        let Some(link) = r.header("link") else { break };
        let next = link
            .strip_prefix('<')
            .and_then(|l| l.split_once(">; rel=\"next\""))
            .unwrap_or_else(|| panic!("bad link {link}"))
            .0;
        path = next.to_string();
    }
    submitted.reverse();
    assert_eq!(seen, submitted, "newest first, each once");
    assert_eq!(pages, 3);
    // Objects: the built-ins first, across pages.
    let first = call(&server, TOKEN_A, "GET", "/v1/objects?limit=3");
    assert_eq!(ids(&first.json()).len(), 3);
    assert!(first.header("link").is_some());
    let p = call(&server, TOKEN_A, "GET", "/v1/jobs?after=no-such-job").problem(400);
    assert!(
        p["detail"].as_str().unwrap().contains("unknown cursor"),
        "{p}"
    );
    // Another tenant's job is no cursor either.
    call(
        &server,
        TOKEN_B,
        "GET",
        &format!("/v1/jobs?after={}", submitted[0]),
    )
    .problem(400);
    let p = call(&server, TOKEN_A, "GET", "/v1/objects?limit=100000").problem(422);
    assert_eq!(p["limit"], "max_page_size");
}

/// Without tokens the server refuses a non-loopback address unless told it is meant, and on
/// loopback answers only requests addressed to a loopback name (no DNS rebinding).
#[test]
fn without_tokens_the_service_stays_on_loopback() {
    let dir = tempfile::tempdir().unwrap();
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_holdfast"))
        .args(["serve", "--addr", "0.0.0.0:0", "--data-dir"])
        .arg(dir.path().join("refused"))
        .env_remove("HOLDFAST_AUTH_TOKENS")
        .env_remove("HOLDFAST_INSECURE_NO_AUTH")
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("without authentication") && stderr.contains("--insecure-no-auth"),
        "{stderr}"
    );

    let server = Server::start(&dir.path().join("data"), &[]);
    assert_eq!(server.get("/v1/objects").status, 200);
    let port = server.base.rsplit(':').next().unwrap().to_string();
    let rebound = raw_request(
        &server,
        &format!("GET /v1/jobs HTTP/1.1\r\nHost: evil.example:{port}\r\nConnection: close\r\n\r\n"),
    );
    assert!(rebound.starts_with("HTTP/1.1 403"), "{rebound}");
    assert!(rebound.contains("forbidden_host"), "{rebound}");
    let local = raw_request(
        &server,
        &format!("GET /v1/jobs HTTP/1.1\r\nHost: localhost:{port}\r\nConnection: close\r\n\r\n"),
    );
    assert!(local.starts_with("HTTP/1.1 200"), "{local}");
}

/// CORS headers only for the origins `--cors-origin` names; a preflight needs no token.
#[test]
fn cors_answers_only_the_named_origins() {
    let dir = tempfile::tempdir().unwrap();
    let server = server_with_tenants(dir.path(), &["--cors-origin", "https://lab.example"]);
    let preflight = |origin: &str| {
        raw_request(
            &server,
            &format!(
                "OPTIONS /v1/jobs HTTP/1.1\r\nHost: localhost\r\nOrigin: {origin}\r\n\
                 Access-Control-Request-Method: POST\r\n\
                 Access-Control-Request-Headers: authorization, content-type\r\n\
                 Connection: close\r\n\r\n"
            ),
        )
        .to_ascii_lowercase()
    };
    let allowed = preflight("https://lab.example");
    assert!(
        allowed.contains("access-control-allow-origin: https://lab.example"),
        "{allowed}"
    );
    assert!(allowed.contains("authorization"), "{allowed}");
    let other = preflight("https://evil.example");
    assert!(!other.contains("access-control-allow-origin"), "{other}");
    // A server without the flag sends no CORS headers at all.
    let plain = Server::start(&dir.path().join("plain"), &[]);
    let r = plain.send(
        "GET",
        "/v1/objects",
        &[("origin", "https://lab.example")],
        &[],
    );
    assert_eq!(r.status, 200);
    assert!(r.header("access-control-allow-origin").is_none());
}

/// A job past its deadline fails with `deadline_exceeded` and the progress it made; a
/// deadline over the server's cap is refused at submission.
#[test]
fn a_job_past_its_deadline_fails_with_its_progress() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &["--max-job-seconds", "600"]);
    let job = json!({"kind": "synthesize_and_validate", "hand": "parallel_jaw",
        "object": "box", "count": 4, "seed": 0, "deadline_s": 1.5,
        "protocol_params": {"trial_s": 30.0, "dt_s": 0.001, "solver_iterations": 5,
            "rest_window_s": 0.0, "drift_window_s": 0.0}});
    let id = server.submit(&job);
    let ended = wait_ended(&server, None, &id);
    assert_eq!(ended["status"], "failed", "{ended}");
    assert_eq!(ended["error"]["kind"], "deadline_exceeded", "{ended}");
    let detail = ended["error"]["detail"].as_str().unwrap();
    assert!(detail.contains("time limit of 1.5 s"), "{detail}");
    assert!(
        detail.contains(&format!(
            "at {} of {}",
            ended["progress"]["done"], ended["progress"]["total"]
        )),
        "{detail} vs {ended}"
    );
    for deadline in [json!(601.0), json!(-1.0), json!(0.0)] {
        let over = json!({"kind": "synthesize", "hand": "parallel_jaw", "object": "box",
            "count": 1, "deadline_s": deadline});
        let p = server.post_json("/v1/jobs", &over).problem(422);
        assert!(p["detail"].as_str().unwrap().contains("deadline_s"), "{p}");
    }
    server.assert_healthy();
}

/// With `--job-retention`, jobs that ended longer ago are deleted with their results (the
/// store's own test shows that jobs still to run are kept).
#[test]
fn jobs_past_their_retention_are_deleted() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &["--job-retention", "2s", "--job-workers", "1"]);
    let quick = json!({"kind": "synthesize", "hand": "parallel_jaw", "object": "box",
        "count": 1, "seed": 0, "steps": 5});
    let id = server.submit(&quick);
    server.wait_for(&id, &["succeeded"], Duration::from_secs(60));
    assert_eq!(server.get(&format!("/v1/jobs/{id}/result")).status, 200);
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let r = server.get(&format!("/v1/jobs/{id}"));
        if r.status == 404 {
            break;
        }
        assert_eq!(r.status, 200);
        assert!(Instant::now() < deadline, "never deleted: {}", r.body);
        std::thread::sleep(Duration::from_millis(200));
    }
    server.get(&format!("/v1/jobs/{id}/result")).problem(404);
    server.assert_healthy();
}

/// A client that trickles its headers a byte at a time (traffic, so the idle timeout never
/// fires) is cut off once `--header-timeout-s` has passed, and the server keeps answering.
#[test]
fn headers_trickled_slower_than_the_header_timeout_are_cut_off() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(
        dir.path(),
        &["--header-timeout-s", "1", "--idle-timeout-s", "60"],
    );
    let address = server.base.trim_start_matches("http://").to_string();
    let mut stream = std::net::TcpStream::connect(&address).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let start = Instant::now();
    let header = b"GET /healthz HTTP/1.1\r\nHost: localhost\r\nX-Slow: aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa";
    let mut closed_after = None;
    'trickle: for byte in header.iter().cycle().take(400) {
        if stream.write_all(&[*byte]).is_err() {
            closed_after = Some(start.elapsed());
            break;
        }
        let mut buf = [0u8; 512];
        match stream.read(&mut buf) {
            // Closed, or answered (408) before closing.
            Ok(_) => {
                closed_after = Some(start.elapsed());
                break 'trickle;
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(_) => {
                closed_after = Some(start.elapsed());
                break 'trickle;
            }
        }
    }
    let closed_after = closed_after.expect("the trickling client was never cut off");
    assert!(
        closed_after >= Duration::from_millis(900) && closed_after < Duration::from_secs(10),
        "{closed_after:?}"
    );
    server.assert_healthy();
}

/// The processes whose parent is `pid` and whose command line contains `needle` (Linux).
fn children_of(pid: u32, needle: &str) -> Vec<u32> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(child) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let stat = std::fs::read_to_string(entry.path().join("stat")).unwrap_or_default();
        // The parent is the second field after the parenthesised command name.
        let parent = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().nth(1))
            .and_then(|p| p.parse::<u32>().ok());
        let command = std::fs::read(entry.path().join("cmdline")).unwrap_or_default();
        if parent == Some(pid) && String::from_utf8_lossy(&command).contains(needle) {
            found.push(child);
        }
    }
    found
}

/// A job runs in a process of its own: killing that process (as an abort would end it)
/// fails the job with the reason, and the server and the next job carry on.
#[test]
fn a_job_whose_process_dies_fails_alone() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let long = json!({"kind": "synthesize_and_validate", "hand": "parallel_jaw",
        "object": "box", "count": 4, "seed": 0,
        "protocol_params": {"trial_s": 30.0, "dt_s": 0.001, "solver_iterations": 5,
            "rest_window_s": 0.0, "drift_window_s": 0.0}});
    let id = server.submit(&long);
    let next = server.submit(&json!({"kind": "synthesize", "hand": "parallel_jaw",
        "object": "box", "count": 1, "seed": 0, "steps": 5}));
    let deadline = Instant::now() + Duration::from_secs(60);
    let child = loop {
        if let Some(child) = children_of(server.pid(), "job-child").first() {
            break *child;
        }
        assert!(Instant::now() < deadline, "no job process appeared");
        std::thread::sleep(Duration::from_millis(20));
    };
    // Let it run into its work first.
    std::thread::sleep(Duration::from_millis(500));
    let killed = std::process::Command::new("kill")
        .args(["-KILL", &child.to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let ended = wait_ended(&server, None, &id);
    assert_eq!(ended["status"], "failed", "{ended}");
    assert_eq!(ended["error"]["kind"], "crashed", "{ended}");
    let detail = ended["error"]["detail"].as_str().unwrap();
    assert!(detail.contains("killed (SIGKILL)"), "{detail}");
    assert_eq!(ended["attempts"], 1, "not run again: {ended}");
    server.assert_healthy();
    server.wait_for(&next, &["succeeded"], Duration::from_secs(60));
}

/// An allocation past `--max-job-memory-mb` ends the job's process, not the server.
#[test]
fn a_job_over_its_memory_limit_fails_and_the_server_stays() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &["--max-job-memory-mb", "1"]);
    let id = server.submit(&json!({"kind": "synthesize", "hand": "parallel_jaw",
        "object": "box", "count": 1, "seed": 0, "steps": 5}));
    let ended = wait_ended(&server, None, &id);
    assert_eq!(ended["status"], "failed", "{ended}");
    assert_eq!(ended["error"]["kind"], "crashed", "{ended}");
    assert!(
        ended["error"]["detail"]
            .as_str()
            .unwrap()
            .contains("1 MiB memory limit"),
        "{ended}"
    );
    server.assert_healthy();
}
