//! The bricked on-disk store of sortfirst: a volume as a multiscale Zarr v3 store (an OME-Zarr
//! v0.5 image) whose inner chunks are the bricks, with the per-brick value bitmasks of the
//! paper's §4.1 in each level's attributes.
//!
//! Why: the paper's renderer keeps the whole volume in every node's memory (§4.2) and names as
//! future work (§7) a second caching layer that prefetches bricks from local storage. This
//! crate is that storage: [`convert`] (or [`convert_generated`], which streams a generated
//! volume of any size) cuts a volume into the same bricks as
//! [`sortfirst_volume::BrickedVolume`], with a pyramid of coarser levels ([`pyramid`]), and
//! [`BrickStore`] lets a render unit cull bricks by their masks from the metadata alone and
//! read just the bricks its frustum needs, each with its ghost layer (its chunk and its shell,
//! [`layout`]: two reads), from any thread.
//!
//! The levels are plain sharded Zarr v3 arrays (shape `[nz, ny, nx]`, inner chunks
//! `brick_size`³, codecs zstd, blosc-lz4 or none, each followed by a crc32c checksum) under an
//! OME-Zarr `multiscales` ([`ome`]), so other tools read them: in Python,
//! `zarr.open_group(path)["0"][k, j, i]` is sample `(i, j, k)`, and napari or Neuroglancer show
//! the pyramid. Stores of format 3 and older (one array, one chunk file per brick) still open.
//! The sortfirst metadata layout is described in [`metadata`].

mod cache;
mod codec;
mod convert;
mod error;
pub mod layout;
mod level_writer;
pub mod metadata;
pub mod ome;
pub mod pyramid;
mod shard;
mod store;
mod zarr_input;

pub use cache::CacheStats;
pub use codec::Codec;
pub use convert::{convert, convert_generated, convert_volume, export, MirrorAxis, StalePartial, StoreSummary};
pub use error::{BoxError, StoreError};
pub use store::{BrickStore, DEFAULT_CACHE_BYTES};
pub use zarr_input::{PlainArray, ZarrInput};
