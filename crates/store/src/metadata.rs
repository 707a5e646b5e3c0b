//! The sortfirst metadata of a store: the `"sortfirst"` object in the attributes of each level's
//! Zarr array (from version 4, the arrays `0`, `1`, … of a multiscale store, each level with
//! its own header and masks; before, the store's one array).
//!
//! ```json
//! "sortfirst": {
//!   "format_version": 2,
//!   "dims": [nx, ny, nz],            // x fastest, as everywhere in sortfirst (the Zarr shape is [nz, ny, nx])
//!   "scalar_type": "u16",            // u8, u16, i16, f32 (the Zarr data type says the same)
//!   "spacing": [sx, sy, sz],
//!   "origin": [ox, oy, oz],
//!   "value_scale": {"slope": 1.0, "intercept": 0.0},   // data = slope * stored + intercept
//!   "affine": [[..4], [..4], [..4], [0, 0, 0, 1]],   // version 3, optional: index to world (RAS)
//!   "value_range": [min, max],       // stored minimum and maximum of the whole level
//!   "brick_size": 32,                // cells per brick and samples per chunk along each axis
//!   "ghost": 1,                      // ghost layers stored around each brick's owned range
//!   "n_bins": 256,                   // bins over value_range of the bin masks
//!   "bricks": {
//!     "counts": [cx, cy, cz],        // bricks per axis (sortfirst_volume::BrickGrid)
//!     "bins": ["<64 hex digits>", ...],   // per brick, x fastest
//!     "ranges": [[min, max], ...]    // per brick: stored min and max over its stored region
//!   },
//!   "checksum": "sha256:<64 hex digits>"   // version 2: of every field above (see below)
//! }
//! ```
//!
//! A bin mask is written as the 256-bit number whose bit `b` is bin `b`, in 64 hex digits, most
//! significant first: in Python `int(s, 16) >> b & 1`. Bricks are numbered as
//! [`BrickGrid::index`] numbers them (x fastest). Everything a renderer needs to cull bricks is
//! here, so a render unit opens the store, culls by masks and reads only the bricks it needs.
//!
//! Reading checks every field and names the first one at fault; a store whose metadata does not
//! pass is never opened. Beyond each field's type and range, the fields must agree with each
//! other, as convert writes them: every brick's mask is exactly the bins its range spans
//! ([`BinMapping::bins_spanning`]: what its cells span, so a streaming convert needs only each
//! brick's range), and `value_range` is the union of the bricks' ranges. A store with zeroed
//! masks, the edit that would silently cull every brick and render black, fails here.
//!
//! **Checksum.** Version 2 adds `checksum`, the SHA-256 of the parsed fields in a canonical
//! byte order, so an edit that keeps the fields consistent with each other (a brick's range
//! and mask both narrowed) is refused too, as are edits of the header (spacing, value scale).
//! The bytes are hashed from the parsed values, not the JSON text, so a tool that rewrites
//! `zarr.json` (reformats it, adds its own attributes) keeps the checksum valid. In order,
//! integers as u64 and floats as their IEEE bits (f32 as u32, f64 as u64), all little endian:
//! `format_version`, `dims` (3), the byte length of `scalar_type` then its UTF-8 bytes,
//! `spacing` (3 f32), `origin` (3 f32), `value_scale.slope` and `.intercept` (f64),
//! `value_range` (2 f32), `brick_size`, `ghost`, `n_bins`, `bricks.counts` (3), the number of
//! bricks, then per brick its mask as 4 u64 words (bin `64w + i` is bit `i` of word `w`, word 0
//! first) and its range (2 f32); from version 3, then 0 (no affine), or 1 and the affine's 16
//! entries (f64, row by row). In Python: `struct.pack("<Q", v)`, `struct.pack("<f", x)`,
//! `struct.pack("<d", x)`, `hashlib.sha256(...)`.
//!
//! **Affine.** Version 3 adds `affine`, the volume's index-to-world map in RAS as nibabel's
//! `img.affine` rows ([`VolumeHeader::affine`]), absent when the volume had none; the store's
//! grid (`spacing`, `origin`) is unchanged by it. Versions 1 and 2 (written before it) open
//! with no affine.
//!
//! **Levels.** Version 4 is the multiscale store: the same fields per level array (a coarser
//! level's header has its own dims, spacing, origin and affine, and `value_range` is its own),
//! the root group holding `{"format_version": 4, "levels": n}` beside the OME-Zarr metadata.
//! The fields and the checksum's bytes are those of version 3. A version-4 level is only read
//! in a multiscale store, an older version only as a store's one array.
//!
//! Version 1 stores (written before the checksum) still open: their fields are checked as above
//! but nothing proves a consistent edit absent, so for them the check that every brick read
//! ([`crate::BrickStore::read_brick`]) takes only bins its mask holds is what catches a wrong
//! mask, for the bricks that are read (a brick culled by a wrong mask is never read; re-running
//! convert writes version 2). Stores of both versions are checked on read.

