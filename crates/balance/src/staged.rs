//! The cost-based partition computed in two communication stages (paper §4.3, Fig. 5), so that
//! only a few rows and columns of summed-area tables travel instead of the whole table.
//!
//! Each unit computes the costs of the cells it owns under the **previous** partition
//! ([`GridDims::cells_of`] its region: every cell has one owner) and the [`Sat`] of those cells
//! only. Then, with the caller moving the bytes:
//!
//! 1. **Stage 1** (Fig. 5a): every unit sends [`stage1_payload`] — the last column of its table,
//!    i.e. its cumulative row totals — to the root (or to all units, by an all-gather). The root
//!    calls [`rows_from_stage1`] with all of them (any order) and gets the new horizontal
//!    lines, [`RowSplits`], which it sends to every unit ([`RowSplits::to_bytes`]).
//! 2. **Stage 2** (Fig. 5b): every unit sends [`stage2_payload`] — for each new band its cells
//!    overlap, the table row at the band's bottom boundary clipped to its cells (the row at its
//!    top boundary is the previous band's bottom, or the table's zero row) — so that the band's
//!    column costs within its cells are the difference of two rows. The root calls
//!    [`partition_from_stage2`] and gets the new [`Partition`] (Fig. 5c), which it sends to
//!    every unit ([`Partition::to_bytes`]).
//!
//! With an all-gather in both stages every unit computes the same lines itself and nothing is
//! sent back. The result equals [`crate::cost_partition_full`] **exactly**, for any previous
//! partition, grid and shape: both place the lines from the same integers (the per-row and the
//! per-band, per-column totals of quantised costs, see [`crate::sat`]), and integer sums do not
//! depend on how the previous partition grouped them.

use crate::cost_grid::{CostGrid, GridDims};
use crate::cost_partition::{partition_from_band_prefixes, RowSplits};
use crate::mesh::assert_valid_shape;
use crate::partition::Partition;
use crate::sat::Sat;
use crate::wire::{DecodeError, Reader, Writer, TAG_BYTES, TAG_STAGE1, TAG_STAGE2, U32_BYTES, U64_BYTES};
use sortfirst_composite::Rect;
use thiserror::Error;

/// Why stage payloads cannot be combined (they do not come from one partition of this grid).
#[derive(Clone, Debug, PartialEq, Eq, Error)]
pub enum StageError {
    #[error("payload {payload}: cells outside the {gw}x{gh} cost grid")]
    OutOfGrid { payload: usize, gw: usize, gh: usize },
    #[error("payload {payload}: summed-area entries decrease (a negative cost)")]
    NotMonotone { payload: usize },
    #[error("payload {payload}: no summed-area row at grid row {row}")]
    MissingRow { payload: usize, row: usize },
    #[error("cost sums overflow u64")]
    Overflow,
    #[error("horizontal split lines {bounds:?} do not fit a grid of {gh} rows and a shape of {n_bands} bands")]
    BadRowSplits { bounds: Vec<usize>, gh: usize, n_bands: usize },
}

/// Stage 1 of one unit: the last column of its table, `at(w, y)` for `y ∈ 1..=h` (the zero
/// entry is not sent), and the grid row of its first cell row. Empty for a unit owning no cells.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Stage1 {
    y0: usize,
    column: Vec<u64>,
}

/// Stage 2 of one unit: its cells, and per new band they overlap, the table row at the band's
/// bottom boundary clipped to its cells (`at(x, y)` for `x ∈ 1..=w`), keyed by grid row.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Stage2 {
    cells: Rect,
    rows: Vec<(usize, Vec<u64>)>,
}

fn assert_table_fits(unit_sat: &Sat, cells: Rect) {
    assert!(
        (unit_sat.width(), unit_sat.height()) == (cells.width, cells.height),
        "the unit's table ({}x{}) must cover its cells {cells:?}",
        unit_sat.width(),
        unit_sat.height()
    );
}

