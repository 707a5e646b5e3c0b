//! A latency–bandwidth model of a cluster interconnect, to price the
//! communication of a frame run on the sequential virtual cluster.
//!
//! One message of `b` bytes costs `latency + b / bandwidth` (the Hockney
//! model). The collectives are priced by the algorithms documented on each
//! method; links are full duplex and each unit has one link. The presets are
//! *assumptions* for the era of the interconnects named, not measurements of
//! this machine:
//!
//! * `gigabit`: 1 Gbit/s Ethernet carries 125 MB/s raw; TCP/IP over
//!   1500-byte frames delivers 1448 payload bytes per 1538 on the wire
//!   (94 %), about 117 MB/s = 112 MiB/s. One-way MPI latency over TCP on such
//!   networks is typically 30–60 µs; 50 µs assumed.
//! * `sdr-infiniband`: 4x SDR signals 10 Gbit/s; 8b/10b coding leaves
//!   8 Gbit/s = 1 GB/s of data. MPI achieves about 95 % of that for large
//!   messages (0.95 GB/s assumed, the same efficiency as DDR below), with
//!   about 2 µs one-way latency.
//! * `ddr-infiniband`: 4x DDR signals 20 Gbit/s, 16 Gbit/s = 2 GB/s of data;
//!   about 1.9 GB/s achieved, about 1.5 µs latency.
//!
//! The link rates and the 8b/10b coding are those of the InfiniBand and
//! IEEE 802.3 specifications; the efficiencies and latencies are typical
//! published MPI ping-pong figures (e.g. OSU micro-benchmarks) for
//! PCIe-attached adapters of that generation.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// An interconnect: per-message latency and per-link bandwidth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetworkModel {
    /// Name used in reports and by [`FromStr`].
    pub name: String,
    /// One-way latency of one message, seconds.
    pub latency_s: f64,
    /// Effective payload bandwidth of one link, bytes per second.
    pub bandwidth_bytes_per_s: f64,
}

impl NetworkModel {
    /// A custom model.
    pub fn new(name: impl Into<String>, latency_s: f64, bandwidth_bytes_per_s: f64) -> Self {
        Self { name: name.into(), latency_s, bandwidth_bytes_per_s }
    }

    /// 1 Gbit/s Ethernet: 112 MiB/s effective, 50 µs latency.
    pub fn gigabit() -> Self {
        Self::new("gigabit", 50e-6, 112.0 * 1024.0 * 1024.0)
    }

    /// 4x SDR InfiniBand: 8 Gbit/s data, 0.95 GB/s effective, 2 µs latency.
    pub fn sdr_infiniband() -> Self {
        Self::new("sdr-infiniband", 2e-6, 0.95e9)
    }

    /// 4x DDR InfiniBand: 16 Gbit/s data, 1.9 GB/s effective, 1.5 µs latency.
    pub fn ddr_infiniband() -> Self {
        Self::new("ddr-infiniband", 1.5e-6, 1.9e9)
    }

    /// The presets, in the order gigabit, SDR, DDR.
    pub fn presets() -> Vec<Self> {
        vec![Self::gigabit(), Self::sdr_infiniband(), Self::ddr_infiniband()]
    }

    /// Time to move `bytes` in `messages` messages over one link, one after
    /// another: `messages · latency + bytes / bandwidth`.
    pub fn transfer_time(&self, bytes: u64, messages: u64) -> f64 {
        messages as f64 * self.latency_s + bytes as f64 / self.bandwidth_bytes_per_s
    }

    /// One point-to-point message of `bytes`.
    pub fn send_time(&self, bytes: u64) -> f64 {
        self.transfer_time(bytes, 1)
    }

    /// Gather of `sizes[r]` bytes from each unit `r` to `root`: the root's
    /// link receives the `n − 1` other messages one after another, so the
    /// time is the sum of their message times (the root's own part is local).
    pub fn gather_time(&self, sizes: &[u64], root: usize) -> f64 {
        sizes.iter().enumerate().filter(|(r, _)| *r != root).map(|(_, &b)| self.send_time(b)).sum()
    }

    /// All-gather of `sizes[r]` bytes from each unit, as a ring: in each of
    /// `n − 1` steps every unit forwards one block to its successor, all
    /// links busy at once, so a step lasts as long as its largest block:
    /// `(n − 1) · (latency + max(sizes) / bandwidth)`. For equal blocks this
    /// is the usual `(n−1)·latency + (n−1)/n · total / bandwidth`.
    pub fn all_gather_time(&self, sizes: &[u64]) -> f64 {
        let steps = sizes.len().saturating_sub(1) as f64;
        let largest = sizes.iter().copied().max().unwrap_or(0);
        steps * self.send_time(largest)
    }

    /// Broadcast of `bytes` from one unit to `n` units along a binomial tree:
    /// `⌈log2 n⌉` rounds of one message each.
    pub fn broadcast_time(&self, bytes: u64, n: usize) -> f64 {
        tree_rounds(n) as f64 * self.send_time(bytes)
    }

    /// Barrier on `n` units as a dissemination barrier: `⌈log2 n⌉` rounds of
    /// one empty message.
    pub fn barrier_time(&self, n: usize) -> f64 {
        tree_rounds(n) as f64 * self.latency_s
    }
}

/// `⌈log2 n⌉`, 0 for `n <= 1`.
fn tree_rounds(n: usize) -> u32 {
    if n <= 1 {
        0
    } else {
        usize::BITS - (n - 1).leading_zeros()
    }
}

impl fmt::Display for NetworkModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name)
    }
}

/// A name that [`FromStr`] does not know.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown network {0:?}: expected gigabit, sdr, ddr or measured")]
pub struct UnknownNetwork(pub String);

