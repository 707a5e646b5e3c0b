//! The cost-based partition (paper §4.3, the authors’ earlier method, ref. \[1\]), computed from
//! the summed-area table of the whole cost grid; [`crate::staged`] computes the same partition in
//! two stages.

use crate::cost_grid::{CostGrid, GridDims};
use crate::mesh::{assert_valid_shape, cumulative, equal_parts};
use crate::partition::Partition;
use crate::sat::Sat;
use crate::split_lines::place_by_prefix;
use crate::wire::{DecodeError, Reader, Writer, TAG_BYTES, TAG_ROW_SPLITS, U32_BYTES};

/// The horizontal split lines of a cost partition, in cost-grid rows: `R + 1` boundaries from 0
/// to `gh`. The outcome of stage 1 (Fig. 5a), which every unit needs for stage 2.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct RowSplits {
    bounds: Vec<usize>,
}

impl RowSplits {
    /// The lines for the cumulative row costs `row_prefix` (`gh + 1` entries): band `r` gets
    /// `shape[r] / N` of the total, each line at the grid boundary whose prefix is closest to its
    /// target (ties as in [`cost_partition_full`]).
    pub(crate) fn from_row_prefix(row_prefix: &[u64], shape: &[usize]) -> Self {
        Self { bounds: place_by_prefix(row_prefix, &cumulative(shape)) }
    }

    /// The boundaries in grid rows, from 0 to `gh`.
    pub fn bounds(&self) -> &[usize] {
        &self.bounds
    }

    pub fn n_bands(&self) -> usize {
        self.bounds.len() - 1
    }

    /// Whether these lines fit a grid and a shape: one band per shape entry, from 0 to `gh`,
    /// non-decreasing.
    pub fn fits(&self, dims: GridDims, shape: &[usize]) -> bool {
        let b = &self.bounds;
        b.len() == shape.len() + 1 && b[0] == 0 && b[b.len() - 1] == dims.gh() && b.windows(2).all(|p| p[0] <= p[1])
    }

    /// Bytes of [`RowSplits::to_bytes`].
    pub fn n_bytes(&self) -> usize {
        TAG_BYTES + U32_BYTES * (1 + self.bounds.len())
    }

    /// Little endian: tag, `R` (`u32`), the `R + 1` boundaries (`u32`). For a root that places
    /// the lines and sends them to the units for stage 2.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Writer::new(TAG_ROW_SPLITS, self.n_bytes());
        w.u32(self.n_bands());
        w.u32s(&self.bounds);
        w.finish()
    }

    /// Decodes [`RowSplits::to_bytes`]; the lines must start at 0 and be non-decreasing (whether
    /// they fit a grid is checked where they are used).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, DecodeError> {
        let mut r = Reader::new(bytes, TAG_ROW_SPLITS)?;
        let n_bands = r.u32("band count")?;
        let bounds = r.u32s(n_bands.saturating_add(1), "horizontal split lines")?;
        r.finish()?;
        if n_bands == 0 || bounds[0] != 0 || bounds.windows(2).any(|p| p[0] > p[1]) {
            return Err(DecodeError::Malformed { what: "horizontal split lines must run from 0, non-decreasing" });
        }
        Ok(Self { bounds })
    }
}

/// The cost-based partition of `grid` for the mesh `shape`, from the summed-area table of the
/// whole grid (the paper's original, unstaged scheme).
///
/// 1. Horizontal lines on grid-row boundaries so that band `r` gets `shape[r] / N` of the total
///    cost; 2. in each band, vertical lines on grid-column boundaries at equal shares of the
///    band's cost. Each line goes to the boundary whose cost prefix is closest to its target, so
///    it misses the target by at most half the cost of the grid row (column) the target falls
///    in; hence a band's (region's) cost differs from its ideal share by at most half the cost
///    of the two rows (columns) its two targets fall in, so by at most the largest grid row
///    (grid column of its band).
///    Ties: lines keep regions non-empty where a closest boundary allows it, then go to the
///    boundary nearest the uniform position, then the smaller one — all-zero costs give the
///    uniform split of the grid. A region is empty only when its band has fewer grid cells than
///    units, or one grid row (column) holds about a unit's whole share of the cost.
///
/// Lines are in pixels on the screen: multiples of `factor`, clamped to the screen.
///
/// # Panics
/// If `shape` has no band or a band of no units.
pub fn cost_partition_full(grid: &CostGrid, shape: &[usize]) -> Partition {
    assert_valid_shape(shape);
    let dims = grid.dims();
    let sat = Sat::new(grid.cells(), grid.gw(), grid.gh());
    let rows = RowSplits::from_row_prefix(&sat.last_column(), shape);
    let band_prefixes: Vec<Vec<u64>> = rows
        .bounds
        .windows(2)
        .map(|b| sat.row(b[1]).iter().zip(sat.row(b[0])).map(|(bottom, top)| bottom - top).collect())
        .collect();
    partition_from_band_prefixes(dims, &rows, shape, &band_prefixes)
}

