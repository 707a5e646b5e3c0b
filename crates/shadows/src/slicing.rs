//! The slices of half-angle slicing: their axis (the half vector), their order and lattice, and
//! the per-ray bookkeeping that turns "rasterise slice `k`" into "the point of this ray on
//! plane `k`".
//!
//! Slice `k` is the plane `h · p = first + k · spacing`, `k` in `0..n_slices`, covering the
//! volume's box. A ray `o + t d` meets it at `t_k = (first + k · spacing − h · o) / (h · d)`;
//! consecutive samples of one ray are `spacing / |h · d|` apart, so each ray has one opacity
//! correction. Every unit computes these numbers from the same inputs by the same operations,
//! so a sample's position does not depend on which unit takes it.

use crate::light::{corners, light_frame, Light, LightKind};
use crate::single::ShadowParams;
use crate::ShadowError;
use glam::Vec3;
use sortfirst_render::dda::intersect_box;
use sortfirst_render::{Classifier, Clip};
use sortfirst_scene::camera::CameraFrame;
use sortfirst_volume::BrickSource;

/// At most this many slices per frame.
pub const MAX_SLICES: usize = 1 << 20;

/// Smallest `|h · d|` (cosine between a ray and the slice normal) the slicing accepts: rays
/// closer to parallel with the slices would take far apart, heavily corrected samples.
const MIN_COSINE: f32 = 1e-3;

/// The slices of one frame and the light's view of the volume.
#[derive(Clone, Copy, Debug)]
pub struct SliceGeometry {
    /// The slice normal `h` (unit length): the half vector of the view direction and the light
    /// direction, or of the view direction inverted and the light direction.
    pub axis: Vec3,
    /// Whether the light lies in the opposite hemisphere: slices are then visited back to front
    /// for the eye (and front to back for the light, always).
    pub back_to_front: bool,
    /// `h · p` of slice 0, and the distance between slices along `h` (world units).
    pub first: f32,
    pub spacing: f32,
    pub n_slices: usize,
    /// The light buffer's frame: texel `(i, j)` is its pixel `(i, j)`.
    pub light_frame: CameraFrame,
    /// The volume's box in world space.
    pub lo: Vec3,
    pub hi: Vec3,
    /// The crop box and clip plane of the frame ([`ShadowParams::clip`]).
    pub clip: Clip,
}

