//! The camera, in VTK/ParaView terms (position, focal point, view up, vertical view angle;
//! optional parallel projection with `parallel_scale` = half the view height), and the ray of
//! each pixel (conventions: through the pixel centre, row 0 at the top).

use crate::error::{read_json, to_json_text, JsonKind, SceneError};
use glam::{DQuat, DVec3, Vec3};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The largest world coordinate a camera (or a light) may have. Rays are computed in f32, whose
/// spacing at 1e9 is 64 units: far enough out for any real scene, near enough that a typo such
/// as 1e20 is refused with its cause instead of rendering nothing.
pub const MAX_COORDINATE: f32 = 1e9;

/// A camera as stored in camera JSON files.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    pub position: [f32; 3],
    pub focal_point: [f32; 3],
    pub view_up: [f32; 3],
    /// Vertical field of view in degrees (perspective only).
    #[serde(default = "default_view_angle")]
    pub view_angle: f32,
    #[serde(default)]
    pub parallel_projection: bool,
    /// Half the view height in world units (parallel projection only).
    #[serde(default = "default_parallel_scale")]
    pub parallel_scale: f32,
    /// The frame is left-handed (`right = up × forward`): a world camera moved into the grid
    /// space of a volume stored as a mirror image of the world ([`Camera::moved`]), so that it
    /// still sees the world's image. Never in JSON; world cameras are right-handed.
    #[serde(skip)]
    pub mirrored: bool,
}

fn default_view_angle() -> f32 {
    30.0
}

fn default_parallel_scale() -> f32 {
    1.0
}

/// A ray: `origin + t * dir`, `dir` of unit length so `t` is world distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    pub origin: Vec3,
    pub dir: Vec3,
}

/// The camera's orthonormal frame and image-plane scale, computed once per frame.
#[derive(Clone, Copy, Debug)]
pub struct CameraFrame {
    pub position: Vec3,
    pub forward: Vec3,
    pub right: Vec3,
    pub up: Vec3,
    /// `tan(fov / 2)` for perspective, `parallel_scale` for parallel projection.
    pub half_height: f32,
    pub parallel: bool,
    pub width: usize,
    pub height: usize,
}

/// A half-space `normal · (p − point) ≥ 0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    pub normal: Vec3,
    pub point: Vec3,
}

/// The two orders of arithmetic [`CameraFrame::to_pixel`] offers. They agree up to rounding;
/// each caller keeps the order its results were fixed with, since a reordered expression can
/// move a point across a pixel edge (a footprint by one pixel, a light-buffer lookup by an ulp).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelOrder {
    /// `width / 2 + (q · right) · (1 / depth) · k` with `k = height / (2 · half_height)` pixels
    /// per image-plane unit (and `height / 2 − …` down): screen footprints of boxes.
    Scaled,
    /// Through normalised device coordinates, `(ndc + 1) · width / 2` with
    /// `ndc = (q · right) / depth / (aspect · half_height)` (and down,
    /// `(1 − (q · up) / depth / half_height) · height / 2`): the shadows' light-buffer texels.
    Ndc,
}

/// The mapping between the screen and the world: every place that turns a pixel into a ray, a
/// world point into pixel coordinates, or a screen rectangle into its sub-frustum asks the
/// frame, so that the three agree (conventions: pixel `(px, py)` covers `[px, px + 1) × [py, py +
/// 1)` and its ray passes through `(px + 0.5, py + 0.5)`; row 0 at the top).
impl CameraFrame {
    /// The image-plane coordinate along `right` of screen column `x` (continuous pixels, 0 at
    /// the left edge): `(2 x / width − 1) · aspect · half_height`.
    #[inline]
    pub fn image_x(&self, x: f32) -> f32 {
        let aspect = self.width as f32 / self.height as f32;
        (2.0 * x / self.width as f32 - 1.0) * aspect * self.half_height
    }

