//! `bench`: synthesis and validation throughput and quality for every fixture hand and the
//! shared reference hands on the fixture objects, as one JSON report. Micro-benchmarks of single
//! functions are criterion's (`cargo bench`); this measures whole jobs as a user runs them.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use serde_json::{Value, json};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::grasp::GraspRecord;
use crate::jobs::builtins::{HAND_EXTENSIONS, OBJECT_EXTENSIONS, files_by_stem};
use crate::jobs::{SynthOptions, squeeze_written_for};
use crate::mesh::ObjectModel;
use crate::sim::{ProtocolParams, validate_grasps, while_preparing_object};
use crate::synth::{SynthParams, summarize_run, synthesize};

/// Reference hands looked for under `--shared-hands`: (name, file inside it).
const SHARED_HANDS: [(&str, &str); 2] = [
    ("allegro_right", "allegro_right/right_hand.xml"),
    (
        "shadow_dexgraspnet",
        "shadow_dexgraspnet/shadow_hand_wrist_free.xml",
    ),
];

/// Arguments of `holdfast bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Grasps (chains) synthesized per hand and object.
    #[arg(long, default_value_t = 16)]
    pub count: usize,
    /// Sampler steps per chain (default: the sampler's, or the `--params` file's).
    #[arg(long)]
    pub steps: Option<usize>,
    /// JSON file with any synthesis settings (as `holdfast synthesize --params`); `--count`,
    /// `--seed` and `--steps` override it.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Job seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Hand files (comma-separated). Default: every hand in `<fixtures>/hands` plus the reference
    /// hands found under `--shared-hands`.
    #[arg(long, value_delimiter = ',')]
    pub hands: Option<Vec<PathBuf>>,
    /// Directory holding the shared reference hands (`allegro_right/`, `shadow_dexgraspnet/`);
    /// skipped when absent.
    #[arg(long, default_value = "../shared/hands")]
    pub shared_hands: PathBuf,
    /// Object fixtures by name (file stem in `<fixtures>/objects`), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "sphere,box,cylinder,mug")]
    pub objects: Vec<String>,
    /// The fixtures directory (`hands/`, `objects/`); default as for `serve`.
    #[arg(long)]
    pub fixtures: Option<PathBuf>,
    /// Skip physics validation of the filter-passing grasps.
    #[arg(long)]
    pub no_validate: bool,
    /// Validation protocols, comma-separated (each a name, optionally with `/vN`), run side by
    /// side on the same grasps [default: the current `six_axis_gravity`].
    #[arg(long, alias = "protocol", value_delimiter = ',', long_help = super::protocol_help())]
    pub protocols: Option<Vec<String>>,
    /// Write the report here instead of stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// How to print the result: `json` (the document) or `table` (a readable summary; the
    /// JSON still goes to `--out` when given).
    #[arg(long, value_enum, default_value_t = super::table::OutputFormat::Json)]
    pub format: super::table::OutputFormat,
}

/// Runs every (hand, object) case and returns the report. A case that cannot run (e.g. a hand
/// without contact candidates) is reported with its error and the others go on; bad arguments
/// (unknown object names, no hands) are errors.
pub fn bench(args: &BenchArgs) -> Result<Value> {
    if args.count == 0 {
        return Err(HoldfastError::new(
            ErrorKind::InvalidArgument,
            "bench: --count must be at least 1",
        ));
    }
    let protocols: Vec<ProtocolParams> = match &args.protocols {
        Some(names) if names.is_empty() => {
            return Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                "bench: --protocols is empty",
            ));
        }
        Some(names) => names
            .iter()
            .map(|name| ProtocolParams::named(name))
            .collect::<Result<_>>()?,
        None => vec![ProtocolParams::default()],
    };
    let protocols: &[ProtocolParams] = if args.no_validate { &[] } else { &protocols };
    let fixtures = args
        .fixtures
        .clone()
        .unwrap_or_else(super::default_fixtures_dir);
    let hands = hand_files(args, &fixtures)?;
    let objects_dir = fixtures.join("objects");
    let builtin_objects = files_by_stem(&objects_dir, &OBJECT_EXTENSIONS);
    let objects: Vec<(String, PathBuf)> = args
        .objects
        .iter()
        .map(|name| match builtin_objects.get(name) {
            Some(file) => Ok((name.clone(), file.clone())),
            None => Err(HoldfastError::new(
                ErrorKind::MissingFile,
                format!("bench: no object fixture named {name:?} (.obj, .stl or .ply)"),
            )
            .in_file(&objects_dir)),
        })
        .collect::<Result<_>>()?;
    let params = SynthOptions {
        count: Some(args.count),
        seed: Some(args.seed),
        steps: args.steps,
        ..SynthOptions::default()
    }
    .apply(super::synth_params_file(args.params.as_deref())?);
    let started = Instant::now();
    let mut cases = Vec::new();
    for (hand_name, hand_file) in &hands {
        for (object_name, object_file) in &objects {
            let case = run_case(hand_file, object_file, &params, protocols)
                .unwrap_or_else(|error| json!({"error": error.to_json()["error"]}));
            let mut case_doc =
                json!({"hand": hand_name, "hand_file": hand_file, "object": object_name});
            if let (Value::Object(doc), Value::Object(results)) = (&mut case_doc, case) {
                doc.extend(results);
            }
            cases.push(case_doc);
        }
    }
    Ok(json!({
        "machine": {
            "rayon_threads": rayon::current_num_threads(),
            "available_parallelism": std::thread::available_parallelism().map_or(1, |n| n.get()),
        },
        "settings": {
            "count": params.count,
            "seed": params.seed,
            "steps": params.sampler.steps,
            "refine_steps": params.sampler.refine_steps,
            "contacts": params.contacts,
            "protocols": protocols.iter().map(protocol_name).collect::<Vec<_>>(),
        },
        "seconds": started.elapsed().as_secs_f64(),
        "success_table": success_table(&cases, protocols),
        "cases": cases,
    }))
}

