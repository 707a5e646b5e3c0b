//! Reading a Zarr v3 array as a volume, slab by slab: a sortfirst store (opened and checked
//! as [`BrickStore::open`] checks it), or a plain array another tool wrote, e.g. zarr-python's
//! `zarr.create_array(path, shape=(nz, ny, nx), dtype="uint16", ...)`.
//!
//! Why: a plain array has no brick masks, so it cannot be culled or rendered as a store, but
//! `convert` can make a store of it (or a volume file of either) without holding the volume in
//! memory. A plain array must be 3-D, `[z, y, x]` (C order, x fastest, as sortfirst writes),
//! of type uint8, uint16, int16 or float32 with finite samples, with any chunks and codecs
//! zarrs reads; its chunks missing from disk are its fill value (Zarr's rule). Zarr has no
//! field for the sample spacing, so a plain array reads with unit spacing and origin 0, and
//! its samples as data units (slope 1, intercept 0).

use crate::codec::{zarr_data_type, zarr_type_name};
use crate::error::StoreError;
use crate::metadata::ATTRIBUTE;
use crate::ome;
use crate::store::BrickStore;
use serde_json::Value;
use sortfirst_volume::volume::MAX_DIM;
use sortfirst_volume::{ScalarType, ValueScale, VolumeHeader, VoxelData};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use zarrs::array::{Array, ArraySubset};
use zarrs::filesystem::FilesystemStore;

/// A Zarr v3 array read as a volume.
// One per command, never in a collection: the size difference of the variants costs nothing.
#[allow(clippy::large_enum_variant)]
pub enum ZarrInput {
    /// A sortfirst brick store (its attributes passed every check).
    Store(BrickStore),
    /// A Zarr array without the sortfirst attributes.
    Plain(PlainArray),
}

/// A Zarr v3 array another tool wrote: 3-D, one of sortfirst's types, no sortfirst attributes.
pub struct PlainArray {
    path: PathBuf,
    array: Array<FilesystemStore>,
    header: VolumeHeader,
}

impl ZarrInput {
    /// Opens the array at `path`: as a [`BrickStore`] when its attributes hold the sortfirst
    /// object (whose errors are the store's: a damaged store is never read as a plain array),
    /// else as a [`PlainArray`].
    ///
    /// A group is a multiscale store (format 4, with the sortfirst attributes; its level 0 is
    /// read) or an OME-Zarr image another tool wrote (its finest level, with the spacing and
    /// origin of its `scale` and `translation`).
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        let meta = read_zarr_json(path)?;
        let attrs = meta.get("attributes").and_then(Value::as_object);
        if attrs.is_some_and(|a| a.contains_key(ATTRIBUTE)) {
            return BrickStore::open(path).map(ZarrInput::Store);
        }
        if meta.get("node_type").and_then(Value::as_str) == Some("group") {
            let Some(attrs) = attrs.filter(|a| a.contains_key("ome")) else {
                return Err(group_error(path));
            };
            let level0 = ome::datasets(path, attrs)?.swap_remove(0);
            let array_path = path.join(&level0.path);
            let mut plain = PlainArray::open(&array_path, &read_zarr_json(&array_path)?)?;
            plain.header.spacing = level0.spacing;
            plain.header.origin = level0.origin;
            return Ok(ZarrInput::Plain(plain));
        }
        PlainArray::open(path, &meta).map(ZarrInput::Plain)
    }

    pub fn path(&self) -> &Path {
        match self {
            ZarrInput::Store(s) => s.path(),
            ZarrInput::Plain(p) => &p.path,
        }
    }

    pub fn header(&self) -> VolumeHeader {
        match self {
            ZarrInput::Store(s) => s.header(),
            ZarrInput::Plain(p) => p.header.clone(),
        }
    }

    /// The z-planes `z` (whole planes, x fastest) in the array's type.
    pub fn read_slab(&self, z: Range<usize>) -> Result<VoxelData, StoreError> {
        match self {
            ZarrInput::Store(s) => s.read_slab(z),
            ZarrInput::Plain(p) => p.read_slab(z),
        }
    }

    /// The planes per slab that read whole chunks: the store's brick size, or a plain array's
    /// chunk depth (at least 1).
    pub fn slab_planes(&self) -> usize {
        match self {
            ZarrInput::Store(s) => s.brick_size(),
            ZarrInput::Plain(p) => p.chunk_depth(),
        }
    }
}

