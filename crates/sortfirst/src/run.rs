//! The one runner of frames: a prepared volume, a view and a list of cameras, rendered by one
//! of the distributions (one process, sort-first units, sort-last units, shadowed units) on
//! one of the backends (threads, sequential turns, MPI ranks). Every distribution gives the
//! same [`Frame`]: an RGBA8 image with the background composited, and its report.

use crate::error::{Error, SinkError};
use crate::prepare::Prepared;
use glam::Vec3;
use serde::Serialize;
use sortfirst_balance::Partition;
use sortfirst_cache::{Budget, CacheConfig, Policy, SourceCache};
use sortfirst_cluster::image_gather::draw_partition;
use sortfirst_cluster::{run_units, Backend, ClusterError, FrameOptions, FrameReport, Scene, UnitState};
use sortfirst_comm::{stages, Communicator, NetworkModel, Stage};
use sortfirst_composite::{gather_records, over};
use sortfirst_render::{render, Image, RenderParams, RenderStats};
use sortfirst_scene::Camera;
use sortfirst_shadows::{
    frame_stages, render_shadowed_unit, render_shadowed_unit_cached, HybridParams, Light, LightKind, ShadowError,
    ShadowParams, UnitStats,
};
use sortfirst_sortlast::{render_frame_sort_last, SortLastError, SortLastOptions, SortLastReport, SortLastState};
use sortfirst_volume::memory::human_bytes;
use std::any::Any;
use std::sync::Mutex;
use std::time::Instant;

/// What every frame of a run shares, whatever the distribution: the image size and how rays
/// are cast and composited (early termination, shading, background).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Early ray termination, shading and background ([`RenderParams::default`]: ERT at
    /// 0.99, no shading, black).
    pub params: RenderParams,
}

impl View {
    /// A view of `width` × `height` pixels with the default parameters.
    pub fn new(width: usize, height: usize) -> Self {
        Self { width, height, params: RenderParams::default() }
    }
}

/// How the work of a frame is split.
#[derive(Clone, Debug, PartialEq)]
pub enum Distribution {
    /// One process, no units: tiles on the thread pool. A volume in memory only.
    Single,
    /// Sort-first units (the paper's system): the screen split among them by a balancer.
    SortFirst(SortFirst),
    /// Sort-last units (the baseline): a static k-d split of the bricks, partial images
    /// composited in visibility order. Each unit holds its region's bricks, from memory or
    /// through a cache within its budget.
    SortLast(SortLast),
    /// Volumetric shadows by half-angle slicing, on the hybrid light-space partition. Each unit
    /// holds its light sub-frustum's bricks, from memory or, within its budget, those of the
    /// slices at hand.
    Shadows(Shadows),
}

impl Distribution {
    /// The name used in reports and messages.
    pub fn name(&self) -> &'static str {
        match self {
            Distribution::Single => "one process",
            Distribution::SortFirst(_) => "sort-first",
            Distribution::SortLast(_) => "sort-last",
            Distribution::Shadows(_) => "shadows",
        }
    }
}

/// Sort-first settings: balancing, each unit's brick cache, and a drawing of the partition.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SortFirst {
    /// Balancer, cost grid factor and occlusion culling.
    pub frame: FrameOptions,
    /// Each unit's brick cache.
    pub cache: CacheChoice,
    /// Draw the screen partition over the image.
    pub show_partition: bool,
}

/// Each sort-first unit's brick cache.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CacheChoice {
    /// Each unit's memory budget for bricks. `None`: no cache for a volume in memory (every
    /// unit holds its frustum's bricks); for a store, the memory limit shared among the units.
    pub unit_memory: Option<u64>,
    /// What a full cache evicts and what it loads ahead.
    pub policy: Policy,
    /// Background threads loading bricks while the unit renders.
    pub loader_threads: usize,
    /// A level of a multiscale store each unit holds whole (its non-empty bricks, their bytes
    /// taken from the budget): frames with `RenderParams::show_resident` draw from it where
    /// a brick has not arrived, and so never wait on a load.
    pub pin_level: Option<usize>,
}

