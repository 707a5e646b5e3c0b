//! The ray caster: each pixel's ray marched front to back through the non-empty bricks, and
//! inside each brick through its non-empty macrocells, with trilinear post-classified samples
//! on one lattice per ray (`t_k = k * dt` from the ray origin), so that no brick, tile or
//! screen split ever shifts, skips or doubles a sample.
//!
//! Per ray, fastest first:
//! - a ray that misses the box of everything visible is background at once, and a ray stops
//!   where it leaves that box;
//! - a brick DDA (the one [`crate::cost`] uses too) decides which brick each sample comes
//!   from; empty bricks cost one DDA step;
//! - inside a non-empty brick only the part of the segment in the box of its non-empty
//!   macrocells is walked, by a macrocell DDA that leaps over empty space using each
//!   macrocell's distance to the nearest non-empty one;
//! - a run of consecutive non-empty macrocells is one span of samples, taken eight at a time
//!   (AVX2 where the CPU has it, plain code otherwise, the same operations either way);
//!   only the visible samples of a batch are composited, in order, and early ray
//!   termination is checked after each.
//!
//! Skipping never changes the image: every skipped sample is proved transparent by the
//! classifier, and the sample index `k` moves past skipped samples exactly as marching would.
//!
//! The modules, one concept each: `ray` (a ray, its state between passes, the sample lattice),
//! `march` (the brick march of one ray), `macrocell_walk` (the runs of non-empty macrocells
//! along a segment of a brick), `field` (trilinear samples and gradients of a brick), `kernel`
//! (the batched sample kernels and their choice at run time: [`Simd`]), `estimate` (what load
//! balancing asks of the march: [`crate::cost`]). This file: the API and the tiles threads
//! take, each marched inside its kernel's `Kernel::call`.

pub(crate) mod estimate;
mod field;
mod kernel;
mod macrocell_walk;
mod march;
mod ray;

pub(crate) use kernel::{dispatch, Kernel, KernelFn};
pub use kernel::{Simd, SimdMode};
pub(crate) use march::Marcher;
pub(crate) use ray::Slot;

use crate::classify::Classifier;
use crate::image::{Image, Rect, Rgba};
use crate::shading::Shading;
use crate::visibility::Visibility;
use rayon::prelude::*;
use sortfirst_scene::camera::CameraFrame;
use sortfirst_volume::BrickSource;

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
    /// The part of the volume that is shown: a crop box and a clip plane.
    pub clip: Clip,
    /// Levels of detail (a volume with levels: a multiscale store): each region of the finest
    /// brick grid at the coarsest level whose voxels project to at most this many pixels
    /// ([`crate::lod::choose_levels`]). 0, the default, keeps every region at the finest.
    pub lod_error: f32,
    /// Frames show what each unit holds: where a brick of a region's level of detail has not
    /// arrived, the region is drawn from the level the unit holds whole (a pinned level), and
    /// the brick loads in the background for a later frame, so a frame never waits on a load.
    /// Such a frame depends on what each unit holds; without a pinned level it does nothing.
    pub show_resident: bool,
}

impl Default for RenderParams {
    fn default() -> Self {
        Self {
            ert_threshold: crate::DEFAULT_ERT_THRESHOLD,
            shading: None,
            tile_size: 16,
            background: [0.0; 3],
            clip: Clip::default(),
            lod_error: 0.0,
            show_resident: false,
        }
    }
}

/// What part of the volume is shown. A sample is taken only inside the crop box and on the
/// kept side of the plane; the samples kept stay where they are on the ray's lattice, so
/// every invariant (any units, any partition, culling on or off) holds with clipping too.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Clip {
    /// The crop box as fractions of the volume's extent along each index axis: `[lo, hi]`
    /// with `0 ≤ lo < hi ≤ 1` (ParaView's cropping region, in the volume's own axes).
    pub crop: Option<[[f32; 3]; 2]>,
    /// A plane `[point, normal]` in grid space (where the volume lies at `origin + index *
    /// spacing`): the side the normal points to is kept.
    pub plane: Option<[[f32; 3]; 2]>,
}

