//! Prometheus metrics (`GET /metrics`, text exposition format): requests by route, method and
//! status; request latency by route; jobs by state and the chunks of split jobs (queue
//! depth, claims, lease expiries, chunks each worker stored; read from the store at scrape
//! time); grasps synthesized and validated.

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;

/// Labels of a request.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct RequestLabels {
    method: String,
    route: String,
    status: u16,
}

/// Labels of a latency observation.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct RouteLabels {
    method: String,
    route: String,
}

/// Labels of a job count.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct StateLabels {
    state: String,
}

/// Labels of a worker's count.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct WorkerLabels {
    worker: String,
}

/// The chunks of the store as a scrape reads them.
#[derive(Debug, Clone, Default)]
pub struct ChunkReading {
    /// Chunks by status, claims and lease expiries.
    pub totals: crate::store::chunks::ChunkTotals,
    /// Chunks each worker stored, by worker name.
    pub by_worker: Vec<(String, u64)>,
}

/// The job states exported (every one, so absent states read 0 rather than vanish).
pub const JOB_STATES: [&str; 6] = [
    "queued",
    "running",
    "succeeded",
    "failed",
    "cancelled",
    "interrupted",
];

/// The service's metrics and their registry.
#[derive(Debug)]
pub struct Metrics {
    registry: Registry,
    requests: Family<RequestLabels, Counter>,
    latency: Family<RouteLabels, Histogram, fn() -> Histogram>,
    jobs: Family<StateLabels, Gauge>,
    chunks: Family<StateLabels, Gauge>,
    chunk_claims: Gauge,
    lease_expiries: Gauge,
    worker_chunks: Family<WorkerLabels, Gauge>,
    synthesized: Counter,
    validated: Counter,
    held: Counter,
}

fn latency_histogram() -> Histogram {
    // 0.5 ms … ~16 s.
    Histogram::new(exponential_buckets(0.0005, 2.0, 16))
}

impl Default for Metrics {
    fn default() -> Self {
        let mut registry = Registry::with_prefix("holdfast");
        let requests = Family::<RequestLabels, Counter>::default();
        let latency = Family::<RouteLabels, Histogram, fn() -> Histogram>::new_with_constructor(
            latency_histogram,
        );
        let jobs = Family::<StateLabels, Gauge>::default();
        let chunks = Family::<StateLabels, Gauge>::default();
        let chunk_claims = Gauge::default();
        let lease_expiries = Gauge::default();
        let worker_chunks = Family::<WorkerLabels, Gauge>::default();
        let synthesized = Counter::default();
        let validated = Counter::default();
        let held = Counter::default();
        registry.register("http_requests", "HTTP requests answered", requests.clone());
        registry.register(
            "http_request_duration_seconds",
            "HTTP request latency (s)",
            latency.clone(),
        );
        registry.register("jobs", "Jobs by state", jobs.clone());
        registry.register(
            "chunks",
            "Chunks of split jobs by state (queued: the queue depth)",
            chunks.clone(),
        );
        registry.register(
            "chunk_claims",
            "Claims of the stored chunks by workers",
            chunk_claims.clone(),
        );
        registry.register(
            "chunk_lease_expiries",
            "Claims of a chunk whose earlier lease ran out (a worker died or stalled)",
            lease_expiries.clone(),
        );
        registry.register(
            "worker_chunks_stored",
            "Chunks each worker stored (its throughput is the rate of this)",
            worker_chunks.clone(),
        );
        registry.register(
            "grasps_synthesized",
            "Grasps synthesized by jobs",
            synthesized.clone(),
        );
        registry.register(
            "grasps_validated",
            "Grasps validated by jobs",
            validated.clone(),
        );
        registry.register(
            "grasps_held",
            "Validated grasps that held through the protocol",
            held.clone(),
        );
        Metrics {
            registry,
            requests,
            latency,
            jobs,
            chunks,
            chunk_claims,
            lease_expiries,
            worker_chunks,
            synthesized,
            validated,
            held,
        }
    }
}

