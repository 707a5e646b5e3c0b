//! The sortfirst metadata of a store: the `"sortfirst"` object in the Zarr array's attributes.
//!
//! ```json
//! "sortfirst": {
//!   "format_version": 1,
//!   "dims": [nx, ny, nz],            // x fastest, as everywhere in sortfirst (the Zarr shape is [nz, ny, nx])
//!   "scalar_type": "u16",            // u8, u16, i16, f32 (the Zarr data type says the same)
//!   "spacing": [sx, sy, sz],
//!   "origin": [ox, oy, oz],
//!   "value_scale": {"slope": 1.0, "intercept": 0.0},   // data = slope * stored + intercept
//!   "value_range": [min, max],       // stored minimum and maximum of the whole volume
//!   "brick_size": 32,                // cells per brick and samples per chunk along each axis
//!   "ghost": 1,                      // ghost layers stored around each brick's owned range
//!   "n_bins": 256,                   // bins over value_range of the bin masks
//!   "bricks": {
//!     "counts": [cx, cy, cz],        // bricks per axis (sortfirst_volume::BrickGrid)
//!     "bins": ["<64 hex digits>", ...],   // per brick, x fastest
//!     "ranges": [[min, max], ...]    // per brick: stored min and max over its stored region
//!   }
//! }
//! ```
//!
//! A bin mask is written as the 256-bit number whose bit `b` is bin `b`, in 64 hex digits, most
//! significant first: in Python `int(s, 16) >> b & 1`. Bricks are numbered as
//! [`BrickGrid::index`] numbers them (x fastest). Everything a renderer needs to cull bricks is
//! here, so a render unit opens the store, culls by masks and reads only the bricks it needs.
//!
//! Reading checks every field and names the first one at fault; a store whose metadata does not
//! pass is never opened.

use crate::error::StoreError;
use serde_json::{json, Map, Value};
use sortfirst_volume::bricks::{BinMapping, ValueRange, DEFAULT_GHOST};
use sortfirst_volume::volume::MAX_DIM;
use sortfirst_volume::{BinMask, BrickGrid, ScalarType, ValueScale, VolumeHeader, N_BINS};
use std::path::Path;

/// The key of the sortfirst object in the array's attributes.
pub const ATTRIBUTE: &str = "sortfirst";

/// The version of the layout this crate writes and reads. A store of another version is
/// refused, so a future layout is never misread.
pub const FORMAT_VERSION: u64 = 1;

/// What a store knows about its volume and bricks, beyond the Zarr array itself.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct StoreMetadata {
    pub header: VolumeHeader,
    /// Stored minimum and maximum of the whole volume: the range the bins cut.
    pub value_range: [f32; 2],
    pub brick_size: usize,
    pub ghost: usize,
    /// Per brick (x fastest): the bins a trilinear sample in its stored region can take.
    pub bins: Vec<BinMask>,
    /// Per brick: stored minimum and maximum over its stored region.
    pub ranges: Vec<ValueRange>,
}

impl StoreMetadata {
    /// The brick grid the metadata describes (valid once [`StoreMetadata::from_json`] passed).
    pub fn grid(&self) -> BrickGrid {
        BrickGrid::new(self.header.dims, self.brick_size, self.ghost).expect("validated brick grid")
    }

    pub fn mapping(&self) -> BinMapping {
        BinMapping { min: self.value_range[0], max: self.value_range[1] }
    }

    /// The `"sortfirst"` attribute value.
    pub fn to_json(&self) -> Value {
        let h = &self.header;
        let grid = self.grid();
        json!({
            "format_version": FORMAT_VERSION,
            "dims": h.dims,
            "scalar_type": h.scalar_type.name(),
            "spacing": h.spacing.map(f32_json),
            "origin": h.origin.map(f32_json),
            "value_scale": {"slope": h.value_scale.slope, "intercept": h.value_scale.inter},
            "value_range": self.value_range.map(f32_json),
            "brick_size": self.brick_size,
            "ghost": self.ghost,
            "n_bins": N_BINS,
            "bricks": {
                "counts": grid.counts(),
                "bins": self.bins.iter().map(mask_to_hex).collect::<Vec<_>>(),
                "ranges": self.ranges.iter().map(|r| r.map(f32_json)).collect::<Vec<_>>(),
            },
        })
    }

