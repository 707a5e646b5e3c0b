//! MetaImage (ITK), with a detached header (`.mhd` naming its `ElementDataFile`, relative to the
//! header's directory) or attached (`.mha`, `ElementDataFile = LOCAL`, data right after that
//! line).
//!
//! Read fields (names case-insensitive): `ObjectType` (Image), `NDims` (3, or 4 for a series of
//! volumes along the last axis), `DimSize`,
//! `ElementSpacing` (or `ElementSize`), `Offset` (or `Origin`, `Position`), `ElementType`
//! (`MET_UCHAR`, `MET_USHORT`, `MET_SHORT`, `MET_FLOAT`), `BinaryDataByteOrderMSB` (or
//! `ElementByteOrderMSB`), `CompressedData` (zlib) with optional `CompressedDataSize`,
//! `HeaderSize` (bytes to skip before the data; `-1`: data at the end of an uncompressed
//! file), `ElementNumberOfChannels` (1), and `ElementDataFile`, which ends the header.
//! `TransformMatrix` (or `Rotation`, `Orientation`) gives the affine with `ElementSpacing` and
//! `Offset`, in ITK's LPS world, its values a column (an index axis' direction) at a time as
//! ITK's MetaImageIO reads them; `CenterOfRotation` and `AnatomicalOrientation` are ignored, as
//! ITK ignores them on reading. Spacing and origin stay `ElementSpacing` and `Offset`.
//!
//! Written: the same fields (with an affine, its unit directions, lengths as `ElementSpacing`
//! and translation, in LPS), `.mha` attached or `.mhd` with the data in `X.raw` (`X.zraw` when
//! compressed), always with `CompressedDataSize` when compressed (patched into an attached
//! header once the size is known).

use super::output::{Epilogue, Extra, StreamSpec};
use super::payload::{Payload, Start};
use super::{beside, placed, refuse_value_scale, signed_dims, text, Compression, Format, Layout, WriteOptions};
use crate::affine::Affine;
use crate::error::VolumeError;
use crate::scalar::ScalarType;
use crate::volume::VolumeHeader;
use std::collections::HashMap;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

/// The `ElementType` of each sample type.
fn element_type(t: ScalarType) -> &'static str {
    match t {
        ScalarType::U8 => "MET_UCHAR",
        ScalarType::U16 => "MET_USHORT",
        ScalarType::I16 => "MET_SHORT",
        ScalarType::F32 => "MET_FLOAT",
    }
}

/// The `key = value` of a header line, the key lower-cased.
fn key_value(line: &str) -> Option<(String, &str)> {
    let (k, v) = line.split_once('=')?;
    Some((k.trim().to_ascii_lowercase(), v.trim()))
}

