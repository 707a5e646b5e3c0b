//! `sortfirst`: the command-line tool of the sortfirst volume renderer.

mod cluster_run;
mod cmd;
mod mode;
mod output;
mod pipeline;
mod shadow_run;
mod sortlast_run;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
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
    /// Explore a volume in the browser: serves a page rendered here on sort-first units.
    View(cmd::view::ViewArgs),
    /// Benchmarks (they print ratios measured side by side in one run).
    #[command(subcommand)]
    Bench(sortfirst_bench::BenchCommand),
}

fn main() -> ExitCode {
    // Piping output into `head` and the like ends the process quietly, as for other Unix tools,
    // instead of a panic on the broken pipe.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    #[cfg(unix)]
    remove_temporaries_on_signals();
    let matches = Cli::command().get_matches();
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    let result = run(cli, &matches);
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

fn run(cli: Cli, matches: &clap::ArgMatches) -> anyhow::Result<()> {
    check_simd()?;
    if let Some(n) = cli.threads {
        if n == 0 {
            anyhow::bail!("--threads must be at least 1");
        }
        pipeline::check_thread_count("--threads", n)?;
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .map_err(|e| anyhow::anyhow!("cannot start {n} threads: {e}"))?;
    }
    match cli.command {
        Command::Demo(a) => cmd::demo::run(a, command_matches(matches, "demo")),
        Command::Generate(a) => cmd::generate::run(a),
        Command::Convert(a) => cmd::convert::run(a),
        Command::Info(a) => cmd::info::run(a),
        Command::Render(a) => cmd::render::run(a, command_matches(matches, "render")),
        Command::Animate(a) => cmd::animate::run(a, command_matches(matches, "animate")),
        Command::Path(a) => cmd::path::run(a),
        Command::View(a) => cmd::view::run(a, command_matches(matches, "view")),
        Command::Bench(b) => sortfirst_bench::run(&b),
    }
}

/// Refuses a `SORTFIRST_SIMD` that names no kernel, or one this CPU cannot run, before any
/// work starts (the ray caster would otherwise panic on its first frame).
fn check_simd() -> anyhow::Result<()> {
    use sortfirst_render::SimdMode;
    let name = SimdMode::ENV;
    let value = match std::env::var(name) {
        Ok(v) => Some(v),
        Err(std::env::VarError::NotPresent) => None,
        Err(std::env::VarError::NotUnicode(v)) => anyhow::bail!("{name}={v:?} is not valid Unicode"),
    };
    let mode = SimdMode::from_env_value(value.as_deref()).ok_or_else(|| {
        anyhow::anyhow!("{name}={:?} is not a ray-caster kernel: use auto, scalar or avx2", value.unwrap_or_default())
    })?;
    if mode.kernel().is_none() {
        anyhow::bail!(
            "{name}={}: this CPU lacks the instructions of that kernel (AVX2, FMA, BMI1/2, LZCNT, POPCNT); use auto or scalar",
            mode.name()
        );
    }
    Ok(())
}

/// On SIGINT, SIGTERM or SIGHUP: removes every temporary file and directory of the process
/// (`sortfirst_volume::output`), then ends of that signal as if it were not handled (so the
/// shell and mpirun see how it ended). The signals are blocked in every thread (threads
/// started later inherit the mask) and taken by one thread with `sigwait`, so the clean-up
/// runs as ordinary code, not in a signal handler.
#[cfg(unix)]
fn remove_temporaries_on_signals() {
    // SAFETY: plain libc signal-mask calls on a zeroed, then initialised, sigset_t.
    let set = unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
            libc::sigaddset(&mut set, sig);
        }
        libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
        set
    };
    std::thread::spawn(move || {
        let mut sig: libc::c_int = 0;
        // SAFETY: waits on the initialised set; then restores the default action of the
        // signal, unblocks it in this thread only and raises it, which ends the process.
        unsafe {
            if libc::sigwait(&set, &mut sig) != 0 {
                return;
            }
            sortfirst_volume::output::remove_temporaries(true);
            libc::signal(sig, libc::SIG_DFL);
            let mut one: libc::sigset_t = std::mem::zeroed();
            libc::sigemptyset(&mut one);
            libc::sigaddset(&mut one, sig);
            libc::pthread_sigmask(libc::SIG_UNBLOCK, &one, std::ptr::null_mut());
            libc::raise(sig);
        }
    });
}

/// The matches of subcommand `name` (the one that runs).
fn command_matches<'a>(matches: &'a clap::ArgMatches, name: &str) -> &'a clap::ArgMatches {
    matches.subcommand_matches(name).expect("the subcommand that runs has matches")
}
