//! What the load balancer needs of the ray caster ([`crate::cost`]): the work one ray does,
//! counted by marching it, and the time the ray caster takes per cost cell (to check estimates
//! against).
//!
//! The estimate marches a cost cell's ray through the same bricks, macrocell runs and early
//! ray termination as the frame, but with a classifier whose samples lie `stride` lattice
//! steps apart (opacity corrected: [`Classifier::coarser`]); so it sees the empty macrocells
//! inside non-empty bricks and where an opaque surface stops the ray, at about `1 / stride` of
//! a ray's cost. Where the ray reaches a non-empty brick the unit does not hold, the rest of
//! it counts as the paper's cost does: every sample inside non-empty bricks.

use super::kernel::{dispatch, Kernel, KernelFn, Simd};
use super::march::Marcher;
use super::ray::Slot;
use super::{RenderParams, RenderStats};
use crate::cost::{nonempty_run, CellWork, CostView};
use crate::image::Rect;
use crate::visibility::Visibility;
use rayon::prelude::*;
use sortfirst_scene::camera::CameraFrame;
use sortfirst_scene::Ray;
use sortfirst_volume::BrickSource;
use std::time::Instant;

/// The estimated work of each cost cell of `cells` (cost-grid coordinates, `factor` pixels per
/// cell), row by row. The grid is taken in blocks of `spacing` × `spacing` cells (aligned to
/// the grid, so any unit gives a block the same value): one ray through each block's centre,
/// marched at `stride` lattice steps per sample, stands for every pixel of its cells. Rows of
/// blocks run in parallel.
pub(crate) fn cell_work<S: BrickSource + ?Sized>(
    view: &CostView<S>,
    cells: Rect,
    stride: u32,
    spacing: usize,
) -> Vec<CellWork> {
    let &CostView { source, vis, cls, params, frame, factor } = view;
    if cells.area() == 0 {
        return Vec::new();
    }
    let coarse = cls.coarser(stride);
    // Shading changes no sample's opacity, so no count: the estimate marches unshaded.
    let params = RenderParams { shading: None, ..*params };
    let marcher = Marcher::new(source, vis, &coarse, &params);
    let simd = Simd::selected();
    let s = spacing.max(1);
    let (bx0, bx1) = (cells.x0 / s, (cells.x0 + cells.width - 1) / s + 1);
    let (by0, by1) = (cells.y0 / s, (cells.y0 + cells.height - 1) / s + 1);
    let fine_dt = cls.sample_distance();
    let blocks: Vec<Vec<CellWork>> = (by0..by1)
        .into_par_iter()
        .map(|by| {
            let row = BlockRow { marcher: &marcher, vis, frame, block: factor * s, by, bx: bx0..bx1, stride, fine_dt };
            dispatch(simd, row)
        })
        .collect();
    let mut out = Vec::with_capacity(cells.area());
    for cy in cells.y0..cells.y0 + cells.height {
        for cx in cells.x0..cells.x0 + cells.width {
            let pixels = cell_pixels(frame, factor, cx, cy).area() as f32;
            out.push(CellWork { pixels, ..blocks[cy / s - by0][cx / s - bx0] });
        }
    }
    out
}

/// The pixels of cost cell `(cx, cy)` (cells of `factor` × `factor` pixels), clipped to the
/// screen.
pub(crate) fn cell_pixels(frame: &CameraFrame, factor: usize, cx: usize, cy: usize) -> Rect {
    let (x0, y0) = (cx * factor, cy * factor);
    Rect::new(x0, y0, factor.min(frame.width - x0), factor.min(frame.height - y0))
}

/// The ray through the centre of the pixels `px`: the one ray that stands for them.
pub(crate) fn centre_ray(frame: &CameraFrame, px: Rect) -> Ray {
    frame.ray_through(px.x0 as f32 + 0.5 * px.width as f32, px.y0 as f32 + 0.5 * px.height as f32)
}

/// One row of blocks of `block` × `block` pixels, each estimated from its centre ray inside
/// [`Kernel::call`] (work per ray, `pixels` left 0).
struct BlockRow<'a> {
    marcher: &'a Marcher<'a>,
    vis: &'a Visibility,
    frame: &'a CameraFrame,
    block: usize,
    by: usize,
    bx: std::ops::Range<usize>,
    stride: u32,
    fine_dt: f32,
}

