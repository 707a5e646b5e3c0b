//! `sortfirst`: the command-line tool of the sortfirst volume renderer.

mod cluster_run;
mod cmd;
mod output;
mod pipeline;
mod shadow_run;
mod sortlast_run;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "sortfirst", version, about = "Sort-first parallel direct volume rendering")]
struct Cli {
    /// Worker threads (default: all cores).
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate a data set, render it, write PNGs and print the timings (no download needed).
    Demo(cmd::demo::DemoArgs),
    /// Write a deterministic test volume of any size.
    Generate(cmd::generate::GenerateArgs),
    /// Convert a volume (or stream a generated one) into the bricked Zarr store.
    Convert(cmd::convert::ConvertArgs),
    /// Describe a volume: dims, type, spacing, value range, histogram, brick statistics.
    Info(cmd::info::InfoArgs),
    /// Render one image of a volume (on sort-first units with --units N).
    Render(cmd::render::RenderArgs),
    /// Render an animation on sort-first units: PNG frames and per-unit statistics.
    Animate(cmd::animate::AnimateArgs),
    /// Write a camera path (an exploration or an orbit) for `animate --path`.
    Path(cmd::path::PathArgs),
    /// Benchmarks (they print ratios measured side by side in one run).
    #[command(subcommand)]
    Bench(cmd::bench::BenchCommand),
}

fn main() -> ExitCode {
    // Piping output into `head` and the like ends the process quietly, as for other Unix tools,
    // instead of a panic on the broken pipe.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    if let Some(n) = cli.threads {
        if let Err(e) = rayon::ThreadPoolBuilder::new().num_threads(n).build_global() {
            eprintln!("error: cannot start {n} threads: {e}");
            return ExitCode::FAILURE;
        }
    }
    let result = match cli.command {
        Command::Demo(a) => cmd::demo::run(a),
        Command::Generate(a) => cmd::generate::run(a),
        Command::Convert(a) => cmd::convert::run(a),
        Command::Info(a) => cmd::info::run(a),
        Command::Render(a) => cmd::render::run(a),
        Command::Animate(a) => cmd::animate::run(a),
        Command::Path(a) => cmd::path::run(a),
        Command::Bench(b) => cmd::bench::run(b),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::FAILURE
        }
    }
}
