//! DICOM input on the command line: `info` lists the series, `--series` picks one, and a series
//! renders bit for bit as the same samples written as NRRD with the same spacing.

// Helpers shared by several test crates; this one uses part of each.
#[allow(dead_code)]
mod common;
#[allow(dead_code)]
#[path = "../../volume/tests/dicom_writer/mod.rs"]
mod dicom_writer;

use common::*;
use dicom_writer::{Series, Syntax};
use sortfirst_volume::{formats, ScalarType, ValueScale, Volume, VolumeHeader, VoxelData};

/// A 40×36×32 sphere-like CT series, oblique to nothing but flipped along x (LPS).
fn series(uid: &str, number: i32) -> Series {
    let mut s = Series::regular(
        uid,
        number,
        [40, 36, 32],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [1.5, 1.25],
        [10.0, -20.0, 5.0],
        2.0,
        |i, j, k| {
            let d = |v: usize, n: usize| (v as f64 - n as f64 / 2.0) / (n as f64 / 2.0);
            let r = (d(i, 40).powi(2) + d(j, 36).powi(2) + d(k, 32).powi(2)).sqrt();
            (255.0 * (1.0 - r).max(0.0)) as i16
        },
    );
    (s.slope, s.intercept) = (1.0, 0.0);
    s
}

#[test]
fn a_dicom_series_renders_as_its_samples_in_nrrd_and_info_lists_series() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let ct = series("1.2.3.501", 2);
    ct.write(&dir.path().join("ct"), |k| Syntax::ALL[k % Syntax::ALL.len()]);
    let header = VolumeHeader {
        dims: [40, 36, 32],
        spacing: [1.25, 1.5, 2.0],
        origin: [0.0; 3],
        scalar_type: ScalarType::I16,
        value_scale: ValueScale::default(),
        affine: None,
    };
    formats::write_volume(
        dir.path().join("ct.nrrd").as_path(),
        &Volume::new(&header, VoxelData::I16(ct.samples.clone())).unwrap(),
    )
    .unwrap();

    let render = |input: &str, extra: &[&str], out: &str| {
        let mut args = vec!["render", input, "--tf", "cloud", "--size", "64x48", "-o", out];
        args.extend_from_slice(extra);
        run_ok(&args);
        png_pixels(out.as_ref()).2
    };
    let want = render(&p("ct.nrrd"), &[], &p("nrrd.png"));
    assert!(want.iter().any(|&c| c > 0), "the image shows the volume");
    // On its grid (index space) the series is its samples.
    assert_eq!(render(&p("ct"), &["--space", "index"], &p("dicom.png")), want);
    // In world space it lies where its positions and orientation put it: as the same samples
    // in a NRRD given the series' affine.
    let affine = formats::read_header(dir.path().join("ct").as_path()).unwrap().affine.expect("the series' affine");
    let placed =
        Volume::new(&VolumeHeader { affine: Some(affine), ..header.clone() }, VoxelData::I16(ct.samples.clone()))
            .unwrap();
    formats::write_volume(dir.path().join("placed.nrrd").as_path(), &placed).unwrap();
    let world = render(&p("ct"), &[], &p("world.png"));
    let placed = render(&p("placed.nrrd"), &[], &p("placed.png"));
    let d = world.iter().zip(&placed).map(|(a, b)| a.abs_diff(*b)).max().unwrap();
    assert!(d <= 1, "world space: the series differs from its NRRD by {d}/255");

    let info = run_ok(&["info", &p("ct")]);
    assert!(info.contains("series 2 (1.2.3.501)") && info.contains("32 slices of 36×40"), "{info}");

    // A second series in the same directory: info lists both, render needs --series.
    series("1.2.3.502", 9).write(&dir.path().join("ct"), |_| Syntax::ExplicitLittle);
    let info = run_ok(&["info", &p("ct")]);
    assert!(info.contains("1.2.3.501") && info.contains("1.2.3.502") && info.contains("--series"), "{info}");
    let out = sortfirst().args(["render", &p("ct"), "--tf", "cloud", "-o", &p("x.png")]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("2 series") && stderr.contains("1.2.3.502"), "{stderr}");
    assert_eq!(render(&p("ct"), &["--series", "2", "--space", "index"], &p("picked.png")), want);
    let info = run_ok(&["info", &p("ct"), "--series", "1.2.3.501"]);
    assert!(info.contains("dims"), "{info}");
    run_ok(&["convert", &p("ct"), "--series", "9", "-o", &p("nine.nii")]);
    assert_eq!(formats::read_header(dir.path().join("nine.nii").as_path()).unwrap().dims, [40, 36, 32]);
}
