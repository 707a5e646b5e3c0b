//! One frame on one unit: balance, render, gather. Every unit calls [`render_frame`] with the
//! same scene and camera, in the same order of frames.

use crate::balance_stage::balance;
use crate::error::ClusterError;
use crate::image_gather::{encode, paste};
use crate::resident::Resident;
use crate::source::{SourceLoader, VolumeSource};
use crate::stats::{CacheRecord, FrameReport, UnitFrameStats};
use crate::unit_render::{render_unit, Extra};
use sortfirst_balance::{mesh_shape, Balancer, Partition, DEFAULT_COST_FACTOR};
use sortfirst_cache::{BrickCache, Budget, CacheConfig, CacheError, Loader};
use sortfirst_comm::Communicator;
use sortfirst_composite::{gather_records, GatherError};
use sortfirst_render::frustum::{frustum_bricks, sort_front_to_back};
use sortfirst_render::lod::choose_levels;
use sortfirst_render::{Classifier, RenderParams, Visibility};
use sortfirst_scene::Camera;
use sortfirst_volume::{Brick, BrickSource, LodBrick, LodMap};
use std::sync::Arc;
use std::time::Instant;

/// A unit's brick cache: bricks loaded from the scene's volume source into a budget.
pub type UnitCache = BrickCache<Brick, SourceLoader>;

/// What every unit renders: the same volume, classification and settings.
#[derive(Clone, Copy)]
pub struct Scene<'a> {
    pub volume: &'a VolumeSource,
    pub visibility: &'a Visibility,
    pub classifier: &'a Classifier,
    pub params: RenderParams,
    pub width: usize,
    pub height: usize,
}

/// How frames are balanced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameOptions {
    pub balancer: Balancer,
    /// Pixels per cost cell along each axis (the paper: a quarter of the resolution, 4).
    pub cost_factor: usize,
    /// Whole-brick occlusion culling (§5.1): the number of chunks of slabs, front to back,
    /// before each of which bricks hidden behind finished rays are dropped. `None`: off.
    pub occlusion_chunks: Option<usize>,
}

impl Default for FrameOptions {
    fn default() -> Self {
        Self { balancer: Balancer::Cost, cost_factor: DEFAULT_COST_FACTOR, occlusion_chunks: None }
    }
}

/// What a unit keeps from frame to frame.
pub struct UnitState {
    /// The previous frame's partition (the uniform mesh before the first frame).
    pub partition: Partition,
    /// Bricks held since the previous frame (without a cache: every brick of the previous
    /// frame's sub-frustum).
    resident: Vec<usize>,
    /// The unit's brick cache, if it has a memory budget (a brick store needs one).
    pub cache: Option<UnitCache>,
    /// The previous frame's render time (for performance-based balancing).
    last_render_s: f64,
    frame: usize,
    /// A level of a multiscale store held whole, outside the cache (its bytes taken from the
    /// unit's budget): what a frame that shows what the unit holds (`RenderParams::
    /// show_resident`) draws where a brick of its level of detail has not arrived.
    pinned: Option<Pinned>,
}

/// A level's non-empty bricks, held for the unit's lifetime.
struct Pinned {
    level: usize,
    bricks: Vec<(usize, Arc<Brick>)>,
}

impl UnitState {
    pub fn new(n_units: usize, width: usize, height: usize) -> Self {
        let shape = mesh_shape(n_units, width, height);
        Self {
            partition: Partition::uniform(width, height, &shape),
            resident: Vec::new(),
            cache: None,
            last_render_s: 0.0,
            frame: 0,
            pinned: None,
        }
    }

    /// Fits a unit kept from frames of another size to frames of `width` × `height` on
    /// `n_units`: the uniform mesh again, the bricks it holds (its cache) kept.
    pub fn fit(&mut self, n_units: usize, width: usize, height: usize) {
        let p = &self.partition;
        if (p.width(), p.height(), p.n_units()) != (width, height, n_units) {
            self.partition = Partition::uniform(width, height, &mesh_shape(n_units, width, height));
            self.last_render_s = 0.0;
        }
    }

    /// A unit whose bricks come from `source` through a cache of `config`.
    pub fn with_cache(n_units: usize, width: usize, height: usize, source: &VolumeSource, config: CacheConfig) -> Self {
        let cache = BrickCache::new(SourceLoader(source.clone()), source.layout(), config);
        Self { cache: Some(cache), ..Self::new(n_units, width, height) }
    }

