//! `holdfast fuzz`: a fuzzing harness on the stable toolchain (no cargo-fuzz, no nightly, no
//! external engine). Each target's parser gets mutated inputs from a seed corpus (the
//! fixtures, the shared reference hands when present, small inputs written in
//! [`targets`]) through the entry points and bounds the service applies to a client's input.
//!
//! Each target's campaign runs in a child process (this binary again, with a hidden flag)
//! under an address-space limit, so that an allocation bomb or a stack overflow ends the
//! child, not the campaign or the machine. Before each execution the child writes the input
//! and its index to `<crashes-dir>/.inflight-<target>`; when the child dies by a signal the
//! parent saves that input as an abort and starts a new child at the next index (inputs are
//! a function of seed and index, see [`mutate`]). A panic is caught in the child (the panic
//! hook only records it), and its input and backtrace are saved. An execution running past
//! `--timeout-s` ends the child the same way and counts as a timeout.
//!
//! Not coverage-guided: without compiler instrumentation on stable, every input is a fresh
//! stack of mutations of one seed, picked by the seed's size (small seeds more often).
//!
//! Run campaigns on both builds: the release build is what the service runs, and the dev
//! build's overflow checks turn arithmetic that wraps silently in release into panics (the
//! weld's cell overflow and tobj's index arithmetic were found that way, at nearly the
//! release build's rate since the dependencies are optimised in dev too).

pub mod mutate;
pub mod targets;

use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom, Write};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::error::{ErrorKind, HoldfastError, Result};

use mutate::Mutator;
use targets::{CorpusDirs, FuzzTarget, Harness};

/// Exit code of `holdfast fuzz` when any execution panicked, aborted or timed out.
pub const EXIT_FINDINGS: i32 = 1;

/// Exit code of a child whose execution ran past `--timeout-s`.
const EXIT_TIMEOUT: i32 = 86;

/// Most children a target's campaign starts after aborts and timeouts before it stops.
const MAX_RESTARTS: u32 = 32;

/// Most inputs one child saves for panics caught inside the library (they are counted all).
const MAX_SAVED_CAUGHT: u64 = 32;

/// Most inputs one child saves for panics that escaped (they are counted all).
const MAX_SAVED_PANICS: u64 = 256;

/// Largest input the mutator grows (unless its seed is larger, then twice the seed): far
/// below the service's 64 MiB body limit, so that executions stay comparable in cost.
const MAX_INPUT_BYTES: usize = 512 << 10;

/// Stack of the thread that runs the executions: tokio's blocking threads, where the service
/// parses uploads, get 2 MiB, so a recursion that overflows there overflows here.
const EXEC_STACK_BYTES: usize = 2 << 20;

/// Arguments of `holdfast fuzz`.
#[derive(Debug, Clone, clap::Args)]
pub struct FuzzArgs {
    /// The parser to fuzz, or `all` (each in turn).
    #[arg(long, value_enum, default_value = "all")]
    pub target: FuzzTarget,
    /// Executions per target.
    #[arg(long, default_value_t = 10_000)]
    pub execs: u64,
    /// Campaign seed: same seed, same inputs.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Index of the first input (with `--execs 1`, reproduces one input of a campaign).
    #[arg(long, default_value_t = 0)]
    pub start: u64,
    /// Where inputs that panicked, aborted or timed out are saved (with a `.txt` beside each
    /// panic giving its message and backtrace).
    #[arg(long, default_value = "fuzz-crashes")]
    pub crashes_dir: PathBuf,
    /// An execution running longer than this (s) ends its child and counts as a timeout.
    #[arg(long, default_value_t = 60.0)]
    pub timeout_s: f64,
    /// Address-space limit of each child (MiB): an allocation past it aborts the child.
    #[arg(long, default_value_t = 4096)]
    pub memory_limit_mib: u64,
    /// The fixtures directory (`hands/`, `objects/`); default as for `serve`.
    #[arg(long)]
    pub fixtures: Option<PathBuf>,
    /// Directory of the shared reference hands (their MJCFs join the mjcf corpus); skipped
    /// when absent.
    #[arg(long, default_value = "../shared/hands")]
    pub shared_hands: PathBuf,
    /// Run one file through `--target` in this process and print how it ended (a panic is
    /// not caught: it prints its message and the process fails).
    #[arg(long)]
    pub replay: Option<PathBuf>,
    /// Run the campaign in this process: the child side of the parent's campaign.
    #[arg(long, hide = true)]
    pub child: bool,
    /// `KIND:INDEX`: input INDEX runs a fault instead of the target (`panic`, `abort`, `hang`,
    /// `oom`, `stack`), so that the tests can see each kind of finding caught and saved.
    #[arg(long, hide = true, value_parser = parse_fault)]
    pub inject: Option<Fault>,
}

