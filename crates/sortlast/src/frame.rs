//! One sort-last frame on one unit: every unit calls [`render_frame_sort_last`] with the same
//! scene, camera and options, in the same order of frames, each with its own [`SortLastState`].
//!
//! 1. **render**: the unit ray-casts its static region's bricks into its screen bounding box, a
//!    premultiplied partial image over black: borrowed from a volume in memory in one pass, or,
//!    with a brick cache (a memory budget, or a brick store), served by the cache in front-to-back
//!    order and rendered pass by pass, each ray carrying its state to the next pass
//!    ([`sortfirst_render::passes`]). An LRU cache whose budget holds the region keeps it
//!    resident after the first frame (the region is static); a smaller budget streams the
//!    region's bricks through it every frame, in groups, without changing a bit of the image;
//! 2. **composite**: direct send or binary swap ([`crate::composite`]) leaves each unit with the
//!    composite of one part of the screen;
//! 3. **gather**: the parts, background applied and in 8 bits, go to rank 0, which pastes them
//!    over the background; then every unit's record ([`SortLastUnitStats`]) follows.

use crate::composite::{binary_swap, direct_send, Layout, Partial};
use crate::error::{SortLastError, UnknownMethod};
use crate::kd::{brick_work, KdTree, Viewpoint};
use crate::stats::{SortLastReport, SortLastUnitStats};
use crate::unit::{content_box, restrict};
use crate::wire;
use glam::Vec3;
use serde::{Deserialize, Serialize};
use sortfirst_cache::{CacheConfig, CacheRecord, FrameRequest, FrameStats, Resident, SourceCache};
/// What every unit renders (sort-first's scene): the volume, its classification, the render
/// parameters and the image size. Sort-last units render over black; the background is
/// composited once, behind the assembled image.
pub use sortfirst_cluster::Scene;
use sortfirst_comm::Communicator;
use sortfirst_composite::{gather_records, GatherError, Rect, Rgba};
use sortfirst_render::frustum::{screen_footprint, sort_front_to_back};
use sortfirst_render::{render_pass, render_region, RegionRays, RenderParams, RenderStats, Visibility};
use sortfirst_scene::camera::CameraFrame;
use sortfirst_scene::Camera;
use sortfirst_volume::BrickSource;
use std::fmt;
use std::str::FromStr;
use std::time::Instant;

/// How the partial images are composited.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum CompositeMethod {
    #[default]
    DirectSend,
    BinarySwap,
}

impl fmt::Display for CompositeMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            CompositeMethod::DirectSend => "direct-send",
            CompositeMethod::BinarySwap => "binary-swap",
        })
    }
}

impl FromStr for CompositeMethod {
    type Err = UnknownMethod;

    /// `direct-send` (also `direct`) or `binary-swap` (`swap`); case-insensitive.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "direct-send" | "direct" => Ok(CompositeMethod::DirectSend),
            "binary-swap" | "swap" => Ok(CompositeMethod::BinarySwap),
            _ => Err(UnknownMethod(s.to_string())),
        }
    }
}

/// How frames are composited.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SortLastOptions {
    pub method: CompositeMethod,
    /// Run-length encode empty pixels on every transfer.
    pub rle: bool,
}

/// What a unit keeps from frame to frame: the static distribution (the same on every unit) and
/// its own share of it. Build it again when the transfer function changes (the work moves).
pub struct SortLastState {
    tree: KdTree,
    rank: usize,
    /// The scene's visibility with every brick outside this unit's region empty.
    visibility: Visibility,
    /// Every unit's world box of non-empty bricks, by rank.
    content: Vec<Option<[Vec3; 2]>>,
    /// The non-empty bricks of this unit's region, in brick order, and their stored bytes.
    held: Vec<usize>,
    bytes_held: u64,
    /// The unit's brick cache, if it has a memory budget (a brick store needs one).
    cache: Option<SourceCache>,
}

/// Passes per frame aimed at when the cache serves the region (more when the budget holds fewer
/// bricks at once): each lets the renderer start on bricks that have arrived while later ones
/// load, and each costs a sweep over the open rays.
const MAX_PASSES: usize = 16;

impl SortLastState {
    /// The distribution of `scene` among `n_units` units, for unit `rank`, its bricks borrowed
    /// from the volume in memory (a brick store needs [`SortLastState::with_cache`]).
    pub fn new(scene: &Scene, n_units: usize, rank: usize) -> Result<Self, SortLastError> {
        if scene.volume.in_memory().is_none() {
            return Err(SortLastError::Config(format!(
                "{} is read brick by brick through a cache: give the units a memory budget (--unit-memory)",
                scene.volume.describe()
            )));
        }
        Self::build(scene, n_units, rank)
    }

    /// [`SortLastState::new`], the unit's region loaded through a brick cache of `config` (its
    /// budget: the bytes the unit may hold; LRU suffices, the region being static).
    pub fn with_cache(scene: &Scene, n_units: usize, rank: usize, config: CacheConfig) -> Result<Self, SortLastError> {
        let largest = scene.volume.largest_brick_bytes();
        if config.budget.get() < largest {
            return Err(SortLastError::Config(format!(
                "a unit budget of {} bytes is smaller than one brick ({largest} bytes): give a larger --unit-memory",
                config.budget.get()
            )));
        }
        let state = Self::build(scene, n_units, rank)?;
        Ok(Self { cache: Some(scene.volume.cache(config)), ..state })
    }

