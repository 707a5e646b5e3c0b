//! `sortfirst bench shadows`: shadowed rendering on the hybrid light-space partition against
//! the number of units (paper §5.2, §6.5, Fig. 12), with and without the per-piece cost term.
//!
//! The paper balanced the light plane by ray length alone and found that the maximum unit time
//! and the frame time stop scaling at 16 units, because every brick piece of every slice costs
//! a state change on the GPU that the ray length does not count; it proposed counting pieces
//! too. `sortfirst_shadows` has that term ([`HybridParams::piece_weight`]). This benchmark
//!
//! 1. renders a few frames of a rotation of the MRI head at 1 megapixel on 1 to 32 sequential
//!    units (each unit timed alone, communication priced by a network model) with the paper's
//!    cost (ray length only), and fits over every unit of every run
//!    `render_ms = a · cost + b · pieces + c` (`cost`: the unit's light-space ray length
//!    through non-empty bricks, the balancer's own cost; relative least squares), so `a` is
//!    the price of a unit of ray length and `c` what every unit pays whatever its share;
//! 2. measures the per-piece cost directly (the *piece check*): one unit, culling off, brick
//!    sizes 16, 32 and 64, i.e. the same samples in 2340, 336 or 48 pieces; the slope of
//!    render time on pieces is the cost of a piece, and over `a` the piece weight in the
//!    balancer's unit (world units of ray length), or its upper bound where it is not
//!    significant ([`WeightChoice`]);
//! 3. repeats the runs with that weight and reports the average and maximum unit render time
//!    and the frame time for both (table, plots), whether the term moved any split line, how
//!    far much larger weights would move them (from the partitions alone), and images with
//!    and without shadows.
//!
//! A second unit fit against the samples each unit interpolated
//! (`render_ms = s · samples + b' · pieces + c'`) separates the per-piece cost from the error
//! of the ray-length estimate.

