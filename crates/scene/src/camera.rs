//! The camera, in VTK/ParaView terms (position, focal point, view up, vertical view angle;
//! optional parallel projection with `parallel_scale` = half the view height), and the ray of
//! each pixel (conventions: through the pixel centre, row 0 at the top).

use crate::error::{read_json, SceneError};
use glam::Vec3;
use serde::{Deserialize, Serialize};
use std::path::Path;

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

impl CameraFrame {
    /// The ray through the centre of pixel `(px, py)`.
    #[inline]
    pub fn ray(&self, px: usize, py: usize) -> Ray {
        let aspect = self.width as f32 / self.height as f32;
        let x = (2.0 * (px as f32 + 0.5) / self.width as f32 - 1.0) * aspect * self.half_height;
        let y = (1.0 - 2.0 * (py as f32 + 0.5) / self.height as f32) * self.half_height;
        if self.parallel {
            Ray {
                origin: self.position + x * self.right + y * self.up,
                dir: self.forward,
            }
        } else {
            Ray {
                origin: self.position,
                dir: (self.forward + x * self.right + y * self.up).normalize(),
            }
        }
    }
}

impl Camera {
    /// Reads a camera JSON file and checks it describes a usable view.
    pub fn from_json_file(path: &Path) -> Result<Self, SceneError> {
        let cam: Camera = read_json(path)?;
        cam.validate(path)?;
        Ok(cam)
    }

    /// Checks the camera is usable: finite values, position away from the focal point, view up
    /// not parallel to the view direction, a view angle in (0, 180), a positive parallel scale.
    pub fn validate(&self, path: &Path) -> Result<(), SceneError> {
        let all = self.position.iter().chain(&self.focal_point).chain(&self.view_up);
        if all.clone().any(|v| !v.is_finite()) {
            return Err(SceneError::field(path, "position/focal_point/view_up", "values must be finite"));
        }
        let fwd = Vec3::from(self.focal_point) - Vec3::from(self.position);
        if fwd.length() <= f32::EPSILON {
            return Err(SceneError::field(path, "focal_point", "must differ from `position`"));
        }
        let up = Vec3::from(self.view_up);
        if up.length() <= f32::EPSILON || fwd.normalize().cross(up.normalize()).length() < 1e-6 {
            return Err(SceneError::field(path, "view_up", "must be non-zero and not parallel to the view direction"));
        }
        if !(self.view_angle > 0.0 && self.view_angle < 180.0) {
            return Err(SceneError::field(path, "view_angle", format!("{} is not in (0, 180) degrees", self.view_angle)));
        }
        if self.parallel_projection && !(self.parallel_scale > 0.0 && self.parallel_scale.is_finite()) {
            return Err(SceneError::field(path, "parallel_scale", "must be positive with parallel_projection"));
        }
        Ok(())
    }

    /// The frame for a `width` × `height` image; `view_up` is orthogonalised.
    pub fn frame(&self, width: usize, height: usize) -> CameraFrame {
        let position = Vec3::from(self.position);
        let forward = (Vec3::from(self.focal_point) - position).normalize();
        let right = forward.cross(Vec3::from(self.view_up)).normalize();
        let up = right.cross(forward);
        let half_height = if self.parallel_projection {
            self.parallel_scale
        } else {
            (self.view_angle.to_radians() * 0.5).tan()
        };
        CameraFrame {
            position,
            forward,
            right,
            up,
            half_height,
            parallel: self.parallel_projection,
            width,
            height,
        }
    }

    /// A camera looking at the centre of the box `[lo, hi]` from direction `dir` (from the
    /// centre towards the camera), far enough that the box's bounding sphere fills the view.
    pub fn looking_at_box(lo: [f32; 3], hi: [f32; 3], dir: [f32; 3], view_up: [f32; 3], view_angle: f32) -> Camera {
        let lo = Vec3::from(lo);
        let hi = Vec3::from(hi);
        let centre = (lo + hi) * 0.5;
        let radius = (hi - lo).length() * 0.5;
        let dist = radius / (view_angle.to_radians() * 0.5).sin();
        let position = centre + Vec3::from(dir).normalize() * dist;
        Camera {
            position: position.into(),
            focal_point: centre.into(),
            view_up,
            view_angle,
            parallel_projection: false,
            parallel_scale: radius,
        }
    }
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
