//! [`Partition`]: the two-level mesh of screen regions, one per render unit (paper §4.3, Fig. 5c).

use crate::mesh::{assert_valid_shape, cumulative, equal_parts};
use crate::split_lines::uniform_bounds;
use crate::wire::{DecodeError, Reader, Writer, TAG_BYTES, TAG_PARTITION, U32_BYTES};
use serde::{Deserialize, Serialize};
use sortfirst_composite::Rect;
use thiserror::Error;

/// Why a set of split lines is not a partition.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
pub enum PartitionError {
    #[error("screen {width}x{height} must be at least 1x1 and at most u32::MAX on a side")]
    BadScreen { width: usize, height: usize },
    #[error("horizontal split lines {bounds:?} must run 0 ≤ … ≤ {height} with at least one band")]
    BadRowBounds { bounds: Vec<usize>, height: usize },
    #[error("{n_rows} bands but vertical split lines for {n_col_rows}")]
    RowCountMismatch { n_rows: usize, n_col_rows: usize },
    #[error("vertical split lines {bounds:?} of band {row} must run 0 ≤ … ≤ {width} with at least one unit")]
    BadColumnBounds { row: usize, bounds: Vec<usize>, width: usize },
}

/// A screen of `width` × `height` pixels cut by horizontal split lines into bands (rows), and
/// each band cut by its own vertical split lines into regions (a ragged 2-D array): the
/// two-level hierarchy of §4.3.
///
/// Unit `u` renders the `u`-th region in row-major order (bands top to bottom, regions left to
/// right). Split lines are monotone and never cross, so **every pixel belongs to exactly one
/// unit**. A region may be empty (two equal split lines): [`Partition::uniform`] makes one only
/// when a band has fewer pixel columns than units or the screen fewer pixel rows than bands;
/// the cost balancer only when a band has fewer grid cells than units or one grid row/column
/// holds about a unit's whole share of the cost (see `cost_partition_full`); the performance
/// balancer only when the screen is too small.
///
/// Serialises (serde) as its split lines, for logs; deserialising validates them. For sending
/// between units there is a compact [`Partition::to_bytes`].
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "PartitionLines")]
pub struct Partition {
    width: usize,
    height: usize,
    /// `y` of the horizontal split lines: `0 = row_bounds[0] ≤ … ≤ row_bounds[R] = height`.
    row_bounds: Vec<usize>,
    /// Per band, `x` of its vertical split lines: `0 ≤ … ≤ width`, `shape[r] + 1` of them.
    col_bounds: Vec<Vec<usize>>,
}

/// The unvalidated form a [`Partition`] is deserialised from.
#[derive(Deserialize)]
struct PartitionLines {
    width: usize,
    height: usize,
    row_bounds: Vec<usize>,
    col_bounds: Vec<Vec<usize>>,
}

impl TryFrom<PartitionLines> for Partition {
    type Error = PartitionError;

    fn try_from(l: PartitionLines) -> Result<Self, PartitionError> {
        Partition::from_bounds(l.width, l.height, l.row_bounds, l.col_bounds)
    }
}

/// Checks that `bounds` run from 0 to `end`, non-decreasing, with at least one part.
fn is_split(bounds: &[usize], end: usize) -> bool {
    bounds.len() >= 2 && bounds[0] == 0 && bounds[bounds.len() - 1] == end && bounds.windows(2).all(|p| p[0] <= p[1])
}

impl Partition {
    /// The partition with the given split lines: `row_bounds` (`R + 1` values of `y`, from 0 to
    /// `height`) and, per band, its vertical lines (`shape[r] + 1` values of `x`, from 0 to
    /// `width`). All non-decreasing.
    pub fn from_bounds(
        width: usize,
        height: usize,
        row_bounds: Vec<usize>,
        col_bounds: Vec<Vec<usize>>,
    ) -> Result<Self, PartitionError> {
        let fits = |v: usize| (1..=u32::MAX as usize).contains(&v);
        if !fits(width) || !fits(height) {
            return Err(PartitionError::BadScreen { width, height });
        }
        if !is_split(&row_bounds, height) {
            return Err(PartitionError::BadRowBounds { bounds: row_bounds, height });
        }
        if col_bounds.len() != row_bounds.len() - 1 {
            return Err(PartitionError::RowCountMismatch {
                n_rows: row_bounds.len() - 1,
                n_col_rows: col_bounds.len(),
            });
        }
        if let Some(row) = col_bounds.iter().position(|c| !is_split(c, width)) {
            return Err(PartitionError::BadColumnBounds { row, bounds: col_bounds[row].clone(), width });
        }
        Ok(Self { width, height, row_bounds, col_bounds })
    }