use crate::fit::{least_squares, Fit};
use crate::flags::{light_name, parse_light, parse_size, transfer_function, SliceArgs};
use crate::output::{write_png, write_text};
use crate::plot::{line_plot, Series};
use crate::runs::{time_shadowed, ShadowTiming};
use crate::subjects::{read_head, upsampled_head};
use crate::{check_report, machine, median};
use anyhow::{bail, Context, Result};
use sortfirst::prepare::default_camera;
use sortfirst::{PrepareOptions, Prepared, Shadows, UnitMemory, DEFAULT_BRICK_SIZE};
use sortfirst_comm::NetworkModel;
use sortfirst_render::{render, RenderParams};
use sortfirst_scene::camera::CameraFrame;
use sortfirst_scene::Camera;
use sortfirst_shadows::{
    light_costs, light_partition, render_shadowed, HybridParams, Light, LightKind, ShadowParams, SliceGeometry,
};
use sortfirst_volume::Volume;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What `sortfirst bench shadows` measures; the fields are its flags.
#[derive(clap::Args, Clone, Debug)]
pub struct Config {
    /// The MRI head (default: $SORTFIRST_TEST_DATA/mni152_t1_1mm.nii.gz, then data/).
    #[arg(long)]
    pub head: Option<PathBuf>,
    /// Resample the head so its longest axis has this many samples (default: as stored).
    #[arg(long)]
    pub head_dims: Option<usize>,
    /// Unit counts.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8,16,32")]
    pub units: Vec<usize>,
    /// Image size (1 megapixel by default, as in Fig. 12).
    #[arg(long, default_value = "1024x1024", value_parser = parse_size)]
    pub size: (usize, usize),
    /// Transfer function: a built-in name or a ParaView preset file.
    #[arg(long, default_value = "mri-brain")]
    pub tf: String,
    #[arg(long, default_value_t = DEFAULT_BRICK_SIZE)]
    pub brick_size: usize,
    /// The fixed light: dir:X,Y,Z (travelling along X,Y,Z) or point:X,Y,Z. The default comes
    /// from the left of the first frame's camera, slightly from above and behind.
    #[arg(long, value_parser = parse_light, default_value = "dir:-0.81,0.14,-0.59")]
    pub light: LightKind,
    #[command(flatten)]
    pub slicing: SliceArgs,
    /// Frames: the default camera (the one `render` uses), then turned by --degrees about the
    /// view up per frame; each number reported is the median over the frames.
    #[arg(long, default_value_t = 3)]
    pub frames: usize,
    #[arg(long, default_value_t = 30.0)]
    pub degrees: f32,
    /// The per-piece weight of the second set of runs (world units of ray length per piece);
    /// default: measured (the piece check's per-piece cost over the unit fit's cost per ray
    /// length).
    #[arg(long)]
    pub piece_weight: Option<f32>,
    /// Brick sizes of the piece check: one unit, culling off, many small pieces against few
    /// large ones over the same samples.
    #[arg(long, value_delimiter = ',', default_value = "16,32,64")]
    pub piece_check: Vec<usize>,
    /// Rounds of the piece check (the sizes take turns; each keeps its fastest time).
    #[arg(long, default_value_t = 3)]
    pub piece_check_repeats: usize,
    /// Network that prices the compositing and gather traffic of the frame time.
    #[arg(long, default_value = "gigabit")]
    pub network: NetworkModel,
    /// Markdown report; the SVG plots and the PNG images are written beside it.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// One unit of one timed run: what the fits use.
#[derive(Clone, Copy)]
struct UnitPoint {
    /// The unit's light-space ray length through non-empty bricks (the sum over its cost cells).
    cost: f64,
    pieces: f64,
    /// Eye and light samples interpolated, millions.
    msamples: f64,
    render_ms: f64,
}

/// One run: `n` units, one frame, one piece weight.
struct Run {
    n: usize,
    frame: usize,
    piece_weight: f32,
    timing: ShadowTiming,
    points: Vec<UnitPoint>,
}

/// The runs of one piece weight, summarised per unit count (medians over the frames).
struct Row {
    n: usize,
    piece_weight: f32,
    avg_ms: f64,
    max_ms: f64,
    frame_ms: f64,
    balance_ms: f64,
    total_pieces: f64,
    max_pieces: f64,
    /// The most samples (eye + light) on one unit over the average: the imbalance of the work
    /// itself, free of timing noise.
    sample_imbalance: f64,
    /// Against the runs without the term on the same frames: the largest relative change of a
    /// unit's light region's area (0: the same partition); `None` for the runs without it.
    region_change: Option<f64>,
}

pub fn run(args: &Config) -> Result<()> {
    check_report(args.output.as_deref())?;
    let size = args.size;
    if args.units.is_empty() || args.units.contains(&0) {
        bail!("--units: give one or more unit counts, each at least 1 (e.g. --units 1,2,4,8,16,32)");
    }
    if args.frames == 0 {
        bail!("--frames must be at least 1");
    }
    if !args.degrees.is_finite() {
        bail!("--degrees {}: must be a finite angle", args.degrees);
    }
    if let Some(w) = args.piece_weight {
        if !(w.is_finite() && w >= 0.0) {
            bail!("--piece-weight {w}: must be a finite, non-negative ray length per piece");
        }
    }
    if args.piece_check.len() < 3 || args.piece_check.iter().any(|&b| b < 4) {
        bail!("--piece-check: give at least three brick sizes, each at least 4 (e.g. 16,32,64)");
    }
    if args.piece_check_repeats == 0 {
        bail!("--piece-check-repeats must be at least 1");
    }
    if !(args.slicing.ambient.is_finite() && args.slicing.ambient >= 0.0) {
        bail!("--ambient {}: must be finite and non-negative", args.slicing.ambient);
    }
    let load_before = machine::load_average();
    let started = Instant::now();

    let (head, head_name) = load_head(args.head.as_deref(), args.head_dims)?;
    let tf = transfer_function(&args.tf, None)?;
    let prep =
        sortfirst::prepare::prepare(&head, &tf, &PrepareOptions { brick_size: args.brick_size, ..Default::default() })
            .context("preparing the head")?;
    let light = Light { kind: args.light, color: [1.0; 3], intensity: 1.0, ambient: args.slicing.ambient };
    let params = args.slicing.params();
    let cameras = cameras(&prep, args.frames, args.degrees);
    let frames: Vec<CameraFrame> = cameras.iter().map(|c| c.frame(size.0, size.1)).collect();
    // Fail early, with the reason, if the light and a view cannot be sliced.
    for (i, f) in frames.iter().enumerate() {
        SliceGeometry::new(prep.bricked(), &prep.classifier, f, &light, &params)
            .with_context(|| format!("frame {i}: the light and the camera"))?;
    }
    let geom0 = SliceGeometry::new(prep.bricked(), &prep.classifier, &frames[0], &light, &params)?;
    eprintln!(
        "{head_name}, brick size {}: {} of {} bricks non-empty; {} slices {:.3} apart, light buffer {}², {} frame(s)",
        args.brick_size,
        prep.visibility.n_nonempty(),
        prep.bricked().bricks().len(),
        geom0.n_slices,
        geom0.spacing,
        args.slicing.light_buffer,
        frames.len()
    );

    let mut runs = timed_runs(&prep, &cameras, &light, &params, args, 0.0)?;
    let fit_cost = fit(&runs, |p| vec![p.cost, p.pieces, 1.0]).context("fitting render time to cost and pieces")?;
    let fit_samples =
        fit(&runs, |p| vec![p.msamples, p.pieces, 1.0]).context("fitting render time to samples and pieces")?;
    let bricks =
        piece_check(&head, &tf, &cameras[0], size, &light, &params, &args.piece_check, args.piece_check_repeats)?;
    let (weight, choice) = piece_weight(&fit_cost, bricks.1.as_ref(), args.piece_weight)?;
    eprintln!(
        "unit fit over {} units: {:.3e} ms per unit of ray length, {:.3} ± {:.3} ms per piece, {:.1} ± {:.1} ms per unit (R² {:.3}); running with piece weight {weight:.1} ({choice})",
        fit_cost.n,
        fit_cost.coef[0],
        fit_cost.coef[1],
        fit_cost.se[1],
        fit_cost.coef[2],
        fit_cost.se[2],
        fit_cost.r2,
    );
    runs.extend(timed_runs(&prep, &cameras, &light, &params, args, weight)?);

    let diagonal = geom0.hi.distance(geom0.lo);
    let sens_weights = [weight, diagonal, 10.0 * diagonal, 100.0 * diagonal, 1000.0 * diagonal];
    let sensitivity = sensitivity(&prep, &frames[0], &light, &params, &args.units, &sens_weights)?;
    let results = Results {
        rows: summarise(&runs, &args.units),
        fit_cost,
        fit_samples,
        weight,
        choice,
        bricks,
        sensitivity: (sens_weights.to_vec(), sensitivity),
        load: (load_before, machine::load_average()),
        minutes: started.elapsed().as_secs_f64() / 60.0,
    };
    let text = report(args, &head_name, &prep, &geom0, &results);
    println!("{text}");
    if let Some(md) = &args.output {
        images(md, &prep, &frames[0], &light, &params, &runs)?;
        plots(md, size, &results.rows, weight)?;
        write_text(md, &text)?;
    }
    Ok(())
}

/// The facade's shadowed frames of `light` (fixed in the world), `params` and `hybrid`.
fn shadows_of(light: &Light, params: &ShadowParams, hybrid: HybridParams) -> Shadows {
    Shadows {
        light: Some(light.kind),
        light_color: light.color,
        light_intensity: light.intensity,
        ambient: light.ambient,
        params: *params,
        hybrid,
        memory: UnitMemory::default(),
    }
}

/// The MRI head as stored, or resampled to `dims` samples along its longest axis, and a name
/// for the report.
fn load_head(explicit: Option<&Path>, dims: Option<usize>) -> Result<(Volume, String)> {
    let head = match dims {
        Some(0) => bail!("--head-dims must be positive"),
        Some(d) => upsampled_head(explicit, d)?,
        None => read_head(explicit)?.0,
    };
    let d = head.dims();
    Ok((head, format!("MRI head {}x{}x{}", d[0], d[1], d[2])))
}

/// The default view of `render`, then turned by `degrees` per frame about the view up.
fn cameras(prep: &Prepared, n: usize, degrees: f32) -> Vec<Camera> {
    let first = default_camera(prep.world_bounds());
    (0..n)
        .map(|i| {
            let mut c = first.clone();
            c.azimuth(degrees * i as f32);
            c
        })
        .collect()
}

/// Every unit count of `args` on every frame, with `piece_weight`.
fn timed_runs(
    prep: &Prepared,
    cameras: &[Camera],
    light: &Light,
    params: &ShadowParams,
    args: &Config,
    piece_weight: f32,
) -> Result<Vec<Run>> {
    let hybrid = HybridParams { piece_weight, ..HybridParams::default() };
    let unweighted = HybridParams { piece_weight: 0.0, ..hybrid };
    let source = prep.bricked();
    let mut runs = Vec::new();
    for (fi, camera) in cameras.iter().enumerate() {
        // The balancer's ray-length cost of every light cell (without the piece term), to give
        // each unit its share of it.
        let frame = camera.frame(args.size.0, args.size.1);
        let geom = SliceGeometry::new(source, &prep.classifier, &frame, light, params)?;
        let costs = light_costs(source, &prep.visibility, &geom, &unweighted)?;
        for &n in &args.units {
            let t = time_shadowed(prep, camera, args.size, &shadows_of(light, params, hybrid), n, &args.network)
                .with_context(|| format!("frame {fi} on {n} units, piece weight {piece_weight}"))?;
            let points = t
                .units
                .iter()
                .map(|u| {
                    let cells = costs.dims().cells_of(u.light_region);
                    UnitPoint {
                        cost: costs.cells_in(cells).iter().map(|&c| f64::from(c)).sum(),
                        pieces: u.pieces as f64,
                        msamples: (u.slicing.eye_samples + u.slicing.light_samples) as f64 / 1e6,
                        render_ms: u.render_ms,
                    }
                })
                .collect();
            eprintln!(
                "frame {fi} {n:>2} units, piece weight {piece_weight:>7.1}: avg {:>7.1} ms, max {:>7.1} ms, frame {:>7.1} ms, pieces {} (max {})",
                t.avg_render_ms, t.max_render_ms, t.frame_ms, t.total_pieces, t.max_pieces
            );
            runs.push(Run { n, frame: fi, piece_weight, timing: t, points });
        }
    }
    Ok(runs)
}

/// Least squares of `render_ms` on `x(unit)`, in relative terms, over every unit with a non-empty light region in
/// the runs without the piece term.
fn fit(runs: &[Run], x: impl Fn(&UnitPoint) -> Vec<f64>) -> Result<Fit> {
    let points: Vec<&UnitPoint> = runs
        .iter()
        .filter(|r| r.piece_weight == 0.0)
        .flat_map(|r| r.timing.units.iter().zip(&r.points).filter(|(u, _)| u.light_region.area() > 0).map(|(_, p)| p))
        .collect();
    let rows: Vec<Vec<f64>> = points.iter().map(|p| x(p)).collect();
    let y: Vec<f64> = points.iter().map(|p| p.render_ms).collect();
    // Relative errors: on a shared machine a run loses a fraction of its time to other load,
    // so a one-unit run's error is ~32 times a 32-unit run's; weighting by 1 / ms² lets every
    // unit count alike instead of the few largest ones deciding the fit.
    let w: Vec<f64> = y.iter().map(|y| 1.0 / y.max(1e-3).powi(2)).collect();
    least_squares(&rows, &y, Some(&w))
        .with_context(|| format!("{} units are too few or too alike to fit (use more unit counts or frames)", y.len()))
}

/// How the piece weight of the second set of runs was chosen. Without `--piece-weight` the
/// per-piece cost `b` (ms) comes from the piece check, the controlled experiment (same samples,
/// only the number of pieces changes), and is turned into a ray length by the unit fit's cost
/// per unit of ray length `a`: weight = `b / a`. (The unit fit's own `b` is reported beside it;
/// across units, pieces and ray length grow together, so it is the less direct estimate.)
#[derive(Clone, Copy, PartialEq)]
enum WeightChoice {
    /// `--piece-weight`.
    Given,
    /// `b / a`, with `b` more than two standard errors above 0.
    Measured,
    /// `b` is within two standard errors of 0 (or below): no per-piece cost is measurable, so
    /// the runs use the largest one the data allow, `(b + 2 se) / a`, to show what the term
    /// does at most.
    UpperBound,
    /// The piece check's upper bound is not positive either (small bricks were faster): the
    /// unit fit's upper bound `(b + 2 se) / a` instead.
    UnitFitBound,
}

impl std::fmt::Display for WeightChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            WeightChoice::Given => "given by --piece-weight",
            WeightChoice::Measured => "the piece check's per-piece cost over the unit fit's cost per ray length",
            WeightChoice::UpperBound => {
                "the upper bound b + 2 se of the piece check's per-piece cost, over the unit fit's cost per ray length: the per-piece cost itself is not significant"
            }
            WeightChoice::UnitFitBound => {
                "the piece check finds no positive per-piece cost at all, so the unit fit's upper bound b + 2 se over its cost per ray length"
            }
        })
    }
}