pub(super) fn layout(path: &Path) -> Result<Layout, VolumeError> {
    let file = File::open(path).map_err(|e| VolumeError::io(path, e))?;
    let is_last = |l: &str| key_value(l).is_some_and(|(k, _)| k == "elementdatafile");
    let header_text = text::read_lines(path, &mut BufReader::new(file), is_last)?;
    let mut fields = HashMap::new();
    for (number, line) in header_text.lines.iter().enumerate() {
        if line.trim().is_empty() || line.starts_with('#') {
            continue;
        }
        let (key, value) = key_value(line).ok_or_else(|| {
            VolumeError::field(
                path,
                "header",
                format!("line {} is not a `Key = Value` line: {}", number + 1, text::quote(line)),
            )
        })?;
        fields.insert(key, value.to_string());
    }
    let get = |f: &str| fields.get(&f.to_ascii_lowercase()).map(String::as_str);
    let require = |f: &str| get(f).ok_or_else(|| text::missing(path, f));
    let flag = |f: &str| get(f).map_or(Ok(false), |v| text::boolean(path, f, v));
    let unsupported = |field: &str, what: String| VolumeError::Unsupported {
        path: path.to_path_buf(),
        message: format!("field `{field}`: {what}"),
    };

    if let Some(t) = get("ObjectType") {
        if !t.eq_ignore_ascii_case("image") {
            return Err(unsupported("ObjectType", format!("{} is not an Image", text::quote(t))));
        }
    }
    let ndims: i64 = text::number(path, "NDims", require("NDims")?)?;
    if !(3..=4).contains(&ndims) {
        return Err(VolumeError::field(
            path,
            "NDims",
            format!("is {ndims}; 3-D volumes and 4-D series of them (the series along the last axis) are supported"),
        ));
    }
    let n = ndims as usize;
    let sizes: Vec<i64> = text::numbers(path, "DimSize", require("DimSize")?, n)?;
    let dims = signed_dims(path, "DimSize", &sizes[..3])?;
    let time_points = match sizes.get(3) {
        Some(&t) if t < 1 => {
            return Err(VolumeError::field(path, "DimSize", format!("the series holds {t} volumes; at least 1")))
        }
        Some(&t) => usize::try_from(t).unwrap_or(usize::MAX),
        None => 1,
    };
    if let Some(c) = get("ElementNumberOfChannels") {
        if text::number::<i64>(path, "ElementNumberOfChannels", c)? != 1 {
            return Err(unsupported("ElementNumberOfChannels", format!("{} channels; only 1 is supported", c)));
        }
    }
    let type_value = require("ElementType")?;
    let scalar_type = ScalarType::ALL
        .into_iter()
        .find(|&t| element_type(t).eq_ignore_ascii_case(type_value))
        .ok_or_else(|| VolumeError::UnknownType {
            path: path.to_path_buf(),
            field: "ElementType".into(),
            value: type_value.to_string(),
        })?;
    let spacing_field =
        ["ElementSpacing", "ElementSize"].into_iter().find(|f| get(f).is_some()).unwrap_or("ElementSpacing");
    let spacing_value = get(spacing_field).map(|v| (spacing_field, v));
    let spacing = match spacing_value {
        Some((f, v)) => first_three(path, f, v, n)?,
        None => [1.0; 3],
    };
    let offset = ["Offset", "Origin", "Position"].into_iter().find_map(|f| Some((f, get(f)?)));
    let origin = match offset {
        Some((f, v)) => first_three(path, f, v, n)?,
        None => [0.0; 3],
    };
    let affine = affine(path, get, n, spacing_value, offset)?;
    if get("BinaryData").is_some() && !flag("BinaryData")? {
        return Err(unsupported("BinaryData", "ASCII data (BinaryData = False) is not supported".into()));
    }
    let big_endian = match get("BinaryDataByteOrderMSB") {
        Some(_) => flag("BinaryDataByteOrderMSB")?,
        None => flag("ElementByteOrderMSB")?,
    };
    let compression = if flag("CompressedData")? { Compression::Zlib } else { Compression::None };
    let stored_len = match get("CompressedDataSize") {
        Some(v) if compression == Compression::Zlib => {
            Some((text::number(path, "CompressedDataSize", v)?, "CompressedDataSize"))
        }
        _ => None,
    };
    let header_size: i64 = match get("HeaderSize") {
        Some(v) => text::number(path, "HeaderSize", v)?,
        None => 0,
    };
    if header_size < -1 || (header_size == -1 && compression != Compression::None) {
        return Err(VolumeError::field(
            path,
            "HeaderSize",
            format!("is {header_size}; it must be at least 0, or -1 for uncompressed data"),
        ));
    }
    let data_file = require("ElementDataFile")?;
    let (data_path, base) = if data_file.eq_ignore_ascii_case("LOCAL") {
        (path.to_path_buf(), header_text.end)
    } else if data_file.to_ascii_uppercase().starts_with("LIST") || data_file.contains('%') {
        return Err(unsupported(
            "ElementDataFile",
            format!("{} names several files; only one data file is supported", text::quote(data_file)),
        ));
    } else {
        (beside(path, data_file), 0)
    };
    let header = VolumeHeader { dims, spacing, origin, scalar_type, value_scale: Default::default(), affine: None };
    let header = placed(header, affine, path, "DimSize", spacing_field)?;
    let start = if header_size == -1 { Start::FromEnd } else { Start::At(base + header_size as u64) };
    let mut payload = Payload { compression, stored_len, big_endian, ..Payload::raw(data_path, start, "DimSize") };
    payload.after = (time_points as u64 - 1).saturating_mul(header.data_bytes());
    Ok(Layout { header_path: path.to_path_buf(), header, dims_field: "DimSize", spacing_field, payload, time_points })
}

/// The spatial three of a field with one number per axis (`NDims` of them).
fn first_three(path: &Path, field: &str, value: &str, n: usize) -> Result<[f32; 3], VolumeError> {
    let v: Vec<f32> = text::numbers(path, field, value, n)?;
    Ok([v[0], v[1], v[2]])
}

/// The affine of `TransformMatrix` (or `Rotation`, `Orientation`), `ElementSpacing` and
/// `Offset` (the `(field, value)` of each found), converted from ITK's LPS to RAS, with the
/// field it came from; `None` when the header has no `TransformMatrix`.
/// As ITK's MetaImageIO reads it, the matrix's values come a column at a time: value
/// `c * NDims + r` is row `r` of index axis `c`'s direction (the transpose of the row-major
/// direction matrix), and `world = Offset + Direction · diag(ElementSpacing) · index`. Of a
/// 4-D header the spatial 3×3 block is taken. `AnatomicalOrientation` is ignored, as ITK does.
fn affine<'a>(
    path: &Path,
    get: impl Fn(&'static str) -> Option<&'a str>,
    n: usize,
    spacing: Option<(&str, &str)>,
    offset: Option<(&str, &str)>,
) -> Result<Option<(Affine, &'static str)>, VolumeError> {
    let Some((field, matrix)) =
        ["TransformMatrix", "Rotation", "Orientation"].into_iter().find_map(|f| Some((f, get(f)?)))
    else {
        return Ok(None);
    };
    let m: Vec<f64> = text::numbers(path, field, matrix, n * n)?;
    let spacing: Vec<f64> = match spacing {
        Some((f, v)) => text::numbers(path, f, v, n)?,
        None => vec![1.0; n],
    };
    let origin: Vec<f64> = match offset {
        Some((f, v)) => text::numbers(path, f, v, n)?,
        None => vec![0.0; n],
    };
    let linear = std::array::from_fn(|r| std::array::from_fn(|c| m[c * n + r] * spacing[c]));
    Ok(Some((Affine::from_lps(linear, [origin[0], origin[1], origin[2]]), field)))
}

