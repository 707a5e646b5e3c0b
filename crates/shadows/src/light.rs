//! Lights, and the light's view of the volume: a [`CameraFrame`] whose pixels are the texels
//! of the light buffer (parallel projection for a directional light, perspective from a point
//! light), fitted tightly around the volume's box so that every point of the box projects into
//! the buffer. Being a `CameraFrame`, it gives the light rays (`CameraFrame::ray`), the
//! projection of a sample into the buffer (`CameraFrame::to_pixel`, in `PixelOrder::Ndc`), the
//! light-space cost grid (`sortfirst_render::cost`) and the bricks of a light sub-frustum
//! (`sortfirst_render::frustum`) with the ray caster's own code.

use crate::ShadowError;
use glam::Vec3;
use serde::{Deserialize, Serialize};
use sortfirst_scene::camera::CameraFrame;
#[cfg(test)]
use sortfirst_scene::PixelOrder;

/// Where the light comes from.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LightKind {
    /// Parallel light travelling along `dir` (from the light into the scene; a headlight has
    /// `dir` = the camera's view direction). Need not be normalised.
    Directional { dir: [f32; 3] },
    /// Light spreading from `position` (world units). Must lie outside the volume's box, such
    /// that no light ray through the box runs parallel to the slices.
    Point { position: [f32; 3] },
}

/// A light: a sample with light transmittance `T` is lit by `ambient + T · color · intensity`
/// per channel.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Light {
    pub kind: LightKind,
    pub color: [f32; 3],
    pub intensity: f32,
    pub ambient: f32,
}

impl Light {
    /// A white directional light of intensity 1 and no ambient term.
    pub fn directional(dir: [f32; 3]) -> Self {
        Self { kind: LightKind::Directional { dir }, color: [1.0; 3], intensity: 1.0, ambient: 0.0 }
    }

    /// A white point light of intensity 1 and no ambient term.
    pub fn point(position: [f32; 3]) -> Self {
        Self { kind: LightKind::Point { position }, color: [1.0; 3], intensity: 1.0, ambient: 0.0 }
    }

    pub(crate) fn validate(&self) -> Result<(), ShadowError> {
        let bad = |m: &str| Err(ShadowError::BadLight(m.to_string()));
        let v = match self.kind {
            LightKind::Directional { dir } | LightKind::Point { position: dir } => dir,
        };
        if v.iter().chain(&self.color).chain([&self.intensity, &self.ambient]).any(|x| !x.is_finite()) {
            return bad("values must be finite");
        }
        if let LightKind::Point { position } = self.kind {
            let limit = sortfirst_scene::camera::MAX_COORDINATE;
            if position.iter().any(|c| c.abs() > limit) {
                return Err(ShadowError::BadLight(format!(
                    "point light at {position:?}: beyond ±{limit:e} world units (as cameras); for a light that \
                     far away, use a directional light (dir:X,Y,Z) along its direction"
                )));
            }
        }
        if matches!(self.kind, LightKind::Directional { .. }) && Vec3::from(v).length() <= 1e-12 {
            return bad("the direction of a directional light must be non-zero");
        }
        if self.color.iter().chain([&self.intensity, &self.ambient]).any(|&x| x < 0.0) {
            return bad("colour, intensity and ambient must not be negative");
        }
        Ok(())
    }

    /// The light reaching a sample through transmittance `t`, per channel.
    #[inline]
    pub(crate) fn radiance(&self, t: f32) -> [f32; 3] {
        self.color.map(|c| self.ambient + t * c * self.intensity)
    }

    /// The direction the light travels at the volume's centre `centre` (unit length).
    pub(crate) fn direction_at(&self, centre: Vec3) -> Result<Vec3, ShadowError> {
        let d = match self.kind {
            LightKind::Directional { dir } => Vec3::from(dir),
            LightKind::Point { position } => centre - Vec3::from(position),
        };
        if d.length() > 1e-12 {
            Ok(d.normalize())
        } else {
            Err(ShadowError::Geometry("the point light sits at the centre of the volume".into()))
        }
    }
}

/// The eight corners of the box `[lo, hi]`.
pub(crate) fn corners(lo: Vec3, hi: Vec3) -> [Vec3; 8] {
    std::array::from_fn(|i| Vec3::select(glam::BVec3::new(i & 1 != 0, i & 2 != 0, i & 4 != 0), hi, lo))
}

/// The light's view of the box `[lo, hi]` as a `res × res` frame, the box's projection inside
/// it with half a texel to spare.
pub(crate) fn light_frame(light: &Light, lo: Vec3, hi: Vec3, res: usize) -> Result<CameraFrame, ShadowError> {
    let centre = 0.5 * (lo + hi);
    let radius = 0.5 * (hi - lo).length();
    let forward = light.direction_at(centre)?;
    // Any up perpendicular to the light: the axis least aligned with it, orthogonalised.
    let a = forward.abs().min_position();
    let right = forward.cross(Vec3::AXES[a]).normalize();
    let up = right.cross(forward);
    let (position, parallel) = match light.kind {
        LightKind::Directional { .. } => (centre - forward * (2.0 * radius + 1.0), true),
        LightKind::Point { position } => (Vec3::from(position), false),
    };
    let mut extent = 0.0f32;
    for c in corners(lo, hi) {
        let q = c - position;
        let (x, y, z) = (q.dot(right), q.dot(up), q.dot(forward));
        let w = if parallel {
            1.0
        } else if z > 1e-4 * radius.max(f32::MIN_POSITIVE) {
            z
        } else {
            return Err(ShadowError::Geometry("part of the volume lies behind or beside the point light".into()));
        };
        extent = extent.max((x / w).abs()).max((y / w).abs());
    }
    let half_height = (extent * (1.0 + 1.0 / res as f32)).max(f32::MIN_POSITIVE);
    Ok(CameraFrame { position, forward, right, up, half_height, parallel, width: res, height: res })
}

