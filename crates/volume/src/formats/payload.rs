//! Reading the voxel data of any format: a bounded read of exactly the bytes the header
//! promises, optionally through gzip or zlib, decoded straight into the typed sample vector.
//!
//! Every format's reader describes where its samples lie as a [`Payload`]; this module does the
//! rest, so the size checks (truncated, too long, wrong decompressed size) and the error
//! mapping (I/O vs corrupt compressed data) are written once.

use super::Compression;
use crate::error::VolumeError;
use crate::memory;
use crate::scalar::{Scalar, ScalarType, VoxelData};
use crate::volume::VolumeHeader;
use flate2::read::{MultiGzDecoder, ZlibDecoder};
use std::fs::File;
use std::io::{self, BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// Where the stored data starts in its file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Start {
    /// At this byte offset.
    At(u64),
    /// At the end of the file minus the data size (NRRD `byte skip: -1`, MetaImage
    /// `HeaderSize = -1`); uncompressed data only.
    FromEnd,
}

/// Where and how a volume's samples are stored.
#[derive(Clone, Debug)]
pub(crate) struct Payload {
    /// The file holding the samples (the header file itself for attached headers).
    pub file: PathBuf,
    pub start: Start,
    pub compression: Compression,
    /// The exact size of the compressed data, when the header states it (MetaImage
    /// `CompressedDataSize`), with the field's name.
    pub stored_len: Option<(u64, &'static str)>,
    /// Bytes to discard after decompression, before the samples (NIfTI `vox_offset` inside a
    /// `.nii.gz`, NRRD `byte skip` with gzip encoding, earlier volumes of a series).
    pub skip_decoded: u64,
    /// Bytes the data holds after the samples read (the later volumes of a series): present,
    /// not read into memory.
    pub after: u64,
    pub big_endian: bool,
    /// The header field whose values set the data size, named when the size disagrees.
    pub size_field: &'static str,
}

impl Payload {
    /// Uncompressed samples at `offset` of `file`, little endian until told otherwise.
    pub fn raw(file: PathBuf, start: Start, size_field: &'static str) -> Self {
        Self {
            file,
            start,
            compression: Compression::None,
            stored_len: None,
            skip_decoded: 0,
            after: 0,
            big_endian: false,
            size_field,
        }
    }
}

/// How many decompressed bytes past the expected end are counted (and discarded) to report how
/// long an oversize stream is; beyond this the count is a lower bound. Keeps a gzip bomb from
/// costing unbounded time.
const TRAILING_COUNT_CAP: u64 = 64 << 20;

/// Bytes read and decoded at a time.
const CHUNK_BYTES: usize = 256 << 10;

/// Reads the samples `payload` points at, exactly `header.data_bytes()` of them after
/// decompression. The header must have passed [`VolumeHeader::validate`] (dimensions in range,
/// memory limit), which bounds the allocation.
pub(crate) fn read_samples(payload: &Payload, header: &VolumeHeader) -> Result<VoxelData, VolumeError> {
    let path = payload.file.as_path();
    let io_err = |e| VolumeError::io(path, e);
    let expected = header.data_bytes();
    let mut file = File::open(path).map_err(io_err)?;
    let file_len = file.metadata().map_err(io_err)?.len();
    let start = match payload.start {
        Start::At(offset) => offset,
        Start::FromEnd => file_len.checked_sub(expected).ok_or(VolumeError::Truncated {
            path: path.to_path_buf(),
            expected,
            found: file_len,
        })?,
    };
    let stored = file_len.saturating_sub(start);
    let read_len = match payload.compression {
        Compression::None => {
            let needed = payload.skip_decoded.saturating_add(expected).saturating_add(payload.after);
            check_size(path, payload.size_field, needed, stored)?;
            needed
        }
        _ => match payload.stored_len {
            Some((len, field)) => {
                check_size(path, field, len, stored)?;
                len
            }
            None => stored,
        },
    };
    file.seek(SeekFrom::Start(start)).map_err(io_err)?;
    let file = BufReader::with_capacity(CHUNK_BYTES, file).take(read_len);
    match payload.compression {
        Compression::None => decode_stream(file, payload, header, false),
        Compression::Gzip => decode_stream(MultiGzDecoder::new(file), payload, header, true),
        Compression::Zlib => decode_stream(ZlibDecoder::new(file), payload, header, true),
    }
}

/// `Truncated` when `found < expected`, `SizeMismatch` naming `field` when longer.
fn check_size(path: &Path, field: &str, expected: u64, found: u64) -> Result<(), VolumeError> {
    if found < expected {
        Err(VolumeError::Truncated { path: path.to_path_buf(), expected, found })
    } else if found > expected {
        Err(VolumeError::SizeMismatch { path: path.to_path_buf(), field: field.to_string(), expected, found })
    } else {
        Ok(())
    }
}

/// Skips `payload.skip_decoded` bytes of `r`, decodes the samples, then (for compressed data)
/// checks the stream ends where the header says, reading to its end so that the gzip checksum
/// is verified.
fn decode_stream<R: Read>(
    mut r: R,
    payload: &Payload,
    header: &VolumeHeader,
    compressed: bool,
) -> Result<VoxelData, VolumeError> {
    let path = payload.file.as_path();
    let fail = |e: io::Error| {
        if compressed {
            VolumeError::BadGzip { path: path.to_path_buf(), source: e }
        } else {
            VolumeError::io(path, e)
        }
    };
    let expected = header.data_bytes();
    let skipped = io::copy(&mut (&mut r).take(payload.skip_decoded), &mut io::sink()).map_err(fail)?;
    if skipped < payload.skip_decoded {
        return Err(VolumeError::Truncated {
            path: path.to_path_buf(),
            expected: payload.skip_decoded.saturating_add(expected),
            found: skipped,
        });
    }
    let n = header.voxel_count() as usize;
    let be = payload.big_endian;
    let result = match header.scalar_type {
        ScalarType::U8 => decode::<u8>(&mut r, n, be).map(VoxelData::U8),
        ScalarType::U16 => decode::<u16>(&mut r, n, be).map(VoxelData::U16),
        ScalarType::I16 => decode::<i16>(&mut r, n, be).map(VoxelData::I16),
        ScalarType::F32 => decode::<f32>(&mut r, n, be).map(VoxelData::F32),
    };
    let data = match result {
        Ok(data) => data,
        Err(Short::Eof(found)) => return Err(VolumeError::Truncated { path: path.to_path_buf(), expected, found }),
        Err(Short::Io(e, found)) if compressed && e.kind() == io::ErrorKind::UnexpectedEof => {
            return Err(VolumeError::Truncated { path: path.to_path_buf(), expected, found })
        }
        Err(Short::Io(e, _)) => return Err(fail(e)),
        Err(Short::Alloc(bytes)) => return Err(too_large(path, bytes)),
    };
    if compressed {
        // The samples and the later volumes of a series: what the stream holds after the skip.
        let whole = expected.saturating_add(payload.after);
        let later = io::copy(&mut (&mut r).take(payload.after), &mut io::sink()).map_err(fail)?;
        if later < payload.after {
            let found = expected + later;
            return Err(VolumeError::Truncated { path: path.to_path_buf(), expected: whole, found });
        }
        let extra = io::copy(&mut r.take(TRAILING_COUNT_CAP), &mut io::sink()).map_err(fail)?;
        if extra > 0 {
            return Err(VolumeError::SizeMismatch {
                path: path.to_path_buf(),
                field: payload.size_field.to_string(),
                expected: whole,
                found: whole + extra,
            });
        }
    }
    Ok(data)
}

/// Why a sample vector could not be filled.
enum Short {
    /// The stream ended after this many bytes.
    Eof(u64),
    /// Reading failed after this many bytes were decoded.
    Io(io::Error, u64),
    /// The vector of this many bytes could not be allocated.
    Alloc(u64),
}

/// Reads `n` samples of `T` from `r`, decoding chunk by chunk into a vector reserved once.
fn decode<T: Scalar>(r: &mut impl Read, n: usize, big_endian: bool) -> Result<Vec<T>, Short> {
    let size = T::TYPE.size_bytes();
    let mut out: Vec<T> = Vec::new();
    out.try_reserve_exact(n).map_err(|_| Short::Alloc(n as u64 * size as u64))?;
    if !big_endian && cfg!(target_endian = "little") {
        // The file's bytes are the samples' memory: read straight into them.
        out.resize(n, T::default());
        // SAFETY: `T` is u8, u16, i16 or f32 (the `Scalar` types): plain numbers without
        // padding, valid for any bytes; the slice covers exactly `out`'s samples.
        let bytes = unsafe { std::slice::from_raw_parts_mut(out.as_mut_ptr().cast::<u8>(), n * size) };
        let mut done = 0;
        for piece in bytes.chunks_mut(CHUNK_BYTES) {
            let got = fill(r, piece).map_err(|e| Short::Io(e, done as u64))?;
            done += got;
            if got < piece.len() {
                return Err(Short::Eof(done as u64));
            }
        }
        return Ok(out);
    }
    let mut buf = vec![0u8; CHUNK_BYTES.min(n * size).max(size)];
    while out.len() < n {
        let want = ((n - out.len()) * size).min(buf.len());
        let got = fill(r, &mut buf[..want]).map_err(|e| Short::Io(e, (out.len() * size) as u64))?;
        if got < want {
            return Err(Short::Eof((out.len() * size + got) as u64));
        }
        // Decoded in place into the grown vector, a loop of inlined calls the compiler keeps
        // tight (an `extend` from a mapping iterator was left out of line, a call per sample).
        let start = out.len();
        out.resize(start + want / size, T::default());
        for (o, c) in out[start..].iter_mut().zip(buf[..want].chunks_exact(size)) {
            *o = T::from_bytes(c, big_endian);
        }
    }
    Ok(out)
}

/// Reads until `buf` is full or the stream ends; returns the bytes read.
pub(crate) fn fill(r: &mut impl Read, buf: &mut [u8]) -> io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

fn too_large(path: &Path, bytes: u64) -> VolumeError {
    let limit = memory::limit_bytes();
    VolumeError::TooLarge {
        what: format!("{} (sample buffer)", path.display()),
        bytes,
        human: memory::human_bytes(bytes),
        limit,
        limit_human: memory::human_bytes(limit),
        remedy: memory::VOLUME_REMEDY.into(),
    }
}
