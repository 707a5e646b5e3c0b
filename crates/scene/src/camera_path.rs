//! Camera paths for animations: keyframed cameras in a JSON file
//! `{"keyframes": [{"time": 0.0, "camera": {...}}, ...]}` (times strictly ascending, at least one
//! keyframe; one is a still), interpolated smoothly, plus generators for an orbit and for a
//! realistic "user exploration" (what a recorded interactive session looks like), used to
//! benchmark sort-first load balancing on a moving view.
//!
//! Interpolation between keyframes `i` and `i + 1` at `u = (t - t_i) / (t_{i+1} - t_i)`:
//! - position and focal point: Catmull–Rom, as a cubic Hermite whose tangent at keyframe `j` is
//!   `(P_{j+1} - P_{j-1}) / (t_{j+1} - t_{j-1})` (per unit time, so unevenly spaced keyframes
//!   move at a continuous speed; for even spacing this is the uniform Catmull–Rom spline), with
//!   clamped ends: the end keyframes are doubled, one interval before the first and after the
//!   last;
//! - view up: the keyframes' orthogonalised view ups slerped (normalised lerp when nearly
//!   equal), then orthogonalised against the interpolated view direction;
//! - view angle and parallel scale: linear in `u`; `parallel_projection`: the earlier
//!   keyframe's until the later one is reached.
//!
//! Time is in whatever unit the file uses; the generators here use frame numbers.

use crate::camera::{to_f32, to_f64, Camera};
use crate::error::{parse_json_as, read_json, to_json_text, JsonKind, SceneError};
use glam::{DQuat, DVec3};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::path::Path;

/// The most frames a path gives ([`CameraPath::checked_frames`]) and the latest keyframe time
/// (the generators' times are frame numbers): a day of animation at 10 frames per second.
/// More is taken as a typo, refused before anything is allocated.
pub const MAX_FRAMES: usize = 1_000_000;

/// Errors unless `n` frames is between 1 and [`MAX_FRAMES`]; `field` names what asked (a flag
/// or a file field).
pub fn check_frame_count(n: usize, origin: &Path, field: &str) -> Result<(), SceneError> {
    if n == 0 || n > MAX_FRAMES {
        return Err(SceneError::field(origin, field, format!("{n} frames; a path has between 1 and {MAX_FRAMES}")));
    }
    Ok(())
}

/// A camera at a point in time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Keyframe {
    pub time: f64,
    pub camera: Camera,
}

/// A validated camera path: at least one keyframe, times finite and strictly ascending over a
/// finite interval, every camera valid. Serialises to the JSON the readers take.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CameraPath {
    keyframes: Vec<Keyframe>,
}

/// The file as read, before validation.
#[derive(Deserialize)]
struct PathJson {
    keyframes: Vec<Keyframe>,
}

impl CameraPath {
    /// A path through `keyframes`, checked as a file would be (errors name `<camera path>`).
    pub fn new(keyframes: Vec<Keyframe>) -> Result<Self, SceneError> {
        Self::checked(keyframes, Path::new("<camera path>"))
    }

    /// Reads and checks a camera-path JSON file.
    pub fn from_json_file(path: &Path) -> Result<Self, SceneError> {
        let raw: PathJson = read_json(path, JsonKind::CameraPath)?;
        Self::checked(raw.keyframes, path)
    }

    /// Parses and checks camera-path JSON text; `origin` names it in errors.
    pub fn from_json_str(text: &str, origin: &Path) -> Result<Self, SceneError> {
        let raw: PathJson = parse_json_as(text, origin, JsonKind::CameraPath)?;
        Self::checked(raw.keyframes, origin)
    }

    /// The path as JSON text (what [`CameraPath::from_json_str`] reads).
    pub fn to_json(&self) -> String {
        to_json_text(self)
    }

    fn checked(keyframes: Vec<Keyframe>, path: &Path) -> Result<Self, SceneError> {
        if keyframes.is_empty() {
            return Err(SceneError::field(path, "keyframes", "needs at least one keyframe"));
        }
        for (i, k) in keyframes.iter().enumerate() {
            let field = || format!("keyframes[{i}].time");
            if !k.time.is_finite() {
                return Err(SceneError::field(path, field(), format!("{} is not finite", k.time)));
            }
            // Bounded, the times also span a finite interval (-1e308 to 1e308 made the
            // position within a segment NaN).
            if k.time.abs() > MAX_FRAMES as f64 {
                return Err(SceneError::field(
                    path,
                    field(),
                    format!("{} is beyond ±{MAX_FRAMES}: times are frame numbers, and a path has at most {MAX_FRAMES} frames", k.time),
                ));
            }
            if i > 0 && k.time <= keyframes[i - 1].time {
                let prev = keyframes[i - 1].time;
                return Err(SceneError::field(
                    path,
                    field(),
                    format!("{} is not after the previous keyframe's {prev}: times must ascend", k.time),
                ));
            }
            k.camera.validate_as(path, &format!("keyframes[{i}].camera."))?;
        }
        Ok(CameraPath { keyframes })
    }

