//! Minimum and maximum of a brick's stored block, whole and over each macrocell's box, on the
//! samples' stored type: what bricking computes per sample, so it runs near memory speed.
//!
//! The boxes of the macrocells of a brick overlap (each is its 4³ cells widened by one voxel
//! on every side) and form a grid: box `(mx, my, mz)` is the product of interval `mx` along x,
//! `my` along y and `mz` along z. So their ranges are separable: per z-interval the element-wise
//! min and max of its planes, then per y-interval of those rows, then per x-interval along each
//! row (two lookups in a table of the runs of power-of-two lengths of the rows, rather than a
//! serial loop over each box's few samples). Each pass runs over whole contiguous planes or
//! rows, which the compiler turns into vector min/max instructions of the integer or float type
//! itself (nothing is converted to `f32` before the result), and each later pass reads several
//! times fewer samples than the one before.
//!
//! Each computation is compiled twice, for the baseline CPU and for AVX2 (twice the lanes), and
//! runs as [`Simd`] says; both give the same values, bit for bit, since min and max are exact.
//! Samples are never NaN ([`crate::Volume::new`] replaces them, a store refuses them).

use crate::scalar::Scalar;
use crate::simd::Simd;

/// The smaller of two samples ([`Scalar::min_sample`]).
#[inline(always)]
fn min<T: Scalar>(a: T, b: T) -> T {
    a.min_sample(b)
}

/// The larger of two samples ([`Scalar::max_sample`]).
#[inline(always)]
fn max<T: Scalar>(a: T, b: T) -> T {
    a.max_sample(b)
}

/// An inclusive interval `[first, last]` of voxel indices along one axis of a block.
pub(crate) type Interval = [usize; 2];

/// The ranges of a block: of all its samples, and of each box of a grid of boxes.
pub(crate) struct BlockRanges<T> {
    /// `[min, max]` of every sample of the block.
    pub whole: [T; 2],
    /// `[min, max]` per box, x fastest.
    pub boxes: Vec<[T; 2]>,
}

/// The ranges of the block `data` (`ext` samples per axis, x fastest; not empty) and of the
/// boxes that are the products of `intervals[0]` (along x), `[1]` and `[2]`, each interval
/// inside the block, computed with `simd`.
///
/// # Panics
/// If `simd` is [`Simd::Avx2`] and the CPU lacks it ([`Simd::is_available`]), or an interval
/// lies outside the block.
pub(crate) fn block_ranges<T: Scalar>(
    simd: Simd,
    data: &[T],
    ext: [usize; 3],
    intervals: [&[Interval]; 3],
) -> BlockRanges<T> {
    assert_eq!(data.len(), ext.iter().product::<usize>(), "a block of {ext:?} samples");
    match simd {
        Simd::Scalar => block_ranges_inline(data, ext, intervals),
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2 => {
            assert!(Simd::Avx2.is_available(), "the AVX2 reductions run only where the CPU has AVX2");
            // SAFETY: the CPU has AVX2 (checked above).
            unsafe { block_ranges_avx2(data, ext, intervals) }
        }
        #[cfg(not(target_arch = "x86_64"))]
        Simd::Avx2 => panic!("the AVX2 reductions run only where the CPU has AVX2"),
    }
}

/// [`block_ranges_inline`] compiled for AVX2.
///
/// # Safety
/// The CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline(never)]
unsafe fn block_ranges_avx2<T: Scalar>(data: &[T], ext: [usize; 3], intervals: [&[Interval]; 3]) -> BlockRanges<T> {
    block_ranges_inline(data, ext, intervals)
}