impl Default for CacheChoice {
    fn default() -> Self {
        Self {
            unit_memory: None,
            policy: Policy::Proximity { precache: 8 },
            loader_threads: sortfirst_cache::DEFAULT_THREADS,
            pin_level: None,
        }
    }
}

/// Sort-last settings: compositing, and each unit's brick budget.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SortLast {
    /// Direct send or binary swap, run-length encoding.
    pub options: SortLastOptions,
    /// Each unit's memory for its region's bricks.
    pub memory: UnitMemory,
}

impl From<SortLastOptions> for SortLast {
    fn from(options: SortLastOptions) -> Self {
        Self { options, memory: UnitMemory::default() }
    }
}

/// The brick cache of a sort-last or shadowed unit: its budget and loader threads. The policy
/// is LRU: a sort-last unit's region is static (after the first frame its bricks stay resident
/// when they fit), and a shadowed unit's sweep releases each brick once past it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnitMemory {
    /// Each unit's memory budget for bricks. `None`: no cache for a volume in memory (every
    /// unit holds its bricks); for a store, the memory limit shared among the units.
    pub unit_memory: Option<u64>,
    /// Background threads loading bricks while the unit renders.
    pub loader_threads: usize,
}

impl Default for UnitMemory {
    fn default() -> Self {
        Self { unit_memory: None, loader_threads: sortfirst_cache::DEFAULT_THREADS }
    }
}

/// The light and the slicing of shadowed frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shadows {
    /// The light; `None`: a directional light from above the camera's left shoulder, moving
    /// with the camera.
    pub light: Option<LightKind>,
    /// Light colour.
    pub light_color: [f32; 3],
    /// Light intensity.
    pub light_intensity: f32,
    /// Light every sample receives, shadowed or not.
    pub ambient: f32,
    /// Slice spacing and light buffer.
    pub params: ShadowParams,
    /// How the light plane is balanced among units.
    pub hybrid: HybridParams,
    /// Each unit's memory for its bricks.
    pub memory: UnitMemory,
}

impl Default for Shadows {
    fn default() -> Self {
        Self {
            light: None,
            light_color: [1.0; 3],
            light_intensity: 1.0,
            ambient: 0.15,
            params: ShadowParams::default(),
            hybrid: HybridParams::default(),
            memory: UnitMemory::default(),
        }
    }
}

impl Shadows {
    /// The light of a frame seen by `camera` (in grid space) of `prep`: the given light moved
    /// into grid space, or the default light of the camera.
    pub fn light(&self, camera: &Camera, prep: &Prepared) -> Light {
        let kind = self.light.map(|l| prep.light_in_grid(l)).unwrap_or_else(|| {
            let f = camera.frame(1, 1);
            let dir: Vec3 = (f.forward - 0.6 * f.up + 0.5 * f.right).normalize();
            LightKind::Directional { dir: dir.into() }
        });
        Light { kind, color: self.light_color, intensity: self.light_intensity, ambient: self.ambient }
    }
}

/// Where the units run and how many there are (ignored by [`Distribution::Single`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Units {
    /// Threads, sequential turns, or MPI ranks.
    pub backend: Backend,
    /// How many units (under MPI: the communicator's size).
    pub count: usize,
}

impl Units {
    /// `count` units on `backend`.
    pub fn new(backend: Backend, count: usize) -> Self {
        Self { backend, count }
    }

    /// How many of the units run in this process (one per rank under MPI).
    pub fn here(&self) -> usize {
        if self.backend == Backend::Mpi {
            1
        } else {
            self.count
        }
    }
}

/// One frame at the display unit (the only one under MPI: rank 0).
pub struct Frame {
    /// The frame's position in the list of cameras.
    pub index: usize,
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// RGBA8, row-major from the top, the background composited behind the volume.
    pub rgba: Vec<u8>,
    /// What the units did.
    pub report: Report,
    /// The screen partition of sort-first units.
    pub partition: Option<Partition>,
}