/// A unit's stage 1 payload: `unit_sat` is the table of its `cells` (cell coordinates, from
/// [`GridDims::cells_of`] of its current region).
///
/// # Panics
/// If the table's size is not that of `cells`.
pub fn stage1_payload(unit_sat: &Sat, cells: Rect) -> Stage1 {
    assert_table_fits(unit_sat, cells);
    let column = if cells.is_empty() { Vec::new() } else { unit_sat.last_column()[1..].to_vec() };
    Stage1 { y0: cells.y0, column }
}

/// The new horizontal lines from every unit's stage 1 payload (in any order): the per-grid-row
/// totals are summed from all units' row totals, then placed as in
/// [`crate::cost_partition_full`].
///
/// # Panics
/// If `shape` has no band or a band of no units.
pub fn rows_from_stage1(payloads: &[Stage1], dims: GridDims, shape: &[usize]) -> Result<RowSplits, StageError> {
    assert_valid_shape(shape);
    let gh = dims.gh();
    let mut row_totals = vec![0u64; gh];
    for (payload, p) in payloads.iter().enumerate() {
        if p.y0.checked_add(p.column.len()).is_none_or(|end| end > gh) {
            return Err(StageError::OutOfGrid { payload, gw: dims.gw(), gh });
        }
        let mut above = 0;
        for (total, &cumulative) in row_totals[p.y0..].iter_mut().zip(&p.column) {
            let row = cumulative.checked_sub(above).ok_or(StageError::NotMonotone { payload })?;
            *total = total.checked_add(row).ok_or(StageError::Overflow)?;
            above = cumulative;
        }
    }
    Ok(RowSplits::from_row_prefix(&checked_prefix(&row_totals)?, shape))
}

/// `0, v0, v0 + v1, …`, failing on overflow.
fn checked_prefix(values: &[u64]) -> Result<Vec<u64>, StageError> {
    let mut prefix = Vec::with_capacity(values.len() + 1);
    prefix.push(0u64);
    for &v in values {
        let next = prefix[prefix.len() - 1].checked_add(v).ok_or(StageError::Overflow)?;
        prefix.push(next);
    }
    Ok(prefix)
}

/// The rows `[top, bottom)` of band `bounds` clipped to `cells`, if any.
fn band_rows(band: &[usize], cells: Rect) -> Option<(usize, usize)> {
    let top = band[0].max(cells.y0);
    let bottom = band[1].min(cells.y0 + cells.height);
    (top < bottom && !cells.is_empty()).then_some((top, bottom))
}

/// A unit's stage 2 payload for the new horizontal lines `rows` (see [`stage1_payload`]).
///
/// # Panics
/// If the table's size is not that of `cells`.
pub fn stage2_payload(unit_sat: &Sat, cells: Rect, rows: &RowSplits) -> Stage2 {
    assert_table_fits(unit_sat, cells);
    let rows = rows
        .bounds()
        .windows(2)
        .filter_map(|band| band_rows(band, cells))
        .map(|(_, bottom)| (bottom, unit_sat.row(bottom - cells.y0)[1..].to_vec()))
        .collect();
    Stage2 { cells, rows }
}

impl Stage2 {
    /// The table row at grid row `y` (`None` for the zero row at the top of the cells).
    fn table_row(&self, y: usize, payload: usize) -> Result<Option<&[u64]>, StageError> {
        if y == self.cells.y0 {
            return Ok(None);
        }
        match self.rows.binary_search_by_key(&y, |(row, _)| *row) {
            Ok(i) => Ok(Some(&self.rows[i].1)),
            Err(_) => Err(StageError::MissingRow { payload, row: y }),
        }
    }
}

