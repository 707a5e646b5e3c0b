//! `sortfirst bench store`: the data path to and from a brick store.
//!
//! - **Convert**: a generated volume streamed into a store (`convert --generate`), and the same
//!   volume written as a raw file and converted from it (read whole, then streamed), in MB/s of
//!   stored samples (level 0; the pyramid's coarser levels and the shells are written too).
//! - **Brick loads**: what a render unit's loader does per brick (read the brick's stored region
//!   from the store, then compute its bins and macrocell ranges: `SourceLoader`), on one
//!   thread, over the non-empty bricks of a transfer function in a shuffled order (a frustum's
//!   loads are not in store order). Two ways side by side in one run: from the brick's chunk and
//!   its shell (the multiscale store's layout), and assembled from the level's chunks alone (how
//!   a store of format 3 or older, with one chunk file per brick, is read), both without the
//!   decoded-chunk cache, as render units open stores. Warm: the store's files in the page
//!   cache; cold: dropped from it first (`posix_fadvise(DONTNEED)` on every file).
//!
//! Every figure is the median of `--repeats` runs.

use crate::output::write_text;
use crate::{check_report, machine, median};
use anyhow::{Context, Result};
use sortfirst_store::{convert, convert_generated, BrickStore, Codec};
use sortfirst_volume::bricks::BinMapping;
use sortfirst_volume::generate::GeneratorKind;
use sortfirst_volume::{Brick, ScalarType};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What `sortfirst bench store` measures; the fields are its flags.
#[derive(clap::Args, Clone, Debug)]
pub struct Config {
    /// The generated volume (Shepp–Logan), x,y,z.
    #[arg(long, default_value = "512,512,512", value_parser = crate::flags::parse_dims)]
    pub dims: [usize; 3],
    /// Sample type of the generated volume.
    #[arg(long, default_value = "u8")]
    pub scalar_type: ScalarType,
    /// Brick size.
    #[arg(long, default_value_t = sortfirst::DEFAULT_BRICK_SIZE)]
    pub brick_size: usize,
    /// Codec of the stores.
    #[arg(long, default_value = "zstd")]
    pub codec: Codec,
    /// Bricks loaded per run (the non-empty ones of the grey ramp, shuffled; at most all).
    #[arg(long, default_value_t = 2000)]
    pub bricks: usize,
    /// Runs of each measurement (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// A store of format 3 or older (one chunk file per brick, read by zarrs) of the same
    /// volume and brick size, written by an earlier sortfirst with `convert --generate
    /// shepp-logan --dims ...`: its brick loads are measured beside, the layout before shells
    /// and shards.
    #[arg(long)]
    pub old_store: Option<PathBuf>,
    /// Directory for the stores and the raw file (default: a temporary directory, removed).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Markdown report.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// Runs the benchmark and prints (or writes) its report.
pub fn run(c: &Config) -> Result<()> {
    check_report(c.output.as_deref())?;
    let tmp;
    let dir = match &c.dir {
        Some(d) => d.clone(),
        None => {
            tmp = TempDir::new("store")?;
            tmp.0.clone()
        }
    };
    let samples = c.dims.iter().product::<usize>() * c.scalar_type.size_bytes();
    let mb = samples as f64 / 1e6;
    let mut report = String::new();
    writeln!(report, "# Brick store: convert and brick loads\n")?;
    writeln!(report, "Machine: {}; load average at start {}.", machine::describe(), machine::load_average())?;
    let old_flag = c.old_store.as_ref().map(|p| format!(" --old-store {}", p.display())).unwrap_or_default();
    writeln!(
        report,
        "Command: `sortfirst bench store --dims {},{},{} --scalar-type {} --brick-size {} --codec {} --bricks {} --repeats {}{old_flag}`\n",
        c.dims[0], c.dims[1], c.dims[2], c.scalar_type, c.brick_size, c.codec, c.bricks, c.repeats
    )?;
    writeln!(
        report,
        "Volume: Shepp–Logan {:?} {} ({:.1} MB), bricks of {}, codec {}; median of {} runs.\n",
        c.dims, c.scalar_type, mb, c.brick_size, c.codec, c.repeats
    )?;

    // Convert: generated, and from a raw file.
    let raw = dir.join("volume.raw");
    let vol = sortfirst_volume::generate::generate(GeneratorKind::SheppLogan, c.dims, c.scalar_type)?;
    sortfirst_volume::formats::write_volume(&raw, &vol).context("writing the raw file")?;
    drop(vol);
    let store = dir.join("bench.zarr");
    let (mut gen_s, mut file_s) = (Vec::new(), Vec::new());
    let mut levels = 0;
    let mut stored = 0;
    for r in 0..c.repeats {
        let _ = std::fs::remove_dir_all(&store);
        let t = Instant::now();
        let s = convert_generated(
            GeneratorKind::SheppLogan,
            c.dims,
            c.scalar_type,
            None,
            &store,
            c.brick_size,
            c.codec,
            &mut |_, _| {},
        )?;
        gen_s.push(t.elapsed().as_secs_f64());
        (levels, stored) = (s.levels.len(), s.stored_bytes);
        let from_file = dir.join(format!("file{r}.zarr"));
        let t = Instant::now();
        convert(&raw, &from_file, c.brick_size, c.codec, &mut |_, _| {})?;
        file_s.push(t.elapsed().as_secs_f64());
        std::fs::remove_dir_all(&from_file)?;
    }
    let files = walk(&store)?;
    let (g, f) = (median(gen_s), median(file_s));
    writeln!(report, "## Convert\n")?;
    writeln!(report, "| input | time | MB/s of samples |\n|---|---:|---:|")?;
    writeln!(report, "| generated (`convert --generate`) | {g:.2} s | {:.0} |", mb / g)?;
    writeln!(report, "| raw file (read whole, then converted) | {f:.2} s | {:.0} |", mb / f)?;
    writeln!(
        report,
        "\nThe store: {levels} levels, {} files, {:.1} MiB on disk.\n",
        files.len(),
        stored as f64 / (1 << 20) as f64
    )?;

    // Brick loads.
    let s = BrickStore::open_with_cache(&store, 0)?;
    let mapping = s.bin_mapping();
    // Non-empty for the grey ramp: a brick holding more than the background (the minimum).
    let mut bricks: Vec<usize> =
        (0..s.grid().n_bricks()).filter(|&b| s.brick_range(b)[1] > s.value_range()[0]).collect();
    shuffle(&mut bricks);
    bricks.truncate(c.bricks);
    let n = bricks.len();
    let bytes: usize =
        bricks.iter().map(|&b| s.grid().stored(s.grid().coords(b)).1.iter().product::<usize>()).sum::<usize>()
            * c.scalar_type.size_bytes();
    writeln!(report, "## Brick loads\n")?;
    writeln!(
        report,
        "{n} bricks holding more than the background (non-empty for the grey ramp) in a shuffled order, one thread, no decoded-chunk cache; \
         per brick: read + bins and macrocell ranges.\n"
    )?;
    let old = match &c.old_store {
        Some(p) => {
            let o = BrickStore::open_with_cache(p, 0)?;
            anyhow::ensure!(
                o.header() == s.header() && o.grid() == s.grid() && o.format_version() <= 3,
                "--old-store {}: a store of format 3 or older of the same volume and brick size (found format {}, {:?})",
                p.display(),
                o.format_version(),
                o.header().dims
            );
            Some(p.clone())
        }
        None => None,
    };
    let ways: Vec<(&str, Option<&Path>, bool)> =
        [("from chunk + shell", None, false), ("assembled from chunks", None, true)]
            .into_iter()
            .chain(old.as_deref().map(|p| ("format-3 store (a file per chunk)", Some(p), false)))
            .collect();
    let header: Vec<&str> = ways.iter().map(|w| w.0).collect();
    writeln!(report, "| page cache | {} | ratios to the first |", header.join(" | "))?;
    writeln!(report, "|---|{}---:|", "---:|".repeat(ways.len()))?;
    for cold in [false, true] {
        let mut times = vec![Vec::new(); ways.len()];
        for _ in 0..c.repeats {
            for (t, &(_, path, from_chunks)) in times.iter_mut().zip(&ways) {
                // A fresh store each run: no shard index read before.
                let s = BrickStore::open_with_cache(path.unwrap_or(&store), 0)?;
                let files = walk(path.unwrap_or(&store))?;
                if cold {
                    drop_page_cache(&files);
                } else {
                    load_all(&s, &bricks, from_chunks, &mapping)?;
                }
                let start = Instant::now();
                load_all(&s, &bricks, from_chunks, &mapping)?;
                t.push(start.elapsed().as_secs_f64() * 1e3 / n as f64);
            }
        }
        let ms: Vec<f64> = times.into_iter().map(median).collect();
        let per_brick = bytes as f64 / n as f64;
        let cells: Vec<String> = ms.iter().map(|&m| format!("{m:.3} ms ({:.0} MB/s)", per_brick / (m * 1e3))).collect();
        let ratios: Vec<String> = ms[1..].iter().map(|&m| format!("{:.1}×", m / ms[0])).collect();
        writeln!(report, "| {} | {} | {} |", if cold { "cold" } else { "warm" }, cells.join(" | "), ratios.join(", "))?;
    }
    println!("{report}");
    if let Some(p) = &c.output {
        write_text(p, &report)?;
    }
    Ok(())
}

/// Loads `bricks` as a render unit's loader does: the stored region, then the brick.
fn load_all(s: &BrickStore, bricks: &[usize], from_chunks: bool, mapping: &BinMapping) -> Result<()> {
    for &b in bricks {
        let brick = if from_chunks {
            Brick::from_stored(s.read_brick_from_chunks(b)?, &s.grid(), mapping, s.grid().coords(b))?
        } else {
            s.load_brick(b)?
        };
        std::hint::black_box(brick);
    }
    Ok(())
}

/// A deterministic shuffle (xorshift), so runs load the same bricks in the same order.
fn shuffle(v: &mut [usize]) {
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    for i in (1..v.len()).rev() {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        v.swap(i, (x % (i as u64 + 1)) as usize);
    }
}

/// Every regular file under `dir`.
pub(crate) fn walk(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d)? {
            let e = e?;
            if e.file_type()?.is_dir() {
                stack.push(e.path());
            } else {
                out.push(e.path());
            }
        }
    }
    Ok(out)
}

/// Asks the kernel to drop `files` from the page cache (their pages are clean, so it can).
pub(crate) fn drop_page_cache(files: &[PathBuf]) {
    use std::os::fd::AsRawFd;
    for f in files {
        if let Ok(file) = std::fs::File::open(f) {
            // SAFETY: a valid open descriptor; the call only advises the kernel.
            unsafe { libc::posix_fadvise(file.as_raw_fd(), 0, 0, libc::POSIX_FADV_DONTNEED) };
        }
    }
}

/// A temporary directory removed when dropped.
pub(crate) struct TempDir(PathBuf);

impl TempDir {
    /// A new directory for the benchmark `name` of this process.
    pub(crate) fn new(name: &str) -> Result<Self> {
        let d = std::env::temp_dir().join(format!("sortfirst-bench-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d)?;
        Ok(TempDir(d))
    }

    pub(crate) fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