/// What a frame's units did: each distribution's own record.
#[derive(Clone, Debug, Serialize)]
#[serde(untagged)]
pub enum Report {
    /// One process.
    Single(SingleReport),
    /// Sort-first: every unit's stages, with modelled times.
    SortFirst(FrameReport),
    /// Sort-last: every unit's render and compositing.
    SortLast(SortLastReport),
    /// Shadowed: every unit's slicing and compositing.
    Shadows(ShadowReport),
}

impl Report {
    /// The frame's stages, to price its communication with a network model
    /// ([`Report::modelled_ms`]).
    pub fn stages(&self) -> Vec<Stage> {
        match self {
            Report::Single(r) => vec![Stage::compute("render", [r.render_ms])],
            Report::SortFirst(r) => r.stages(),
            Report::SortLast(r) => r.stages(),
            Report::Shadows(r) => frame_stages(&r.units),
        }
    }

    /// The frame time on a cluster whose units compute as measured here and whose messages
    /// cost what `net` says (ms).
    pub fn modelled_ms(&self, net: &NetworkModel) -> f64 {
        stages::modelled_ms(&self.stages(), net)
    }

    /// The wall time of the frame at the display unit (ms).
    pub fn wall_ms(&self) -> f64 {
        match self {
            Report::Single(r) => r.render_ms,
            Report::SortFirst(r) => r.wall_ms,
            Report::SortLast(r) => r.wall_ms,
            Report::Shadows(r) => r.wall_ms,
        }
    }
}

/// A frame of the one-process path.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct SingleReport {
    /// The render's wall time.
    pub render_ms: f64,
    /// Threads of the pool that rendered it.
    pub threads: usize,
    /// Rays, samples and skipping.
    #[serde(skip)]
    pub stats: RenderStats,
}

/// A shadowed frame as the display unit sees it.
#[derive(Clone, Debug, Serialize)]
pub struct ShadowReport {
    /// Every unit's record, in rank order.
    pub units: Vec<UnitStats>,
    /// Wall time of the frame at the display unit (slicing to assembled image).
    pub wall_ms: f64,
}

/// Renders `cameras` of `view` by `distribution` on `units`; `sink` receives each frame, in
/// order, at the display unit. Checks the frame's memory and the settings before any unit
/// starts.
pub fn run_frames(
    prep: &Prepared,
    view: &View,
    cameras: &[Camera],
    distribution: &Distribution,
    units: Units,
    sink: impl FnMut(Frame) -> Result<(), SinkError> + Send,
) -> Result<(), Error> {
    run_frames_kept(prep, view, cameras, distribution, units, &mut KeptUnits::default(), sink)
}

/// [`run_frames`], with each unit's state (partition, last render time, brick cache) taken
/// from `kept` when its last call rendered the same prepared classification, image size,
/// distribution and units, and left there for the next call: a caller rendering one frame
/// per call (a viewer, a script) keeps its caches and its balancing from call to call.
pub fn run_frames_kept(
    prep: &Prepared,
    view: &View,
    cameras: &[Camera],
    distribution: &Distribution,
    units: Units,
    kept: &mut KeptUnits,
    sink: impl FnMut(Frame) -> Result<(), SinkError> + Send,
) -> Result<(), Error> {
    run_frames_on(prep, view, cameras, distribution, units, kept, Host::Start, sink)
}

/// Where a call's units run: started for the call ([`Units::backend`]), or on a communicator
/// they already run on: a session that renders frame after frame inside one run of its units
/// (under `mpirun`, whose MPI is started once per process), each rank calling with its own.
#[derive(Clone, Copy)]
pub enum Host<'c> {
    /// Units started for the call and ended after it.
    Start,
    /// This process's unit of a communicator already running.
    On(&'c dyn Communicator),
}

