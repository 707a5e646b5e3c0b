//! Uniform bricking (paper §4.1): the volume cut into bricks of `brick_size` cells per axis
//! (edge bricks smaller), each stored with ghost voxels so trilinear interpolation is seamless
//! across brick faces, and each carrying a bitmask of the value bins its samples can take.
//!
//! Geometry, in voxel coordinates (sample `(i, j, k)` at position `(i, j, k)`): brick `c` along an
//! axis owns positions `[c * B, min((c + 1) * B, dims - 1)]`; it stores the voxels of that range
//! widened by `ghost` on each side (clamped to the volume). One ghost layer suffices for
//! trilinear sampling with floating-point slack and for central-difference gradients of
//! samples inside the owned range; the layout leaves room for two (pre-integration).
//!
//! Bins: the stored value range `[min, max]` of the whole volume is cut into [`N_BINS`] equal
//! bins. A brick's [`BinMask`] holds every bin that a trilinear sample anywhere in its stored
//! region can fall in: the union over its cells of the bins spanned by the cell's 8 corners.
//! A transfer function's mask of non-zero-opacity bins that does not meet it proves every sample
//! in the brick transparent, so culling the brick never changes the image.

use crate::error::VolumeError;
use crate::memory;
use crate::minmax::{self, Interval};
use crate::scalar::{Scalar, VoxelData};
use crate::simd::Simd;
use crate::volume::{Volume, VolumeView};
use crate::{with_voxel_slice, with_voxels};
use rayon::prelude::*;

/// Number of value bins of a [`BinMask`].
pub const N_BINS: usize = 256;

/// Ghost layers stored around each brick's owned range.
pub const DEFAULT_GHOST: usize = 1;

/// Cells per axis of the macrocells inside a brick used for empty-space skipping.
pub const MACROCELL: usize = 4;

/// A set of value bins, one bit each.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct BinMask(pub [u64; 4]);

impl BinMask {
    /// Every bin.
    pub const FULL: BinMask = BinMask([u64::MAX; 4]);

    /// Adds bins `lo..=hi`.
    pub fn set_range(&mut self, lo: usize, hi: usize) {
        debug_assert!(lo <= hi && hi < N_BINS);
        for w in lo / 64..=hi / 64 {
            let first = if w == lo / 64 { lo % 64 } else { 0 };
            let last = if w == hi / 64 { hi % 64 } else { 63 };
            let bits = (u64::MAX >> (63 - last)) & (u64::MAX << first);
            self.0[w] |= bits;
        }
    }

    pub fn set(&mut self, bin: usize) {
        self.0[bin / 64] |= 1 << (bin % 64);
    }

    pub fn contains(&self, bin: usize) -> bool {
        self.0[bin / 64] & (1 << (bin % 64)) != 0
    }

    pub fn union(&self, other: &BinMask) -> BinMask {
        BinMask(std::array::from_fn(|w| self.0[w] | other.0[w]))
    }

    /// Whether the two masks share a bin.
    pub fn intersects(&self, other: &BinMask) -> bool {
        self.0.iter().zip(other.0.iter()).any(|(a, b)| a & b != 0)
    }

    pub fn count(&self) -> u32 {
        self.0.iter().map(|w| w.count_ones()).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.0.iter().all(|&w| w == 0)
    }
}

/// The map from stored values to bins, fixed by the volume's value range so that the masks of
/// all bricks and of every transfer function speak of the same bins.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BinMapping {
    pub min: f32,
    pub max: f32,
}

impl BinMapping {
    /// The bin of stored value `v` (values outside the range clamp to the end bins).
    #[inline]
    pub fn bin(&self, v: f32) -> usize {
        if self.max <= self.min {
            return 0;
        }
        // Float-to-int casts saturate, so values below the range land in bin 0. (To `u32`, not
        // `usize`: a float to 64-bit unsigned conversion takes several instructions on x86-64.)
        let b = (v - self.min) / (self.max - self.min) * N_BINS as f32;
        (b as u32).min(N_BINS as u32 - 1) as usize
    }

