//! The job queue: ids, statuses, progress, cancellation and re-queueing after a restart.
//! It knows nothing of HTTP: it stores jobs in the [`Store`] and runs them on a fixed pool
//! of worker threads (CPU-bound work never runs on the async runtime) through a [`JobRunner`].
//!
//! Statuses: `queued` → `running` → `succeeded` | `failed` | `cancelled`; a run stopped by a
//! shutdown (or found `running` after a crash) becomes `interrupted` and is run again at the
//! next start, `attempts` counting the starts; one found `running` after its second crash is
//! stored `failed` instead. A run past its time limit ([`JobRunner::time_limit`]) is stopped
//! like a cancellation and stored `failed` (`deadline_exceeded`) with its progress.
//!
//! No store write happens under the queue's lock, and the counts `/healthz` reads are
//! atomics: a slow disk cannot stall the health probe.

use std::collections::{HashMap, VecDeque};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::error::{ErrorKind, HoldfastError, Result};

use crate::store::{JobEnd, JobRow, Store, now};

/// Progress of a running job in units the job chooses (chains, then grasps), with the phase
/// it is in. Updated from the library's worker threads.
#[derive(Debug, Default)]
pub struct Progress {
    done: AtomicU64,
    total: AtomicU64,
    phase: Mutex<&'static str>,
    changes: Option<Arc<Changes>>,
}

impl Progress {
    /// Sets `done` of `total` units. `done` never goes back: worker threads that finish in one
    /// order may report in another.
    pub fn set(&self, done: u64, total: u64) {
        self.total.store(total, Ordering::Relaxed);
        self.done.fetch_max(done, Ordering::Relaxed);
        if let Some(c) = &self.changes {
            c.bump();
        }
    }

    /// Enters `phase` (e.g. `synthesize`, `validate`).
    pub fn phase(&self, phase: &'static str) {
        *self.phase.lock().unwrap_or_else(|p| p.into_inner()) = phase;
        if let Some(c) = &self.changes {
            c.bump();
        }
    }

    /// `(done, total, phase)` now.
    pub fn get(&self) -> (u64, u64, &'static str) {
        (
            self.done.load(Ordering::Relaxed),
            self.total.load(Ordering::Relaxed),
            *self.phase.lock().unwrap_or_else(|p| p.into_inner()),
        )
    }
}

/// Runs one job's work. `Ok` is the result document; a run that saw `cancel` set must return
/// an error of kind [`ErrorKind::Cancelled`].
pub trait JobRunner: Send + Sync + 'static {
    /// Runs `job`, reporting into `progress`, stopping soon after `cancel` is set; `shutdown`
    /// is set with it when the server is stopping (the job is then re-run at the next
    /// start, so work it shares with other processes goes on).
    fn run(
        &self,
        job: &JobRow,
        progress: &Progress,
        cancel: &AtomicBool,
        shutdown: &AtomicBool,
    ) -> Result<String>;

    /// The problem document (JSON text) stored for a failed job.
    fn problem_json(&self, error: &HoldfastError) -> String;

    /// How long one run of `job` may take before it is stopped and failed (`None`: no limit).
    fn time_limit(&self, _job: &JobRow) -> Option<Duration> {
        None
    }
}

/// A counter bumped on every status or progress change: waiters (server-sent events) wake on
/// it and re-read the job. One for the whole queue, so it costs nothing per job.
#[derive(Debug)]
pub struct Changes {
    sender: tokio::sync::watch::Sender<u64>,
}

impl Changes {
    fn bump(&self) {
        self.sender.send_modify(|v| *v = v.wrapping_add(1));
    }

    /// A receiver that sees every later change.
    pub fn subscribe(&self) -> tokio::sync::watch::Receiver<u64> {
        self.sender.subscribe()
    }
}

/// A job being run by a worker.
#[derive(Debug)]
struct Running {
    /// The stored row as the run started (status `running`), for reads that need no store.
    row: OnceLock<JobRow>,
    progress: Progress,
    cancel: AtomicBool,
    shutdown: AtomicBool,
    /// When the run must have ended, once it started.
    deadline: OnceLock<Instant>,
    /// Set when the deadline stopped it.
    timed_out: AtomicBool,
    /// Set when shutdown stopped waiting for it and stored it `interrupted` itself.
    abandoned: AtomicBool,
}