/// [`run_frames_kept`] on `host`. With [`Host::On`], every unit of the communicator (of
/// `units.count` units) makes the same call; `sink` receives the frames at the display unit.
#[allow(clippy::too_many_arguments)]
pub fn run_frames_on(
    prep: &Prepared,
    view: &View,
    cameras: &[Camera],
    distribution: &Distribution,
    units: Units,
    kept: &mut KeptUnits,
    host: Host,
    sink: impl FnMut(Frame) -> Result<(), SinkError> + Send,
) -> Result<(), Error> {
    sortfirst_cluster::check_units(units.backend, units.count, view.width * view.height)
        .map_err(|e| Error::Unsupported(e.to_string()))?;
    if let Host::On(comm) = host {
        if comm.size() != units.count {
            return Err(Error::Unsupported(format!(
                "{} units asked of a communicator of {}: a session renders on all of its units",
                units.count,
                comm.size()
            )));
        }
        if *distribution == Distribution::Single {
            return Err(Error::Unsupported("a session on units renders on them, not in one process".into()));
        }
    }
    let key = KeptKey {
        classifications: prep.classifications,
        size: (!matches!(distribution, Distribution::SortFirst(_))).then_some((view.width, view.height)),
        distribution: distribution.clone(),
        units,
    };
    if kept.key.as_ref() != Some(&key) {
        *kept = KeptUnits { key: Some(key), states: None };
    }
    let here = units.here();
    view.params.clip.check().map_err(|message| Error::Setting { name: "clip", message })?;
    let lod = view.params.lod_error;
    if !(lod.is_finite() && lod >= 0.0) {
        return Err(Error::Setting { name: "level-of-detail error", message: format!("{lod}: pixels, 0 or more") });
    }
    if lod > 0.0 && !matches!(distribution, Distribution::SortFirst(_)) {
        return Err(Error::Unsupported("levels of detail render on sort-first units (--units N)".into()));
    }
    if lod > 0.0 && prep.source.levels().levels() < 2 {
        return Err(Error::Unsupported(format!(
            "levels of detail need a volume with coarser levels, and {} has one: `sortfirst convert` writes a \
             multiscale store",
            prep.source.describe()
        )));
    }
    let view = &View { params: RenderParams { clip: prep.clip_in_grid(view.params.clip), ..view.params }, ..*view };
    let moved: Vec<Camera>;
    let cameras = if prep.world.is_some() {
        moved = cameras.iter().map(|c| prep.camera_in_grid(c)).collect();
        &moved[..]
    } else {
        cameras
    };
    let result = match distribution {
        Distribution::Single => run_single(prep, view, cameras, sink),
        Distribution::SortFirst(s) => run_sort_first(prep, view, cameras, s, (units, host), kept.slots(here), sink),
        Distribution::SortLast(s) => run_sort_last(prep, view, cameras, s, (units, host), kept.slots(here), sink),
        Distribution::Shadows(s) => run_shadowed(prep, view, cameras, s, (units, host), kept.slots(here), sink),
    };
    if result.is_err() {
        // Units that failed kept nothing; the others' states must not meet fresh ones (every
        // unit computes the same partition from the same previous one).
        *kept = KeptUnits::default();
    }
    result
}

/// Unit states kept between calls of [`run_frames_kept`] (empty: every unit starts afresh).
#[derive(Default)]
pub struct KeptUnits {
    key: Option<KeptKey>,
    /// The distribution's [`Slots`] (of `UnitState`, `SortLastState` or a shadowed unit's cache).
    states: Option<Box<dyn Any + Send>>,
}

impl KeptUnits {
    /// The slots of `n` units with states of type `S`: those kept, or empty ones.
    fn slots<S: Send + 'static>(&mut self, n: usize) -> &Slots<S> {
        if !self.states.as_ref().is_some_and(|s| s.is::<Slots<S>>()) {
            self.states = Some(Box::new(Mutex::new((0..n).map(|_| None).collect::<Vec<Option<S>>>())));
        }
        self.states.as_ref().and_then(|s| s.downcast_ref()).expect("slots of this type, set above")
    }
}

/// What the kept states were made for.
#[derive(PartialEq)]
struct KeptKey {
    classifications: usize,
    /// The image size, but for sort-first units, which fit themselves to a new size
    /// (`UnitState::fit`) and keep their brick caches: a viewer's interactive frames change
    /// size from frame to frame.
    size: Option<(usize, usize)>,
    distribution: Distribution,
    units: Units,
}

