//! Pixels and compositing, the pieces every distribution of sortfirst shares (sort-first's
//! gather, sort-last's compositing, the shadows' direct send), each in one place so that the
//! bit-for-bit invariants they carry cannot drift between copies:
//!
//! - [`Rect`]: a rectangle of screen pixels and its operations;
//! - [`Rgba`] and [`over`]: premultiplied colour and the one compositing operator;
//! - [`to_u8`]: the one 8-bit quantisation (clamped to [0, 1], rounded, no gamma), which every
//!   image written and every 8-bit piece on the wire goes through;
//! - [`encode_runs`] / [`decode_runs`]: the one codec for runs of empty pixels;
//! - with feature `comm`: [`pair_exchange`] (one message each way with a partner, in the order
//!   that cannot deadlock) and [`gather_records`] (every unit's statistics record at rank 0).
//!
//! Architecture invariants: no I/O; no allocation a peer's bytes can size before they are
//! checked (decoders take the expected pixel count from the receiver); the comm-free part has
//! no dependencies, so the renderer and the balancer depend on it without the communication
//! layer.

mod pixel;
mod rect;
mod rle;

#[cfg(feature = "comm")]
mod exchange;
#[cfg(feature = "comm")]
mod gather;

pub use pixel::{over, over_alpha, to_rgba8, to_u8, Rgba};
pub use rect::Rect;
pub use rle::{decode_runs, encode_runs, RunError};

#[cfg(feature = "comm")]
pub use exchange::pair_exchange;
#[cfg(feature = "comm")]
pub use gather::{gather_records, GatherError};
