//! Why a frame of the cluster failed.

use sortfirst_balance::{DecodeError, GridError, PartitionError, StageError};
use sortfirst_comm::CommError;

#[derive(Debug, thiserror::Error)]
pub enum ClusterError {
    #[error(transparent)]
    Comm(#[from] CommError),
    #[error("load balancing: {0}")]
    Stage(#[from] StageError),
    #[error("a message between units is malformed: {0}")]
    Decode(#[from] DecodeError),
    #[error("cost grid: {0}")]
    Grid(#[from] GridError),
    #[error("partition: {0}")]
    Partition(#[from] PartitionError),
    #[error("unit {rank} failed: {message}")]
    Unit { rank: usize, message: String },
    #[error("{0}")]
    Config(String),
    /// Boxed: a store error is large, and every frame's result carries the variant.
    #[error("brick cache: {0}")]
    Cache(Box<sortfirst_cache::CacheError<sortfirst_store::StoreError>>),
    #[error("writing the frame's output: {0}")]
    Sink(String),
}

impl From<sortfirst_cache::CacheError<sortfirst_store::StoreError>> for ClusterError {
    fn from(e: sortfirst_cache::CacheError<sortfirst_store::StoreError>) -> Self {
        ClusterError::Cache(Box::new(e))
    }
}

/// A failure to gather the units' records: a communication failure stays one (so that every
/// unit reports the same peer), a record that does not parse is malformed statistics.
impl From<sortfirst_composite::GatherError> for ClusterError {
    fn from(e: sortfirst_composite::GatherError) -> Self {
        match e {
            sortfirst_composite::GatherError::Comm(e) => ClusterError::Comm(e),
            sortfirst_composite::GatherError::Malformed { from, why } => {
                ClusterError::Config(format!("unit {from} sent malformed statistics: {why}"))
            }
        }
    }
}
