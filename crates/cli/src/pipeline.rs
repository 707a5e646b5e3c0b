//! What the commands share: resolving a transfer function and a camera from the command line,
//! and preparing a volume for rendering (bricks, classifier, visibility) with its timings.

use anyhow::{bail, Context, Result};
use clap::Args;
use sortfirst_cluster::VolumeSource;
use sortfirst_render::{Classifier, Visibility};
use sortfirst_render::{RenderParams, Shading};
use sortfirst_scene::{Camera, TransferFunction};
use sortfirst_store::{BrickStore, ZarrInput};
use sortfirst_volume::bricks::BinMapping;
use sortfirst_volume::{formats, BrickSource, BrickedVolume, Volume, VolumeHeader};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Default brick edge in cells: as fast as 64 and faster than 16 on the VTK comparison view
/// (docs/benchmarks.md), with finer culling and less data shared between units' frusta.
pub const DEFAULT_BRICK_SIZE: usize = 32;

/// The most threads a thread flag may ask for, as a multiple of the machine's cores: enough to
/// oversubscribe on purpose, not so many that a typo starts thousands of threads.
pub const THREADS_PER_CORE: usize = 8;

/// Checks a thread count (`--threads`, `--loader-threads`) against [`THREADS_PER_CORE`] times
/// the cores of this machine.
pub fn check_thread_count(flag: &str, n: usize) -> Result<()> {
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let max = THREADS_PER_CORE * cores;
    if n > max {
        bail!("{flag} {n}: at most {max} ({THREADS_PER_CORE} per core, {cores} cores here)");
    }
    Ok(())
}

/// A transfer function from a preset file (`--tf FILE [--preset NAME]`) or a built-in name.
pub fn transfer_function(tf: &str, preset: Option<&str>) -> Result<TransferFunction> {
    let path = Path::new(tf);
    if path.exists() {
        return TransferFunction::from_json_file(path, preset)
            .with_context(|| format!("reading transfer function {tf}"));
    }
    if let Some(t) = TransferFunction::builtin(tf) {
        if let Some(p) = preset.filter(|p| *p != tf) {
            bail!("--preset {p}: --preset picks a preset inside a --tf file; `{tf}` is a built-in preset, not a file");
        }
        return Ok(t);
    }
    bail!(
        "--tf {tf}: no such file, and not a built-in preset (built-ins: {})",
        TransferFunction::builtin_names().join(", ")
    )
}

/// The camera of `--camera FILE`, or the default view: the whole volume from the front right,
/// z up, 30° view angle.
pub fn camera(path: Option<&Path>, volume_bounds: ([f32; 3], [f32; 3])) -> Result<Camera> {
    match path {
        Some(p) => Camera::from_json_file(p).with_context(|| format!("reading camera {}", p.display())),
        None => Ok(Camera::looking_at_box(volume_bounds.0, volume_bounds.1, [0.6, 1.0, 0.35], [0.0, 0.0, 1.0], 30.0)),
    }
}

/// How a volume is looked at and rendered: the flags `render` and `animate` share.
#[derive(Args)]
pub struct LookArgs {
    /// Transfer function: a ParaView preset JSON file, or a built-in name (ct-bone, ct-skin,
    /// mri-brain, cloud, grey-ramp).
    #[arg(long)]
    pub tf: String,
    /// Preset name inside the --tf file (default: the first).
    #[arg(long)]
    pub preset: Option<String>,
    #[arg(long, default_value_t = DEFAULT_BRICK_SIZE)]
    pub brick_size: usize,
    /// World distance between samples (default: half the smallest spacing).
    #[arg(long)]
    pub sample_distance: Option<f32>,
    /// Opacity unit distance (default: the smallest spacing).
    #[arg(long)]
    pub unit_distance: Option<f32>,
    /// Blinn–Phong shading from gradients (headlight).
    #[arg(long)]
    pub shade: bool,
    /// Early ray termination threshold in (0, 1]: a ray stops once its opacity reaches it; 1
    /// disables it.
    #[arg(long, default_value_t = sortfirst_render::DEFAULT_ERT_THRESHOLD, value_parser = parse_ert)]
    pub ert: f32,
    /// Skip empty bricks and macrocells (never changes the image).
    #[arg(long, default_value = "on", value_parser = ["on", "off"])]
    pub culling: String,
    /// Background colour r,g,b in [0, 1].
    #[arg(long, value_parser = parse_rgb, default_value = "0,0,0")]
    pub background: [f32; 3],
}

impl LookArgs {
    pub fn transfer_function(&self) -> Result<TransferFunction> {
        transfer_function(&self.tf, self.preset.as_deref())
    }

    pub fn prepare_options(&self) -> PrepareOptions {
        PrepareOptions {
            brick_size: self.brick_size,
            sample_distance: self.sample_distance,
            unit_distance: self.unit_distance,
            culling: self.culling == "on",
        }
    }

    pub fn render_params(&self) -> RenderParams {
        RenderParams {
            ert_threshold: self.ert,
            shading: self.shade.then(Shading::default),
            background: self.background,
            ..RenderParams::default()
        }
    }
}