/// One slot per unit of this process, each taken by its unit at the start of a call and put
/// back at its end.
type Slots<S> = Mutex<Vec<Option<S>>>;

/// Checks that a frame of `view` on `n` units of `mode`, which takes `bytes` beyond the bricks
/// (each distribution's `frame_bytes`), fits the memory limit.
fn check_frame_memory(view: &View, n: usize, mode: &str, bytes: u64) -> Result<(), Error> {
    let what = format!("a {}x{} frame on {n} unit(s) ({mode})", view.width, view.height);
    sortfirst_volume::memory::check_fits_or(&what, bytes, "render a smaller --size")
        .map_err(|e| Error::Memory(e.into()))
}

fn run_single(
    prep: &Prepared,
    view: &View,
    cameras: &[Camera],
    mut sink: impl FnMut(Frame) -> Result<(), SinkError>,
) -> Result<(), Error> {
    let Some(bricked) = prep.in_memory() else {
        return Err(Error::Unsupported("a brick store renders on units: use sort-first".into()));
    };
    check_frame_memory(view, 1, "one process", Image::frame_bytes(view.width, view.height))?;
    for (index, camera) in cameras.iter().enumerate() {
        let t = Instant::now();
        let frame = camera.frame(view.width, view.height);
        let (image, stats) = render(bricked, &prep.visibility, &prep.classifier, &frame, &view.params);
        let render_ms = t.elapsed().as_secs_f64() * 1e3;
        let report = SingleReport { render_ms, threads: rayon::current_num_threads(), stats };
        let frame = Frame {
            index,
            width: view.width,
            height: view.height,
            rgba: image.to_rgba8(),
            report: Report::Single(report),
            partition: None,
        };
        sink(frame).map_err(Error::Sink)?;
    }
    Ok(())
}

fn run_sort_first(
    prep: &Prepared,
    view: &View,
    cameras: &[Camera],
    s: &SortFirst,
    (units, host): (Units, Host),
    kept: &Slots<UnitState>,
    sink: impl FnMut(Frame) -> Result<(), SinkError> + Send,
) -> Result<(), Error> {
    let (width, height) = (view.width, view.height);
    let scene = scene(prep, view);
    if s.frame.occlusion_chunks == Some(0) {
        return Err(Error::Setting { name: "occlusion culling chunks", message: "0: must be at least 1".into() });
    }
    let cache = cache_config(prep, s.cache.unit_memory, s.cache.policy, s.cache.loader_threads, units.count)?;
    if s.cache.pin_level.is_some() && cache.is_none() {
        return Err(Error::Unsupported(
            "a pinned level is held beside a unit's brick cache: render a multiscale store, or give the units a memory \
             budget"
                .into(),
        ));
    }
    let resumable = cache.is_some() || s.frame.occlusion_chunks.is_some();
    check_frame_memory(view, units.count, "sort-first", sortfirst_cluster::frame_bytes(width, height, resumable))?;
    let start = |comm: &dyn Communicator| {
        Ok(match cache {
            Some(c) => match s.cache.pin_level {
                Some(level) => {
                    UnitState::with_pinned_level(comm.size(), width, height, &prep.source, &prep.visibility, c, level)?
                }
                None => UnitState::with_cache(comm.size(), width, height, &prep.source, c),
            },
            None => UnitState::new(comm.size(), width, height),
        })
    };
    let frame = |comm: &dyn Communicator, state: &mut UnitState, camera: &Camera| {
        // A unit kept from frames of another size keeps its bricks.
        state.fit(comm.size(), width, height);
        let Some(mut out) = sortfirst_cluster::render_frame(comm, &scene, camera, state, &s.frame)? else {
            return Ok(None);
        };
        if s.show_partition {
            draw_partition(&mut out.image, width, &out.partition);
        }
        Ok(Some(Rendered { rgba: out.image, report: Report::SortFirst(out.report), partition: Some(out.partition) }))
    };
    on_units((units, host), "sort-first", view, cameras, kept, start, frame, sink)
}

