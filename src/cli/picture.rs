//! `render` and `export`: one grasp as a picture (PNG, four views) or a 3-D scene (binary
//! glTF), the hand posed on the object with its contacts.

use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::grasp::formats::GraspFormat;
use crate::mesh::{MeshScale, ObjectModel};
use crate::render::raster::{self, View};
use crate::render::{Scene, glb};
use crate::service::commands::{ShownGrasp, shown_grasps};

/// What both commands take: the hand, the object and one grasp.
#[derive(Debug, clap::Args)]
pub struct PictureArgs {
    /// Hand description (URDF or MJCF).
    #[arg(long)]
    pub hand: PathBuf,
    /// Object mesh.
    #[arg(long)]
    pub object: PathBuf,
    /// The object file's units.
    #[command(flatten)]
    pub object_units: super::ObjectUnitsArgs,
    /// The grasps: as `validate --grasps` takes them, or a result document of `synthesize
    /// --validate` (its grasps with the contacts the validation measured).
    #[arg(long)]
    pub grasps: PathBuf,
    /// Format of `--grasps`: holdfast, dexgraspnet or bodex.
    #[arg(long, value_parser = super::convert::parse_format, default_value = "holdfast")]
    pub grasps_format: GraspFormat,
    /// Which grasp (0-based, in file order).
    #[arg(long, default_value_t = 0)]
    pub index: usize,
    /// A `holdfast validate` document of these grasps: the hand is drawn as the validation
    /// squeezed it, with the contacts it measured as arrows scaled by force.
    #[arg(long)]
    pub validation: Option<PathBuf>,
    /// Cut the hand out of a larger description at this link.
    #[arg(long)]
    pub root_link: Option<String>,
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
    let hand = super::load_hand_to_simulate(&args.hand, args.root_link.as_deref())?;
    let mut shown = match result_document(&args.grasps, args.grasps_format)? {
        Some(document) => shown_grasps(&document, &[]).map_err(|e| e.in_file(&args.grasps))?,
        None => super::convert::read_grasps(&hand, args.grasps_format, &args.grasps)?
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
        .in_file(&args.grasps)
    })?;
    let units = args.object_units.scale()?.metres_per_unit();
    let scale = MeshScale::new(Some(units * shown.grasp.object_scale.unwrap_or(1.0)), None)?;
    let object = ObjectModel::load_scaled(&args.object, scale)?;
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