/// A fault `--inject` runs in place of one execution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fault {
    kind: FaultKind,
    index: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FaultKind {
    Panic,
    Abort,
    Hang,
    Oom,
    Stack,
}

fn parse_fault(text: &str) -> std::result::Result<Fault, String> {
    let (kind, index) = text
        .split_once(':')
        .ok_or_else(|| format!("'{text}' is not KIND:INDEX"))?;
    let kind = match kind {
        "panic" => FaultKind::Panic,
        "abort" => FaultKind::Abort,
        "hang" => FaultKind::Hang,
        "oom" => FaultKind::Oom,
        "stack" => FaultKind::Stack,
        other => return Err(format!("unknown fault '{other}'")),
    };
    let index = index.parse().map_err(|e| format!("fault index: {e}"))?;
    Ok(Fault { kind, index })
}

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = match self.kind {
            FaultKind::Panic => "panic",
            FaultKind::Abort => "abort",
            FaultKind::Hang => "hang",
            FaultKind::Oom => "oom",
            FaultKind::Stack => "stack",
        };
        write!(f, "{kind}:{}", self.index)
    }
}

/// Recurses until the stack overflows (the `stack` fault).
fn overflow_stack(depth: u64) -> u64 {
    let frame = std::hint::black_box([depth as u8; 4096]);
    if depth == u64::MAX {
        return 0;
    }
    overflow_stack(depth + 1) + u64::from(frame[17])
}

impl Fault {
    /// Runs the fault; returns only for kinds that do not end the execution otherwise.
    fn run(self, memory_limit_mib: u64) -> Result<()> {
        match self.kind {
            FaultKind::Panic => panic!("injected panic at input {}", self.index),
            FaultKind::Abort => std::process::abort(),
            FaultKind::Hang => loop {
                std::thread::sleep(std::time::Duration::from_secs(1));
            },
            FaultKind::Oom => {
                let bytes = (memory_limit_mib as usize + 1) << 20;
                std::hint::black_box(vec![1u8; bytes]);
                Ok(())
            }
            FaultKind::Stack => {
                std::hint::black_box(overflow_stack(0));
                Ok(())
            }
        }
    }
}

/// One target's line of the report.
#[derive(Debug, Clone, Default, Serialize)]
pub struct TargetReport {
    /// Target name.
    pub target: String,
    /// Executions run.
    pub execs: u64,
    /// Wall time (s), child start-ups included.
    pub seconds: f64,
    /// `execs / seconds`.
    pub execs_per_second: f64,
    /// Executions that panicked (findings).
    pub panics: u64,
    /// Executions that killed their child by a signal (findings).
    pub aborts: u64,
    /// Executions that ran past `--timeout-s` (findings).
    pub timeouts: u64,
    /// Executions refused with an error (the expected answer to most inputs).
    pub errors: u64,
    /// Executions that were accepted.
    pub ok: u64,
    /// The errors by kind (`parse`, `invalid_mesh`, ...): how far into the loaders the
    /// inputs got. Those of a child that died are not in it.
    pub errors_by_kind: BTreeMap<String, u64>,
    /// Executions during which a third-party parser panicked and the loader's guard turned
    /// the panic into an error (not findings: the guard is the design; listed to watch).
    pub caught_panics: u64,
    /// Where each panic (by file:line) happened and how often.
    pub panic_sites: BTreeMap<String, u64>,
    /// The same for the caught panics.
    pub caught_panic_sites: BTreeMap<String, u64>,
    /// Saved inputs of the findings.
    pub crashes: Vec<String>,
    /// The seed inputs (file paths, or names of those written in code).
    pub corpus: Vec<String>,
}