/// The new partition from every unit's stage 2 payload (in any order) and the lines of stage 1:
/// per band, the per-grid-column totals are summed from all units' clipped table rows, then the
/// vertical lines are placed as in [`crate::cost_partition_full`].
///
/// # Panics
/// If `shape` has no band or a band of no units.
pub fn partition_from_stage2(
    payloads: &[Stage2],
    rows: &RowSplits,
    dims: GridDims,
    shape: &[usize],
) -> Result<Partition, StageError> {
    assert_valid_shape(shape);
    let (gw, gh) = (dims.gw(), dims.gh());
    if !rows.fits(dims, shape) {
        return Err(StageError::BadRowSplits { bounds: rows.bounds().to_vec(), gh, n_bands: shape.len() });
    }
    let mut band_totals = vec![vec![0u64; gw]; shape.len()];
    for (payload, p) in payloads.iter().enumerate() {
        let c = p.cells;
        if c.x0 + c.width > gw || c.y0 + c.height > gh {
            return Err(StageError::OutOfGrid { payload, gw, gh });
        }
        for (totals, band) in band_totals.iter_mut().zip(rows.bounds().windows(2)) {
            let Some((top, bottom)) = band_rows(band, c) else { continue };
            let top = p.table_row(top, payload)?;
            let bottom = p.table_row(bottom, payload)?.expect("a band's bottom lies below the cells' top");
            let mut left = 0;
            for (x, total) in totals[c.x0..c.x0 + c.width].iter_mut().enumerate() {
                let above = top.map_or(0, |t| t[x]);
                let cumulative = bottom[x].checked_sub(above).ok_or(StageError::NotMonotone { payload })?;
                let column = cumulative.checked_sub(left).ok_or(StageError::NotMonotone { payload })?;
                *total = total.checked_add(column).ok_or(StageError::Overflow)?;
                left = cumulative;
            }
        }
    }
    let prefixes = band_totals.iter().map(|t| checked_prefix(t)).collect::<Result<Vec<_>, _>>()?;
    Ok(partition_from_band_prefixes(dims, rows, shape, &prefixes))
}

/// Bytes of gathering every unit's whole table at one unit instead (the paper's original
/// scheme): one 8-byte entry per cost cell.
pub fn full_sat_bytes(dims: GridDims) -> usize {
    dims.n_cells() * U64_BYTES
}

impl Stage1 {
    /// The grid row of the payload's first entry.
    pub fn grid_row(&self) -> usize {
        self.y0
    }

    /// The cumulative row totals of the unit's cells (the last column of its table, without the
    /// zero entry).
    pub fn column(&self) -> &[u64] {
        &self.column
    }

    /// Bytes of [`Stage1::to_bytes`]: `9 + 8 · rows`.
    pub fn n_bytes(&self) -> usize {
        TAG_BYTES + 2 * U32_BYTES + U64_BYTES * self.column.len()
    }

    /// Little endian: tag, first grid row (`u32`), entry count (`u32`), entries (`u64`).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Writer::new(TAG_STAGE1, self.n_bytes());
        w.u32s(&[self.y0, self.column.len()]);
        w.u64s(&self.column);
        w.finish()
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Self, DecodeError> {
        let mut r = Reader::new(bytes, TAG_STAGE1)?;
        let (y0, n) = (r.u32("first grid row")?, r.u32("entry count")?);
        let column = r.u64s(n, "summed-area column")?;
        r.finish()?;
        Ok(Self { y0, column })
    }
}

impl Stage2 {
    /// The unit's cells (cell coordinates).
    pub fn cells(&self) -> Rect {
        self.cells
    }

    /// The table rows sent, `(grid row, entries)`, top to bottom.
    pub fn rows(&self) -> &[(usize, Vec<u64>)] {
        &self.rows
    }

    /// Bytes of [`Stage2::to_bytes`]: `21 + rows · (4 + 8 · cell columns)`.
    pub fn n_bytes(&self) -> usize {
        TAG_BYTES + 5 * U32_BYTES + self.rows.len() * (U32_BYTES + U64_BYTES * self.cells.width)
    }

