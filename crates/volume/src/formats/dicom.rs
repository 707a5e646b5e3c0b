//! DICOM: a series of single-frame slice files read as one volume.
//!
//! The input is a directory of slice files (any names; hidden files, sub-directories and files
//! without `DICM` at byte 128 are skipped; a directory holding a `DICOMDIR` is read through it),
//! a `DICOMDIR` file (the files its records reference), or one DICOM file (that file alone, a
//! one-slice volume: to read its series, give the directory). Slices are grouped by
//! `SeriesInstanceUID`; a path holding several series needs a choice (by UID or
//! `SeriesNumber`), and the error without one lists them ([`series`]).
//!
//! Geometry comes from the patient coordinates, never from file names or `InstanceNumber`:
//! slices are sorted along the slice normal (`ImageOrientationPatient` row × column cosines) by
//! the projection of `ImagePositionPatient`, the slice spacing is the step between those
//! projections (not `SliceThickness`), and the in-plane spacing is `PixelSpacing` (row
//! spacing, column spacing: its first value is the step between rows, the grid's y). The
//! header's affine maps (column, row, slice) to RAS ([`Affine::from_lps`]). A series the grid
//! cannot hold exactly is refused rather than resampled: varying size or orientation, missing
//! slices or irregular spacing, duplicate positions, a gantry tilt (positions off the normal).
//!
//! Samples keep their stored type (8 bits → u8, 16 bits → u16 or i16 by
//! `PixelRepresentation`); `RescaleSlope`/`RescaleIntercept` become the header's
//! [`ValueScale`] (CT in Hounsfield units), and slices with differing rescale values are
//! refused. MONOCHROME1 samples are kept as stored (a display inversion, not a change of the
//! values' meaning). Transfer syntaxes read: implicit and explicit VR little endian, explicit VR
//! big endian, RLE Lossless, baseline JPEG (8-bit); any other is refused naming it.
//!
//! Corrupt files: dicom-rs reserves the lengths a file declares before reading them, so every
//! element's declared length is first checked against the bytes the file has left
//! (`dicom_lengths`), and RLE pixel data is decoded here with every length checked (its
//! adapter in dicom-rs trusts the header). The DICOM fuzz target in `tests/fuzz_readers.rs`
//! mutates series in every syntax read here but JPEG.

use crate::affine::Affine;
use crate::error::VolumeError;
use crate::scalar::{Scalar, ScalarType, VoxelData};
use crate::volume::{ValueScale, Volume, VolumeHeader};
use dicom_core::value::{PrimitiveValue, Value};
use dicom_core::Tag;
use dicom_dictionary_std::tags;
use dicom_encoding::transfer_syntax::{Codec, TransferSyntaxIndex};
use dicom_object::file::ReadPreamble;
use dicom_object::{DefaultDicomObject, OpenFileOptions};
use dicom_transfer_syntax_registry::TransferSyntaxRegistry;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

/// Transfer syntaxes whose pixel data is stored as is, and whether it is big endian.
const NATIVE_SYNTAXES: [(&str, bool); 3] =
    [("1.2.840.10008.1.2", false), ("1.2.840.10008.1.2.1", false), ("1.2.840.10008.1.2.2", true)];
/// Encapsulated transfer syntaxes decoded here: RLE Lossless, JPEG Baseline (Process 1).
const DECODED_SYNTAXES: [&str; 2] = ["1.2.840.10008.1.2.5", "1.2.840.10008.1.2.4.50"];
/// The SOP class of a DICOMDIR (Media Storage Directory Storage).
const DICOMDIR_CLASS: &str = "1.2.840.10008.1.3.10";

/// How far the slice steps may differ from their median, as a fraction of it.
const SPACING_TOLERANCE: f64 = 0.01;
/// How far (as a fraction of the smallest pixel spacing) a slice may lie off the line through
/// the first slice along the normal, or two slices' positions may be apart and still be one.
const POSITION_TOLERANCE: f64 = 0.01;
/// How far direction cosines may differ between slices, or from unit length and orthogonality.
const COSINE_TOLERANCE: f64 = 1e-4;

/// One series of a DICOM input, as [`series`] lists it.
#[derive(Clone, Debug, PartialEq)]
pub struct SeriesInfo {
    /// `SeriesInstanceUID`: picks the series exactly.
    pub uid: String,
    /// `SeriesNumber`, when the files have one: picks the series when no other shares it.
    pub number: Option<i64>,
    pub description: String,
    pub modality: String,
    /// How many slice files belong to it.
    pub slices: usize,
    pub rows: usize,
    pub columns: usize,
}

impl std::fmt::Display for SeriesInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let number = self.number.map_or("-".to_string(), |n| n.to_string());
        write!(
            f,
            "series {number} ({}) \"{}\": {}, {} slice{} of {}×{} (rows×columns)",
            self.uid,
            self.description,
            if self.modality.is_empty() { "no modality" } else { &self.modality },
            self.slices,
            if self.slices == 1 { "" } else { "s" },
            self.rows,
            self.columns
        )
    }
}

