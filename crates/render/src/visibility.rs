//! Which bricks, and which macrocells inside them, the current transfer function leaves
//! non-empty. Recomputed when the transfer function changes; the ray caster skips the rest.

use crate::classify::Classifier;
use rayon::prelude::*;
use sortfirst_volume::bricks::BinMapping;
use sortfirst_volume::{BinMask, Brick, BrickedVolume};
use std::sync::OnceLock;

/// Per-brick and per-macrocell emptiness for one transfer function.
///
/// Brick emptiness comes from the bricks' bin masks alone, so it is known for every brick of a
/// volume that is not in memory (a brick store keeps the masks in its metadata). Macrocell
/// emptiness needs the brick's samples: it is computed for all bricks at once for an in-memory
/// volume, and for a store the first time a loaded brick is rendered, then kept (a few hundred
/// bytes per brick) until the transfer function changes.
#[derive(Clone, Debug)]
pub struct Visibility {
    /// Brick `b` may hold a visible sample.
    pub brick_nonempty: Vec<bool>,
    /// Per brick, its macrocells, once known.
    macro_cells: Vec<OnceLock<MacroCells>>,
    /// Nothing is culled: every macrocell counts as non-empty.
    cull_nothing: bool,
    /// Bricks of the finest level (the first ones); the rest are coarser levels' bricks
    /// ([`sortfirst_volume::LevelBricks`]' ids).
    n_regions: usize,
}

impl Visibility {
    /// Culling by the brick bitmasks (paper §4.1) and by the macrocell value ranges.
    pub fn classify(volume: &BrickedVolume, cls: &Classifier) -> Self {
        let vis = Self::from_bins(volume.bricks().iter().map(|b| b.bins), cls);
        volume.bricks().par_iter().enumerate().for_each(|(i, b)| {
            vis.macro_cells(i, b, cls);
        });
        vis
    }

    /// Culling by the bricks' bin masks (`bins`, one per brick in index order); the macrocells
    /// of a brick are classified when [`Visibility::macro_cells`] first sees its samples.
    pub fn from_bins(bins: impl IntoIterator<Item = BinMask>, cls: &Classifier) -> Self {
        let brick_nonempty: Vec<bool> = bins.into_iter().map(|m| m.intersects(cls.bins())).collect();
        let macro_cells = brick_nonempty.iter().map(|_| OnceLock::new()).collect();
        Self { n_regions: brick_nonempty.len(), brick_nonempty, macro_cells, cull_nothing: false }
    }

    /// Culling for the bricks of every level of a multiscale volume, in the order of their ids
    /// ([`sortfirst_volume::LevelBricks`]): per level, its bin mapping and its bricks' masks.
    /// `cull`: culling by masks and macrocells, else nothing culled.
    pub fn levels(levels: &[(BinMapping, Vec<BinMask>)], cls: &Classifier, cull: bool) -> Self {
        let mut brick_nonempty = Vec::new();
        for (mapping, bins) in levels {
            let visible = cls.bins_for(mapping);
            brick_nonempty.extend(bins.iter().map(|m| !cull || m.intersects(&visible)));
        }
        let macro_cells = brick_nonempty.iter().map(|_| OnceLock::new()).collect();
        let n_regions = levels.first().map_or(0, |(_, b)| b.len());
        Self { brick_nonempty, macro_cells, cull_nothing: !cull, n_regions }
    }

    /// Nothing culled among `n_bricks`: every brick and macrocell is marched (to check culling
    /// is exact).
    pub fn all(n_bricks: usize) -> Self {
        Self {
            brick_nonempty: vec![true; n_bricks],
            macro_cells: (0..n_bricks).map(|_| OnceLock::new()).collect(),
            cull_nothing: true,
            n_regions: n_bricks,
        }
    }

    /// Non-empty bricks of the finest level.
    pub fn n_nonempty(&self) -> usize {
        self.brick_nonempty[..self.n_regions].iter().filter(|&&b| b).count()
    }

    /// Bricks of the finest level (the volume's brick grid).
    pub fn n_regions(&self) -> usize {
        self.n_regions
    }

    /// Whether coarser levels' bricks are classified too.
    pub fn has_levels(&self) -> bool {
        self.brick_nonempty.len() > self.n_regions
    }

    /// The macrocells of brick `brick_idx`, whose samples are `brick`, for the classifier this
    /// visibility was made with (`cls`).
    pub fn macro_cells(&self, brick_idx: usize, brick: &Brick, cls: &Classifier) -> &MacroCells {
        self.macro_cells[brick_idx].get_or_init(|| {
            let nonempty = self.brick_nonempty[brick_idx];
            MacroCells::new(brick.macro_counts, |i| {
                self.cull_nothing || (nonempty && cls.range_visible(brick.macro_ranges[i][0], brick.macro_ranges[i][1]))
            })
        })
    }
}

/// The macrocells of one brick for one transfer function: which may hold a visible sample,
/// and, for the others, how far the nearest one that may is, so that a ray can leap over
/// empty space rather than step through it cell by cell.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MacroCells {
    /// Per macrocell (x fastest): 0 if it may hold a visible sample, else a lower bound (at
    /// least 1) on the Chebyshev distance, in macrocells, to the nearest one of the brick that
    /// may: every macrocell less than that far away is empty.
    distance: Vec<u8>,
    /// The lowest and highest macrocell index per axis of the non-empty macrocells, if any:
    /// the box outside which the brick is transparent.
    nonempty_box: Option<([usize; 3], [usize; 3])>,
}

