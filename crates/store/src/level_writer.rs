//! [`LevelWriter`]: one level of a multiscale store written from a stream of z-planes, the
//! next level fed from it as it goes.
//!
//! A level takes its planes in order, in any batches. It keeps a window of the planes its next
//! chunk layer needs (the layer's `B` planes, the ghost plane before and the two after), and
//! once they are all there writes the layer's shards of the level array and, for the bricks
//! whose owned range starts in the layer, their shells ([`crate::layout`]) into the ghost
//! array, then drops the planes no later layer needs. Every plane is folded into the value range
//! of each brick whose stored region holds it, and pairs of planes are averaged
//! ([`crate::pyramid`]) into the next level's planes. Memory: `B + 3` planes per level.

use crate::codec::{zarr_data_type, zero_fill, Codec, StoreScalar};
use crate::error::StoreError;
use crate::layout::{self, shell_len, SHARD_BRICKS};
use crate::metadata::{StoreMetadata, ATTRIBUTE, FORMAT_VERSION};
use crate::pyramid;
use crate::shard::{self, encode_inner};
use rayon::prelude::*;
use sortfirst_volume::bricks::{BinMapping, ValueRange, DEFAULT_GHOST};
use sortfirst_volume::{BrickGrid, Scalar, VolumeHeader};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use zarrs::array::{Array, ArrayBuilder, BytesToBytesCodecTraits};
use zarrs::filesystem::FilesystemStore;
use zarrs::storage::WritableStorageTraits;

/// The path of level `level`'s array in a multiscale store.
pub fn level_path(level: usize) -> String {
    format!("/{level}")
}

/// The path of level `level`'s ghost array.
pub fn ghost_path(level: usize) -> String {
    format!("/ghosts/{level}")
}

/// A level being written.
pub struct LevelWriter<T: StoreScalar> {
    tmp: PathBuf,
    store: Arc<FilesystemStore>,
    /// The inner chunks' codec and its bytes-to-bytes chain.
    codec: Codec,
    chain: Vec<Arc<dyn BytesToBytesCodecTraits>>,
    header: VolumeHeader,
    grid: BrickGrid,
    array: Array<FilesystemStore>,
    ghosts: Array<FilesystemStore>,
    /// The planes held, from `window_start`, x fastest.
    window: Vec<T>,
    window_start: usize,
    received: usize,
    next_layer: usize,
    ranges: Vec<ValueRange>,
    /// A plane waiting for its pair before the next level gets their mean.
    unpaired: Option<Vec<T>>,
    child: Option<Box<LevelWriter<T>>>,
}

impl<T: StoreScalar> LevelWriter<T> {
    /// The writer of level `level` (of `levels`) with header `header`, and of the levels below.
    pub fn new(
        store: &Arc<FilesystemStore>,
        tmp: &Path,
        header: VolumeHeader,
        brick_size: usize,
        codec: Codec,
        level: usize,
        levels: usize,
    ) -> Result<Self, StoreError> {
        let grid = BrickGrid::new(header.dims, brick_size, DEFAULT_GHOST).map_err(|e| StoreError::InvalidArgument {
            path: tmp.to_path_buf(),
            argument: "brick_size",
            message: e.to_string(),
        })?;
        let b = brick_size as u64;
        let chain = codec.bytes_to_bytes(T::TYPE.size_bytes()).map_err(|m| StoreError::InvalidArgument {
            path: tmp.to_path_buf(),
            argument: "codec",
            message: m,
        })?;
        let dims = header.dims;
        let shape = vec![dims[2] as u64, dims[1] as u64, dims[0] as u64];
        let shard = vec![b, b * SHARD_BRICKS as u64, b * SHARD_BRICKS as u64];
        let create = |e| StoreError::zarr(tmp, "create the array", e);
        let array = ArrayBuilder::new(shape, shard, zarr_data_type(T::TYPE), zero_fill(T::TYPE))
            .subchunk_shape(vec![b; 3])
            .bytes_to_bytes_codecs(chain.clone())
            .dimension_names(Some(["z", "y", "x"]))
            .build(store.clone(), &level_path(level))
            .map_err(create)?;
        let [cx, cy, cz] = grid.counts().map(|c| c as u64);
        let len = shell_len(brick_size, DEFAULT_GHOST) as u64;
        let s = SHARD_BRICKS as u64;
        let ghosts =
            ArrayBuilder::new(vec![cz, cy, cx, len], vec![1, s, s, len], zarr_data_type(T::TYPE), zero_fill(T::TYPE))
                .subchunk_shape(vec![1, 1, 1, len])
                .bytes_to_bytes_codecs(chain.clone())
                .dimension_names(Some(["brick_z", "brick_y", "brick_x", "shell"]))
                .build(store.clone(), &ghost_path(level))
                .map_err(create)?;
        let child = if level + 1 < levels {
            let h = pyramid::coarser_header(&header);
            Some(Box::new(Self::new(store, tmp, h, brick_size, codec, level + 1, levels)?))
        } else {
            None
        };
        let ranges = vec![[f32::INFINITY, f32::NEG_INFINITY]; grid.n_bricks()];
        Ok(Self {
            tmp: tmp.to_path_buf(),
            store: store.clone(),
            codec,
            chain,
            header,
            grid,
            array,
            ghosts,
            window: Vec::new(),
            window_start: 0,
            received: 0,
            next_layer: 0,
            ranges,
            unpaired: None,
            child,
        })
    }

