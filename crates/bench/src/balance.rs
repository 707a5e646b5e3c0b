//! `sortfirst bench balance`: load balance quality and overhead (paper Table 2, §6.2).
//!
//! Quality: 16 units on the sequential virtual cluster (each unit timed alone), a 2-megapixel
//! image, an exploration path taken with 0, 2 and 4 frames skipped between frames: per frame
//! the slowest minus the fastest unit render time, averaged over frames ± its standard
//! deviation, for cost- and performance-based balancing. Overhead: the balancing stage's time
//! and bytes for 4 to 32 units and 1 to 4 megapixels.

use crate::flags::parse_size;
use crate::output::write_text;
use crate::plot::{line_plot, Series};
use crate::runs::{sequential, sort_first_reports};
use crate::subjects::{exploration, BenchTf, UpsampledHead};
use crate::{check_report, machine, median};
use anyhow::{Context, Result};
use sortfirst::{FrameOptions, PrepareOptions, Prepared, SortFirst, View};
use sortfirst_balance::{Balancer, DEFAULT_COST_FACTOR};
use sortfirst_cluster::FrameReport;
use sortfirst_comm::NetworkModel;
use sortfirst_scene::Camera;
use sortfirst_volume::generate::{self, GeneratorKind};
use sortfirst_volume::{ScalarType, Volume};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What `sortfirst bench balance` measures; the fields are its flags.
#[derive(clap::Args, Clone, Debug)]
pub struct Config {
    #[command(flatten)]
    pub head: UpsampledHead,
    /// Edge of the generated Shepp–Logan cube.
    #[arg(long, default_value_t = 512)]
    pub phantom_dims: usize,
    #[arg(long, default_value_t = 16)]
    pub units: usize,
    /// Image of the quality runs (2 megapixels by default).
    #[arg(long, default_value = "1920x1080", value_parser = parse_size)]
    pub size: (usize, usize),
    /// Frames of the exploration path.
    #[arg(long, default_value_t = 60)]
    pub frames: usize,
    /// Frames skipped between rendered frames.
    #[arg(long, value_delimiter = ',', default_value = "0,2,4")]
    pub skips: Vec<usize>,
    /// Unit counts and megapixels of the overhead runs.
    #[arg(long, value_delimiter = ',', default_value = "4,8,16,32")]
    pub overhead_units: Vec<usize>,
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    pub overhead_mpix: Vec<usize>,
    /// Markdown report; SVG plots are written beside it.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// Runs `cams` on `n` sequential units balanced by `balancer` and returns rank 0's reports.
fn run_units(
    prep: &Prepared,
    size: (usize, usize),
    cams: &[Camera],
    n: usize,
    balancer: Balancer,
) -> Result<Vec<FrameReport>> {
    let sort_first = SortFirst { frame: FrameOptions { balancer, ..FrameOptions::default() }, ..SortFirst::default() };
    sort_first_reports(prep, &View::new(size.0, size.1), cams, sort_first, sequential(n))
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    (m, (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt())
}

struct Quality {
    volume: String,
    skip: usize,
    balancer: Balancer,
    spread: (f64, f64),
    fraction: f64,
    frames: usize,
}

pub fn run(args: &Config) -> Result<()> {
    check_report(args.output.as_deref())?;
    let size = args.size;
    let load_before = machine::load_average();
    let head = args.head.volume()?;
    let n = args.phantom_dims;
    let phantom = generate::generate(GeneratorKind::SheppLogan, [n, n, n], ScalarType::U8)?;
    let tf = BenchTf::Low.transfer_function()?;
    let volumes: [(String, &Volume); 2] = [
        (format!("MRI head {}x{}x{}", head.dims()[0], head.dims()[1], head.dims()[2]), &head),
        (format!("Shepp-Logan {n}^3"), &phantom),
    ];
    let mut quality = Vec::new();
    let mut overhead = Vec::new();
    for (vi, (name, vol)) in volumes.iter().enumerate() {
        let prep = sortfirst::prepare::prepare(vol, &tf, &PrepareOptions::default())?;
        let path = exploration(vol.world_bounds(), args.frames);
        for &skip in &args.skips {
            let cams: Vec<Camera> = path.iter().step_by(skip + 1).cloned().collect();
            for balancer in [Balancer::Cost, Balancer::Performance] {
                let reports = run_units(&prep, size, &cams, args.units, balancer)?;
                // The first frame has no previous times for the performance balancer: skip it.
                let frames = &reports[1.min(reports.len())..];
                let spreads: Vec<f64> = frames.iter().map(|r| r.render_spread().0 - r.render_spread().1).collect();
                let means: Vec<f64> = frames
                    .iter()
                    .map(|r| r.units.iter().map(|u| u.render_ms).sum::<f64>() / r.units.len() as f64)
                    .collect();
                let spread = mean_std(&spreads);
                let fraction = spread.0 / mean_std(&means).0;
                eprintln!(
                    "{name:<28} skip {skip} {balancer:<12} slowest-fastest {:.2} ± {:.2} ms ({:.0}% of the mean unit time) over {} frames",
                    spread.0,
                    spread.1,
                    fraction * 100.0,
                    frames.len()
                );
                quality.push(Quality { volume: name.clone(), skip, balancer, spread, fraction, frames: frames.len() });
            }
        }
        if vi == 0 {
            overhead = overhead_runs(&prep, &path, args)?;
        }
    }
    let load = (load_before, machine::load_average());
    let report = report(args, size, &quality, &overhead, &load);
    println!("{report}");
    if let Some(p) = &args.output {
        write_text(p, &report)?;
        plots(p, args, &quality, &overhead)?;
    }
    Ok(())
}

struct Overhead {
    units: usize,
    mpix: usize,
    compute_ms: f64,
    modelled_ms: f64,
    staged_bytes: usize,
    full_bytes: usize,
}

fn overhead_runs(prep: &Prepared, path: &[Camera], args: &Config) -> Result<Vec<Overhead>> {
    let net = NetworkModel::gigabit();
    let mut out = Vec::new();
    for &mpix in &args.overhead_mpix {
        let edge = ((mpix as f64 * 1024.0 * 1024.0).sqrt()).round() as usize;
        for &units in &args.overhead_units {
            let reports = run_units(prep, (edge, edge), &path[..3.min(path.len())], units, Balancer::Cost)?;
            let compute: Vec<f64> =
                reports.iter().map(|r| r.units.iter().map(|u| u.balance_ms).fold(0.0, f64::max)).collect();
            let modelled: Vec<f64> = reports.iter().map(|r| r.modelled_balance_ms(&net)).collect();
            let last = reports.last().context("no frame")?;
            let o = Overhead {
                units,
                mpix,
                compute_ms: median(compute),
                modelled_ms: median(modelled),
                staged_bytes: last.units.iter().map(|u| u.balance_stage1_bytes + u.balance_stage2_bytes).sum(),
                full_bytes: last.full_sat_bytes,
            };
            eprintln!(
                "overhead {units:>2} units {mpix} MP ({edge}²): {:.2} ms compute, {:.2} ms with gigabit, {} B staged vs {} B whole SAT",
                o.compute_ms, o.modelled_ms, o.staged_bytes, o.full_bytes
            );
            out.push(o);
        }
    }
    Ok(out)
}

fn report(args: &Config, size: (usize, usize), q: &[Quality], o: &[Overhead], load: &(String, String)) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# `sortfirst bench balance`\n");
    let _ =
        writeln!(s, "Machine: {}; load average {} at the start, {} at the end.  ", machine::describe(), load.0, load.1);
    let _ = writeln!(
        s,
        "Command: `sortfirst bench balance --units {} --size {}x{} --frames {} --skips {}` — sequential virtual cluster (each unit timed alone), exploration path, low-opacity TF, brick size {}, cost grid factor {DEFAULT_COST_FACTOR}.\n",
        args.units,
        size.0,
        size.1,
        args.frames,
        args.skips.iter().map(|k| k.to_string()).collect::<Vec<_>>().join(","),
        sortfirst::DEFAULT_BRICK_SIZE
    );
    let _ = writeln!(s, "## Slowest minus fastest unit render time (Table 2)\n");
    let _ = writeln!(s, "| volume | frames skipped | balancer | ms (mean ± sd) | of the mean unit time | frames |\n|---|---:|---|---:|---:|---:|");
    for r in q {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.2} ± {:.2} | {:.0}% | {} |",
            r.volume,
            r.skip,
            r.balancer,
            r.spread.0,
            r.spread.1,
            r.fraction * 100.0,
            r.frames
        );
    }
    let _ = writeln!(s, "\nThe paper (visible male, 16 units, 2 MP): performance-based 5.67 ± 2.54, 12.39 ± 4.42, 18.08 ± 6.65 ms; cost-based 7.55 ± 2.23, 6.87 ± 1.06, 6.93 ± 1.18 ms for 0, 2, 4 frames skipped.\n");
    let _ = writeln!(s, "## Balancing overhead per frame (cost-based, staged)\n");
    let _ = writeln!(s, "| units | megapixels | compute ms (slowest unit) | with gigabit all-gathers, ms | bytes moved (all units) | whole SAT bytes |\n|---:|---:|---:|---:|---:|---:|");
    for r in o {
        let _ = writeln!(
            s,
            "| {} | {} | {:.2} | {:.2} | {} | {} |",
            r.units, r.mpix, r.compute_ms, r.modelled_ms, r.staged_bytes, r.full_bytes
        );
    }
    s
}

