//! Camera paths: interpolation through keyframes, orbits, the exploration generator, files.

use glam::Vec3;
use sortfirst_scene::{Camera, CameraPath, Keyframe};
use std::path::Path;

fn cam(position: [f32; 3]) -> Camera {
    Camera {
        position,
        focal_point: [0.0, 0.0, 0.0],
        view_up: [0.0, 0.0, 1.0],
        view_angle: 30.0,
        parallel_projection: false,
        parallel_scale: 1.0,
        mirrored: false,
    }
}

fn v(a: [f32; 3]) -> Vec3 {
    Vec3::from(a)
}

fn uneven_path() -> CameraPath {
    let mut far = cam([0.0, -40.0, 10.0]);
    far.focal_point = [2.0, 0.0, 1.0];
    far.view_angle = 20.0;
    CameraPath::new(vec![
        Keyframe { time: 0.0, camera: cam([10.0, 0.0, 0.0]) },
        Keyframe { time: 1.0, camera: cam([0.0, 10.0, 3.0]) },
        Keyframe { time: 3.5, camera: cam([-10.0, 0.0, 0.0]) },
        Keyframe { time: 4.0, camera: far },
    ])
    .unwrap()
}

#[test]
fn path_passes_through_keyframes_at_their_times() {
    let path = uneven_path();
    for k in path.keyframes() {
        let c = path.camera_at(k.time);
        assert!((v(c.position) - v(k.camera.position)).length() < 1e-5, "t = {}", k.time);
        assert!((v(c.focal_point) - v(k.camera.focal_point)).length() < 1e-5);
        assert!((c.view_angle - k.camera.view_angle).abs() < 1e-5);
        // The view up is the keyframe's, orthogonalised: the same picture.
        let (a, b) = (c.frame(1, 1), k.camera.frame(1, 1));
        assert!((a.up - b.up).length() < 1e-5 && (a.right - b.right).length() < 1e-5);
    }
}

#[test]
fn path_is_continuous_and_clamped() {
    let path = uneven_path();
    let mut prev = path.camera_at(0.0);
    for i in 1..=400 {
        let c = path.camera_at(f64::from(i) * 0.01);
        assert!((v(c.position) - v(prev.position)).length() < 1.5, "jump at step {i}");
        c.validate(Path::new("p")).unwrap();
        prev = c;
    }
    assert_eq!(path.camera_at(-3.0).position, path.keyframes()[0].camera.position);
    assert_eq!(path.camera_at(99.0).position, path.keyframes()[3].camera.position);
    assert_eq!(path.camera_at(f64::NAN).position, path.keyframes()[0].camera.position);
}

#[test]
fn evenly_spaced_collinear_keyframes_stay_on_the_line() {
    let frames: Vec<Keyframe> =
        (0..5).map(|i| Keyframe { time: f64::from(i), camera: cam([10.0 + 2.0 * i as f32, 5.0, 1.0]) }).collect();
    let path = CameraPath::new(frames).unwrap();
    for c in path.frames(33) {
        assert!((c.position[1] - 5.0).abs() < 1e-5 && (c.position[2] - 1.0).abs() < 1e-5);
    }
    // Interior segments of uniform Catmull–Rom on evenly spaced points move at constant speed.
    assert!((path.camera_at(1.5).position[0] - 13.0).abs() < 1e-5);
}

#[test]
fn view_up_is_slerped() {
    let mut rolled = cam([10.0, 0.0, 0.0]);
    rolled.roll(90.0);
    let path = CameraPath::new(vec![
        Keyframe { time: 0.0, camera: cam([10.0, 0.0, 0.0]) },
        Keyframe { time: 1.0, camera: rolled },
    ])
    .unwrap();
    let mid = path.camera_at(0.5);
    let angle = v(mid.view_up).angle_between(Vec3::Z);
    assert!((angle.to_degrees() - 45.0).abs() < 1e-3, "{angle}");
}

#[test]
fn frames_are_evenly_spaced_in_time() {
    let path = uneven_path();
    let frames = path.frames(9);
    assert_eq!(frames.len(), 9);
    assert_eq!(frames[0], path.camera_at(0.0));
    assert_eq!(frames[4], path.camera_at(2.0));
    assert_eq!(frames[8], path.camera_at(4.0));
    assert_eq!(path.frames(1), vec![path.camera_at(0.0)]);
    assert!(path.frames(0).is_empty());
}