/// The partition given the horizontal lines and, per band, the cumulative column costs of the
/// band (`gw + 1` entries): vertical lines at equal shares, all converted to pixels.
pub(crate) fn partition_from_band_prefixes(
    dims: GridDims,
    rows: &RowSplits,
    shape: &[usize],
    band_prefixes: &[Vec<u64>],
) -> Partition {
    let row_bounds = rows.bounds.iter().map(|&gy| dims.pixel_y(gy)).collect();
    let col_bounds = band_prefixes
        .iter()
        .zip(shape)
        .map(|(prefix, &n)| place_by_prefix(prefix, &equal_parts(n)).into_iter().map(|gx| dims.pixel_x(gx)).collect())
        .collect();
    Partition::from_valid_bounds(dims.width(), dims.height(), row_bounds, col_bounds)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::mesh::mesh_shape;
    use crate::partition::tests::assert_covers_screen;
    use proptest::prelude::*;

    /// Costs for property tests: random, all zero, or one hot cell on a random background of
    /// zeros; factor 1..=8.
    pub(crate) fn arb_grid() -> impl Strategy<Value = CostGrid> {
        (1usize..300, 1usize..300, 1usize..=8, 0u8..4, any::<u64>()).prop_map(|(w, h, factor, kind, seed)| {
            let dims = GridDims::new(w, h, factor).unwrap();
            let hot = (seed as usize % dims.gw(), (seed >> 32) as usize % dims.gh());
            let mut state = seed | 1;
            let mut next = move || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state >> 40) as f32 / (1u64 << 24) as f32
            };
            CostGrid::from_fn(dims, |x, y| match kind {
                0 => 0.0,
                1 => f32::from(u8::from((x, y) == hot)) * 1000.0,
                2 => next() * 10.0,
                _ => (next() * 4.0).floor().powi(3), // many zeros and equal values: ties
            })
        })
    }

    /// `|prefix[b] − target|` is at most half the cost of the unit of length `target` falls in,
    /// for the target of each line `k` (exact integers: `2·|n·P(b) − T·c_k| ≤ n·cost(cell)`).
    fn assert_lines_within_half_a_cell(prefix: &[u64], bounds: &[usize], cum: &[u64]) {
        let (total, whole) = (*prefix.last().unwrap() as u128, *cum.last().unwrap() as u128);
        for k in 1..bounds.len() - 1 {
            let target = total * cum[k] as u128;
            let miss = (whole * prefix[bounds[k]] as u128).abs_diff(target);
            // The cell j with prefix[j] ≤ target/whole ≤ prefix[j + 1].
            let j = prefix.partition_point(|&p| whole * p as u128 <= target).clamp(1, prefix.len() - 1) - 1;
            let cell = (prefix[j + 1] - prefix[j]) as u128;
            assert!(
                2 * miss <= whole * cell,
                "line {k} at {} misses target by {miss}/{whole}, cell {j} costs {cell}",
                bounds[k]
            );
        }
    }

    #[test]
    fn zero_costs_give_the_uniform_split_at_factor_1() {
        for (w, h, n) in [(37, 23, 5), (1920, 1080, 16), (3, 3, 9), (5, 2, 7)] {
            let shape = mesh_shape(n, w, h);
            let grid = CostGrid::from_fn(GridDims::new(w, h, 1).unwrap(), |_, _| 0.0);
            assert_eq!(cost_partition_full(&grid, &shape), Partition::uniform(w, h, &shape));
        }
    }

    #[test]
    fn balances_a_bright_quadrant() {
        // All the cost in the left half: 4 units in one band share the left half evenly.
        let dims = GridDims::new(64, 16, 4).unwrap();
        let grid = CostGrid::from_fn(dims, |x, _| if x < 8 { 1.0 } else { 0.0 });
        let p = cost_partition_full(&grid, &[4]);
        assert_eq!(p.col_bounds(0), &[0, 8, 16, 24, 64]);
    }

    #[test]
    fn row_splits_bytes() {
        let rows = RowSplits { bounds: vec![0, 3, 3, 9] };
        let bytes = rows.to_bytes();
        assert_eq!(bytes.len(), rows.n_bytes());
        assert_eq!(RowSplits::from_bytes(&bytes).unwrap(), rows);
        for n in 0..bytes.len() {
            assert!(RowSplits::from_bytes(&bytes[..n]).is_err());
        }
        let decreasing = RowSplits { bounds: vec![0, 4, 3] }.to_bytes();
        assert!(matches!(RowSplits::from_bytes(&decreasing), Err(DecodeError::Malformed { .. })));
        assert!(rows.fits(GridDims::new(40, 36, 4).unwrap(), &[1, 2, 1]));
        assert!(!rows.fits(GridDims::new(40, 40, 4).unwrap(), &[1, 2, 1]));
    }

    proptest! {
        #[test]
        fn covers_every_pixel_once(grid in arb_grid(), n in 1usize..40) {
            let shape = mesh_shape(n, grid.width(), grid.height());
            let p = cost_partition_full(&grid, &shape);
            prop_assert_eq!(p.shape(), shape);
            assert_covers_screen(&p);
            let f = grid.factor();
            prop_assert!(p.row_bounds().iter().all(|&y| y % f == 0 || y == grid.height()));
            prop_assert!((0..p.n_rows()).all(|r| p.col_bounds(r).iter().all(|&x| x % f == 0 || x == grid.width())));
        }

        /// What is checked, exactly (integers): every horizontal line's cost prefix misses its
        /// target `total · cum[k] / N` by at most half the cost of the grid row the target falls
        /// in; every vertical line of band `r` misses `band cost · k / shape[r]` by at most half the
        /// cost of the band's grid column the target falls in. Hence a band's cost is within half
        /// the cost of those two grid rows, so within the cost of the largest grid row, of its
        /// ideal share `total · shape[r] / N`; a region's cost likewise within the cost of the
        /// largest grid column of its band of `band cost / shape[r]`. (The rows a band's targets
        /// fall in may lie outside the band, next to it or across cost-free rows.)
        #[test]
        fn lines_within_half_a_grid_row_or_column(grid in arb_grid(), n in 1usize..40) {
            let shape = mesh_shape(n, grid.width(), grid.height());
            let p = cost_partition_full(&grid, &shape);
            let sat = Sat::new(grid.cells(), grid.gw(), grid.gh());
            let f = grid.factor();
            let to_cells = |px: &[usize]| px.iter().map(|&v| v.div_ceil(f)).collect::<Vec<_>>();
            let rows = to_cells(p.row_bounds());
            assert_lines_within_half_a_cell(&sat.last_column(), &rows, &cumulative(&shape));
            let max_row = (0..grid.gh()).map(|y| sat.sum(0, y, grid.gw(), y + 1)).max().unwrap();
            for r in 0..p.n_rows() {
                let band = sat.sum(0, rows[r], grid.gw(), rows[r + 1]) as u128;
                let ideal_times_n = sat.total() as u128 * shape[r] as u128;
                prop_assert!((band * n as u128).abs_diff(ideal_times_n) <= max_row as u128 * n as u128);
                let prefix: Vec<u64> = (0..=grid.gw()).map(|x| sat.sum(0, rows[r], x, rows[r + 1])).collect();
                let cols = to_cells(p.col_bounds(r));
                assert_lines_within_half_a_cell(&prefix, &cols, &equal_parts(shape[r]));
                let max_col = prefix.windows(2).map(|c| c[1] - c[0]).max().unwrap() as u128;
                for c in cols.windows(2) {
                    let region = (prefix[c[1]] - prefix[c[0]]) as u128;
                    prop_assert!((region * shape[r] as u128).abs_diff(band) <= max_col * shape[r] as u128);
                }
            }
        }

        #[test]
        fn hot_cell_gets_a_small_region(w in 64usize..300, h in 64usize..300, seed in any::<u64>()) {
            let dims = GridDims::new(w, h, 4).unwrap();
            let hot = (seed as usize % dims.gw(), (seed >> 32) as usize % dims.gh());
            let grid = CostGrid::from_fn(dims, |x, y| if (x, y) == hot { 100.0 } else { 0.01 });
            let shape = mesh_shape(16, w, h);
            let p = cost_partition_full(&grid, &shape);
            let hot_px = dims.cell_pixels(hot.0, hot.1);
            let unit = p.unit_at(hot_px.x0, hot_px.y0).unwrap();
            let area = p.region(unit).area();
            prop_assert!(area < w * h / 16, "hot unit's region {:?}", p.region(unit));
        }
    }
}
