//! `sortfirst animate VOLUME --tf TF (--path P.json | --orbit DEG,N | --explore N) --units N -o DIR`:
//! an animation on units (sort-first by default, sort-last or shadowed), one PNG per frame
//! and one CSV row per unit per frame; `--time-series` renders the volumes of a 4-D file in
//! order.

use crate::cluster_run::{self, ClusterArgs};
use crate::mode::{mode, Fallback};
use crate::output::{check_outputs, sink, write_png_rgba8, write_text, Kind};
use crate::pipeline::{self, LookArgs};
use crate::shadow_run::ShadowArgs;
use anyhow::{bail, Context, Result};
use clap::{ArgMatches, Args};
use indicatif::{ProgressBar, ProgressStyle};
use sortfirst::prepare;
use sortfirst::{run_frames, Distribution, Frame, PrepareOptions, Report, View};
use sortfirst_bench::exploration_path;
use sortfirst_cluster::FrameReport;
use sortfirst_comm::NetworkChoice;
use sortfirst_scene::camera_path::{check_frame_count, CameraPath};
use sortfirst_scene::Camera;
use sortfirst_volume::formats;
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
    /// Render the volumes of a 4-D file in order, one frame each: from the still --camera (or
    /// the default view), or along --path/--orbit/--explore (frame t is volume t's camera).
    #[arg(long, conflicts_with = "time")]
    pub time_series: bool,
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
    bounds: ([f32; 3], [f32; 3]),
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
        return Ok(exploration_path(bounds, n).checked_frames(n, &flag("explore"))?);
    }
    let Some((deg, n)) = orbit else { bail!("give one of --path, --orbit or --explore") };
    check_frame_count(n, &flag("orbit"), "frames")?;
    let start = pipeline::camera(start, bounds)?;
    Ok(CameraPath::orbit(&start, deg, n).checked_frames(n, &flag("orbit"))?)
}

