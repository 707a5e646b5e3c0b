//! A loader that checks the budget from inside the loads and logs what it loaded.

#![allow(dead_code)]

use sortfirst_cache::Loader;
use std::sync::atomic::{AtomicUsize, Ordering::SeqCst};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// A brick value that knows its brick and gives its bytes back to `live` when dropped.
#[derive(Debug)]
pub struct Tracked {
    pub brick: usize,
    pub bytes: usize,
    live: Arc<AtomicUsize>,
}

impl Drop for Tracked {
    fn drop(&mut self) {
        self.live.fetch_sub(self.bytes, SeqCst);
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TestError(pub usize);

impl std::fmt::Display for TestError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "disk error under brick {}", self.0)
    }
}

impl std::error::Error for TestError {}

/// What the test keeps of a loader moved into a cache.
#[derive(Clone, Default)]
pub struct Probe {
    /// Bytes of values alive anywhere (cache, channel, caller).
    pub live: Arc<AtomicUsize>,
    /// The most `live` ever was, measured as each load allocates.
    pub peak: Arc<AtomicUsize>,
    /// Loads that found `live` above the budget.
    pub over: Arc<AtomicUsize>,
    /// Bricks loaded, in the order loads started.
    pub log: Arc<Mutex<Vec<usize>>>,
}

impl Probe {
    pub fn log(&self) -> Vec<usize> {
        self.log.lock().unwrap().clone()
    }

    pub fn clear_log(&self) {
        self.log.lock().unwrap().clear();
    }
}

pub struct TestLoader {
    pub sizes: Vec<usize>,
    pub budget: usize,
    pub probe: Probe,
    pub fail: Option<usize>,
    pub panic_on: Option<usize>,
    pub delay: Duration,
}

impl TestLoader {
    pub fn new(sizes: Vec<usize>, budget: usize) -> (Self, Probe) {
        let probe = Probe::default();
        let l = TestLoader { sizes, budget, probe: probe.clone(), fail: None, panic_on: None, delay: Duration::ZERO };
        (l, probe)
    }
}

impl Loader<Tracked> for TestLoader {
    type Error = TestError;

    fn bytes(&self, brick: usize) -> usize {
        self.sizes[brick]
    }

    fn load(&self, brick: usize) -> Result<Arc<Tracked>, TestError> {
        self.probe.log.lock().unwrap().push(brick);
        if !self.delay.is_zero() {
            std::thread::sleep(self.delay);
        }
        if self.fail == Some(brick) {
            return Err(TestError(brick));
        }
        if self.panic_on == Some(brick) {
            panic!("the loader panicked on purpose");
        }
        let bytes = self.sizes[brick];
        let now = self.probe.live.fetch_add(bytes, SeqCst) + bytes;
        self.probe.peak.fetch_max(now, SeqCst);
        if now > self.budget {
            self.probe.over.fetch_add(1, SeqCst);
        }
        Ok(Arc::new(Tracked { brick, bytes, live: Arc::clone(&self.probe.live) }))
    }
}