/// The piece weight in world units of ray length (see [`WeightChoice`]).
fn piece_weight(units: &Fit, check: Option<&Fit>, given: Option<f32>) -> Result<(f32, WeightChoice)> {
    if let Some(w) = given {
        return Ok((w, WeightChoice::Given));
    }
    let a = units.coef[0];
    if a.is_nan() || a <= 0.0 {
        bail!("the fitted cost per unit of ray length is {a:.3e} ms, not positive: the ray-length cost does not predict the render time here; pass --piece-weight");
    }
    let check =
        check.context("the piece check has too few brick sizes to fit a per-piece cost; pass --piece-weight")?;
    let (b, se) = (check.coef[0], check.se[0]);
    let unit_bound = units.coef[1] + 2.0 * units.se[1];
    let (cost, choice) = if b > 2.0 * se {
        (b, WeightChoice::Measured)
    } else if b + 2.0 * se > 0.0 {
        (b + 2.0 * se, WeightChoice::UpperBound)
    } else {
        (unit_bound, WeightChoice::UnitFitBound)
    };
    if cost.is_nan() || cost <= 0.0 {
        bail!(
            "no positive per-piece cost fits the piece check ({b:.4} ± {se:.4} ms) or the units ({:.3} ± {:.3} ms); pass --piece-weight",
            units.coef[1],
            units.se[1]
        );
    }
    Ok(((cost / a) as f32, choice))
}

