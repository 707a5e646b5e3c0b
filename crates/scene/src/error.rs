//! Errors of the scene crate; each names the file and the field at fault.

use std::path::PathBuf;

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
    BadField {
        path: PathBuf,
        field: String,
        message: String,
    },
    #[error("{path}: no preset named `{name}` (the file has: {available})")]
    NoSuchPreset {
        path: PathBuf,
        name: String,
        available: String,
    },
}

impl SceneError {
    pub fn field(path: impl Into<PathBuf>, field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::BadField {
            path: path.into(),
            field: field.into(),
            message: message.into(),
        }
    }
}

/// Reads and parses a JSON file, mapping errors to [`SceneError`].
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> Result<T, SceneError> {
    let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
        path: path.into(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| SceneError::Json {
        path: path.into(),
        source,
    })
}