    fn plane(&self) -> usize {
        self.header.dims[0] * self.header.dims[1]
    }

    /// Takes the next planes (a whole number of planes, x fastest), writing every chunk layer
    /// they complete.
    pub fn push(&mut self, planes: &[T]) -> Result<(), StoreError> {
        let plane = self.plane();
        assert_eq!(planes.len() % plane, 0, "whole planes");
        let n = planes.len() / plane;
        assert!(self.received + n <= self.header.dims[2], "more planes than the level has");
        self.fold_ranges(planes, self.received);
        self.window.extend_from_slice(planes);
        self.received += n;
        if self.child.is_some() {
            self.feed_child(planes)?;
        }
        let (b, nz) = (self.grid.brick_size(), self.header.dims[2]);
        let layers = nz.div_ceil(b);
        while self.next_layer < layers && self.received >= ((self.next_layer + 1) * b + 1 + DEFAULT_GHOST).min(nz) {
            self.write_layer(self.next_layer)?;
            self.next_layer += 1;
            // The next layer's shells start at its ghost plane.
            let keep_from = (self.next_layer * b).saturating_sub(DEFAULT_GHOST).min(self.received);
            let drop = (keep_from - self.window_start) * plane;
            self.window.drain(..drop);
            self.window_start = keep_from;
        }
        Ok(())
    }

    /// Folds planes `z0..` into the value range of every brick whose stored region holds them.
    fn fold_ranges(&mut self, planes: &[T], z0: usize) {
        let plane = self.plane();
        let per_plane: Vec<Vec<ValueRange>> = planes.par_chunks(plane).map(|p| column_ranges(p, &self.grid)).collect();
        let [cx, cy, cz] = self.grid.counts();
        let b = self.grid.brick_size();
        for (dz, cols) in per_plane.iter().enumerate() {
            let z = z0 + dz;
            for bz in (z / b).saturating_sub(1)..=(z / b + 1).min(cz - 1) {
                let (first, ext) = self.grid.stored([0, 0, bz]);
                if z < first[2] || z >= first[2] + ext[2] {
                    continue;
                }
                for (r, c) in self.ranges[bz * cx * cy..(bz + 1) * cx * cy].iter_mut().zip(cols) {
                    *r = [r[0].min(c[0]), r[1].max(c[1])];
                }
            }
        }
    }

