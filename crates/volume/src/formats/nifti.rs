//! NIfTI-1 and NIfTI-2 single files (`.nii`, `.nii.gz`), their header/image pairs
//! (`.hdr` + `.img`), and Analyze 7.5 pairs.
//!
//! Reading: the header is parsed here at its fixed offsets (nifti1.h, nifti2.h, Analyze 7.5's
//! dbh.h), in the byte order its `sizeof_hdr` (348 or 540) shows; the samples are then read by
//! this crate's bounded payload reader, so the header is checked against the memory limit
//! before anything is allocated. A pair's samples are in the `.img` beside the `.hdr` (either
//! name may be given), at `vox_offset`. Following the conventions, spacing comes from
//! `pixdim[1..4]` (positive, as in every format), `scl_slope`/`scl_inter` become the
//! [`ValueScale`] when the slope is set (non-zero and finite; Analyze: SPM's `funused1` and
//! `funused2` at the same offsets), and the sform/qform is not applied: the volume is
//! axis-aligned with origin 0. Datatypes 2 (u8), 512 (u16), 4 (i16) and 16 (f32) are read.
//! `dim[0]` is 3, or 4 for a series of volumes along `dim[4]` (time), of which one is read
//! ([`super::read_volume_at`]); higher dimensions must have extent 1. A gzip-compressed single
//! file is recognised by its first bytes whatever its name, and a `.gz` name that does not
//! start like a plain header is read as gzip (so noise under that name is reported as bad
//! gzip).
//!
//! Writing: a NIfTI-1 single file: the header and the 4-byte extension flag are written here
//! (`vox_offset` 352, magic `n+1`), in the requested byte order, followed by the samples, all
//! through gzip for `.nii.gz`. The origin is stored as the qform/sform translation for other
//! tools (code 1, scanner), although this crate's reader returns origin 0 as the conventions say.

use super::output::StreamSpec;
use super::payload::{fill, Payload, Start};
use super::{check_shape, refuse_compression, signed_dims, Compression, Layout, WriteOptions};
use crate::error::VolumeError;
use crate::scalar::ScalarType;
use crate::volume::{ValueScale, VolumeHeader};
use flate2::read::MultiGzDecoder;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

/// Size of a NIfTI-1 (and Analyze 7.5) header.
const HEADER_BYTES: usize = 348;
/// Size of a NIfTI-2 header.
const HEADER2_BYTES: usize = 540;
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

/// The kinds of header this reader knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Flavour {
    Nifti1,
    Nifti2,
    Analyze,
}

impl Flavour {
    fn name(self) -> &'static str {
        match self {
            Flavour::Nifti1 => "NIfTI-1",
            Flavour::Nifti2 => "NIfTI-2",
            Flavour::Analyze => "Analyze 7.5",
        }
    }
}

/// What a volume needs of a NIfTI-1, NIfTI-2 or Analyze 7.5 header, widened to one type.
struct Fields {
    flavour: Flavour,
    big_endian: bool,
    dim: [i64; 8],
    datatype: i16,
    pixdim: [f64; 8],
    vox_offset: f64,
    scl_slope: f64,
    scl_inter: f64,
    /// The magic says a `.hdr`/`.img` pair (Analyze files always are one).
    pair: bool,
}

/// Reads the fields at fixed offsets of a header in one byte order.
struct Bytes<'a> {
    raw: &'a [u8],
    big_endian: bool,
}

impl Bytes<'_> {
    fn get<const N: usize>(&self, at: usize) -> [u8; N] {
        let mut b = [0u8; N];
        b.copy_from_slice(&self.raw[at..at + N]);
        if self.big_endian {
            b.reverse();
        }
        b
    }
    fn i16(&self, at: usize) -> i16 {
        i16::from_le_bytes(self.get(at))
    }
    fn i32(&self, at: usize) -> i32 {
        i32::from_le_bytes(self.get(at))
    }
    fn i64(&self, at: usize) -> i64 {
        i64::from_le_bytes(self.get(at))
    }
    fn f32(&self, at: usize) -> f64 {
        f64::from(f32::from_le_bytes(self.get(at)))
    }
    fn f64(&self, at: usize) -> f64 {
        f64::from_le_bytes(self.get(at))
    }
}