/// What a child reports on stdout when its campaign ends normally.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct ChildReport {
    execs: u64,
    ok: u64,
    errors: u64,
    errors_by_kind: BTreeMap<String, u64>,
    panics: u64,
    caught_panics: u64,
    panic_sites: BTreeMap<String, u64>,
    caught_panic_sites: BTreeMap<String, u64>,
    crashes: Vec<String>,
    corpus: Vec<String>,
}

/// Runs `holdfast fuzz`; returns the exit code (0, [`EXIT_FINDINGS`], or 2 for bad input).
pub fn fuzz(args: &FuzzArgs) -> i32 {
    let outcome = if args.child {
        child(args).map(|report| {
            println!(
                "{}",
                serde_json::to_string(&report).expect("reports serialise")
            );
            0
        })
    } else if let Some(file) = &args.replay {
        replay(args, file)
    } else {
        campaign(args)
    };
    outcome.unwrap_or_else(|e| {
        eprintln!("{}", e.to_json());
        super::EXIT_BAD_INPUT
    })
}

fn corpus_dirs(args: &FuzzArgs) -> CorpusDirs {
    CorpusDirs {
        fixtures: args
            .fixtures
            .clone()
            .unwrap_or_else(super::default_fixtures_dir),
        shared_hands: args.shared_hands.clone(),
    }
}

fn invalid(message: impl Into<String>) -> HoldfastError {
    HoldfastError::new(ErrorKind::InvalidArgument, message)
}

/// A scratch directory of this process, removed when dropped.
struct WorkDir(PathBuf);

