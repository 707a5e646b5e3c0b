//! The voxel types a volume may hold, each kept in its own type in memory.

use serde::{Deserialize, Serialize};

/// The stored type of a volume's samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ScalarType {
    #[cfg_attr(feature = "clap", value(alias = "uint8"))]
    U8,
    #[cfg_attr(feature = "clap", value(alias = "uint16"))]
    U16,
    #[cfg_attr(feature = "clap", value(alias = "int16"))]
    I16,
    #[cfg_attr(feature = "clap", value(alias = "float32", alias = "float"))]
    F32,
}

impl ScalarType {
    pub const ALL: [ScalarType; 4] = [ScalarType::U8, ScalarType::U16, ScalarType::I16, ScalarType::F32];

    /// Bytes per sample.
    pub fn size_bytes(self) -> usize {
        match self {
            ScalarType::U8 => 1,
            ScalarType::U16 | ScalarType::I16 => 2,
            ScalarType::F32 => 4,
        }
    }

    /// The project's name of the type (`u8`, `u16`, `i16`, `f32`), as in sidecars and on the CLI.
    pub fn name(self) -> &'static str {
        match self {
            ScalarType::U8 => "u8",
            ScalarType::U16 => "u16",
            ScalarType::I16 => "i16",
            ScalarType::F32 => "f32",
        }
    }

    /// Parses the project's names and the common aliases (`uint8`, `uchar`, `float`, ...).
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "u8" | "uint8" | "uchar" | "unsigned char" | "uint8_t" => Some(ScalarType::U8),
            "u16" | "uint16" | "ushort" | "unsigned short" | "uint16_t" => Some(ScalarType::U16),
            "i16" | "int16" | "short" | "signed short" | "int16_t" => Some(ScalarType::I16),
            "f32" | "float32" | "float" => Some(ScalarType::F32),
            _ => None,
        }
    }
}

impl std::fmt::Display for ScalarType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A voxel type. Interpolation and classification read samples as `f32`.
pub trait Scalar: Copy + Send + Sync + Default + PartialOrd + std::fmt::Debug + 'static {
    const TYPE: ScalarType;
    /// The sample as a float, for interpolation.
    fn to_f32(self) -> f32;
    /// The nearest representable sample to `v` (clamped, rounded), for generators and tests.
    fn from_f32(v: f32) -> Self;
    /// Decodes one sample from `bytes` (exactly `size_bytes` long).
    fn from_bytes(bytes: &[u8], big_endian: bool) -> Self;
    /// Appends the sample's bytes in the given byte order.
    fn write_bytes(self, out: &mut Vec<u8>, big_endian: bool);
    /// Wraps a vector of this type.
    fn wrap(data: Vec<Self>) -> VoxelData;
    /// The vector inside `data`, when it holds this type.
    fn slice(data: &VoxelData) -> Option<&[Self]>;
    /// Wraps a borrowed slice of this type.
    fn wrap_slice(data: &[Self]) -> VoxelSlice<'_>;
    /// The smaller of two samples: `Ord::min` for integers, `f32::min` for floats (samples are
    /// never NaN, where the two differ from a comparison). Intrinsics, unlike a comparison and a
    /// branch: the compiler turns an in-place `*acc = min(*acc, v)` over a slice into vector
    /// min instructions, where from a branch it may make a masked store (AVX2's `vmaskmovps`,
    /// microcoded and slow on AMD CPUs).
    fn min_sample(self, other: Self) -> Self;
    /// The larger of two samples, as [`Scalar::min_sample`].
    fn max_sample(self, other: Self) -> Self;
}