/// What every unit of a frame of `view` renders.
fn scene<'a>(prep: &'a Prepared, view: &View) -> Scene<'a> {
    Scene {
        volume: &prep.source,
        visibility: &prep.visibility,
        classifier: &prep.classifier,
        params: view.params,
        width: view.width,
        height: view.height,
    }
}

/// The display unit's share of a frame on units.
struct Rendered {
    rgba: Vec<u8>,
    report: Report,
    partition: Option<Partition>,
}

/// Runs `cameras` on `units`: each unit takes its state from its slot of `kept` or starts one
/// with `start`, renders each camera with `frame`, which gives the image at the display unit
/// (`sink` receives them), and puts its state back when every frame succeeded.
#[allow(clippy::too_many_arguments)]
fn on_units<S: Send>(
    (units, host): (Units, Host),
    what: &'static str,
    view: &View,
    cameras: &[Camera],
    kept: &Slots<S>,
    start: impl Fn(&dyn Communicator) -> Result<S, ClusterError> + Sync,
    frame: impl Fn(&dyn Communicator, &mut S, &Camera) -> Result<Option<Rendered>, ClusterError> + Sync,
    sink: impl FnMut(Frame) -> Result<(), SinkError> + Send,
) -> Result<(), Error> {
    let sink = Mutex::new(sink);
    // Under MPI this process holds one unit, whatever its rank.
    let slot = |comm: &dyn Communicator| if units.backend == Backend::Mpi { 0 } else { comm.rank() };
    let unit = |comm: &dyn Communicator| {
        let taken = kept.lock().expect("kept states lock")[slot(comm)].take();
        let mut state = match taken {
            Some(state) => state,
            None => start(comm)?,
        };
        for (index, camera) in cameras.iter().enumerate() {
            if let Some(r) = frame(comm, &mut state, camera)? {
                let (width, height) = (view.width, view.height);
                let frame = Frame { index, width, height, rgba: r.rgba, report: r.report, partition: r.partition };
                let mut sink = sink.lock().expect("sink lock");
                (*sink)(frame).map_err(|e| ClusterError::Sink(e.to_string()))?;
            }
        }
        kept.lock().expect("kept states lock")[slot(comm)] = Some(state);
        Ok(())
    };
    match host {
        Host::Start => run_units(units.backend, units.count, unit),
        Host::On(comm) => unit(comm),
    }
    .map_err(|source| Error::Units { what, units: units.count, backend: units.backend, source: source.into() })
}

/// Each unit's cache, if it has one: with a unit memory budget, or for a brick store (then the
/// memory limit divided among the `n` units). The budget must hold the largest brick.
fn cache_config(
    prep: &Prepared,
    unit_memory: Option<u64>,
    policy: Policy,
    loader_threads: usize,
    n: usize,
) -> Result<Option<CacheConfig>, Error> {
    let budget = match unit_memory {
        Some(b) => b,
        None if prep.is_store() => sortfirst_volume::memory::limit_bytes() / n.max(1) as u64,
        None => return Ok(None),
    };
    let largest = prep.source.largest_brick_bytes();
    if budget < largest as u64 {
        return Err(Error::Setting {
            name: "unit memory",
            message: format!(
                "{}: smaller than one brick ({}); give at least that, or use smaller bricks",
                human_bytes(budget),
                human_bytes(largest as u64)
            ),
        });
    }
    let budget = Budget::bytes(usize::try_from(budget).unwrap_or(usize::MAX));
    Ok(Some(CacheConfig::new(budget, policy).with_threads(loader_threads)))
}

