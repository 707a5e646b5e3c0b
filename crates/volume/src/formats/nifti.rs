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
//! `funused2` at the same offsets), and the grid's origin is 0. The affine is nibabel's
//! `img.affine` (`get_best_affine`): the sform (`srow_x/y/z`) when `sform_code` is non-zero,
//! else the qform (quaternion `b, c, d`, `a` computed; `qfac` from `pixdim[0]`, −1 or else 1;
//! `qoffset`) when `qform_code` is non-zero, else nibabel's fallback `diag(-pixdim[1],
//! pixdim[2], pixdim[3])` with the volume's centre `(dims - 1) / 2` at 0; Analyze files (which
//! nibabel loads as SPM Analyze) take that fallback centred on SPM's 1-based `origin` field
//! when it is set and within `(-dims, 2 dims)` (a `.mat` file beside them is not read).
//! Datatypes 2 (u8), 512 (u16), 4 (i16) and 16 (f32) are read.
//! `dim[0]` is 3, or 4 for a series of volumes along `dim[4]` (time), of which one is read
//! ([`super::read_volume_at`]); higher dimensions must have extent 1. A gzip-compressed single
//! file is recognised by its first bytes whatever its name, and a `.gz` name that does not
//! start like a plain header is read as gzip (so noise under that name is reported as bad
//! gzip).
//!
//! Writing: a NIfTI-1 single file: the header and the 4-byte extension flag are written here
//! (`vox_offset` 352, magic `n+1`), in the requested byte order, followed by the samples, all
//! through gzip for `.nii.gz`. The sform (code 1, scanner, as dcm2niix writes) is the volume's
//! affine, or without one the grid (spacing, the origin as translation); the qform (code 1) is
//! the same map when it is rigid with `pixdim` as its axis lengths, else `qform_code` is 0.
//! Without an affine the header is the one written before affines were kept.

use super::output::StreamSpec;
use super::payload::{fill, Payload, Start};
use super::{placed, refuse_compression, signed_dims, Compression, Layout, WriteOptions};
use crate::affine::Affine;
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
    qform_code: i32,
    sform_code: i32,
    /// `quatern_b`, `quatern_c`, `quatern_d`.
    quatern: [f64; 3],
    /// `qoffset_x`, `qoffset_y`, `qoffset_z`.
    qoffset: [f64; 3],
    /// `srow_x`, `srow_y`, `srow_z`.
    srow: [[f64; 4]; 3],
    /// SPM's `origin` (Analyze's `originator`, five shorts at offset 253; 1-based voxel
    /// indices of the world origin), zero for NIfTI.
    spm_origin: [i64; 3],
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
            qform_code: b.i32(344),
            sform_code: b.i32(348),
            quatern: std::array::from_fn(|i| b.f64(352 + 8 * i)),
            qoffset: std::array::from_fn(|i| b.f64(376 + 8 * i)),
            srow: std::array::from_fn(|r| std::array::from_fn(|c| b.f64(400 + 32 * r + 8 * c))),
            spm_origin: [0; 3],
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
        qform_code: i32::from(b.i16(252)),
        sform_code: i32::from(b.i16(254)),
        quatern: std::array::from_fn(|i| b.f32(256 + 4 * i)),
        qoffset: std::array::from_fn(|i| b.f32(268 + 4 * i)),
        srow: std::array::from_fn(|r| std::array::from_fn(|c| b.f32(280 + 16 * r + 4 * c))),
        spm_origin: if flavour == Flavour::Analyze {
            std::array::from_fn(|i| i64::from(b.i16(253 + 2 * i)))
        } else {
            [0; 3]
        },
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
    let header = placed(header, Some(best_affine(&h, dims)), &header_path, "dim", "pixdim")?;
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

/// The index-to-world affine nibabel gives as `img.affine` (`get_best_affine`), and the header
/// fields it came from: the sform when `sform_code` is set, else the qform when `qform_code` is
/// set, else nibabel's fallback ([`base_affine`]; for Analyze, SPM's `origin` when it is sensible).
fn best_affine(h: &Fields, dims: [usize; 3]) -> (Affine, &'static str) {
    if h.flavour == Flavour::Analyze {
        return (base_affine(h, dims, h.spm_origin), "origin");
    }
    if h.sform_code != 0 {
        let linear = std::array::from_fn(|r| [h.srow[r][0], h.srow[r][1], h.srow[r][2]]);
        return (Affine { linear, translation: h.srow.map(|row| row[3]) }, "srow_x, srow_y, srow_z");
    }
    if h.qform_code != 0 {
        return (qform_affine(h), "quatern_b, quatern_c, quatern_d, qoffset");
    }
    (base_affine(h, dims, [0; 3]), "pixdim")
}

