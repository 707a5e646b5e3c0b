//! Trilinear resampling of a volume onto a finer or coarser grid of the same box, in its own
//! stored type (for upsampled benchmark volumes such as the MRI head at 512³).

use crate::affine::Affine;
use crate::error::VolumeError;
use crate::memory;
use crate::scalar::Scalar;
use crate::volume::{Volume, VolumeHeader};
use crate::with_voxels;
use rayon::prelude::*;

/// `volume` resampled to `dims` samples spanning the same world box (spacing scaled to fit, and
/// the affine's columns with it, so every sample keeps its place in the world).
pub fn resample(volume: &Volume, dims: [usize; 3]) -> Result<Volume, VolumeError> {
    let src = volume.dims();
    if dims.iter().any(|&d| d < 2) || src.iter().any(|&d| d < 2) {
        return Err(VolumeError::Invalid(format!(
            "resampling {src:?} to {dims:?}: every dimension must be at least 2"
        )));
    }
    let step = |a: usize| (src[a] - 1) as f64 / (dims[a] - 1) as f64;
    let header = VolumeHeader {
        dims,
        spacing: std::array::from_fn(|a| volume.spacing()[a] * (src[a] - 1) as f32 / (dims[a] - 1) as f32),
        origin: volume.origin(),
        scalar_type: volume.scalar_type(),
        value_scale: volume.value_scale(),
        affine: volume.affine().map(|a| Affine {
            linear: a.linear.map(|row| std::array::from_fn(|c| row[c] * step(c))),
            translation: a.translation,
        }),
    };
    memory::check_fits(&format!("a {dims:?} {} volume", header.scalar_type), header.data_bytes())?;
    let data = with_voxels!(volume.data(), |v| resampled(v, src, dims));
    Volume::new(&header, data)
}

/// The trilinear resampling of `v` (`src` samples) onto `dims` samples.
fn resampled<T: Scalar>(v: &[T], src: [usize; 3], dims: [usize; 3]) -> crate::VoxelData {
    let scale: [f32; 3] = std::array::from_fn(|a| (src[a] - 1) as f32 / (dims[a] - 1) as f32);
    // Per axis: the source cell and weight of each destination index.
    let taps = |a: usize| -> Vec<(usize, f32)> {
        (0..dims[a])
            .map(|i| {
                let x = i as f32 * scale[a];
                let c = (x as usize).min(src[a] - 2);
                (c, x - c as f32)
            })
            .collect()
    };
    let (tx, ty, tz) = (taps(0), taps(1), taps(2));
    let at = |i: usize, j: usize, k: usize| v[i + src[0] * (j + src[1] * k)].to_f32();
    let plane = dims[0] * dims[1];
    let mut out = vec![T::default(); plane * dims[2]];
    out.par_chunks_mut(plane).zip(tz.par_iter()).for_each(|(slab, &(k, fz))| {
        for (j, &(jj, fy)) in ty.iter().enumerate() {
            for (i, &(ii, fx)) in tx.iter().enumerate() {
                let lerp = |a: f32, b: f32, t: f32| a + t * (b - a);
                let c = |dj, dk| lerp(at(ii, jj + dj, k + dk), at(ii + 1, jj + dj, k + dk), fx);
                let value = lerp(lerp(c(0, 0), c(1, 0), fy), lerp(c(0, 1), c(1, 1), fy), fz);
                slab[i + dims[0] * j] = T::from_f32(value);
            }
        }
    });
    T::wrap(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampling_a_linear_ramp_keeps_it_linear() {
        let dims = [5, 4, 3];
        let data: Vec<f32> =
            (0..60).map(|n| (n % 5) as f32 * 2.0 + ((n / 5) % 4) as f32 + (n / 20) as f32 * 10.0).collect();
        let vol = Volume::from_vec(dims, [1.0; 3], data).unwrap();
        let up = resample(&vol, [9, 7, 5]).unwrap();
        assert_eq!(up.spacing(), [0.5, 0.5, 0.5]);
        // Sample (i, j, k) of the fine grid sits at (i/2, j/2, k/2) of the coarse one.
        let want = |i: usize, j: usize, k: usize| i as f32 + j as f32 * 0.5 + k as f32 * 5.0;
        for (i, j, k) in [(0, 0, 0), (8, 6, 4), (3, 5, 1), (7, 1, 3)] {
            assert!((up.get(i, j, k) - want(i, j, k)).abs() < 1e-4, "({i},{j},{k})");
        }
        assert_eq!(up.world_bounds(), vol.world_bounds());
        // A rotated volume's samples keep their world places: fine sample (8, 6, 4) is coarse (4, 3, 2).
        let a = Affine { linear: [[0.0, -2.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 3.0]], translation: [5.0, 6.0, 7.0] };
        let up = resample(&vol.with_affine(Some(a)).unwrap(), [9, 7, 5]).unwrap();
        assert_eq!(up.affine().unwrap().apply([8.0, 6.0, 4.0]), a.apply([4.0, 3.0, 2.0]));
    }
}
