//! Which bricks, and which macrocells inside them, the current transfer function leaves
//! non-empty. Recomputed when the transfer function changes; the ray caster skips the rest.

use crate::classify::Classifier;
use rayon::prelude::*;
use sortfirst_volume::BrickedVolume;

/// Per-brick and per-macrocell emptiness for one transfer function.
#[derive(Clone, Debug)]
pub struct Visibility {
    /// Brick `b` may hold a visible sample.
    pub brick_nonempty: Vec<bool>,
    /// Per brick, its macrocells: which may hold a visible sample.
    pub macro_nonempty: Vec<MacroCells>,
}

impl Visibility {
    /// Culling by the brick bitmasks (paper §4.1) and by the macrocell value ranges.
    pub fn classify(volume: &BrickedVolume, cls: &Classifier) -> Self {
        let brick_nonempty: Vec<bool> = volume.bricks().iter().map(|b| b.bins.intersects(cls.bins())).collect();
        let macro_nonempty = volume
            .bricks()
            .par_iter()
            .zip(&brick_nonempty)
            .map(|(b, &ne)| {
                MacroCells::new(b.macro_counts, |i| ne && cls.range_visible(b.macro_ranges[i][0], b.macro_ranges[i][1]))
            })
            .collect();
        Self { brick_nonempty, macro_nonempty }
    }

    /// Nothing culled: every brick and macrocell is marched (to check culling is exact).
    pub fn all(volume: &BrickedVolume) -> Self {
        Self {
            brick_nonempty: vec![true; volume.bricks().len()],
            macro_nonempty: volume.bricks().iter().map(|b| MacroCells::new(b.macro_counts, |_| true)).collect(),
        }
    }

    pub fn n_nonempty(&self) -> usize {
        self.brick_nonempty.iter().filter(|&&b| b).count()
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
}

impl MacroCells {
    /// Distances are exact up to this many macrocells; farther ones are reported as this.
    pub const MAX_DISTANCE: u8 = 32;

    /// The macrocells of a brick with `counts` per axis, `nonempty(i)` for macrocell `i`.
    pub fn new(counts: [usize; 3], nonempty: impl Fn(usize) -> bool) -> Self {
        let n: usize = counts.iter().product();
        let mut distance: Vec<u8> = (0..n).map(|i| if nonempty(i) { 0 } else { Self::MAX_DISTANCE }).collect();
        if distance.iter().all(|&d| d == Self::MAX_DISTANCE) {
            return Self { distance };
        }
        // The Chebyshev distance is separable: along x, then y, then z, each cell takes the
        // smallest `max(|i - j|, d[j])` over its line, which composes to
        // `min over non-empty cells of max(|dx|, |dy|, |dz|)`.
        let [nx, ny, nz] = counts;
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
        Self { distance }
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
        }
    }
}