impl WorkDir {
    fn new(target: FuzzTarget) -> Result<WorkDir> {
        let dir = std::env::temp_dir().join(format!(
            "holdfast-fuzz-{}-{}",
            target.name(),
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).map_err(|e| HoldfastError::io(&dir, &e))?;
        Ok(WorkDir(dir))
    }
}

impl Drop for WorkDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `--replay FILE`: one input through the target, panics not caught.
fn replay(args: &FuzzArgs, file: &Path) -> Result<i32> {
    let target = single(args.target)?;
    let input = std::fs::read(file).map_err(|e| HoldfastError::io(file, &e))?;
    let work = WorkDir::new(target)?;
    let harness = Harness::new(target, &corpus_dirs(args), &work.0)?;
    let doc = match harness.run(&input) {
        Ok(()) => serde_json::json!({"target": target.name(), "outcome": "ok"}),
        Err(e) => serde_json::json!({
            "target": target.name(), "outcome": "error", "error": e.to_json()["error"],
        }),
    };
    println!("{}", serde_json::to_string_pretty(&doc).expect("JSON"));
    Ok(0)
}

fn single(target: FuzzTarget) -> Result<FuzzTarget> {
    if target == FuzzTarget::All {
        return Err(invalid("this needs one --target, not all"));
    }
    Ok(target)
}

// ---------------------------------------------------------------- parent

/// Runs every target's campaign in a child, prints the report, and gives the exit code.
fn campaign(args: &FuzzArgs) -> Result<i32> {
    std::fs::create_dir_all(&args.crashes_dir)
        .map_err(|e| HoldfastError::io(&args.crashes_dir, &e))?;
    let mut reports = Vec::new();
    for target in args.target.expand() {
        let report = run_target(args, target)?;
        eprintln!(
            "fuzz {}: {} execs in {:.1} s ({:.0}/s), {} panics, {} aborts, {} timeouts",
            report.target,
            report.execs,
            report.seconds,
            report.execs_per_second,
            report.panics,
            report.aborts,
            report.timeouts
        );
        reports.push(report);
    }
    let findings = reports.iter().any(|r| r.panics + r.aborts + r.timeouts > 0);
    let doc = serde_json::json!({ "targets": reports });
    println!("{}", serde_json::to_string_pretty(&doc).expect("JSON"));
    Ok(if findings { EXIT_FINDINGS } else { 0 })
}

/// The file a child writes each input to before running it.
fn inflight_path(crashes_dir: &Path, target: FuzzTarget) -> PathBuf {
    crashes_dir.join(format!(".inflight-{}", target.name()))
}

/// The counters a child writes before each input: the input's index, then what the inputs
/// before it gave.
const INFLIGHT_FIELDS: usize = 5;

/// One target's campaign: children until every execution ran (or too many died).
fn run_target(args: &FuzzArgs, target: FuzzTarget) -> Result<TargetReport> {
    let started = Instant::now();
    let exe = std::env::current_exe().map_err(|e| invalid(format!("no current binary: {e}")))?;
    let inflight = inflight_path(&args.crashes_dir, target);
    let end = args.start.saturating_add(args.execs);
    let mut next = args.start;
    let mut report = TargetReport {
        target: target.name().into(),
        ..TargetReport::default()
    };
    let mut restarts = 0;
    while next < end {
        let _ = std::fs::remove_file(&inflight);
        let mut command = Command::new(&exe);
        command
            .arg("fuzz")
            .args(["--target", target.name()])
            .args(["--execs", &(end - next).to_string()])
            .args(["--start", &next.to_string()])
            .args(["--seed", &args.seed.to_string()])
            .arg("--crashes-dir")
            .arg(&args.crashes_dir)
            .args(["--timeout-s", &args.timeout_s.to_string()])
            .args(["--memory-limit-mib", &args.memory_limit_mib.to_string()])
            .arg("--shared-hands")
            .arg(&args.shared_hands)
            .arg("--child")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        if let Some(fixtures) = &args.fixtures {
            command.arg("--fixtures").arg(fixtures);
        }
        if let Some(fault) = args.inject {
            command.arg("--inject").arg(fault.to_string());
        }
        let output = command
            .output()
            .map_err(|e| invalid(format!("cannot start the fuzz child: {e}")))?;
        if output.status.success() {
            let text = String::from_utf8_lossy(&output.stdout);
            let line = text.lines().rev().find(|l| !l.trim().is_empty());
            let child: ChildReport =
                line.and_then(|l| serde_json::from_str(l).ok())
                    .ok_or_else(|| {
                        invalid(format!(
                            "the fuzz child of {} reported nothing",
                            target.name()
                        ))
                    })?;
            add(&mut report, &child);
            break;
        }
        let died = died_by(&output.status);
        let Some(kind) = died else {
            return Err(invalid(format!(
                "the fuzz child of {} failed ({}); see its error above",
                target.name(),
                output.status
            )));
        };
        let (index, counters, input) = read_inflight(&inflight).ok_or_else(|| {
            invalid(format!(
                "the fuzz child of {} died ({}) before its first input",
                target.name(),
                output.status
            ))
        })?;
        let saved = save_input(&args.crashes_dir, target, kind, args.seed, index, &input)?;
        eprintln!(
            "fuzz {}: input {index} {} the child ({}); saved as {}",
            target.name(),
            if kind == "timeout" {
                "timed out"
            } else {
                "killed"
            },
            output.status,
            saved.display()
        );
        let [ok, errors, panics, caught, _] = counters;
        let before = ChildReport {
            execs: index - next + 1,
            ok,
            errors,
            panics,
            caught_panics: caught,
            crashes: saved_between(&args.crashes_dir, target, args.seed, next, index),
            ..ChildReport::default()
        };
        add(&mut report, &before);
        if kind == "timeout" {
            report.timeouts += 1;
        } else {
            report.aborts += 1;
        }
        report.crashes.push(saved.display().to_string());
        next = index + 1;
        restarts += 1;
        if restarts >= MAX_RESTARTS {
            eprintln!(
                "fuzz {}: stopping after {restarts} aborts and timeouts",
                target.name()
            );
            break;
        }
    }
    let _ = std::fs::remove_file(&inflight);
    report.seconds = started.elapsed().as_secs_f64();
    report.execs_per_second = report.execs as f64 / report.seconds.max(1e-9);
    Ok(report)
}

fn add(report: &mut TargetReport, child: &ChildReport) {
    report.execs += child.execs;
    report.ok += child.ok;
    report.errors += child.errors;
    report.panics += child.panics;
    report.caught_panics += child.caught_panics;
    for (kind, n) in &child.errors_by_kind {
        *report.errors_by_kind.entry(kind.clone()).or_default() += n;
    }
    for (site, n) in &child.panic_sites {
        *report.panic_sites.entry(site.clone()).or_default() += n;
    }
    for (site, n) in &child.caught_panic_sites {
        *report.caught_panic_sites.entry(site.clone()).or_default() += n;
    }
    report.crashes.extend(child.crashes.iter().cloned());
    if report.corpus.is_empty() {
        report.corpus = child.corpus.clone();
    }
}

/// `"abort"` for a child killed by a signal, `"timeout"` for one its watchdog ended, `None`
/// for an ordinary failure.
fn died_by(status: &std::process::ExitStatus) -> Option<&'static str> {
    if status.code() == Some(EXIT_TIMEOUT) {
        return Some("timeout");
    }
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        if status.signal().is_some() {
            return Some("abort");
        }
    }
    None
}