    /// Little endian: tag, the cells' `x0, y0, width, height` and the row count (`u32`), then per
    /// row its grid row (`u32`) and `width` entries (`u64`).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Writer::new(TAG_STAGE2, self.n_bytes());
        let c = self.cells;
        w.u32s(&[c.x0, c.y0, c.width, c.height, self.rows.len()]);
        for (y, entries) in &self.rows {
            w.u32(*y);
            w.u64s(entries);
        }
        w.finish()
    }

    /// Decodes [`Stage2::to_bytes`]; rows must lie strictly below the cells' top, within them,
    /// top to bottom, one entry per cell column.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, DecodeError> {
        let mut r = Reader::new(bytes, TAG_STAGE2)?;
        let [x0, y0, width, height, n_rows] = [
            r.u32("cells x0")?,
            r.u32("cells y0")?,
            r.u32("cells width")?,
            r.u32("cells height")?,
            r.u32("row count")?,
        ];
        let cells = Rect::new(x0, y0, width, height);
        if n_rows > height || (cells.is_empty() && n_rows > 0) {
            return Err(DecodeError::Malformed { what: "more table rows than cell rows" });
        }
        // Grown row by row, not reserved for `n_rows`: the count is only checked against the
        // cell rows, which a payload may claim to be 4 billion, and each row must be there.
        let mut rows: Vec<(usize, Vec<u64>)> = Vec::new();
        for _ in 0..n_rows {
            let y = r.u32("grid row")?;
            let below_previous = rows.last().map_or(y0, |(prev, _)| *prev);
            if y <= below_previous || y > y0 + height {
                return Err(DecodeError::Malformed { what: "table rows must lie within the cells, top to bottom" });
            }
            rows.push((y, r.u64s(width, "summed-area row")?));
        }
        r.finish()?;
        Ok(Self { cells, rows })
    }
}

/// The outcome of [`cost_partition_staged`]: the partition, the stage-1 lines, and what each
/// unit sent in each stage.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StagedOutcome {
    pub partition: Partition,
    pub rows: RowSplits,
    /// Bytes of each unit's stage 1 payload, in unit order.
    pub stage1_bytes: Vec<usize>,
    /// Bytes of each unit's stage 2 payload, in unit order.
    pub stage2_bytes: Vec<usize>,
}