    /// The bins a trilinear sample of a block whose stored samples span `range` can fall in:
    /// `bin(min)..=bin(max)`.
    ///
    /// This equals the union over the block's cells of the bins spanned by each cell's 8
    /// corners (the definition of a brick's [`BinMask`]): two neighbouring cells share a face,
    /// so their value intervals share those voxels' values, and the cells of a block are
    /// connected, so the union of their intervals is the one interval `[min, max]` of the
    /// samples. [`BinMapping::bin`] is monotone (each float operation in it is), so overlapping
    /// value intervals map to overlapping bin ranges, and the union of the cells' bin ranges is
    /// the one range `bin(min)..=bin(max)`. Hence a brick's mask needs only its min and max
    /// (and a streaming convert, which sees each brick's range before the volume's, can set the
    /// masks once the whole volume has been seen).
    pub fn bins_spanning(&self, range: ValueRange) -> BinMask {
        let mut mask = BinMask::default();
        mask.set_range(self.bin(range[0]), self.bin(range[1]));
        mask
    }

    /// The stored-value interval `[lo, hi)` of bin `b` (the last bin includes `max`).
    pub fn bin_interval(&self, b: usize) -> (f32, f32) {
        let w = (self.max - self.min) / N_BINS as f32;
        (self.min + b as f32 * w, self.min + (b + 1) as f32 * w)
    }
}

/// The uniform brick grid over a volume of `dims` samples. Pure geometry: no data.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BrickGrid {
    dims: [usize; 3],
    brick_size: usize,
    ghost: usize,
    counts: [usize; 3],
}

/// The largest brick edge in cells: a 512³ brick of f32 is 512 MiB, beyond which bricks stop
/// being units of culling and loading. Every command (render, info, convert) takes the same range.
pub const MAX_BRICK_SIZE: usize = 512;

impl BrickGrid {
    /// Errors unless `brick_size` is between 2 and [`MAX_BRICK_SIZE`] cells.
    pub fn check_brick_size(brick_size: usize) -> Result<(), VolumeError> {
        if !(2..=MAX_BRICK_SIZE).contains(&brick_size) {
            return Err(VolumeError::Invalid(format!(
                "brick size {brick_size}: a brick has between 2 and {MAX_BRICK_SIZE} cells per axis (default 32)"
            )));
        }
        Ok(())
    }

    /// A grid of bricks of `brick_size` cells per axis ([`BrickGrid::check_brick_size`]) with
    /// `ghost` ghost layers.
    pub fn new(dims: [usize; 3], brick_size: usize, ghost: usize) -> Result<Self, VolumeError> {
        Self::check_brick_size(brick_size)?;
        if dims.contains(&0) {
            return Err(VolumeError::Invalid(format!("dims {dims:?}: every dimension must be at least 1")));
        }
        let counts = dims.map(|d| (d.saturating_sub(1)).div_ceil(brick_size).max(1));
        Ok(Self { dims, brick_size, ghost, counts })
    }

    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    pub fn brick_size(&self) -> usize {
        self.brick_size
    }

    pub fn ghost(&self) -> usize {
        self.ghost
    }

    /// Bricks per axis.
    pub fn counts(&self) -> [usize; 3] {
        self.counts
    }

    pub fn n_bricks(&self) -> usize {
        self.counts.iter().product()
    }

    /// Grid coordinates of brick `brick_idx` (x fastest).
    pub fn coords(&self, brick_idx: usize) -> [usize; 3] {
        let [cx, cy, _] = self.counts;
        [brick_idx % cx, (brick_idx / cx) % cy, brick_idx / (cx * cy)]
    }

    pub fn index(&self, c: [usize; 3]) -> usize {
        c[0] + self.counts[0] * (c[1] + self.counts[1] * c[2])
    }

    /// The owned position range `[lo, hi]` of the brick at grid coordinates `c` (inclusive).
    pub fn owned(&self, c: [usize; 3]) -> ([usize; 3], [usize; 3]) {
        let lo = std::array::from_fn(|a| c[a] * self.brick_size);
        let hi = std::array::from_fn(|a| ((c[a] + 1) * self.brick_size).min(self.dims[a] - 1));
        (lo, hi)
    }