impl PlainArray {
    fn open(path: &Path, meta: &Value) -> Result<Self, StoreError> {
        let unsupported = |message: String| StoreError::Unsupported { path: path.to_path_buf(), message };
        let store = FilesystemStore::new(path).map_err(|e| StoreError::zarr(path, "open the directory", e))?;
        let array = Array::open(Arc::new(store), "/").map_err(|e| StoreError::zarr(path, "read zarr.json", e))?;
        let shape = array.shape().to_vec();
        if shape.len() != 3 {
            return Err(unsupported(format!(
                "a {}-D array (shape {shape:?}); sortfirst reads 3-D volumes, shape [nz, ny, nx]",
                shape.len()
            )));
        }
        let Some(scalar_type) = ScalarType::ALL.into_iter().find(|&t| *array.data_type() == zarr_data_type(t)) else {
            let names: Vec<&str> = ScalarType::ALL.into_iter().map(zarr_type_name).collect();
            let found = meta.get("data_type").map_or_else(|| "?".to_string(), |v| v.to_string());
            return Err(unsupported(format!("data type {found}; sortfirst reads {}", names.join(", "))));
        };
        if let Some(names) = meta.get("dimension_names").and_then(Value::as_array) {
            let names: Vec<String> = names.iter().map(|n| n.as_str().unwrap_or("").to_ascii_lowercase()).collect();
            let mut sorted = names.clone();
            sorted.sort();
            if sorted == ["x", "y", "z"] && names != ["z", "y", "x"] {
                return Err(unsupported(format!(
                    "dimension_names {names:?}: sortfirst reads the axes as [z, y, x] (x fastest); \
                     transpose the array to that order first"
                )));
            }
        }
        let dims = [shape[2], shape[1], shape[0]];
        if let Some(a) = (0..3).find(|&a| dims[a] == 0 || dims[a] > MAX_DIM) {
            return Err(unsupported(format!("dimension {a} is {}; must be between 1 and {MAX_DIM}", dims[a])));
        }
        let header = VolumeHeader {
            dims: dims.map(|d| d as usize),
            spacing: [1.0; 3],
            origin: [0.0; 3],
            scalar_type,
            value_scale: ValueScale::default(),
            affine: None,
        };
        Ok(Self { path: path.to_path_buf(), array, header })
    }

    /// The z-extent of the first chunk (1 when the grid does not say).
    fn chunk_depth(&self) -> usize {
        self.array.chunk_shape_usize(&[0, 0, 0]).ok().and_then(|s| s.first().copied()).unwrap_or(1).max(1)
    }

    fn read_slab(&self, z: Range<usize>) -> Result<VoxelData, StoreError> {
        let [nx, ny, _] = self.header.dims;
        let subset = ArraySubset::new_with_ranges(&[z.start as u64..z.end as u64, 0..ny as u64, 0..nx as u64]);
        let err = |e: zarrs::array::ArrayError| {
            StoreError::zarr(&self.path, format!("read z-planes {}..{}", z.start, z.end), e)
        };
        let data = match self.header.scalar_type {
            ScalarType::U8 => VoxelData::U8(self.array.retrieve_array_subset(&subset).map_err(err)?),
            ScalarType::U16 => VoxelData::U16(self.array.retrieve_array_subset(&subset).map_err(err)?),
            ScalarType::I16 => VoxelData::I16(self.array.retrieve_array_subset(&subset).map_err(err)?),
            ScalarType::F32 => {
                let v: Vec<f32> = self.array.retrieve_array_subset(&subset).map_err(err)?;
                if let Some(at) = v.iter().position(|x| !x.is_finite()) {
                    let (i, j, k) = (at % nx, at / nx % ny, z.start + at / (nx * ny));
                    return Err(StoreError::Unsupported {
                        path: self.path.clone(),
                        message: format!(
                            "sample ({i}, {j}, {k}) is {}: sortfirst volumes hold finite samples; \
                             replace NaN and infinities before converting",
                            v[at]
                        ),
                    });
                }
                VoxelData::F32(v)
            }
        };
        Ok(data)
    }
}

/// The `zarr.json` of the array or group at `path` as JSON, or an error saying what `path` is
/// instead: missing, a directory without it (an interrupted convert), a Zarr v2 array.
fn read_zarr_json(path: &Path) -> Result<Value, StoreError> {
    let file = path.join("zarr.json");
    if !file.is_file() {
        let why = if !path.exists() {
            "no such store".to_string()
        } else if path.join(".zarray").is_file() {
            "a Zarr v2 array (.zarray); sortfirst reads Zarr v3: rewrite it with zarr-python >= 3 \
             (zarr.create_array(NEW, data=zarr.open_array(OLD)[:]))"
                .to_string()
        } else if path.is_dir() {
            "no zarr.json in it: not a Zarr array, or an interrupted convert".to_string()
        } else {
            "not a directory: a Zarr array is a directory holding zarr.json".to_string()
        };
        return Err(StoreError::metadata(path, "zarr.json", why));
    }
    let text = std::fs::read_to_string(&file).map_err(|e| StoreError::io(&file, "read", e))?;
    serde_json::from_str(&text).map_err(|e| StoreError::zarr(path, "read zarr.json", Box::new(e)))
}

/// A group that is neither a store nor an OME-Zarr image: the arrays inside it to choose from.
fn group_error(path: &Path) -> StoreError {
    let arrays = child_arrays(path);
    let hint =
        if arrays.is_empty() { "it holds no array".to_string() } else { format!("its arrays: {}", arrays.join(", ")) };
    StoreError::metadata(
        path,
        "node_type",
        format!("a Zarr group, not an array nor an OME-Zarr image: give the path of one array inside it ({hint})"),
    )
}

/// The names of the arrays directly inside the group at `path`.
fn child_arrays(path: &Path) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(path) else { return Vec::new() };
    let mut names: Vec<String> = entries
        .flatten()
        .filter(|e| {
            std::fs::read_to_string(e.path().join("zarr.json"))
                .ok()
                .and_then(|t| serde_json::from_str::<Value>(&t).ok())
                .is_some_and(|m| m.get("node_type").and_then(Value::as_str) == Some("array"))
        })
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}