    /// The image-plane coordinate along `up` of screen row `y` (continuous pixels, 0 at the
    /// top edge): `(1 − 2 y / height) · half_height`.
    #[inline]
    pub fn image_y(&self, y: f32) -> f32 {
        (1.0 - 2.0 * y / self.height as f32) * self.half_height
    }

    /// The ray through screen point `(x, y)` in continuous pixels (not necessarily a pixel
    /// centre).
    #[inline]
    pub fn ray_through(&self, x: f32, y: f32) -> Ray {
        let (x, y) = (self.image_x(x), self.image_y(y));
        if self.parallel {
            Ray { origin: self.position + x * self.right + y * self.up, dir: self.forward }
        } else {
            Ray { origin: self.position, dir: (self.forward + x * self.right + y * self.up).normalize() }
        }
    }

    /// The ray through the centre of pixel `(px, py)`.
    #[inline]
    pub fn ray(&self, px: usize, py: usize) -> Ray {
        self.ray_through(px as f32 + 0.5, py as f32 + 0.5)
    }

    /// The depth of world point `p` along the view direction, from the eye (perspective: the
    /// projective divisor; negative behind the eye).
    #[inline]
    pub fn depth(&self, p: Vec3) -> f32 {
        (p - self.position).dot(self.forward)
    }

    /// The continuous pixel coordinates of world point `p` (the inverse of
    /// [`CameraFrame::ray_through`]), in the arithmetic `order` names. `p` must lie in front of
    /// a perspective frame (positive [`CameraFrame::depth`]); elsewhere the result is
    /// meaningless or not finite.
    #[inline]
    pub fn to_pixel(&self, p: Vec3, order: PixelOrder) -> (f32, f32) {
        let q = p - self.position;
        let (w, h) = (self.width as f32, self.height as f32);
        match order {
            PixelOrder::Scaled => {
                let k = 0.5 * h / self.half_height;
                let scale = if self.parallel { 1.0 } else { 1.0 / q.dot(self.forward) };
                (0.5 * w + q.dot(self.right) * scale * k, 0.5 * h - q.dot(self.up) * scale * k)
            }
            PixelOrder::Ndc => {
                let depth = if self.parallel { 1.0 } else { q.dot(self.forward) };
                let aspect = w / h;
                let sx = q.dot(self.right) / depth;
                let sy = q.dot(self.up) / depth;
                ((sx / (aspect * self.half_height) + 1.0) * 0.5 * w, (1.0 - sy / self.half_height) * 0.5 * h)
            }
        }
    }

    /// The sub-frustum of the screen rectangle of columns `x0..x1` and rows `y0..y1` (pixel
    /// edges): its four side planes (left, right, top, bottom) and, last, the plane through the
    /// eye facing forward, every normal facing inwards. Every ray of a pixel inside the
    /// rectangle lies in all five half-spaces (from its origin on).
    pub fn sub_frustum(&self, x0: usize, x1: usize, y0: usize, y1: usize) -> [Plane; 5] {
        let (l, r) = (self.image_x(x0 as f32), self.image_x(x1 as f32));
        let (t, b) = (self.image_y(y0 as f32), self.image_y(y1 as f32));
        let (f, rt, up, eye) = (self.forward, self.right, self.up, self.position);
        let plane = |normal: Vec3, point: Vec3| Plane { normal, point };
        if self.parallel {
            return [
                plane(rt, eye + l * rt),
                plane(-rt, eye + r * rt),
                plane(-up, eye + t * up),
                plane(up, eye + b * up),
                plane(f, eye),
            ];
        }
        let dir = |x: f32, y: f32| f + x * rt + y * up;
        // Each side plane contains the eye and two corner directions; the normal is flipped to
        // face the rectangle's centre ray.
        let centre = dir(0.5 * (l + r), 0.5 * (t + b));
        let side = |a: Vec3, c: Vec3| {
            let n = a.cross(c);
            plane(if n.dot(centre) >= 0.0 { n } else { -n }, eye)
        };
        [
            side(dir(l, t), dir(l, b)),
            side(dir(r, t), dir(r, b)),
            side(dir(l, t), dir(r, t)),
            side(dir(l, b), dir(r, b)),
            plane(f, eye),
        ]
    }
}