    /// The world box of the brick at `c`: its owned positions `[lo, hi]` widened by `pad`
    /// voxels each side, `origin + (lo − pad) · spacing` to `origin + (hi + pad) · spacing` per
    /// axis (`pad` 1 covers every sample its stored region can give, ghost layer included). The
    /// one place a brick's box is put in world space, so that culling, footprints and the
    /// cache's distances see the same box bit for bit. Monotone in the positions (spacing is
    /// positive), so the union of several bricks' boxes is the box of the union of their positions.
    pub fn world_box(&self, c: [usize; 3], origin: [f32; 3], spacing: [f32; 3], pad: f32) -> ([f32; 3], [f32; 3]) {
        let (lo, hi) = self.owned(c);
        let world = |v: [usize; 3], pad: f32| std::array::from_fn(|a| origin[a] + (v[a] as f32 + pad) * spacing[a]);
        (world(lo, -pad), world(hi, pad))
    }

    /// The stored voxel range of the brick at `c`: first voxel and extent per axis.
    pub fn stored(&self, c: [usize; 3]) -> ([usize; 3], [usize; 3]) {
        let (lo, hi) = self.owned(c);
        let first: [usize; 3] = std::array::from_fn(|a| lo[a].saturating_sub(self.ghost));
        let last: [usize; 3] = std::array::from_fn(|a| (hi[a] + self.ghost).min(self.dims[a] - 1));
        (first, std::array::from_fn(|a| last[a] - first[a] + 1))
    }

    /// Position of the boundary between brick `c - 1` and brick `c` along `axis` (voxel units),
    /// `c` in `0..=counts[axis]`; the last boundary is the volume's far face.
    pub fn boundary(&self, axis: usize, c: usize) -> f32 {
        ((c * self.brick_size).min(self.dims[axis] - 1)) as f32
    }

    /// Bytes one brick's stored samples take for `bytes_per_sample`, summed over all bricks.
    pub fn stored_bytes(&self, bytes_per_sample: usize) -> u64 {
        (0..self.n_bricks())
            .map(|b| {
                let (_, ext) = self.stored(self.coords(b));
                (ext.iter().product::<usize>() * bytes_per_sample) as u64
            })
            .sum()
    }
}

/// Samples per group of the copy of a brick's rows ([`BrickedVolume::from_volume`]), which
/// reads and writes up to this many past a row's end.
const COPY: usize = 16;

/// Value range of a macrocell: the min and max stored sample a trilinear sample in it can take.
pub type ValueRange = [f32; 2];

/// One brick: its stored samples (owned range plus ghost layers), its value bins and the value
/// ranges of its macrocells.
#[derive(Clone, Debug, PartialEq)]
pub struct Brick {
    /// Grid coordinates.
    pub coords: [usize; 3],
    /// First owned position (voxel units) and last owned position, inclusive.
    pub owned_lo: [usize; 3],
    pub owned_hi: [usize; 3],
    /// First stored voxel (volume coordinates) and stored extent.
    pub stored_lo: [usize; 3],
    pub stored_dims: [usize; 3],
    pub data: VoxelData,
    /// Bins a trilinear sample in the stored region can fall in.
    pub bins: BinMask,
    /// Smallest and largest stored sample.
    pub range: ValueRange,
    /// Macrocells per axis ([`MACROCELL`] cells each, from `owned_lo`, the last ones smaller).
    pub macro_counts: [usize; 3],
    /// Value range of each macrocell widened by one voxel on every side (x fastest).
    pub macro_ranges: Vec<ValueRange>,
}