#[derive(Debug, Default)]
struct State {
    pending: VecDeque<String>,
    running: HashMap<String, Arc<Running>>,
    /// Submissions between their capacity check and their queueing (their row is being
    /// written outside the lock).
    reserved: usize,
    stopping: bool,
}

/// Why a job was not accepted.
#[derive(Debug)]
pub enum SubmitError {
    /// `max_queued` jobs are already waiting.
    QueueFull {
        /// The limit.
        max_queued: usize,
    },
    /// The queue is shutting down.
    ShuttingDown,
    /// Storing the job failed.
    Store(HoldfastError),
}

/// What a cancellation did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CancelOutcome {
    /// The job was waiting and is now `cancelled`.
    Cancelled,
    /// The job is running; its flag is set and it ends `cancelled` shortly.
    Requested,
    /// The job had already ended (or does not exist in the queue).
    NotActive,
}

struct Shared {
    store: Arc<Store>,
    runner: Arc<dyn JobRunner>,
    state: Mutex<State>,
    wake: Condvar,
    changes: Arc<Changes>,
    max_queued: usize,
    /// `state`'s counts, readable without its lock.
    queued: AtomicUsize,
    running: AtomicUsize,
    stopping: AtomicBool,
}

/// The queue and its workers.
pub struct JobQueue {
    shared: Arc<Shared>,
    workers: Mutex<Vec<JoinHandle<()>>>,
}

/// How often the deadline watch looks at the running jobs.
const DEADLINE_POLL: Duration = Duration::from_millis(100);

impl std::fmt::Debug for JobQueue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("JobQueue")
            .field("max_queued", &self.shared.max_queued)
            .finish_non_exhaustive()
    }
}

impl JobQueue {
    /// Recovers the stored jobs (running → interrupted; queued and interrupted re-queued in
    /// acceptance order) and starts `workers` threads. At most `max_queued` jobs may wait.
    pub fn start(
        store: Arc<Store>,
        runner: Arc<dyn JobRunner>,
        workers: usize,
        max_queued: usize,
    ) -> Result<JobQueue> {
        let crashed_twice = runner.problem_json(&HoldfastError::new(
            ErrorKind::Crashed,
            "the server stopped without shutting down (a crash, an abort or a kill) twice while \
             this job ran; it is not run a third time",
        ));
        let (pending, failed) = store.recover(&crashed_twice)?;
        if failed > 0 {
            tracing::warn!(jobs = failed, "jobs running at a second crash are failed");
        }
        let pending: VecDeque<String> = pending.into();
        if !pending.is_empty() {
            tracing::info!(jobs = pending.len(), "re-queued jobs from the previous run");
        }
        let shared = Arc::new(Shared {
            store,
            runner,
            state: Mutex::new(State {
                pending,
                ..State::default()
            }),
            wake: Condvar::new(),
            changes: Arc::new(Changes {
                sender: tokio::sync::watch::channel(0).0,
            }),
            max_queued,
            queued: AtomicUsize::new(0),
            running: AtomicUsize::new(0),
            stopping: AtomicBool::new(false),
        });
        shared.publish(&shared.lock());
        let watch = Arc::clone(&shared);
        let mut handles = vec![
            std::thread::Builder::new()
                .name("holdfast-deadlines".into())
                .spawn(move || watch_deadlines(&watch))
                .map_err(|e| {
                    HoldfastError::new(ErrorKind::Io, format!("cannot start a thread: {e}"))
                })?,
        ];
        let workers = (0..workers.max(1))
            .map(|i| {
                let shared = Arc::clone(&shared);
                std::thread::Builder::new()
                    .name(format!("holdfast-job-{i}"))
                    .spawn(move || worker(&shared))
                    .map_err(|e| {
                        HoldfastError::new(ErrorKind::Io, format!("cannot start a worker: {e}"))
                    })
            })
            .collect::<Result<Vec<_>>>()?;
        handles.extend(workers);
        Ok(JobQueue {
            shared,
            workers: Mutex::new(handles),
        })
    }

    /// The change counter (for followers of a job's progress).
    pub fn changes(&self) -> &Changes {
        &self.shared.changes
    }

