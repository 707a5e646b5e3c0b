//! [`Budget`]: the bytes one render unit may keep resident (the paper's 850 MB of texture
//! memory per node, §6.1), and the ledger that keeps every load inside it.
//!
//! The ledger counts two kinds of bytes: *resident* (values the cache holds) and *loading*
//! (reserved for a load that has been started but has not finished). A load reserves its bytes
//! before it starts, so `resident + loading <= budget` holds at every instant, background
//! loads included: a loader thread never allocates memory the budget has not granted.

use std::fmt;

/// A memory budget in bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Budget(usize);

impl Budget {
    pub const fn bytes(bytes: usize) -> Self {
        Budget(bytes)
    }

    /// `mib` mebibytes (2^20 bytes), saturating.
    pub const fn mib(mib: usize) -> Self {
        Budget(mib.saturating_mul(1 << 20))
    }

    pub const fn get(self) -> usize {
        self.0
    }
}

impl fmt::Display for Budget {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} bytes", self.0)
    }
}

/// Resident and reserved bytes against a budget, with the high-water marks of their sum.
#[derive(Clone, Debug)]
pub(crate) struct Ledger {
    budget: usize,
    resident: usize,
    loading: usize,
    peak: usize,
    frame_peak: usize,
}

impl Ledger {
    pub(crate) fn new(budget: Budget) -> Self {
        Ledger { budget: budget.get(), resident: 0, loading: 0, peak: 0, frame_peak: 0 }
    }

    pub(crate) fn budget(&self) -> usize {
        self.budget
    }

    pub(crate) fn resident(&self) -> usize {
        self.resident
    }

    /// Resident bytes plus bytes reserved for loads in flight.
    pub(crate) fn committed(&self) -> usize {
        self.resident + self.loading
    }

    pub(crate) fn free(&self) -> usize {
        self.budget - self.committed()
    }

    /// The largest `committed()` since the cache was made.
    pub(crate) fn peak(&self) -> usize {
        self.peak
    }

    /// The largest `committed()` since the last [`Ledger::begin_frame`].
    pub(crate) fn frame_peak(&self) -> usize {
        self.frame_peak
    }

    pub(crate) fn begin_frame(&mut self) {
        self.frame_peak = self.committed();
    }

    /// Reserves `bytes` for a load; false (and nothing reserved) when they do not fit.
    pub(crate) fn reserve(&mut self, bytes: usize) -> bool {
        if bytes > self.free() {
            return false;
        }
        self.loading += bytes;
        let committed = self.committed();
        self.peak = self.peak.max(committed);
        self.frame_peak = self.frame_peak.max(committed);
        true
    }

    /// A reserved load finished: its bytes become resident.
    pub(crate) fn commit(&mut self, bytes: usize) {
        assert!(bytes <= self.loading, "ledger: committing {bytes} bytes with {} loading", self.loading);
        self.loading -= bytes;
        self.resident += bytes;
    }

    /// A reserved load failed or was cancelled: its reservation is returned.
    pub(crate) fn cancel(&mut self, bytes: usize) {
        assert!(bytes <= self.loading, "ledger: cancelling {bytes} bytes with {} loading", self.loading);
        self.loading -= bytes;
    }

    /// A resident value was evicted.
    pub(crate) fn evict(&mut self, bytes: usize) {
        assert!(bytes <= self.resident, "ledger: evicting {bytes} bytes with {} resident", self.resident);
        self.resident -= bytes;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reservations_never_exceed_the_budget() {
        let mut l = Ledger::new(Budget::bytes(100));
        assert!(l.reserve(60));
        assert!(!l.reserve(41));
        assert_eq!(l.committed(), 60);
        l.commit(60);
        assert_eq!((l.resident(), l.free()), (60, 40));
        assert!(l.reserve(40));
        l.cancel(40);
        l.evict(60);
        assert_eq!((l.committed(), l.peak()), (0, 100));
        l.begin_frame();
        assert_eq!(l.frame_peak(), 0);
    }

    #[test]
    fn mib_saturates() {
        assert_eq!(Budget::mib(850).get(), 850 << 20);
        assert_eq!(Budget::mib(usize::MAX).get(), usize::MAX);
    }
}
