//! `sortfirst bench culling`: whole-brick occlusion culling on sort-first units (paper §5.1,
//! §6.3).
//!
//! A unit's rays stay on the unit (sort-first), so between chunks of its front-to-back brick
//! order it can see which pixels are finished and drop every brick whose screen footprint has
//! no open ray: it is neither loaded nor rendered. This benchmark renders a rotation around the
//! upsampled MRI head on a few sort-first units of the sequential virtual cluster, each with a
//! brick cache (so loads are real copies and a culled brick that is not resident is a load
//! skipped), for a list of chunk counts (1: culling off), with the high-opacity transfer
//! function (rays terminate early, much is occluded) and the low-opacity one (almost nothing
//! is occluded). With early ray termination off no ray finishes before it leaves the volume,
//! so nothing can be culled: the low-opacity function with ERT off measures the cost of the
//! tests alone (the paper's "overhead when no occlusion occurs"). The high-opacity function
//! with ERT off and no culling is the paper's baseline "without visibility culling" (ERT is the
//! CPU ray caster's counterpart of the GPU's early depth culling). Each configuration runs
//! `--repeats` times with fresh caches; per view the median over the repeats is taken, then
//! the mean over the views.
//!
//! Reported: the render stage (ray casting, plus the wait for bricks) and the whole frame's
//! wall time (which also holds the occlusion tests between chunks, timed by neither), their
//! speed-up against culling off, and the bricks culled and loads skipped.

