//! Deterministic test volumes of any size: a CT-like head phantom, a sampling-quality signal, a
//! fractal cloud and nested shells.
//!
//! Every generator is a continuous field on the normalised cube `[-1, 1]^3` with values in
//! `[0, 1]`, sampled at the grid points: sample `i` of `n` along an axis sits at
//! `-1 + 2 i / (n - 1)` (the volume's box is the whole cube; a single sample sits at 0). So the
//! cube is stretched onto non-cubic dims, and a larger volume is the same object more finely
//! sampled. Each voxel depends on its indices and the dims only, so the output is the same for
//! any thread count and any split into slabs; the arithmetic avoids the platform's libm, so it
//! is also the same on every machine.
//!
//! [`fill_slab`] computes whole z-planes, so [`generate_to_file`] can stream a volume far larger
//! than memory; [`quantize`] maps values to the stored type.

mod math;
mod quantize;

pub mod cloud;
pub mod marschner_lobb;
pub mod shells;
pub mod shepp_logan;

pub use quantize::{data_range, quantize, quantize_slab};

use crate::error::VolumeError;
use crate::formats;
use crate::memory;
use crate::scalar::{Scalar, ScalarType, VoxelData};
use crate::volume::{ValueScale, Volume, VolumeHeader, MAX_DIM};
use crate::with_voxels;
use rayon::prelude::*;
use std::ops::Range;
use std::path::Path;
use std::str::FromStr;

/// Bytes of generator values (f32) computed per slab by [`generate_to_file`] and [`generate`].
pub const SLAB_BYTES: usize = 64 << 20;

/// The test volumes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum GeneratorKind {
    /// [`shepp_logan`]: the 3D Shepp–Logan head phantom.
    #[cfg_attr(feature = "clap", value(alias = "shepp_logan"))]
    SheppLogan,
    /// [`marschner_lobb`]: the Marschner–Lobb reconstruction test signal.
    #[cfg_attr(feature = "clap", value(alias = "marschner_lobb"))]
    MarschnerLobb,
    /// [`cloud`]: fractal-noise cloud.
    Cloud,
    /// [`shells`]: nested spherical shells.
    Shells,
}

impl GeneratorKind {
    pub const ALL: [GeneratorKind; 4] =
        [GeneratorKind::SheppLogan, GeneratorKind::MarschnerLobb, GeneratorKind::Cloud, GeneratorKind::Shells];

    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            GeneratorKind::SheppLogan => "shepp-logan",
            GeneratorKind::MarschnerLobb => "marschner-lobb",
            GeneratorKind::Cloud => "cloud",
            GeneratorKind::Shells => "shells",
        }
    }

    /// One line for `--help`.
    pub fn description(self) -> &'static str {
        match self {
            GeneratorKind::SheppLogan => "3D Shepp-Logan head phantom (CT-like, opaque skull: high occlusion)",
            GeneratorKind::MarschnerLobb => "Marschner-Lobb signal (radial ripples near Nyquist: sampling quality)",
            GeneratorKind::Cloud => "fractal-noise cloud (mostly faint and empty: low occlusion)",
            GeneratorKind::Shells => {
                "three nested spherical shells, values 0.9, 0.6, 0.3 inside out (visibility tests)"
            }
        }
    }

    /// The continuous field at `p` in `[-1, 1]^3`, in `[0, 1]`: the value a voxel at `p` gets,
    /// e.g. to measure a renderer's reconstruction error between grid points.
    pub fn density(self, p: [f64; 3]) -> f64 {
        let v = match self {
            GeneratorKind::SheppLogan => shepp_logan::density(p),
            GeneratorKind::MarschnerLobb => marschner_lobb::density(p),
            GeneratorKind::Cloud => cloud::density(p),
            GeneratorKind::Shells => shells::density(p),
        };
        v.clamp(0.0, 1.0)
    }
}

impl std::fmt::Display for GeneratorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for GeneratorKind {
    type Err = String;

    /// Parses a [`GeneratorKind::name`], ignoring case and taking `_` for `-`.
    fn from_str(s: &str) -> Result<Self, String> {
        let wanted = s.trim().to_ascii_lowercase().replace('_', "-");
        Self::ALL.into_iter().find(|k| k.name() == wanted).ok_or_else(|| {
            let names: Vec<_> = Self::ALL.iter().map(|k| k.name()).collect();
            format!("unknown generator `{s}` (known: {})", names.join(", "))
        })
    }
}