/// What the header of one slice file says.
#[derive(Clone, Debug)]
struct Slice {
    path: PathBuf,
    series_uid: String,
    series_number: Option<i64>,
    description: String,
    modality: String,
    rows: usize,
    columns: usize,
    orientation: Option<[f64; 6]>,
    position: Option<[f64; 3]>,
    /// `PixelSpacing`: [between rows, between columns].
    pixel_spacing: Option<[f64; 2]>,
    slice_thickness: Option<f64>,
    scalar_type: ScalarType,
    bits_stored: u16,
    rescale: ValueScale,
}

/// Whether `path` is a file with the DICOM preamble (`DICM` at byte 128).
fn has_magic(path: &Path) -> bool {
    let mut head = [0u8; 132];
    std::fs::File::open(path).and_then(|mut f| f.read_exact(&mut head)).is_ok() && &head[128..] == b"DICM"
}

/// Whether a directory holds DICOM input: a `DICOMDIR`, or a file with the DICOM preamble (so
/// that a caller can tell a DICOM directory from another kind, such as a brick store).
pub fn is_dicom_dir(path: &Path) -> bool {
    path.join("DICOMDIR").is_file()
        || std::fs::read_dir(path).is_ok_and(|mut entries| entries.any(|e| e.is_ok_and(|e| is_slice_file(&e))))
}

/// Whether a directory entry is read as a slice file: regular, not hidden, with the preamble.
fn is_slice_file(entry: &std::fs::DirEntry) -> bool {
    let path = entry.path();
    !entry.file_name().to_string_lossy().starts_with('.') && path.is_file() && has_magic(&path)
}

/// The slice files of a directory ([`is_slice_file`]), sorted by name so that listings and
/// errors are the same on every run.
fn directory_files(dir: &Path) -> Result<Vec<PathBuf>, VolumeError> {
    let entries = std::fs::read_dir(dir).map_err(|e| VolumeError::io(dir, e))?;
    let mut files = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| VolumeError::io(dir, e))?;
        if is_slice_file(&entry) {
            files.push(entry.path());
        }
    }
    files.sort();
    Ok(files)
}

fn open_error(path: &Path, e: impl std::error::Error) -> VolumeError {
    let message = crate::error::chain(&e);
    VolumeError::Unsupported { path: path.to_path_buf(), message: format!("not a readable DICOM file: {message}") }
}

/// The DICOM object in the file at `path`, up to its pixel data when `header_only`: the file
/// read once, every element's declared length checked against its size
/// ([`super::dicom_lengths`]) before dicom-rs, which reserves those lengths, parses the bytes.
fn open_object(path: &Path, header_only: bool) -> Result<DefaultDicomObject, VolumeError> {
    let bytes = std::fs::read(path).map_err(|e| VolumeError::io(path, e))?;
    super::dicom_lengths::check(&bytes).map_err(|m| VolumeError::Unsupported {
        path: path.to_path_buf(),
        message: format!("not a readable DICOM file: {m}"),
    })?;
    let options = OpenFileOptions::new().read_preamble(ReadPreamble::Always);
    let options = if header_only { options.read_until(tags::PIXEL_DATA) } else { options };
    options.from_reader(bytes.as_slice()).map_err(|e| open_error(path, e))
}

fn open_header(path: &Path) -> Result<DefaultDicomObject, VolumeError> {
    open_object(path, true)
}

fn is_dicomdir(obj: &DefaultDicomObject) -> bool {
    obj.meta().media_storage_sop_class_uid().trim_end_matches(['\0', ' ']) == DICOMDIR_CLASS
}

/// The files a `DICOMDIR` references (its records' `ReferencedFileID`, relative to its
/// directory).
fn dicomdir_files(path: &Path, obj: &DefaultDicomObject) -> Result<Vec<PathBuf>, VolumeError> {
    let field = "DirectoryRecordSequence (0004,1220)";
    let records = obj
        .element(tags::DIRECTORY_RECORD_SEQUENCE)
        .ok()
        .and_then(|e| e.items())
        .ok_or_else(|| VolumeError::field(path, field, "missing; a DICOMDIR lists its files there"))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let mut files = Vec::new();
    for record in records {
        let Some(id) = record.get(tags::REFERENCED_FILE_ID) else { continue };
        let parts = id.to_multi_str().map_err(|e| {
            VolumeError::field(path, "ReferencedFileID (0004,1500)", format!("not a list of path components: {e}"))
        })?;
        let mut file = base.to_path_buf();
        for part in parts.iter() {
            let part = part.trim();
            if part.is_empty() || part == "." || part == ".." || part.contains(['/', '\\']) {
                return Err(VolumeError::field(
                    path,
                    "ReferencedFileID (0004,1500)",
                    format!("path component {part:?} leaves the DICOMDIR's directory"),
                ));
            }
            file.push(part);
        }
        files.push(file);
    }
    Ok(files)
}

