//! Shared helpers of the service tests: start the real `holdfast serve` binary on a free
//! loopback port with a temporary data dir, and a small blocking HTTP client.
#![allow(dead_code)]

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::Value;

/// The crate's fixtures.
pub fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(rel)
}

/// A running server.
pub struct Server {
    child: Child,
    /// `http://127.0.0.1:PORT`.
    pub base: String,
    agent: ureq::Agent,
    stderr: mpsc::Receiver<String>,
}

/// A response: status, content type and body text.
#[derive(Debug)]
pub struct Reply {
    pub status: u16,
    pub content_type: String,
    pub body: String,
    pub headers: Vec<(String, String)>,
}

impl Reply {
    /// The body as JSON.
    pub fn json(&self) -> Value {
        serde_json::from_str(&self.body).unwrap_or_else(|e| panic!("not JSON ({e}): {}", self.body))
    }

    /// Asserts an RFC 9457 problem with `status`; returns its body.
    pub fn problem(&self, status: u16) -> Value {
        assert_eq!(self.status, status, "{}", self.body);
        assert_eq!(
            self.content_type, "application/problem+json",
            "{}",
            self.body
        );
        let p = self.json();
        assert_eq!(p["status"], status);
        assert!(
            p["type"]
                .as_str()
                .unwrap()
                .starts_with("urn:holdfast:problem:")
        );
        assert!(p["title"].is_string() && p["detail"].is_string(), "{p}");
        p
    }

    /// A header's value.
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }
}

/// A fresh agent that returns 4xx/5xx as responses.
pub fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs(60)))
        .build()
        .into()
}

/// A response's headers and its content type ("" without one).
fn headers_of(response: &ureq::http::Response<ureq::Body>) -> (Vec<(String, String)>, String) {
    let headers = response
        .headers()
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_str().unwrap_or("").to_string()))
        .collect::<Vec<_>>();
    let content_type = response
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string();
    (headers, content_type)
}

fn reply(result: Result<ureq::http::Response<ureq::Body>, ureq::Error>) -> Reply {
    let mut response = result.expect("request failed at the transport level");
    let (headers, content_type) = headers_of(&response);
    let body = response
        .body_mut()
        .with_config()
        .limit(256 << 20)
        .read_to_string()
        .unwrap_or_default();
    Reply {
        status: response.status().as_u16(),
        content_type,
        body,
        headers,
    }
}