use crate::flags::{parse_memory, parse_size};
use crate::output::write_text;
use crate::plot::{line_plot, Series};
use crate::runs::{check_units, sequential, sort_first, sort_first_reports};
use crate::subjects::{rotation, tf_names, transfer_functions, BenchTf, UpsampledHead};
use crate::{check_report, machine, median};
use anyhow::{bail, Result};
use sortfirst::{PrepareOptions, Prepared, View, DEFAULT_BRICK_SIZE};
use sortfirst_cluster::{FrameReport, UnitFrameStats};
use sortfirst_render::RenderParams;
use sortfirst_scene::Camera;
use sortfirst_volume::memory::human_bytes;
use sortfirst_volume::BrickSource;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What `sortfirst bench culling` measures; the fields are its flags.
#[derive(clap::Args, Clone, Debug)]
pub struct Config {
    #[command(flatten)]
    pub head: UpsampledHead,
    /// Sort-first units (sequential virtual cluster).
    #[arg(long, default_value_t = 1)]
    pub units: usize,
    /// Image size (1 megapixel by default: the low-opacity runs ray-cast every sample).
    #[arg(long, default_value = "1024x768", value_parser = parse_size)]
    pub size: (usize, usize),
    /// Chunk counts: occlusion tests per frame are one fewer (1: culling off, the baseline).
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,6,8,12,16,28")]
    pub chunks: Vec<usize>,
    /// Views of the rotation, evenly spaced around the volume.
    #[arg(long, default_value_t = 4)]
    pub frames: usize,
    /// Runs of the rotation per configuration, each with fresh caches (the median is taken).
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Transfer functions: high (occluding), low (almost transparent: the tests' overhead).
    #[arg(long, value_delimiter = ',', default_value = "high,low")]
    pub tfs: Vec<BenchTf>,
    /// Each unit's brick budget (default: --budget-fraction of the non-empty bricks' bytes).
    #[arg(long, value_parser = parse_memory)]
    pub unit_memory: Option<u64>,
    /// Each unit's budget as a fraction of the non-empty bricks' bytes, without --unit-memory
    /// (1: a unit can hold every brick, so nothing streams and loads are the bricks first seen).
    #[arg(long, default_value_t = 1.0)]
    pub budget_fraction: f64,
    /// Leave out the runs with early ray termination off (the high-opacity baseline without
    /// visibility culling, and the low-opacity overhead runs).
    #[arg(long)]
    pub no_ert_off: bool,
    /// Markdown report; the plot is written beside it (.svg).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// One configuration: chunks (1 = culling off) and whether rays terminate early.
#[derive(Clone, Copy, PartialEq)]
struct Setting {
    chunks: usize,
    ert: bool,
}

/// A configuration's results: per view the median over the repeats, then the mean over views.
struct Row {
    tf: &'static str,
    config: Setting,
    m: Measures,
}

impl Row {
    fn stage_ms(&self) -> f64 {
        self.m.render_ms + self.m.load_ms
    }
}

/// What one frame measured (for one view of one run), or a configuration's summary of them.
#[derive(Clone, Copy)]
struct Measures {
    /// Ray casting (the critical unit's), its wait for bricks, and the frame's wall time.
    render_ms: f64,
    load_ms: f64,
    wall_ms: f64,
    /// Per frame, all units together: bricks in the sub-frusta, culled, loads skipped, loaded,
    /// passes, and samples taken (culling never changes them).
    needed: f64,
    culled: f64,
    skipped: f64,
    loaded: f64,
    passes: f64,
    samples: f64,
}

/// The critical unit's render and load (the largest sum), and the frame's counts.
fn per_frame(r: &FrameReport) -> Measures {
    let c = r.units.iter().max_by(|a, b| (a.load_ms + a.render_ms).total_cmp(&(b.load_ms + b.render_ms)));
    let sum = |f: &dyn Fn(&UnitFrameStats) -> usize| r.units.iter().map(f).sum::<usize>() as f64;
    Measures {
        render_ms: c.map_or(0.0, |u| u.render_ms),
        load_ms: c.map_or(0.0, |u| u.load_ms),
        wall_ms: r.wall_ms,
        needed: sum(&|u| u.bricks_needed),
        culled: sum(&|u| u.bricks_culled),
        skipped: sum(&|u| u.loads_skipped),
        loaded: sum(&|u| u.bricks_loaded),
        passes: sum(&|u| u.passes),
        samples: r.units.iter().map(|u| u.samples as f64).sum(),
    }
}

fn check_args(args: &Config) -> Result<()> {
    check_report(args.output.as_deref())?;
    check_units(&[args.units], "--units")?;
    if args.frames == 0 || args.repeats == 0 {
        bail!("--frames and --repeats must be at least 1");
    }
    if args.chunks.is_empty() || args.chunks.contains(&0) {
        bail!("--chunks: give chunk counts of at least 1, e.g. 1,2,4,6 (1: culling off)");
    }
    if !(args.budget_fraction.is_finite() && args.budget_fraction > 0.0) {
        bail!("--budget-fraction {}: must be positive", args.budget_fraction);
    }
    args.head.check()?;
    Ok(())
}

pub fn run(args: &Config) -> Result<()> {
    check_args(args)?;
    let size = args.size;
    let tfs = transfer_functions(&args.tfs, "--tfs")?;
    let load_before = machine::load_average();
    let t_all = Instant::now();
    let head = args.head.volume()?;
    let cameras = rotation(head.world_bounds(), args.frames, None);
    let d = head.dims();
    let volume = format!("MRI head {}x{}x{}", d[0], d[1], d[2]);
    // The baseline first, so every speed-up has it.
    let mut chunks = args.chunks.clone();
    chunks.sort_unstable();
    chunks.dedup();
    if chunks[0] != 1 {
        chunks.insert(0, 1);
    }
    let mut rows = Vec::new();
    let mut budgets = Vec::new();
    for (tf_name, tf) in &tfs {
        let prep = sortfirst::prepare::prepare(&head, tf, &PrepareOptions::default())?;
        let budget = budget(&prep, args);
        budgets.push((*tf_name, budget, prep.visibility.n_nonempty(), prep.source.grid().n_bricks()));
        let mut configs: Vec<Setting> = chunks.iter().map(|&c| Setting { chunks: c, ert: true }).collect();
        if !args.no_ert_off {
            // High: the baseline without any visibility culling; low: the tests' overhead.
            let ert_off = if *tf_name == "high" { &chunks[..1] } else { &chunks[..] };
            configs.extend(ert_off.iter().map(|&c| Setting { chunks: c, ert: false }));
        }
        // Repeats round-robin over the configurations, so that a busy spell of the machine
        // slows them alike rather than one configuration's runs.
        let mut runs: Vec<Vec<Vec<Measures>>> = vec![Vec::new(); configs.len()];
        for rep in 0..args.repeats {
            let t = Instant::now();
            for (config, runs) in configs.iter().zip(&mut runs) {
                runs.push(run_once(&prep, *config, budget, &cameras, size, args.units)?);
            }
            eprintln!(
                "{tf_name} TF: run {} of {} of {} configurations took {:.0} s",
                rep + 1,
                args.repeats,
                configs.len(),
                t.elapsed().as_secs_f64()
            );
        }
        for (config, runs) in configs.iter().zip(&runs) {
            let row = summarise(tf_name, *config, runs);
            eprintln!(
                "{tf_name:<4} chunks {:>2} ert {:<3}: render {:>8.1} ms + load {:>6.1} ms, wall {:>8.1} ms; per frame {:.0} culled, {:.0} loads skipped, {:.0} loaded, {:.0} passes",
                config.chunks,
                if config.ert { "on" } else { "off" },
                row.m.render_ms,
                row.m.load_ms,
                row.m.wall_ms,
                row.m.culled,
                row.m.skipped,
                row.m.loaded,
                row.m.passes,
            );
            rows.push(row);
        }
    }
    let load = (load_before, machine::load_average());
    let report = report(args, size, &volume, &budgets, &rows, &load, t_all.elapsed().as_secs_f64());
    println!("{report}");
    if let Some(p) = &args.output {
        write_text(p, &report)?;
        plot(p, &rows)?;
    }
    Ok(())
}

/// Each unit's budget in bytes: --unit-memory, or the fraction of the non-empty bricks' bytes.
fn budget(prep: &Prepared, args: &Config) -> u64 {
    args.unit_memory.unwrap_or_else(|| {
        let src = &prep.source;
        let nonempty: usize =
            (0..src.grid().n_bricks()).filter(|&b| prep.visibility.brick_nonempty[b]).map(|b| src.brick_bytes(b)).sum();
        (nonempty as f64 * args.budget_fraction).ceil() as u64
    })
}

/// One run of the rotation in `config` on fresh units (fresh caches): per view, [`per_frame`].
fn run_once(
    prep: &Prepared,
    config: Setting,
    budget: u64,
    cameras: &[Camera],
    size: (usize, usize),
    units: usize,
) -> Result<Vec<Measures>> {
    let params = RenderParams {
        ert_threshold: if config.ert { sortfirst_render::DEFAULT_ERT_THRESHOLD } else { 1.0 },
        ..RenderParams::default()
    };
    let view = View { width: size.0, height: size.1, params };
    let sf = sort_first(config.chunks, Some(budget));
    Ok(sort_first_reports(prep, &view, cameras, sf, sequential(units))?.iter().map(per_frame).collect())
}

/// A configuration's row from its runs (`runs[repeat][view]`): per view the median over the
/// runs, then the mean over the views.
fn summarise(tf: &'static str, config: Setting, runs: &[Vec<Measures>]) -> Row {
    let views = runs.iter().map(Vec::len).min().unwrap_or(0).max(1);
    let value = |f: fn(&Measures) -> f64| -> f64 {
        (0..views).map(|v| median(runs.iter().filter_map(|r| r.get(v)).map(f).collect())).sum::<f64>() / views as f64
    };
    let m = Measures {
        render_ms: value(|m| m.render_ms),
        load_ms: value(|m| m.load_ms),
        wall_ms: value(|m| m.wall_ms),
        needed: value(|m| m.needed),
        culled: value(|m| m.culled),
        skipped: value(|m| m.skipped),
        loaded: value(|m| m.loaded),
        passes: value(|m| m.passes),
        samples: value(|m| m.samples),
    };
    Row { tf, config, m }
}

/// The culling-off row of `tf` with the same early ray termination (the baseline).
fn baseline<'a>(rows: &'a [Row], tf: &str, ert: bool) -> Option<&'a Row> {
    rows.iter().find(|r| r.tf == tf && r.config == Setting { chunks: 1, ert })
}

