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
//!   macrocell's distance to the nearest non-empty one ([`MacroCells`]);
//! - a run of consecutive non-empty macrocells is one span of samples, taken eight at a time
//!   (AVX2 where the build has it, plain code otherwise, the same operations either way);
//!   only the visible samples of a batch are composited, in order, and early ray
//!   termination is checked after each.
//!
//! Skipping never changes the image: every skipped sample is proved transparent by the
//! classifier, and the sample index `k` moves past skipped samples exactly as marching would.

use crate::classify::Classifier;
use crate::dda::{intersect_box, Dda, DdaGrid};
use crate::image::{Image, Rect, Rgba};
use crate::shading::Shading;
use crate::visibility::{MacroCells, Visibility};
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
    let tiles = tiles(rect, params.tile_size);
    let marcher = Marcher::new(volume, vis, cls, params);
    let done: Vec<(Rect, Vec<Rgba>, RenderStats)> = tiles
        .into_par_iter()
        .map(|t| {
            let mut stats = RenderStats::default();
            let mut px = Vec::with_capacity(t.area());
            for y in t.y0..t.y0 + t.height {
                for x in t.x0..t.x0 + t.width {
                    let ray = frame.ray(rect.x0 + x, rect.y0 + y);
                    match marcher.march::<false>(ray.origin, ray.dir, params.background, Slot::Fresh, &mut stats) {
                        Slot::Done(c) => px.push(c),
                        Slot::Fresh | Slot::Waiting(_) => unreachable!("a one-pass ray always finishes"),
                    }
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

/// Where one ray stands between the passes of [`crate::passes::render_pass`].
#[derive(Clone, Debug)]
pub(crate) enum Slot {
    /// Not started.
    Fresh,
    /// Stopped in front of the brick its DDA is on, which the last pass did not hold.
    Waiting(Waiting),
    /// Finished (terminated or out of the volume): its colour over the background.
    Done(Rgba),
}

/// A ray stopped in front of a brick: everything needed to go on exactly as if it had not
/// stopped (the brick DDA itself, not a position to restart it from, so that every later
/// boundary falls where it would have).
#[derive(Clone, Debug)]
pub(crate) struct Waiting {
    state: RayState,
    dda: Dda,
    /// Where the segment in the awaited brick starts, and where the ray leaves the visible box.
    t: f32,
    t1: f32,
}

impl Waiting {
    /// The brick the ray waits for.
    pub(crate) fn brick(&self) -> usize {
        self.dda.index()
    }
}

/// Samples computed together along one ray: positions, cells, trilinear values and table
/// entries of a batch are independent, so they are computed for all lanes at once (eight
/// `f32` fill an AVX2 register) before the batch is composited in order.
const LANES: usize = 8;

/// A ray leaps over empty macrocells, rather than stepping through them, from a macrocell at
/// least this far (in macrocells) from any non-empty one: a leap costs a few steps.
const LEAP_DISTANCE: u8 = 3;

/// What marching needs of one non-empty brick, gathered once per frame so that a ray entering
/// it only offsets its origin.
struct BrickView<'a> {
    brick: &'a Brick,
    /// Per macrocell (x fastest): [`MacroCells::empty_distance`].
    distance: &'a [u8],
    /// The box of the non-empty macrocells (`None` if all are empty): outside it the brick is
    /// transparent.
    occupied: Option<Bounds>,
    /// Owned range (voxel coordinates): the macrocell grid starts at `lo`, its last cells end
    /// at `hi`.
    lo: Vec3,
    hi: Vec3,
    /// Macrocells per axis, less one (as floats, for clamping, and as integers), and the linear
    /// index stride of each axis.
    last_cell: Vec3,
    last: [i32; 3],
    macro_stride: [usize; 3],
    field: FieldGeometry,
}

/// The stored block of a brick as a trilinear field: where it starts and its extent.
struct FieldGeometry {
    /// First stored voxel (voxel coordinates).
    slo: Vec3,
    sx: usize,
    sxy: usize,
    /// Largest first voxel of a cell per axis (`extent - 2`) and largest coordinate (`extent - 1`).
    max_cell: [usize; 3],
    lim: Vec3,
    /// Whether voxel offsets (and so extents) fit `i32` lanes: any brick under 2^31 stored
    /// voxels.
    offsets_fit_i32: bool,
}

impl<'a> BrickView<'a> {
    fn new(brick: &'a Brick, cells: &'a MacroCells) -> Self {
        let counts = brick.macro_counts;
        assert_eq!(cells.len(), counts.iter().product::<usize>(), "one entry per macrocell");
        let vec = |v: [usize; 3]| Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32);
        let ext = brick.stored_dims;
        // The macrocell index range of the non-empty cells, then their voxel extent.
        let mut range: Option<([usize; 3], [usize; 3])> = None;
        let mut cell = cells.distances().iter();
        for z in 0..counts[2] {
            for y in 0..counts[1] {
                for x in 0..counts[0] {
                    if cell.next() == Some(&0) {
                        let c = [x, y, z];
                        let (lo, hi) = range.get_or_insert((c, c));
                        *lo = std::array::from_fn(|a| lo[a].min(c[a]));
                        *hi = std::array::from_fn(|a| hi[a].max(c[a]));
                    }
                }
            }
        }
        // Widened by a voxel: a sample the brick DDA gives this brick may lie a rounding error
        // outside the brick, where none of its macrocells proves it transparent, so the box
        // must not cut it off.
        let occupied = range.map(|(cl, ch)| Bounds {
            lo: vec(std::array::from_fn(|a| brick.owned_lo[a] + cl[a] * MACROCELL)) - 1.0,
            hi: vec(std::array::from_fn(|a| (brick.owned_lo[a] + (ch[a] + 1) * MACROCELL).min(brick.owned_hi[a])))
                + 1.0,
        });
        BrickView {
            brick,
            distance: cells.distances(),
            occupied,
            lo: vec(brick.owned_lo),
            hi: vec(brick.owned_hi),
            last_cell: vec(counts.map(|n| n - 1)),
            last: counts.map(|n| n as i32 - 1),
            macro_stride: [1, counts[0], counts[0] * counts[1]],
            field: FieldGeometry {
                slo: vec(brick.stored_lo),
                sx: ext[0],
                sxy: ext[0] * ext[1],
                max_cell: ext.map(|e| e - 2),
                lim: vec(ext.map(|e| e - 1)),
                offsets_fit_i32: ext.iter().product::<usize>() <= i32::MAX as usize,
            },
        }
    }
}

/// A box in voxel coordinates.
#[derive(Clone, Copy, Debug)]
struct Bounds {
    lo: Vec3,
    hi: Vec3,
}

impl Bounds {
    /// The smallest box holding both.
    fn union(self, o: Bounds) -> Bounds {
        Bounds { lo: self.lo.min(o.lo), hi: self.hi.max(o.hi) }
    }

    /// The part of `[ta, tb]` where `ray` is inside the box (slabs; where the ray does not
    /// move along an axis, inside means between the faces), if any. Rounding moves the ends by
    /// far less than the voxel the boxes here are widened by.
    #[inline(always)]
    fn clip(&self, ray: &Ray, ta: f32, tb: f32) -> Option<(f32, f32)> {
        let (mut t0, mut t1) = (ta, tb);
        for a in 0..3 {
            if ray.step[a] == 0 {
                if ray.o[a] < self.lo[a] || ray.o[a] > self.hi[a] {
                    return None;
                }
            } else {
                let ta = (self.lo[a] - ray.o[a]) * ray.inv_d[a];
                let tb = (self.hi[a] - ray.o[a]) * ray.inv_d[a];
                let (near, far) = if ta < tb { (ta, tb) } else { (tb, ta) };
                t0 = if near > t0 { near } else { t0 };
                t1 = if far < t1 { far } else { t1 };
            }
        }
        (t0 < t1).then_some((t0, t1))
    }
}

/// [`Marcher::view_of`] of an empty brick, and of a non-empty brick the source does not hold.
const EMPTY: u32 = u32::MAX;
const MISSING: u32 = u32::MAX - 1;

/// Everything a ray needs, fixed for the frame.
pub(crate) struct Marcher<'a> {
    cls: &'a Classifier,
    /// Per brick, its index in `views`, or [`EMPTY`] or [`MISSING`].
    view_of: Vec<u32>,
    views: Vec<BrickView<'a>>,
    /// The box of everything that may be visible: the non-empty macrocells of the bricks held,
    /// and the whole of the non-empty bricks not held (a ray reaching one is an error).
    content: Option<Bounds>,
    shading: Option<Shading>,
    ert: f32,
    origin: Vec3,
    inv_spacing: Vec3,
    far: Vec3,
    /// The brick grid, for the brick DDA.
    grid: DdaGrid,
    lattice: Lattice,
}

/// A ray in voxel coordinates, with what every brick it crosses needs.
struct Ray {
    o: Vec3,
    d: Vec3,
    inv_d: Vec3,
    /// The world direction (for shading).
    dir: Vec3,
    /// Per axis: the ray moves up (1), down (-1) or not at all (0), and 1.0 where it moves up ...
    step: [i32; 3],
    up: [f32; 3],
    /// ... and the change of `t` per macrocell, and its smallest value: the ray stays within
    /// `n` macrocells (per axis) of where it is for `n` times that.
    macro_t_delta: [f32; 3],
    macro_t_min: f32,
}

impl Ray {
    fn new(o: Vec3, d: Vec3, dir: Vec3) -> Self {
        let inv_d = d.recip();
        let macro_t_delta = [0, 1, 2].map(|a| (MACROCELL as f32 * inv_d[a]).abs());
        let step = [0, 1, 2].map(|a| {
            if d[a] > 0.0 {
                1
            } else if d[a] < 0.0 {
                -1
            } else {
                0
            }
        });
        Ray {
            o,
            d,
            inv_d,
            dir,
            step,
            up: step.map(|s| if s > 0 { 1.0 } else { 0.0 }),
            macro_t_delta,
            macro_t_min: macro_t_delta[0].min(macro_t_delta[1]).min(macro_t_delta[2]),
        }
    }
}

/// The accumulated colour of a ray and where it is on its sample lattice.
#[derive(Clone, Debug)]
struct RayState {
    /// Premultiplied colour and opacity.
    rgba: Rgba,
    /// Index of the next sample: `t = k * dt`.
    k: u32,
    done: bool,
}

impl<'a> Marcher<'a> {
    pub(crate) fn new<S: BrickSource + ?Sized>(
        volume: &'a S,
        vis: &'a Visibility,
        cls: &'a Classifier,
        params: &RenderParams,
    ) -> Self {
        let grid = volume.grid();
        let dims = grid.dims();
        let spacing = Vec3::from(volume.spacing());
        let mut view_of = vec![EMPTY; grid.n_bricks()];
        let mut views = Vec::new();
        let mut content: Option<Bounds> = None;
        let mut include = |b: Bounds| content = Some(content.map_or(b, |c| c.union(b)));
        for (b, slot) in view_of.iter_mut().enumerate() {
            if vis.brick_nonempty[b] {
                *slot = match volume.brick(b) {
                    Some(brick) => {
                        let view = BrickView::new(brick, vis.macro_cells(b, brick, cls));
                        view.occupied.map(&mut include);
                        views.push(view);
                        views.len() as u32 - 1
                    }
                    None => {
                        let (lo, hi) = grid.owned(grid.coords(b));
                        let vec = |v: [usize; 3]| Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32);
                        include(Bounds { lo: vec(lo) - 1.0, hi: vec(hi) + 1.0 });
                        MISSING
                    }
                };
            }
        }
        let far = Vec3::new(dims[0] as f32 - 1.0, dims[1] as f32 - 1.0, dims[2] as f32 - 1.0);
        Self {
            cls,
            view_of,
            views,
            content,
            shading: params.shading,
            ert: params.ert_threshold,
            origin: Vec3::from(volume.origin()),
            inv_spacing: spacing.recip(),
            far,
            grid: DdaGrid::new(Vec3::ZERO, grid.brick_size() as f32, grid.counts(), far),
            lattice: Lattice::new(cls.sample_distance()),
        }
    }

    /// Whether a ray waiting in front of `brick` can go on in this pass.
    pub(crate) fn holds(&self, brick: usize) -> bool {
        self.view_of[brick] != MISSING
    }

    /// Marches one ray (world origin, unit world direction) from where `slot` left it, through
    /// the bricks held, front to back: `Done` with its colour over `bg`, or `Waiting` at the
    /// first non-empty brick on its way that the source does not hold.
    ///
    /// `RESUMABLE = false` (one pass over every brick a ray can reach) treats a brick not held
    /// as a caller's error, so that the one-pass loop carries no state for stopping.
    pub(crate) fn march<const RESUMABLE: bool>(
        &self,
        origin: Vec3,
        dir: Vec3,
        bg: [f32; 3],
        slot: Slot,
        stats: &mut RenderStats,
    ) -> Slot {
        // Voxel space: position (p - origin) / spacing; t stays world distance.
        let o = (origin - self.origin) * self.inv_spacing;
        let d = dir * self.inv_spacing;
        let ray = Ray::new(o, d, dir);
        let Waiting { mut state, mut dda, mut t, t1 } = match slot {
            Slot::Done(_) => return slot,
            Slot::Waiting(w) => w,
            Slot::Fresh => {
                stats.rays += 1;
                let Some((t0, t1)) = intersect_box(o, d, self.far) else {
                    return Slot::Done([bg[0], bg[1], bg[2], 0.0]);
                };
                stats.rays_in_volume += 1;
                // A ray that misses everything visible stays background, and one that leaves it
                // stops there (the brick walk must start at `t0` all the same, so that brick
                // boundaries fall where they always do).
                let Some((_, t1)) = self.content.and_then(|c| c.clip(&ray, t0, t1)) else {
                    return Slot::Done([bg[0], bg[1], bg[2], 0.0]);
                };
                let state = RayState { rgba: [0.0; 4], k: self.lattice.skip_to(0, t0), done: false };
                Waiting { state, dda: Dda::in_grid(&self.grid, o, d, ray.inv_d, t0), t: t0, t1 }
            }
        };
        let (mut culled, mut marched) = (0, 0);
        loop {
            let t_end = dda.exit_t();
            let t_end = if t_end < t1 { t_end } else { t1 };
            let b = dda.index();
            let slot = self.view_of[b];
            if slot == MISSING {
                assert!(
                    RESUMABLE,
                    "brick {b} is non-empty and on a ray but not held: the caller must supply every brick of its \
                     frustum, or render in passes (`RegionRays`)"
                );
                stats.brick_segments += marched;
                stats.culled_segments += culled;
                return Slot::Waiting(Waiting { state, dda, t, t1 });
            }
            if slot != EMPTY {
                marched += 1;
                let view = &self.views[slot as usize];
                with_voxels!(&view.brick.data, |v| self.march_brick(v, view, &ray, t, t_end, &mut state, stats));
                if state.done {
                    stats.rays_terminated += 1;
                    break;
                }
            } else {
                culled += 1;
            }
            if t_end >= t1 || !dda.advance() {
                break;
            }
            t = t_end;
        }
        stats.brick_segments += marched;
        stats.culled_segments += culled;
        let [r, g, b, a] = state.rgba;
        let w = 1.0 - a;
        Slot::Done([r + w * bg[0], g + w * bg[1], b + w * bg[2], a])
    }

    /// Marches `[ta, tb)` of a ray through one non-empty brick (stored samples `data`): a DDA
    /// over its macrocells finds the runs of consecutive non-empty ones, and each run is sampled
    /// as one span.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn march_brick<T: Voxel>(
        &self,
        data: &[T],
        view: &BrickView,
        ray: &Ray,
        ta: f32,
        tb: f32,
        state: &mut RayState,
        stats: &mut RenderStats,
    ) {
        // Only the part of the segment in the box of the non-empty macrocells can be visible.
        let Some((ta, tb)) = view.occupied.and_then(|b| b.clip(ray, ta, tb)) else {
            return;
        };
        let field = Field { data, g: &view.field, ol: ray.o - view.field.slo };
        let mut walk = MacroWalk::new(view, ray, ta);
        // Start of the current run of non-empty macrocells, if the ray is in one.
        let mut run: Option<f32> = None;
        let (mut segments, mut skipped) = (0, 0);
        let mut t = ta;
        loop {
            let (a, t_exit) = walk.exit();
            segments += 1;
            // SAFETY: `MacroWalk` keeps `index` on a cell of the brick's macrocell grid, and
            // `distance` has one entry per cell (checked in `BrickView::new`).
            let distance = unsafe { *view.distance.get_unchecked(walk.index) };
            if distance == 0 {
                run.get_or_insert(t);
            } else {
                skipped += 1;
                if let Some(start) = run.take() {
                    self.sample_span(&field, ray, start, t, state, stats);
                    if state.done {
                        break;
                    }
                }
                if distance >= LEAP_DISTANCE {
                    // Every cell within `distance - 1` of this one is empty, and so is the ray
                    // for that many cells' worth of `t` past this cell's exit: leap there.
                    let t_leap = t_exit + (distance - 1) as f32 * ray.macro_t_min;
                    if t_leap >= tb {
                        break;
                    }
                    if t_leap > t_exit {
                        walk = MacroWalk::new(view, ray, t_leap);
                        t = t_leap;
                        continue;
                    }
                }
            }
            if t_exit >= tb {
                break;
            }
            if !walk.step(a, &ray.macro_t_delta) {
                // Rounding ended the walk before `tb`: the rest belongs to this brick, and is
                // sampled rather than proved empty.
                run.get_or_insert(t_exit);
                break;
            }
            t = t_exit;
        }
        stats.macro_segments += segments;
        stats.macro_skipped += skipped;
        if let (Some(start), false) = (run, state.done) {
            self.sample_span(&field, ray, start, tb, state, stats);
        }
    }

    /// Takes the ray's samples with `ta <= t < tb` from `field` (all of them: the span may hold
    /// visible ones).
    #[inline(never)]
    fn sample_span<T: Voxel>(
        &self,
        field: &Field<T>,
        ray: &Ray,
        ta: f32,
        tb: f32,
        state: &mut RayState,
        stats: &mut RenderStats,
    ) {
        // Skipped spans leave `k` behind; catch up to the first sample of this span.
        let k0 = self.lattice.skip_to(state.k, ta);
        let k_end = self.lattice.skip_to(k0, tb);
        let k = match &self.shading {
            None => self.composite_span(field, ray, k0, k_end, state, |_, s| s),
            Some(sh) => self.composite_span(field, ray, k0, k_end, state, |k, s| {
                let p = field.position(ray, k as f32 * self.lattice.dt);
                let g = field.gradient(p) * self.inv_spacing;
                let [r, g, b] = sh.shade([s[0], s[1], s[2]], s[3], g.into(), ray.dir.into());
                [r, g, b, s[3]]
            }),
        };
        stats.samples += (k - k0) as u64;
        state.k = k;
    }

    /// Composites samples `k0..k_end` front to back, in batches of [`LANES`]; `light` gives the
    /// colour of visible sample `k` from its table entry. Returns the index after the last
    /// sample taken (`k_end`, or the one after the sample that ended the ray).
    #[inline(always)]
    fn composite_span<T: Voxel>(
        &self,
        field: &Field<T>,
        ray: &Ray,
        k0: u32,
        k_end: u32,
        state: &mut RayState,
        light: impl Fn(u32, Rgba) -> Rgba,
    ) -> u32 {
        let shaded = self.shading.is_some();
        let mut acc = state.rgba;
        let mut k = k0;
        while k < k_end {
            let n = ((k_end - k) as usize).min(LANES);
            // Lanes past `n` sample beyond the span (clamped to the brick) and are dropped; so
            // are transparent ones: a transparent sample is all zeros (premultiplied), and
            // compositing it would leave the ray as it is.
            let (entries, visible) = field.entries(ray, self.cls, k, self.lattice.dt);
            let mut lanes = visible & ((1 << n) - 1);
            while lanes != 0 {
                let l = lanes.trailing_zeros() as usize;
                lanes &= lanes - 1;
                let mut s = self.cls.entry(entries[l] as usize);
                if shaded {
                    s = light(k + l as u32, s);
                }
                let w = 1.0 - acc[3];
                for c in 0..4 {
                    acc[c] += w * s[c];
                }
                if acc[3] >= self.ert {
                    state.rgba = acc;
                    state.done = true;
                    return k + l as u32 + 1;
                }
            }
            k += n as u32;
        }
        state.rgba = acc;
        k_end
    }
}

