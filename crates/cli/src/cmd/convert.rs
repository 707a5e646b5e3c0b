//! `sortfirst convert INPUT -o OUT.zarr [--brick-size N] [--codec zstd|blosc-lz4|none]`: a volume
//! file, a brick store (rebricked) or a plain Zarr v3 array (or a generated volume of any size,
//! optionally doubled by its mirror image) to the bricked Zarr store, with a progress bar; and
//! `convert STORE -o VOLUME.nii` (any name `sortfirst generate` writes): a store or Zarr array
//! back to a volume file, streamed.

use crate::cmd::generate::parse_dims;
use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use sortfirst::DEFAULT_BRICK_SIZE;
use sortfirst_store::{Codec, MirrorAxis};
use sortfirst_volume::formats::{self, Format};
use sortfirst_volume::generate::GeneratorKind;
use sortfirst_volume::memory::human_bytes;
use sortfirst_volume::{ScalarType, Volume, VolumeHeader};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args)]
pub struct ConvertArgs {
    /// The volume file, DICOM series (directory or DICOMDIR), brick store or Zarr v3 array to
    /// convert (omit with --generate).
    #[arg(required_unless_present = "generate")]
    pub input: Option<PathBuf>,
    /// The store to write (a directory, e.g. head.zarr), or a volume file (.nii, .nii.gz,
    /// .nrrd, .nhdr, .mha, .mhd, .raw) to write the volume in.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Brick edge in cells of the store written (default 32).
    #[arg(long)]
    pub brick_size: Option<usize>,
    /// Chunk compression of the store written: zstd (default), blosc-lz4 or none.
    #[arg(long, value_enum)]
    pub codec: Option<Codec>,
    /// Stream a generated volume instead of reading a file (never whole in memory).
    #[arg(long, value_enum, requires = "dims", conflicts_with = "input")]
    pub generate: Option<GeneratorKind>,
    #[arg(long, value_parser = parse_dims)]
    pub dims: Option<[usize; 3]>,
    #[arg(long = "type", value_enum, default_value = "u8")]
    pub scalar_type: ScalarType,
    /// With --generate: append the volume's mirror image along this axis (x, y or z), doubling
    /// it there, as the paper's 2048x2048x1878 double of the 2048x1024x1878 visible male
    /// (`--dims 2048,1024,1878 --mirror y`).
    #[arg(long, value_enum, requires = "generate")]
    pub mirror: Option<MirrorAxis>,
    /// Which series of a DICOM input to convert (SeriesInstanceUID or SeriesNumber).
    #[arg(long, value_name = "UID|NUMBER")]
    pub series: Option<String>,
    /// Which volume of a 4-D input file (a series along time) to convert, from 0.
    #[arg(long, conflicts_with = "generate")]
    pub time: Option<usize>,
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
    if Format::from_path(&args.output).is_some() {
        let header = to_volume_file(&args, &mut progress);
        bar.finish_and_clear();
        let header = header?;
        let (out, secs) = (args.output.display(), t.elapsed().as_secs_f64());
        println!("wrote {out}: {:?} {}, {secs:.1} s", header.dims, header.scalar_type);
        return Ok(());
    }
    let (brick_size, codec) = (args.brick_size.unwrap_or(DEFAULT_BRICK_SIZE), args.codec.unwrap_or_default());
    let converting = |input: &Path| format!("converting {} to {}", input.display(), args.output.display());
    let summary = match (&args.input, args.generate, args.dims) {
        (Some(input), None, _) if args.time.is_some() || args.series.is_some() => {
            let vol = read_input(input, &args)?;
            sortfirst_store::convert_volume(&vol, &args.output, brick_size, codec, &mut progress)
                .with_context(|| converting(input))?
        }
        (Some(input), None, _) => sortfirst_store::convert(input, &args.output, brick_size, codec, &mut progress)
            .with_context(|| converting(input))?,
        (None, Some(kind), Some(dims)) => sortfirst_store::convert_generated(
            kind,
            dims,
            args.scalar_type,
            args.mirror,
            &args.output,
            brick_size,
            codec,
            &mut progress,
        )
        .with_context(|| format!("writing a generated {kind} to {}", args.output.display()))?,
        _ => bail!("give an INPUT file, or --generate KIND with --dims X,Y,Z"),
    };
    bar.finish_and_clear();
    for p in &summary.stale_partials {
        let what = if p.removed { "removed stale partial store" } else { "left partial store" };
        println!("{what} {} ({})", p.path.display(), p.why);
    }
    let levels: Vec<String> = summary.levels.iter().map(|d| format!("{}x{}x{}", d[0], d[1], d[2])).collect();
    println!(
        "wrote {}: {:?} {}, {} bricks of {} ({} x {} x {}), {} levels ({}), {} of samples in {} on disk ({}), {:.1} s",
        args.output.display(),
        summary.header.dims,
        summary.header.scalar_type,
        summary.n_bricks,
        summary.brick_size,
        summary.brick_counts[0],
        summary.brick_counts[1],
        summary.brick_counts[2],
        levels.len(),
        levels.join(", "),
        human_bytes(summary.sample_bytes),
        human_bytes(summary.stored_bytes),
        summary.codec,
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

/// `convert INPUT -o VOLUME.ext`: a store or Zarr array streamed into a volume file, or a volume
/// file read whole and written in another format. The store-only flags are refused, not dropped.
fn to_volume_file(args: &ConvertArgs, progress: &mut dyn FnMut(usize, usize)) -> Result<VolumeHeader> {
    let out = &args.output;
    if args.generate.is_some() {
        bail!("-o {}: --generate writes a store; `sortfirst generate` writes a volume file", out.display());
    }
    for (flag, given) in [("--brick-size", args.brick_size.is_some()), ("--codec", args.codec.is_some())] {
        if given {
            bail!("{flag} applies to a store output; -o {} is a volume file", out.display());
        }
    }
    let Some(input) = &args.input else { bail!("give an INPUT file or store") };
    let header = if sortfirst::prepare::is_store(input) {
        sortfirst_store::export(input, out, progress)
            .with_context(|| format!("converting {} to {}", input.display(), out.display()))?
    } else {
        let vol = read_input(input, args)?;
        formats::write_volume(out, &vol).with_context(|| format!("writing {}", out.display()))?;
        vol.header()
    };
    Ok(header)
}

/// The input volume file read whole (the volume `--time` and `--series` pick).
fn read_input(input: &Path, args: &ConvertArgs) -> Result<Volume> {
    if (args.time.is_some() || args.series.is_some()) && sortfirst::prepare::is_store(input) {
        bail!("--time and --series pick a volume; {} is a store, which holds one", input.display());
    }
    let options = formats::ReadOptions { time: args.time, series: args.series.clone() };
    formats::read_volume_with(input, &options).with_context(|| format!("reading {}", input.display()))
}
