//! Reading a store: [`BrickStore`] opens the Zarr array, checks its metadata, and serves bricks
//! (their stored regions with ghost voxels, exactly what [`sortfirst_volume::Brick::data`]
//! holds) assembled from the brick's chunk and its neighbours.

use crate::cache::{CacheStats, ChunkCache};
use crate::codec::{zarr_data_type, zarr_type_name, StoreScalar};
use crate::error::StoreError;
use crate::metadata::{describe_bins, StoreMetadata};
use rayon::prelude::*;
use sortfirst_volume::bricks::{BinMapping, ValueRange};
use sortfirst_volume::{
    memory, with_voxels, BinMask, Brick, BrickGrid, BrickedVolume, Scalar, ScalarType, Volume, VolumeHeader, VoxelData,
};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use zarrs::array::{Array, ArrayCreateError};
use zarrs::filesystem::FilesystemStore;

/// Decoded-chunk cache budget of [`BrickStore::open`].
pub const DEFAULT_CACHE_BYTES: usize = 128 << 20;

/// A bricked volume on disk, opened for reading. Cheap to share: every method takes `&self`,
/// and it is `Send + Sync`, so render units read bricks from background threads.
pub struct BrickStore {
    path: PathBuf,
    array: Array<FilesystemStore>,
    meta: StoreMetadata,
    grid: BrickGrid,
    /// Chunks per axis, x first (the Zarr chunk grid reversed).
    chunk_counts: [usize; 3],
    cache: ChunkCache,
}

impl std::fmt::Debug for BrickStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BrickStore")
            .field("path", &self.path)
            .field("header", &self.meta.header)
            .field("brick_size", &self.meta.brick_size)
            .finish_non_exhaustive()
    }
}