fn plots(md: &Path, args: &Config, q: &[Quality], o: &[Overhead]) -> Result<()> {
    let mut series = Vec::new();
    let mut names: Vec<&str> = q.iter().map(|r| r.volume.as_str()).collect();
    names.dedup();
    for v in names {
        for b in [Balancer::Cost, Balancer::Performance] {
            let points =
                q.iter().filter(|r| r.volume == v && r.balancer == b).map(|r| (r.skip as f64, r.spread.0)).collect();
            series.push(Series { name: format!("{v}, {b}"), points });
        }
    }
    line_plot(
        &md.with_extension("svg"),
        &format!("{} units: slowest − fastest unit render time", args.units),
        "frames skipped",
        "ms",
        &series,
    )?;
    let series: Vec<Series> = args
        .overhead_mpix
        .iter()
        .map(|&mp| Series {
            name: format!("{mp} MP"),
            points: o.iter().filter(|r| r.mpix == mp).map(|r| (r.units as f64, r.modelled_ms)).collect(),
        })
        .collect();
    let path = md
        .with_file_name(format!("{}-overhead.svg", md.file_stem().and_then(|s| s.to_str()).unwrap_or("bench-balance")));
    line_plot(&path, "cost-based balancing per frame (gigabit model)", "units", "ms", &series)
}