/// The slice headers of a DICOM input (a directory, a DICOMDIR, one file); objects without an
/// image (no `Rows`) are skipped, except when the input is that one object.
fn slices(path: &Path) -> Result<Vec<Slice>, VolumeError> {
    let files = if path.is_dir() {
        let dicomdir = path.join("DICOMDIR");
        if dicomdir.is_file() {
            dicomdir_files(&dicomdir, &open_header(&dicomdir)?)?
        } else {
            directory_files(path)?
        }
    } else {
        let obj = open_header(path)?;
        if is_dicomdir(&obj) {
            dicomdir_files(path, &obj)?
        } else {
            return Ok(vec![slice_header(path, &obj)?]);
        }
    };
    let headers: Vec<Result<Option<Slice>, VolumeError>> = files
        .par_iter()
        .map(|file| {
            let obj = open_header(file)?;
            if is_dicomdir(&obj) || obj.get(tags::ROWS).is_none() {
                return Ok(None);
            }
            slice_header(file, &obj).map(Some)
        })
        .collect();
    let found: Vec<Slice> = headers.into_iter().filter_map(Result::transpose).collect::<Result<_, _>>()?;
    if found.is_empty() {
        return Err(VolumeError::Unsupported {
            path: path.to_path_buf(),
            message: "no DICOM image files found (files need `DICM` at byte 128 and an image)".into(),
        });
    }
    Ok(found)
}

/// A tag's name and number, as errors name it.
fn tag_name(name: &str, tag: Tag) -> String {
    format!("{name} ({:04X},{:04X})", tag.group(), tag.element())
}

