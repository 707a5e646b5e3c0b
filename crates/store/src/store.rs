//! Reading a store: [`BrickStore`] opens the Zarr array, checks its metadata, and serves bricks
//! (their stored regions with ghost voxels, exactly what [`sortfirst_volume::Brick::data`]
//! holds) assembled from the brick's chunk and its neighbours.

use crate::cache::{CacheStats, ChunkCache};
use crate::codec::{inner_codec, zarr_data_type, zarr_type_name, Codec, StoreScalar};
use crate::error::StoreError;
use crate::layout::{self, shell_len};
use crate::level_writer::{ghost_path, level_path};
use crate::metadata::{describe_bins, StoreMetadata, ATTRIBUTE, FORMAT_VERSION};
use crate::ome;
use crate::shard;
use rayon::prelude::*;
use sortfirst_volume::bricks::{BinMapping, ValueRange};
use sortfirst_volume::{
    memory, with_voxels, BinMask, Brick, BrickGrid, BrickedVolume, Scalar, ScalarType, Volume, VolumeHeader, VoxelData,
};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use zarrs::array::{Array, ArrayCreateError, ArrayShardedExt, BytesToBytesCodecTraits};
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
    /// The level read, and how many the store has (1 for stores before format 4).
    level: usize,
    levels: usize,
    /// Format 4: the level array is sharded and each brick's shell is stored.
    shells: Option<Shells>,
}

/// What a multiscale store (format 4) reads bricks with: the level's ghost array, the inner
/// chunks' codecs, and the shard indexes read so far. Shards are read by [`crate::shard`]
/// (their layout is checked against the arrays' metadata at open).
struct Shells {
    ghosts: Array<FilesystemStore>,
    /// The inner chunks' codec and its bytes-to-bytes chain (both arrays use the same).
    codec: Codec,
    chain: Vec<Arc<dyn BytesToBytesCodecTraits>>,
    /// Shards opened (index read, file kept open), by (ghost array?, shard indices).
    index: Mutex<HashMap<ShardId, Arc<OpenShard>>>,
}

/// A shard of a level: whether of the ghost array, and its shard indices (z, y, x).
type ShardId = (bool, [u64; 3]);

/// A shard file held open with its index.
struct OpenShard {
    index: Vec<u64>,
    file: Arc<std::fs::File>,
}

