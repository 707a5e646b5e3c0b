//! File formats: volumes in and out of raw + JSON sidecar, NIfTI (read: NIfTI-1, NIfTI-2,
//! `.hdr`/`.img` pairs and Analyze 7.5; written: NIfTI-1), NRRD and MetaImage files, and DICOM
//! series read (a directory of slice files, a `DICOMDIR`, one file; the rules in [`dicom`]'s
//! module documentation).
//!
//! Every format is read and written for u8, u16, i16 and f32 samples, each kept in its own type
//! (a 16-bit CT stays 16-bit; nothing is converted to f32). The format is chosen from the file
//! name ([`Format::from_path`]) and, when reading a file whose name says nothing, from its first
//! bytes (a directory is a DICOM series; `DICM` at byte 128 a DICOM file).
//!
//! Reading follows the crate's invariant: a reader returns a valid [`Volume`] or a
//! [`VolumeError`] naming the file and the field at fault. The header is checked
//! ([`VolumeHeader::validate`], which includes the memory limit) before the sample buffer is
//! allocated, and voxel data is read with a size cap (the header's byte count), so a corrupt
//! header or a gzip bomb cannot make a reader allocate without bound. A data file longer or
//! shorter than its header says is an error, not silently cropped or padded.
//!
//! Every reader gives the grid it always gave (`origin + index * spacing`, the spacing and origin
//! of each format's rules below) and, beside it, the file's index-to-world affine in RAS
//! ([`crate::Affine`], [`VolumeHeader::affine`]): NIfTI's as nibabel's `img.affine` (sform, else
//! qform, else nibabel's fallback), NRRD's `space directions` and `space origin` in an
//! anatomical `space`, MetaImage's `TransformMatrix`, `ElementSpacing` and `Offset` (LPS, as
//! ITK), the raw sidecar's `affine`; `None` where the file says nothing about orientation. An
//! affine that cannot place a volume (singular, non-finite) is an error naming its fields. The
//! writers keep it (NIfTI sform and, when rigid, qform; NRRD `space: right-anterior-superior`;
//! MetaImage in LPS; the sidecar's `affine`), and write what they always wrote without one.
//!
//! DICOM does not fit a [`Layout`] (one file holding the samples): its branch of
//! [`read_volume_with`] reads the slice headers, checks and sorts them into a grid, and decodes
//! the slices itself, in parallel; the header-only path ([`read_header_with`]) reads no pixel
//! data. A DICOM series is one volume; [`ReadOptions::series`] picks one of several.

//!
//! Writing streams whole z-planes through a [`SlabWriter`] into a temporary file in the
//! destination's directory, renamed into place by [`SlabWriter::finish`]: a reader never sees a
//! half-written file under the final name (the rules of [`crate::output`]: a FIFO or device is
//! written in place). A file the name only implies (a detached header's data file, a sidecar)
//! is written only when it does not exist or belongs to the volume being replaced.

mod dicom;
mod dicom_lengths;
mod metaimage;
mod nifti;
mod nrrd;
mod output;
mod payload;
mod raw;
mod text;

use crate::affine::Affine;
use crate::error::VolumeError;
use crate::scalar::VoxelData;
use crate::volume::{Volume, VolumeHeader};
use std::io::Read;
use std::path::{Path, PathBuf};

pub use dicom::{is_dicom_dir, series as dicom_series, SeriesInfo};

/// Streams a volume to a file slab by slab (whole z-planes, `i` fastest), so a generator never
/// needs the whole volume in memory. Writes to a temporary name; `finish` renames it into place.
///
/// Dropping a writer without calling `finish` removes the temporary file, leaving nothing at the
/// final path.
pub trait SlabWriter {
    /// Appends the next whole z-planes, in the header's type.
    fn write_slab(&mut self, data: &VoxelData) -> Result<(), VolumeError>;
    /// Checks every sample was written, flushes and renames the temporary file into place.
    fn finish(self: Box<Self>) -> Result<(), VolumeError>;
}

