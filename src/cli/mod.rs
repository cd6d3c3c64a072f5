//! The command line: thin wrappers that parse arguments, call the library and print JSON.
//!
//! Every command prints one JSON document on stdout. Bad input exits with code 2 and prints
//! `{"error": {"kind", "message", "file"}}` on stderr (see [`crate::HoldfastError::to_json`]).

mod bench;
mod convert;
mod fuzz;
mod inspect;
mod picture;
mod progress;
mod quality;
mod serve;
mod synthesize;
mod table;
mod validate;
mod worker;

use std::path::PathBuf;

use clap::{Parser, Subcommand};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::grasp;
use crate::hand::{HandLoadOptions, HandModel};
use crate::mesh::{MeshScale, MeshUnits, ObjectModel};

/// The long help of a `--protocol` option: every protocol's versions and what each changed.
fn protocol_help() -> String {
    format!(
        "Validation protocol: a name, optionally with `/vN` (without one: the current version; \
         default: the current six_axis_gravity). Versions, each the change from the one before:\n{}",
        crate::sim::version_history()
    )
}

/// holdfast: grasp synthesis and physics validation for any hand on any object.
#[derive(Debug, Parser)]
#[command(name = "holdfast", version, about)]
pub struct Cli {
    /// The command to run.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Load an object mesh (OBJ, STL, PLY), check and repair it, print its report.
    InspectObject {
        /// The mesh file.
        file: PathBuf,
        /// The mesh file's units.
        #[command(flatten)]
        units: ObjectUnitsArgs,
    },
    /// Load a hand (URDF or MJCF), print its kinematic and geometric summary.
    InspectHand {
        /// The URDF or MJCF file.
        file: PathBuf,
        /// How to read the description.
        #[command(flatten)]
        reading: HandReadingArgs,
        /// Directory searched first for mesh files (`package://` and relative paths).
        #[arg(long)]
        mesh_dir: Option<PathBuf>,
        /// Automatic contact candidates per link with collision geometry.
        #[arg(long, default_value_t = 16)]
        candidates_per_link: usize,
    },
    /// Exact force-closure metrics and the differentiable estimate of a contact set.
    Quality {
        /// JSON `{"contacts": [{"point": [x,y,z], "normal": [x,y,z]}], "characteristic_length": L?}`,
        /// normals pointing into the object (along the contact force).
        #[arg(long)]
        contacts: PathBuf,
        /// Object mesh: supplies L (its characteristic length) and the torque origin (its centre of mass).
        #[arg(long)]
        object: Option<PathBuf>,
        /// The mesh file's units.
        #[command(flatten)]
        units: ObjectUnitsArgs,
        /// Coulomb friction coefficient.
        #[arg(long, default_value_t = crate::quality::DEFAULT_FRICTION, allow_negative_numbers = true)]
        mu: f64,
        /// Friction-cone edges for the Ferrari–Canny metric.
        #[arg(long, default_value_t = crate::quality::DEFAULT_CONE_EDGES)]
        edges: usize,
    },
    /// Force-closure contact points on an object alone (hand-agnostic).
    ContactPoints {
        /// Object mesh.
        #[arg(long)]
        object: PathBuf,
        /// The mesh file's units.
        #[command(flatten)]
        units: ObjectUnitsArgs,
        /// Number of contact points.
        #[arg(long)]
        count: usize,
        /// Random seed: same seed, same points.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Coulomb friction coefficient used to score the restarts.
        #[arg(long, default_value_t = crate::quality::DEFAULT_FRICTION, allow_negative_numbers = true)]
        mu: f64,
    },
    /// Synthesize grasps of a hand on an object (annealed Langevin sampler, then refinement).
    Synthesize(synthesize::SynthesizeArgs),
    /// Verify grasps in physics (Rapier): the six-axis gravity protocol or the drop test.
    Validate(validate::ValidateArgs),
    /// Convert grasp records between holdfast's JSON and the datasets' formats (DexGraspNet's
    /// and BODex/DexGraspBench's .npy).
    Convert(convert::ConvertArgs),
    /// Draw one grasp as a PNG: the posed hand's collision shapes and the object from the
    /// front, the side, the top and along the approach, contacts as arrows (scaled by force
    /// with `--validation`). No GPU or display needed.
    Render(picture::RenderArgs),
    /// Write one grasp's scene as a 3-D file: `--format glb` (binary glTF 2.0, hand links as
    /// named nodes, the object, contact arrows), which Blender and web viewers open.
    Export(picture::ExportArgs),
    /// Run the HTTP service (jobs, uploads, quality, metrics) until SIGTERM or Ctrl-C.
    Serve(serve::ServeArgs),
    /// Claim and run chunks of the jobs in a shared store (PostgreSQL) until SIGTERM or
    /// Ctrl-C: many workers on many machines share one server's jobs.
    Worker(worker::WorkerArgs),
    /// Write the service's OpenAPI 3.1 document (as checked in at `api/openapi.json`).
    Openapi {
        /// Write here instead of stdout.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Run one job of `holdfast serve` (its own process; the job arrives on stdin).
    #[command(name = "job-child", hide = true)]
    JobChild,
    /// Exit 0 if the service at ADDR answers `GET /healthz` with 200 (Docker HEALTHCHECK).
    Healthcheck {
        /// host:port of the service.
        #[arg(long, default_value = "127.0.0.1:8080")]
        addr: String,
        /// Seconds to wait for the answer.
        #[arg(long, default_value_t = 3.0)]
        timeout: f64,
    },
    /// Synthesis and validation throughput and quality for the fixture and reference hands on
    /// the fixture objects (one JSON report).
    Bench(bench::BenchArgs),
    /// Fuzz the parsers of untrusted input (URDF, MJCF, OBJ, STL, PLY, grasp and job JSON, the
    /// datasets' .npy grasp files) with mutated fixtures; exit 1 if any input panicked,
    /// aborted or timed out.
    Fuzz(fuzz::FuzzArgs),
    /// Regenerate the object fixtures from the generators in `src/mesh/primitives.rs`.
    GenerateFixtures {
        /// Output directory.
        #[arg(long, default_value = "fixtures/objects")]
        out: PathBuf,
    },
}

/// The length unit of an object mesh file: `--units` or `--scale` (at most one).
#[derive(Debug, Clone, Copy, Default, clap::Args)]
pub struct ObjectUnitsArgs {
    /// Units of the object file's coordinates: `m` (default), `cm` or `mm`.
    #[arg(long, value_parser = parse_units, conflicts_with = "scale")]
    pub units: Option<MeshUnits>,
    /// Metres per unit of the object file's coordinates (e.g. 0.001 for millimetres).
    #[arg(long)]
    pub scale: Option<f64>,
}

impl ObjectUnitsArgs {
    /// The scale the flags give (1 without either).
    pub fn scale(&self) -> Result<MeshScale> {
        MeshScale::new(self.scale, self.units)
    }

