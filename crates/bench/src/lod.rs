//! `sortfirst bench lod`: levels of detail on sort-first units from a multiscale store.
//!
//! - **First frame, cold**: the store opened and its first frame rendered by fresh units (empty
//!   caches) after its files are dropped from the page cache, for each `--lod-errors` value:
//!   what a user waits for before seeing the volume. Wall time on this machine (units on
//!   threads), the bricks and bytes loaded.
//! - **Image error**: the PSNR of each first frame against the finest level's (RGB, 8 bits),
//!   and the images (`lod-<error>.png` beside the report).
//! - **Loads on a rotation**: the same units frame after frame along `--frames` views
//!   `--degrees` apart, with the finest level and with each error: bricks and bytes loaded per
//!   frame, and the frame's wall time.

use crate::flags::{parse_dims, parse_memory, parse_size};
use crate::output::write_text;
use crate::store::{drop_page_cache, walk, TempDir};
use crate::subjects::{rotation, BenchTf};
use crate::{check_report, machine, median};
use anyhow::{bail, Context, Result};
use sortfirst::{prepare, run_frames, Backend, Distribution, PrepareOptions, Report, Units, View};
use sortfirst_cluster::FrameReport;
use sortfirst_scene::Camera;
use sortfirst_store::{convert_generated, Codec};
use sortfirst_volume::generate::GeneratorKind;
use sortfirst_volume::memory::human_bytes;
use sortfirst_volume::ScalarType;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What `sortfirst bench lod` measures; the fields are its flags.
#[derive(clap::Args, Clone, Debug)]
pub struct Config {
    /// The multiscale store (`sortfirst convert`); default: a Shepp–Logan phantom of --dims,
    /// converted into a temporary directory first.
    #[arg(long)]
    pub store: Option<PathBuf>,
    /// Dims of the generated phantom (without --store).
    #[arg(long, value_parser = parse_dims, default_value = "512,512,512")]
    pub dims: [usize; 3],
    #[arg(long, default_value = "1024x1024", value_parser = parse_size)]
    pub size: (usize, usize),
    /// Sort-first units (on threads).
    #[arg(long, default_value_t = 4)]
    pub units: usize,
    /// Each unit's brick budget.
    #[arg(long, default_value = "256MiB", value_parser = parse_memory)]
    pub unit_memory: u64,
    /// The `--lod-error` values measured against 0 (pixels).
    #[arg(long, value_delimiter = ',', default_value = "0.5,1,2,4")]
    pub lod_errors: Vec<f32>,
    #[arg(long, default_value = "low")]
    pub tf: BenchTf,
    /// Views of the rotation, and degrees between them.
    #[arg(long, default_value_t = 6)]
    pub frames: usize,
    #[arg(long, default_value_t = 5.0)]
    pub degrees: f32,
    /// Cold first frames per error (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// The report (Markdown); the images are written beside it.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// One run of frames: each frame's image and the display unit's report, and its wall time.
struct Frames {
    images: Vec<Vec<u8>>,
    reports: Vec<FrameReport>,
    wall_ms: Vec<f64>,
}

fn frames(prep: &sortfirst::Prepared, view: &View, cameras: &[Camera], cfg: &Config) -> Result<Frames> {
    let sf = crate::runs::sort_first(1, Some(cfg.unit_memory));
    let mut out = Frames { images: Vec::new(), reports: Vec::new(), wall_ms: Vec::new() };
    let mut t = Instant::now();
    run_frames(prep, view, cameras, &Distribution::SortFirst(sf), Units::new(Backend::Threads, cfg.units), |f| {
        out.wall_ms.push(t.elapsed().as_secs_f64() * 1e3);
        if let Report::SortFirst(r) = f.report {
            out.reports.push(r);
        }
        out.images.push(f.rgba);
        t = Instant::now();
        Ok(())
    })?;
    Ok(out)
}

/// PSNR (dB) of RGBA8 `got` against `want`, over the colour channels; infinite when equal.
pub fn psnr(got: &[u8], want: &[u8]) -> f64 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for (g, w) in got.chunks_exact(4).zip(want.chunks_exact(4)) {
        for c in 0..3 {
            let d = g[c] as f64 - w[c] as f64;
            sum += d * d;
            n += 1;
        }
    }
    if sum == 0.0 {
        return f64::INFINITY;
    }
    10.0 * (255.0f64 * 255.0 / (sum / n as f64)).log10()
}

