//! Hybrid partitioning (paper §5.2.1): sort-first in the light's image plane, sort-last for
//! the eye.
//!
//! **Balancing.** The light buffer is split among the units by the cost-based two-level mesh
//! of `sortfirst_balance` ([`mesh_shape`], [`cost_partition_full`]) on a grid of light-space
//! cells. A cell's cost is the length of its light ray through non-empty bricks (what
//! `sortfirst_render::cost` computes, here for the light's frame): with parallel slices a unit's
//! eye and light samples both grow with the volume of non-empty bricks inside its light
//! sub-frustum, which these lengths integrate. The paper found this ignores the per-piece
//! overhead of slicing brick by brick (§6.5, Fig. 12), so [`HybridParams::piece_weight`] adds
//! `piece_weight × Σ 1 / footprint(b)` over the non-empty bricks `b` the cell's ray crosses
//! (`footprint(b)`: the number of cells whose rays cross `b`): every brick adds `piece_weight`
//! in all, spread over its light-space footprint, so a region's cost counts the pieces it
//! renders. `piece_weight` is in the units of ray length (world units): one piece costs as much
//! as that much ray. Every unit computes the same costs and partition from the same inputs, so
//! no balancing messages are needed.
//!
//! **Pieces.** A unit takes the non-empty bricks its light sub-frustum touches; a brick shared
//! with a neighbour is clipped by the sub-frustum's side planes into the convex piece inside
//! it. On the CPU this clipping is the ownership of samples: a sample belongs to the unit whose
//! light region holds its projection (one texel, one unit), and each eye ray is first clipped
//! to the unit's sub-frustum (with a texel of margin) so a unit only visits its own part of the
//! eye image. The light buffer is computed on the region widened by one texel (the bilinear
//! footprint of the region's samples), identically to the one-unit renderer, so a unit's
//! samples are lit exactly as there.
//!
//! The units' eye-space images are then composited by [`crate::composite`].

use crate::composite::{direct_send, Fragment};
use crate::light::PixelBounds;
use crate::single::{RayRows, ShadowParams, ShadowStats, Slicer};
use crate::slicing::SliceGeometry;
use crate::{Light, ShadowError};
use glam::Vec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sortfirst_balance::{cost_partition_full, mesh_shape, CostGrid, GridDims, Partition, DEFAULT_COST_FACTOR};
use sortfirst_comm::{Communicator, RoundTraffic, Stage, UnitStage};
use sortfirst_composite::Rect;
use sortfirst_render::cost::cell_costs;
use sortfirst_render::dda::{intersect_box, Dda};
use sortfirst_render::frustum::{brick_footprint, frustum_bricks};
use sortfirst_render::{Classifier, Image, Visibility};
use sortfirst_scene::camera::CameraFrame;
use sortfirst_volume::BrickSource;
use std::time::Instant;

/// How the light plane is balanced among the units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HybridParams {
    /// Light texels per cost cell along each axis.
    pub cost_factor: usize,
    /// Cost of one brick piece, in world units of ray length (0: the paper's cost, ray length
    /// only). See the module docs.
    pub piece_weight: f32,
}

impl Default for HybridParams {
    fn default() -> Self {
        Self { cost_factor: DEFAULT_COST_FACTOR, piece_weight: 0.0 }
    }
}

/// The light-space cost grid of the frame `geom` (see the module docs).
pub fn light_costs<S: BrickSource + ?Sized>(
    source: &S,
    vis: &Visibility,
    geom: &SliceGeometry,
    hybrid: &HybridParams,
) -> Result<CostGrid, ShadowError> {
    if !(hybrid.piece_weight >= 0.0 && hybrid.piece_weight.is_finite()) {
        return Err(ShadowError::BadParams {
            field: "piece_weight",
            message: format!("{} is not a finite non-negative cost", hybrid.piece_weight),
        });
    }
    let lf = &geom.light_frame;
    let dims = GridDims::new(lf.width, lf.height, hybrid.cost_factor)?;
    let mut cells = cell_costs(source, vis, lf, dims.factor(), Rect::full(dims.gw(), dims.gh()));
    if hybrid.piece_weight > 0.0 {
        let crossed: Vec<Vec<usize>> = (0..dims.n_cells())
            .into_par_iter()
            .map(|i| {
                let px = dims.cell_pixels(i % dims.gw(), i / dims.gw());
                let ray = lf.ray_through(px.x0 as f32 + 0.5 * px.width as f32, px.y0 as f32 + 0.5 * px.height as f32);
                crossed_bricks(source, vis, ray.origin, ray.dir)
            })
            .collect();
        let mut footprint = vec![0u32; source.grid().n_bricks()];
        for &b in crossed.iter().flatten() {
            footprint[b] += 1;
        }
        for (cost, bricks) in cells.iter_mut().zip(&crossed) {
            *cost += hybrid.piece_weight * bricks.iter().map(|&b| 1.0 / footprint[b] as f32).sum::<f32>();
        }
    }
    Ok(CostGrid::new(dims, cells)?)
}

