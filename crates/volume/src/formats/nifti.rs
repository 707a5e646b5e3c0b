//! NIfTI-1 single files, `.nii` and `.nii.gz`.
//!
//! Reading: the 348-byte header is parsed by the `nifti` crate (which also detects the byte
//! order); the samples are then read by this crate's bounded payload reader, so the header is
//! checked against the memory limit before anything is allocated (the `nifti` crate's in-memory
//! reader would allocate whatever the header says first). Following the conventions, spacing
//! comes from `pixdim[1..4]` (positive, as in every format), `scl_slope`/`scl_inter` become the
//! [`ValueScale`] when the slope is set (non-zero and finite), and the sform/qform is not
//! applied: the volume is axis-aligned with origin 0. Datatypes 2 (u8), 512 (u16), 4 (i16)
//! and 16 (f32) are read; `dim[0]` must be 3, or 4 with `dim[4] = 1`. A gzip-compressed file is
//! recognised by its first bytes whatever its name, and a `.gz` name that does not start like a
//! plain header is read as gzip (so noise under that name is reported as bad gzip). NIfTI-2 and `.hdr`/`.img` pairs are not
//! supported.
//!
//! Writing: the header and the 4-byte extension flag are written here (`vox_offset` 352, magic
//! `n+1`), in the requested byte order, followed by the samples, all through gzip for
//! `.nii.gz`. The origin is stored as the qform/sform translation for other tools (code 1,
//! scanner), although this crate's reader returns origin 0 as the conventions say.

use super::output::StreamSpec;
use super::payload::{fill, Payload, Start};
use super::{check_shape, refuse_compression, signed_dims, Compression, Layout, WriteOptions};
use crate::error::VolumeError;
use crate::scalar::ScalarType;
use crate::volume::{ValueScale, VolumeHeader};
use ::nifti::{Endianness, NiftiHeader};
use flate2::read::MultiGzDecoder;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;

/// Size of a NIfTI-1 header.
const HEADER_BYTES: usize = 348;
/// Where this crate's writer puts the samples: header plus the 4-byte extension flag.
const VOX_OFFSET: usize = 352;

/// The NIfTI datatype code of a sample type.
fn datatype_code(t: ScalarType) -> i16 {
    match t {
        ScalarType::U8 => 2,
        ScalarType::I16 => 4,
        ScalarType::F32 => 16,
        ScalarType::U16 => 512,
    }
}

fn scalar_type(code: i16) -> Option<ScalarType> {
    ScalarType::ALL.into_iter().find(|&t| datatype_code(t) == code)
}

/// Reads and parses the header of `path`.
fn read_nifti_header(path: &Path) -> Result<(NiftiHeader, bool), VolumeError> {
    let file = File::open(path).map_err(|e| VolumeError::io(path, e))?;
    let mut r = BufReader::new(file);
    let head = r.fill_buf().map_err(|e| VolumeError::io(path, e))?;
    // Compressed when the bytes say so, or when the name says so and the bytes do not start
    // like a plain NIfTI-1 header (a mislabelled plain `.nii.gz` still reads).
    let plain_start = head.starts_with(&348i32.to_le_bytes()) || head.starts_with(&348i32.to_be_bytes());
    let gz_name = path.to_string_lossy().to_ascii_lowercase().ends_with(".gz");
    let gz = head.starts_with(&[0x1f, 0x8b]) || (gz_name && !plain_start);
    let mut raw = [0u8; HEADER_BYTES];
    let got = if gz {
        fill(&mut MultiGzDecoder::new(r), &mut raw)
            .map_err(|source| VolumeError::BadGzip { path: path.to_path_buf(), source })?
    } else {
        fill(&mut r, &mut raw).map_err(|e| VolumeError::io(path, e))?
    };
    if got < HEADER_BYTES {
        return Err(VolumeError::field(
            path,
            "sizeof_hdr",
            format!("the file ends after {got} bytes, inside the {HEADER_BYTES}-byte NIfTI-1 header"),
        ));
    }
    let size = [0, 1, 2, 3].map(|i| raw[i]);
    let (le, be) = (i32::from_le_bytes(size), i32::from_be_bytes(size));
    if le == 540 || be == 540 {
        return Err(VolumeError::Unsupported {
            path: path.to_path_buf(),
            message: "field `sizeof_hdr`: 540 means NIfTI-2, which is not supported; convert to NIfTI-1".into(),
        });
    }
    if le != HEADER_BYTES as i32 && be != HEADER_BYTES as i32 {
        return Err(VolumeError::field(path, "sizeof_hdr", format!("is {le} (expected 348): not a NIfTI-1 file")));
    }
    match &raw[344..348] {
        b"n+1\0" => {}
        b"ni1\0" => {
            return Err(VolumeError::Unsupported {
                path: path.to_path_buf(),
                message: "field `magic`: `ni1` is a .hdr/.img pair, which is not supported; use a single .nii".into(),
            })
        }
        other => {
            return Err(VolumeError::field(
                path,
                "magic",
                format!("is {:?} (expected \"n+1\\0\")", String::from_utf8_lossy(other)),
            ))
        }
    }
    let header = NiftiHeader::from_reader(&raw[..]).map_err(|e| VolumeError::field(path, "header", e.to_string()))?;
    Ok((header, gz))
}

