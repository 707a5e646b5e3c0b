//! `sortfirst info FILE|STORE [--tf TF] [--brick-size N] [--verify]`: what a volume holds, and
//! how it bricks. A brick store is described from its metadata alone (no chunk is read unless
//! `--verify` asks); a plain Zarr v3 array by its header. A DICOM input lists its series first.

use crate::pipeline;
use anyhow::{bail, Context, Result};
use clap::Args;
use rayon::prelude::*;
use sortfirst::prepare::{classifier_for, is_store};
use sortfirst::{PrepareOptions, DEFAULT_BRICK_SIZE};
use sortfirst_render::Visibility;
use sortfirst_store::{BrickStore, ZarrInput};
use sortfirst_volume::memory::human_bytes;
use sortfirst_volume::{formats, with_voxels, BrickSource, Scalar, ValueScale, Volume, VolumeHeader};
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct InfoArgs {
    /// A volume file, a DICOM series (directory or DICOMDIR), a brick store or a Zarr v3 array.
    pub file: PathBuf,
    /// Transfer function (file or built-in name) for the non-empty brick count.
    #[arg(long)]
    pub tf: Option<String>,
    /// Preset name inside the --tf file.
    #[arg(long)]
    pub preset: Option<String>,
    /// Brick edge in cells for a volume file (default 32); a store's bricks are fixed.
    #[arg(long)]
    pub brick_size: Option<usize>,
    /// For a store: read every brick once and check its samples against its metadata (the
    /// masks culling relies on). A volume file is always read whole and checked.
    #[arg(long)]
    pub verify: bool,
    /// Which volume of a 4-D file (a series along time) to describe, from 0 (default 0).
    #[arg(long)]
    pub time: Option<usize>,
    /// Which series of a DICOM input to describe (SeriesInstanceUID or SeriesNumber).
    #[arg(long, value_name = "UID|NUMBER")]
    pub series: Option<String>,
}

/// Lists the series of a DICOM input; whether one volume is to be described (one series, or
/// `chosen` one).
fn print_dicom_series(path: &Path, chosen: bool) -> Result<bool> {
    let series = formats::dicom_series(path)?;
    for s in &series {
        println!("dicom:       {s}");
    }
    if series.len() > 1 && !chosen {
        println!("             {} series; --series UID|NUMBER describes one", series.len());
        return Ok(false);
    }
    Ok(true)
}

/// Bins of the histogram summary.
const HIST_BINS: usize = 16;