/// The non-empty bricks the ray `o + t d` (world space) crosses, front to back.
fn crossed_bricks<S: BrickSource + ?Sized>(source: &S, vis: &Visibility, o: Vec3, d: Vec3) -> Vec<usize> {
    let grid = source.grid();
    let dims = grid.dims();
    let inv_spacing = Vec3::from(source.spacing()).recip();
    let (o, d) = ((o - Vec3::from(source.origin())) * inv_spacing, d * inv_spacing);
    let far = Vec3::new(dims[0] as f32, dims[1] as f32, dims[2] as f32) - 1.0;
    let Some((t0, t1)) = intersect_box(o, d, far) else {
        return Vec::new();
    };
    let mut dda = Dda::new(o, d, d.recip(), t0, Vec3::ZERO, grid.brick_size() as f32, grid.counts(), far);
    let mut out = Vec::new();
    loop {
        if vis.brick_nonempty[dda.index()] {
            out.push(dda.index());
        }
        if dda.exit_t() >= t1 || !dda.advance() {
            return out;
        }
    }
}

/// The partition of the light buffer among `n_units` (the two-level mesh on the cost grid).
pub fn light_partition<S: BrickSource + ?Sized>(
    source: &S,
    vis: &Visibility,
    geom: &SliceGeometry,
    n_units: usize,
    hybrid: &HybridParams,
) -> Result<Partition, ShadowError> {
    if n_units == 0 {
        return Err(ShadowError::BadParams { field: "units", message: "at least one unit is needed".into() });
    }
    let grid = light_costs(source, vis, geom, hybrid)?;
    let lf = &geom.light_frame;
    Ok(cost_partition_full(&grid, &mesh_shape(n_units, lf.width, lf.height)))
}

/// One unit's frame.
#[derive(Clone, Debug)]
pub struct UnitFrame {
    /// The final image, at rank 0 only.
    pub image: Option<Image>,
    pub partition: Partition,
    pub stats: UnitStats,
}

/// One unit's work and traffic in one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UnitStats {
    pub rank: usize,
    /// The unit's region of the light buffer.
    pub light_region: Rect,
    /// Brick pieces rendered: the non-empty bricks the light sub-frustum meets (whole or
    /// clipped).
    pub pieces: usize,
    /// Non-empty bricks the unit reads, with the one-texel apron of its light buffer region.
    pub bricks_read: usize,
    pub slicing: ShadowStats,
    /// Costs and partition.
    pub balance_ms: f64,
    /// The slice loop (eye and light passes).
    pub render_ms: f64,
    /// Direct-send compositing and the final gather: wall time, of it the time inside
    /// communication calls, and the payload bytes this unit sent and received.
    pub composite_ms: f64,
    pub composite_comm_ms: f64,
    pub composite_bytes_sent: u64,
    pub composite_bytes_received: u64,
    pub composite_messages_sent: u64,
    pub composite_messages_received: u64,
}

impl UnitStats {
    /// The traffic of the unit's direct send and gather, as one round of messages.
    fn composite_round(&self) -> RoundTraffic {
        RoundTraffic {
            messages_sent: self.composite_messages_sent,
            bytes_sent: self.composite_bytes_sent,
            messages_received: self.composite_messages_received,
            bytes_received: self.composite_bytes_received,
        }
    }
}

/// The stages of a shadowed frame on `units` (every unit's record, in rank order): balancing
/// and slicing, then compositing (each unit's arithmetic and its messages: the direct send of
/// its fragments and the gather of the image, as one round).
pub fn frame_stages(units: &[UnitStats]) -> Vec<Stage> {
    let composite = units
        .iter()
        .map(|u| UnitStage {
            compute_ms: (u.composite_ms - u.composite_comm_ms).max(0.0),
            rounds: vec![u.composite_round()],
        })
        .collect();
    vec![
        Stage::compute("render", units.iter().map(|u| u.balance_ms + u.render_ms)),
        Stage { name: "composite".into(), units: composite, collectives: Vec::new() },
    ]
}