pub(super) fn layout(path: &Path) -> Result<Layout, VolumeError> {
    let (h, gz) = read_nifti_header(path)?;
    // The crate reads `dim` as u16; NIfTI stores i16, so negative extents come back as such.
    let dim = h.dim.map(|d| d as i16);
    if !(dim[0] == 3 || (dim[0] == 4 && dim[4] == 1)) {
        return Err(VolumeError::field(
            path,
            "dim",
            format!(
                "dim[0] is {} (dim[4] {}): only single 3-D volumes are supported (dim[0] = 3, or 4 with dim[4] = 1)",
                dim[0], dim[4]
            ),
        ));
    }
    let dims = signed_dims(path, "dim", &[dim[1], dim[2], dim[3]].map(i64::from))?;
    let scalar_type = scalar_type(h.datatype).ok_or_else(|| VolumeError::UnknownType {
        path: path.to_path_buf(),
        field: "datatype".into(),
        value: match h.data_type() {
            Ok(t) => format!("{} ({t:?})", h.datatype),
            Err(_) => format!("{} (not a NIfTI datatype code)", h.datatype),
        },
    })?;
    let (slope, inter) = (f64::from(h.scl_slope), f64::from(h.scl_inter));
    let value_scale = if slope.is_finite() && slope != 0.0 {
        ValueScale { slope, inter: if inter.is_finite() { inter } else { 0.0 } }
    } else {
        ValueScale::default()
    };
    let header =
        VolumeHeader { dims, spacing: [1, 2, 3].map(|i| h.pixdim[i]), origin: [0.0; 3], scalar_type, value_scale };
    check_shape(&header, path, "dim", "pixdim")?;
    let vox_offset = h.vox_offset;
    if !(vox_offset.is_finite() && vox_offset >= HEADER_BYTES as f32 && vox_offset.fract() == 0.0) {
        return Err(VolumeError::field(
            path,
            "vox_offset",
            format!("is {vox_offset}; it must be a whole number of bytes, at least 348"),
        ));
    }
    let vox_offset = vox_offset as u64;
    let mut payload = if gz {
        Payload {
            compression: Compression::Gzip,
            skip_decoded: vox_offset,
            ..Payload::raw(path.to_path_buf(), Start::At(0), "dim")
        }
    } else {
        Payload::raw(path.to_path_buf(), Start::At(vox_offset), "dim")
    };
    payload.big_endian = h.endianness == Endianness::Big;
    Ok(Layout { header_path: path.to_path_buf(), header, dims_field: "dim", spacing_field: "pixdim", payload })
}

