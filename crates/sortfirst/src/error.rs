//! Why opening, preparing or rendering failed: one error type for the facade, each variant
//! naming what was being done and keeping its cause (boxed: the causes are large, and every
//! result carries the type) as [`std::error::Error::source`].

use sortfirst_cluster::{Backend, ClusterError};
use sortfirst_store::StoreError;
use sortfirst_volume::VolumeError;
use std::path::PathBuf;

/// What a sink (the caller's code receiving frames) may fail with.
pub type SinkError = Box<dyn std::error::Error + Send + Sync>;

/// Why a volume could not be opened or prepared, or a frame not rendered.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A volume file could not be read.
    #[error("reading {}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why not.
        source: Box<VolumeError>,
    },
    /// A path meant as a brick store is not one, or is damaged.
    #[error("opening the brick store {}", path.display())]
    OpenStore {
        /// The store's directory.
        path: PathBuf,
        /// Why not.
        source: Box<StoreError>,
    },
    /// A path meant as a Zarr array is not one.
    #[error("opening the Zarr array {}", path.display())]
    OpenZarr {
        /// The array's directory.
        path: PathBuf,
        /// Why not.
        source: Box<StoreError>,
    },
    /// The bricks of a store could not be read into memory.
    #[error("reading every brick of {}", path.display())]
    ReadStore {
        /// The store's directory.
        path: PathBuf,
        /// Why not.
        source: Box<StoreError>,
    },
    /// A store's value range cannot be rendered in single precision.
    #[error("{}: the store's value range", path.display())]
    StoreRange {
        /// The store's directory.
        path: PathBuf,
        /// Why not.
        source: Box<VolumeError>,
    },
    /// A volume could not be bricked (brick size, memory).
    #[error("bricking the volume")]
    Brick(#[source] Box<VolumeError>),
    /// A setting is out of its range.
    #[error("{name} {message}")]
    Setting {
        /// The setting.
        name: &'static str,
        /// Its value and the valid range.
        message: String,
    },
    /// A combination of settings that no distribution renders.
    #[error("{0}")]
    Unsupported(String),
    /// A frame's buffers do not fit the memory limit.
    #[error(transparent)]
    Memory(Box<VolumeError>),
    /// The caller's buffer does not hold the image.
    #[error("the output buffer holds {got} bytes; a {width}x{height} RGBA8 image needs {}", width * height * 4)]
    Buffer {
        /// Its length.
        got: usize,
        /// The image's width.
        width: usize,
        /// The image's height.
        height: usize,
    },
    /// The units of a frame failed (a unit, the communication, or the sink).
    #[error("{what} on {units} unit(s) ({backend} backend)")]
    Units {
        /// The distribution that ran.
        what: &'static str,
        /// How many units.
        units: usize,
        /// Where they ran.
        backend: Backend,
        /// What went wrong.
        source: Box<ClusterError>,
    },
    /// An image file could not be written.
    #[error("writing {}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why not.
        source: std::io::Error,
    },
    /// The sink refused a frame of the one-process path.
    #[error("writing the frame's output")]
    Sink(#[source] SinkError),
}
