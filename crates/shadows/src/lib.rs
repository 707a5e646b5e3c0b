//! Volumetric shadows by half-angle slicing (Kniss, Kindlmann, Hansen 2002), on one unit or on
//! the hybrid sort-first / sort-last partition of the paper (Moloney et al. 2011, §5.2).
//!
//! # The scheme
//! The volume is cut into parallel slices perpendicular to the *half vector* between the view
//! direction `v` and the direction `l` the light travels: `h = normalize(v + l)` when they lie
//! in the same hemisphere (`v · l ≥ 0`), else `h = normalize(l − v)`. Either way the slices are
//! visited in increasing `h · p`, which is the order light meets them (`h · l > 0`); for the eye
//! it is front to back in the first case and back to front in the second. Each slice is
//! rendered twice, in this order:
//!
//! 1. **into the eye buffer**: every eye pixel's ray meets the slice plane at one point; the
//!    sample there (trilinear, classified through the [`Classifier`]'s table, its opacity
//!    corrected for the distance between slices along *that* ray) is lit by
//!    `ambient + T · colour · intensity`, with `T` the light transmittance read bilinearly from
//!    the light buffer, and composited *under* the pixel (front to back:
//!    `C += (1 − A) · L · c`, `A += (1 − A) · α`) or, back to front, *over* it
//!    (`C = L · c + (1 − α) · C`, `A = α + (1 − α) · A`);
//! 2. **into the light buffer** (a square image on the light's image plane, one opacity per
//!    texel): every texel's light ray meets the slice at one point, whose opacity (corrected
//!    for the light ray's step) attenuates the texel, `A_l += (1 − A_l) · α`.
//!
//! So when slice `k` is lit, the light buffer holds the attenuation of the slices `0..k`
//! between it and the light, and never the slice itself. On the CPU the "rasterisation" of a
//! slice is the intersection of each pixel's (texel's) ray with the plane; rows run in parallel
//! (rayon). See [`single`] and [`render_shadowed`].
//!
//! # Hybrid partitioning and direct send ([`hybrid`], [`composite`])
//! The light's image plane is split among N units by the cost-based two-level mesh of
//! `sortfirst_balance` (costs: length of the light rays through non-empty bricks, optionally
//! plus a per-piece term), so that every light ray, with all the attenuation along it, belongs
//! to one unit. A unit renders the samples that project into its light region (the bricks its
//! light sub-frustum touches, clipped by the sub-frustum's side planes: shared bricks are split,
//! every sample belongs to exactly one unit) into an eye-space intermediate image. The images
//! are composited by direct send, first among the units of one band (row) of the light
//! partition, then across bands: a band, and a region, is convex, so along every eye ray its
//! samples form one run, and runs sorted by their first slice composite in the right order
//! (the cycles of the paper's Fig. 6b cannot occur). The final image is gathered at rank 0.
//!
//! # Data
//! Samples are read from a [`sortfirst_volume::BrickSource`] (the whole [`BrickedVolume`] or a
//! unit's resident bricks); bricks that [`Visibility`] marks empty are skipped without
//! interpolation (their bin masks prove every sample in them transparent), so culling never
//! changes the image.
//!
//! [`Classifier`]: sortfirst_render::Classifier
//! [`Visibility`]: sortfirst_render::Visibility
//! [`BrickedVolume`]: sortfirst_volume::BrickedVolume

pub mod composite;
pub mod hybrid;
pub mod light;
mod sampler;
pub mod single;
pub mod slicing;

pub use hybrid::{
    frame_bytes as shadow_frame_bytes, frame_stages, light_costs, light_partition, render_shadowed_unit,
    render_shadowed_unit_cached, HybridParams, UnitFrame, UnitStats,
};
pub use light::{Light, LightKind};
pub use single::{render_shadowed, ShadowParams, ShadowStats};
pub use slicing::SliceGeometry;

use sortfirst_balance::GridError;
use sortfirst_cache::CacheError;
use sortfirst_comm::CommError;
use sortfirst_store::StoreError;
use thiserror::Error;

/// Why a shadowed frame cannot be rendered.
#[derive(Debug, Error)]
pub enum ShadowError {
    /// The light is not usable (non-finite values, a zero direction, negative intensity).
    #[error("light: {0}")]
    BadLight(String),
    /// A rendering parameter is out of range.
    #[error("shadow parameters: {field}: {message}")]
    BadParams { field: &'static str, message: String },
    /// The view cannot be sliced: the camera or a point light sees part of the volume's box
    /// with its rays (nearly) parallel to the slices, e.g. from inside the box.
    #[error("half-angle slicing cannot render this view: {0}")]
    Geometry(String),
    /// A brick the unit's light sub-frustum needs is not in its brick source.
    #[error("brick {brick} is needed by this unit's light sub-frustum but is not resident")]
    MissingBrick { brick: usize },
    /// The bricks some slice of the unit's sweep needs at once do not fit its cache budget
    /// (`needed`: the most any slice needs, the smallest budget that works).
    #[error(
        "slice {slice} of this unit's sweep needs {needed} bytes of bricks at once, more than its memory budget of \
         {budget} bytes: give a larger --unit-memory (at least {needed} bytes), more units, or smaller bricks"
    )]
    Budget { slice: usize, needed: u64, budget: u64 },
    /// The unit's brick cache could not serve a brick (a store read failed).
    /// Boxed: a store error is large, and every frame's result carries the variant.
    #[error("brick cache: {0}")]
    Cache(Box<CacheError<StoreError>>),
    #[error("light-space cost grid: {0}")]
    Grid(#[from] GridError),
    #[error(transparent)]
    Comm(#[from] CommError),
    /// A compositing or gather message from another unit does not decode.
    #[error("malformed compositing message from unit {from}: {what}")]
    Malformed { from: usize, what: String },
}

impl From<CacheError<StoreError>> for ShadowError {
    fn from(e: CacheError<StoreError>) -> Self {
        ShadowError::Cache(Box::new(e))
    }
}