impl MacroCells {
    /// Distances are exact up to this many macrocells; farther ones are reported as this.
    pub const MAX_DISTANCE: u8 = 32;

    /// The macrocells of a brick with `counts` per axis, `nonempty(i)` for macrocell `i`.
    pub fn new(counts: [usize; 3], nonempty: impl Fn(usize) -> bool) -> Self {
        let n: usize = counts.iter().product();
        let mut distance: Vec<u8> = (0..n).map(|i| if nonempty(i) { 0 } else { Self::MAX_DISTANCE }).collect();
        let [nx, ny, nz] = counts;
        let mut nonempty_box: Option<([usize; 3], [usize; 3])> = None;
        for (i, _) in distance.iter().enumerate().filter(|(_, &d)| d == 0) {
            let c = [i % nx, (i / nx) % ny, i / (nx * ny)];
            let (lo, hi) = nonempty_box.get_or_insert((c, c));
            *lo = std::array::from_fn(|a| lo[a].min(c[a]));
            *hi = std::array::from_fn(|a| hi[a].max(c[a]));
        }
        if nonempty_box.is_none() {
            return Self { distance, nonempty_box };
        }
        // The Chebyshev distance is separable: along x, then y, then z, each cell takes the
        // smallest `max(|i - j|, d[j])` over its line, which composes to
        // `min over non-empty cells of max(|dx|, |dy|, |dz|)`.
        let mut line = Vec::new();
        let mut pass = |starts: &mut dyn Iterator<Item = usize>, stride: usize, len: usize| {
            for start in starts {
                line.clear();
                line.extend((0..len).map(|j| distance[start + j * stride]));
                for i in 0..len {
                    let d = line.iter().enumerate().map(|(j, &dj)| dj.max(i.abs_diff(j).min(255) as u8)).min();
                    distance[start + i * stride] = d.map_or(Self::MAX_DISTANCE, |d| d.min(Self::MAX_DISTANCE));
                }
            }
        };
        pass(&mut (0..ny * nz).map(|yz| yz * nx), 1, nx);
        pass(&mut (0..nz).flat_map(|z| (0..nx).map(move |x| z * nx * ny + x)), nx, ny);
        pass(&mut (0..nx * ny), nx * ny, nz);
        Self { distance, nonempty_box }
    }

    /// Number of macrocells.
    pub fn len(&self) -> usize {
        self.distance.len()
    }

    pub fn is_empty(&self) -> bool {
        self.distance.is_empty()
    }

    /// Whether macrocell `i` may hold a visible sample.
    pub fn is_nonempty(&self, i: usize) -> bool {
        self.distance[i] == 0
    }

    /// 0 for a macrocell that may hold a visible sample; else every macrocell of the brick
    /// closer than this (in the Chebyshev metric, in macrocells) is empty.
    pub fn empty_distance(&self, i: usize) -> u8 {
        self.distance[i]
    }

    /// The lowest and highest macrocell index along each axis of the macrocells that may hold
    /// a visible sample (`None` if none may).
    pub fn nonempty_box(&self) -> Option<([usize; 3], [usize; 3])> {
        self.nonempty_box
    }

    /// [`MacroCells::empty_distance`] of every macrocell, x fastest.
    pub fn distances(&self) -> &[u8] {
        &self.distance
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances_are_the_chebyshev_distance_to_the_nearest_nonempty_cell() {
        for (counts, seed) in [([8, 8, 8], 1u64), ([3, 9, 5], 7), ([1, 12, 2], 3), ([17, 2, 1], 11)] {
            let n: usize = counts.iter().product();
            let mut x = seed;
            let nonempty: Vec<bool> = (0..n)
                .map(|_| {
                    x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    (x >> 60) == 0
                })
                .collect();
            let cells = MacroCells::new(counts, |i| nonempty[i]);
            let coords = |i: usize| [i % counts[0], (i / counts[0]) % counts[1], i / (counts[0] * counts[1])];
            for i in 0..n {
                let want = (0..n)
                    .filter(|&j| nonempty[j])
                    .map(|j| (0..3).map(|a| coords(i)[a].abs_diff(coords(j)[a])).max().unwrap())
                    .min()
                    .map_or(MacroCells::MAX_DISTANCE, |d| d.min(MacroCells::MAX_DISTANCE as usize) as u8);
                assert_eq!(cells.empty_distance(i), want, "counts {counts:?} cell {i}");
                assert_eq!(cells.is_nonempty(i), nonempty[i]);
            }
            let coords_of_nonempty = || (0..n).filter(|&j| nonempty[j]).map(coords);
            let want_box = coords_of_nonempty().next().map(|first| {
                coords_of_nonempty().fold((first, first), |(lo, hi), c| {
                    (std::array::from_fn(|a| lo[a].min(c[a])), std::array::from_fn(|a| hi[a].max(c[a])))
                })
            });
            assert_eq!(cells.nonempty_box(), want_box, "counts {counts:?}");
        }
    }
}