impl FromStr for NetworkModel {
    type Err = UnknownNetwork;

    /// `gigabit` (also `gige`, `1g`, `ethernet`), `sdr` (`sdr-infiniband`,
    /// `sdr-ib`), `ddr` (`ddr-infiniband`, `ddr-ib`); case-insensitive.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "gigabit" | "gige" | "1g" | "ethernet" => Ok(Self::gigabit()),
            "sdr" | "sdr-infiniband" | "sdr-ib" => Ok(Self::sdr_infiniband()),
            "ddr" | "ddr-infiniband" | "ddr-ib" => Ok(Self::ddr_infiniband()),
            _ => Err(UnknownNetwork(s.to_string())),
        }
    }
}

/// The value of a `--network gigabit|sdr|ddr|measured` option: price
/// communication with a model, or use the communication times measured by
/// the backend (meaningful on `threads` and MPI, not on `sequential`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum NetworkChoice {
    /// Price communication with this model.
    Model(NetworkModel),
    /// Use measured communication times.
    Measured,
}

impl NetworkChoice {
    /// The model, unless measured times were chosen.
    pub fn model(&self) -> Option<&NetworkModel> {
        match self {
            NetworkChoice::Model(m) => Some(m),
            NetworkChoice::Measured => None,
        }
    }
}

impl FromStr for NetworkChoice {
    type Err = UnknownNetwork;

    /// `measured`, or any name [`NetworkModel`] parses.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.trim().eq_ignore_ascii_case("measured") {
            Ok(NetworkChoice::Measured)
        } else {
            s.parse().map(NetworkChoice::Model)
        }
    }
}

impl fmt::Display for NetworkChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NetworkChoice::Model(m) => m.fmt(f),
            NetworkChoice::Measured => f.write_str("measured"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1e-9)
    }

    #[test]
    fn presets_match_their_documented_figures() {
        let g = NetworkModel::gigabit();
        assert_eq!(g.bandwidth_bytes_per_s, 117_440_512.0);
        assert_eq!(g.latency_s, 50e-6);
        let s = NetworkModel::sdr_infiniband();
        assert!(s.bandwidth_bytes_per_s <= 1e9 && s.bandwidth_bytes_per_s >= 0.9e9);
        assert_eq!(s.latency_s, 2e-6);
        let d = NetworkModel::ddr_infiniband();
        assert!(d.bandwidth_bytes_per_s <= 2e9 && d.bandwidth_bytes_per_s >= 1.8e9);
        assert_eq!(d.latency_s, 1.5e-6);
        assert!(g.bandwidth_bytes_per_s < s.bandwidth_bytes_per_s);
        assert!(s.bandwidth_bytes_per_s < d.bandwidth_bytes_per_s);
    }

    #[test]
    fn transfer_time_is_latency_plus_bytes_over_bandwidth() {
        let m = NetworkModel::new("t", 1e-3, 1e6);
        assert!(close(m.transfer_time(0, 0), 0.0));
        assert!(close(m.transfer_time(1_000_000, 1), 1.001));
        assert!(close(m.transfer_time(2_000_000, 4), 2.004));
        assert!(close(m.send_time(500_000), 0.501));
    }

    #[test]
    fn gather_sums_the_non_root_messages() {
        let m = NetworkModel::new("t", 1e-3, 1e6);
        let sizes = [1_000_000, 2_000_000, 3_000_000];
        assert!(close(m.gather_time(&sizes, 0), 2.001 + 3.001));
        assert!(close(m.gather_time(&sizes, 2), 1.001 + 2.001));
        assert!(close(m.gather_time(&[5], 0), 0.0));
    }

    #[test]
    fn ring_all_gather_and_trees() {
        let m = NetworkModel::new("t", 1e-3, 1e6);
        assert!(close(m.all_gather_time(&[1000, 3000, 2000, 0]), 3.0 * (1e-3 + 3e-3)));
        assert!(close(m.all_gather_time(&[7]), 0.0));
        assert!(close(m.all_gather_time(&[]), 0.0));
        assert_eq!(tree_rounds(0), 0);
        assert_eq!(tree_rounds(1), 0);
        assert_eq!(tree_rounds(2), 1);
        assert_eq!(tree_rounds(3), 2);
        assert_eq!(tree_rounds(8), 3);
        assert_eq!(tree_rounds(9), 4);
        assert!(close(m.broadcast_time(1000, 8), 3.0 * 2e-3));
        assert!(close(m.barrier_time(64), 6.0 * 1e-3));
    }

    #[test]
    fn parses_the_command_line_names() {
        for (s, name) in [
            ("gigabit", "gigabit"),
            ("GigE", "gigabit"),
            ("sdr", "sdr-infiniband"),
            ("sdr-infiniband", "sdr-infiniband"),
            ("ddr", "ddr-infiniband"),
            ("DDR-IB", "ddr-infiniband"),
        ] {
            let c: NetworkChoice = s.parse().unwrap();
            assert_eq!(c.model().unwrap().name, name, "{s}");
            // Display round-trips.
            assert_eq!(c.to_string().parse::<NetworkChoice>().unwrap(), c);
        }
        assert_eq!("measured".parse::<NetworkChoice>().unwrap(), NetworkChoice::Measured);
        assert_eq!(NetworkChoice::Measured.to_string(), "measured");
        assert!(NetworkChoice::Measured.model().is_none());
        let err = "token-ring".parse::<NetworkChoice>().unwrap_err();
        assert!(err.to_string().contains("token-ring"));
        assert!("measured".parse::<NetworkModel>().is_err());
    }
}