/// Reads one slice file's header fields, refusing what this reader cannot hold.
fn slice_header(path: &Path, obj: &DefaultDicomObject) -> Result<Slice, VolumeError> {
    let text = |tag: Tag| obj.get(tag).and_then(|e| e.to_str().ok()).map(|s| s.trim().to_string());
    let bad = |name: &str, tag: Tag, message: String| VolumeError::field(path, tag_name(name, tag), message);
    let int = |name: &str, tag: Tag| -> Result<Option<i64>, VolumeError> {
        obj.get(tag)
            .map(|e| e.to_int::<i64>().map_err(|err| bad(name, tag, format!("not an integer: {err}"))))
            .transpose()
    };
    let required = |name: &str, tag: Tag| -> Result<i64, VolumeError> {
        int(name, tag)?.ok_or_else(|| bad(name, tag, "missing; an image needs it".into()))
    };
    let floats = |name: &str, tag: Tag, n: usize| -> Result<Option<Vec<f64>>, VolumeError> {
        let Some(e) = obj.get(tag) else { return Ok(None) };
        let v = e.to_multi_float64().map_err(|err| bad(name, tag, format!("not numbers: {err}")))?;
        if v.is_empty() {
            return Ok(None);
        }
        if v.len() != n || v.iter().any(|x| !x.is_finite()) {
            return Err(bad(name, tag, format!("expected {n} finite numbers, found {v:?}")));
        }
        Ok(Some(v))
    };

    let syntax = obj.meta().transfer_syntax().trim_end_matches(['\0', ' ']).to_string();
    if !NATIVE_SYNTAXES.iter().any(|(uid, _)| *uid == syntax) && !DECODED_SYNTAXES.contains(&syntax.as_str()) {
        let name = TransferSyntaxRegistry.get(&syntax).map_or("an unknown transfer syntax", |ts| ts.name());
        return Err(VolumeError::field(
            path,
            "TransferSyntaxUID (0002,0010)",
            format!(
                "{name} ({syntax}) is not read; supported: implicit and explicit VR little endian, explicit VR big \
                 endian, RLE Lossless, JPEG Baseline (8-bit); decompress the files first (e.g. gdcmconv --raw, \
                 dcmdjpeg)"
            ),
        ));
    }
    let frames = int("NumberOfFrames", tags::NUMBER_OF_FRAMES)?.unwrap_or(1);
    if frames != 1 {
        return Err(bad(
            "NumberOfFrames",
            tags::NUMBER_OF_FRAMES,
            format!("{frames} frames; only single-frame slice files are read (an enhanced multi-frame file is not)"),
        ));
    }
    let samples = int("SamplesPerPixel", tags::SAMPLES_PER_PIXEL)?.unwrap_or(1);
    if samples != 1 {
        let photometric = text(tags::PHOTOMETRIC_INTERPRETATION).unwrap_or_default();
        return Err(bad(
            "SamplesPerPixel",
            tags::SAMPLES_PER_PIXEL,
            format!("{samples} samples per pixel ({photometric}); only grey-scale images (1 sample) are read"),
        ));
    }
    let bits = required("BitsAllocated", tags::BITS_ALLOCATED)?;
    let signed = required("PixelRepresentation", tags::PIXEL_REPRESENTATION)? == 1;
    let scalar_type = match (bits, signed) {
        (8, false) => ScalarType::U8,
        (16, false) => ScalarType::U16,
        (16, true) => ScalarType::I16,
        _ => {
            return Err(bad(
                "BitsAllocated",
                tags::BITS_ALLOCATED,
                format!(
                    "{bits} bits, {}; read: 8-bit unsigned, 16-bit unsigned or signed",
                    if signed { "signed" } else { "unsigned" }
                ),
            ))
        }
    };
    let bits_stored = int("BitsStored", tags::BITS_STORED)?.unwrap_or(bits);
    if !(1..=bits).contains(&bits_stored) {
        return Err(bad("BitsStored", tags::BITS_STORED, format!("{bits_stored}, with {bits} bits allocated")));
    }
    let extent = |name: &str, tag: Tag| -> Result<usize, VolumeError> {
        let v = required(name, tag)?;
        usize::try_from(v).ok().filter(|&v| v > 0).ok_or_else(|| bad(name, tag, format!("{v}; must be positive")))
    };
    let slope = floats("RescaleSlope", tags::RESCALE_SLOPE, 1)?.map_or(1.0, |v| v[0]);
    let inter = floats("RescaleIntercept", tags::RESCALE_INTERCEPT, 1)?.map_or(0.0, |v| v[0]);
    if slope == 0.0 {
        return Err(bad("RescaleSlope", tags::RESCALE_SLOPE, "0: every value would be the intercept".into()));
    }
    let orientation = floats("ImageOrientationPatient", tags::IMAGE_ORIENTATION_PATIENT, 6)?;
    let position = floats("ImagePositionPatient", tags::IMAGE_POSITION_PATIENT, 3)?;
    let pixel_spacing = floats("PixelSpacing", tags::PIXEL_SPACING, 2)?;
    if let Some(s) = &pixel_spacing {
        if s.iter().any(|&v| v <= 0.0) {
            return Err(bad("PixelSpacing", tags::PIXEL_SPACING, format!("{s:?}; spacing must be positive")));
        }
    }
    Ok(Slice {
        path: path.to_path_buf(),
        series_uid: text(tags::SERIES_INSTANCE_UID).unwrap_or_default(),
        series_number: int("SeriesNumber", tags::SERIES_NUMBER).ok().flatten(),
        description: text(tags::SERIES_DESCRIPTION).unwrap_or_default(),
        modality: text(tags::MODALITY).unwrap_or_default(),
        rows: extent("Rows", tags::ROWS)?,
        columns: extent("Columns", tags::COLUMNS)?,
        orientation: orientation.map(|v| std::array::from_fn(|i| v[i])),
        position: position.map(|v| [v[0], v[1], v[2]]),
        pixel_spacing: pixel_spacing.map(|v| [v[0], v[1]]),
        slice_thickness: floats("SliceThickness", tags::SLICE_THICKNESS, 1)?.map(|v| v[0]).filter(|&v| v > 0.0),
        scalar_type,
        bits_stored: bits_stored as u16,
        rescale: ValueScale { slope, inter },
    })
}

/// The series of slices, in the order [`series`] lists them (by series number, then UID).
fn group(slices: Vec<Slice>) -> Vec<Vec<Slice>> {
    let mut by_uid: BTreeMap<String, Vec<Slice>> = BTreeMap::new();
    for s in slices {
        by_uid.entry(s.series_uid.clone()).or_default().push(s);
    }
    let mut groups: Vec<Vec<Slice>> = by_uid.into_values().collect();
    groups.sort_by(|a, b| (a[0].series_number, &a[0].series_uid).cmp(&(b[0].series_number, &b[0].series_uid)));
    groups
}

fn info(series: &[Slice]) -> SeriesInfo {
    let s = &series[0];
    SeriesInfo {
        uid: s.series_uid.clone(),
        number: s.series_number,
        description: s.description.clone(),
        modality: s.modality.clone(),
        slices: series.len(),
        rows: s.rows,
        columns: s.columns,
    }
}

/// The series of a DICOM input (a directory, a `DICOMDIR`, a file), read from the headers only.
pub fn series(path: &Path) -> Result<Vec<SeriesInfo>, VolumeError> {
    Ok(group(slices(path)?).iter().map(|s| info(s)).collect())
}

