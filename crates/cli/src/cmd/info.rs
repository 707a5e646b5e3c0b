//! `sortfirst info FILE [--tf TF] [--brick-size N]`: what a volume holds, and how it bricks.

use crate::pipeline::{self, PrepareOptions, DEFAULT_BRICK_SIZE};
use anyhow::{Context, Result};
use clap::Args;
use sortfirst_volume::memory::human_bytes;
use sortfirst_volume::{formats, with_voxels, BrickSource, Scalar, Volume};
use std::path::PathBuf;

#[derive(Args)]
pub struct InfoArgs {
    pub file: PathBuf,
    /// Transfer function (file or built-in name) for the non-empty brick count.
    #[arg(long)]
    pub tf: Option<String>,
    /// Preset name inside the --tf file.
    #[arg(long)]
    pub preset: Option<String>,
    #[arg(long, default_value_t = DEFAULT_BRICK_SIZE)]
    pub brick_size: usize,
}

/// Bins of the histogram summary.
const HIST_BINS: usize = 16;

pub fn run(args: InfoArgs) -> Result<()> {
    let vol = formats::read_volume(&args.file).with_context(|| format!("reading {}", args.file.display()))?;
    println!("file:        {}", args.file.display());
    println!("dims:        {} x {} x {}", vol.dims()[0], vol.dims()[1], vol.dims()[2]);
    println!("type:        {}", vol.scalar_type());
    println!("spacing:     {:?}", vol.spacing());
    println!("origin:      {:?}", vol.origin());
    let [lo, hi] = vol.value_range();
    let vs = vol.value_scale();
    println!("value range: {lo} .. {hi} (stored)");
    if vs.slope != 1.0 || vs.inter != 0.0 {
        println!(
            "             {} .. {} (data units: slope {}, intercept {})",
            vs.to_data(lo as f64),
            vs.to_data(hi as f64),
            vs.slope,
            vs.inter
        );
    }
    println!("memory:      {}", human_bytes(vol.data().size_bytes() as u64));
    if vol.nonfinite_replaced() > 0 {
        println!("non-finite:  {} NaN/Inf samples replaced by the finite extremes", vol.nonfinite_replaced());
    }
    print_histogram(&vol);
    let tf = args.tf.as_deref().map(|t| pipeline::transfer_function(t, args.preset.as_deref())).transpose()?;
    if let Err(e) = sortfirst_volume::volume::check_renderable_range(vol.value_range()) {
        println!("renders:     no: {e}");
        return Ok(());
    }
    let opts = PrepareOptions { brick_size: args.brick_size, ..PrepareOptions::default() };
    let bricked = sortfirst_volume::BrickedVolume::from_volume(&vol, args.brick_size).context("bricking")?;
    let g = bricked.grid();
    println!(
        "bricks:      {} ({} x {} x {}) of {} cells, {} ghost layer(s), {} stored",
        g.n_bricks(),
        g.counts()[0],
        g.counts()[1],
        g.counts()[2],
        g.brick_size(),
        g.ghost(),
        human_bytes(bricked.size_bytes())
    );
    if let Some(tf) = tf {
        let cls = pipeline::classifier_for(&vol.header(), vol.value_range(), bricked.mapping(), &tf, &opts)?;
        let vis = sortfirst_render::Visibility::classify(&bricked, &cls);
        let bytes: u64 = bricked
            .bricks()
            .iter()
            .zip(&vis.brick_nonempty)
            .filter(|(_, &ne)| ne)
            .map(|(b, _)| b.size_bytes() as u64)
            .sum();
        println!(
            "non-empty:   {} of {} bricks for `{}` ({}), {} bins of 256 visible",
            vis.n_nonempty(),
            g.n_bricks(),
            tf.name,
            human_bytes(bytes),
            cls.bins().count()
        );
    }
    Ok(())
}

fn print_histogram(vol: &Volume) {
    let [lo, hi] = vol.value_range();
    let counts = with_voxels!(vol.data(), |v| histogram(v, lo, hi));
    let total: u64 = counts.iter().sum();
    let peak = counts.iter().copied().max().unwrap_or(1).max(1);
    println!("histogram:   {HIST_BINS} bins over the stored range");
    // In f64: the width of an f32 range can overflow f32.
    let (lo, hi) = (f64::from(lo), f64::from(hi));
    let w = (hi - lo) / HIST_BINS as f64;
    for (i, &c) in counts.iter().enumerate() {
        let bar = "#".repeat(((c as f64 / peak as f64) * 40.0).ceil() as usize);
        println!(
            "  {:>12.4e} .. {:<12.4e} {:>6.2}% {bar}",
            lo + i as f64 * w,
            lo + (i + 1) as f64 * w,
            100.0 * c as f64 / total.max(1) as f64
        );
    }
}

fn histogram<T: Scalar>(v: &[T], lo: f32, hi: f32) -> [u64; HIST_BINS] {
    let mut h = [0u64; HIST_BINS];
    let (lo, hi) = (f64::from(lo), f64::from(hi));
    let scale = if hi > lo { HIST_BINS as f64 / (hi - lo) } else { 0.0 };
    for &x in v {
        let b = (((f64::from(x.to_f32()) - lo) * scale) as usize).min(HIST_BINS - 1);
        h[b] += 1;
    }
    h
}