    /// The object mesh at `path`, read at these units.
    pub fn load(&self, path: &std::path::Path) -> Result<ObjectModel> {
        ObjectModel::load_scaled(path, self.scale()?)
    }
}

/// A hand, an object and a file of grasps for them: what `validate`, `render` and `export`
/// read.
#[derive(Debug, clap::Args)]
pub struct GraspsOnObjectArgs {
    /// Hand description (URDF or MJCF).
    #[arg(long)]
    pub hand: PathBuf,
    /// Object mesh.
    #[arg(long)]
    pub object: PathBuf,
    /// The object file's units.
    #[command(flatten)]
    pub object_units: ObjectUnitsArgs,
    /// The grasps: a JSON file with a `grasps` list of grasp records (e.g. `holdfast
    /// synthesize` output; `render` and `export` also read a `synthesize --validate`
    /// document, with the contacts its validation measured), or a dataset's file in
    /// `--grasps-format`. Grasps with an `object_scale` (the datasets' object scale) are
    /// placed on the object at that multiple of its units.
    #[arg(long)]
    pub grasps: PathBuf,
    /// Format of `--grasps`: holdfast, dexgraspnet or bodex (see `holdfast convert`).
    #[arg(long, value_parser = convert::parse_format, default_value = "holdfast")]
    pub grasps_format: grasp::formats::GraspFormat,
    /// How to read the hand's description.
    #[command(flatten)]
    pub reading: HandReadingArgs,
}

/// How a command reads a hand description.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct HandReadingArgs {
    /// Cut the hand out of a larger description: the subtree rooted at this link.
    #[arg(long)]
    pub root_link: Option<String>,
    /// Load a description whose mechanism has parts holdfast cannot honour (a spatial
    /// tendon, a tendon equality, a site actuator, a differential transmission, a loop to a
    /// missing body), dropping each with a warning instead of refusing the file.
    #[arg(long)]
    pub allow_unsupported: bool,
}

