//! Runs the MPI examples under `mpirun` (feature `mpi` only). Without
//! `mpirun` on `PATH` these tests fail: with the feature on, the MPI backend
//! must really be tested.
//!
//! The example binaries are located next to this test's executable
//! (`target/<profile>/examples/`); `cargo test -p sortfirst-comm --features
//! mpi` builds them (a `--test mpi` filter alone does not).
#![cfg(feature = "mpi")]

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::thread;
use std::time::{Duration, Instant};

const RANKS: usize = 4;

fn mpirun() -> PathBuf {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path).map(|dir| dir.join("mpirun")).find(|p| p.is_file()).unwrap_or_else(|| {
        panic!(
            "mpirun not found on PATH, but the `mpi` feature is on: install Open MPI \
                 (apt-get install openmpi-bin libopenmpi-dev) or test without the feature"
        )
    })
}

fn example(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/mpi-<hash> -> target/<profile>/examples/<name>
    let profile_dir = exe.parent().and_then(Path::parent).expect("test executable lives in target/<profile>/deps");
    let bin = profile_dir.join("examples").join(name);
    assert!(
        bin.is_file(),
        "example binary {} not found: build it with `cargo test -p sortfirst-comm --features mpi` \
         (or `cargo build -p sortfirst-comm --features mpi --examples`)",
        bin.display()
    );
    bin
}

struct Run {
    success: bool,
    code: Option<i32>,
    output: String,
    elapsed: Duration,
}

/// `mpirun -np <ranks> <bin> <args>`, killed (and failed) after `limit`.
fn mpirun_np(ranks: usize, bin: &Path, args: &[&str], limit: Duration) -> Run {
    let start = Instant::now();
    let mut child = Command::new(mpirun())
        .args(["--allow-run-as-root", "--oversubscribe", "-np", &ranks.to_string()])
        .arg(bin)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start mpirun");
    let mut readers = Vec::new();
    for mut pipe in
        [Box::new(child.stdout.take().unwrap()) as Box<dyn Read + Send>, Box::new(child.stderr.take().unwrap())]
    {
        readers.push(thread::spawn(move || {
            let mut s = String::new();
            let _ = pipe.read_to_string(&mut s);
            s
        }));
    }
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait for mpirun") {
            break status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            let output: String = readers.into_iter().map(|r| r.join().unwrap()).collect();
            panic!("mpirun {} {args:?} hung: killed after {limit:?}; output:\n{output}", bin.display());
        }
        thread::sleep(Duration::from_millis(50));
    };
    let elapsed = start.elapsed();
    let output = readers.into_iter().map(|r| r.join().unwrap()).collect();
    Run { success: status.success(), code: status.code(), output, elapsed }
}

#[test]
fn selftest_passes_under_mpirun() {
    let bin = example("mpi_selftest");
    for ranks in [RANKS, 3] {
        let run = mpirun_np(ranks, &bin, &[], Duration::from_secs(120));
        assert!(run.success, "mpi_selftest on {ranks} ranks failed ({:?}):\n{}", run.code, run.output);
        for r in 0..ranks {
            let line = format!("rank {r} of {ranks}: mpi selftest passed");
            assert!(run.output.contains(&line), "missing {line:?} in:\n{}", run.output);
        }
    }
}

fn failtest(mode: &str) -> Run {
    let run = mpirun_np(RANKS, &example("mpi_failtest"), &[mode], Duration::from_secs(60));
    assert!(!run.success, "mode {mode}: mpirun succeeded although rank 2 failed:\n{}", run.output);
    assert!(run.elapsed < Duration::from_secs(60), "mode {mode}: took {:?}", run.elapsed);
    run
}

fn every_rank_names_rank_2(mode: &str, message: &str) {
    let run = failtest(mode);
    for r in 0..RANKS {
        // Printed by run_mpi on every rank before any rank exits.
        let line = format!("sortfirst-comm: rank {r} of {RANKS}: unit 2 failed: {message}");
        assert!(run.output.contains(&line), "mode {mode}: missing {line:?} in:\n{}", run.output);
    }
}

#[test]
fn a_failure_agreed_on_is_reported_by_every_rank() {
    every_rank_names_rank_2("agree", "rank 2 could not load its data (on purpose)");
}

#[test]
fn a_returned_error_is_reported_by_every_rank() {
    every_rank_names_rank_2("return", "rank 2 fails on purpose");
}

#[test]
fn a_failed_rank_that_others_wait_for_aborts_the_job() {
    let run = failtest("stuck");
    assert!(run.output.contains("rank 2 of 4 failed: rank 2 fails on purpose before the all-gather"), "{}", run.output);
}

#[test]
fn a_panic_aborts_the_job() {
    let run = failtest("panic");
    assert!(run.output.contains("rank 2 of 4 panicked: rank 2 panics on purpose"), "{}", run.output);
}
