//! `sortfirst demo`: the system at work on generated data, no download needed. Generates a
//! Shepp–Logan phantom, a fractal cloud and nested shells, renders each and writes PNGs.

use crate::output::write_png;
use crate::pipeline::{self, ms, PrepareOptions};
use anyhow::{Context, Result};
use clap::Args;
use sortfirst_render::{render, RenderParams, Shading};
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

pub fn run(args: DemoArgs) -> Result<()> {
    let (w, h) = pipeline::parse_size(&args.size)?;
    let n = args.dims;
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
    println!("sortfirst demo: {n}^3 generated volumes, {w}x{h} images, {} threads", rayon::current_num_threads());
    println!(
        "{:<16} {:>10} {:>10} {:>12} {:>10} {:>10} {:>12}",
        "volume", "generate", "bricking", "bricks", "render", "Msamples", "Msamples/s"
    );
    for (kind, tf, shade, dir) in cases {
        let t = Instant::now();
        let vol = generate::generate(kind, [n, n, n], ScalarType::U8).with_context(|| format!("generating {kind}"))?;
        let gen_time = t.elapsed();
        let prep = pipeline::prepare(&vol, &tf, &PrepareOptions::default())?;
        let (lo, hi) = vol.world_bounds();
        let camera = Camera::looking_at_box(lo, hi, dir, [0.0, 0.0, 1.0], 30.0);
        let params = RenderParams { shading: shade.then(Shading::default), ..RenderParams::default() };
        let t = Instant::now();
        let (image, stats) = render(&prep.bricked, &prep.visibility, &prep.classifier, &camera.frame(w, h), &params);
        let render_time = t.elapsed();
        let path = args.output.join(format!("{kind}.png"));
        write_png(&path, &image)?;
        println!(
            "{:<16} {:>7.0} ms {:>7.0} ms {:>5}/{:<6} {:>7.1} ms {:>10.1} {:>12.1}",
            kind.to_string(),
            ms(gen_time),
            ms(prep.brick_time + prep.classify_time),
            prep.visibility.n_nonempty(),
            prep.bricked.bricks().len(),
            ms(render_time),
            stats.samples as f64 / 1e6,
            stats.samples as f64 / render_time.as_secs_f64() / 1e6
        );
    }
    println!("images in {}", args.output.display());
    Ok(())
}
