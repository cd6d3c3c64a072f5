//! How the service runs a job: its references checked at submission (unknown ids are 4xx
//! answers), and the [`JobRunner`] that runs it through [`crate::jobs`], in this process or
//! a child of its own.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::jobs::Limits;
use crate::jobs::catalog::Catalog;
use crate::jobs::request::{Job, JobRequest, RunCounts};
use crate::jobs::worker::chunk_error;
use crate::store::{AssetKind, JobRow};

use super::auth::Tenant;
use super::metrics::Metrics;
use super::problem::Problem;
use super::queue::{JobRunner, Progress};

/// Checks that the request's hand and object exist for `tenant` (built-ins or its own
/// uploads) and that its contact links are links of the hand (so these mistakes are 4xx
/// answers, not failed jobs).
pub fn check_references(
    request: &JobRequest,
    catalog: &Catalog,
    tenant: &Tenant,
) -> std::result::Result<(), Problem> {
    if !catalog.exists(AssetKind::Hand, &request.hand, tenant.name())? {
        return Err(Problem::invalid(format!("unknown hand '{}'", request.hand)));
    }
    if !catalog.exists(AssetKind::Object, &request.object, tenant.name())? {
        return Err(Problem::invalid(format!(
            "unknown object '{}'",
            request.object
        )));
    }
    if let Some(links) = &request.contact_links {
        let hand = catalog.hand(&request.hand)?;
        if let Some(bad) = links.iter().find(|l| hand.link_index(l).is_none()) {
            return Err(Problem::invalid(format!(
                "contact link '{bad}' is not a link of hand '{}'",
                request.hand
            )));
        }
    }
    Ok(())
}

/// Runs jobs against the catalog's models, counting grasps in the metrics: in a child
/// process of its own when `isolation` says so (an abort, a stack overflow or an allocation
/// failure then ends that job, not the server), else on the calling thread.
pub struct Runner {
    /// Where hands and objects come from.
    pub catalog: Arc<Catalog>,
    /// Service metrics (grasps synthesized and validated).
    pub metrics: Arc<Metrics>,
    /// Limits the plan is checked against again (they may have changed since submission).
    pub limits: Limits,
    /// How to start a job's process; `None`: in this process.
    pub isolation: Option<super::isolation::Isolation>,
    /// Whether jobs are split into chunks that workers claim from the shared store
    /// ([`crate::jobs::worker`]), this server only coordinating them; else each job runs
    /// whole here.
    pub chunked: bool,
}

/// How often a coordinated job's chunks are looked at (s).
const COORDINATION_POLL_S: f64 = 0.1;

impl Runner {
    /// Runs `job` here, whole: the result document and what it counted.
    pub fn execute(
        &self,
        job: &JobRow,
        progress: &Progress,
        cancel: &AtomicBool,
    ) -> Result<(String, RunCounts)> {
        let job = Job::parse(&job.request, &self.limits)?;
        job.run(
            &self.catalog,
            &|phase, done, total| {
                progress.phase(phase);
                progress.set(done, total);
            },
            cancel,
        )
    }
}

