//! Sort-first render units (paper §3, §4.3, Fig. 5): N units share the screen; each frame runs
//! in three stages — (1) cost estimation and the new screen partition, computed in two
//! communication stages so only a few summed-area-table rows and columns travel; (2) each unit
//! takes the non-empty bricks its sub-frustum touches and ray-casts its rectangle; (3) the
//! sub-images are gathered at the display unit (rank 0).
//!
//! The frame code ([`frame::render_frame`]) is the same on every backend ([`Backend`]): units
//! as threads in one process, units taking turns (a virtual cluster timed honestly), or MPI
//! ranks.
//!
//! Architecture invariant: a pixel is computed by exactly one unit and its value depends only
//! on its ray, so the final image is the same bit for bit for any number of units, any
//! balancer and any backend.

pub mod backend;
pub mod balance_stage;
pub mod error;
pub mod frame;
pub mod image_gather;
pub mod resident;
pub mod source;
pub mod stats;
mod unit_render;

pub use backend::{check_units, run_units, Backend, MAX_IN_PROCESS_UNITS};
pub use error::ClusterError;
pub use frame::{frame_bytes, render_frame, FrameOptions, FrameOutput, Scene, UnitCache, UnitState};
pub use source::{view_bound, SourceLoader, VolumeSource};
pub use stats::{CacheRecord, FrameReport, UnitFrameStats};
