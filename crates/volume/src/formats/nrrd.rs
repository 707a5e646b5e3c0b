//! NRRD, with an attached header (`.nrrd`: header, blank line, data) or a detached one
//! (`.nhdr` naming a `data file`, relative to the header's directory).
//!
//! Read fields: `type` (the uchar, ushort, short and float spellings of the NRRD spec),
//! `dimension` (3, or 4 for a series of volumes along the last axis: its `kinds` entry
//! non-spatial, e.g. `domain domain domain time`, its `space directions` entry `none`; a
//! non-spatial axis first is refused), `sizes`, `spacings` or `space directions` (the vector
//! lengths give the spacing), `space origin` (the grid's origin), `space` (the affine:
//! `space directions` as its columns and `space origin` as its translation, taken to RAS from
//! `RAS`/`right-anterior-superior`/`3D-right-handed`, `LAS`/`left-anterior-superior` or
//! `LPS`/`left-posterior-superior`; other spaces, `3D-left-handed` among them, have no
//! anatomical frame and give no affine, nor does a file without `space`),
//! `encoding` (`raw`, `gzip`/`gz`), `endian` (default little), `byte skip` (`-1`: data at the end
//! of a raw file; with gzip the skip applies to the decompressed data), `data file`/`datafile`
//! (one file). Comments (`#`) and `key:=value` pairs are ignored, as are the fields this crate
//! has no use for (`units`, `labels`, ...). Missing required fields (`type`,
//! `dimension`, `sizes`, `encoding`) are errors.
//!
//! Written: `NRRD0004` with `space directions` and `space origin` (the grid's with
//! `space dimension: 3`, or with `space: right-anterior-superior` the affine's), raw or gzip encoding,
//! attached for `.nrrd`, detached for `.nhdr` (data in `X.raw`, or `X.raw.gz` when compressed).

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
use std::str::FromStr;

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
/// The spacing and origin take the components as f32 (so that values this crate wrote come back
/// bit for bit), the affine as f64.
fn vectors<T: FromStr + Copy>(path: &Path, field: &str, value: &str) -> Result<Vec<Option<[T; 3]>>, VolumeError> {
    let bad = || VolumeError::field(path, field, format!("expected (x,y,z) vectors, found {}", text::quote(value)));
    let mut out = Vec::new();
    let mut rest = value.trim();
    while !rest.is_empty() {
        if let Some(inner) = rest.strip_prefix('(') {
            let close = inner.find(')').ok_or_else(bad)?;
            let v: Vec<T> = text::numbers(path, field, &inner[..close], 3)?;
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

/// The spatial vectors of `space directions`: one per axis, `dimension` in all, the first three
/// vectors and a fourth (of a series) `none`.
fn directions<T: FromStr + Copy>(path: &Path, value: &str, dimension: usize) -> Result<[[T; 3]; 3], VolumeError> {
    let field = "space directions";
    let dirs = vectors::<T>(path, field, value)?;
    let spatial: Vec<[T; 3]> = dirs.iter().take(3).flatten().copied().collect();
    if dirs.len() != dimension || spatial.len() != 3 || dirs[3..].iter().any(Option::is_some) {
        let what = if dimension == 3 { "3 spatial (x,y,z) vectors" } else { "3 spatial (x,y,z) vectors, then none" };
        return Err(VolumeError::field(path, field, format!("expected {what}, found {}", text::quote(value))));
    }
    Ok([spatial[0], spatial[1], spatial[2]])
}

/// Spacing from `space directions` (vector lengths) or `spacings` (the first three of a
/// series'), with the field it came from.
fn spacing(
    path: &Path,
    fields: &HashMap<String, String>,
    dimension: usize,
) -> Result<([f32; 3], &'static str), VolumeError> {
    if let Some(v) = fields.get("space directions") {
        // The length in f64: exact for an axis-aligned f32 vector.
        let len = |d: [f32; 3]| d.iter().map(|&c| f64::from(c).powi(2)).sum::<f64>().sqrt() as f32;
        Ok((directions::<f32>(path, v, dimension)?.map(len), "space directions"))
    } else if let Some(v) = fields.get("spacings") {
        let s: Vec<f32> = text::numbers(path, "spacings", v, dimension)?;
        Ok(([s[0], s[1], s[2]], "spacings"))
    } else {
        Ok(([1.0; 3], "spacings"))
    }
}

/// The signs that take each world axis of an NRRD `space` to RAS, for the anatomical spaces
/// (`RAS`, `LAS`, `LPS` and their long names; `3D-right-handed` taken as RAS); `None` for the
/// others (`3D-left-handed`, `scanner-xyz` and unknown names: no anatomical frame to place
/// the volume in, so it reads axis-aligned, as before this reader knew orientations).
fn space_signs(space: &str) -> Option<[f64; 3]> {
    match space.trim().to_ascii_lowercase().as_str() {
        "ras" | "right-anterior-superior" | "3d-right-handed" => Some([1.0, 1.0, 1.0]),
        "las" | "left-anterior-superior" => Some([-1.0, 1.0, 1.0]),
        "lps" | "left-posterior-superior" => Some([-1.0, -1.0, 1.0]),
        _ => None,
    }
}

/// The affine of `space` + `space directions` + `space origin` (origin 0 when absent), in RAS;
/// `None` without an anatomical `space` or without directions.
fn affine(path: &Path, fields: &HashMap<String, String>, dimension: usize) -> Result<Option<Affine>, VolumeError> {
    let Some(signs) = fields.get("space").and_then(|s| space_signs(s)) else { return Ok(None) };
    let Some(dirs) = fields.get("space directions") else { return Ok(None) };
    let dirs = directions::<f64>(path, dirs, dimension)?;
    let origin = match fields.get("space origin") {
        Some(v) => one_vector::<f64>(path, v)?,
        None => [0.0; 3],
    };
    let a = Affine {
        linear: std::array::from_fn(|r| std::array::from_fn(|c| signs[r] * dirs[c][r])),
        translation: std::array::from_fn(|r| signs[r] * origin[r]),
    };
    Ok(Some(a))
}

/// The one vector of `space origin`.
fn one_vector<T: FromStr + Copy>(path: &Path, value: &str) -> Result<[T; 3], VolumeError> {
    match vectors::<T>(path, "space origin", value)?.as_slice() {
        [Some(o)] => Ok(*o),
        _ => Err(VolumeError::field(
            path,
            "space origin",
            format!("expected one (x,y,z) vector, found {}", text::quote(value)),
        )),
    }
}

/// Checks the axes of a 4-D file: a series of 3-D volumes, the non-spatial axis last
/// (`kinds: domain domain domain time`, or `list`, `vector`...). Files that put it first (a
/// vector per voxel, `kinds: vector domain domain domain`) interleave the volumes' samples and
/// are refused.
fn check_series_kinds(path: &Path, fields: &HashMap<String, String>) -> Result<(), VolumeError> {
    let Some(kinds) = fields.get("kinds") else { return Ok(()) };
    let k: Vec<String> = kinds.split_whitespace().map(str::to_ascii_lowercase).collect();
    let spatial = |s: &String| s == "domain" || s == "space";
    if k.len() != 4 || !k[..3].iter().all(spatial) || spatial(&k[3]) {
        return Err(VolumeError::Unsupported {
            path: path.to_path_buf(),
            message: format!(
                "field `kinds`: {}; a 4-D file is read as a series of 3-D volumes, its three spatial axes \
                 first and the series axis last (kinds: domain domain domain time); resample it, e.g. with \
                 `unu permute`, to put its non-spatial axis last",
                text::quote(kinds)
            ),
        });
    }
    Ok(())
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
    if !(3..=4).contains(&dimension) {
        return Err(VolumeError::field(
            path,
            "dimension",
            format!("is {dimension}; 3-D volumes and 4-D series of them are supported"),
        ));
    }
    let dimension = dimension as usize;
    if dimension == 4 {
        check_series_kinds(path, &fields)?;
    }
    let type_value = require("type")?;
    let scalar_type = parse_type(type_value).ok_or_else(|| VolumeError::UnknownType {
        path: path.to_path_buf(),
        field: "type".into(),
        value: type_value.to_string(),
    })?;
    let sizes: Vec<i64> = text::numbers(path, "sizes", require("sizes")?, dimension)?;
    let dims = signed_dims(path, "sizes", &sizes[..3])?;
    let time_points = match sizes.get(3) {
        Some(&n) if n < 1 => {
            return Err(VolumeError::field(path, "sizes", format!("the series holds {n} volumes; at least 1")))
        }
        Some(&n) => usize::try_from(n).unwrap_or(usize::MAX),
        None => 1,
    };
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
    let (spacing, spacing_field) = spacing(path, &fields, dimension)?;
    let origin = match get("space origin") {
        Some(v) => one_vector::<f32>(path, v)?,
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
    let affine = affine(path, &fields, dimension)?;
    let header = VolumeHeader { dims, spacing, origin, scalar_type, value_scale: Default::default(), affine: None };
    let header = placed(header, affine.map(|a| (a, "space directions")), path, "sizes", spacing_field)?;
    let skip = byte_skip.max(0) as u64;
    let mut payload = match compression {
        Compression::None if byte_skip == -1 => Payload::raw(data_path, Start::FromEnd, "sizes"),
        Compression::None => Payload::raw(data_path, Start::At(base + skip), "sizes"),
        _ => Payload { compression, skip_decoded: skip, ..Payload::raw(data_path, Start::At(base), "sizes") },
    };
    payload.big_endian = big_endian;
    payload.after = (time_points as u64 - 1).saturating_mul(header.data_bytes());
    Ok(Layout { header_path: path.to_path_buf(), header, dims_field: "sizes", spacing_field, payload, time_points })
}

/// The `space directions` and `space origin` lines: the grid's (`spacing` along the axes,
/// `origin`) without an affine, else the affine's columns and translation (RAS), each number
/// printed in the fewest digits that read back as the same f64.
fn placement(header: &VolumeHeader) -> String {
    match &header.affine {
        None => {
            let [sx, sy, sz] = header.spacing;
            let [ox, oy, oz] = header.origin;
            format!("space directions: ({sx},0,0) (0,{sy},0) (0,0,{sz})\nspace origin: ({ox},{oy},{oz})\n")
        }
        Some(a) => {
            let vector = |v: [f64; 3]| format!("({},{},{})", v[0], v[1], v[2]);
            let dirs: Vec<String> = (0..3).map(|c| vector(a.column(c))).collect();
            format!("space directions: {}\nspace origin: {}\n", dirs.join(" "), vector(a.translation))
        }
    }
}

pub(super) fn writer(path: &Path, header: &VolumeHeader, options: WriteOptions) -> Result<StreamSpec, VolumeError> {
    refuse_value_scale(path, header, Format::Nrrd)?;
    let detached = path.to_string_lossy().to_ascii_lowercase().ends_with(".nhdr");
    let [nx, ny, nz] = header.dims;
    let mut h = format!(
        "NRRD0004\n# written by sortfirst\ntype: {}\ndimension: 3\n{}sizes: {nx} {ny} {nz}\n{}\
         kinds: domain domain domain\nendian: {}\nencoding: {}\n",
        type_name(header.scalar_type),
        if header.affine.is_some() { "space: right-anterior-superior\n" } else { "space dimension: 3\n" },
        placement(header),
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
