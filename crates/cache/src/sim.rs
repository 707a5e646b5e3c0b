//! [`simulate`]: a unit's cache over a recorded animation, without rendering, for Table 1
//! (§6.1: "we look at how many frames in the animation need to load more bricks than the
//! threshold value").

use crate::budget::Budget;
use crate::cache::{BrickCache, CacheConfig, CacheError, FrameRequest};
use crate::cone::BrickLayout;
use crate::loader::Loader;
use crate::policy::Policy;
use crate::stats::FrameStats;
use std::convert::Infallible;
use std::sync::Arc;

/// A loader of nothing: bricks of the given sizes with `()` values.
#[derive(Clone, Debug)]
pub struct SizeOnlyLoader {
    sizes: Vec<usize>,
}

impl SizeOnlyLoader {
    pub fn new(sizes: Vec<usize>) -> Self {
        SizeOnlyLoader { sizes }
    }
}

impl Loader<()> for SizeOnlyLoader {
    type Error = Infallible;

    fn bytes(&self, brick: usize) -> usize {
        self.sizes[brick]
    }

    fn load(&self, _brick: usize) -> Result<Arc<()>, Infallible> {
        Ok(Arc::new(()))
    }
}

/// Replays `frames` through one cache with synchronous loading (`threads = 0`) and returns
/// each frame's statistics: deterministic, except for the durations. `sizes[b]` is brick
/// `b`'s bytes; panics unless `sizes.len() == layout.len()`. Fails only on a bad request
/// (an unknown brick, or one larger than the budget). Feed the result to
/// [`crate::percent_frames_above`] with the precache limit as the threshold for Table 1.
pub fn simulate(
    policy: Policy,
    budget: Budget,
    layout: &BrickLayout,
    sizes: &[usize],
    frames: &[FrameRequest],
) -> Result<Vec<FrameStats>, CacheError<Infallible>> {
    assert_eq!(sizes.len(), layout.len(), "simulate: {} sizes for {} bricks", sizes.len(), layout.len());
    let config = CacheConfig::new(budget, policy).with_threads(0);
    let mut cache = BrickCache::new(SizeOnlyLoader::new(sizes.to_vec()), layout.clone(), config);
    frames.iter().map(|f| cache.run_frame(f, |_| {})).collect()
}
