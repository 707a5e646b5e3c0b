//! The ray caster: each pixel's ray marched front to back through the non-empty bricks, and
//! inside each brick through its non-empty macrocells, with trilinear post-classified samples
//! on one lattice per ray (`t_k = k * dt` from the ray origin), so that no brick, tile or
//! screen split ever shifts, skips or doubles a sample.

use crate::classify::Classifier;
use crate::dda::{intersect_box, Dda};
use crate::image::{Image, Rect, Rgba};
use crate::shading::Shading;
use crate::visibility::Visibility;
use glam::Vec3;
use rayon::prelude::*;
use sortfirst_scene::camera::CameraFrame;
use sortfirst_volume::bricks::MACROCELL;
use sortfirst_volume::{with_voxels, Brick, BrickSource, Scalar};

/// How a frame is rendered (the sample distance lives in the [`Classifier`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderParams {
    /// A ray stops once its opacity reaches this; 1.0 or more disables early ray termination.
    pub ert_threshold: f32,
    /// Blinn–Phong shading from central-difference gradients, or none.
    pub shading: Option<Shading>,
    /// Edge of the square tiles that threads take (pixels). Does not change the image.
    pub tile_size: usize,
    /// Colour behind the volume.
    pub background: [f32; 3],
}

impl Default for RenderParams {
    fn default() -> Self {
        Self { ert_threshold: crate::DEFAULT_ERT_THRESHOLD, shading: None, tile_size: 16, background: [0.0; 3] }
    }
}

/// What a render did, summed over its rays.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RenderStats {
    pub rays: u64,
    /// Rays that crossed the volume's box.
    pub rays_in_volume: u64,
    /// Samples interpolated and classified.
    pub samples: u64,
    /// Rays stopped by early ray termination.
    pub rays_terminated: u64,
    /// Ray segments through non-empty bricks.
    pub brick_segments: u64,
    /// Ray segments through bricks culled for the transfer function.
    pub culled_segments: u64,
    /// Ray segments through macrocells inside non-empty bricks, and those of them skipped.
    pub macro_segments: u64,
    pub macro_skipped: u64,
}

impl RenderStats {
    pub fn add(&mut self, o: &RenderStats) {
        self.rays += o.rays;
        self.rays_in_volume += o.rays_in_volume;
        self.samples += o.samples;
        self.rays_terminated += o.rays_terminated;
        self.brick_segments += o.brick_segments;
        self.culled_segments += o.culled_segments;
        self.macro_segments += o.macro_segments;
        self.macro_skipped += o.macro_skipped;
    }
}

/// Renders the whole screen of `frame`.
pub fn render<S: BrickSource + ?Sized>(
    volume: &S,
    vis: &Visibility,
    cls: &Classifier,
    frame: &CameraFrame,
    params: &RenderParams,
) -> (Image, RenderStats) {
    let rect = Rect::full(frame.width, frame.height);
    let (pixels, stats) = render_region(volume, vis, cls, frame, rect, params);
    (Image { width: frame.width, height: frame.height, pixels }, stats)
}

