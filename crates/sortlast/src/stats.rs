//! What each unit did in a sort-last frame, and the frame's time on a cluster whose network is
//! priced by a [`NetworkModel`] (as `sortfirst-cluster`'s reports do for sort-first), so that
//! benchmarks can project gigabit, SDR and DDR InfiniBand times (paper Fig. 11).

use crate::frame::CompositeMethod;
use crate::kd::BrickBox;
use serde::{Deserialize, Serialize};
use sortfirst_cache::CacheRecord;
use sortfirst_comm::{stages, Collective, NetworkModel, RoundTraffic, Stage, UnitStage};

/// One unit's record of one frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SortLastUnitStats {
    pub rank: usize,
    /// The unit's static region and its work (non-empty cells, see [`crate::kd`]).
    pub region: BrickBox,
    pub work: u64,
    /// What the unit holds: the non-empty bricks of its region and their stored bytes.
    pub bricks_held: usize,
    pub bytes_held: u64,
    /// Render: the screen bounding box (x0, y0, width, height), its pixels, the time to
    /// ray-cast it and the samples taken.
    pub bbox: [usize; 4],
    pub bbox_pixels: usize,
    pub render_ms: f64,
    pub samples: u64,
    /// Compositing: time outside communication calls (encoding, decoding, `over`), time inside
    /// them (on `sequential` this includes other units' turns and means nothing; use the
    /// modelled time), and the traffic, in total and per round.
    pub composite_ms: f64,
    pub composite_comm_ms: f64,
    pub composite_messages_sent: u64,
    pub composite_bytes_sent: u64,
    pub composite_messages_received: u64,
    pub composite_bytes_received: u64,
    pub composite_rounds: Vec<RoundTraffic>,
    /// Final gather: the rectangle of this unit's composited piece, its bytes on the wire and
    /// the time inside the gather.
    pub final_rect: [usize; 4],
    pub gather_bytes: usize,
    pub gather_ms: f64,
    /// The unit's brick cache in this frame (a memory budget, or a brick store): hits, loads,
    /// the budget and its high-water mark. Waiting for bricks is part of `render_ms`.
    pub cache: Option<CacheRecord>,
}

/// A sort-last frame as the display unit sees it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SortLastReport {
    pub method: CompositeMethod,
    pub rle: bool,
    pub units: Vec<SortLastUnitStats>,
    /// Wall time of the frame at the display unit (render to assembled image).
    pub wall_ms: f64,
}

impl SortLastReport {
    fn slowest(&self, f: impl Fn(&SortLastUnitStats) -> f64) -> f64 {
        self.units.iter().map(f).fold(0.0, f64::max)
    }

    /// Slowest and fastest unit render time (ms).
    pub fn render_spread(&self) -> (f64, f64) {
        let fastest = self.units.iter().map(|u| u.render_ms).fold(f64::INFINITY, f64::min);
        (self.slowest(|u| u.render_ms), fastest)
    }

    /// The frame's stages: rendering the regions, compositing (each unit's arithmetic and
    /// its rounds of messages), and the final gather at rank 0.
    pub fn stages(&self) -> Vec<Stage> {
        let composite = self
            .units
            .iter()
            .map(|u| UnitStage { compute_ms: u.composite_ms, rounds: u.composite_rounds.clone() })
            .collect();
        vec![
            Stage::compute("render", self.units.iter().map(|u| u.render_ms)),
            Stage { name: "composite".into(), units: composite, collectives: Vec::new() },
            Stage::compute("gather", self.units.iter().map(|_| 0.0)).then(Collective::Gather {
                sizes: self.units.iter().map(|u| u.gather_bytes as u64).collect(),
                root: 0,
            }),
        ]
    }

    /// The compositing stage on `net` (ms).
    pub fn modelled_composite_ms(&self, net: &NetworkModel) -> f64 {
        self.stages()[1].modelled_ms(net)
    }

    /// The final gather on `net` (ms).
    pub fn modelled_gather_ms(&self, net: &NetworkModel) -> f64 {
        self.stages()[2].modelled_ms(net)
    }

    /// The frame time on a cluster whose units compute as measured here and whose messages
    /// cost what `net` says (ms): the sum of its [`stages`](Self::stages).
    pub fn modelled_ms(&self, net: &NetworkModel) -> f64 {
        stages::modelled_ms(&self.stages(), net)
    }
}
