//! The built-in objects and hands: the files of the fixtures' directories, by name (file stem).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// File extensions of the built-in objects (`<fixtures>/objects`).
pub const OBJECT_EXTENSIONS: [&str; 3] = ["obj", "stl", "ply"];
/// File extensions of the built-in hands (`<fixtures>/hands`).
pub const HAND_EXTENSIONS: [&str; 2] = ["urdf", "xml"];

/// The files of `dir` with one of `extensions`, by file stem (the built-ins' names).
pub fn files_by_stem(dir: &Path, extensions: &[&str]) -> BTreeMap<String, PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return BTreeMap::new();
    };
    entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| extensions.contains(&e.to_ascii_lowercase().as_str()))
        })
        .filter_map(|p| Some((p.file_stem()?.to_str()?.to_string(), p)))
        .collect()
}