impl Brick {
    /// The brick at grid coordinates `c` from its stored samples (the region
    /// [`BrickGrid::stored`] gives, `x` fastest), as a brick store holds them: bins, value range
    /// and macrocell ranges are computed from the samples, exactly as
    /// [`BrickedVolume::from_volume`] computes them, so a brick read back renders as the brick
    /// cut from the volume.
    pub fn from_stored(
        data: VoxelData,
        grid: &BrickGrid,
        mapping: &BinMapping,
        c: [usize; 3],
    ) -> Result<Brick, VolumeError> {
        let (_, ext) = grid.stored(c);
        let expected = ext.iter().product::<usize>();
        if data.len() != expected {
            return Err(VolumeError::Invalid(format!(
                "brick {c:?} has {} stored samples, its stored extent {ext:?} holds {expected}",
                data.len()
            )));
        }
        Ok(with_voxels!(data, |v| Self::from_data(Simd::selected(), v, grid, mapping, c)))
    }

    /// The brick at `c` cut out of the samples `src` of a volume of `dims` into `data` (empty,
    /// with room for the stored samples and [`COPY`] more), its ranges computed with `simd`.
    fn from_slice<T: Scalar>(
        simd: Simd,
        mut data: Vec<T>,
        src: &[T],
        dims: [usize; 3],
        grid: &BrickGrid,
        mapping: &BinMapping,
        c: [usize; 3],
    ) -> Brick {
        let (stored_lo, stored_dims) = grid.stored(c);
        let [sx, sy, sz] = stored_dims;
        // Rows are short (a brick's width), so each is copied as whole groups of `COPY` samples,
        // a fixed-size copy the compiler inlines, rather than by a call to `memcpy` per row: the
        // samples past the row's end are dropped again (truncate), and a row whose last group
        // would read past the volume is copied as it is.
        let groups = sx.div_ceil(COPY);
        data.reserve(sx * sy * sz + COPY);
        for k in 0..sz {
            for j in 0..sy {
                let start = stored_lo[0] + dims[0] * ((stored_lo[1] + j) + dims[1] * (stored_lo[2] + k));
                let end = data.len() + sx;
                match src.get(start..start + groups * COPY) {
                    Some(row) => {
                        for group in row.chunks_exact(COPY) {
                            let group: &[T; COPY] = group.try_into().expect("COPY samples");
                            data.extend_from_slice(group);
                        }
                        data.truncate(end);
                    }
                    None => data.extend_from_slice(&src[start..start + sx]),
                }
            }
        }
        Self::from_data(simd, data, grid, mapping, c)
    }

    /// The brick at `c` of stored samples `data`: its value range and macrocell ranges by
    /// separable min/max on the stored type ([`minmax`], with `simd`), converted to `f32` only
    /// once per macrocell, and its bins from its value range ([`BinMapping::bins_spanning`]).
    fn from_data<T: Scalar>(simd: Simd, data: Vec<T>, grid: &BrickGrid, mapping: &BinMapping, c: [usize; 3]) -> Brick {
        let (owned_lo, owned_hi) = grid.owned(c);
        let (stored_lo, stored_dims) = grid.stored(c);
        let macro_counts: [usize; 3] = std::array::from_fn(|a| (owned_hi[a] - owned_lo[a]).div_ceil(MACROCELL).max(1));
        // Per axis, the stored voxels of each macrocell's box: its positions widened by one
        // voxel on every side, clamped to the stored block.
        let intervals: [Vec<Interval>; 3] = std::array::from_fn(|a| {
            let last = stored_lo[a] + stored_dims[a] - 1;
            (0..macro_counts[a])
                .map(|m| {
                    let first = owned_lo[a] + m * MACROCELL;
                    let end = (first + MACROCELL).min(owned_hi[a]);
                    [first.saturating_sub(1).max(stored_lo[a]) - stored_lo[a], (end + 1).min(last) - stored_lo[a]]
                })
                .collect()
        });
        let ranges = minmax::block_ranges(simd, &data, stored_dims, [&intervals[0], &intervals[1], &intervals[2]]);
        let to_f32 = |[lo, hi]: [T; 2]| [lo.to_f32(), hi.to_f32()];
        let range = to_f32(ranges.whole);
        Brick {
            coords: c,
            owned_lo,
            owned_hi,
            stored_lo,
            stored_dims,
            data: T::wrap(data),
            bins: mapping.bins_spanning(range),
            range,
            macro_counts,
            macro_ranges: ranges.boxes.into_iter().map(to_f32).collect(),
        }
    }

