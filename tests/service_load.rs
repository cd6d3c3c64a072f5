//! Load: 200 concurrent quality requests while 20 jobs are queued do not fail and do not starve
//! the health checks (`/healthz` within 100 ms throughout). Prints latency percentiles.

mod service_common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde_json::json;
use service_common::{Server, agent};

/// One `POST` over a fresh connection (`Connection: close`): status and body.
async fn post(addr: &str, path: &str, body: &str) -> (u16, String) {
    let stream = tokio::net::TcpStream::connect(addr)
        .await
        .expect("connects");
    let request = format!(
        "POST {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
         Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    let mut sent = 0;
    let bytes = request.as_bytes();
    while sent < bytes.len() {
        stream.writable().await.unwrap();
        match stream.try_write(&bytes[sent..]) {
            Ok(n) => sent += n,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(e) => panic!("write: {e}"),
        }
    }
    let mut response = Vec::new();
    let mut chunk = [0u8; 16384];
    loop {
        stream.readable().await.unwrap();
        match stream.try_read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => response.extend_from_slice(&chunk[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(e) => panic!("read: {e}"),
        }
    }
    let text = String::from_utf8(response).unwrap();
    let status = text.split_whitespace().nth(1).unwrap().parse().unwrap();
    let body = text
        .split_once("\r\n\r\n")
        .map_or("", |(_, b)| b)
        .to_string();
    (status, body)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn summary(name: &str, mut ms: Vec<f64>) -> Vec<f64> {
    ms.sort_by(f64::total_cmp);
    println!(
        "{name}: n = {}, p50 = {:.1} ms, p95 = {:.1} ms, p99 = {:.1} ms, max = {:.1} ms",
        ms.len(),
        percentile(&ms, 0.5),
        percentile(&ms, 0.95),
        percentile(&ms, 0.99),
        ms[ms.len() - 1]
    );
    ms
}

const CLIENTS: usize = 200;
const REQUESTS_PER_CLIENT: usize = 2;
const JOBS: usize = 20;

#[test]
fn quality_burst_and_queued_jobs_do_not_starve_health_checks() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let base: Arc<str> = server.base.clone().into();
    // 20 jobs: one runs (both cores busy in its rayon chains), the others wait.
    let jobs: Vec<String> = (0..JOBS)
        .map(|seed| {
            server.submit(
                &json!({"kind": "synthesize", "hand": "three_finger", "object": "sphere",
                "count": 8, "steps": 2000, "seed": seed}),
            )
        })
        .collect();
    server.wait_for(&jobs[0], &["running"], Duration::from_secs(30));

    let stop = Arc::new(AtomicBool::new(false));
    let health = {
        let (base, stop) = (Arc::clone(&base), Arc::clone(&stop));
        std::thread::spawn(move || {
            let agent = agent();
            let mut ms = Vec::new();
            let deadline = Instant::now() + Duration::from_secs(60);
            while !stop.load(Ordering::Relaxed) && Instant::now() < deadline {
                let t = Instant::now();
                let r = agent
                    .get(&format!("{base}/healthz"))
                    .call()
                    .expect("healthz answers");
                ms.push(t.elapsed().as_secs_f64() * 1e3);

                assert_eq!(r.status().as_u16(), 200);
                std::thread::sleep(Duration::from_millis(10));
            }
            ms
        })
    };

    let body = json!({"object": "sphere", "contacts": [
        {"point": [0.05, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0]},
        {"point": [-0.05, 0.0, 0.0], "normal": [1.0, 0.0, 0.0]},
        {"point": [0.0, 0.05, 0.0], "normal": [0.0, -1.0, 0.0]},
        {"point": [0.0, -0.05, 0.0], "normal": [0.0, 1.0, 0.0]}
    ]})
    .to_string();
    // The 200 clients are tasks of one client thread (200 OS threads waking at once would
    // delay the health poller's own thread and blame the server for it).
    let addr = base.strip_prefix("http://").unwrap().to_string();
    let burst = Instant::now();
    let quality: Vec<f64> = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
        .block_on(async {
            let clients: Vec<_> = (0..CLIENTS)
                .map(|_| {
                    let (addr, body) = (addr.clone(), body.clone());
                    tokio::spawn(async move {
                        let mut ms = Vec::new();
                        for _ in 0..REQUESTS_PER_CLIENT {
                            let t = Instant::now();
                            let (status, text) = post(&addr, "/v1/quality", &body).await;
                            assert_eq!(status, 200, "{text}");
                            assert!(text.contains("\"force_closure\":true"), "{text}");
                            ms.push(t.elapsed().as_secs_f64() * 1e3);
                        }
                        ms
                    })
                })
                .collect();
            let mut all = Vec::new();
            for c in clients {
                all.extend(c.await.unwrap());
            }
            all
        });
    let burst_s = burst.elapsed().as_secs_f64();
    // Keep checking health a little after the burst, then stop.
    std::thread::sleep(Duration::from_millis(200));
    stop.store(true, Ordering::Relaxed);
    let health = health.join().unwrap();

    println!(
        "{} quality requests in {burst_s:.2} s with {JOBS} jobs queued",
        quality.len()
    );
    summary("quality", quality);
    let health = summary("healthz", health);
    assert!(
        health.len() >= 10,
        "too few health checks: {}",
        health.len()
    );
    // Starvation (health checks waiting behind the CPU work) shows as a check lasting about
    // as long as the burst (2–5 s here), since the poller checks back to back. This is a
    // correctness property, not a speed target: on this 2-core machine shared with other
    // tenants single checks miss their slice by up to about a second (one of 110 took 1.03 s
    // in a CI run whose p99 was 11.5 ms). So the bounds are: median within 100 ms, at most
    // two checks over 250 ms, and none longer than 2 s or three quarters of the burst.
    let p50 = percentile(&health, 0.5);
    assert!(p50 < 100.0, "healthz median {p50:.1} ms");
    let slow = health.iter().filter(|&&ms| ms > 250.0).count();
    assert!(slow <= 2, "{slow} health checks over 250 ms");
    let longest = health[health.len() - 1];
    let bound_ms = (0.75 * burst_s * 1e3).min(2000.0);
    assert!(
        longest < bound_ms,
        "healthz took {longest:.1} ms (bound {bound_ms:.0} ms): starved behind the burst"
    );
    assert!(server.get("/v1/jobs").json().as_array().unwrap().len() >= JOBS);
    for id in &jobs {
        server.delete(&format!("/v1/jobs/{id}"));
    }
}
