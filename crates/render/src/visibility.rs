//! Which bricks, and which macrocells inside them, the current transfer function leaves
//! non-empty. Recomputed when the transfer function changes; the ray caster skips the rest.

use crate::classify::Classifier;
use sortfirst_volume::BrickedVolume;

/// Per-brick and per-macrocell emptiness for one transfer function.
#[derive(Clone, Debug)]
pub struct Visibility {
    /// Brick `b` may hold a visible sample.
    pub brick_nonempty: Vec<bool>,
    /// Per brick, per macrocell (x fastest): may hold a visible sample.
    pub macro_nonempty: Vec<Vec<bool>>,
}

impl Visibility {
    /// Culling by the brick bitmasks (paper §4.1) and by the macrocell value ranges.
    pub fn classify(volume: &BrickedVolume, cls: &Classifier) -> Self {
        let brick_nonempty: Vec<bool> = volume.bricks().iter().map(|b| b.bins.intersects(cls.bins())).collect();
        let macro_nonempty = volume
            .bricks()
            .iter()
            .zip(&brick_nonempty)
            .map(|(b, &ne)| {
                if ne {
                    b.macro_ranges.iter().map(|r| cls.range_visible(r[0], r[1])).collect()
                } else {
                    vec![false; b.macro_ranges.len()]
                }
            })
            .collect();
        Self { brick_nonempty, macro_nonempty }
    }

    /// Nothing culled: every brick and macrocell is marched (to check culling is exact).
    pub fn all(volume: &BrickedVolume) -> Self {
        Self {
            brick_nonempty: vec![true; volume.bricks().len()],
            macro_nonempty: volume.bricks().iter().map(|b| vec![true; b.macro_ranges.len()]).collect(),
        }
    }

    pub fn n_nonempty(&self) -> usize {
        self.brick_nonempty.iter().filter(|&&b| b).count()
    }
}