/// Per piece weight and unit count, the medians over the frames.
fn summarise(runs: &[Run], units: &[usize]) -> Vec<Row> {
    let mut weights: Vec<f32> = runs.iter().map(|r| r.piece_weight).collect();
    weights.dedup();
    let mut rows = Vec::new();
    for &w in &weights {
        for &n in units {
            let sel: Vec<&Run> = runs.iter().filter(|r| r.piece_weight == w && r.n == n).collect();
            let med = |f: &dyn Fn(&ShadowTiming) -> f64| median(sel.iter().map(|r| f(&r.timing)).collect());
            let region_change = (w != 0.0).then(|| {
                sel.iter()
                    .filter_map(|r| {
                        let base = runs.iter().find(|b| b.piece_weight == 0.0 && b.n == n && b.frame == r.frame)?;
                        Some(region_change(&base.timing, &r.timing))
                    })
                    .fold(0.0, f64::max)
            });
            rows.push(Row {
                n,
                piece_weight: w,
                avg_ms: med(&|t| t.avg_render_ms),
                max_ms: med(&|t| t.max_render_ms),
                frame_ms: med(&|t| t.frame_ms),
                balance_ms: med(&|t| t.units.iter().map(|u| u.balance_ms).fold(0.0, f64::max)),
                total_pieces: med(&|t| t.total_pieces as f64),
                max_pieces: med(&|t| t.max_pieces as f64),
                sample_imbalance: med(&|t| {
                    let samples: Vec<f64> =
                        t.units.iter().map(|u| (u.slicing.eye_samples + u.slicing.light_samples) as f64).collect();
                    let mean = samples.iter().sum::<f64>() / samples.len().max(1) as f64;
                    samples.iter().copied().fold(0.0, f64::max) / mean.max(1.0)
                }),
                region_change,
            });
        }
    }
    rows
}

/// The largest relative change of a unit's light-region area from `base` to `other` (the
/// same frame and unit count).
fn region_change(base: &ShadowTiming, other: &ShadowTiming) -> f64 {
    base.units
        .iter()
        .zip(&other.units)
        .map(|(a, b)| {
            let (a, b) = (a.light_region.area() as f64, b.light_region.area() as f64);
            (a - b).abs() / a.max(1.0)
        })
        .fold(0.0, f64::max)
}

/// One unit at one brick size with culling off (see [`piece_check`]).
struct BrickRow {
    brick_size: usize,
    pieces: usize,
    msamples: f64,
    render_ms: f64,
}

