//! Raw samples with a JSON sidecar: `X.raw` holds nothing but the samples (`i` fastest), and
//! `X.raw.json` (or `X.json`) describes them:
//!
//! ```json
//! {"dims": [256, 256, 128], "spacing": [1, 1, 2], "origin": [0, 0, 0], "dtype": "u16",
//!  "byte_order": "little", "data_file": "X.raw"}
//! ```
//!
//! `dims` and `dtype` are required; `spacing` (default 1), `origin` (default 0), `byte_order`
//! (`little` or `big`, default little) and `data_file` (default: the data file's usual name,
//! relative to the sidecar's directory) are optional. An optional
//! `"value_scale": {"slope": s, "inter": i}` keeps a NIfTI value scale through a conversion to
//! raw; it is written only when the scale is not the identity. An optional `"affine"`, four rows
//! of four numbers (nibabel's `img.affine`: index `(i, j, k)` to world RAS, last row
//! `[0, 0, 0, 1]`), says where the volume lies; it is written when the header has one, each
//! number in the fewest digits that read back as the same f64.

use super::output::{Extra, StreamSpec};
use super::payload::{Payload, Start};
use super::{beside, placed, refuse_compression, signed_dims, text, Compression, Layout, WriteOptions};
use crate::affine::Affine;
use crate::error::VolumeError;
use crate::scalar::ScalarType;
use crate::volume::{ValueScale, VolumeHeader};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The sidecar as stored. Every field is optional here so that a missing one is reported as a
/// missing field of the sidecar, not as a JSON syntax error.
#[derive(Serialize, Deserialize)]
struct Sidecar {
    dims: Option<Vec<i64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    spacing: Option<Vec<f32>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    origin: Option<Vec<f32>>,
    dtype: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    byte_order: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    data_file: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    value_scale: Option<ValueScale>,
    #[serde(skip_serializing_if = "Option::is_none")]
    affine: Option<[[f64; 4]; 4]>,
}

/// The data file and the sidecar a path stands for: `X.raw` -> (`X.raw`, `X.raw.json`),
/// `X.raw.json` -> (`X.raw`, `X.raw.json`), `X.json` -> (`X.raw`, `X.json`).
fn names(path: &Path) -> (PathBuf, PathBuf) {
    let name = path.file_name().unwrap_or_default().to_string_lossy().to_ascii_lowercase();
    if name.ends_with(".raw.json") {
        (path.with_extension(""), path.to_path_buf())
    } else if name.ends_with(".json") {
        (path.with_extension("raw"), path.to_path_buf())
    } else {
        let mut sidecar = path.as_os_str().to_owned();
        sidecar.push(".json");
        (path.to_path_buf(), sidecar.into())
    }
}

/// The sidecar to read for `path` and the data file it describes when it names none.
fn locate(path: &Path) -> Result<(PathBuf, PathBuf), VolumeError> {
    let (data, sidecar) = names(path);
    if Path::new(&sidecar) == path {
        return Ok((sidecar, data));
    }
    let alternative = path.with_extension("json");
    [sidecar, alternative].into_iter().find(|p| p.is_file()).map(|p| (p, data)).ok_or_else(|| {
        VolumeError::field(
            path,
            "sidecar",
            "no JSON sidecar found (looked for NAME.raw.json and NAME.json next to the data)",
        )
    })
}

/// Three numbers of an optional sidecar field, or `default` for each.
fn optional_triple(path: &Path, field: &str, value: Option<Vec<f32>>, default: f32) -> Result<[f32; 3], VolumeError> {
    match value {
        None => Ok([default; 3]),
        Some(v) if v.len() == 3 => Ok([v[0], v[1], v[2]]),
        Some(v) => Err(VolumeError::field(path, field, format!("expected 3 numbers, found {}", v.len()))),
    }
}