    /// Bytes of stored samples.
    pub fn size_bytes(&self) -> usize {
        self.data.size_bytes()
    }
}

/// Where bricks come from: the geometry of the bricked volume and the bricks that are resident.
/// The whole in-memory volume is one source; a render unit's resident set is another.
pub trait BrickSource: Sync {
    fn grid(&self) -> &BrickGrid;
    /// World spacing and origin of the volume.
    fn spacing(&self) -> [f32; 3];
    fn origin(&self) -> [f32; 3];
    /// Brick `brick_idx` if it is resident: an id of [`crate::lod::LevelBricks`] where the
    /// source has levels of detail (level 0's ids are its brick indices).
    fn brick(&self, brick_idx: usize) -> Option<&Brick>;
    /// The brick that samples region `region` of the grid: itself at level 0, unless a level of
    /// detail is chosen for it.
    fn lod(&self, region: usize) -> crate::lod::LodBrick {
        crate::lod::LodBrick::finest(region)
    }
}

/// A volume cut into bricks, all resident in memory.
#[derive(Clone, Debug)]
pub struct BrickedVolume {
    grid: BrickGrid,
    mapping: BinMapping,
    spacing: [f32; 3],
    origin: [f32; 3],
    bricks: Vec<Brick>,
}

impl BrickedVolume {
    /// Bricks `volume` with `brick_size` cells per brick and [`DEFAULT_GHOST`] ghost layers,
    /// after checking the bricks fit in the memory limit.
    pub fn from_volume(volume: &Volume, brick_size: usize) -> Result<Self, VolumeError> {
        Self::from_view(&volume.view(), brick_size)
    }

    /// [`BrickedVolume::from_volume`] for samples borrowed from elsewhere: they are read where
    /// they are.
    pub fn from_view(view: &VolumeView, brick_size: usize) -> Result<Self, VolumeError> {
        let h = view.header();
        let grid = BrickGrid::new(h.dims, brick_size, DEFAULT_GHOST)?;
        memory::check_fits(
            &format!("bricks of size {brick_size} for a {:?} volume", h.dims),
            Self::bytes_for(&grid, h.scalar_type.size_bytes()),
        )?;
        crate::volume::check_renderable_range(view.value_range())?;
        let [min, max] = view.value_range();
        let mapping = BinMapping { min, max };
        let bricks = with_voxel_slice!(view.data(), |v| Self::cut(Simd::selected(), v, h.dims, &grid, &mapping));
        Ok(Self { grid, mapping, spacing: h.spacing, origin: h.origin, bricks })
    }

    /// The bricks of `grid` cut out of the samples `src` of a volume of `dims`, in parallel.
    ///
    /// Their sample buffers are allocated first, here, on one thread: the allocator grows its
    /// heap for them in a few large steps, rather than each worker thread growing its own
    /// arena a few bricks at a time (`mprotect` calls, which serialise with the page faults of
    /// the other threads filling their bricks: `perf` showed them and their lock waits as a
    /// large part of a process's first bricking of the MRI head).
    fn cut<T: Scalar>(simd: Simd, src: &[T], dims: [usize; 3], grid: &BrickGrid, mapping: &BinMapping) -> Vec<Brick> {
        let buffers: Vec<Vec<T>> = (0..grid.n_bricks())
            .map(|b| Vec::with_capacity(grid.stored(grid.coords(b)).1.iter().product::<usize>() + COPY))
            .collect();
        buffers
            .into_par_iter()
            .enumerate()
            .map(|(b, data)| Brick::from_slice(simd, data, src, dims, grid, mapping, grid.coords(b)))
            .collect()
    }