impl BrickStore {
    /// Opens the store at `path` with a decoded-chunk cache of [`DEFAULT_CACHE_BYTES`].
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        Self::open_with_cache(path, DEFAULT_CACHE_BYTES)
    }

    /// Opens the store at `path`, keeping up to `cache_bytes` of decoded chunks (0: none).
    ///
    /// Checks the Zarr metadata against the sortfirst attributes: shape `[nz, ny, nx]`, data
    /// type, regular chunks of `brick_size`³, and every attribute field, their consistency and
    /// their checksum (see [`crate::metadata`]); no chunk is read. A missing `zarr.json`, as an
    /// interrupted convert leaves, is an error; so is a Zarr array without the sortfirst
    /// attributes (one another tool wrote), with the `convert` that makes a store of it.
    pub fn open_with_cache(path: &Path, cache_bytes: usize) -> Result<Self, StoreError> {
        let meta_file = path.join("zarr.json");
        if !meta_file.is_file() {
            let why = if path.exists() {
                "no zarr.json in it: not a Zarr array, or an interrupted convert"
            } else {
                "no such store"
            };
            return Err(StoreError::metadata(path, "zarr.json", why));
        }
        let store = FilesystemStore::new(path).map_err(|e| StoreError::zarr(path, "open the directory", e))?;
        let array = Array::open(Arc::new(store), "/").map_err(|e| match e {
            ArrayCreateError::MissingMetadata => StoreError::metadata(path, "zarr.json", "missing"),
            e => StoreError::zarr(path, "read zarr.json", e),
        })?;
        let meta = StoreMetadata::from_json(path, array.attributes())?;
        let grid = meta.grid();
        let [nx, ny, nz] = meta.header.dims;
        let shape = [nz as u64, ny as u64, nx as u64];
        if array.shape() != shape {
            return Err(StoreError::metadata(
                path,
                "shape",
                format!(
                    "{:?}, but sortfirst.dims {:?} needs [nz, ny, nx] = {shape:?}",
                    array.shape(),
                    meta.header.dims
                ),
            ));
        }
        let t = meta.header.scalar_type;
        if *array.data_type() != zarr_data_type(t) {
            return Err(StoreError::metadata(
                path,
                "data_type",
                format!("not {} as sortfirst.scalar_type `{t}` needs", zarr_type_name(t)),
            ));
        }
        let b = meta.brick_size;
        let chunk_counts = meta.header.dims.map(|d| d.div_ceil(b));
        let want_grid = [chunk_counts[2], chunk_counts[1], chunk_counts[0]].map(|c| c as u64);
        let chunk_shape = array.chunk_shape_usize(&[0, 0, 0]).ok();
        if array.chunk_grid_shape() != want_grid || chunk_shape.as_deref() != Some(&[b, b, b][..]) {
            return Err(StoreError::metadata(
                path,
                "chunk_grid",
                format!("chunks must be regular {b}x{b}x{b} (sortfirst.brick_size), found shape {chunk_shape:?}"),
            ));
        }
        Ok(Self { path: path.to_path_buf(), array, meta, grid, chunk_counts, cache: ChunkCache::new(cache_bytes) })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The volume's header: dims, spacing, origin, stored type and value scale.
    pub fn header(&self) -> VolumeHeader {
        self.meta.header.clone()
    }

    /// The brick grid: the same geometry [`sortfirst_volume::BrickedVolume`] uses for this
    /// volume and brick size.
    pub fn grid(&self) -> BrickGrid {
        self.grid
    }

    /// The map from stored values to bins, over the volume's stored value range.
    pub fn bin_mapping(&self) -> BinMapping {
        self.meta.mapping()
    }

    /// The volume's stored minimum and maximum.
    pub fn value_range(&self) -> [f32; 2] {
        self.meta.value_range
    }

    /// The layout version of the store's attributes (1 or 2, see [`crate::metadata`]).
    pub fn format_version(&self) -> u64 {
        self.meta.format_version
    }

    /// Whether the attributes carry a checksum (which matched): version 2 stores. A version 1
    /// store's masks are checked against each brick's samples only when the brick is read.
    pub fn is_checksummed(&self) -> bool {
        self.meta.checksummed
    }

    /// The brick size (cells per brick and samples per chunk along each axis).
    pub fn brick_size(&self) -> usize {
        self.meta.brick_size
    }

    /// The bins a trilinear sample in brick `brick_idx` can take (as
    /// [`sortfirst_volume::Brick::bins`]).
    ///
    /// # Panics
    /// When `brick_idx` is not below `grid().n_bricks()`.
    pub fn brick_bins(&self, brick_idx: usize) -> BinMask {
        self.meta.bins[brick_idx]
    }

    /// The stored minimum and maximum over brick `brick_idx`'s stored region (as
    /// [`sortfirst_volume::Brick::range`]).
    ///
    /// # Panics
    /// When `brick_idx` is not below `grid().n_bricks()`.
    pub fn brick_range(&self, brick_idx: usize) -> ValueRange {
        self.meta.ranges[brick_idx]
    }

    /// Hits and misses of the decoded-chunk cache so far.
    pub fn cache_stats(&self) -> CacheStats {
        self.cache.stats()
    }

    /// Drops every decoded chunk held by the cache.
    pub fn clear_cache(&self) {
        self.cache.clear();
    }

    /// The stored samples of brick `brick_idx`: the region [`BrickGrid::stored`] gives for its
    /// coordinates (owned range plus ghost layer, clamped to the volume), `x` fastest, in the
    /// volume's stored type. Equal to [`sortfirst_volume::Brick::data`] of the same brick.
    ///
    /// A chunk that is missing or cannot be decoded gives [`StoreError::MissingChunk`] or
    /// [`StoreError::CorruptChunk`], naming the brick, its coordinates and the chunk.
    ///
    /// The samples are checked against the brick's metadata: their minimum and maximum must lie
    /// in its stored range and every bin they span in its mask, else
    /// [`StoreError::BrickMetadata`]. A mask missing a bin the samples take means culling by the
    /// masks drops visible samples; this catches it even when the attributes were edited
    /// consistently (and their checksum with them) or carry none (version 1). The samples'
    /// range spans exactly the bins their cells do
    /// ([`sortfirst_volume::bricks::BinMapping::bins_spanning`]), so the check is
    /// the one [`Brick::from_stored`]'s recomputed mask would give, at the cost of one min/max
    /// pass. Every path from a store to a renderer reads bricks through here (render units'
    /// loaders, [`BrickStore::read_bricked`]).
    pub fn read_brick(&self, brick_idx: usize) -> Result<VoxelData, StoreError> {
        let n = self.grid.n_bricks();
        if brick_idx >= n {
            return Err(StoreError::NoSuchBrick { path: self.path.clone(), brick: brick_idx, n_bricks: n });
        }
        let coords = self.grid.coords(brick_idx);
        let (first, ext) = self.grid.stored(coords);
        let data = match self.meta.header.scalar_type {
            ScalarType::U8 => VoxelData::U8(self.read_region(first, ext, Some(brick_idx))?),
            ScalarType::U16 => VoxelData::U16(self.read_region(first, ext, Some(brick_idx))?),
            ScalarType::I16 => VoxelData::I16(self.read_region(first, ext, Some(brick_idx))?),
            ScalarType::F32 => VoxelData::F32(self.read_region(first, ext, Some(brick_idx))?),
        };
        self.check_brick(brick_idx, &data)?;
        Ok(data)
    }

    /// The check of [`BrickStore::read_brick`]: brick `brick_idx`'s samples `data` against its
    /// stored range and mask.
    fn check_brick(&self, brick_idx: usize, data: &VoxelData) -> Result<(), StoreError> {
        let err = |field: String, message: String| StoreError::BrickMetadata {
            path: self.path.clone(),
            brick: brick_idx,
            coords: self.grid.coords(brick_idx),
            field,
            message,
        };
        let Some([lo, hi]) = with_voxels!(data, |v| finite_min_max(v)) else {
            let field = format!("sortfirst.bricks.ranges[{brick_idx}]");
            return Err(err(field, "a sample is NaN or infinite".into()));
        };
        let range = self.meta.ranges[brick_idx];
        let mapping = self.meta.mapping();
        let took = mapping.bins_spanning([lo, hi]);
        let stored = self.meta.bins[brick_idx];
        let missing = BinMask(std::array::from_fn(|w| took.0[w] & !stored.0[w]));
        if !missing.is_empty() {
            return Err(err(
                format!("sortfirst.bricks.bins[{brick_idx}]"),
                format!(
                    "the samples span [{lo}, {hi}], bins {}, but the mask lacks bins {}",
                    describe_bins(&took),
                    describe_bins(&missing)
                ),
            ));
        }
        if lo < range[0] || hi > range[1] {
            return Err(err(
                format!("sortfirst.bricks.ranges[{brick_idx}]"),
                format!("the samples span [{lo}, {hi}], outside the stored range {range:?}"),
            ));
        }
        Ok(())
    }

    /// Reads the whole volume into memory, after checking it fits the memory limit. For small
    /// stores and tests; a renderer reads bricks. Chunks bypass the cache, and the samples are
    /// not checked against the masks (see [`BrickStore::read_slab`]).
    pub fn read_volume(&self) -> Result<Volume, StoreError> {
        let header = &self.meta.header;
        memory::check_fits(
            &format!("reading the whole store ({:?} {})", header.dims, header.scalar_type),
            header.data_bytes(),
        )
        .map_err(|e| StoreError::volume(&self.path, "the volume does not fit in memory", e))?;
        let dims = header.dims;
        let data = match header.scalar_type {
            ScalarType::U8 => VoxelData::U8(self.read_region([0; 3], dims, None)?),
            ScalarType::U16 => VoxelData::U16(self.read_region([0; 3], dims, None)?),
            ScalarType::I16 => VoxelData::I16(self.read_region([0; 3], dims, None)?),
            ScalarType::F32 => VoxelData::F32(self.read_region([0; 3], dims, None)?),
        };
        Volume::new(header, data).map_err(|e| StoreError::volume(&self.path, "the stored samples", e))
    }

    /// The z-planes `z` (whole planes, x fastest), read from their chunk layers without the
    /// cache: what a convert of the store streams. Not checked against the masks (nothing
    /// culls by them on this path; a convert recomputes them).
    pub fn read_slab(&self, z: std::ops::Range<usize>) -> Result<VoxelData, StoreError> {
        let [nx, ny, _] = self.meta.header.dims;
        let (first, ext) = ([0, 0, z.start], [nx, ny, z.len()]);
        Ok(match self.meta.header.scalar_type {
            ScalarType::U8 => VoxelData::U8(self.read_region(first, ext, None)?),
            ScalarType::U16 => VoxelData::U16(self.read_region(first, ext, None)?),
            ScalarType::I16 => VoxelData::I16(self.read_region(first, ext, None)?),
            ScalarType::F32 => VoxelData::F32(self.read_region(first, ext, None)?),
        })
    }

    /// Reads every brick into memory, after checking the bricks fit the memory limit: the
    /// volume bricked as [`BrickedVolume::from_volume`] bricks it, without the whole volume
    /// ever being in memory unbricked (for renderers that hold every brick: sort-last, shadows).
    pub fn read_bricked(&self) -> Result<BrickedVolume, StoreError> {
        let header = &self.meta.header;
        memory::check_fits(
            &format!(
                "every brick of the store ({:?} {}, bricks of {})",
                header.dims, header.scalar_type, self.meta.brick_size
            ),
            BrickedVolume::bytes_for(&self.grid, header.scalar_type.size_bytes()),
        )
        .map_err(|e| StoreError::volume(&self.path, "the bricks do not fit in memory", e))?;
        let mapping = self.bin_mapping();
        let bricks = (0..self.grid.n_bricks())
            .into_par_iter()
            .map(|b| {
                let data = self.read_brick(b)?;
                Brick::from_stored(data, &self.grid, &mapping, self.grid.coords(b))
                    .map_err(|e| StoreError::volume(&self.path, &format!("brick {b}"), e))
            })
            .collect::<Result<Vec<_>, _>>()?;
        BrickedVolume::from_bricks(self.grid, mapping, header.spacing, header.origin, bricks)
            .map_err(|e| StoreError::volume(&self.path, "the bricks read", e))
    }

    /// The samples of the box `first .. first + ext` (volume coordinates, x fastest), copied
    /// out of every chunk the box meets. `brick` (the brick being read, named in errors) goes
    /// through the cache; `None` (the whole volume) bypasses it.
    fn read_region<T: StoreScalar>(
        &self,
        first: [usize; 3],
        ext: [usize; 3],
        brick: Option<usize>,
    ) -> Result<Vec<T>, StoreError> {
        let b = self.meta.brick_size;
        let mut out = vec![T::default(); ext.iter().product()];
        let lo_chunk = first.map(|f| f / b);
        let hi_chunk: [usize; 3] = std::array::from_fn(|a| (first[a] + ext[a] - 1) / b);
        for cz in lo_chunk[2]..=hi_chunk[2] {
            for cy in lo_chunk[1]..=hi_chunk[1] {
                for cx in lo_chunk[0]..=hi_chunk[0] {
                    let c = [cx, cy, cz];
                    let chunk = self.chunk::<T>(c, brick)?;
                    let src = T::slice(&chunk).expect("chunk decoded in the store's type");
                    // The part of the box inside this chunk, volume coordinates, half-open.
                    let lo: [usize; 3] = std::array::from_fn(|a| first[a].max(c[a] * b));
                    let hi: [usize; 3] = std::array::from_fn(|a| (first[a] + ext[a]).min((c[a] + 1) * b));
                    let len = hi[0] - lo[0];
                    for z in lo[2]..hi[2] {
                        for y in lo[1]..hi[1] {
                            let s = (lo[0] - cx * b) + b * ((y - cy * b) + b * (z - cz * b));
                            let d = (lo[0] - first[0]) + ext[0] * ((y - first[1]) + ext[1] * (z - first[2]));
                            out[d..d + len].copy_from_slice(&src[s..s + len]);
                        }
                    }
                }
            }
        }
        Ok(out)
    }

    /// The decoded chunk at chunk coordinates `c` (x first), from the cache or the store. Errors
    /// name `brick`, or without one the brick whose owned range starts in the chunk (the last
    /// brick for the one-plane chunks past the last brick).
    fn chunk<T: StoreScalar>(&self, c: [usize; 3], brick: Option<usize>) -> Result<Arc<VoxelData>, StoreError> {
        let cached = brick.is_some();
        let counts = self.grid.counts();
        let brick = brick.unwrap_or_else(|| self.grid.index(std::array::from_fn(|a| c[a].min(counts[a] - 1))));
        let key = c[0] + self.chunk_counts[0] * (c[1] + self.chunk_counts[1] * c[2]);
        if cached {
            if let Some(hit) = self.cache.get(key) {
                return Ok(hit);
            }
        }
        let indices = [c[2] as u64, c[1] as u64, c[0] as u64];
        let b = self.meta.brick_size;
        let coords = self.grid.coords(brick);
        let store_key = || self.array.chunk_key(&indices).to_string();
        let data = match self.array.retrieve_chunk_if_exists::<Vec<T>>(&indices) {
            Ok(Some(v)) if v.len() == b * b * b => Arc::new(T::wrap(v)),
            Ok(Some(v)) => {
                return Err(StoreError::CorruptChunk {
                    path: self.path.clone(),
                    brick,
                    coords,
                    chunk: c,
                    key: store_key(),
                    source: format!("decoded to {} samples, expected {}", v.len(), b * b * b).into(),
                })
            }
            Ok(None) => {
                return Err(StoreError::MissingChunk {
                    path: self.path.clone(),
                    brick,
                    coords,
                    chunk: c,
                    key: store_key(),
                })
            }
            Err(e) => {
                return Err(StoreError::CorruptChunk {
                    path: self.path.clone(),
                    brick,
                    coords,
                    chunk: c,
                    key: store_key(),
                    source: Box::new(e),
                })
            }
        };
        if cached {
            self.cache.insert(key, data.clone());
        }
        Ok(data)
    }
}

/// The minimum and maximum of `v`, `None` when a sample is not finite (or `v` is empty).
fn finite_min_max<T: Scalar>(v: &[T]) -> Option<[f32; 2]> {
    let mut r = [f32::INFINITY, f32::NEG_INFINITY];
    for x in v {
        let x = x.to_f32();
        if !x.is_finite() {
            return None;
        }
        r = [r[0].min(x), r[1].max(x)];
    }
    (r[0] <= r[1]).then_some(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brick_store_is_send_and_sync() {
        fn check<T: Send + Sync>() {}
        check::<BrickStore>();
    }
}
