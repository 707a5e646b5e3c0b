//! The shadowed renderer on one unit, and the slice loop that a unit of the hybrid partition
//! runs on its share of the samples.
//!
//! Per slice, in order: the eye pass (every eye pixel whose ray meets the slice inside the
//! volume takes the sample there, lit through the light buffer as it stands, i.e. attenuated
//! by the slices before this one) and then the light pass (every light texel attenuates by its
//! own sample on the slice). Both passes run rows in parallel; a pixel's and a texel's value
//! depend only on its ray, never on the row split or thread.

use crate::composite::Fragment;
use crate::light::{clip_ray, Light, PixelBounds};
use crate::sampler::Sampler;
use crate::slicing::{SliceGeometry, SliceRay};
use crate::ShadowError;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sortfirst_composite::{over_alpha, Rect};
use sortfirst_render::frustum::frustum_bricks;
use sortfirst_render::{Classifier, Clip, Image, Visibility};
use sortfirst_scene::camera::{CameraFrame, PixelOrder};
use sortfirst_volume::BrickSource;
use std::sync::atomic::{AtomicU64, Ordering};

/// How a shadowed frame is rendered.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShadowParams {
    /// Distance between slices along the slice normal (world units); `None`: the classifier's
    /// sample distance.
    pub slice_spacing: Option<f32>,
    /// Texels per side of the square light buffer.
    pub light_resolution: usize,
    /// `false` forces the light transmittance to 1 (no light buffer is computed): the image is
    /// then the unshadowed emission–absorption image lit by `ambient + colour · intensity`.
    pub shadows: bool,
    /// The part of the volume that is there (the ray caster's crop box and clip plane): what
    /// lies outside neither shows nor casts a shadow.
    #[serde(skip)]
    pub clip: Clip,
}

impl Default for ShadowParams {
    fn default() -> Self {
        Self { slice_spacing: None, light_resolution: 512, shadows: true, clip: Clip::default() }
    }
}

/// The largest light buffer side accepted (`2^14`: 1 GiB of opacities).
pub const MAX_LIGHT_RESOLUTION: usize = 1 << 14;

impl ShadowParams {
    pub(crate) fn validate(&self) -> Result<(), ShadowError> {
        self.clip.check().map_err(|message| ShadowError::BadParams { field: "clip", message })?;
        if let Some(s) = self.slice_spacing {
            if !(s > 0.0 && s.is_finite()) {
                return Err(ShadowError::BadParams { field: "slice_spacing", message: format!("{s} is not positive") });
            }
        }
        if !(1..=MAX_LIGHT_RESOLUTION).contains(&self.light_resolution) {
            return Err(ShadowError::BadParams {
                field: "light_resolution",
                message: format!("{} is not in 1..={MAX_LIGHT_RESOLUTION}", self.light_resolution),
            });
        }
        Ok(())
    }
}

/// What one slice loop did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShadowStats {
    pub slices: usize,
    /// Whether the eye composited back to front (light in the opposite hemisphere).
    pub back_to_front: bool,
    /// Samples interpolated for the eye and for the light (empty bricks skipped, not counted).
    pub eye_samples: u64,
    pub light_samples: u64,
}

/// Renders the whole screen of `frame` with shadows from `light`: premultiplied RGBA on a
/// transparent black background, like the ray caster.
///
/// `source` must hold every non-empty brick ([`ShadowError::MissingBrick`] otherwise).
pub fn render_shadowed<S: BrickSource + ?Sized>(
    source: &S,
    vis: &Visibility,
    cls: &Classifier,
    frame: &CameraFrame,
    light: &Light,
    params: &ShadowParams,
) -> Result<(Image, ShadowStats), ShadowError> {
    let geom = SliceGeometry::new(source, cls, frame, light, params)?;
    let res = params.light_resolution;
    let light_rect = Rect::full(res, res);
    let slicer = Slicer::new(source, vis, cls, &geom, light, params.shadows, light_rect);
    slicer.check_holds(source)?;
    let eye = RayRows::eye(&geom, frame, cls.sample_distance(), None, Rect::full(frame.width, frame.height));
    let (fragments, stats) = slicer.run(source, &eye, None);
    let pixels = fragments.iter().map(|f| f.rgba).collect();
    Ok((Image { width: frame.width, height: frame.height, pixels }, stats))
}

