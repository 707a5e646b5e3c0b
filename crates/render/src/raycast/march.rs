//! The march of one ray: a DDA over the bricks, front to back; in each non-empty brick the
//! runs of non-empty macrocells ([`MacrocellRuns`]), each sampled as one span on the ray's
//! lattice in batches of [`LANES`] ([`Kernel::entries`]), compositing the visible samples in
//! order with early ray termination after each.
//!
//! Generic over the [`Kernel`], so that a tile's rays, marched inside [`Kernel::call`], are
//! compiled for the kernel's instruction set as a whole.

use super::field::{Field, FieldGeometry};
use super::kernel::{Kernel, KernelFn, Voxel, LANES};
use super::macrocell_walk::{MacrocellGrid, MacrocellRuns};
use super::ray::{Bounds, Lattice, Ray, RayState, Slot, Waiting};
use super::{RenderParams, RenderStats};
use crate::classify::Classifier;
use crate::dda::{intersect_box, Dda, DdaGrid};
use crate::image::Rgba;
use crate::shading::Shading;
use crate::visibility::Visibility;
use glam::Vec3;
use sortfirst_volume::lod::level_voxels;
use sortfirst_volume::{with_voxels, Brick, BrickSource, LodBrick};
use std::collections::HashMap;

/// What marching needs of one non-empty brick, gathered once per frame so that a ray entering
/// it only offsets its origin.
struct BrickView<'a> {
    brick: &'a Brick,
    cells: MacrocellGrid<'a>,
    field: FieldGeometry,
    /// Its level of detail (0 the finest), whose voxels it is sampled in.
    level: u8,
}

/// [`Marcher::view_of`] of an empty brick, and of a non-empty brick the source does not hold.
const EMPTY: u32 = u32::MAX;
const MISSING: u32 = u32::MAX - 1;