/// Many small pieces against few large ones: one unit renders the first view (at half the
/// benchmark's width and height, to save time; the pieces do not depend on the image) at each
/// of `sizes` with culling off, so every brick is a piece and every brick size interpolates
/// the same samples; what changes with the brick size is the number of pieces (and the memory
/// layout), so the fit of render time on pieces gives the per-piece cost directly. The sizes
/// take turns in each of `repeats` rounds, so a spell of load from other processes hits all of
/// them alike, and each size keeps its fastest time (other load only ever adds time).
#[allow(clippy::too_many_arguments)]
fn piece_check(
    head: &Volume,
    tf: &sortfirst_scene::TransferFunction,
    camera: &Camera,
    (w, h): (usize, usize),
    light: &Light,
    params: &ShadowParams,
    sizes: &[usize],
    repeats: usize,
) -> Result<(Vec<BrickRow>, Option<Fit>)> {
    let size = (w.div_ceil(2), h.div_ceil(2));
    let shadows = shadows_of(light, params, HybridParams::default());
    let net = NetworkModel::gigabit();
    let preps = sizes
        .iter()
        .map(|&bs| {
            let opts = PrepareOptions { brick_size: bs, culling: false, ..Default::default() };
            sortfirst::prepare::prepare(head, tf, &opts).with_context(|| format!("bricking the head by {bs}"))
        })
        .collect::<Result<Vec<_>>>()?;
    let mut out: Vec<Option<BrickRow>> = sizes.iter().map(|_| None).collect();
    for _ in 0..repeats {
        for ((&bs, prep), row) in sizes.iter().zip(&preps).zip(&mut out) {
            let t = time_shadowed(prep, camera, size, &shadows, 1, &net)
                .with_context(|| format!("one unit at brick size {bs}"))?;
            let u = &t.units[0];
            eprintln!(
                "culling off, brick size {bs:>3}: one unit {:.1} ms, {} pieces, {:.1} M samples",
                u.render_ms,
                u.pieces,
                (u.slicing.eye_samples + u.slicing.light_samples) as f64 / 1e6
            );
            if row.as_ref().is_none_or(|r| u.render_ms < r.render_ms) {
                *row = Some(BrickRow {
                    brick_size: bs,
                    pieces: u.pieces,
                    msamples: (u.slicing.eye_samples + u.slicing.light_samples) as f64 / 1e6,
                    render_ms: u.render_ms,
                });
            }
        }
    }
    let out: Vec<BrickRow> = out.into_iter().flatten().collect();
    let x: Vec<Vec<f64>> = out.iter().map(|r| vec![r.pieces as f64, 1.0]).collect();
    let y: Vec<f64> = out.iter().map(|r| r.render_ms).collect();
    Ok((out, least_squares(&x, &y, None)))
}

/// How far the per-piece term can move the light partition at all: for each unit count, the
/// largest relative change of a light region's area, computed from the partitions alone (no
/// rendering, so free of timing noise), with piece weights `weights` against weight 0.
fn sensitivity(
    prep: &Prepared,
    frame: &CameraFrame,
    light: &Light,
    params: &ShadowParams,
    units: &[usize],
    weights: &[f32],
) -> Result<Vec<(usize, Vec<f64>)>> {
    let source = prep.bricked();
    let geom = SliceGeometry::new(source, &prep.classifier, frame, light, params)?;
    let partition = |n: usize, w: f32| {
        let hybrid = HybridParams { piece_weight: w, ..HybridParams::default() };
        light_partition(source, &prep.visibility, &geom, n, &hybrid).map(|p| p.regions())
    };
    units
        .iter()
        .map(|&n| {
            let base = partition(n, 0.0)?;
            let changes = weights
                .iter()
                .map(|&w| {
                    Ok(partition(n, w)?
                        .iter()
                        .zip(&base)
                        .map(|(b, a)| (a.area() as f64 - b.area() as f64).abs() / (a.area() as f64).max(1.0))
                        .fold(0.0, f64::max))
                })
                .collect::<Result<Vec<f64>>>()?;
            Ok((n, changes))
        })
        .collect()
}

/// Everything the report shows.
struct Results {
    rows: Vec<Row>,
    fit_cost: Fit,
    fit_samples: Fit,
    weight: f32,
    choice: WeightChoice,
    /// The piece check and its fit.
    bricks: (Vec<BrickRow>, Option<Fit>),
    /// The piece weights tried on the partitions alone, and per unit count the largest
    /// region change of each.
    sensitivity: (Vec<f32>, Vec<(usize, Vec<f64>)>),
    /// Load average at the start and the end; minutes the measurements took.
    load: (String, String),
    minutes: f64,
}

