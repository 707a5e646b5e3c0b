//! The reduced-resolution grid the per-pixel rendering cost arrives on (paper §4.3 and §6.6:
//! "the resolution set to one quarter of the image resolution").

use serde::{Deserialize, Serialize};
use sortfirst_composite::Rect;
use thiserror::Error;

/// Pixels per cost cell along each axis by default: a cell covers 4 × 4 pixels, i.e. the grid
/// has a quarter of the image resolution along each axis.
pub const DEFAULT_COST_FACTOR: usize = 4;

/// The most cells a grid may have (`2^26`, e.g. 8192 × 8192 at factor 1). Together with
/// [`crate::MAX_CELL_QUANTA`] it bounds every sum of quantised costs below `u64::MAX`.
pub const MAX_CELLS: usize = 1 << 26;

/// Why a cost grid cannot be built.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
pub enum GridError {
    #[error(
        "screen {width}x{height} at {factor} pixels per cell: need a screen of 1 to u32::MAX pixels \
         on a side, factor ≥ 1 and at most {MAX_CELLS} cells"
    )]
    BadDims { width: usize, height: usize, factor: usize },
    #[error("a {gw}x{gh} cost grid needs {} cells, got {got}", gw * gh)]
    WrongCellCount { gw: usize, gh: usize, got: usize },
}

/// The geometry of a cost grid: a `width` × `height` screen in cells of `factor` × `factor`
/// pixels, `gw = ceil(width / factor)` by `gh = ceil(height / factor)` of them; the last column
/// and row of cells may cover fewer pixels.
///
/// Rectangles of cells are [`Rect`]s in cell coordinates (as `sortfirst_render::cost::cell_costs`
/// takes them).
///
/// **Ownership of cells.** A cell belongs to the region that holds its top-left pixel
/// `(gx · factor, gy · factor)`. As the regions of a partition hold every pixel once, every cell
/// has exactly one owner, and the cells a region owns form a rectangle ([`GridDims::cells_of`]);
/// for a partition with lines on cell boundaries these are exactly the cells inside the region.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct GridDims {
    width: usize,
    height: usize,
    factor: usize,
}

impl GridDims {
    pub fn new(width: usize, height: usize, factor: usize) -> Result<Self, GridError> {
        let fits = |v: usize| (1..=u32::MAX as usize).contains(&v);
        let ok = fits(width)
            && fits(height)
            && factor >= 1
            && width.div_ceil(factor).checked_mul(height.div_ceil(factor)).is_some_and(|n| n <= MAX_CELLS);
        if ok {
            Ok(Self { width, height, factor })
        } else {
            Err(GridError::BadDims { width, height, factor })
        }
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn factor(&self) -> usize {
        self.factor
    }

    /// Cells per row.
    pub fn gw(&self) -> usize {
        self.width.div_ceil(self.factor)
    }

    /// Cells per column.
    pub fn gh(&self) -> usize {
        self.height.div_ceil(self.factor)
    }

    pub fn n_cells(&self) -> usize {
        self.gw() * self.gh()
    }

    /// The cells owned by a pixel region (those whose top-left pixel lies in it), in cell
    /// coordinates: `x` from `ceil(x0 / factor)` to `ceil(x1 / factor)`, `y` likewise. Empty when
    /// the region holds no multiple of `factor` along an axis.
    pub fn cells_of(&self, region: Rect) -> Rect {
        let f = self.factor;
        let (x0, y0) = (region.x0.div_ceil(f), region.y0.div_ceil(f));
        let (x1, y1) = ((region.x0 + region.width).div_ceil(f), (region.y0 + region.height).div_ceil(f));
        Rect::new(x0, y0, x1 - x0, y1 - y0)
    }

    /// The pixels cell `(gx, gy)` covers.
    pub fn cell_pixels(&self, gx: usize, gy: usize) -> Rect {
        let (x0, y0) = (self.pixel_x(gx), self.pixel_y(gy));
        Rect::new(x0, y0, self.pixel_x(gx + 1) - x0, self.pixel_y(gy + 1) - y0)
    }

    /// The pixel `x` of the cell boundary `gx` (`0..=gw`), clamped to the screen.
    pub fn pixel_x(&self, gx: usize) -> usize {
        (gx * self.factor).min(self.width)
    }

    /// The pixel `y` of the cell boundary `gy` (`0..=gh`), clamped to the screen.
    pub fn pixel_y(&self, gy: usize) -> usize {
        (gy * self.factor).min(self.height)
    }
}

/// Rendering costs on a [`GridDims`] grid, row-major, `gw · gh` cells: cell `(gx, gy)` at
/// `cells[gy · gw + gx]`. Costs are non-negative (the paper: the length of the cell's ray inside
/// the non-empty bricks); see [`crate::quantize_cost`] for how they enter the sums.
#[derive(Clone, Debug, PartialEq)]
pub struct CostGrid {
    dims: GridDims,
    cells: Vec<f32>,
}

impl CostGrid {
    pub fn new(dims: GridDims, cells: Vec<f32>) -> Result<Self, GridError> {
        if cells.len() != dims.n_cells() {
            return Err(GridError::WrongCellCount { gw: dims.gw(), gh: dims.gh(), got: cells.len() });
        }
        Ok(Self { dims, cells })
    }

