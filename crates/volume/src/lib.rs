//! Volume data for sortfirst.
//!
//! A [`Volume`] holds point samples on a regular grid in their stored type (u8, u16, i16, f32):
//! a 16-bit CT stays 16-bit. The [`formats`] readers and writers move volumes between files and
//! memory, the [`generate`] module makes deterministic test volumes of any size, and [`bricks`]
//! cuts a volume into uniform bricks with ghost voxels and per-brick value bitmasks (paper §4.1).
//!
//! Architecture invariant: every reader either returns a valid volume or a [`VolumeError`] that
//! names the file and the field; no input makes it panic or allocate more than the memory limit.

pub mod affine;
pub mod bricks;
pub mod error;
pub mod formats;
pub mod generate;
pub mod lod;
pub mod memory;
mod minmax;
pub mod output;
pub mod resample;
pub mod scalar;
pub mod simd;
pub mod volume;

pub use affine::{Affine, GridToWorld, Orientation, Space};
pub use bricks::{BinMask, Brick, BrickGrid, BrickSource, BrickedVolume, N_BINS};
pub use error::VolumeError;
pub use lod::{LevelBricks, LodBrick, LodMap};
pub use scalar::{Scalar, ScalarType, VoxelData, VoxelSlice};
pub use volume::{ValueScale, Volume, VolumeHeader, VolumeView};
