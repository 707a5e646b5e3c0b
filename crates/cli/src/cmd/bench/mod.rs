//! `sortfirst bench ...`: benchmarks that measure side by side in one run and print ratios with
//! the absolute numbers and the machine.

pub mod balance;
pub mod caching;
pub mod machine;
pub mod plot;
pub mod render;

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
}

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Render(a) => render::run(a),
        BenchCommand::Balance(a) => balance::run_bench(a),
        BenchCommand::Caching(a) => caching::run(a),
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
