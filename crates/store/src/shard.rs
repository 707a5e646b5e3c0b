//! Shards of a multiscale store's arrays, encoded and read here in the layout Zarr v3's
//! `sharding_indexed` codec defines (zarrs writes the arrays' metadata, and other tools read
//! the shards through it): the inner chunks' encoded bytes one after another, then the index
//! — `(offset, length)` as little-endian u64 per inner chunk in C order, `u64::MAX` twice for
//! an absent one (all fill value) — then the index's crc32c.
//!
//! Why by hand: zarrs' partial decoding strips each inner chunk's crc32c without checking it
//! and overflows on an absent inner chunk, and its shard encoder copies every inner chunk out of
//! a whole-shard buffer; here each inner chunk is cut from the planes once, the inner chunks of
//! a whole chunk layer are encoded in parallel, and every read checks both checksums.

use crate::codec::{Codec, StoreScalar};
use std::os::unix::fs::FileExt;
use std::sync::Arc;
use zarrs::array::{BytesRepresentation, BytesToBytesCodecTraits, CodecOptions};

thread_local! {
    /// Each thread's zstd contexts, made once: a context per call costs more than decoding a
    /// brick's chunk.
    static ZSTD: std::cell::RefCell<Option<(zstd::bulk::Compressor<'static>, zstd::bulk::Decompressor<'static>)>> =
        const { std::cell::RefCell::new(None) };
}

/// Runs `f` with this thread's zstd compressor and decompressor.
fn with_zstd<R>(
    f: impl FnOnce(&mut zstd::bulk::Compressor<'static>, &mut zstd::bulk::Decompressor<'static>) -> R,
) -> Result<R, String> {
    ZSTD.with(|cell| {
        let mut slot = cell.borrow_mut();
        if slot.is_none() {
            let c = zstd::bulk::Compressor::new(Codec::ZSTD_LEVEL).map_err(|e| e.to_string())?;
            let d = zstd::bulk::Decompressor::new().map_err(|e| e.to_string())?;
            *slot = Some((c, d));
        }
        let (c, d) = slot.as_mut().expect("made above");
        Ok(f(c, d))
    })
}