    /// The bricked volume of `bricks`, brick `i` at grid coordinates `grid.coords(i)` (e.g.
    /// read from a brick store, so that the samples never exist unbricked).
    pub fn from_bricks(
        grid: BrickGrid,
        mapping: BinMapping,
        spacing: [f32; 3],
        origin: [f32; 3],
        bricks: Vec<Brick>,
    ) -> Result<Self, VolumeError> {
        if bricks.len() != grid.n_bricks() {
            return Err(VolumeError::Invalid(format!(
                "{} bricks for a grid of {} ({:?})",
                bricks.len(),
                grid.n_bricks(),
                grid.counts()
            )));
        }
        if let Some((i, b)) = bricks.iter().enumerate().find(|(i, b)| b.coords != grid.coords(*i)) {
            return Err(VolumeError::Invalid(format!(
                "brick {i} has grid coordinates {:?}, its place in the grid is {:?}",
                b.coords,
                grid.coords(i)
            )));
        }
        Ok(Self { grid, mapping, spacing, origin, bricks })
    }

    /// Bytes of the bricks of `grid` in memory, samples of `bytes_per_sample` and macrocell
    /// ranges: what [`BrickedVolume::from_volume`] checks against the memory limit.
    pub fn bytes_for(grid: &BrickGrid, bytes_per_sample: usize) -> u64 {
        let macro_bytes = (0..grid.n_bricks())
            .map(|b| {
                let (_, ext) = grid.stored(grid.coords(b));
                ext.iter().map(|e| e.div_ceil(MACROCELL) as u64).product::<u64>()
            })
            .sum::<u64>()
            * std::mem::size_of::<ValueRange>() as u64;
        grid.stored_bytes(bytes_per_sample) + macro_bytes + (grid.n_bricks() * std::mem::size_of::<Brick>()) as u64
    }

    pub fn mapping(&self) -> &BinMapping {
        &self.mapping
    }

    pub fn bricks(&self) -> &[Brick] {
        &self.bricks
    }

    /// Bytes of all stored samples.
    pub fn size_bytes(&self) -> u64 {
        self.bricks.iter().map(|b| b.size_bytes() as u64).sum()
    }
}

impl BrickSource for BrickedVolume {
    fn grid(&self) -> &BrickGrid {
        &self.grid
    }

    fn spacing(&self) -> [f32; 3] {
        self.spacing
    }

    fn origin(&self) -> [f32; 3] {
        self.origin
    }