/// The normalised coordinate of sample `i` of `n` along an axis: `-1 + 2 i / (n - 1)`, exactly
/// symmetric (sample `n - 1 - i` gets the negated value), or 0 when `n == 1`.
pub fn normalized_coord(i: usize, n: usize) -> f64 {
    if n <= 1 {
        return 0.0;
    }
    let last = (n - 1) as f64;
    (2.0 * i as f64 - last) / last
}

/// Computes the generator values in `[0, 1]` of the whole z-planes `z_range` of a volume of
/// `dims` into `out` (`i` fastest, then `j`, then `k`), in parallel over rows.
///
/// # Panics
/// When `z_range` is not inside `0..dims[2]` or `out.len()` is not
/// `dims[0] * dims[1] * z_range.len()`.
pub fn fill_slab(kind: GeneratorKind, dims: [usize; 3], z_range: Range<usize>, out: &mut [f32]) {
    fill_rows(kind, dims, z_range, out, |d| d.clamp(0.0, 1.0) as f32);
}

/// [`fill_slab`] quantised to samples of `T` ([`quantize`]) as each row is computed: the
/// samples [`generate`] gives, without a slab of values in between.
///
/// # Panics
/// As [`fill_slab`].
pub fn fill_slab_samples<T: Scalar>(kind: GeneratorKind, dims: [usize; 3], z_range: Range<usize>, out: &mut [T]) {
    fill_rows(kind, dims, z_range, out, |d| T::from_f32(quantize(d.clamp(0.0, 1.0) as f32, T::TYPE)));
}

/// The rows of planes `z_range` into `out`, each sample `put(density)`: one monomorphised loop
/// per generator, no dispatch per voxel; the Shepp–Logan phantom a row at a time
/// ([`shepp_logan::fill_row`]: the same values as its voxel by voxel [`shepp_logan::density`],
/// bit for bit).
fn fill_rows<O: Send>(
    kind: GeneratorKind,
    dims: [usize; 3],
    z_range: Range<usize>,
    out: &mut [O],
    put: impl Fn(f64) -> O + Sync,
) {
    fn per_voxel(density: impl Fn([f64; 3]) -> f64 + Sync) -> impl Fn(&[f64], f64, f64, &mut [f64]) + Sync {
        move |xs, y, z, row| {
            for (v, &x) in row.iter_mut().zip(xs) {
                *v = density([x, y, z]);
            }
        }
    }
    match kind {
        GeneratorKind::SheppLogan => rows(shepp_logan::fill_row, dims, z_range, out, put),
        GeneratorKind::MarschnerLobb => rows(per_voxel(marschner_lobb::density), dims, z_range, out, put),
        GeneratorKind::Cloud => rows(per_voxel(cloud::density), dims, z_range, out, put),
        GeneratorKind::Shells => rows(per_voxel(shells::density), dims, z_range, out, put),
    }
}

fn rows<O: Send>(
    row_density: impl Fn(&[f64], f64, f64, &mut [f64]) + Sync,
    dims: [usize; 3],
    z_range: Range<usize>,
    out: &mut [O],
    put: impl Fn(f64) -> O + Sync,
) {
    let [nx, ny, nz] = dims;
    assert!(z_range.start <= z_range.end && z_range.end <= nz, "fill_slab: planes {z_range:?} outside 0..{nz}");
    assert_eq!(out.len(), nx * ny * z_range.len(), "fill_slab: output length for dims {dims:?}, planes {z_range:?}");
    if out.is_empty() {
        return;
    }
    let xs: Vec<f64> = (0..nx).map(|i| normalized_coord(i, nx)).collect();
    out.par_chunks_mut(nx).enumerate().with_min_len((4096 / nx).max(1)).for_each_init(
        || vec![0.0; nx],
        |row_values, (row, values)| {
            let y = normalized_coord(row % ny, ny);
            let z = normalized_coord(z_range.start + row / ny, nz);
            row_density(&xs, y, z, row_values);
            for (v, &d) in values.iter_mut().zip(row_values.iter()) {
                *v = put(d);
            }
        },
    );
}

/// The header of a generated volume: unit spacing, origin 0, no value scale.
pub fn header(dims: [usize; 3], scalar_type: ScalarType) -> VolumeHeader {
    VolumeHeader {
        dims,
        spacing: [1.0; 3],
        origin: [0.0; 3],
        scalar_type,
        value_scale: ValueScale::default(),
        affine: None,
    }
}