/// The file formats the crate reads, and writes (all but DICOM, which is read only).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Format {
    /// Headerless samples `X.raw` described by a JSON sidecar `X.raw.json` (or `X.json`).
    Raw,
    /// NIfTI-1 or NIfTI-2 single file, `.nii` or gzip-compressed `.nii.gz` (written:
    /// NIfTI-1); read also as a `.hdr`/`.img` pair, and Analyze 7.5 pairs.
    Nifti,
    /// NRRD, attached header `.nrrd` or detached header `.nhdr` plus data file.
    Nrrd,
    /// MetaImage, detached header `.mhd` plus data file or attached `.mha`.
    MetaImage,
    /// DICOM (read only): a directory of slice files, a `DICOMDIR`, or one `.dcm` file.
    Dicom,
}

impl Format {
    pub const ALL: [Format; 5] = [Format::Raw, Format::Nifti, Format::Nrrd, Format::MetaImage, Format::Dicom];

    /// The format a file name stands for (case-insensitive): `.raw`/`.json` raw + sidecar,
    /// `.nii`/`.nii.gz` NIfTI, `.nrrd`/`.nhdr` NRRD, `.mhd`/`.mha` MetaImage, `.dcm` and
    /// `DICOMDIR` DICOM (slice files often have no extension: [`Format::detect`] looks inside).
    pub fn from_path(path: &Path) -> Option<Format> {
        let name = path.file_name()?.to_string_lossy().to_ascii_lowercase();
        let ends = |suffixes: &[&str]| suffixes.iter().any(|s| name.ends_with(s));
        if ends(&[".raw", ".json"]) {
            Some(Format::Raw)
        } else if ends(&[".nii", ".nii.gz", ".hdr", ".img"]) {
            Some(Format::Nifti)
        } else if ends(&[".nrrd", ".nhdr"]) {
            Some(Format::Nrrd)
        } else if ends(&[".mhd", ".mha"]) {
            Some(Format::MetaImage)
        } else if ends(&[".dcm"]) || name == "dicomdir" {
            Some(Format::Dicom)
        } else {
            None
        }
    }

    /// A short human name, for messages.
    pub fn name(self) -> &'static str {
        match self {
            Format::Raw => "raw + JSON sidecar",
            Format::Nifti => "NIfTI",
            Format::Nrrd => "NRRD",
            Format::MetaImage => "MetaImage",
            Format::Dicom => "DICOM",
        }
    }

    /// The format of an existing file: a directory is a DICOM series; else from its name, else
    /// from its first bytes.
    pub fn detect(path: &Path) -> Result<Format, VolumeError> {
        if path.is_dir() {
            return Ok(Format::Dicom);
        }
        if let Some(f) = Format::from_path(path) {
            return Ok(f);
        }
        let mut head = Vec::with_capacity(348);
        std::fs::File::open(path)
            .and_then(|f| f.take(348).read_to_end(&mut head))
            .map_err(|e| VolumeError::io(path, e))?;
        let text = String::from_utf8_lossy(&head);
        if head.starts_with(b"NRRD") {
            Ok(Format::Nrrd)
        } else if head.starts_with(&[0x1f, 0x8b])
            || head.get(344..348) == Some(b"n+1\0")
            || head.get(4..8) == Some(b"n+2\0")
        {
            Ok(Format::Nifti)
        } else if ["ObjectType", "NDims"].iter().any(|k| text.trim_start().starts_with(k)) {
            Ok(Format::MetaImage)
        } else if head.get(128..132) == Some(b"DICM") {
            Ok(Format::Dicom)
        } else {
            Err(unknown_format(path))
        }
    }
}

fn unknown_format(path: &Path) -> VolumeError {
    VolumeError::Unsupported {
        path: path.to_path_buf(),
        message: "unknown file format; use .raw (+ .raw.json sidecar), .nii, .nii.gz, .hdr/.img, .nrrd, \
                  .nhdr, .mhd, .mha, or DICOM (a directory of slices, DICOMDIR, .dcm)"
            .into(),
    }
}

/// Choices a writer makes beyond what the file name says.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WriteOptions {
    /// Write multi-byte samples most significant byte first (default: little endian).
    pub big_endian: bool,
    /// Compress the samples: NRRD `encoding: gzip`, MetaImage `CompressedData = True` (zlib).
    /// NIfTI compresses exactly when the name ends `.nii.gz`; asking to compress a `.nii` or a
    /// raw file is an error, so the name never lies about the content.
    pub compress: bool,
}

/// The compression of stored voxel data.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Compression {
    None,
    /// gzip members (NIfTI `.nii.gz`, NRRD `encoding: gzip`).
    Gzip,
    /// A zlib stream (MetaImage `CompressedData = True`).
    Zlib,
}

