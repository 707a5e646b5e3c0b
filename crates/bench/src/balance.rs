//! `sortfirst bench balance`: how well the balancers balance (paper Table 2, §6.2) and what
//! balancing costs.
//!
//! Quality: 16 and 32 units on the sequential virtual cluster (each unit timed alone), a
//! 2-megapixel image, an exploration path taken with 0, 2 and 4 frames skipped between frames,
//! both volumes and both transfer functions: per frame the slowest unit's render time over the
//! mean unit's (median over the frames) and the slowest minus the fastest (Table 2), for the
//! predicted cost (`cost`), the paper's ray length (`ray-length`) and the performance heuristic.
//! Beside them, measured in the same run: the noise floor (the same partitions rendered twice),
//! the least-squares fit of unit render times to the work the cost predicts (where
//! `CostWeights::FITTED` comes from), and per cost cell the correlation of each cost with the
//! measured time of the cell's pixels. Overhead: the balancing stage's share of the frame, and
//! its time and bytes for 4 to 32 units and 1 to 4 megapixels.

use crate::fit::{least_squares, pearson, Fit};
use crate::flags::parse_size;
use crate::output::write_text;
use crate::plot::{line_plot, Series};
use crate::runs::{check_units, sequential, sort_first_reports};
use crate::subjects::{exploration, transfer_functions, BenchTf, UpsampledHead};
use crate::{check_report, machine, median, ms};
use anyhow::{bail, Context, Result};
use sortfirst::{FrameOptions, PrepareOptions, Prepared, SortFirst, View};
use sortfirst_balance::{Balancer, GridDims, DEFAULT_COST_FACTOR};
use sortfirst_cluster::{FrameReport, UnitFrameStats};
use sortfirst_comm::NetworkModel;
use sortfirst_render::cost::{cell_costs, CostView, CostWeights};
use sortfirst_render::Rect;
use sortfirst_scene::Camera;
use sortfirst_volume::generate::{self, GeneratorKind};
use sortfirst_volume::{ScalarType, Volume};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What `sortfirst bench balance` measures; the fields are its flags.
#[derive(clap::Args, Clone, Debug)]
pub struct Config {
    #[command(flatten)]
    pub head: UpsampledHead,
    /// Edge of the generated Shepp–Logan cube.
    #[arg(long, default_value_t = 512)]
    pub phantom_dims: usize,
    /// Unit counts of the quality runs.
    #[arg(long, value_delimiter = ',', default_value = "16,32")]
    pub units: Vec<usize>,
    /// Image of the quality runs (2 megapixels by default).
    #[arg(long, default_value = "1920x1080", value_parser = parse_size)]
    pub size: (usize, usize),
    /// Frames of the exploration path.
    #[arg(long, default_value_t = 60)]
    pub frames: usize,
    /// Frames skipped between rendered frames.
    #[arg(long, value_delimiter = ',', default_value = "0,2,4")]
    pub skips: Vec<usize>,
    /// Transfer functions: low, high or both.
    #[arg(long, value_delimiter = ',', default_value = "low,high")]
    pub tfs: Vec<BenchTf>,
    /// Frames of the noise-floor runs (the first of the path), each rendered twice.
    #[arg(long, default_value_t = 8)]
    pub noise_frames: usize,
    /// Views (evenly spaced along the path) whose cost cells are timed one by one.
    #[arg(long, default_value_t = 2)]
    pub cell_views: usize,
    /// Unit counts and megapixels of the overhead runs.
    #[arg(long, value_delimiter = ',', default_value = "4,8,16,32")]
    pub overhead_units: Vec<usize>,
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    pub overhead_mpix: Vec<usize>,
    /// Markdown report; SVG plots are written beside it.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// The balancers compared, in the report's order.
const BALANCERS: [Balancer; 3] = [Balancer::Cost, Balancer::RayLength, Balancer::Performance];

/// The slowest/mean targets per unit count.
fn target(units: usize) -> Option<f64> {
    match units {
        16 => Some(1.15),
        32 => Some(1.25),
        _ => None,
    }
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

/// One volume and transfer function.
#[derive(Clone, PartialEq)]
struct Subject {
    volume: String,
    tf: &'static str,
}

struct Quality {
    subject: Subject,
    units: usize,
    skip: usize,
    balancer: Balancer,
    /// Median over frames of slowest / mean unit render time.
    imbalance: f64,
    /// Slowest minus fastest (ms): mean and standard deviation over frames, and the mean's
    /// share of the mean unit time.
    spread: (f64, f64),
    fraction: f64,
    frames: usize,
}

struct Noise {
    subject: Subject,
    units: usize,
    floor: f64,
}

struct CellCheck {
    subject: Subject,
    view: usize,
    cells: usize,
    r_cost: f64,
    r_ray_length: f64,
    estimate_ms: f64,
}

/// The balancing stage's share of the frame (cost balancer, no frames skipped).
struct Share {
    subject: Subject,
    units: usize,
    compute_ms: f64,
    modelled_ms: f64,
    frame_ms: f64,
}

/// One unit's frame, for the fit: what it did and how long it took.
struct Point {
    subject: usize,
    /// Which quality run and frame.
    run: usize,
    frame: usize,
    x: Vec<f64>,
    ms: f64,
}

/// The fit's columns: the work the cost predicts, and a constant per unit.
const FEATURES: [&str; 5] = ["samples", "brick segments", "macrocell segments", "rays in volume", "per unit"];

fn features(u: &UnitFrameStats) -> Vec<f64> {
    vec![u.samples as f64, u.brick_segments as f64, u.macro_segments as f64, u.rays_in_volume as f64, 1.0]
}

struct Results {
    quality: Vec<Quality>,
    noise: Vec<Noise>,
    cells: Vec<CellCheck>,
    shares: Vec<Share>,
    points: Vec<Point>,
    subjects: Vec<Subject>,
}

pub fn run(args: &Config) -> Result<()> {
    check_report(args.output.as_deref())?;
    check_units(&args.units, "--units")?;
    let t_run = Instant::now();
    let load_before = machine::load_average();
    let head = args.head.volume()?;
    let n = args.phantom_dims;
    let phantom = generate::generate(GeneratorKind::SheppLogan, [n, n, n], ScalarType::U8)?;
    let volumes: [(String, &Volume); 2] = [
        (format!("MRI head {}x{}x{}", head.dims()[0], head.dims()[1], head.dims()[2]), &head),
        (format!("Shepp-Logan {n}^3"), &phantom),
    ];
    let tfs = transfer_functions(&args.tfs, "--tfs")?;
    let mut res = Results {
        quality: Vec::new(),
        noise: Vec::new(),
        cells: Vec::new(),
        shares: Vec::new(),
        points: Vec::new(),
        subjects: Vec::new(),
    };
    let mut overhead = Vec::new();
    for (vi, (name, vol)) in volumes.iter().enumerate() {
        let path = exploration(vol.world_bounds(), args.frames);
        for (ti, (tf_name, tf)) in tfs.iter().enumerate() {
            let subject = Subject { volume: name.clone(), tf: tf_name };
            res.subjects.push(subject.clone());
            let prep = sortfirst::prepare::prepare(vol, tf, &PrepareOptions::default())?;
            check_cells(&prep, &path, args, &subject, &mut res)?;
            for &units in &args.units {
                noise_floor(&prep, &path, args, units, &subject, &mut res)?;
                for &skip in &args.skips {
                    let cams: Vec<Camera> = path.iter().step_by(skip + 1).cloned().collect();
                    for balancer in BALANCERS {
                        quality_run(&prep, &cams, args, units, skip, balancer, &subject, &mut res)?;
                    }
                }
            }
            if vi == 0 && ti == 0 {
                overhead = overhead_runs(&prep, &path, args)?;
            }
        }
    }
    let fit = fit_points(&res.points);
    let load = (load_before, machine::load_average());
    let report = report(args, &res, fit.as_ref(), &overhead, &load, t_run.elapsed().as_secs_f64());
    println!("{report}");
    if let Some(p) = &args.output {
        write_text(p, &report)?;
        plots(p, args, &res, &overhead)?;
    }
    Ok(())
}

/// Per cost cell of a few views: the measured time of its pixels against both costs.
fn check_cells(prep: &Prepared, path: &[Camera], args: &Config, subject: &Subject, res: &mut Results) -> Result<()> {
    let (w, h) = args.size;
    let view = View::new(w, h);
    let dims = GridDims::new(w, h, DEFAULT_COST_FACTOR)?;
    let all = Rect::full(dims.gw(), dims.gh());
    let (src, vis, cls) = (&prep.source, &prep.visibility, &prep.classifier);
    let n = args.cell_views.min(path.len());
    for i in 0..n {
        let at = i * path.len() / n.max(1);
        let frame = prep.camera_in_grid(&path[at]).frame(w, h);
        let cost = CostView { source: src, vis, cls, params: &view.params, frame: &frame, factor: DEFAULT_COST_FACTOR };
        let times = cost.times(all);
        let t = Instant::now();
        let predicted = cost.predicted(all);
        let estimate_ms = ms(t.elapsed());
        let ray_length = cell_costs(src, vis, &frame, DEFAULT_COST_FACTOR, all);
        let f64s = |v: &[f32]| v.iter().map(|&c| c as f64).collect::<Vec<_>>();
        let c = CellCheck {
            subject: subject.clone(),
            view: at,
            cells: all.area(),
            r_cost: pearson(&f64s(&predicted), &times),
            r_ray_length: pearson(&f64s(&ray_length), &times),
            estimate_ms,
        };
        eprintln!(
            "{} {} view {at}: per cell r = {:.3} (cost), {:.3} (ray length); estimate {:.1} ms, cells rendered in {:.0} ms on one thread",
            subject.volume,
            subject.tf,
            c.r_cost,
            c.r_ray_length,
            c.estimate_ms,
            times.iter().sum::<f64>() * 1e3
        );
        res.cells.push(c);
    }
    Ok(())
}

/// The first frames of the path, each rendered twice with the cost balancer: the same
/// partition both times (checked), so the units' second times over their first show the
/// machine's noise alone.
fn noise_floor(
    prep: &Prepared,
    path: &[Camera],
    args: &Config,
    units: usize,
    subject: &Subject,
    res: &mut Results,
) -> Result<()> {
    let cams: Vec<Camera> = path.iter().take(args.noise_frames.max(1)).flat_map(|c| [c.clone(), c.clone()]).collect();
    let reports = run_units(prep, args.size, &cams, units, Balancer::Cost)?;
    let mut floors = Vec::new();
    for pair in reports.chunks_exact(2) {
        let (a, b) = (&pair[0], &pair[1]);
        if a.units.iter().zip(&b.units).any(|(x, y)| x.region != y.region) {
            bail!("frame {}: the same camera gave two partitions: the cost estimate is not deterministic", a.frame);
        }
        // With every unit's true time the same, T, measured times are T + noise, and slowest /
        // mean ≈ 1 + (largest noise) / T. A difference of two measurements of the same work
        // varies √2 times as much as one measurement's noise.
        let diffs = a.units.iter().zip(&b.units).map(|(x, y)| (y.render_ms - x.render_ms).abs());
        let largest = diffs.fold(0.0, f64::max);
        let mean = a.units.iter().zip(&b.units).map(|(x, y)| 0.5 * (x.render_ms + y.render_ms)).sum::<f64>()
            / a.units.len() as f64;
        floors.push(1.0 + largest / (std::f64::consts::SQRT_2 * mean));
    }
    let floor = median(floors);
    eprintln!("{} {} {units} units: noise floor {floor:.3} (slowest/mean)", subject.volume, subject.tf);
    res.noise.push(Noise { subject: subject.clone(), units, floor });
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn quality_run(
    prep: &Prepared,
    cams: &[Camera],
    args: &Config,
    units: usize,
    skip: usize,
    balancer: Balancer,
    subject: &Subject,
    res: &mut Results,
) -> Result<()> {
    let reports = run_units(prep, args.size, cams, units, balancer)?;
    // The first frame has no previous times for the performance balancer: skip it.
    let frames = &reports[1.min(reports.len())..];
    let spreads: Vec<f64> = frames.iter().map(|r| r.render_spread().0 - r.render_spread().1).collect();
    let means: Vec<f64> =
        frames.iter().map(|r| r.units.iter().map(|u| u.render_ms).sum::<f64>() / r.units.len() as f64).collect();
    let spread = mean_std(&spreads);
    let imbalance = median(frames.iter().map(FrameReport::render_imbalance).collect());
    let fraction = spread.0 / mean_std(&means).0;
    eprintln!(
        "{} {} {units} units skip {skip} {balancer:<11} slowest/mean {imbalance:.3}, slowest-fastest {:.2} ± {:.2} ms over {} frames",
        subject.volume,
        subject.tf,
        spread.0,
        spread.1,
        frames.len()
    );
    let si = res.subjects.iter().position(|s| s == subject).context("subject listed")?;
    let run = res.quality.len();
    for (frame, r) in frames.iter().enumerate() {
        res.points.extend(r.units.iter().map(|u| Point { subject: si, run, frame, x: features(u), ms: u.render_ms }));
    }
    if balancer == Balancer::Cost && skip == 0 {
        let net = NetworkModel::gigabit();
        let pick = |f: &dyn Fn(&FrameReport) -> f64| median(frames.iter().map(f).collect());
        res.shares.push(Share {
            subject: subject.clone(),
            units,
            compute_ms: pick(&|r| r.units.iter().map(|u| u.balance_ms).fold(0.0, f64::max)),
            modelled_ms: pick(&|r| r.modelled_balance_ms(&net)),
            frame_ms: pick(&|r| r.modelled_ms(&net)),
        });
    }
    res.quality.push(Quality {
        subject: subject.clone(),
        units,
        skip,
        balancer,
        imbalance,
        spread,
        fraction,
        frames: frames.len(),
    });
    Ok(())
}

/// Unit render time as a linear function of the work the cost predicts, no term negative: a
/// term whose coefficient comes out below zero (collinear with the others, as brick and
/// macrocell segments can be) is dropped and the rest refitted; dropped terms read 0.
fn fit_points(points: &[Point]) -> Option<Fit> {
    let y: Vec<f64> = points.iter().map(|p| p.ms).collect();
    let mut kept: Vec<usize> = (0..FEATURES.len()).collect();
    loop {
        let x: Vec<Vec<f64>> = points.iter().map(|p| kept.iter().map(|&j| p.x[j]).collect()).collect();
        let f = least_squares(&x, &y, None)?;
        let worst = (0..kept.len()).filter(|&i| f.coef[i] < 0.0).min_by(|&a, &b| f.coef[a].total_cmp(&f.coef[b]));
        match worst {
            Some(i) if kept.len() > 1 => {
                kept.remove(i);
            }
            _ => {
                let (mut coef, mut se) = (vec![0.0; FEATURES.len()], vec![0.0; FEATURES.len()]);
                for (i, &j) in kept.iter().enumerate() {
                    coef[j] = f.coef[i];
                    se[j] = f.se[i];
                }
                return Some(Fit { coef, se, ..f });
            }
        }
    }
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

fn report(
    args: &Config,
    res: &Results,
    fit: Option<&Fit>,
    o: &[Overhead],
    load: &(String, String),
    took_s: f64,
) -> String {
    let list = |v: &[usize]| v.iter().map(|k| k.to_string()).collect::<Vec<_>>().join(",");
    let (w, h) = args.size;
    let mut s = String::new();
    let _ = writeln!(s, "# `sortfirst bench balance`\n");
    let _ = writeln!(
        s,
        "Machine: {}; load average {} at the start, {} at the end; the whole run took {took_s:.0} s.  ",
        machine::describe(),
        load.0,
        load.1
    );
    let _ = writeln!(
        s,
        "Command: `sortfirst --threads {} bench balance --units {} --size {w}x{h} --frames {} --skips {} --tfs {} --noise-frames {} --cell-views {}` — sequential virtual cluster (each unit timed alone with the whole machine), exploration path, brick size {}, cost grid factor {DEFAULT_COST_FACTOR}, ERT at 0.99, no shading.\n",
        rayon::current_num_threads(),
        list(&args.units),
        args.frames,
        list(&args.skips),
        args.tfs.iter().map(|t| t.name()).collect::<Vec<_>>().join(","),
        args.noise_frames,
        args.cell_views,
        sortfirst::DEFAULT_BRICK_SIZE
    );
    let _ = writeln!(
        s,
        "Balancers: `cost` (the default: one ray per 2×2 cost cells marched at a quarter of the samples through the bricks the unit holds, its work weighed by `CostWeights::FITTED`), `ray-length` (the paper's: the ray's length inside non-empty bricks), `performance` (the previous frame's unit times, Equalizer's heuristic). Each unit renders on the {} rayon thread(s) the run was given (`--threads`): on this 2-core VM, with two threads a unit now and then takes twice its time, as if one of them sat idle, and the noise floor rises to 1.15–1.63 (docs/load-balance.md).\n",
        rayon::current_num_threads()
    );
    imbalance_section(&mut s, args, res, fit);
    spread_section(&mut s, res);
    cells_section(&mut s, res);
    fit_section(&mut s, res, fit);
    overhead_section(&mut s, res, o);
    s
}

fn noise_of<'a>(res: &'a Results, subject: &Subject, units: usize) -> Option<&'a Noise> {
    res.noise.iter().find(|n| &n.subject == subject && n.units == units)
}

/// The fitted time of a unit frame's counted work.
fn fitted(p: &Point, f: &Fit) -> f64 {
    p.x.iter().zip(&f.coef).map(|(x, c)| x * c).sum()
}

/// Median over the frames of quality run `run` of slowest / mean fitted unit time.
fn work_imbalance(res: &Results, run: usize, f: &Fit) -> f64 {
    let points: Vec<&Point> = res.points.iter().filter(|p| p.run == run).collect();
    let frames = points.iter().map(|p| p.frame).max().map_or(0, |m| m + 1);
    median(
        (0..frames)
            .map(|frame| {
                let w: Vec<f64> = points.iter().filter(|p| p.frame == frame).map(|p| fitted(p, f)).collect();
                let mean = w.iter().sum::<f64>() / w.len().max(1) as f64;
                w.iter().copied().fold(0.0, f64::max) / mean
            })
            .collect(),
    )
}

fn imbalance_section(s: &mut String, args: &Config, res: &Results, fit: Option<&Fit>) {
    let _ = writeln!(s, "## Slowest unit over the mean unit (render time, median over frames)\n");
    let _ = writeln!(
        s,
        "Targets for `cost`: at most 1.15 at 16 units, 1.25 at 32. The noise floor: the first {} frames of the path rendered twice each (the same partition both times, checked); per frame 1 + the largest difference between a unit's two times, over √2 times the mean unit time (what slowest/mean would be if every unit had the same work and varied as much as measured here); median over the frames. A figure at or below the floor is marked *(noise)*. `work`: slowest/mean of the fitted time of each unit's counted work (the fit below), i.e. the balance of the work itself, free of timing noise.\n",
        args.noise_frames
    );
    let _ = writeln!(
        s,
        "| volume | TF | units | frames skipped | noise floor | cost | ray-length | performance | work: cost | work: ray-length | work: performance |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for subject in &res.subjects {
        for &units in &args.units {
            let floor = noise_of(res, subject, units).map_or(f64::NAN, |n| n.floor);
            for &skip in &args.skips {
                let cell = |b: Balancer| {
                    res.quality
                        .iter()
                        .find(|q| &q.subject == subject && q.units == units && q.skip == skip && q.balancer == b)
                        .map_or("–".to_string(), |q| {
                            let mark = if q.imbalance <= floor { " *(noise)*" } else { "" };
                            let bold = b == Balancer::Cost && target(units).is_some_and(|t| q.imbalance <= t);
                            if bold {
                                format!("**{:.3}**{mark}", q.imbalance)
                            } else {
                                format!("{:.3}{mark}", q.imbalance)
                            }
                        })
                };
                let work = |b: Balancer| {
                    let run = res
                        .quality
                        .iter()
                        .position(|q| &q.subject == subject && q.units == units && q.skip == skip && q.balancer == b);
                    match (run, fit) {
                        (Some(run), Some(f)) => format!("{:.3}", work_imbalance(res, run, f)),
                        _ => "–".to_string(),
                    }
                };
                let _ = writeln!(
                    s,
                    "| {} | {} | {units} | {skip} | {floor:.3} | {} | {} | {} | {} | {} | {} |",
                    subject.volume,
                    subject.tf,
                    cell(Balancer::Cost),
                    cell(Balancer::RayLength),
                    cell(Balancer::Performance),
                    work(Balancer::Cost),
                    work(Balancer::RayLength),
                    work(Balancer::Performance)
                );
            }
        }
    }
    let _ = writeln!(s, "\nBold: the target met.\n");
    for &units in &args.units {
        let Some(t) = target(units) else { continue };
        let of = |b: Balancer| -> Vec<f64> {
            res.quality.iter().filter(|q| q.units == units && q.balancer == b).map(|q| q.imbalance).collect()
        };
        let cost = of(Balancer::Cost);
        let met = cost.iter().filter(|&&v| v <= t).count();
        let worst = cost.iter().copied().fold(0.0, f64::max);
        let _ = writeln!(
            s,
            "- {units} units: `cost` meets ≤ {t:.2} in {met} of {} configurations (worst {worst:.3}, median {:.3}); `ray-length` median {:.3}, `performance` median {:.3}.",
            cost.len(),
            median(cost.clone()),
            median(of(Balancer::RayLength)),
            median(of(Balancer::Performance))
        );
    }
    let _ = writeln!(s);
}

fn spread_section(s: &mut String, res: &Results) {
    let _ = writeln!(s, "## Slowest minus fastest unit render time (Table 2)\n");
    let _ = writeln!(
        s,
        "| volume | TF | units | frames skipped | balancer | ms (mean ± sd) | of the mean unit time | frames |\n|---|---|---:|---:|---|---:|---:|---:|"
    );
    for q in &res.quality {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {:.2} ± {:.2} | {:.0}% | {} |",
            q.subject.volume,
            q.subject.tf,
            q.units,
            q.skip,
            q.balancer,
            q.spread.0,
            q.spread.1,
            q.fraction * 100.0,
            q.frames
        );
    }
    let _ = writeln!(s, "\nThe paper (visible male, 16 units, 2 MP): performance-based 5.67 ± 2.54, 12.39 ± 4.42, 18.08 ± 6.65 ms; cost-based 7.55 ± 2.23, 6.87 ± 1.06, 6.93 ± 1.18 ms for 0, 2, 4 frames skipped.\n");
}

fn cells_section(s: &mut String, res: &Results) {
    let _ = writeln!(s, "## Per cost cell: each cost against the measured time of the cell's pixels\n");
    let _ = writeln!(
        s,
        "Every cost cell of the whole screen (4×4 pixels) rendered alone on one thread and timed; Pearson's r of that time with each cost. `estimate ms`: the predicted cost of the whole screen on the whole machine (a unit estimates only its own region).\n"
    );
    let _ = writeln!(
        s,
        "| volume | TF | view | cells | r, cost | r, ray-length | estimate ms |\n|---|---|---:|---:|---:|---:|---:|"
    );
    for c in &res.cells {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.3} | {:.3} | {:.1} |",
            c.subject.volume, c.subject.tf, c.view, c.cells, c.r_cost, c.r_ray_length, c.estimate_ms
        );
    }
    let _ = writeln!(s);
}