pub fn run(args: InfoArgs) -> Result<()> {
    if is_store(&args.file) {
        if args.time.is_some() || args.series.is_some() {
            bail!("--time and --series pick a volume; {} is a store, which holds one", args.file.display());
        }
        return run_zarr(&args);
    }
    let brick_size = args.brick_size.unwrap_or(DEFAULT_BRICK_SIZE);
    let read = || format!("reading {}", args.file.display());
    println!("file:        {}", args.file.display());
    if formats::Format::detect(&args.file).ok() == Some(formats::Format::Dicom)
        && !print_dicom_series(&args.file, args.series.is_some()).with_context(read)?
    {
        return Ok(());
    }
    let series = formats::time_points(&args.file).with_context(read)?;
    let options = formats::ReadOptions { time: Some(args.time.unwrap_or(0)), series: args.series.clone() };
    let vol = formats::read_volume_with(&args.file, &options).with_context(read)?;
    if series > 1 {
        println!(
            "series:      {series} volumes along time; this is volume {} (--time T picks one)",
            args.time.unwrap_or(0)
        );
    }
    print_header(&vol.header(), vol.value_range());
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
    let opts = PrepareOptions { brick_size, ..PrepareOptions::default() };
    let bricked = sortfirst_volume::BrickedVolume::from_volume(&vol, brick_size).context("bricking")?;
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
        let cls = classifier_for(&vol.header(), vol.value_range(), bricked.mapping(), &tf, &opts)?;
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

/// Dims, type, spacing, origin and the stored value range (with data units when scaled).
fn print_header(h: &VolumeHeader, [lo, hi]: [f32; 2]) {
    println!("dims:        {} x {} x {}", h.dims[0], h.dims[1], h.dims[2]);
    println!("type:        {}", h.scalar_type);
    println!("spacing:     {:?}", h.spacing);
    println!("origin:      {:?}", h.origin);
    print_orientation(h);
    println!("value range: {lo} .. {hi} (stored)");
    let vs = h.value_scale;
    if vs != ValueScale::default() {
        println!(
            "             {} .. {} (data units: slope {}, intercept {})",
            vs.to_data(lo as f64),
            vs.to_data(hi as f64),
            vs.slope,
            vs.inter
        );
    }
}

/// Where the volume lies in the world (RAS): the affine's rows, the orientation code, and
/// whether it renders in world space as it is.
fn print_orientation(h: &VolumeHeader) {
    let Some(a) = h.affine else {
        println!("orientation: none in the file: world space is the grid (origin + index * spacing)");
        return;
    };
    let m = a.matrix();
    let row = |r: [f64; 4]| format!("[{:>10.4} {:>10.4} {:>10.4} {:>11.4}]", r[0], r[1], r[2], r[3]);
    println!("orientation: {} (index to world, RAS mm)", a.orientation());
    for (n, r) in m.iter().take(3).enumerate() {
        println!("{}{}", if n == 0 { "affine:      " } else { "             " }, row(*r));
    }
    if let Err(e) = sortfirst::prepare::grid_to_world(h, sortfirst::volume::Space::World) {
        println!("world space: no: {e}");
    }
}

/// `info` of a directory: a brick store from its metadata, or a plain Zarr array's header.
fn run_zarr(args: &InfoArgs) -> Result<()> {
    let path = &args.file;
    let input = ZarrInput::open(path).with_context(|| format!("opening the Zarr array {}", path.display()))?;
    let store = match input {
        ZarrInput::Store(s) => s,
        plain @ ZarrInput::Plain(_) => {
            let h = plain.header();
            println!("zarr array:  {} (plain Zarr v3, no sortfirst attributes)", path.display());
            println!("dims:        {} x {} x {}", h.dims[0], h.dims[1], h.dims[2]);
            println!("type:        {}", h.scalar_type);
            println!("spacing:     {:?} (Zarr has no spacing field)", h.spacing);
            println!("memory:      {}", human_bytes(h.data_bytes()));
            println!(
                "not a brick store (no masks to cull by): `sortfirst convert {} -o NEW.zarr` makes one",
                path.display()
            );
            return Ok(());
        }
    };
    let grid = store.grid();
    if let Some(b) = args.brick_size.filter(|&b| b != grid.brick_size()) {
        bail!(
            "--brick-size {b}: the bricks of {} are fixed at {} cells; `sortfirst convert {} -o NEW.zarr --brick-size {b}` rebricks it",
            path.display(),
            grid.brick_size(),
            path.display()
        );
    }
    let h = store.header();
    let checked = if store.is_checksummed() {
        "attributes checksummed".to_string()
    } else {
        "no checksum: masks are checked as bricks are read; re-run `sortfirst convert` for one".to_string()
    };
    println!("store:       {} (brick store, format {}, {checked})", path.display(), store.format_version());
    if store.levels() > 1 {
        let dims: Vec<String> = (1..store.levels())
            .map(|l| {
                BrickStore::open_level(path, l, 0).map(|s| {
                    let d = s.header().dims;
                    format!("{}x{}x{}", d[0], d[1], d[2])
                })
            })
            .collect::<Result<_, _>>()
            .with_context(|| format!("reading the levels of {}", path.display()))?;
        println!("levels:      {} (OME-Zarr v0.5 multiscale; coarser: {})", store.levels(), dims.join(", "));
    }
    print_header(&h, store.value_range());
    println!("memory:      {} of samples (chunks not read)", human_bytes(h.data_bytes()));
    let counts = grid.counts();
    let bytes = |bricks: &mut dyn Iterator<Item = usize>| -> u64 {
        bricks.map(|b| grid.stored(grid.coords(b)).1.iter().product::<usize>() as u64).sum::<u64>()
            * h.scalar_type.size_bytes() as u64
    };
    println!(
        "bricks:      {} ({} x {} x {}) of {} cells, {} ghost layer(s), {} stored",
        grid.n_bricks(),
        counts[0],
        counts[1],
        counts[2],
        grid.brick_size(),
        grid.ghost(),
        human_bytes(bytes(&mut (0..grid.n_bricks())))
    );
    if let Some(tf) = &args.tf {
        let tf = pipeline::transfer_function(tf, args.preset.as_deref())?;
        let mapping = store.bin_mapping();
        let cls = classifier_for(&h, store.value_range(), &mapping, &tf, &PrepareOptions::default())?;
        let bins: Vec<_> = (0..grid.n_bricks()).map(|b| store.brick_bins(b)).collect();
        let vis = Visibility::from_bins(bins, &cls);
        let nonempty = bytes(&mut (0..grid.n_bricks()).filter(|&b| vis.brick_nonempty[b]));
        println!(
            "non-empty:   {} of {} bricks for `{}` ({}), {} bins of 256 visible (from the masks)",
            vis.n_nonempty(),
            grid.n_bricks(),
            tf.name,
            human_bytes(nonempty),
            cls.bins().count()
        );
    }
    if args.verify {
        verify(&store, path)?;
    }
    Ok(())
}

/// Reads every brick of `store` once (checking its samples against its mask and range).
fn verify(store: &BrickStore, path: &Path) -> Result<()> {
    let n = store.grid().n_bricks();
    (0..n)
        .into_par_iter()
        .try_for_each(|b| store.read_brick(b).map(drop))
        .with_context(|| format!("verifying the bricks of {}", path.display()))?;
    println!("verified:    {n} bricks read, every mask holds the bins its samples take");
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