/// [`block_ranges`], inlined into the function compiled for the instruction set.
#[inline(always)]
fn block_ranges_inline<T: Scalar>(data: &[T], ext: [usize; 3], intervals: [&[Interval]; 3]) -> BlockRanges<T> {
    let [sx, sy, _] = ext;
    let plane = sx * sy;
    // Per z-interval: the element-wise min and max of its planes.
    let nz = intervals[2].len();
    let (mut zlo, mut zhi) = (Vec::with_capacity(nz * plane), Vec::with_capacity(nz * plane));
    for &[first, last] in intervals[2] {
        let planes = &data[first * plane..(last + 1) * plane];
        reduce_runs(&mut zlo, planes, plane, min);
        reduce_runs(&mut zhi, planes, plane, max);
    }
    // Per z- and y-interval: the element-wise min and max of those planes' rows, each from two
    // rows of tables of the min and max of every run of a power-of-two number of rows (runs
    // that cross from one z-interval's plane into the next are never looked up).
    let longest = |iv: &[Interval]| iv.iter().map(|&[first, last]| last + 1 - first).max().unwrap_or(1);
    let ny = intervals[1].len();
    let (lo, hi) =
        (PowerRuns::new(zlo, sx, longest(intervals[1]), min), PowerRuns::new(zhi, sx, longest(intervals[1]), max));
    let (mut ylo, mut yhi) = (Vec::with_capacity(nz * ny * sx), Vec::with_capacity(nz * ny * sx));
    for z in 0..nz {
        for &[first, last] in intervals[1] {
            let (a, b) = lo.ends(z * plane + first * sx, last + 1 - first);
            push_op(&mut ylo, &a[..sx], &b[..sx], min);
            let (a, b) = hi.ends(z * plane + first * sx, last + 1 - first);
            push_op(&mut yhi, &a[..sx], &b[..sx], max);
        }
    }
    // Per box: the min and max along its x-interval of its row, the same way along x.
    let (lo, hi) =
        (PowerRuns::new(ylo, 1, longest(intervals[0]), min), PowerRuns::new(yhi, 1, longest(intervals[0]), max));
    let mut boxes = Vec::with_capacity(nz * ny * intervals[0].len());
    for row in (0..nz * ny).map(|r| r * sx) {
        for &[first, last] in intervals[0] {
            let ((a, b), (c, d)) = (lo.ends(row + first, last + 1 - first), hi.ends(row + first, last + 1 - first));
            boxes.push([min(a[0], b[0]), max(c[0], d[0])]);
        }
    }
    BlockRanges { whole: whole_range(data), boxes }
}

/// For a sequence `v`, a stride and an operation `op` that is associative, commutative and
/// idempotent (min, max): `op` over every run of `2^k` samples `stride` apart, `v[i]`,
/// `v[i + stride]`, ..., for each `2^k` up to a longest run, so that `op` over any run up to
/// that length is `op` of two (overlapping) table entries, and over `n` consecutive rows of
/// `stride` samples is the element-wise `op` of two table rows.
struct PowerRuns<T> {
    stride: usize,
    /// `levels[k][i]`: `op` over `v[i + j * stride]` for `j` in `0..2^k`.
    levels: Vec<Vec<T>>,
}

impl<T: Scalar> PowerRuns<T> {
    /// The table of `v` for runs of up to `longest` samples `stride` apart.
    #[inline(always)]
    fn new(v: Vec<T>, stride: usize, longest: usize, op: impl Fn(T, T) -> T) -> Self {
        let mut levels = vec![v];
        while 2 << (levels.len() - 1) <= longest {
            let (prev, shift) = (levels.last().expect("level 0"), stride << (levels.len() - 1));
            let mut next = prev[..prev.len().saturating_sub(shift)].to_vec();
            for (o, &b) in next.iter_mut().zip(&prev[shift.min(prev.len())..]) {
                *o = op(*o, b);
            }
            levels.push(next);
        }
        Self { stride, levels }
    }

    /// For the run of `n` samples (1 to `longest`) from `v[first]`, `stride` apart: the two
    /// table entries, as the slices from them to the end of their level, whose `op` is `op`
    /// over the run (element-wise over the next `stride` positions: over `n` rows).
    #[inline(always)]
    fn ends(&self, first: usize, n: usize) -> (&[T], &[T]) {
        let k = n.ilog2() as usize;
        let level = &self.levels[k];
        (&level[first..], &level[first + (n - (1 << k)) * self.stride..])
    }
}

/// Appends to `out` the element-wise `op` of `a` and `b` (of one length).
#[inline(always)]
fn push_op<T: Scalar>(out: &mut Vec<T>, a: &[T], b: &[T], op: impl Fn(T, T) -> T) {
    let start = out.len();
    out.extend_from_slice(a);
    for (o, &v) in out[start..].iter_mut().zip(b) {
        *o = op(*o, v);
    }
}

/// Appends to `out` the element-wise `op` (min or max) of the consecutive runs of `len` samples
/// that make up `src`: the first run copied, then each further one folded in, position by
/// position (independent positions, which the compiler does a vector register at a time).
#[inline(always)]
fn reduce_runs<T: Scalar>(out: &mut Vec<T>, src: &[T], len: usize, op: impl Fn(T, T) -> T) {
    let start = out.len();
    out.extend_from_slice(&src[..len]);
    for run in src[len..].chunks_exact(len) {
        for (o, &v) in out[start..].iter_mut().zip(run) {
            *o = op(*o, v);
        }
    }
}

