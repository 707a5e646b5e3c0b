//! Every rejected input gives its own error, and the message names the field at fault.

use sortfirst_scene::{Camera, CameraPath, SceneError, TransferFunction};
use std::path::Path;

/// Asserts `err` is a `BadField` for `field` and that the message says so.
fn assert_bad_field(err: SceneError, field: &str) {
    let message = err.to_string();
    match err {
        SceneError::BadField { field: f, .. } => assert_eq!(f, field, "{message}"),
        other => panic!("expected BadField `{field}`, got {other:?}"),
    }
    assert!(message.contains(field), "{message}");
}

fn camera_file(text: &str) -> Result<Camera, SceneError> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cam.json");
    std::fs::write(&path, text).unwrap();
    Camera::from_json_file(&path)
}

fn tf(text: &str) -> Result<TransferFunction, SceneError> {
    TransferFunction::from_json_str(text, None, Path::new("tf.json"))
}

fn path(text: &str) -> Result<CameraPath, SceneError> {
    CameraPath::from_json_str(text, Path::new("path.json"))
}

#[test]
fn malformed_camera_json() {
    let err = camera_file(r#"{"position": [1, 2, 3], "focal_point": [0, 0, 0],"#).unwrap_err();
    assert!(matches!(err, SceneError::Json { .. }), "{err:?}");
    assert!(err.to_string().contains("cam.json") && err.to_string().contains("line"), "{err}");
    let err = camera_file(r#"{"position": [1, 2, 3], "view_up": [0, 0, 1]}"#).unwrap_err();
    assert!(matches!(err, SceneError::Json { .. }), "{err:?}");
    assert!(err.to_string().contains("focal_point"), "{err}");
}

#[test]
fn missing_camera_file() {
    let err = Camera::from_json_file(Path::new("/nonexistent/cam.json")).unwrap_err();
    assert!(matches!(err, SceneError::Io { .. }), "{err:?}");
    assert!(err.to_string().contains("/nonexistent/cam.json"));
}

#[test]
fn camera_at_its_focal_point() {
    let err = camera_file(r#"{"position": [1, 2, 3], "focal_point": [1, 2, 3], "view_up": [0, 0, 1]}"#).unwrap_err();
    assert_bad_field(err, "focal_point");
}

#[test]
fn view_up_parallel_to_the_view_direction() {
    let err = camera_file(r#"{"position": [0, 0, 9], "focal_point": [0, 0, 1], "view_up": [0, 0, 2]}"#).unwrap_err();
    assert_bad_field(err, "view_up");
}

#[test]
fn bad_view_angle() {
    for angle in ["0", "180", "-5", "200"] {
        let text = format!(
            r#"{{"position": [0, 0, 9], "focal_point": [0, 0, 0], "view_up": [0, 1, 0], "view_angle": {angle}}}"#
        );
        assert_bad_field(camera_file(&text).unwrap_err(), "view_angle");
    }
}

#[test]
fn rgb_points_not_in_quadruples() {
    let err = tf(r#"{"RGBPoints": [0, 0, 0, 0, 1, 1, 1], "Points": [0, 0, 0.5, 0]}"#).unwrap_err();
    assert_bad_field(err, "RGBPoints");
}

#[test]
fn non_ascending_x() {
    let err = tf(r#"{"RGBPoints": [5, 0, 0, 0, 1, 1, 1, 1], "Points": [0, 0, 0.5, 0]}"#).unwrap_err();
    assert_bad_field(err, "RGBPoints");
    let err = tf(r#"{"RGBPoints": [0, 0, 0, 0], "Points": [9, 0, 0.5, 0, 3, 1, 0.5, 0]}"#).unwrap_err();
    assert_bad_field(err, "Points");
}

#[test]
fn opacity_above_one() {
    let err = tf(r#"{"RGBPoints": [0, 0, 0, 0], "Points": [0, 0, 0.5, 0, 1, 1.5, 0.5, 0]}"#).unwrap_err();
    assert!(err.to_string().contains("opacity"), "{err}");
    assert_bad_field(err, "Points");
}

#[test]
fn unknown_colour_space() {
    for space in ["Step", "Lab/CIEDE2000", "CMYK"] {
        let text = format!(r#"{{"ColorSpace": "{space}", "RGBPoints": [0, 0, 0, 0], "Points": [0, 0, 0.5, 0]}}"#);
        let err = tf(&text).unwrap_err();
        assert!(err.to_string().contains(space), "{err}");
        assert_bad_field(err, "ColorSpace");
    }
}

#[test]
fn bad_hsv_wrap() {
    let err = tf(r#"{"ColorSpace": "HSV", "HSVWrap": "yes", "RGBPoints": [0, 0, 0, 0], "Points": [0, 0, 0.5, 0]}"#)
        .unwrap_err();
    assert_bad_field(err, "HSVWrap");
}

#[test]
fn preset_without_rgb_points() {
    let err = tf(r#"{"Name": "cat", "IndexedColors": [1, 0, 0], "Points": [0, 0, 0.5, 0]}"#).unwrap_err();
    assert_bad_field(err, "RGBPoints");
    let err = tf(r#"{"Name": "colours only", "RGBPoints": [0, 0, 0, 0]}"#).unwrap_err();
    assert_bad_field(err, "Points");
}

#[test]
fn missing_preset_name_lists_the_available_ones() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("presets.json");
    std::fs::write(
        &file,
        r#"[{"Name": "alpha", "RGBPoints": [0, 0, 0, 0], "Points": [0, 0, 0.5, 0]},
            {"Name": "beta", "RGBPoints": [0, 0, 0, 0], "Points": [0, 0, 0.5, 0]}]"#,
    )
    .unwrap();
    let err = TransferFunction::from_json_file(&file, Some("gamma")).unwrap_err();
    let message = err.to_string();
    assert!(matches!(&err, SceneError::NoSuchPreset { name, .. } if name == "gamma"), "{err:?}");
    assert!(message.contains("gamma") && message.contains("alpha, beta"), "{message}");

    let err = TransferFunction::builtin_preset("bone").unwrap_err();
    let message = err.to_string();
    assert!(matches!(err, SceneError::NoSuchPreset { .. }));
    for name in TransferFunction::builtin_names() {
        assert!(message.contains(name), "{message}");
    }
}

#[test]
fn empty_preset_list() {
    assert_bad_field(tf("[]").unwrap_err(), "presets");
}

#[test]
fn path_with_non_ascending_times() {
    let text = r#"{"keyframes": [
        {"time": 0, "camera": {"position": [0, -5, 0], "focal_point": [0, 0, 0], "view_up": [0, 0, 1]}},
        {"time": 2, "camera": {"position": [5, 0, 0], "focal_point": [0, 0, 0], "view_up": [0, 0, 1]}},
        {"time": 2, "camera": {"position": [0, 5, 0], "focal_point": [0, 0, 0], "view_up": [0, 0, 1]}}
    ]}"#;
    assert_bad_field(path(text).unwrap_err(), "keyframes[2].time");
}

#[test]
fn path_with_zero_keyframes() {
    assert_bad_field(path(r#"{"keyframes": []}"#).unwrap_err(), "keyframes");
    let err = path("{}").unwrap_err();
    assert!(matches!(err, SceneError::Json { .. }) && err.to_string().contains("keyframes"), "{err}");
}

#[test]
fn path_with_a_bad_camera() {
    let text = r#"{"keyframes": [
        {"time": 0, "camera": {"position": [0, -5, 0], "focal_point": [0, 0, 0], "view_up": [0, 0, 1]}},
        {"time": 1, "camera": {"position": [5, 0, 0], "focal_point": [0, 0, 0], "view_up": [0, 0, 1], "view_angle": 0}}
    ]}"#;
    assert_bad_field(path(text).unwrap_err(), "keyframes[1].camera.view_angle");
}
