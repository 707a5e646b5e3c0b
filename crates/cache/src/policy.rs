//! [`Policy`]: which bricks a unit keeps and which it loads ahead (§4.2, compared in §6.1).
//!
//! - [`Policy::Lru`]: "load them as they intersect the frustum and, once memory runs out,
//!   start swapping bricks out in LRU order". Nothing is loaded ahead, so every brick that
//!   enters the frustum is a miss in the frame it enters: loading comes in spurts.
//! - [`Policy::Proximity`]: rank bricks by the distance from their centre to the surface of
//!   the cone around the frustum; evict the farthest first, and on every frame precache up to
//!   `precache` of the nearest bricks not yet needed ("a user-specified limit on how many
//!   bricks can be precached in a frame prevents spikes in loading"). Table 1 uses limits of
//!   2 to 10 bricks; §6.5 uses 10 and 20.

use std::cmp::Ordering;
use std::fmt;
use std::str::FromStr;
use thiserror::Error;

/// The caching policy of a [`crate::BrickCache`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Policy {
    /// Load on request, evict the least recently used brick.
    #[default]
    Lru,
    /// Evict the brick farthest from the frustum's cone; after the frame's requests, precache
    /// up to `precache` of the nearest candidate bricks.
    Proximity { precache: usize },
}

impl Policy {
    /// The most bricks precached per frame (0 for LRU).
    pub fn precache_limit(self) -> usize {
        match self {
            Policy::Lru => 0,
            Policy::Proximity { precache } => precache,
        }
    }

    pub fn uses_distance(self) -> bool {
        matches!(self, Policy::Proximity { .. })
    }
}

impl fmt::Display for Policy {
    /// `lru` or `proximity:N`, as [`FromStr`] reads them.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Policy::Lru => f.write_str("lru"),
            Policy::Proximity { precache } => write!(f, "proximity:{precache}"),
        }
    }
}

/// A `--cache` value that names no policy.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
#[error("unknown cache policy {given:?}: expected lru or proximity:N (N bricks precached per frame)")]
pub struct UnknownPolicy {
    pub given: String,
}

impl FromStr for Policy {
    type Err = UnknownPolicy;

    /// `lru`, or `proximity:N` / `proximity=N` with `N` the precache limit (ASCII case
    /// ignored). Plain `proximity` precaches 10 bricks per frame (§6.5's smaller data set).
    fn from_str(s: &str) -> Result<Self, UnknownPolicy> {
        let bad = || UnknownPolicy { given: s.to_owned() };
        let lower = s.trim().to_ascii_lowercase();
        if lower == "lru" {
            return Ok(Policy::Lru);
        }
        let rest = lower.strip_prefix("proximity").ok_or_else(bad)?;
        if rest.is_empty() {
            return Ok(Policy::Proximity { precache: 10 });
        }
        let n = rest.strip_prefix([':', '=']).ok_or_else(bad)?;
        n.parse().map(|precache| Policy::Proximity { precache }).map_err(|_| bad())
    }
}

/// A resident brick that may be evicted, with what the policies rank it by.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Evictable {
    pub brick: usize,
    pub bytes: usize,
    /// Proximity key ([`crate::BrickLayout::distance`]); `+∞` for bricks that are not
    /// candidates this frame (culled for the transfer function) or when no bound is known.
    pub dist: f32,
    /// Logical time of the last use (a tick counter).
    pub last_used: u64,
}

/// Sorts `items` so that the first is evicted first. LRU: oldest use first. Proximity:
/// farthest first, ties (e.g. all `+∞`) broken by oldest use. The brick index breaks the
/// remaining ties, so the order is deterministic.
pub(crate) fn sort_for_eviction(policy: Policy, items: &mut [Evictable]) {
    let lru = |a: &Evictable, b: &Evictable| a.last_used.cmp(&b.last_used).then(a.brick.cmp(&b.brick));
    match policy {
        Policy::Lru => items.sort_by(lru),
        Policy::Proximity { .. } => items.sort_by(|a, b| b.dist.total_cmp(&a.dist).then_with(|| lru(a, b))),
    }
}

/// Sorts precache candidates `(brick, dist)` nearest first, ties by brick index.
pub(crate) fn sort_for_precache(items: &mut [(usize, f32)]) {
    items.sort_by(|a, b| match a.1.total_cmp(&b.1) {
        Ordering::Equal => a.0.cmp(&b.0),
        o => o,
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_prints() {
        for p in [Policy::Lru, Policy::Proximity { precache: 0 }, Policy::Proximity { precache: 16 }] {
            assert_eq!(p.to_string().parse::<Policy>(), Ok(p));
        }
        assert_eq!("Proximity=4".parse::<Policy>(), Ok(Policy::Proximity { precache: 4 }));
        assert_eq!("proximity".parse::<Policy>(), Ok(Policy::Proximity { precache: 10 }));
        assert!("proximity:x".parse::<Policy>().is_err());
        assert!("mru".parse::<Policy>().is_err());
    }

    #[test]
    fn eviction_orders() {
        let e = |brick, dist, last_used| Evictable { brick, bytes: 1, dist, last_used };
        let mut v = vec![e(0, 1.0, 5), e(1, f32::INFINITY, 9), e(2, 3.0, 1), e(3, f32::INFINITY, 2)];
        sort_for_eviction(Policy::Lru, &mut v);
        assert_eq!(v.iter().map(|x| x.brick).collect::<Vec<_>>(), [2, 3, 0, 1]);
        sort_for_eviction(Policy::Proximity { precache: 1 }, &mut v);
        assert_eq!(v.iter().map(|x| x.brick).collect::<Vec<_>>(), [3, 1, 2, 0]);
        let mut c = vec![(4, 2.0), (1, -1.0), (3, 2.0)];
        sort_for_precache(&mut c);
        assert_eq!(c, [(1, -1.0), (3, 2.0), (4, 2.0)]);
    }
}
