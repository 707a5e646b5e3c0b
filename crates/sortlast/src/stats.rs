//! What each unit did in a sort-last frame, and the frame's time on a cluster whose network is
//! priced by a [`NetworkModel`] (as `sortfirst-cluster`'s reports do for sort-first), so that
//! benchmarks can project gigabit, SDR and DDR InfiniBand times (paper Fig. 11).

use crate::composite::RoundTraffic;
use crate::frame::CompositeMethod;
use crate::kd::BrickBox;
use serde::{Deserialize, Serialize};
use sortfirst_cache::CacheRecord;
use sortfirst_comm::NetworkModel;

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

impl SortLastUnitStats {
    /// This unit's compositing traffic on `net` (ms): its rounds one after another, each as long
    /// as the longer of its sending and its receiving.
    pub fn modelled_composite_comm_ms(&self, net: &NetworkModel) -> f64 {
        self.composite_rounds.iter().map(|r| r.time_s(net)).sum::<f64>() * 1e3
    }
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

    /// The compositing stage on `net` (ms): the slowest unit's compositing compute plus its
    /// traffic priced by `net`. Waiting for a late partner is not modelled (a lower bound).
    pub fn modelled_composite_ms(&self, net: &NetworkModel) -> f64 {
        self.slowest(|u| u.composite_ms + u.modelled_composite_comm_ms(net))
    }

    /// The final gather on `net` (ms): rank 0 receives every other unit's piece in turn.
    pub fn modelled_gather_ms(&self, net: &NetworkModel) -> f64 {
        let sizes: Vec<u64> = self.units.iter().map(|u| u.gather_bytes as u64).collect();
        net.gather_time(&sizes, 0) * 1e3
    }

    /// The frame time on a cluster whose units compute as measured here and whose messages
    /// cost what `net` says (ms): the slowest render, then compositing, then the final gather.
    pub fn modelled_ms(&self, net: &NetworkModel) -> f64 {
        self.slowest(|u| u.render_ms) + self.modelled_composite_ms(net) + self.modelled_gather_ms(net)
    }
}
