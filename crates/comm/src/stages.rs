//! The one account of a frame's modelled time, for every distribution: a frame is a sequence
//! of [`Stage`]s; in each, every unit computes and exchanges its own messages, then the units
//! take part in the stage's collectives. Priced by a [`NetworkModel`], a stage lasts as long
//! as its slowest unit (compute plus its own traffic) plus its collectives, and the frame is
//! the sum of its stages. Units compute as measured on this machine (on `sequential`, each
//! alone); communication is what the model says, since waiting for the other units' turns is
//! not a cost of the cluster being modelled.

use crate::network::NetworkModel;
use serde::{Deserialize, Serialize};

/// One stage of a frame: what each unit did in it, and the collectives that end it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Stage {
    /// What the stage does ("balance", "render", "composite", "gather").
    pub name: String,
    /// Each unit's part, in rank order.
    pub units: Vec<UnitStage>,
    /// Collectives all units take part in after their own work, one after another.
    pub collectives: Vec<Collective>,
}

/// One unit's part of a stage: its compute time and its point-to-point rounds.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UnitStage {
    /// Time outside communication calls (ms).
    pub compute_ms: f64,
    /// The unit's rounds of messages, one after another.
    pub rounds: Vec<RoundTraffic>,
}

/// The traffic of one unit in one round of point-to-point messages.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RoundTraffic {
    pub messages_sent: u64,
    pub bytes_sent: u64,
    pub messages_received: u64,
    pub bytes_received: u64,
}

/// A collective among all units of a stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Collective {
    /// Every unit receives every unit's block; `sizes[r]`: the bytes of unit `r`'s block.
    AllGather { sizes: Vec<u64> },
    /// `root` receives every other unit's block.
    Gather { sizes: Vec<u64>, root: usize },
}

impl RoundTraffic {
    /// The round's time on `net` (s): sending and receiving overlap on a full-duplex link, so
    /// the longer of the two.
    pub fn time_s(&self, net: &NetworkModel) -> f64 {
        net.transfer_time(self.bytes_sent, self.messages_sent)
            .max(net.transfer_time(self.bytes_received, self.messages_received))
    }
}

impl UnitStage {
    /// Compute alone, no messages.
    pub fn compute(compute_ms: f64) -> Self {
        Self { compute_ms, rounds: Vec::new() }
    }

    /// The unit's time in the stage on `net` (ms): compute, then its rounds.
    pub fn modelled_ms(&self, net: &NetworkModel) -> f64 {
        self.compute_ms + self.rounds.iter().map(|r| r.time_s(net)).sum::<f64>() * 1e3
    }
}

impl Collective {
    /// The collective's time on `net` (s), by the algorithms of [`NetworkModel`]. A collective
    /// that moves no bytes is not run and costs nothing.
    pub fn time_s(&self, net: &NetworkModel) -> f64 {
        match self {
            Collective::AllGather { sizes } if sizes.iter().any(|&b| b > 0) => net.all_gather_time(sizes),
            Collective::Gather { sizes, root } => net.gather_time(sizes, *root),
            Collective::AllGather { .. } => 0.0,
        }
    }
}

impl Stage {
    /// A stage of `name` in which every unit only computes, `compute_ms[r]` for unit `r`.
    pub fn compute(name: &str, compute_ms: impl IntoIterator<Item = f64>) -> Self {
        Self {
            name: name.into(),
            units: compute_ms.into_iter().map(UnitStage::compute).collect(),
            collectives: Vec::new(),
        }
    }

    /// The stage with `collective` added after the units' work.
    pub fn then(mut self, collective: Collective) -> Self {
        self.collectives.push(collective);
        self
    }

    /// The stage's time on `net` (ms): the slowest unit's compute and own traffic, then the
    /// collectives. Waiting for a late partner is not modelled (a lower bound).
    pub fn modelled_ms(&self, net: &NetworkModel) -> f64 {
        let slowest = self.units.iter().map(|u| u.modelled_ms(net)).fold(0.0, f64::max);
        slowest + self.collectives.iter().map(|c| c.time_s(net)).sum::<f64>() * 1e3
    }
}

/// The frame time of `stages` on `net` (ms): their modelled times, one after another.
pub fn modelled_ms(stages: &[Stage], net: &NetworkModel) -> f64 {
    stages.iter().map(|s| s.modelled_ms(net)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stage_is_its_slowest_unit_plus_its_collectives() {
        let net = NetworkModel::new("test", 1e-3, 1e6);
        let mut s = Stage::compute("render", [2.0, 5.0, 3.0]);
        assert_eq!(s.modelled_ms(&net), 5.0);
        // Unit 0 sends 4 kB in one message: 1 ms latency + 4 ms, so it is now the slowest.
        s.units[0].rounds.push(RoundTraffic { messages_sent: 1, bytes_sent: 4000, ..Default::default() });
        assert!((s.modelled_ms(&net) - 7.0).abs() < 1e-9);
        // A gather of 1 kB from each of the two other units at root 0: 2 × 2 ms.
        let s = s.then(Collective::Gather { sizes: vec![5000, 1000, 1000], root: 0 });
        assert!((s.modelled_ms(&net) - 11.0).abs() < 1e-9);
        let empty = Stage::compute("balance", [1.0, 1.0, 1.0]).then(Collective::AllGather { sizes: vec![0; 3] });
        assert_eq!(modelled_ms(&[s, empty], &net), 11.0 + 1.0);
    }

    #[test]
    fn a_round_sends_and_receives_at_once() {
        let net = NetworkModel::new("test", 0.0, 1e3);
        let r = RoundTraffic { messages_sent: 1, bytes_sent: 2000, messages_received: 3, bytes_received: 1000 };
        assert_eq!(r.time_s(&net), 2.0);
    }
}