/// Parses a header's bytes (at least [`HEADER_BYTES`]; [`HEADER2_BYTES`] for NIfTI-2).
fn parse(path: &Path, raw: &[u8]) -> Result<Fields, VolumeError> {
    let size = [0, 1, 2, 3].map(|i| raw[i]);
    let (le, be) = (i32::from_le_bytes(size), i32::from_be_bytes(size));
    let known = |n: i32| n == HEADER_BYTES as i32 || n == HEADER2_BYTES as i32;
    if !known(le) && !known(be) {
        return Err(VolumeError::field(
            path,
            "sizeof_hdr",
            format!("is {le} (expected 348 for NIfTI-1 or Analyze 7.5, 540 for NIfTI-2): not a NIfTI or Analyze file"),
        ));
    }
    let big_endian = !known(le);
    let b = Bytes { raw, big_endian };
    if b.i32(0) == HEADER2_BYTES as i32 {
        if raw.len() < HEADER2_BYTES {
            return Err(VolumeError::field(
                path,
                "sizeof_hdr",
                format!("the file ends after {} bytes, inside the 540-byte NIfTI-2 header", raw.len()),
            ));
        }
        let pair = match &raw[4..12] {
            b"n+2\0\r\n\x1a\n" => false,
            b"ni2\0\r\n\x1a\n" => true,
            other => {
                return Err(VolumeError::field(
                    path,
                    "magic",
                    format!("is {:?} (expected \"n+2\" or \"ni2\" and \\r\\n\\x1a\\n)", String::from_utf8_lossy(other)),
                ))
            }
        };
        return Ok(Fields {
            flavour: Flavour::Nifti2,
            big_endian,
            dim: std::array::from_fn(|i| b.i64(16 + 8 * i)),
            datatype: b.i16(12),
            pixdim: std::array::from_fn(|i| b.f64(104 + 8 * i)),
            vox_offset: b.i64(168) as f64,
            scl_slope: b.f64(176),
            scl_inter: b.f64(184),
            pair,
        });
    }
    let (flavour, pair) = match &raw[344..348] {
        b"n+1\0" => (Flavour::Nifti1, false),
        b"ni1\0" => (Flavour::Nifti1, true),
        _ => (Flavour::Analyze, true),
    };
    Ok(Fields {
        flavour,
        big_endian,
        dim: std::array::from_fn(|i| i64::from(b.i16(40 + 2 * i))),
        datatype: b.i16(70),
        pixdim: std::array::from_fn(|i| b.f32(76 + 4 * i)),
        vox_offset: b.f32(108),
        scl_slope: b.f32(112),
        scl_inter: b.f32(116),
        pair,
    })
}

/// The header and image files of `path`: itself for a single file; for a pair, the `.hdr`
/// and the `.img` beside it (either may be named; the case of the extension is kept).
fn pair_files(path: &Path) -> (PathBuf, Option<PathBuf>) {
    let name = path.to_string_lossy();
    let lower = name.to_ascii_lowercase();
    let swap = |from: &str, to: &str| {
        let stem = &name[..name.len() - from.len()];
        let ext = &name[name.len() - from.len()..];
        let to = if ext.chars().any(|c| c.is_ascii_uppercase()) { to.to_ascii_uppercase() } else { to.to_string() };
        PathBuf::from(format!("{stem}{to}"))
    };
    if lower.ends_with(".hdr") {
        (path.to_path_buf(), Some(swap(".hdr", ".img")))
    } else if lower.ends_with(".img") {
        (swap(".img", ".hdr"), Some(path.to_path_buf()))
    } else {
        (path.to_path_buf(), None)
    }
}

/// A header as read: its fields, its file (the `.hdr` of a pair), whether that file is
/// gzip-compressed, and the file holding the samples.
struct Header {
    fields: Fields,
    path: PathBuf,
    gz: bool,
    data: PathBuf,
}

/// Reads and parses the header of `path` (a single file, or either file of a pair).
fn read_nifti_header(path: &Path) -> Result<Header, VolumeError> {
    let (header_path, image) = pair_files(path);
    let file = File::open(&header_path).map_err(|e| VolumeError::io(&header_path, e))?;
    let mut r = BufReader::new(file);
    let head = r.fill_buf().map_err(|e| VolumeError::io(&header_path, e))?;
    // Compressed when the bytes say so, or when the name says so and the bytes do not start
    // like a plain header (a mislabelled plain `.nii.gz` still reads).
    let sizes = [348i32, 540].into_iter().flat_map(|n| [n.to_le_bytes(), n.to_be_bytes()]);
    let plain_start = sizes.clone().any(|s| head.starts_with(&s));
    let gz_name = header_path.to_string_lossy().to_ascii_lowercase().ends_with(".gz");
    let gz = head.starts_with(&[0x1f, 0x8b]) || (gz_name && !plain_start);
    let mut raw = [0u8; HEADER2_BYTES];
    let got = if gz {
        fill(&mut MultiGzDecoder::new(r), &mut raw)
            .map_err(|source| VolumeError::BadGzip { path: header_path.clone(), source })?
    } else {
        fill(&mut r, &mut raw).map_err(|e| VolumeError::io(&header_path, e))?
    };
    if got < HEADER_BYTES {
        return Err(VolumeError::field(
            &header_path,
            "sizeof_hdr",
            format!("the file ends after {got} bytes, inside the {HEADER_BYTES}-byte header"),
        ));
    }
    let fields = parse(&header_path, &raw[..got])?;
    let data = match (fields.pair, image) {
        (false, None) => header_path.clone(),
        (true, Some(img)) if !gz => img,
        (true, Some(_)) => {
            return Err(VolumeError::Unsupported {
                path: header_path,
                message: "a compressed .hdr of a header/image pair; decompress it (gunzip)".into(),
            })
        }
        (true, None) => {
            return Err(VolumeError::field(
                &header_path,
                "magic",
                format!(
                    "{}: the header of a .hdr/.img pair in a single file; name it .hdr with its .img beside it",
                    fields.flavour.name()
                ),
            ))
        }
        (false, Some(_)) => {
            return Err(VolumeError::field(
                &header_path,
                "magic",
                "says a single .nii file, but the file is named .hdr/.img; rename it .nii",
            ))
        }
    };
    Ok(Header { fields, path: header_path, gz, data })
}