    fn brick(&self, brick_idx: usize) -> Option<&Brick> {
        self.bricks.get(brick_idx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(dims: [usize; 3]) -> Volume {
        let n = dims.iter().product();
        let data: Vec<u16> = (0..n).map(|i| (i * 7 % 1000) as u16).collect();
        Volume::from_vec(dims, [1.0; 3], data).unwrap()
    }

    #[test]
    fn bricks_tile_the_volume_and_ghosts_match_the_source() {
        for bs in [2, 5, 17, 33] {
            let vol = ramp([40, 23, 9]);
            let bv = BrickedVolume::from_volume(&vol, bs).unwrap();
            let g = bv.grid();
            // Owned ranges of neighbours share exactly their boundary position and cover all.
            for a in 0..3 {
                let mut covered = vec![0usize; vol.dims()[a]];
                for c in 0..g.counts()[a] {
                    let mut cc = [0; 3];
                    cc[a] = c;
                    let (lo, hi) = g.owned(cc);
                    for p in covered.iter_mut().take(hi[a] + 1).skip(lo[a]) {
                        *p += 1;
                    }
                }
                assert!(covered.iter().all(|&n| n >= 1), "bs {bs} axis {a}");
            }
            for b in bv.bricks() {
                let [sx, sy, sz] = b.stored_dims;
                for k in 0..sz {
                    for j in 0..sy {
                        for i in 0..sx {
                            let want = vol.get(b.stored_lo[0] + i, b.stored_lo[1] + j, b.stored_lo[2] + k);
                            assert_eq!(b.data.get_f32(i + sx * (j + sy * k)), want);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_brick_from_its_stored_samples_equals_the_brick_cut_from_the_volume() {
        let vol = ramp([40, 23, 9]);
        let bv = BrickedVolume::from_volume(&vol, 8).unwrap();
        for b in bv.bricks() {
            let again = Brick::from_stored(b.data.clone(), bv.grid(), bv.mapping(), b.coords).unwrap();
            assert_eq!(
                (again.owned_lo, again.owned_hi, again.stored_lo, again.stored_dims),
                (b.owned_lo, b.owned_hi, b.stored_lo, b.stored_dims)
            );
            assert_eq!((again.bins, again.range, again.macro_counts), (b.bins, b.range, b.macro_counts));
            assert_eq!(again.macro_ranges, b.macro_ranges);
        }
        let short = VoxelData::U16(vec![0; 5]);
        let err = Brick::from_stored(short, bv.grid(), bv.mapping(), [0, 0, 0]).unwrap_err().to_string();
        assert!(err.contains("brick [0, 0, 0] has 5 stored samples"), "{err}");
    }

    /// A brick as the definitions say, computed the plain way: its stored samples read voxel
    /// by voxel, its mask the union over its cells of the bins between each cell's smallest
    /// and largest corner, and each macrocell's range over the cells `[start - 1, end]` of its
    /// positions (clamped to the stored cells).
    fn reference_brick<T: Scalar>(
        src: &[T],
        dims: [usize; 3],
        grid: &BrickGrid,
        mapping: &BinMapping,
        c: [usize; 3],
    ) -> Brick {
        let (owned_lo, owned_hi) = grid.owned(c);
        let (stored_lo, ext) = grid.stored(c);
        let at = |p: [usize; 3]| src[p[0] + dims[0] * (p[1] + dims[1] * p[2])];
        let mut data = Vec::new();
        for k in 0..ext[2] {
            for j in 0..ext[1] {
                for i in 0..ext[0] {
                    data.push(at([stored_lo[0] + i, stored_lo[1] + j, stored_lo[2] + k]));
                }
            }
        }
        // Cell (i, j, k) of the stored block: its corners, clamped to the block.
        let cells = ext.map(|e| e.saturating_sub(1).max(1));
        let cell_range = |i: usize, j: usize, k: usize| {
            let mut r = [f32::INFINITY, f32::NEG_INFINITY];
            for (di, dj, dk) in (0..8).map(|n| (n & 1, (n >> 1) & 1, n >> 2)) {
                let p = [(i + di).min(ext[0] - 1), (j + dj).min(ext[1] - 1), (k + dk).min(ext[2] - 1)];
                let v = data[p[0] + ext[0] * (p[1] + ext[1] * p[2])].to_f32();
                r = [r[0].min(v), r[1].max(v)];
            }
            r
        };
        let mut bins = BinMask::default();
        let mut range = [f32::INFINITY, f32::NEG_INFINITY];
        for k in 0..cells[2] {
            for j in 0..cells[1] {
                for i in 0..cells[0] {
                    let r = cell_range(i, j, k);
                    bins.set_range(mapping.bin(r[0]), mapping.bin(r[1]));
                    range = [range[0].min(r[0]), range[1].max(r[1])];
                }
            }
        }
        let macro_counts: [usize; 3] = std::array::from_fn(|a| (owned_hi[a] - owned_lo[a]).div_ceil(MACROCELL).max(1));
        let mut macro_ranges = Vec::new();
        for mz in 0..macro_counts[2] {
            for my in 0..macro_counts[1] {
                for mx in 0..macro_counts[0] {
                    let m = [mx, my, mz];
                    let lo: [usize; 3] = std::array::from_fn(|a| {
                        (owned_lo[a] + m[a] * MACROCELL).saturating_sub(1).max(stored_lo[a]) - stored_lo[a]
                    });
                    let hi: [usize; 3] = std::array::from_fn(|a| {
                        let end = (owned_lo[a] + (m[a] + 1) * MACROCELL).min(owned_hi[a]) + 1;
                        (end.min(stored_lo[a] + ext[a] - 1) - stored_lo[a]).min(cells[a]).max(lo[a] + 1)
                    });
                    let mut r = [f32::INFINITY, f32::NEG_INFINITY];
                    for k in lo[2]..hi[2] {
                        for j in lo[1]..hi[1] {
                            for i in lo[0]..hi[0] {
                                let cr = cell_range(i, j, k);
                                r = [r[0].min(cr[0]), r[1].max(cr[1])];
                            }
                        }
                    }
                    macro_ranges.push(r);
                }
            }
        }
        Brick {
            coords: c,
            owned_lo,
            owned_hi,
            stored_lo,
            stored_dims: ext,
            data: T::wrap(data),
            bins,
            range,
            macro_counts,
            macro_ranges,
        }
    }

    /// Every brick of volumes of odd sizes (not multiples of the brick size, some one voxel
    /// thin) for every type, brick size and ghost width, from both instruction sets: equal to
    /// [`reference_brick`], and the two builds' bricks equal bit for bit.
    fn bricks_equal_the_reference<T: Scalar>() {
        let simds: Vec<Simd> = [Simd::Scalar, Simd::Avx2].into_iter().filter(|s| s.is_available()).collect();
        for (dims, seed) in [([37, 23, 9], 1u64), ([1, 5, 3], 2), ([2, 2, 2], 3), ([65, 3, 1], 4), ([1, 1, 1], 5)] {
            let src: Vec<T> = crate::minmax::tests::samples(dims.iter().product(), seed);
            let vol = Volume::from_vec(dims, [1.0; 3], src.clone()).unwrap();
            let [min, max] = vol.value_range();
            let mapping = BinMapping { min, max };
            for (bs, ghost) in [(2, 1), (5, 1), (8, 1), (32, 1), (4, 0), (7, 2)] {
                let grid = BrickGrid::new(dims, bs, ghost).unwrap();
                for b in 0..grid.n_bricks() {
                    let c = grid.coords(b);
                    let want = reference_brick(&src, dims, &grid, &mapping, c);
                    let got: Vec<Brick> = simds
                        .iter()
                        .map(|&simd| Brick::from_slice(simd, Vec::new(), &src, dims, &grid, &mapping, c))
                        .collect();
                    let case = format!("{:?} dims {dims:?} bricks {bs} ghost {ghost} brick {c:?}", T::TYPE);
                    assert_eq!(got[0], want, "{case}");
                    assert!(
                        got.iter().all(|g| format!("{g:?}") == format!("{:?}", got[0])),
                        "{case}: the builds differ"
                    );
                }
            }
        }
    }

    #[test]
    fn bricks_equal_the_plain_definitions_for_every_type() {
        bricks_equal_the_reference::<u8>();
        bricks_equal_the_reference::<u16>();
        bricks_equal_the_reference::<i16>();
        bricks_equal_the_reference::<f32>();
    }

    #[test]
    fn non_finite_floats_brick_to_finite_ranges() {
        let dims = [9, 7, 5];
        let mut data: Vec<f32> = crate::minmax::tests::samples(dims.iter().product(), 9);
        data[0] = f32::NAN;
        data[40] = f32::INFINITY;
        data[200] = f32::NEG_INFINITY;
        let vol = Volume::from_vec(dims, [1.0; 3], data).unwrap();
        let bv = BrickedVolume::from_volume(&vol, 4).unwrap();
        let VoxelData::F32(src) = vol.data() else { unreachable!() };
        for b in bv.bricks() {
            assert_eq!(*b, reference_brick(src, dims, bv.grid(), bv.mapping(), b.coords));
            assert!(b.range.iter().chain(b.macro_ranges.iter().flatten()).all(|v| v.is_finite()));
        }
    }

    #[test]
    fn bin_mask_covers_every_interpolated_value() {
        // Two voxels 0 and 255 in a cell: every bin between must be in the mask.
        let mut data = vec![0u8; 8];
        data[7] = 255;
        let vol = Volume::from_vec([2, 2, 2], [1.0; 3], data).unwrap();
        let bv = BrickedVolume::from_volume(&vol, 4).unwrap();
        assert_eq!(bv.bricks()[0].bins.count(), N_BINS as u32);
    }

    #[test]
    fn bin_mask_ranges() {
        let mut m = BinMask::default();
        m.set_range(3, 130);
        assert_eq!(m.count(), 128);
        assert!(m.contains(3) && m.contains(64) && m.contains(130) && !m.contains(131) && !m.contains(2));
        let mut o = BinMask::default();
        o.set(200);
        assert!(!m.intersects(&o));
        o.set(130);
        assert!(m.intersects(&o));
    }
}
