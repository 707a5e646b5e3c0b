//! The benchmarks of sortfirst (`sortfirst bench ...`): each measures its configurations side
//! by side in one run and prints ratios with the absolute numbers and the machine, as a
//! Markdown report (on standard output, and with `output` into a file, SVG plots beside it).
//!
//! Each benchmark is a module with a typed `Config` (what is measured: the volume, image
//! sizes, unit counts, transfer functions, frames, repeats, the report) and `run(&Config)`.
//! A config's fields are the flags of its subcommand (each derives [`clap::Args`]), so the
//! command line's `sortfirst bench NAME ...` is [`BenchCommand`] handed to [`run`]. The runs
//! inside are configured with the library's own types ([`sortfirst::SortFirst`],
//! [`sortfirst::Units`], [`sortfirst::View`], [`sortfirst::SortLastOptions`], the shadowed
//! slicer's parameters), never with flags.
//!
//! ```no_run
//! use sortfirst_bench::{render, BenchCommand};
//!
//! # fn main() -> anyhow::Result<()> {
//! let config = render::Config {
//!     head: Some("mni152_t1_1mm.nii.gz".into()),
//!     phantom_dims: 64,
//!     size: 128,
//!     repeats: 1,
//!     reference_size: 32,
//!     brick_sizes: vec![32],
//!     output: Some("bench-render.md".into()),
//! };
//! sortfirst_bench::run(&BenchCommand::Render(config))?;
//! # Ok(())
//! # }
//! ```
//!
//! Beside them: [`flags`], the parsers of flag values that the command line's other commands
//! share with the benchmarks, and [`output`], the output rules and the report writers.

pub mod balance;
pub mod caching;
pub mod culling;
pub mod fit;
pub mod flags;
pub mod lod;
mod machine;
pub mod output;
mod plot;
pub mod render;
pub mod runs;
pub mod scaling;
pub mod shadows;
pub mod store;
mod subjects;

pub use subjects::{exploration, exploration_path, BenchTf, UpsampledHead};

use anyhow::Result;
use clap::Subcommand;
use std::path::Path;
use std::time::Duration;

/// The benchmarks, as the subcommands of `sortfirst bench`.
#[derive(Subcommand, Clone, Debug)]
pub enum BenchCommand {
    /// Ray-caster speed: the MRI head and a 512³ Shepp–Logan, low/high opacity, ERT and culling
    /// on and off, against the reference marcher.
    Render(render::Config),
    /// Load-balance quality (Table 2) and overhead: cost- against performance-based balancing
    /// over an exploration path at several frame skips; balancing time and bytes per frame.
    Balance(balance::Config),
    /// LRU against proximity caching (Table 1): frames whose cache misses exceed a threshold.
    Caching(caching::Config),
    /// Sort-first against sort-last for 1 to 32 units (Figs. 9, 10, 11, 15): per-stage times
    /// and frame times projected for gigabit, SDR and DDR InfiniBand.
    Scaling(scaling::Config),
    /// Occlusion culling (§6.3): speedup against the number of chunks tested, and the overhead
    /// where nothing is occluded.
    Culling(culling::Config),
    /// Shadowed rendering on the hybrid partition (Fig. 12), with and without the per-piece
    /// cost term.
    Shadows(shadows::Config),
    /// The brick store's data path: convert speed, and brick loads from chunk and shell
    /// against loads assembled from neighbouring chunks, warm and cold page cache.
    Store(store::Config),
    /// Levels of detail from a multiscale store: the cold first frame, PSNR against the finest
    /// level, and loads along a rotation, for several `--lod-error` values.
    Lod(lod::Config),
}

/// Runs one benchmark.
pub fn run(cmd: &BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Render(c) => render::run(c),
        BenchCommand::Balance(c) => balance::run(c),
        BenchCommand::Caching(c) => caching::run(c),
        BenchCommand::Scaling(c) => scaling::run(c),
        BenchCommand::Culling(c) => culling::run(c),
        BenchCommand::Shadows(c) => shadows::run(c),
        BenchCommand::Store(c) => store::run(c),
        BenchCommand::Lod(c) => lod::run(c),
    }
}

/// Checks a benchmark's report path (`--output`) before any work is done.
fn check_report(path: Option<&Path>) -> Result<()> {
    match path {
        Some(p) => output::check_outputs(&[("--output", p, output::Kind::Text)]),
        None => Ok(()),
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

/// Milliseconds of a duration, for reports.
pub fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}