/// Rays by row: per image row the rays that take samples (with their column) and the range of
/// slices any of them samples.
pub(crate) struct RayRows {
    width: usize,
    rows: Vec<Vec<(u32, SliceRay)>>,
    slices: Vec<(u32, u32)>,
}

impl RayRows {
    fn from_rows(width: usize, rows: Vec<Vec<(u32, SliceRay)>>) -> Self {
        let slices = rows
            .iter()
            .map(|r| r.iter().fold((u32::MAX, 0), |(a, b), (_, ray)| (a.min(ray.k0), b.max(ray.k1))))
            .collect();
        Self { width, rows, slices }
    }

    /// The eye rays of the pixels `pixels` of `frame` (the others take no sample), each
    /// clipped to the part that projects inside `clip` on the light's image plane (a unit's
    /// light sub-frustum, with a margin) when given.
    pub(crate) fn eye(
        geom: &SliceGeometry,
        frame: &CameraFrame,
        dt: f32,
        clip: Option<&PixelBounds>,
        pixels: Rect,
    ) -> Self {
        let rows = (0..frame.height)
            .into_par_iter()
            .map(|y| {
                if !(pixels.y0..pixels.y0 + pixels.height).contains(&y) {
                    return Vec::new();
                }
                (pixels.x0..pixels.x0 + pixels.width)
                    .filter_map(|x| {
                        let r = frame.ray(x, y);
                        let ray = geom.ray(r.origin, r.dir, dt)?;
                        let ray = match clip {
                            None => ray,
                            Some(bounds) => {
                                let t = clip_ray(&geom.light_frame, bounds, r.origin, r.dir, (0.0, f32::INFINITY))?;
                                geom.restrict(&ray, t)?
                            }
                        };
                        Some((x as u32, ray))
                    })
                    .collect()
            })
            .collect();
        Self::from_rows(frame.width, rows)
    }

    /// The light rays of the texels in `rect`.
    fn light(geom: &SliceGeometry, dt: f32, rect: Rect) -> Self {
        let lf = &geom.light_frame;
        let rows = (0..lf.height)
            .into_par_iter()
            .map(|y| {
                if !(rect.y0..rect.y0 + rect.height).contains(&y) {
                    return Vec::new();
                }
                (rect.x0..rect.x0 + rect.width)
                    .filter_map(|x| {
                        let r = lf.ray(x, y);
                        Some((x as u32, geom.ray(r.origin, r.dir, dt)?))
                    })
                    .collect()
            })
            .collect();
        Self::from_rows(lf.width, rows)
    }
}

/// The slice loop over one set of eye rays and light texels. It reads no brick itself: each run
/// of slices samples the [`BrickSource`] it is given, so a unit may hold every brick it needs
/// for the whole loop ([`Slicer::run`]) or only those of the slices at hand ([`Sweep`]).
pub(crate) struct Slicer<'a> {
    vis: &'a Visibility,
    cls: &'a Classifier,
    geom: &'a SliceGeometry,
    light: &'a Light,
    shadows: bool,
    light_rows: RayRows,
    /// The non-empty bricks the light sub-frustum of the light texels computed meets (every
    /// brick a sample of the loop can fall in), in brick order.
    pub needed: Vec<usize>,
}

/// A slice loop in progress: the light buffer and the eye fragments between runs of slices.
pub(crate) struct Sweep {
    light_buf: Vec<f32>,
    fragments: Vec<Fragment>,
    eye_samples: u64,
    light_samples: u64,
}

impl<'a> Slicer<'a> {
    /// A slice loop computing the light texels of `light_rect`, over the bricks of `source`'s
    /// grid.
    pub(crate) fn new<S: BrickSource + ?Sized>(
        source: &S,
        vis: &'a Visibility,
        cls: &'a Classifier,
        geom: &'a SliceGeometry,
        light: &'a Light,
        shadows: bool,
        light_rect: Rect,
    ) -> Self {
        let needed = frustum_bricks(source, vis, &geom.light_frame, light_rect);
        let light_rows = if shadows {
            RayRows::light(geom, cls.sample_distance(), light_rect)
        } else {
            RayRows::from_rows(0, Vec::new())
        };
        Self { vis, cls, geom, light, shadows, light_rows, needed }
    }

