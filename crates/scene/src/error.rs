//! Errors of the scene crate; each names the file and the field at fault. Also the JSON file
//! helpers every file type here shares (reading with errors mapped, atomic writing).

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: malformed JSON: {source}")]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("{path}: field `{field}`: {message}")]
    BadField { path: PathBuf, field: String, message: String },
    #[error("{path}: no preset named `{name}` (the file has: {available})")]
    NoSuchPreset { path: PathBuf, name: String, available: String },
}

impl SceneError {
    pub fn field(path: impl Into<PathBuf>, field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::BadField { path: path.into(), field: field.into(), message: message.into() }
    }

    fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), source }
    }
}

/// Parses JSON text, mapping errors to [`SceneError::Json`] for `origin` (serde's message keeps
/// the line and column, and names a missing field).
pub(crate) fn parse_json<T: serde::de::DeserializeOwned>(text: &str, origin: &Path) -> Result<T, SceneError> {
    serde_json::from_str(text).map_err(|source| SceneError::Json { path: origin.into(), source })
}

/// Reads a whole text file, mapping errors to [`SceneError::Io`].
pub(crate) fn read_text(path: &Path) -> Result<String, SceneError> {
    std::fs::read_to_string(path).map_err(|e| SceneError::io(path, e))
}

/// Reads and parses a JSON file, mapping errors to [`SceneError`].
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, SceneError> {
    parse_json(&read_text(path)?, path)
}

/// Writes `value` as pretty JSON to `path` atomically: to a temporary file beside it, then a
/// rename, so a reader (or a crash) never sees a half-written file.
pub(crate) fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), SceneError> {
    let mut text =
        serde_json::to_string_pretty(value).map_err(|source| SceneError::Json { path: path.into(), source })?;
    text.push('\n');
    let name = path.file_name().ok_or_else(|| {
        SceneError::io(path, std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file name"))
    })?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(".tmp{}", std::process::id()));
    let tmp = path.with_file_name(tmp_name);
    let result = std::fs::write(&tmp, text).and_then(|()| std::fs::rename(&tmp, path));
    if let Err(e) = result {
        // Best effort: the temporary file is ours and useless now.
        let _ = std::fs::remove_file(&tmp);
        return Err(SceneError::io(path, e));
    }
    Ok(())
}
