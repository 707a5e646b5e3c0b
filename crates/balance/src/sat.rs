//! [`Sat`]: summed-area tables of quantised costs (paper §4.3, the authors’ earlier method, ref. \[1\]).
//!
//! **Why integers.** The staged computation (Fig. 5) adds up pieces of per-unit tables whose
//! grouping depends on the previous frame's partition; the full computation adds the same costs
//! grouped by the whole grid. Floating-point addition is not associative, so with `f64` sums the
//! two could disagree in the last bit and, at a tie, place a split line one cell apart. Each cost
//! is therefore quantised once, per cell, to an integer number of `2^-16` cost units
//! ([`quantize_cost`]) and all sums are exact `u64`s: any grouping gives the same totals, and the
//! staged partition equals the full one exactly, for any previous partition. The entries are
//! 8 bytes, like `f64`.

use crate::cost_grid::MAX_CELLS;

/// Fractional bits of a cost quantum: costs are counted in units of `2^-16 ≈ 1.5e-5`.
pub const COST_FRAC_BITS: u32 = 16;

/// The largest quantised cell cost (`2^38 − 1` quanta, about 4.2 million cost units, e.g. ray
/// lengths in millimetres or voxels): `MAX_CELLS` of them still sum below `u64::MAX`.
pub const MAX_CELL_QUANTA: u64 = u64::MAX / MAX_CELLS as u64;

/// A cell's cost as an integer number of `2^-COST_FRAC_BITS` units, rounded to nearest; NaN and
/// non-positive costs count 0, costs beyond [`MAX_CELL_QUANTA`] (∞ included) count that much.
pub fn quantize_cost(cost: f32) -> u64 {
    if cost > 0.0 {
        let q = (f64::from(cost) * f64::from(1u32 << COST_FRAC_BITS)).round();
        if q >= MAX_CELL_QUANTA as f64 {
            MAX_CELL_QUANTA
        } else {
            q as u64
        }
    } else {
        0
    }
}

/// Quanta back to cost units.
pub fn quanta_to_cost(quanta: u64) -> f64 {
    quanta as f64 / f64::from(1u32 << COST_FRAC_BITS)
}

/// The summed-area table of a `w` × `h` rectangle of cost cells: entry `(x, y)` for
/// `x ∈ 0..=w`, `y ∈ 0..=h` is the quantised cost of the cells `0..x` × `0..y` (row 0 and
/// column 0 are zero).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Sat {
    w: usize,
    h: usize,
    /// `(w + 1) · (h + 1)` entries, row-major.
    table: Vec<u64>,
}

impl Sat {
    /// The table of `cells` (row-major, `w · h` costs).
    ///
    /// # Panics
    /// If `cells.len() != w · h` or `w · h > MAX_CELLS`.
    pub fn new(cells: &[f32], w: usize, h: usize) -> Self {
        assert_eq!(Some(cells.len()), w.checked_mul(h), "a {w}x{h} table needs {w}·{h} cells");
        assert!(cells.len() <= MAX_CELLS, "at most {MAX_CELLS} cells");
        let stride = w + 1;
        let mut table = vec![0u64; stride * (h + 1)];
        for y in 0..h {
            let mut row_sum = 0;
            for x in 0..w {
                row_sum += quantize_cost(cells[y * w + x]);
                table[(y + 1) * stride + x + 1] = table[y * stride + x + 1] + row_sum;
            }
        }
        Self { w, h, table }
    }

    pub fn width(&self) -> usize {
        self.w
    }

    pub fn height(&self) -> usize {
        self.h
    }

    /// The cost of cells `0..x` × `0..y`.
    pub fn at(&self, x: usize, y: usize) -> u64 {
        debug_assert!(x <= self.w && y <= self.h);
        self.table[y * (self.w + 1) + x]
    }

    /// The cost of cells `x0..x1` × `y0..y1` (half-open, `x0 ≤ x1 ≤ w`, `y0 ≤ y1 ≤ h`).
    pub fn sum(&self, x0: usize, y0: usize, x1: usize, y1: usize) -> u64 {
        self.at(x1, y1) + self.at(x0, y0) - self.at(x0, y1) - self.at(x1, y0)
    }

    pub fn total(&self) -> u64 {
        self.at(self.w, self.h)
    }

    /// The last column, `at(w, y)` for `y ∈ 0..=h`: the cumulative row totals (what stage 1 of
    /// Fig. 5a sends).
    pub fn last_column(&self) -> Vec<u64> {
        (0..=self.h).map(|y| self.at(self.w, y)).collect()
    }

    /// Row `y` (`0..=h`), `at(x, y)` for `x ∈ 0..=w`: the cumulative column totals of rows `0..y`
    /// (what stage 2 of Fig. 5b sends, clipped to the band boundaries).
    pub fn row(&self, y: usize) -> &[u64] {
        &self.table[y * (self.w + 1)..][..self.w + 1]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn quantisation() {
        assert_eq!(quantize_cost(1.0), 1 << 16);
        assert_eq!(quantize_cost(0.0), 0);
        assert_eq!(quantize_cost(-3.0), 0);
        assert_eq!(quantize_cost(f32::NAN), 0);
        assert_eq!(quantize_cost(f32::INFINITY), MAX_CELL_QUANTA);
        assert_eq!(quanta_to_cost(quantize_cost(2.5)), 2.5);
    }

    #[test]
    fn small_table() {
        let s = Sat::new(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 3, 2);
        let q = |c: f64| (c * 65536.0) as u64;
        assert_eq!(s.total(), q(21.0));
        assert_eq!(s.last_column(), vec![0, q(6.0), q(21.0)]);
        assert_eq!(s.row(1), &[0, q(1.0), q(3.0), q(6.0)]);
        assert_eq!(s.sum(1, 0, 3, 2), q(2.0 + 3.0 + 5.0 + 6.0));
        assert_eq!(Sat::new(&[], 0, 5).total(), 0);
    }

    proptest! {
        #[test]
        fn sums_match_direct_addition(
            (w, h, cells) in (1usize..12, 1usize..12)
                .prop_flat_map(|(w, h)| (Just(w), Just(h), prop::collection::vec(0.0f32..100.0, w * h))),
            a in (0usize..12, 0usize..12), b in (0usize..12, 0usize..12),
        ) {
            let s = Sat::new(&cells, w, h);
            let (x0, x1) = (a.0.min(b.0).min(w), a.0.max(b.0).min(w));
            let (y0, y1) = (a.1.min(b.1).min(h), a.1.max(b.1).min(h));
            let cell = |(x, y): (usize, usize)| quantize_cost(cells[y * w + x]);
            let direct: u64 = (y0..y1).flat_map(|y| (x0..x1).map(move |x| (x, y))).map(cell).sum();
            prop_assert_eq!(s.sum(x0, y0, x1, y1), direct);
        }
    }
}