/// Renders the pixels of `rect` (of the screen of `frame`), row by row, in parallel tiles.
pub fn render_region<S: BrickSource + ?Sized>(
    volume: &S,
    vis: &Visibility,
    cls: &Classifier,
    frame: &CameraFrame,
    rect: Rect,
    params: &RenderParams,
) -> (Vec<Rgba>, RenderStats) {
    let ts = params.tile_size.max(1);
    let tiles: Vec<Rect> = (0..rect.height.div_ceil(ts))
        .flat_map(|ty| {
            (0..rect.width.div_ceil(ts)).map(move |tx| {
                let x0 = tx * ts;
                let y0 = ty * ts;
                Rect::new(x0, y0, ts.min(rect.width - x0), ts.min(rect.height - y0))
            })
        })
        .collect();
    let marcher = Marcher::new(volume, vis, cls, params);
    let done: Vec<(Rect, Vec<Rgba>, RenderStats)> = tiles
        .into_par_iter()
        .map(|t| {
            let mut stats = RenderStats::default();
            let mut px = Vec::with_capacity(t.area());
            for y in t.y0..t.y0 + t.height {
                for x in t.x0..t.x0 + t.width {
                    let ray = frame.ray(rect.x0 + x, rect.y0 + y);
                    px.push(marcher.march(ray.origin, ray.dir, &mut stats));
                }
            }
            (t, px, stats)
        })
        .collect();
    let mut out = vec![[0.0f32; 4]; rect.area()];
    let mut stats = RenderStats::default();
    for (t, px, s) in done {
        for row in 0..t.height {
            let dst = (t.y0 + row) * rect.width + t.x0;
            out[dst..dst + t.width].copy_from_slice(&px[row * t.width..(row + 1) * t.width]);
        }
        stats.add(&s);
    }
    (out, stats)
}

/// Everything a ray needs, fixed for the frame.
struct Marcher<'a, S: ?Sized> {
    volume: &'a S,
    vis: &'a Visibility,
    cls: &'a Classifier,
    params: &'a RenderParams,
    origin: Vec3,
    inv_spacing: Vec3,
    far: Vec3,
    dt: f32,
}

/// The accumulated colour of a ray and where it is on its sample lattice.
struct RayState {
    color: [f32; 3],
    alpha: f32,
    /// Index of the next sample: `t = k * dt`.
    k: u32,
    done: bool,
}

impl<'a, S: BrickSource + ?Sized> Marcher<'a, S> {
    fn new(volume: &'a S, vis: &'a Visibility, cls: &'a Classifier, params: &'a RenderParams) -> Self {
        let dims = volume.grid().dims();
        let spacing = Vec3::from(volume.spacing());
        Self {
            volume,
            vis,
            cls,
            params,
            origin: Vec3::from(volume.origin()),
            inv_spacing: spacing.recip(),
            far: Vec3::new(dims[0] as f32 - 1.0, dims[1] as f32 - 1.0, dims[2] as f32 - 1.0),
            dt: cls.sample_distance(),
        }
    }

    /// The premultiplied colour of one ray (world origin, unit world direction).
    fn march(&self, origin: Vec3, dir: Vec3, stats: &mut RenderStats) -> Rgba {
        stats.rays += 1;
        let bg = self.params.background;
        // Voxel space: position (p - origin) / spacing; t stays world distance.
        let o = (origin - self.origin) * self.inv_spacing;
        let d = dir * self.inv_spacing;
        let Some((t0, t1)) = intersect_box(o, d, self.far) else {
            return [bg[0], bg[1], bg[2], 0.0];
        };
        stats.rays_in_volume += 1;
        let mut ray = RayState { color: [0.0; 3], alpha: 0.0, k: skip_to(0, t0, self.dt), done: false };
        let grid = self.volume.grid();
        let counts = grid.counts();
        let inv_d = d.recip();
        let mut dda = Dda::new(o, d, inv_d, t0, Vec3::ZERO, grid.brick_size() as f32, counts, self.far);
        let mut t = t0;
        loop {
            let t_end = dda.exit_t().min(t1);
            let b = dda.index();
            if self.vis.brick_nonempty[b] {
                stats.brick_segments += 1;
                let brick = self
                    .volume
                    .brick(b)
                    .unwrap_or_else(|| panic!("brick {b} is non-empty and on the ray but not resident: the caller must supply every brick of its frustum"));
                self.march_brick(brick, &self.vis.macro_nonempty[b], o, d, inv_d, dir, t, t_end, &mut ray, stats);
                if ray.done {
                    stats.rays_terminated += 1;
                    break;
                }
            } else {
                stats.culled_segments += 1;
            }
            if t_end >= t1 || !dda.advance() {
                break;
            }
            t = t_end;
        }
        let w = 1.0 - ray.alpha;
        [ray.color[0] + w * bg[0], ray.color[1] + w * bg[1], ray.color[2] + w * bg[2], ray.alpha]
    }

