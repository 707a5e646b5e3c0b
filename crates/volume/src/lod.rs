//! Levels of detail: the bricks of every level of a multiscale volume (level `n + 1` the 2×2×2
//! mean of level `n`, as a brick store's pyramid is) numbered as one list, and which of them
//! samples each region of the finest level's brick grid.
//!
//! The ray caster walks the finest level's brick grid whatever the levels: each of its bricks'
//! boxes is a *region*, sampled from the brick of the level chosen for it. A coarse brick's
//! stored block covers every region it is chosen for (voxel `i` of level `n` lies at fine
//! position `2ⁿ·i + (2ⁿ − 1)/2`, less than half a coarse voxel, inside its ghost layer, from the
//! region's near faces), so regions of different levels meet face to face: no gap, no overlap.

use crate::bricks::BrickGrid;
use crate::error::VolumeError;

/// The brick a region is sampled from: its level (0 the finest) and its id in
/// [`LevelBricks`]' numbering (level 0's ids are its brick indices).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct LodBrick {
    pub level: u8,
    pub id: usize,
}

impl LodBrick {
    /// Region `region` sampled from itself, at level 0.
    pub fn finest(region: usize) -> Self {
        Self { level: 0, id: region }
    }
}

/// Where level `level`'s voxel coordinates lie in level 0's: `x₀ = scale · xₙ + offset`, the
/// same on every axis (`scale` = 2ⁿ, `offset` = (2ⁿ − 1)/2).
pub fn level_voxels(level: u8) -> (f32, f32) {
    let scale = (1u64 << level) as f32;
    (scale, 0.5 * (scale - 1.0))
}

/// The bricks of every level, finest first, numbered as one list: level `n`'s brick `b` has id
/// `first(n) + b`.
#[derive(Clone, Debug, PartialEq)]
pub struct LevelBricks {
    grids: Vec<BrickGrid>,
    first: Vec<usize>,
}

impl LevelBricks {
    /// The levels of `grids` (finest first): each level's dims the previous level's halved
    /// (rounding up), every level bricked with the same brick size.
    pub fn new(grids: Vec<BrickGrid>) -> Result<Self, VolumeError> {
        let Some(finest) = grids.first() else {
            return Err(VolumeError::Invalid("a multiscale volume needs at least one level".into()));
        };
        for (n, pair) in grids.windows(2).enumerate() {
            let halved = pair[0].dims().map(|d| d.div_ceil(2));
            if pair[1].dims() != halved || pair[1].brick_size() != finest.brick_size() {
                return Err(VolumeError::Invalid(format!(
                    "level {}: dims {:?} bricked by {}, where levels of detail need level {n}'s dims halved, {:?}, \
                     bricked by {}",
                    n + 1,
                    pair[1].dims(),
                    pair[1].brick_size(),
                    halved,
                    finest.brick_size()
                )));
            }
        }
        let mut first = Vec::with_capacity(grids.len() + 1);
        first.push(0);
        for g in &grids {
            first.push(first.last().unwrap() + g.n_bricks());
        }
        Ok(Self { grids, first })
    }

    /// One level: level-of-detail choices can only pick it.
    pub fn single(grid: BrickGrid) -> Self {
        Self { first: vec![0, grid.n_bricks()], grids: vec![grid] }
    }

    pub fn levels(&self) -> usize {
        self.grids.len()
    }

    pub fn grid(&self, level: usize) -> &BrickGrid {
        &self.grids[level]
    }

    /// Bricks of all levels together.
    pub fn n_ids(&self) -> usize {
        *self.first.last().unwrap()
    }

    /// The ids of level `level`'s bricks.
    pub fn ids(&self, level: usize) -> std::ops::Range<usize> {
        self.first[level]..self.first[level + 1]
    }

    pub fn id(&self, level: usize, brick: usize) -> usize {
        self.first[level] + brick
    }

    /// The level of `id` and its brick index in that level.
    pub fn level_of(&self, id: usize) -> (usize, usize) {
        let level = self.first.partition_point(|&f| f <= id) - 1;
        (level, id - self.first[level])
    }

    /// The brick of `level` that samples region `region` (a brick of level 0): the one whose
    /// owned box holds the region's, less the half coarse voxel its ghost layer covers.
    pub fn covering(&self, region: usize, level: u8) -> LodBrick {
        if level == 0 {
            return LodBrick::finest(region);
        }
        let c = self.grids[0].coords(region);
        let g = &self.grids[level as usize];
        let counts = g.counts();
        let p = std::array::from_fn(|a| (c[a] >> level).min(counts[a] - 1));
        LodBrick { level, id: self.id(level as usize, g.index(p)) }
    }
}

