//! From generator values in `[0, 1]` to stored samples.
//!
//! | type  | stored value             | 0 ->  | 1 -> | why                                |
//! |-------|--------------------------|-------|------|------------------------------------|
//! | `u8`  | `round(v * 255)`         | 0     | 255  | the full 8-bit range               |
//! | `u16` | `round(v * 4095)`        | 0     | 4095 | 12 bits, as CT scanners store      |
//! | `i16` | `round(v * 4095) - 1024` | -1024 | 3071 | Hounsfield-like: 0 is air at -1024 |
//! | `f32` | `v`                      | 0.0   | 1.0  | exact                              |
//!
//! [`data_range`] gives the two stored values, so a transfer function written for `[0, 1]` can
//! be placed on any type. Rounding is half away from zero (`f64::round`).

use crate::scalar::{Scalar, ScalarType, VoxelData};
use crate::with_voxels;
use rayon::prelude::*;

/// The stored values of generator values 0 and 1 for type `t`.
pub fn data_range(t: ScalarType) -> (f64, f64) {
    match t {
        ScalarType::U8 => (0.0, 255.0),
        ScalarType::U16 => (0.0, 4095.0),
        ScalarType::I16 => (-1024.0, 3071.0),
        ScalarType::F32 => (0.0, 1.0),
    }
}

/// The stored value (as a float, exactly representable in `t`) of generator value `v`, which
/// is clamped to `[0, 1]` first.
pub fn quantize(v: f32, t: ScalarType) -> f32 {
    if t == ScalarType::F32 {
        return v.clamp(0.0, 1.0);
    }
    let (lo, hi) = data_range(t);
    (lo + (f64::from(v.clamp(0.0, 1.0)) * (hi - lo)).round()) as f32
}

/// Quantises generator values to a [`VoxelData`] of type `t`, element by element.
pub fn quantize_slab(values: &[f32], t: ScalarType) -> VoxelData {
    let mut data = VoxelData::zeros(t, values.len());
    with_voxels!(&mut data, |out| quantize_into(values, out));
    data
}

/// Quantises `values` into `out` (of the same length), in parallel.
pub(super) fn quantize_into<T: Scalar>(values: &[f32], out: &mut [T]) {
    assert_eq!(values.len(), out.len(), "quantize_into: lengths differ");
    out.par_iter_mut()
        .with_min_len(4096)
        .zip(values.par_iter())
        .for_each(|(o, &v)| *o = T::from_f32(quantize(v, T::TYPE)));
}
