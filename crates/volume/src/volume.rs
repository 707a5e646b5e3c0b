//! A volume in memory: point samples on a regular grid (conventions: sample `(i, j, k)` sits at
//! `origin + (i, j, k) * spacing`; `i` varies fastest).

use crate::affine::Affine;
use crate::error::VolumeError;
use crate::memory;
use crate::scalar::{Scalar, ScalarType, VoxelData, VoxelSlice};
use crate::{with_voxel_slice, with_voxels};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The largest extent accepted along one axis. Larger values are taken as a corrupt header.
pub const MAX_DIM: u64 = 1 << 20;

/// The range of spacings accepted, in world units per sample (for millimetres: 1 nm to 1 km).
/// Beyond it, lengths squared in single precision overflow or vanish and the image would be
/// black; such a header is taken as corrupt (or in the wrong unit).
pub const SPACING_RANGE: [f32; 2] = [1e-6, 1e6];

/// The largest world coordinate of a volume's box, in smallest spacings: single-precision
/// positions there still resolve a quarter of a voxel.
pub const MAX_COORDINATE_IN_SPACINGS: f32 = (1 << 22) as f32;

/// The largest world coordinate of a volume's box, whatever the spacing (a camera then fits
/// within `sortfirst_scene`'s limit of 1e9 a few diameters away).
pub const MAX_COORDINATE: f32 = 1e8;

/// The linear map from stored values to data units (NIfTI's `scl_slope`/`scl_inter`):
/// `data = slope * stored + inter`. Transfer functions are written in data units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValueScale {
    pub slope: f64,
    pub inter: f64,
}

impl Default for ValueScale {
    fn default() -> Self {
        Self { slope: 1.0, inter: 0.0 }
    }
}

impl ValueScale {
    /// Stored value to data units.
    pub fn to_data(&self, stored: f64) -> f64 {
        self.slope * stored + self.inter
    }

    /// Data units to stored value.
    pub fn to_stored(&self, data: f64) -> f64 {
        (data - self.inter) / self.slope
    }
}

/// What a file header says about a volume, before any sample is read.
#[derive(Clone, Debug, PartialEq)]
pub struct VolumeHeader {
    pub dims: [usize; 3],
    pub spacing: [f32; 3],
    pub origin: [f32; 3],
    pub scalar_type: ScalarType,
    pub value_scale: ValueScale,
    /// Where the samples lie in the world, when the file says ([`Affine`]); `None`: world
    /// space is the grid (`origin + index * spacing`).
    pub affine: Option<Affine>,
}

impl VolumeHeader {
    pub fn voxel_count(&self) -> u64 {
        self.dims.iter().map(|&d| d as u64).product()
    }

    /// The index-to-world affine: the file's, else the axis-aligned grid's.
    pub fn world_affine(&self) -> Affine {
        self.affine.unwrap_or_else(|| Affine::axis_aligned(self.spacing, self.origin))
    }

    /// The axis-aligned world box that holds every sample: the bounding box of the eight
    /// corner samples where the affine puts them.
    pub fn world_box(&self) -> ([f64; 3], [f64; 3]) {
        let a = self.world_affine();
        let corners: [[f64; 3]; 8] = std::array::from_fn(|n| {
            a.apply(std::array::from_fn(|axis| if n >> axis & 1 == 1 { self.dims[axis] as f64 - 1.0 } else { 0.0 }))
        });
        let fold = |pick: fn(f64, f64) -> f64, start: f64| {
            std::array::from_fn(|c| corners.iter().map(|p| p[c]).fold(start, pick))
        };
        (fold(f64::min, f64::INFINITY), fold(f64::max, f64::NEG_INFINITY))
    }

    /// Bytes the samples take in memory.
    pub fn data_bytes(&self) -> u64 {
        self.voxel_count() * self.scalar_type.size_bytes() as u64
    }

    /// Checks the header of `path` describes a volume that can exist and fits in memory: every
    /// dimension in `1..=MAX_DIM`, spacing in [`SPACING_RANGE`], a box within
    /// [`MAX_COORDINATE`] (and [`MAX_COORDINATE_IN_SPACINGS`]), a usable value scale.
    pub fn validate(&self, path: &Path, dims_field: &str, spacing_field: &str) -> Result<(), VolumeError> {
        self.validate_shape(path, dims_field, spacing_field)?;
        memory::check_fits(&format!("{} ({:?} {})", path.display(), self.dims, self.scalar_type), self.data_bytes())
    }

