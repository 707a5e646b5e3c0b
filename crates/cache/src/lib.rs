//! The brick cache of one sort-first render unit (Moloney et al., *Sort-First Parallel Volume
//! Rendering*, TVCG 2011, §4.2 "Caching", evaluated in §6.1 and Table 1).
//!
//! Data scalability comes from each unit loading only the bricks its frustum intersects
//! (§4.1); as the camera moves those change, and a unit must load the bricks that enter its
//! frustum into a memory of bounded size (the paper: GPU texture memory, 850 MB per node).
//! This crate keeps such a memory:
//!
//! - [`Budget`] (`budget.rs`): the bytes a unit may hold; a load reserves its bytes before it
//!   starts, so resident plus in-flight bytes never exceed it.
//! - [`Cone`], [`Cylinder`], [`ViewBound`], [`BrickLayout`] (`cone.rs`): the frustum
//!   approximated by a cone (a cylinder for parallel projection) and the signed distance of
//!   each brick's centre to its surface.
//! - [`Policy`] (`policy.rs`): [`Policy::Lru`] (load on entering the frustum, evict least
//!   recently used) or [`Policy::Proximity`] (evict the farthest from the cone, precache up to
//!   `precache` of the nearest bricks per frame).
//! - [`Loader`] (`loader.rs`): makes a brick's value; called from a small pool of background
//!   threads (`threads = 0`: synchronously, for reproducible runs).
//! - [`BrickCache`], [`Frame`], [`FrameRequest`] (`cache.rs`): the per-frame protocol, with
//!   streaming when a frame needs more than the budget holds.
//! - [`FrameStats`], [`percent_frames_above`] (`stats.rs`): hits, misses, precaches,
//!   evictions, bytes and load time (waited for versus hidden), residency, and Table 1's
//!   percentage of frames whose misses exceed a threshold.
//! - [`simulate`] (`sim.rs`): a frame sequence replayed synchronously, without values.
//!
//! - [`source`] (`source.rs`): [`VolumeSource`] (a volume bricked in memory or a brick store),
//!   [`SourceLoader`] (its bricks for a cache) and [`Resident`] (the bricks of one render pass):
//!   where every distribution's units (sort-first, sort-last, shadows) take their bricks from.
//! - [`CacheRecord`] (`stats.rs`): a frame's cache account as the reports give it.
//!
//! Generic: bricks are `usize` indices, values are `Arc<V>` for any `V`; only [`source`] knows
//! volumes (it depends on `sortfirst-volume` and `sortfirst-store`), and nothing here knows a
//! renderer.
//!
//! # A render unit's frame
//!
//! ```
//! use std::sync::Arc;
//! use glam::Vec3;
//! use sortfirst_cache::*;
//!
//! struct Bricks; // e.g. a brick store; values here are just the brick's index
//! impl Loader<usize> for Bricks {
//!     type Error = std::io::Error;
//!     fn bytes(&self, _brick: usize) -> usize { 100 }
//!     fn load(&self, brick: usize) -> Result<Arc<usize>, std::io::Error> { Ok(Arc::new(brick)) }
//! }
//!
//! let centres: Vec<Vec3> = (0..8).map(|i| Vec3::new(i as f32, 0.0, 10.0)).collect();
//! let config = CacheConfig::new(Budget::bytes(500), Policy::Proximity { precache: 2 });
//! let mut cache = BrickCache::new(Bricks, BrickLayout::new(centres), config);
//!
//! // Per frame: the unit's bricks after frustum and transfer-function culling, front to
//! // back; the cone around its frustum; the bricks not culled by the transfer function.
//! let cone = Cone::from_frustum(Vec3::ZERO, [Vec3::new(-0.1, -0.1, 1.0), Vec3::new(0.1, -0.1, 1.0),
//!                                            Vec3::new(0.1, 0.1, 1.0), Vec3::new(-0.1, 0.1, 1.0)]);
//! let request = FrameRequest::new(vec![0, 1]).with_bound(cone).with_candidates((0..8).collect());
//! let mut frame = cache.begin_frame(&request)?;
//! while let Some(group) = frame.next_group()? {
//!     // Render these bricks, carrying each ray's state over to the next group.
//!     for b in &group { assert_eq!(*b.value, b.brick); }
//! }
//! let stats = frame.finish();
//! assert_eq!((stats.misses, stats.streamed), (2, false));
//! # Ok::<(), CacheError<std::io::Error>>(())
//! ```

pub mod budget;
pub mod cache;
pub mod cone;
pub mod loader;
pub mod policy;
pub mod sim;
pub mod source;
pub mod stats;

pub use budget::Budget;
pub use cache::{BrickCache, CacheConfig, CacheError, Frame, FrameRequest, ServedBrick, DEFAULT_THREADS};
pub use cone::{BrickLayout, Cone, Cylinder, ViewBound};
pub use loader::Loader;
pub use policy::{Policy, UnknownPolicy};
pub use sim::{simulate, SizeOnlyLoader};
pub use source::{Resident, SourceCache, SourceLoader, VolumeSource};
pub use stats::{percent_frames_above, CacheRecord, FrameStats};
