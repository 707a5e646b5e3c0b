//! The one error type of the volume crate: every variant names the file (or the thing) and the
//! field at fault, so that a user can fix the input without reading the code.

use std::path::PathBuf;

/// Why a volume could not be read, written, checked or bricked.
#[derive(Debug, thiserror::Error)]
pub enum VolumeError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: file is truncated: the header promises {expected} bytes of voxel data, the file holds {found}")]
    Truncated { path: PathBuf, expected: u64, found: u64 },
    #[error("{path}: data size disagrees with the header ({field}): expected {expected} bytes, found {found}")]
    SizeMismatch { path: PathBuf, field: String, expected: u64, found: u64 },
    #[error("{path}: field `{field}`: {message}")]
    BadField { path: PathBuf, field: String, message: String },
    #[error("{path}: field `{field}`: unknown voxel type `{value}` (supported: u8, u16, i16, f32)")]
    UnknownType { path: PathBuf, field: String, value: String },
    #[error("{path}: gzip data is corrupt: {source}")]
    BadGzip {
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
    #[error("{path}: unsupported input: {message}")]
    Unsupported { path: PathBuf, message: String },
    #[error("{what} needs {bytes} bytes ({human}), more than the memory limit of {limit} bytes ({limit_human}); set SORTFIRST_MEMORY_LIMIT (e.g. 16GiB) if more memory is really available, or {remedy}")]
    TooLarge { what: String, bytes: u64, human: String, limit: u64, limit_human: String, remedy: String },
    #[error("{path}: will not write here: {message}")]
    Output { path: PathBuf, message: String },
    #[error("invalid volume: {0}")]
    Invalid(String),
}

impl VolumeError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), source }
    }

    /// A malformed or out-of-range header field of `path`.
    pub fn field(path: impl Into<PathBuf>, field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::BadField { path: path.into(), field: field.into(), message: message.into() }
    }
}

/// An error and its causes as one line, `outer: cause: cause`, for messages that carry a
/// foreign error whole (a DICOM parser's, a renderer's to a web page).
pub fn chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    text
}