    /// For split lines the balancers computed (valid by construction).
    pub(crate) fn from_valid_bounds(
        width: usize,
        height: usize,
        row_bounds: Vec<usize>,
        col_bounds: Vec<Vec<usize>>,
    ) -> Self {
        let p = Self::from_bounds(width, height, row_bounds, col_bounds);
        p.expect("balancers produce valid split lines")
    }

    /// The static split: bands with pixel rows in proportion to their unit counts, and equal
    /// pixel columns within each band (split lines at the nearest pixel, halves rounded down,
    /// moved by as little as needed to keep regions non-empty). Every region is non-empty when
    /// `height ≥ shape.len()` and `width ≥ max(shape)` ([`crate::mesh_shape`] guarantees both
    /// when the screen has at least `N` pixels).
    ///
    /// # Panics
    /// If the screen is empty or larger than `u32::MAX` on a side, or `shape` has no band or a
    /// band of no units.
    pub fn uniform(width: usize, height: usize, shape: &[usize]) -> Self {
        assert_valid_shape(shape);
        let row_bounds = uniform_bounds(height, &cumulative(shape));
        let col_bounds = shape.iter().map(|&n| uniform_bounds(width, &equal_parts(n))).collect();
        Self::from_bounds(width, height, row_bounds, col_bounds).expect("a screen of at least 1x1 pixel")
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn n_units(&self) -> usize {
        self.col_bounds.iter().map(|c| c.len() - 1).sum()
    }

    pub fn n_rows(&self) -> usize {
        self.col_bounds.len()
    }

    /// Units per band, top to bottom.
    pub fn shape(&self) -> Vec<usize> {
        self.col_bounds.iter().map(|c| c.len() - 1).collect()
    }

    /// The horizontal split lines (`y`), from 0 to `height`.
    pub fn row_bounds(&self) -> &[usize] {
        &self.row_bounds
    }

    /// The vertical split lines (`x`) of band `row`, from 0 to `width`.
    pub fn col_bounds(&self, row: usize) -> &[usize] {
        &self.col_bounds[row]
    }

    /// The region of unit `unit`.
    ///
    /// # Panics
    /// If `unit ≥ n_units()`.
    pub fn region(&self, unit: usize) -> Rect {
        let mut first = 0;
        for (row, cols) in self.col_bounds.iter().enumerate() {
            let n = cols.len() - 1;
            if unit < first + n {
                return self.rect(row, unit - first);
            }
            first += n;
        }
        panic!("unit {unit} out of range: the partition has {first} units");
    }

    fn rect(&self, row: usize, col: usize) -> Rect {
        let (y0, y1) = (self.row_bounds[row], self.row_bounds[row + 1]);
        let (x0, x1) = (self.col_bounds[row][col], self.col_bounds[row][col + 1]);
        Rect::new(x0, y0, x1 - x0, y1 - y0)
    }

    /// Every unit's region, in unit order.
    pub fn regions(&self) -> Vec<Rect> {
        (0..self.n_rows())
            .flat_map(|row| (0..self.col_bounds[row].len() - 1).map(move |col| self.rect(row, col)))
            .collect()
    }

    /// The unit whose region holds pixel `(x, y)`; `None` outside the screen.
    pub fn unit_at(&self, x: usize, y: usize) -> Option<usize> {
        if x >= self.width || y >= self.height {
            return None;
        }
        // The last line at or above/left of the pixel starts its (non-empty) band/region.
        let row = self.row_bounds.partition_point(|&b| b <= y) - 1;
        let col = self.col_bounds[row].partition_point(|&b| b <= x) - 1;
        Some(self.col_bounds[..row].iter().map(|c| c.len() - 1).sum::<usize>() + col)
    }

    /// Bytes of [`Partition::to_bytes`].
    pub fn n_bytes(&self) -> usize {
        let lines: usize = self.row_bounds.len() + self.col_bounds.iter().map(|c| 1 + c.len()).sum::<usize>();
        TAG_BYTES + U32_BYTES * (3 + lines)
    }

    /// Little endian: tag, `width`, `height`, `R` (`u32`), the `R + 1` horizontal lines, then per
    /// band its unit count and its vertical lines (all `u32`).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Writer::new(TAG_PARTITION, self.n_bytes());
        w.u32s(&[self.width, self.height, self.n_rows()]);
        w.u32s(&self.row_bounds);
        for cols in &self.col_bounds {
            w.u32(cols.len() - 1);
            w.u32s(cols);
        }
        w.finish()
    }