impl HandReadingArgs {
    /// The load options these arguments give.
    pub fn options(&self) -> HandLoadOptions {
        HandLoadOptions {
            root_link: self.root_link.clone(),
            allow_unsupported: self.allow_unsupported,
            ..HandLoadOptions::default()
        }
    }
}

impl GraspsOnObjectArgs {
    /// The hand, loaded to be simulated or drawn (no synthesis samples).
    pub fn load_hand(&self) -> Result<HandModel> {
        load_hand_to_simulate(&self.hand, &self.reading)
    }

    /// The object at `object_scale` times its file units (a grasp's dataset scale).
    pub fn object_at(&self, object_scale: f64) -> Result<ObjectModel> {
        let units = self.object_units.scale()?.metres_per_unit();
        ObjectModel::load_scaled(
            &self.object,
            MeshScale::new(Some(units * object_scale), None)?,
        )
    }
}

fn parse_units(name: &str) -> std::result::Result<MeshUnits, String> {
    MeshUnits::parse(name).map_err(|e| e.message)
}

/// Loads the hand of a command as `reading` says.
pub fn load_hand(path: &std::path::Path, reading: &HandReadingArgs) -> Result<HandModel> {
    HandModel::load(path, &reading.options())
}

/// Loads the hand of a command that only simulates it: without the surface samples only
/// synthesis uses (contact candidates, penetration keypoints), a twentieth of the work of
/// validating one Allegro grasp.
pub fn load_hand_to_simulate(
    path: &std::path::Path,
    reading: &HandReadingArgs,
) -> Result<HandModel> {
    HandModel::load(
        path,
        &HandLoadOptions {
            candidates_per_link: 0,
            keypoints_per_link: 0,
            ..reading.options()
        },
    )
}

/// The built-in fixtures: the crate's own when built from a checkout, else `fixtures` beside
/// the binary, else `../share/holdfast/fixtures` relative to it.
pub(crate) fn default_fixtures_dir() -> PathBuf {
    let crate_dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures"));
    if crate_dir.is_dir() {
        return crate_dir;
    }
    let exe_dir = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(PathBuf::from))
        .unwrap_or_default();
    [
        exe_dir.join("fixtures"),
        exe_dir.join("../share/holdfast/fixtures"),
    ]
    .into_iter()
    .find(|d| d.is_dir())
    .unwrap_or(crate_dir)
}

/// Exit code for bad input (the error is printed on stderr as JSON).
pub const EXIT_BAD_INPUT: i32 = 2;