    /// Marches `[ta, tb)` of a ray through one non-empty brick, macrocell by macrocell.
    #[allow(clippy::too_many_arguments)]
    fn march_brick(
        &self,
        brick: &Brick,
        macro_nonempty: &[bool],
        o: Vec3,
        d: Vec3,
        inv_d: Vec3,
        dir: Vec3,
        ta: f32,
        tb: f32,
        ray: &mut RayState,
        stats: &mut RenderStats,
    ) {
        let lo = Vec3::new(brick.owned_lo[0] as f32, brick.owned_lo[1] as f32, brick.owned_lo[2] as f32);
        let hi = Vec3::new(brick.owned_hi[0] as f32, brick.owned_hi[1] as f32, brick.owned_hi[2] as f32);
        let mut dda = Dda::new(o, d, inv_d, ta, lo, MACROCELL as f32, brick.macro_counts, hi);
        let mut t = ta;
        loop {
            let t_end = dda.exit_t().min(tb);
            stats.macro_segments += 1;
            if macro_nonempty[dda.index()] {
                // Skipped spans leave `k` behind; catch up to the first sample of this span.
                ray.k = skip_to(ray.k, t, self.dt);
                with_voxels!(&brick.data, |v| self.sample_span(v, brick, o, d, dir, t_end, ray, stats));
                if ray.done {
                    return;
                }
            } else {
                stats.macro_skipped += 1;
            }
            if t_end >= tb || !dda.advance() {
                // Samples left before tb when the DDA ran out (rounding) belong to this brick.
                if t_end < tb {
                    ray.k = skip_to(ray.k, t_end, self.dt);
                    with_voxels!(&brick.data, |v| self.sample_span(v, brick, o, d, dir, tb, ray, stats));
                }
                return;
            }
            t = t_end;
        }
    }

    /// Takes the ray's samples with `t < tb` from `data`, the stored samples of `brick`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn sample_span<T: Scalar>(
        &self,
        data: &[T],
        brick: &Brick,
        o: Vec3,
        d: Vec3,
        dir: Vec3,
        tb: f32,
        ray: &mut RayState,
        stats: &mut RenderStats,
    ) {
        let [sx, sy, sz] = brick.stored_dims;
        let slo = Vec3::new(brick.stored_lo[0] as f32, brick.stored_lo[1] as f32, brick.stored_lo[2] as f32);
        let lim = Vec3::new((sx - 1) as f32, (sy - 1) as f32, (sz - 1) as f32);
        let field = Field { data, sx, sxy: sx * sy, max_cell: [sx - 2, sy - 2, sz - 2], lim };
        let ol = o - slo;
        let ert = self.params.ert_threshold;
        let k0 = ray.k;
        loop {
            let t = ray.k as f32 * self.dt;
            if t >= tb {
                break;
            }
            ray.k += 1;
            let p = ol + d * t;
            let v = field.sample(p);
            let s = self.cls.lookup(v);
            if s[3] > 0.0 {
                let rgb = match &self.params.shading {
                    None => [s[0], s[1], s[2]],
                    Some(sh) => {
                        let g = field.gradient(p) * self.inv_spacing;
                        sh.shade([s[0], s[1], s[2]], s[3], g.into(), dir.into())
                    }
                };
                let w = 1.0 - ray.alpha;
                ray.color[0] += w * rgb[0];
                ray.color[1] += w * rgb[1];
                ray.color[2] += w * rgb[2];
                ray.alpha += w * s[3];
                if ray.alpha >= ert {
                    ray.done = true;
                    break;
                }
            }
        }
        stats.samples += (ray.k - k0) as u64;
    }
}

