//! The `threads` backend: N units as N OS threads of this process, running
//! concurrently, exchanging messages through the shared in-memory hub.
//!
//! Use it to run a real parallel frame on one machine (N up to about the core
//! count for meaningful timings: above that the units share cores and every
//! unit's measured compute time grows). For timing N above the core count,
//! use [`crate::run_sequential`].

use crate::hub::{run_units, Mode};
use crate::{Communicator, UnitOutcome};
use std::fmt::Display;

/// Runs `f` once per unit on `n` concurrent threads and returns the units'
/// outcomes in rank order (empty for `n == 0`).
///
/// Each call of `f` gets its own [`Communicator`] (`rank()` tells which).
/// If a unit returns `Err` or panics, every other unit's blocked or later
/// communication call returns [`crate::CommError::PeerFailed`] naming it; a
/// unit that returns `Ok` before joining a collective or sending a message
/// that another unit waits for is reported the same way, and a deadlock (all
/// live units blocked) as [`crate::CommError::Deadlock`]. So the run always
/// ends.
///
/// ```
/// use sortfirst_comm::{run_threads, Communicator, CommError};
/// let outcomes = run_threads(4, |comm: &dyn Communicator| -> Result<usize, CommError> {
///     let all = comm.all_gather(&[comm.rank() as u8])?;
///     Ok(all.len())
/// });
/// assert!(outcomes.iter().all(|o| matches!(o.result, Ok(4))));
/// ```
pub fn run_threads<T, E, F>(n: usize, f: F) -> Vec<UnitOutcome<T, E>>
where
    T: Send,
    E: Display + Send,
    F: Fn(&dyn Communicator) -> Result<T, E> + Sync,
{
    run_units(n, Mode::Concurrent, "threads", &f)
}