/// The affine of the sidecar's 4×4 `affine` (rows, as nibabel's `img.affine`): its last row
/// must be `[0, 0, 0, 1]` (the rest is checked by [`placed`]).
fn affine(path: &Path, m: [[f64; 4]; 4]) -> Result<Affine, VolumeError> {
    if m[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err(VolumeError::field(
            path,
            "affine",
            format!("the last row is {:?}; an index-to-world affine's is [0, 0, 0, 1]", m[3]),
        ));
    }
    Ok(Affine {
        linear: std::array::from_fn(|r| [m[r][0], m[r][1], m[r][2]]),
        translation: [m[0][3], m[1][3], m[2][3]],
    })
}

pub(super) fn layout(path: &Path) -> Result<Layout, VolumeError> {
    let (sidecar_path, default_data) = locate(path)?;
    let p = sidecar_path.as_path();
    let sc: Sidecar = serde_json::from_str(&text::read_small(p)?)
        .map_err(|source| VolumeError::Json { path: p.to_path_buf(), source })?;
    let dims = signed_dims(p, "dims", sc.dims.as_deref().ok_or_else(|| text::missing(p, "dims"))?)?;
    let dtype = sc.dtype.ok_or_else(|| text::missing(p, "dtype"))?;
    let scalar_type = ScalarType::parse(&dtype).ok_or_else(|| VolumeError::UnknownType {
        path: p.to_path_buf(),
        field: "dtype".into(),
        value: dtype.clone(),
    })?;
    let big_endian = match sc.byte_order.as_deref().map(str::to_ascii_lowercase).as_deref() {
        None | Some("little") => false,
        Some("big") => true,
        Some(other) => {
            return Err(VolumeError::field(
                p,
                "byte_order",
                format!("expected \"little\" or \"big\", found {}", text::quote(other)),
            ))
        }
    };
    let header = VolumeHeader {
        dims,
        spacing: optional_triple(p, "spacing", sc.spacing, 1.0)?,
        origin: optional_triple(p, "origin", sc.origin, 0.0)?,
        scalar_type,
        value_scale: sc.value_scale.unwrap_or_default(),
        affine: None,
    };
    let affine = sc.affine.map(|m| affine(p, m)).transpose()?;
    let header = placed(header, affine.map(|a| (a, "affine")), p, "dims", "spacing")?;
    let data = sc.data_file.map(|n| beside(p, &n)).unwrap_or(default_data);
    let mut payload = Payload::raw(data, Start::At(0), "dims");
    payload.big_endian = big_endian;
    Ok(Layout {
        header_path: sidecar_path,
        header,
        dims_field: "dims",
        spacing_field: "spacing",
        payload,
        time_points: 1,
    })
}

pub(super) fn writer(path: &Path, header: &VolumeHeader, options: WriteOptions) -> Result<StreamSpec, VolumeError> {
    if options.compress {
        return Err(refuse_compression(path, "raw files are stored uncompressed"));
    }
    let (data, sidecar) = names(path);
    let sc = Sidecar {
        dims: Some(header.dims.iter().map(|&d| d as i64).collect()),
        spacing: Some(header.spacing.to_vec()),
        origin: Some(header.origin.to_vec()),
        dtype: Some(header.scalar_type.name().into()),
        byte_order: Some(if options.big_endian { "big" } else { "little" }.into()),
        data_file: data.file_name().map(|n| n.to_string_lossy().into_owned()),
        value_scale: (header.value_scale != ValueScale::default()).then_some(header.value_scale),
        affine: header.affine.map(|a| a.matrix()),
    };
    let mut json =
        serde_json::to_vec_pretty(&sc).map_err(|source| VolumeError::Json { path: sidecar.clone(), source })?;
    json.push(b'\n');
    Ok(StreamSpec {
        data_path: data,
        companion: Some(sidecar),
        patches: false,
        plain_prefix: Vec::new(),
        encoded_prefix: Vec::new(),
        compression: Compression::None,
        big_endian: options.big_endian,
        epilogue: Box::new(move |_| vec![Extra::Companion(json)]),
    })
}
