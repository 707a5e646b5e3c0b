//! `sortfirst render VOLUME --tf TF --camera CAMERA.json --size WxH -o OUT.png`: one image,
//! with the load, bricking and render times and the sampling rate. VOLUME is a volume file or
//! a brick store (`sortfirst convert`), which renders on units with a memory budget.

use crate::cluster_run::{self, ClusterArgs};
use crate::output::{check_outputs, write_png, write_png_rgba8, write_text, Kind};
use crate::pipeline::{self, ms, LookArgs};
use crate::shadow_run::{self, ShadowArgs};
use crate::sortlast_run;
use anyhow::Result;
use clap::Args;
use serde::Serialize;
use sortfirst_render::{render, RenderParams};
use sortfirst_scene::Camera;
use std::path::PathBuf;
use std::time::Instant;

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

pub fn run(args: RenderArgs) -> Result<()> {
    let mut outputs = vec![("-o", args.output.as_path(), Kind::Png)];
    outputs.extend(args.stats.as_deref().map(|p| ("--stats", p, Kind::Text)));
    check_outputs(&outputs)?;
    let (w, h) = pipeline::parse_size(&args.size)?;
    let n = args.cluster.unit_count(1, (w, h))?;
    let tf = args.look.transfer_function()?;
    // Sort-last and the shadowed renderer hold the whole volume; sort-first units read a
    // store brick by brick.
    let whole = args.shadow.shadows || args.cluster.sort_last();
    let open = if whole { pipeline::open_in_memory } else { pipeline::open };
    let prep = open(&args.volume, &tf, &args.look.prepare_options())?;
    let camera = pipeline::camera(args.camera.as_deref(), prep.world_bounds())?;
    let params = args.look.render_params();
    if args.shadow.shadows {
        return render_shadowed(&args, &prep, (w, h), &camera, n);
    }
    if prep.is_store() || args.cluster.needs_units() {
        return render_on_units(&args, &prep, params, (w, h), &camera, n);
    }
    pipeline::check_frame_memory((w, h), 1, "one process", sortfirst_render::Image::frame_bytes(w, h))?;
    let t = Instant::now();
    let (image, rs) = render(prep.bricked(), &prep.visibility, &prep.classifier, &camera.frame(w, h), &params);
    let render_time = t.elapsed();
    write_png(&args.output, &image)?;
    let stats = FrameStats {
        volume: args.volume.display().to_string(),
        dims: prep.header.dims,
        image: [w, h],
        threads: rayon::current_num_threads(),
        brick_size: args.look.brick_size,
        bricks: prep.bricked().bricks().len(),
        bricks_nonempty: prep.visibility.n_nonempty(),
        load_ms: ms(prep.load_time),
        brick_ms: ms(prep.brick_time),
        classify_ms: ms(prep.classify_time),
        render_ms: ms(render_time),
        samples: rs.samples,
        rays_in_volume: rs.rays_in_volume,
        rays_terminated: rs.rays_terminated,
        brick_segments: rs.brick_segments,
        culled_segments: rs.culled_segments,
        macro_segments: rs.macro_segments,
        macro_skipped: rs.macro_skipped,
        msamples_per_s: rs.samples as f64 / render_time.as_secs_f64() / 1e6,
    };
    println!(
        "load {:.1} ms, bricking {:.1} ms ({} of {} bricks non-empty), render {:.1} ms on {} threads: {:.1} M samples, {:.1} M samples/s",
        stats.load_ms,
        stats.brick_ms + stats.classify_ms,
        stats.bricks_nonempty,
        stats.bricks,
        stats.render_ms,
        stats.threads,
        rs.samples as f64 / 1e6,
        stats.msamples_per_s
    );
    println!("wrote {}", args.output.display());
    if let Some(p) = &args.stats {
        write_text(p, &serde_json::to_string_pretty(&stats)?)?;
    }
    Ok(())
}

/// `render --shadows [--units N]`: half-angle slicing, with the per-unit table.
fn render_shadowed(
    args: &RenderArgs,
    prep: &pipeline::Prepared,
    size: (usize, usize),
    camera: &Camera,
    n: usize,
) -> Result<()> {
    shadow_run::run_shadowed(prep, size, std::slice::from_ref(camera), &args.shadow, &args.cluster, n, |f| {
        write_png(&args.output, &f.image)?;
        println!("shadowed by half-angle slicing on {n} unit(s), {} backend:", args.cluster.cluster);
        shadow_run::print_shadow_table(&f);
        println!("wrote {}", args.output.display());
        if let Some(p) = &args.stats {
            write_text(p, &serde_json::to_string_pretty(&f.units)?)?;
        }
        Ok(())
    })
}

/// `render --units N`: the frame on a cluster of sort-first units, with the per-unit table.
fn render_on_units(
    args: &RenderArgs,
    prep: &pipeline::Prepared,
    params: RenderParams,
    size: (usize, usize),
    camera: &Camera,
    n: usize,
) -> Result<()> {
    if args.cluster.sort_last() {
        return sortlast_run::run_sort_last(
            prep,
            params,
            size,
            std::slice::from_ref(camera),
            &args.cluster,
            n,
            |_, out| {
                write_png_rgba8(&args.output, size.0, size.1, &out.image)?;
                println!("{n} units, {} backend, sort-last:", args.cluster.cluster);
                sortlast_run::print_sort_last_table(&out, &args.cluster.network);
                println!("wrote {}", args.output.display());
                if let Some(p) = &args.stats {
                    write_text(p, &serde_json::to_string_pretty(&out.report)?)?;
                }
                Ok(())
            },
        );
    }
    cluster_run::run_frames(prep, params, size, std::slice::from_ref(camera), &args.cluster, n, |out| {
        write_png_rgba8(&args.output, size.0, size.1, &out.image)?;
        println!("{n} units, {} backend, {} balancing:", args.cluster.cluster, args.cluster.balance);
        cluster_run::print_unit_table(&out.report, &args.cluster.network);
        println!("wrote {}", args.output.display());
        if let Some(p) = &args.stats {
            write_text(p, &serde_json::to_string_pretty(&out.report)?)?;
        }
        Ok(())
    })
}