/// Everything a ray needs, fixed for the frame.
pub(crate) struct Marcher<'a> {
    cls: &'a Classifier,
    /// Per level of detail `n ≥ 1` in use (index `n - 1`): the classifier for samples `2ⁿ`
    /// lattice steps apart ([`Classifier::coarser`]).
    coarse: Vec<Classifier>,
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
    /// The crop box in voxel coordinates and the clip plane (world point, unit normal).
    crop: Option<Bounds>,
    plane: Option<(Vec3, Vec3)>,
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
        // The view of each coarse brick, shared by the regions it samples.
        let mut coarse_views: HashMap<usize, u32> = HashMap::new();
        let mut content: Option<Bounds> = None;
        let mut include = |b: Bounds| content = Some(content.map_or(b, |c| c.union(b)));
        for (b, slot) in view_of.iter_mut().enumerate() {
            let LodBrick { level, id } = volume.lod(b);
            if vis.brick_nonempty[id] {
                *slot = match volume.brick(id) {
                    Some(_) if level > 0 && coarse_views.contains_key(&id) => coarse_views[&id],
                    Some(brick) => {
                        let cells = MacrocellGrid::new(brick, vis.macro_cells(id, brick, cls));
                        let (scale, offset) = level_voxels(level);
                        if let Some(o) = cells.occupied {
                            include(Bounds { lo: o.lo * scale + offset, hi: o.hi * scale + offset });
                        }
                        views.push(BrickView { brick, cells, field: FieldGeometry::new(brick), level });
                        let v = views.len() as u32 - 1;
                        if level > 0 {
                            coarse_views.insert(id, v);
                        }
                        v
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
        let levels = views.iter().map(|v| v.level).max().unwrap_or(0);
        Self {
            cls,
            coarse: (1..=levels).map(|n| cls.coarser(1 << n)).collect(),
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
            crop: params.clip.crop.map(|[lo, hi]| Bounds { lo: Vec3::from(lo) * far, hi: Vec3::from(hi) * far }),
            plane: params.clip.plane.map(|[p, n]| (Vec3::from(p), Vec3::from(n).normalize())),
        }
    }

    /// The part of `[ta, tb]` of a ray (world `origin`, `dir`; `ray` in voxel space) inside
    /// the crop box and on the kept side of the clip plane, if any.
    #[inline(always)]
    fn clip(&self, ray: &Ray, origin: Vec3, dir: Vec3, ta: f32, tb: f32) -> Option<(f32, f32)> {
        let (mut t0, mut t1) = match &self.crop {
            Some(c) => c.clip(ray, ta, tb)?,
            None => (ta, tb),
        };
        if let Some((p, n)) = self.plane {
            // n · (origin + t dir − p) ≥ 0
            let (along, at0) = (n.dot(dir), n.dot(origin - p));
            if along == 0.0 {
                if at0 < 0.0 {
                    return None;
                }
            } else {
                let t = -at0 / along;
                if along > 0.0 {
                    t0 = if t > t0 { t } else { t0 };
                } else {
                    t1 = if t < t1 { t } else { t1 };
                }
            }
        }
        (t0 < t1).then_some((t0, t1))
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
    #[inline(always)]
    pub(crate) fn march<const RESUMABLE: bool, K: Kernel>(
        &self,
        kernel: K,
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
        let Waiting { mut state, mut dda, mut t, t1, tw } = match slot {
            Slot::Done(_) => return slot,
            Slot::Waiting(w) => w,
            Slot::Fresh => {
                stats.rays += 1;
                let Some((t0, tv1)) = intersect_box(o, d, self.far) else {
                    return Slot::Done([bg[0], bg[1], bg[2], 0.0]);
                };
                stats.rays_in_volume += 1;
                // A ray that misses everything visible stays background, and one that leaves it
                // stops there (the brick walk must start at `t0` all the same, so that brick
                // boundaries fall where they always do).
                let Some((_, t1)) = self.content.and_then(|c| c.clip(&ray, t0, tv1)) else {
                    return Slot::Done([bg[0], bg[1], bg[2], 0.0]);
                };
                // Clipping moves where sampling starts and ends, never the lattice.
                let Some((first, t1)) = self.clip(&ray, origin, dir, t0, t1) else {
                    return Slot::Done([bg[0], bg[1], bg[2], 0.0]);
                };
                // Where the last sample of a coarse level's segment stops standing for the steps
                // after it: the clip's end, not the visible box's (which culling moves).
                let tw =
                    if self.coarse.is_empty() { t1 } else { self.clip(&ray, origin, dir, t0, tv1).map_or(t1, |c| c.1) };
                let state = RayState { rgba: [0.0; 4], k: self.lattice.skip_to(0, first), done: false };
                Waiting { state, dda: Dda::in_grid(&self.grid, o, d, ray.inv_d, t0), t: t0, t1, tw }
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
                return Slot::Waiting(Waiting { state, dda, t, t1, tw });
            }
            if slot != EMPTY {
                marched += 1;
                let view = &self.views[slot as usize];
                if view.level == 0 {
                    with_voxels!(&view.brick.data, |v| self
                        .march_brick(kernel, v, view, &ray, t, t_end, &mut state, stats));
                } else {
                    let exit = dda.exit_t();
                    let coarse = Coarse::new(self, view.level, &ray, t, if exit < tw { exit } else { tw }, &state);
                    with_voxels!(&view.brick.data, |v| self
                        .march_coarse(kernel, v, view, &coarse, t, t_end, &mut state, stats));
                }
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

    /// Marches `[ta, tb)` of a ray through one non-empty brick (stored samples `data`): each
    /// run of consecutive non-empty macrocells is sampled as one span.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn march_brick<T: Voxel, K: Kernel>(
        &self,
        kernel: K,
        data: &[T],
        view: &BrickView,
        ray: &Ray,
        ta: f32,
        tb: f32,
        state: &mut RayState,
        stats: &mut RenderStats,
    ) {
        let field = Field { data, g: &view.field, ol: ray.o - view.field.slo };
        let mut runs = MacrocellRuns::new(&view.cells, ray, ta, tb);
        for (ta, tb) in runs.by_ref() {
            // Out of line, as a function of its own per kernel: the walk stays lean.
            kernel.call(Span { marcher: self, field: &field, ray, ta, tb, state: &mut *state, stats: &mut *stats });
            if state.done {
                break;
            }
        }
        stats.macro_segments += runs.segments;
        stats.macro_skipped += runs.skipped;
    }

    /// [`Marcher::march_brick`] for a region sampled from a coarser level's brick: in its
    /// voxels, every `2ⁿ`-th lattice step ([`Coarse`]).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn march_coarse<T: Voxel, K: Kernel>(
        &self,
        kernel: K,
        data: &[T],
        view: &BrickView,
        coarse: &Coarse,
        ta: f32,
        tb: f32,
        state: &mut RayState,
        stats: &mut RenderStats,
    ) {
        let ray = &coarse.ray;
        // The field seen from the segment's first sample, so that the kernels' `t = j * dt`
        // walks the segment's samples.
        let first = self.lattice.dt * coarse.anchor as f32;
        let field = Field { data, g: &view.field, ol: ray.o - view.field.slo + ray.d * first };
        let span = |ta: f32, tb: f32, state: &mut RayState, stats: &mut RenderStats| {
            kernel.call(CoarseSpan { marcher: self, coarse, field: &field, ta, tb, state, stats });
        };
        // A region reaches up to half a coarse voxel past the coarse brick's owned box (into its
        // ghost layer, or past the level's far face): those slivers are sampled whole, the rest
        // walked by macrocells (whose walk starts inside the box).
        let vec = |v: [usize; 3]| Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32);
        let owned = Bounds { lo: vec(view.brick.owned_lo), hi: vec(view.brick.owned_hi) };
        let Some((ca, cb)) = owned.clip(ray, ta, tb) else {
            span(ta, tb, state, stats);
            return self.end_coarse(coarse, state);
        };
        if ca > ta {
            span(ta, ca, state, stats);
            if state.done {
                return;
            }
        }
        let mut runs = MacrocellRuns::new(&view.cells, ray, ca, cb);
        for (ra, rb) in runs.by_ref() {
            span(ra, rb, state, stats);
            if state.done {
                break;
            }
        }
        stats.macro_segments += runs.segments;
        stats.macro_skipped += runs.skipped;
        if cb < tb && !state.done {
            span(cb, tb, state, stats);
        }
        self.end_coarse(coarse, state);
    }

    /// After a coarse segment, the ray's next sample is the segment's end.
    #[inline(always)]
    fn end_coarse(&self, coarse: &Coarse, state: &mut RayState) {
        if !state.done {
            state.k = state.k.max(coarse.k_end);
        }
    }

    /// Takes the coarse samples of the segment (see [`Coarse`]) with `ta <= t < tb`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn sample_coarse_span<T: Voxel, K: Kernel>(
        &self,
        kernel: K,
        coarse: &Coarse,
        field: &Field<T>,
        ta: f32,
        tb: f32,
        state: &mut RayState,
        stats: &mut RenderStats,
    ) {
        let (s, anchor) = (coarse.stride, coarse.anchor);
        let k0 = self.lattice.skip_to(state.k, ta).max(anchor);
        let kb = self.lattice.skip_to(k0, tb).min(coarse.k_end);
        if k0 >= kb {
            state.k = state.k.max(kb);
            return;
        }
        // The segment's samples `anchor + j·s` in `[k0, kb)`.
        let (j0, j_end) = ((k0 - anchor).div_ceil(s), (kb - anchor).div_ceil(s));
        let cls = &self.coarse[coarse.level as usize - 1];
        let dt = self.lattice.dt * s as f32;
        let ray = &coarse.ray;
        let mut acc = state.rgba;
        let mut j = j0;
        while j < j_end {
            let n = ((j_end - j) as usize).min(LANES);
            let (entries, visible) = kernel.entries(field, ray, cls, j, dt);
            let mut lanes = visible & ((1 << n) - 1);
            while lanes != 0 {
                let l = lanes.trailing_zeros() as usize;
                lanes &= lanes - 1;
                let k = anchor + (j + l as u32) * s;
                // The last sample of the segment stands for the steps left to its end.
                let weight = s.min(coarse.k_end - k);
                let e = entries[l] as usize;
                let mut c = if weight == s { cls.entry(e) } else { self.cls.entry_weighted(e, weight) };
                if let Some(sh) = &self.shading {
                    let p = field.position(ray, (j + l as u32) as f32 * dt);
                    let g = field.gradient(p) * self.inv_spacing * coarse.inv_scale;
                    let [r, g, b] = sh.shade([c[0], c[1], c[2]], c[3], g.into(), ray.dir.into());
                    c = [r, g, b, c[3]];
                }
                let w = 1.0 - acc[3];
                for ch in 0..4 {
                    acc[ch] += w * c[ch];
                }
                if acc[3] >= self.ert {
                    stats.samples += (j + l as u32 + 1 - j0) as u64;
                    state.rgba = acc;
                    state.done = true;
                    state.k = k + 1;
                    return;
                }
            }
            j += n as u32;
        }
        stats.samples += (j_end - j0) as u64;
        state.rgba = acc;
        state.k = kb;
    }

    /// Takes the ray's samples with `ta <= t < tb` from `field` (all of them: the span may hold
    /// visible ones).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn sample_span<T: Voxel, K: Kernel>(
        &self,
        kernel: K,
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
            None => self.composite_span(kernel, field, ray, k0, k_end, state, |_, s| s),
            Some(sh) => self.composite_span(kernel, field, ray, k0, k_end, state, |k, s| {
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
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn composite_span<T: Voxel, K: Kernel>(
        &self,
        kernel: K,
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
            let (entries, visible) = kernel.entries(field, ray, self.cls, k, self.lattice.dt);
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

/// [`Marcher::sample_span`] as a computation of its own, run inside [`Kernel::call`].
struct Span<'a, T> {
    marcher: &'a Marcher<'a>,
    field: &'a Field<'a, T>,
    ray: &'a Ray,
    ta: f32,
    tb: f32,
    state: &'a mut RayState,
    stats: &'a mut RenderStats,
}

impl<T: Voxel> KernelFn for Span<'_, T> {
    type Output = ();

    #[inline(always)]
    fn run<K: Kernel>(self, kernel: K) {
        self.marcher.sample_span(kernel, self.field, self.ray, self.ta, self.tb, self.state, self.stats);
    }
}

/// A ray's segment through a region sampled from level `level ≥ 1`: the ray in that level's
/// voxels, and its samples, every `stride = 2ⁿ`-th step of the lattice from the segment's first
/// (`anchor`), each standing for the `stride` steps from it, the last for those left before
/// `k_end` (the segment's end, or the clip's), its opacity corrected for them. The samples
/// depend only on the ray and the levels, never on what culling skips.
struct Coarse {
    level: u8,
    ray: Ray,
    stride: u32,
    inv_scale: f32,
    anchor: u32,
    k_end: u32,
}

impl Coarse {
    #[inline(always)]
    fn new(marcher: &Marcher, level: u8, fine: &Ray, t: f32, t_end: f32, state: &RayState) -> Self {
        let (scale, offset) = level_voxels(level);
        let inv_scale = 1.0 / scale;
        let anchor = marcher.lattice.skip_to(state.k, t);
        Coarse {
            level,
            ray: Ray::new((fine.o - offset) * inv_scale, fine.d * inv_scale, fine.dir),
            stride: 1 << level,
            inv_scale,
            anchor,
            k_end: marcher.lattice.skip_to(anchor, t_end),
        }
    }
}

/// [`Marcher::sample_coarse_span`] as a computation of its own, run inside [`Kernel::call`].
struct CoarseSpan<'a, T> {
    marcher: &'a Marcher<'a>,
    coarse: &'a Coarse,
    field: &'a Field<'a, T>,
    ta: f32,
    tb: f32,
    state: &'a mut RayState,
    stats: &'a mut RenderStats,
}

impl<T: Voxel> KernelFn for CoarseSpan<'_, T> {
    type Output = ();

    #[inline(always)]
    fn run<K: Kernel>(self, kernel: K) {
        self.marcher.sample_coarse_span(kernel, self.coarse, self.field, self.ta, self.tb, self.state, self.stats);
    }
}
