//! Stage 2 of a frame on one unit: its sub-frustum's bricks, front to back, rendered into its
//! screen rectangle. Only the rays inside the bricks' screen footprints are cast: the others
//! cross empty space only, and their pixels are the background a ray through it ends with.
//! Three ways, one image:
//!
//! - everything in memory, no culling: one pass over the bricks, borrowed from the volume;
//! - with a cache (a memory budget, or a brick store): the cache serves the bricks in batches,
//!   in front-to-back order: each pass renders the bricks that have arrived while the loader
//!   threads bring the next ones, and releases them afterwards, so loading overlaps rendering
//!   and a working set larger than the budget streams through it; rays carry their state
//!   between passes ([`sortfirst_render::passes`]);
//! - with occlusion culling (§5.1): the front-to-back order is cut into chunks of slabs along
//!   the axis most aligned with the view; before each chunk, every brick whose screen footprint
//!   holds no open ray (all terminated or out of the volume) is dropped, neither loaded nor
//!   rendered. A dropped brick can change no pixel, so culling never changes the image.

use crate::error::ClusterError;
use crate::frame::{Scene, UnitState};
use crate::resident::Resident;
use crate::source::{view_bound, VolumeSource};
use sortfirst_cache::{FrameRequest, FrameStats};
use sortfirst_composite::{Rect, Rgba};
use sortfirst_render::frustum::{brick_footprint, depth_chunks};
use sortfirst_render::{render_pass, render_region, RegionRays, RenderStats};
use sortfirst_scene::camera::CameraFrame;
use sortfirst_volume::{Brick, BrickSource, LodBrick, LodMap};
use std::sync::Arc;
use std::time::Instant;

/// Passes per cache request aimed at (more when the budget holds fewer bricks at once): each
/// lets the renderer start on bricks that have arrived while later ones load.
const MAX_PASSES: usize = 16;

/// The frame's levels of detail (each region sampled from the brick they choose, if given),
/// what the unit holds beyond its cache (a pinned level's bricks), and what it loads beyond
/// its frame (the bricks a frame that shows what the unit holds lacked, in the background).
#[derive(Default)]
pub(crate) struct Extra<'a> {
    pub lod: Option<&'a LodMap>,
    pub pinned: Vec<(usize, Arc<Brick>)>,
    pub ahead: Vec<usize>,
}

/// What stage 2 did on one unit.
pub(crate) struct UnitRender {
    pub pixels: Vec<Rgba>,
    pub stats: RenderStats,
    /// Seconds in the ray caster, and blocked waiting for bricks.
    pub render_s: f64,
    pub load_s: f64,
    /// Bricks of the sub-frustum dropped as occluded, and of those the ones not resident (loads
    /// skipped).
    pub culled: usize,
    pub skipped_loads: usize,
    /// Chunks tested for occlusion, and passes of the ray caster.
    pub chunks: usize,
    pub passes: usize,
    /// The cache's account of the frame (all chunks), if the unit has a cache.
    pub cache: Option<FrameStats>,
}

/// Renders `region` from the bricks of `order` (its sub-frustum's non-empty bricks, front to
/// back: regions of the finest level, each sampled from the brick `extra.lod` chooses for it, if it
/// is given). `occlusion_chunks`: test for occlusion before each of that many chunks.
pub(crate) fn render_unit(
    scene: &Scene,
    frame: &CameraFrame,
    region: Rect,
    order: &[usize],
    state: &mut UnitState,
    occlusion_chunks: Option<usize>,
    extra: &Extra,
) -> Result<UnitRender, ClusterError> {
    let lod = extra.lod;
    // The bricks that sample some regions (the regions themselves, or their levels' bricks)
    // that the cache serves: all but the pinned ones.
    let levels = scene.volume.levels();
    let pinned_level = extra.pinned.first().map(|&(id, _)| levels.level_of(id).0);
    let ids = |regions: &[usize]| {
        let all = lod.map_or_else(|| regions.to_vec(), |m| m.ids(regions));
        match pinned_level {
            None => all,
            Some(level) => all.into_iter().filter(|&id| levels.level_of(id).0 != level).collect(),
        }
    };
    let source = scene.volume;
    // Rays outside every brick's footprint see only empty space: they are not cast.
    let content = order.iter().fold(Rect::default(), |r, &b| r.bounding(&brick_footprint(source, frame, b)));
    let content = content.intersect(&region);
    if state.cache.is_none() && occlusion_chunks.is_none() {
        if source.in_memory().is_none() {
            return Err(ClusterError::Config(format!(
                "{} is read brick by brick through a cache: give the units a memory budget (--unit-memory)",
                source.describe()
            )));
        }
        let t = Instant::now();
        let held = Resident::of_memory(source, order);
        let (pixels, stats) = render_region(&held, scene.visibility, scene.classifier, frame, content, &scene.params);
        let render_s = t.elapsed().as_secs_f64();
        return Ok(UnitRender {
            pixels: around(region, content, pixels, scene.params.background),
            stats,
            render_s,
            load_s: 0.0,
            culled: 0,
            skipped_loads: 0,
            chunks: 1,
            passes: 1,
            cache: None,
        });
    }

    let chunks = match occlusion_chunks {
        Some(n) => depth_chunks(source, frame, order, n),
        None => vec![order],
    };
    let mut out = UnitRender {
        pixels: Vec::new(),
        stats: RenderStats::default(),
        render_s: 0.0,
        load_s: 0.0,
        culled: 0,
        skipped_loads: 0,
        chunks: chunks.len(),
        passes: 0,
        cache: None,
    };
    let mut rays = RegionRays::new(content, scene.params.tile_size);
    let bound = view_bound(frame, region);
    // Every brick the transfer function leaves non-empty may be precached.
    let lod_of = |r: usize| lod.map_or(LodBrick::finest(r), |m| m.get(r));
    let candidates: Vec<usize> = ids(&(0..source.grid().n_bricks())
        .filter(|&r| scene.visibility.brick_nonempty[lod_of(r).id])
        .collect::<Vec<_>>());
    let n_chunks = chunks.len();
    for (i, chunk) in chunks.into_iter().enumerate() {
        let (keep, culled): (Vec<usize>, Vec<usize>) = if occlusion_chunks.is_some() && i > 0 {
            let open = rays.open_pixels();
            chunk.iter().partition(|&&b| open.total() > 0 && open.count(brick_footprint(source, frame, b)) > 0)
        } else {
            (chunk.to_vec(), Vec::new())
        };
        out.culled += culled.len();
        if let Some(cache) = &state.cache {
            out.skipped_loads += ids(&culled).iter().filter(|&&b| !cache.is_resident(b)).count();
        }
        let last = i + 1 == n_chunks;
        if keep.is_empty() && !(last && state.cache.is_some()) {
            continue;
        }
        let request = FrameRequest::new(ids(&keep)).with_bound(bound).with_candidates(candidates.clone());
        let request = if last { request.with_ahead(extra.ahead.clone()) } else { request.without_precache() };
        serve(scene, frame, &mut rays, state, request, (lod, &extra.pinned), &mut out)?;
    }
    // A front-to-back order leaves no ray waiting after its last chunk; any other order (or a
    // brick the frustum test missed) is served here, so that the image stays exact regardless.
    while rays.open() > 0 {
        let awaited = ids(&rays.awaited_bricks());
        let request = FrameRequest::new(awaited).without_precache();
        serve(scene, frame, &mut rays, state, request, (lod, &extra.pinned), &mut out)?;
    }
    out.pixels = around(region, content, rays.into_pixels().expect("no open ray is left"), scene.params.background);
    Ok(out)
}