    fn build(scene: &Scene, n_units: usize, rank: usize) -> Result<Self, SortLastError> {
        let volume = scene.volume;
        let grid = volume.grid();
        let vis = scene.visibility;
        if n_units == 0 || rank >= n_units {
            return Err(SortLastError::Config(format!("unit {rank} of {n_units}: no such unit")));
        }
        if scene.width == 0 || scene.height == 0 {
            return Err(SortLastError::Config(format!("a {}x{} image has no pixels", scene.width, scene.height)));
        }
        if vis.n_regions() != grid.n_bricks() {
            return Err(SortLastError::Config(format!(
                "the visibility covers {} bricks, the volume has {}",
                vis.n_regions(),
                grid.n_bricks()
            )));
        }
        let tree = KdTree::new(grid, &brick_work(grid, vis), n_units);
        let content = tree.regions().iter().map(|r| content_box(volume, vis, r)).collect();
        let region = tree.region(rank);
        let held: Vec<usize> = region.bricks(grid).filter(|&b| vis.brick_nonempty[b]).collect();
        let bytes_held = held.iter().map(|&b| volume.brick_bytes(b) as u64).sum();
        Ok(Self { visibility: restrict(volume, vis, &region), tree, rank, content, held, bytes_held, cache: None })
    }

    pub fn tree(&self) -> &KdTree {
        &self.tree
    }

    pub fn rank(&self) -> usize {
        self.rank
    }

    /// The scene's visibility restricted to this unit's region (what it renders with).
    pub fn visibility(&self) -> &Visibility {
        &self.visibility
    }

    /// The non-empty bricks of this unit's region (all it ever holds), in brick order.
    pub fn held(&self) -> &[usize] {
        &self.held
    }

    /// The unit's brick cache, if it has one.
    pub fn cache(&self) -> Option<&SourceCache> {
        self.cache.as_ref()
    }

    /// Every unit's screen bounding box for `frame`, by rank (empty for a unit with nothing
    /// to render).
    pub fn screen_rects(&self, frame: &CameraFrame) -> Vec<Rect> {
        self.content.iter().map(|c| c.map_or(Rect::default(), |[lo, hi]| screen_footprint(frame, lo, hi))).collect()
    }
}

/// The display unit's result of a frame: the image (RGBA8, row-major, background applied) and
/// every unit's record.
pub struct SortLastOutput {
    pub image: Vec<u8>,
    pub report: SortLastReport,
}

fn rect_array(r: Rect) -> [usize; 4] {
    [r.x0, r.y0, r.width, r.height]
}

/// Bytes a frame of `width` × `height` pixels takes at most in a process running `units_here`
/// units, beyond their bricks: each unit's partial image may cover the whole screen, with its
/// pieces on the wire (u16 RGBA) and, when its bricks come through a cache (`resumable`), the
/// state of each ray between passes; rank 0 assembles the RGBA8 image. Checked against the
/// memory limit before the units start.
pub fn frame_bytes(width: usize, height: usize, units_here: usize, resumable: bool) -> u64 {
    let px = width as u64 * height as u64;
    let ray = if resumable { sortfirst_render::passes::RAY_BYTES as u64 } else { 0 };
    px * (units_here as u64 * (std::mem::size_of::<Rgba>() as u64 + 8 + ray) + 4)
}

