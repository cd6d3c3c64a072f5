//! The one error type every layer returns. It names the problem (which file, which
//! face, which joint) so that the CLI and the service can show it to the user as is.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// What kind of problem an input has. Serialised in `snake_case` for the JSON error body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorKind {
    /// A file could not be read (missing, permissions).
    Io,
    /// The input is empty.
    EmptyInput,
    /// The file format is unknown or the bytes do not parse as the claimed format.
    Parse,
    /// A mesh parses but cannot be used (no triangles, non-finite vertices, out-of-range indices).
    InvalidMesh,
    /// A hand description parses but is inconsistent (unknown parent link, cycle, unknown geom type).
    InvalidHand,
    /// A file that the input refers to (e.g. a collision mesh) does not exist.
    MissingFile,
    /// A caller-supplied argument is out of range or inconsistent.
    InvalidArgument,
    /// The caller cancelled a long-running job (validation batch) before it finished.
    Cancelled,
    /// A job stopped the server (a crash, an abort or a kill) twice while it ran, and is not
    /// run again.
    Crashed,
    /// A job ran past its deadline and was stopped.
    DeadlineExceeded,
}

/// An error with its kind, a human-readable message and, where known, the file it concerns.
#[derive(Debug, Clone, thiserror::Error, Serialize, Deserialize)]
#[error("{message}")]
pub struct HoldfastError {
    /// The category of the problem.
    pub kind: ErrorKind,
    /// What went wrong, naming the offending element (face, joint, link, geom).
    pub message: String,
    /// The file concerned, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
}

/// Result alias used across the crate.
pub type Result<T, E = HoldfastError> = std::result::Result<T, E>;

impl HoldfastError {
    /// An error of `kind` with `message`, not tied to a file.
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> Self {
        Self {
            kind,
            message: message.into(),
            file: None,
        }
    }

    /// Attaches the file this error concerns (keeps an already attached, more specific one).
    pub fn in_file(mut self, file: impl AsRef<Path>) -> Self {
        if self.file.is_none() {
            self.file = Some(file.as_ref().to_path_buf());
        }
        self
    }

    /// Reading `file` failed with `err`.
    pub fn io(file: impl AsRef<Path>, err: &std::io::Error) -> Self {
        let kind = if err.kind() == std::io::ErrorKind::NotFound {
            ErrorKind::MissingFile
        } else {
            ErrorKind::Io
        };
        Self::new(
            kind,
            format!("cannot read {}: {err}", file.as_ref().display()),
        )
        .in_file(file)
    }

    /// The JSON document `{"error": {"kind", "message", "file"}}` shown to users.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({ "error": self })
    }
}
