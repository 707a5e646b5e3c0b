//! Mutation fuzzing of the scene's JSON readers: transfer-function presets
//! ([`TransferFunction::from_json_file`]), cameras ([`Camera::from_json_file`]) and camera
//! paths ([`CameraPath::from_json_file`]).
//!
//! Seeds: the built-in preset file and single presets in every colour space; cameras and
//! paths written by [`Camera::to_json`] and [`CameraPath::to_json`] (perspective and
//! parallel cameras, an orbit, a user exploration, unevenly spaced keyframes). A case applies 1
//! to 4 mutations ([`sortfirst_fuzz::mutate`], mostly field-level: a number replaced by a
//! huge, negative, NaN or empty value, a line dropped or duplicated) and reads the file from a
//! temporary directory.
//!
//! The property: the reader returns `Ok` or `Err`, never panics or hangs; and what it accepts
//! is usable: a transfer function gives colours and opacities in `[0, 1]` everywhere (at and
//! between its nodes, and at infinities and NaN), a camera gives finite rays of unit length, a
//! path gives finite cameras at every time.
//!
//! `SORTFIRST_FUZZ_CASES=N` runs N cases per target (see `docs/fuzzing.md`).

use proptest::prelude::*;
use sortfirst_fuzz::mutate::{apply_all, mutations, At, Mutation};
use sortfirst_fuzz::{escape, fuzz, Outcome};
use sortfirst_scene::tf::BUILTIN_PRESETS_JSON;
use sortfirst_scene::{Camera, CameraPath, Keyframe, SceneError, TransferFunction};
use std::path::Path;
use std::sync::OnceLock;

#[global_allocator]
static ALLOC: sortfirst_fuzz::CappedAlloc = sortfirst_fuzz::CappedAlloc;

/// Cases per target in CI.
const CI_CASES: u32 = 2000;

const VOCABULARY: &[&str] = &[
    "\"Name\"",
    "\"ColorSpace\"",
    "\"RGBPoints\"",
    "\"Points\"",
    "\"HSVWrap\"",
    "\"HSV\"",
    "\"Lab\"",
    "\"Diverging\"",
    "\"RGB\"",
    "\"position\"",
    "\"focal_point\"",
    "\"view_up\"",
    "\"view_angle\"",
    "\"parallel_projection\"",
    "\"parallel_scale\"",
    "\"keyframes\"",
    "\"time\"",
    "\"camera\"",
    "true",
    "false",
    "null",
    "[",
    "]",
    "{",
    "}",
    ",",
    ":",
    "\"",
    "-",
    "e",
];

/// A case: which seed and the mutations.
#[derive(Debug, Clone)]
struct Case {
    seed: At,
    mutations: Vec<Mutation>,
}

fn case() -> impl Strategy<Value = Case> {
    (any::<u64>(), mutations(4, true, VOCABULARY)).prop_map(|(seed, mutations)| Case { seed: At(seed), mutations })
}

/// Writes the case's file as `name` in a fresh directory and calls `read` on it; the error
/// message carries the mutated text.
fn with_file(
    seeds: &[Vec<u8>],
    case: &Case,
    name: &str,
    read: impl FnOnce(&Path) -> Result<Outcome, String>,
) -> Result<Outcome, String> {
    let bytes = apply_all(&seeds[case.seed.index(seeds.len())], &case.mutations);
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let path = dir.path().join(name);
    std::fs::write(&path, &bytes).map_err(|e| e.to_string())?;
    read(&path).map_err(|e| format!("{e}; mutated text b\"{}\"", escape(&bytes)))
}

/// Values to evaluate a transfer function at: its nodes, between neighbouring nodes, beyond
/// both ends, infinities and NaN.
fn probes(xs: &[f64]) -> Vec<f64> {
    let mut p = vec![f64::NEG_INFINITY, f64::INFINITY, f64::NAN, 0.0, -1e308, 1e308];
    for w in xs.windows(2) {
        p.extend([w[0], w[0] / 2.0 + w[1] / 2.0, w[0] * 0.9 + w[1] * 0.1, w[1]]);
    }
    p.extend(xs.first().map(|x| x - 1.0));
    p.extend(xs.last().map(|x| x + 1.0));
    p
}

fn check_tf(tf: &TransferFunction) -> Result<(), String> {
    let unit = |v: f64| (0.0..=1.0).contains(&v);
    let mut xs: Vec<f64> = tf.colors.iter().map(|c| c.x).chain(tf.opacities.iter().map(|o| o.x)).collect();
    xs.sort_by(f64::total_cmp);
    for x in probes(&xs) {
        let (o, c) = (tf.opacity(x), tf.color(x));
        if !unit(o) || !c.iter().all(|&v| unit(v)) {
            return Err(format!("at x = {x}: opacity {o}, colour {c:?}; nodes {:?} {:?}", tf.colors, tf.opacities));
        }
    }
    let (lo, hi) = tf.x_range();
    if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
        return Err(format!("x range [{lo}, {hi}]"));
    }
    Ok(())
}

