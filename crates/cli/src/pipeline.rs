//! What the commands share: the flags of how a volume is looked at, resolving a transfer
//! function and a camera from them, and the checks of sizes and thread counts. Opening and
//! preparing volumes is the library's (`sortfirst::prepare`); the parsers of a transfer
//! function and an image size are the benchmarks' too (`sortfirst_bench::flags`).

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use sortfirst::prepare::default_camera;
use sortfirst::volume::Space;
use sortfirst::{PrepareOptions, DEFAULT_BRICK_SIZE};
use sortfirst_render::{Clip, RenderParams, Shading};
use sortfirst_scene::{Camera, TransferFunction};
use std::path::Path;

pub use sortfirst_bench::flags::{parse_size, transfer_function};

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

/// The camera of `--camera FILE`, or the default view: the whole volume from the front right,
/// z up, 30° view angle.
pub fn camera(path: Option<&Path>, volume_bounds: ([f32; 3], [f32; 3])) -> Result<Camera> {
    match path {
        Some(p) => Camera::from_json_file(p).with_context(|| format!("reading camera {}", p.display())),
        None => Ok(default_camera(volume_bounds)),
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
    #[arg(long, value_enum, default_value = "on")]
    pub culling: Switch,
    /// Background colour r,g,b in [0, 1].
    #[arg(long, value_parser = parse_rgb, default_value = "0,0,0")]
    pub background: [f32; 3],
    /// Which volume of a 4-D file (a series along time) to render, from 0.
    #[arg(long)]
    pub time: Option<usize>,
    /// The space --camera, camera paths and --light are in: `world`, the scanner's frame
    /// (RAS millimetres) where the file's orientation puts the volume, or `index`, its
    /// axis-aligned grid (origin + index × spacing) whatever its orientation.
    #[arg(long, value_enum, default_value = "world")]
    pub space: Space,
    /// Crop box X0,X1,Y0,Y1,Z0,Z1: fractions (0 to 1) of the volume's extent along each of
    /// its index axes; only samples inside are shown (and, with --shadows, cast shadows).
    #[arg(long, value_parser = parse_crop, value_name = "X0,X1,Y0,Y1,Z0,Z1")]
    pub crop: Option<[[f32; 3]; 2]>,
    /// Clip plane PX,PY,PZ,NX,NY,NZ: a point and a normal (in --space); the side the normal
    /// points to is shown (and, with --shadows, casts shadows).
    #[arg(long, value_parser = parse_plane, value_name = "PX,PY,PZ,NX,NY,NZ")]
    pub clip_plane: Option<[[f32; 3]; 2]>,
    /// Which series of a DICOM directory or DICOMDIR to render: its SeriesInstanceUID or
    /// SeriesNumber (`sortfirst info` lists them).
    #[arg(long, value_name = "UID|NUMBER")]
    pub series: Option<String>,
    /// Levels of detail (a multiscale store, on sort-first units): each brick at the coarsest
    /// level whose voxels project to at most this many pixels; 0 renders every brick at the
    /// finest level.
    #[arg(long, default_value_t = 0.0, value_parser = parse_lod_error, value_name = "PIXELS")]
    pub lod_error: f32,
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
            culling: self.culling.is_on(),
            time: self.time,
            space: self.space,
            series: self.series.clone(),
        }
    }

    pub fn render_params(&self) -> RenderParams {
        RenderParams {
            ert_threshold: self.ert,
            shading: self.shade.then(Shading::default),
            background: self.background,
            clip: Clip { crop: self.crop, plane: self.clip_plane },
            lod_error: self.lod_error,
            ..RenderParams::default()
        }
    }
}

/// The value of an on/off flag.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Switch {
    On,
    Off,
}

impl Switch {
    pub fn is_on(self) -> bool {
        self == Switch::On
    }
}

/// An `--ert` threshold: a number in (0, 1].
pub fn parse_ert(s: &str) -> Result<f32, String> {
    match s.trim().parse::<f32>() {
        Ok(v) if v > 0.0 && v <= 1.0 => Ok(v),
        _ => Err(format!("`{s}`: expected an opacity in (0, 1], e.g. 0.99 (1 disables early ray termination)")),
    }
}

/// Six comma-separated numbers.
fn six(s: &str) -> Result<[f32; 6], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|p| p.trim().parse::<f32>().map_err(|_| format!("`{p}` is not a number")))
        .collect::<Result<_, _>>()?;
    v.try_into().map_err(|v: Vec<f32>| format!("`{s}`: expected six numbers, found {}", v.len()))
}

/// `--crop X0,X1,Y0,Y1,Z0,Z1`, checked as the renderer checks it.
pub fn parse_lod_error(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("{s}: pixels, a number 0 or more (0: the finest level everywhere)")),
    }
}

pub fn parse_crop(s: &str) -> Result<[[f32; 3]; 2], String> {
    let [x0, x1, y0, y1, z0, z1] = six(s)?;
    let crop = [[x0, y0, z0], [x1, y1, z1]];
    Clip { crop: Some(crop), plane: None }.check()?;
    Ok(crop)
}

/// `--clip-plane PX,PY,PZ,NX,NY,NZ`, checked as the renderer checks it.
pub fn parse_plane(s: &str) -> Result<[[f32; 3]; 2], String> {
    let [px, py, pz, nx, ny, nz] = six(s)?;
    let plane = [[px, py, pz], [nx, ny, nz]];
    Clip { crop: None, plane: Some(plane) }.check()?;
    Ok(plane)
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
