//! `sortfirst animate VOLUME --tf TF (--path P.json | --orbit DEG,N | --explore N) --units N -o DIR`:
//! an animation on sort-first units, one PNG per frame and one CSV row per unit per frame.

use crate::cluster_run::{self, ClusterArgs};
use crate::output::{check_outputs, write_png, write_png_rgba8, write_text, Kind};
use crate::pipeline::{self, world_bounds, LookArgs};
use crate::shadow_run::{self, ShadowArgs};
use crate::sortlast_run;
use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use sortfirst_cluster::FrameReport;
use sortfirst_scene::camera_path::{check_frame_count, CameraPath};
use sortfirst_scene::Camera;
use sortfirst_volume::VolumeHeader;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct AnimateArgs {
    pub volume: PathBuf,
    #[command(flatten)]
    pub look: LookArgs,
    /// A camera path (JSON keyframes; times are frame numbers).
    #[arg(long, conflicts_with_all = ["orbit", "explore"])]
    pub path: Option<PathBuf>,
    /// Orbit: degrees per frame and number of frames, e.g. 2,180 (starts at --camera or the
    /// default view).
    #[arg(long, value_parser = parse_orbit, conflicts_with = "explore")]
    pub orbit: Option<(f32, usize)>,
    /// A generated exploration path of N frames around the volume (rotation, panning, zooming).
    #[arg(long)]
    pub explore: Option<usize>,
    /// Start camera of --orbit.
    #[arg(long)]
    pub camera: Option<PathBuf>,
    /// Take every K-th frame (lowers frame-to-frame coherence).
    #[arg(long, default_value_t = 1)]
    pub skip: usize,
    #[arg(long, default_value = "512x512")]
    pub size: String,
    /// Directory for the frames (frame_00000.png, ...).
    #[arg(short, long)]
    pub output: PathBuf,
    /// One CSV row per unit per frame.
    #[arg(long)]
    pub stats: Option<PathBuf>,
    #[command(flatten)]
    pub cluster: ClusterArgs,
    #[command(flatten)]
    pub shadow: ShadowArgs,
}

pub fn parse_orbit(s: &str) -> Result<(f32, usize), String> {
    let (d, n) = s.split_once(',').ok_or_else(|| format!("`{s}`: expected DEG_PER_FRAME,N_FRAMES"))?;
    let d: f32 = d.trim().parse().map_err(|_| format!("`{d}` is not a number of degrees"))?;
    let n: usize = n.trim().parse().map_err(|_| format!("`{n}` is not a frame count"))?;
    if n == 0 || !d.is_finite() {
        return Err("the orbit needs at least one frame and finite degrees".into());
    }
    Ok((d, n))
}

/// The cameras of the animation, before `--skip`: every one checked ([`CameraPath::checked_frames`]),
/// their number checked before anything is allocated.
pub fn cameras(
    vol: &VolumeHeader,
    path: Option<&Path>,
    orbit: Option<(f32, usize)>,
    explore: Option<usize>,
    start: Option<&Path>,
) -> Result<Vec<Camera>> {
    if let Some(p) = path {
        let path = CameraPath::from_json_file(p).with_context(|| format!("reading camera path {}", p.display()))?;
        let (t0, t1) = path.time_range();
        // Keyframe times are at most MAX_FRAMES apart from 0, so this neither overflows nor saturates.
        let n = (t1 - t0).round() as usize + 1;
        return Ok(path.checked_frames(n, p)?);
    }
    let flag = |f: &str| PathBuf::from(format!("--{f}"));
    if let Some(n) = explore {
        check_frame_count(n, &flag("explore"), "frames")?;
        return Ok(exploration_path(world_bounds(vol), n).checked_frames(n, &flag("explore"))?);
    }
    let Some((deg, n)) = orbit else { bail!("give one of --path, --orbit or --explore") };
    check_frame_count(n, &flag("orbit"), "frames")?;
    let start = pipeline::camera(start, world_bounds(vol))?;
    Ok(CameraPath::orbit(&start, deg, n).checked_frames(n, &flag("orbit"))?)
}

/// `n` frames of the generated exploration path around the world box `(lo, hi)`.
pub fn exploration(bounds: ([f32; 3], [f32; 3]), n: usize) -> Vec<Camera> {
    exploration_path(bounds, n).frames(n)
}

/// The generated exploration path of `n` frames around the world box `(lo, hi)`.
fn exploration_path((lo, hi): ([f32; 3], [f32; 3]), n: usize) -> CameraPath {
    let centre: [f32; 3] = std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]));
    let radius = (0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f32>().sqrt() * 0.5;
    CameraPath::exploration(centre, radius, n)
}