/// Both stages in one process, for a caller holding the whole grid (and for tests): every unit
/// of `prev` builds its payloads from its own cells, which are encoded and decoded as they
/// would travel, then combined.
///
/// # Panics
/// If `prev` is not a partition of `grid`'s screen, or `shape` is invalid.
pub fn cost_partition_staged(grid: &CostGrid, prev: &Partition, shape: &[usize]) -> StagedOutcome {
    let dims = grid.dims();
    assert!((prev.width(), prev.height()) == (dims.width(), dims.height()), "previous partition of another screen");
    let unit_tables: Vec<(Rect, Sat)> = prev
        .regions()
        .into_iter()
        .map(|region| {
            let cells = dims.cells_of(region);
            (cells, Sat::new(&grid.cells_in(cells), cells.width, cells.height))
        })
        .collect();
    const VALID: &str = "payloads of a partition of this grid decode and combine";
    let sent1: Vec<Vec<u8>> = unit_tables.iter().map(|(cells, sat)| stage1_payload(sat, *cells).to_bytes()).collect();
    let stage1: Vec<Stage1> = sent1.iter().map(|b| Stage1::from_bytes(b).expect(VALID)).collect();
    let rows = rows_from_stage1(&stage1, dims, shape).expect(VALID);
    let sent2: Vec<Vec<u8>> =
        unit_tables.iter().map(|(cells, sat)| stage2_payload(sat, *cells, &rows).to_bytes()).collect();
    let stage2: Vec<Stage2> = sent2.iter().map(|b| Stage2::from_bytes(b).expect(VALID)).collect();
    let partition = partition_from_stage2(&stage2, &rows, dims, shape).expect(VALID);
    StagedOutcome {
        partition,
        rows,
        stage1_bytes: sent1.iter().map(Vec::len).collect(),
        stage2_bytes: sent2.iter().map(Vec::len).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost_partition::cost_partition_full;
    use crate::cost_partition::tests::arb_grid;
    use crate::mesh::mesh_shape;
    use crate::partition::tests::{arb_partition, assert_covers_screen};
    use proptest::prelude::*;

    /// A random previous partition of `grid`'s screen (random shape and split lines).
    fn arb_grid_and_prev() -> impl Strategy<Value = (CostGrid, Partition)> {
        (arb_grid(), arb_partition()).prop_map(|(grid, p)| {
            let (w, h) = (grid.width(), grid.height());
            let scale = |v: usize, from: usize, to: usize| v * to / from;
            let rows = p.row_bounds().iter().map(|&y| scale(y, p.height(), h)).collect();
            let cols =
                (0..p.n_rows()).map(|r| p.col_bounds(r).iter().map(|&x| scale(x, p.width(), w)).collect()).collect();
            (grid, Partition::from_bounds(w, h, rows, cols).unwrap())
        })
    }

    fn unit_payloads(grid: &CostGrid, prev: &Partition) -> Vec<(Rect, Sat)> {
        prev.regions()
            .into_iter()
            .map(|r| {
                let c = grid.dims().cells_of(r);
                (c, Sat::new(&grid.cells_in(c), c.width, c.height))
            })
            .collect()
    }

    #[test]
    fn payload_round_trips_and_truncation() {
        let dims = GridDims::new(97, 61, 4).unwrap();
        let grid = CostGrid::from_fn(dims, |x, y| ((x * 7 + y * 3) % 5) as f32);
        let prev = Partition::uniform(97, 61, &[2, 3]);
        let rows = RowSplits::from_row_prefix(&Sat::new(grid.cells(), dims.gw(), dims.gh()).last_column(), &[3, 2]);
        for (cells, sat) in unit_payloads(&grid, &prev) {
            let s1 = stage1_payload(&sat, cells);
            let s2 = stage2_payload(&sat, cells, &rows);
            let (b1, b2) = (s1.to_bytes(), s2.to_bytes());
            assert_eq!((b1.len(), b2.len()), (s1.n_bytes(), s2.n_bytes()));
            assert_eq!(Stage1::from_bytes(&b1).unwrap(), s1);
            assert_eq!(Stage2::from_bytes(&b2).unwrap(), s2);
            for n in 0..b1.len() {
                assert!(
                    matches!(Stage1::from_bytes(&b1[..n]), Err(DecodeError::Truncated { .. })),
                    "stage 1, {n} bytes"
                );
            }
            for n in 0..b2.len() {
                assert!(
                    matches!(Stage2::from_bytes(&b2[..n]), Err(DecodeError::Truncated { .. })),
                    "stage 2, {n} bytes"
                );
            }
            assert!(matches!(Stage1::from_bytes(&b2), Err(DecodeError::WrongTag { .. })));
            let mut long = b2.clone();
            long.extend_from_slice(&[0; 3]);
            assert_eq!(Stage2::from_bytes(&long), Err(DecodeError::TrailingBytes { extra: 3 }));
        }
    }

    #[test]
    fn malformed_payloads_are_errors() {
        let dims = GridDims::new(16, 16, 4).unwrap();
        // A huge count with no data behind it: an error, not an allocation.
        let mut huge = vec![TAG_STAGE1];
        huge.extend_from_slice(&0u32.to_le_bytes());
        huge.extend_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(Stage1::from_bytes(&huge), Err(DecodeError::Truncated { .. })));
        // Rows out of order.
        let bad = Stage2 { cells: Rect::new(0, 0, 1, 4), rows: vec![(3, vec![1]), (2, vec![1])] };
        assert!(matches!(Stage2::from_bytes(&bad.to_bytes()), Err(DecodeError::Malformed { .. })));
        // Out of the grid, decreasing sums, a missing row: errors when combined.
        let off = Stage1 { y0: 3, column: vec![1, 2] };
        assert!(matches!(rows_from_stage1(&[off], dims, &[1]), Err(StageError::OutOfGrid { .. })));
        let decreasing = Stage1 { y0: 0, column: vec![5, 2] };
        assert!(matches!(rows_from_stage1(&[decreasing], dims, &[1]), Err(StageError::NotMonotone { .. })));
        let overflow = [Stage1 { y0: 0, column: vec![u64::MAX] }, Stage1 { y0: 0, column: vec![1] }];
        assert_eq!(rows_from_stage1(&overflow, dims, &[1]), Err(StageError::Overflow));
        let rows = RowSplits::from_row_prefix(&[0, 1, 2, 3, 4], &[1, 1]);
        let missing = Stage2 { cells: Rect::new(0, 0, 4, 4), rows: vec![(4, vec![0; 4])] };
        assert!(matches!(
            partition_from_stage2(&[missing], &rows, dims, &[1, 1]),
            Err(StageError::MissingRow { row: 2, .. })
        ));
        assert!(matches!(partition_from_stage2(&[], &rows, dims, &[1, 1, 1]), Err(StageError::BadRowSplits { .. })));
    }

    #[test]
    fn staged_bytes_are_far_fewer_than_the_whole_table() {
        // 1920×1080 at factor 4 (480×270 cells), 16 units; the previous frame's partition is the
        // cost partition of a slightly shifted cost, as with good frame-to-frame coherence.
        let (w, h, n) = (1920, 1080, 16);
        let dims = GridDims::new(w, h, 4).unwrap();
        let blob = |cx: f32| {
            move |x: usize, y: usize| {
                (-(((x as f32 - cx) / 90.0).powi(2) + ((y as f32 - 135.0) / 70.0).powi(2))).exp() * 400.0
            }
        };
        let shape = mesh_shape(n, w, h);
        let prev = cost_partition_full(&CostGrid::from_fn(dims, blob(230.0)), &shape);
        let grid = CostGrid::from_fn(dims, blob(250.0));
        let outcome = cost_partition_staged(&grid, &prev, &shape);
        assert_eq!(outcome.partition, cost_partition_full(&grid, &shape));
        let (s1, s2) = (outcome.stage1_bytes.iter().sum::<usize>(), outcome.stage2_bytes.iter().sum::<usize>());
        let full = full_sat_bytes(dims);
        let max2 = outcome.stage2_bytes.iter().max().unwrap();
        let ratio = full as f64 / (s1 + s2) as f64;
        println!(
            "1920x1080, factor 4, {n} units {shape:?}: stage 1 {s1} B, stage 2 {s2} B (largest unit {max2} B), \
             total {} B; whole SAT {full} B ({ratio:.1}x less)",
            s1 + s2
        );
        assert_eq!(full, 480 * 270 * 8);
        assert!(20 * (s1 + s2) < full, "staged {} B vs whole table {full} B", s1 + s2);
        // From a uniform previous partition, too.
        let uniform = cost_partition_staged(&grid, &Partition::uniform(w, h, &shape), &shape);
        let total: usize = uniform.stage1_bytes.iter().chain(&uniform.stage2_bytes).sum();
        println!("  from the uniform partition: {total} B");
        assert!(20 * total < full);
    }

    proptest! {
        #[test]
        fn staged_equals_full(
            (grid, prev) in arb_grid_and_prev(),
            n in 1usize..40,
            random_shape in prop::collection::vec(1usize..9, 1..6),
            use_mesh in any::<bool>(),
        ) {
            let shape = if use_mesh { mesh_shape(n, grid.width(), grid.height()) } else { random_shape };
            let outcome = cost_partition_staged(&grid, &prev, &shape);
            prop_assert_eq!(&outcome.partition, &cost_partition_full(&grid, &shape));
            assert_covers_screen(&outcome.partition);
            // Payloads in any order give the same result.
            let tables = unit_payloads(&grid, &prev);
            let mut s1: Vec<Stage1> = tables.iter().map(|(c, s)| stage1_payload(s, *c)).collect();
            s1.reverse();
            let rows = rows_from_stage1(&s1, grid.dims(), &shape).unwrap();
            prop_assert_eq!(&rows, &outcome.rows);
            let mut s2: Vec<Stage2> = tables.iter().map(|(c, s)| stage2_payload(s, *c, &rows)).collect();
            s2.reverse();
            prop_assert_eq!(partition_from_stage2(&s2, &rows, grid.dims(), &shape).unwrap(), outcome.partition);
        }
    }
}
