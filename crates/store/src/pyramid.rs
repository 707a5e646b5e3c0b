//! The levels of a multiscale store: level `n + 1` halves each axis of level `n` (rounding up)
//! by a box filter, the mean of each 2×2×2 block of samples (fewer at odd faces), rounded to
//! the nearest stored value.
//!
//! Why the mean: it never leaves the range of the samples it averages, so a coarse brick's
//! value range lies inside the union of its fine bricks' ranges: a brick empty for a transfer
//! function at level 0 is empty at every coarser level, and culling by coarse masks drops no
//! region that level 0 shows as empty. (Thin visible structures can still average away at a
//! coarse level; that is the level's approximation, which level-of-detail rendering bounds by
//! the projected voxel size.) A max filter would keep them but brighten every boundary, and a
//! smoother filter (Gaussian) leaves the range of its inputs.
//!
//! Geometry: coarse voxel `i` covers fine voxels `2i` and `2i + 1`, so its centre lies half a
//! fine voxel past fine voxel `2i`: level `n` has spacing `2ⁿ·s` and origin
//! `o + (2ⁿ − 1)/2 · s` (OME-Zarr's `scale` and `translation`), and the affine follows.

use sortfirst_volume::{Affine, Scalar, VolumeHeader};

/// The dims of the level below `dims`: each axis halved, rounding up.
pub fn coarser_dims(dims: [usize; 3]) -> [usize; 3] {
    dims.map(|d| d.div_ceil(2))
}

/// How many levels a store of `dims` with bricks of `brick_size` gets: level 0, then halvings
/// while the level is larger than one brick along some axis and every axis keeps two samples
/// (a brick needs a cell).
pub fn level_count(dims: [usize; 3], brick_size: usize) -> usize {
    let mut n = 1;
    let mut d = dims;
    while d.iter().any(|&x| x > brick_size + 1) && coarser_dims(d).iter().all(|&x| x >= 2) {
        d = coarser_dims(d);
        n += 1;
    }
    n
}

/// The header of the level below `h`: dims halved, spacing doubled, origin moved to the coarse
/// voxels' centres, the affine scaled and moved the same way; type and value scale kept.
pub fn coarser_header(h: &VolumeHeader) -> VolumeHeader {
    let spacing = h.spacing.map(|s| 2.0 * s);
    let origin = std::array::from_fn(|a| h.origin[a] + 0.5 * h.spacing[a]);
    let affine = h.affine.map(|m| {
        // Index i of the coarse level is index 2i + 1/2 of the fine one.
        let linear = std::array::from_fn(|r| std::array::from_fn(|c| 2.0 * m.linear[r][c]));
        let translation = std::array::from_fn(|r| m.translation[r] + 0.5 * (0..3).map(|c| m.linear[r][c]).sum::<f64>());
        Affine { linear, translation }
    });
    VolumeHeader { dims: coarser_dims(h.dims), spacing, origin, affine, ..h.clone() }
}

/// One coarse plane (`coarser_dims` of `nx`×`ny`, x fastest) from one or two fine planes
/// (`fine.len()` is `nx·ny` or twice that): each sample the mean of its block, rounded as
/// [`Scalar::from_f32`] rounds (half away from zero). A block holds 1, 2, 4 or 8 samples, so
/// integer samples sum and divide exactly in `f32` (8 · 65535 < 2²⁴); `f32` samples sum in `f64`.
pub fn downsample_plane<T: Scalar>(fine: &[T], nx: usize, ny: usize) -> Vec<T> {
    if T::TYPE == sortfirst_volume::ScalarType::F32 {
        downsample_with::<T, f64>(fine, nx, ny, |v| f64::from(v.to_f32()), |m| m as f32)
    } else {
        downsample_with::<T, f32>(fine, nx, ny, |v| v.to_f32(), |m| m)
    }
}

