//! Test scenes and an independent reference marcher for shadowed images.

use glam::Vec3;
use sortfirst_render::{Classifier, Image, Visibility};
use sortfirst_scene::camera::CameraFrame;
use sortfirst_scene::tf::{ColorNode, OpacityNode};
use sortfirst_scene::{ColorSpace, TransferFunction};
use sortfirst_volume::{BrickSource, BrickedVolume, Volume};

/// A u8 volume of two overlapping Gaussian blobs (one casts a shadow on the other).
pub fn blobs(n: usize) -> Volume {
    let c = n as f32;
    let blob = |p: Vec3, centre: Vec3, r: f32| (-(p - centre).length_squared() / (r * r)).exp();
    let data: Vec<u8> = (0..n * n * n)
        .map(|i| {
            let p = Vec3::new((i % n) as f32, ((i / n) % n) as f32, (i / (n * n)) as f32);
            let v = blob(p, Vec3::splat(0.45 * c), 0.22 * c) + 0.8 * blob(p, Vec3::new(0.7, 0.65, 0.6) * c, 0.12 * c);
            (v.min(1.0) * 255.0).round() as u8
        })
        .collect();
    Volume::from_vec([n, n, n], [1.0; 3], data).unwrap()
}

/// Opacity `1 − exp(−κ x)` (so extinction `κ x` per unit distance, linear in the value) on
/// `[0, x_max]`, as 65 linear pieces; colour white, or a ramp from `low` to white.
pub fn linear_extinction_tf(kappa: f64, x_max: f64, low: [f64; 3]) -> TransferFunction {
    let opacities = (0..=64)
        .map(|i| {
            let x = x_max * i as f64 / 64.0;
            OpacityNode { x, opacity: 1.0 - (-kappa * x / x_max).exp(), midpoint: 0.5, sharpness: 0.0 }
        })
        .collect();
    TransferFunction {
        name: "linear-extinction".into(),
        color_space: ColorSpace::Rgb,
        colors: vec![ColorNode { x: 0.0, rgb: low }, ColorNode { x: x_max, rgb: [1.0; 3] }],
        opacities,
    }
}

/// Bricks, classifier (sample distance `dt`, unit distance 1) and visibility.
pub fn prepare(vol: &Volume, tf: &TransferFunction, brick: usize, dt: f32) -> (BrickedVolume, Classifier, Visibility) {
    let bv = BrickedVolume::from_volume(vol, brick).unwrap();
    let cls = Classifier::new(tf, vol.value_range(), vol.value_scale(), bv.mapping(), dt, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    (bv, cls, vis)
}

/// Trilinear value at world point `p` of `vol` (origin 0), clamped.
fn trilinear(vol: &Volume, p: Vec3) -> f32 {
    let d = vol.dims();
    let q = p / Vec3::from(vol.spacing());
    let mut i = [0usize; 3];
    let mut f = [0.0f32; 3];
    for a in 0..3 {
        let x = q[a].clamp(0.0, (d[a] - 1) as f32);
        i[a] = (x.floor() as usize).min(d[a] - 2);
        f[a] = x - i[a] as f32;
    }
    let mut v = 0.0;
    for corner in 0..8 {
        let o = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
        let w: f32 = (0..3).map(|a| if o[a] == 1 { f[a] } else { 1.0 - f[a] }).product();
        v += w * vol.get(i[0] + o[0], i[1] + o[1], i[2] + o[2]);
    }
    v
}

/// Where the light comes from, for [`reference`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Along {
    /// The light ray through a sample is the eye ray, from the eye's side: light
    /// transmittance = eye transmittance `T(t)`, and the image is `∫ T(t)² σ(t) c(t) dt`.
    Eye,
    /// The light ray through a sample is the eye ray from the far side (light behind the
    /// volume, travelling towards the eye): light transmittance from `t` to the ray's exit.
    Behind,
}

/// The exact shadowed image for a light along the eye rays, by a straightforward fine march
/// (step `step`, midpoints, exact transfer function): `Σ T_i · T_light,i · α_i · c_i`.
pub fn reference(vol: &Volume, tf: &TransferFunction, frame: &CameraFrame, along: Along, step: f32) -> Image {
    let (lo, hi) = vol.world_bounds();
    let (lo, hi) = (Vec3::from(lo), Vec3::from(hi));
    let mut img = Image::new(frame.width, frame.height);
    for y in 0..frame.height {
        for x in 0..frame.width {
            let ray = frame.ray(x, y);
            // Slabs.
            let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
            for a in 0..3 {
                let (ta, tb) = ((lo[a] - ray.origin[a]) / ray.dir[a], (hi[a] - ray.origin[a]) / ray.dir[a]);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
            if t0 >= t1 {
                continue;
            }
            let n = ((t1 - t0) / step).ceil() as usize;
            let samples: Vec<(f64, [f64; 3])> = (0..n)
                .map(|i| {
                    let t = t0 + (i as f32 + 0.5) * step;
                    let v = trilinear(vol, ray.origin + ray.dir * t) as f64;
                    let a = 1.0 - (1.0 - tf.opacity(v).clamp(0.0, 1.0)).powf(step as f64);
                    (a, tf.color(v))
                })
                .collect();
            let mut behind = vec![1.0f64; n + 1];
            for i in (0..n).rev() {
                behind[i] = behind[i + 1] * (1.0 - samples[i].0);
            }
            let (mut c, mut t) = ([0.0f64; 3], 1.0f64);
            for (i, (a, col)) in samples.iter().enumerate() {
                let tl = match along {
                    Along::Eye => t,
                    Along::Behind => behind[i + 1],
                };
                for ch in 0..3 {
                    c[ch] += t * tl * a * col[ch];
                }
                t *= 1.0 - a;
            }
            img.pixels[y * frame.width + x] = [c[0] as f32, c[1] as f32, c[2] as f32, (1.0 - t) as f32];
        }
    }
    img
}

/// Largest and mean absolute difference of the colour channels.
pub fn diff(a: &Image, b: &Image) -> (f32, f32) {
    let d: Vec<f32> =
        a.pixels.iter().zip(&b.pixels).flat_map(|(p, q)| (0..3).map(move |i| (p[i] - q[i]).abs())).collect();
    (d.iter().cloned().fold(0.0, f32::max), d.iter().sum::<f32>() / d.len() as f32)
}

/// The box of a brick source.
pub fn bounds<S: BrickSource>(s: &S) -> ([f32; 3], [f32; 3]) {
    let d = s.grid().dims();
    (s.origin(), std::array::from_fn(|a| s.origin()[a] + (d[a] - 1) as f32 * s.spacing()[a]))
}