impl SliceGeometry {
    /// The slices for `frame` and `light` over the box of `source`: spacing
    /// `params.slice_spacing`, else the classifier's sample distance.
    pub fn new<S: BrickSource + ?Sized>(
        source: &S,
        cls: &Classifier,
        frame: &CameraFrame,
        light: &Light,
        params: &ShadowParams,
    ) -> Result<Self, ShadowError> {
        light.validate()?;
        params.validate()?;
        let spacing = params.slice_spacing.unwrap_or(cls.sample_distance());
        let dims = source.grid().dims();
        let lo = Vec3::from(source.origin());
        let hi = lo + Vec3::from(std::array::from_fn(|a| (dims[a] as f32 - 1.0) * source.spacing()[a]));
        let centre = 0.5 * (lo + hi);
        let v = frame.forward;
        let l = light.direction_at(centre)?;
        let back_to_front = v.dot(l) < 0.0;
        let axis = if back_to_front { l - v } else { v + l }.normalize();
        // Every ray into the box must cross the slices in one direction: the eye's rays in the
        // direction of `v` along `h`, the light's rays in increasing `h · p`.
        let eye_sign = if back_to_front { -1.0 } else { 1.0 };
        for c in corners(lo, hi) {
            if !frame.parallel && eye_sign * axis.dot((c - frame.position).normalize_or_zero()) < MIN_COSINE {
                return Err(ShadowError::Geometry("the camera sees part of the volume along the slices".into()));
            }
            if let LightKind::Point { position } = light.kind {
                if axis.dot((c - Vec3::from(position)).normalize_or_zero()) < MIN_COSINE {
                    return Err(ShadowError::Geometry(
                        "the point light shines along the slices into the volume".into(),
                    ));
                }
            }
        }
        let (s_lo, s_hi) = corners(lo, hi)
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), c| (a.min(axis.dot(*c)), b.max(axis.dot(*c))));
        let n = ((s_hi - s_lo) / spacing).ceil().max(1.0);
        if n > MAX_SLICES as f32 {
            return Err(ShadowError::BadParams {
                field: "slice_spacing",
                message: format!("{spacing} gives {n} slices (at most {MAX_SLICES})"),
            });
        }
        Ok(Self {
            axis,
            back_to_front,
            first: s_lo + 0.5 * spacing,
            spacing,
            n_slices: n as usize,
            light_frame: light_frame(light, lo, hi, params.light_resolution)?,
            lo,
            hi,
            clip: params.clip,
        })
    }

    /// `h · p` of slice `k`.
    #[inline]
    fn plane(&self, k: u32) -> f32 {
        self.first + k as f32 * self.spacing
    }

    /// The slices `k0..k1` whose plane the ray meets for `t` in `[t0, t1]`
    /// (`s = ho + t · hd`).
    fn slice_range(&self, ho: f32, hd: f32, t0: f32, t1: f32) -> (u32, u32) {
        let (a, b) = (ho + t0 * hd, ho + t1 * hd);
        let (a, b) = (a.min(b), a.max(b));
        let n = self.n_slices as f32;
        let k0 = ((a - self.first) / self.spacing).ceil().clamp(0.0, n);
        let k1 = (((b - self.first) / self.spacing).floor() + 1.0).clamp(0.0, n);
        (k0 as u32, k1 as u32)
    }

    /// The slice samples of the ray `o + t d` (`d` of unit length) inside the volume's box, for
    /// a classifier of sample distance `dt`; `None` if it has none.
    pub(crate) fn ray(&self, o: Vec3, d: Vec3, dt: f32) -> Option<SliceRay> {
        let (t0, t1) = intersect_box(o - self.lo, d, self.hi - self.lo)?;
        let hd = self.axis.dot(d);
        if hd.abs() < MIN_COSINE {
            return None;
        }
        let ho = self.axis.dot(o);
        let (k0, k1) = self.slice_range(ho, hd, t0, t1);
        (k0 < k1).then_some(SliceRay { o, d, ho, inv_hd: 1.0 / hd, exponent: self.spacing / hd.abs() / dt, k0, k1 })
    }

    /// `ray` restricted to the slices whose point lies in `[t0, t1]`, with one slice to spare
    /// either side (for rounding); `None` if none is left.
    pub(crate) fn restrict(&self, ray: &SliceRay, (t0, t1): (f32, f32)) -> Option<SliceRay> {
        let (k0, k1) = self.slice_range(ray.ho, 1.0 / ray.inv_hd, t0, t1);
        let (k0, k1) = (k0.saturating_sub(1).max(ray.k0), (k1 + 1).min(ray.k1));
        (k0 < k1).then_some(SliceRay { k0, k1, ..*ray })
    }

    /// The point of `ray` on slice `k`.
    #[inline]
    pub(crate) fn point(&self, ray: &SliceRay, k: u32) -> Vec3 {
        ray.o + ray.d * ((self.plane(k) - ray.ho) * ray.inv_hd)
    }
}

/// One eye or light ray as the slices see it.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SliceRay {
    pub o: Vec3,
    pub d: Vec3,
    /// `h · o` and `1 / (h · d)`.
    ho: f32,
    inv_hd: f32,
    /// The opacity correction of this ray: its step between slices over the classifier's
    /// sample distance.
    pub exponent: f32,
    /// The slices `k0..k1` it samples.
    pub k0: u32,
    pub k1: u32,
}

impl SliceRay {
    #[inline]
    pub fn samples(&self, k: u32) -> bool {
        (self.k0..self.k1).contains(&k)
    }
}
