//! `sortfirst render VOLUME --tf TF --camera CAMERA.json --size WxH -o OUT.png`: one image,
//! with the load, bricking and render times and the sampling rate. VOLUME is a volume file, a
//! DICOM series (a directory of slices or a DICOMDIR; `--series` picks one of several) or a
//! brick store (`sortfirst convert`), which renders on units with a memory budget.

use crate::cluster_run::{self, ClusterArgs};
use crate::mode::{mode, Fallback};
use crate::output::{check_outputs, sink, write_png_rgba8, write_text, Kind};
use crate::pipeline::{self, LookArgs};
use crate::shadow_run::{self, ShadowArgs};
use crate::sortlast_run;
use anyhow::Result;
use clap::{ArgMatches, Args};
use serde::Serialize;
use sortfirst::prepare::{self, is_store};
use sortfirst::{run_frames, Frame, Prepared, Report, SingleReport, View};
use sortfirst_bench::ms;
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct RenderArgs {
    pub volume: PathBuf,
    #[command(flatten)]
    pub look: LookArgs,
    /// Camera JSON (VTK names); default: the whole volume from the front right.
    #[arg(long)]
    pub camera: Option<PathBuf>,
    #[arg(long, default_value = "1024x1024")]
    pub size: String,
    #[arg(short, long)]
    pub output: PathBuf,
    /// Write the frame's statistics as JSON.
    #[arg(long)]
    pub stats: Option<PathBuf>,
    #[command(flatten)]
    pub cluster: ClusterArgs,
    #[command(flatten)]
    pub shadow: ShadowArgs,
}

/// The statistics of one rendered frame (`--stats`).
#[derive(Serialize)]
struct FrameStats {
    volume: String,
    dims: [usize; 3],
    image: [usize; 2],
    threads: usize,
    brick_size: usize,
    bricks: usize,
    bricks_nonempty: usize,
    load_ms: f64,
    brick_ms: f64,
    classify_ms: f64,
    render_ms: f64,
    samples: u64,
    rays_in_volume: u64,
    rays_terminated: u64,
    brick_segments: u64,
    culled_segments: u64,
    macro_segments: u64,
    macro_skipped: u64,
    msamples_per_s: f64,
}

pub fn run(args: RenderArgs, matches: &ArgMatches) -> Result<()> {
    let mut outputs = vec![("-o", args.output.as_path(), Kind::Png)];
    outputs.extend(args.stats.as_deref().map(|p| ("--stats", p, Kind::Text)));
    check_outputs(&outputs)?;
    let (w, h) = pipeline::parse_size(&args.size)?;
    let mode =
        mode(matches, &args.look, &args.cluster, &args.shadow, (is_store(&args.volume), Fallback::OneProcess), (w, h))?;
    let tf = args.look.transfer_function()?;
    // Every distribution's units read a store brick by brick, within their budgets.
    let prep = prepare::open(&args.volume, &tf, &args.look.prepare_options())?;
    let camera = pipeline::camera(args.camera.as_deref(), prep.world_bounds())?;
    let view = View { width: w, height: h, params: args.look.render_params() };
    let n = mode.units.count;
    run_frames(
        &prep,
        &view,
        std::slice::from_ref(&camera),
        &mode.distribution,
        mode.units,
        sink(|frame: Frame| {
            write_png_rgba8(&args.output, w, h, &frame.rgba)?;
            match &frame.report {
                Report::Single(r) => {
                    let stats = single_stats(&args, &prep, (w, h), r);
                    print_single(&stats, r);
                    println!("wrote {}", args.output.display());
                    write_stats(args.stats.as_deref(), &stats)?;
                }
                Report::SortFirst(r) => {
                    println!("{n} units, {} backend, {} balancing:", args.cluster.cluster, args.cluster.balance);
                    cluster_run::print_unit_table(r, &args.cluster.network.choice());
                    println!("wrote {}", args.output.display());
                    write_stats(args.stats.as_deref(), r)?;
                }
                Report::SortLast(r) => {
                    println!("{n} units, {} backend, sort-last:", args.cluster.cluster);
                    sortlast_run::print_sort_last_table(r, &args.cluster.network.choice());
                    println!("wrote {}", args.output.display());
                    write_stats(args.stats.as_deref(), r)?;
                }
                Report::Shadows(r) => {
                    println!("shadowed by half-angle slicing on {n} unit(s), {} backend:", args.cluster.cluster);
                    shadow_run::print_shadow_table(r, &args.cluster.network.choice());
                    println!("wrote {}", args.output.display());
                    write_stats(args.stats.as_deref(), &r.units)?;
                }
            }
            Ok(())
        }),
    )?;
    Ok(())
}

/// The statistics of a frame of the one-process path.
fn single_stats(args: &RenderArgs, prep: &Prepared, (w, h): (usize, usize), r: &SingleReport) -> FrameStats {
    let rs = &r.stats;
    FrameStats {
        volume: args.volume.display().to_string(),
        dims: prep.header.dims,
        image: [w, h],
        threads: r.threads,
        brick_size: args.look.brick_size,
        bricks: prep.bricked().bricks().len(),
        bricks_nonempty: prep.visibility.n_nonempty(),
        load_ms: ms(prep.load_time),
        brick_ms: ms(prep.brick_time),
        classify_ms: ms(prep.classify_time),
        render_ms: r.render_ms,
        samples: rs.samples,
        rays_in_volume: rs.rays_in_volume,
        rays_terminated: rs.rays_terminated,
        brick_segments: rs.brick_segments,
        culled_segments: rs.culled_segments,
        macro_segments: rs.macro_segments,
        macro_skipped: rs.macro_skipped,
        msamples_per_s: rs.samples as f64 / (r.render_ms / 1e3) / 1e6,
    }
}

fn print_single(stats: &FrameStats, r: &SingleReport) {
    println!(
        "load {:.1} ms, bricking {:.1} ms ({} of {} bricks non-empty), render {:.1} ms on {} threads: {:.1} M samples, {:.1} M samples/s",
        stats.load_ms,
        stats.brick_ms + stats.classify_ms,
        stats.bricks_nonempty,
        stats.bricks,
        stats.render_ms,
        stats.threads,
        r.stats.samples as f64 / 1e6,
        stats.msamples_per_s
    );
}

/// Writes a frame's statistics as JSON to `--stats`, if given.
fn write_stats<T: Serialize + ?Sized>(path: Option<&Path>, stats: &T) -> Result<()> {
    match path {
        Some(p) => write_text(p, &serde_json::to_string_pretty(stats)?),
        None => Ok(()),
    }
}