fn read_inflight(path: &Path) -> Option<(u64, [u64; INFLIGHT_FIELDS], Vec<u8>)> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .ok()?
        .read_to_end(&mut bytes)
        .ok()?;
    let header = 8 * (INFLIGHT_FIELDS + 1);
    if bytes.len() < header {
        return None;
    }
    let word = |k: usize| u64::from_le_bytes(bytes[8 * k..8 * k + 8].try_into().expect("8 bytes"));
    let counters = std::array::from_fn(|k| word(k + 1));
    Some((word(0), counters, bytes[header..].to_vec()))
}

/// The saved panics of inputs `from..to` of a campaign (those of a child that died later).
fn saved_between(dir: &Path, target: FuzzTarget, seed: u64, from: u64, to: u64) -> Vec<String> {
    let prefix = format!("{}-panic-s{seed}-i", target.name());
    let mut found: Vec<(u64, String)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let index: u64 = name
                .strip_prefix(&prefix)?
                .split('.')
                .next()?
                .parse()
                .ok()?;
            let is_input = !name.ends_with(".txt");
            (is_input && (from..to).contains(&index))
                .then(|| (index, e.path().display().to_string()))
        })
        .collect();
    found.sort();
    found.into_iter().map(|(_, p)| p).collect()
}

/// Saves `input` as `<target>-<kind>-s<seed>-i<index>.<ext>` in `dir`.
fn save_input(
    dir: &Path,
    target: FuzzTarget,
    kind: &str,
    seed: u64,
    index: u64,
    input: &[u8],
) -> Result<PathBuf> {
    let path = dir.join(format!(
        "{}-{kind}-s{seed}-i{index}.{}",
        target.name(),
        target.extension()
    ));
    std::fs::write(&path, input).map_err(|e| HoldfastError::io(&path, &e))?;
    Ok(path)
}

// ---------------------------------------------------------------- child

/// What the panic hook saw during the current execution.
struct PanicNote {
    site: String,
    message: String,
    backtrace: std::backtrace::Backtrace,
}

/// The last panic of the current execution (the hook runs on whichever thread panicked).
static PANIC: Mutex<Option<PanicNote>> = Mutex::new(None);

fn take_panic() -> Option<PanicNote> {
    PANIC.lock().unwrap_or_else(|p| p.into_inner()).take()
}