    /// Pairs of planes, averaged, to the next level.
    fn feed_child(&mut self, planes: &[T]) -> Result<(), StoreError> {
        let [nx, ny, _] = self.header.dims;
        let plane = nx * ny;
        let mut rest = planes;
        if let Some(mut first) = self.unpaired.take() {
            first.extend_from_slice(&rest[..plane]);
            rest = &rest[plane..];
            let coarse = pyramid::downsample_plane(&first, nx, ny);
            self.child.as_mut().expect("a next level").push(&coarse)?;
        }
        let pairs = rest.len() / (2 * plane);
        if pairs > 0 {
            let coarse: Vec<T> = rest[..pairs * 2 * plane]
                .par_chunks(2 * plane)
                .flat_map_iter(|pair| pyramid::downsample_plane(pair, nx, ny))
                .collect();
            self.child.as_mut().expect("a next level").push(&coarse)?;
        }
        if rest.len() > pairs * 2 * plane {
            self.unpaired = Some(rest[pairs * 2 * plane..].to_vec());
        }
        Ok(())
    }

    /// Writes chunk layer `cz`'s shards, and the shells of the bricks of layer `cz`: every
    /// inner chunk of the layer cut from the window and encoded in parallel, then each shard's
    /// file ([`crate::shard`]).
    fn write_layer(&self, cz: usize) -> Result<(), StoreError> {
        let [nx, ny, nz] = self.header.dims;
        let b = self.grid.brick_size();
        let at = |x: usize, y: usize, z: usize| x + nx * (y + ny * (z - self.window_start));
        let z = cz * b..((cz + 1) * b).min(nz);
        let counts = [nx.div_ceil(b), ny.div_ceil(b)];
        let chunks: Vec<Option<Vec<u8>>> = (0..counts[0] * counts[1])
            .into_par_iter()
            .map(|i| {
                let (x0, y0) = (i % counts[0] * b, i / counts[0] * b);
                let mut buf = vec![T::default(); b * b * b];
                let w = b.min(nx - x0);
                for (dz, zz) in z.clone().enumerate() {
                    for dy in 0..b.min(ny - y0) {
                        let from = at(x0, y0 + dy, zz);
                        buf[b * (dy + b * dz)..][..w].copy_from_slice(&self.window[from..from + w]);
                    }
                }
                encode_inner(self.codec, &self.chain, &buf)
            })
            .collect::<Result<_, String>>()
            .map_err(|e| self.write_error(&self.array, [0, 0, cz], &[cz as u64, 0, 0], e))?;
        self.write_shards(&self.array, cz, counts, chunks)?;
        let [cx, cy, bz_count] = self.grid.counts();
        if cz >= bz_count {
            return Ok(());
        }
        let len = shell_len(b, DEFAULT_GHOST);
        let shells: Vec<Option<Vec<u8>>> = (0..cx * cy)
            .into_par_iter()
            .map(|i| {
                let mut buf = vec![T::default(); len];
                layout::split(&self.grid, [i % cx, i / cx, cz], &mut buf, |p, n| {
                    let k = at(p[0], p[1], p[2]);
                    &self.window[k..k + n]
                });
                encode_inner(self.codec, &self.chain, &buf)
            })
            .collect::<Result<_, String>>()
            .map_err(|e| self.write_error(&self.ghosts, [0, 0, cz], &[cz as u64, 0, 0, 0], e))?;
        self.write_shards(&self.ghosts, cz, [cx, cy], shells)
    }

    /// Writes the shards of layer `cz` of `array` from its encoded inner chunks (`counts` of
    /// them along x and y, x fastest), [`SHARD_BRICKS`]² per shard; inner chunks past the
    /// array are absent.
    fn write_shards(
        &self,
        array: &Array<FilesystemStore>,
        cz: usize,
        counts: [usize; 2],
        mut chunks: Vec<Option<Vec<u8>>>,
    ) -> Result<(), StoreError> {
        let s = SHARD_BRICKS;
        let shards = [counts[0].div_ceil(s), counts[1].div_ceil(s)];
        let ghost = array.dimensionality() == 4;
        let shard_files: Vec<(Vec<u64>, Vec<u8>)> = (0..shards[0] * shards[1])
            .map(|i| {
                let (sx, sy) = (i % shards[0], i / shards[0]);
                let inner: Vec<Option<Vec<u8>>> = (0..s * s)
                    .map(|k| {
                        let (x, y) = (sx * s + k % s, sy * s + k / s);
                        if x < counts[0] && y < counts[1] {
                            chunks[x + counts[0] * y].take()
                        } else {
                            None
                        }
                    })
                    .collect();
                let mut indices = vec![cz as u64, sy as u64, sx as u64];
                if ghost {
                    indices.push(0);
                }
                (indices, shard::assemble(&inner))
            })
            .collect();
        shard_files.into_par_iter().try_for_each(|(indices, bytes)| {
            let key = array.chunk_key(&indices);
            self.store
                .set(&key, bytes.into())
                .map_err(|e| self.write_error(array, [indices[2] as usize, indices[1] as usize, cz], &indices, e))
        })
    }