/// Generates a volume in memory. Errors with [`VolumeError::TooLarge`], before allocating
/// anything, when it would not fit the memory limit, and with [`VolumeError::Invalid`] when a
/// dimension is 0 or above [`MAX_DIM`].
pub fn generate(kind: GeneratorKind, dims: [usize; 3], scalar_type: ScalarType) -> Result<Volume, VolumeError> {
    let header = header(dims, scalar_type);
    check_dims(kind, dims)?;
    memory::check_fits(&format!("generated {kind} volume {dims:?} {scalar_type}"), header.data_bytes())?;
    let mut data = VoxelData::zeros(scalar_type, dims.iter().product());
    with_voxels!(&mut data, |out| fill_slab_samples(kind, dims, 0..dims[2], out));
    Volume::new(&header, data)
}

/// Generates a volume into the file `path` (any format [`formats::create_writer`] writes),
/// slab by slab, so memory use stays near [`SLAB_BYTES`] whatever the size. `progress` is told
/// the number of z-planes written and the total after each slab.
pub fn generate_to_file(
    kind: GeneratorKind,
    dims: [usize; 3],
    scalar_type: ScalarType,
    path: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(), VolumeError> {
    check_dims(kind, dims)?;
    let writer = formats::create_writer(path, &header(dims, scalar_type))?;
    stream(kind, dims, scalar_type, SLAB_BYTES, writer, progress)
}

/// Writes the slabs of at most `slab_bytes` of values to `writer`, then finishes it.
fn stream(
    kind: GeneratorKind,
    dims: [usize; 3],
    scalar_type: ScalarType,
    slab_bytes: usize,
    mut writer: Box<dyn formats::SlabWriter + '_>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(), VolumeError> {
    let plane = dims[0] * dims[1];
    let planes = (slab_bytes / (plane * 4)).clamp(1, dims[2]);
    memory::check_fits(&format!("a slab of {planes} planes of {dims:?}"), (planes * plane * 4) as u64)?;
    let mut slab = VoxelData::zeros(scalar_type, planes * plane);
    for start in (0..dims[2]).step_by(planes) {
        let z = start..(start + planes).min(dims[2]);
        let n = z.len() * plane;
        if n < slab.len() {
            slab = VoxelData::zeros(scalar_type, n);
        }
        with_voxels!(&mut slab, |out| fill_slab_samples(kind, dims, z.clone(), &mut out[..n]));
        writer.write_slab(&slab)?;
        progress(z.end, dims[2]);
    }
    writer.finish()
}

/// Every dimension in `1..=MAX_DIM`, as readers require.
fn check_dims(kind: GeneratorKind, dims: [usize; 3]) -> Result<(), VolumeError> {
    if dims.iter().all(|&d| d >= 1 && d as u64 <= MAX_DIM) {
        return Ok(());
    }
    Err(VolumeError::Invalid(format!("{kind} volume {dims:?}: every dimension must be between 1 and {MAX_DIM}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Collects the slabs a [`formats::SlabWriter`] receives.
    struct Collect<'a>(&'a mut Vec<VoxelData>);

    impl formats::SlabWriter for Collect<'_> {
        fn write_slab(&mut self, data: &VoxelData) -> Result<(), VolumeError> {
            self.0.push(data.clone());
            Ok(())
        }
        fn finish(self: Box<Self>) -> Result<(), VolumeError> {
            Ok(())
        }
    }

    #[test]
    fn streamed_slabs_concatenate_to_the_volume() {
        let dims = [5, 4, 7];
        for t in ScalarType::ALL {
            let mut slabs = Vec::new();
            let mut calls = Vec::new();
            // 3 planes of 5 * 4 f32 per slab: slabs of 3, 3, 1 planes.
            stream(
                GeneratorKind::MarschnerLobb,
                dims,
                t,
                3 * 5 * 4 * 4,
                Box::new(Collect(&mut slabs)),
                &mut |done, total| calls.push((done, total)),
            )
            .unwrap();
            assert_eq!(calls, [(3, 7), (6, 7), (7, 7)]);
            let expected = generate(GeneratorKind::MarschnerLobb, dims, t).unwrap();
            let mut joined = Vec::new();
            for s in &slabs {
                assert_eq!(s.scalar_type(), t);
                joined.extend((0..s.len()).map(|i| s.get_f32(i)));
            }
            let whole: Vec<f32> = (0..expected.voxel_count()).map(|i| expected.data().get_f32(i)).collect();
            assert_eq!(joined, whole);
        }
    }
}