/// An `--ert` threshold: a number in (0, 1].
pub fn parse_ert(s: &str) -> Result<f32, String> {
    match s.trim().parse::<f32>() {
        Ok(v) if v > 0.0 && v <= 1.0 => Ok(v),
        _ => Err(format!("`{s}`: expected an opacity in (0, 1], e.g. 0.99 (1 disables early ray termination)")),
    }
}

pub fn parse_rgb(s: &str) -> Result<[f32; 3], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|p| p.trim().parse::<f32>().map_err(|_| format!("`{p}` is not a number")))
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [r, g, b] if v.iter().all(|c| (0.0..=1.0).contains(c)) => Ok([*r, *g, *b]),
        _ => Err(format!("`{s}`: expected three numbers in [0, 1]")),
    }
}

/// Parses `WxH`.
pub fn parse_size(s: &str) -> Result<(usize, usize)> {
    let (w, h) =
        s.split_once(['x', 'X']).with_context(|| format!("--size {s}: expected WIDTHxHEIGHT, e.g. 1024x1024"))?;
    let w: usize = w.trim().parse().with_context(|| format!("--size {s}: bad width"))?;
    let h: usize = h.trim().parse().with_context(|| format!("--size {s}: bad height"))?;
    if w == 0 || h == 0 || w > 32768 || h > 32768 {
        bail!("--size {s}: width and height must be between 1 and 32768");
    }
    Ok((w, h))
}

/// A volume ready to render for one transfer function and sample distance: in memory
/// (bricked) or a brick store read brick by brick.
pub struct Prepared {
    pub source: VolumeSource,
    pub header: VolumeHeader,
    pub classifier: Classifier,
    pub visibility: Visibility,
    /// Reading the input (0 for a store: its bricks are read as units need them), bricking,
    /// and classifying.
    pub load_time: Duration,
    pub brick_time: Duration,
    pub classify_time: Duration,
}

impl Prepared {
    /// The bricked volume of a [`prepare`]d volume. Commands that need the whole volume in
    /// memory (benchmarks, the single-process path) only prepare volumes, never stores.
    pub fn bricked(&self) -> &BrickedVolume {
        self.source.in_memory().expect("a volume prepared in memory")
    }

    /// The world box of the volume.
    pub fn world_bounds(&self) -> ([f32; 3], [f32; 3]) {
        world_bounds(&self.header)
    }

    pub fn is_store(&self) -> bool {
        self.source.in_memory().is_none()
    }
}

/// The world box of a volume with this header.
pub fn world_bounds(h: &VolumeHeader) -> ([f32; 3], [f32; 3]) {
    (h.origin, std::array::from_fn(|a| h.origin[a] + (h.dims[a] as f32 - 1.0) * h.spacing[a]))
}

/// Settings for [`prepare`].
pub struct PrepareOptions {
    pub brick_size: usize,
    /// World distance between samples; default half the smallest spacing.
    pub sample_distance: Option<f32>,
    /// Opacity unit distance; default the smallest spacing.
    pub unit_distance: Option<f32>,
    /// Empty-space skipping by bricks and macrocells.
    pub culling: bool,
}

impl Default for PrepareOptions {
    fn default() -> Self {
        Self { brick_size: DEFAULT_BRICK_SIZE, sample_distance: None, unit_distance: None, culling: true }
    }
}

/// Whether `path` is a brick store (a Zarr array directory, as `sortfirst convert` writes), or
/// meant as one: any directory (volume files are files), so that opening it says what is
/// missing rather than "Is a directory".
pub fn is_store(path: &Path) -> bool {
    path.is_dir() || path.extension().is_some_and(|e| e.eq_ignore_ascii_case("zarr"))
}

/// The header of a volume file, a brick store or a plain Zarr v3 array, reading no sample.
pub fn read_header(path: &Path) -> Result<VolumeHeader> {
    if is_store(path) {
        let input = ZarrInput::open(path).with_context(|| format!("opening the Zarr array {}", path.display()))?;
        return Ok(input.header());
    }
    formats::read_header(path).with_context(|| format!("reading {}", path.display()))
}

/// Opens `path` (a volume file, read whole, or a brick store, opened) and prepares it for `tf`.
pub fn open(path: &Path, tf: &TransferFunction, opts: &PrepareOptions) -> Result<Prepared> {
    if is_store(path) {
        return prepare_store(path, tf, opts);
    }
    let t = Instant::now();
    let vol = formats::read_volume(path).with_context(|| format!("reading {}", path.display()))?;
    let load_time = t.elapsed();
    Ok(Prepared { load_time, ..prepare(&vol, tf, opts)? })
}

/// [`open`], but every brick of a brick store is read into memory (after checking the bricks fit the
/// memory limit; the volume is never whole and unbricked): for renderers that hold every brick, sort-last and the shadowed one.
pub fn open_in_memory(path: &Path, tf: &TransferFunction, opts: &PrepareOptions) -> Result<Prepared> {
    if !is_store(path) {
        return open(path, tf, opts);
    }
    let t = Instant::now();
    let (bricked, header) = read_store_bricked(path)?;
    let load_time = t.elapsed();
    Ok(Prepared { load_time, ..prepare_bricked(Arc::new(bricked), header, tf, opts, Duration::ZERO)? })
}