    fn write_error(
        &self,
        array: &Array<FilesystemStore>,
        chunk: [usize; 3],
        indices: &[u64],
        e: impl Into<crate::BoxError>,
    ) -> StoreError {
        StoreError::WriteChunk {
            path: self.tmp.clone(),
            chunk,
            key: array.chunk_key(indices).to_string(),
            source: e.into(),
        }
    }

    /// Writes what is left (the last layers, the next levels) and every level's metadata;
    /// returns the levels' metadata, finest first.
    pub fn finish(mut self) -> Result<Vec<StoreMetadata>, StoreError> {
        assert_eq!(self.received, self.header.dims[2], "every plane of the level pushed");
        let mut levels = Vec::new();
        if let Some(mut child) = self.child.take() {
            if let Some(last) = self.unpaired.take() {
                let [nx, ny, _] = self.header.dims;
                child.push(&pyramid::downsample_plane(&last, nx, ny))?;
            }
            levels = child.finish()?;
        }
        // Every sample lies in some brick's stored region, so the bricks' ranges give the level's.
        let value_range =
            self.ranges.iter().fold([f32::INFINITY, f32::NEG_INFINITY], |a, r| [a[0].min(r[0]), a[1].max(r[1])]);
        let mapping = BinMapping { min: value_range[0], max: value_range[1] };
        let meta = StoreMetadata {
            format_version: FORMAT_VERSION,
            checksummed: true,
            header: self.header.clone(),
            value_range,
            brick_size: self.grid.brick_size(),
            ghost: DEFAULT_GHOST,
            bins: self.ranges.iter().map(|r| mapping.bins_spanning(*r)).collect(),
            ranges: std::mem::take(&mut self.ranges),
        };
        self.array.attributes_mut().insert(ATTRIBUTE.to_string(), meta.to_json());
        self.array.store_metadata().map_err(|e| StoreError::zarr(&self.tmp, "write a level's zarr.json", e))?;
        self.ghosts.store_metadata().map_err(|e| StoreError::zarr(&self.tmp, "write a ghost array's zarr.json", e))?;
        levels.insert(0, meta);
        Ok(levels)
    }
}

/// For one z-plane: per brick column `(bx, by)` (x fastest), the min and max of the plane's
/// samples inside the brick's stored x and y ranges.
fn column_ranges<T: Scalar>(p: &[T], grid: &BrickGrid) -> Vec<ValueRange> {
    let [nx, ny, _] = grid.dims();
    let [cx, cy, _] = grid.counts();
    let xs: Vec<Range<usize>> = (0..cx)
        .map(|bx| {
            let (f, e) = grid.stored([bx, 0, 0]);
            f[0]..f[0] + e[0]
        })
        .collect();
    // Per row, per x brick.
    let mut rows = Vec::with_capacity(ny * cx);
    for row in p.chunks_exact(nx) {
        for x in &xs {
            let s = &row[x.clone()];
            let (mut lo, mut hi) = (s[0], s[0]);
            for &v in &s[1..] {
                lo = lo.min_sample(v);
                hi = hi.max_sample(v);
            }
            rows.push([lo.to_f32(), hi.to_f32()]);
        }
    }
    let mut out = vec![[f32::INFINITY, f32::NEG_INFINITY]; cx * cy];
    for by in 0..cy {
        let (f, e) = grid.stored([0, by, 0]);
        for j in f[1]..f[1] + e[1] {
            for bx in 0..cx {
                let (r, c) = (&mut out[bx + cx * by], rows[bx + cx * j]);
                *r = [r[0].min(c[0]), r[1].max(c[1])];
            }
        }
    }
    out
}
