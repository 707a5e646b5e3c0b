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
//! **Bricks.** A unit takes its pieces' bricks from a [`BrickSource`] holding them all
//! ([`render_shadowed_unit`]), or from a brick cache within a memory budget
//! ([`render_shadowed_unit_cached`]): the slices sweep the unit's light sub-frustum in order,
//! and the points a brick's samples can be at (its box, widened by a voxel) lie between two
//! planes normal to the slice axis, so each brick is needed by one contiguous range of slices.
//! The cache serves the bricks in the order the sweep reaches them (loading ahead as the
//! budget allows), and the sweep releases each brick once it has passed it; only the bricks of
//! the slices at hand are held. Every slice samples the same bricks in the same order as with
//! all of them held, so the image is the same bit for bit.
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
use sortfirst_cache::{CacheRecord, FrameRequest, FrameStats, Resident, ServedBrick, SourceCache, VolumeSource};
use sortfirst_comm::{Communicator, RoundTraffic, Stage, UnitStage};
use sortfirst_composite::Rect;
use sortfirst_render::cost::cell_costs;
use sortfirst_render::dda::{intersect_box, Dda};
use sortfirst_render::frustum::{brick_footprint, frustum_bricks};
use sortfirst_render::{Classifier, Image, Visibility};
use sortfirst_scene::camera::CameraFrame;
use sortfirst_volume::{Brick, BrickSource};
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
    /// The unit's brick cache in this frame, if its bricks come through one
    /// ([`render_shadowed_unit_cached`]). Waiting for bricks is part of `render_ms`.
    pub cache: Option<CacheRecord>,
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
    let slice = |slicer: &Slicer, eye: &RayRows, region: Rect| {
        slicer.check_holds(source)?;
        Ok((slicer.run(source, eye, Some(region)), None))
    };
    unit_frame(comm, source, vis, cls, frame, light, params, hybrid, slice)
}

/// [`render_shadowed_unit`] with the unit's bricks loaded from `source` through `cache` as the
/// sweep of slices reaches them, and released once it has passed them (see the module docs):
/// the same image bit for bit, holding at most the cache's budget. Fails with
/// [`ShadowError::Budget`] (before rendering) if the bricks some slice needs at once exceed it.
#[allow(clippy::too_many_arguments)]
pub fn render_shadowed_unit_cached(
    comm: &dyn Communicator,
    source: &VolumeSource,
    cache: &mut SourceCache,
    vis: &Visibility,
    cls: &Classifier,
    frame: &CameraFrame,
    light: &Light,
    params: &ShadowParams,
    hybrid: &HybridParams,
) -> Result<UnitFrame, ShadowError> {
    let slice = |slicer: &Slicer, eye: &RayRows, region: Rect| {
        let (out, stats) = sweep_cached(source, cache, slicer, eye, region)?;
        let budget = cache.budget();
        Ok((out, Some(CacheRecord::new(&stats, budget))))
    };
    unit_frame(comm, source, vis, cls, frame, light, params, hybrid, slice)
}

type Sliced = ((Vec<Fragment>, ShadowStats), Option<CacheRecord>);

/// One unit's frame, its slice loop run by `slice` (given the loop, the eye rays and the unit's
/// light region).
#[allow(clippy::too_many_arguments)]
fn unit_frame<S: BrickSource + ?Sized>(
    comm: &dyn Communicator,
    source: &S,
    vis: &Visibility,
    cls: &Classifier,
    frame: &CameraFrame,
    light: &Light,
    params: &ShadowParams,
    hybrid: &HybridParams,
    slice: impl FnOnce(&Slicer, &RayRows, Rect) -> Result<Sliced, ShadowError>,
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
        let slicer = Slicer::new(source, vis, cls, &geom, light, params.shadows, apron);
        stats.bricks_read = slicer.needed.len();
        // Every sample the unit takes lies in one of its pieces: eye rays outside their screen
        // footprints take none, so the unit does not set them up.
        let pixels = pieces.iter().fold(Rect::default(), |r, &b| r.bounding(&brick_footprint(source, frame, b)));
        let eye = RayRows::eye(&geom, frame, cls.sample_distance(), Some(&margin_bounds(region, lf)), pixels);
        let ((fragments, slicing), cache) = slice(&slicer, &eye, region)?;
        stats.slicing = slicing;
        stats.cache = cache;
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

/// The slices of brick `b` that can sample it: those whose plane meets its box widened by one
/// voxel (a sample is located in the brick whose owned cells hold it, up to rounding), with a
/// slice to spare either side; as `first..end` within `0..n_slices`.
fn brick_slices(source: &VolumeSource, geom: &SliceGeometry, b: usize) -> (u32, u32) {
    let grid = source.grid();
    let (lo, hi) = grid.world_box(grid.coords(b), source.origin(), source.spacing(), 1.0);
    let (lo, hi) = (Vec3::from(lo), Vec3::from(hi));
    let (s_lo, s_hi) = crate::light::corners(lo, hi)
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), c| (a.min(geom.axis.dot(*c)), b.max(geom.axis.dot(*c))));
    let n = geom.n_slices as f32;
    let first = (((s_lo - geom.first) / geom.spacing).floor() - 1.0).clamp(0.0, n);
    let end = (((s_hi - geom.first) / geom.spacing).ceil() + 2.0).clamp(0.0, n);
    (first as u32, end as u32)
}