/// The pixels of `region` from those of `content` (inside it), the rest the background as a ray
/// through empty space ends: its colour, opacity 0.
fn around(region: Rect, content: Rect, pixels: Vec<Rgba>, bg: [f32; 3]) -> Vec<Rgba> {
    if content == region {
        return pixels;
    }
    let mut out = vec![[bg[0], bg[1], bg[2], 0.0]; region.area()];
    for (row, src) in pixels.chunks_exact(content.width.max(1)).enumerate() {
        let start = (content.y0 - region.y0 + row) * region.width + content.x0 - region.x0;
        out[start..start + content.width].copy_from_slice(src);
    }
    out
}

/// One request's bricks, pass by pass: from the cache group by group, or borrowed from the
/// volume in memory in one pass.
fn serve(
    scene: &Scene,
    frame: &CameraFrame,
    rays: &mut RegionRays,
    state: &mut UnitState,
    request: FrameRequest,
    (lod, pinned): (Option<&LodMap>, &[(usize, Arc<Brick>)]),
    out: &mut UnitRender,
) -> Result<(), ClusterError> {
    let mut pass = |held: Resident, out: &mut UnitRender| {
        let held = &held.with_lod(lod);
        let t = Instant::now();
        let s = render_pass(rays, held, scene.visibility, scene.classifier, frame, &scene.params);
        out.render_s += t.elapsed().as_secs_f64();
        out.stats.add(&s);
        out.passes += 1;
    };
    let Some(cache) = state.cache.as_mut() else {
        pass(Resident::of_memory(scene.volume, &request.bricks), out);
        return Ok(());
    };
    // Passes cost a sweep over the open rays each: at most about this many per request.
    let min_batch = request.bricks.len().div_ceil(MAX_PASSES).max(1);
    let t = Instant::now();
    let mut served = cache.begin_frame(&request)?;
    let mut waited = t.elapsed().as_secs_f64();
    let mut passes = 0;
    loop {
        let t = Instant::now();
        let Some(group) = served.next_batch(min_batch)? else { break };
        waited += t.elapsed().as_secs_f64();
        let group: Vec<(usize, &Brick)> = group.iter().map(|s| (s.brick, &*s.value)).collect();
        pass(with_pinned(scene.volume, &group, pinned), out);
        passes += 1;
    }
    // Regions all drawn from the pinned level: one pass over it.
    if passes == 0 && !pinned.is_empty() {
        pass(with_pinned(scene.volume, &[], pinned), out);
    }
    let stats = served.finish();
    out.load_s += waited;
    match &mut out.cache {
        Some(c) => c.merge(&stats),
        None => out.cache = Some(stats),
    }
    Ok(())
}

/// The bricks of a pass: a group the cache served, and the pinned level's.
fn with_pinned<'a>(
    source: &'a VolumeSource,
    group: &[(usize, &'a Brick)],
    pinned: &'a [(usize, Arc<Brick>)],
) -> Resident<'a> {
    Resident::new(source, group.iter().copied().chain(pinned.iter().map(|(id, b)| (*id, &**b))))
}
