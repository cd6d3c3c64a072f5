//! Each job in a process of its own. `holdfast serve` runs a job by starting
//! `holdfast job-child`, which reads the job from its stdin, runs it with every core and
//! writes its progress and its end to stdout as JSON lines. Whatever the library does on some
//! input no bound foresaw (an abort, a stack overflow, an allocation the memory limit refuses),
//! the child dies and the job fails with the reason; the server, its other jobs and its
//! clients carry on.
//!
//! Parent to child (stdin): one [`ChildJob`] line, then `cancel` lines; the end of stdin (the
//! server gone) cancels too, so a child never outlives its server's interest in it. Child to
//! parent (stdout): [`ChildMessage`] lines. The child reads the store but never writes it.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::error::{ErrorKind, HoldfastError, Result};

use super::Limits;
use super::metrics::Metrics;
use super::queue::Progress;
use super::work::Runner;
use crate::jobs::catalog::Catalog;
use crate::jobs::request::RunCounts;
use crate::store::{JobRow, Store, StoreLocation};

/// The subcommand of the holdfast binary that runs one job.
pub const CHILD_COMMAND: &str = "job-child";

/// How often the child reports a change of progress, and the parent looks for a cancellation.
const POLL: Duration = Duration::from_millis(50);

/// How to start a job's process.
#[derive(Debug, Clone)]
pub struct Isolation {
    /// The holdfast binary.
    pub program: PathBuf,
    /// The service's data dir (the child reads uploads there).
    pub data_dir: PathBuf,
    /// The service's store (the child reads the uploads' rows there).
    pub store: StoreLocation,
    /// The built-ins.
    pub fixtures_dir: PathBuf,
    /// The child's address-space limit (bytes); `None`: unlimited.
    pub max_memory_bytes: Option<u64>,
}

/// What the child is to run.
#[derive(Debug, Serialize, Deserialize)]
struct ChildJob {
    data_dir: PathBuf,
    store: StoreLocation,
    fixtures_dir: PathBuf,
    limits: Limits,
    job: JobRow,
    max_memory_bytes: Option<u64>,
}

/// A line the child writes.
#[derive(Debug, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum ChildMessage {
    /// Progress changed.
    Progress {
        done: u64,
        total: u64,
        phase: String,
    },
    /// The run ended with its result document.
    Finished { result: String, counts: RunCounts },
    /// The run ended with an error (a cancellation among them).
    Failed { error: HoldfastError },
}

/// The `&'static` phase names [`Progress`] keeps, from a child's message.
fn known_phase(phase: &str) -> &'static str {
    match phase {
        "synthesize" => "synthesize",
        "validate" => "validate",
        _ => "",
    }
}

fn spawn_error(program: &Path, e: &std::io::Error) -> HoldfastError {
    HoldfastError::new(
        ErrorKind::Io,
        format!("cannot start the job's process {}: {e}", program.display()),
    )
}

/// Why a child ended without its last message, as the job's failure.
fn died(status: Option<ExitStatus>, memory: Option<u64>) -> HoldfastError {
    let how = match status {
        None => "it could not be waited for".to_string(),
        Some(status) => {
            #[cfg(unix)]
            let signal = std::os::unix::process::ExitStatusExt::signal(&status);
            #[cfg(not(unix))]
            let signal: Option<i32> = None;
            match signal {
                Some(6) => "aborted (SIGABRT)".to_string(),
                Some(9) => "killed (SIGKILL)".to_string(),
                Some(11) => "crashed (SIGSEGV)".to_string(),
                Some(s) => format!("killed by signal {s}"),
                None => format!("exit status {}", status.code().unwrap_or(-1)),
            }
        }
    };
    let limit = memory.map_or_else(String::new, |b| {
        format!(", running out of its {} MiB memory limit", b >> 20)
    });
    HoldfastError::new(
        ErrorKind::Crashed,
        format!(
            "the job's process ended without a result: {how} (an abort, a stack overflow{limit}, \
             or a kill); the server is unaffected and the job is not run again"
        ),
    )
}

