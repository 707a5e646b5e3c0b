//! NRRD, with an attached header (`.nrrd`: header, blank line, data) or a detached one
//! (`.nhdr` naming a `data file`, relative to the header's directory).
//!
//! Read fields: `type` (the uchar, ushort, short and float spellings of the NRRD spec),
//! `dimension` (must be 3), `sizes`, `spacings` or `space directions` (the vector lengths give
//! the spacing; the directions themselves are not applied: axis-aligned), `space origin`,
//! `encoding` (`raw`, `gzip`/`gz`), `endian` (default little), `byte skip` (`-1`: data at the end
//! of a raw file; with gzip the skip applies to the decompressed data), `data file`/`datafile`
//! (one file). Comments (`#`) and `key:=value` pairs are ignored, as are the fields this crate
//! has no use for (`kinds`, `space`, `units`, ...). Missing required fields (`type`,
//! `dimension`, `sizes`, `encoding`) are errors.
//!
//! Written: `NRRD0004` with `space directions` and `space origin`, raw or gzip encoding,
//! attached for `.nrrd`, detached for `.nhdr` (data in `X.raw`, or `X.raw.gz` when compressed).

use super::output::{Epilogue, Extra, StreamSpec};
use super::payload::{Payload, Start};
use super::{beside, check_shape, refuse_value_scale, signed_dims, text, Compression, Format, Layout, WriteOptions};
use crate::error::VolumeError;
use crate::scalar::ScalarType;
use crate::volume::VolumeHeader;
use std::collections::HashMap;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

/// The sample type of an NRRD `type` value; `None` for the types this crate does not hold.
fn parse_type(value: &str) -> Option<ScalarType> {
    match value.trim().to_ascii_lowercase().as_str() {
        "uchar" | "unsigned char" | "uint8" | "uint8_t" => Some(ScalarType::U8),
        "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => Some(ScalarType::U16),
        "short" | "short int" | "signed short" | "signed short int" | "int16" | "int16_t" => Some(ScalarType::I16),
        "float" => Some(ScalarType::F32),
        _ => None,
    }
}

fn type_name(t: ScalarType) -> &'static str {
    match t {
        ScalarType::U8 => "uchar",
        ScalarType::U16 => "ushort",
        ScalarType::I16 => "short",
        ScalarType::F32 => "float",
    }
}

/// Parses `(x,y,z)` vectors separated by white space; `none` stands for a non-spatial axis.
/// Components are parsed as f32, so that values this crate wrote come back bit for bit.
fn vectors(path: &Path, field: &str, value: &str) -> Result<Vec<Option<[f32; 3]>>, VolumeError> {
    let bad = || VolumeError::field(path, field, format!("expected (x,y,z) vectors, found {}", text::quote(value)));
    let mut out = Vec::new();
    let mut rest = value.trim();
    while !rest.is_empty() {
        if let Some(inner) = rest.strip_prefix('(') {
            let close = inner.find(')').ok_or_else(bad)?;
            let v: Vec<f32> = text::numbers(path, field, &inner[..close], 3)?;
            out.push(Some([v[0], v[1], v[2]]));
            rest = inner[close + 1..].trim_start();
        } else if rest.get(..4).is_some_and(|w| w.eq_ignore_ascii_case("none")) {
            out.push(None);
            rest = rest[4..].trim_start();
        } else {
            return Err(bad());
        }
    }
    Ok(out)
}

