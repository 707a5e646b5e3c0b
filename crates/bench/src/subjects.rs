//! What the benchmarks look at: the MRI head (as stored or resampled), their two transfer
//! functions, and the camera paths around a volume.

use anyhow::{Context, Result};
use sortfirst::prepare::default_camera;
use sortfirst_scene::camera_path::CameraPath;
use sortfirst_scene::{Camera, TransferFunction};
use sortfirst_volume::{formats, Volume};
use std::path::{Path, PathBuf};

/// Where the MRI head is looked for when no path is given: `$SORTFIRST_TEST_DATA`, then
/// `data/`.
pub fn find_head(explicit: Option<&Path>) -> Result<PathBuf> {
    if let Some(p) = explicit {
        return Ok(p.to_path_buf());
    }
    let name = "mni152_t1_1mm.nii.gz";
    let mut candidates = Vec::new();
    if let Some(dir) = std::env::var_os("SORTFIRST_TEST_DATA") {
        candidates.push(PathBuf::from(dir).join(name));
    }
    candidates.push(PathBuf::from("data").join(name));
    candidates.into_iter().find(|p| p.exists()).with_context(|| {
        format!(
            "the MRI head {name} was not found: pass --head, set SORTFIRST_TEST_DATA, or run scripts/fetch-mri-head.sh"
        )
    })
}

/// The MRI head (see [`find_head`]) as stored, on its grid (its orientation dropped: the
/// benchmarks' views are set in grid space, so that their figures stay comparable), and its
/// path.
pub fn read_head(explicit: Option<&Path>) -> Result<(Volume, PathBuf)> {
    let path = find_head(explicit)?;
    let head = formats::read_volume(&path).with_context(|| format!("reading {}", path.display()))?;
    Ok((head.with_affine(None)?, path))
}

/// The MRI head resampled: the flags `--head` and `--head-dims` of the benchmarks.
#[derive(clap::Args, Clone, Debug)]
pub struct UpsampledHead {
    /// The MRI head (default: $SORTFIRST_TEST_DATA/mni152_t1_1mm.nii.gz, then data/).
    #[arg(long = "head", value_name = "HEAD")]
    pub path: Option<PathBuf>,
    /// The head is upsampled so its longest axis has this many samples.
    #[arg(long = "head-dims", value_name = "HEAD_DIMS", default_value_t = 512)]
    pub dims: usize,
}

impl UpsampledHead {
    /// Refuses a head of fewer than 2 samples along its longest axis.
    pub fn check(&self) -> Result<()> {
        if self.dims < 2 {
            anyhow::bail!("--head-dims {}: give at least 2 samples", self.dims);
        }
        Ok(())
    }

    /// The head, read and resampled.
    pub fn volume(&self) -> Result<Volume> {
        upsampled_head(self.path.as_deref(), self.dims)
    }
}

/// The MRI head (see [`find_head`]) resampled so its longest axis has `longest` samples.
pub fn upsampled_head(explicit: Option<&Path>, longest: usize) -> Result<Volume> {
    let (head, _) = read_head(explicit)?;
    let f = longest as f32 / *head.dims().iter().max().expect("3 dims") as f32;
    Ok(sortfirst_volume::resample::resample(&head, head.dims().map(|d| (d as f32 * f).round() as usize))?)
}

/// The benchmarks' two transfer functions for u8 data 0..255 (`--tfs low,high`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BenchTf {
    /// Ten times more transparent than `high` (opacity 0 at 40 to 0.08 at 255).
    Low,
    /// The grey ramp of the VTK comparison (opacity 0 at 40 to 0.8 at 255).
    High,
}

impl BenchTf {
    /// Both, in the order the reports list them.
    pub const ALL: [BenchTf; 2] = [BenchTf::Low, BenchTf::High];

    /// The name the flags and reports use.
    pub fn name(self) -> &'static str {
        match self {
            BenchTf::Low => "low",
            BenchTf::High => "high",
        }
    }

    /// The transfer function.
    pub fn transfer_function(self) -> Result<TransferFunction> {
        match self {
            BenchTf::High => TransferFunction::builtin("grey-ramp").context("built-in grey-ramp"),
            BenchTf::Low => {
                let text = r#"{"Name":"low","RGBPoints":[0,0,0,0, 255,1,1,1],"Points":[0,0,0.5,0, 40,0,0.5,0, 255,0.08,0.5,0]}"#;
                Ok(TransferFunction::from_json_str(text, None, Path::new("bench low-opacity preset"))?)
            }
        }
    }
}

impl std::str::FromStr for BenchTf {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        BenchTf::ALL
            .into_iter()
            .find(|t| t.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| format!("`{s}`: expected low or high"))
    }
}

/// The named transfer functions of `tfs`, in the order given (`flag` names the list in the
/// error of an empty one).
pub fn transfer_functions(tfs: &[BenchTf], flag: &str) -> Result<Vec<(&'static str, TransferFunction)>> {
    if tfs.is_empty() {
        anyhow::bail!("{flag}: name at least one transfer function (low, high)");
    }
    tfs.iter().map(|t| Ok((t.name(), t.transfer_function()?))).collect()
}

/// The names of `tfs` as a flag value (`low,high`).
pub fn tf_names(tfs: &[BenchTf]) -> String {
    tfs.iter().map(|t| t.name()).collect::<Vec<_>>().join(",")
}

/// `n` views of a rotation around the world box: the default view (front right, z up, 30°,
/// the volume's bounding sphere filling the image) turned by `step` degrees of azimuth each
/// (`None`: 360°/n, once around).
pub fn rotation(bounds: ([f32; 3], [f32; 3]), n: usize, step: Option<f32>) -> Vec<Camera> {
    CameraPath::orbit(&default_camera(bounds), rotation_step(n, step), n).frames(n)
}

/// Degrees between the views of [`rotation`].
pub fn rotation_step(n: usize, step: Option<f32>) -> f32 {
    step.unwrap_or(360.0 / n.max(1) as f32)
}

/// `n` frames of the generated exploration path around the world box `(lo, hi)`.
pub fn exploration(bounds: ([f32; 3], [f32; 3]), n: usize) -> Vec<Camera> {
    exploration_path(bounds, n).frames(n)
}

/// The generated exploration path of `n` frames around the world box `(lo, hi)` (rotation,
/// panning, zooming; `sortfirst animate --explore N`).
pub fn exploration_path((lo, hi): ([f32; 3], [f32; 3]), n: usize) -> CameraPath {
    let centre: [f32; 3] = std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]));
    let radius = (0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f32>().sqrt() * 0.5;
    CameraPath::exploration(centre, radius, n)
}