/// A header being filled in, in one byte order.
struct HeaderBytes {
    buf: Vec<u8>,
    big_endian: bool,
}

impl HeaderBytes {
    fn put(&mut self, at: usize, le: &[u8], be: &[u8]) {
        let b = if self.big_endian { be } else { le };
        self.buf[at..at + b.len()].copy_from_slice(b);
    }
    fn i16(&mut self, at: usize, v: i16) {
        self.put(at, &v.to_le_bytes(), &v.to_be_bytes());
    }
    fn i32(&mut self, at: usize, v: i32) {
        self.put(at, &v.to_le_bytes(), &v.to_be_bytes());
    }
    fn f32(&mut self, at: usize, v: f32) {
        self.put(at, &v.to_le_bytes(), &v.to_be_bytes());
    }
    fn f32s(&mut self, at: usize, vs: &[f32]) {
        for (i, &v) in vs.iter().enumerate() {
            self.f32(at + 4 * i, v);
        }
    }
}

/// The 348-byte header plus the 4-byte extension flag (no extensions), offsets as in nifti1.h.
fn header_bytes(h: &VolumeHeader, big_endian: bool) -> Vec<u8> {
    let mut b = HeaderBytes { buf: vec![0; VOX_OFFSET], big_endian };
    let [nx, ny, nz] = h.dims.map(|d| d as i16);
    let [sx, sy, sz] = h.spacing;
    let [ox, oy, oz] = h.origin;
    b.i32(0, HEADER_BYTES as i32); // sizeof_hdr
    for (i, d) in [3, nx, ny, nz, 1, 1, 1, 1].into_iter().enumerate() {
        b.i16(40 + 2 * i, d); // dim
    }
    b.i16(70, datatype_code(h.scalar_type));
    b.i16(72, (h.scalar_type.size_bytes() * 8) as i16); // bitpix
    b.f32s(76, &[1.0, sx, sy, sz, 1.0, 1.0, 1.0, 1.0]); // pixdim, pixdim[0] = qfac
    b.f32(108, VOX_OFFSET as f32);
    b.f32(112, h.value_scale.slope as f32);
    b.f32(116, h.value_scale.inter as f32);
    b.buf[123] = 2; // xyzt_units: millimetres
    b.buf[148..157].copy_from_slice(b"sortfirst"); // descrip
    b.i16(252, 1); // qform_code: scanner
    b.i16(254, 1); // sform_code: scanner
    b.f32s(268, &[ox, oy, oz]); // qoffset (quatern_b/c/d stay 0: identity)
    b.f32s(280, &[sx, 0.0, 0.0, ox]); // srow_x
    b.f32s(296, &[0.0, sy, 0.0, oy]); // srow_y
    b.f32s(312, &[0.0, 0.0, sz, oz]); // srow_z
    b.buf[344..348].copy_from_slice(b"n+1\0");
    b.buf
}

pub(super) fn writer(path: &Path, header: &VolumeHeader, options: WriteOptions) -> Result<StreamSpec, VolumeError> {
    let gz = path.to_string_lossy().to_ascii_lowercase().ends_with(".gz");
    if options.compress && !gz {
        return Err(refuse_compression(path, "name the file .nii.gz to write compressed NIfTI"));
    }
    if let Some(d) = header.dims.iter().find(|&&d| d > i16::MAX as usize) {
        return Err(VolumeError::field(
            path,
            "dim",
            format!("{d} samples along an axis; NIfTI-1 holds at most {}", i16::MAX),
        ));
    }
    let bytes = header_bytes(header, options.big_endian);
    let (plain_prefix, encoded_prefix) = if gz { (Vec::new(), bytes) } else { (bytes, Vec::new()) };
    Ok(StreamSpec {
        data_path: path.to_path_buf(),
        companion: None,
        patches: false,
        plain_prefix,
        encoded_prefix,
        compression: if gz { Compression::Gzip } else { Compression::None },
        big_endian: options.big_endian,
        epilogue: Box::new(|_| Vec::new()),
    })
}
