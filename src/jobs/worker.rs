//! A chunk worker: the loop of `holdfast worker`, and of `serve`'s own job workers when its
//! store is shared. It claims a chunk of any job (one part of its work, see
//! [`super::parts`]) under a lease, runs it with every core while a heartbeat renews the
//! lease and reports progress, and stores the part. A chunk whose lease ran out (its worker
//! was killed) is claimed again by another; a chunk claimed a third time has stopped two
//! workers and fails its job instead of stopping a third. A cancelled job's chunks are no
//! longer the worker's at the next heartbeat, which stops the run at its next check.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::store::Store;
use crate::store::chunks::ChunkClaim;

use super::Limits;
use super::catalog::Catalog;
use super::request::{Job, JobProgress};

/// Claims after which a chunk is not run again: two workers stopped (or were killed)
/// while they ran it, the rule a job that stopped the server twice follows.
pub const MAX_CHUNK_CLAIMS: u64 = 3;

/// A worker's lease on a chunk without a heartbeat (s): 20 heartbeats, so a slow store
/// call does not lose it, while a killed worker's chunk waits only this long.
pub const DEFAULT_LEASE_S: f64 = 10.0;

/// How a worker claims and holds chunks.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// The name the worker claims under (unique among the workers of a store).
    pub name: String,
    /// How long a claim holds without a heartbeat (s): a killed worker's chunk is claimed
    /// again this long after its last heartbeat.
    pub lease_s: f64,
    /// Time between heartbeats (s): how soon a cancellation reaches a running chunk.
    pub heartbeat_s: f64,
    /// Wait between claims when no chunk is waiting (s).
    pub idle_s: f64,
    /// The limits a job's request is planned under (as the server's).
    pub limits: Limits,
}

impl WorkerConfig {
    /// A worker named `name` with a lease of `lease_s` seconds, heartbeats a quarter of it
    /// apart (at most half a second, so that cancellations arrive quickly).
    pub fn new(name: impl Into<String>, lease_s: f64, limits: Limits) -> Self {
        Self {
            name: name.into(),
            lease_s,
            heartbeat_s: (lease_s / 4.0).min(0.5),
            idle_s: 0.2,
            limits,
        }
    }
}

/// What became of a claimed chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChunkOutcome {
    /// Its part is stored (by this worker, or the same bytes already by another).
    Stored,
    /// Its run failed; the failure is stored and fails the job.
    Failed,
    /// It stopped: cancelled, its lease lost, or the worker stopping (then it is put back).
    Stopped,
}

/// The error text a failed chunk stores: the error as JSON ([`HoldfastError`]).
pub fn chunk_error_text(error: &HoldfastError) -> String {
    serde_json::to_string(error).expect("errors serialise")
}

/// The error a failed chunk stored (text that is not an error's JSON is kept as the
/// message).
pub fn chunk_error(text: &str) -> HoldfastError {
    serde_json::from_str(text).unwrap_or_else(|_| HoldfastError::new(ErrorKind::Io, text))
}

/// Claims and runs chunks until `stop` is set: returns how many chunks it stored. After a
/// chunk it goes on with the same job while the job has chunks waiting, its models and chain
/// setup loaded once for them. Store errors end the loop (a worker that cannot reach its
/// store has nothing to do).
pub fn run_worker(
    store: &Store,
    catalog: &Catalog,
    config: &WorkerConfig,
    stop: &AtomicBool,
) -> Result<u64> {
    let mut stored = 0;
    while !stop.load(Ordering::Relaxed) {
        let Some(claim) = store.claim_chunk(&config.name, config.lease_s)? else {
            sleep_unless(stop, Duration::from_secs_f64(config.idle_s));
            continue;
        };
        stored += run_job_chunks(store, catalog, config, claim, stop)?;
    }
    Ok(stored)
}

fn log_end(claim: &ChunkClaim, started: Instant, outcome: ChunkOutcome) {
    tracing::info!(
        job = %claim.job, chunk = claim.index, claims = claim.claims,
        seconds = started.elapsed().as_secs_f64(), outcome = ?outcome, "chunk ended"
    );
}