    /// Parses and checks the attributes of the array at `path`: every field present, of the
    /// right type and in range, the per-brick lists as long as the grid has bricks.
    pub fn from_json(path: &Path, attributes: &Map<String, Value>) -> Result<Self, StoreError> {
        let root = attributes.get(ATTRIBUTE).ok_or_else(|| {
            StoreError::metadata(path, ATTRIBUTE, "missing: this Zarr array is not a sortfirst brick store")
        })?;
        let f = Fields { path, prefix: ATTRIBUTE.to_string(), value: root };
        let version = f.u64("format_version")?;
        if version != FORMAT_VERSION {
            return Err(
                f.err("format_version", format!("version {version}; this build reads version {FORMAT_VERSION}"))
            );
        }
        let dims = f.usizes3("dims")?;
        if let Some(a) = (0..3).find(|&a| dims[a] == 0 || dims[a] as u64 > MAX_DIM) {
            return Err(f.err("dims", format!("dimension {a} is {}; must be between 1 and {MAX_DIM}", dims[a])));
        }
        let type_name = f.str("scalar_type")?;
        let scalar_type = match ScalarType::ALL.into_iter().find(|t| t.name() == type_name) {
            Some(t) => t,
            None => return Err(f.err("scalar_type", format!("unknown type `{type_name}` (u8, u16, i16, f32)"))),
        };
        let spacing = f.f32s3("spacing")?;
        if let Some(a) = (0..3).find(|&a| spacing[a] <= 0.0) {
            return Err(f.err("spacing", format!("spacing {a} is {}; must be positive", spacing[a])));
        }
        let origin = f.f32s3("origin")?;
        let scale = f.child("value_scale")?;
        let value_scale = ValueScale { slope: scale.f64("slope")?, inter: scale.f64("intercept")? };
        if value_scale.slope == 0.0 {
            return Err(scale.err("slope", "must be non-zero"));
        }
        let value_range = f.range("value_range")?;
        let brick_size = f.usize("brick_size")?;
        let ghost = f.usize("ghost")?;
        if ghost != DEFAULT_GHOST {
            return Err(f.err("ghost", format!("{ghost} ghost layers; this build reads stores with {DEFAULT_GHOST}")));
        }
        let n_bins = f.usize("n_bins")?;
        if n_bins != N_BINS {
            return Err(f.err("n_bins", format!("{n_bins} bins; this build uses {N_BINS}")));
        }
        let grid = BrickGrid::new(dims, brick_size, ghost).map_err(|e| f.err("brick_size", e.to_string()))?;
        let bricks = f.child("bricks")?;
        let counts = bricks.usizes3("counts")?;
        if counts != grid.counts() {
            return Err(bricks.err(
                "counts",
                format!("{counts:?}, but dims {dims:?} with brick size {brick_size} make {:?}", grid.counts()),
            ));
        }
        let n = grid.n_bricks();
        let bins = bricks.list("bins", n)?;
        let bins = bins
            .iter()
            .enumerate()
            .map(|(b, v)| {
                let field = format!("bins[{b}]");
                let s = v.as_str().ok_or_else(|| bricks.err(&field, "expected a string of 64 hex digits"))?;
                mask_from_hex(s).ok_or_else(|| bricks.err(&field, format!("`{s}` is not 64 hex digits")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let ranges = bricks.list("ranges", n)?;
        let ranges = ranges
            .iter()
            .enumerate()
            .map(|(b, v)| {
                let field = format!("ranges[{b}]");
                let r = range_of(v).map_err(|m| bricks.err(&field, m))?;
                if r[0] < value_range[0] || r[1] > value_range[1] {
                    return Err(
                        bricks.err(&field, format!("{r:?} lies outside the volume's value_range {value_range:?}"))
                    );
                }
                Ok(r)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let header = VolumeHeader { dims, spacing, origin, scalar_type, value_scale };
        Ok(Self { header, value_range, brick_size, ghost, bins, ranges })
    }
}

/// The bins of a brick whose stored samples span `range`, for the volume's `mapping`.
///
/// This equals the union over the brick's cells of the bins spanned by each cell's 8 corners
/// (what [`sortfirst_volume::BrickedVolume::from_volume`] computes): two neighbouring cells
/// share a face, so their value intervals share those voxels' values, and the cells of a brick
/// are connected, so the union of their intervals is the one interval `[min, max]` of the stored
/// samples. [`BinMapping::bin`] is monotone (each float operation in it is), so overlapping
/// value intervals map to overlapping bin ranges, and the union of the cells' bin ranges is the
/// one range `bin(min)..=bin(max)`. Hence a streaming convert needs only each brick's min and
/// max, which do not depend on the volume's range, and the masks follow once the whole volume
/// has been seen.
pub(crate) fn bins_of_range(range: ValueRange, mapping: &BinMapping) -> BinMask {
    let mut mask = BinMask::default();
    mask.set_range(mapping.bin(range[0]), mapping.bin(range[1]));
    mask
}

/// The 64 hex digits of a mask, most significant first (word 3 first).
pub(crate) fn mask_to_hex(m: &BinMask) -> String {
    m.0.iter().rev().map(|w| format!("{w:016x}")).collect()
}

/// The mask of 64 hex digits, or `None` when `s` is not exactly that.
pub(crate) fn mask_from_hex(s: &str) -> Option<BinMask> {
    if s.len() != 64 || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    let mut words = [0u64; 4];
    for (i, w) in words.iter_mut().rev().enumerate() {
        *w = u64::from_str_radix(&s[16 * i..16 * (i + 1)], 16).ok()?;
    }
    Some(BinMask(words))
}

/// An f32 as the JSON number with the fewest digits that reads back as the same f32 (`0.1`, not
/// `0.10000000149011612`). Parsing that text as f64 and rounding to f32 gives the f32 back,
/// since f64 has more than twice f32's precision.
fn f32_json(x: f32) -> Value {
    x.to_string().parse::<f64>().map(Value::from).unwrap_or(Value::Null)
}

/// `[min, max]`: two finite numbers, `min <= max`.
fn range_of(v: &Value) -> Result<ValueRange, String> {
    let a = v.as_array().filter(|a| a.len() == 2).ok_or("expected [min, max]")?;
    let lo = finite_f32(&a[0]).ok_or("min is not a finite number")?;
    let hi = finite_f32(&a[1]).ok_or("max is not a finite number")?;
    if lo > hi {
        return Err(format!("min {lo} is above max {hi}"));
    }
    Ok([lo, hi])
}

fn finite_f32(v: &Value) -> Option<f32> {
    let x = v.as_f64()? as f32;
    x.is_finite().then_some(x)
}

/// A JSON object being read, with the dotted name of where it sits for error messages.
struct Fields<'a> {
    path: &'a Path,
    prefix: String,
    value: &'a Value,
}

impl<'a> Fields<'a> {
    fn err(&self, field: &str, message: impl Into<String>) -> StoreError {
        StoreError::metadata(self.path, format!("{}.{field}", self.prefix), message)
    }

    fn get(&self, field: &str) -> Result<&'a Value, StoreError> {
        let obj = self
            .value
            .as_object()
            .ok_or_else(|| StoreError::metadata(self.path, &self.prefix, "expected a JSON object"))?;
        obj.get(field).ok_or_else(|| self.err(field, "missing"))
    }

    fn child(&self, field: &str) -> Result<Fields<'a>, StoreError> {
        let value = self.get(field)?;
        if !value.is_object() {
            return Err(self.err(field, "expected a JSON object"));
        }
        Ok(Fields { path: self.path, prefix: format!("{}.{field}", self.prefix), value })
    }

    fn u64(&self, field: &str) -> Result<u64, StoreError> {
        self.get(field)?.as_u64().ok_or_else(|| self.err(field, "expected a non-negative integer"))
    }

    fn usize(&self, field: &str) -> Result<usize, StoreError> {
        let v = self.u64(field)?;
        usize::try_from(v).map_err(|_| self.err(field, format!("{v} is too large")))
    }

    fn f64(&self, field: &str) -> Result<f64, StoreError> {
        self.get(field)?.as_f64().filter(|x| x.is_finite()).ok_or_else(|| self.err(field, "expected a finite number"))
    }

    fn str(&self, field: &str) -> Result<&'a str, StoreError> {
        self.get(field)?.as_str().ok_or_else(|| self.err(field, "expected a string"))
    }

    fn list(&self, field: &str, len: usize) -> Result<&'a Vec<Value>, StoreError> {
        let a = self.get(field)?.as_array().ok_or_else(|| self.err(field, "expected a list"))?;
        if a.len() != len {
            return Err(self.err(field, format!("{} entries, expected one per brick ({len})", a.len())));
        }
        Ok(a)
    }

    fn usizes3(&self, field: &str) -> Result<[usize; 3], StoreError> {
        let a = self.list(field, 3).map_err(|_| self.err(field, "expected 3 non-negative integers"))?;
        let mut out = [0usize; 3];
        for (o, v) in out.iter_mut().zip(a) {
            *o = v
                .as_u64()
                .and_then(|x| usize::try_from(x).ok())
                .ok_or_else(|| self.err(field, "expected 3 non-negative integers"))?;
        }
        Ok(out)
    }

    fn f32s3(&self, field: &str) -> Result<[f32; 3], StoreError> {
        let a = self.list(field, 3).map_err(|_| self.err(field, "expected 3 finite numbers"))?;
        let mut out = [0f32; 3];
        for (o, v) in out.iter_mut().zip(a) {
            *o = finite_f32(v).ok_or_else(|| self.err(field, "expected 3 finite numbers"))?;
        }
        Ok(out)
    }

    fn range(&self, field: &str) -> Result<ValueRange, StoreError> {
        range_of(self.get(field)?).map_err(|m| self.err(field, m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> StoreMetadata {
        let header = VolumeHeader {
            dims: [5, 4, 3],
            spacing: [0.1, 0.5, 2.0],
            origin: [-1.0, 0.0, 3.25],
            scalar_type: ScalarType::I16,
            value_scale: ValueScale { slope: 2.0, inter: -1024.0 },
        };
        let grid = BrickGrid::new(header.dims, 2, 1).unwrap();
        let n = grid.n_bricks();
        let mut m = BinMask::default();
        m.set_range(3, 200);
        StoreMetadata {
            header,
            value_range: [-10.0, 30.0],
            brick_size: 2,
            ghost: 1,
            bins: vec![m; n],
            ranges: vec![[-1.0, 3.0]; n],
        }
    }

    fn attributes(m: &StoreMetadata) -> Map<String, Value> {
        let mut a = Map::new();
        a.insert(ATTRIBUTE.into(), m.to_json());
        a
    }

    #[test]
    fn round_trips_through_json() {
        let m = sample();
        let back = StoreMetadata::from_json(Path::new("x.zarr"), &attributes(&m)).unwrap();
        assert_eq!(back, m);
        assert_eq!(m.to_json()["spacing"][0].to_string(), "0.1");
    }

    #[test]
    fn hex_masks_round_trip_and_put_bin_0_last() {
        let mut m = BinMask::default();
        m.set(0);
        m.set(255);
        m.set(64);
        let s = mask_to_hex(&m);
        assert_eq!(s.len(), 64);
        assert!(s.starts_with('8') && s.ends_with('1'));
        assert_eq!(mask_from_hex(&s), Some(m));
        assert_eq!(mask_from_hex(&s[1..]), None);
        assert_eq!(mask_from_hex(&format!("{}g", &s[1..])), None);
    }

    /// Each broken field gives an error naming it.
    #[test]
    fn broken_fields_are_named() {
        type Break = fn(&mut Value);
        let cases: [(&str, Break); 10] = [
            ("sortfirst.spacing", |v| v["spacing"] = json!([1.0, 0.0, 1.0])),
            ("sortfirst.spacing", |v| {
                v.as_object_mut().unwrap().remove("spacing");
            }),
            ("sortfirst.format_version", |v| v["format_version"] = json!(2)),
            ("sortfirst.scalar_type", |v| v["scalar_type"] = json!("u32")),
            ("sortfirst.value_scale.slope", |v| v["value_scale"]["slope"] = json!("one")),
            ("sortfirst.value_range", |v| v["value_range"] = json!([3.0, 1.0])),
            ("sortfirst.bricks.counts", |v| v["bricks"]["counts"] = json!([1, 1, 1])),
            ("sortfirst.bricks.bins", |v| {
                v["bricks"]["bins"].as_array_mut().unwrap().pop();
            }),
            ("sortfirst.bricks.bins[2]", |v| v["bricks"]["bins"][2] = json!("xyz")),
            ("sortfirst.bricks.ranges[1]", |v| v["bricks"]["ranges"][1] = json!([-100.0, 0.0])),
        ];
        for (field, break_it) in cases {
            let mut v = sample().to_json();
            break_it(&mut v);
            let mut a = Map::new();
            a.insert(ATTRIBUTE.into(), v);
            match StoreMetadata::from_json(Path::new("x.zarr"), &a) {
                Err(StoreError::Metadata { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: expected a metadata error, got {other:?}"),
            }
        }
        let err = StoreMetadata::from_json(Path::new("x.zarr"), &Map::new()).unwrap_err();
        assert!(err.to_string().contains("`sortfirst`"), "{err}");
    }

    #[test]
    fn bins_of_a_range_span_its_end_bins() {
        let mapping = BinMapping { min: 0.0, max: 255.0 };
        let m = bins_of_range([10.0, 20.0], &mapping);
        assert_eq!(m.count(), 11);
        assert!(m.contains(10) && m.contains(20));
        let flat = BinMapping { min: 5.0, max: 5.0 };
        assert_eq!(bins_of_range([5.0, 5.0], &flat).count(), 1);
    }
}