pub fn run(args: AnimateArgs) -> Result<()> {
    if args.skip == 0 {
        bail!("--skip must be at least 1");
    }
    if args.output.symlink_metadata().is_ok() && !args.output.is_dir() {
        bail!(
            "-o {}: exists and is not a directory; animate writes its frames into a directory",
            args.output.display()
        );
    }
    let stats = args.stats.as_deref().map(|p| ("--stats", p, Kind::Text));
    check_outputs(&Vec::from_iter(stats))?;
    let size = pipeline::parse_size(&args.size)?;
    let tf = args.look.transfer_function()?;
    // Sort-last and the shadowed renderer hold the whole volume; sort-first units read a
    // store brick by brick.
    let whole = args.shadow.shadows || args.cluster.sort_last();
    let open = if whole { pipeline::open_in_memory } else { pipeline::open };
    let prep = open(&args.volume, &tf, &args.look.prepare_options())?;
    let cams: Vec<Camera> =
        cameras(&prep.header, args.path.as_deref(), args.orbit, args.explore, args.camera.as_deref())?
            .into_iter()
            .step_by(args.skip)
            .collect();
    let frames: Vec<PathBuf> = (0..cams.len()).map(|i| frame_path(&args.output, i)).collect();
    let mut outputs: Vec<_> = frames.iter().map(|p| ("-o", p.as_path(), Kind::Png)).collect();
    outputs.extend(stats);
    check_outputs(&outputs)?;
    let params = args.look.render_params();
    let n = args.cluster.unit_count(1, size)?;
    let display = cluster_run::is_display_rank();
    let bar = if display { ProgressBar::new(cams.len() as u64) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template("frames [{bar:40}] {pos}/{len} ({per_sec}, {eta} left)")
            .expect("static template")
            .progress_chars("=> "),
    );
    if args.shadow.shadows {
        let mut done = 0;
        shadow_run::run_shadowed(&prep, size, &cams, &args.shadow, &args.cluster, n, |f| {
            write_png(&frame_path(&args.output, f.index), &f.image)?;
            done += 1;
            bar.inc(1);
            Ok(())
        })?;
        bar.finish_and_clear();
        if display {
            println!("{done} shadowed frames on {n} unit(s) into {}", args.output.display());
        }
        return Ok(());
    }
    if args.cluster.sort_last() {
        let mut walls = Vec::new();
        sortlast_run::run_sort_last(&prep, params, size, &cams, &args.cluster, n, |i, out| {
            write_png_rgba8(&frame_path(&args.output, i), size.0, size.1, &out.image)?;
            walls.push(out.report.wall_ms);
            bar.inc(1);
            Ok(())
        })?;
        bar.finish_and_clear();
        if display {
            println!(
                "{} sort-last frames on {n} units ({}, {}) into {}: median frame {:.1} ms at the display unit",
                walls.len(),
                args.cluster.cluster,
                args.cluster.composite,
                args.output.display(),
                super::bench::median(walls)
            );
        }
        return Ok(());
    }
    let mut csv = String::from(CSV_HEADER);
    let mut walls = Vec::new();
    cluster_run::run_frames(&prep, params, size, &cams, &args.cluster, n, |out| {
        write_png_rgba8(&frame_path(&args.output, out.report.frame), size.0, size.1, &out.image)?;
        csv_rows(&mut csv, &out.report, &args.cluster);
        walls.push(out.report.wall_ms);
        bar.inc(1);
        Ok(())
    })?;
    bar.finish_and_clear();
    if display {
        let frames = walls.len();
        let median = super::bench::median(walls);
        println!(
            "{} frames on {n} units ({}, {} balancing) into {}: median frame {median:.1} ms at the display unit",
            frames,
            args.cluster.cluster,
            args.cluster.balance,
            args.output.display()
        );
        if let Some(p) = &args.stats {
            write_text(p, &csv)?;
            println!("wrote {}", p.display());
        }
    }
    Ok(())
}

const CSV_HEADER: &str = "frame,unit,x0,y0,width,height,balance_ms,balance_comm_ms,balance_stage1_bytes,balance_stage2_bytes,bricks_needed,bricks_loaded,bytes_loaded,load_ms,render_ms,samples,gather_bytes,gather_ms,frame_wall_ms,frame_modelled_ms,bricks_culled,loads_skipped,cache_hits,cache_misses,cache_precached,cache_evictions,cache_load_ms,cache_wait_ms,cache_high_water_bytes,cache_streamed\n";

fn csv_rows(csv: &mut String, r: &FrameReport, cluster: &ClusterArgs) {
    let modelled = cluster.network.model().map(|m| r.modelled_ms(m)).unwrap_or(r.wall_ms);
    for u in &r.units {
        let c = u.cache.clone().unwrap_or_default();
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{:.4},{:.4},{},{},{},{},{},{:.4},{:.4},{},{},{:.4},{:.4},{:.4},{},{},{},{},{},{},{:.4},{:.4},{},{}",
            r.frame,
            u.rank,
            u.region[0],
            u.region[1],
            u.region[2],
            u.region[3],
            u.balance_ms,
            u.balance_comm_ms,
            u.balance_stage1_bytes,
            u.balance_stage2_bytes,
            u.bricks_needed,
            u.bricks_loaded,
            u.bytes_loaded,
            u.load_ms,
            u.render_ms,
            u.samples,
            u.gather_bytes,
            u.gather_ms,
            r.wall_ms,
            modelled,
            u.bricks_culled,
            u.loads_skipped,
            c.hits,
            c.misses,
            c.precached,
            c.evictions,
            c.load_ms,
            c.wait_ms,
            c.high_water_bytes,
            c.streamed
        );
    }
}

/// Where frame `i` of an animation goes in `dir`.
fn frame_path(dir: &Path, i: usize) -> PathBuf {
    dir.join(format!("frame_{i:05}.png"))
}