/// Runs `first`, then its job's further waiting chunks: how many it stored.
fn run_job_chunks(
    store: &Store,
    catalog: &Catalog,
    config: &WorkerConfig,
    first: ChunkClaim,
    stop: &AtomicBool,
) -> Result<u64> {
    let started = Instant::now();
    let job = match claimed_job(store, config, &first)? {
        Ok(job) => job,
        Err(outcome) => {
            log_end(&first, started, outcome);
            return Ok(0);
        }
    };
    let models = if job.splits_into_chains() {
        match catalog
            .hand(&job.request.hand)
            .and_then(|hand| Ok((hand, catalog.object(&job.request.object)?)))
        {
            Ok(models) => Some(models),
            Err(e) => {
                store.fail_chunk(&first, &chunk_error_text(&e))?;
                log_end(&first, started, ChunkOutcome::Failed);
                return Ok(0);
            }
        }
    } else {
        None
    };
    let setup = match &models {
        Some((hand, object)) => match job.chain_setup(hand, object) {
            Ok(setup) => setup,
            Err(e) => {
                store.fail_chunk(&first, &chunk_error_text(&e))?;
                log_end(&first, started, ChunkOutcome::Failed);
                return Ok(0);
            }
        },
        None => None,
    };
    let mut claim = first;
    let mut stored = 0;
    loop {
        let started = Instant::now();
        let index = usize::try_from(claim.index).unwrap_or(usize::MAX);
        let outcome = if let Some(refused) = refused_claim(store, &claim)? {
            refused
        } else {
            run_claim(store, config, &job, &claim, stop, &|report, cancel| match (
                &claim.spec,
                &setup,
            ) {
                (Some(spec), _) => job.run_round_part(catalog, spec, report, cancel),
                (None, Some(setup)) => job.run_chain_part(setup, index, report, cancel),
                (None, None) => job.run_part(catalog, index, report, cancel),
            })?
        };
        log_end(&claim, started, outcome);
        stored += u64::from(outcome == ChunkOutcome::Stored);
        if outcome == ChunkOutcome::Stopped || stop.load(Ordering::Relaxed) {
            return Ok(stored);
        }
        match store.claim_chunk_of(&config.name, config.lease_s, &claim.job)? {
            Some(next) => claim = next,
            None => return Ok(stored),
        }
    }
}

/// A claim that is not run: a chunk claimed [`MAX_CHUNK_CLAIMS`] times is failed instead.
fn refused_claim(store: &Store, claim: &ChunkClaim) -> Result<Option<ChunkOutcome>> {
    if claim.claims < MAX_CHUNK_CLAIMS {
        return Ok(None);
    }
    let error = HoldfastError::new(
        ErrorKind::Crashed,
        format!(
            "chunk {} of the job stopped its worker (a crash, a kill or a lost lease) {} \
             times; it is not run again",
            claim.index,
            claim.claims - 1
        ),
    );
    store.fail_chunk(claim, &chunk_error_text(&error))?;
    Ok(Some(ChunkOutcome::Failed))
}

/// The job of a claimed chunk, or the outcome of a chunk that cannot run (claimed too
/// often, its job gone or no longer planned), stored.
fn claimed_job(
    store: &Store,
    config: &WorkerConfig,
    claim: &ChunkClaim,
) -> Result<std::result::Result<Job, ChunkOutcome>> {
    if let Some(refused) = refused_claim(store, claim)? {
        return Ok(Err(refused));
    }
    let fail = |error: HoldfastError| -> Result<std::result::Result<Job, ChunkOutcome>> {
        store.fail_chunk(claim, &chunk_error_text(&error))?;
        Ok(Err(ChunkOutcome::Failed))
    };
    let Some(row) = store.job(&claim.job)? else {
        return fail(HoldfastError::new(
            ErrorKind::Io,
            format!("job {} of the chunk is not in the store", claim.job),
        ));
    };
    match Job::parse(&row.request, &config.limits) {
        Ok(job) => Ok(Ok(job)),
        Err(e) => fail(e),
    }
}

