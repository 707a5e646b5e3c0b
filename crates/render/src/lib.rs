//! The CPU ray caster of sortfirst and the plain reference marcher it is tested against.
//!
//! A frame: a [`Classifier`] turns the transfer function into a lookup table of premultiplied,
//! opacity-corrected colours and a mask of non-transparent value bins; [`Visibility`] applies
//! it to the bricks (which bricks and which of their macrocells can be skipped); the ray caster
//! ([`raycast::render_region`]) marches each pixel's ray front to back through the non-empty
//! bricks and writes premultiplied RGBA into an [`Image`].
//!
//! Architecture invariants: no I/O and no error paths — inputs are validated by their owners;
//! a pixel's value depends only on its ray (never on the tile, thread or region that computes
//! it), so any split of the screen gives the same image bit for bit; culling skips only samples
//! that the lookup table proves transparent, so it never changes the image.

pub mod classify;
pub mod cost;
pub mod dda;
pub mod frustum;
pub mod image;
pub mod lod;
pub mod passes;
pub mod raycast;
pub mod reference;
pub mod shading;
pub mod visibility;

pub use classify::{Classifier, LUT_SIZE};
pub use image::{Image, Rect};
pub use passes::{render_pass, OpenPixels, RegionRays};
pub use raycast::{render, render_region, Clip, RenderParams, RenderStats, Simd, SimdMode};
pub use shading::Shading;
pub use visibility::Visibility;

/// Default early-ray-termination threshold: a ray stops once its accumulated opacity reaches
/// it. What is left can change a channel by at most `1 - threshold` (0.01 here).
pub const DEFAULT_ERT_THRESHOLD: f32 = 0.99;