/// A brick's stored samples as a trilinear field in stored-voxel coordinates.
struct Field<'a, T> {
    data: &'a [T],
    sx: usize,
    sxy: usize,
    max_cell: [usize; 3],
    lim: Vec3,
}

impl<T: Scalar> Field<'_, T> {
    /// Trilinear sample at `p` (clamped to the stored block).
    #[inline(always)]
    fn sample(&self, p: Vec3) -> f32 {
        let (ix, fx) = cell_and_fraction(p.x, self.lim.x, self.max_cell[0]);
        let (iy, fy) = cell_and_fraction(p.y, self.lim.y, self.max_cell[1]);
        let (iz, fz) = cell_and_fraction(p.z, self.lim.z, self.max_cell[2]);
        let b = ix + self.sx * iy + self.sxy * iz;
        debug_assert!(b + self.sxy + self.sx + 1 < self.data.len());
        // SAFETY: `ix <= sx - 2`, `iy <= sy - 2`, `iz <= sz - 2` (clamped above) and
        // `data.len() == sx * sy * sz`, so the farthest corner `b + sxy + sx + 1` is in bounds.
        let at = |o: usize| unsafe { self.data.get_unchecked(b + o) }.to_f32();
        let (sx, sxy) = (self.sx, self.sxy);
        let c000 = at(0);
        let c100 = at(1);
        let c010 = at(sx);
        let c110 = at(sx + 1);
        let c001 = at(sxy);
        let c101 = at(sxy + 1);
        let c011 = at(sxy + sx);
        let c111 = at(sxy + sx + 1);
        let c00 = c000 + fx * (c100 - c000);
        let c10 = c010 + fx * (c110 - c010);
        let c01 = c001 + fx * (c101 - c001);
        let c11 = c011 + fx * (c111 - c011);
        let c0 = c00 + fy * (c10 - c00);
        let c1 = c01 + fy * (c11 - c01);
        c0 + fz * (c1 - c0)
    }

    /// Central differences of the trilinear field, one voxel either side, per voxel.
    #[inline]
    fn gradient(&self, p: Vec3) -> Vec3 {
        let f = |q: Vec3| self.sample(q);
        Vec3::new(
            (f(p + Vec3::X) - f(p - Vec3::X)) * 0.5,
            (f(p + Vec3::Y) - f(p - Vec3::Y)) * 0.5,
            (f(p + Vec3::Z) - f(p - Vec3::Z)) * 0.5,
        )
    }
}

/// The cell of coordinate `x` clamped to `[0, lim]` (at most `max_cell`) and the position inside
/// it, in `[0, 1]`.
#[inline(always)]
fn cell_and_fraction(x: f32, lim: f32, max_cell: usize) -> (usize, f32) {
    // Written as comparisons so NaN becomes 0 and each clamp is one instruction.
    let x = if x > 0.0 { x } else { 0.0 };
    let x = if x < lim { x } else { lim };
    // SAFETY: x is finite and in [0, lim], lim < 2^31 (a stored block extent).
    let i = (unsafe { x.to_int_unchecked::<u32>() } as usize).min(max_cell);
    (i, x - i as f32)
}

/// The first sample index `k' >= k` with `k' * dt >= t`, computed with the same float
/// expression the sampling loop tests, so skipping a span equals marching it.
#[inline]
fn skip_to(k: u32, t: f32, dt: f32) -> u32 {
    let mut n = ((t / dt).ceil().max(0.0) as u32).max(k);
    while n > k && (n - 1) as f32 * dt >= t {
        n -= 1;
    }
    while (n as f32) * dt < t {
        n += 1;
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skip_to_matches_the_sampling_loop() {
        for &dt in &[0.5f32, 0.3, 0.123] {
            for i in 0..500 {
                let t = i as f32 * 0.0371;
                let mut k = 0u32;
                while (k as f32) * dt < t {
                    k += 1;
                }
                assert_eq!(skip_to(0, t, dt), k, "t {t} dt {dt}");
            }
        }
    }
}
