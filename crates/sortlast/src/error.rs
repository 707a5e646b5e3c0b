//! Why a sort-last frame failed.

use sortfirst_cache::CacheError;
use sortfirst_comm::CommError;
use sortfirst_store::StoreError;

#[derive(Debug, thiserror::Error)]
pub enum SortLastError {
    #[error(transparent)]
    Comm(#[from] CommError),
    /// A message from unit `from` could not be read: `what` it was meant to be, and why not.
    #[error("unit {from} sent a malformed {what}: {why}")]
    Malformed { from: usize, what: &'static str, why: String },
    /// The unit's brick cache could not serve its region's bricks (a store read failed).
    /// Boxed: a store error is large, and every frame's result carries the variant.
    #[error("brick cache: {0}")]
    Cache(Box<CacheError<StoreError>>),
    /// The state, scene or communicator do not fit together.
    #[error("{0}")]
    Config(String),
}

/// A compositing method name that [`crate::CompositeMethod`]'s `FromStr` does not know.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown compositing method {0:?}: expected direct-send or binary-swap")]
pub struct UnknownMethod(pub String);

impl From<CacheError<StoreError>> for SortLastError {
    fn from(e: CacheError<StoreError>) -> Self {
        SortLastError::Cache(Box::new(e))
    }
}