/// Spacing from `space directions` (vector lengths) or `spacings`, with the field it came from.
fn spacing(path: &Path, fields: &HashMap<String, String>) -> Result<([f32; 3], &'static str), VolumeError> {
    if let Some(v) = fields.get("space directions") {
        let field = "space directions";
        let dirs = vectors(path, field, v)?;
        if dirs.len() != 3 || dirs.iter().any(Option::is_none) {
            return Err(VolumeError::field(
                path,
                field,
                format!("expected 3 spatial (x,y,z) vectors, found {}", text::quote(v)),
            ));
        }
        // The length in f64: exact for an axis-aligned f32 vector.
        let len = |d: &Option<[f32; 3]>| {
            let squares = d.map_or(0.0, |d| d.iter().map(|&c| f64::from(c).powi(2)).sum::<f64>());
            squares.sqrt() as f32
        };
        Ok(([len(&dirs[0]), len(&dirs[1]), len(&dirs[2])], field))
    } else if let Some(v) = fields.get("spacings") {
        Ok((text::triple(path, "spacings", v)?, "spacings"))
    } else {
        Ok(([1.0; 3], "spacings"))
    }
}

pub(super) fn layout(path: &Path) -> Result<Layout, VolumeError> {
    let file = File::open(path).map_err(|e| VolumeError::io(path, e))?;
    let header_text = text::read_lines(path, &mut BufReader::new(file), str::is_empty)?;
    let magic = header_text.lines.first().map(String::as_str).unwrap_or("");
    if !magic.starts_with("NRRD000") {
        return Err(VolumeError::field(
            path,
            "magic",
            format!("expected NRRD000X on the first line, found {}", text::quote(magic)),
        ));
    }
    let mut fields = HashMap::new();
    for (number, line) in header_text.lines.iter().enumerate().skip(1) {
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let Some(colon) = line.find(':') else {
            return Err(VolumeError::field(
                path,
                "header",
                format!(
                    "line {} is neither a field, a key:=value pair nor a comment: {}",
                    number + 1,
                    text::quote(line)
                ),
            ));
        };
        if line[colon + 1..].starts_with('=') {
            continue; // key:=value
        }
        fields.insert(line[..colon].trim().to_ascii_lowercase(), line[colon + 1..].trim().to_string());
    }
    let get = |f: &str| fields.get(f).map(String::as_str);
    let require = |f: &str| get(f).ok_or_else(|| text::missing(path, f));

    let dimension: i64 = text::number(path, "dimension", require("dimension")?)?;
    if dimension != 3 {
        return Err(VolumeError::field(path, "dimension", format!("is {dimension}; only 3-D volumes are supported")));
    }
    let type_value = require("type")?;
    let scalar_type = parse_type(type_value).ok_or_else(|| VolumeError::UnknownType {
        path: path.to_path_buf(),
        field: "type".into(),
        value: type_value.to_string(),
    })?;
    let sizes: Vec<i64> = text::numbers(path, "sizes", require("sizes")?, 3)?;
    let dims = signed_dims(path, "sizes", &sizes)?;
    let encoding = require("encoding")?;
    let compression = match encoding.to_ascii_lowercase().as_str() {
        "raw" => Compression::None,
        "gzip" | "gz" => Compression::Gzip,
        _ => {
            return Err(VolumeError::Unsupported {
                path: path.to_path_buf(),
                message: format!("field `encoding`: {} is not supported (raw and gzip are)", text::quote(encoding)),
            })
        }
    };
    let big_endian = match get("endian").map(str::to_ascii_lowercase).as_deref() {
        None | Some("little") => false,
        Some("big") => true,
        Some(other) => {
            return Err(VolumeError::field(
                path,
                "endian",
                format!("expected little or big, found {}", text::quote(other)),
            ))
        }
    };
    let (spacing, spacing_field) = spacing(path, &fields)?;
    let origin = match get("space origin") {
        Some(v) => match vectors(path, "space origin", v)?.as_slice() {
            [Some(o)] => *o,
            _ => {
                return Err(VolumeError::field(
                    path,
                    "space origin",
                    format!("expected one (x,y,z) vector, found {}", text::quote(v)),
                ))
            }
        },
        None => [0.0; 3],
    };
    if let Some(v) = get("line skip").or(get("lineskip")) {
        if text::number::<i64>(path, "line skip", v)? != 0 {
            return Err(VolumeError::Unsupported {
                path: path.to_path_buf(),
                message: "field `line skip`: skipping lines of the data file is not supported; use byte skip".into(),
            });
        }
    }
    let byte_skip: i64 = match get("byte skip").or(get("byteskip")) {
        Some(v) => text::number(path, "byte skip", v)?,
        None => 0,
    };
    if byte_skip < -1 || (byte_skip == -1 && compression != Compression::None) {
        return Err(VolumeError::field(
            path,
            "byte skip",
            format!("is {byte_skip}; it must be at least 0, or -1 with raw encoding"),
        ));
    }
    let (data_path, base) = match get("data file").or(get("datafile")) {
        Some(name) => {
            if name.starts_with("LIST") || name.split_whitespace().count() > 1 {
                return Err(VolumeError::Unsupported {
                    path: path.to_path_buf(),
                    message: format!(
                        "field `data file`: {} names several files; only one data file is supported",
                        text::quote(name)
                    ),
                });
            }
            (beside(path, name), 0)
        }
        None => (path.to_path_buf(), header_text.end),
    };
    let header = VolumeHeader { dims, spacing, origin, scalar_type, value_scale: Default::default(), affine: None };
    check_shape(&header, path, "sizes", spacing_field)?;
    let skip = byte_skip.max(0) as u64;
    let mut payload = match compression {
        Compression::None if byte_skip == -1 => Payload::raw(data_path, Start::FromEnd, "sizes"),
        Compression::None => Payload::raw(data_path, Start::At(base + skip), "sizes"),
        _ => Payload { compression, skip_decoded: skip, ..Payload::raw(data_path, Start::At(base), "sizes") },
    };
    payload.big_endian = big_endian;
    Ok(Layout { header_path: path.to_path_buf(), header, dims_field: "sizes", spacing_field, payload, time_points: 1 })
}

