//! The one error type of the store crate. Every variant names the store (or input) path and
//! what is at fault in it: the metadata field, the brick (index and grid coordinates) and the
//! chunk, so that a damaged store can be located and repaired (or reconverted) without reading
//! the code.

use sortfirst_volume::VolumeError;
use std::path::PathBuf;

/// A boxed error from zarrs (or another library), kept as the source of a [`StoreError`].
pub type BoxError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Why a store could not be written, opened or read.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The input volume could not be read (or its header is invalid).
    #[error("{path}: cannot read the input volume")]
    Input {
        path: PathBuf,
        #[source]
        source: Box<VolumeError>,
    },
    /// Something needs more memory than the limit (`SORTFIRST_MEMORY_LIMIT` or what is available).
    #[error("{path}: {what}")]
    TooLarge {
        path: PathBuf,
        what: String,
        #[source]
        source: Box<VolumeError>,
    },
    /// A file-system operation failed.
    #[error("{path}: {action}: {source}")]
    Io {
        path: PathBuf,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    /// The output volume file could not be written (an export of a Zarr array).
    #[error("{path}: cannot write the volume file")]
    Output {
        path: PathBuf,
        #[source]
        source: Box<VolumeError>,
    },
    /// A Zarr array sortfirst cannot read as a volume (its shape, type, axis order or samples).
    #[error("{path}: {message}")]
    Unsupported { path: PathBuf, message: String },
    /// `convert` never replaces an existing file or directory.
    #[error("{path}: already exists; remove it first (convert never overwrites a store)")]
    Exists { path: PathBuf },
    /// An argument of `convert` is out of range (brick size, dimensions, output path).
    #[error("{path}: invalid argument `{argument}`: {message}")]
    InvalidArgument { path: PathBuf, argument: &'static str, message: String },
    /// The Zarr array could not be created, opened or its metadata written.
    #[error("{path}: zarr array: {action}")]
    Zarr {
        path: PathBuf,
        action: String,
        #[source]
        source: BoxError,
    },
    /// A metadata field is missing or holds a value that cannot be right. `field` is a dotted
    /// path into the array's attributes (`sortfirst.spacing`, `sortfirst.bricks.bins[12]`) or a
    /// field of the Zarr metadata (`shape`, `data_type`, `chunk_grid`).
    #[error("{path}: metadata field `{field}`: {message}")]
    Metadata { path: PathBuf, field: String, message: String },
    /// A brick index past the last brick.
    #[error("{path}: brick {brick} does not exist: the store has {n_bricks} bricks")]
    NoSuchBrick { path: PathBuf, brick: usize, n_bricks: usize },
    /// A chunk needed by a brick is missing from the store (deleted or never written).
    #[error(
        "{path}: brick {brick} (grid coordinates {coords:?}) needs chunk {chunk:?} (key `{key}`), which is missing from the store"
    )]
    MissingChunk { path: PathBuf, brick: usize, coords: [usize; 3], chunk: [usize; 3], key: String },
    /// A chunk needed by a brick could not be read or decoded (checksum mismatch, truncated or
    /// overwritten data, I/O error).
    #[error(
        "{path}: brick {brick} (grid coordinates {coords:?}) needs chunk {chunk:?} (key `{key}`), which cannot be read or is corrupt"
    )]
    CorruptChunk {
        path: PathBuf,
        brick: usize,
        coords: [usize; 3],
        chunk: [usize; 3],
        key: String,
        #[source]
        source: BoxError,
    },
    /// A brick's samples take a value its metadata says it cannot: the mask would cull the
    /// brick (or the range would misplace it) for a transfer function that shows those values.
    /// `field` names the metadata entry (`sortfirst.bricks.bins[12]`, `sortfirst.bricks.ranges[12]`).
    #[error(
        "{path}: brick {brick} (grid coordinates {coords:?}): its samples disagree with metadata field `{field}`: {message}; culling by the store's masks cannot be trusted: re-run `sortfirst convert` from the source volume"
    )]
    BrickMetadata { path: PathBuf, brick: usize, coords: [usize; 3], field: String, message: String },
    /// A chunk could not be encoded or written during `convert`.
    #[error("{path}: cannot write chunk {chunk:?} (key `{key}`)")]
    WriteChunk {
        path: PathBuf,
        chunk: [usize; 3],
        key: String,
        #[source]
        source: BoxError,
    },
}

impl StoreError {
    pub(crate) fn io(path: impl Into<PathBuf>, action: &'static str, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), action, source }
    }

    pub(crate) fn metadata(path: impl Into<PathBuf>, field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Metadata { path: path.into(), field: field.into(), message: message.into() }
    }

    pub(crate) fn zarr(path: impl Into<PathBuf>, action: impl Into<String>, source: impl Into<BoxError>) -> Self {
        Self::Zarr { path: path.into(), action: action.into(), source: source.into() }
    }

    pub(crate) fn output(path: impl Into<PathBuf>, source: VolumeError) -> Self {
        Self::Output { path: path.into(), source: Box::new(source) }
    }

    /// Maps a volume-crate error about `path`: memory-limit errors become [`StoreError::TooLarge`].
    /// A volume-level error about the store at `path` (its `what`).
    pub fn volume(path: impl Into<PathBuf>, what: &str, source: VolumeError) -> Self {
        match source {
            VolumeError::TooLarge { .. } => {
                Self::TooLarge { path: path.into(), what: what.to_string(), source: Box::new(source) }
            }
            source => Self::Input { path: path.into(), source: Box::new(source) },
        }
    }
}
