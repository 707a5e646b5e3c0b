//! `sortfirst bench render`: frame time of the ray caster on the MRI head and a 512³
//! Shepp–Logan phantom at 1024², for a low- and a high-opacity transfer function, early ray
//! termination and culling each on and off, against the reference marcher in the same run; and
//! the time to prepare the head (bricking, classifying) against the VTK comparison view's frame.

use crate::output::write_text;
use crate::subjects::{read_head, transfer_functions, BenchTf};
use crate::{check_report, machine, median, ms};
use anyhow::{bail, Result};
use sortfirst::{PrepareOptions, DEFAULT_BRICK_SIZE};
use sortfirst_render::reference::{self, ReferenceParams};
use sortfirst_render::{render, RenderParams, Visibility};
use sortfirst_scene::{Camera, TransferFunction};
use sortfirst_volume::generate::{self, GeneratorKind};
use sortfirst_volume::{ScalarType, Volume};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What `sortfirst bench render` measures; the fields are its flags.
#[derive(clap::Args, Clone, Debug)]
pub struct Config {
    /// The MRI head (default: $SORTFIRST_TEST_DATA/mni152_t1_1mm.nii.gz, then data/).
    #[arg(long)]
    pub head: Option<PathBuf>,
    /// Edge of the generated Shepp–Logan cube.
    #[arg(long, default_value_t = 512)]
    pub phantom_dims: usize,
    /// Image edge (square images).
    #[arg(long, default_value_t = 1024)]
    pub size: usize,
    /// Timed repetitions per configuration (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Image edge of the reference marcher's render (its time is scaled to --size by pixel
    /// count when smaller).
    #[arg(long, default_value_t = 1024)]
    pub reference_size: usize,
    /// Brick sizes to compare on the head's default view.
    #[arg(long, value_delimiter = ',', default_value = "16,32,64")]
    pub brick_sizes: Vec<usize>,
    /// Write the results as Markdown here.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// The VTK comparison's view: 400 world units in front of the volume's centre (+y, the face
/// of the MNI head), z up, 30° view angle.
fn bench_camera(vol: &Volume) -> Camera {
    let (lo, hi) = vol.world_bounds();
    let c: [f32; 3] = std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]));
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f32::max);
    // 400 for the 197..233-voxel head; the same framing for other sizes.
    let dist = 400.0 * extent / 232.0;
    Camera {
        position: [c[0], c[1] + dist, c[2]],
        focal_point: c,
        view_up: [0.0, 0.0, 1.0],
        view_angle: 30.0,
        parallel_projection: false,
        parallel_scale: 1.0,
        mirrored: false,
    }
}

/// Preparing the head for the VTK comparison view: medians over the repeats.
struct Prepare {
    /// Bricking: cutting bricks with ghost layers, their bin masks and macrocell ranges.
    brick_ms: f64,
    /// Bricking on a pool of one thread: the speed per core, whatever else the machine runs.
    brick_one_ms: f64,
    /// Classifying the bricks for the transfer function (table, brick and macrocell emptiness).
    classify_ms: f64,
    /// MB of the volume's samples, and of the bricks' stored samples (ghost layers included).
    volume_mb: f64,
    stored_mb: f64,
    threads: usize,
}

impl Prepare {
    /// Medians of `repeats` preparations of `vol` for `tf` with the default options, on the
    /// global pool and on a pool of one thread.
    fn measure(vol: &Volume, tf: &TransferFunction, repeats: usize) -> Result<Prepare> {
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
        let (mut brick, mut brick_one, mut classify, mut stored_mb) = (Vec::new(), Vec::new(), Vec::new(), 0.0);
        for _ in 0..repeats {
            let prep = sortfirst::prepare::prepare(vol, tf, &PrepareOptions::default())?;
            brick.push(ms(prep.brick_time));
            classify.push(ms(prep.classify_time));
            stored_mb = prep.bricked().size_bytes() as f64 / 1e6;
            drop(prep);
            let prep = one.install(|| sortfirst::prepare::prepare(vol, tf, &PrepareOptions::default()))?;
            brick_one.push(ms(prep.brick_time));
        }
        Ok(Prepare {
            brick_ms: median(brick),
            brick_one_ms: median(brick_one),
            classify_ms: median(classify),
            volume_mb: vol.header().data_bytes() as f64 / 1e6,
            stored_mb,
            threads: rayon::current_num_threads(),
        })
    }

    /// MB/s of stored samples (ghost layers included) when bricking takes `ms`.
    fn mb_per_s(&self, ms: f64) -> f64 {
        self.stored_mb / (ms / 1e3)
    }

