//! `sortfirst path VOLUME|STORE (--explore N | --orbit DEG,N) -o PATH.json`: writes a camera path
//! (keyframe times are frame numbers) that `animate --path` replays.

use crate::cmd::animate;
use crate::output::{check_outputs, write_text, Kind};
use anyhow::{Context, Result};
use clap::Args;
use sortfirst::volume::Space;
use sortfirst_scene::camera_path::{CameraPath, Keyframe};
use std::path::PathBuf;

#[derive(Args)]
pub struct PathArgs {
    /// The volume the path looks at: a volume file, a brick store or a Zarr array (only its
    /// header is read).
    pub volume: PathBuf,
    /// An exploration of N frames: rotation, panning, zooming in and out.
    #[arg(long, conflicts_with = "orbit")]
    pub explore: Option<usize>,
    /// An orbit: degrees per frame and frames, from --camera or the default view.
    #[arg(long, value_parser = animate::parse_orbit)]
    pub orbit: Option<(f32, usize)>,
    #[arg(long)]
    pub camera: Option<PathBuf>,
    /// The space the path is written in: the volume's world (its file's orientation) or its
    /// axis-aligned grid (as `render --space` takes it).
    #[arg(long, value_enum, default_value = "world")]
    pub space: Space,
    #[arg(short, long)]
    pub output: PathBuf,
}

pub fn run(args: PathArgs) -> Result<()> {
    check_outputs(&[("-o", &args.output, Kind::Text)])?;
    let header = sortfirst::prepare::read_header(&args.volume)?;
    let bounds = sortfirst::prepare::world_bounds(&header, args.space)?;
    let cams = animate::cameras(bounds, None, args.orbit, args.explore, args.camera.as_deref())?;
    let n = cams.len();
    let keyframes = cams.into_iter().enumerate().map(|(i, camera)| Keyframe { time: i as f64, camera }).collect();
    let path = CameraPath::new(keyframes).context("building the path")?;
    write_text(&args.output, &path.to_json())?;
    println!("wrote {} ({n} frames)", args.output.display());
    Ok(())
}