/// What a format's header parser found: the header, the header fields to name in errors, and
/// where the samples lie.
pub(crate) struct Layout {
    /// The file holding the header (the sidecar for raw files), named in header errors.
    pub header_path: PathBuf,
    pub header: VolumeHeader,
    /// The header field that sets the dimensions (`dims`, `dim`, `sizes`, `DimSize`).
    pub dims_field: &'static str,
    /// The header field that set the spacing.
    pub spacing_field: &'static str,
    /// Where the samples of volume 0 are (and how many bytes of later volumes follow).
    pub payload: payload::Payload,
    /// Volumes in the file: 1, or a 4-D series' length (NIfTI `dim[4]`, NRRD's and MetaImage's
    /// fourth size), one after another.
    pub time_points: usize,
}

impl Layout {
    /// The layout of volume `t` of the series.
    fn at(mut self, t: usize) -> Result<Self, VolumeError> {
        if t >= self.time_points {
            return Err(VolumeError::field(
                &self.header_path,
                self.dims_field,
                format!("volume {t} asked for; the file holds {} (0 to {})", self.time_points, self.time_points - 1),
            ));
        }
        let bytes = self.header.data_bytes();
        let before = bytes.saturating_mul(t as u64);
        let p = &mut self.payload;
        match (p.compression, p.start) {
            (Compression::None, payload::Start::At(offset)) => {
                p.start = payload::Start::At(offset.saturating_add(before))
            }
            _ => p.skip_decoded = p.skip_decoded.saturating_add(before),
        }
        p.after = bytes.saturating_mul((self.time_points - 1 - t) as u64);
        Ok(self)
    }
}

/// Checks a header's shape, spacing, origin and value scale ([`VolumeHeader::validate_shape`]),
/// but not the memory limit: a header may describe a volume larger than memory (to be bricked
/// or streamed); only allocating it in memory must fit.
pub(crate) fn check_shape(
    header: &VolumeHeader,
    path: &Path,
    dims_field: &str,
    spacing_field: &str,
) -> Result<(), VolumeError> {
    header.validate_shape(path, dims_field, spacing_field)
}

/// `header` placed in the world by `affine`, the affine taken from the header field(s) named
/// `affine_field`, checked in this order so each error names the field at fault: the grid
/// ([`check_shape`]: a bad spacing is named as the spacing, not as a singular affine), the
/// affine ([`Affine::check`]: finite, not singular), then the whole (the world box in reach).
pub(crate) fn placed(
    header: VolumeHeader,
    affine: Option<(Affine, &str)>,
    path: &Path,
    dims_field: &str,
    spacing_field: &str,
) -> Result<VolumeHeader, VolumeError> {
    check_shape(&header, path, dims_field, spacing_field)?;
    let Some((affine, affine_field)) = affine else { return Ok(header) };
    affine.check().map_err(|m| VolumeError::field(path, affine_field, m))?;
    let header = VolumeHeader { affine: Some(affine), ..header };
    check_shape(&header, path, dims_field, spacing_field)?;
    Ok(header)
}

/// Dimensions from signed header values: a negative extent is reported as such (and zero or
/// huge extents are left to [`VolumeHeader::validate`]), so no reader casts a negative number
/// into a huge unsigned one.
pub(crate) fn signed_dims(path: &Path, field: &str, values: &[i64]) -> Result<[usize; 3], VolumeError> {
    if values.len() != 3 {
        return Err(VolumeError::field(path, field, format!("expected 3 dimensions, found {}", values.len())));
    }
    let mut dims = [0usize; 3];
    for (axis, &v) in values.iter().enumerate() {
        if v < 0 {
            return Err(VolumeError::field(
                path,
                field,
                format!("dimension {axis} is {v}; dimensions must be positive"),
            ));
        }
        dims[axis] = usize::try_from(v).unwrap_or(usize::MAX);
    }
    Ok(dims)
}

fn layout(path: &Path) -> Result<Layout, VolumeError> {
    match Format::detect(path)? {
        Format::Raw => raw::layout(path),
        Format::Nifti => nifti::layout(path),
        Format::Nrrd => nrrd::layout(path),
        Format::MetaImage => metaimage::layout(path),
        Format::Dicom => Err(VolumeError::Unsupported {
            path: path.to_path_buf(),
            message: "a DICOM series is read slice by slice, not as one file of samples".into(),
        }),
    }
}