macro_rules! impl_scalar {
    ($t:ty, $variant:ident, $n:expr, $from:expr) => {
        impl Scalar for $t {
            const TYPE: ScalarType = ScalarType::$variant;
            #[inline(always)]
            fn to_f32(self) -> f32 {
                self as f32
            }
            #[inline]
            fn from_f32(v: f32) -> Self {
                let conv: fn(f32) -> $t = $from;
                conv(v)
            }
            #[inline]
            fn from_bytes(bytes: &[u8], big_endian: bool) -> Self {
                let mut b = [0u8; $n];
                b.copy_from_slice(&bytes[..$n]);
                if big_endian {
                    <$t>::from_be_bytes(b)
                } else {
                    <$t>::from_le_bytes(b)
                }
            }
            #[inline]
            fn write_bytes(self, out: &mut Vec<u8>, big_endian: bool) {
                if big_endian {
                    out.extend_from_slice(&self.to_be_bytes());
                } else {
                    out.extend_from_slice(&self.to_le_bytes());
                }
            }
            #[inline(always)]
            fn min_sample(self, other: Self) -> Self {
                <$t>::min(self, other)
            }
            #[inline(always)]
            fn max_sample(self, other: Self) -> Self {
                <$t>::max(self, other)
            }
            fn wrap(data: Vec<Self>) -> VoxelData {
                VoxelData::$variant(data)
            }
            fn slice(data: &VoxelData) -> Option<&[Self]> {
                match data {
                    VoxelData::$variant(v) => Some(v),
                    _ => None,
                }
            }
            fn wrap_slice(data: &[Self]) -> VoxelSlice<'_> {
                VoxelSlice::$variant(data)
            }
        }
    };
}

// `round` (half away from zero) then clamp, as integers; NaN gives 0.
// SAFETY (each): `round_clamp` gives an integer inside the type's range.
impl_scalar!(u8, U8, 1, |v| unsafe { round_clamp(v, 0.0, 255.0).to_int_unchecked::<u8>() });
impl_scalar!(u16, U16, 2, |v| unsafe { round_clamp(v, 0.0, 65535.0).to_int_unchecked::<u16>() });
impl_scalar!(i16, I16, 2, |v| unsafe { round_clamp(v, -32768.0, 32767.0).to_int_unchecked::<i16>() });
impl_scalar!(f32, F32, 4, |v| v);

/// `v.round().clamp(lo, hi)` (NaN: 0) for integer bounds of magnitude below 2³¹, without the
/// library call `f32::round` is on CPUs without SSE4.1 (the baseline build) and branch-free,
/// so loops over samples vectorise. Clamping first gives the same result (the bounds are
/// integers, rounding is monotone), and bounds the truncation below.
#[inline]
fn round_clamp(v: f32, lo: f32, hi: f32) -> f32 {
    let v = if v.is_nan() { 0.0 } else { v.clamp(lo, hi) };
    // SAFETY: |v| <= max(|lo|, |hi|) < 2³¹.
    let r = unsafe { v.to_int_unchecked::<i32>() } as f32;
    let rest = v - r;
    r + f32::from(u8::from(rest >= 0.5)) - f32::from(u8::from(rest <= -0.5))
}

/// The samples of a volume (or a brick), in their stored type, `i` fastest, then `j`, then `k`.
#[derive(Clone, Debug, PartialEq)]
pub enum VoxelData {
    U8(Vec<u8>),
    U16(Vec<u16>),
    I16(Vec<i16>),
    F32(Vec<f32>),
}