/// Records panics instead of printing them: most executions of a third-party parser that
/// panics are caught and turned into errors, and their messages would flood the terminal.
fn silence_panics() {
    std::panic::set_hook(Box::new(|info| {
        let site = info
            .location()
            .map(|l| format!("{}:{}", l.file(), l.line()))
            .unwrap_or_else(|| "unknown".into());
        let payload = info.payload();
        let message = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "(a non-string payload)".into());
        // The last panic wins: one that escapes an execution comes after any caught in it.
        *PANIC.lock().unwrap_or_else(|p| p.into_inner()) = Some(PanicNote {
            site,
            message,
            // Unresolved until a finding is saved: symbolising costs milliseconds.
            backtrace: std::backtrace::Backtrace::force_capture(),
        });
    }));
}

/// Bounds the child's address space so that an allocation bomb aborts the child.
fn limit_memory(mib: u64) -> Result<()> {
    #[cfg(unix)]
    {
        let bytes = mib.saturating_mul(1 << 20);
        rlimit::setrlimit(rlimit::Resource::AS, bytes, bytes)
            .map_err(|e| invalid(format!("cannot limit the address space: {e}")))?;
    }
    #[cfg(not(unix))]
    let _ = mib;
    Ok(())
}

/// The input and counters written before each execution, where the parent finds them if
/// the child dies.
struct Inflight {
    file: std::fs::File,
    buffer: Vec<u8>,
}

impl Inflight {
    fn create(path: &Path) -> Result<Inflight> {
        let file = std::fs::File::create(path).map_err(|e| HoldfastError::io(path, &e))?;
        Ok(Inflight {
            file,
            buffer: Vec::new(),
        })
    }

    /// Writes (in the page cache, which outlives the process) the header and the input.
    fn record(&mut self, index: u64, counters: [u64; INFLIGHT_FIELDS], input: &[u8]) {
        self.buffer.clear();
        self.buffer.extend_from_slice(&index.to_le_bytes());
        for c in counters {
            self.buffer.extend_from_slice(&c.to_le_bytes());
        }
        self.buffer.extend_from_slice(input);
        let written = self
            .file
            .seek(SeekFrom::Start(0))
            .and_then(|_| self.file.write_all(&self.buffer))
            .and_then(|()| self.file.set_len(self.buffer.len() as u64));
        if let Err(e) = written {
            eprintln!("fuzz: cannot record the input in flight: {e}");
        }
    }
}

/// Ends the child when one execution runs past the timeout; its input is on disk already.
struct Watchdog {
    /// Milliseconds since `epoch` when the current execution started; 0 between executions.
    started_ms: Arc<AtomicU64>,
    index: Arc<AtomicU64>,
    epoch: Instant,
}

impl Watchdog {
    fn start(timeout_s: f64, target: FuzzTarget) -> Watchdog {
        let started_ms = Arc::new(AtomicU64::new(0));
        let index = Arc::new(AtomicU64::new(0));
        let epoch = Instant::now();
        let (started, at) = (Arc::clone(&started_ms), Arc::clone(&index));
        let limit_ms = (timeout_s.max(0.001) * 1000.0) as u64;
        std::thread::spawn(move || {
            loop {
                std::thread::sleep(std::time::Duration::from_millis(100));
                let s = started.load(Ordering::Acquire);
                let now = epoch.elapsed().as_millis() as u64 + 1;
                if s != 0 && now.saturating_sub(s) > limit_ms {
                    eprintln!(
                        "fuzz {}: input {} ran longer than {timeout_s} s",
                        target.name(),
                        at.load(Ordering::Acquire)
                    );
                    std::process::exit(EXIT_TIMEOUT);
                }
            }
        });
        Watchdog {
            started_ms,
            index,
            epoch,
        }
    }

    fn begin(&self, index: u64) {
        self.index.store(index, Ordering::Release);
        let now = self.epoch.elapsed().as_millis() as u64 + 1;
        self.started_ms.store(now, Ordering::Release);
    }

    fn end(&self) {
        self.started_ms.store(0, Ordering::Release);
    }
}