fn check_camera(c: &Camera) -> Result<(), String> {
    let f = c.frame(5, 4);
    for (px, py) in [(0, 0), (4, 0), (2, 2), (0, 3), (4, 3)] {
        let r = f.ray(px, py);
        let ok = r.origin.is_finite() && r.dir.is_finite() && (r.dir.length() - 1.0).abs() < 1e-3;
        if !ok {
            return Err(format!("ray ({px}, {py}) is {r:?} for the camera {c:?}"));
        }
    }
    Ok(())
}

fn check_path(p: &CameraPath) -> Result<(), String> {
    let (t0, t1) = p.time_range();
    let finite = |c: &Camera| {
        c.position.iter().chain(&c.focal_point).chain(&c.view_up).all(|v| v.is_finite())
            && c.view_angle.is_finite()
            && c.parallel_scale.is_finite()
    };
    let mut cameras = p.frames(9);
    cameras.extend([f64::NAN, f64::NEG_INFINITY, f64::INFINITY, t0, t1].map(|t| p.camera_at(t)));
    for k in p.keyframes() {
        cameras.push(p.camera_at(k.time));
    }
    match cameras.iter().find(|c| !finite(c)) {
        Some(c) => Err(format!("a camera of the path is not finite: {c:?}")),
        None => Ok(()),
    }
}

fn tf_seeds() -> Vec<Vec<u8>> {
    let single = [
        r#"{"Name": "hsv", "ColorSpace": "HSV", "HSVWrap": 1, "RGBPoints": [0, 1, 0, 0, 0.5, 0, 1, 0, 1, 0, 0, 1], "Points": [0, 0, 0.5, 0, 1, 1, 0.25, 0.75]}"#,
        r#"{"Name": "lab", "ColorSpace": "Lab", "RGBPoints": [-1, 0.2, 0.3, 0.4, 2.5, 0.9, 0.1, 0.0], "Points": [-1, 0.1, 0.5, 0.0, 0, 0.1, 0.5, 1.0, 2.5, 0.9, 0.5, 0.3]}"#,
        r#"[{"Name": "div", "ColorSpace": "Diverging", "HSVWrap": false, "RGBPoints": [0, 0.23, 0.299, 0.754, 10, 0.706, 0.016, 0.15], "Points": [0, 0, 0.5, 0, 5, 0.5, 0.5, 0.5, 10, 1, 0.5, 0]}]"#,
    ];
    let mut seeds: Vec<Vec<u8>> = vec![BUILTIN_PRESETS_JSON.as_bytes().to_vec()];
    seeds.extend(single.iter().map(|s| s.as_bytes().to_vec()));
    seeds
}

fn cameras() -> Vec<Camera> {
    let mut c = Camera::looking_at_box([0.0; 3], [10.0, 20.0, 5.0], [1.0, 0.5, 0.4], [0.0, 0.0, 1.0], 30.0);
    let mut parallel = c.clone();
    parallel.parallel_projection = true;
    parallel.parallel_scale = 7.5;
    let mut odd = c.clone();
    odd.azimuth(130.0).elevation(-40.0).roll(17.0).dolly(3.0);
    odd.view_angle = 1e-3;
    c.pan(0.25, -0.5);
    vec![c, parallel, odd]
}

fn camera_seeds() -> Vec<Vec<u8>> {
    cameras().iter().map(|c| c.to_json().into_bytes()).collect()
}

fn path_seeds() -> Vec<Vec<u8>> {
    let cams = cameras();
    let uneven = CameraPath::new(
        [0.0, 0.5, 4.0, 4.25]
            .iter()
            .zip(cams.iter().cycle())
            .map(|(&time, c)| Keyframe { time, camera: c.clone() })
            .collect(),
    )
    .expect("valid path");
    let paths = [
        CameraPath::orbit(&cams[0], 10.0, 4),
        CameraPath::exploration([1.0, 2.0, 3.0], 5.0, 6),
        CameraPath::orbit(&cams[1], -30.0, 1),
        uneven,
    ];
    paths.iter().map(|p| p.to_json().into_bytes()).collect()
}

#[test]
fn fuzz_transfer_function() {
    static SEEDS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    let seeds = SEEDS.get_or_init(tf_seeds);
    let names = [None, Some("ct-skin"), Some("grey-ramp"), Some("div")];
    fuzz("transfer function JSON", CI_CASES, (case(), 0..names.len()), |(c, name)| {
        with_file(seeds, c, "tf.json", |path| match TransferFunction::from_json_file(path, names[*name]) {
            Ok(tf) => check_tf(&tf).map(|()| Outcome::Accepted),
            Err(_) => Ok(Outcome::Rejected),
        })
    });
}

#[test]
fn fuzz_camera() {
    static SEEDS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    let seeds = SEEDS.get_or_init(camera_seeds);
    fuzz("camera JSON", CI_CASES, case(), |c| {
        with_file(seeds, c, "camera.json", |path| match Camera::from_json_file(path) {
            Ok(cam) => check_camera(&cam).map(|()| Outcome::Accepted),
            Err(_) => Ok(Outcome::Rejected),
        })
    });
}