impl Camera {
    /// Reads a camera JSON file and checks it describes a usable view.
    pub fn from_json_file(path: &Path) -> Result<Self, SceneError> {
        let cam: Camera = read_json(path, JsonKind::Camera)?;
        cam.validate(path)?;
        Ok(cam)
    }

    /// The camera as JSON text (the format [`Camera::from_json_file`] reads).
    pub fn to_json(&self) -> String {
        to_json_text(self)
    }

    /// Checks the camera is usable: finite values, position away from the focal point, view up
    /// not parallel to the view direction, a view angle in (0, 180), a finite parallel scale
    /// (positive with parallel projection).
    pub fn validate(&self, path: &Path) -> Result<(), SceneError> {
        self.validate_as(path, "")
    }

    /// [`Camera::validate`] for a camera nested in another file: `prefix` (e.g.
    /// `keyframes[3].camera.`) goes before each field name in errors.
    pub(crate) fn validate_as(&self, path: &Path, prefix: &str) -> Result<(), SceneError> {
        let bad = |field: &str, message: String| SceneError::field(path, format!("{prefix}{field}"), message);
        let named = [("position", self.position), ("focal_point", self.focal_point), ("view_up", self.view_up)];
        for (field, v) in named {
            if v.iter().any(|c| !c.is_finite()) {
                return Err(bad(field, format!("{v:?}: values must be finite")));
            }
            if field != "view_up" && v.iter().any(|c| c.abs() > MAX_COORDINATE) {
                return Err(bad(
                    field,
                    format!(
                        "{v:?} is beyond ±{MAX_COORDINATE:e} world units, where single-precision rays lose the \
                         volume's detail; move the camera closer (a volume fills the view from a few of its \
                         diameters away)"
                    ),
                ));
            }
        }
        // In f64: the difference and cross product of far-apart f32 points overflow in f32.
        let fwd = to_f64(self.focal_point) - to_f64(self.position);
        if fwd.length() <= f64::from(f32::EPSILON) {
            return Err(bad("focal_point", "must differ from `position`".into()));
        }
        let up = to_f64(self.view_up);
        if up.length() <= f64::from(f32::EPSILON) {
            return Err(bad("view_up", "must be non-zero".into()));
        }
        if fwd.normalize().cross(up.normalize()).length() < 1e-6 {
            return Err(bad("view_up", "must not be parallel to the view direction (focal_point − position)".into()));
        }
        if !(self.view_angle > 0.0 && self.view_angle < 180.0) {
            return Err(bad("view_angle", format!("{} is not in (0, 180) degrees", self.view_angle)));
        }
        // Finite even for a perspective camera: paths interpolate it (an infinite scale made
        // every camera between two keyframes NaN), and it is written back to JSON.
        if !self.parallel_scale.is_finite() {
            return Err(bad("parallel_scale", format!("{} is not finite", self.parallel_scale)));
        }
        if self.parallel_projection && self.parallel_scale <= 0.0 {
            return Err(bad("parallel_scale", "must be positive with parallel_projection".into()));
        }
        Ok(())
    }

    /// The frame for a `width` × `height` image; `view_up` is orthogonalised.
    pub fn frame(&self, width: usize, height: usize) -> CameraFrame {
        let position = Vec3::from(self.position);
        let forward = (Vec3::from(self.focal_point) - position).normalize();
        let right = forward.cross(Vec3::from(self.view_up)).normalize();
        let (right, up) = if self.mirrored { (-right, forward.cross(-right)) } else { (right, right.cross(forward)) };
        let half_height =
            if self.parallel_projection { self.parallel_scale } else { (self.view_angle.to_radians() * 0.5).tan() };
        CameraFrame { position, forward, right, up, half_height, parallel: self.parallel_projection, width, height }
    }