    /// The keyframes, in time order.
    pub fn keyframes(&self) -> &[Keyframe] {
        &self.keyframes
    }

    /// The times of the first and the last keyframe.
    pub fn time_range(&self) -> (f64, f64) {
        (self.keyframes[0].time, self.keyframes[self.keyframes.len() - 1].time)
    }

    /// The camera at time `t` (clamped to the path's time range; NaN is its start). At a
    /// keyframe's time the position, focal point and angles are the keyframe's, and the view up
    /// is the keyframe's, orthogonalised.
    pub fn camera_at(&self, t: f64) -> Camera {
        let k = &self.keyframes;
        let n = k.len();
        if n == 1 {
            return k[0].camera.clone();
        }
        let (t0, t1) = self.time_range();
        let t = if t.is_nan() { t0 } else { t.clamp(t0, t1) };
        let i = (k.partition_point(|f| f.time <= t).max(1) - 1).min(n - 2);
        let (a, b) = (&k[i].camera, &k[i + 1].camera);
        let u = (t - k[i].time) / (k[i + 1].time - k[i].time);
        let position = self.spline(i, u, |c| c.position);
        let focal_point = self.spline(i, u, |c| c.focal_point);
        let forward = (focal_point - position).normalize_or_zero();
        let up = orthogonal_to(slerp(unit_up(a), unit_up(b), u), forward);
        let lerp = |x: f32, y: f32| (f64::from(x) + u * (f64::from(y) - f64::from(x))) as f32;
        Camera {
            position: to_f32(position),
            focal_point: to_f32(focal_point),
            view_up: to_f32(up),
            view_angle: lerp(a.view_angle, b.view_angle),
            parallel_projection: if u < 1.0 { a.parallel_projection } else { b.parallel_projection },
            parallel_scale: lerp(a.parallel_scale, b.parallel_scale),
            mirrored: false,
        }
    }

    /// `n` cameras at times evenly spaced from the first keyframe's to the last's (both
    /// included; one camera is the first keyframe's).
    pub fn frames(&self, n: usize) -> Vec<Camera> {
        let (t0, t1) = self.time_range();
        (0..n)
            .map(|j| {
                // Multiplied before dividing, so that integer keyframe times are hit exactly.
                let t = if n == 1 { t0 } else { t0 + (t1 - t0) * j as f64 / (n - 1) as f64 };
                self.camera_at(t)
            })
            .collect()
    }

    /// [`CameraPath::frames`], checked: `n` at most [`MAX_FRAMES`] (before anything is
    /// allocated) and every interpolated camera usable (a path through its own focal point
    /// gives a camera that sees nothing). Errors name `origin` and the frame.
    pub fn checked_frames(&self, n: usize, origin: &Path) -> Result<Vec<Camera>, SceneError> {
        check_frame_count(n, origin, "frames")?;
        let cameras = self.frames(n);
        for (j, c) in cameras.iter().enumerate() {
            c.validate_as(origin, &format!("frame {j}: camera.")).map_err(|e| match e {
                SceneError::BadField { path, field, message } => SceneError::BadField {
                    path,
                    field,
                    message: format!("{message}: the interpolated path is degenerate here; move or add keyframes so that it does not pass through its focal point"),
                },
                other => other,
            })?;
        }
        Ok(cameras)
    }

    /// An orbit: `n_frames` keyframes (at least one) at times 0, 1, ..., frame `j` being `start`
    /// turned by `j * deg_per_frame` degrees of [`Camera::azimuth`]. Every frame keeps `start`'s
    /// distance to the focal point.
    pub fn orbit(start: &Camera, deg_per_frame: f32, n_frames: usize) -> CameraPath {
        let keyframes = (0..n_frames.max(1))
            .map(|j| {
                let mut camera = start.clone();
                camera.azimuth(deg_per_frame * j as f32);
                Keyframe { time: j as f64, camera }
            })
            .collect();
        CameraPath { keyframes }
    }

    /// A deterministic path of the kind a user records when exploring a data set (a few hundred
    /// frames is typical), one keyframe per frame at times 0, 1, ...: it starts looking at the
    /// sphere (`centre`, `radius`) from the front-right and above, z up, the sphere filling the
    /// view; then
    /// - frames 0–45 %: a smooth drag-rotation, 200° of azimuth with the elevation rising to
    ///   about 25° and settling at 10°;
    /// - 45–65 %: a pan of about a quarter radius right and a tenth up, with some overshoot;
    /// - 65–100 %: a zoom (dolly) in to 45 % of the distance and back out.
    ///
    /// Each phase starts and stops at rest, and a slow wobble of under a degree (hand tremor)
    /// lies on top. Every frame is computed from the start camera, so nothing drifts.
    ///
    /// # Panics
    /// If `radius` is not positive and finite.
    pub fn exploration(centre: [f32; 3], radius: f32, n_frames: usize) -> CameraPath {
        assert!(radius > 0.0 && radius.is_finite(), "exploration: radius {radius} must be positive");
        let start = Camera::looking_at_sphere(centre, radius, [0.8, -1.0, 0.45], [0.0, 0.0, 1.0], 30.0);
        let n = n_frames.max(1);
        let keyframes = (0..n)
            .map(|j| {
                let s = if n == 1 { 0.0 } else { j as f64 / (n - 1) as f64 };
                Keyframe { time: j as f64, camera: exploration_camera(&start, f64::from(radius), s) }
            })
            .collect();
        CameraPath { keyframes }
    }