fn report(
    args: &Config,
    (w, h): (usize, usize),
    volume: &str,
    budgets: &[(&'static str, u64, usize, usize)],
    rows: &[Row],
    load: &(String, String),
    took_s: f64,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# `sortfirst bench culling`\n");
    let _ = writeln!(
        s,
        "Machine: {}; load average {} at the start, {} at the end; the whole run took {took_s:.0} s.  ",
        machine::describe(),
        load.0,
        load.1
    );
    let _ = writeln!(
        s,
        "Command: `sortfirst bench culling --units {} --size {w}x{h} --chunks {} --frames {} --repeats {} --tfs {} --head-dims {}{}`\n",
        args.units,
        args.chunks.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(","),
        args.frames,
        args.repeats,
        tf_names(&args.tfs),
        args.head.dims,
        match args.unit_memory {
            Some(b) => format!(" --unit-memory {b}B"),
            None => format!(" --budget-fraction {}", args.budget_fraction),
        }
    );
    let _ = writeln!(
        s,
        "{volume}; {} sort-first unit(s) on the sequential virtual cluster, cost balancing, brick size {DEFAULT_BRICK_SIZE}, sample distance half the smallest spacing, a rotation of {} views around the volume. Each unit has a proximity cache (`--unit-memory`): {}. Each configuration ran {} times with fresh caches, the runs of all configurations taking turns; per view the median over the runs is taken, then the mean over the views (the first, cold view included).\n",
        args.units,
        args.frames,
        budgets
            .iter()
            .map(|(t, b, ne, n)| format!("{t} TF {} per unit ({ne} of {n} bricks non-empty)", human_bytes(*b)))
            .collect::<Vec<_>>()
            .join(", "),
        args.repeats
    );
    let _ = writeln!(
        s,
        "*render* is the ray caster's time and *load* the wait for bricks (the unit with the largest sum); *wall* is the whole frame at the display unit (on one unit: balancing, the render stage with the occlusion tests between chunks, which neither of the others times, and the image). Counts are per frame, all units together.\n"
    );
    let _ = writeln!(s, "| TF | chunks (tests) | ERT | render ms | load ms | render + load speed-up | wall ms | wall speed-up | bricks in frusta | culled | loads skipped | bricks loaded | passes | M samples |");
    let _ = writeln!(s, "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for r in rows {
        let base = baseline(rows, r.tf, r.config.ert);
        let ratio = |f: fn(&Row) -> f64| base.map_or("–".to_string(), |b| format!("{:.2}×", f(b) / f(r)));
        let _ = writeln!(
            s,
            "| {} | {} ({}) | {} | {:.1} | {:.1} | {} | {:.1} | {} | {:.0} | {:.0} | {:.0} | {:.0} | {:.1} | {:.1} |",
            r.tf,
            r.config.chunks,
            r.config.chunks - 1,
            if r.config.ert { "on" } else { "off" },
            r.m.render_ms,
            r.m.load_ms,
            ratio(Row::stage_ms),
            r.m.wall_ms,
            ratio(|r| r.m.wall_ms),
            r.m.needed,
            r.m.culled,
            r.m.skipped,
            r.m.loaded,
            r.m.passes,
            r.m.samples / 1e6
        );
    }
    if let (Some(on), Some(off)) = (baseline(rows, "high", true), baseline(rows, "high", false)) {
        let _ = writeln!(
            s,
            "\nHigh TF without occlusion culling: early ray termination alone is {:.2}× faster in render + load and {:.2}× in wall time than no visibility culling at all (ERT off).",
            off.stage_ms() / on.stage_ms(),
            off.m.wall_ms / on.m.wall_ms
        );
    }
    let _ = writeln!(s, "\nSpeed-ups are against culling off (chunks 1) with the same TF and ERT; above 1 is faster. With ERT off no brick can be culled, so the low TF's ERT-off rows are the tests' overhead alone. The paper (GPU, visible male): more than 2× with 6 depth-buffer updates against no visibility culling; with 28 updates under 1 % off the peak and under 2.5 ms of overhead where nothing is occluded; occlusion queries (whole bricks) add about 8 %.");
    s
}

/// Wall-time speed-up against chunks, one line per transfer function (ERT on).
fn plot(md: &Path, rows: &[Row]) -> Result<()> {
    let mut tfs: Vec<&str> = rows.iter().map(|r| r.tf).collect();
    tfs.dedup();
    let mut series = Vec::new();
    for tf in tfs {
        for ert in [true, false] {
            let Some(base) = baseline(rows, tf, ert) else { continue };
            let pick = |f: fn(&Row) -> f64| -> Vec<(f64, f64)> {
                rows.iter()
                    .filter(|r| r.tf == tf && r.config.ert == ert)
                    .map(|r| (r.config.chunks as f64, f(base) / f(r)))
                    .collect()
            };
            let name = format!("{tf} TF, ERT {}", if ert { "on" } else { "off" });
            if pick(|r| r.m.wall_ms).len() > 1 {
                series.push(Series { name: format!("{name}: wall"), points: pick(|r| r.m.wall_ms) });
                series.push(Series { name: format!("{name}: render + load"), points: pick(Row::stage_ms) });
            }
        }
    }
    line_plot(
        &md.with_extension("svg"),
        "occlusion culling: speed-up against culling off",
        "chunks (1 = off)",
        "speed-up (×)",
        &series,
    )
}
