//! `sortfirst bench scaling`: sort-first against sort-last for 1 to 32 units (paper §6.4,
//! Figs. 9, 10, 11 and the stage breakdown of Fig. 15).
//!
//! Every configuration runs on the sequential virtual cluster: the units take turns, each timed
//! alone with the whole machine, and communication is priced by a network model (gigabit, SDR
//! and DDR InfiniBand), so the frame time is what a cluster of such units would take:
//!
//! - **sort-first** (the paper's system): cost-based balancing, whole-brick occlusion culling
//!   with `--chunks` chunks; frame = balance + the slowest unit's load and render + the final
//!   gather of the sub-images ([`FrameReport::modelled_ms`]);
//! - **sort-last** (the baseline): a static k-d split of the bricks by work, partial images
//!   composited by direct send or binary swap, RLE on every transfer; frame = the slowest
//!   unit's render + compositing + the final gather ([`SortLastReport::modelled_ms`]).
//!
//! The view is a rotation around the volume (`--frames` views, evenly spaced over 360°), for a
//! low- and a high-opacity transfer function; reported per configuration are medians over the
//! views. The MRI head (upsampled) is in memory for both distributions; with `--big STORE` a
//! brick store is rendered too, sort-first from the store through per-unit caches within
//! `--unit-memory`, sort-last from the store read into memory brick by brick.

use crate::flags::{parse_memory, parse_size};
use crate::output::write_text;
use crate::plot::{line_plot, Series};
use crate::runs::{check_units, reports, sequential, sort_first, sort_first_flags, sort_first_reports};
use crate::subjects::{rotation, rotation_step, tf_names, transfer_functions, BenchTf, UpsampledHead};
use crate::{check_report, machine, median};
use anyhow::{bail, Context, Result};
use sortfirst::prepare::{self, world_bounds};
use sortfirst::{Distribution, PrepareOptions, Prepared, Report, SortLastOptions, View, DEFAULT_BRICK_SIZE};
use sortfirst_balance::DEFAULT_COST_FACTOR;
use sortfirst_cluster::FrameReport;
use sortfirst_comm::NetworkModel;
use sortfirst_scene::{Camera, TransferFunction};
use sortfirst_sortlast::{CompositeMethod, SortLastReport};
use sortfirst_volume::memory::human_bytes;
use sortfirst_volume::{BrickSource, BrickedVolume, VolumeHeader};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// What `sortfirst bench scaling` measures; the fields are its flags.
#[derive(clap::Args, Clone, Debug)]
pub struct Config {
    #[command(flatten)]
    pub head: UpsampledHead,
    /// Unit counts.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8,16,32")]
    pub units: Vec<usize>,
    /// Image size (3 megapixels by default, as in Figs. 9 and 10).
    #[arg(long, default_value = "2048x1536", value_parser = parse_size)]
    pub size: (usize, usize),
    /// Views of the rotation, evenly spaced around the volume.
    #[arg(long, default_value_t = 6)]
    pub frames: usize,
    /// Runs of the rotation per configuration (per view the median over the runs is taken).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Sort-first occlusion culling: chunks of slabs per frame, one test before each but the
    /// first (1: off). The default 2 costs least on this CPU ray caster (docs/bench-culling.md).
    #[arg(long, default_value_t = 2)]
    pub chunks: usize,
    /// Transfer functions: low, high or both.
    #[arg(long, value_delimiter = ',', default_value = "low,high")]
    pub tfs: Vec<BenchTf>,
    /// Also render this brick store (e.g. the 2048x1024x1878 Shepp–Logan at /tmp/vm.zarr):
    /// sort-first from the store within --unit-memory per unit, sort-last from memory.
    #[arg(long)]
    pub big: Option<PathBuf>,
    /// Unit counts of the --big runs (slow: keep them few; the paper's sort-first needs 16 or
    /// more units for its large data).
    #[arg(long, value_delimiter = ',', default_value = "16,32")]
    pub big_units: Vec<usize>,
    /// Views of the --big rotation.
    #[arg(long, default_value_t = 2)]
    pub big_frames: usize,
    /// Degrees between the views of the --big rotation (default: 360 / --big-frames, once
    /// around). Small steps are an interactive rotation, whose units reuse most of their
    /// cached bricks from view to view; large ones load most of their bricks anew.
    #[arg(long)]
    pub big_degrees: Option<f32>,
    /// Transfer functions of the --big runs.
    #[arg(long, value_delimiter = ',', default_value = "high")]
    pub big_tfs: Vec<BenchTf>,
    /// Each sort-first unit's brick budget for the --big store (e.g. 1GiB).
    #[arg(long, default_value = "1GiB", value_parser = parse_memory)]
    pub unit_memory: u64,
    /// Only the --big runs (leave the MRI head out).
    #[arg(long, requires = "big")]
    pub no_head: bool,
    /// Leave sort-last out of the --big runs (it needs the whole volume, bricked, in memory).
    #[arg(long)]
    pub big_no_sort_last: bool,
    /// Markdown report; SVG plots are written beside it.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// The distributions compared.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Method {
    SortFirst,
    /// Sort-first on the whole volume bricked in memory (the `--big` store read as sort-last
    /// reads it, the units borrowing its bricks): what sort-first from the store is measured
    /// against.
    InMemory,
    SortLast(CompositeMethod),
}

