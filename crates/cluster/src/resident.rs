//! The bricks a unit holds for one pass: a [`BrickSource`] that answers only for them, so a unit
//! provably renders from the bricks of its own sub-frustum (and, with a cache, from the bricks
//! its budget holds) and nothing else.

use crate::source::VolumeSource;
use sortfirst_volume::{Brick, BrickGrid, BrickSource};

/// The listed bricks; asking for any other gives `None`.
pub struct Resident<'a> {
    source: &'a VolumeSource,
    held: Vec<Option<&'a Brick>>,
}

impl<'a> Resident<'a> {
    /// `bricks` with their samples.
    pub fn new(source: &'a VolumeSource, bricks: impl IntoIterator<Item = (usize, &'a Brick)>) -> Self {
        let mut held = vec![None; source.grid().n_bricks()];
        for (b, brick) in bricks {
            held[b] = Some(brick);
        }
        Self { source, held }
    }

    /// The listed bricks of a volume in memory (none of a store).
    pub fn of_memory(source: &'a VolumeSource, bricks: &[usize]) -> Self {
        Self::new(source, bricks.iter().filter_map(|&b| source.brick(b).map(|brick| (b, brick))))
    }
}

impl BrickSource for Resident<'_> {
    fn grid(&self) -> &BrickGrid {
        self.source.grid()
    }

    fn spacing(&self) -> [f32; 3] {
        self.source.spacing()
    }

    fn origin(&self) -> [f32; 3] {
        self.source.origin()
    }

    fn brick(&self, brick_idx: usize) -> Option<&Brick> {
        self.held[brick_idx]
    }
}