    /// A grid with cell `(gx, gy)` costing `cost(gx, gy)`.
    pub fn from_fn(dims: GridDims, mut cost: impl FnMut(usize, usize) -> f32) -> Self {
        let cells =
            (0..dims.gh()).flat_map(|gy| (0..dims.gw()).map(move |gx| (gx, gy))).map(|(x, y)| cost(x, y)).collect();
        Self { dims, cells }
    }

    pub fn dims(&self) -> GridDims {
        self.dims
    }

    pub fn gw(&self) -> usize {
        self.dims.gw()
    }

    pub fn gh(&self) -> usize {
        self.dims.gh()
    }

    pub fn factor(&self) -> usize {
        self.dims.factor
    }

    pub fn width(&self) -> usize {
        self.dims.width
    }

    pub fn height(&self) -> usize {
        self.dims.height
    }

    pub fn cells(&self) -> &[f32] {
        &self.cells
    }

    pub fn cell(&self, gx: usize, gy: usize) -> f32 {
        self.cells[gy * self.gw() + gx]
    }

    /// The costs of a rectangle of cells (cell coordinates), row-major: what a unit holds of
    /// the grid when it computes the costs of its own cells only.
    pub fn cells_in(&self, cells: Rect) -> Vec<f32> {
        (cells.y0..cells.y0 + cells.height)
            .flat_map(|gy| self.cells[gy * self.gw() + cells.x0..][..cells.width].iter().copied())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::partition::tests::arb_partition;
    use proptest::prelude::*;

    #[test]
    fn dims_and_edge_cells() {
        let d = GridDims::new(10, 7, 4).unwrap();
        assert_eq!((d.gw(), d.gh()), (3, 2));
        assert_eq!(d.cell_pixels(2, 1), Rect::new(8, 4, 2, 3));
        assert_eq!(d.cells_of(Rect::new(3, 0, 6, 7)), Rect::new(1, 0, 2, 2)); // top-left pixels x = 4, 8
        assert_eq!(d.cells_of(Rect::new(1, 1, 3, 3)), Rect::new(1, 1, 0, 0)); // holds no multiple of 4
        assert!(GridDims::new(0, 7, 4).is_err() && GridDims::new(7, 7, 0).is_err());
        assert!(GridDims::new(1 << 14, 1 << 13, 1).is_err());
        assert!(matches!(CostGrid::new(d, vec![0.0; 5]), Err(GridError::WrongCellCount { .. })));
        let g = CostGrid::from_fn(d, |x, y| (10 * y + x) as f32);
        assert_eq!(g.cells_in(Rect::new(1, 0, 2, 2)), vec![1.0, 2.0, 11.0, 12.0]);
    }

    proptest! {
        #[test]
        fn every_cell_has_one_owner(p in arb_partition(), factor in 1usize..9) {
            let d = GridDims::new(p.width(), p.height(), factor).unwrap();
            let mut owners = vec![0u32; d.n_cells()];
            for region in p.regions() {
                let c = d.cells_of(region);
                for gy in c.y0..c.y0 + c.height {
                    for gx in c.x0..c.x0 + c.width {
                        owners[gy * d.gw() + gx] += 1;
                        let top_left = (gx * factor, gy * factor);
                        prop_assert!(region.contains(top_left.0, top_left.1));
                    }
                }
            }
            prop_assert!(owners.iter().all(|&n| n == 1));
        }
    }
}