fn downsample_with<T: Scalar, A>(
    fine: &[T],
    nx: usize,
    ny: usize,
    widen: impl Fn(T) -> A,
    narrow: impl Fn(A) -> f32,
) -> Vec<T>
where
    A: Copy + Default + std::ops::Add<Output = A> + std::ops::Div<Output = A> + From<u8>,
{
    let planes = fine.len() / (nx * ny);
    debug_assert!(planes == 1 || planes == 2);
    let (cx, cy) = (nx.div_ceil(2), ny.div_ceil(2));
    let mut out = Vec::with_capacity(cx * cy);
    let mut sums = vec![A::default(); cx];
    let pairs = nx / 2;
    for j in 0..cy {
        sums.fill(A::default());
        let ys = 2 * j..(2 * j + 2).min(ny);
        let rows_per_block = planes * ys.len();
        for z in 0..planes {
            for y in ys.clone() {
                let row = &fine[nx * (y + ny * z)..][..nx];
                for (s, p) in sums.iter_mut().zip(row.chunks_exact(2)) {
                    *s = *s + widen(p[0]) + widen(p[1]);
                }
                if nx % 2 == 1 {
                    sums[pairs] = sums[pairs] + widen(row[nx - 1]);
                }
            }
        }
        for (i, &s) in sums.iter().enumerate() {
            let n = rows_per_block * if 2 * i + 1 < nx { 2 } else { 1 };
            out.push(T::from_f32(narrow(s / A::from(n as u8))));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use sortfirst_volume::ScalarType;

    #[test]
    fn levels_halve_until_one_brick() {
        assert_eq!(level_count([197, 233, 189], 32), 4); // 233 → 117 → 59 → 30
        assert_eq!(level_count([33, 33, 33], 32), 1);
        assert_eq!(level_count([34, 2, 2], 32), 1, "an axis of 2 cannot halve");
        assert_eq!(coarser_dims([5, 4, 1]), [3, 2, 1]);
    }

    #[test]
    fn the_mean_rounds_and_stays_in_range() {
        // 3×3 plane pairs: blocks of 8, 4 (x edge), 4 (y edge) and 2 samples.
        let fine: Vec<u8> = (0..18).map(|v| (v * 14) as u8).collect();
        let coarse = downsample_plane(&fine, 3, 3);
        let mean = |idx: &[usize]| (idx.iter().map(|&k| f64::from(fine[k])).sum::<f64>() / idx.len() as f64).round();
        assert_eq!(coarse[0] as f64, mean(&[0, 1, 3, 4, 9, 10, 12, 13]));
        assert_eq!(coarse[1] as f64, mean(&[2, 5, 11, 14]));
        assert_eq!(coarse[3] as f64, mean(&[8, 17]));
        let f: Vec<f32> = vec![-1.0, 3.0];
        assert_eq!(downsample_plane(&f, 2, 1), vec![1.0]);
        // Against the definition (the f64 mean, rounded as from_f32 rounds), every type and
        // parity, one and two planes; i16 with negative means that end in .5.
        fn check<T: Scalar>(nx: usize, ny: usize, planes: usize) {
            let fine: Vec<T> = (0..nx * ny * planes).map(|k| T::from_f32(((k * 7919) % 613) as f32 - 300.5)).collect();
            let got = downsample_plane(&fine, nx, ny);
            let (cx, cy) = (nx.div_ceil(2), ny.div_ceil(2));
            for j in 0..cy {
                for i in 0..cx {
                    let mut vals = Vec::new();
                    for z in 0..planes {
                        for y in 2 * j..(2 * j + 2).min(ny) {
                            for x in 2 * i..(2 * i + 2).min(nx) {
                                vals.push(f64::from(fine[x + nx * (y + ny * z)].to_f32()));
                            }
                        }
                    }
                    let want = T::from_f32((vals.iter().sum::<f64>() / vals.len() as f64) as f32);
                    assert_eq!(got[i + cx * j], want, "{:?} {nx}x{ny}x{planes} at ({i}, {j})", T::TYPE);
                }
            }
        }
        for (nx, ny) in [(5, 3), (4, 4), (1, 1), (7, 2)] {
            for planes in [1, 2] {
                check::<u8>(nx, ny, planes);
                check::<u16>(nx, ny, planes);
                check::<i16>(nx, ny, planes);
                check::<f32>(nx, ny, planes);
            }
        }
    }

    #[test]
    fn coarse_voxel_centres_lie_between_their_fine_voxels() {
        let linear = [[0.0, -2.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.5]];
        let h = VolumeHeader {
            dims: [10, 6, 4],
            spacing: [1.0, 2.0, 0.5],
            origin: [5.0, 0.0, -1.0],
            scalar_type: ScalarType::U8,
            value_scale: Default::default(),
            affine: Some(Affine { linear, translation: [1.0, 2.0, 3.0] }),
        };
        let c = coarser_header(&h);
        assert_eq!((c.dims, c.spacing, c.origin), ([5, 3, 2], [2.0, 4.0, 1.0], [5.5, 1.0, -0.75]));
        // Coarse index (1, 0, 0) is fine index (2.5, 0.5, 0.5).
        let (f, k) = (h.affine.unwrap(), c.affine.unwrap());
        assert_eq!(k.apply([1.0, 0.0, 0.0]), f.apply([2.5, 0.5, 0.5]));
    }
}