/// An inner chunk's samples encoded with `codec` (its bytes-to-bytes `chain`): little-endian
/// bytes, compressed, then their crc32c; `None` when every sample is zero (the fill value), as
/// Zarr leaves such a chunk out. Zstd runs on this thread's context, the same frame zarrs'
/// codec writes (level [`Codec::ZSTD_LEVEL`], no frame checksum).
pub fn encode_inner<T: StoreScalar>(
    codec: Codec,
    chain: &[Arc<dyn BytesToBytesCodecTraits>],
    samples: &[T],
) -> Result<Option<Vec<u8>>, String> {
    let raw = le_bytes(samples);
    if raw.iter().all(|&b| b == 0) {
        return Ok(None);
    }
    if codec == Codec::Zstd {
        let mut out = with_zstd(|c, _| c.compress(&raw))?.map_err(|e| e.to_string())?;
        let crc = crc32c::crc32c(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        return Ok(Some(out));
    }
    let options = CodecOptions::default();
    let mut bytes = raw;
    for codec in chain {
        bytes = codec.encode(bytes, &options).map_err(|e| e.to_string())?.into_owned().into();
    }
    Ok(Some(bytes.into_owned()))
}

/// One inner chunk's encoded bytes decoded into `n` samples: the crc32c checked (zarrs' partial
/// decoding of a shard strips it without checking), then decompressed (zstd on this thread's
/// context, straight into the samples' memory; blosc through its codec), then the
/// little-endian samples.
pub fn decode_inner<T: StoreScalar>(
    codec: Codec,
    chain: &[Arc<dyn BytesToBytesCodecTraits>],
    encoded: Vec<u8>,
    n: usize,
) -> Result<Vec<T>, String> {
    let size = n * T::TYPE.size_bytes();
    if encoded.len() < 4 {
        return Err(format!("{} bytes: shorter than its checksum", encoded.len()));
    }
    let (body, crc) = encoded.split_at(encoded.len() - 4);
    if crc32c::crc32c(body).to_le_bytes() != crc {
        return Err("the inner chunk fails its crc32c checksum".into());
    }
    let mismatch = |got: usize| format!("decoded to {got} bytes, expected {size}");
    match codec {
        Codec::Zstd if cfg!(target_endian = "little") => {
            let mut out = vec![T::default(); n];
            // SAFETY: as in `le_bytes`: every bit pattern is a valid `T`, and the slice covers
            // exactly `out`'s samples.
            let bytes = unsafe { std::slice::from_raw_parts_mut(out.as_mut_ptr().cast::<u8>(), size) };
            let got = with_zstd(|_, d| d.decompress_to_buffer(body, bytes))?.map_err(|e| format!("zstd: {e}"))?;
            if got != size {
                return Err(mismatch(got));
            }
            Ok(out)
        }
        _ => {
            let options = CodecOptions::default();
            let mut bytes: std::borrow::Cow<[u8]> = body.into();
            // The compressor (the chain's first codec when there is one besides crc32c).
            if chain.len() > 1 {
                let repr = BytesRepresentation::FixedSize(size as u64);
                bytes = chain[0].decode(bytes, &repr, &options).map_err(|e| e.to_string())?.into_owned().into();
            }
            if bytes.len() != size {
                return Err(mismatch(bytes.len()));
            }
            Ok(from_le_bytes(&bytes))
        }
    }
}

/// The samples' little-endian bytes (borrowed where that is their memory).
fn le_bytes<T: StoreScalar>(samples: &[T]) -> std::borrow::Cow<'_, [u8]> {
    if cfg!(target_endian = "little") {
        // SAFETY: `T` is u8, u16, i16 or f32 (`StoreScalar`'s only impls): plain numbers
        // without padding, whose memory on a little-endian target is their little-endian bytes.
        let bytes =
            unsafe { std::slice::from_raw_parts(samples.as_ptr().cast::<u8>(), std::mem::size_of_val(samples)) };
        return bytes.into();
    }
    let mut raw = Vec::with_capacity(std::mem::size_of_val(samples));
    for &v in samples {
        v.write_bytes(&mut raw, false);
    }
    raw.into()
}

/// Samples from their little-endian bytes (a whole number of samples).
fn from_le_bytes<T: StoreScalar>(bytes: &[u8]) -> Vec<T> {
    let n = bytes.len() / T::TYPE.size_bytes();
    if cfg!(target_endian = "little") {
        let mut out = vec![T::default(); n];
        // SAFETY: as in `le_bytes`: every bit pattern is a valid `T`, `out` holds exactly
        // `bytes.len()` bytes, and the two do not overlap.
        unsafe {
            std::ptr::copy_nonoverlapping(bytes.as_ptr(), out.as_mut_ptr().cast::<u8>(), n * T::TYPE.size_bytes())
        };
        return out;
    }
    bytes.chunks_exact(T::TYPE.size_bytes()).map(|b| T::from_bytes(b, false)).collect()
}

/// A shard's bytes from its inner chunks (C order; `None` absent).
pub fn assemble(inner: &[Option<Vec<u8>>]) -> Vec<u8> {
    let data: usize = inner.iter().flatten().map(Vec::len).sum();
    let mut out = Vec::with_capacity(data + 16 * inner.len() + 4);
    let mut index = Vec::with_capacity(16 * inner.len());
    for chunk in inner {
        let (offset, len) = match chunk {
            Some(c) => {
                let at = out.len() as u64;
                out.extend_from_slice(c);
                (at, c.len() as u64)
            }
            None => (u64::MAX, u64::MAX),
        };
        index.extend_from_slice(&offset.to_le_bytes());
        index.extend_from_slice(&len.to_le_bytes());
    }
    out.extend_from_slice(&index);
    out.extend_from_slice(&crc32c::crc32c(&index).to_le_bytes());
    out
}

