//! Sort-first parallel direct volume rendering, as a library: open or wrap a volume, render
//! cameras to RGBA8 images on one process or on render units, change the transfer function
//! and render again without bricking again.
//!
//! ```
//! use sortfirst::{Camera, Options, Renderer, TransferFunction};
//! use sortfirst::volume::generate::{generate, GeneratorKind};
//! use sortfirst::volume::ScalarType;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! // A volume: a file (`Renderer::open("head.nii.gz", ...)`), a brick store, or samples in memory.
//! let volume = generate(GeneratorKind::SheppLogan, [64, 64, 64], ScalarType::U8)?;
//! let tf = TransferFunction::builtin("ct-bone").expect("a built-in preset");
//! // One process; `Options::sort_first(4)` renders on four sort-first units instead.
//! let mut renderer = Renderer::from_volume(&volume, tf, Options::default())?;
//! let camera: Camera = renderer.default_camera();
//! let image = renderer.render(&camera, 256, 192)?; // 256 × 192 RGBA8 pixels
//! assert_eq!(image.pixels.len(), 256 * 192 * 4);
//!
//! // Another transfer function: the same bricks, classified again.
//! renderer.set_transfer_function(TransferFunction::builtin("ct-skin").expect("a built-in preset"))?;
//! let skin = renderer.render(&camera, 256, 192)?;
//! assert_ne!(image, skin);
//! # Ok(())
//! # }
//! ```
//!
//! - [`Renderer`] is the whole use in one type; [`Options`] chooses the distribution
//!   ([`Distribution`]: one process, sort-first, sort-last, shadowed), the units and their
//!   backend ([`Units`], [`Backend`]), the bricking and sampling ([`PrepareOptions`]) and the
//!   ray casting ([`RenderParams`]).
//! - [`run_frames`] is the runner under it, which the `sortfirst` command line and its
//!   benchmarks use: a [`Prepared`] volume, a [`View`], cameras, a distribution, units; each
//!   [`Frame`] carries the image and its [`Report`].
//! - [`prepare`] opens volume files and brick stores and applies the documented defaults
//!   (sample distance half the smallest spacing, opacity unit distance the smallest spacing).
//!
//! Every sort-first configuration (units, backend, balancer, caches, culling) gives the image
//! of the one-process ray caster bit for bit. Sort-last composites partial images: without
//! early ray termination its images are within 1/255 of it (each unit's partial ray stops on
//! its own when it is on). `docs/conventions.md` of the repository
//! holds the contracts (world space, camera, transfer function, compositing).
//!
//! The crates underneath are re-exported for what the facade does not cover: [`volume`]
//! (formats, bricks, generators), [`scene`] (transfer functions, cameras, paths), [`render`]
//! (the ray caster), [`store`] (the bricked Zarr store), [`cluster`] (sort-first units).
#![deny(missing_docs)]

mod error;
pub mod prepare;
mod renderer;
mod rgba_image;
mod run;

pub use error::{Error, SinkError};
pub use prepare::{PrepareOptions, Prepared, DEFAULT_BRICK_SIZE};
pub use renderer::{Options, Renderer};
pub use rgba_image::{encode_png_rgb, rgb_of, write_png_rgb, RgbaImage};
pub use run::{
    run_frames, run_frames_kept, run_frames_on, CacheChoice, Distribution, Frame, Host, KeptUnits, Report,
    ShadowReport, Shadows, SingleReport, SortFirst, SortLast, UnitMemory, Units, View,
};

pub use sortfirst_balance::Balancer;
pub use sortfirst_cache::Policy;
pub use sortfirst_cluster::{Backend, FrameOptions};
pub use sortfirst_comm::{CommError, Communicator};
pub use sortfirst_render::{RenderParams, Shading};
pub use sortfirst_scene::{Camera, TransferFunction};
pub use sortfirst_shadows::{HybridParams, LightKind, ShadowParams};
pub use sortfirst_sortlast::{CompositeMethod, SortLastOptions};
pub use sortfirst_volume::{Volume, VolumeHeader, VolumeView};

/// Volume data: formats, bricks, generators, the memory limit and the output writer.
pub use sortfirst_volume as volume;

/// Transfer functions, cameras and camera paths.
pub use sortfirst_scene as scene;

/// The CPU ray caster, its classifier and visibility.
pub use sortfirst_render as render;

/// The bricked Zarr store.
pub use sortfirst_store as store;

/// Sort-first units: balancing, brick caches, gathering.
pub use sortfirst_cluster as cluster;
