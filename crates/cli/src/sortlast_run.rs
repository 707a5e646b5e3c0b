//! Sort-last frames from the command line (`--distribution sort-last`, `--composite`, `--rle`):
//! the baseline the paper compares sort-first against (§6.4).

use crate::cluster_run::ClusterArgs;
use crate::pipeline::{check_frame_memory, Prepared};
use anyhow::{Context, Result};
use sortfirst_cluster::{run_units, ClusterError};
use sortfirst_comm::NetworkChoice;
use sortfirst_render::RenderParams;
use sortfirst_scene::Camera;
use sortfirst_sortlast::{
    render_frame_sort_last, sort_last_frame_bytes, SortLastError, SortLastOptions, SortLastOutput, SortLastScene,
    SortLastState,
};
use std::sync::Mutex;

/// Renders `cameras` sort-last on `n` units; `sink` receives each frame (with its index) at the
/// display unit. `prep` holds the volume in memory ([`crate::pipeline::open_in_memory`]).
pub fn run_sort_last(
    prep: &Prepared,
    params: RenderParams,
    (width, height): (usize, usize),
    cameras: &[Camera],
    args: &ClusterArgs,
    n: usize,
    sink: impl FnMut(usize, SortLastOutput) -> Result<()> + Send,
) -> Result<()> {
    let scene = SortLastScene {
        volume: prep.bricked(),
        visibility: &prep.visibility,
        classifier: &prep.classifier,
        params,
        width,
        height,
    };
    let opts = SortLastOptions { method: args.composite, rle: args.rle };
    let bytes = sort_last_frame_bytes(width, height, args.units_here(n));
    check_frame_memory((width, height), n, "sort-last", bytes)?;
    let sink = Mutex::new(sink);
    run_units(args.cluster, n, |comm| {
        let state = SortLastState::new(&scene, comm.size(), comm.rank()).map_err(sort_last_error)?;
        for (i, cam) in cameras.iter().enumerate() {
            if let Some(out) = render_frame_sort_last(comm, &scene, &state, cam, &opts).map_err(sort_last_error)? {
                let mut sink = sink.lock().expect("sink lock");
                (*sink)(i, out).map_err(|e| ClusterError::Sink(format!("{e:#}")))?;
            }
        }
        Ok(())
    })
    .with_context(|| format!("sort-last on {n} units ({} backend, {})", args.cluster, args.composite))
}

fn sort_last_error(e: SortLastError) -> ClusterError {
    match e {
        SortLastError::Comm(c) => ClusterError::Comm(c),
        e => ClusterError::Config(format!("sort-last frame: {e}")),
    }
}

/// Prints the per-unit table of a sort-last frame.
pub fn print_sort_last_table(out: &SortLastOutput, network: &NetworkChoice) {
    let r = &out.report;
    println!(
        "{:>4} {:>22} {:>8} {:>10} {:>9} {:>9} {:>11} {:>9}",
        "unit", "bbox (x,y,w,h)", "bricks", "render ms", "comp ms", "msgs", "comp bytes", "gather B"
    );
    for u in &r.units {
        println!(
            "{:>4} {:>22} {:>8} {:>10.1} {:>9.2} {:>9} {:>11} {:>9}",
            u.rank,
            format!("{},{},{},{}", u.bbox[0], u.bbox[1], u.bbox[2], u.bbox[3]),
            u.bricks_held,
            u.render_ms,
            u.composite_ms,
            u.composite_messages_sent,
            u.composite_bytes_sent,
            u.gather_bytes
        );
    }
    let (slow, fast) = r.render_spread();
    println!(
        "sort-last ({}{}): {:.1} ms measured at the display unit; render slowest {slow:.1} ms, fastest {fast:.1} ms",
        r.method,
        if r.rle { ", RLE" } else { "" },
        r.wall_ms
    );
    if let Some(net) = network.model() {
        println!(
            "modelled on {}: frame {:.1} ms (compositing {:.2} ms, final gather {:.2} ms)",
            net.name,
            r.modelled_ms(net),
            r.modelled_composite_ms(net),
            r.modelled_gather_ms(net)
        );
    }
}
