//! [`FrameStats`]: what one frame cost the cache, and the Table 1 measure over an animation.

use serde::{Deserialize, Serialize};
use std::time::Duration;

/// One frame of one unit.
///
/// Counting: every requested brick (duplicates removed) is a *hit* (resident, or already
/// being loaded, when the frame issued it) or a *miss* (loaded because the frame requested
/// it): `hits + misses == requested`. Precached bricks are not misses, so `misses` is the
/// paper's "cache misses" of Table 1. Loads that finish in the background are counted in the
/// frame during which the cache collects them (`precached`, `bytes_loaded`, `load_time`), so
/// with background threads a precache issued in one frame may be counted in the next.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameStats {
    /// Distinct bricks requested.
    pub requested: usize,
    /// Requested bricks handed to the renderer (all of them, unless the frame ended early or
    /// a load failed).
    pub served: usize,
    /// Requested bricks resident (or already loading) when issued.
    pub hits: usize,
    /// Requested bricks loaded because they were requested; includes `reloaded`.
    pub misses: usize,
    /// Misses of bricks that were resident when the frame began but had to be evicted before
    /// their turn, to make room for bricks the frame needed earlier (streaming only).
    pub reloaded: usize,
    /// Bricks loaded ahead of need (proximity policy) and collected this frame.
    pub precached: usize,
    /// Precaches (or loads of an earlier frame no longer needed) whose load failed; a
    /// requested brick's failure is an error instead.
    pub precache_failures: usize,
    /// Resident bricks evicted this frame.
    pub evictions: usize,
    /// Bytes of the loads collected this frame.
    pub bytes_loaded: usize,
    /// Summed duration of the loads collected this frame (on whichever thread ran them).
    pub load_time: Duration,
    /// How long the caller was blocked in the cache waiting for loads (with `threads = 0`:
    /// the time of the loads run inline).
    pub waited: Duration,
    /// Resident bytes when the frame ended.
    pub resident_bytes: usize,
    /// The most bytes resident or reserved for loads at any instant of the frame; never more
    /// than the budget.
    pub high_water_bytes: usize,
    /// The frame's requested bricks together are larger than the budget, so they were served
    /// in several groups, earlier groups released to make room for later ones.
    pub streamed: bool,
    /// Groups handed out by `next_group` or batches by `next_batch` (0 if the caller took
    /// bricks by `next_ready`).
    pub groups: usize,
}

impl FrameStats {
    /// Load time the caller did not wait for: overlapped with its rendering, or with other
    /// loads on the other loader threads (zero with `threads = 0`).
    pub fn hidden(&self) -> Duration {
        self.load_time.saturating_sub(self.waited)
    }

    /// All bricks loaded this frame, requested or ahead.
    pub fn loads(&self) -> usize {
        self.misses + self.precached
    }

    /// Adds the statistics of a later request of the same frame (a unit that requests its
    /// bricks chunk by chunk): counts and durations add up, the high-water mark is the larger,
    /// the resident bytes are the later.
    pub fn merge(&mut self, later: &FrameStats) {
        self.requested += later.requested;
        self.served += later.served;
        self.hits += later.hits;
        self.misses += later.misses;
        self.reloaded += later.reloaded;
        self.precached += later.precached;
        self.precache_failures += later.precache_failures;
        self.evictions += later.evictions;
        self.bytes_loaded += later.bytes_loaded;
        self.load_time += later.load_time;
        self.waited += later.waited;
        self.resident_bytes = later.resident_bytes;
        self.high_water_bytes = self.high_water_bytes.max(later.high_water_bytes);
        self.streamed |= later.streamed;
        self.groups += later.groups;
    }

    /// The same statistics with the durations set to zero: what a deterministic replay must
    /// reproduce exactly.
    pub fn without_times(&self) -> FrameStats {
        FrameStats { load_time: Duration::ZERO, waited: Duration::ZERO, ..self.clone() }
    }
}

/// A unit's brick cache in one frame (§4.2), as the reports of every distribution give it: the
/// [`FrameStats`] of the frame in milliseconds, with the budget.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CacheRecord {
    pub budget_bytes: usize,
    /// Requested bricks found resident, and loaded on request (Table 1's misses).
    pub hits: usize,
    pub misses: usize,
    /// Bricks loaded ahead (proximity) and evicted.
    pub precached: usize,
    pub evictions: usize,
    /// Time the loads took (summed over the loader threads), the time the unit waited for
    /// bricks, and the difference (load time overlapped with rendering or with other loads).
    pub load_ms: f64,
    pub wait_ms: f64,
    pub hidden_ms: f64,
    pub resident_bytes: usize,
    /// The most bytes resident or being loaded at any instant (never above the budget).
    pub high_water_bytes: usize,
    /// The working set exceeded the budget: bricks were streamed through it. `groups`: the
    /// batches (render passes) the bricks came in.
    pub streamed: bool,
    pub groups: usize,
}

impl CacheRecord {
    pub fn new(s: &FrameStats, budget_bytes: usize) -> Self {
        CacheRecord {
            budget_bytes,
            hits: s.hits,
            misses: s.misses,
            precached: s.precached,
            evictions: s.evictions,
            load_ms: s.load_time.as_secs_f64() * 1e3,
            wait_ms: s.waited.as_secs_f64() * 1e3,
            hidden_ms: s.hidden().as_secs_f64() * 1e3,
            resident_bytes: s.resident_bytes,
            high_water_bytes: s.high_water_bytes,
            streamed: s.streamed,
            groups: s.groups,
        }
    }
}

/// Table 1's measure: the percentage of `frames` whose misses exceed `threshold` bricks
/// ("the percentage of frames of an animation where the cache misses exceed the threshold").
/// 0 for no frames.
pub fn percent_frames_above(frames: &[FrameStats], threshold: usize) -> f64 {
    if frames.is_empty() {
        return 0.0;
    }
    let above = frames.iter().filter(|f| f.misses > threshold).count();
    100.0 * above as f64 / frames.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentage_above_threshold() {
        let f = |misses| FrameStats { misses, ..FrameStats::default() };
        let frames = [f(0), f(3), f(4), f(9)];
        assert_eq!(percent_frames_above(&frames, 3), 50.0);
        assert_eq!(percent_frames_above(&frames, 9), 0.0);
        assert_eq!(percent_frames_above(&[], 1), 0.0);
        let s = FrameStats { load_time: Duration::from_millis(5), waited: Duration::from_millis(2), ..f(1) };
        assert_eq!(s.hidden(), Duration::from_millis(3));
        assert_eq!(s.without_times(), f(1));
    }
}
