//! CI's seeded slice of `holdfast fuzz` (the full campaign of 10⁶ executions per parser runs
//! outside CI), and the harness's own guarantees: each kind of finding (panic, abort, stack
//! overflow, allocation past the memory limit, hang) is counted, its input saved, and the
//! campaign goes on at the next input.

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;

const TARGETS: [&str; 8] = ["urdf", "mjcf", "obj", "stl", "ply", "grasps", "job", "npy"];

fn fuzz(crashes: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_holdfast"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .arg("fuzz")
        .arg("--crashes-dir")
        .arg(crashes)
        .args(args)
        .output()
        .expect("holdfast runs")
}

/// The report's line of each target, by name.
fn report(output: &Output) -> Vec<Value> {
    let doc: Value = serde_json::from_slice(&output.stdout).unwrap_or_else(|e| {
        panic!(
            "not a JSON report ({e}): {}\nstderr: {}",
            String::from_utf8_lossy(&output.stdout),
            String::from_utf8_lossy(&output.stderr)
        )
    });
    doc["targets"].as_array().expect("a targets list").clone()
}

fn count(line: &Value, key: &str) -> u64 {
    line[key]
        .as_u64()
        .unwrap_or_else(|| panic!("{key} in {line}"))
}

/// Every parser takes a seeded slice of mutated inputs without a panic, an abort or a hang,
/// and the inputs reach both outcomes (some accepted, most refused with an error).
#[test]
fn seeded_slice_of_every_parser_has_no_findings() {
    let crashes = tempfile::tempdir().unwrap();
    let execs: u64 = 1500;
    let output = fuzz(
        crashes.path(),
        &[
            "--target",
            "all",
            "--execs",
            &execs.to_string(),
            "--seed",
            "20",
        ],
    );
    let lines = report(&output);
    let names: Vec<&str> = lines
        .iter()
        .map(|l| l["target"].as_str().unwrap())
        .collect();
    assert_eq!(names, TARGETS);
    for line in &lines {
        assert_eq!(count(line, "execs"), execs, "{line}");
        for finding in ["panics", "aborts", "timeouts"] {
            assert_eq!(count(line, finding), 0, "{finding}: {line}");
        }
        assert_eq!(count(line, "ok") + count(line, "errors"), execs, "{line}");
        assert!(count(line, "ok") > 0, "no input was accepted: {line}");
        assert!(
            count(line, "errors") > execs / 4,
            "few inputs refused: {line}"
        );
        assert!(line["crashes"].as_array().unwrap().is_empty(), "{line}");
        // In this (dev) build, arithmetic overflow in a third-party parser panics and the
        // loader's guard turns it into an error; the loaders refuse such inputs first.
        assert_eq!(count(line, "caught_panics"), 0, "{line}");
    }
    assert!(output.status.success(), "{:?}", output.status);
}

/// Same seed, same inputs: two runs of a slice count the same outcomes; another seed differs.
#[test]
fn a_seed_reproduces_its_campaign() {
    let crashes = tempfile::tempdir().unwrap();
    let outcomes = |seed: &str| {
        let line = report(&fuzz(
            crashes.path(),
            &["--target", "job", "--execs", "400", "--seed", seed],
        ))[0]
            .clone();
        (count(&line, "ok"), count(&line, "errors"))
    };
    assert_eq!(outcomes("5"), outcomes("5"));
    assert_ne!(outcomes("5"), outcomes("6"));
}

/// Each kind of finding at input 3 of 8: counted, its input saved (the same bytes whichever
/// way the execution died), the exit code 1, and inputs 4..8 still run.
#[test]
fn findings_are_counted_saved_and_the_campaign_goes_on() {
    let crashes = tempfile::tempdir().unwrap();
    let mut saved = Vec::new();
    for (fault, key) in [
        ("panic", "panics"),
        ("abort", "aborts"),
        ("stack", "aborts"),
        ("oom", "aborts"),
        ("hang", "timeouts"),
    ] {
        let output = fuzz(
            crashes.path(),
            &[
                "--target",
                "mjcf",
                "--execs",
                "8",
                "--seed",
                "3",
                "--timeout-s",
                "2",
                "--memory-limit-mib",
                "2048",
                "--inject",
                &format!("{fault}:3"),
            ],
        );
        assert_eq!(
            output.status.code(),
            Some(1),
            "{fault}: {:?}",
            output.status
        );
        let line = &report(&output)[0];
        assert_eq!(count(line, "execs"), 8, "{fault}: {line}");
        assert_eq!(count(line, key), 1, "{fault}: {line}");
        assert_eq!(
            count(line, "ok") + count(line, "errors"),
            7,
            "{fault}: {line}"
        );
        let files = line["crashes"].as_array().unwrap();
        assert_eq!(files.len(), 1, "{fault}: {line}");
        let path = Path::new(files[0].as_str().unwrap());
        assert!(
            path.file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .ends_with("-s3-i3.xml"),
            "{}",
            path.display()
        );
        saved.push(std::fs::read(path).unwrap());
        if fault == "panic" {
            let note = std::fs::read_to_string(path.with_extension("txt")).unwrap();
            assert!(note.contains("injected panic at input 3"), "{note}");
        }
    }
    assert!(!saved[0].is_empty());
    assert!(
        saved.iter().all(|s| *s == saved[0]),
        "the saved inputs differ"
    );
}