    /// [`UnitState::with_cache`], with every brick of `level` that `vis` leaves non-empty
    /// loaded now and held for good, its bytes taken from the budget of `config`. Errors if
    /// the source has no such level or the level leaves the cache no room for a brick.
    pub fn with_pinned_level(
        n_units: usize,
        width: usize,
        height: usize,
        source: &VolumeSource,
        vis: &Visibility,
        config: CacheConfig,
        level: usize,
    ) -> Result<Self, ClusterError> {
        let levels = source.levels();
        if level >= levels.levels() {
            return Err(ClusterError::Config(format!(
                "pinned level {level}: {} has levels 0 to {}",
                source.describe(),
                levels.levels() - 1
            )));
        }
        let ids: Vec<usize> = levels.ids(level).filter(|&id| vis.brick_nonempty[id]).collect();
        let bytes: usize = ids.iter().map(|&id| source.brick_bytes(id)).sum();
        let budget = config.budget.get();
        if bytes + source.largest_brick_bytes() > budget {
            return Err(ClusterError::Config(format!(
                "pinned level {level}: its {} bytes and a brick of the finest level exceed the unit's budget of {budget} \
                 bytes; pin a coarser level or give more --unit-memory",
                bytes
            )));
        }
        let loader = SourceLoader(source.clone());
        let bricks = ids
            .into_iter()
            .map(|id| {
                loader
                    .load(id)
                    .map(|b| (id, b))
                    .map_err(|source| ClusterError::from(CacheError::Load { brick: id, source }))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let config = CacheConfig { budget: Budget::bytes(budget - bytes), ..config };
        Ok(Self { pinned: Some(Pinned { level, bricks }), ..Self::with_cache(n_units, width, height, source, config) })
    }
}

/// The display unit's result of a frame: the image (RGBA8, row-major), the partition used and
/// every unit's record.
pub struct FrameOutput {
    pub image: Vec<u8>,
    pub partition: Partition,
    pub report: FrameReport,
}

/// Bytes a frame of `width` × `height` pixels takes in one process beyond its bricks, at most:
/// the units' region images (and, when rays resume across passes, their states) cover the
/// screen once whatever the partition, so this holds for all units in one process as for one
/// MPI rank; the wire encoding and rank 0's assembled RGBA8 image add 8 bytes a pixel. Checked
/// against the memory limit before the units start, so an absurd size is refused, not crashed on.
pub fn frame_bytes(width: usize, height: usize, resumable: bool) -> u64 {
    let ray = if resumable { sortfirst_render::passes::RAY_BYTES } else { 0 };
    (width as u64 * height as u64) * (std::mem::size_of::<sortfirst_composite::Rgba>() + 8 + ray) as u64
}

/// Renders one frame on this unit; returns `Some` on rank 0, `None` elsewhere.
pub fn render_frame(
    comm: &dyn Communicator,
    scene: &Scene,
    camera: &Camera,
    state: &mut UnitState,
    opts: &FrameOptions,
) -> Result<Option<FrameOutput>, ClusterError> {
    let t_frame = Instant::now();
    let frame = camera.frame(scene.width, scene.height);
    let rank = comm.rank();
    comm.take_stats();
    // The levels of detail, from the camera alone: the same on every unit.
    let levels = scene.volume.levels();
    let lod_error = scene.params.lod_error;
    let lod = (lod_error > 0.0 && levels.levels() > 1)
        .then(|| choose_levels(scene.volume, levels, &frame, lod_error))
        .filter(|m| !m.is_finest());
    let lod = lod.as_ref();

    // Stage 1: the partition for this frame.
    let t = Instant::now();
    let (partition, traffic) = {
        // Only the predicted cost marches through the bricks held.
        let cached = state.cache.as_ref().filter(|_| opts.balancer == Balancer::Cost).map(|c| {
            let n = levels.n_ids();
            Resident::new(scene.volume, (0..n).filter_map(|b| c.resident(b).map(|brick| (b, brick)))).with_lod(lod)
        });
        let held: &dyn BrickSource = match &cached {
            Some(r) => r,
            None => scene.volume,
        };
        let (b, factor) = (opts.balancer, opts.cost_factor);
        balance(comm, scene, held, &frame, b, factor, &state.partition, state.last_render_s)?
    };
    let balance_wall = t.elapsed().as_secs_f64();
    let balance_comm = comm.take_stats();

    // Stage 2: the bricks of this unit's sub-frustum, front to back, then its rectangle.
    let region = partition.region(rank);
    let mut needed = frustum_bricks(&Resident::new(scene.volume, []).with_lod(lod), scene.visibility, &frame, region);
    sort_front_to_back(scene.volume, &frame, &mut needed);
    // A frame that shows what the unit holds: regions whose bricks have not arrived are drawn
    // from the pinned level, and those bricks load in the background.
    let shown;
    let (lod, pinned, ahead) = match (&state.pinned, &state.cache) {
        (Some(pin), Some(cache)) if scene.params.show_resident => {
            let chosen = |r: usize| lod.map_or(LodBrick::finest(r), |m| m.get(r));
            let held = |id: usize| cache.is_resident(id) || levels.level_of(id).0 == pin.level;
            let chosen_ids = lod.map_or_else(|| needed.clone(), |m| m.ids(&needed));
            let ahead: Vec<usize> = chosen_ids.into_iter().filter(|&id| !held(id)).collect();
            shown = LodMap::new(levels, |r| {
                let c = chosen(r);
                if held(c.id) {
                    c.level
                } else {
                    pin.level as u8
                }
            });
            (Some(&shown), pin.bricks.clone(), ahead)
        }
        _ => (lod, Vec::new(), Vec::new()),
    };
    let (loaded, bytes_loaded) = match &state.cache {
        Some(_) => (0, 0),
        None => {
            let fresh = needed.iter().filter(|b| state.resident.binary_search(b).is_err());
            fresh.fold((0, 0u64), |(n, bytes), &b| (n + 1, bytes + scene.volume.brick_bytes(b) as u64))
        }
    };
    let extra = Extra { lod, pinned, ahead };
    let unit = render_unit(scene, &frame, region, &needed, state, opts.occlusion_chunks, &extra)?;
    let (loaded, bytes_loaded) =
        unit.cache.as_ref().map_or((loaded, bytes_loaded), |c| (c.misses + c.precached, c.bytes_loaded as u64));
    let (pixels, rstats, render_s) = (&unit.pixels, unit.stats, unit.render_s);

    // Stage 3: the sub-images at rank 0.
    comm.take_stats();
    let payload = encode(region, pixels, scene.params.background);
    let gathered = comm.gather(&payload, 0)?;
    let gather_comm = comm.take_stats();
    let mut image = None;
    if let Some(parts) = gathered {
        let mut img = vec![0u8; scene.width * scene.height * 4];
        for p in &parts {
            paste(&mut img, scene.width, scene.height, p)?;
        }
        image = Some(img);
    }
    let wall_ms = t_frame.elapsed().as_secs_f64() * 1e3;

    let me = UnitFrameStats {
        rank,
        region: [region.x0, region.y0, region.width, region.height],
        balance_ms: (balance_wall - balance_comm.comm_time_s).max(0.0) * 1e3,
        balance_comm_ms: balance_comm.comm_time_s * 1e3,
        balance_stage1_bytes: traffic.stage1_bytes,
        balance_stage2_bytes: traffic.stage2_bytes,
        bricks_needed: lod.map_or(needed.len(), |m| m.ids(&needed).len()),
        bricks_loaded: loaded,
        bytes_loaded,
        load_ms: unit.load_s * 1e3,
        render_ms: render_s * 1e3,
        samples: rstats.samples,
        rays: rstats.rays,
        rays_in_volume: rstats.rays_in_volume,
        brick_segments: rstats.brick_segments,
        macro_segments: rstats.macro_segments,
        bricks_culled: unit.culled,
        loads_skipped: unit.skipped_loads,
        chunks: unit.chunks,
        passes: unit.passes,
        cache: unit.cache.as_ref().map(|c| CacheRecord::new(c, state.cache.as_ref().map_or(0, |c| c.budget()))),
        gather_bytes: payload.len(),
        gather_ms: gather_comm.comm_time_s * 1e3,
    };
    // Reporting, outside the timed stages.
    let records = match gather_records(comm, &me) {
        Err(GatherError::Comm(e)) => return Err(e.into()),
        r => r.map_err(ClusterError::from),
    };
    state.partition = partition.clone();
    needed.sort_unstable();
    state.resident = needed;
    state.last_render_s = render_s;
    let frame_idx = state.frame;
    state.frame += 1;
    let (Some(image), Some(units)) = (image, records?) else {
        return Ok(None);
    };
    let report = FrameReport { frame: frame_idx, units, full_sat_bytes: traffic.full_sat_bytes, wall_ms };
    Ok(Some(FrameOutput { image, partition, report }))
}
