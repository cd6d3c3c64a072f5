//! `inspect-object`, `inspect-hand` and `generate-fixtures`.

use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use crate::error::Result;
use crate::hand::{HandLoadOptions, HandModel};
use crate::mesh::{MeshScale, check_and_repair_scaled, read_mesh_file, write_object_fixtures};

/// The mesh report of `file`, read at `scale`, after the safe repairs.
pub fn inspect_object(file: &Path, scale: MeshScale) -> Result<Value> {
    let raw = read_mesh_file(file)?;
    let checked = check_and_repair_scaled(&raw, scale).map_err(|e| e.in_file(file))?;
    Ok(serde_json::to_value(&checked.report).expect("reports serialise"))
}

/// The hand report of `file`.
pub fn inspect_hand(
    file: &Path,
    reading: &super::HandReadingArgs,
    mesh_dir: Option<PathBuf>,
    candidates_per_link: usize,
) -> Result<Value> {
    let opts = HandLoadOptions {
        mesh_dir,
        candidates_per_link,
        ..reading.options()
    };
    let hand = HandModel::load(file, &opts)?;
    Ok(serde_json::to_value(hand.report()).expect("reports serialise"))
}

/// Writes the generated object fixtures into `out` and lists them.
pub fn generate_fixtures(out: &Path) -> Result<Value> {
    std::fs::create_dir_all(out).map_err(|e| crate::HoldfastError::io(out, &e))?;
    let written = write_object_fixtures(out)?;
    Ok(json!({ "written": written }))
}