/// `[min, max]` of `data` (not empty): a running min and max per lane of a group of
/// [`LANES`] samples, so that the compiler keeps them in vector registers (a single running
/// float min would be a chain it may not reorder), folded at the end.
#[inline(always)]
fn whole_range<T: Scalar>(data: &[T]) -> [T; 2] {
    let mut lo = [data[0]; LANES];
    let mut hi = lo;
    let groups = data.chunks_exact(LANES);
    let rest = groups.remainder();
    for g in groups {
        for l in 0..LANES {
            lo[l] = min(lo[l], g[l]);
            hi[l] = max(hi[l], g[l]);
        }
    }
    let lo = lo.iter().chain(rest).fold(data[0], |m, &v| min(m, v));
    let hi = hi.iter().chain(rest).fold(data[0], |m, &v| max(m, v));
    [lo, hi]
}

/// Samples whose running min or max the reductions keep side by side: one AVX2 register of
/// u8, four of f32.
const LANES: usize = 32;

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Deterministic pseudo-random samples over the whole range of `T` (for f32: fractions,
    /// and zeros of both signs, whose order a min or max must keep the same in both builds).
    pub(crate) fn samples<T: Scalar>(n: usize, seed: u64) -> Vec<T> {
        let (lo, hi) = match T::TYPE {
            crate::ScalarType::U8 => (0.0, 255.0),
            crate::ScalarType::U16 => (0.0, 65535.0),
            crate::ScalarType::I16 => (-32768.0, 32767.0),
            crate::ScalarType::F32 => (-1.5, 1.5),
        };
        let mut x = seed;
        (0..n)
            .map(|_| {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let f = (x >> 40) as f32 / (1u64 << 24) as f32;
                match (x >> 36) % 16 {
                    0 => T::from_f32(-0.0),
                    1 => T::from_f32(0.0),
                    _ => T::from_f32(lo + f * (hi - lo)),
                }
            })
            .collect()
    }

    /// Every box's range and the whole range against a plain loop over the box's samples, for
    /// both instruction sets, on blocks of odd sizes with overlapping and single-voxel intervals.
    fn check<T: Scalar>() {
        let simds: Vec<Simd> = [Simd::Scalar, Simd::Avx2].into_iter().filter(|s| s.is_available()).collect();
        for (ext, seed) in [([7, 5, 3], 1u64), ([34, 34, 34], 2), ([1, 9, 2], 3), ([33, 1, 1], 4), ([1, 1, 1], 5)] {
            let data: Vec<T> = samples(ext.iter().product(), seed);
            let intervals: [Vec<Interval>; 3] = ext.map(|e| {
                let mut v = vec![[0, e - 1], [e / 2, e / 2], [e - 1, e - 1]];
                v.extend((0..e).step_by(4).map(|s| [s.saturating_sub(1), (s + 5).min(e - 1)]));
                v
            });
            let iv = [&intervals[0][..], &intervals[1][..], &intervals[2][..]];
            let runs: Vec<BlockRanges<T>> = simds.iter().map(|&simd| block_ranges(simd, &data, ext, iv)).collect();
            // The same bits from both builds (Debug tells -0.0 from 0.0).
            let bits = |r: &BlockRanges<T>| format!("{:?} {:?}", r.whole, r.boxes);
            assert!(runs.iter().all(|r| bits(r) == bits(&runs[0])), "{:?} {ext:?}: the builds differ", T::TYPE);
            for (r, simd) in runs.iter().zip(&simds) {
                let plain = |lo: [usize; 3], hi: [usize; 3]| {
                    let mut m = [data[lo[0] + ext[0] * (lo[1] + ext[1] * lo[2])]; 2];
                    for k in lo[2]..=hi[2] {
                        for j in lo[1]..=hi[1] {
                            for i in lo[0]..=hi[0] {
                                let v = data[i + ext[0] * (j + ext[1] * k)];
                                m = [if v < m[0] { v } else { m[0] }, if v > m[1] { v } else { m[1] }];
                            }
                        }
                    }
                    m
                };
                assert_eq!(r.whole, plain([0; 3], ext.map(|e| e - 1)), "{:?} {ext:?} {simd:?}", T::TYPE);
                let mut b = 0;
                for z in iv[2] {
                    for y in iv[1] {
                        for x in iv[0] {
                            let want = plain([x[0], y[0], z[0]], [x[1], y[1], z[1]]);
                            assert_eq!(r.boxes[b], want, "{:?} {ext:?} {simd:?} box {x:?} {y:?} {z:?}", T::TYPE);
                            b += 1;
                        }
                    }
                }
                assert_eq!(r.boxes.len(), b);
            }
        }
    }

    #[test]
    fn ranges_equal_plain_loops_for_every_type_and_instruction_set() {
        check::<u8>();
        check::<u16>();
        check::<i16>();
        check::<f32>();
    }
}