/// Which volume of an input to read, where it holds several.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// Volume `t` (from 0) of a 4-D file; a 3-D file, or a DICOM series, holds volume 0.
    pub time: Option<usize>,
    /// The DICOM series to read, by `SeriesInstanceUID` or `SeriesNumber`; needed where a path
    /// holds several ([`dicom_series`] lists them). Other formats refuse it.
    pub series: Option<String>,
}

/// Refuses a series choice for a format other than DICOM.
fn refuse_series(path: &Path, options: &ReadOptions) -> Result<(), VolumeError> {
    match &options.series {
        Some(s) => Err(VolumeError::Unsupported {
            path: path.to_path_buf(),
            message: format!("series {s:?} asked for, but only a DICOM input holds series"),
        }),
        None => Ok(()),
    }
}

/// Reads the header of a volume file without reading any sample. The header is checked
/// (dimensions, spacing, origin, value scale) but not against the memory limit, so this works
/// for volumes larger than memory.
pub fn read_header(path: &Path) -> Result<VolumeHeader, VolumeError> {
    read_header_with(path, &ReadOptions::default())
}

/// [`read_header`] of the DICOM series `options.series` picks (DICOM: the slice headers only).
pub fn read_header_with(path: &Path, options: &ReadOptions) -> Result<VolumeHeader, VolumeError> {
    if Format::detect(path)? == Format::Dicom {
        return dicom::read_header(path, options.series.as_deref());
    }
    refuse_series(path, options)?;
    Ok(layout(path)?.header)
}

/// How many volumes a file holds: 1, or the length of a 4-D series (NIfTI `dim[4]`, NRRD
/// `sizes`, MetaImage `DimSize`); a DICOM series is one volume.
pub fn time_points(path: &Path) -> Result<usize, VolumeError> {
    if Format::detect(path)? == Format::Dicom {
        return Ok(1);
    }
    Ok(layout(path)?.time_points)
}

/// Reads a whole volume into memory, in its stored type. The format comes from the name (and
/// the first bytes when the name has no known extension). A file holding a series of volumes
/// is refused with their count: pick one with [`read_volume_at`].
pub fn read_volume(path: &Path) -> Result<Volume, VolumeError> {
    read_volume_at(path, None)
}

/// [`read_volume`], or with `Some(t)` volume `t` (from 0) of a file holding a series of
/// volumes (a 4-D NIfTI, NRRD or MetaImage; a 3-D file holds volume 0).
pub fn read_volume_at(path: &Path, time: Option<usize>) -> Result<Volume, VolumeError> {
    read_volume_with(path, &ReadOptions { time, series: None })
}

/// Reads the volume `options` picks: a time point of a 4-D file, a series of a DICOM input.
pub fn read_volume_with(path: &Path, options: &ReadOptions) -> Result<Volume, VolumeError> {
    if Format::detect(path)? == Format::Dicom {
        return match options.time {
            None | Some(0) => dicom::read_volume(path, options.series.as_deref()),
            Some(t) => Err(VolumeError::Unsupported {
                path: path.to_path_buf(),
                message: format!("volume {t} asked for; a DICOM series is one volume (0)"),
            }),
        };
    }
    refuse_series(path, options)?;
    let l = layout(path)?;
    match options.time {
        Some(t) => read_layout(l.at(t)?),
        None if l.time_points > 1 => Err(VolumeError::field(
            &l.header_path,
            l.dims_field,
            format!(
                "a 4-D series of {} volumes; pick one (--time T, T from 0 to {})",
                l.time_points,
                l.time_points - 1
            ),
        )),
        None => read_layout(l),
    }
}

fn read_layout(l: Layout) -> Result<Volume, VolumeError> {
    l.header.validate(&l.header_path, l.dims_field, l.spacing_field)?;
    let data = payload::read_samples(&l.payload, &l.header)?;
    Volume::new(&l.header, data)
}

/// A writer for a volume described by `header`, in the format the name of `path` says, with
/// default [`WriteOptions`] (little endian, compressed only for `.nii.gz`).
pub fn create_writer(path: &Path, header: &VolumeHeader) -> Result<Box<dyn SlabWriter>, VolumeError> {
    create_writer_with(path, header, WriteOptions::default())
}