pub(super) fn writer(path: &Path, header: &VolumeHeader, options: WriteOptions) -> Result<StreamSpec, VolumeError> {
    refuse_value_scale(path, header, Format::Nrrd)?;
    let detached = path.to_string_lossy().to_ascii_lowercase().ends_with(".nhdr");
    let [nx, ny, nz] = header.dims;
    let [sx, sy, sz] = header.spacing;
    let [ox, oy, oz] = header.origin;
    let mut h = format!(
        "NRRD0004\n# written by sortfirst\ntype: {}\ndimension: 3\nspace dimension: 3\nsizes: {nx} {ny} {nz}\n\
         space directions: ({sx},0,0) (0,{sy},0) (0,0,{sz})\nspace origin: ({ox},{oy},{oz})\n\
         kinds: domain domain domain\nendian: {}\nencoding: {}\n",
        type_name(header.scalar_type),
        if options.big_endian { "big" } else { "little" },
        if options.compress { "gzip" } else { "raw" },
    );
    let compression = if options.compress { Compression::Gzip } else { Compression::None };
    let spec = |data_path: PathBuf, companion: Option<PathBuf>, plain_prefix: Vec<u8>, epilogue: Epilogue| StreamSpec {
        data_path,
        companion,
        patches: false,
        plain_prefix,
        encoded_prefix: Vec::new(),
        compression,
        big_endian: options.big_endian,
        epilogue,
    };
    if detached {
        let data = path.with_extension(if options.compress { "raw.gz" } else { "raw" });
        let name = data.file_name().unwrap_or_default().to_string_lossy().into_owned();
        h.push_str(&format!("data file: {name}\n"));
        let bytes = h.into_bytes();
        Ok(spec(data, Some(path.to_path_buf()), Vec::new(), Box::new(move |_| vec![Extra::Companion(bytes)])))
    } else {
        h.push('\n');
        Ok(spec(path.to_path_buf(), None, h.into_bytes(), Box::new(|_| Vec::new())))
    }
}