/// The slice loop of `slicer` with its bricks from `cache`: one cache frame whose request is the
/// bricks in the order the sweep reaches them; before each run of slices the bricks it reaches
/// are taken ([`sortfirst_cache::Frame::next_ready`]) and those it has passed released.
fn sweep_cached(
    source: &VolumeSource,
    cache: &mut SourceCache,
    slicer: &Slicer,
    eye: &RayRows,
    region: Rect,
) -> Result<((Vec<Fragment>, ShadowStats), FrameStats), ShadowError> {
    let geom = slicer.geom();
    let range = slicer.slice_range(eye);
    // Each needed brick's slices within the loop's; bricks it never reaches are not requested.
    let mut bricks: Vec<(u32, u32, usize)> = slicer
        .needed
        .iter()
        .map(|&b| {
            let (first, end) = brick_slices(source, geom, b);
            (first.max(range.start), end.min(range.end), b)
        })
        .filter(|&(first, end, _)| first < end)
        .collect();
    bricks.sort_unstable();
    // Runs of slices start where a brick enters; the bricks held in a run are those live at its
    // first slice (no brick enters later in the run).
    let mut starts: Vec<u32> = bricks.iter().map(|&(first, _, _)| first).collect();
    starts.dedup();
    // The most bytes live at once (at the start of a run) is the smallest budget that works.
    let live = |k: u32| -> usize {
        bricks.iter().filter(|&&(first, end, _)| first <= k && k < end).map(|&(_, _, b)| source.brick_bytes(b)).sum()
    };
    let (peak_slice, peak) = starts.iter().map(|&k| (k, live(k))).max_by_key(|&(_, bytes)| bytes).unwrap_or((0, 0));
    let budget = cache.budget();
    if peak > budget {
        return Err(ShadowError::Budget { slice: peak_slice as usize, needed: peak as u64, budget: budget as u64 });
    }

    let mut sweep = slicer.begin(eye);
    let request = FrameRequest::new(bricks.iter().map(|&(_, _, b)| b).collect()).without_precache();
    let mut served = cache.begin_frame(&request)?;
    let mut held: Vec<(u32, ServedBrick<Brick>)> = Vec::new();
    let mut next = 0;
    let mut k = range.start;
    while k < range.end {
        // Release what the sweep has passed, take what it reaches.
        held.retain(|(end, s)| {
            let keep = *end > k;
            if !keep {
                served.release(s.brick);
            }
            keep
        });
        while next < bricks.len() && bricks[next].0 <= k {
            let (_, end, b) = bricks[next];
            let brick = served.next_ready()?.expect("every requested brick is served");
            debug_assert_eq!(brick.brick, b);
            held.push((end, brick));
            next += 1;
        }
        let stop = bricks.get(next).map_or(range.end, |&(first, _, _)| first.min(range.end));
        let resident = Resident::new(source, held.iter().map(|(_, s)| (s.brick, &*s.value)));
        if let Some(brick) = slicer.slices(&mut sweep, &resident, eye, Some(region), k..stop) {
            return Err(ShadowError::MissingBrick { brick });
        }
        k = stop;
    }
    drop(held);
    Ok((slicer.finish(sweep), served.finish()))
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