/// Sleeps `time`, waking early when `stop` is set.
fn sleep_unless(stop: &AtomicBool, time: Duration) {
    let end = Instant::now() + time;
    while !stop.load(Ordering::Relaxed) {
        let left = end.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return;
        }
        std::thread::sleep(left.min(Duration::from_millis(50)));
    }
}

/// Runs one claimed chunk to its end (its job's models loaded for it alone).
pub fn run_chunk(
    store: &Store,
    catalog: &Catalog,
    config: &WorkerConfig,
    claim: &ChunkClaim,
    stop: &AtomicBool,
) -> Result<ChunkOutcome> {
    let job = match claimed_job(store, config, claim)? {
        Ok(job) => job,
        Err(outcome) => return Ok(outcome),
    };
    let index = usize::try_from(claim.index).unwrap_or(usize::MAX);
    run_claim(
        store,
        config,
        &job,
        claim,
        stop,
        &|report, cancel| match &claim.spec {
            Some(spec) => job.run_round_part(catalog, spec, report, cancel),
            None => job.run_part(catalog, index, report, cancel),
        },
    )
}

/// How a claim's part is run: with the progress to report and the flag to stop at.
type PartRun<'a> = dyn Fn(JobProgress<'_>, &AtomicBool) -> Result<String> + Sync + 'a;

/// Runs `part` for `claim` while a heartbeat renews the lease and reports progress, and
/// stores what it gave.
fn run_claim(
    store: &Store,
    config: &WorkerConfig,
    job: &Job,
    claim: &ChunkClaim,
    stop: &AtomicBool,
    part: &PartRun<'_>,
) -> Result<ChunkOutcome> {
    let fail = |error: HoldfastError| -> Result<ChunkOutcome> {
        store.fail_chunk(claim, &chunk_error_text(&error))?;
        Ok(ChunkOutcome::Failed)
    };
    // A chunk cancelled while the job's setup was built is not started.
    if !store.renew_chunk(claim, &config.name, config.lease_s, 0)? {
        return Ok(ChunkOutcome::Stopped);
    }
    let cancel = AtomicBool::new(false);
    let lost = AtomicBool::new(false);
    let finished = AtomicBool::new(false);
    let progress = AtomicU64::new(0);
    let (run, heartbeat) = std::thread::scope(|scope| {
        let heartbeat = scope.spawn(|| -> Result<()> {
            let beat = Duration::from_secs_f64(config.heartbeat_s);
            while !finished.load(Ordering::Relaxed) {
                sleep_unless(&finished, beat);
                if finished.load(Ordering::Relaxed) {
                    break;
                }
                if stop.load(Ordering::Relaxed) {
                    cancel.store(true, Ordering::Relaxed);
                }
                let done = progress.load(Ordering::Relaxed);
                if !store.renew_chunk(claim, &config.name, config.lease_s, done)? {
                    lost.store(true, Ordering::Relaxed);
                    cancel.store(true, Ordering::Relaxed);
                }
            }
            Ok(())
        });
        let run = catch_unwind(AssertUnwindSafe(|| {
            let report = |phase: &'static str, done: u64, _total: u64| {
                if job.counts_progress_of(phase) {
                    progress.store(done, Ordering::Relaxed);
                }
            };
            part(&report, &cancel)
        }));
        finished.store(true, Ordering::Relaxed);
        (run, heartbeat.join())
    });
    // A heartbeat that could not reach the store leaves the lease to run out.
    let heartbeat = heartbeat.unwrap_or(Ok(()));
    match run {
        Ok(Ok(part)) => {
            heartbeat?;
            // Stored unless another worker stored the same bytes first (or it was cancelled).
            store.complete_chunk(claim, &part, progress.load(Ordering::Relaxed))?;
            Ok(ChunkOutcome::Stored)
        }
        Ok(Err(e)) if e.kind == ErrorKind::Cancelled => {
            if stop.load(Ordering::Relaxed) && !lost.load(Ordering::Relaxed) {
                store.release_chunk(claim, &config.name)?;
            }
            Ok(ChunkOutcome::Stopped)
        }
        Ok(Err(e)) => fail(e),
        Err(_) => fail(HoldfastError::new(
            ErrorKind::Io,
            format!(
                "internal error: the worker running chunk {} of job {} panicked",
                claim.index, claim.job
            ),
        )),
    }
}

