//! `sortfirst demo`: the system at work on generated data, no download needed. Generates a
//! Shepp–Logan phantom, a fractal cloud and nested shells, renders each and writes PNGs.

use crate::cluster_run::{self, ClusterArgs};
use crate::output::{sink, write_png_rgba8};
use crate::pipeline;
use anyhow::{bail, Context, Result};
use clap::{ArgMatches, Args};
use sortfirst::{run_frames, Distribution, Frame, PrepareOptions, Report, View};
use sortfirst_bench::ms;
use sortfirst_cluster::image_gather::draw_partition;
use sortfirst_render::{RenderParams, Shading};
use sortfirst_scene::{Camera, TransferFunction};
use sortfirst_volume::generate::{self, GeneratorKind};
use sortfirst_volume::ScalarType;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args)]
pub struct DemoArgs {
    /// Where the PNGs go.
    #[arg(short, long, default_value = "out/demo")]
    pub output: PathBuf,
    /// Edge of the generated cubes (samples).
    #[arg(long, default_value_t = 192)]
    pub dims: usize,
    #[arg(long, default_value = "768x768")]
    pub size: String,
    #[command(flatten)]
    pub cluster: ClusterArgs,
}

/// Transfer functions for the generated u8 volumes (stored 0..255 = generator value 0..1).
const DEMO_TFS: &str = r#"[
 {"Name": "phantom", "ColorSpace": "RGB",
  "RGBPoints": [0, 0.2, 0.2, 0.6,  60, 0.9, 0.4, 0.2,  80, 1.0, 0.8, 0.3,  110, 0.4, 0.7, 1.0,  255, 1, 1, 1],
  "Points": [0, 0, 0.5, 0,  58, 0, 0.5, 0,  66, 0.5, 0.5, 0,  120, 0.8, 0.5, 0,  140, 0, 0.5, 0,  230, 0, 0.5, 0,  255, 0.02, 0.5, 0]},
 {"Name": "shells", "ColorSpace": "RGB",
  "RGBPoints": [0, 0, 0, 0,  76, 0.9, 0.3, 0.2,  153, 0.3, 0.8, 0.3,  230, 0.3, 0.4, 1.0,  255, 1, 1, 1],
  "Points": [0, 0, 0.5, 0,  40, 0, 0.5, 0,  76, 0.15, 0.5, 0,  153, 0.4, 0.5, 0,  230, 0.9, 0.5, 0,  255, 0.9, 0.5, 0]}
]"#;

pub fn run(args: DemoArgs, matches: &ArgMatches) -> Result<()> {
    crate::mode::sort_first_only(matches, &args.cluster, "demo")?;
    let (w, h) = pipeline::parse_size(&args.size)?;
    let n_side = args.dims;
    let demo_tf = |name: &str| TransferFunction::from_json_str(DEMO_TFS, Some(name), Path::new("demo presets"));
    let cases: [(GeneratorKind, TransferFunction, bool, [f32; 3]); 3] = [
        (GeneratorKind::SheppLogan, demo_tf("phantom")?, true, [0.5, 1.0, 0.6]),
        (
            GeneratorKind::Cloud,
            TransferFunction::builtin("cloud").context("built-in cloud preset")?,
            false,
            [1.0, 0.4, 0.5],
        ),
        (GeneratorKind::Shells, demo_tf("shells")?, true, [1.0, 0.8, 0.3]),
    ];
    let n = args.cluster.unit_count(4, (w, h))?;
    let display = cluster_run::is_display_rank();
    if display {
        println!(
            "sortfirst demo: {n_side}^3 generated volumes, {w}x{h} images, {n} sort-first units ({} backend, {} balancing), {} threads",
            args.cluster.cluster,
            args.cluster.balance,
            rayon::current_num_threads()
        );
    }
    for (kind, tf, shade, dir) in cases {
        let t = Instant::now();
        let vol = generate::generate(kind, [n_side, n_side, n_side], ScalarType::U8)
            .with_context(|| format!("generating {kind}"))?;
        let gen_time = t.elapsed();
        let prep = sortfirst::prepare::prepare(&vol, &tf, &PrepareOptions::default())?;
        let (lo, hi) = vol.world_bounds();
        let camera = Camera::looking_at_box(lo, hi, dir, [0.0, 0.0, 1.0], 30.0);
        let params = RenderParams { shading: shade.then(Shading::default), ..RenderParams::default() };
        let view = View { width: w, height: h, params };
        let mode = Distribution::SortFirst(args.cluster.sort_first()?);
        run_frames(
            &prep,
            &view,
            std::slice::from_ref(&camera),
            &mode,
            args.cluster.units(n),
            sink(|mut frame: Frame| {
                let Report::SortFirst(report) = &frame.report else { bail!("a sort-first run gave another report") };
                write_png_rgba8(&args.output.join(format!("{kind}.png")), w, h, &frame.rgba)?;
                if let Some(partition) = &frame.partition {
                    draw_partition(&mut frame.rgba, w, partition);
                }
                write_png_rgba8(&args.output.join(format!("{kind}-partition.png")), w, h, &frame.rgba)?;
                let samples: u64 = report.units.iter().map(|u| u.samples).sum();
                println!(
                    "\n{kind}: generated in {:.0} ms, bricked in {:.0} ms ({} of {} bricks non-empty), {:.1} M samples",
                    ms(gen_time),
                    ms(prep.brick_time + prep.classify_time),
                    prep.visibility.n_nonempty(),
                    prep.bricked().bricks().len(),
                    samples as f64 / 1e6
                );
                cluster_run::print_unit_table(report, &args.cluster.network.choice());
                Ok(())
            }),
        )?;
    }
    if display {
        println!("\nimages (and the partitions drawn over them) in {}", args.output.display());
    }
    Ok(())
}