/// A 3D DDA over the macrocells of one brick, started where a ray enters the brick. Unlike
/// the brick DDA, where a cell's span ends only decides what is skipped (and macrocell ranges
/// have a voxel of slack for it), so boundaries advance by a constant step throughout.
struct MacroWalk {
    /// Where the ray leaves the current cell along each axis (infinite where it does not move).
    t_next: [f32; 3],
    /// Steps left along each axis before the ray leaves the brick.
    left: [u32; 3],
    /// Change of `index` per step along each axis (signed by the ray's direction).
    stride: [isize; 3],
    /// Linear index of the current cell (x fastest).
    index: usize,
}

impl MacroWalk {
    #[inline(always)]
    fn new(view: &BrickView, ray: &Ray, t: f32) -> Self {
        let size = MACROCELL as f32;
        let p = ray.o + ray.d * t;
        let mut walk = MacroWalk { t_next: [f32::INFINITY; 3], left: [0; 3], stride: [0; 3], index: 0 };
        for a in 0..3 {
            // The entry cell, clamped to the brick (rounding may put `p` just outside it);
            // written as comparisons so NaN becomes cell 0.
            let x = (p[a] - view.lo[a]) * (1.0 / size);
            let x = if x > 0.0 { x } else { 0.0 };
            let x = if x < view.last_cell[a] { x } else { view.last_cell[a] };
            // SAFETY: x is finite and in [0, counts - 1].
            let c = unsafe { x.to_int_unchecked::<i32>() };
            walk.index += c as usize * view.macro_stride[a];
            // The boundary ahead: the far side of the cell moving up (the last cell may be
            // shorter), the near side moving down.
            let x = view.lo[a] + (c as f32 + ray.up[a]) * size;
            let x = if x < view.hi[a] { x } else { view.hi[a] };
            let t = (x - ray.o[a]) * ray.inv_d[a];
            walk.t_next[a] = if ray.step[a] != 0 { t } else { f32::INFINITY };
            let up = ray.step[a] > 0;
            walk.left[a] = if up { view.last[a] - c } else { c } as u32;
            walk.stride[a] = if up { view.macro_stride[a] as isize } else { -(view.macro_stride[a] as isize) };
        }
        walk
    }

