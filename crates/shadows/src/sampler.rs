//! Trilinear samples at arbitrary world points from a [`BrickSource`]: the brick holding the
//! point is found by division (slices visit points in no brick order, so the ray caster's
//! per-brick traversal does not apply), bricks that the [`Visibility`] marks empty answer
//! "transparent" without interpolation, and the others interpolate their stored samples (owned
//! range plus ghost layers, so a point on a brick face interpolates the same neighbours from
//! either brick). Points outside the crop box or behind the clip plane are transparent, as the
//! ray caster takes no sample there.

use glam::Vec3;
use sortfirst_render::{Clip, Visibility};
use sortfirst_volume::{with_voxels, BrickSource, Scalar};
use std::sync::atomic::{AtomicUsize, Ordering};

pub(crate) struct Sampler<'a, S: ?Sized> {
    source: &'a S,
    vis: &'a Visibility,
    origin: Vec3,
    inv_spacing: Vec3,
    /// The largest voxel coordinate per axis.
    far: Vec3,
    inv_brick: f32,
    last_brick: Vec3,
    /// A non-empty brick a sample fell in that `source` does not hold (`usize::MAX`: none).
    missing: AtomicUsize,
    /// The crop box in voxel coordinates, and the clip plane (world point, unit normal).
    crop: Option<(Vec3, Vec3)>,
    plane: Option<(Vec3, Vec3)>,
}

impl<'a, S: BrickSource + ?Sized> Sampler<'a, S> {
    pub fn new(source: &'a S, vis: &'a Visibility, clip: &Clip) -> Self {
        let grid = source.grid();
        let v3 = |a: [usize; 3]| Vec3::new(a[0] as f32, a[1] as f32, a[2] as f32);
        let far = v3(grid.dims()) - 1.0;
        Self {
            crop: clip.crop.map(|[lo, hi]| (Vec3::from(lo) * far, Vec3::from(hi) * far)),
            plane: clip.plane.map(|[p, n]| (Vec3::from(p), Vec3::from(n).normalize())),
            source,
            vis,
            origin: Vec3::from(source.origin()),
            inv_spacing: Vec3::from(source.spacing()).recip(),
            far,
            inv_brick: 1.0 / grid.brick_size() as f32,
            last_brick: v3(grid.counts()) - 1.0,
            missing: AtomicUsize::new(usize::MAX),
        }
    }

    /// A non-empty brick some sample fell in that the source does not hold, if any (its samples
    /// were taken as transparent).
    pub fn missing(&self) -> Option<usize> {
        let b = self.missing.load(Ordering::Relaxed);
        (b != usize::MAX).then_some(b)
    }

    /// The brick holding world point `p` (clamped to the volume) and `p` in voxel coordinates.
    #[inline]
    pub fn locate(&self, p: Vec3) -> (usize, Vec3) {
        let q = ((p - self.origin) * self.inv_spacing).clamp(Vec3::ZERO, self.far);
        let c = (q * self.inv_brick).floor().min(self.last_brick);
        (self.source.grid().index([c.x as usize, c.y as usize, c.z as usize]), q)
    }

    /// The trilinear value at world point `p`, or `None` where the brick holding it is empty
    /// for the transfer function or not resident (the caller checks residency up front, or
    /// afterwards by [`Sampler::missing`]).
    #[inline]
    pub fn value(&self, p: Vec3) -> Option<f32> {
        if let Some((lo, hi)) = self.crop {
            let q = (p - self.origin) * self.inv_spacing;
            if q.cmplt(lo).any() || q.cmpgt(hi).any() {
                return None;
            }
        }
        if self.plane.is_some_and(|(point, n)| n.dot(p - point) < 0.0) {
            return None;
        }
        let (b, q) = self.locate(p);
        if !self.vis.brick_nonempty[b] {
            return None;
        }
        let Some(brick) = self.source.brick(b) else {
            self.missing.store(b, Ordering::Relaxed);
            return None;
        };
        let dims = brick.stored_dims;
        let local = q - Vec3::new(brick.stored_lo[0] as f32, brick.stored_lo[1] as f32, brick.stored_lo[2] as f32);
        let mut cell = [0usize; 3];
        let mut frac = [0.0f32; 3];
        for a in 0..3 {
            let x = local[a].clamp(0.0, (dims[a] - 1) as f32);
            cell[a] = (x as usize).min(dims[a].saturating_sub(2));
            frac[a] = x - cell[a] as f32;
        }
        Some(with_voxels!(&brick.data, |v| trilinear(v, dims, cell, frac)))
    }
}

/// Trilinear interpolation in the block `data` of extent `dims` (x fastest) in cell `c`
/// (clamped at an extent of one voxel) at fractions `f`.
#[inline]
fn trilinear<T: Scalar>(data: &[T], dims: [usize; 3], c: [usize; 3], f: [f32; 3]) -> f32 {
    let step = |a: usize, stride: usize| if dims[a] > 1 { stride } else { 0 };
    let (sx, sy, sz) = (step(0, 1), step(1, dims[0]), step(2, dims[0] * dims[1]));
    let i = c[0] + dims[0] * (c[1] + dims[1] * c[2]);
    let at = |o: usize| data[i + o].to_f32();
    let lerp = |a: f32, b: f32, t: f32| a + t * (b - a);
    let x00 = lerp(at(0), at(sx), f[0]);
    let x10 = lerp(at(sy), at(sy + sx), f[0]);
    let x01 = lerp(at(sz), at(sz + sx), f[0]);
    let x11 = lerp(at(sz + sy), at(sz + sy + sx), f[0]);
    lerp(lerp(x00, x10, f[1]), lerp(x01, x11, f[1]), f[2])
}

#[cfg(test)]
mod tests {
    use super::*;
    use sortfirst_volume::{BrickedVolume, Volume};

    #[test]
    fn samples_a_linear_field_exactly_across_bricks() {
        // f = i + 2j + 3k is reproduced exactly by trilinear interpolation.
        let dims = [13, 9, 11];
        let data: Vec<f32> = (0..dims[2])
            .flat_map(|k| (0..dims[1]).flat_map(move |j| (0..dims[0]).map(move |i| (i + 2 * j + 3 * k) as f32)))
            .collect();
        let mut vol = Volume::from_vec(dims, [0.5, 1.0, 2.0], data).unwrap();
        vol = Volume::new(
            &sortfirst_volume::VolumeHeader { origin: [1.0, -2.0, 3.0], ..vol.header() },
            vol.data().clone(),
        )
        .unwrap();
        let bv = BrickedVolume::from_volume(&vol, 4).unwrap();
        let vis = Visibility::all(bv.grid().n_bricks());
        let s = Sampler::new(&bv, &vis, &Clip::default());
        for q in [[0.0, 0.0, 0.0], [4.0, 4.0, 8.0], [3.99, 4.01, 7.5], [12.0, 8.0, 10.0], [6.3, 2.7, 9.9]] {
            let p = Vec3::new(1.0 + 0.5 * q[0], -2.0 + q[1], 3.0 + 2.0 * q[2]);
            let want = q[0] + 2.0 * q[1] + 3.0 * q[2];
            let got = s.value(p).unwrap();
            assert!((got - want).abs() < 1e-3, "{q:?}: {got} vs {want}");
        }
    }
}