    pub(crate) fn geom(&self) -> &SliceGeometry {
        self.geom
    }

    /// [`ShadowError::MissingBrick`] unless `source` holds every brick the loop needs.
    pub(crate) fn check_holds<S: BrickSource + ?Sized>(&self, source: &S) -> Result<(), ShadowError> {
        match self.needed.iter().find(|&&b| source.brick(b).is_none()) {
            Some(&brick) => Err(ShadowError::MissingBrick { brick }),
            None => Ok(()),
        }
    }

    /// The slices some eye ray of `eye` or some light texel samples (a unit's share is a part
    /// of the volume's).
    pub(crate) fn slice_range(&self, eye: &RayRows) -> std::ops::Range<u32> {
        let (first, end) = eye.slices.iter().chain(&self.light_rows.slices).fold((u32::MAX, 0), |(a, b), &(k0, k1)| {
            if k0 < k1 {
                (a.min(k0), b.max(k1))
            } else {
                (a, b)
            }
        });
        first..end.min(self.geom.n_slices as u32)
    }

    /// Runs every slice with the bricks of `source` (which holds all of them): the eye rays
    /// `eye` composite into one fragment per pixel. With `owner`, only samples projecting into
    /// that light region are taken (one unit's share).
    pub(crate) fn run<S: BrickSource + ?Sized>(
        &self,
        source: &S,
        eye: &RayRows,
        owner: Option<Rect>,
    ) -> (Vec<Fragment>, ShadowStats) {
        let mut sweep = self.begin(eye);
        self.slices(&mut sweep, source, eye, owner, self.slice_range(eye));
        self.finish(sweep)
    }

    /// A loop before its first slice.
    pub(crate) fn begin(&self, eye: &RayRows) -> Sweep {
        let res = self.geom.light_frame.width;
        Sweep {
            light_buf: vec![0.0f32; res * res],
            fragments: vec![Fragment::EMPTY; eye.width * eye.rows.len()],
            eye_samples: 0,
            light_samples: 0,
        }
    }

    /// The slices `ks`, in order, sampling `source`; a run of slices after another performs the
    /// very operations of one loop over both. Returns a brick a sample fell in that `source`
    /// does not hold (a sample taken as transparent), if any: `source` must hold every
    /// non-empty brick the slices meet.
    pub(crate) fn slices<S: BrickSource + ?Sized>(
        &self,
        sweep: &mut Sweep,
        source: &S,
        eye: &RayRows,
        owner: Option<Rect>,
        ks: std::ops::Range<u32>,
    ) -> Option<usize> {
        let sampler = Sampler::new(source, self.vis, &self.geom.clip);
        let res = self.geom.light_frame.width;
        let eye_samples = AtomicU64::new(0);
        let light_samples = AtomicU64::new(0);
        let Sweep { light_buf, fragments, .. } = sweep;
        for k in ks {
            let lb = &*light_buf;
            fragments
                .par_chunks_mut(eye.width.max(1))
                .zip(eye.rows.par_iter().zip(&eye.slices))
                .filter(|(_, (_, &(k0, k1)))| (k0..k1).contains(&k))
                .for_each(|(out, (rays, _))| {
                    let mut n = 0;
                    for (x, ray) in rays.iter().filter(|(_, r)| r.samples(k)) {
                        n += u64::from(self.eye_sample(&sampler, ray, k, lb, owner, &mut out[*x as usize]));
                    }
                    eye_samples.fetch_add(n, Ordering::Relaxed);
                });
            if self.shadows {
                light_buf
                    .par_chunks_mut(res)
                    .zip(self.light_rows.rows.par_iter().zip(&self.light_rows.slices))
                    .filter(|(_, (_, &(k0, k1)))| (k0..k1).contains(&k))
                    .for_each(|(out, (rays, _))| {
                        let mut n = 0;
                        for (x, ray) in rays.iter().filter(|(_, r)| r.samples(k)) {
                            n += u64::from(self.light_sample(&sampler, ray, k, &mut out[*x as usize]));
                        }
                        light_samples.fetch_add(n, Ordering::Relaxed);
                    });
            }
        }
        sweep.eye_samples += eye_samples.into_inner();
        sweep.light_samples += light_samples.into_inner();
        sampler.missing()
    }