    /// Stores `row` as `queued` (committed before this returns) and queues it. The row is
    /// written outside the queue's lock, its place reserved while it is.
    pub fn submit(&self, mut row: JobRow) -> std::result::Result<JobRow, SubmitError> {
        {
            let mut state = self.lock();
            if state.stopping {
                return Err(SubmitError::ShuttingDown);
            }
            if state.pending.len() + state.reserved >= self.shared.max_queued {
                return Err(SubmitError::QueueFull {
                    max_queued: self.shared.max_queued,
                });
            }
            state.reserved += 1;
        }
        row.status = "queued".into();
        let stored = self.shared.store.insert_job(&row);
        let mut state = self.lock();
        state.reserved -= 1;
        stored.map_err(SubmitError::Store)?;
        // Queued even if shutdown began meanwhile: the row is stored `queued`, so it runs at
        // the next start either way.
        state.pending.push_back(row.id.clone());
        self.shared.publish(&state);
        drop(state);
        self.shared.wake.notify_one();
        self.shared.changes.bump();
        Ok(row)
    }

    /// Number of jobs waiting to run (without the queue's lock).
    pub fn queued(&self) -> usize {
        self.shared.queued.load(Ordering::Relaxed)
    }

    /// Number of jobs running (without the queue's lock).
    pub fn running(&self) -> usize {
        self.shared.running.load(Ordering::Relaxed)
    }

    /// Whether the queue accepts jobs (false once shutdown began).
    pub fn accepting(&self) -> bool {
        !self.shared.stopping.load(Ordering::Relaxed)
    }