    /// [`VolumeHeader::validate`] without the memory limit: for volumes that are never whole in
    /// memory (a header of a file to stream or brick, a brick store).
    pub fn validate_shape(&self, path: &Path, dims_field: &str, spacing_field: &str) -> Result<(), VolumeError> {
        for (axis, &d) in self.dims.iter().enumerate() {
            if d == 0 || d as u64 > MAX_DIM {
                return Err(VolumeError::field(
                    path,
                    dims_field,
                    format!("dimension {axis} is {d}; each dimension must be between 1 and {MAX_DIM}"),
                ));
            }
        }
        let [lo, hi] = SPACING_RANGE;
        for (axis, &s) in self.spacing.iter().enumerate() {
            if !(s.is_finite() && s > 0.0) {
                return Err(VolumeError::field(
                    path,
                    spacing_field,
                    format!("spacing {axis} is {s}; spacing must be finite and positive (in every format)"),
                ));
            }
            if !(lo..=hi).contains(&s) {
                return Err(VolumeError::field(
                    path,
                    spacing_field,
                    format!(
                        "spacing {axis} is {s:e}, outside {lo:e}..{hi:e} world units; fix the header \
                         (or rescale the volume to another unit)"
                    ),
                ));
            }
        }
        if self.origin.iter().any(|o| !o.is_finite()) {
            return Err(VolumeError::field(path, "origin", "origin must be finite"));
        }
        let min_spacing = self.spacing.iter().copied().fold(f32::INFINITY, f32::min);
        let max_coord = MAX_COORDINATE.min(MAX_COORDINATE_IN_SPACINGS * min_spacing);
        for axis in 0..3 {
            let far = f64::from(self.origin[axis]) + (self.dims[axis] as f64 - 1.0) * f64::from(self.spacing[axis]);
            let reach = f64::from(self.origin[axis]).abs().max(far.abs());
            if reach > f64::from(max_coord) {
                return Err(VolumeError::field(
                    path,
                    "origin",
                    format!(
                        "the volume reaches {reach:e} along axis {axis}, beyond ±{max_coord:e} world units \
                         (at most {MAX_COORDINATE:e}, and {MAX_COORDINATE_IN_SPACINGS:e} of its smallest spacing, \
                         where single-precision positions still resolve its voxels); fix the origin"
                    ),
                ));
            }
        }
        if let Some(a) = &self.affine {
            a.check().map_err(|m| VolumeError::field(path, "orientation", m))?;
            let (lo, hi) = self.world_box();
            let reach = lo.iter().chain(&hi).fold(0f64, |m, v| m.max(v.abs()));
            if reach > f64::from(MAX_COORDINATE) {
                return Err(VolumeError::field(
                    path,
                    "orientation",
                    format!(
                        "the volume reaches {reach:e} world units in world space, beyond ±{MAX_COORDINATE:e}; \
                         fix the origin or translation"
                    ),
                ));
            }
        }
        let vs = self.value_scale;
        if !(vs.slope.is_finite() && vs.slope != 0.0 && vs.inter.is_finite()) {
            return Err(VolumeError::field(
                path,
                "value scale",
                format!("slope {} / intercept {} must be finite, slope non-zero", vs.slope, vs.inter),
            ));
        }
        Ok(())
    }
}

/// Errors unless a stored value range `[lo, hi]` can be rendered: its width must be finite in
/// single precision, or interpolation and the classifier's table compute infinities. (Any f32
/// can be stored and converted; only bricking for rendering needs this.)
pub fn check_renderable_range([lo, hi]: [f32; 2]) -> Result<(), VolumeError> {
    if !(lo.is_finite() && hi.is_finite()) || f64::from(hi) - f64::from(lo) > f64::from(f32::MAX) {
        return Err(VolumeError::Invalid(format!(
            "the samples range from {lo:e} to {hi:e}, a width that overflows single precision (interpolation \
             and the transfer function's table would compute infinities); rescale the values, e.g. to 0..1"
        )));
    }
    Ok(())
}

/// A volume in memory, samples in their stored type.
///
/// Invariants: `data.len() == dims[0] * dims[1] * dims[2]`; float data holds no NaN or Inf
/// (see [`Volume::new`]); `value_range` is the stored minimum and maximum.
#[derive(Clone, Debug)]
pub struct Volume {
    dims: [usize; 3],
    spacing: [f32; 3],
    origin: [f32; 3],
    value_scale: ValueScale,
    affine: Option<Affine>,
    data: VoxelData,
    value_range: [f32; 2],
    nonfinite_replaced: u64,
}