/// The series `choice` names (a `SeriesInstanceUID`, else a `SeriesNumber`), or the only one.
fn select(path: &Path, mut groups: Vec<Vec<Slice>>, choice: Option<&str>) -> Result<Vec<Slice>, VolumeError> {
    let field = tag_name("SeriesInstanceUID", tags::SERIES_INSTANCE_UID);
    let listing = |groups: &[Vec<Slice>]| groups.iter().map(|g| format!("\n  {}", info(g))).collect::<String>();
    let picked: Vec<usize> = match choice {
        None if groups.len() == 1 => vec![0],
        None => {
            return Err(VolumeError::field(
                path,
                field,
                format!(
                    "{} series here; pick one by UID or series number (--series UID|NUMBER; Python: series=...):{}",
                    groups.len(),
                    listing(&groups)
                ),
            ))
        }
        Some(c) => {
            let c = c.trim();
            let by_uid: Vec<usize> = (0..groups.len()).filter(|&i| groups[i][0].series_uid == c).collect();
            if by_uid.is_empty() {
                let number = c.parse::<i64>().ok();
                (0..groups.len()).filter(|&i| number.is_some() && groups[i][0].series_number == number).collect()
            } else {
                by_uid
            }
        }
    };
    match picked[..] {
        [i] => Ok(groups.swap_remove(i)),
        [] => Err(VolumeError::field(
            path,
            field,
            format!("no series has UID or number {:?}; the series here:{}", choice.unwrap_or(""), listing(&groups)),
        )),
        _ => Err(VolumeError::field(
            path,
            field,
            format!(
                "{} series have number {:?}; pick one by UID:{}",
                picked.len(),
                choice.unwrap_or(""),
                listing(&picked.iter().map(|&i| groups[i].clone()).collect::<Vec<_>>())
            ),
        )),
    }
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| a[i] * b[i]).sum()
}

fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// Checks that the slices of one series form a regular grid, sorts them along the slice normal
/// and gives the volume's header.
fn geometry(series: &mut [Slice]) -> Result<VolumeHeader, VolumeError> {
    let first = series[0].clone();
    for s in series.iter() {
        let differ = |name: &str, tag: Tag, a: String, b: String| {
            VolumeError::field(
                &s.path,
                tag_name(name, tag),
                format!("{b}, but {a} in {} of the same series; a volume needs equal slices", first.path.display()),
            )
        };
        if (s.rows, s.columns) != (first.rows, first.columns) {
            let size = |s: &Slice| format!("{}×{} (rows×columns)", s.rows, s.columns);
            return Err(differ("Rows/Columns", tags::ROWS, size(&first), size(s)));
        }
        if (s.scalar_type, s.bits_stored) != (first.scalar_type, first.bits_stored) {
            let kind = |s: &Slice| format!("{} samples of {} bits stored", s.scalar_type, s.bits_stored);
            return Err(differ("BitsAllocated/PixelRepresentation", tags::BITS_ALLOCATED, kind(&first), kind(s)));
        }
        if s.rescale != first.rescale {
            let r = |s: &Slice| format!("slope {} intercept {}", s.rescale.slope, s.rescale.inter);
            return Err(differ("RescaleSlope/RescaleIntercept", tags::RESCALE_SLOPE, r(&first), r(s)));
        }
        let close = |a: Option<&[f64]>, b: Option<&[f64]>, tol: f64| match (a, b) {
            (Some(a), Some(b)) => a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol * x.abs().max(1.0)),
            (a, b) => a.is_none() && b.is_none(),
        };
        if !close(s.orientation.as_ref().map(|v| &v[..]), first.orientation.as_ref().map(|v| &v[..]), COSINE_TOLERANCE)
        {
            return Err(differ(
                "ImageOrientationPatient",
                tags::IMAGE_ORIENTATION_PATIENT,
                format!("{:?}", first.orientation),
                format!("{:?}", s.orientation),
            ));
        }
        if !close(s.pixel_spacing.as_ref().map(|v| &v[..]), first.pixel_spacing.as_ref().map(|v| &v[..]), 1e-4) {
            return Err(differ(
                "PixelSpacing",
                tags::PIXEL_SPACING,
                format!("{:?}", first.pixel_spacing),
                format!("{:?}", s.pixel_spacing),
            ));
        }
    }
    let [row_step, column_step] = first.pixel_spacing.unwrap_or([1.0, 1.0]);
    let n = series.len();
    let header = |slice_step: f64, affine: Option<Affine>| VolumeHeader {
        dims: [first.columns, first.rows, n],
        spacing: [column_step as f32, row_step as f32, slice_step as f32],
        origin: [0.0; 3],
        scalar_type: first.scalar_type,
        value_scale: first.rescale,
        affine,
    };
    let missing = |name: &str, tag: Tag| {
        VolumeError::field(
            &first.path,
            tag_name(name, tag),
            format!("missing; a series of {n} slices needs it to place them"),
        )
    };
    let orientation = match (first.orientation, first.position) {
        (Some(o), Some(_)) => o,
        // One image without patient coordinates (a secondary capture, a radiograph): a grid
        // placed nowhere in particular.
        _ if n == 1 => return Ok(header(first.slice_thickness.unwrap_or(1.0), None)),
        (None, _) => return Err(missing("ImageOrientationPatient", tags::IMAGE_ORIENTATION_PATIENT)),
        (_, None) => return Err(missing("ImagePositionPatient", tags::IMAGE_POSITION_PATIENT)),
    };
    if series.len() > 1 && first.pixel_spacing.is_none() {
        return Err(missing("PixelSpacing", tags::PIXEL_SPACING));
    }
    let row_cos = [orientation[0], orientation[1], orientation[2]];
    let col_cos = [orientation[3], orientation[4], orientation[5]];
    let (lr, lc) = (norm(row_cos), norm(col_cos));
    if (lr - 1.0).abs() > 1e-3 || (lc - 1.0).abs() > 1e-3 || dot(row_cos, col_cos).abs() > 1e-3 {
        return Err(VolumeError::field(
            &first.path,
            tag_name("ImageOrientationPatient", tags::IMAGE_ORIENTATION_PATIENT),
            format!("{orientation:?} are not two perpendicular unit vectors"),
        ));
    }
    let row_cos = row_cos.map(|v| v / lr);
    let col_cos = col_cos.map(|v| v / lc);
    let normal = [
        row_cos[1] * col_cos[2] - row_cos[2] * col_cos[1],
        row_cos[2] * col_cos[0] - row_cos[0] * col_cos[2],
        row_cos[0] * col_cos[1] - row_cos[1] * col_cos[0],
    ];
    let position = |s: &Slice| s.position.ok_or_else(|| missing("ImagePositionPatient", tags::IMAGE_POSITION_PATIENT));
    let mut along = Vec::with_capacity(series.len());
    for s in series.iter() {
        along.push(dot(position(s)?, normal));
    }
    let mut order: Vec<usize> = (0..series.len()).collect();
    order.sort_by(|&a, &b| along[a].total_cmp(&along[b]).then_with(|| series[a].path.cmp(&series[b].path)));
    let sorted: Vec<Slice> = order.iter().map(|&i| series[i].clone()).collect();
    series.clone_from_slice(&sorted);
    let along: Vec<f64> = order.iter().map(|&i| along[i]).collect();
    let origin = position(&series[0])?;
    let in_plane = row_step.min(column_step);

    let slice_step = if series.len() == 1 {
        first.slice_thickness.unwrap_or(1.0)
    } else {
        let steps: Vec<f64> = along.windows(2).map(|w| w[1] - w[0]).collect();
        if let Some(k) = steps.iter().position(|&d| d <= POSITION_TOLERANCE * in_plane) {
            return Err(VolumeError::field(
                &series[k + 1].path,
                tag_name("ImagePositionPatient", tags::IMAGE_POSITION_PATIENT),
                format!(
                    "the same slice position ({:.4} mm along the normal) as {}; a series holds one slice per \
                     position (two acquisitions in one series? remove the duplicates)",
                    along[k + 1],
                    series[k].path.display()
                ),
            ));
        }
        let mut sorted_steps = steps.clone();
        sorted_steps.sort_by(f64::total_cmp);
        let median = sorted_steps[sorted_steps.len() / 2];
        let irregular: Vec<String> = steps
            .iter()
            .enumerate()
            .filter(|(_, &d)| (d - median).abs() > SPACING_TOLERANCE * median)
            .map(|(k, &d)| {
                let missing = (d / median).round() - 1.0;
                format!(
                    "\n  {:.4} mm to {:.4} mm: a step of {d:.4} mm{} ({} → {})",
                    along[k],
                    along[k + 1],
                    if missing >= 1.0 { format!(", {missing} slice(s) missing?") } else { String::new() },
                    series[k].path.display(),
                    series[k + 1].path.display()
                )
            })
            .collect();
        if !irregular.is_empty() {
            return Err(VolumeError::field(
                &first.path,
                tag_name("ImagePositionPatient", tags::IMAGE_POSITION_PATIENT),
                format!(
                    "irregular slice spacing (median step {median:.4} mm along the normal; steps may differ from it by \
                     {}%): a volume needs evenly spaced slices, and the series is not resampled:{}",
                    SPACING_TOLERANCE * 100.0,
                    irregular.concat()
                ),
            ));
        }
        for (s, &a) in series.iter().zip(&along).skip(1) {
            let p = position(s)?;
            let d: [f64; 3] = std::array::from_fn(|r| p[r] - origin[r]);
            let off = norm(std::array::from_fn(|r| d[r] - (a - along[0]) * normal[r]));
            if off > POSITION_TOLERANCE * in_plane {
                let tilt = off.atan2(a - along[0]).to_degrees();
                return Err(VolumeError::field(
                    &s.path,
                    tag_name("ImagePositionPatient", tags::IMAGE_POSITION_PATIENT),
                    format!(
                        "{p:?} lies {off:.4} mm off the slice normal through the first slice ({}): a gantry tilt of \
                         {tilt:.2}°; a sheared series is not read (resample it first, e.g. with dcm2niix)",
                        series[0].path.display()
                    ),
                ));
            }
        }
        (along[along.len() - 1] - along[0]) / (along.len() - 1) as f64
    };
    let steps = [column_step, row_step, slice_step];
    let directions = [row_cos, col_cos, normal];
    let linear: [[f64; 3]; 3] = std::array::from_fn(|r| std::array::from_fn(|c| directions[c][r] * steps[c]));
    Ok(header(slice_step, Some(Affine::from_lps(linear, origin))))
}