/// Shard files a store keeps open at most (with their indexes; then all are closed and
/// reopened as needed), well below the usual limit of 1024 descriptors a process has.
const MAX_OPEN_SHARDS: usize = 256;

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
        Self::open_level(path, 0, cache_bytes)
    }

    /// Opens level `level` of the store at `path` (0 the finest; a store before format 4 has
    /// level 0 only), keeping up to `cache_bytes` of decoded chunks.
    ///
    /// Checks the Zarr metadata against the sortfirst attributes: shape `[nz, ny, nx]`, data
    /// type, regular chunks of `brick_size`³ (inner chunks of shards from format 4, with the
    /// ghost array beside them), and every attribute field, their consistency and their
    /// checksum (see [`crate::metadata`]); no chunk is read. A missing `zarr.json`, as an
    /// interrupted convert leaves, is an error; so is a Zarr array or OME-Zarr image without
    /// the sortfirst attributes (one another tool wrote), with the `convert` that makes a store
    /// of it.
    pub fn open_level(path: &Path, level: usize, cache_bytes: usize) -> Result<Self, StoreError> {
        let meta_file = path.join("zarr.json");
        if !meta_file.is_file() {
            let why = if path.exists() {
                "no zarr.json in it: not a Zarr array, or an interrupted convert"
            } else {
                "no such store"
            };
            return Err(StoreError::metadata(path, "zarr.json", why));
        }
        let store = Arc::new(FilesystemStore::new(path).map_err(|e| StoreError::zarr(path, "open the directory", e))?);
        let root = read_json(path, &meta_file)?;
        let open = |at: &str| {
            Array::open(store.clone(), at).map_err(|e| match e {
                ArrayCreateError::MissingMetadata => {
                    StoreError::metadata(path, format!("{}/zarr.json", at.trim_start_matches('/')), "missing")
                }
                e => StoreError::zarr(path, format!("read {}/zarr.json", at.trim_start_matches('/')), e),
            })
        };
        let (array, levels, ghosts) = if root.get("node_type").and_then(|t| t.as_str()) == Some("group") {
            let levels = multiscale_levels(path, &root)?;
            if level >= levels {
                return Err(StoreError::InvalidArgument {
                    path: path.to_path_buf(),
                    argument: "level",
                    message: format!("level {level}: the store has levels 0 to {}", levels - 1),
                });
            }
            (open(&level_path(level))?, levels, Some(open(&ghost_path(level))?))
        } else if level > 0 {
            return Err(StoreError::InvalidArgument {
                path: path.to_path_buf(),
                argument: "level",
                message: format!("level {level}: a store of format 3 or older has level 0 only"),
            });
        } else {
            (open("/")?, 1, None)
        };
        let meta = StoreMetadata::from_json(path, array.attributes())?;
        if ghosts.is_some() != (meta.format_version >= 4) {
            return Err(StoreError::metadata(
                path,
                "sortfirst.format_version",
                format!(
                    "version {} in a {} store",
                    meta.format_version,
                    if ghosts.is_some() { "multiscale" } else { "single-array" }
                ),
            ));
        }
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
        for a in std::iter::once(&array).chain(&ghosts) {
            if *a.data_type() != zarr_data_type(t) {
                return Err(StoreError::metadata(
                    path,
                    "data_type",
                    format!("not {} as sortfirst.scalar_type `{t}` needs", zarr_type_name(t)),
                ));
            }
        }
        let b = meta.brick_size;
        let chunk_counts = meta.header.dims.map(|d| d.div_ceil(b));
        let want_grid = [chunk_counts[2], chunk_counts[1], chunk_counts[0]].map(|c| c as u64);
        let inner = array.subchunk_grid();
        let chunk_shape = inner.chunk_shape_u64(&[0, 0, 0]).ok().flatten();
        if inner.grid_shape() != want_grid || chunk_shape.as_deref() != Some(&[b as u64; 3][..]) {
            return Err(StoreError::metadata(
                path,
                "chunk_grid",
                format!("chunks must be regular {b}x{b}x{b} (sortfirst.brick_size), found shape {chunk_shape:?}"),
            ));
        }
        check_shards(path, &level.to_string(), &array)?;
        let shells = match ghosts {
            None => None,
            Some(ghosts) => {
                check_shards(path, &ghost_path(level), &ghosts)?;
                let [cx, cy, cz] = grid.counts().map(|c| c as u64);
                let want = [cz, cy, cx, shell_len(b, meta.ghost) as u64];
                let inner = ghosts.subchunk_grid();
                let sub = inner.chunk_shape_u64(&[0, 0, 0, 0]).ok().flatten();
                if ghosts.shape() != want || sub.as_deref() != Some(&[1, 1, 1, want[3]][..]) {
                    return Err(StoreError::metadata(
                        path,
                        format!("{}/shape", ghost_path(level).trim_start_matches('/')),
                        format!("{:?}, expected {want:?} with one shell per inner chunk", ghosts.shape()),
                    ));
                }
                let level_json = read_json(path, &path.join(level.to_string()).join("zarr.json"))?;
                let codec = inner_codec(&level_json).ok_or_else(|| {
                    StoreError::metadata(
                        path,
                        format!("{level}/zarr.json: codecs"),
                        "not a sharded chain sortfirst writes (bytes, then zstd, blosc or nothing, then crc32c)",
                    )
                })?;
                let chain = codec
                    .bytes_to_bytes(t.size_bytes())
                    .map_err(|m| StoreError::metadata(path, format!("{level}/zarr.json: codecs"), m))?;
                for (json, what) in [
                    (&level_json, level.to_string()),
                    (
                        &read_json(path, &path.join("ghosts").join(level.to_string()).join("zarr.json"))?,
                        ghost_path(level),
                    ),
                ] {
                    let config = &json["codecs"][0]["configuration"];
                    let index_ok = config["index_location"] == "end"
                        && config["index_codecs"]
                            == serde_json::json!([{"name": "bytes", "configuration": {"endian": "little"}}, {"name": "crc32c"}]);
                    if !index_ok {
                        return Err(StoreError::metadata(
                            path,
                            format!("{}/zarr.json: codecs", what.trim_start_matches('/')),
                            "the shard index is not the one sortfirst writes (little-endian bytes and crc32c, at the end)",
                        ));
                    }
                }
                Some(Shells { codec, chain, ghosts, index: Mutex::new(HashMap::new()) })
            }
        };
        Ok(Self {
            path: path.to_path_buf(),
            array,
            meta,
            grid,
            chunk_counts,
            cache: ChunkCache::new(cache_bytes),
            level,
            levels,
            shells,
        })
    }

    /// The level this store reads (0 the finest).
    pub fn level(&self) -> usize {
        self.level
    }

    /// How many levels the store has (1 for stores before format 4).
    pub fn levels(&self) -> usize {
        self.levels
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
    /// pass. Every path from a store to a renderer reads bricks through here or through
    /// [`BrickStore::load_brick`], which checks the same (render units' loaders,
    /// [`BrickStore::read_bricked`]).
    pub fn read_brick(&self, brick_idx: usize) -> Result<VoxelData, StoreError> {
        let data = self.stored_samples(brick_idx, self.shells.is_some())?;
        self.check_brick(brick_idx, &data)?;
        Ok(data)
    }

    /// Brick `brick_idx`'s stored samples assembled from the level's chunks alone (its own and
    /// its neighbours'), as a store without shells (format 3 or older) is read, unchecked: the
    /// same samples as [`BrickStore::read_brick`], for comparing the two ways (benchmarks,
    /// tests).
    pub fn read_brick_from_chunks(&self, brick_idx: usize) -> Result<VoxelData, StoreError> {
        self.stored_samples(brick_idx, false)
    }

    /// Brick `brick_idx` as a render unit's cache holds it: the samples of
    /// [`BrickStore::read_brick`] with their bins and macrocell ranges
    /// ([`Brick::from_stored`]), checked against the brick's metadata as `read_brick` checks
    /// them, from the range the brick's own min/max pass found (one pass over the samples,
    /// not two; floats are checked finite first).
    pub fn load_brick(&self, brick_idx: usize) -> Result<Brick, StoreError> {
        let data = self.stored_samples(brick_idx, self.shells.is_some())?;
        if matches!(&data, VoxelData::F32(v) if v.iter().any(|x| !x.is_finite())) {
            return Err(self.not_finite(brick_idx));
        }
        let c = self.grid.coords(brick_idx);
        let brick = Brick::from_stored(data, &self.grid, &self.meta.mapping(), c)
            .map_err(|e| StoreError::volume(&self.path, &format!("brick {brick_idx} {c:?}"), e))?;
        self.check_range(brick_idx, brick.range)?;
        Ok(brick)
    }

    /// Brick `brick_idx`'s stored region in the store's type ([`BrickStore::brick_samples`]),
    /// after checking the index.
    fn stored_samples(&self, brick_idx: usize, shells: bool) -> Result<VoxelData, StoreError> {
        let n = self.grid.n_bricks();
        if brick_idx >= n {
            return Err(StoreError::NoSuchBrick { path: self.path.clone(), brick: brick_idx, n_bricks: n });
        }
        Ok(match self.meta.header.scalar_type {
            ScalarType::U8 => VoxelData::U8(self.brick_samples(brick_idx, shells)?),
            ScalarType::U16 => VoxelData::U16(self.brick_samples(brick_idx, shells)?),
            ScalarType::I16 => VoxelData::I16(self.brick_samples(brick_idx, shells)?),
            ScalarType::F32 => VoxelData::F32(self.brick_samples(brick_idx, shells)?),
        })
    }

    /// Brick `brick_idx`'s stored region: from its chunk and its shell (`shells`), else from
    /// every chunk the region meets.
    fn brick_samples<T: StoreScalar>(&self, brick_idx: usize, shells: bool) -> Result<Vec<T>, StoreError> {
        let c = self.grid.coords(brick_idx);
        match self.shells.as_ref().filter(|_| shells) {
            Some(sh) => {
                // Read once per brick, so past the cache (`None`; errors name the same brick).
                let chunk = self.chunk::<T>(c, None)?;
                let chunk = T::slice(&chunk).expect("chunk decoded in the store's type");
                let indices = [c[2] as u64, c[1] as u64, c[0] as u64, 0];
                let shell = self.inner_chunk::<T>(&sh.ghosts, &indices, brick_idx, c)?;
                Ok(layout::assemble(&self.grid, c, chunk, &shell))
            }
            None => {
                let (first, ext) = self.grid.stored(c);
                self.read_region(first, ext, Some(brick_idx))
            }
        }
    }

    /// The check of [`BrickStore::read_brick`]: brick `brick_idx`'s samples `data` against its
    /// stored range and mask.
    fn check_brick(&self, brick_idx: usize, data: &VoxelData) -> Result<(), StoreError> {
        match with_voxels!(data, |v| finite_min_max(v)) {
            Some(range) => self.check_range(brick_idx, range),
            None => Err(self.not_finite(brick_idx)),
        }
    }

    fn not_finite(&self, brick_idx: usize) -> StoreError {
        StoreError::BrickMetadata {
            path: self.path.clone(),
            brick: brick_idx,
            coords: self.grid.coords(brick_idx),
            field: format!("sortfirst.bricks.ranges[{brick_idx}]"),
            message: "a sample is NaN or infinite".into(),
        }
    }

    /// Brick `brick_idx`'s samples, of minimum and maximum `[lo, hi]`, against its stored
    /// range and mask.
    fn check_range(&self, brick_idx: usize, [lo, hi]: [f32; 2]) -> Result<(), StoreError> {
        let err = |field: String, message: String| StoreError::BrickMetadata {
            path: self.path.clone(),
            brick: brick_idx,
            coords: self.grid.coords(brick_idx),
            field,
            message,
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
        let bricks =
            (0..self.grid.n_bricks()).into_par_iter().map(|b| self.load_brick(b)).collect::<Result<Vec<_>, _>>()?;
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
        if self.shells.is_some() {
            // Neither cached nor checked for length here: the shells path reads each chunk once.
            let v = self.inner_chunk::<T>(&self.array, &indices, brick, coords)?;
            let data = Arc::new(T::wrap(v));
            if cached {
                self.cache.insert(key, data.clone());
            }
            return Ok(data);
        }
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

impl BrickStore {
    /// The inner chunk `indices` of the sharded `array` (the level array or the ghost array),
    /// decoded. Its shard file must exist and its index be intact; an inner chunk absent from
    /// its shard is all zeros (the fill value).
    fn inner_chunk<T: StoreScalar>(
        &self,
        array: &Array<FilesystemStore>,
        indices: &[u64],
        brick: usize,
        coords: [usize; 3],
    ) -> Result<Vec<T>, StoreError> {
        let sh = self.shells.as_ref().expect("a sharded store");
        let ghost = indices.len() == 4;
        let chunk = [indices[2] as usize, indices[1] as usize, indices[0] as usize];
        let zeros = vec![0; indices.len()];
        let shard_shape = array.chunk_grid().chunk_shape_u64(&zeros).ok().flatten().unwrap_or_default();
        let inner = array.subchunk_grid().chunk_shape_u64(&zeros).ok().flatten().unwrap_or_default();
        let per: Vec<u64> = shard_shape.iter().zip(&inner).map(|(&s, &n)| s / n).collect();
        let shard: Vec<u64> = indices.iter().zip(&per).map(|(&i, &p)| i / p).collect();
        // The inner chunk's place in the shard's C-order index.
        let k = indices.iter().zip(&per).fold(0, |acc, (&i, &p)| acc * p + i % p) as usize;
        let n_inner = per.iter().product::<u64>() as usize;
        let key = || array.chunk_key(&shard).to_string();
        let file = self.path.join(key());
        let corrupt = |source: crate::BoxError| StoreError::CorruptChunk {
            path: self.path.clone(),
            brick,
            coords,
            chunk,
            key: key(),
            source,
        };
        let open = || match std::fs::File::open(&file) {
            Ok(f) => Ok(f),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                Err(StoreError::MissingChunk { path: self.path.clone(), brick, coords, chunk, key: key() })
            }
            Err(e) => Err(corrupt(Box::new(e))),
        };
        let id = (ghost, [shard[0], shard[1], shard[2]]);
        let cached = sh.index.lock().unwrap_or_else(|p| p.into_inner()).get(&id).cloned();
        let shard = match cached {
            Some(shard) => shard,
            None => {
                let f = open()?;
                let index = shard::read_index(&f, n_inner).map_err(|e| corrupt(e.into()))?;
                let shard = Arc::new(OpenShard { index, file: Arc::new(f) });
                let mut map = sh.index.lock().unwrap_or_else(|p| p.into_inner());
                if map.len() >= MAX_OPEN_SHARDS {
                    // Closes every file (the indexes are small, but descriptors are few).
                    map.clear();
                }
                map.insert(id, shard.clone());
                shard
            }
        };
        let (index, f) = (&shard.index, &shard.file);
        let want = inner.iter().product::<u64>() as usize;
        if index[2 * k] == u64::MAX && index[2 * k + 1] == u64::MAX {
            return Ok(vec![T::default(); want]);
        }
        match shard::read_inner(f, index, k).map_err(|e| corrupt(Box::new(e)))? {
            Some(bytes) => shard::decode_inner(sh.codec, &sh.chain, bytes, want).map_err(|e| corrupt(e.into())),
            None => Ok(vec![T::default(); want]),
        }
    }
}

/// The root `zarr.json` of a store as JSON.
fn read_json(path: &Path, file: &Path) -> Result<serde_json::Value, StoreError> {
    let text = std::fs::read(file).map_err(|e| StoreError::io(file, "read", e))?;
    serde_json::from_slice(&text).map_err(|e| StoreError::metadata(path, "zarr.json", format!("not JSON: {e}")))
}

/// The level count of a multiscale store's root group: `attributes.sortfirst.levels`, checked
/// against the OME-Zarr datasets. A group without the sortfirst attributes is an image another
/// tool wrote (or not an image), refused with the convert that makes a store of it.
fn multiscale_levels(path: &Path, root: &serde_json::Value) -> Result<usize, StoreError> {
    let attrs = root.get("attributes").and_then(|a| a.as_object()).cloned().unwrap_or_default();
    let Some(ours) = attrs.get(ATTRIBUTE) else {
        let what = if attrs.contains_key("ome") { "an OME-Zarr image" } else { "a Zarr group" };
        return Err(StoreError::metadata(
            path,
            "zarr.json",
            format!(
                "{what} without sortfirst brick masks (written by another tool?): make a store of it with \
                 `sortfirst convert {} STORE.zarr`",
                path.display()
            ),
        ));
    };
    let version = ours.get("format_version").and_then(|v| v.as_u64()).unwrap_or(0);
    if !(4..=FORMAT_VERSION).contains(&version) {
        return Err(StoreError::metadata(
            path,
            "sortfirst.format_version",
            format!("version {version} in the root group; this build reads multiscale stores of version 4 to {FORMAT_VERSION}"),
        ));
    }
    let levels = ours.get("levels").and_then(|v| v.as_u64()).filter(|&n| (1..=32).contains(&n));
    let datasets = ome::datasets(path, &attrs)?;
    match levels {
        Some(n)
            if datasets.len() == n as usize && datasets.iter().enumerate().all(|(i, d)| d.path == i.to_string()) =>
        {
            Ok(n as usize)
        }
        _ => Err(StoreError::metadata(
            path,
            "sortfirst.levels",
            format!(
                "{:?}, but ome.multiscales lists {} datasets (paths 0, 1, … expected)",
                ours.get("levels"),
                datasets.len()
            ),
        )),
    }
}

/// The minimum and maximum of `v`, `None` when a sample is not finite (or `v` is empty): on
/// the stored type (`min_sample` vectorises), finiteness checked for floats only.
fn finite_min_max<T: Scalar>(v: &[T]) -> Option<[f32; 2]> {
    let first = *v.first()?;
    if T::TYPE == ScalarType::F32 && v.iter().any(|x| !x.to_f32().is_finite()) {
        return None;
    }
    let (lo, hi) = v.iter().fold((first, first), |(lo, hi), &x| (lo.min_sample(x), hi.max_sample(x)));
    Some([lo.to_f32(), hi.to_f32()])
}

/// Refuses an array (`what`, inside the store at `path`) whose shards do not hold a whole
/// number (at least one) of inner chunks along every axis: the shard index would not describe
/// them.
fn check_shards(path: &Path, what: &str, array: &Array<FilesystemStore>) -> Result<(), StoreError> {
    let zeros = vec![0; array.dimensionality()];
    let shard = array.chunk_grid().chunk_shape_u64(&zeros).ok().flatten();
    let inner = array.subchunk_grid().chunk_shape_u64(&zeros).ok().flatten();
    let whole = match (&shard, &inner) {
        (Some(s), Some(n)) => s.len() == n.len() && s.iter().zip(n).all(|(&s, &n)| n > 0 && s >= n && s % n == 0),
        _ => false,
    };
    if whole {
        Ok(())
    } else {
        Err(StoreError::metadata(
            path,
            format!("{}/zarr.json: chunk_grid", what.trim_start_matches('/')),
            format!("shards of {shard:?} samples do not hold whole inner chunks of {inner:?}"),
        ))
    }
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