    /// Decodes [`Partition::to_bytes`], validating the split lines.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, DecodeError> {
        let mut r = Reader::new(bytes, TAG_PARTITION)?;
        let (width, height, n_rows) = (r.u32("width")?, r.u32("height")?, r.u32("band count")?);
        let row_bounds = r.u32s(n_rows.saturating_add(1), "horizontal split lines")?;
        let mut col_bounds = Vec::new();
        for _ in 0..n_rows {
            let n = r.u32("units in a band")?;
            col_bounds.push(r.u32s(n.saturating_add(1), "vertical split lines")?);
        }
        r.finish()?;
        Ok(Self::from_bounds(width, height, row_bounds, col_bounds)?)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::mesh::mesh_shape;
    use proptest::prelude::*;

    /// Asserts that the regions of `p` cover every pixel exactly once and agree with `unit_at`.
    pub(crate) fn assert_covers_screen(p: &Partition) {
        let (w, h) = (p.width(), p.height());
        let mut owner = vec![usize::MAX; w * h];
        for (u, r) in p.regions().iter().enumerate() {
            assert!(r.x0 + r.width <= w && r.y0 + r.height <= h, "region {r:?} leaves the {w}x{h} screen");
            for y in r.y0..r.y0 + r.height {
                for x in r.x0..r.x0 + r.width {
                    assert_eq!(owner[y * w + x], usize::MAX, "pixel ({x}, {y}) in two regions");
                    owner[y * w + x] = u;
                }
            }
        }
        for y in 0..h {
            for x in 0..w {
                assert_eq!(p.unit_at(x, y), Some(owner[y * w + x]), "pixel ({x}, {y})");
            }
        }
        assert_eq!(p.unit_at(w, 0), None);
        assert_eq!(p.unit_at(0, h), None);
    }

    /// A random partition of a random screen: random shape, random split lines.
    pub(crate) fn arb_partition() -> impl Strategy<Value = Partition> {
        (1usize..300, 1usize..300, prop::collection::vec(1usize..8, 1..6))
            .prop_flat_map(|(w, h, shape)| {
                let rows = prop::collection::vec(0..=h, shape.len() - 1);
                let cols: Vec<_> = shape.iter().map(|&n| prop::collection::vec(0..=w, n - 1)).collect();
                (Just(w), Just(h), rows, cols)
            })
            .prop_map(|(w, h, rows, cols)| {
                let lines = |mut inner: Vec<usize>, end: usize| {
                    inner.sort_unstable();
                    std::iter::once(0).chain(inner).chain(std::iter::once(end)).collect::<Vec<_>>()
                };
                let cols = cols.into_iter().map(|c| lines(c, w)).collect();
                Partition::from_bounds(w, h, lines(rows, h), cols).unwrap()
            })
    }

    #[test]
    fn five_units_like_fig5() {
        let p = Partition::uniform(10, 4, &[2, 3]);
        assert_eq!(p.row_bounds(), &[0, 2, 4]); // 4 · 2/5 = 1.6 → 2
        assert_eq!(p.col_bounds(0), &[0, 5, 10]);
        assert_eq!(p.col_bounds(1), &[0, 3, 7, 10]);
        assert_eq!(p.region(3), Rect::new(3, 2, 4, 2));
        assert_eq!(p.unit_at(9, 3), Some(4));
        assert_eq!(p.shape(), vec![2, 3]);
        assert_eq!(p.n_units(), 5);
        assert_covers_screen(&p);
    }

