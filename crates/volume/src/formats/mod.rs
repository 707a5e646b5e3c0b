//! File formats. (Being written: see the formats helper's task.)
use crate::error::VolumeError;
use crate::scalar::VoxelData;
use crate::volume::{Volume, VolumeHeader};
use std::path::Path;

/// Streams a volume to a file slab by slab (whole z-planes, `i` fastest), so a generator never
/// needs the whole volume in memory. Writes to a temporary name; `finish` renames it into place.
pub trait SlabWriter {
    /// Appends the next whole z-planes, in the header's type.
    fn write_slab(&mut self, data: &VoxelData) -> Result<(), VolumeError>;
    /// Checks every sample was written, flushes and renames the temporary file into place.
    fn finish(self: Box<Self>) -> Result<(), VolumeError>;
}

pub fn create_writer(_path: &Path, _header: &VolumeHeader) -> Result<Box<dyn SlabWriter>, VolumeError> {
    Err(VolumeError::Invalid("formats not written yet".into()))
}

pub fn read_volume(_path: &Path) -> Result<Volume, VolumeError> {
    Err(VolumeError::Invalid("formats not written yet".into()))
}

pub fn write_volume(path: &Path, volume: &Volume) -> Result<(), VolumeError> {
    let mut w = create_writer(path, &volume.header())?;
    w.write_slab(volume.data())?;
    w.finish()
}