    /// A camera looking at the centre of the box `[lo, hi]` from direction `dir` (from the
    /// centre towards the camera), far enough that the box's bounding sphere fills the view.
    pub fn looking_at_box(lo: [f32; 3], hi: [f32; 3], dir: [f32; 3], view_up: [f32; 3], view_angle: f32) -> Camera {
        let lo = Vec3::from(lo);
        let hi = Vec3::from(hi);
        let centre = (lo + hi) * 0.5;
        let radius = (hi - lo).length() * 0.5;
        Self::looking_at_sphere(centre.into(), radius, dir, view_up, view_angle)
    }

    /// A camera looking at `centre` from direction `dir` (from the centre towards the camera),
    /// far enough that the sphere of `radius` around it fills the view.
    pub fn looking_at_sphere(
        centre: [f32; 3],
        radius: f32,
        dir: [f32; 3],
        view_up: [f32; 3],
        view_angle: f32,
    ) -> Camera {
        let centre = Vec3::from(centre);
        let dist = radius / (view_angle.to_radians() * 0.5).sin();
        let position = centre + Vec3::from(dir).normalize() * dist;
        Camera {
            position: position.into(),
            focal_point: centre.into(),
            view_up,
            view_angle,
            parallel_projection: false,
            parallel_scale: radius,
            mirrored: false,
        }
    }

    /// The camera moved by a rigid map (`point` for positions, `direction` for directions;
    /// `mirrors`: the map has a mirror in it), computed in f64: a world camera taken into a
    /// volume's grid space. Its rays are the map's images of this camera's rays, pixel for
    /// pixel, so it renders the same picture of the mapped scene.
    pub fn moved(
        &self,
        point: impl Fn([f64; 3]) -> [f64; 3],
        direction: impl Fn([f64; 3]) -> [f64; 3],
        mirrors: bool,
    ) -> Camera {
        let f64s = |v: [f32; 3]| v.map(f64::from);
        let f32s = |v: [f64; 3]| v.map(|x| x as f32);
        Camera {
            position: f32s(point(f64s(self.position))),
            focal_point: f32s(point(f64s(self.focal_point))),
            view_up: f32s(direction(f64s(self.view_up))),
            mirrored: self.mirrored != mirrors,
            ..self.clone()
        }
    }

    /// Distance from the position to the focal point.
    pub fn distance(&self) -> f32 {
        (Vec3::from(self.focal_point) - Vec3::from(self.position)).length()
    }

    // Camera manipulation with the semantics of VTK's vtkCamera, so that a camera script written
    // against ParaView/VTK moves our camera the same way. Computed in f64 so that long chains
    // (hundreds of path frames) do not drift; angles are in degrees, positive by the right-hand
    // rule about the stated axis.

    /// Rotates the position about the view-up vector through the focal point (vtkCamera::Azimuth:
    /// positive moves the camera to its right). The view up is unchanged.
    pub fn azimuth(&mut self, deg: f32) -> &mut Self {
        let axis = to_f64(self.view_up);
        self.orbit_about(axis, deg, false)
    }

    /// Rotates the position about `-(forward × view_up)` through the focal point
    /// (vtkCamera::Elevation: positive moves the camera up), and rotates the orthogonalised view
    /// up with it. That is VTK's Elevation followed by OrthogonalizeViewUp (what ParaView's
    /// interactor does) as long as the view does not pass over the view-up pole; past it, VTK
    /// flips the image and this keeps turning smoothly.
    pub fn elevation(&mut self, deg: f32) -> &mut Self {
        let f = self.basis();
        self.orbit_about(-f.right, deg, true)
    }

    /// Rotates the view up about the direction of projection (vtkCamera::Roll).
    pub fn roll(&mut self, deg: f32) -> &mut Self {
        let f = self.basis();
        let up = DQuat::from_axis_angle(f.forward, f64::from(deg).to_radians()) * to_f64(self.view_up);
        self.view_up = to_f32(up);
        self
    }

