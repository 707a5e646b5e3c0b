//! The reference marcher: the plainest correct volume renderer, the oracle of the tests and the
//! baseline of the benchmarks. One ray at a time over the unbricked volume, no empty-space
//! skipping, the transfer function evaluated exactly (no lookup table), opacity correction
//! computed per sample. It shares only the conventions with the fast ray caster: the ray of a
//! pixel, the sample lattice `t_k = k * dt`, trilinear post-classification, front-to-back
//! compositing.

use crate::image::Image;
use crate::raycast::Clip;
use crate::shading::Shading;
use glam::Vec3;
use rayon::prelude::*;
use sortfirst_scene::camera::CameraFrame;
use sortfirst_scene::TransferFunction;
use sortfirst_volume::Volume;

/// Settings of the reference marcher.
#[derive(Clone, Copy, Debug)]
pub struct ReferenceParams {
    pub sample_distance: f32,
    pub unit_distance: f32,
    /// 1.0 or more: march every ray to the end.
    pub ert_threshold: f32,
    pub shading: Option<Shading>,
    pub background: [f32; 3],
    /// Crop box and clip plane: samples outside are not taken.
    pub clip: Clip,
}

/// Renders `volume` with the plain marcher, rows in parallel.
pub fn render(volume: &Volume, tf: &TransferFunction, frame: &CameraFrame, params: &ReferenceParams) -> Image {
    let mut img = Image::new(frame.width, frame.height);
    img.pixels.par_chunks_mut(frame.width).enumerate().for_each(|(y, row)| {
        for (x, px) in row.iter_mut().enumerate() {
            let ray = frame.ray(x, y);
            *px = march(volume, tf, ray.origin, ray.dir, params);
        }
    });
    img
}

fn march(volume: &Volume, tf: &TransferFunction, origin: Vec3, dir: Vec3, params: &ReferenceParams) -> [f32; 4] {
    let (lo, hi) = volume.world_bounds();
    let (lo, hi) = (Vec3::from(lo), Vec3::from(hi));
    let mut color = [0.0f64; 3];
    let mut alpha = 0.0f64;
    // Entry and exit of the world box, by slabs.
    let mut t0 = 0.0f32;
    let mut t1 = f32::INFINITY;
    let mut hit = hi.cmpgt(lo).all();
    for a in 0..3 {
        if dir[a] == 0.0 {
            hit &= origin[a] >= lo[a] && origin[a] <= hi[a];
        } else {
            let ta = (lo[a] - origin[a]) / dir[a];
            let tb = (hi[a] - origin[a]) / dir[a];
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
    }
    let dt = params.sample_distance;
    if hit && t0 < t1 {
        let scale = volume.value_scale();
        let exponent = (dt / params.unit_distance) as f64;
        let mut k = (t0 / dt).ceil() as u32;
        loop {
            let t = k as f32 * dt;
            if t < t0 {
                k += 1;
                continue;
            }
            if t >= t1 {
                break;
            }
            k += 1;
            let p = origin + dir * t;
            if !kept(volume, &params.clip, p) {
                continue;
            }
            let v = sample(volume, p);
            let x = scale.to_data(v as f64);
            let a = tf.opacity(x).clamp(0.0, 1.0);
            if a <= 0.0 {
                continue;
            }
            let a = 1.0 - (1.0 - a).powf(exponent);
            let c = tf.color(x);
            let mut rgb = [(c[0] * a) as f32, (c[1] * a) as f32, (c[2] * a) as f32];
            if let Some(sh) = &params.shading {
                rgb = sh.shade(rgb, a as f32, gradient(volume, p).into(), dir.into());
            }
            let w = 1.0 - alpha;
            for i in 0..3 {
                color[i] += w * rgb[i] as f64;
            }
            alpha += w * a;
            if alpha >= params.ert_threshold as f64 {
                break;
            }
        }
    }
    let w = 1.0 - alpha;
    let bg = params.background;
    [
        (color[0] + w * bg[0] as f64) as f32,
        (color[1] + w * bg[1] as f64) as f32,
        (color[2] + w * bg[2] as f64) as f32,
        alpha as f32,
    ]
}

/// Whether world point `p` lies in the crop box (fractions of the index extent) and on the
/// kept side of the clip plane.
fn kept(volume: &Volume, clip: &Clip, p: Vec3) -> bool {
    let q = (p - Vec3::from(volume.origin())) / Vec3::from(volume.spacing());
    let far = Vec3::from(volume.dims().map(|d| d as f32 - 1.0));
    let in_box = clip.crop.is_none_or(|[lo, hi]| (0..3).all(|a| q[a] >= lo[a] * far[a] && q[a] <= hi[a] * far[a]));
    let in_half = clip.plane.is_none_or(|[point, n]| Vec3::from(n).dot(p - Vec3::from(point)) >= 0.0);
    in_box && in_half
}

/// Trilinear interpolation at world point `p`, clamped to the volume.
fn sample(volume: &Volume, p: Vec3) -> f32 {
    let dims = volume.dims();
    let q = (p - Vec3::from(volume.origin())) / Vec3::from(volume.spacing());
    let mut i0 = [0usize; 3];
    let mut f = [0.0f32; 3];
    for a in 0..3 {
        let x = q[a].clamp(0.0, (dims[a] - 1) as f32);
        i0[a] = (x.floor() as usize).min(dims[a].saturating_sub(2));
        f[a] = x - i0[a] as f32;
    }
    let at = |di: usize, dj: usize, dk: usize| {
        volume.get((i0[0] + di).min(dims[0] - 1), (i0[1] + dj).min(dims[1] - 1), (i0[2] + dk).min(dims[2] - 1))
    };
    let lerp = |a: f32, b: f32, t: f32| a + t * (b - a);
    let x00 = lerp(at(0, 0, 0), at(1, 0, 0), f[0]);
    let x10 = lerp(at(0, 1, 0), at(1, 1, 0), f[0]);
    let x01 = lerp(at(0, 0, 1), at(1, 0, 1), f[0]);
    let x11 = lerp(at(0, 1, 1), at(1, 1, 1), f[0]);
    lerp(lerp(x00, x10, f[1]), lerp(x01, x11, f[1]), f[2])
}

/// World-space gradient by central differences one voxel either side (clamped to the volume).
fn gradient(volume: &Volume, p: Vec3) -> Vec3 {
    let s = Vec3::from(volume.spacing());
    let axis = |a: usize| {
        let mut e = Vec3::ZERO;
        e[a] = s[a];
        (sample(volume, p + e) - sample(volume, p - e)) / (2.0 * s[a])
    };
    Vec3::new(axis(0), axis(1), axis(2))
}