impl Isolation {
    /// Runs `job` in a child process, reporting its progress into `progress` and forwarding
    /// `cancel`.
    pub fn run(
        &self,
        job: &JobRow,
        limits: &Limits,
        progress: &Progress,
        cancel: &AtomicBool,
    ) -> Result<(String, RunCounts)> {
        let mut child = Command::new(&self.program)
            .arg(CHILD_COMMAND)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| spawn_error(&self.program, &e))?;
        let (Some(mut stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
            let _ = child.kill();
            let _ = child.wait();
            return Err(HoldfastError::new(
                ErrorKind::Io,
                "the job's process has no pipes",
            ));
        };
        let order = ChildJob {
            data_dir: self.data_dir.clone(),
            store: self.store.clone(),
            fixtures_dir: self.fixtures_dir.clone(),
            limits: limits.clone(),
            job: job.clone(),
            max_memory_bytes: self.max_memory_bytes,
        };
        let line = serde_json::to_string(&order).expect("jobs serialise");
        // A child that died at once shows as a closed pipe here and as its status below.
        let _ = writeln!(stdin, "{line}").and_then(|()| stdin.flush());
        let ended = AtomicBool::new(false);
        let mut outcome = None;
        std::thread::scope(|scope| {
            scope.spawn(|| {
                while !ended.load(Ordering::Relaxed) {
                    if cancel.load(Ordering::Relaxed) {
                        let _ = writeln!(stdin, "cancel").and_then(|()| stdin.flush());
                        break;
                    }
                    std::thread::sleep(POLL);
                }
                // Dropping stdin (here, or when the scope ends) is the child's end of input.
                drop(stdin);
            });
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                match serde_json::from_str::<ChildMessage>(&line) {
                    Ok(ChildMessage::Progress { done, total, phase }) => {
                        progress.phase(known_phase(&phase));
                        progress.set(done, total);
                    }
                    Ok(ChildMessage::Finished { result, counts }) => {
                        outcome = Some(Ok((result, counts)));
                    }
                    Ok(ChildMessage::Failed { error }) => outcome = Some(Err(error)),
                    Err(e) => tracing::warn!(error = %e, "unreadable line from a job's process"),
                }
            }
            ended.store(true, Ordering::Relaxed);
        });
        let status = child.wait().ok();
        outcome.unwrap_or_else(|| Err(died(status, self.max_memory_bytes)))
    }
}

fn write_message(message: &ChildMessage) -> bool {
    let line = serde_json::to_string(message).expect("messages serialise");
    let mut out = std::io::stdout().lock();
    writeln!(out, "{line}").and_then(|()| out.flush()).is_ok()
}

/// The child's side (`holdfast job-child`): reads its job from stdin, runs it, writes its
/// progress and end to stdout. Returns the process's exit code.
pub fn run_child() -> i32 {
    // Stdin's buffer is the process's: what this read takes beyond the first line, the
    // thread below reads next.
    let mut first = String::new();
    let order: ChildJob = match std::io::stdin().read_line(&mut first) {
        Ok(n) if n > 0 => match serde_json::from_str(&first) {
            Ok(order) => order,
            Err(e) => {
                eprintln!("{CHILD_COMMAND}: unreadable job: {e}");
                return 2;
            }
        },
        _ => {
            eprintln!("{CHILD_COMMAND}: no job on stdin");
            return 2;
        }
    };
    #[cfg(unix)]
    if let Some(bytes) = order.max_memory_bytes
        && let Err(e) = rlimit::setrlimit(rlimit::Resource::AS, bytes, bytes)
    {
        eprintln!("{CHILD_COMMAND}: cannot limit memory: {e}");
        return 2;
    }
    let cancel = Arc::new(AtomicBool::new(false));
    {
        let cancel = Arc::clone(&cancel);
        // The rest of stdin: `cancel`, or its end when the server is gone.
        std::thread::spawn(move || {
            for line in std::io::stdin().lines() {
                match line {
                    Ok(l) if l.trim() == "cancel" => break,
                    Ok(_) => continue,
                    Err(_) => break,
                }
            }
            cancel.store(true, Ordering::Relaxed);
        });
    }
    let outcome = run_order(&order, &cancel);
    let message = match outcome {
        Ok((result, counts)) => ChildMessage::Finished { result, counts },
        Err(error) => ChildMessage::Failed { error },
    };
    if write_message(&message) { 0 } else { 1 }
}

fn run_order(order: &ChildJob, cancel: &AtomicBool) -> Result<(String, RunCounts)> {
    let store = Arc::new(Store::open_at(&order.store, &order.data_dir)?);
    let runner = Runner {
        catalog: Arc::new(Catalog::new(store, &order.fixtures_dir)),
        metrics: Arc::new(Metrics::default()),
        limits: order.limits.clone(),
        isolation: None,
        chunked: false,
    };
    let progress = Progress::default();
    let finished = AtomicBool::new(false);
    std::thread::scope(|scope| {
        scope.spawn(|| {
            let mut last = None;
            loop {
                // Read before reporting, so that the last report follows the run's end.
                let stop = finished.load(Ordering::Acquire);
                let now = progress.get();
                if last != Some(now) {
                    let (done, total, phase) = now;
                    let message = ChildMessage::Progress {
                        done,
                        total,
                        phase: phase.to_string(),
                    };
                    if !write_message(&message) {
                        // The server is gone: stop.
                        cancel.store(true, Ordering::Relaxed);
                    }
                    last = Some(now);
                }
                if stop {
                    break;
                }
                std::thread::sleep(POLL);
            }
        });
        let outcome = runner.execute(&order.job, &progress, cancel);
        // Release: the reporter that sees it also sees the run's last progress.
        finished.store(true, Ordering::Release);
        outcome
    })
}