/// The chosen series' header (checked, not against the memory limit) and its slices in order.
fn sorted_series(path: &Path, choice: Option<&str>) -> Result<(VolumeHeader, Vec<Slice>), VolumeError> {
    let mut series = select(path, group(slices(path)?), choice)?;
    let header = geometry(&mut series)?;
    header.validate_shape(&series[0].path, "Rows/Columns", "PixelSpacing")?;
    Ok((header, series))
}

/// The header of the series `choice` picks (see [`select`]), reading no pixel data.
pub(crate) fn read_header(path: &Path, choice: Option<&str>) -> Result<VolumeHeader, VolumeError> {
    Ok(sorted_series(path, choice)?.0)
}

/// Reads the series `choice` picks as one volume, its slices decoded in parallel.
pub(crate) fn read_volume(path: &Path, choice: Option<&str>) -> Result<Volume, VolumeError> {
    let (header, series) = sorted_series(path, choice)?;
    header.validate(&series[0].path, "Rows/Columns", "PixelSpacing")?;
    let plane = header.dims[0] * header.dims[1];
    fn assemble<T: Scalar>(series: &[Slice], plane: usize) -> Result<VoxelData, VolumeError> {
        let mut data = vec![T::default(); plane * series.len()];
        data.par_chunks_mut(plane).zip(series).try_for_each(|(out, slice)| {
            let bytes = decode(slice, plane * std::mem::size_of::<T>())?;
            for (v, b) in out.iter_mut().zip(bytes.chunks_exact(std::mem::size_of::<T>())) {
                *v = T::from_bytes(b, false);
            }
            Ok::<_, VolumeError>(())
        })?;
        Ok(T::wrap(data))
    }
    let data = match header.scalar_type {
        ScalarType::U8 => assemble::<u8>(&series, plane)?,
        ScalarType::U16 => assemble::<u16>(&series, plane)?,
        ScalarType::I16 => assemble::<i16>(&series, plane)?,
        ScalarType::F32 => assemble::<f32>(&series, plane)?,
    };
    Volume::new(&header, data)
}

/// The RLE Lossless transfer syntax.
const RLE_LOSSLESS: &str = "1.2.840.10008.1.2.5";

/// One frame of RLE Lossless pixel data (PS3.5 Annex G) as little-endian samples of `width`
/// bytes each, `pixels` of them: the first fragment's 64-byte header (1 to 15 segments,
/// increasing offsets within the fragment), one PackBits segment per byte of a sample, most
/// significant first. Decoded here, every length checked, rather than by dicom-rs's adapter,
/// which reserves what the header says and indexes past a short segment.
fn decode_rle<I, P: AsRef<[u8]>>(value: &Value<I, P>, pixels: usize, width: usize) -> Result<Vec<u8>, String> {
    let Value::PixelSequence(seq) = value else { return Err("RLE pixel data that is not encapsulated".into()) };
    let fragment: &[u8] = seq.fragments().first().ok_or("RLE pixel data without a fragment")?.as_ref();
    let word = |i: usize| fragment.get(4 * i..4 * i + 4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
    let short = || format!("an RLE fragment of {} bytes, shorter than its 64-byte header", fragment.len());
    let segments = word(0).ok_or_else(short)? as usize;
    if segments != width {
        return Err(format!("the RLE header declares {segments} segments; {width}-byte samples need {width}"));
    }
    let mut offsets =
        (1..=segments).map(|i| word(i).map(|o| o as usize).ok_or_else(short)).collect::<Result<Vec<_>, _>>()?;
    offsets.push(fragment.len());
    let mut out = vec![0u8; pixels * width];
    for s in 0..segments {
        let (start, end) = (offsets[s], offsets[s + 1]);
        if start < 64 || start > end || end > fragment.len() {
            return Err(format!(
                "RLE segment {} spans bytes {start}..{end} of a {}-byte fragment",
                s + 1,
                fragment.len()
            ));
        }
        let plane = packbits(&fragment[start..end], pixels).map_err(|m| format!("RLE segment {}: {m}", s + 1))?;
        // Segment 0 holds the most significant byte; the output is little endian.
        let byte = width - 1 - s;
        for (i, v) in plane.into_iter().enumerate() {
            out[i * width + byte] = v;
        }
    }
    Ok(out)
}

/// PackBits-decodes `data` into exactly `n` bytes (what follows is padding).
fn packbits(data: &[u8], n: usize) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(n);
    let mut i = 0;
    while out.len() < n {
        let &h = data.get(i).ok_or_else(|| format!("ends after {} of {n} bytes", out.len()))?;
        i += 1;
        match h as i8 {
            0..=127 => {
                let count = h as usize + 1;
                let run = data.get(i..i + count).ok_or_else(|| format!("a literal run of {count} past its end"))?;
                out.extend_from_slice(run);
                i += count;
            }
            -127..=-1 => {
                let &v = data.get(i).ok_or("a repeat run past its end")?;
                out.extend(std::iter::repeat_n(v, (1 - isize::from(h as i8)) as usize));
                i += 1;
            }
            -128 => {}
        }
    }
    if out.len() > n {
        return Err(format!("decodes to more than the {n} bytes of the frame"));
    }
    Ok(out)
}

