//! A small cache of decoded chunks, shared by the threads reading bricks from one store.
//!
//! A brick's stored region reaches one voxel into the chunks before it and two into the chunks
//! after it along each axis (its ghost layer and the shared boundary position), so reading a
//! brick touches up to 27 chunks, and neighbouring bricks touch the same ones. Without a cache
//! each chunk would be read and decompressed once per brick that touches it (up to 8 times for
//! a full traversal). The cache keeps the most recently used decoded chunks up to a byte budget
//! and evicts the least recently used.

use sortfirst_volume::VoxelData;
use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex};

/// How often the cache answered, for tuning the budget.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CacheStats {
    /// Chunks found decoded in the cache.
    pub hits: u64,
    /// Chunks read and decoded from the store.
    pub misses: u64,
    /// Decoded bytes held now.
    pub bytes: usize,
}

/// Least-recently-used decoded chunks, keyed by the chunk's linear index, within `capacity`
/// bytes. A capacity of 0 keeps nothing.
pub(crate) struct ChunkCache {
    capacity: usize,
    inner: Mutex<Inner>,
}

#[derive(Default)]
struct Inner {
    /// Chunk index to (data, tick of last use).
    entries: HashMap<usize, (Arc<VoxelData>, u64)>,
    /// Tick of last use to chunk index: the eviction order.
    order: BTreeMap<u64, usize>,
    tick: u64,
    stats: CacheStats,
}

impl ChunkCache {
    pub fn new(capacity: usize) -> Self {
        Self { capacity, inner: Mutex::new(Inner::default()) }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        // A panic while holding the lock leaves the maps consistent (every update is complete
        // before the next may panic), so a poisoned lock is taken over rather than propagated.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The chunk if cached (marking it used), counting a hit or a miss.
    pub fn get(&self, chunk: usize) -> Option<Arc<VoxelData>> {
        let mut g = self.lock();
        let inner = &mut *g;
        inner.tick += 1;
        let tick = inner.tick;
        match inner.entries.get_mut(&chunk) {
            Some((data, used)) => {
                inner.order.remove(used);
                *used = tick;
                inner.order.insert(tick, chunk);
                inner.stats.hits += 1;
                Some(data.clone())
            }
            None => {
                inner.stats.misses += 1;
                None
            }
        }
    }

    /// Keeps a decoded chunk, evicting the least recently used ones to stay within capacity.
    pub fn insert(&self, chunk: usize, data: Arc<VoxelData>) {
        let size = data.size_bytes();
        if size > self.capacity {
            return;
        }
        let mut g = self.lock();
        let inner = &mut *g;
        inner.tick += 1;
        let tick = inner.tick;
        if let Some((old, used)) = inner.entries.insert(chunk, (data, tick)) {
            // Another thread decoded the same chunk meanwhile: replace it.
            inner.order.remove(&used);
            inner.stats.bytes -= old.size_bytes();
        }
        inner.order.insert(tick, chunk);
        inner.stats.bytes += size;
        while inner.stats.bytes > self.capacity {
            let Some((_, victim)) = inner.order.pop_first() else { break };
            if let Some((old, _)) = inner.entries.remove(&victim) {
                inner.stats.bytes -= old.size_bytes();
            }
        }
    }

    pub fn stats(&self) -> CacheStats {
        self.lock().stats
    }

    pub fn clear(&self) {
        let mut g = self.lock();
        g.entries.clear();
        g.order.clear();
        g.stats.bytes = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evicts_least_recently_used_within_capacity() {
        let chunk = || Arc::new(VoxelData::U8(vec![0; 10]));
        let cache = ChunkCache::new(25);
        cache.insert(1, chunk());
        cache.insert(2, chunk());
        assert!(cache.get(1).is_some()); // 1 is now more recent than 2
        cache.insert(3, chunk()); // 30 bytes > 25: evicts 2
        assert!(cache.get(2).is_none());
        assert!(cache.get(1).is_some() && cache.get(3).is_some());
        let s = cache.stats();
        assert_eq!((s.hits, s.misses, s.bytes), (3, 1, 20));
        let none = ChunkCache::new(0);
        none.insert(1, chunk());
        assert!(none.get(1).is_none());
    }
}