#[test]
fn fuzz_camera_path() {
    static SEEDS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    let seeds = SEEDS.get_or_init(path_seeds);
    fuzz("camera path JSON", CI_CASES, case(), |c| {
        with_file(seeds, c, "path.json", |path| match CameraPath::from_json_file(path) {
            Ok(p) => check_path(&p).map(|()| Outcome::Accepted),
            Err(_) => Ok(Outcome::Rejected),
        })
    });
}

// Findings: the minimised inputs the targets above found, each a deterministic test.

/// Asserts `r` is a `BadField` error for `field`.
fn assert_bad_field<T: std::fmt::Debug>(r: Result<T, SceneError>, field: &str) {
    match r {
        Err(SceneError::BadField { field: f, .. }) => assert_eq!(f, field),
        other => panic!("expected a BadField error for `{field}`, got {other:?}"),
    }
}

/// A perspective camera with an infinite parallel scale (`1e308` read as f32) passed, and a
/// path through it interpolated NaN parallel scales between its keyframes.
#[test]
fn finding_infinite_parallel_scale_of_a_perspective_camera() {
    let camera = |scale: &str| {
        format!(
            r#"{{"position": [10, 0, 0], "focal_point": [0, 0, 0], "view_up": [0, 0, 1], "parallel_projection": false, "parallel_scale": {scale}}}"#
        )
    };
    let text = format!(
        r#"{{"keyframes": [{{"time": 0, "camera": {}}}, {{"time": 1, "camera": {}}}]}}"#,
        camera("1e308"),
        camera("2")
    );
    assert_scale_refused(
        CameraPath::from_json_str(&text, Path::new("path.json")),
        "keyframes[0].camera.parallel_scale",
    );
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("camera.json");
    std::fs::write(&file, camera("1e308")).unwrap();
    assert_scale_refused(Camera::from_json_file(&file), "parallel_scale");
}

/// `1e308` for an f32 reads as infinity (then refused as `field`), or, where the workspace
/// builds serde_json with `float_roundtrip` (a feature zarrs turns on), is refused by the
/// JSON parser as out of range. Either way the file is refused.
fn assert_scale_refused<T: std::fmt::Debug>(r: Result<T, SceneError>, field: &str) {
    match r {
        Err(SceneError::Json { source, .. }) if source.to_string().contains("out of range") => {}
        other => assert_bad_field(other, field),
    }
}

/// `{"keyframes": [...]}` with the cameras `positions` (looking at the origin) at `times`.
fn path_text(times: &[&str], positions: &[[i32; 3]]) -> String {
    let keys: Vec<String> = times
        .iter()
        .zip(positions)
        .map(|(t, [x, y, z])| {
            format!(
                r#"{{"time": {t}, "camera": {{"position": [{x}, {y}, {z}], "focal_point": [0, 0, 0], "view_up": [0, 0, 1]}}}}"#
            )
        })
        .collect();
    format!(r#"{{"keyframes": [{}]}}"#, keys.join(", "))
}

/// Keyframes a subnormal time apart (`1e-320`) made the spline's tangent infinite, and
/// infinity times a zero basis weight made the cameras NaN, even at the keyframes' own times.
#[test]
fn finding_keyframes_a_subnormal_time_apart() {
    let text = path_text(&["0", "1e-320", "4"], &[[10, 0, 0], [10, 1, 0], [0, 10, 5]]);
    let path = CameraPath::from_json_str(&text, Path::new("path.json")).unwrap();
    for k in path.keyframes() {
        assert_eq!(path.camera_at(k.time).position, k.camera.position, "at t = {}", k.time);
    }
    check_path(&path).unwrap();
}

/// Finite keyframe times spanning an infinite interval (`-1e308` to `1e308`) made every
/// camera between them NaN; times are now bounded by `MAX_FRAMES`, the first refused.
#[test]
fn finding_keyframe_times_spanning_an_infinite_interval() {
    let text = path_text(&["-1e308", "1e308"], &[[10, 0, 0], [0, 10, 0]]);
    assert_bad_field(CameraPath::from_json_str(&text, Path::new("path.json")), "keyframes[0].time");
}

/// Nodes at -1e308 and 1e308 (finite, ascending, so accepted) gave NaN opacity and colour at
/// the upper node: the position between them was inf / inf. Found by probing after the
/// transfer-function target missed it (it needs two coordinated edits).
#[test]
fn finding_transfer_function_nodes_whose_distance_overflows() {
    let text = r#"{"RGBPoints": [-1e308, 0, 0, 0, 1e308, 1, 1, 1], "Points": [-1e308, 0, 0.5, 0, 1e308, 1, 0.5, 0]}"#;
    let tf = TransferFunction::from_json_str(text, None, Path::new("tf.json")).unwrap();
    assert_eq!(tf.opacity(1e308), 1.0);
    assert_eq!(tf.color(1e308), [1.0; 3]);
    check_tf(&tf).unwrap();
}