impl Server {
    /// Starts `holdfast serve` on a free port with `data_dir` and extra arguments; waits for
    /// the printed address.
    pub fn start(data_dir: &Path, extra: &[&str]) -> Server {
        let mut child = Command::new(env!("CARGO_BIN_EXE_holdfast"))
            .args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
            .arg(data_dir)
            .args(extra)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("holdfast serve starts");
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        let stderr = child.stderr.take().unwrap();
        let (etx, erx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let _ = etx.send(line);
            }
        });
        let line = rx
            .recv_timeout(Duration::from_secs(30))
            .unwrap_or_else(|_| {
                panic!(
                    "the server printed no address: {:?}",
                    erx.try_iter().collect::<Vec<_>>()
                )
            });
        let base = line
            .strip_prefix("holdfast listening on ")
            .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
            .to_string();
        Server {
            child,
            base,
            agent: agent(),
            stderr: erx,
        }
    }

    /// The URL of `path`.
    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// GET.
    pub fn get(&self, path: &str) -> Reply {
        reply(self.agent.get(&self.url(path)).call())
    }

    /// `GET path` of a binary body: status, content type and bytes.
    pub fn get_bytes(&self, path: &str) -> (u16, String, Vec<u8>) {
        let mut response = self
            .agent
            .get(&self.url(path))
            .call()
            .expect("request failed at the transport level");
        let (_, content_type) = headers_of(&response);
        let bytes = response
            .body_mut()
            .with_config()
            .limit(256 << 20)
            .read_to_vec()
            .unwrap_or_default();
        (response.status().as_u16(), content_type, bytes)
    }

    /// DELETE.
    pub fn delete(&self, path: &str) -> Reply {
        reply(self.agent.delete(&self.url(path)).call())
    }

    /// POST of `body` with `content_type`.
    pub fn post(&self, path: &str, content_type: &str, body: &[u8]) -> Reply {
        reply(
            self.agent
                .post(&self.url(path))
                .header("content-type", content_type)
                .send(body),
        )
    }

    /// Any request: `method` on `path` with `headers` and `body`.
    pub fn send(&self, method: &str, path: &str, headers: &[(&str, &str)], body: &[u8]) -> Reply {
        let mut request = ureq::http::Request::builder()
            .method(method)
            .uri(self.url(path));
        for (name, value) in headers {
            request = request.header(*name, *value);
        }
        if body.is_empty() {
            reply(self.agent.run(request.body(()).unwrap()))
        } else {
            reply(self.agent.run(request.body(body.to_vec()).unwrap()))
        }
    }

    /// POST of JSON.
    pub fn post_json(&self, path: &str, body: &Value) -> Reply {
        self.post(path, "application/json", body.to_string().as_bytes())
    }

    /// POST of a multipart body with `(part name, file name, bytes)` parts.
    pub fn post_multipart(&self, path: &str, parts: &[(&str, &str, &[u8])]) -> Reply {
        let boundary = "holdfast-test-boundary-7d1f";
        let mut body = Vec::new();
        for (name, file, bytes) in parts {
            body.extend_from_slice(
                format!(
                    "--{boundary}\r\nContent-Disposition: form-data; name=\"{name}\"; filename=\"{file}\"\r\n\
                     Content-Type: application/octet-stream\r\n\r\n"
                )
                .as_bytes(),
            );
            body.extend_from_slice(bytes);
            body.extend_from_slice(b"\r\n");
        }
        body.extend_from_slice(format!("--{boundary}--\r\n").as_bytes());
        self.post(
            path,
            &format!("multipart/form-data; boundary={boundary}"),
            &body,
        )
    }

    /// Asserts `/healthz` answers 200.
    pub fn assert_healthy(&self) {
        let r = self.get("/healthz");
        assert_eq!(r.status, 200, "{}", r.body);
        assert_eq!(r.json()["status"], "ok");
    }

    /// Submits a job; returns its id.
    pub fn submit(&self, job: &Value) -> String {
        let r = self.post_json("/v1/jobs", job);
        assert_eq!(r.status, 202, "{}", r.body);
        let status = r.json();
        assert_eq!(
            r.header("location"),
            Some(format!("/v1/jobs/{}", status["id"].as_str().unwrap()).as_str())
        );
        status["id"].as_str().unwrap().to_string()
    }

    /// Polls the job until its status is one of `statuses` (panics after `timeout`).
    pub fn wait_for(&self, id: &str, statuses: &[&str], timeout: Duration) -> Value {
        let deadline = Instant::now() + timeout;
        loop {
            let job = self.get(&format!("/v1/jobs/{id}")).json();
            if statuses.contains(&job["status"].as_str().unwrap()) {
                return job;
            }
            assert!(
                !matches!(job["status"].as_str(), Some("failed")),
                "job failed: {job}"
            );
            assert!(Instant::now() < deadline, "job stuck: {job}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Reads the job's server-sent events until the stream closes; returns (event, data) pairs.
    pub fn events(&self, id: &str) -> Vec<(String, Value)> {
        let response = self
            .agent
            .get(&self.url(&format!("/v1/jobs/{id}/events")))
            .call()
            .expect("events stream opens");
        assert_eq!(response.status().as_u16(), 200);
        assert!(
            response
                .headers()
                .get("content-type")
                .and_then(|v| v.to_str().ok())
                .unwrap_or("")
                .starts_with("text/event-stream")
        );
        let reader = BufReader::new(response.into_body().into_reader());
        let mut events = Vec::new();
        let mut name = String::new();
        for line in reader.lines() {
            let line = line.expect("event stream reads");
            if let Some(n) = line.strip_prefix("event: ") {
                name = n.to_string();
            } else if let Some(data) = line.strip_prefix("data: ") {
                events.push((name.clone(), serde_json::from_str(data).unwrap()));
            }
        }
        events
    }

    /// Sends SIGTERM and waits for the exit (panics after 30 s).
    pub fn terminate(mut self) -> std::process::ExitStatus {
        let pid = self.child.id().to_string();
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .expect("kill runs");
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return status;
            }
            assert!(Instant::now() < deadline, "the server ignored SIGTERM");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The server's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Kills the process outright (SIGKILL: a crash).
    pub fn kill(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }

    /// `127.0.0.1:PORT`, for raw connections.
    pub fn authority(&self) -> String {
        self.base.trim_start_matches("http://").to_string()
    }

    /// Whether the process is still running (it has not exited or been killed).
    pub fn is_alive(&mut self) -> bool {
        self.child
            .try_wait()
            .expect("the child can be waited on")
            .is_none()
    }

    /// The best of three `GET /healthz` round trips, each on a new connection (so the
    /// server must accept as well as answer); panics unless each is a 200 within 10 s.
    pub fn healthz_best_of_3(&self) -> Duration {
        (0..3)
            .map(|_| {
                let fresh: ureq::Agent = ureq::Agent::config_builder()
                    .http_status_as_error(false)
                    .timeout_global(Some(Duration::from_secs(10)))
                    .build()
                    .into();
                let started = Instant::now();
                let r = reply(fresh.get(&self.url("/healthz")).call());
                let took = started.elapsed();
                assert_eq!(r.status, 200, "{}", r.body);
                took
            })
            .min()
            .unwrap()
    }

    /// Asserts the process is alive and `/healthz` answers within 100 ms (the best of three
    /// fresh connections, to tolerate a busy machine).
    pub fn assert_alive_and_fast(&mut self, after: &str) {
        assert!(self.is_alive(), "the server died after {after}");
        let best = self.healthz_best_of_3();
        assert!(
            best < Duration::from_millis(100),
            "/healthz took {best:?} (best of 3) after {after}"
        );
    }

    /// The process's peak resident memory so far (MiB; Linux `VmHWM`), if known.
    pub fn peak_rss_mib(&self) -> Option<u64> {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).ok()?;
        let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
        let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
        Some(kib / 1024)
    }

    /// Log lines written so far.
    pub fn logs(&self) -> Vec<String> {
        self.stderr.try_iter().collect()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Reads a fixture's bytes.
pub fn fixture_bytes(rel: &str) -> Vec<u8> {
    let mut bytes = Vec::new();
    std::fs::File::open(fixture(rel))
        .unwrap()
        .read_to_end(&mut bytes)
        .unwrap();
    bytes
}

/// A raw HTTP/1.1 exchange's answer so far: the status, the head (status line and headers)
/// and the bytes of the body already read.
pub struct RawHead {
    pub status: u16,
    pub head: String,
    pub rest: Vec<u8>,
}

/// Reads a response head from `stream` (up to the blank line).
pub fn read_head(stream: &mut std::net::TcpStream) -> RawHead {
    let mut bytes = Vec::new();
    let mut buf = [0u8; 4096];
    let end = loop {
        if let Some(p) = bytes.windows(4).position(|w| w == b"\r\n\r\n") {
            break p + 4;
        }
        let n = stream.read(&mut buf).expect("the response head reads");
        assert!(
            n > 0,
            "the connection closed before a response head: {bytes:?}"
        );
        bytes.extend_from_slice(&buf[..n]);
    };
    let head = String::from_utf8_lossy(&bytes[..end]).to_string();
    let status = head
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no status in {head:?}"));
    RawHead {
        status,
        head,
        rest: bytes[end..].to_vec(),
    }
}

/// Reads the rest of a `content-length` body after `head`.
pub fn read_body(stream: &mut std::net::TcpStream, head: RawHead) -> String {
    let length: usize = head
        .head
        .lines()
        .find_map(|l| {
            let (k, v) = l.split_once(':')?;
            k.eq_ignore_ascii_case("content-length")
                .then(|| v.trim().parse().ok())?
        })
        .unwrap_or_else(|| panic!("no content-length in {:?}", head.head));
    let mut body = head.rest;
    let mut buf = [0u8; 4096];
    while body.len() < length {
        let n = stream.read(&mut buf).expect("the body reads");
        assert!(n > 0, "the connection closed inside the body");
        body.extend_from_slice(&buf[..n]);
    }
    String::from_utf8_lossy(&body).to_string()
}

/// A new empty database on the test server, or `None` (with a note) without one.
pub fn fresh_database() -> Option<String> {
    let Ok(admin) = std::env::var("HOLDFAST_TEST_POSTGRES") else {
        assert!(
            std::env::var_os("HOLDFAST_REQUIRE_POSTGRES").is_none(),
            "HOLDFAST_REQUIRE_POSTGRES is set but HOLDFAST_TEST_POSTGRES is not"
        );
        eprintln!("HOLDFAST_TEST_POSTGRES unset: skipping the PostgreSQL store tests");
        return None;
    };
    let name = format!(
        "holdfast_serve_{}_{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos()
    );
    let mut client = postgres::Client::connect(&admin, postgres::NoTls)
        .expect("HOLDFAST_TEST_POSTGRES names a server that accepts connections");
    client
        .batch_execute(&format!("CREATE DATABASE {name}"))
        .unwrap();
    let (server, _) = admin.rsplit_once('/').unwrap();
    Some(format!("{server}/{name}"))
}