/// The child's campaign: `--execs` inputs from `--start`, each caught and counted.
fn child(args: &FuzzArgs) -> Result<ChildReport> {
    let target = single(args.target)?;
    limit_memory(args.memory_limit_mib)?;
    std::fs::create_dir_all(&args.crashes_dir)
        .map_err(|e| HoldfastError::io(&args.crashes_dir, &e))?;
    let dirs = corpus_dirs(args);
    let work = WorkDir::new(target)?;
    let harness = Harness::new(target, &dirs, &work.0)?;
    let mutator = Mutator::new(
        targets::corpus(target, &dirs)?,
        args.seed,
        target.salt(),
        MAX_INPUT_BYTES,
    );
    let mut inflight = Inflight::create(&inflight_path(&args.crashes_dir, target))?;
    let watchdog = Watchdog::start(args.timeout_s, target);
    silence_panics();
    let report = std::thread::scope(|scope| {
        std::thread::Builder::new()
            .name(format!("fuzz-{}", target.name()))
            .stack_size(EXEC_STACK_BYTES)
            .spawn_scoped(scope, || {
                let mut report = ChildReport {
                    corpus: mutator.corpus().iter().map(|s| s.name.clone()).collect(),
                    ..ChildReport::default()
                };
                let end = args.start.saturating_add(args.execs);
                for index in args.start..end {
                    let (_, input) = mutator.input(index);
                    let counters = [
                        report.ok,
                        report.errors,
                        report.panics,
                        report.caught_panics,
                        0,
                    ];
                    inflight.record(index, counters, &input);
                    take_panic();
                    watchdog.begin(index);
                    let result = catch_unwind(AssertUnwindSafe(|| match args.inject {
                        Some(fault) if fault.index == index => fault.run(args.memory_limit_mib),
                        _ => harness.run(&input),
                    }));
                    watchdog.end();
                    report.execs += 1;
                    let note = take_panic();
                    match (result, note) {
                        (Err(_), note) => {
                            report.panics += 1;
                            let site = note.as_ref().map_or("unknown".into(), |n| n.site.clone());
                            *report.panic_sites.entry(site).or_default() += 1;
                            if report.panics <= MAX_SAVED_PANICS {
                                let saved =
                                    save_finding(args, target, "panic", index, &input, note);
                                report.crashes.push(saved);
                            }
                        }
                        (Ok(outcome), note) => {
                            match outcome {
                                Ok(()) => report.ok += 1,
                                Err(e) => {
                                    report.errors += 1;
                                    let kind = serde_json::to_value(e.kind)
                                        .ok()
                                        .and_then(|k| k.as_str().map(str::to_owned))
                                        .unwrap_or_default();
                                    *report.errors_by_kind.entry(kind).or_default() += 1;
                                }
                            }
                            if let Some(note) = note {
                                report.caught_panics += 1;
                                *report
                                    .caught_panic_sites
                                    .entry(note.site.clone())
                                    .or_default() += 1;
                                if report.caught_panics <= MAX_SAVED_CAUGHT {
                                    save_finding(args, target, "caught", index, &input, Some(note));
                                }
                            }
                        }
                    }
                }
                report
            })
            .map_err(|e| invalid(format!("cannot start the fuzz thread: {e}")))?
            .join()
            .map_err(|_| invalid("the fuzz thread panicked outside an execution"))
    })?;
    drop(harness);
    let _ = std::fs::remove_file(inflight_path(&args.crashes_dir, target));
    Ok(report)
}

/// Saves a panicking input and, beside it, its message, site and backtrace; gives its path.
fn save_finding(
    args: &FuzzArgs,
    target: FuzzTarget,
    kind: &str,
    index: u64,
    input: &[u8],
    note: Option<PanicNote>,
) -> String {
    match save_input(&args.crashes_dir, target, kind, args.seed, index, input) {
        Ok(path) => {
            if let Some(note) = note {
                let text = format!(
                    "{} input {index} (seed {}): panicked at {}: {}\n\n{}\n",
                    target.name(),
                    args.seed,
                    note.site,
                    note.message,
                    note.backtrace
                );
                let _ = std::fs::write(path.with_extension("txt"), text);
            }
            path.display().to_string()
        }
        Err(e) => {
            eprintln!("fuzz: {}", e.message);
            String::new()
        }
    }
}