fn report(args: &Config, head: &str, prep: &Prepared, geom: &SliceGeometry, res: &Results) -> String {
    let Results { rows, fit_cost: fc, fit_samples: fs, weight, choice, bricks, load, minutes, .. } = res;
    let (weight, choice, minutes) = (*weight, *choice, *minutes);
    let (bricks, brick_fit) = (&bricks.0, &bricks.1);
    let mut s = String::new();
    let stem = args.output.as_deref().map_or_else(|| "bench-shadows".to_string(), plot_stem);
    let _ = writeln!(s, "# `sortfirst bench shadows`\n");
    let _ =
        writeln!(s, "Machine: {}; load average {} at the start, {} at the end.  ", machine::describe(), load.0, load.1);
    let units = args.units.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(",");
    let _ = writeln!(
        s,
        "Command: `sortfirst bench shadows --units {units} --size {}x{} --frames {} --degrees {} --light {} --light-buffer {}{}{} -o {}` (the measurements took {minutes:.1} min).  ",
        args.size.0,
        args.size.1,
        args.frames,
        args.degrees,
        light_name(&args.light),
        args.slicing.light_buffer,
        args.head_dims.map(|d| format!(" --head-dims {d}")).unwrap_or_default(),
        args.slicing.slice_spacing.map(|d| format!(" --slice-spacing {d}")).unwrap_or_default(),
        args.output.as_deref().map(|p| p.display().to_string()).unwrap_or_else(|| "-".into())
    );
    let _ = writeln!(
        s,
        "{head}, TF `{}`, brick size {} ({} of {} bricks non-empty); {} slices {:.3} world units apart (the sample distance unless --slice-spacing), light buffer {}², ambient {}; the default camera of `render` turned by {}° per frame for {} frame(s), the light fixed in the world. Sequential virtual cluster: each unit is timed alone with the whole machine; the frame time is the sum of its stages (`sortfirst_comm::stages`): the slowest unit's balancing and rendering, then the slowest unit's compositing arithmetic plus its own traffic (sending and receiving at once) over the {} model. Every number is the median over the frames.\n",
        args.tf,
        args.brick_size,
        prep.visibility.n_nonempty(),
        prep.bricked().bricks().len(),
        geom.n_slices,
        geom.spacing,
        args.slicing.light_buffer,
        args.slicing.ambient,
        args.degrees,
        args.frames,
        args.network.name
    );

    let _ = writeln!(s, "## Unit render and frame times against units (Fig. 12)\n");
    let _ = writeln!(
        s,
        "Piece weight 0 is the paper's cost (light-ray length through non-empty bricks); {weight:.1} adds the per-piece term ({choice}; see below).\n"
    );
    let _ = writeln!(
        s,
        "| units | piece weight | avg unit render ms | max unit render ms | max / avg | frame ms | balancing ms | samples max / avg | pieces (all units) | pieces (most on one unit) | largest region change |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    let mut sorted: Vec<&Row> = rows.iter().collect();
    sorted.sort_by(|a, b| a.n.cmp(&b.n).then(a.piece_weight.total_cmp(&b.piece_weight)));
    for r in sorted {
        let _ = writeln!(
            s,
            "| {} | {:.1} | {:.1} | {:.1} | {:.2} | {:.1} | {:.2} | {:.2} | {:.0} | {:.0} | {} |",
            r.n,
            r.piece_weight,
            r.avg_ms,
            r.max_ms,
            r.max_ms / r.avg_ms,
            r.frame_ms,
            r.balance_ms,
            r.sample_imbalance,
            r.total_pieces,
            r.max_pieces,
            r.region_change.map_or("–".to_string(), |c| format!("{:.1}%", 100.0 * c))
        );
    }
    let _ = writeln!(
        s,
        "\n![times against units]({stem}.svg)\n\n![speed-up against units]({stem}-speedup.svg)\n\n![pieces against units]({stem}-pieces.svg)\n"
    );

    let _ = writeln!(s, "## The per-piece cost, measured\n");
    let _ = writeln!(
        s,
        "**Unit fit.** Over the {} units (with a non-empty light region) of the runs with piece weight 0, least squares of the unit's render time in relative terms (weights 1 / ms²: on a shared machine the error of a run is a fraction of its time):\n",
        fc.n
    );
    let _ = writeln!(
        s,
        "| model | per unit of the work measure | per piece, ms | per unit, ms | R² |\n|---|---:|---:|---:|---:|"
    );
    let _ = writeln!(
        s,
        "| `ms = a · ray length + b · pieces + c` | {:.3e} ± {:.1e} ms per world unit | {:.3} ± {:.3} | {:.1} ± {:.1} | {:.3} |",
        fc.coef[0], fc.se[0], fc.coef[1], fc.se[1], fc.coef[2], fc.se[2], fc.r2
    );
    let _ = writeln!(
        s,
        "| `ms = s · samples + b' · pieces + c'` | {:.1} ± {:.1} ms per M samples | {:.3} ± {:.3} | {:.1} ± {:.1} | {:.3} |\n",
        fs.coef[0], fs.se[0], fs.coef[1], fs.se[1], fs.coef[2], fs.se[2], fs.r2
    );
    let _ = writeln!(
        s,
        "Its piece weight `b / a` would be {:.1} world units of ray length per piece (a light ray crosses the head's box in up to {:.0}). Across units, pieces and ray length grow and shrink together, so this `b` is loosely determined; the piece check measures it directly.\n",
        fc.coef[1] / fc.coef[0],
        geom.hi.distance(geom.lo)
    );
    let _ = writeln!(
        s,
        "**Piece check** (many small pieces against few large ones): one unit renders the first view at half the width and height with culling off, so that every brick is a piece and every brick size interpolates the same samples; only the number of pieces (and the memory layout) changes. The sizes take turns in {} rounds; each keeps its fastest time (other load only adds time).\n",
        args.piece_check_repeats
    );
    let _ = writeln!(s, "| brick size | pieces | M samples (eye + light) | render ms |\n|---:|---:|---:|---:|");
    for b in bricks {
        let _ = writeln!(s, "| {} | {} | {:.1} | {:.1} |", b.brick_size, b.pieces, b.msamples, b.render_ms);
    }
    if let Some(f) = brick_fit {
        let _ = writeln!(
            s,
            "\nFit `ms = b · pieces + c` over the brick sizes: **b = {:.4} ± {:.4} ms per piece**, c = {:.1} ms (R² {:.2}).",
            f.coef[0], f.se[0], f.coef[1], f.r2
        );
    }
    let _ = writeln!(s, "\n**Weight used:** {weight:.1} world units of ray length per piece ({choice}).");
    let (weights, changes) = &res.sensitivity;
    let diagonal = geom.hi.distance(geom.lo);
    let _ = writeln!(
        s,
        "\n**How far the term can move the partition at all** (first frame, from the partitions alone, so free of timing noise): the largest change of a light region's area against ray length alone, for the weight used and for a piece as costly as 1, 10, 100 and 1000 light rays across the head's box ({diagonal:.0} world units each).\n"
    );
    let _ = writeln!(
        s,
        "| units | {} |\n|---:|{}",
        weights.iter().map(|w| format!("weight {w:.0}")).collect::<Vec<_>>().join(" | "),
        "---:|".repeat(weights.len())
    );
    for (n, c) in changes {
        let _ =
            writeln!(s, "| {n} | {} |", c.iter().map(|c| format!("{:.1}%", 100.0 * c)).collect::<Vec<_>>().join(" | "));
    }
    s.push_str(&findings(rows, fc, brick_fit.as_ref(), weight, &res.sensitivity));
    let _ = writeln!(s, "\n## Images\n");
    let _ = writeln!(s, "The first frame at {}x{}: ray cast (no shadows), half-angle slicing with shadows off, and with shadows (from the first run; the hybrid renderer gives the same image on any number of units).\n", args.size.0, args.size.1);
    let _ = writeln!(s, "| ray cast | sliced, no shadows | sliced, shadows |\n|---|---|---|\n| ![ray cast](shadows-raycast.png) | ![sliced without shadows](shadows-unshadowed.png) | ![sliced with shadows](shadows-shadowed.png) |");
    s
}

/// What the numbers show, in sentences computed from them: the scaling, the share of the
/// per-unit cost at the most units, the per-piece cost against the slowest unit's time, and
/// what the term changed.
fn findings(
    rows: &[Row],
    fc: &Fit,
    check: Option<&Fit>,
    weight: f32,
    (weights, changes): &(Vec<f32>, Vec<(usize, Vec<f64>)>),
) -> String {
    let mut s = String::new();
    let get = |n: usize, w: f32| rows.iter().find(|r| r.n == n && r.piece_weight == w);
    let (Some(lo), Some(hi)) = (rows.iter().map(|r| r.n).min(), rows.iter().map(|r| r.n).max()) else {
        return s;
    };
    let (Some(first), Some(last)) = (get(lo, 0.0), get(hi, 0.0)) else {
        return s;
    };
    let _ = writeln!(s, "\n## What the numbers show\n");
    let _ = writeln!(
        s,
        "- **Scaling (ray length only).** From {lo} to {hi} units the average unit render time falls {:.1}x ({:.0} → {:.0} ms), the maximum {:.1}x ({:.0} → {:.0} ms) and the frame time {:.1}x ({:.0} → {:.0} ms); ideal is {}x. At {hi} units the slowest unit takes {:.2}x the average time, and the unit with the most samples interpolates {:.2}x the average: the light-space ray length balances the samples only roughly (the eye samples depend on the camera, which the light partition ignores), and part of the time imbalance lies in work the samples do not count (lookups in empty bricks, the rows and slices each unit visits).",
        first.avg_ms / last.avg_ms,
        first.avg_ms,
        last.avg_ms,
        first.max_ms / last.max_ms,
        first.max_ms,
        last.max_ms,
        first.frame_ms / last.frame_ms,
        first.frame_ms,
        last.frame_ms,
        hi / lo,
        last.max_ms / last.avg_ms,
        last.sample_imbalance
    );
    let _ = writeln!(
        s,
        "- **Per-unit cost.** The fit's constant, {:.0} ± {:.0} ms, is what every unit pays whatever its share (each sets up the eye rays of the whole image, clipped to its light sub-frustum, and runs the loop over every slice); it is {:.0}% of the average unit time at {hi} units.",
        fc.coef[2],
        fc.se[2],
        100.0 * fc.coef[2] / last.avg_ms
    );
    // The per-piece cost: the piece check's where there is one, else the unit fit's.
    let (b, se, source) = match check {
        Some(f) => (f.coef[0], f.se[0], "piece check"),
        None => (fc.coef[1], fc.se[1], "unit fit"),
    };
    let bound = (b + 2.0 * se).max(0.0);
    let _ = writeln!(
        s,
        "- **Per-piece cost.** {b:.4} ± {se:.4} ms per piece ({source}; the unit fit: {:.3} ± {:.3} ms): {}. Even the upper bound, {bound:.4} ms, times the {:.0} pieces of the unit with the most at {hi} units is {:.1} ms, {:.1}% of the slowest unit's {:.0} ms. The CPU slicer has no per-piece state to change (each sample finds its brick by a division), unlike the paper's GPU slicer, which binds a texture and sets a transform for every piece of every slice; what remains per piece is memory layout.",
        fc.coef[1],
        fc.se[1],
        if b > 2.0 * se {
            "significant (more than two standard errors above 0)"
        } else {
            "not significant (within two standard errors of 0)"
        },
        last.max_pieces,
        bound * last.max_pieces,
        100.0 * bound * last.max_pieces / last.max_ms,
        last.max_ms
    );
    let timing_changes: Vec<String> = rows
        .iter()
        .filter(|r| r.piece_weight == 0.0 && r.n > lo)
        .filter_map(|r| get(r.n, weight).map(|t| format!("{} units {:+.0}%", r.n, 100.0 * (t.max_ms / r.max_ms - 1.0))))
        .collect();
    if weight > 0.0 && !timing_changes.is_empty() {
        let moved = rows.iter().filter_map(|r| r.region_change).fold(0.0, f64::max);
        let noise = match get(lo, weight) {
            _ if moved == 0.0 => " (the same work timed twice: the differences are run-to-run noise)".to_string(),
            Some(t) if lo == 1 => format!(
                " (one unit: {:+.0}%, with the same partition either way, so that much is run-to-run noise)",
                100.0 * (t.max_ms / first.max_ms - 1.0)
            ),
            _ => String::new(),
        };
        let _ = writeln!(
            s,
            "- **The term.** With piece weight {weight:.1} {}; the slowest unit's render time changes by {} against ray length alone{noise}.",
            if moved == 0.0 {
                "every partition is the same as without it (no split line moves)".to_string()
            } else {
                format!("the light regions change by at most {:.1}% of their area", 100.0 * moved)
            },
            timing_changes.join(", ")
        );
    }
    if let (Some(&w_max), Some(max_change)) =
        (weights.last(), changes.iter().map(|(_, c)| c.last().copied().unwrap_or(0.0)).reduce(f64::max))
    {
        let _ = writeln!(
            s,
            "- **Reach of the term.** Even at weight {w_max:.0} (a piece as costly as 1000 light rays across the volume) a light region changes by at most {:.1}%.{}",
            100.0 * max_change,
            if max_change < 0.25 {
                format!(" The term spreads each brick's weight over the light cells whose rays cross it, so over the light plane it is distributed much like the ray length itself; and it adds the weight once per brick however many units share that brick, so it does not count the extra pieces that splitting creates ({:.0} pieces in all on {lo} unit(s), {:.0} on {hi}). To balance a real per-piece overhead the cost would have to charge each unit a whole piece for every brick its region touches.", first.total_pieces, last.total_pieces)
            } else {
                String::new()
            }
        );
    }
    s
}

/// The images of the first frame beside `md`: ray cast, sliced without and with shadows.
fn images(
    md: &Path,
    prep: &Prepared,
    frame: &CameraFrame,
    light: &Light,
    params: &ShadowParams,
    runs: &[Run],
) -> Result<()> {
    let at = |name: &str| md.with_file_name(name);
    let (raycast, _) = render(prep.bricked(), &prep.visibility, &prep.classifier, frame, &RenderParams::default());
    write_png(&at("shadows-raycast.png"), &raycast)?;
    let off = ShadowParams { shadows: false, ..*params };
    let (plain, _) = render_shadowed(prep.bricked(), &prep.visibility, &prep.classifier, frame, light, &off)
        .context("the unshadowed sliced image")?;
    write_png(&at("shadows-unshadowed.png"), &plain)?;
    let shadowed = &runs.iter().find(|r| r.frame == 0).context("no run of the first frame")?.timing.image;
    shadowed.save_png(at("shadows-shadowed.png"))?;
    Ok(())
}

/// The plots beside `md` (named after its stem, `bench-shadows` for `bench-shadows.md`): times
/// against units, speed-up against units (with the ideal line) and pieces against units, each
/// with and without the per-piece term.
fn plots(md: &Path, (w, h): (usize, usize), rows: &[Row], weight: f32) -> Result<()> {
    let stem = plot_stem(md);
    let label = |w: f32| if w == 0.0 { "ray length".to_string() } else { format!("+ pieces ({w:.0})") };
    let series = |f: &dyn Fn(&Row) -> f64, what: &str| -> Vec<Series> {
        [0.0, weight]
            .iter()
            .map(|&w| Series {
                name: format!("{what}, {}", label(w)),
                points: rows.iter().filter(|r| r.piece_weight == w).map(|r| (r.n as f64, f(r))).collect(),
            })
            .collect()
    };
    let mut times = series(&|r| r.avg_ms, "avg unit");
    times.extend(series(&|r| r.max_ms, "max unit"));
    times.extend(series(&|r| r.frame_ms, "frame"));
    let title = format!("shadowed rendering, {w}x{h}: time against units");
    line_plot(&md.with_file_name(format!("{stem}.svg")), &title, "units", "ms", &times)?;

    // Speed-up over the fewest units of the same weight.
    let base = |w: f32| rows.iter().filter(|r| r.piece_weight == w).min_by_key(|r| r.n);
    let speedup = |f: &'static dyn Fn(&Row) -> f64, what: &str| -> Vec<Series> {
        [0.0, weight]
            .iter()
            .filter_map(|&w| {
                let b = base(w)?;
                Some(Series {
                    name: format!("{what}, {}", label(w)),
                    points: rows
                        .iter()
                        .filter(|r| r.piece_weight == w)
                        .map(|r| (r.n as f64, f(b) / f(r) * b.n as f64))
                        .collect(),
                })
            })
            .collect()
    };
    let ideal = rows.iter().filter(|r| r.piece_weight == 0.0).map(|r| (r.n as f64, r.n as f64)).collect();
    let mut ups = vec![Series { name: "ideal".into(), points: ideal }];
    ups.extend(speedup(&|r| r.avg_ms, "avg unit"));
    ups.extend(speedup(&|r| r.max_ms, "max unit"));
    ups.extend(speedup(&|r| r.frame_ms, "frame"));
    let title = format!("shadowed rendering, {w}x{h}: speed-up against units");
    line_plot(&md.with_file_name(format!("{stem}-speedup.svg")), &title, "units", "speed-up", &ups)?;

    let mut pieces = series(&|r| r.max_pieces, "most on one unit");
    pieces.extend(series(&|r| r.total_pieces, "all units"));
    line_plot(&md.with_file_name(format!("{stem}-pieces.svg")), "brick pieces rendered", "units", "pieces", &pieces)
}

/// The name the plots of report `md` start with.
fn plot_stem(md: &Path) -> String {
    md.file_stem().and_then(|s| s.to_str()).unwrap_or("bench-shadows").to_string()
}
