//! Per-pixel rendering cost for load balancing (paper §4.3), on a reduced grid where one cost
//! cell stands for `factor × factor` pixels (its ray passes through the block's centre). Two
//! estimates:
//!
//! - [`cell_costs`], the paper's: the world length of the cell's ray inside the non-empty
//!   bricks for the current transfer function;
//! - [`CostView::predicted`], what the ray caster will spend on the cell: its ray marched at
//!   a coarse sample spacing through the bricks the unit holds (so empty macrocells inside
//!   non-empty bricks and early ray termination count as they will), as [`CellWork`], weighed
//!   by [`CostWeights`] fitted to measured render times.

use crate::classify::Classifier;
use crate::dda::{intersect_box, Dda};
use crate::image::Rect;
use crate::raycast::{estimate, RenderParams};
use crate::visibility::Visibility;
use glam::Vec3;
use sortfirst_scene::camera::CameraFrame;
use sortfirst_scene::Ray;
use sortfirst_volume::BrickSource;

/// How coarsely the predicted cost is estimated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Estimate {
    /// Lattice steps between the samples of the estimate's march (each counts as `stride`
    /// samples; opacity corrected).
    pub stride: u32,
    /// Cost cells per estimate ray along each axis: one ray through the centre of each block
    /// of `spacing` × `spacing` cells stands for all of them.
    pub spacing: usize,
}

impl Estimate {
    /// A quarter of the samples, one ray per 2 × 2 cells (8 × 8 pixels at the default factor):
    /// the balancing stage costs a few per cent of the frame, and per cell the estimate still
    /// follows the measured time closely (docs/bench-balance.md).
    pub const DEFAULT: Estimate = Estimate { stride: 4, spacing: 2 };
}

/// Cost cells per axis for a `width` × `height` screen at `factor` pixels per cell.
pub fn grid_dims(width: usize, height: usize, factor: usize) -> (usize, usize) {
    (width.div_ceil(factor), height.div_ceil(factor))
}

/// What the ray caster does for one cost cell, estimated from its centre ray and counted per
/// ray (multiply by `pixels` for the cell).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CellWork {
    /// Pixels of the cell (fewer than `factor²` at the screen's right and bottom edges).
    pub pixels: f32,
    /// Samples taken, up to early ray termination.
    pub samples: f32,
    /// Segments through non-empty bricks, and through macrocells inside them.
    pub brick_segments: f32,
    pub macro_segments: f32,
    /// 1 if the ray reaches the box of visible content (and so walks bricks).
    pub rays: f32,
}

/// The time of each part of a ray's work in samples' time: the predicted cost of a cell is
/// `pixels · (samples + brick_segment · brick_segments + macro_segment · macro_segments +
/// ray · rays)`. Only ratios matter to a partition, so samples weigh 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostWeights {
    pub brick_segment: f32,
    pub macro_segment: f32,
    pub ray: f32,
}

impl CostWeights {
    /// Fitted by least squares to the unit render times of `sortfirst --threads 1 bench
    /// balance` (its report gives the fit and its residuals), on an AMD EPYC with AVX2, and
    /// rounded.
    pub const FITTED: CostWeights = CostWeights { brick_segment: 2.7, macro_segment: 4.4, ray: 6.6 };

    /// The predicted cost of `work`.
    pub fn cost(&self, w: &CellWork) -> f32 {
        w.pixels
            * (w.samples
                + self.brick_segment * w.brick_segments
                + self.macro_segment * w.macro_segments
                + self.ray * w.rays)
    }
}

/// The paper's costs of the cost cells `cells` (a rectangle in cost-grid coordinates), row by
/// row.
pub fn cell_costs<S: BrickSource + ?Sized>(
    source: &S,
    vis: &Visibility,
    frame: &CameraFrame,
    factor: usize,
    cells: Rect,
) -> Vec<f32> {
    let mut out = Vec::with_capacity(cells.area());
    for cy in cells.y0..cells.y0 + cells.height {
        for cx in cells.x0..cells.x0 + cells.width {
            let ray = estimate::centre_ray(frame, estimate::cell_pixels(frame, factor, cx, cy));
            out.push(ray_cost(source, vis, ray));
        }
    }
    out
}

/// What the predicted cost of a frame looks at: the bricks a unit holds (`source`), their
/// visibility, the frame's classifier and render settings, the frame, and the cost grid's
/// pixels per cell (`factor`).
pub struct CostView<'a, S: ?Sized> {
    pub source: &'a S,
    pub vis: &'a Visibility,
    pub cls: &'a Classifier,
    pub params: &'a RenderParams,
    pub frame: &'a CameraFrame,
    pub factor: usize,
}

impl<S: BrickSource + ?Sized> CostView<'_, S> {
    /// The estimated work of the cost cells `cells`, row by row (the rest of a ray that
    /// reaches a non-empty brick not held counts all its samples).
    pub fn work(&self, cells: Rect, how: Estimate) -> Vec<CellWork> {
        estimate::cell_work(self, cells, how.stride, how.spacing)
    }

    /// The predicted costs of the cost cells `cells`, row by row: [`CostView::work`] as
    /// [`Estimate::DEFAULT`], weighed by [`CostWeights::FITTED`].
    pub fn predicted(&self, cells: Rect) -> Vec<f32> {
        let w = CostWeights::FITTED;
        self.work(cells, Estimate::DEFAULT).iter().map(|c| w.cost(c)).collect()
    }

    /// Seconds the ray caster takes for each cost cell of `cells`, row by row, cell by cell on
    /// the calling thread, the fastest of three runs (every brick a ray reaches must be in
    /// `source`): the measurement the estimates are checked against.
    pub fn times(&self, cells: Rect) -> Vec<f64> {
        estimate::cell_times(self, cells)
    }
}

/// World length of `ray` inside non-empty bricks.
pub fn ray_cost<S: BrickSource + ?Sized>(source: &S, vis: &Visibility, ray: Ray) -> f32 {
    let grid = source.grid();
    let dims = grid.dims();
    let inv_spacing = Vec3::from(source.spacing()).recip();
    let o = (ray.origin - Vec3::from(source.origin())) * inv_spacing;
    let d = ray.dir * inv_spacing;
    let far = Vec3::new(dims[0] as f32 - 1.0, dims[1] as f32 - 1.0, dims[2] as f32 - 1.0);
    let Some((t0, t1)) = intersect_box(o, d, far) else {
        return 0.0;
    };
    let mut dda = Dda::new(o, d, d.recip(), t0, Vec3::ZERO, grid.brick_size() as f32, grid.counts(), far);
    nonempty_run(&mut dda, t0, t1, &vis.brick_nonempty).0
}

/// Walks `dda` from `t` to `t1`: the length inside bricks marked in `nonempty`, and how many
/// such bricks it crosses.
pub(crate) fn nonempty_run(dda: &mut Dda, mut t: f32, t1: f32, nonempty: &[bool]) -> (f32, u32) {
    let (mut length, mut bricks) = (0.0, 0);
    loop {
        let t_end = dda.exit_t().min(t1);
        if nonempty[dda.index()] {
            length += (t_end - t).max(0.0);
            bricks += 1;
        }
        if t_end >= t1 || !dda.advance() {
            return (length, bricks);
        }
        t = t_end;
    }
}