impl Volume {
    /// Builds a volume from its samples.
    ///
    /// Float data: NaN samples are replaced by the smallest finite value of the volume, `+Inf`
    /// by the largest and `-Inf` by the smallest (all-non-finite data becomes 0). The count is
    /// kept in [`Volume::nonfinite_replaced`]. So NaN and Inf never reach interpolation or the image.
    pub fn new(header: &VolumeHeader, mut data: VoxelData) -> Result<Self, VolumeError> {
        let expected = header.voxel_count();
        if data.len() as u64 != expected {
            return Err(VolumeError::Invalid(format!(
                "{} samples for dims {:?} ({} expected)",
                data.len(),
                header.dims,
                expected
            )));
        }
        if data.scalar_type() != header.scalar_type {
            return Err(VolumeError::Invalid(format!(
                "header says {} but the data is {}",
                header.scalar_type,
                data.scalar_type()
            )));
        }
        let nonfinite_replaced = match &mut data {
            VoxelData::F32(v) => sanitize_floats(v),
            _ => 0,
        };
        let value_range = with_voxels!(&data, |v| min_max(v));
        Ok(Self {
            dims: header.dims,
            spacing: header.spacing,
            origin: header.origin,
            value_scale: header.value_scale,
            affine: header.affine,
            data,
            value_range,
            nonfinite_replaced,
        })
    }

    /// A volume from a typed vector, unit spacing, origin 0 (for generators and tests).
    pub fn from_vec<T: Scalar>(dims: [usize; 3], spacing: [f32; 3], data: Vec<T>) -> Result<Self, VolumeError> {
        let header = VolumeHeader {
            dims,
            spacing,
            origin: [0.0; 3],
            scalar_type: T::TYPE,
            value_scale: ValueScale::default(),
            affine: None,
        };
        Self::new(&header, T::wrap(data))
    }

    pub fn header(&self) -> VolumeHeader {
        VolumeHeader {
            dims: self.dims,
            spacing: self.spacing,
            origin: self.origin,
            scalar_type: self.data.scalar_type(),
            value_scale: self.value_scale,
            affine: self.affine,
        }
    }

    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    pub fn spacing(&self) -> [f32; 3] {
        self.spacing
    }

    pub fn origin(&self) -> [f32; 3] {
        self.origin
    }

    pub fn value_scale(&self) -> ValueScale {
        self.value_scale
    }

    /// Where the samples lie in the world, when known ([`VolumeHeader::affine`]).
    pub fn affine(&self) -> Option<Affine> {
        self.affine
    }

    /// The volume placed in the world by `affine` (checked by [`VolumeHeader::validate`]'s
    /// rules when the volume is read; here by [`Affine::check`]).
    pub fn with_affine(mut self, affine: Option<Affine>) -> Result<Self, VolumeError> {
        if let Some(a) = &affine {
            a.check().map_err(VolumeError::Invalid)?;
        }
        self.affine = affine;
        Ok(self)
    }

    pub fn scalar_type(&self) -> ScalarType {
        self.data.scalar_type()
    }

    pub fn data(&self) -> &VoxelData {
        &self.data
    }

    /// Stored minimum and maximum sample.
    pub fn value_range(&self) -> [f32; 2] {
        self.value_range
    }

    /// How many NaN/Inf float samples were replaced on construction.
    pub fn nonfinite_replaced(&self) -> u64 {
        self.nonfinite_replaced
    }

    pub fn voxel_count(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    /// Linear index of sample `(i, j, k)`.
    #[inline]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.dims[0] * (j + self.dims[1] * k)
    }

    /// Sample `(i, j, k)` as a float.
    #[inline]
    pub fn get(&self, i: usize, j: usize, k: usize) -> f32 {
        self.data.get_f32(self.index(i, j, k))
    }

    /// The world-space corners of the volume's box: `origin` and `origin + (dims - 1) * spacing`.
    pub fn world_bounds(&self) -> ([f32; 3], [f32; 3]) {
        let hi = std::array::from_fn(|a| self.origin[a] + (self.dims[a] as f32 - 1.0) * self.spacing[a]);
        (self.origin, hi)
    }

    /// The smallest spacing: the default opacity unit distance (conventions).
    pub fn min_spacing(&self) -> f32 {
        self.spacing.iter().copied().fold(f32::INFINITY, f32::min)
    }

    /// The volume as a [`VolumeView`] of its samples.
    pub fn view(&self) -> VolumeView<'_> {
        VolumeView { header: self.header(), data: self.data.as_slice(), value_range: self.value_range }
    }
}

/// A volume whose samples are borrowed (e.g. from a numpy array, so that bricking reads them
/// where they are), with what a [`Volume`] knows of them. Invariants as [`Volume`]'s: the
/// header's dims and type match the samples, float samples are finite (they cannot be
/// replaced in a buffer that is not ours, so a non-finite one is refused), `value_range` is
/// the stored minimum and maximum.
#[derive(Clone, Debug)]
pub struct VolumeView<'a> {
    header: VolumeHeader,
    data: VoxelSlice<'a>,
    value_range: [f32; 2],
}