/// Bytes a frame of `width` × `height` pixels takes at most in a process running `units_here`
/// units, beyond their bricks: each unit's eye-space fragments may cover the whole screen, and
/// compositing holds a second layer of them; each unit has a light buffer of
/// `light_resolution`² texels. Checked against the memory limit before the units start.
pub fn frame_bytes(width: usize, height: usize, units_here: usize, light_resolution: usize) -> u64 {
    let px = width as u64 * height as u64;
    let fragment = std::mem::size_of::<crate::composite::Fragment>() as u64;
    let light = (light_resolution as u64).pow(2) * 4;
    units_here as u64 * (2 * px * fragment + light) + px * 4
}

/// Renders one unit's share of a shadowed frame on the light partition among `comm.size()`
/// units and composites the units' images; the final image arrives at rank 0. Every unit
/// calls it with the same arguments (except `source`, which must hold the unit's bricks:
/// [`ShadowError::MissingBrick`] otherwise).
#[allow(clippy::too_many_arguments)]
pub fn render_shadowed_unit<S: BrickSource + ?Sized>(
    comm: &dyn Communicator,
    source: &S,
    vis: &Visibility,
    cls: &Classifier,
    frame: &CameraFrame,
    light: &Light,
    params: &ShadowParams,
    hybrid: &HybridParams,
) -> Result<UnitFrame, ShadowError> {
    let start = Instant::now();
    let geom = SliceGeometry::new(source, cls, frame, light, params)?;
    let partition = light_partition(source, vis, &geom, comm.size(), hybrid)?;
    let balance_ms = ms_since(start);
    let lf = &geom.light_frame;
    let region = partition.region(comm.rank());
    let mut stats = UnitStats { rank: comm.rank(), light_region: region, balance_ms, ..UnitStats::default() };

    let start = Instant::now();
    let fragments = if region.is_empty() {
        vec![Fragment::EMPTY; frame.width * frame.height]
    } else {
        let pieces = frustum_bricks(source, vis, lf, region);
        stats.pieces = pieces.len();
        let apron = widen(region, lf.width, lf.height);
        let slicer = Slicer::new(source, vis, cls, &geom, light, params.shadows, apron)?;
        stats.bricks_read = slicer.bricks;
        // Every sample the unit takes lies in one of its pieces: eye rays outside their screen
        // footprints take none, so the unit does not set them up.
        let pixels = pieces.iter().fold(Rect::default(), |r, &b| r.bounding(&brick_footprint(source, frame, b)));
        let eye = RayRows::eye(&geom, frame, cls.sample_distance(), Some(&margin_bounds(region, lf)), pixels);
        let (fragments, slicing) = slicer.run(&eye, Some(region));
        stats.slicing = slicing;
        fragments
    };
    stats.render_ms = ms_since(start);

    let start = Instant::now();
    comm.take_stats();
    let image = direct_send(comm, &partition.shape(), frame.width, frame.height, &fragments, geom.back_to_front)?;
    let traffic = comm.take_stats();
    stats.composite_ms = ms_since(start);
    stats.composite_comm_ms = traffic.comm_time_s * 1e3;
    stats.composite_bytes_sent = traffic.bytes_sent;
    stats.composite_bytes_received = traffic.bytes_received;
    stats.composite_messages_sent = traffic.messages_sent;
    stats.composite_messages_received = traffic.messages_received;
    Ok(UnitFrame { image, partition, stats })
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// `r` widened by one texel on every side, clamped to the `w × h` buffer.
fn widen(r: Rect, w: usize, h: usize) -> Rect {
    let (x0, y0) = (r.x0.saturating_sub(1), r.y0.saturating_sub(1));
    Rect::new(x0, y0, (r.x0 + r.width + 1).min(w) - x0, (r.y0 + r.height + 1).min(h) - y0)
}

/// The bounds of `r` with one texel of margin, unbounded at the buffer's edges (samples
/// projecting outside the buffer clamp to its edge texels, hence to the edge regions).
fn margin_bounds(r: Rect, lf: &CameraFrame) -> PixelBounds {
    let lower = |v: usize| (v > 0).then_some(v as f32 - 1.0);
    let upper = |v: usize, n: usize| (v < n).then_some(v as f32 + 1.0);
    [lower(r.x0), upper(r.x0 + r.width, lf.width), lower(r.y0), upper(r.y0 + r.height, lf.height)]
}