    /// The sentence on the preparation against the view's frame of `view_ms`.
    fn describe(&self, view_ms: f64) -> String {
        format!(
            "Preparing the head (brick size {DEFAULT_BRICK_SIZE}; {:.1} MB of samples, {:.1} MB stored with ghost layers), median of the runs: bricking {:.1} ms on {} threads ({:.0} MB/s of stored samples, {:.0} MB/s per thread; on one thread {:.1} ms, {:.0} MB/s), {:.1} % of the VTK comparison view's {view_ms:.1} ms frame; with classifying ({:.1} ms) {:.1} %.",
            self.volume_mb,
            self.stored_mb,
            self.brick_ms,
            self.threads,
            self.mb_per_s(self.brick_ms),
            self.mb_per_s(self.brick_ms) / self.threads as f64,
            self.brick_one_ms,
            self.mb_per_s(self.brick_one_ms),
            100.0 * self.brick_ms / view_ms,
            self.classify_ms,
            100.0 * (self.brick_ms + self.classify_ms) / view_ms
        )
    }
}

struct Row {
    volume: String,
    tf: &'static str,
    ert: bool,
    culling: bool,
    ms: f64,
    msamples: f64,
    ms_per_core: f64,
    ref_ms: f64,
}

pub fn run(args: &Config) -> Result<()> {
    check_report(args.output.as_deref())?;
    if args.repeats == 0 || args.size == 0 || args.reference_size == 0 {
        bail!("--repeats, --size and --reference-size must be positive");
    }
    let load_before = machine::load_average();
    let (head, head_path) = read_head(args.head.as_deref())?;
    let n = args.phantom_dims;
    eprintln!("generating a {n}^3 Shepp–Logan phantom ...");
    let phantom = generate::generate(GeneratorKind::SheppLogan, [n, n, n], ScalarType::U8)?;
    let threads = rayon::current_num_threads();
    let tfs = transfer_functions(&BenchTf::ALL, "the benchmark's transfer functions")?;
    let mut rows = Vec::new();
    let ert_threshold = sortfirst_render::DEFAULT_ERT_THRESHOLD;
    for (vname, vol) in [("MRI head 197x233x189 u8".to_string(), &head), (format!("Shepp-Logan {n}^3 u8"), &phantom)] {
        let cam = bench_camera(vol);
        for (tname, tf) in &tfs {
            let prep = sortfirst::prepare::prepare(vol, tf, &PrepareOptions::default())?;
            let all = Visibility::all(prep.bricked().bricks().len());
            // The reference marcher, once, with early ray termination like the fast path.
            let rs = args.reference_size.min(args.size);
            let t = Instant::now();
            let rparams = ReferenceParams {
                sample_distance: prep.classifier.sample_distance(),
                unit_distance: vol.min_spacing(),
                ert_threshold,
                shading: None,
                background: [0.0; 3],
                clip: Default::default(),
            };
            reference::render(vol, tf, &cam.frame(rs, rs), &rparams);
            let ref_ms = ms(t.elapsed()) * (args.size * args.size) as f64 / (rs * rs) as f64;
            for ert in [true, false] {
                for culling in [true, false] {
                    let params = RenderParams {
                        ert_threshold: if ert { ert_threshold } else { 1.0 },
                        ..RenderParams::default()
                    };
                    let vis = if culling { &prep.visibility } else { &all };
                    let frame = cam.frame(args.size, args.size);
                    let mut times = Vec::new();
                    let mut samples = 0;
                    for _ in 0..args.repeats {
                        let t = Instant::now();
                        let (_, s) = render(prep.bricked(), vis, &prep.classifier, &frame, &params);
                        times.push(ms(t.elapsed()));
                        samples = s.samples;
                    }
                    let m = median(times);
                    let row = Row {
                        volume: vname.clone(),
                        tf: tname,
                        ert,
                        culling,
                        ms: m,
                        msamples: samples as f64 / 1e6,
                        ms_per_core: samples as f64 / 1e6 / (m / 1e3) / threads as f64,
                        ref_ms,
                    };
                    eprintln!(
                        "{:<28} {:<5} ert {:<3} culling {:<3} {:>8.1} ms  {:>7.1} Msamples/s/core  reference {:>8.0} ms  ({:.1}x)",
                        row.volume,
                        row.tf,
                        on_off(ert),
                        on_off(culling),
                        row.ms,
                        row.ms_per_core,
                        row.ref_ms,
                        row.ref_ms / row.ms
                    );
                    rows.push(row);
                }
            }
        }
    }
    // Preparing the head, against the VTK comparison view's frame of this run.
    let high = &tfs[1].1;
    let prepare = Prepare::measure(&head, high, args.repeats)?;
    if let Some(view) = vtk_view(&rows) {
        eprintln!("{}", prepare.describe(view.ms));
    }
    // Brick sizes on the VTK comparison view.
    let cam = bench_camera(&head);
    let mut brick_rows = Vec::new();
    for &bs in &args.brick_sizes {
        let prep =
            sortfirst::prepare::prepare(&head, high, &PrepareOptions { brick_size: bs, ..PrepareOptions::default() })?;
        let frame = cam.frame(args.size, args.size);
        let times: Vec<f64> = (0..args.repeats)
            .map(|_| {
                let t = Instant::now();
                render(prep.bricked(), &prep.visibility, &prep.classifier, &frame, &RenderParams::default());
                ms(t.elapsed())
            })
            .collect();
        let m = median(times);
        eprintln!(
            "brick size {bs:>3}: {m:.1} ms ({} of {} bricks non-empty)",
            prep.visibility.n_nonempty(),
            prep.bricked().bricks().len()
        );
        brick_rows.push((bs, m, prep.visibility.n_nonempty(), prep.bricked().bricks().len()));
    }
    let load = (load_before, machine::load_average());
    let report = report(args, &rows, &prepare, &brick_rows, &head_path, &load);
    println!("{report}");
    if let Some(p) = &args.output {
        write_text(p, &report)?;
    }
    Ok(())
}