    /// Live `(done, total, phase)` and whether cancellation was requested, for a running job.
    pub fn live(&self, id: &str) -> Option<((u64, u64, &'static str), bool)> {
        let running = self.lock().running.get(id).cloned()?;
        Some((
            running.progress.get(),
            running.cancel.load(Ordering::Relaxed),
        ))
    }

    /// The stored row of job `id` as its run started, while it runs (status `running`): its
    /// status can be answered from memory.
    pub fn running_row(&self, id: &str) -> Option<JobRow> {
        let running = self.lock().running.get(id).cloned()?;
        running.row.get().cloned()
    }

    /// Cancels job `id`: a waiting job ends now, a running one is flagged.
    pub fn cancel(&self, id: &str) -> Result<CancelOutcome> {
        let mut state = self.lock();
        if let Some(running) = state.running.get(id) {
            running.cancel.store(true, Ordering::Relaxed);
            return Ok(CancelOutcome::Requested);
        }
        if let Some(pos) = state.pending.iter().position(|p| p == id) {
            state.pending.remove(pos);
            self.shared.publish(&state);
            drop(state);
            self.shared.store.cancel_queued(id)?;
            self.shared.changes.bump();
            return Ok(CancelOutcome::Cancelled);
        }
        Ok(CancelOutcome::NotActive)
    }

    /// Stops accepting jobs, interrupts the running ones (they are stored `interrupted`, to
    /// be re-run at the next start; waiting jobs stay `queued`) and waits for the workers, at
    /// most `drain`: a run that has not stopped by then (a step that does not check its flag)
    /// is stored `interrupted` here and left to end with the process.
    pub fn shutdown(&self, drain: Duration) {
        {
            let mut state = self.lock();
            state.stopping = true;
            self.shared.stopping.store(true, Ordering::Relaxed);
            for running in state.running.values() {
                running.shutdown.store(true, Ordering::Relaxed);
                running.cancel.store(true, Ordering::Relaxed);
            }
        }
        self.shared.wake.notify_all();
        let handles = std::mem::take(&mut *self.workers.lock().unwrap_or_else(|p| p.into_inner()));
        let until = Instant::now() + drain;
        while Instant::now() < until && handles.iter().any(|h| !h.is_finished()) {
            std::thread::sleep(Duration::from_millis(10));
        }
        let (finished, stuck): (Vec<_>, Vec<_>) =
            handles.into_iter().partition(|h| h.is_finished());
        for handle in finished {
            let _ = handle.join();
        }
        if !stuck.is_empty() {
            let left: Vec<(String, Arc<Running>)> = self
                .lock()
                .running
                .iter()
                .map(|(id, r)| (id.clone(), Arc::clone(r)))
                .collect();
            for (id, running) in left {
                running.abandoned.store(true, Ordering::Relaxed);
                let (done, total, _) = running.progress.get();
                tracing::warn!(job = %id, ?drain, "shutdown: the job did not stop in time");
                if let Err(e) = self
                    .shared
                    .store
                    .finish_job(&id, &JobEnd::Interrupted, done, total)
                {
                    tracing::error!(job = %id, error = %e, "cannot store the interruption");
                }
            }
        }
        self.shared.changes.bump();
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.shared.lock()
    }
}

impl Shared {
    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Copies `state`'s counts to the atomics (called with the lock held, after a change).
    fn publish(&self, state: &State) {
        self.queued.store(state.pending.len(), Ordering::Relaxed);
        self.running.store(state.running.len(), Ordering::Relaxed);
    }
}

/// Stops the runs past their deadline (as a cancellation that [`run_one`] stores as a
/// failure), until the queue stops.
fn watch_deadlines(shared: &Shared) {
    while !shared.stopping.load(Ordering::Relaxed) {
        std::thread::sleep(DEADLINE_POLL);
        let now = Instant::now();
        for running in shared.lock().running.values() {
            if running.deadline.get().is_some_and(|d| now >= *d)
                && !running.timed_out.swap(true, Ordering::Relaxed)
            {
                running.cancel.store(true, Ordering::Relaxed);
            }
        }
    }
}

/// Takes the next waiting job, or `None` when the queue stops.
fn next_job(shared: &Shared) -> Option<(String, Arc<Running>)> {
    let mut state = shared.lock();
    loop {
        if state.stopping {
            return None;
        }
        if let Some(id) = state.pending.pop_front() {
            let running = Arc::new(Running {
                row: OnceLock::new(),
                progress: Progress {
                    changes: Some(Arc::clone(&shared.changes)),
                    ..Progress::default()
                },
                cancel: AtomicBool::new(false),
                shutdown: AtomicBool::new(false),
                deadline: OnceLock::new(),
                timed_out: AtomicBool::new(false),
                abandoned: AtomicBool::new(false),
            });
            state.running.insert(id.clone(), Arc::clone(&running));
            shared.publish(&state);
            return Some((id, running));
        }
        state = shared.wake.wait(state).unwrap_or_else(|p| p.into_inner());
    }
}

fn worker(shared: &Shared) {
    while let Some((id, running)) = next_job(shared) {
        let end = run_one(shared, &id, &running);
        if running.abandoned.load(Ordering::Relaxed) {
            // Shutdown stored this run as interrupted already.
            break;
        }
        let (done, total, _) = running.progress.get();
        if let Err(e) = shared.store.finish_job(&id, &end, done, total) {
            tracing::error!(job = %id, error = %e, "cannot store the end of a job");
        }
        let status = match &end {
            JobEnd::Succeeded(_) => "succeeded",
            JobEnd::Failed(_) => "failed",
            JobEnd::Cancelled => "cancelled",
            JobEnd::Interrupted => "interrupted",
        };
        tracing::info!(job = %id, status, "job ended");
        {
            let mut state = shared.lock();
            state.running.remove(&id);
            shared.publish(&state);
        }
        shared.changes.bump();
    }
}

fn run_one(shared: &Shared, id: &str, running: &Running) -> JobEnd {
    let row = match shared
        .store
        .mark_running(id)
        .and_then(|()| shared.store.job(id))
    {
        Ok(Some(row)) => row,
        Ok(None) => {
            let e = HoldfastError::new(ErrorKind::Io, format!("job {id} vanished from the store"));
            return JobEnd::Failed(shared.runner.problem_json(&e));
        }
        Err(e) => return JobEnd::Failed(shared.runner.problem_json(&e)),
    };
    let limit = shared.runner.time_limit(&row);
    if let Some(limit) = limit {
        let _ = running.deadline.set(Instant::now() + limit);
    }
    let _ = running.row.set(row.clone());
    shared.changes.bump();
    tracing::info!(job = %id, kind = %row.kind, attempt = row.attempts, "job started");
    let started = now();
    let outcome = catch_unwind(AssertUnwindSafe(|| {
        shared
            .runner
            .run(&row, &running.progress, &running.cancel, &running.shutdown)
    }));
    tracing::debug!(job = %id, seconds = now() - started, "job run returned");
    let interrupted = running.shutdown.load(Ordering::Relaxed);
    let timed_out = running.timed_out.load(Ordering::Relaxed);
    match outcome {
        Ok(Ok(doc)) => JobEnd::Succeeded(doc),
        Ok(Err(e)) if e.kind == ErrorKind::Cancelled && interrupted => JobEnd::Interrupted,
        Ok(Err(e)) if e.kind == ErrorKind::Cancelled && timed_out => {
            let (done, total, phase) = running.progress.get();
            let e = HoldfastError::new(
                ErrorKind::DeadlineExceeded,
                format!(
                    "the job ran past its time limit of {} s and was stopped{} at {done} of \
                     {total} progress units",
                    limit.map_or(0.0, |l| l.as_secs_f64()),
                    if phase.is_empty() {
                        String::new()
                    } else {
                        format!(" in phase {phase}")
                    }
                ),
            );
            JobEnd::Failed(shared.runner.problem_json(&e))
        }
        Ok(Err(e)) if e.kind == ErrorKind::Cancelled => JobEnd::Cancelled,
        Ok(Err(e)) => JobEnd::Failed(shared.runner.problem_json(&e)),
        Err(_) => {
            let e = HoldfastError::new(
                ErrorKind::Io,
                format!("internal error: the worker running job {id} panicked"),
            );
            JobEnd::Failed(shared.runner.problem_json(&e))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    /// Counts to `total` in 10 ms steps; fails on request `"fail"`; panics on `"panic"`.
    struct Counter;

    impl JobRunner for Counter {
        fn run(
            &self,
            job: &JobRow,
            progress: &Progress,
            cancel: &AtomicBool,
            _shutdown: &AtomicBool,
        ) -> Result<String> {
            match job.request.as_str() {
                "fail" => return Err(HoldfastError::new(ErrorKind::InvalidArgument, "bad")),
                "panic" => panic!("boom"),
                // A step that never looks at its flag.
                "stubborn" => std::thread::sleep(Duration::from_secs(3)),
                _ => {}
            }
            for i in 0..job.progress_total {
                if cancel.load(Ordering::Relaxed) {
                    return Err(HoldfastError::new(ErrorKind::Cancelled, "cancelled"));
                }
                std::thread::sleep(Duration::from_millis(10));
                progress.set(i + 1, job.progress_total);
            }
            Ok(format!("{{\"counted\": {}}}", job.progress_total))
        }

        fn problem_json(&self, error: &HoldfastError) -> String {
            error.message.clone()
        }

        fn time_limit(&self, job: &JobRow) -> Option<Duration> {
            (job.request == "hurry").then(|| Duration::from_millis(200))
        }
    }

    fn row(id: &str, request: &str, total: u64) -> JobRow {
        JobRow::queued("", id.into(), "synthesize", "h", "o", request.into(), total)
    }

    fn wait_status(store: &Store, id: &str, status: &str) -> JobRow {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            let job = store.job(id).unwrap().unwrap();
            if job.status == status {
                return job;
            }
            assert!(Instant::now() < deadline, "{id} stuck in {}", job.status);
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    #[test]
    fn jobs_end_in_the_status_their_run_gives_and_the_queue_limit_holds() {
        let dir = tempfile::tempdir().unwrap();
        let store = Arc::new(Store::open(dir.path()).unwrap());
        let queue = JobQueue::start(Arc::clone(&store), Arc::new(Counter), 1, 3).unwrap();
        queue.submit(row("slow", "", 50)).unwrap();
        wait_status(&store, "slow", "running");
        queue.submit(row("ok", "", 3)).unwrap();
        queue.submit(row("fail", "fail", 1)).unwrap();
        queue.submit(row("panic", "panic", 1)).unwrap();
        assert!(matches!(
            queue.submit(row("over", "", 1)),
            Err(SubmitError::QueueFull { max_queued: 3 })
        ));
        assert_eq!(queue.cancel("slow").unwrap(), CancelOutcome::Requested);
        assert_eq!(wait_status(&store, "slow", "cancelled").attempts, 1);
        let ok = wait_status(&store, "ok", "succeeded");
        assert_eq!((ok.progress_done, ok.progress_total), (3, 3));
        assert_eq!(store.job_result("ok").unwrap().unwrap(), "{\"counted\": 3}");
        assert_eq!(
            wait_status(&store, "fail", "failed").error.as_deref(),
            Some("bad")
        );
        assert!(
            wait_status(&store, "panic", "failed")
                .error
                .unwrap()
                .contains("panicked")
        );
        assert_eq!(queue.cancel("ok").unwrap(), CancelOutcome::NotActive);
        queue.shutdown(Duration::from_secs(10));
    }

    #[test]
    fn shutdown_interrupts_running_jobs_and_the_next_start_finishes_them() {
        let dir = tempfile::tempdir().unwrap();
        let store = Arc::new(Store::open(dir.path()).unwrap());
        let queue = JobQueue::start(Arc::clone(&store), Arc::new(Counter), 1, 10).unwrap();
        queue.submit(row("long", "", 150)).unwrap();
        queue.submit(row("next", "", 2)).unwrap();
        wait_status(&store, "long", "running");
        queue.shutdown(Duration::from_secs(10));
        assert!(matches!(
            queue.submit(row("late", "", 1)),
            Err(SubmitError::ShuttingDown)
        ));
        let long = store.job("long").unwrap().unwrap();
        assert_eq!(
            (long.status.as_str(), long.interruptions),
            ("interrupted", 1)
        );
        assert_eq!(store.job("next").unwrap().unwrap().status, "queued");
        drop(queue);

        let queue = JobQueue::start(Arc::clone(&store), Arc::new(Counter), 1, 10).unwrap();
        let long = wait_status(&store, "long", "succeeded");
        assert_eq!((long.attempts, long.interruptions), (2, 1));
        wait_status(&store, "next", "succeeded");
        queue.shutdown(Duration::from_secs(10));
    }

    /// A run past its time limit is stopped and failed with its progress, and the next job
    /// runs.
    #[test]
    fn a_run_past_its_time_limit_fails_with_its_progress() {
        let dir = tempfile::tempdir().unwrap();
        let store = Arc::new(Store::open(dir.path()).unwrap());
        let queue = JobQueue::start(Arc::clone(&store), Arc::new(Counter), 1, 10).unwrap();
        queue.submit(row("late", "hurry", 500)).unwrap();
        queue.submit(row("after", "", 2)).unwrap();
        let late = wait_status(&store, "late", "failed");
        let error = late.error.unwrap();
        assert!(error.contains("time limit of 0.2 s"), "{error}");
        // 10 ms a unit: stopped after about 20 of 500, with the progress it made.
        assert!(
            late.progress_done > 0 && late.progress_done < 100,
            "{}",
            late.progress_done
        );
        assert!(error.contains(&format!("at {} of 500", late.progress_done)));
        wait_status(&store, "after", "succeeded");
        queue.shutdown(Duration::from_secs(10));
    }

    /// Shutdown waits at most its drain time for a run that does not check its flag, and
    /// stores it interrupted (to run again), not running (which the next start would count
    /// as a crash).
    #[test]
    fn shutdown_does_not_wait_past_its_drain_time() {
        let dir = tempfile::tempdir().unwrap();
        let store = Arc::new(Store::open(dir.path()).unwrap());
        let queue = JobQueue::start(Arc::clone(&store), Arc::new(Counter), 1, 10).unwrap();
        queue.submit(row("stubborn", "stubborn", 1)).unwrap();
        wait_status(&store, "stubborn", "running");
        let start = Instant::now();
        queue.shutdown(Duration::from_millis(200));
        assert!(
            start.elapsed() < Duration::from_secs(2),
            "{:?}",
            start.elapsed()
        );
        let job = store.job("stubborn").unwrap().unwrap();
        assert_eq!((job.status.as_str(), job.interruptions), ("interrupted", 1));
        assert_eq!(queue.running(), 1, "the stubborn run is still going");
        // When it finally returns, its worker stores nothing more.
        std::thread::sleep(Duration::from_secs(3));
        let job = store.job("stubborn").unwrap().unwrap();
        assert_eq!((job.status.as_str(), job.interruptions), ("interrupted", 1));
    }
}