/// The index of the shard file `f` with `n` inner chunks: `(offset, length)` pairs, each inner
/// chunk within the data before the index or absent (`u64::MAX` twice), the crc32c checked.
pub fn read_index(f: &std::fs::File, n: usize) -> Result<Vec<u64>, String> {
    let size = f.metadata().map_err(|e| e.to_string())?.len();
    let need = 16 * n as u64 + 4;
    if size < need {
        return Err(format!("{size} bytes, shorter than its index of {need} bytes (truncated?)"));
    }
    let mut raw = vec![0; need as usize];
    f.read_exact_at(&mut raw, size - need).map_err(|e| e.to_string())?;
    let (words, crc) = raw.split_at(16 * n);
    if crc32c::crc32c(words).to_le_bytes() != crc {
        return Err("the shard index fails its crc32c checksum".into());
    }
    let index: Vec<u64> = words.chunks_exact(8).map(|w| u64::from_le_bytes(w.try_into().expect("8 bytes"))).collect();
    let data_end = size - need;
    for (i, p) in index.chunks_exact(2).enumerate() {
        let absent = p[0] == u64::MAX && p[1] == u64::MAX;
        if !absent && p[0].checked_add(p[1]).is_none_or(|end| end > data_end) {
            return Err(format!("inner chunk {i} at bytes {}+{} lies past the data ({data_end} bytes)", p[0], p[1]));
        }
    }
    Ok(index)
}

/// Inner chunk `k`'s encoded bytes from the shard file `f` with index `index`; `None` absent.
pub fn read_inner(f: &std::fs::File, index: &[u64], k: usize) -> std::io::Result<Option<Vec<u8>>> {
    let (offset, len) = (index[2 * k], index[2 * k + 1]);
    if (offset, len) == (u64::MAX, u64::MAX) {
        return Ok(None);
    }
    let mut bytes = vec![0; len as usize];
    f.read_exact_at(&mut bytes, offset)?;
    Ok(Some(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Codec;

    #[test]
    fn a_shard_round_trips_and_damage_is_caught() {
        let dir = tempfile::tempdir().unwrap();
        for codec in Codec::ALL {
            let chain = codec.bytes_to_bytes(2).unwrap();
            let a: Vec<u16> = (0..64).map(|v| v * 1000).collect();
            let inner =
                vec![encode_inner(codec, &chain, &a).unwrap(), encode_inner(codec, &chain, &[0u16; 64]).unwrap()];
            // What zarrs' own codecs decode (zarr-python reads the same bytes).
            let options = CodecOptions::default();
            let mut theirs: std::borrow::Cow<[u8]> = inner[0].clone().unwrap().into();
            for c in chain.iter().rev() {
                theirs = c.decode(theirs, &BytesRepresentation::FixedSize(128), &options).unwrap().into_owned().into();
            }
            assert_eq!(theirs.as_ref(), le_bytes(&a).as_ref(), "{codec}");
            assert!(inner[1].is_none(), "an all-zero chunk is absent");
            let path = dir.path().join(codec.name());
            let bytes = assemble(&inner);
            std::fs::write(&path, &bytes).unwrap();
            let f = std::fs::File::open(&path).unwrap();
            let index = read_index(&f, 2).unwrap();
            let got = read_inner(&f, &index, 0).unwrap().unwrap();
            assert_eq!(decode_inner::<u16>(codec, &chain, got.clone(), 64).unwrap(), a);
            assert_eq!(read_inner(&f, &index, 1).unwrap(), None);
            // A flipped byte of the chunk fails its crc32c; of the index, the index's.
            let mut bad = got;
            bad[0] ^= 1;
            assert!(decode_inner::<u16>(codec, &chain, bad, 64).is_err(), "{codec}");
            let mut b = bytes.clone();
            let n = b.len();
            b[n - 10] ^= 1;
            std::fs::write(&path, &b).unwrap();
            assert!(read_index(&std::fs::File::open(&path).unwrap(), 2).is_err());
            std::fs::write(&path, &bytes[..20]).unwrap();
            assert!(read_index(&std::fs::File::open(&path).unwrap(), 2).is_err());
        }
    }
}