pub(super) fn layout(path: &Path) -> Result<Layout, VolumeError> {
    let Header { fields: h, path: header_path, gz, data: data_path } = read_nifti_header(path)?;
    let dim = h.dim;
    let ndim = dim[0];
    if !(3..=7).contains(&ndim) {
        return Err(VolumeError::field(
            &header_path,
            "dim",
            format!("dim[0] is {ndim}: a volume has 3 dimensions (or 4 for a series of volumes)"),
        ));
    }
    if let Some(i) = (5..=ndim as usize).find(|&i| dim[i] != 1) {
        return Err(VolumeError::field(
            &header_path,
            "dim",
            format!("dim[{i}] is {}: only 3-D volumes and 4-D series (along dim[4]) are supported", dim[i]),
        ));
    }
    let time_points = if ndim >= 4 { dim[4] } else { 1 };
    if time_points < 1 {
        return Err(VolumeError::field(
            &header_path,
            "dim",
            format!("dim[4] is {time_points}: a series holds at least one volume"),
        ));
    }
    let dims = signed_dims(&header_path, "dim", &dim[1..4])?;
    let scalar_type = scalar_type(h.datatype).ok_or_else(|| VolumeError::UnknownType {
        path: header_path.clone(),
        field: "datatype".into(),
        value: format!("{} ({})", h.datatype, datatype_name(h.datatype)),
    })?;
    let (slope, inter) = (h.scl_slope, h.scl_inter);
    let value_scale = if slope.is_finite() && slope != 0.0 {
        ValueScale { slope, inter: if inter.is_finite() { inter } else { 0.0 } }
    } else {
        ValueScale::default()
    };
    let spacing = [1, 2, 3].map(|i| h.pixdim[i] as f32);
    let header = VolumeHeader { dims, spacing, origin: [0.0; 3], scalar_type, value_scale, affine: None };
    check_shape(&header, &header_path, "dim", "pixdim")?;
    let vox_offset = h.vox_offset;
    let least = if h.pair {
        0.0
    } else if h.flavour == Flavour::Nifti2 {
        HEADER2_BYTES as f64
    } else {
        HEADER_BYTES as f64
    };
    if !(vox_offset.is_finite() && vox_offset >= least && vox_offset.fract() == 0.0 && vox_offset < 1e15) {
        return Err(VolumeError::field(
            &header_path,
            "vox_offset",
            format!("is {vox_offset}; it must be a whole number of bytes, at least {least}"),
        ));
    }
    let vox_offset = vox_offset as u64;
    let mut payload = if gz {
        Payload {
            compression: Compression::Gzip,
            skip_decoded: vox_offset,
            ..Payload::raw(data_path, Start::At(0), "dim")
        }
    } else {
        Payload::raw(data_path, Start::At(vox_offset), "dim")
    };
    payload.big_endian = h.big_endian;
    payload.after = (time_points as u64 - 1).saturating_mul(header.data_bytes());
    Ok(Layout {
        header_path,
        header,
        dims_field: "dim",
        spacing_field: "pixdim",
        payload,
        time_points: time_points as usize,
    })
}

/// The name of a NIfTI datatype code this reader does not take.
fn datatype_name(code: i16) -> &'static str {
    match code {
        1 => "binary",
        8 => "int32",
        32 => "complex64",
        64 => "float64",
        128 => "rgb24",
        256 => "int8",
        768 => "uint32",
        1024 => "int64",
        1280 => "uint64",
        1536 => "float128",
        1792 => "complex128",
        2048 => "complex256",
        2304 => "rgba32",
        _ => "not a NIfTI datatype code",
    }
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
    if pair_files(path).1.is_some() {
        return Err(VolumeError::Unsupported {
            path: path.to_path_buf(),
            message: "header/image pairs (.hdr/.img) are read, not written; write a single .nii or .nii.gz".into(),
        });
    }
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
