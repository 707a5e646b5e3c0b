//! The bricks a unit holds for a frame: a [`BrickSource`] that answers only for them, so a unit
//! provably renders from the bricks of its own sub-frustum and nothing else.

use sortfirst_volume::{Brick, BrickGrid, BrickSource, BrickedVolume};

/// The listed bricks of `volume`; asking for any other gives `None`.
pub struct Resident<'a> {
    volume: &'a BrickedVolume,
    present: Vec<bool>,
}

impl<'a> Resident<'a> {
    pub fn new(volume: &'a BrickedVolume, bricks: &[usize]) -> Self {
        let mut present = vec![false; volume.bricks().len()];
        for &b in bricks {
            present[b] = true;
        }
        Self { volume, present }
    }
}

impl BrickSource for Resident<'_> {
    fn grid(&self) -> &BrickGrid {
        self.volume.grid()
    }

    fn spacing(&self) -> [f32; 3] {
        self.volume.spacing()
    }

    fn origin(&self) -> [f32; 3] {
        self.volume.origin()
    }

    fn brick(&self, brick_idx: usize) -> Option<&Brick> {
        if self.present[brick_idx] {
            self.volume.bricks().get(brick_idx)
        } else {
            None
        }
    }
}