impl Method {
    const ALL: [Method; 4] = [
        Method::SortFirst,
        Method::InMemory,
        Method::SortLast(CompositeMethod::DirectSend),
        Method::SortLast(CompositeMethod::BinarySwap),
    ];

    fn name(self) -> String {
        match self {
            Method::SortFirst => "sort-first".into(),
            Method::InMemory => "sort-first, in memory".into(),
            Method::SortLast(m) => format!("sort-last {m}"),
        }
    }
}

/// One frame's stages on one network (ms): what the modelled frame time is made of.
#[derive(Clone, Copy, Default)]
struct Stages {
    /// Sort-first: balancing compute (slowest unit) and its two all-gathers.
    balance: f64,
    /// Sort-first: the critical unit's (largest load + render) wait for bricks, and its render.
    load: f64,
    render: f64,
    /// Sort-last: compositing compute and traffic (slowest unit).
    composite: f64,
    /// The final gather at rank 0.
    gather: f64,
    /// The modelled frame time (the sum of the above).
    total: f64,
}

/// What one frame measured, independent of the network, and its stages on each network.
struct FrameRec {
    /// The mean unit render time (ms), to tell load imbalance from total work.
    render_mean: f64,
    /// Bytes sent by all units (balance + compositing + gather).
    bytes: u64,
    /// Sort-first: bricks loaded by all units (cache misses + precached).
    loaded: usize,
    per_net: Vec<Stages>,
}

fn sort_first_record(r: &FrameReport, nets: &[NetworkModel]) -> FrameRec {
    // The unit that sets stage 2's time: its load and render add up to it exactly.
    let critical = r.units.iter().max_by(|a, b| (a.load_ms + a.render_ms).total_cmp(&(b.load_ms + b.render_ms)));
    let (load, render) = critical.map_or((0.0, 0.0), |u| (u.load_ms, u.render_ms));
    let gather_sizes: Vec<u64> = r.units.iter().map(|u| u.gather_bytes as u64).collect();
    let per_net = nets
        .iter()
        .map(|net| Stages {
            balance: r.modelled_balance_ms(net),
            load,
            render,
            composite: 0.0,
            // `max` turns the empty sum of one unit (-0.0) into 0.
            gather: (net.gather_time(&gather_sizes, 0) * 1e3).max(0.0),
            total: r.modelled_ms(net),
        })
        .collect();
    let n = r.units.len().max(1) as f64;
    FrameRec {
        render_mean: r.units.iter().map(|u| u.render_ms).sum::<f64>() / n,
        bytes: r.units.iter().map(|u| (u.balance_stage1_bytes + u.balance_stage2_bytes + u.gather_bytes) as u64).sum(),
        loaded: r.units.iter().map(|u| u.bricks_loaded).sum(),
        per_net,
    }
}

