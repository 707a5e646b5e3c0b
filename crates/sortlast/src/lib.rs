//! The sort-last baseline (paper §3, §6.4, Figs. 9–11): the object-space distribution that
//! sort-first is measured against.
//!
//! The bricks are split once, statically, among N units by a k-d tree into convex boxes of
//! equal work ([`kd`]); each frame every unit ray-casts only its box's bricks into its screen
//! bounding box ([`mod@unit`]), giving a premultiplied partial image; the partials are alpha
//! composited in the visibility order the tree gives, by direct send or binary swap
//! ([`composite`], optionally run-length encoding empty pixels on every transfer); the
//! composited parts are gathered at rank 0 ([`frame`]). Each unit's record of a frame
//! ([`stats`]) prices its communication with a network model, as the sort-first reports do.
//!
//! Unlike sort-first, a unit holds a fixed share of the data (ideal data scaling) but its share
//! of the work follows the view: zoomed in, few units have anything to render (Fig. 2b); and
//! every frame pays for compositing images that grow with the data's screen footprint.
//!
//! Architecture invariant: every sample of a ray is taken by exactly one unit, on the ray's one
//! lattice, and the partial rays are composited in ray order, so the final image equals the
//! single-process image up to float rounding and the `u16` pieces on the wire (within one 8-bit
//! step) when early ray termination is off; with it on, each unit terminates its own partial
//! rays, which adds at most `1 − threshold` per channel.

pub mod composite;
pub mod error;
pub mod frame;
pub mod kd;
pub mod stats;
pub mod unit;
mod wire;

pub use composite::{binary_swap, direct_send, Composited, Layout, Partial};
pub use error::{SortLastError, UnknownMethod};
pub use frame::{
    frame_bytes as sort_last_frame_bytes, render_frame_sort_last, CompositeMethod, Scene, SortLastOptions,
    SortLastOutput, SortLastState,
};
pub use kd::{brick_work, swap_groups, BrickBox, KdTree, Viewpoint};
pub use stats::{SortLastReport, SortLastUnitStats};