    /// The axis of the nearest boundary (ties to the lowest axis) and where the ray crosses it.
    #[inline(always)]
    fn exit(&self) -> (usize, f32) {
        let [x, y, z] = self.t_next;
        let (yz, m) = if y <= z { (1, y) } else { (2, z) };
        if x <= m {
            (0, x)
        } else {
            (yz, m)
        }
    }

    /// Steps across the boundary of axis `a`; `false` when that leaves the brick.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // indexing by the loop constant keeps the state in registers
    fn step(&mut self, a: usize, t_delta: &[f32; 3]) -> bool {
        // Constant indices only, so the state stays in registers.
        let mut inside = false;
        for i in 0..3 {
            if i == a && self.left[i] > 0 {
                inside = true;
                self.left[i] -= 1;
                self.index = self.index.wrapping_add_signed(self.stride[i]);
                self.t_next[i] += t_delta[i];
            }
        }
        inside
    }
}

/// A brick's stored samples as a trilinear field in stored-voxel coordinates, for one ray.
struct Field<'a, T> {
    data: &'a [T],
    g: &'a FieldGeometry,
    /// The ray origin relative to the first stored voxel.
    ol: Vec3,
}

impl<T: Voxel> Field<'_, T> {
    /// The sample position of `ray` at `t` in stored-voxel coordinates.
    #[inline(always)]
    fn position(&self, ray: &Ray, t: f32) -> Vec3 {
        self.ol + ray.d * t
    }

    /// The table entries of the samples `k .. k + LANES` of `ray` (`t = k * dt`): what
    /// [`Field::sample`] and [`Classifier::index`] give lane by lane, computed in one pass over
    /// the lanes where the CPU has AVX2; and a bit per lane whose entry has non-zero opacity.
    #[inline(always)]
    fn entries(&self, ray: &Ray, cls: &Classifier, k: u32, dt: f32) -> ([u32; LANES], u32) {
        #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
        if self.g.offsets_fit_i32 && k < (i32::MAX as u32) - LANES as u32 {
            return self.entries_avx2(ray, cls, k, dt);
        }
        let mut e = [0u32; LANES];
        let mut visible = 0;
        for (l, e) in e.iter_mut().enumerate() {
            *e = cls.index(self.sample(self.position(ray, (k + l as u32) as f32 * dt))) as u32;
            visible |= u32::from(cls.entry(*e as usize)[3] > 0.0) << l;
        }
        (e, visible)
    }

    /// [`Field::entries`] with AVX2: the same operations in the same order, eight lanes at a
    /// time, so the entries are the same bit for bit.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    fn entries_avx2(&self, ray: &Ray, cls: &Classifier, k: u32, dt: f32) -> ([u32; LANES], u32) {
        use std::arch::x86_64::*;
        // SAFETY: the build enables AVX2 (the `cfg` above); the memory accesses are explained
        // where they are.
        unsafe {
            let g = self.g;
            // `(k + lane) as f32`: the indices are below 2^31 (checked by the caller), where the
            // `i32` conversion rounds the same.
            let kl = _mm256_add_epi32(_mm256_set1_epi32(k as i32), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
            let t = _mm256_mul_ps(_mm256_cvtepi32_ps(kl), _mm256_set1_ps(dt));
            let mut cell = [_mm256_setzero_si256(); 3];
            let mut frac = [_mm256_setzero_ps(); 3];
            for a in 0..3 {
                // As `cell_and_fraction`: `max`/`min` return their second operand unless the first
                // is larger/smaller, as the comparisons there do.
                let x = _mm256_add_ps(_mm256_set1_ps(self.ol[a]), _mm256_mul_ps(_mm256_set1_ps(ray.d[a]), t));
                let x = _mm256_min_ps(_mm256_max_ps(x, _mm256_setzero_ps()), _mm256_set1_ps(g.lim[a]));
                cell[a] = _mm256_min_epi32(_mm256_cvttps_epi32(x), _mm256_set1_epi32(g.max_cell[a] as i32));
                frac[a] = _mm256_sub_ps(x, _mm256_cvtepi32_ps(cell[a]));
            }
            // The block has under 2^31 voxels (checked by the caller): offsets fit `i32`.
            let base = _mm256_add_epi32(
                cell[0],
                _mm256_add_epi32(
                    _mm256_mullo_epi32(cell[1], _mm256_set1_epi32(g.sx as i32)),
                    _mm256_mullo_epi32(cell[2], _mm256_set1_epi32(g.sxy as i32)),
                ),
            );
            let mut at = [0u32; LANES];
            _mm256_storeu_si256(at.as_mut_ptr().cast(), base);
            // Every lane's `at` is the first voxel of a cell of the stored block (clamped above)
            // and the four row offsets are those of the cell's corners: what `Voxel::row_pair`
            // needs.
            let (sx, sxy) = (g.sx, g.sxy);
            let [c000, c100] = T::row_pair(self.data, &at, 0, false);
            let [c010, c110] = T::row_pair(self.data, &at, sx, false);
            let [c001, c101] = T::row_pair(self.data, &at, sxy, false);
            let [c011, c111] = T::row_pair(self.data, &at, sxy + sx, true);
            let lerp = |a, b, f| _mm256_add_ps(a, _mm256_mul_ps(f, _mm256_sub_ps(b, a)));
            let c00 = lerp(c000, c100, frac[0]);
            let c10 = lerp(c010, c110, frac[0]);
            let c01 = lerp(c001, c101, frac[0]);
            let c11 = lerp(c011, c111, frac[0]);
            let c0 = lerp(c00, c10, frac[1]);
            let c1 = lerp(c01, c11, frac[1]);
            let entries = cls.index_lanes(lerp(c0, c1, frac[2]));
            let mut e = [0u32; LANES];
            // `e` holds eight `u32`: one 256-bit store.
            _mm256_storeu_si256(e.as_mut_ptr().cast(), entries);
            (e, cls.visible_lanes(entries))
        }
    }

    /// The first stored voxel of the cell of `p` (clamped to the stored block) and the position
    /// inside it.
    #[inline(always)]
    fn cell(&self, p: Vec3) -> (usize, [f32; 3]) {
        let g = self.g;
        let (ix, fx) = cell_and_fraction(p.x, g.lim.x, g.max_cell[0]);
        let (iy, fy) = cell_and_fraction(p.y, g.lim.y, g.max_cell[1]);
        let (iz, fz) = cell_and_fraction(p.z, g.lim.z, g.max_cell[2]);
        (ix + g.sx * iy + g.sxy * iz, [fx, fy, fz])
    }

    /// Trilinear interpolation in the cell whose first voxel is `b` (from [`Field::cell`]).
    #[inline(always)]
    fn trilinear(&self, b: usize, [fx, fy, fz]: [f32; 3]) -> f32 {
        let (sx, sxy) = (self.g.sx, self.g.sxy);
        debug_assert!(b + sxy + sx + 1 < self.data.len());
        // SAFETY: `b` comes from `cell`, whose clamping keeps every corner of the cell inside
        // the stored block: `ix <= sx - 2`, `iy <= sy - 2`, `iz <= sz - 2` and
        // `data.len() == sx * sy * sz`, so the farthest corner `b + sxy + sx + 1` is in bounds.
        let at = |o: usize| unsafe { self.data.get_unchecked(b + o) }.to_f32();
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

    /// Trilinear sample at `p` (clamped to the stored block).
    #[inline(always)]
    fn sample(&self, p: Vec3) -> f32 {
        let (b, f) = self.cell(p);
        self.trilinear(b, f)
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

/// The stored sample types, with how a batch of lanes loads its cells' corners.
trait Voxel: Scalar {
    /// Per lane `l`, voxels `at[l] + off` and `at[l] + off + 1` of `data`, as floats
    /// (`to_f32`).
    ///
    /// # Safety
    /// Every `at[l]` is the first voxel of a cell of `data` (a stored block of at least 2
    /// voxels per axis) and `off` one of the cell's row offsets: 0, `sx`, `sx * sy`, or
    /// `sx * sy + sx` with `last_row` set.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    unsafe fn row_pair(data: &[Self], at: &[u32; LANES], off: usize, last_row: bool) -> [lanes::__m256; 2];
}

#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
mod lanes {
    pub use std::arch::x86_64::*;

    /// Per lane `l`, the 32 bits at `p + at[l] * SCALE` bytes: eight loads (a gather
    /// instruction is slower on some CPUs, AMD Zen 1 among them).
    ///
    /// # Safety
    /// Every lane's four bytes are inside one allocation.
    #[inline(always)]
    pub unsafe fn words<const SCALE: usize>(p: *const u8, at: &[u32; 8]) -> __m256i {
        let w = |l: usize| p.add(at[l] as usize * SCALE).cast::<i32>().read_unaligned();
        _mm256_setr_epi32(w(0), w(1), w(2), w(3), w(4), w(5), w(6), w(7))
    }

    /// Converts integer lanes to floats.
    #[inline(always)]
    pub fn float(v: __m256i) -> __m256 {
        // SAFETY: the build enables AVX2 (the module's `cfg`).
        unsafe { _mm256_cvtepi32_ps(v) }
    }
}

impl Voxel for u8 {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    unsafe fn row_pair(data: &[u8], at: &[u32; LANES], off: usize, last_row: bool) -> [lanes::__m256; 2] {
        use lanes::*;
        let byte = _mm256_set1_epi32(0xff);
        if last_row {
            // The farthest corner ends the block: read the word ending with the pair.
            let w = words::<1>(data.as_ptr().add(off - 2), at);
            [float(_mm256_and_si256(_mm256_srli_epi32::<16>(w), byte)), float(_mm256_srli_epi32::<24>(w))]
        } else {
            // Another row follows (`sx, sy >= 2`): the word starting with the pair is inside.
            let w = words::<1>(data.as_ptr().add(off), at);
            [float(_mm256_and_si256(w, byte)), float(_mm256_and_si256(_mm256_srli_epi32::<8>(w), byte))]
        }
    }
}

impl Voxel for u16 {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    unsafe fn row_pair(data: &[u16], at: &[u32; LANES], off: usize, _: bool) -> [lanes::__m256; 2] {
        use lanes::*;
        let w = words::<2>(data.as_ptr().add(off).cast(), at);
        [float(_mm256_and_si256(w, _mm256_set1_epi32(0xffff))), float(_mm256_srli_epi32::<16>(w))]
    }
}

impl Voxel for i16 {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    unsafe fn row_pair(data: &[i16], at: &[u32; LANES], off: usize, _: bool) -> [lanes::__m256; 2] {
        use lanes::*;
        let w = words::<2>(data.as_ptr().add(off).cast(), at);
        [float(_mm256_srai_epi32::<16>(_mm256_slli_epi32::<16>(w))), float(_mm256_srai_epi32::<16>(w))]
    }
}

impl Voxel for f32 {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    unsafe fn row_pair(data: &[f32], at: &[u32; LANES], off: usize, _: bool) -> [lanes::__m256; 2] {
        use lanes::*;
        let p = data.as_ptr().add(off).cast::<u8>();
        [_mm256_castsi256_ps(words::<4>(p, at)), _mm256_castsi256_ps(words::<4>(p.add(4), at))]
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

/// The sample lattice of every ray: sample `k` at `t = k * dt`.
#[derive(Clone, Copy, Debug)]
struct Lattice {
    dt: f32,
    inv_dt: f32,
}

impl Lattice {
    fn new(dt: f32) -> Self {
        Lattice { dt, inv_dt: 1.0 / dt }
    }

    /// The first sample index `k' >= k` with `k' * dt >= t`: an estimate, then corrected with
    /// the float expression that places samples, so skipping to `t` equals marching to it.
    #[inline]
    fn skip_to(&self, k: u32, t: f32) -> u32 {
        let dt = self.dt;
        let mut n = ((t * self.inv_dt).ceil().max(0.0) as u32).max(k);
        while n > k && (n - 1) as f32 * dt >= t {
            n -= 1;
        }
        while (n as f32) * dt < t {
            n += 1;
        }
        n
    }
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
                assert_eq!(Lattice::new(dt).skip_to(0, t), k, "t {t} dt {dt}");
            }
        }
    }

    /// A tiny deterministic generator for the test cases.
    struct Lcg(u64);

    impl Lcg {
        /// Uniform in `[lo, hi)`.
        fn next(&mut self, lo: f32, hi: f32) -> f32 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            lo + (hi - lo) * ((self.0 >> 40) as f32 / (1u64 << 24) as f32)
        }
    }

    /// `Field::entries` (eight lanes at once where the CPU has AVX2) against `Field::sample`
    /// and `Classifier::index` sample by sample, bit for bit, for bricks of every voxel type,
    /// rays starting inside and outside the bricks (so clamping happens) and samples in the
    /// farthest cells (where the byte loads read up to the last voxel).
    fn check_entries<T: Voxel>(values: impl Fn(f32) -> T, max: f32) {
        use sortfirst_scene::TransferFunction;
        use sortfirst_volume::{BrickedVolume, Volume};
        let dims = [23, 19, 17];
        let mut rng = Lcg(7);
        let data: Vec<T> = (0..dims.iter().product::<usize>()).map(|_| values(rng.next(0.0, max))).collect();
        let vol = Volume::from_vec(dims, [1.0, 1.2, 0.8], data).unwrap();
        let text = format!(
            r#"{{"RGBPoints":[0,0,0,1, {max},1,1,1],"Points":[0,0,0.5,0, {h},0,0.5,0, {max},0.7,0.5,0]}}"#,
            h = max * 0.4
        );
        let tf = TransferFunction::from_json_str(&text, None, std::path::Path::new("test")).unwrap();
        for brick_size in [8, 16] {
            let bv = BrickedVolume::from_volume(&vol, brick_size).unwrap();
            let cls = Classifier::new(&tf, vol.value_range(), vol.value_scale(), bv.mapping(), 0.37, 1.0);
            for brick in bv.bricks() {
                let cells = MacroCells::new(brick.macro_counts, |_| true);
                let view = BrickView::new(brick, &cells);
                let data = T::slice(&brick.data).unwrap();
                for _ in 0..200 {
                    let o = Vec3::new(rng.next(-30.0, 50.0), rng.next(-30.0, 50.0), rng.next(-30.0, 50.0));
                    let d = Vec3::new(rng.next(-1.0, 1.0), rng.next(-1.0, 1.0), rng.next(-1.0, 1.0));
                    let step = [0, 1, 2].map(|a| if d[a] > 0.0 { 1 } else { -1 });
                    let ray = Ray {
                        o,
                        d,
                        inv_d: d.recip(),
                        dir: d.normalize(),
                        step,
                        up: step.map(|s| if s > 0 { 1.0 } else { 0.0 }),
                        macro_t_delta: [1.0; 3],
                        macro_t_min: 1.0,
                    };
                    let field = Field { data, g: &view.field, ol: o - view.field.slo };
                    let k = rng.next(0.0, 300.0) as u32;
                    let (entries, visible) = field.entries(&ray, &cls, k, 0.37);
                    for (l, &e) in entries.iter().enumerate() {
                        let p = field.position(&ray, (k + l as u32) as f32 * 0.37);
                        let want = cls.index(field.sample(p));
                        assert_eq!(e as usize, want, "lane {l} at {p}");
                        assert_eq!(visible >> l & 1 == 1, cls.entry(want)[3] > 0.0, "lane {l} at {p}");
                    }
                }
                // The farthest cell of the block, reached exactly.
                let far = view.field.lim + view.field.slo;
                let ray = Ray {
                    o: far,
                    d: Vec3::ONE,
                    inv_d: Vec3::ONE,
                    dir: Vec3::ONE.normalize(),
                    step: [1; 3],
                    up: [1.0; 3],
                    macro_t_delta: [1.0; 3],
                    macro_t_min: 1.0,
                };
                let field = Field { data, g: &view.field, ol: far - view.field.slo };
                let (entries, _) = field.entries(&ray, &cls, 0, 0.37);
                assert_eq!(entries[0] as usize, cls.index(field.sample(field.position(&ray, 0.0))));
            }
        }
    }

    #[test]
    fn lane_entries_equal_sample_by_sample_entries() {
        check_entries(|v| v as u8, 255.0);
        check_entries(|v| v as u16, 4095.0);
        check_entries(|v| (v - 1000.0) as i16, 3000.0);
        check_entries(|v| v, 1.0);
    }
}