    /// The fragments and statistics of a finished loop.
    pub(crate) fn finish(&self, sweep: Sweep) -> (Vec<Fragment>, ShadowStats) {
        let stats = ShadowStats {
            slices: self.geom.n_slices,
            back_to_front: self.geom.back_to_front,
            eye_samples: sweep.eye_samples,
            light_samples: sweep.light_samples,
        };
        (sweep.fragments, stats)
    }

    /// Slice `k`'s sample on the eye ray `ray`, lit through `light_buf` and composited into
    /// `frag`; whether a sample was interpolated.
    #[inline]
    fn eye_sample<S: BrickSource + ?Sized>(
        &self,
        sampler: &Sampler<S>,
        ray: &SliceRay,
        k: u32,
        light_buf: &[f32],
        owner: Option<Rect>,
        frag: &mut Fragment,
    ) -> bool {
        let p = self.geom.point(ray, k);
        let lf = &self.geom.light_frame;
        let (lx, ly) = if self.shadows || owner.is_some() { lf.to_pixel(p, PixelOrder::Ndc) } else { (0.0, 0.0) };
        if let Some(region) = owner {
            if !region.contains(texel(lx, lf.width), texel(ly, lf.height)) {
                return false;
            }
        }
        let Some(v) = sampler.value(p) else {
            return false;
        };
        let Some((rgb, alpha)) = classify(self.cls, v, ray.exponent) else {
            return true;
        };
        let t = if self.shadows { 1.0 - bilinear(light_buf, lf.width, lx, ly) } else { 1.0 };
        let l = self.light.radiance(t);
        let c = [rgb[0] * l[0], rgb[1] * l[1], rgb[2] * l[2], alpha];
        frag.add(c, k, self.geom.back_to_front);
        true
    }

    /// Slice `k`'s sample on the light ray `ray`, attenuating the texel's opacity `a`.
    #[inline]
    fn light_sample<S: BrickSource + ?Sized>(&self, sampler: &Sampler<S>, ray: &SliceRay, k: u32, a: &mut f32) -> bool {
        let Some(v) = sampler.value(self.geom.point(ray, k)) else {
            return false;
        };
        if let Some((_, alpha)) = classify(self.cls, v, ray.exponent) {
            *a = over_alpha(*a, alpha);
        }
        true
    }
}

/// Premultiplied colour and opacity of stored value `v` for a step of `exponent` times the
/// classifier's sample distance (`alpha' = 1 − (1 − alpha)^exponent`, colour scaled with it);
/// `None` if transparent.
#[inline]
fn classify(cls: &Classifier, v: f32, exponent: f32) -> Option<([f32; 3], f32)> {
    let [r, g, b, a] = cls.lookup(v);
    if a <= 0.0 {
        return None;
    }
    let corrected = if a >= 1.0 { 1.0 } else { 1.0 - (1.0 - a).powf(exponent) };
    let s = corrected / a;
    Some(([r * s, g * s, b * s], corrected))
}

/// The texel (pixel index) holding continuous coordinate `x` on an axis of `n` texels, clamped.
#[inline]
pub(crate) fn texel(x: f32, n: usize) -> usize {
    // `max` maps NaN to 0; the cast saturates.
    (x.max(0.0) as usize).min(n - 1)
}

/// The bilinear opacity of the `res × res` light buffer at continuous coordinates `(x, y)`
/// (texel centres at `i + 0.5`), clamped to the edge.
#[inline]
fn bilinear(buf: &[f32], res: usize, x: f32, y: f32) -> f32 {
    let (fx, fy) = (x - 0.5, y - 0.5);
    let (x0, y0) = (fx.floor(), fy.floor());
    let (tx, ty) = (fx - x0, fy - y0);
    let idx = |v: f32| (v.max(0.0) as usize).min(res - 1);
    let (xa, xb, ya, yb) = (idx(x0), idx(x0 + 1.0), idx(y0), idx(y0 + 1.0));
    let at = |x: usize, y: usize| buf[y * res + x];
    let top = at(xa, ya) + tx * (at(xb, ya) - at(xa, ya));
    let bottom = at(xa, yb) + tx * (at(xb, yb) - at(xa, yb));
    top + ty * (bottom - top)
}
