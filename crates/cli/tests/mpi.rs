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
fn three_mpi_ranks_run_sort_last_shadows_and_a_store_within_a_budget() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let store = dir.path().join("v.zarr");
    run_ok(&["convert", &vol, "-o", store.to_str().unwrap(), "--brick-size", "8"]);
    let png = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let base = |input: &str, out: &str| -> Vec<String> {
        ["render", input, "--tf", "cloud", "--size", "72x60", "--ert", "1", "--brick-size", "8", "-o", out]
            .map(String::from)
            .to_vec()
    };
    run_ok(&base(&vol, &png("one.png")).iter().map(String::as_str).collect::<Vec<_>>());
    let want = png_pixels(std::path::Path::new(&png("one.png"))).2;
    let mut shadow_one = base(&vol, &png("shadow-one.png"));
    shadow_one.extend(["--shadows", "--light", "dir:0.3,-1,-0.4"].map(String::from));
    run_ok(&shadow_one.iter().map(String::as_str).collect::<Vec<_>>());
    let shadow_want = png_pixels(std::path::Path::new(&png("shadow-one.png"))).2;
    let runs: [(&str, &[&str], &[u8], u8); 4] = [
        (&vol, &["--distribution", "sort-last"], &want, 1),
        (&vol, &["--distribution", "sort-last", "--composite", "binary-swap", "--rle"], &want, 1),
        (store.to_str().unwrap(), &["--unit-memory", "24KiB", "--occlusion-culling", "on"], &want, 0),
        (&vol, &["--shadows", "--light", "dir:0.3,-1,-0.4"], &shadow_want, 1),
    ];
    for (i, (input, extra, expected, tol)) in runs.into_iter().enumerate() {
        let out_png = png(&format!("mpi{i}.png"));
        let mut args = base(input, &out_png);
        args.extend(["--units", "3", "--cluster", "mpi"].map(String::from));
        args.extend(extra.iter().map(|s| s.to_string()));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = mpirun(3, &args);
        assert_ok(&out, &args);
        let got = png_pixels(std::path::Path::new(&out_png)).2;
        let diff = got.iter().zip(expected).map(|(a, b)| a.abs_diff(*b)).max().unwrap();
        assert!(diff <= tol, "{extra:?}: differs by {diff}/255 from the single-process image");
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