pub fn run(args: AnimateArgs, matches: &ArgMatches) -> Result<()> {
    if args.skip == 0 {
        bail!("--skip must be at least 1");
    }
    if args.time_series && args.skip != 1 {
        bail!("--skip takes every K-th camera of a path; --time-series renders every volume of the series");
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
    let is_store = sortfirst::prepare::is_store(&args.volume);
    let mode = mode(matches, &args.look, &args.cluster, &args.shadow, (is_store, Fallback::SortFirst), size)?;
    // The volumes the frames show: one (every frame), or each of a 4-D series in turn.
    let times: Vec<Option<usize>> = if args.time_series {
        if is_store {
            bail!(
                "--time-series renders the volumes of a 4-D file; {} is a store, which holds one",
                args.volume.display()
            );
        }
        let n = formats::time_points(&args.volume).with_context(|| format!("reading {}", args.volume.display()))?;
        (0..n).map(Some).collect()
    } else {
        vec![args.look.time]
    };
    let opts = |time| PrepareOptions { time, ..args.look.prepare_options() };
    // Every distribution's units read a store brick by brick, within their budgets.
    let first = prepare::open(&args.volume, &tf, &opts(times[0]))?;
    let moving = args.path.is_some() || args.orbit.is_some() || args.explore.is_some();
    let cams: Vec<Camera> = if args.time_series && !moving {
        vec![pipeline::camera(args.camera.as_deref(), first.world_bounds())?; times.len()]
    } else {
        cameras(first.world_bounds(), args.path.as_deref(), args.orbit, args.explore, args.camera.as_deref())?
            .into_iter()
            .step_by(args.skip)
            .collect()
    };
    if args.time_series && cams.len() < times.len() {
        bail!(
            "--time-series: the camera path has {} frames for {} volumes; give a path of at least as many",
            cams.len(),
            times.len()
        );
    }
    let n_frames = if args.time_series { times.len() } else { cams.len() };
    let frames: Vec<PathBuf> = (0..n_frames).map(|i| frame_path(&args.output, i)).collect();
    let mut outputs: Vec<_> = frames.iter().map(|p| ("-o", p.as_path(), Kind::Png)).collect();
    outputs.extend(stats);
    check_outputs(&outputs)?;
    let view = View { width: size.0, height: size.1, params: args.look.render_params() };
    let n = mode.units.count;
    let display = cluster_run::is_display_rank();
    let bar = if display { ProgressBar::new(n_frames as u64) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template("frames [{bar:40}] {pos}/{len} ({per_sec}, {eta} left)")
            .expect("static template")
            .progress_chars("=> "),
    );
    let mut csv = String::new();
    let mut walls = Vec::new();
    let mut later = None;
    for (t, &time) in times.iter().enumerate() {
        // A series renders volume t from camera t (its frame t); one volume renders every camera.
        let (prep, cams, first_index) = if args.time_series {
            if t > 0 {
                later = Some(prepare::open(&args.volume, &tf, &opts(time))?);
            }
            (later.as_ref().unwrap_or(&first), &cams[t..t + 1], t)
        } else {
            (&first, &cams[..], 0)
        };
        run_frames(
            prep,
            &view,
            cams,
            &mode.distribution,
            mode.units,
            sink(|frame: Frame| {
                let index = first_index + frame.index;
                write_png_rgba8(&frame_path(&args.output, index), size.0, size.1, &frame.rgba)?;
                csv_rows(&mut csv, index, &frame.report, &args.cluster.network.choice())?;
                walls.push(frame.report.wall_ms());
                bar.inc(1);
                Ok(())
            }),
        )?;
    }
    bar.finish_and_clear();
    if !display {
        return Ok(());
    }
    let how = match &mode.distribution {
        Distribution::SortLast(o) => {
            format!("sort-last frames on {n} units ({}, {})", args.cluster.cluster, o.options.method)
        }
        Distribution::Shadows(_) => format!("shadowed frames on {n} unit(s) ({})", args.cluster.cluster),
        _ => format!("frames on {n} units ({}, {} balancing)", args.cluster.cluster, args.cluster.balance),
    };
    println!(
        "{} {how} into {}: median frame {:.1} ms at the display unit",
        walls.len(),
        args.output.display(),
        sortfirst_bench::median(walls)
    );
    if let Some(p) = &args.stats {
        write_text(p, &(csv_header(&mode.distribution).to_string() + &csv))?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

/// The CSV header of `--stats` for frames of `distribution`: one row per unit per frame.
fn csv_header(distribution: &Distribution) -> &'static str {
    match distribution {
        Distribution::SortLast(_) => SORT_LAST_CSV_HEADER,
        Distribution::Shadows(_) => SHADOWS_CSV_HEADER,
        _ => CSV_HEADER,
    }
}

const SORT_LAST_CSV_HEADER: &str = "frame,unit,x0,y0,width,height,bricks_held,bytes_held,render_ms,samples,composite_ms,composite_comm_ms,composite_messages_sent,composite_bytes_sent,gather_bytes,gather_ms,frame_wall_ms,frame_modelled_ms\n";

const SHADOWS_CSV_HEADER: &str = "frame,unit,light_x0,light_y0,light_width,light_height,pieces,slices,back_to_front,eye_samples,balance_ms,render_ms,composite_ms,composite_bytes_sent,frame_wall_ms,frame_modelled_ms\n";

/// The rows of one frame's units.
fn csv_rows(csv: &mut String, frame: usize, report: &Report, network: &NetworkChoice) -> Result<()> {
    let modelled = network.model().map(|m| report.modelled_ms(m)).unwrap_or(report.wall_ms());
    match report {
        Report::SortFirst(r) => sort_first_rows(csv, r, modelled),
        Report::SortLast(r) => {
            for u in &r.units {
                let b = u.bbox;
                let _ = writeln!(
                    csv,
                    "{frame},{},{},{},{},{},{},{},{:.4},{},{:.4},{:.4},{},{},{},{:.4},{:.4},{:.4}",
                    u.rank,
                    b[0],
                    b[1],
                    b[2],
                    b[3],
                    u.bricks_held,
                    u.bytes_held,
                    u.render_ms,
                    u.samples,
                    u.composite_ms,
                    u.composite_comm_ms,
                    u.composite_messages_sent,
                    u.composite_bytes_sent,
                    u.gather_bytes,
                    u.gather_ms,
                    r.wall_ms,
                    modelled
                );
            }
        }
        Report::Shadows(r) => {
            for u in &r.units {
                let l = u.light_region;
                let _ = writeln!(
                    csv,
                    "{frame},{},{},{},{},{},{},{},{},{},{:.4},{:.4},{:.4},{},{:.4},{:.4}",
                    u.rank,
                    l.x0,
                    l.y0,
                    l.width,
                    l.height,
                    u.pieces,
                    u.slicing.slices,
                    u.slicing.back_to_front,
                    u.slicing.eye_samples,
                    u.balance_ms,
                    u.render_ms,
                    u.composite_ms,
                    u.composite_bytes_sent,
                    r.wall_ms,
                    modelled
                );
            }
        }
        Report::Single(_) => bail!("animate renders on units, but frame {frame} came from one process"),
    }
    Ok(())
}

const CSV_HEADER: &str = "frame,unit,x0,y0,width,height,balance_ms,balance_comm_ms,balance_stage1_bytes,balance_stage2_bytes,bricks_needed,bricks_loaded,bytes_loaded,load_ms,render_ms,samples,gather_bytes,gather_ms,frame_wall_ms,frame_modelled_ms,bricks_culled,loads_skipped,cache_hits,cache_misses,cache_precached,cache_evictions,cache_load_ms,cache_wait_ms,cache_high_water_bytes,cache_streamed\n";

fn sort_first_rows(csv: &mut String, r: &FrameReport, modelled: f64) {
    for u in &r.units {
        let c = u.cache.unwrap_or_default();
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
