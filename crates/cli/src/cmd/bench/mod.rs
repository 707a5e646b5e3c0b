//! `sortfirst bench ...`: benchmarks that measure side by side in one run and print ratios with
//! the absolute numbers and the machine.

pub mod balance;
pub mod caching;
pub mod culling;
pub mod machine;
pub mod plot;
pub mod render;
pub mod scaling;
pub mod shadows;

use crate::output::{check_outputs, Kind};
use anyhow::Result;
use clap::Subcommand;

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Ray-caster speed: the MRI head and a 512³ Shepp–Logan, low/high opacity, ERT and culling
    /// on and off, against the reference marcher.
    Render(render::BenchRenderArgs),
    /// Load-balance quality (Table 2) and overhead: cost- against performance-based balancing
    /// over an exploration path at several frame skips; balancing time and bytes per frame.
    Balance(balance::BenchBalanceArgs),
    /// LRU against proximity caching (Table 1): frames whose cache misses exceed a threshold.
    Caching(caching::BenchCachingArgs),
    /// Sort-first against sort-last for 1 to 32 units (Figs. 9, 10, 11, 15): per-stage times
    /// and frame times projected for gigabit, SDR and DDR InfiniBand.
    Scaling(scaling::BenchScalingArgs),
    /// Occlusion culling (§6.3): speedup against the number of chunks tested, and the overhead
    /// where nothing is occluded.
    Culling(culling::BenchCullingArgs),
    /// Shadowed rendering on the hybrid partition (Fig. 12), with and without the per-piece
    /// cost term.
    Shadows(shadows::BenchShadowsArgs),
}

pub fn run(cmd: BenchCommand) -> Result<()> {
    let report = match &cmd {
        BenchCommand::Render(a) => &a.output,
        BenchCommand::Balance(a) => &a.output,
        BenchCommand::Caching(a) => &a.output,
        BenchCommand::Scaling(a) => &a.output,
        BenchCommand::Culling(a) => &a.output,
        BenchCommand::Shadows(a) => &a.output,
    };
    if let Some(p) = report {
        check_outputs(&[("--output", p, Kind::Text)])?;
    }
    match cmd {
        BenchCommand::Render(a) => render::run(a),
        BenchCommand::Balance(a) => balance::run_bench(a),
        BenchCommand::Caching(a) => caching::run(a),
        BenchCommand::Scaling(a) => scaling::run(a),
        BenchCommand::Culling(a) => culling::run(a),
        BenchCommand::Shadows(a) => shadows::run(a),
    }
}

/// The median of repeated timings (ms).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}