/// Samples borrowed in their stored type (from a [`VoxelData`], or from another program's
/// buffer such as a numpy array), `i` fastest, then `j`, then `k`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum VoxelSlice<'a> {
    U8(&'a [u8]),
    U16(&'a [u16]),
    I16(&'a [i16]),
    F32(&'a [f32]),
}

/// [`with_voxels!`] for a [`VoxelSlice`].
#[macro_export]
macro_rules! with_voxel_slice {
    ($data:expr, |$v:ident| $body:expr) => {
        match $data {
            $crate::VoxelSlice::U8($v) => $body,
            $crate::VoxelSlice::U16($v) => $body,
            $crate::VoxelSlice::I16($v) => $body,
            $crate::VoxelSlice::F32($v) => $body,
        }
    };
}

impl VoxelSlice<'_> {
    pub fn scalar_type(&self) -> ScalarType {
        match self {
            VoxelSlice::U8(_) => ScalarType::U8,
            VoxelSlice::U16(_) => ScalarType::U16,
            VoxelSlice::I16(_) => ScalarType::I16,
            VoxelSlice::F32(_) => ScalarType::F32,
        }
    }

    pub fn len(&self) -> usize {
        with_voxel_slice!(*self, |v| v.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Runs `$body` with `$v` bound to the typed slice inside a [`VoxelData`]; the body is
/// monomorphised per type, so hot loops stay generic over [`Scalar`].
#[macro_export]
macro_rules! with_voxels {
    ($data:expr, |$v:ident| $body:expr) => {
        match $data {
            $crate::VoxelData::U8($v) => $body,
            $crate::VoxelData::U16($v) => $body,
            $crate::VoxelData::I16($v) => $body,
            $crate::VoxelData::F32($v) => $body,
        }
    };
}

impl VoxelData {
    /// A zero-filled vector of `len` samples of type `t`.
    pub fn zeros(t: ScalarType, len: usize) -> Self {
        match t {
            ScalarType::U8 => VoxelData::U8(vec![0; len]),
            ScalarType::U16 => VoxelData::U16(vec![0; len]),
            ScalarType::I16 => VoxelData::I16(vec![0; len]),
            ScalarType::F32 => VoxelData::F32(vec![0.0; len]),
        }
    }

    /// Decodes `bytes` (a whole number of samples) of type `t` in the given byte order.
    pub fn from_bytes(t: ScalarType, bytes: &[u8], big_endian: bool) -> Self {
        fn decode<T: Scalar>(bytes: &[u8], big_endian: bool) -> VoxelData {
            let n = T::TYPE.size_bytes();
            T::wrap(bytes.chunks_exact(n).map(|c| T::from_bytes(c, big_endian)).collect())
        }
        match t {
            ScalarType::U8 => VoxelData::U8(bytes.to_vec()),
            ScalarType::U16 => decode::<u16>(bytes, big_endian),
            ScalarType::I16 => decode::<i16>(bytes, big_endian),
            ScalarType::F32 => decode::<f32>(bytes, big_endian),
        }
    }

    /// The samples as bytes in the given byte order.
    pub fn to_bytes(&self, big_endian: bool) -> Vec<u8> {
        with_voxels!(self, |v| {
            let mut out = Vec::with_capacity(v.len() * self.scalar_type().size_bytes());
            for &x in v.iter() {
                x.write_bytes(&mut out, big_endian);
            }
            out
        })
    }

    pub fn scalar_type(&self) -> ScalarType {
        match self {
            VoxelData::U8(_) => ScalarType::U8,
            VoxelData::U16(_) => ScalarType::U16,
            VoxelData::I16(_) => ScalarType::I16,
            VoxelData::F32(_) => ScalarType::F32,
        }
    }

    pub fn len(&self) -> usize {
        with_voxels!(self, |v| v.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Sample `idx` as a float.
    #[inline]
    pub fn get_f32(&self, idx: usize) -> f32 {
        with_voxels!(self, |v| v[idx].to_f32())
    }

    /// The samples, borrowed.
    pub fn as_slice(&self) -> VoxelSlice<'_> {
        with_voxels!(self, |v| Scalar::wrap_slice(v.as_slice()))
    }

    /// Bytes held in memory.
    pub fn size_bytes(&self) -> usize {
        self.len() * self.scalar_type().size_bytes()
    }
}

#[cfg(test)]
mod round_tests {
    use super::*;

    /// The conversions round as `round` does, on halves, near-halves, negatives and the
    /// type bounds; NaN gives 0 as before.
    #[test]
    fn rounding_equals_the_library() {
        let mut values =
            vec![0.5f32, 1.5, 2.5, -0.5, -1.5, -2.5, 0.49999997, -0.49999997, 254.5, 255.49998, 65534.5, -32768.5];
        let mut x: u32 = 12345;
        for _ in 0..200_000 {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            values.push(f32::from_bits(x) % 70000.0);
            values.push((x % 1_000_000) as f32 / 1000.0 - 500.0);
        }
        for &v in values.iter().filter(|v| v.is_finite()) {
            assert_eq!(u8::from_f32(v), v.round().clamp(0.0, 255.0) as u8, "{v}");
            assert_eq!(u16::from_f32(v), v.round().clamp(0.0, 65535.0) as u16, "{v}");
            assert_eq!(i16::from_f32(v), v.round().clamp(-32768.0, 32767.0) as i16, "{v}");
        }
        assert_eq!((u8::from_f32(f32::NAN), i16::from_f32(f32::NAN)), (0, 0));
        assert_eq!((u8::from_f32(1e30), i16::from_f32(-1e30), u16::from_f32(f32::INFINITY)), (255, -32768, 65535));
    }
}
