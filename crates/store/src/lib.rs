//! The bricked on-disk store of sortfirst: a volume as a Zarr v3 array with one chunk per
//! brick, and the per-brick value bitmasks of the paper's §4.1 in the array's attributes.
//!
//! Why: the paper's renderer keeps the whole volume in every node's memory (§4.2) and names as
//! future work (§7) a second caching layer that prefetches bricks from local storage. This
//! crate is that storage: [`convert`] (or [`convert_generated`], which streams a generated
//! volume of any size) cuts a volume into the same bricks as
//! [`sortfirst_volume::BrickedVolume`], and [`BrickStore`] lets a render unit cull bricks by
//! their masks from the metadata alone and read just the bricks its frustum needs, each
//! with its ghost layer, from any thread.
//!
//! The store is plain Zarr v3 (shape `[nz, ny, nx]`, chunks `brick_size`³, codecs zstd,
//! blosc-lz4 or none, each followed by a crc32c checksum), so other tools read it too: in
//! Python, `zarr.open(path)[:][k, j, i]` is sample `(i, j, k)`. The sortfirst metadata layout is
//! described in [`metadata`].

mod cache;
mod codec;
mod convert;
mod error;
pub mod metadata;
mod store;
mod zarr_input;

pub use cache::CacheStats;
pub use codec::Codec;
pub use convert::{convert, convert_generated, convert_volume, export, MirrorAxis, StalePartial, StoreSummary};
pub use error::{BoxError, StoreError};
pub use store::{BrickStore, DEFAULT_CACHE_BYTES};
pub use zarr_input::{PlainArray, ZarrInput};