/// A writer for a volume described by `header`, in the format the name of `path` says.
///
/// What each name writes: `X.raw` (or `X.json`) the samples in `X.raw` plus the sidecar
/// `X.raw.json` (or `X.json`); `.nii`/`.nii.gz` a NIfTI-1 single file; `.nrrd` an attached NRRD;
/// `.nhdr` a detached NRRD header plus `X.raw` (`X.raw.gz` when compressed); `.mha` an attached
/// MetaImage; `.mhd` a detached MetaImage header plus `X.raw` (`X.zraw` when compressed).
/// NRRD and MetaImage have no field for a [`crate::ValueScale`]: writing a scaled volume to
/// them is an error rather than a silent change of its data units.
pub fn create_writer_with(
    path: &Path,
    header: &VolumeHeader,
    options: WriteOptions,
) -> Result<Box<dyn SlabWriter>, VolumeError> {
    check_shape(header, path, "dims", "spacing")?;
    let format = Format::from_path(path).ok_or_else(|| unknown_format(path))?;
    let spec = match format {
        Format::Raw => raw::writer(path, header, options)?,
        Format::Nifti => nifti::writer(path, header, options)?,
        Format::Nrrd => nrrd::writer(path, header, options)?,
        Format::MetaImage => metaimage::writer(path, header, options)?,
        Format::Dicom => {
            return Err(VolumeError::Output {
                path: path.to_path_buf(),
                message: "DICOM is read, not written; write .nii, .nrrd, .mha or .raw".into(),
            })
        }
    };
    check_implied_files(path, &spec)?;
    Ok(Box::new(output::StreamWriter::create(spec, header)?))
}

/// Refuses to write a file that the output name only implies (the data file of a detached
/// header, a sidecar) when a file of that name exists and is not part of the volume being
/// replaced at `path`: writing `vict.nhdr` must not overwrite a `vict.raw` of another volume.
fn check_implied_files(path: &Path, spec: &output::StreamSpec) -> Result<(), VolumeError> {
    let implied = [Some(&spec.data_path), spec.companion.as_ref()].into_iter().flatten().filter(|p| *p != path);
    for file in implied {
        if file.symlink_metadata().is_err() {
            continue;
        }
        let same =
            |a: &Path| std::fs::canonicalize(a).ok().zip(std::fs::canonicalize(file).ok()).is_some_and(|(a, b)| a == b);
        let belongs = layout(path).is_ok_and(|l| same(&l.payload.file) || same(&l.header_path));
        if !belongs {
            return Err(VolumeError::Output {
                path: file.clone(),
                message: format!(
                    "writing {} also writes this file, which exists and is not part of a volume at {}; \
                     remove or rename it, or choose another output name",
                    path.display(),
                    path.display()
                ),
            });
        }
    }
    Ok(())
}

/// Writes a whole volume, in the format the name of `path` says (see [`create_writer`]).
pub fn write_volume(path: &Path, volume: &Volume) -> Result<(), VolumeError> {
    write_volume_with(path, volume, WriteOptions::default())
}

/// Writes a whole volume with the given [`WriteOptions`].
pub fn write_volume_with(path: &Path, volume: &Volume, options: WriteOptions) -> Result<(), VolumeError> {
    let mut w = create_writer_with(path, &volume.header(), options)?;
    w.write_slab(volume.data())?;
    w.finish()
}

/// An error for a format that cannot hold a non-default value scale (NRRD, MetaImage).
pub(crate) fn refuse_value_scale(path: &Path, header: &VolumeHeader, format: Format) -> Result<(), VolumeError> {
    if header.value_scale != crate::ValueScale::default() {
        return Err(VolumeError::Unsupported {
            path: path.to_path_buf(),
            message: format!(
                "field `value scale`: {} has no field for a value scale (slope {}, intercept {}); \
                 write NIfTI or raw + sidecar to keep the data units",
                format.name(),
                header.value_scale.slope,
                header.value_scale.inter
            ),
        });
    }
    Ok(())
}

/// An error for a compression request a format or file name cannot honour.
pub(crate) fn refuse_compression(path: &Path, why: &str) -> VolumeError {
    VolumeError::Unsupported { path: path.to_path_buf(), message: format!("compression: {why}") }
}

/// `dir/name` for a data file named in a header, relative to the header's directory unless
/// absolute.
pub(crate) fn beside(header_path: &Path, name: &str) -> PathBuf {
    let p = Path::new(name);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        header_path.parent().unwrap_or(Path::new("")).join(p)
    }
}