    #[test]
    fn tall_narrow_screens_keep_regions() {
        for (w, h, n) in [(2, 20, 39), (1, 7, 7), (3, 5, 14), (300, 2, 450)] {
            let p = Partition::uniform(w, h, &mesh_shape(n, w, h));
            assert!(p.regions().iter().all(|r| !r.is_empty()), "{p:?}");
            assert_covers_screen(&p);
        }
    }

    #[test]
    fn rejects_bad_lines() {
        assert!(matches!(
            Partition::from_bounds(0, 4, vec![0, 4], vec![vec![0, 0]]),
            Err(PartitionError::BadScreen { .. })
        ));
        assert!(matches!(
            Partition::from_bounds(4, 4, vec![0, 3], vec![vec![0, 4]]),
            Err(PartitionError::BadRowBounds { .. })
        ));
        assert!(matches!(
            Partition::from_bounds(4, 4, vec![0, 4], vec![]),
            Err(PartitionError::RowCountMismatch { .. })
        ));
        let crossing = vec![vec![0, 3, 2, 4]];
        assert!(matches!(
            Partition::from_bounds(4, 4, vec![0, 4], crossing),
            Err(PartitionError::BadColumnBounds { .. })
        ));
    }

    #[test]
    fn serde_round_trip_validates() {
        let p = Partition::uniform(33, 17, &[2, 3]);
        let json = serde_json::to_string(&p).unwrap();
        assert_eq!(serde_json::from_str::<Partition>(&json).unwrap(), p);
        let bad = r#"{"width":4,"height":4,"row_bounds":[0,5],"col_bounds":[[0,4]]}"#;
        assert!(serde_json::from_str::<Partition>(bad).is_err());
    }

    #[test]
    fn bytes_round_trip_and_truncation() {
        let p = Partition::uniform(1920, 1080, &[5, 5, 6]);
        let bytes = p.to_bytes();
        assert_eq!(bytes.len(), p.n_bytes());
        assert_eq!(Partition::from_bytes(&bytes).unwrap(), p);
        for n in 0..bytes.len() {
            assert!(Partition::from_bytes(&bytes[..n]).is_err(), "{n} bytes");
        }
        let mut long = bytes.clone();
        long.push(0);
        assert_eq!(Partition::from_bytes(&long), Err(DecodeError::TrailingBytes { extra: 1 }));
        let mut garbage = bytes;
        garbage[1..5].copy_from_slice(&u32::MAX.to_le_bytes()); // absurd width
        assert!(Partition::from_bytes(&garbage).is_err());
    }

    proptest! {
        #[test]
        fn uniform_covers_every_pixel_once(w in 1usize..300, h in 1usize..300, n in 1usize..40) {
            let shape = mesh_shape(n, w, h);
            let p = Partition::uniform(w, h, &shape);
            prop_assert_eq!(&p.shape(), &shape);
            assert_covers_screen(&p);
            if n <= w * h {
                prop_assert!(p.regions().iter().all(|r| !r.is_empty()), "{:?}", p);
            }
            // Equal pixel counts: every band height and region width within one pixel of its share
            // (no line needed moving to keep a region non-empty when the screen has room).
            if h >= n {
                for (r, b) in p.row_bounds().windows(2).enumerate() {
                    prop_assert!(((b[1] - b[0]) * n).abs_diff(h * shape[r]) <= n, "band {} of {:?}", r, p);
                }
            }
            for (r, &units) in shape.iter().enumerate() {
                if w >= units {
                    for c in p.col_bounds(r).windows(2) {
                        prop_assert!(((c[1] - c[0]) * units).abs_diff(w) <= units, "band {} of {:?}", r, p);
                    }
                }
            }
        }

        #[test]
        fn small_screens_keep_regions_when_they_can(w in 1usize..12, h in 1usize..12, n in 1usize..40) {
            let p = Partition::uniform(w, h, &mesh_shape(n, w, h));
            assert_covers_screen(&p);
            prop_assert_eq!(p.regions().iter().all(|r| !r.is_empty()), n <= w * h);
        }

        #[test]
        fn random_partitions_cover_and_round_trip(p in arb_partition()) {
            assert_covers_screen(&p);
            prop_assert_eq!(Partition::from_bytes(&p.to_bytes()).unwrap(), p);
        }
    }
}