/// The brick each region is sampled from, in region order: chosen per frame from the camera
/// alone, so every unit of a frame has the same map.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LodMap {
    bricks: Vec<LodBrick>,
}

impl LodMap {
    /// Every region of `levels` at the level `level_of(region)` gives (clamped to the coarsest).
    pub fn new(levels: &LevelBricks, level_of: impl Fn(usize) -> u8) -> Self {
        let coarsest = (levels.levels() - 1) as u8;
        let bricks = (0..levels.grid(0).n_bricks()).map(|r| levels.covering(r, level_of(r).min(coarsest))).collect();
        Self { bricks }
    }

    /// The brick sampling region `region`.
    #[inline]
    pub fn get(&self, region: usize) -> LodBrick {
        self.bricks[region]
    }

    /// Whether every region is at level 0.
    pub fn is_finest(&self) -> bool {
        self.bricks.iter().all(|b| b.level == 0)
    }

    /// The ids sampling `regions`, each once, in the order of their regions' first appearance
    /// (a front-to-back order of regions stays one of bricks).
    pub fn ids(&self, regions: &[usize]) -> Vec<usize> {
        let mut seen = std::collections::HashSet::new();
        regions.iter().map(|&r| self.bricks[r].id).filter(|&id| seen.insert(id)).collect()
    }

    /// How many regions each level samples, finest first (up to the coarsest level used).
    pub fn level_counts(&self) -> Vec<usize> {
        let mut counts = Vec::new();
        for b in &self.bricks {
            let l = b.level as usize;
            if counts.len() <= l {
                counts.resize(l + 1, 0);
            }
            counts[l] += 1;
        }
        counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn levels(dims: [usize; 3], bs: usize) -> LevelBricks {
        let mut grids = vec![BrickGrid::new(dims, bs, 1).unwrap()];
        while grids.last().unwrap().dims().iter().any(|&d| d > bs + 1) {
            let d = grids.last().unwrap().dims().map(|d| d.div_ceil(2));
            grids.push(BrickGrid::new(d, bs, 1).unwrap());
        }
        LevelBricks::new(grids).unwrap()
    }

    /// Every region's box, in the covering brick's voxel coordinates, lies inside that brick's
    /// stored block less half a voxel below and within its owned box above (or at the level's
    /// far face): so trilinear samples of the region come from the brick's own samples.
    #[test]
    fn a_covering_brick_holds_its_regions() {
        for dims in [[64, 64, 64], [66, 40, 97], [33, 130, 9], [200, 17, 65]] {
            let l = levels(dims, 8);
            assert!(l.levels() > 2, "{dims:?}");
            let g0 = l.grid(0);
            for region in 0..g0.n_bricks() {
                let (lo, hi) = g0.owned(g0.coords(region));
                for level in 1..l.levels() as u8 {
                    let LodBrick { id, .. } = l.covering(region, level);
                    let (lv, b) = l.level_of(id);
                    assert_eq!(lv, level as usize);
                    let g = l.grid(lv);
                    let (olo, ohi) = g.owned(g.coords(b));
                    let (scale, offset) = level_voxels(level);
                    for a in 0..3 {
                        let at = |x: usize| (x as f32 - offset) / scale;
                        assert!(at(lo[a]) > olo[a] as f32 - 0.5, "{dims:?} region {region} level {level} axis {a}");
                        let far = g.dims()[a] - 1;
                        assert!(
                            at(hi[a]) <= ohi[a] as f32 || ohi[a] == far,
                            "{dims:?} region {region} level {level} axis {a}: {} > {}",
                            at(hi[a]),
                            ohi[a]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn ids_number_the_levels_in_order() {
        let l = levels([100, 60, 40], 8);
        let mut id = 0;
        for level in 0..l.levels() {
            for b in 0..l.grid(level).n_bricks() {
                assert_eq!(l.id(level, b), id);
                assert_eq!(l.level_of(id), (level, b));
                id += 1;
            }
        }
        assert_eq!(l.n_ids(), id);
        let wrong = vec![BrickGrid::new([100, 60, 40], 8, 1).unwrap(), BrickGrid::new([50, 30, 21], 8, 1).unwrap()];
        assert!(LevelBricks::new(wrong).unwrap_err().to_string().contains("level 1"));
    }
}
