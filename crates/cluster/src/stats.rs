//! What each unit did in a frame, and the frame as a whole with its communication priced by a
//! network model beside the measured times.

use serde::{Deserialize, Serialize};
pub use sortfirst_cache::CacheRecord;
use sortfirst_comm::{stages, Collective, NetworkModel, Stage};

/// One unit's record of one frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UnitFrameStats {
    pub rank: usize,
    /// The unit's screen rectangle: x0, y0, width, height.
    pub region: [usize; 4],
    /// Stage 1: computing costs, SAT and the partition (excluding time inside communication).
    pub balance_ms: f64,
    /// Stage 1: time inside communication calls (on `sequential` this includes other units'
    /// turns and means nothing; use the modelled time).
    pub balance_comm_ms: f64,
    /// Stage 1: bytes this unit sent in the two rounds (cost) or one round (performance).
    pub balance_stage1_bytes: usize,
    pub balance_stage2_bytes: usize,
    /// Stage 2: non-empty bricks the sub-frustum touches, those not held from the previous
    /// frame (loaded now), and their bytes.
    pub bricks_needed: usize,
    pub bricks_loaded: usize,
    pub bytes_loaded: u64,
    /// Stage 2: time to find and take the bricks, and to ray-cast the rectangle.
    pub load_ms: f64,
    pub render_ms: f64,
    /// Stage 2, the ray caster's work: samples, rays cast and those crossing the volume, ray
    /// segments through non-empty bricks and through macrocells inside them (what the cost
    /// estimate predicts, and its weights are fitted to).
    pub samples: u64,
    pub rays: u64,
    pub rays_in_volume: u64,
    pub brick_segments: u64,
    pub macro_segments: u64,
    /// Stage 2, occlusion culling: bricks of the sub-frustum dropped because every ray of their
    /// footprint had finished, and of those the ones not resident (loads skipped); the chunks
    /// tested and the ray caster's passes.
    pub bricks_culled: usize,
    pub loads_skipped: usize,
    pub chunks: usize,
    pub passes: usize,
    /// Stage 2: the brick cache's account, if the unit has one.
    pub cache: Option<CacheRecord>,
    /// Stage 3: bytes of this unit's sub-image and time inside the gather.
    pub gather_bytes: usize,
    pub gather_ms: f64,
}

/// A frame as the display unit sees it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameReport {
    pub frame: usize,
    pub units: Vec<UnitFrameStats>,
    /// Bytes gathering the whole SAT would move (what the staged scheme avoids).
    pub full_sat_bytes: usize,
    /// Wall time of the frame at the display unit (balance to assembled image).
    pub wall_ms: f64,
}

impl FrameReport {
    /// Slowest and fastest unit render time (ms).
    pub fn render_spread(&self) -> (f64, f64) {
        let t = self.units.iter().map(|u| u.render_ms);
        (t.clone().fold(0.0, f64::max), t.fold(f64::INFINITY, f64::min))
    }

    /// The slowest unit's render time over the mean unit's: 1 is perfect balance.
    pub fn render_imbalance(&self) -> f64 {
        let mean = self.units.iter().map(|u| u.render_ms).sum::<f64>() / self.units.len().max(1) as f64;
        if mean > 0.0 {
            self.render_spread().0 / mean
        } else {
            1.0
        }
    }

    /// The frame's stages: balancing (the slowest unit's costs, SAT and partition, then the
    /// two all-gathers of the staged exchange), rendering (loads and ray casting), and the
    /// gather of the sub-images at rank 0.
    pub fn stages(&self) -> Vec<Stage> {
        let sizes = |f: &dyn Fn(&UnitFrameStats) -> usize| self.units.iter().map(|u| f(u) as u64).collect::<Vec<_>>();
        vec![
            Stage::compute("balance", self.units.iter().map(|u| u.balance_ms))
                .then(Collective::AllGather { sizes: sizes(&|u| u.balance_stage1_bytes) })
                .then(Collective::AllGather { sizes: sizes(&|u| u.balance_stage2_bytes) }),
            Stage::compute("render", self.units.iter().map(|u| u.load_ms + u.render_ms)),
            Stage::compute("gather", self.units.iter().map(|_| 0.0))
                .then(Collective::Gather { sizes: sizes(&|u| u.gather_bytes), root: 0 }),
        ]
    }

    /// The frame time on a cluster whose units compute as measured here and whose messages
    /// cost as `net` says (ms): the sum of its [`stages`](Self::stages).
    pub fn modelled_ms(&self, net: &NetworkModel) -> f64 {
        stages::modelled_ms(&self.stages(), net)
    }

    /// Modelled time of the balancing stage alone (ms).
    pub fn modelled_balance_ms(&self, net: &NetworkModel) -> f64 {
        self.stages()[0].modelled_ms(net)
    }
}