/// `name/vN` of a parameter set.
fn protocol_name(protocol: &ProtocolParams) -> String {
    format!("{}/v{}", protocol.protocol.name(), protocol.version())
}

/// One (hand, object) case: the synthesis summary and, for each protocol, the validation of the
/// filter-passing grasps: `validation` under the first, `validation_by_protocol` under each
/// (keyed `name/vN`).
fn run_case(
    hand_file: &Path,
    object_file: &Path,
    params: &SynthParams,
    protocols: &[ProtocolParams],
) -> Result<Value> {
    let hand = super::load_hand(hand_file, &super::HandReadingArgs::default())?;
    let object = ObjectModel::load(object_file)?;
    let cancel = AtomicBool::new(false);
    let bars = super::progress::PhaseProgress::on_stderr();
    let label = |phase: &str| {
        let stem = |p: &Path| p.file_stem().map(|s| s.to_string_lossy().into_owned());
        format!(
            "{phase} {}/{}",
            stem(hand_file).unwrap_or_default(),
            stem(object_file).unwrap_or_default()
        )
    };
    let synthesis_label = label("synthesize");
    // (written for the first protocol's drive; the others press the same records)
    let params = &protocols
        .first()
        .map_or_else(|| params.clone(), |p| squeeze_written_for(params, p));
    let output = while_preparing_object(&object, || {
        synthesize(
            &hand,
            &object,
            params,
            &|done, total| bars.update(&synthesis_label, done, total),
            &cancel,
        )
    })?;
    let summary = summarize_run(&hand, &params.filter, &output);
    let mut case = json!({"synthesis": summary, "warnings": output.warnings});
    let passing: Vec<GraspRecord> = output
        .grasps
        .into_iter()
        .filter(|g| g.passed_filter == Some(true))
        .collect();
    let mut by_protocol = serde_json::Map::new();
    for protocol in protocols {
        let started = Instant::now();
        let validation_label = label(&protocol_name(protocol));
        let validation = validate_grasps(
            &hand,
            &object,
            &passing,
            protocol,
            &|done, total| bars.update(&validation_label, done, total),
            &cancel,
        )?;
        let seconds = started.elapsed().as_secs_f64();
        let per_second = |count: usize| count as f64 / seconds.max(1e-9);
        let doc = json!({
            "protocol": protocol_name(protocol),
            "validated": passing.len(),
            "success_rate": validation.summary.success_rate,
            "succeeded": validation.results.iter().filter(|r| r.success).count(),
            "failure_reasons": validation.summary.failure_reasons,
            "failure_phases": validation.summary.failure_phases,
            "per_direction_hold_rate": validation.summary.per_direction_hold_rate,
            "seconds": seconds,
            "grasps_per_second": per_second(passing.len()),
            // Simulation steps are the machine-comparable unit of validation work: a grasp's
            // count depends on how early its trials end, a step's cost on hand and contacts.
            "steps": validation.summary.total_steps,
            "steps_per_second": per_second(validation.summary.total_steps),
        });
        if by_protocol.is_empty() {
            case["validation"] = doc.clone();
        }
        by_protocol.insert(protocol_name(protocol), doc);
    }
    if !by_protocol.is_empty() {
        case["validation_by_protocol"] = Value::Object(by_protocol);
    }
    Ok(case)
}

/// Successes side by side: `{"hand/object": {"validated": n, "name/vN": succeeded, ...}}`.
fn success_table(cases: &[Value], protocols: &[ProtocolParams]) -> Value {
    let mut table = serde_json::Map::new();
    for case in cases {
        let Some(by_protocol) = case.get("validation_by_protocol") else {
            continue;
        };
        let mut row = serde_json::Map::new();
        row.insert("validated".into(), case["validation"]["validated"].clone());
        for protocol in protocols {
            let name = protocol_name(protocol);
            row.insert(name.clone(), by_protocol[&name]["succeeded"].clone());
        }
        let key = format!(
            "{}/{}",
            case["hand"].as_str().unwrap_or_default(),
            case["object"].as_str().unwrap_or_default()
        );
        table.insert(key, Value::Object(row));
    }
    Value::Object(table)
}

/// The hands to run: `--hands` as given, else the fixture hands and the shared hands present.
fn hand_files(args: &BenchArgs, fixtures: &Path) -> Result<Vec<(String, PathBuf)>> {
    let named = |path: &Path| {
        let name = path
            .file_stem()
            .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
        (name, path.to_path_buf())
    };
    if let Some(hands) = &args.hands {
        if hands.is_empty() {
            return Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                "bench: --hands is empty",
            ));
        }
        return Ok(hands.iter().map(|p| named(p)).collect());
    }
    let mut hands: Vec<(String, PathBuf)> =
        files_by_stem(&fixtures.join("hands"), &HAND_EXTENSIONS)
            .into_iter()
            .collect();
    for (name, file) in SHARED_HANDS {
        let path = args.shared_hands.join(file);
        if path.is_file() {
            hands.push((name.to_owned(), path));
        }
    }
    if hands.is_empty() {
        return Err(HoldfastError::new(
            ErrorKind::MissingFile,
            "bench: no hand fixtures (.urdf, .xml) and no shared hands found",
        )
        .in_file(fixtures.join("hands")));
    }
    Ok(hands)
}