/// Runs the CLI; returns the process exit code (0 success, 2 bad input).
pub fn run(cli: Cli) -> i32 {
    let outcome =
        match cli.command {
            Command::Serve(args) => return exit_code(serve::serve(&args)),
            Command::JobChild => return crate::service::isolation::run_child(),
            Command::Worker(args) => return exit_code(worker::worker(&args)),
            Command::Fuzz(args) => return fuzz::fuzz(&args),
            Command::Openapi { out } => return exit_code(serve::openapi(out.as_deref())),
            Command::Healthcheck { addr, timeout } => {
                return exit_code(serve::healthcheck(
                    &addr,
                    std::time::Duration::from_secs_f64(timeout.clamp(0.001, 3600.0)),
                ));
            }
            Command::Synthesize(args) => {
                return exit_code(synthesize::synthesize(&args).and_then(|doc| {
                    emit(&doc, args.out.as_deref(), args.format, table::synthesis)
                }));
            }
            Command::Validate(args) => {
                return exit_code(validate::validate(&args).and_then(|doc| {
                    emit(&doc, args.out.as_deref(), args.format, table::validation)
                }));
            }
            Command::Bench(args) => {
                return exit_code(
                    bench::bench(&args)
                        .and_then(|doc| emit(&doc, args.out.as_deref(), args.format, table::bench)),
                );
            }
            Command::InspectObject { file, units } => units
                .scale()
                .and_then(|scale| inspect::inspect_object(&file, scale)),
            Command::InspectHand {
                file,
                reading,
                mesh_dir,
                candidates_per_link,
            } => inspect::inspect_hand(&file, &reading, mesh_dir, candidates_per_link),
            Command::Quality {
                contacts,
                object,
                units,
                mu,
                edges,
            } => units
                .scale()
                .and_then(|scale| quality::quality(&contacts, object.as_deref(), scale, mu, edges)),
            Command::ContactPoints {
                object,
                units,
                count,
                seed,
                mu,
            } => units
                .scale()
                .and_then(|scale| quality::contact_points(&object, scale, count, seed, mu)),
            Command::GenerateFixtures { out } => inspect::generate_fixtures(&out),
            Command::Convert(args) => convert::convert(&args),
            Command::Render(args) => picture::render(&args),
            Command::Export(args) => picture::export(&args),
        };
    exit_code(outcome.and_then(|doc| write_json(&doc, None)))
}

/// 0 on success; otherwise prints the error as JSON on stderr and gives [`EXIT_BAD_INPUT`].
fn exit_code(outcome: Result<()>) -> i32 {
    match outcome {
        Ok(()) => 0,
        Err(error) => {
            eprintln!("{}", error.to_json());
            EXIT_BAD_INPUT
        }
    }
}

/// The synthesis settings of a `--params` file (checked as a job's `synth_params` is), or the
/// defaults without one.
fn synth_params_file(path: Option<&std::path::Path>) -> Result<crate::synth::SynthParams> {
    let Some(path) = path else {
        return Ok(crate::synth::SynthParams::default());
    };
    let params: crate::synth::SynthParams = read_json(path, "synthesis parameters")?;
    params.validate().map_err(|e| e.in_file(path))?;
    Ok(params)
}

/// A JSON document of type `T` from `path`; an unreadable file or a document that does not
/// parse (unknown or ill-typed field) is an error naming the file and `what` it should hold.
fn read_json<T: serde::de::DeserializeOwned>(path: &std::path::Path, what: &str) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| HoldfastError::io(path, &e))?;
    serde_json::from_str(&text)
        .map_err(|e| HoldfastError::new(ErrorKind::Parse, format!("{what}: {e}")).in_file(path))
}

/// Writes `doc` as `--format` asks: JSON on stdout or to `out`; or `table`'s summary of it on
/// stdout, the JSON still written to `out` when given.
fn emit(
    doc: &serde_json::Value,
    out: Option<&std::path::Path>,
    format: table::OutputFormat,
    table: fn(&serde_json::Value) -> String,
) -> Result<()> {
    match format {
        table::OutputFormat::Json => write_json(doc, out),
        table::OutputFormat::Table => {
            if out.is_some() {
                write_json(doc, out)?;
            }
            print!("{}", table(doc));
            Ok(())
        }
    }
}

/// Prints `doc` on stdout, or writes it to `out`.
fn write_json(doc: &serde_json::Value, out: Option<&std::path::Path>) -> Result<()> {
    let text = serde_json::to_string_pretty(doc).expect("JSON values always serialise");
    match out {
        None => println!("{text}"),
        Some(path) => {
            std::fs::write(path, text + "\n").map_err(|e| crate::HoldfastError::io(path, &e))?
        }
    }
    Ok(())
}