/// Bounds in continuous pixel coordinates of `frame`, `None` where unbounded:
/// `[x_min, x_max, y_min, y_max]`.
pub(crate) type PixelBounds = [Option<f32>; 4];

/// The part `[t0, t1]` of the ray `o + t d` that projects inside `bounds` of `frame`, or
/// `None`. Each bound is a plane through the light (a half-space linear in the point), so the
/// part is one interval: the ray clipped by the side planes of a light sub-frustum.
pub(crate) fn clip_ray(
    frame: &CameraFrame,
    bounds: &PixelBounds,
    o: Vec3,
    d: Vec3,
    (mut t0, mut t1): (f32, f32),
) -> Option<(f32, f32)> {
    // w(q) = wn · q + wc: the projective divisor (1 for parallel projection).
    let (wn, wc) = if frame.parallel { (Vec3::ZERO, 1.0) } else { (frame.forward, 0.0) };
    // Each constraint g(q) = n · q + c ≥ 0 with q = p − position.
    let (r, u) = (frame.right, frame.up);
    let constraints = [
        bounds[0].map(|x| (r - frame.image_x(x) * wn, -frame.image_x(x) * wc)),
        bounds[1].map(|x| (frame.image_x(x) * wn - r, frame.image_x(x) * wc)),
        bounds[2].map(|y| (frame.image_y(y) * wn - u, frame.image_y(y) * wc)),
        bounds[3].map(|y| (u - frame.image_y(y) * wn, -frame.image_y(y) * wc)),
    ];
    let q0 = o - frame.position;
    for (n, c) in constraints.into_iter().flatten() {
        let alpha = n.dot(q0) + c;
        let beta = n.dot(d);
        if beta > 0.0 {
            t0 = t0.max(-alpha / beta);
        } else if beta < 0.0 {
            t1 = t1.min(-alpha / beta);
        } else if alpha < 0.0 {
            return None;
        }
    }
    (t0 <= t1).then_some((t0, t1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_inverts_the_frame_rays_and_the_box_fits() {
        let (lo, hi) = (Vec3::ZERO, Vec3::new(40.0, 20.0, 30.0));
        for light in [Light::directional([0.3, -1.0, 0.2]), Light::point([-30.0, 70.0, 90.0])] {
            let f = light_frame(&light, lo, hi, 64).unwrap();
            for (px, py) in [(0, 0), (13, 50), (63, 63)] {
                let ray = f.ray(px, py);
                let (x, y) = f.to_pixel(ray.origin + ray.dir * 55.0, PixelOrder::Ndc);
                assert!((x - (px as f32 + 0.5)).abs() < 1e-3 && (y - (py as f32 + 0.5)).abs() < 1e-3, "{x} {y}");
            }
            for c in corners(lo, hi) {
                let (x, y) = f.to_pixel(c, PixelOrder::Ndc);
                assert!((0.0..64.0).contains(&x) && (0.0..64.0).contains(&y), "{light:?}: corner at {x} {y}");
            }
        }
    }

    #[test]
    fn clipped_rays_project_inside_the_bounds() {
        let (lo, hi) = (Vec3::ZERO, Vec3::splat(30.0));
        for light in [Light::directional([0.1, 0.2, -1.0]), Light::point([15.0, 5.0, 80.0])] {
            let f = light_frame(&light, lo, hi, 32).unwrap();
            let bounds = [Some(8.0), Some(20.0), None, Some(12.5)];
            let (o, d) = (Vec3::new(-10.0, 12.0, 14.0), Vec3::new(1.0, 0.2, 0.1).normalize());
            let (t0, t1) = clip_ray(&f, &bounds, o, d, (0.0, 100.0)).unwrap();
            for i in 0..=20 {
                let t = t0 + (t1 - t0) * i as f32 / 20.0;
                let (x, y) = f.to_pixel(o + d * t, PixelOrder::Ndc);
                assert!((8.0 - 1e-3..=20.0 + 1e-3).contains(&x) && y <= 12.5 + 1e-3, "{x} {y}");
            }
        }
    }

    #[test]
    fn bad_lights_are_errors() {
        assert!(Light::directional([0.0; 3]).validate().is_err());
        assert!(Light { intensity: -1.0, ..Light::point([1.0; 3]) }.validate().is_err());
        assert!(Light::point([f32::NAN, 0.0, 0.0]).validate().is_err());
        let inside = light_frame(&Light::point([5.0, 5.0, 5.0]), Vec3::ZERO, Vec3::splat(20.0), 16);
        assert!(matches!(inside, Err(ShadowError::Geometry(_))));
    }
}