impl<'a> VolumeView<'a> {
    /// Checks `data` against `header` and computes the value range.
    pub fn new(header: VolumeHeader, data: VoxelSlice<'a>) -> Result<Self, VolumeError> {
        let expected = header.voxel_count();
        if data.len() as u64 != expected || data.scalar_type() != header.scalar_type {
            return Err(VolumeError::Invalid(format!(
                "{} {} samples for dims {:?} of {} ({} expected)",
                data.len(),
                data.scalar_type(),
                header.dims,
                header.scalar_type,
                expected
            )));
        }
        if let VoxelSlice::F32(v) = data {
            let bad = v.iter().filter(|x| !x.is_finite()).count();
            if let Some(first) = v.iter().position(|x| !x.is_finite()) {
                let [nx, ny, _] = header.dims;
                let (i, j, k) = (first % nx, first / nx % ny, first / (nx * ny));
                return Err(VolumeError::Invalid(format!(
                    "{bad} samples are NaN or infinite (the first at x={i}, y={j}, z={k}); replace them first"
                )));
            }
        }
        let value_range = with_voxel_slice!(data, |v| min_max(v));
        Ok(Self { header, data, value_range })
    }

    pub fn header(&self) -> &VolumeHeader {
        &self.header
    }

    pub fn data(&self) -> VoxelSlice<'a> {
        self.data
    }

    /// Stored minimum and maximum sample.
    pub fn value_range(&self) -> [f32; 2] {
        self.value_range
    }
}

fn min_max<T: Scalar>(v: &[T]) -> [f32; 2] {
    use rayon::prelude::*;
    // On the stored type, in parallel pieces (`min_sample` vectorises where a float compare
    // and branch would not).
    let piece = |c: &[T]| c.iter().fold((c[0], c[0]), |(lo, hi), &x| (lo.min_sample(x), hi.max_sample(x)));
    match v.par_chunks(1 << 16).map(piece).reduce_with(|a, b| (a.0.min_sample(b.0), a.1.max_sample(b.1))) {
        Some((lo, hi)) => [lo.to_f32(), hi.to_f32()],
        None => [0.0, 0.0],
    }
}

/// Replaces NaN and ±Inf as documented on [`Volume::new`]; returns how many were replaced.
fn sanitize_floats(v: &mut [f32]) -> u64 {
    let mut lo = f32::INFINITY;
    let mut hi = f32::NEG_INFINITY;
    let mut bad = 0u64;
    for &x in v.iter() {
        if x.is_finite() {
            lo = lo.min(x);
            hi = hi.max(x);
        } else {
            bad += 1;
        }
    }
    if bad == 0 {
        return 0;
    }
    if lo > hi {
        lo = 0.0;
        hi = 0.0;
    }
    for x in v.iter_mut() {
        if x.is_nan() {
            *x = lo;
        } else if *x == f32::INFINITY {
            *x = hi;
        } else if *x == f32::NEG_INFINITY {
            *x = lo;
        }
    }
    bad
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_and_inf_are_replaced_by_the_finite_extremes() {
        let v = Volume::from_vec([5, 1, 1], [1.0; 3], vec![1.0f32, f32::NAN, 3.0, f32::INFINITY, f32::NEG_INFINITY])
            .unwrap();
        assert_eq!(v.data(), &VoxelData::F32(vec![1.0, 1.0, 3.0, 3.0, 1.0]));
        assert_eq!(v.nonfinite_replaced(), 3);
        assert_eq!(v.value_range(), [1.0, 3.0]);
    }

    #[test]
    fn a_view_checks_its_samples_and_refuses_non_finite_floats() {
        let v = Volume::from_vec([3, 2, 1], [1.0; 3], vec![4u16, 9, 2, 7, 5, 3]).unwrap();
        let view = v.view();
        assert_eq!((view.value_range(), view.header()), ([2.0, 9.0], &v.header()));
        let header = |t| VolumeHeader { scalar_type: t, ..v.header() };
        let floats = [1.0f32, 2.0, f32::NAN, 3.0, f32::INFINITY, 0.5];
        let err = VolumeView::new(header(ScalarType::F32), VoxelSlice::F32(&floats)).unwrap_err().to_string();
        assert!(err.contains("2 samples are NaN or infinite (the first at x=2, y=0, z=0)"), "{err}");
        let err = VolumeView::new(header(ScalarType::U8), VoxelSlice::U8(&[1, 2, 3])).unwrap_err().to_string();
        assert!(err.contains("3 u8 samples for dims [3, 2, 1] of u8 (6 expected)"), "{err}");
        let err = VolumeView::new(header(ScalarType::U8), VoxelSlice::U16(&[1; 6])).unwrap_err().to_string();
        assert!(err.contains("6 u16 samples for dims [3, 2, 1] of u8"), "{err}");
    }

    #[test]
    fn wrong_sample_count_is_an_error() {
        assert!(Volume::from_vec([2, 2, 2], [1.0; 3], vec![0u8; 7]).is_err());
    }
}