use crate::error::StoreError;
use serde_json::{json, Map, Value};
use sha2::{Digest, Sha256};
use sortfirst_volume::bricks::{BinMapping, ValueRange, DEFAULT_GHOST};
use sortfirst_volume::volume::MAX_DIM;
use sortfirst_volume::{Affine, BinMask, BrickGrid, ScalarType, ValueScale, VolumeError, VolumeHeader, N_BINS};
use std::path::Path;

/// The key of the sortfirst object in the array's attributes.
pub const ATTRIBUTE: &str = "sortfirst";

/// The version of the layout this crate writes: 4, the multiscale store whose levels carry
/// version 3's fields (the affine when there is one, a checksum of the attributes). It reads
/// this version and the single-array versions 3, 2 (no affine) and 1 (no affine, no checksum);
/// a store of another version is refused, so a future layout is never misread.
pub const FORMAT_VERSION: u64 = 4;

/// The first version with the `affine` field.
const AFFINE_VERSION: u64 = 3;

/// The oldest version this crate reads.
pub const OLDEST_FORMAT_VERSION: u64 = 1;

/// What to do about metadata that does not check out, for error messages.
pub(crate) const REPAIR: &str =
    "zarr.json was edited or damaged after convert; re-run `sortfirst convert` from the source volume";