/// The qform (NIfTI-1 standard, as nibabel's `get_qform`): the rotation of the quaternion
/// `(a, b, c, d)`, `a` computed from `b, c, d` (0 when they reach unit length, within single
/// precision), times `diag(pixdim[1], pixdim[2], qfac * pixdim[3])`; `qfac` is `pixdim[0]`
/// when that is −1, else 1 (nibabel's fix for other values), and `qoffset` the translation.
fn qform_affine(h: &Fields) -> Affine {
    let [b, c, d] = h.quatern;
    let w2 = 1.0 - (b * b + c * c + d * d);
    let a = if w2.abs() < 3.0 * f64::from(f32::EPSILON) || w2 < 0.0 { 0.0 } else { w2.sqrt() };
    let rotation = quaternion_matrix([a, b, c, d]);
    let qfac = if h.pixdim[0] == -1.0 { -1.0 } else { 1.0 };
    let scale = [h.pixdim[1], h.pixdim[2], qfac * h.pixdim[3]];
    Affine { linear: rotation.map(|row| std::array::from_fn(|col| row[col] * scale[col])), translation: h.qoffset }
}

/// The rotation matrix of a quaternion `(w, x, y, z)`, normalised (nibabel's `quat2mat`).
fn quaternion_matrix([w, x, y, z]: [f64; 4]) -> [[f64; 3]; 3] {
    let n = w * w + x * x + y * y + z * z;
    if n < f64::EPSILON {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let s = 2.0 / n;
    let (xs, ys, zs) = (x * s, y * s, z * s);
    let (wx, wy, wz) = (w * xs, w * ys, w * zs);
    let (xx, xy, xz) = (x * xs, x * ys, x * zs);
    let (yy, yz, zz) = (y * ys, y * zs, z * zs);
    [[1.0 - (yy + zz), xy - wz, xz + wy], [xy + wz, 1.0 - (xx + zz), yz - wx], [xz - wy, yz + wx, 1.0 - (xx + yy)]]
}

/// nibabel's affine of a header without sform or qform (`shape_zoom_affine` with x flipped,
/// LAS): `diag(-pixdim[1], pixdim[2], pixdim[3])`, the translation putting voxel `centre` at 0;
/// `centre` is the volume's centre `(dims - 1) / 2`, or SPM's 1-based `origin` less 1 when it is
/// set and within `(-dims, 2 dims)` (nibabel's `get_origin_affine` of SPM Analyze files).
fn base_affine(h: &Fields, dims: [usize; 3], spm_origin: [i64; 3]) -> Affine {
    let n = dims.map(|d| d as i64);
    let sensible =
        spm_origin.iter().any(|&o| o != 0) && (0..3).all(|a| spm_origin[a] > -n[a] && spm_origin[a] < 2 * n[a]);
    let centre: [f64; 3] =
        std::array::from_fn(|a| if sensible { (spm_origin[a] - 1) as f64 } else { (n[a] - 1) as f64 / 2.0 });
    let zooms = [-h.pixdim[1], h.pixdim[2], h.pixdim[3]];
    let mut linear = [[0.0; 3]; 3];
    for a in 0..3 {
        linear[a][a] = zooms[a];
    }
    Affine { linear, translation: std::array::from_fn(|a| -centre[a] * zooms[a]) }
}

/// The quaternion `(b, c, d)` and `qfac` of a rotation (orthonormal columns; one with a mirror
/// gets `qfac` −1 and its third column negated), as nifti1_io's `nifti_mat44_to_quatern`.
fn quaternion_of(rotation: &[[f64; 3]; 3]) -> ([f64; 3], f64) {
    let mut r = *rotation;
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1]) - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    let qfac = if det < 0.0 { -1.0 } else { 1.0 };
    for row in &mut r {
        row[2] *= qfac;
    }
    let trace = r[0][0] + r[1][1] + r[2][2] + 1.0;
    let (a, b, c, d) = if trace > 0.5 {
        let a = 0.5 * trace.sqrt();
        (a, 0.25 * (r[2][1] - r[1][2]) / a, 0.25 * (r[0][2] - r[2][0]) / a, 0.25 * (r[1][0] - r[0][1]) / a)
    } else {
        let xd = 1.0 + r[0][0] - (r[1][1] + r[2][2]);
        let yd = 1.0 + r[1][1] - (r[0][0] + r[2][2]);
        let zd = 1.0 + r[2][2] - (r[0][0] + r[1][1]);
        if xd > 1.0 {
            let b = 0.5 * xd.sqrt();
            (0.25 * (r[2][1] - r[1][2]) / b, b, 0.25 * (r[0][1] + r[1][0]) / b, 0.25 * (r[0][2] + r[2][0]) / b)
        } else if yd > 1.0 {
            let c = 0.5 * yd.sqrt();
            (0.25 * (r[0][2] - r[2][0]) / c, 0.25 * (r[0][1] + r[1][0]) / c, c, 0.25 * (r[1][2] + r[2][1]) / c)
        } else {
            let d = 0.5 * zd.sqrt();
            (0.25 * (r[1][0] - r[0][1]) / d, 0.25 * (r[0][2] + r[2][0]) / d, 0.25 * (r[1][2] + r[2][1]) / d, d)
        }
    };
    let sign = if a < 0.0 { -1.0 } else { 1.0 };
    ([b, c, d].map(|q| q * sign), qfac)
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
    b.i32(0, HEADER_BYTES as i32); // sizeof_hdr
    for (i, d) in [3, nx, ny, nz, 1, 1, 1, 1].into_iter().enumerate() {
        b.i16(40 + 2 * i, d); // dim
    }
    b.i16(70, datatype_code(h.scalar_type));
    b.i16(72, (h.scalar_type.size_bytes() * 8) as i16); // bitpix
    let (qform_code, quatern, qfac, srow) = xforms(h);
    b.f32s(76, &[qfac, sx, sy, sz, 1.0, 1.0, 1.0, 1.0]); // pixdim, pixdim[0] = qfac
    b.f32(108, VOX_OFFSET as f32);
    b.f32(112, h.value_scale.slope as f32);
    b.f32(116, h.value_scale.inter as f32);
    b.buf[123] = 2; // xyzt_units: millimetres
    b.buf[148..157].copy_from_slice(b"sortfirst"); // descrip
    b.i16(252, qform_code);
    b.i16(254, 1); // sform_code: scanner
    b.f32s(256, &quatern); // quatern_b, quatern_c, quatern_d
    b.f32s(268, &[srow[0][3], srow[1][3], srow[2][3]]); // qoffset
    for (r, row) in srow.iter().enumerate() {
        b.f32s(280 + 16 * r, row); // srow_x, srow_y, srow_z
    }
    b.buf[344..348].copy_from_slice(b"n+1\0");
    b.buf
}

/// The transforms written: `qform_code`, the quaternion `(b, c, d)`, `qfac` and the sform rows
/// (code 1, scanner, as dcm2niix writes). Without an affine: the axis-aligned grid with the
/// origin as translation (qform and sform code 1, identity quaternion). With one: the sform is
/// the affine, and the qform (code 1) the same map when it is rigid with the header's spacing
/// as its axis lengths (a quaternion holds only a rotation, `pixdim` the lengths); otherwise
/// `qform_code` is 0 and the sform alone says where the volume lies.
fn xforms(h: &VolumeHeader) -> (i16, [f32; 3], f32, [[f32; 4]; 3]) {
    let a = h.world_affine();
    let srow = std::array::from_fn(|r| {
        let l = a.linear[r];
        [l[0], l[1], l[2], a.translation[r]].map(|v| v as f32)
    });
    match a.grid_to_world(h.spacing, h.origin) {
        Ok(rigid) => {
            let (quatern, qfac) = quaternion_of(&rigid.rotation);
            (1, quatern.map(|q| q as f32), qfac as f32, srow)
        }
        Err(_) => (0, [0.0; 3], 1.0, srow),
    }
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