impl Clip {
    /// Why the clip cannot be used, if it cannot: a crop box outside `[0, 1]` or empty, a
    /// plane that is not finite or has no normal.
    pub fn check(&self) -> Result<(), String> {
        if let Some([lo, hi]) = self.crop {
            if (0..3).any(|a| !(0.0 <= lo[a] && lo[a] < hi[a] && hi[a] <= 1.0)) {
                return Err(format!("crop box {lo:?}..{hi:?}: each axis needs 0 <= low < high <= 1"));
            }
        }
        if let Some([p, n]) = self.plane {
            if p.iter().chain(&n).any(|v| !v.is_finite()) || n.iter().all(|&v| v == 0.0) {
                return Err(format!("clip plane through {p:?} with normal {n:?}: finite, the normal non-zero"));
            }
        }
        Ok(())
    }

    /// Whether anything is clipped.
    pub fn is_some(&self) -> bool {
        self.crop.is_some() || self.plane.is_some()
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

/// Renders the pixels of `rect` (of the screen of `frame`), row by row, in parallel tiles, with
/// the process's kernel ([`Simd::selected`]).
pub fn render_region<S: BrickSource + ?Sized>(
    volume: &S,
    vis: &Visibility,
    cls: &Classifier,
    frame: &CameraFrame,
    rect: Rect,
    params: &RenderParams,
) -> (Vec<Rgba>, RenderStats) {
    render_tiles(Simd::selected(), &Marcher::new(volume, vis, cls, params), frame, rect, params)
}

/// [`render_region`]'s pixels from a prepared `marcher` with the kernel `simd` (which the CPU
/// must have): the same pixels with any.
fn render_tiles(
    simd: Simd,
    marcher: &Marcher,
    frame: &CameraFrame,
    rect: Rect,
    params: &RenderParams,
) -> (Vec<Rgba>, RenderStats) {
    let tiles = tiles(rect, params.tile_size);
    let done: Vec<(Rect, Vec<Rgba>, RenderStats)> = tiles
        .into_par_iter()
        .map(|tile| {
            let (px, stats) = dispatch(simd, OnePassTile { marcher, frame, rect, tile, params });
            (tile, px, stats)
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

/// The rays of one tile (relative to `rect`) marched in one pass: their colours, row by row.
struct OnePassTile<'a> {
    marcher: &'a Marcher<'a>,
    frame: &'a CameraFrame,
    rect: Rect,
    tile: Rect,
    params: &'a RenderParams,
}

impl KernelFn for OnePassTile<'_> {
    type Output = (Vec<Rgba>, RenderStats);

    #[inline(always)]
    fn run<K: Kernel>(self, kernel: K) -> Self::Output {
        let (t, rect) = (self.tile, self.rect);
        let mut stats = RenderStats::default();
        let mut px = Vec::with_capacity(t.area());
        for y in t.y0..t.y0 + t.height {
            for x in t.x0..t.x0 + t.width {
                let ray = self.frame.ray(rect.x0 + x, rect.y0 + y);
                let bg = self.params.background;
                match self.marcher.march::<false, K>(kernel, ray.origin, ray.dir, bg, Slot::Fresh, &mut stats) {
                    Slot::Done(c) => px.push(c),
                    Slot::Fresh | Slot::Waiting(_) => unreachable!("a one-pass ray always finishes"),
                }
            }
        }
        (px, stats)
    }
}

/// The square tiles of edge `size` (at least 1) covering `rect`, relative to its corner, row by
/// row: what one thread takes at a time.
pub(crate) fn tiles(rect: Rect, size: usize) -> Vec<Rect> {
    let ts = size.max(1);
    (0..rect.height.div_ceil(ts))
        .flat_map(|ty| {
            (0..rect.width.div_ceil(ts)).map(move |tx| {
                let x0 = tx * ts;
                let y0 = ty * ts;
                Rect::new(x0, y0, ts.min(rect.width - x0), ts.min(rect.height - y0))
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use sortfirst_scene::{Camera, TransferFunction};
    use sortfirst_volume::generate::{generate, GeneratorKind};
    use sortfirst_volume::{BrickedVolume, ScalarType};

    /// Whole images through both kernels, bit for bit: every voxel type, shading on and off,
    /// early ray termination on and off, a transfer function whose visible entries are one
    /// interval and one whose are two (the AVX2 visibility test gathers opacities then), two
    /// brick sizes and two views.
    #[test]
    fn the_kernels_render_the_same_images() {
        if !Simd::Avx2.is_available() {
            eprintln!("skipped: this CPU lacks AVX2 (or FMA, BMI1/2, LZCNT, POPCNT): only the scalar kernel runs");
            return;
        }
        for ty in ScalarType::ALL {
            let vol = generate(GeneratorKind::SheppLogan, [37, 33, 29], ty).unwrap();
            let [lo, hi] = vol.value_range().map(|v| vol.value_scale().to_data(v as f64));
            let at = |f: f64| lo + (hi - lo) * f;
            let one = format!(
                r#"{{"RGBPoints":[{lo},0,0,1, {hi},1,1,1],"Points":[{lo},0,0.5,0, {a},0,0.5,0, {hi},0.6,0.5,0]}}"#,
                a = at(0.15)
            );
            let two = format!(
                r#"{{"RGBPoints":[{lo},1,0,0, {hi},0,1,0],"Points":[{lo},0,0.5,0, {a},0,0.5,0, {b},0.5,0.5,0, {c},0,0.5,0, {d},0,0.5,0, {hi},0.9,0.5,0]}}"#,
                a = at(0.1),
                b = at(0.2),
                c = at(0.3),
                d = at(0.7)
            );
            for (name, text) in [("one interval", one), ("two intervals", two)] {
                let tf = TransferFunction::from_json_str(&text, None, std::path::Path::new("test")).unwrap();
                for brick_size in [8, 16] {
                    let bv = BrickedVolume::from_volume(&vol, brick_size).unwrap();
                    let dt = vol.min_spacing() * 0.5;
                    let cls = Classifier::new(&tf, vol.value_range(), vol.value_scale(), bv.mapping(), dt, 1.0);
                    let vis = Visibility::classify(&bv, &cls);
                    let (blo, bhi) = vol.world_bounds();
                    for dir in [[0.3f32, -1.0, 0.4], [-0.7, 0.2, -0.5]] {
                        let frame = Camera::looking_at_box(blo, bhi, dir, [0.0, 0.0, 1.0], 30.0).frame(40, 36);
                        let rect = Rect::full(frame.width, frame.height);
                        for shading in [None, Some(Shading::default())] {
                            for ert_threshold in [crate::DEFAULT_ERT_THRESHOLD, 1.0] {
                                let params = RenderParams { ert_threshold, shading, ..RenderParams::default() };
                                let marcher = Marcher::new(&bv, &vis, &cls, &params);
                                let render = |simd| render_tiles(simd, &marcher, &frame, rect, &params);
                                let (scalar, scalar_stats) = render(Simd::Scalar);
                                let (avx2, avx2_stats) = render(Simd::Avx2);
                                let case = format!(
                                    "{ty:?} {name} bricks {brick_size} view {dir:?} shading {} ert {ert_threshold}",
                                    shading.is_some()
                                );
                                assert!(scalar_stats.samples > 0, "{case}: nothing sampled");
                                assert_eq!(scalar_stats, avx2_stats, "{case}");
                                for (i, (s, a)) in scalar.iter().zip(&avx2).enumerate() {
                                    assert_eq!(s.map(f32::to_bits), a.map(f32::to_bits), "{case}: pixel {i}");
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}
