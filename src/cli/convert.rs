//! `convert`: grasp records between holdfast's JSON and the datasets' `.npy` formats
//! ([`crate::grasp::formats`]).

use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::grasp::formats::{self, Converted, GraspFormat};
use crate::hand::HandModel;

/// Arguments of `holdfast convert`.
#[derive(Debug, clap::Args)]
pub struct ConvertArgs {
    /// Format of IN: holdfast, dexgraspnet or bodex (BODex's raw output or DexGraspBench's
    /// per-grasp files; a directory of them is read in the numeric order of their names).
    #[arg(long = "from", value_parser = parse_format)]
    pub from: GraspFormat,
    /// Format of OUT: holdfast (JSON), dexgraspnet (one .npy) or bodex (a directory of
    /// DexGraspBench's per-grasp `{k}.npy`).
    #[arg(long = "to", value_parser = parse_format)]
    pub to: GraspFormat,
    /// The hand the grasps are for (URDF or MJCF): joint names, their order in BODex's
    /// vectors, and the root link's offset in the description frame.
    #[arg(long)]
    pub hand: PathBuf,
    /// The object mesh, written as BODex's `obj_path`.
    #[arg(long)]
    pub object: Option<PathBuf>,
    /// How to read the hand's description.
    #[command(flatten)]
    pub reading: super::HandReadingArgs,
    /// The grasps to convert.
    pub input: PathBuf,
    /// Where to write them.
    pub output: PathBuf,
}

pub(crate) fn parse_format(name: &str) -> std::result::Result<GraspFormat, String> {
    GraspFormat::parse(name).map_err(|e| e.message)
}

/// Converts IN to OUT; the summary names the count, the formats and what was dropped.
pub fn convert(args: &ConvertArgs) -> Result<Value> {
    let hand = super::load_hand_to_simulate(&args.hand, &args.reading)?;
    let Converted {
        grasps,
        mut warnings,
    } = read_grasps(&hand, args.from, &args.input)?;
    let written = match args.to {
        GraspFormat::Holdfast => {
            let document = json!({ "grasps": grasps });
            write_file(
                &args.output,
                serde_json::to_vec_pretty(&document).expect("JSON"),
            )?;
            1
        }
        GraspFormat::Dexgraspnet => {
            write_file(&args.output, formats::write_dexgraspnet(&hand, &grasps)?)?;
            1
        }
        GraspFormat::Bodex => {
            let object_path = args
                .object
                .as_deref()
                .map(|p| p.display().to_string())
                .unwrap_or_default();
            let (files, dropped) = formats::write_bodex(&hand, &grasps, &object_path)?;
            warnings.extend(dropped);
            if args.output.is_file() {
                return Err(HoldfastError::new(
                    ErrorKind::InvalidArgument,
                    format!(
                        "{} is a file; bodex output is a directory of per-grasp .npy files",
                        args.output.display()
                    ),
                ));
            }
            std::fs::create_dir_all(&args.output)
                .map_err(|e| HoldfastError::io(&args.output, &e))?;
            for (k, bytes) in files.into_iter().enumerate() {
                write_file(&args.output.join(format!("{k}.npy")), bytes)?;
            }
            grasps.len()
        }
    };
    Ok(json!({
        "from": args.from.name(),
        "to": args.to.name(),
        "grasps": grasps.len(),
        "files_written": written,
        "out": args.output.display().to_string(),
        "warnings": warnings,
    }))
}

fn write_file(path: &Path, bytes: Vec<u8>) -> Result<()> {
    std::fs::write(path, bytes).map_err(|e| HoldfastError::io(path, &e))
}

/// The grasps of `path` in `format`, for `hand`; errors name the file.
pub fn read_grasps(hand: &HandModel, format: GraspFormat, path: &Path) -> Result<Converted> {
    read_grasps_unnamed(hand, format, path).map_err(|e| e.in_file(path))
}

fn read_grasps_unnamed(hand: &HandModel, format: GraspFormat, path: &Path) -> Result<Converted> {
    if format == GraspFormat::Bodex && path.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(|e| HoldfastError::io(path, &e))?
            .filter_map(|entry| entry.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "npy"))
            .collect();
        // 0.npy, 1.npy, …, 10.npy in numeric order; other names after, by name.
        files.sort_by_key(|p| {
            let stem = p.file_stem().map(|s| s.to_string_lossy().into_owned());
            let number = stem.as_deref().and_then(|s| s.parse::<u64>().ok());
            (number.is_none(), number, stem)
        });
        if files.is_empty() {
            return Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!("{} holds no .npy files", path.display()),
            ));
        }
        let contents = files
            .iter()
            .map(|file| std::fs::read(file).map_err(|e| HoldfastError::io(file, &e)))
            .collect::<Result<Vec<_>>>()?;
        return formats::read_files(
            hand,
            format,
            files
                .iter()
                .zip(&contents)
                .map(|(file, bytes)| (file.display().to_string(), &bytes[..])),
        );
    }
    let bytes = std::fs::read(path).map_err(|e| HoldfastError::io(path, &e))?;
    formats::read(hand, format, &bytes)
}
