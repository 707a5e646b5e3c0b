//! `sortfirst convert INPUT -o OUT.zarr [--brick-size N] [--codec zstd|blosc-lz4|none]`: a volume
//! file (or a generated volume of any size, optionally doubled by its mirror image) to the
//! bricked Zarr store, with a progress bar.

use crate::cmd::generate::{parse_dims, parse_type};
use crate::pipeline::DEFAULT_BRICK_SIZE;
use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use sortfirst_store::{Codec, MirrorAxis};
use sortfirst_volume::generate::GeneratorKind;
use sortfirst_volume::memory::human_bytes;
use sortfirst_volume::ScalarType;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args)]
pub struct ConvertArgs {
    /// The volume file to convert (omit with --generate).
    #[arg(required_unless_present = "generate")]
    pub input: Option<PathBuf>,
    /// The store to write (a directory, e.g. head.zarr).
    #[arg(short, long)]
    pub output: PathBuf,
    #[arg(long, default_value_t = DEFAULT_BRICK_SIZE)]
    pub brick_size: usize,
    /// zstd, blosc-lz4 or none.
    #[arg(long, default_value = "zstd")]
    pub codec: Codec,
    /// Stream a generated volume instead of reading a file (never whole in memory).
    #[arg(long, requires = "dims", conflicts_with = "input")]
    pub generate: Option<GeneratorKind>,
    #[arg(long, value_parser = parse_dims)]
    pub dims: Option<[usize; 3]>,
    #[arg(long = "type", default_value = "u8", value_parser = parse_type)]
    pub scalar_type: ScalarType,
    /// With --generate: append the volume's mirror image along this axis (x, y or z), doubling
    /// it there, as the paper's 2048x2048x1878 double of the 2048x1024x1878 visible male
    /// (`--dims 2048,1024,1878 --mirror y`).
    #[arg(long, requires = "generate")]
    pub mirror: Option<MirrorAxis>,
}

pub fn run(args: ConvertArgs) -> Result<()> {
    let t = Instant::now();
    let bar = ProgressBar::new(0).with_style(
        ProgressStyle::with_template("convert [{bar:40}] {pos}/{len} planes ({eta} left)")
            .expect("static template")
            .progress_chars("=> "),
    );
    let mut progress = |done: usize, total: usize| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    };
    let summary = match (&args.input, args.generate, args.dims) {
        (Some(input), None, _) => {
            sortfirst_store::convert(input, &args.output, args.brick_size, args.codec, &mut progress)
                .with_context(|| format!("converting {} to {}", input.display(), args.output.display()))?
        }
        (None, Some(kind), Some(dims)) => sortfirst_store::convert_generated(
            kind,
            dims,
            args.scalar_type,
            args.mirror,
            &args.output,
            args.brick_size,
            args.codec,
            &mut progress,
        )
        .with_context(|| format!("writing a generated {kind} to {}", args.output.display()))?,
        _ => bail!("give an INPUT file, or --generate KIND with --dims X,Y,Z"),
    };
    bar.finish_and_clear();
    println!(
        "wrote {}: {:?} {}, {} bricks of {} ({} x {} x {}), {} of samples in {} on disk ({}), {:.1} s",
        args.output.display(),
        summary.header.dims,
        summary.header.scalar_type,
        summary.n_bricks,
        summary.brick_size,
        summary.brick_counts[0],
        summary.brick_counts[1],
        summary.brick_counts[2],
        human_bytes(summary.sample_bytes),
        human_bytes(summary.stored_bytes),
        summary.codec,
        t.elapsed().as_secs_f64()
    );
    Ok(())
}