fn sort_last_record(r: &SortLastReport, nets: &[NetworkModel]) -> FrameRec {
    let render = r.units.iter().map(|u| u.render_ms).fold(0.0, f64::max);
    let per_net = nets
        .iter()
        .map(|net| Stages {
            balance: 0.0,
            load: 0.0,
            render,
            composite: r.modelled_composite_ms(net),
            gather: r.modelled_gather_ms(net).max(0.0),
            total: r.modelled_ms(net),
        })
        .collect();
    let n = r.units.len().max(1) as f64;
    FrameRec {
        render_mean: r.units.iter().map(|u| u.render_ms).sum::<f64>() / n,
        bytes: r.units.iter().map(|u| u.composite_bytes_sent + u.gather_bytes as u64).sum(),
        loaded: 0,
        per_net,
    }
}

/// Per view, the median over the repeats (`reps[repeat][view]`) of every measure.
fn median_over_repeats(reps: &[Vec<FrameRec>], nets: usize) -> Vec<FrameRec> {
    let views = reps.iter().map(Vec::len).min().unwrap_or(0);
    (0..views)
        .map(|v| {
            let of = |f: &dyn Fn(&FrameRec) -> f64| median(reps.iter().map(|r| f(&r[v])).collect());
            let stage = |i: usize, f: fn(&Stages) -> f64| of(&|r| f(&r.per_net[i]));
            FrameRec {
                render_mean: of(&|r| r.render_mean),
                bytes: of(&|r| r.bytes as f64) as u64,
                loaded: of(&|r| r.loaded as f64) as usize,
                per_net: (0..nets)
                    .map(|i| Stages {
                        balance: stage(i, |s| s.balance),
                        load: stage(i, |s| s.load),
                        render: stage(i, |s| s.render),
                        composite: stage(i, |s| s.composite),
                        gather: stage(i, |s| s.gather),
                        total: stage(i, |s| s.total),
                    })
                    .collect(),
            }
        })
        .collect()
}

/// One configuration's medians over the views.
struct Row {
    volume: String,
    tf: &'static str,
    method: Method,
    units: usize,
    frames: usize,
    render_mean: f64,
    mbytes: f64,
    loaded: f64,
    /// Per network (in the order of `nets`), the median of each stage and of the frame time.
    per_net: Vec<Stages>,
    /// Wall time of the runs (all repeats, views and units' turns).
    run_s: f64,
    /// The machine's 1-minute load average after the runs (this benchmark alone keeps it near
    /// the number of rayon threads; more means others were running).
    load: String,
}

fn summarise(
    volume: &str,
    tf: &'static str,
    method: Method,
    units: usize,
    recs: &[FrameRec],
    nets: usize,
    run: Duration,
) -> Row {
    let med = |f: &dyn Fn(&FrameRec) -> f64| median(recs.iter().map(f).collect());
    let per_net = (0..nets)
        .map(|i| {
            let m = |f: &dyn Fn(&Stages) -> f64| med(&|r| f(&r.per_net[i]));
            Stages {
                balance: m(&|s| s.balance),
                load: m(&|s| s.load),
                render: m(&|s| s.render),
                composite: m(&|s| s.composite),
                gather: m(&|s| s.gather),
                total: m(&|s| s.total),
            }
        })
        .collect();
    Row {
        volume: volume.to_string(),
        tf,
        method,
        units,
        frames: recs.len(),
        render_mean: med(&|r| r.render_mean),
        mbytes: med(&|r| r.bytes as f64) / 1e6,
        loaded: med(&|r| r.loaded as f64),
        per_net,
        run_s: run.as_secs_f64(),
        load: machine::load_average(),
    }
}

