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
use crate::scalar::{Scalar, VoxelData};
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
    /// Cuts the brick at grid coordinates `c` out of `volume`.
    pub fn from_volume(volume: &Volume, grid: &BrickGrid, mapping: &BinMapping, c: [usize; 3]) -> Brick {
        with_voxels!(volume.data(), |v| Self::from_slice(v, volume.dims(), grid, mapping, c))
    }

    /// The brick at grid coordinates `c` from its stored samples (the region
    /// [`BrickGrid::stored`] gives, `x` fastest), as a brick store holds them: bins, value range
    /// and macrocell ranges are computed from the samples, exactly as [`Brick::from_volume`]
    /// computes them, so a brick read back renders as the brick cut from the volume.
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
        Ok(with_voxels!(data, |v| Self::from_data(v, grid, mapping, c)))
    }

    fn from_slice<T: Scalar>(
        src: &[T],
        dims: [usize; 3],
        grid: &BrickGrid,
        mapping: &BinMapping,
        c: [usize; 3],
    ) -> Brick {
        let (stored_lo, stored_dims) = grid.stored(c);
        let [sx, sy, sz] = stored_dims;
        let mut data = Vec::with_capacity(sx * sy * sz);
        for k in 0..sz {
            for j in 0..sy {
                let start = stored_lo[0] + dims[0] * ((stored_lo[1] + j) + dims[1] * (stored_lo[2] + k));
                data.extend_from_slice(&src[start..start + sx]);
            }
        }
        Self::from_data(data, grid, mapping, c)
    }

    fn from_data<T: Scalar>(data: Vec<T>, grid: &BrickGrid, mapping: &BinMapping, c: [usize; 3]) -> Brick {
        let (owned_lo, owned_hi) = grid.owned(c);
        let (stored_lo, stored_dims) = grid.stored(c);
        let cells = CellRanges::new(&data, stored_dims);
        let bins = cells.bins(mapping);
        let range = cells
            .lo
            .iter()
            .zip(&cells.hi)
            .fold([f32::INFINITY, f32::NEG_INFINITY], |r, (&l, &h)| [min(r[0], l), max(r[1], h)]);
        let macro_counts: [usize; 3] = std::array::from_fn(|a| (owned_hi[a] - owned_lo[a]).div_ceil(MACROCELL).max(1));
        let mut macro_ranges = Vec::with_capacity(macro_counts.iter().product());
        for mz in 0..macro_counts[2] {
            for my in 0..macro_counts[1] {
                for mx in 0..macro_counts[0] {
                    let m = [mx, my, mz];
                    // Cells [start - 1, end] of the macrocell (its voxels widened by one on
                    // every side), in stored coordinates, clamped to the stored cells.
                    let lo: [usize; 3] = std::array::from_fn(|a| {
                        (owned_lo[a] + m[a] * MACROCELL).saturating_sub(1).max(stored_lo[a]) - stored_lo[a]
                    });
                    let hi: [usize; 3] = std::array::from_fn(|a| {
                        let end = (owned_lo[a] + (m[a] + 1) * MACROCELL).min(owned_hi[a]) + 1;
                        (end.min(stored_lo[a] + stored_dims[a] - 1) - stored_lo[a]).min(cells.dims[a]).max(lo[a] + 1)
                    });
                    macro_ranges.push(cells.range_over(lo, hi));
                }
            }
        }
        Brick {
            coords: c,
            owned_lo,
            owned_hi,
            stored_lo,
            stored_dims,
            data: T::wrap(data),
            bins,
            range,
            macro_counts,
            macro_ranges,
        }
    }

    /// Bytes of stored samples.
    pub fn size_bytes(&self) -> usize {
        self.data.size_bytes()
    }
}

/// The smaller and the larger of two values that are not NaN (stored samples and their ranges
/// never are), as one comparison: one instruction for floats on any x86-64, where `f32::min`
/// and `f32::max`, which handle NaN, take several on the baseline target.
#[inline(always)]
fn min<T: PartialOrd>(a: T, b: T) -> T {
    if b < a {
        b
    } else {
        a
    }
}

