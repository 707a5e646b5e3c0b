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
#[inline]
pub fn quantize(v: f32, t: ScalarType) -> f32 {
    if t == ScalarType::F32 {
        return v.clamp(0.0, 1.0);
    }
    let (lo, hi) = data_range(t);
    // `x` is a 24-bit mantissa times at most 12 bits (4095): exact in f64, and so is `x + 0.5`,
    // whose truncation is then `x.round()` (x ≥ 0) without a library call (and `x < 2³¹`).
    let x = f64::from(v.clamp(0.0, 1.0)) * (hi - lo);
    // SAFETY: 0.5 <= x + 0.5 <= 4095.5, inside i32.
    let r = unsafe { (x + 0.5).to_int_unchecked::<i32>() };
    (lo + f64::from(r)) as f32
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

#[cfg(test)]
mod exact_tests {
    use super::*;

    /// The rounding by truncation equals `round` for every type, on a dense sweep of [0, 1]
    /// and the values just below each half step.
    #[test]
    fn quantize_rounds_as_round_does() {
        for t in [ScalarType::U8, ScalarType::U16, ScalarType::I16] {
            let (lo, hi) = data_range(t);
            let reference = |v: f32| (lo + (f64::from(v.clamp(0.0, 1.0)) * (hi - lo)).round()) as f32;
            let mut v = 0.0f32;
            while v <= 1.0 {
                assert_eq!(quantize(v, t), reference(v), "{t} {v}");
                v = f32::from_bits(v.to_bits() + 97);
            }
            for k in 0..(hi - lo) as u32 {
                let half = ((f64::from(k) + 0.5) / (hi - lo)) as f32;
                for u in [f32::from_bits(half.to_bits() - 1), half, f32::from_bits(half.to_bits() + 1)] {
                    assert_eq!(quantize(u, t), reference(u), "{t} {u}");
                }
            }
        }
    }
}
