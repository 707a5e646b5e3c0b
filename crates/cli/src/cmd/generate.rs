//! `sortfirst generate KIND --dims X,Y,Z [--type T] -o FILE`: a deterministic test volume,
//! streamed to the file slab by slab (the volume is never whole in memory).

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use sortfirst_volume::generate::{self, GeneratorKind};
use sortfirst_volume::ScalarType;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args)]
pub struct GenerateArgs {
    /// shepp-logan (CT-like, high occlusion), marschner-lobb (sampling quality), cloud (fractal
    /// noise, low occlusion) or shells (nested shells, for visibility tests).
    #[arg(value_enum)]
    pub kind: GeneratorKind,
    /// Samples per axis, e.g. 256,256,256.
    #[arg(long, value_parser = parse_dims)]
    pub dims: [usize; 3],
    /// Stored type: u8, u16 (12-bit values, CT-like), i16 (Hounsfield-like) or f32 (0..1).
    #[arg(long = "type", value_enum, default_value = "u8")]
    pub scalar_type: ScalarType,
    /// Output file: .raw (+ .raw.json sidecar), .nii, .nii.gz, .nrrd, .nhdr, .mhd or .mha.
    #[arg(short, long)]
    pub output: PathBuf,
}

pub use sortfirst_bench::flags::parse_dims;

pub fn run(args: GenerateArgs) -> Result<()> {
    let t = Instant::now();
    let bar = ProgressBar::new(args.dims[2] as u64).with_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} planes ({eta} left)")
            .expect("static template")
            .progress_chars("=> "),
    );
    bar.set_message(format!("{}", args.kind));
    generate::generate_to_file(args.kind, args.dims, args.scalar_type, &args.output, &mut |done, _| {
        bar.set_position(done as u64)
    })
    .with_context(|| format!("generating {} into {}", args.kind, args.output.display()))?;
    bar.finish_and_clear();
    let bytes = args.dims.iter().map(|&d| d as u64).product::<u64>() * args.scalar_type.size_bytes() as u64;
    println!(
        "wrote {} ({} {:?} {}, {}) in {:.2} s",
        args.output.display(),
        args.kind,
        args.dims,
        args.scalar_type,
        sortfirst_volume::memory::human_bytes(bytes),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}