/// What a store knows about its volume and bricks, beyond the Zarr array itself.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct StoreMetadata {
    /// The layout version read ([`FORMAT_VERSION`] when written).
    pub format_version: u64,
    /// Whether the attributes carry a checksum, which matched (every version 2 store does).
    pub checksummed: bool,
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

    /// The `"sortfirst"` attribute value, in the current layout ([`FORMAT_VERSION`], with its
    /// checksum).
    pub fn to_json(&self) -> Value {
        let h = &self.header;
        let grid = self.grid();
        let mut root = json!({
            "format_version": FORMAT_VERSION,
            "checksum": self.checksum(FORMAT_VERSION),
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
        });
        if let Some(a) = &h.affine {
            root["affine"] = json!(a.matrix());
        }
        root
    }

    /// The canonical bytes of the fields (see the module documentation), for `version`.
    fn canonical_bytes(&self, version: u64) -> Vec<u8> {
        let h = &self.header;
        let mut out = Vec::with_capacity(256 + self.bins.len() * 40);
        let u = |v: u64, out: &mut Vec<u8>| out.extend_from_slice(&v.to_le_bytes());
        let f = |x: f32, out: &mut Vec<u8>| out.extend_from_slice(&x.to_bits().to_le_bytes());
        u(version, &mut out);
        h.dims.iter().for_each(|&d| u(d as u64, &mut out));
        let name = h.scalar_type.name().as_bytes();
        u(name.len() as u64, &mut out);
        out.extend_from_slice(name);
        h.spacing.iter().chain(&h.origin).for_each(|&x| f(x, &mut out));
        u(h.value_scale.slope.to_bits(), &mut out);
        u(h.value_scale.inter.to_bits(), &mut out);
        self.value_range.iter().for_each(|&x| f(x, &mut out));
        for v in [self.brick_size, self.ghost, N_BINS] {
            u(v as u64, &mut out);
        }
        let grid = self.grid();
        grid.counts().iter().for_each(|&c| u(c as u64, &mut out));
        u(self.bins.len() as u64, &mut out);
        for (mask, range) in self.bins.iter().zip(&self.ranges) {
            mask.0.iter().for_each(|&w| u(w, &mut out));
            range.iter().for_each(|&x| f(x, &mut out));
        }
        if version >= AFFINE_VERSION {
            match &h.affine {
                None => u(0, &mut out),
                Some(a) => {
                    u(1, &mut out);
                    a.matrix().iter().flatten().for_each(|x| u(x.to_bits(), &mut out));
                }
            }
        }
        out
    }

    /// `sha256:` and the 64 hex digits of the SHA-256 of [`StoreMetadata::canonical_bytes`].
    pub fn checksum(&self, version: u64) -> String {
        let digest = Sha256::digest(self.canonical_bytes(version));
        let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
        format!("sha256:{hex}")
    }

    /// Parses and checks the attributes of the array at `path`: every field present, of the
    /// right type and in range, the per-brick lists as long as the grid has bricks, the fields
    /// consistent with each other (masks exactly the bins of the ranges, `value_range` the
    /// union of the ranges), and the checksum (required from version 2) equal to theirs.
    pub fn from_json(path: &Path, attributes: &Map<String, Value>) -> Result<Self, StoreError> {
        let root = attributes.get(ATTRIBUTE).ok_or_else(|| {
            StoreError::metadata(
                path,
                ATTRIBUTE,
                format!(
                    "missing: this Zarr array is not a sortfirst brick store (it has no brick masks to cull by); \
                     make one from it with `sortfirst convert {} -o NEW.zarr`",
                    path.display()
                ),
            )
        })?;
        let f = Fields { path, prefix: ATTRIBUTE.to_string(), value: root };
        let version = f.u64("format_version")?;
        if !(OLDEST_FORMAT_VERSION..=FORMAT_VERSION).contains(&version) {
            return Err(f.err(
                "format_version",
                format!("version {version}; this build reads versions {OLDEST_FORMAT_VERSION} to {FORMAT_VERSION}"),
            ));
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
        let affine = match root.get("affine") {
            Some(v) if version >= AFFINE_VERSION => Some(affine_of(v).map_err(|m| f.err("affine", m))?),
            _ => None,
        };
        let header = VolumeHeader { dims, spacing, origin, scalar_type, value_scale, affine };
        // The rules every volume file's header passes (spacing range, box within reach).
        header.validate_shape(path, "sortfirst.dims", "sortfirst.spacing").map_err(|e| match e {
            VolumeError::BadField { field, message, .. } if field == "orientation" => f.err("affine", message),
            VolumeError::BadField { field, message, .. } => StoreError::metadata(path, field, message),
            other => StoreError::metadata(path, ATTRIBUTE, other.to_string()),
        })?;
        let checksum = match root.get("checksum") {
            None if version >= 2 => {
                return Err(f.err("checksum", format!("missing (every version {version} store has one); {REPAIR}")))
            }
            None => None,
            Some(v) => Some(v.as_str().ok_or_else(|| f.err("checksum", "expected a string `sha256:...`"))?),
        };
        let meta = Self {
            format_version: version,
            checksummed: checksum.is_some(),
            header,
            value_range,
            brick_size,
            ghost,
            bins,
            ranges,
        };
        meta.check_consistent(&f, &bricks)?;
        if let Some(stored) = checksum {
            let actual = meta.checksum(version);
            if stored != actual {
                return Err(f.err(
                    "checksum",
                    format!("`{stored}` does not match the attributes (their checksum is `{actual}`): {REPAIR}"),
                ));
            }
        }
        Ok(meta)
    }

    /// The checks across fields: the volume's range against the bricks' ranges (first, since
    /// the masks are bins of that range), then each brick's mask against the bins its range
    /// spans.
    fn check_consistent(&self, f: &Fields, bricks: &Fields) -> Result<(), StoreError> {
        let union =
            self.ranges.iter().fold([f32::INFINITY, f32::NEG_INFINITY], |a, r| [a[0].min(r[0]), a[1].max(r[1])]);
        if union != self.value_range {
            return Err(f.err(
                "value_range",
                format!(
                    "{:?}, but the bricks' ranges (bricks.ranges) span {union:?}, and every sample lies in some brick: {REPAIR}",
                    self.value_range
                ),
            ));
        }
        let mapping = self.mapping();
        for (b, (mask, range)) in self.bins.iter().zip(&self.ranges).enumerate() {
            let want = mapping.bins_spanning(*range);
            if *mask != want {
                let (lo, hi) = (mapping.bin(range[0]), mapping.bin(range[1]));
                let missing = describe_bins(&BinMask(std::array::from_fn(|w| want.0[w] & !mask.0[w])));
                let extra = describe_bins(&BinMask(std::array::from_fn(|w| mask.0[w] & !want.0[w])));
                return Err(bricks.err(
                    &format!("bins[{b}]"),
                    format!(
                        "holds {} bins, but the brick's range {range:?} (bricks.ranges[{b}]) spans bins {lo}..={hi} \
                         (missing: {missing}; extra: {extra}); culling by it would be wrong: {REPAIR}",
                        mask.count()
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The bins of a mask as a short list of runs (`3..=7, 200`), `none` when empty.
pub(crate) fn describe_bins(m: &BinMask) -> String {
    let mut runs: Vec<String> = Vec::new();
    let mut b = 0;
    while b < N_BINS {
        if !m.contains(b) {
            b += 1;
            continue;
        }
        let start = b;
        while b + 1 < N_BINS && m.contains(b + 1) {
            b += 1;
        }
        runs.push(if start == b { format!("{b}") } else { format!("{start}..={b}") });
        b += 1;
    }
    match runs.len() {
        0 => "none".into(),
        n if n > 6 => format!("{} and {} more runs", runs[..6].join(", "), n - 6),
        _ => runs.join(", "),
    }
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

/// The affine of four rows of four finite numbers, the last `[0, 0, 0, 1]` (its usability is
/// checked with the rest of the header).
fn affine_of(v: &Value) -> Result<Affine, String> {
    const EXPECTED: &str = "expected 4 rows of 4 finite numbers (index to world, RAS), the last [0, 0, 0, 1]";
    let rows = v.as_array().filter(|a| a.len() == 4).ok_or(EXPECTED)?;
    let mut m = [[0.0; 4]; 4];
    for (row, value) in m.iter_mut().zip(rows) {
        let a = value.as_array().filter(|a| a.len() == 4).ok_or(EXPECTED)?;
        for (x, v) in row.iter_mut().zip(a) {
            *x = v.as_f64().filter(|x| x.is_finite()).ok_or(EXPECTED)?;
        }
    }
    if m[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err(format!("the last row is {:?}; {EXPECTED}", m[3]));
    }
    Ok(Affine {
        linear: std::array::from_fn(|r| [m[r][0], m[r][1], m[r][2]]),
        translation: [m[0][3], m[1][3], m[2][3]],
    })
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
            affine: None,
        };
        let grid = BrickGrid::new(header.dims, 2, 1).unwrap();
        let n = grid.n_bricks();
        // Ranges of different widths; brick 0 holds the minimum, the last brick the maximum.
        let ranges: Vec<ValueRange> = (0..n).map(|b| [-10.0 + b as f32, 3.0 + 2.0 * b as f32]).collect();
        let value_range = [-10.0, ranges[n - 1][1]];
        let mapping = BinMapping { min: value_range[0], max: value_range[1] };
        let bins = ranges.iter().map(|r| mapping.bins_spanning(*r)).collect();
        StoreMetadata {
            format_version: FORMAT_VERSION,
            checksummed: true,
            header,
            value_range,
            brick_size: 2,
            ghost: 1,
            bins,
            ranges,
        }
    }

    fn parse(v: Value) -> Result<StoreMetadata, StoreError> {
        let mut a = Map::new();
        a.insert(ATTRIBUTE.into(), v);
        StoreMetadata::from_json(Path::new("x.zarr"), &a)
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
        // With an affine (rotated 90° about z, mirrored in z): kept exactly, in the checksum.
        let affine =
            Affine { linear: [[0.0, -0.5, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, -2.0]], translation: [7.5, -3.0, 1e-3] };
        let mut m = sample();
        m.header.affine = Some(affine);
        let v = m.to_json();
        assert_eq!(v["affine"][3], json!([0.0, 0.0, 0.0, 1.0]));
        assert_eq!(parse(v).unwrap(), m);
        assert_ne!(m.checksum(FORMAT_VERSION), sample().checksum(FORMAT_VERSION));
        assert_eq!(m.to_json()["spacing"][0].to_string(), "0.1");
        assert!(m.to_json()["checksum"].as_str().unwrap().starts_with("sha256:"));
    }

    /// The checksum covers the parsed values, not the text: reformatted JSON and attributes of
    /// other tools keep it valid.
    #[test]
    fn the_checksum_survives_a_rewrite_of_the_json() {
        let mut v = sample().to_json();
        // 0.10000000149011612: another text than `0.1`, the same f32.
        v["spacing"][0] = json!(0.1f32 as f64);
        v["added_by_another_tool"] = json!({"note": 1});
        let pretty: Value = serde_json::from_str(&serde_json::to_string_pretty(&v).unwrap()).unwrap();
        assert_eq!(parse(pretty).unwrap(), sample());
    }

    /// A version 2 store (written before the affine) opens with none, its checksum computed
    /// without one.
    #[test]
    fn version_2_opens_without_an_affine() {
        let mut v = sample().to_json();
        v["format_version"] = json!(2);
        v["checksum"] = json!(sample().checksum(2));
        let m = parse(v).unwrap();
        assert_eq!((m.format_version, m.header.affine), (2, None));
        assert_eq!(m.header, sample().header);
    }

    /// A version 1 store (no checksum) opens when its fields agree; one with a checksum of the
    /// wrong version does not.
    #[test]
    fn version_1_opens_without_a_checksum() {
        let mut v = sample().to_json();
        v["format_version"] = json!(1);
        let with_v2_sum = v.clone();
        v.as_object_mut().unwrap().remove("checksum");
        let m = parse(v).unwrap();
        assert_eq!((m.format_version, m.checksummed), (1, false));
        assert!(matches!(parse(with_v2_sum), Err(StoreError::Metadata { field, .. }) if field == "sortfirst.checksum"));
    }

    #[test]
    fn bins_are_described_as_runs() {
        let mut m = BinMask::default();
        assert_eq!(describe_bins(&m), "none");
        m.set_range(3, 7);
        m.set(200);
        assert_eq!(describe_bins(&m), "3..=7, 200");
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
        let cases: [(&str, Break); 19] = [
            ("sortfirst.affine", |v| v["affine"] = json!([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]])),
            ("sortfirst.affine", |v| v["affine"] = json!([[1, 0, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])),
            // An edit of the affine, consistent in itself.
            ("sortfirst.checksum", |v| v["affine"] = json!([[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])),
            ("sortfirst.spacing", |v| v["spacing"] = json!([1.0, 0.0, 1.0])),
            ("sortfirst.spacing", |v| {
                v.as_object_mut().unwrap().remove("spacing");
            }),
            ("sortfirst.format_version", |v| v["format_version"] = json!(5)),
            ("sortfirst.format_version", |v| v["format_version"] = json!(0)),
            // Consistent with each other but not with the checksum.
            ("sortfirst.checksum", |v| v["spacing"][1] = json!(0.25)),
            ("sortfirst.checksum", |v| {
                v["bricks"]["ranges"][2] = v["bricks"]["ranges"][1].clone();
                v["bricks"]["bins"][2] = v["bricks"]["bins"][1].clone();
            }),
            ("sortfirst.checksum", |v| {
                v.as_object_mut().unwrap().remove("checksum");
            }),
            // Zeroed masks: the edit that rendered black.
            ("sortfirst.bricks.bins[0]", |v| {
                for m in v["bricks"]["bins"].as_array_mut().unwrap() {
                    *m = json!("0".repeat(64));
                }
            }),
            ("sortfirst.value_range", |v| v["value_range"][0] = json!(-20.0)),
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
            match parse(v) {
                Err(StoreError::Metadata { field: f, message, .. }) => {
                    assert_eq!(f, field, "{message}");
                    if f == "sortfirst.checksum" || f.starts_with("sortfirst.bricks.bins[0") {
                        assert!(message.contains("re-run `sortfirst convert`"), "{message}");
                    }
                }
                other => panic!("{field}: expected a metadata error, got {other:?}"),
            }
        }
        let err = StoreMetadata::from_json(Path::new("x.zarr"), &Map::new()).unwrap_err();
        assert!(err.to_string().contains("`sortfirst`"), "{err}");
    }

    #[test]
    fn bins_of_a_range_span_its_end_bins() {
        let mapping = BinMapping { min: 0.0, max: 255.0 };
        let m = mapping.bins_spanning([10.0, 20.0]);
        assert_eq!(m.count(), 11);
        assert!(m.contains(10) && m.contains(20));
        let flat = BinMapping { min: 5.0, max: 5.0 };
        assert_eq!(flat.bins_spanning([5.0, 5.0]).count(), 1);
    }
}