fn fit_section(s: &mut String, res: &Results, fit: Option<&Fit>) {
    let _ = writeln!(s, "## The cost's weights: unit render times fitted to their work\n");
    let Some(f) = fit else {
        let _ = writeln!(s, "Too few unit frames to fit.\n");
        return;
    };
    let _ = writeln!(
        s,
        "Least squares over every unit frame above (all balancers, volumes, TFs, unit counts and skips; n = {}, R² = {:.4}): `render ms ≈ Σ coefficient · count`, the counts the ray caster's own (`RenderStats`); a term whose coefficient would be negative is dropped (0 ± 0) and the rest refitted.\n",
        f.n, f.r2
    );
    let _ = writeln!(s, "| term | coefficient (ns each) | ± standard error | weight (samples) |\n|---|---:|---:|---:|");
    for (j, name) in FEATURES.iter().enumerate() {
        let weight = if j < 4 { format!("{:.2}", f.coef[j] / f.coef[0]) } else { "–".into() };
        let _ = writeln!(s, "| {name} | {:.2} | {:.2} | {weight} |", f.coef[j] * 1e6, f.se[j] * 1e6);
    }
    let w = CostWeights::FITTED;
    let _ = writeln!(
        s,
        "\n`CostWeights::FITTED` in this build: brick segment {:.2}, macrocell segment {:.2}, ray {:.2} samples (a per-unit constant does not move split lines).\n",
        w.brick_segment, w.macro_segment, w.ray
    );
    let _ = writeln!(s, "Residuals (fitted − measured) over the frame's mean unit time, per subject:\n");
    let _ = writeln!(s, "| volume | TF | unit frames | median \\|residual\\| | 90th percentile | largest |\n|---|---|---:|---:|---:|---:|");
    let mut frame_means: std::collections::HashMap<(usize, usize), (f64, usize)> = Default::default();
    for p in &res.points {
        let e = frame_means.entry((p.run, p.frame)).or_default();
        *e = (e.0 + p.ms, e.1 + 1);
    }
    for (si, subject) in res.subjects.iter().enumerate() {
        let mut rel: Vec<f64> = res
            .points
            .iter()
            .filter(|p| p.subject == si)
            .map(|p| {
                let (sum, n) = frame_means[&(p.run, p.frame)];
                ((fitted(p, f) - p.ms) / (sum / n as f64)).abs()
            })
            .collect();
        rel.sort_by(f64::total_cmp);
        let q = |p: f64| rel.get(((rel.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(f64::NAN);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1}% | {:.1}% | {:.1}% |",
            subject.volume,
            subject.tf,
            rel.len(),
            q(0.5) * 100.0,
            q(0.9) * 100.0,
            q(1.0) * 100.0
        );
    }
    let _ = writeln!(s);
}

fn overhead_section(s: &mut String, res: &Results, o: &[Overhead]) {
    let _ = writeln!(s, "## Balancing overhead\n");
    let _ = writeln!(
        s,
        "The cost-based stage in the quality runs (no frames skipped), median over frames: the slowest unit's estimate, SAT and partition; with the two all-gathers on gigabit; the whole frame modelled on gigabit.\n"
    );
    let _ = writeln!(
        s,
        "| volume | TF | units | compute ms | with gigabit, ms | frame ms | share of the frame |\n|---|---|---:|---:|---:|---:|---:|"
    );
    for r in &res.shares {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.2} | {:.2} | {:.1} | {:.1}% |",
            r.subject.volume,
            r.subject.tf,
            r.units,
            r.compute_ms,
            r.modelled_ms,
            r.frame_ms,
            100.0 * r.modelled_ms / r.frame_ms
        );
    }
    let _ = writeln!(s, "\nBy unit count and image size (MRI head, first TF, square images, 3 frames):\n");
    let _ = writeln!(s, "| units | megapixels | compute ms (slowest unit) | with gigabit all-gathers, ms | bytes moved (all units) | whole SAT bytes |\n|---:|---:|---:|---:|---:|---:|");
    for r in o {
        let _ = writeln!(
            s,
            "| {} | {} | {:.2} | {:.2} | {} | {} |",
            r.units, r.mpix, r.compute_ms, r.modelled_ms, r.staged_bytes, r.full_bytes
        );
    }
}