/// Waits for SIGTERM or Ctrl-C.
pub async fn termination() {
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(s) => s,
                Err(e) => {
                    tracing::error!(error = %e, "cannot listen for SIGTERM");
                    let _ = tokio::signal::ctrl_c().await;
                    return;
                }
            };
        tokio::select! {
            _ = term.recv() => {},
            _ = tokio::signal::ctrl_c() => {},
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::JobRow;
    use std::sync::Arc;

    /// A job of two chunks on a store of `dir`, and its catalog.
    fn job_of_two_chunks(
        dir: &std::path::Path,
        request: serde_json::Value,
    ) -> (Arc<Store>, Catalog) {
        let store = Arc::new(Store::open(dir).unwrap());
        let row = JobRow::queued(
            "",
            "j".into(),
            "synthesize",
            "three_finger",
            "sphere",
            request.to_string(),
            16,
        );
        store.insert_job(&row).unwrap();
        store.insert_chunks("j", 2).unwrap();
        let fixtures = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures"));
        (Arc::clone(&store), Catalog::new(store, fixtures))
    }

    /// A chunk claimed a third time (two leases ran out on it) is failed, not run, with the
    /// reason; a chunk whose job names an unknown hand fails with that error, read back as
    /// the same error; a worker told to stop puts its chunk back without counting the claim;
    /// a chunk run to its end stores its part with its chains as progress.
    #[test]
    fn chunks_end_as_the_rules_say() {
        let dir = tempfile::tempdir().unwrap();
        let request = serde_json::json!({"kind": "synthesize", "hand": "three_finger",
            "object": "sphere", "count": 16, "seed": 1, "steps": 100});
        let (store, catalog) = job_of_two_chunks(dir.path(), request);
        let config = WorkerConfig::new("w", 30.0, Limits::default());
        let never = AtomicBool::new(false);
        for _ in 0..2 {
            store.claim_chunk("dead", -1.0).unwrap().unwrap();
        }
        let third = store.claim_chunk("w", 30.0).unwrap().unwrap();
        assert_eq!((third.index, third.claims), (0, 3));
        let outcome = run_chunk(&store, &catalog, &config, &third, &never).unwrap();
        assert_eq!(outcome, ChunkOutcome::Failed);
        let failure = chunk_error(&store.chunk_counts("j").unwrap().failure.unwrap());
        assert_eq!(failure.kind, ErrorKind::Crashed, "{failure:?}");
        assert!(failure.message.contains("2 times"), "{}", failure.message);

        let stop = AtomicBool::new(true);
        let second = store.claim_chunk("w", 30.0).unwrap().unwrap();
        assert_eq!(second.index, 1);
        let outcome = run_chunk(&store, &catalog, &config, &second, &stop).unwrap();
        // A stop seen at the first heartbeat cancels the run; a run that ends first stores.
        match outcome {
            ChunkOutcome::Stopped => {
                let again = store.claim_chunk("w", 30.0).unwrap().unwrap();
                assert_eq!((again.index, again.claims), (1, 1), "the claim was counted");
                let outcome = run_chunk(&store, &catalog, &config, &again, &never).unwrap();
                assert_eq!(outcome, ChunkOutcome::Stored);
            }
            outcome => assert_eq!(outcome, ChunkOutcome::Stored),
        }
        let counts = store.chunk_counts("j").unwrap();
        assert_eq!((counts.done, counts.progress), (1, 8), "{counts:?}");

        let dir = tempfile::tempdir().unwrap();
        let unknown = serde_json::json!({"kind": "synthesize", "hand": "no_such_hand",
            "object": "sphere", "count": 16});
        let (store, catalog) = job_of_two_chunks(dir.path(), unknown);
        let claim = store.claim_chunk("w", 30.0).unwrap().unwrap();
        let outcome = run_chunk(&store, &catalog, &config, &claim, &never).unwrap();
        assert_eq!(outcome, ChunkOutcome::Failed);
        let failure = chunk_error(&store.chunk_counts("j").unwrap().failure.unwrap());
        assert!(failure.message.contains("no_such_hand"), "{failure:?}");
    }
}
