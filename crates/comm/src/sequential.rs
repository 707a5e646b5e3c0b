//! The `sequential` backend: a virtual cluster. The same N units and the same
//! unit code as [`crate::run_threads`], but the units take turns: exactly one
//! runs at any moment (it holds a baton), so each unit's compute is timed
//! alone with the whole machine, however large N is compared to the core
//! count.
//!
//! A unit keeps the baton while it computes and while its calls can complete
//! at once (a `send`, a non-root `gather`, a root `broadcast`). When it would
//! block (a `recv` without a message, a collective that still misses
//! contributions) it passes the baton round robin to the next unit that can
//! make progress; when the last unit reaches a collective, the collective
//! completes. Any sequence of matched collectives and send/recv pairs runs to
//! the end; an unmatched one is reported as [`crate::CommError::Deadlock`]
//! rather than hanging.
//!
//! Timing: [`crate::CommStats::compute_time_s`] is wall time outside
//! communication calls, which here is exactly the time the unit held the
//! baton outside them: its compute, timed alone. A frame's time on a real
//! cluster is then estimated as the slowest unit's compute plus the
//! communication priced by a [`crate::NetworkModel`].
//! [`crate::CommStats::comm_time_s`] contains the other units' turns and
//! means nothing here.
//!
//! Caveat: "alone" means no other *unit* runs; worker threads a unit starts
//! itself (e.g. a rayon pool) run during its turn and do use the machine.

use crate::hub::{run_units, Mode};
use crate::{Communicator, UnitOutcome};
use std::fmt::Display;

/// Runs `f` once per unit, `n` units taking turns one at a time, and returns
/// the units' outcomes in rank order (empty for `n == 0`). Failure handling
/// is as for [`crate::run_threads`]; each outcome's `stats.compute_time_s` is
/// that unit's total compute time.
///
/// ```
/// use sortfirst_comm::{run_sequential, Communicator, CommError};
/// let outcomes = run_sequential(64, |comm: &dyn Communicator| -> Result<(), CommError> {
///     let _frame_start = comm.take_stats();
///     // ... render this unit's region (timed alone) ...
///     comm.gather(&[1, 2, 3], 0)?;
///     let frame = comm.take_stats();
///     assert!(frame.compute_time_s >= 0.0);
///     Ok(())
/// });
/// assert!(outcomes.iter().all(|o| o.result.is_ok()));
/// ```
pub fn run_sequential<T, E, F>(n: usize, f: F) -> Vec<UnitOutcome<T, E>>
where
    T: Send,
    E: Display + Send,
    F: Fn(&dyn Communicator) -> Result<T, E> + Sync,
{
    run_units(n, Mode::Baton, "sequential", &f)
}