fn plots(md: &Path, args: &Config, res: &Results, o: &[Overhead]) -> Result<()> {
    let stem = md.file_stem().and_then(|s| s.to_str()).unwrap_or("bench-balance").to_string();
    for &units in &args.units {
        let mut series = Vec::new();
        for subject in &res.subjects {
            for b in BALANCERS {
                let points = res
                    .quality
                    .iter()
                    .filter(|q| &q.subject == subject && q.units == units && q.balancer == b)
                    .map(|q| (q.skip as f64, q.imbalance))
                    .collect();
                series.push(Series { name: format!("{}, {}, {b}", subject.volume, subject.tf), points });
            }
        }
        line_plot(
            &md.with_file_name(format!("{stem}-{units}.svg")),
            &format!("{units} units: slowest / mean unit render time"),
            "frames skipped",
            "slowest / mean",
            &series,
        )?;
    }
    let series: Vec<Series> = args
        .overhead_mpix
        .iter()
        .map(|&mp| Series {
            name: format!("{mp} MP"),
            points: o.iter().filter(|r| r.mpix == mp).map(|r| (r.units as f64, r.modelled_ms)).collect(),
        })
        .collect();
    line_plot(
        &md.with_file_name(format!("{stem}-overhead.svg")),
        "cost-based balancing per frame (gigabit model)",
        "units",
        "ms",
        &series,
    )
}