#[test]
fn a_single_keyframe_is_a_still() {
    let c = cam([3.0, 4.0, 5.0]);
    let path = CameraPath::new(vec![Keyframe { time: 2.0, camera: c.clone() }]).unwrap();
    assert_eq!(path.frames(4), vec![c.clone(); 4]);
    assert_eq!(path.camera_at(-1.0), c);
}

#[test]
fn orbit_frames_keep_the_distance_to_the_focal_point() {
    let start = cam([100.0, -20.0, 30.0]);
    let d = start.distance();
    let path = CameraPath::orbit(&start, 3.0, 120);
    assert_eq!(path.keyframes().len(), 120);
    let frames = path.frames(120);
    for (j, c) in frames.iter().enumerate() {
        assert!((c.distance() - d).abs() < 1e-3 * d, "frame {j}: {}", c.distance());
        assert_eq!(c.focal_point, start.focal_point);
    }
    // 120 frames of 3 degrees: the next frame would be the start again. (The keyframe, not the
    // interpolated frame: that one's view up is orthogonalised, and azimuth turns about it.)
    let mut next = path.keyframes()[119].camera.clone();
    next.azimuth(3.0);
    assert!((v(next.position) - v(start.position)).length() < 1e-2, "{:?} vs {:?}", next.position, start.position);
}

#[test]
fn exploration_is_deterministic_valid_and_explores() {
    let centre = [90.0, 108.0, 90.0];
    let radius = 120.0;
    let path = CameraPath::exploration(centre, radius, 300);
    assert_eq!(path, CameraPath::exploration(centre, radius, 300));
    let keys = path.keyframes();
    assert_eq!(keys.len(), 300);
    assert_eq!(path.time_range(), (0.0, 299.0));
    let d0 = keys[0].camera.distance();
    let mut min_d = f32::MAX;
    let mut max_pan = 0.0f32;
    for k in keys {
        k.camera.validate(Path::new("exploration")).unwrap();
        min_d = min_d.min(k.camera.distance());
        max_pan = max_pan.max((v(k.camera.focal_point) - v(centre)).length());
        // Never inside the sphere.
        assert!((v(k.camera.position) - v(centre)).length() > radius);
    }
    assert!(min_d < 0.5 * d0 && min_d > 0.4 * d0, "{min_d} of {d0}");
    assert!(max_pan > 0.2 * radius && max_pan < 0.5 * radius, "{max_pan}");
    // The rotation phase turns the view a long way.
    let turned = v(keys[0].camera.position) - v(centre);
    let mid = v(keys[134].camera.position) - v(centre);
    assert!(turned.angle_between(mid).to_degrees() > 120.0);
    // Consecutive frames are close: smooth, as recorded at a steady frame rate.
    for w in keys.windows(2) {
        assert!((v(w[1].camera.position) - v(w[0].camera.position)).length() < 0.05 * d0);
    }
}

#[test]
fn path_json_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("path.json");
    let path = CameraPath::exploration([0.0, 0.0, 0.0], 1.0, 50);
    std::fs::write(&file, path.to_json()).unwrap();
    assert_eq!(CameraPath::from_json_file(&file).unwrap(), path);
    let text = std::fs::read_to_string(&file).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(json["keyframes"].as_array().unwrap().len(), 50);
    assert!(json["keyframes"][1]["camera"]["focal_point"].is_array());
    assert_eq!(json["keyframes"][1]["time"], 1.0);
}

#[test]
fn path_json_uses_camera_defaults() {
    let text = r#"{"keyframes": [
        {"time": 0, "camera": {"position": [0, -5, 0], "focal_point": [0, 0, 0], "view_up": [0, 0, 1]}},
        {"time": 2, "camera": {"position": [5, 0, 0], "focal_point": [0, 0, 0], "view_up": [0, 0, 1], "view_angle": 40}}
    ]}"#;
    let path = CameraPath::from_json_str(text, Path::new("p.json")).unwrap();
    assert_eq!(path.camera_at(1.0).view_angle, 35.0);
}
