//! Running frames on a cluster of render units from the command line: the shared flags
//! (`--units`, `--cluster`, `--balance`, `--network`, `--show-partition`), the run itself, and
//! the per-unit table of the stages.

use crate::pipeline::Prepared;
use anyhow::{Context, Result};
use clap::Args;
use sortfirst_balance::{Balancer, DEFAULT_COST_FACTOR};
use sortfirst_cluster::image_gather::draw_partition;
use sortfirst_cluster::{render_frame, run_units, Backend, FrameOptions, FrameOutput, FrameReport, Scene, UnitState};
use sortfirst_comm::NetworkChoice;
use sortfirst_render::RenderParams;
use sortfirst_scene::Camera;
use std::sync::Mutex;

#[derive(Args, Clone)]
pub struct ClusterArgs {
    /// Render units sharing the screen (sort-first).
    #[arg(long)]
    pub units: Option<usize>,
    /// threads (units run concurrently), sequential (units take turns, each timed alone: a
    /// virtual cluster), or mpi (one unit per rank under mpirun; needs the `mpi` build).
    #[arg(long, default_value = "threads")]
    pub cluster: Backend,
    /// cost (per-pixel ray length in non-empty bricks, staged SAT), performance (previous
    /// frame's unit times), or static (uniform mesh).
    #[arg(long, default_value = "cost")]
    pub balance: Balancer,
    /// Pixels per cost cell along each axis.
    #[arg(long, default_value_t = DEFAULT_COST_FACTOR)]
    pub cost_factor: usize,
    /// Network to price communication with: gigabit, sdr, ddr, or measured.
    #[arg(long, default_value = "gigabit")]
    pub network: NetworkChoice,
    /// Draw the screen partition over the image.
    #[arg(long)]
    pub show_partition: bool,
}

/// Whether this process shows results: always, except MPI ranks other than 0.
pub fn is_display_rank() -> bool {
    sortfirst_comm::mpi_rank_and_size().is_none_or(|(rank, _)| rank == 0)
}

/// Renders `cameras` on `n` units; `sink` receives each frame's output at the display unit,
/// with the partition drawn when asked.
pub fn run_frames(
    prep: &Prepared,
    params: RenderParams,
    (width, height): (usize, usize),
    cameras: &[Camera],
    args: &ClusterArgs,
    n: usize,
    sink: impl FnMut(FrameOutput) -> Result<()> + Send,
) -> Result<()> {
    let scene = Scene {
        volume: &prep.bricked,
        visibility: &prep.visibility,
        classifier: &prep.classifier,
        params,
        width,
        height,
    };
    let opts = FrameOptions { balancer: args.balance, cost_factor: args.cost_factor };
    let sink = Mutex::new(sink);
    let show = args.show_partition;
    run_units(args.cluster, n, |comm| {
        let mut state = UnitState::new(comm.size(), width, height);
        for cam in cameras {
            if let Some(mut out) = render_frame(comm, &scene, cam, &mut state, &opts)? {
                if show {
                    draw_partition(&mut out.image, width, &out.partition);
                }
                let mut sink = sink.lock().expect("sink lock");
                (*sink)(out).map_err(|e| sortfirst_cluster::ClusterError::Sink(format!("{e:#}")))?;
            }
        }
        Ok(())
    })
    .with_context(|| format!("running {n} units on the {} backend", args.cluster))
}

/// Prints the per-unit table of one frame's stages.
pub fn print_unit_table(report: &FrameReport, network: &NetworkChoice) {
    println!(
        "{:>4} {:>22} {:>9} {:>9} {:>12} {:>10} {:>9} {:>9} {:>10} {:>9}",
        "unit",
        "region (x,y,w,h)",
        "bal ms",
        "bal B",
        "bricks",
        "loaded",
        "load ms",
        "render ms",
        "gather B",
        "gath ms"
    );
    for u in &report.units {
        println!(
            "{:>4} {:>22} {:>9.2} {:>9} {:>12} {:>10} {:>9.2} {:>9.1} {:>10} {:>9.2}",
            u.rank,
            format!("{},{},{},{}", u.region[0], u.region[1], u.region[2], u.region[3]),
            u.balance_ms,
            u.balance_stage1_bytes + u.balance_stage2_bytes,
            u.bricks_needed,
            format!("{} ({})", u.bricks_loaded, sortfirst_volume::memory::human_bytes(u.bytes_loaded)),
            u.load_ms,
            u.render_ms,
            u.gather_bytes,
            u.gather_ms
        );
    }
    let (slow, fast) = report.render_spread();
    let moved: usize = report.units.iter().map(|u| u.balance_stage1_bytes + u.balance_stage2_bytes).sum();
    print!(
        "frame {}: {:.1} ms measured at the display unit; render slowest {slow:.1} ms, fastest {fast:.1} ms",
        report.frame, report.wall_ms
    );
    if report.full_sat_bytes > 0 {
        print!("; balancing moved {moved} B (the whole SAT: {} B)", report.full_sat_bytes);
    }
    println!();
    if let Some(net) = network.model() {
        println!(
            "modelled on {}: frame {:.1} ms (balance {:.2} ms)",
            net.name,
            report.modelled_ms(net),
            report.modelled_balance_ms(net)
        );
    }
}