impl Metrics {
    /// Records one answered request on `route` (the matched path template) taking `seconds`.
    pub fn request(&self, method: &str, route: &str, status: u16, seconds: f64) {
        self.requests
            .get_or_create(&RequestLabels {
                method: method.to_string(),
                route: route.to_string(),
                status,
            })
            .inc();
        self.latency
            .get_or_create(&RouteLabels {
                method: method.to_string(),
                route: route.to_string(),
            })
            .observe(seconds);
    }

    /// Counts `n` synthesized grasps.
    pub fn grasps_synthesized(&self, n: usize) {
        self.synthesized.inc_by(n as u64);
    }

    /// Counts `validated` validated grasps of which `held` held.
    pub fn grasps_validated(&self, validated: usize, held: usize) {
        self.validated.inc_by(validated as u64);
        self.held.inc_by(held as u64);
    }

    /// The text exposition with job counts `jobs` (state, count) and the chunks as of now.
    pub fn render(&self, jobs: &[(String, u64)], chunks: &ChunkReading) -> String {
        let gauge = |n: u64| i64::try_from(n).unwrap_or(i64::MAX);
        let totals = &chunks.totals;
        for (state, n) in [
            ("queued", totals.queued),
            ("claimed", totals.claimed),
            ("done", totals.done),
        ] {
            self.chunks
                .get_or_create(&StateLabels {
                    state: state.to_string(),
                })
                .set(gauge(n));
        }
        self.chunk_claims.set(gauge(totals.claims));
        self.lease_expiries.set(gauge(totals.lease_expiries));
        for (worker, n) in &chunks.by_worker {
            self.worker_chunks
                .get_or_create(&WorkerLabels {
                    worker: worker.clone(),
                })
                .set(gauge(*n));
        }
        for state in JOB_STATES {
            let n = jobs.iter().find(|(s, _)| s == state).map_or(0, |j| j.1);
            self.jobs
                .get_or_create(&StateLabels {
                    state: state.to_string(),
                })
                .set(n as i64);
        }
        let mut out = String::new();
        prometheus_client::encoding::text::encode(&mut out, &self.registry)
            .expect("writing to a String cannot fail");
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exposition_has_every_family_with_its_values() {
        let m = Metrics::default();
        m.request("GET", "/healthz", 200, 0.001);
        m.request("GET", "/healthz", 200, 0.003);
        m.grasps_synthesized(4);
        m.grasps_validated(3, 2);
        let text = m.render(
            &[("queued".into(), 2)],
            &ChunkReading {
                totals: crate::store::chunks::ChunkTotals {
                    queued: 5,
                    claimed: 2,
                    done: 9,
                    claims: 12,
                    lease_expiries: 1,
                },
                by_worker: vec![("w1".into(), 4)],
            },
        );
        assert!(
            text.contains(
                r#"holdfast_http_requests_total{method="GET",route="/healthz",status="200"} 2"#
            ),
            "{text}"
        );
        assert!(text.contains(
            r#"holdfast_http_request_duration_seconds_count{method="GET",route="/healthz"} 2"#
        ));
        assert!(text.contains(r#"holdfast_jobs{state="queued"} 2"#));
        assert!(text.contains(r#"holdfast_jobs{state="running"} 0"#));
        assert!(text.contains("holdfast_grasps_synthesized_total 4"));
        assert!(text.contains("holdfast_grasps_validated_total 3"));
        assert!(text.contains("holdfast_grasps_held_total 2"));
        assert!(
            text.contains(r#"holdfast_chunks{state="queued"} 5"#),
            "{text}"
        );
        assert!(text.contains(r#"holdfast_chunks{state="done"} 9"#));
        assert!(text.contains("holdfast_chunk_claims 12"));
        assert!(text.contains("holdfast_chunk_lease_expiries 1"));
        assert!(text.contains(r#"holdfast_worker_chunks_stored{worker="w1"} 4"#));
    }
}
