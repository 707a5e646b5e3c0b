//! Why a sort-last frame failed.

use sortfirst_comm::CommError;

#[derive(Debug, thiserror::Error)]
pub enum SortLastError {
    #[error(transparent)]
    Comm(#[from] CommError),
    /// A message from unit `from` could not be read: `what` it was meant to be, and why not.
    #[error("unit {from} sent a malformed {what}: {why}")]
    Malformed { from: usize, what: &'static str, why: String },
    /// The state, scene or communicator do not fit together.
    #[error("{0}")]
    Config(String),
}

/// A compositing method name that [`crate::CompositeMethod`]'s `FromStr` does not know.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown compositing method {0:?}: expected direct-send or binary-swap")]
pub struct UnknownMethod(pub String);
