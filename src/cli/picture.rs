//! `render` and `export`: one grasp as a picture (PNG, four views) or a 3-D scene (binary
//! glTF), the hand posed on the object with its contacts.

use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::grasp::formats::GraspFormat;
use crate::jobs::{ShownGrasp, shown_grasps};
use crate::render::raster::{self, View};
use crate::render::{Scene, glb};

/// What both commands take: the hand, the object and one grasp.
#[derive(Debug, clap::Args)]
pub struct PictureArgs {
    /// The hand, the object and the grasps.
    #[command(flatten)]
    pub input: super::GraspsOnObjectArgs,
    /// Which grasp (0-based, in file order).
    #[arg(long, default_value_t = 0)]
    pub index: usize,
    /// A `holdfast validate` document of these grasps: the hand is drawn as the validation
    /// squeezed it, with the contacts it measured as arrows scaled by force.
    #[arg(long)]
    pub validation: Option<PathBuf>,
    /// The file to write.
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `holdfast render`.
#[derive(Debug, clap::Args)]
pub struct RenderArgs {
    /// The grasp.
    #[command(flatten)]
    pub picture: PictureArgs,
    /// Side of each of the four views (pixels); the PNG is two views wide and two high.
    #[arg(long, default_value_t = 256)]
    pub tile: u32,
}

/// Formats `holdfast export` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportFormat {
    /// Binary glTF 2.0: hand links as named nodes, the object, contact arrows.
    Glb,
}

/// Arguments of `holdfast export`.
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// The grasp.
    #[command(flatten)]
    pub picture: PictureArgs,
    /// What to write.
    #[arg(long, value_enum, default_value_t = ExportFormat::Glb)]
    pub format: ExportFormat,
}

/// Draws the grasp's four views into a PNG; the summary names the views and what they show.
pub fn render(args: &RenderArgs) -> Result<Value> {
    let (scene, shown) = scene_of(&args.picture)?;
    let png = raster::render_png(&scene, args.tile)?;
    let mut summary = write(&args.picture, &scene, &shown, png)?;
    summary["views"] = json!(View::ALL.map(View::name));
    summary["tile_px"] = json!(args.tile);
    Ok(summary)
}

/// Writes the grasp's scene as binary glTF.
pub fn export(args: &ExportArgs) -> Result<Value> {
    let (scene, shown) = scene_of(&args.picture)?;
    let ExportFormat::Glb = args.format;
    let bytes = glb::scene_glb(&scene)?;
    let mut summary = write(&args.picture, &scene, &shown, bytes)?;
    summary["format"] = json!("glb");
    Ok(summary)
}

fn write(args: &PictureArgs, scene: &Scene, shown: &ShownGrasp, bytes: Vec<u8>) -> Result<Value> {
    std::fs::write(&args.out, &bytes).map_err(|e| HoldfastError::io(&args.out, &e))?;
    Ok(json!({
        "out": args.out.display().to_string(),
        "bytes": bytes.len(),
        "grasp": args.index,
        "success": shown.success,
        "meshes": scene.meshes.len(),
        "contacts": scene.contacts.len(),
    }))
}

/// The scene of `--index`, with what the validation measured when it is known.
fn scene_of(args: &PictureArgs) -> Result<(Scene, ShownGrasp)> {
    let input = &args.input;
    let hand = input.load_hand()?;
    let mut shown = match result_document(&input.grasps, input.grasps_format)? {
        Some(document) => shown_grasps(&document, &[]).map_err(|e| e.in_file(&input.grasps))?,
        None => super::convert::read_grasps(&hand, input.grasps_format, &input.grasps)?
            .grasps
            .into_iter()
            .map(|grasp| ShownGrasp {
                grasp,
                result: None,
                contacts: Vec::new(),
                success: None,
            })
            .collect(),
    };
    if let Some(path) = &args.validation {
        let document: Value = super::read_json(path, "validation document")?;
        let grasps: Vec<_> = shown.into_iter().map(|s| s.grasp).collect();
        shown = shown_grasps(&document, &grasps).map_err(|e| e.in_file(path))?;
    }
    let count = shown.len();
    let shown = shown.into_iter().nth(args.index).ok_or_else(|| {
        HoldfastError::new(
            ErrorKind::InvalidArgument,
            format!("--index {} but the file holds {count} grasps", args.index),
        )
        .in_file(&input.grasps)
    })?;
    let object = input.object_at(shown.grasp.object_scale.unwrap_or(1.0))?;
    let scene = Scene::of_grasp(&hand, &object, &shown.grasp, shown.measured())?;
    Ok((scene, shown))
}

/// The file as a result document with measured contacts (`synthesize --validate` output),
/// or `None` for a plain grasp file.
fn result_document(path: &Path, format: GraspFormat) -> Result<Option<Value>> {
    if format != GraspFormat::Holdfast {
        return Ok(None);
    }
    let document: Value = super::read_json(path, "grasps")?;
    let measured = document.get("synthesis").is_some() || document.get("contact_sets").is_some();
    Ok(measured.then_some(document))
}