impl Runner {
    /// Runs `row` as chunks that workers claim: stores the job's chunks (keeping those an
    /// earlier run of this coordinator stored), follows their progress, and assembles the
    /// result when the last is done; a `target: "held"` job round by round, each round's
    /// chunks stored when the rounds before have ended. A failed chunk fails the job; a
    /// cancellation (or the deadline) cancels the chunks not done, so that their workers
    /// stop; a shutdown leaves them to the workers, for the next start to assemble.
    pub fn coordinate(
        &self,
        row: &JobRow,
        progress: &Progress,
        cancel: &AtomicBool,
        shutdown: &AtomicBool,
    ) -> Result<(String, RunCounts)> {
        let job = Job::parse(&row.request, &self.limits)?;
        let store = self.catalog.store();
        let total = job.plan.total;
        if let Some(mut rounds) = job.held_rounds() {
            progress.phase("held");
            progress.set(0, total);
            let mut stored = 0u64;
            while let Some(params) = rounds.next_round() {
                let specs = Job::round_specs(&params);
                store.insert_chunk_specs(&row.id, stored, &specs)?;
                stored += specs.len() as u64;
                let parts = self.wait_for_chunks(&row.id, stored, cancel, shutdown, &|_| {})?;
                let parts = parts[parts.len() - specs.len()..]
                    .iter()
                    .enumerate()
                    .map(|(index, text)| {
                        serde_json::from_str(text).map_err(|e| {
                            HoldfastError::new(
                                ErrorKind::Parse,
                                format!("stored part {index} of a round: {e}"),
                            )
                        })
                    })
                    .collect::<Result<Vec<_>>>()?;
                rounds.add_round(&params, parts);
                progress.set(rounds.held() as u64, total);
            }
            return Ok(job.held_document(rounds));
        }
        let parts = job.part_count() as u64;
        store.insert_chunks(&row.id, parts)?;
        progress.phase("chunks");
        let results = self.wait_for_chunks(&row.id, parts, cancel, shutdown, &|done| {
            progress.set(done.min(total), total)
        })?;
        progress.set(total, total);
        job.assemble(&self.catalog, &results)
    }

    /// Waits until job `id` has `chunks` chunks done and returns their parts in order,
    /// reporting the chunks' progress; an error when a chunk failed (the others are
    /// cancelled) or on `cancel` (the chunks are cancelled unless it is a `shutdown`).
    fn wait_for_chunks(
        &self,
        id: &str,
        chunks: u64,
        cancel: &AtomicBool,
        shutdown: &AtomicBool,
        progress: &dyn Fn(u64),
    ) -> Result<Vec<String>> {
        let store = self.catalog.store();
        loop {
            let state = store.chunk_counts(id)?;
            progress(state.progress);
            if let Some(error) = state.failure {
                store.cancel_chunks(id)?;
                return Err(chunk_error(&error));
            }
            if state.done >= chunks {
                return store
                    .chunk_results(id)?
                    .into_iter()
                    .collect::<Option<Vec<String>>>()
                    .ok_or_else(|| {
                        HoldfastError::new(ErrorKind::Io, "a done chunk has no stored part")
                    });
            }
            if cancel.load(Ordering::Relaxed) {
                if !shutdown.load(Ordering::Relaxed) {
                    store.cancel_chunks(id)?;
                }
                return Err(HoldfastError::new(
                    ErrorKind::Cancelled,
                    "the job was cancelled",
                ));
            }
            std::thread::sleep(std::time::Duration::from_secs_f64(COORDINATION_POLL_S));
        }
    }
}

impl JobRunner for Runner {
    fn run(
        &self,
        job: &JobRow,
        progress: &Progress,
        cancel: &AtomicBool,
        shutdown: &AtomicBool,
    ) -> Result<String> {
        let (doc, counts) = match &self.isolation {
            _ if self.chunked => self.coordinate(job, progress, cancel, shutdown)?,
            Some(isolation) => isolation.run(job, &self.limits, progress, cancel)?,
            None => self.execute(job, progress, cancel)?,
        };
        self.metrics.grasps_synthesized(counts.synthesized);
        self.metrics.grasps_validated(counts.validated, counts.held);
        Ok(doc)
    }

    fn problem_json(&self, error: &HoldfastError) -> String {
        serde_json::to_string(&Problem::from_error(error).for_client()).expect("problems serialise")
    }

    fn time_limit(&self, job: &JobRow) -> Option<std::time::Duration> {
        // A stored request that no longer parses fails in `run`; it gets the server's cap.
        let cap = std::time::Duration::from_secs(self.limits.max_job_seconds as u64);
        let limit = serde_json::from_str::<JobRequest>(&job.request)
            .ok()
            .and_then(|r| r.time_limit(&self.limits).ok())
            .unwrap_or(cap);
        Some(limit.min(cap))
    }
}