/// The larger of two values that are not NaN, as [`min`].
#[inline(always)]
fn max<T: PartialOrd>(a: T, b: T) -> T {
    if b > a {
        b
    } else {
        a
    }
}

/// The value range of every cell (2×2×2 voxels) of a stored block. A block thinner than one
/// cell along an axis has one cell of its voxels there.
struct CellRanges {
    dims: [usize; 3],
    lo: Vec<f32>,
    hi: Vec<f32>,
}

impl CellRanges {
    fn new<T: Scalar>(data: &[T], ext: [usize; 3]) -> Self {
        let [sx, sy, sz] = ext;
        let dims = ext.map(|e| e.saturating_sub(1).max(1));
        let [cx, cy, cz] = dims;
        let n = cx * cy * cz;
        let mut lo = Vec::with_capacity(n);
        let mut hi = Vec::with_capacity(n);
        // Per row pair and slice pair: the min/max of the four voxels at each x, then of two
        // neighbouring x.
        let mut lo4 = vec![T::default(); sx];
        let mut hi4 = vec![T::default(); sx];
        for k in 0..cz {
            let k1 = (k + 1).min(sz - 1);
            for j in 0..cy {
                let j1 = (j + 1).min(sy - 1);
                let r = [sx * (j + sy * k), sx * (j1 + sy * k), sx * (j + sy * k1), sx * (j1 + sy * k1)];
                let rows = r.map(|r| &data[r..r + sx]);
                for i in 0..sx {
                    let v = [rows[0][i], rows[1][i], rows[2][i], rows[3][i]];
                    lo4[i] = min(min(v[0], v[1]), min(v[2], v[3]));
                    hi4[i] = max(max(v[0], v[1]), max(v[2], v[3]));
                }
                for i in 0..cx {
                    let i1 = (i + 1).min(sx - 1);
                    lo.push(min(lo4[i], lo4[i1]).to_f32());
                    hi.push(max(hi4[i], hi4[i1]).to_f32());
                }
            }
        }
        Self { dims, lo, hi }
    }

    /// The bins spanned by the cells' ranges: for each start bin the farthest end bin, then
    /// one sweep, so a cell costs two table lookups rather than a bit-range update.
    fn bins(&self, mapping: &BinMapping) -> BinMask {
        let mut reach = [-1i32; N_BINS];
        for (&l, &h) in self.lo.iter().zip(&self.hi) {
            let (a, b) = (mapping.bin(l), mapping.bin(h) as i32);
            if b > reach[a] {
                reach[a] = b;
            }
        }
        let mut mask = BinMask::default();
        let mut cur = -1i32;
        for (bin, &r) in reach.iter().enumerate() {
            cur = cur.max(r);
            if cur >= bin as i32 {
                mask.set(bin);
            }
        }
        mask
    }

    /// The value range over cells `lo..hi` (exclusive) per axis.
    fn range_over(&self, lo: [usize; 3], hi: [usize; 3]) -> ValueRange {
        let [cx, cy, _] = self.dims;
        let mut r = [f32::INFINITY, f32::NEG_INFINITY];
        for k in lo[2]..hi[2] {
            for j in lo[1]..hi[1] {
                let row = cx * (j + cy * k);
                for i in row + lo[0]..row + hi[0] {
                    r[0] = min(r[0], self.lo[i]);
                    r[1] = max(r[1], self.hi[i]);
                }
            }
        }
        r
    }
}

/// Where bricks come from: the geometry of the bricked volume and the bricks that are resident.
/// The whole in-memory volume is one source; a render unit's resident set is another.
pub trait BrickSource: Sync {
    fn grid(&self) -> &BrickGrid;
    /// World spacing and origin of the volume.
    fn spacing(&self) -> [f32; 3];
    fn origin(&self) -> [f32; 3];
    /// Brick `brick_idx` if it is resident.
    fn brick(&self, brick_idx: usize) -> Option<&Brick>;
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
        let bricks = with_voxel_slice!(view.data(), |v| (0..grid.n_bricks())
            .into_par_iter()
            .map(|b| Brick::from_slice(v, h.dims, &grid, &mapping, grid.coords(b)))
            .collect());
        Ok(Self { grid, mapping, spacing: h.spacing, origin: h.origin, bricks })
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