/// Every brick of the store at `path` in memory, and its header (the store's brick size).
pub fn read_store_bricked(path: &Path) -> Result<(BrickedVolume, VolumeHeader)> {
    let store = BrickStore::open(path).with_context(|| format!("opening the brick store {}", path.display()))?;
    let bricked = store.read_bricked().with_context(|| format!("reading every brick of {}", path.display()))?;
    Ok((bricked, store.header()))
}

/// Bricks `volume` and classifies the bricks for `tf`.
pub fn prepare(volume: &Volume, tf: &TransferFunction, opts: &PrepareOptions) -> Result<Prepared> {
    let t = Instant::now();
    let bricked = BrickedVolume::from_volume(volume, opts.brick_size).context("bricking the volume")?;
    prepare_bricked(Arc::new(bricked), volume.header(), tf, opts, t.elapsed())
}

/// Classifies the bricks of `bricked` (the volume of `header`, bricked in `brick_time`) for `tf`.
pub fn prepare_bricked(
    bricked: Arc<BrickedVolume>,
    header: VolumeHeader,
    tf: &TransferFunction,
    opts: &PrepareOptions,
    brick_time: Duration,
) -> Result<Prepared> {
    let t = Instant::now();
    let m = bricked.mapping();
    let classifier = classifier_for(&header, [m.min, m.max], m, tf, opts)?;
    let visibility = if opts.culling {
        Visibility::classify(&bricked, &classifier)
    } else {
        Visibility::all(bricked.bricks().len())
    };
    Ok(Prepared {
        source: VolumeSource::memory(bricked),
        header,
        classifier,
        visibility,
        load_time: Duration::ZERO,
        brick_time,
        classify_time: t.elapsed(),
    })
}

/// Opens the brick store at `path` and classifies its bricks for `tf` from the bin masks in its
/// metadata (no brick is read). Its brick size is the one it was converted with.
pub fn prepare_store(path: &Path, tf: &TransferFunction, opts: &PrepareOptions) -> Result<Prepared> {
    let t = Instant::now();
    // The store's decoded-chunk cache (shared by the units of a process, outside their
    // budgets): a brick's ghost layer comes from its neighbours' chunks, so loading neighbours
    // one after another decodes each chunk once rather than up to 27 times.
    let store = BrickStore::open(path).with_context(|| format!("opening the brick store {}", path.display()))?;
    let header = store.header();
    let source = VolumeSource::store(Arc::new(store));
    let classifier = classifier_for(&header, source_range(&source, path)?, &source.mapping(), tf, opts)?;
    let n = source.grid().n_bricks();
    let visibility = if opts.culling { Visibility::from_bins(source.bins(), &classifier) } else { Visibility::all(n) };
    Ok(Prepared {
        source,
        header,
        classifier,
        visibility,
        load_time: Duration::ZERO,
        brick_time: Duration::ZERO,
        classify_time: t.elapsed(),
    })
}

/// The stored value range of a store (the range its bins map).
fn source_range(source: &VolumeSource, path: &Path) -> Result<[f32; 2]> {
    let m = source.mapping();
    sortfirst_volume::volume::check_renderable_range([m.min, m.max])
        .with_context(|| format!("{}: the store's value range", path.display()))?;
    Ok([m.min, m.max])
}

/// The classifier of `tf` for a volume with `header` and stored value `range`, bricked with
/// bin `mapping`.
pub fn classifier_for(
    header: &VolumeHeader,
    range: [f32; 2],
    mapping: &BinMapping,
    tf: &TransferFunction,
    opts: &PrepareOptions,
) -> Result<Classifier> {
    let min_spacing = header.spacing.iter().copied().fold(f32::INFINITY, f32::min);
    let dt = opts.sample_distance.unwrap_or(min_spacing * 0.5);
    let unit = opts.unit_distance.unwrap_or(min_spacing);
    if !(dt.is_finite() && dt > 0.0) {
        bail!("--sample-distance {dt}: must be positive");
    }
    if !(unit.is_finite() && unit > 0.0) {
        bail!("opacity unit distance {unit}: must be positive");
    }
    let steps = header.dims.iter().map(|&d| d as f32).fold(0.0, f32::max) * min_spacing / dt;
    if steps > 1e6 {
        bail!("--sample-distance {dt}: over a million samples per ray; use a larger distance");
    }
    Ok(Classifier::new(tf, range, header.value_scale, mapping, dt, unit))
}

/// Checks that a `(width, height)` frame on `n` units of `mode`, which takes `bytes` beyond the
/// bricks (each distribution's `frame_bytes`), fits the memory limit, before any unit starts.
pub fn check_frame_memory((width, height): (usize, usize), n: usize, mode: &str, bytes: u64) -> Result<()> {
    let what = format!("a {width}x{height} frame on {n} unit(s) ({mode})");
    sortfirst_volume::memory::check_fits_or(&what, bytes, "render a smaller --size")?;
    Ok(())
}

/// Milliseconds of a duration, for reports.
pub fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}