fn loads(r: &FrameReport) -> (usize, u64) {
    r.units.iter().fold((0, 0), |(n, b), u| (n + u.bricks_loaded, b + u.bytes_loaded))
}

pub fn run(cfg: &Config) -> Result<()> {
    check_report(cfg.output.as_deref())?;
    if cfg.units == 0 || cfg.frames == 0 || cfg.repeats == 0 {
        bail!("--units, --frames and --repeats must be at least 1");
    }
    if cfg.lod_errors.iter().any(|e| !(e.is_finite() && *e > 0.0)) {
        bail!("--lod-errors: pixels above 0 (0, the finest level, is always measured)");
    }
    let t_all = Instant::now();
    let load_at_start = machine::load_average();
    let _tmp;
    let (store, made) = match &cfg.store {
        Some(p) => (p.clone(), None),
        None => {
            let dir = TempDir::new("lod")?;
            let path = dir.path().join("phantom.zarr");
            eprintln!("converting a {:?} Shepp-Logan phantom into {} ...", cfg.dims, path.display());
            let t = Instant::now();
            let s = convert_generated(
                GeneratorKind::SheppLogan,
                cfg.dims,
                ScalarType::U8,
                None,
                &path,
                32,
                Codec::Zstd,
                &mut |_, _| {},
            )?;
            _tmp = dir;
            (path, Some((s, t.elapsed())))
        }
    };
    let tf = cfg.tf.transfer_function()?;
    let opts = PrepareOptions::default();
    let files = walk(&store)?;
    let errors: Vec<f32> = std::iter::once(0.0).chain(cfg.lod_errors.iter().copied()).collect();
    let (w, h) = cfg.size;

    // First frames, cold.
    let mut first: Vec<(f32, Vec<f64>, FrameReport, Vec<u8>)> = Vec::new();
    let mut levels = 0;
    let mut header = None;
    for &e in &errors {
        let mut times = Vec::new();
        let mut last = None;
        for _ in 0..cfg.repeats {
            drop_page_cache(&files);
            let t = Instant::now();
            let prep = prepare::prepare_store(&store, &tf, &opts)?;
            let view =
                View { params: sortfirst::RenderParams { lod_error: e, ..Default::default() }, ..View::new(w, h) };
            let cam = rotation(prep.world_bounds(), 1, Some(cfg.degrees));
            let mut f = frames(&prep, &view, &cam, cfg)?;
            times.push(t.elapsed().as_secs_f64() * 1e3);
            levels = prep.source.levels().levels();
            header = Some(prep.header.clone());
            last = Some((f.reports.remove(0), f.images.remove(0)));
        }
        let (report, image) = last.expect("at least one repeat");
        eprintln!("lod-error {e}: first frame {:.0} ms (median)", median(times.clone()));
        first.push((e, times, report, image));
    }
    let header = header.expect("a first frame");
    if levels < 2 {
        bail!(
            "{} has one level: levels of detail need a multiscale store (`sortfirst convert` writes one)",
            store.display()
        );
    }

    // Rotations, warm units frame after frame.
    let prep = prepare::prepare_store(&store, &tf, &opts)?;
    let cams = rotation(prep.world_bounds(), cfg.frames, Some(cfg.degrees));
    let mut rotations = Vec::new();
    for &e in &errors {
        let view = View { params: sortfirst::RenderParams { lod_error: e, ..Default::default() }, ..View::new(w, h) };
        rotations.push((e, frames(&prep, &view, &cams, cfg)?));
    }

    // The report.
    let mut r = String::new();
    writeln!(r, "# Levels of detail: first frame, image error, loads\n")?;
    writeln!(
        r,
        "Machine: {}; load average at start {load_at_start}, at the end {}.",
        machine::describe(),
        machine::load_average()
    )?;
    let mut cmd = format!(
        "`sortfirst bench lod --size {w}x{h} --units {} --unit-memory {}B --lod-errors {} --tf {} --frames {} --degrees {} --repeats {}",
        cfg.units,
        cfg.unit_memory,
        cfg.lod_errors.iter().map(|e| e.to_string()).collect::<Vec<_>>().join(","),
        cfg.tf.name(),
        cfg.frames,
        cfg.degrees,
        cfg.repeats
    );
    match &cfg.store {
        Some(p) => write!(cmd, " --store {}`", p.display())?,
        None => write!(cmd, " --dims {}`", cfg.dims.map(|d| d.to_string()).join(","))?,
    }
    writeln!(r, "Command: {cmd} ({:.0} s in all).\n", t_all.elapsed().as_secs_f64())?;
    write!(r, "Store: {:?} {}, {levels} levels", header.dims, header.scalar_type)?;
    if let Some((s, t)) = &made {
        write!(
            r,
            " (converted here in {:.1} s: {} bricks, {} on disk)",
            t.as_secs_f64(),
            s.n_bricks,
            human_bytes(s.stored_bytes)
        )?;
    }
    writeln!(
        r,
        ". {} sort-first units on threads (cost balance, {} proximity cache each), {}×{} pixels, the {} transfer function; \
         each region of the finest brick grid at the coarsest level whose voxels project to at most `--lod-error` pixels.\n",
        cfg.units,
        human_bytes(cfg.unit_memory),
        w,
        h,
        cfg.tf.name()
    )?;
    writeln!(r, "## First frame, cold\n")?;
    writeln!(
        r,
        "The store's files dropped from the page cache, the store opened, fresh units render the first view. Median of {} runs.\n",
        cfg.repeats
    )?;
    writeln!(r, "| `--lod-error` | open + first frame | bricks loaded | bytes loaded | PSNR against 0 | image |")?;
    writeln!(r, "|---:|---:|---:|---:|---:|---|")?;
    let want = first[0].3.clone();
    let dir = cfg.output.as_deref().and_then(Path::parent).map(Path::to_path_buf);
    for (e, times, report, image) in &first {
        let (bricks, bytes) = loads(report);
        let p = psnr(image, &want);
        let name = format!("lod-{e}.png");
        if let Some(d) = &dir {
            sortfirst::write_png_rgb(&d.join(&name), w, h, &sortfirst::rgb_of(image))
                .with_context(|| format!("writing {name}"))?;
        }
        let p = if p.is_infinite() { "—".to_string() } else { format!("{p:.1} dB") };
        writeln!(r, "| {e} | {:.0} ms | {bricks} | {} | {p} | {name} |", median(times.clone()), human_bytes(bytes))?;
    }
    writeln!(r, "\n## Loads on a rotation\n")?;
    writeln!(
        r,
        "{} views {}° apart, the same units throughout; per frame: bricks loaded / MB loaded / wall ms.\n",
        cfg.frames, cfg.degrees
    )?;
    let head: Vec<String> = (0..cfg.frames).map(|f| format!("frame {f}")).collect();
    writeln!(r, "| `--lod-error` | {} | total bytes |", head.join(" | "))?;
    writeln!(r, "|---:|{}---:|", "---:|".repeat(cfg.frames))?;
    for (e, f) in &rotations {
        let cells: Vec<String> = f
            .reports
            .iter()
            .zip(&f.wall_ms)
            .map(|(rep, ms)| {
                let (n, b) = loads(rep);
                format!("{n} / {:.1} / {ms:.0}", b as f64 / 1e6)
            })
            .collect();
        let total: u64 = f.reports.iter().map(|rep| loads(rep).1).sum();
        writeln!(r, "| {e} | {} | {} |", cells.join(" | "), human_bytes(total))?;
    }
    print!("{r}");
    if let Some(p) = &cfg.output {
        write_text(p, &r)?;
    }
    Ok(())
}