    /// Catmull–Rom (see the module documentation) through one camera vector, on segment `i`.
    fn spline(&self, i: usize, u: f64, get: impl Fn(&Camera) -> [f32; 3]) -> DVec3 {
        let k = &self.keyframes;
        let last = k.len() - 1;
        let p = |j: usize| to_f64(get(&k[j].camera));
        let h = k[i + 1].time - k[i].time;
        // The tangent at keyframe `j` times the segment's length `h`, computed as the
        // difference of positions times `h / span`: `h` never exceeds `span`, so nothing
        // overflows (the tangent alone is infinite when keyframes are a subnormal time apart,
        // and infinity times a zero basis weight made the camera NaN).
        let scaled_tangent = |j: usize| {
            let (lo, hi) = (j.saturating_sub(1), (j + 1).min(last));
            let span = k[hi].time - k[lo].time;
            // An end keyframe is doubled one interval outside: the span is twice as long.
            let span = if j == 0 || j == last { 2.0 * span } else { span };
            (p(hi) - p(lo)) * (h / span)
        };
        let (u2, u3) = (u * u, u * u * u);
        let h00 = 2.0 * u3 - 3.0 * u2 + 1.0;
        let h10 = u3 - 2.0 * u2 + u;
        let h01 = -2.0 * u3 + 3.0 * u2;
        let h11 = u3 - u2;
        p(i) * h00 + scaled_tangent(i) * h10 + p(i + 1) * h01 + scaled_tangent(i + 1) * h11
    }
}

/// The camera's view up, orthogonalised, in f64.
fn unit_up(camera: &Camera) -> DVec3 {
    to_f64(camera.clone().orthogonalize_view_up().view_up).normalize()
}

/// Spherical interpolation of unit vectors (normalised lerp when nearly equal; about any
/// perpendicular axis when opposite).
fn slerp(a: DVec3, b: DVec3, u: f64) -> DVec3 {
    let cos = a.dot(b).clamp(-1.0, 1.0);
    if cos > 0.9995 {
        return a.lerp(b, u).normalize();
    }
    let axis = a.cross(b);
    let axis = if axis.length_squared() > 1e-12 { axis.normalize() } else { a.any_orthonormal_vector() };
    DQuat::from_axis_angle(axis, u * cos.acos()) * a
}

/// `up` made a unit vector orthogonal to the unit `forward` (any perpendicular if parallel).
fn orthogonal_to(up: DVec3, forward: DVec3) -> DVec3 {
    let v = up - forward * up.dot(forward);
    if v.length_squared() > 1e-18 {
        v.normalize()
    } else {
        forward.any_orthonormal_vector()
    }
}

/// The exploration's camera at progress `s` in `[0, 1]`.
fn exploration_camera(start: &Camera, radius: f64, s: f64) -> Camera {
    let rotate = ease(phase(s, 0.0, 0.45));
    let pan = ease(phase(s, 0.45, 0.65));
    let zoom = ease(phase(s, 0.65, 1.0));
    let wobble = |cycles: f64, degrees: f64, offset: f64| degrees * (2.0 * PI * cycles * s + offset).sin();
    let azimuth = 200.0 * rotate + wobble(3.1, 0.6, 0.4);
    let elevation = 20.0 * (PI * rotate).sin() + 10.0 * rotate + wobble(4.3, 0.4, 1.3);
    let pan_x = radius * (0.25 * pan + 0.12 * (PI * pan).sin());
    let pan_y = radius * (0.10 * pan - 0.08 * (PI * pan).sin());
    let distance_factor = 1.0 - 0.55 * (PI * zoom).sin().powi(2);
    let mut camera = start.clone();
    camera
        .azimuth(azimuth as f32)
        .elevation(elevation as f32)
        .pan(pan_x as f32, pan_y as f32)
        .dolly((1.0 / distance_factor) as f32);
    camera
}

/// Progress through the phase `[a, b]` of `s`, clamped to `[0, 1]`.
fn phase(s: f64, a: f64, b: f64) -> f64 {
    ((s - a) / (b - a)).clamp(0.0, 1.0)
}

/// Smoothstep: starts and ends at rest.
fn ease(x: f64) -> f64 {
    x * x * (3.0 - 2.0 * x)
}