/// What sort-last renders for one transfer function.
enum SortLastPrep {
    /// The sort-first preparation (a volume in memory).
    Same,
    /// Its own: every brick of the store read into memory.
    Own(Box<Prepared>),
    /// Left out (`--big-no-sort-last`).
    Skipped,
}

/// A volume to run, prepared for each transfer function.
struct Subject {
    name: String,
    /// Per transfer function: sort-first's preparation (a volume in memory or a store) and
    /// sort-last's.
    preps: Vec<(&'static str, Prepared, SortLastPrep)>,
    units: Vec<usize>,
    cameras: Vec<Camera>,
    /// Degrees between the views.
    step_degrees: f32,
    /// Sort-first units' budget (a store needs one).
    unit_memory: Option<u64>,
    /// Why a distribution was left out, for the report.
    note: Option<String>,
}

/// `volume` bricked once and classified for each of `tfs` (what [`prepare::prepare`] does,
/// without bricking a large volume again per transfer function).
/// The bricks of one volume (its header, bricked in `brick_time`), classified for each TF.
fn prepare_each(
    bricked: Arc<BrickedVolume>,
    header: &VolumeHeader,
    brick_time: Duration,
    tfs: &[(&'static str, TransferFunction)],
) -> Result<Vec<Prepared>> {
    let opts = PrepareOptions::default();
    tfs.iter()
        .map(|(_, tf)| Ok(prepare::prepare_bricked(bricked.clone(), header.clone(), tf, &opts, brick_time)?))
        .collect()
}

fn check_args(args: &Config) -> Result<()> {
    check_report(args.output.as_deref())?;
    check_units(&args.units, "--units")?;
    if args.frames == 0 || args.big_frames == 0 || args.repeats == 0 {
        bail!("--frames, --big-frames and --repeats must be at least 1");
    }
    if args.chunks == 0 {
        bail!("--chunks must be at least 1 (1: occlusion culling off)");
    }
    if args.big_degrees.is_some_and(|d| !d.is_finite()) {
        bail!("--big-degrees: give a finite angle");
    }
    args.head.check()?;
    if args.big.is_some() {
        check_units(&args.big_units, "--big-units")?;
    }
    Ok(())
}

pub fn run(args: &Config) -> Result<()> {
    check_args(args)?;
    let size = args.size;
    let tfs = transfer_functions(&args.tfs, "--tfs")?;
    let nets = NetworkModel::presets();
    let load_before = machine::load_average();
    let t_all = Instant::now();

    let mut subjects = Vec::new();
    if !args.no_head {
        let head = args.head.volume()?;
        let d = head.dims();
        let t = Instant::now();
        let bricked = BrickedVolume::from_volume(&head, DEFAULT_BRICK_SIZE).context("bricking the head")?;
        let preps = prepare_each(Arc::new(bricked), &head.header(), t.elapsed(), &tfs)?;
        subjects.push(Subject {
            name: format!("MRI head {}x{}x{}", d[0], d[1], d[2]),
            preps: tfs.iter().zip(preps).map(|((n, _), p)| (*n, p, SortLastPrep::Same)).collect(),
            units: args.units.clone(),
            cameras: rotation(head.world_bounds(), args.frames, None),
            step_degrees: rotation_step(args.frames, None),
            unit_memory: None,
            note: None,
        });
    }
    if let Some(path) = &args.big {
        subjects.push(big_subject(path, args)?);
    }

    let view = View::new(size.0, size.1);
    let mut rows = Vec::new();
    for s in &subjects {
        for (tf, sf_prep, sl_prep) in &s.preps {
            for &n in &s.units {
                // Repeats take turns over the methods, so that a busy spell of the (shared)
                // machine slows them alike rather than one method's runs.
                let mut runs: Vec<(Method, Vec<Vec<FrameRec>>, Duration)> = Vec::new();
                for _ in 0..args.repeats {
                    for method in Method::ALL {
                        let t = Instant::now();
                        let recs: Vec<FrameRec> = match method {
                            Method::SortFirst => {
                                let sf = sort_first(args.chunks, s.unit_memory);
                                sort_first_reports(sf_prep, &view, &s.cameras, sf, sequential(n))?
                                    .iter()
                                    .map(|r| sort_first_record(r, &nets))
                                    .collect()
                            }
                            Method::InMemory => {
                                // Only where the store's bricks were read into memory.
                                let SortLastPrep::Own(prep) = sl_prep else { continue };
                                sort_first_reports(
                                    prep,
                                    &view,
                                    &s.cameras,
                                    sort_first(args.chunks, None),
                                    sequential(n),
                                )?
                                .iter()
                                .map(|r| sort_first_record(r, &nets))
                                .collect()
                            }
                            Method::SortLast(m) => {
                                let prep = match sl_prep {
                                    SortLastPrep::Same => sf_prep,
                                    SortLastPrep::Own(p) => p,
                                    SortLastPrep::Skipped => continue,
                                };
                                sort_last_reports(prep, &view, &s.cameras, m, n)?
                                    .iter()
                                    .map(|r| sort_last_record(r, &nets))
                                    .collect()
                            }
                        };
                        match runs.iter_mut().find(|(m, _, _)| *m == method) {
                            Some((_, v, d)) => {
                                v.push(recs);
                                *d += t.elapsed();
                            }
                            None => runs.push((method, vec![recs], t.elapsed())),
                        }
                    }
                }
                for (method, reps, took) in runs {
                    let per_view = median_over_repeats(&reps, nets.len());
                    let row = summarise(&s.name, tf, method, n, &per_view, nets.len(), took);
                    eprintln!(
                        "{:<26} {:<4} {:<24} {n:>2} units: render {:>7.1} ms (mean {:>7.1}), frame {:>7.1} / {:>7.1} / {:>7.1} ms (gigabit / SDR / DDR); {:.0} s, load {}",
                        row.volume,
                        row.tf,
                        row.method.name(),
                        row.per_net[0].render,
                        row.render_mean,
                        row.per_net[0].total,
                        row.per_net[1].total,
                        row.per_net[2].total,
                        row.run_s,
                        row.load
                    );
                    rows.push(row);
                }
            }
        }
    }
    let load = (load_before, machine::load_average());
    let report = report(args, size, &subjects, &rows, &nets, &load, t_all.elapsed());
    println!("{report}");
    if let Some(p) = &args.output {
        write_text(p, &report)?;
        plots(p, &rows, &nets)?;
    }
    Ok(())
}

/// The `--big` store: sort-first from the store, sort-last from every brick of the store read into memory (unless
/// `--big-no-sort-last`).
fn big_subject(path: &Path, args: &Config) -> Result<Subject> {
    let tfs = transfer_functions(&args.big_tfs, "--big-tfs")?;
    let mut sf = Vec::new();
    for (_, tf) in &tfs {
        sf.push(prepare::prepare_store(path, tf, &PrepareOptions::default())?);
    }
    let h = sf[0].header.clone();
    let name = format!("store {}x{}x{}", h.dims[0], h.dims[1], h.dims[2]);
    let mut sl: Vec<SortLastPrep> = tfs.iter().map(|_| SortLastPrep::Skipped).collect();
    let mut note = None;
    if !args.big_no_sort_last {
        eprintln!("reading {} into memory for sort-last ...", path.display());
        // Sort-last runs only if the volume fits in memory (read, then bricked): otherwise the
        // store's sort-first runs go on alone, and the report says why.
        let t = Instant::now();
        let in_memory = prepare::read_store_bricked(path)
            .map_err(anyhow::Error::from)
            .and_then(|(bricked, header)| prepare_each(Arc::new(bricked), &header, t.elapsed(), &tfs));
        match in_memory {
            Ok(preps) => sl = preps.into_iter().map(|p| SortLastPrep::Own(Box::new(p))).collect(),
            Err(e) => {
                eprintln!("sort-last left out of the --big runs: {e:#}");
                note = Some(format!("sort-last left out: {e:#}"));
            }
        }
    }
    Ok(Subject {
        name,
        preps: tfs.iter().zip(sf).zip(sl).map(|(((n, _), f), l)| (*n, f, l)).collect(),
        units: args.big_units.clone(),
        cameras: rotation(world_bounds(&h, sortfirst::volume::Space::World)?, args.big_frames, args.big_degrees),
        step_degrees: rotation_step(args.big_frames, args.big_degrees),
        unit_memory: Some(args.unit_memory),
        note,
    })
}

/// Sort-last frames of `cameras` on `n` sequential units, RLE on; rank 0's reports.
fn sort_last_reports(
    prep: &Prepared,
    view: &View,
    cameras: &[Camera],
    method: CompositeMethod,
    n: usize,
) -> Result<Vec<SortLastReport>> {
    let pick = |r| match r {
        Report::SortLast(r) => Some(r),
        _ => None,
    };
    reports(
        prep,
        view,
        cameras,
        &Distribution::SortLast(SortLastOptions { method, rle: true }.into()),
        sequential(n),
        pick,
    )
}

fn report(
    args: &Config,
    (w, h): (usize, usize),
    subjects: &[Subject],
    rows: &[Row],
    nets: &[NetworkModel],
    load: &(String, String),
    took: Duration,
) -> String {
    let join = |v: &[usize]| v.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(",");
    let mut s = String::new();
    let _ = writeln!(s, "# `sortfirst bench scaling`\n");
    let _ = writeln!(
        s,
        "Machine: {}; load average {} at the start, {} at the end; the whole run took {:.0} s.  ",
        machine::describe(),
        load.0,
        load.1,
        took.as_secs_f64()
    );
    let mut cmd = format!("sortfirst bench scaling --size {w}x{h} --repeats {} --chunks {}", args.repeats, args.chunks);
    if !args.no_head {
        let _ = write!(
            cmd,
            " --units {} --frames {} --tfs {} --head-dims {}",
            join(&args.units),
            args.frames,
            tf_names(&args.tfs),
            args.head.dims
        );
    }
    if let Some(b) = &args.big {
        let _ = write!(
            cmd,
            " --big {} --big-units {} --big-frames {} --big-tfs {} --unit-memory {}",
            b.display(),
            join(&args.big_units),
            args.big_frames,
            tf_names(&args.big_tfs),
            human_bytes(args.unit_memory).replace(' ', "")
        );
        if let Some(d) = args.big_degrees {
            let _ = write!(cmd, " --big-degrees {d}");
        }
        if args.big_no_sort_last {
            cmd += " --big-no-sort-last";
        }
        if args.no_head {
            cmd += " --no-head";
        }
    }
    let _ = writeln!(s, "Command: `{cmd}`\n");
    let _ = writeln!(
        s,
        "Sequential virtual cluster (units take turns, each timed alone with the whole machine); brick size {DEFAULT_BRICK_SIZE}, sample distance half the smallest spacing, ERT at {}, empty bricks and macrocells skipped for both distributions. \
         Sort-first: `{}` (cost grid factor {DEFAULT_COST_FACTOR}). Sort-last: `--distribution sort-last --composite direct-send|binary-swap --rle`. \
         The view rotates around the volume in evenly spaced steps from the default view (front right, the bounding sphere filling the image); each configuration ran {} times, the methods taking turns; every figure is, per view, the median over the runs, then the median over the views (the first, cold view included).\n",
        sortfirst_render::DEFAULT_ERT_THRESHOLD,
        sort_first_flags(&sort_first(args.chunks, None)),
        args.repeats
    );
    for sub in subjects {
        let _ = writeln!(
            s,
            "- {}: {} views {:.0}° apart; {}; sort-first units {}{}.",
            sub.name,
            sub.cameras.len(),
            sub.step_degrees,
            sub.preps
                .iter()
                .map(|(t, p, _)| format!(
                    "{t}: {} of {} bricks non-empty",
                    p.visibility.n_nonempty(),
                    p.source.grid().n_bricks()
                ))
                .collect::<Vec<_>>()
                .join("; "),
            match sub.unit_memory {
                Some(b) => format!("read the store through a proximity cache of {} each", human_bytes(b)),
                None => "share the volume in memory (no loading)".into(),
            },
            sub.note.as_ref().map_or(String::new(), |n| format!("; {n}"))
        );
    }
    let _ = writeln!(
        s,
        "\nNetworks (assumed, `sortfirst_comm::NetworkModel`): {}.\n",
        nets.iter()
            .map(|n| format!("{} {:.0} MB/s, {:.1} µs", n.name, n.bandwidth_bytes_per_s / 1e6, n.latency_s * 1e6))
            .collect::<Vec<_>>()
            .join("; ")
    );
    let _ = writeln!(s, "## Frame time (ms, modelled)\n");
    let _ = writeln!(
        s,
        "| volume | TF | method | units | {} |",
        nets.iter().map(|n| n.name.as_str()).collect::<Vec<_>>().join(" | ")
    );
    let _ = writeln!(s, "|---|---|---|---:|{}", "---:|".repeat(nets.len()));
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} |",
            r.volume,
            r.tf,
            r.method.name(),
            r.units,
            r.per_net.iter().map(|p| format!("{:.1}", p.total)).collect::<Vec<_>>().join(" | ")
        );
    }
    let _ = writeln!(
        s,
        "\n## Stages (ms, gigabit; Fig. 15)\n\nSort-first: balance (slowest unit + two all-gathers), load and render of the unit with the largest load + render (its wait for bricks, its ray casting), final gather of the RGBA8 sub-images (empty pixels run-length encoded). Sort-last: render of the slowest unit, compositing (slowest unit's compute + its rounds' traffic), final gather of the composited pieces. \"render mean\" is the mean over units (the gap to the slowest is load imbalance); \"MB sent\" is all units' traffic per frame; \"bricks loaded\" counts, for sort-first, the bricks new to a unit's sub-frustum (from memory, without a cache, nothing is copied; from a store: cache misses and precached bricks); \"load avg\" is the machine's 1-minute load average after the configuration's runs (about 2 when this benchmark ran alone on the 2 cores: more means other work slowed it).\n"
    );
    let _ = writeln!(s, "| volume | TF | method | units | balance | load | render | render mean | composite | gather | MB sent | bricks loaded | frames | load avg |");
    let _ = writeln!(s, "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for r in rows {
        let g = &r.per_net[0];
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.0} | {} | {} |",
            r.volume,
            r.tf,
            r.method.name(),
            r.units,
            g.balance,
            g.load,
            g.render,
            r.render_mean,
            g.composite,
            g.gather,
            r.mbytes,
            r.loaded,
            r.frames,
            r.load
        );
    }
    let _ =
        writeln!(s, "\nOn SDR and DDR InfiniBand only the communication changes: balance, composite, gather (ms):\n");
    let _ = writeln!(
        s,
        "| volume | TF | method | units | {} |",
        nets[1..]
            .iter()
            .map(|n| format!("{0} balance | {0} composite | {0} gather", n.name))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(s, "|---|---|---|---:|{}", "---:|".repeat(3 * (nets.len() - 1)));
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} |",
            r.volume,
            r.tf,
            r.method.name(),
            r.units,
            r.per_net[1..]
                .iter()
                .map(|p| format!("{:.1} | {:.1} | {:.1}", p.balance, p.composite, p.gather))
                .collect::<Vec<_>>()
                .join(" | ")
        );
    }
    s
}