    /// Moves the position towards the focal point to `distance / factor` (vtkCamera::Dolly:
    /// `factor > 1` comes closer). A factor that is not positive and finite is ignored, as in VTK.
    pub fn dolly(&mut self, factor: f32) -> &mut Self {
        if factor > 0.0 && factor.is_finite() {
            let f = self.basis();
            let fp = to_f64(self.focal_point);
            self.position = to_f32(fp - f.forward * (f.distance / f64::from(factor)));
        }
        self
    }

    /// Narrows the view angle by `factor` (or divides the parallel scale, for parallel
    /// projection), as vtkCamera::Zoom; the view angle is clamped to VTK's [1e-8, 179] degrees.
    /// A factor that is not positive and finite is ignored.
    pub fn zoom(&mut self, factor: f32) -> &mut Self {
        if factor > 0.0 && factor.is_finite() {
            if self.parallel_projection {
                self.parallel_scale /= factor;
            } else {
                self.view_angle = (self.view_angle / factor).clamp(1e-8, 179.0);
            }
        }
        self
    }

    /// Moves position and focal point by `dx` along the image's right and `dy` along its up
    /// (world units in the view plane), so the view direction is unchanged.
    pub fn pan(&mut self, dx: f32, dy: f32) -> &mut Self {
        let f = self.basis();
        let delta = f.right * f64::from(dx) + f.up * f64::from(dy);
        self.position = to_f32(to_f64(self.position) + delta);
        self.focal_point = to_f32(to_f64(self.focal_point) + delta);
        self
    }

    /// Makes `view_up` a unit vector orthogonal to the view direction, in the plane of the view
    /// direction and the old view up (vtkCamera::OrthogonalizeViewUp).
    pub fn orthogonalize_view_up(&mut self) -> &mut Self {
        self.view_up = to_f32(self.basis().up);
        self
    }

    /// Rotates the position (and, when `with_up`, the orthogonalised view up) by `deg` about
    /// `axis` through the focal point.
    fn orbit_about(&mut self, axis: DVec3, deg: f32, with_up: bool) -> &mut Self {
        let q = DQuat::from_axis_angle(axis.normalize(), f64::from(deg).to_radians());
        let fp = to_f64(self.focal_point);
        if with_up {
            self.view_up = to_f32(q * self.basis().up);
        }
        self.position = to_f32(fp + q * (to_f64(self.position) - fp));
        self
    }

    /// The camera's orthonormal frame in f64.
    fn basis(&self) -> Basis {
        let offset = to_f64(self.focal_point) - to_f64(self.position);
        let distance = offset.length();
        let forward = offset / distance;
        let right = forward.cross(to_f64(self.view_up)).normalize();
        Basis { forward, right, up: right.cross(forward), distance }
    }
}

/// Orthonormal camera frame in f64, for manipulation.
struct Basis {
    forward: DVec3,
    right: DVec3,
    up: DVec3,
    distance: f64,
}

/// A stored (f32) vector in f64, for computation.
pub(crate) fn to_f64(v: [f32; 3]) -> DVec3 {
    Vec3::from(v).as_dvec3()
}

/// A computed vector back in the stored precision.
pub(crate) fn to_f32(v: DVec3) -> [f32; 3] {
    v.as_vec3().into()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_pixel_looks_at_the_focal_point() {
        let cam = Camera {
            position: [0.0, 0.0, 10.0],
            focal_point: [0.0, 0.0, 0.0],
            view_up: [0.0, 1.0, 0.0],
            view_angle: 30.0,
            parallel_projection: false,
            parallel_scale: 1.0,
            mirrored: false,
        };
        let f = cam.frame(3, 3);
        let r = f.ray(1, 1);
        assert!((r.dir - Vec3::new(0.0, 0.0, -1.0)).length() < 1e-6);
        // Row 0 is the top: its ray points up.
        assert!(f.ray(1, 0).dir.y > 0.0);
        // Right is forward x up.
        assert!(f.ray(2, 1).dir.x > 0.0);
    }
}
