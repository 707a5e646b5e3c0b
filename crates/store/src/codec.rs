//! The compression of a store's chunks and the map from sortfirst's voxel types to Zarr's.
//!
//! Every codec chain ends with a `crc32c` checksum (a standard Zarr v3 codec that zarr-python
//! reads too), so an overwritten or truncated chunk is reported as corrupt whatever the
//! compression, including `none`, rather than read back as wrong samples.

use sortfirst_volume::{Scalar, ScalarType};
use std::str::FromStr;
use std::sync::Arc;
use zarrs::array::codec::{
    BloscCodec, BloscCompressionLevel, BloscCompressor, BloscShuffleMode, Crc32cCodec, ZstdCodec,
};
use zarrs::array::{data_type, BytesToBytesCodecTraits, DataType, Element, ElementOwned, FillValue};

/// How chunks are compressed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Codec {
    /// No compression (the samples as they are, little endian), plus the checksum.
    #[cfg_attr(feature = "clap", value(alias = "raw"))]
    None,
    /// Zstandard at level [`Codec::ZSTD_LEVEL`]: the best ratio of the three; decodes at about
    /// 1 GB/s per core.
    #[default]
    Zstd,
    /// Blosc with LZ4 at level [`Codec::BLOSC_LEVEL`] and byte shuffling: a lower ratio than
    /// zstd but faster to decode.
    #[cfg_attr(feature = "clap", value(alias = "blosc", alias = "lz4", alias = "blosc_lz4"))]
    BloscLz4,
}

impl Codec {
    pub const ALL: [Codec; 3] = [Codec::None, Codec::Zstd, Codec::BloscLz4];
    /// The zstd compression level: fast to write, most of zstd's ratio for volume data.
    pub const ZSTD_LEVEL: i32 = 3;
    /// The blosc compression level (0–9).
    pub const BLOSC_LEVEL: u8 = 5;

    /// The name on the command line and in messages: `none`, `zstd`, `blosc-lz4`.
    pub fn name(self) -> &'static str {
        match self {
            Codec::None => "none",
            Codec::Zstd => "zstd",
            Codec::BloscLz4 => "blosc-lz4",
        }
    }

    /// The bytes-to-bytes codecs of the chain, for samples of `type_size` bytes: the compressor
    /// (if any), then the `crc32c` checksum.
    pub(crate) fn bytes_to_bytes(self, type_size: usize) -> Result<Vec<Arc<dyn BytesToBytesCodecTraits>>, String> {
        let mut chain: Vec<Arc<dyn BytesToBytesCodecTraits>> = Vec::new();
        match self {
            Codec::None => {}
            Codec::Zstd => chain.push(Arc::new(ZstdCodec::new(Self::ZSTD_LEVEL, false))),
            Codec::BloscLz4 => {
                let level = BloscCompressionLevel::try_from(Self::BLOSC_LEVEL)
                    .map_err(|l| format!("blosc compression level {l} out of range"))?;
                let shuffle = if type_size > 1 { BloscShuffleMode::Shuffle } else { BloscShuffleMode::NoShuffle };
                let codec = BloscCodec::new(BloscCompressor::LZ4, level, None, shuffle, Some(type_size))
                    .map_err(|e| format!("blosc-lz4: {e}"))?;
                chain.push(Arc::new(codec));
            }
        }
        chain.push(Arc::new(Crc32cCodec::new()));
        Ok(chain)
    }
}

impl std::fmt::Display for Codec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Codec {
    type Err = String;

    /// Parses a [`Codec::name`] (case-insensitive; `blosc` and `lz4` stand for `blosc-lz4`).
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().replace('_', "-").as_str() {
            "none" | "raw" => Ok(Codec::None),
            "zstd" => Ok(Codec::Zstd),
            "blosc-lz4" | "blosc" | "lz4" => Ok(Codec::BloscLz4),
            _ => Err(format!("unknown codec `{s}` (known: none, zstd, blosc-lz4)")),
        }
    }
}

/// A voxel type as both sortfirst and zarrs see it: the bridge that lets the typed code of this
/// crate store and retrieve `Vec<T>` chunks.
pub(crate) trait StoreScalar: Scalar + Element + ElementOwned {}

impl StoreScalar for u8 {}
impl StoreScalar for u16 {}
impl StoreScalar for i16 {}
impl StoreScalar for f32 {}

/// The Zarr data type of `t`: `uint8`, `uint16`, `int16`, `float32`.
pub(crate) fn zarr_data_type(t: ScalarType) -> DataType {
    match t {
        ScalarType::U8 => data_type::uint8(),
        ScalarType::U16 => data_type::uint16(),
        ScalarType::I16 => data_type::int16(),
        ScalarType::F32 => data_type::float32(),
    }
}

/// The Zarr name of `t`'s data type, for messages.
pub(crate) fn zarr_type_name(t: ScalarType) -> &'static str {
    match t {
        ScalarType::U8 => "uint8",
        ScalarType::U16 => "uint16",
        ScalarType::I16 => "int16",
        ScalarType::F32 => "float32",
    }
}

/// The fill value (0) of an array of `t`. Every chunk is written, so the fill value is never
/// read back as data: a missing chunk is an error, not zeros.
pub(crate) fn zero_fill(t: ScalarType) -> FillValue {
    match t {
        ScalarType::U8 => FillValue::from(0u8),
        ScalarType::U16 => FillValue::from(0u16),
        ScalarType::I16 => FillValue::from(0i16),
        ScalarType::F32 => FillValue::from(0.0f32),
    }
}

/// The codec of a sharded array's inner chunks, from its `zarr.json` (`codecs[0]` the sharding
/// codec, whose `configuration.codecs` are `bytes` then the chain [`Codec::bytes_to_bytes`]
/// makes); `None` when the chain is not one this crate writes.
pub(crate) fn inner_codec(array_json: &serde_json::Value) -> Option<Codec> {
    let sharding = array_json.get("codecs")?.get(0)?;
    if sharding.get("name")?.as_str()? != "sharding_indexed" {
        return None;
    }
    let names: Vec<&str> = sharding
        .get("configuration")?
        .get("codecs")?
        .as_array()?
        .iter()
        .map(|c| c.get("name").and_then(|n| n.as_str()).unwrap_or(""))
        .collect();
    match names.as_slice() {
        ["bytes", "crc32c"] => Some(Codec::None),
        ["bytes", "zstd", "crc32c"] => Some(Codec::Zstd),
        ["bytes", "blosc", "crc32c"] => Some(Codec::BloscLz4),
        _ => None,
    }
}