fn on_off(b: bool) -> &'static str {
    if b {
        "on"
    } else {
        "off"
    }
}

/// The row of the VTK comparison view: the head, high TF, ERT and culling on.
fn vtk_view(rows: &[Row]) -> Option<&Row> {
    rows.iter().find(|r| r.volume.starts_with("MRI") && r.tf == "high" && r.ert && r.culling)
}

/// VTK 9.7's fixed-point ray cast mapper on this view, measured on the same kind of machine.
const VTK_MS: f64 = 730.0;

fn report(
    args: &Config,
    rows: &[Row],
    prepare: &Prepare,
    bricks: &[(usize, f64, usize, usize)],
    head: &Path,
    load: &(String, String),
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# `sortfirst bench render`\n");
    let _ =
        writeln!(s, "Machine: {}; load average {} at the start, {} at the end.  ", machine::describe(), load.0, load.1);
    let _ = writeln!(
        s,
        "Command: `sortfirst bench render --size {} --repeats {} --reference-size {} --phantom-dims {}` (head: `{}`); median of {} runs, brick size {DEFAULT_BRICK_SIZE}, sample distance 0.5, ERT threshold {}.\n",
        args.size,
        args.repeats,
        args.reference_size,
        args.phantom_dims,
        head.display(),
        args.repeats,
        sortfirst_render::DEFAULT_ERT_THRESHOLD
    );
    if args.reference_size < args.size {
        let _ = writeln!(
            s,
            "The reference marcher rendered at {0}x{0} once per volume and TF (ERT on); its time is scaled to {1}x{1} by pixel count.\n",
            args.reference_size,
            args.size
        );
    }
    let _ = writeln!(s, "| volume | TF | ERT | culling | ms/frame | M samples | M samples/s/core | reference ms | speed-up vs reference |");
    let _ = writeln!(s, "|---|---|---|---|---:|---:|---:|---:|---:|");
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.0} | {:.1}x |",
            r.volume,
            r.tf,
            on_off(r.ert),
            on_off(r.culling),
            r.ms,
            r.msamples,
            r.ms_per_core,
            r.ref_ms,
            r.ref_ms / r.ms
        );
    }
    if let Some(v) = vtk_view(rows) {
        let _ = writeln!(
            s,
            "\nThe VTK comparison view (head, high TF, ERT and culling on): {:.1} ms against VTK 9.7 `vtkFixedPointVolumeRayCastMapper`'s {VTK_MS:.0} ms: {:.1}x faster.",
            v.ms,
            VTK_MS / v.ms
        );
        let _ = writeln!(s, "\n{}", prepare.describe(v.ms));
    }
    let _ = writeln!(s, "\n| brick size | ms/frame (head, high TF) | non-empty bricks |\n|---:|---:|---:|");
    for (bs, m, ne, n) in bricks {
        let _ = writeln!(s, "| {bs} | {m:.1} | {ne} / {n} |");
    }
    s
}
