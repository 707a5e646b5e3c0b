//! Camera manipulation with vtkCamera's semantics, and camera files.

use glam::Vec3;
use sortfirst_scene::Camera;

fn cam() -> Camera {
    Camera {
        position: [360.0, -90.0, 260.0],
        focal_point: [98.0, 116.0, 94.0],
        view_up: [0.0, 0.0, 1.0],
        view_angle: 30.0,
        parallel_projection: false,
        parallel_scale: 100.0,
        mirrored: false,
    }
}

fn v(a: [f32; 3]) -> Vec3 {
    Vec3::from(a)
}

fn assert_near(a: [f32; 3], b: [f32; 3], tol: f32) {
    assert!((v(a) - v(b)).length() <= tol, "{a:?} vs {b:?}");
}

#[test]
fn azimuth_360_returns_to_start() {
    let start = cam();
    let mut c = start.clone();
    c.azimuth(360.0);
    assert_near(c.position, start.position, 1e-3);
    let mut c = start.clone();
    for _ in 0..36 {
        c.azimuth(10.0);
    }
    assert_near(c.position, start.position, 1e-2);
    assert_eq!(c.focal_point, start.focal_point);
    assert_eq!(c.view_up, start.view_up);
}

#[test]
fn positive_azimuth_moves_the_camera_to_its_right() {
    let start = cam();
    let right = start.frame(1, 1).right;
    let mut c = start.clone();
    c.azimuth(5.0);
    assert!((v(c.position) - v(start.position)).dot(right) > 0.0);
    assert!((c.distance() - start.distance()).abs() < 1e-3);
}

#[test]
fn elevation_keeps_distance_and_moves_up() {
    let start = cam();
    let up = start.frame(1, 1).up;
    let mut c = start.clone();
    c.elevation(20.0);
    assert!((c.distance() - start.distance()).abs() < 1e-3);
    assert!((v(c.position) - v(start.position)).dot(up) > 0.0);
    // The view up is orthogonal to the new view direction, and the camera is usable.
    let f = c.frame(1, 1);
    assert!(v(c.view_up).dot(f.forward).abs() < 1e-5);
    c.validate(std::path::Path::new("c")).unwrap();
}

#[test]
fn elevation_can_pass_over_the_pole() {
    let mut c = cam();
    let d = c.distance();
    for _ in 0..9 {
        c.elevation(20.0);
        c.validate(std::path::Path::new("c")).unwrap();
    }
    assert!((c.distance() - d).abs() < 1e-2);
}

#[test]
fn roll_rotates_the_view_up_about_the_view_direction() {
    let start = cam();
    let f = start.frame(1, 1);
    let mut c = start.clone();
    c.roll(90.0);
    // VTK rotates the stored (not necessarily orthogonal) view up; the image's up is the old
    // image right.
    assert!((c.frame(1, 1).up - f.right).length() < 1e-5);
    assert_eq!(c.position, start.position);
}

#[test]
fn dolly_divides_the_distance() {
    let start = cam();
    let mut c = start.clone();
    c.dolly(2.0);
    assert!((c.distance() - start.distance() / 2.0).abs() < 1e-3);
    assert_eq!(c.focal_point, start.focal_point);
    // Same direction.
    assert!((c.frame(1, 1).forward - start.frame(1, 1).forward).length() < 1e-5);
    // Non-positive factors are ignored, as in VTK.
    let mut c = start.clone();
    c.dolly(0.0).dolly(-1.0);
    assert_eq!(c, start);
}

#[test]
fn zoom_narrows_the_view() {
    let mut c = cam();
    c.zoom(2.0);
    assert_eq!(c.view_angle, 15.0);
    c.zoom(0.01);
    assert_eq!(c.view_angle, 179.0);
    let mut p = Camera { parallel_projection: true, ..cam() };
    p.zoom(4.0);
    assert_eq!(p.parallel_scale, 25.0);
    assert_eq!(p.view_angle, 30.0);
}

#[test]
fn pan_moves_position_and_focal_point_alike() {
    let start = cam();
    let f = start.frame(1, 1);
    let mut c = start.clone();
    c.pan(30.0, -40.0);
    let dp = v(c.position) - v(start.position);
    let df = v(c.focal_point) - v(start.focal_point);
    assert!((dp - df).length() < 1e-3);
    assert!((dp.length() - 50.0).abs() < 1e-3);
    assert!(dp.dot(f.forward).abs() < 1e-3);
    assert!((dp.dot(f.right) - 30.0).abs() < 1e-3 && (dp.dot(f.up) + 40.0).abs() < 1e-3);
}

#[test]
fn orthogonalize_view_up_matches_the_frame() {
    let mut c = cam();
    let up = c.frame(1, 1).up;
    c.orthogonalize_view_up();
    assert_near(c.view_up, up.into(), 1e-6);
}

#[test]
fn camera_json_round_trips() {
    // Writing files (atomically) is the output writer's, tested in sortfirst-volume.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cam.json");
    let mut c = cam();
    c.azimuth(33.0).elevation(-12.0).zoom(1.3);
    std::fs::write(&path, c.to_json()).unwrap();
    assert_eq!(Camera::from_json_file(&path).unwrap(), c);
    c.dolly(1.5);
    std::fs::write(&path, c.to_json()).unwrap();
    assert_eq!(Camera::from_json_file(&path).unwrap(), c);
}