fn run_sort_last(
    prep: &Prepared,
    view: &View,
    cameras: &[Camera],
    s: &SortLast,
    (units, host): (Units, Host),
    kept: &Slots<SortLastState>,
    sink: impl FnMut(Frame) -> Result<(), SinkError> + Send,
) -> Result<(), Error> {
    let (width, height) = (view.width, view.height);
    let opts = &s.options;
    let scene = scene(prep, view);
    let cache = cache_config(prep, s.memory.unit_memory, Policy::Lru, s.memory.loader_threads, units.count)?;
    let bytes = sortfirst_sortlast::sort_last_frame_bytes(width, height, units.here(), cache.is_some());
    check_frame_memory(view, units.count, "sort-last", bytes)?;
    let start = |comm: &dyn Communicator| {
        match cache {
            Some(c) => SortLastState::with_cache(&scene, comm.size(), comm.rank(), c),
            None => SortLastState::new(&scene, comm.size(), comm.rank()),
        }
        .map_err(sort_last_error)
    };
    let frame = |comm: &dyn Communicator, state: &mut SortLastState, camera: &Camera| {
        let out = render_frame_sort_last(comm, &scene, state, camera, opts).map_err(sort_last_error)?;
        Ok(out.map(|out| Rendered { rgba: out.image, report: Report::SortLast(out.report), partition: None }))
    };
    on_units((units, host), "sort-last", view, cameras, kept, start, frame, sink)
}

fn sort_last_error(e: SortLastError) -> ClusterError {
    match e {
        SortLastError::Comm(c) => ClusterError::Comm(c),
        e => ClusterError::Config(format!("sort-last frame: {e}")),
    }
}

fn run_shadowed(
    prep: &Prepared,
    view: &View,
    cameras: &[Camera],
    s: &Shadows,
    (units, host): (Units, Host),
    kept: &Slots<Option<SourceCache>>,
    sink: impl FnMut(Frame) -> Result<(), SinkError> + Send,
) -> Result<(), Error> {
    if view.params.shading.is_some() {
        return Err(Error::Unsupported(
            "shadowed frames are lit by their light (half-angle slicing); gradient shading is for ray casting".into(),
        ));
    }
    let (width, height) = (view.width, view.height);
    let bytes = sortfirst_shadows::shadow_frame_bytes(width, height, units.here(), s.params.light_resolution);
    check_frame_memory(view, units.count, "shadows", bytes)?;
    let cache = cache_config(prep, s.memory.unit_memory, Policy::Lru, s.memory.loader_threads, units.count)?;
    let start = |_: &dyn Communicator| Ok(cache.map(|c| prep.source.cache(c)));
    let frame = |comm: &dyn Communicator, cache: &mut Option<SourceCache>, camera: &Camera| {
        let t = Instant::now();
        let frame = camera.frame(width, height);
        let light = s.light(camera, prep);
        let (vis, cls) = (&prep.visibility, &prep.classifier);
        let params = ShadowParams { clip: view.params.clip, ..s.params };
        let out = match (cache.as_mut(), prep.in_memory()) {
            (Some(cache), _) => {
                render_shadowed_unit_cached(comm, &prep.source, cache, vis, cls, &frame, &light, &params, &s.hybrid)
            }
            (None, Some(bricked)) => render_shadowed_unit(comm, bricked, vis, cls, &frame, &light, &params, &s.hybrid),
            (None, None) => {
                return Err(ClusterError::Config("a brick store renders through a unit memory budget".into()))
            }
        }
        .map_err(shadow_error)?;
        let records = gather_records(comm, &out.stats).map_err(ClusterError::from)?;
        let (Some(image), Some(units)) = (out.image, records) else { return Ok(None) };
        let report = ShadowReport { units, wall_ms: t.elapsed().as_secs_f64() * 1e3 };
        let rgba = over_background(&image, view.params.background);
        Ok(Some(Rendered { rgba, report: Report::Shadows(report), partition: None }))
    };
    on_units((units, host), "shadows", view, cameras, kept, start, frame, sink)
}

/// The shadowed image (premultiplied, transparent where no volume is) over `background`, as
/// RGBA8: what the ray caster does when a ray ends (the colour over the background, the alpha
/// kept).
fn over_background(image: &Image, background: [f32; 3]) -> Vec<u8> {
    let back = [background[0], background[1], background[2], 0.0];
    image.pixels.iter().flat_map(|&p| sortfirst_composite::to_rgba8(over(p, back))).collect()
}

fn shadow_error(e: ShadowError) -> ClusterError {
    match e {
        ShadowError::Comm(c) => ClusterError::Comm(c),
        e => ClusterError::Config(format!("shadowed frame: {e}")),
    }
}