impl KernelFn for BlockRow<'_> {
    type Output = Vec<CellWork>;

    #[inline(always)]
    fn run<K: Kernel>(self, kernel: K) -> Vec<CellWork> {
        self.bx
            .clone()
            .map(|bx| {
                let ray = centre_ray(self.frame, cell_pixels(self.frame, self.block, bx, self.by));
                let mut stats = RenderStats::default();
                let slot =
                    self.marcher.march::<true, K>(kernel, ray.origin, ray.dir, [0.0; 3], Slot::Fresh, &mut stats);
                // Each coarse sample stands for `stride` of the ray's; where the coarse ray
                // stops, the ray itself stops on average (stride − 1) / 2 samples earlier.
                let stopped = if stats.rays_terminated > 0 { 0.5 * (self.stride - 1) as f32 } else { 0.0 };
                let mut work = CellWork {
                    pixels: 0.0,
                    samples: (stats.samples * self.stride as u64) as f32 - stopped,
                    brick_segments: stats.brick_segments as f32,
                    macro_segments: stats.macro_segments as f32,
                    // A ray that reached the box of visible content walked bricks.
                    rays: f32::from(
                        stats.brick_segments + stats.culled_segments > 0 || matches!(slot, Slot::Waiting(_)),
                    ),
                };
                if let Slot::Waiting(w) = slot {
                    // A brick this unit does not hold: the rest as the paper counts it.
                    let (mut dda, t, t1) = (w.dda, w.t, w.t1);
                    let (length, bricks) = nonempty_run(&mut dda, t, t1, &self.vis.brick_nonempty);
                    work.samples += length / self.fine_dt;
                    work.brick_segments += bricks as f32;
                }
                work
            })
            .collect()
    }
}

/// Runs per cell of [`cell_times`], the fastest kept.
const TIMING_RUNS: usize = 3;

/// Seconds the ray caster takes for the pixels of each cost cell of `cells`, row by row, one
/// cell at a time on this thread (the fastest of [`TIMING_RUNS`]): what [`cell_work`] is
/// checked against.
pub(crate) fn cell_times<S: BrickSource + ?Sized>(view: &CostView<S>, cells: Rect) -> Vec<f64> {
    let &CostView { source, vis, cls, params, frame, factor } = view;
    let marcher = Marcher::new(source, vis, cls, params);
    dispatch(Simd::selected(), TimeCells { marcher: &marcher, params, frame, factor, cells })
}

struct TimeCells<'a> {
    marcher: &'a Marcher<'a>,
    params: &'a RenderParams,
    frame: &'a CameraFrame,
    factor: usize,
    cells: Rect,
}

impl KernelFn for TimeCells<'_> {
    type Output = Vec<f64>;

    #[inline(always)]
    fn run<K: Kernel>(self, kernel: K) -> Vec<f64> {
        let cells = self.cells;
        let mut out = Vec::with_capacity(cells.area());
        let mut stats = RenderStats::default();
        let mut sink = 0.0f32;
        for cy in cells.y0..cells.y0 + cells.height {
            for cx in cells.x0..cells.x0 + cells.width {
                let px = cell_pixels(self.frame, self.factor, cx, cy);
                // The fastest of a few runs: an interrupt inside one run is not the cell's cost.
                let mut best = f64::INFINITY;
                for _ in 0..TIMING_RUNS {
                    let t = Instant::now();
                    for y in px.y0..px.y0 + px.height {
                        for x in px.x0..px.x0 + px.width {
                            let ray = self.frame.ray(x, y);
                            let bg = self.params.background;
                            let slot = self.marcher.march::<false, K>(
                                kernel,
                                ray.origin,
                                ray.dir,
                                bg,
                                Slot::Fresh,
                                &mut stats,
                            );
                            if let Slot::Done(c) = slot {
                                sink += c[3];
                            }
                        }
                    }
                    best = best.min(t.elapsed().as_secs_f64());
                }
                out.push(best);
            }
        }
        std::hint::black_box(sink);
        out
    }
}
