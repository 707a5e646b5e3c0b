//! `sortfirst bench caching`: LRU against proximity caching (paper §4.2, §6.1, Table 1).
//!
//! For 9 and 16 units along the exploration path, every unit's requests are the non-empty
//! bricks its sub-frustum touches (front to back), with its frustum as a cone, under a memory
//! budget that forces eviction. The caches are replayed synchronously (no rendering needed:
//! which bricks load depends only on the requests), so the counts are exact and repeatable.
//! Reported: the percentage of frames, averaged over units, whose cache misses exceed a
//! threshold, for LRU and for proximity with precache = threshold; total bricks loaded; the
//! worst frame's loads.

use crate::flags::parse_size;
use crate::output::write_text;
use crate::plot::{line_plot, Series};
use crate::subjects::{exploration, UpsampledHead};
use crate::{check_report, machine};
use anyhow::{Context, Result};
use sortfirst::{PrepareOptions, Prepared};
use sortfirst_balance::{cost_partition_full, mesh_shape, CostGrid, GridDims, DEFAULT_COST_FACTOR};
use sortfirst_cache::{percent_frames_above, simulate, Budget, FrameRequest, FrameStats, Policy};
use sortfirst_cluster::view_bound;
use sortfirst_render::cost::cell_costs;
use sortfirst_render::frustum::{frustum_bricks, sort_front_to_back};
use sortfirst_render::Rect;
use sortfirst_scene::camera::CameraFrame;
use sortfirst_scene::TransferFunction;
use sortfirst_volume::memory::human_bytes;
use sortfirst_volume::BrickSource;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What `sortfirst bench caching` measures; the fields are its flags.
#[derive(clap::Args, Clone, Debug)]
pub struct Config {
    #[command(flatten)]
    pub head: UpsampledHead,
    #[arg(long, value_delimiter = ',', default_value = "9,16")]
    pub units: Vec<usize>,
    #[arg(long, default_value = "1920x1080", value_parser = parse_size)]
    pub size: (usize, usize),
    /// The exploration path (default: paths/mni-head-exploration.json's kind, generated for
    /// the upsampled head, of --frames frames).
    #[arg(long, default_value_t = 300)]
    pub frames: usize,
    #[arg(long, default_value_t = 32)]
    pub brick_size: usize,
    /// Each unit's budget as a fraction of the non-empty bricks' bytes (the paper: 850 MB of
    /// 1.6 GB).
    #[arg(long, default_value_t = 0.53)]
    pub budget_fraction: f64,
    #[arg(long, value_delimiter = ',', default_value = "2,4,6,8,10")]
    pub thresholds: Vec<usize>,
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// Per unit, the requests of every frame (the cost-balanced partition of each frame).
fn requests(prep: &Prepared, frames: &[CameraFrame], n: usize) -> Result<Vec<Vec<FrameRequest>>> {
    let candidates: Vec<usize> =
        (0..prep.bricked().bricks().len()).filter(|&b| prep.visibility.brick_nonempty[b]).collect();
    let mut per_unit = vec![Vec::new(); n];
    for frame in frames {
        let (w, h) = (frame.width, frame.height);
        let dims = GridDims::new(w, h, DEFAULT_COST_FACTOR)?;
        let costs =
            cell_costs(&prep.source, &prep.visibility, frame, DEFAULT_COST_FACTOR, Rect::full(dims.gw(), dims.gh()));
        let partition = cost_partition_full(&CostGrid::new(dims, costs)?, &mesh_shape(n, w, h));
        for (u, rect) in partition.regions().into_iter().enumerate() {
            let mut bricks = frustum_bricks(&prep.source, &prep.visibility, frame, rect);
            sort_front_to_back(&prep.source, frame, &mut bricks);
            per_unit[u].push(
                FrameRequest::new(bricks).with_bound(view_bound(frame, rect)).with_candidates(candidates.clone()),
            );
        }
    }
    Ok(per_unit)
}

struct Row {
    units: usize,
    threshold: usize,
    lru: f64,
    proximity: f64,
    lru_loads: usize,
    prox_loads: usize,
    lru_worst: usize,
    prox_worst: usize,
}

pub fn run(args: &Config) -> Result<()> {
    check_report(args.output.as_deref())?;
    let (w, h) = args.size;
    let head = args.head.volume()?;
    let tf = TransferFunction::builtin("grey-ramp").context("built-in grey-ramp")?;
    let prep = sortfirst::prepare::prepare(
        &head,
        &tf,
        &PrepareOptions { brick_size: args.brick_size, ..PrepareOptions::default() },
    )?;
    let sizes: Vec<usize> = prep.bricked().bricks().iter().map(|b| b.size_bytes()).collect();
    let nonempty: usize = sizes.iter().zip(&prep.visibility.brick_nonempty).filter(|(_, &ne)| ne).map(|(s, _)| s).sum();
    let budget = Budget::bytes((nonempty as f64 * args.budget_fraction) as usize);
    let layout = prep.source.layout();
    let frames: Vec<CameraFrame> =
        exploration(head.world_bounds(), args.frames).iter().map(|c| c.frame(w, h)).collect();
    eprintln!(
        "{} non-empty of {} bricks ({}), budget {} per unit",
        prep.visibility.n_nonempty(),
        sizes.len(),
        human_bytes(nonempty as u64),
        human_bytes(budget.get() as u64)
    );
    let mut rows = Vec::new();
    for &n in &args.units {
        let reqs = requests(&prep, &frames, n)?;
        // The first frame fills the empty caches alike for both policies: left out of the counts.
        let replay = |policy: Policy| -> Result<Vec<Vec<FrameStats>>> {
            reqs.iter()
                .map(|r| {
                    let mut f = simulate(policy, budget, &layout, &sizes, r).map_err(|e| anyhow::anyhow!("{e}"))?;
                    f.remove(0);
                    Ok(f)
                })
                .collect()
        };
        let lru = replay(Policy::Lru)?;
        for &t in &args.thresholds {
            let prox = replay(Policy::Proximity { precache: t })?;
            let avg = |units: &[Vec<FrameStats>]| {
                units.iter().map(|f| percent_frames_above(f, t)).sum::<f64>() / units.len() as f64
            };
            let loads = |units: &[Vec<FrameStats>]| units.iter().flatten().map(|f| f.loads()).sum::<usize>();
            let worst = |units: &[Vec<FrameStats>]| units.iter().flatten().map(|f| f.loads()).max().unwrap_or(0);
            let row = Row {
                units: n,
                threshold: t,
                lru: avg(&lru),
                proximity: avg(&prox),
                lru_loads: loads(&lru),
                prox_loads: loads(&prox),
                lru_worst: worst(&lru),
                prox_worst: worst(&prox),
            };
            eprintln!(
                "{n:>2} units, threshold {t:>2}: LRU {:5.1}% proximity {:5.1}% of frames above; loads {} vs {}, worst frame {} vs {}",
                row.lru, row.proximity, row.lru_loads, row.prox_loads, row.lru_worst, row.prox_worst
            );
            rows.push(row);
        }
    }
    let report = report(args, (w, h), &prep, nonempty, budget, &rows);
    println!("{report}");
    if let Some(p) = &args.output {
        write_text(p, &report)?;
        plot(p, args, &rows)?;
    }
    Ok(())
}

fn report(
    args: &Config,
    (w, h): (usize, usize),
    prep: &Prepared,
    nonempty: usize,
    budget: Budget,
    rows: &[Row],
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# `sortfirst bench caching`\n");
    let _ = writeln!(
        s,
        "Machine: {} (the replay counts bricks; it does not depend on the machine).  ",
        machine::describe()
    );
    let dims = prep.bricked().grid().dims();
    let _ = writeln!(
        s,
        "Command: `sortfirst bench caching --units {} --size {w}x{h} --frames {} --brick-size {} --budget-fraction {}` — the MRI head upsampled to {}x{}x{}, grey-ramp TF: {} of {} bricks non-empty ({}); budget {} per unit; cost-balanced partitions of each frame of the exploration path; the first frame (every cache empty) is left out.\n",
        args.units.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(","),
        args.frames,
        args.brick_size,
        args.budget_fraction,
        dims[0], dims[1], dims[2],
        prep.visibility.n_nonempty(),
        prep.bricked().bricks().len(),
        human_bytes(nonempty as u64),
        human_bytes(budget.get() as u64)
    );
    let _ = writeln!(s, "| units | threshold | LRU: frames above | proximity: frames above | bricks loaded LRU / proximity | worst frame LRU / proximity |\n|---:|---:|---:|---:|---:|---:|");
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {:.1}% | {:.1}% | {} / {} | {} / {} |",
            r.units, r.threshold, r.lru, r.proximity, r.lru_loads, r.prox_loads, r.lru_worst, r.prox_worst
        );
    }
    let _ = writeln!(s, "\nThe paper (visible male, 125³ bricks, 850 MB per unit), 9 units: LRU 27.2 / 19.5 / 12.9 / 10.4 / 9.3 %, proximity 15.3 / 9.0 / 6.3 / 4.4 / 2.0 %; 16 units: LRU 25.3 / 17.0 / 11.6 / 8.9 / 6.8 %, proximity 11.5 / 6.2 / 4.3 / 2.5 / 1.1 % for thresholds 2 to 10.");
    s
}

fn plot(md: &Path, args: &Config, rows: &[Row]) -> Result<()> {
    let mut series = Vec::new();
    for &n in &args.units {
        let pick = |f: &dyn Fn(&Row) -> f64| {
            rows.iter().filter(|r| r.units == n).map(|r| (r.threshold as f64, f(r))).collect()
        };
        series.push(Series { name: format!("{n} units, LRU"), points: pick(&|r| r.lru) });
        series.push(Series { name: format!("{n} units, proximity"), points: pick(&|r| r.proximity) });
    }
    line_plot(
        &md.with_extension("svg"),
        "frames whose cache misses exceed the threshold",
        "threshold (bricks)",
        "% of frames",
        &series,
    )
}