/// The samples of one slice file as little-endian bytes (`bytes` of them), sign-extended from
/// `BitsStored` for signed samples.
fn decode(slice: &Slice, bytes: usize) -> Result<Vec<u8>, VolumeError> {
    let path = &slice.path;
    let obj = open_object(path, false)?;
    let field = tag_name("PixelData", tags::PIXEL_DATA);
    let syntax = obj.meta().transfer_syntax().trim_end_matches(['\0', ' ']).to_string();
    let element = obj.get(tags::PIXEL_DATA).ok_or_else(|| VolumeError::field(path, &field, "missing"))?;
    let mut out = match (NATIVE_SYNTAXES.iter().find(|(uid, _)| *uid == syntax), element.value()) {
        (Some(&(_, big_endian)), Value::Primitive(p)) => match p {
            PrimitiveValue::U8(v) if big_endian && slice.scalar_type != ScalarType::U8 => {
                v.chunks(2).flat_map(|c| c.iter().rev().copied().collect::<Vec<u8>>()).collect()
            }
            PrimitiveValue::U8(v) => v.to_vec(),
            PrimitiveValue::U16(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            PrimitiveValue::I16(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            _ => {
                return Err(VolumeError::field(
                    path,
                    &field,
                    format!("has value representation {:?}; expected OB or OW", element.vr()),
                ))
            }
        },
        _ if syntax == RLE_LOSSLESS => {
            let width = slice.scalar_type.size_bytes();
            decode_rle(element.value(), bytes / width, width).map_err(|m| VolumeError::field(path, &field, m))?
        }
        _ => {
            let reader = TransferSyntaxRegistry.get(&syntax).and_then(|ts| match ts.codec() {
                Codec::EncapsulatedPixelData(Some(reader), _) => Some(reader),
                _ => None,
            });
            let reader = reader.ok_or_else(|| {
                VolumeError::field(
                    path,
                    &field,
                    format!("no decoder for transfer syntax {syntax}, or not encapsulated"),
                )
            })?;
            let mut out = Vec::with_capacity(bytes);
            reader
                .decode_frame(&obj, 0, &mut out)
                .map_err(|e| VolumeError::field(path, &field, format!("cannot decode ({syntax}): {e}")))?;
            out
        }
    };
    // Native pixel data is padded to an even length.
    if out.len() == bytes + 1 && bytes % 2 == 1 {
        out.pop();
    }
    if out.len() != bytes {
        return Err(VolumeError::SizeMismatch {
            path: path.clone(),
            field: format!("{field}, Rows × Columns × BitsAllocated"),
            expected: bytes as u64,
            found: out.len() as u64,
        });
    }
    if slice.scalar_type == ScalarType::I16 && slice.bits_stored < 16 {
        let shift = 16 - slice.bits_stored;
        for pair in out.chunks_exact_mut(2) {
            let v = (i16::from_le_bytes([pair[0], pair[1]]) << shift) >> shift;
            pair.copy_from_slice(&v.to_le_bytes());
        }
    }
    Ok(out)
}

#[cfg(test)]
mod rle_tests {
    use super::packbits;

    #[test]
    fn packbits_decodes_literal_and_repeat_runs_and_refuses_short_data() {
        // Apple's PackBits example (Technical Note TN1023).
        let packed = [0xFE, 0xAA, 0x02, 0x80, 0x00, 0x2A, 0xFD, 0xAA, 0x03, 0x80, 0x00, 0x2A, 0x22, 0xF7, 0xAA];
        let mut want = vec![0xAA; 3];
        want.extend_from_slice(&[0x80, 0x00, 0x2A]);
        want.extend_from_slice(&[0xAA; 4]);
        want.extend_from_slice(&[0x80, 0x00, 0x2A, 0x22]);
        want.extend_from_slice(&[0xAA; 10]);
        assert_eq!(packbits(&packed, want.len()).unwrap(), want);
        assert!(packbits(&packed, want.len() + 1).unwrap_err().contains("ends after"));
        assert!(packbits(&packed[..4], 6).is_err());
        // A repeat run that overshoots the frame is refused.
        assert!(packbits(&[0x81, 7], 10).unwrap_err().contains("more than"));
    }
}