/// Renders one sort-last frame on this unit; returns `Some` on rank 0, `None` elsewhere.
pub fn render_frame_sort_last(
    comm: &dyn Communicator,
    scene: &Scene,
    state: &mut SortLastState,
    camera: &Camera,
    opts: &SortLastOptions,
) -> Result<Option<SortLastOutput>, SortLastError> {
    let rank = comm.rank();
    if comm.size() != state.tree.n_units() || rank != state.rank {
        return Err(SortLastError::Config(format!(
            "the state is unit {} of {}, the communicator's unit {rank} of {}",
            state.rank,
            state.tree.n_units(),
            comm.size()
        )));
    }
    let t_frame = Instant::now();
    let (width, height) = (scene.width, scene.height);
    let volume = scene.volume;
    let frame = camera.frame(width, height);
    let layout = Layout {
        width,
        height,
        bboxes: state.screen_rects(&frame),
        order: state.tree.order(Viewpoint::of(&frame, volume.origin(), volume.spacing())),
    };
    comm.take_stats();

    // Stage 1: this unit's bricks, over black.
    let t = Instant::now();
    let bbox = layout.bboxes[rank];
    let params = RenderParams { background: [0.0; 3], ..scene.params };
    let (pixels, rstats, cache) = if bbox.is_empty() {
        (Vec::new(), RenderStats::default(), None)
    } else if let Some(cache) = state.cache.as_mut() {
        let (pixels, rstats, stats) =
            render_cached(scene, &state.visibility, &state.held, cache, &frame, bbox, &params)?;
        (pixels, rstats, Some(CacheRecord::new(&stats, cache.budget())))
    } else {
        let held = Resident::of_memory(volume, &state.held);
        let (pixels, rstats) = render_region(&held, &state.visibility, scene.classifier, &frame, bbox, &params);
        (pixels, rstats, None)
    };
    let render_s = t.elapsed().as_secs_f64();

    // Stage 2: compositing.
    let t = Instant::now();
    let partial = Partial { rect: bbox, pixels };
    let done = match opts.method {
        CompositeMethod::DirectSend => direct_send(comm, &layout, partial, opts.rle)?,
        CompositeMethod::BinarySwap => binary_swap(comm, &layout, partial, opts.rle)?,
    };
    let composite_wall = t.elapsed().as_secs_f64();
    let composite_comm = comm.take_stats();

    // Stage 3: the composited parts at rank 0.
    let background = scene.params.background;
    let payload = wire::encode_final(done.piece.rect, &done.piece.pixels, background, opts.rle);
    let gathered = comm.gather(&payload, 0)?;
    let gather_comm = comm.take_stats();
    let image = match gathered {
        Some(parts) => {
            let mut image = wire::background_pixel(background).repeat(width * height);
            for (from, p) in parts.iter().enumerate() {
                wire::paste_final(&mut image, width, height, p, background)
                    .map_err(|why| SortLastError::Malformed { from, what: "final piece", why })?;
            }
            Some(image)
        }
        None => None,
    };
    let wall_ms = t_frame.elapsed().as_secs_f64() * 1e3;

    let me = SortLastUnitStats {
        rank,
        region: state.tree.region(rank),
        work: state.tree.work(rank),
        bricks_held: state.held.len(),
        bytes_held: state.bytes_held,
        bbox: rect_array(bbox),
        bbox_pixels: bbox.area(),
        render_ms: render_s * 1e3,
        samples: rstats.samples,
        composite_ms: (composite_wall - composite_comm.comm_time_s).max(0.0) * 1e3,
        composite_comm_ms: composite_comm.comm_time_s * 1e3,
        composite_messages_sent: composite_comm.messages_sent,
        composite_bytes_sent: composite_comm.bytes_sent,
        composite_messages_received: composite_comm.messages_received,
        composite_bytes_received: composite_comm.bytes_received,
        composite_rounds: done.rounds,
        final_rect: rect_array(done.piece.rect),
        gather_bytes: payload.len(),
        gather_ms: gather_comm.comm_time_s * 1e3,
        cache,
    };
    // Reporting, outside the timed stages.
    let records = gather_records(comm, &me).map_err(|e| match e {
        GatherError::Comm(e) => SortLastError::Comm(e),
        GatherError::Malformed { from, why } => SortLastError::Malformed { from, what: "statistics record", why },
    })?;
    let (Some(image), Some(units)) = (image, records) else {
        return Ok(None);
    };
    Ok(Some(SortLastOutput { image, report: SortLastReport { method: opts.method, rle: opts.rle, units, wall_ms } }))
}

/// The unit's region rendered into `bbox` from the bricks its cache serves: the region's bricks
/// front to back, pass by pass as they arrive (in groups the budget holds when they do not all
/// fit), then any brick a ray still waits for (none, for a front-to-back order). Each ray carries
/// its state between passes, so the pixels equal [`render_region`]'s bit for bit.
fn render_cached(
    scene: &Scene,
    vis: &Visibility,
    held: &[usize],
    cache: &mut SourceCache,
    frame: &CameraFrame,
    bbox: Rect,
    params: &RenderParams,
) -> Result<(Vec<Rgba>, RenderStats, FrameStats), SortLastError> {
    let mut order = held.to_vec();
    sort_front_to_back(scene.volume, frame, &mut order);
    let mut rays = RegionRays::new(bbox, params.tile_size);
    let mut rstats = RenderStats::default();
    let mut stats: Option<FrameStats> = None;
    let mut request = FrameRequest::new(order);
    loop {
        let min_batch = request.bricks.len().div_ceil(MAX_PASSES).max(1);
        let mut served = cache.begin_frame(&request)?;
        let mut passes = 0;
        while let Some(group) = served.next_batch(min_batch)? {
            let resident = Resident::new(scene.volume, group.iter().map(|s| (s.brick, &*s.value)));
            rstats.add(&render_pass(&mut rays, &resident, vis, scene.classifier, frame, params));
            passes += 1;
        }
        let s = served.finish();
        if passes == 0 {
            // No brick to wait for: the rays cross empty space only.
            let none = Resident::new(scene.volume, std::iter::empty());
            rstats.add(&render_pass(&mut rays, &none, vis, scene.classifier, frame, params));
        }
        match &mut stats {
            Some(all) => all.merge(&s),
            None => stats = Some(s),
        }
        if rays.open() == 0 {
            break;
        }
        request = FrameRequest::new(rays.awaited_bricks());
    }
    let pixels = rays.into_pixels().expect("no open ray is left");
    Ok((pixels, rstats, stats.unwrap_or_default()))
}
