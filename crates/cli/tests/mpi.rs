//! The MPI backend end to end: `mpirun -np 4 sortfirst render ... --cluster mpi` gives the same
//! image as the single-process render, for every balancer; a wrong rank count is a clear error
//! on every rank, never a hang. Built only with `--features mpi`; fails (does not skip) when
//! `mpirun` is missing.
#![cfg(feature = "mpi")]

mod common;
use common::*;
use std::process::Command;
use std::time::{Duration, Instant};

fn mpirun(np: usize, args: &[&str]) -> std::process::Output {
    let which = Command::new("sh").args(["-c", "command -v mpirun"]).output().expect("sh");
    assert!(
        which.status.success(),
        "mpirun not found: install openmpi-bin (apt-get install openmpi-bin libopenmpi-dev)"
    );
    let t = Instant::now();
    let out = Command::new("mpirun")
        .args(["--allow-run-as-root", "--oversubscribe", "-np", &np.to_string(), env!("CARGO_BIN_EXE_sortfirst")])
        .args(args)
        .output()
        .expect("run mpirun");
    assert!(t.elapsed() < Duration::from_secs(120), "mpirun took {:?}", t.elapsed());
    out
}

#[test]
fn four_mpi_ranks_equal_the_plain_render() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let one = dir.path().join("one.png");
    run_ok(&["render", &vol, "--tf", "cloud", "--size", "90x70", "-o", one.to_str().unwrap()]);
    let want = png_pixels(&one).2;
    for balance in ["cost", "performance", "static"] {
        let p = dir.path().join(format!("mpi-{balance}.png"));
        let args = [
            "render",
            &vol,
            "--tf",
            "cloud",
            "--size",
            "90x70",
            "-o",
            p.to_str().unwrap(),
            "--units",
            "4",
            "--cluster",
            "mpi",
            "--balance",
            balance,
        ];
        let out = mpirun(4, &args);
        assert_ok(&out, &args);
        assert_eq!(png_pixels(&p).2, want, "{balance}");
    }
}

#[test]
fn a_wrong_rank_count_fails_on_every_rank_with_its_reason() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let p = dir.path().join("x.png");
    let out = mpirun(
        3,
        &[
            "render",
            &vol,
            "--tf",
            "cloud",
            "--size",
            "32x32",
            "-o",
            p.to_str().unwrap(),
            "--units",
            "4",
            "--cluster",
            "mpi",
        ],
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--units 4 but mpirun started 3 ranks"), "{err}");
    assert!(!p.exists());
}