/// Width of the zero-padded `CompressedDataSize` placeholder of an attached header.
const SIZE_DIGITS: usize = 20;

/// The header text; `compressed_size` is the `CompressedDataSize` value when compressing.
fn header_text(h: &VolumeHeader, options: WriteOptions, compressed_size: Option<String>, data_file: &str) -> String {
    let [nx, ny, nz] = h.dims;
    let (matrix, offset, spacing) = placement(h);
    let yes_no = |b: bool| if b { "True" } else { "False" };
    let mut t = format!(
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = {}\nCompressedData = {}\n",
        yes_no(options.big_endian),
        yes_no(options.compress),
    );
    if let Some(size) = compressed_size {
        t.push_str(&format!("CompressedDataSize = {size}\n"));
    }
    t.push_str(&format!(
        "TransformMatrix = {matrix}\nOffset = {offset}\nCenterOfRotation = 0 0 0\n\
         ElementSpacing = {spacing}\nDimSize = {nx} {ny} {nz}\nElementType = {}\nElementDataFile = {data_file}\n",
        element_type(h.scalar_type)
    ));
    t
}

/// `TransformMatrix`, `Offset` and `ElementSpacing` as written. Without an affine: the
/// identity, the origin and the spacing (as before orientations were kept). With one: its
/// directions (the columns divided by their lengths, a column at a time as ITK writes them),
/// its translation, in LPS, and the column lengths as the spacing, so that ITK places every
/// sample where the affine does; each number in the fewest digits that read back as the same
/// f64.
fn placement(h: &VolumeHeader) -> (String, String, String) {
    let join = |v: &[f64]| v.iter().map(f64::to_string).collect::<Vec<_>>().join(" ");
    match &h.affine {
        None => {
            let [sx, sy, sz] = h.spacing;
            let [ox, oy, oz] = h.origin;
            ("1 0 0 0 1 0 0 0 1".into(), format!("{ox} {oy} {oz}"), format!("{sx} {sy} {sz}"))
        }
        Some(a) => {
            let (linear, translation) = a.to_lps();
            let lengths = a.column_lengths();
            let directions: Vec<f64> = (0..9).map(|i| linear[i % 3][i / 3] / lengths[i / 3]).collect();
            (join(&directions), join(&translation), join(&lengths))
        }
    }
}

pub(super) fn writer(path: &Path, header: &VolumeHeader, options: WriteOptions) -> Result<StreamSpec, VolumeError> {
    refuse_value_scale(path, header, Format::MetaImage)?;
    let attached = path.to_string_lossy().to_ascii_lowercase().ends_with(".mha");
    let compression = if options.compress { Compression::Zlib } else { Compression::None };
    let h = header.clone();
    let (data_path, companion, plain_prefix, epilogue): (PathBuf, Option<PathBuf>, Vec<u8>, Epilogue) = if attached {
        let placeholder = options.compress.then(|| "0".repeat(SIZE_DIGITS));
        let text = header_text(&h, options, placeholder, "LOCAL");
        let epilogue: Epilogue = match text.find("CompressedDataSize = ") {
            Some(at) => {
                let offset = (at + "CompressedDataSize = ".len()) as u64;
                Box::new(move |stored| {
                    let bytes = format!("{stored:0SIZE_DIGITS$}").into_bytes();
                    vec![Extra::Patch { offset, bytes }]
                })
            }
            None => Box::new(|_| Vec::new()),
        };
        (path.to_path_buf(), None, text.into_bytes(), epilogue)
    } else {
        let data = path.with_extension(if options.compress { "zraw" } else { "raw" });
        let name = data.file_name().unwrap_or_default().to_string_lossy().into_owned();
        let epilogue: Epilogue = Box::new(move |stored| {
            let text = header_text(&h, options, options.compress.then(|| stored.to_string()), &name);
            vec![Extra::Companion(text.into_bytes())]
        });
        (data, Some(path.to_path_buf()), Vec::new(), epilogue)
    };
    Ok(StreamSpec {
        data_path,
        companion,
        patches: attached && options.compress,
        plain_prefix,
        encoded_prefix: Vec::new(),
        compression,
        big_endian: options.big_endian,
        epilogue,
    })
}