/// The rows of one volume, transfer function and method, in order of units.
fn select<'a>(rows: &'a [Row], volume: &'a str, tf: &'a str, method: Method) -> impl Iterator<Item = &'a Row> + 'a {
    rows.iter().filter(move |r| r.volume == volume && r.tf == tf && r.method == method)
}

/// `NAME.svg` (gigabit frame time against units), `NAME-ddr.svg` (DDR), `NAME-stages.svg`
/// (the stages of the high-opacity head against units) and `NAME-network.svg` (Fig. 11: frame
/// time against bandwidth at the largest unit count).
fn plots(md: &Path, rows: &[Row], nets: &[NetworkModel]) -> Result<()> {
    let stem = md.file_stem().and_then(|s| s.to_str()).unwrap_or("bench-scaling").to_string();
    let beside = |suffix: &str| md.with_file_name(format!("{stem}{suffix}.svg"));
    let mut keys: Vec<(String, &'static str, Method)> = Vec::new();
    for r in rows {
        if !keys.iter().any(|(v, t, m)| *v == r.volume && *t == r.tf && *m == r.method) {
            keys.push((r.volume.clone(), r.tf, r.method));
        }
    }
    let mut volumes: Vec<&str> = rows.iter().map(|r| r.volume.as_str()).collect();
    volumes.dedup();
    let first = volumes.first().copied().unwrap_or_default();
    for (i, suffix) in [(0, ""), (nets.len() - 1, "-ddr")] {
        let series: Vec<Series> = keys
            .iter()
            .filter(|(v, _, _)| v == first)
            .map(|(v, t, m)| Series {
                name: format!("{}, {t}", m.name()),
                points: select(rows, v, t, *m).map(|r| (r.units as f64, r.per_net[i].total)).collect(),
            })
            .collect();
        line_plot(
            &beside(suffix),
            &format!("{first}: frame time, {}", nets[i].name),
            "units",
            "ms per frame (modelled)",
            &series,
        )?;
    }
    // The stages of the high-opacity (else the first) transfer function on gigabit.
    let tf = if rows.iter().any(|r| r.tf == "high") { "high" } else { rows.first().map_or("low", |r| r.tf) };
    let mut series = Vec::new();
    type Pick = fn(&Stages) -> f64;
    let stages: [(&str, Pick, bool); 5] = [
        ("balance", |s| s.balance, true),
        ("load", |s| s.load, true),
        ("render", |s| s.render, false),
        ("composite", |s| s.composite, false),
        ("gather", |s| s.gather, false),
    ];
    for m in Method::ALL {
        for (name, pick, sf_only) in stages {
            let is_sf = matches!(m, Method::SortFirst | Method::InMemory);
            if (sf_only && !is_sf) || (name == "composite" && is_sf) {
                continue;
            }
            let points: Vec<(f64, f64)> =
                select(rows, first, tf, m).map(|r| (r.units as f64, pick(&r.per_net[0]))).collect();
            if !points.is_empty() && (name != "load" || points.iter().any(|p| p.1 > 0.0)) {
                series.push(Series { name: format!("{}: {name}", m.name()), points });
            }
        }
    }
    line_plot(
        &beside("-stages"),
        &format!("{first}, {tf} TF: stages on gigabit"),
        "units",
        "ms (median over views)",
        &series,
    )?;
    // Fig. 11: at the largest unit count, frame time against the network's bandwidth.
    let n_max = rows.iter().filter(|r| r.volume == first).map(|r| r.units).max().unwrap_or(1);
    let series: Vec<Series> = keys
        .iter()
        .filter(|(v, _, _)| v == first)
        .map(|(v, t, m)| Series {
            name: format!("{}, {t}", m.name()),
            points: select(rows, v, t, *m)
                .filter(|r| r.units == n_max)
                .flat_map(|r| nets.iter().zip(&r.per_net).map(|(n, p)| (n.bandwidth_bytes_per_s / 1e9, p.total)))
                .collect(),
        })
        .collect();
    line_plot(
        &beside("-network"),
        &format!("{first}, {n_max} units: frame time against bandwidth (gigabit, SDR, DDR)"),
        "link bandwidth (GB/s)",
        "ms per frame (modelled)",
        &series,
    )
}
