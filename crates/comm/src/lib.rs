//! Communication among sortfirst render units.
//!
//! A sort-first frame is rendered by N *units* (ranks), each owning a screen
//! region. Per frame they exchange a few small messages: gathers of cost
//! payloads, an all-gather of the new partition, and a final gather of
//! sub-images at rank 0. This crate gives the unit code one interface for
//! that, [`Communicator`], over byte messages, with three backends:
//!
//! * [`run_threads`] — N OS threads in one process, running concurrently,
//!   messages through shared in-memory mailboxes.
//! * [`run_sequential`] — the same N units, but they take turns holding a
//!   baton, so exactly one runs at any moment. Each unit's compute is timed
//!   alone with the whole machine: a *virtual cluster* whose N may be far above
//!   the core count, whose per-unit compute times are honest, and whose
//!   communication is then priced with a [`NetworkModel`].
//! * `run_mpi` (feature `mpi`) — one unit per MPI process on the world
//!   communicator (launched by `mpirun`).
//!
//! Every call records traffic and timing in per-communicator [`CommStats`]
//! ([`Communicator::take_stats`] reads and resets them), so a frame can report
//! bytes and time per stage.
//!
//! Failures never hang: [`Communicator::agree`] lets every unit learn whether
//! any unit failed, and the runners turn a unit that panics or returns early
//! into [`CommError::PeerFailed`] on every other unit.

use serde::{Deserialize, Serialize};
use std::sync::{Mutex, MutexGuard};
use std::time::Instant;

mod hub;
pub mod mpi;
pub mod network;
pub mod selftest;
pub mod sequential;
pub mod stages;
pub mod threads;

pub use crate::hub::{UnitError, UnitOutcome};
pub use crate::mpi::mpi_rank_and_size;
#[cfg(feature = "mpi")]
pub use crate::mpi::{run_mpi, run_mpi_with, MpiCommunicator, MpiOptions};
pub use crate::network::{NetworkChoice, NetworkModel};
pub use crate::sequential::run_sequential;
pub use crate::stages::{Collective, RoundTraffic, Stage, UnitStage};
pub use crate::threads::run_threads;

/// Why a communication call failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CommError {
    /// Unit `rank` failed (returned an error, panicked, or returned before
    /// joining a collective or sending a message that another unit waits
    /// for). Every other unit's blocked or later call reports this.
    #[error("unit {rank} failed: {message}")]
    PeerFailed {
        /// The rank of the unit that failed first.
        rank: usize,
        /// What that unit reported.
        message: String,
    },
    /// A rank argument (destination, source or root) is out of range.
    #[error("rank {rank} out of range for {size} units")]
    InvalidRank {
        /// The rank that was passed.
        rank: usize,
        /// The number of units.
        size: usize,
    },
    /// Units called different collectives at the same position of their call
    /// sequences, or passed inconsistent arguments (a broadcast root without data).
    #[error("collective mismatch: {0}")]
    Mismatch(String),
    /// Every live unit is blocked and none can make progress (detected by the
    /// in-process backends only).
    #[error("deadlock: {0}")]
    Deadlock(String),
    /// The underlying transport failed or cannot carry the request (message
    /// too large for MPI's `int` counts, call from a non-MPI thread, ...).
    #[error("communication backend error: {0}")]
    Backend(String),
}

/// Traffic and time recorded by one communicator.
///
/// Byte and message counts are *logical payload* counts, identical on every
/// backend: what an operation delivers between distinct units, not what a
/// particular implementation puts on the wire (MPI's internal algorithms, the
/// count exchange before a variable-size gather). Per operation, on `n` units
/// with own payload `len`:
///
/// | call | sent (msgs / bytes) | received (msgs / bytes) |
/// | --- | --- | --- |
/// | `gather`, non-root | 1 / `len` | 0 / 0 |
/// | `gather`, root | 0 / 0 | `n-1` / sum of the others' payloads |
/// | `all_gather` | `n-1` / `len·(n-1)` | `n-1` / sum of the others' payloads |
/// | `broadcast`, root | `n-1` / `len·(n-1)` | 0 / 0 |
/// | `broadcast`, non-root | 0 / 0 | 1 / `len` |
/// | `send` / `recv` | 1 / `len` | 1 / `len` |
/// | `barrier` | 0 / 0 | 0 / 0 |
///
/// `comm_time_s` is wall time spent inside communication calls (including
/// waiting for peers); `compute_time_s` is wall time outside them since the
/// last reset. On the sequential backend a unit holds the baton exactly while
/// it is outside communication calls, so `compute_time_s` is its compute timed
/// alone, while `comm_time_s` also contains the other units' turns and is not
/// a measure of communication cost (price it with a
/// [`NetworkModel`] instead).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CommStats {
    /// Number of communication calls (`agree` counts as its `all_gather`).
    pub calls: u64,
    /// Logical messages this unit sent.
    pub messages_sent: u64,
    /// Logical messages this unit received.
    pub messages_received: u64,
    /// Payload bytes this unit sent.
    pub bytes_sent: u64,
    /// Payload bytes this unit received.
    pub bytes_received: u64,
    /// Wall time inside communication calls, seconds.
    pub comm_time_s: f64,
    /// Wall time outside communication calls, seconds.
    pub compute_time_s: f64,
}

impl CommStats {
    /// Adds `other` to `self`, field by field.
    pub fn add(&mut self, other: &CommStats) {
        self.calls += other.calls;
        self.messages_sent += other.messages_sent;
        self.messages_received += other.messages_received;
        self.bytes_sent += other.bytes_sent;
        self.bytes_received += other.bytes_received;
        self.comm_time_s += other.comm_time_s;
        self.compute_time_s += other.compute_time_s;
    }

    fn add_traffic(&mut self, t: &Traffic) {
        self.messages_sent += t.messages_sent;
        self.messages_received += t.messages_received;
        self.bytes_sent += t.bytes_sent;
        self.bytes_received += t.bytes_received;
    }
}

/// The logical traffic of one call (see [`CommStats`] for the rules). The
/// constructors encode those rules once, for every backend.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Traffic {
    /// Messages sent.
    pub messages_sent: u64,
    /// Bytes sent.
    pub bytes_sent: u64,
    /// Messages received.
    pub messages_received: u64,
    /// Bytes received.
    pub bytes_received: u64,
}

impl Traffic {
    /// No traffic (barrier).
    pub fn none() -> Self {
        Self::default()
    }

    /// A gather on `parts.len()` units; `parts` are all payloads at the root
    /// (`Some`) or `None` on a non-root with own payload `own_len`.
    pub fn gather(rank: usize, root: usize, own_len: usize, parts: Option<&[Vec<u8>]>) -> Self {
        match parts {
            Some(parts) => Self::receive_from_others(rank, parts),
            None if rank != root => Self { messages_sent: 1, bytes_sent: own_len as u64, ..Self::default() },
            None => Self::default(),
        }
    }

    /// An all-gather: own payload to each of the `n-1` others, theirs back.
    pub fn all_gather(rank: usize, parts: &[Vec<u8>]) -> Self {
        let others = parts.len().saturating_sub(1) as u64;
        Self {
            messages_sent: others,
            bytes_sent: parts.get(rank).map_or(0, |p| p.len() as u64) * others,
            ..Self::receive_from_others(rank, parts)
        }
    }

    /// A broadcast of `len` bytes on `n` units.
    pub fn broadcast(rank: usize, root: usize, n: usize, len: usize) -> Self {
        if n <= 1 {
            Self::default()
        } else if rank == root {
            let others = (n - 1) as u64;
            Self { messages_sent: others, bytes_sent: len as u64 * others, ..Self::default() }
        } else {
            Self { messages_received: 1, bytes_received: len as u64, ..Self::default() }
        }
    }

    /// A point-to-point send of `len` bytes.
    pub fn send(len: usize) -> Self {
        Self { messages_sent: 1, bytes_sent: len as u64, ..Self::default() }
    }

    /// A point-to-point receive of `len` bytes.
    pub fn recv(len: usize) -> Self {
        Self { messages_received: 1, bytes_received: len as u64, ..Self::default() }
    }

    fn receive_from_others(rank: usize, parts: &[Vec<u8>]) -> Self {
        let (messages, bytes) = parts
            .iter()
            .enumerate()
            .filter(|(r, _)| *r != rank)
            .fold((0u64, 0u64), |(m, b), (_, p)| (m + 1, b + p.len() as u64));
        Self { messages_received: messages, bytes_received: bytes, ..Self::default() }
    }
}

/// Records [`CommStats`] for one communicator, shared by all backends.
///
/// Compute time runs from construction (or [`CallRecorder::restart_clock`])
/// whenever no call is in progress; [`CallRecorder::record`] moves the elapsed
/// compute interval into `compute_time_s`, times the call into
/// `comm_time_s` and adds its traffic. It also remembers the first
/// [`CommError::PeerFailed`] the unit saw, so a runner can report the original
/// failure rather than its consequence.
#[derive(Debug)]
pub struct CallRecorder {
    inner: Mutex<RecorderState>,
}

#[derive(Debug)]
struct RecorderState {
    current: CommStats,
    total: CommStats,
    clock: Instant,
    peer_failure: Option<CommError>,
}

impl Default for CallRecorder {
    fn default() -> Self {
        Self::new()
    }
}

impl CallRecorder {
    /// A recorder with empty stats whose compute clock starts now.
    pub fn new() -> Self {
        Self {
            inner: Mutex::new(RecorderState {
                current: CommStats::default(),
                total: CommStats::default(),
                clock: Instant::now(),
                peer_failure: None,
            }),
        }
    }

    fn lock(&self) -> MutexGuard<'_, RecorderState> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Discards the compute time accumulated since the last call and restarts
    /// the compute clock (a sequential unit does this when it first receives
    /// the baton).
    pub fn restart_clock(&self) {
        self.lock().clock = Instant::now();
    }

    /// Runs one communication call `op`, which returns its result and its
    /// logical traffic; records time always and traffic on success.
    pub fn record<R>(&self, op: impl FnOnce() -> Result<(R, Traffic), CommError>) -> Result<R, CommError> {
        let start = Instant::now();
        {
            let mut st = self.lock();
            let compute = start.saturating_duration_since(st.clock).as_secs_f64();
            st.current.compute_time_s += compute;
            st.total.compute_time_s += compute;
        }
        let result = op();
        let end = Instant::now();
        let comm = end.duration_since(start).as_secs_f64();
        let mut guard = self.lock();
        let st = &mut *guard;
        st.clock = end;
        for s in [&mut st.current, &mut st.total] {
            s.calls += 1;
            s.comm_time_s += comm;
            if let Ok((_, traffic)) = &result {
                s.add_traffic(traffic);
            }
        }
        match result {
            Ok((value, _)) => Ok(value),
            Err(e) => {
                Self::note(st, &e);
                Err(e)
            }
        }
    }

    fn note(st: &mut RecorderState, e: &CommError) {
        if st.peer_failure.is_none() && matches!(e, CommError::PeerFailed { .. }) {
            st.peer_failure = Some(e.clone());
        }
    }

    /// Remembers `e` if it is the first [`CommError::PeerFailed`] seen.
    pub fn note_failure(&self, e: &CommError) {
        Self::note(&mut self.lock(), e);
    }

    /// The first [`CommError::PeerFailed`] this unit's calls returned.
    pub fn peer_failure(&self) -> Option<CommError> {
        self.lock().peer_failure.clone()
    }

    fn pending_compute(st: &RecorderState) -> f64 {
        st.clock.elapsed().as_secs_f64()
    }

    /// Stats since the last [`CallRecorder::take`], including compute time up
    /// to now.
    pub fn snapshot(&self) -> CommStats {
        let st = self.lock();
        let mut s = st.current;
        s.compute_time_s += Self::pending_compute(&st);
        s
    }

    /// Returns the stats since the last take and resets them.
    pub fn take(&self) -> CommStats {
        let mut st = self.lock();
        let now = Instant::now();
        let pending = now.saturating_duration_since(st.clock).as_secs_f64();
        st.clock = now;
        st.total.compute_time_s += pending;
        let mut s = std::mem::take(&mut st.current);
        s.compute_time_s += pending;
        s
    }

    /// Stats since construction, never reset, including compute time up to
    /// now.
    pub fn totals(&self) -> CommStats {
        let st = self.lock();
        let mut s = st.total;
        s.compute_time_s += Self::pending_compute(&st);
        s
    }
}

/// One render unit's view of the communication among N units.
///
/// # Contract
///
/// * **All units call the same collectives (`gather`, `all_gather`,
///   `broadcast`, `barrier`, `agree`) in the same order, with the same root.**
///   The in-process backends detect a mismatch ([`CommError::Mismatch`]);
///   MPI cannot and may hang or corrupt data.
/// * `send` may block until the destination posts the matching `recv` (MPI
///   standard mode does for large messages); the in-process backends buffer.
///   Order sends and receives so that this cannot deadlock (e.g. in a ring,
///   even ranks send first and odd ranks receive first). Messages between the
///   same (source, destination, tag) arrive in order.
/// * A unit uses its communicator from one thread at a time. The trait is
///   `Send + Sync` so unit code may keep `&dyn Communicator` inside structures
///   shared with worker threads (e.g. rayon), but the MPI backend answers
///   calls from any thread other than the one that initialised MPI with
///   [`CommError::Backend`] (MPI is initialised `MPI_THREAD_FUNNELED`).
/// * After any call returned [`CommError::PeerFailed`] the group is broken:
///   the unit should return. On the in-process backends every later call
///   returns the same error.
pub trait Communicator: Send + Sync {
    /// This unit's rank, `0..size()`.
    fn rank(&self) -> usize;

    /// Number of units.
    fn size(&self) -> usize;

    /// Short backend name for reports: `"threads"`, `"sequential"`, `"mpi"`.
    fn backend(&self) -> &'static str;

    /// Gathers every unit's `data` at `root`: `Some(payloads in rank order)`
    /// at the root, `None` elsewhere. Payloads may differ in size.
    fn gather(&self, data: &[u8], root: usize) -> Result<Option<Vec<Vec<u8>>>, CommError>;

    /// Every unit receives every unit's `data`, in rank order.
    fn all_gather(&self, data: &[u8]) -> Result<Vec<Vec<u8>>, CommError>;

    /// The root's `data` is delivered to every unit (the root gets a copy).
    /// The root must pass `Some`; other units' `data` is ignored.
    fn broadcast(&self, data: Option<&[u8]>, root: usize) -> Result<Vec<u8>, CommError>;

    /// Sends `data` to `dest` with `tag` (see the contract about blocking).
    fn send(&self, dest: usize, tag: u32, data: &[u8]) -> Result<(), CommError>;

    /// Receives the next message from `src` with `tag`.
    fn recv(&self, src: usize, tag: u32) -> Result<Vec<u8>, CommError>;

    /// Waits until every unit has entered the barrier.
    fn barrier(&self) -> Result<(), CommError>;

    /// The recorder behind [`Communicator::stats`] and
    /// [`Communicator::take_stats`]; backends record every call through it.
    fn recorder(&self) -> &CallRecorder;

    /// Stats since the last [`Communicator::take_stats`].
    fn stats(&self) -> CommStats {
        self.recorder().snapshot()
    }

    /// Returns the stats since the last take and resets them (call once per
    /// frame stage to get per-stage bytes and times).
    fn take_stats(&self) -> CommStats {
        self.recorder().take()
    }

    /// Stats since the communicator was created, never reset.
    fn total_stats(&self) -> CommStats {
        self.recorder().totals()
    }

    /// Collective failure agreement: every unit passes its local outcome and
    /// every unit learns whether any failed. Returns `Ok(())` on every unit
    /// if all passed `Ok`, otherwise [`CommError::PeerFailed`] naming the
    /// lowest failed rank and its message, on every unit (the failed one
    /// included). Built on one `all_gather`.
    fn agree(&self, local: Result<(), String>) -> Result<(), CommError> {
        let payload = match &local {
            Ok(()) => vec![0u8],
            Err(message) => {
                let mut p = vec![1u8];
                p.extend_from_slice(message.as_bytes());
                p
            }
        };
        let all = self.all_gather(&payload)?;
        for (rank, p) in all.iter().enumerate() {
            match p.split_first() {
                Some((0, [])) => {}
                Some((1, message)) => {
                    let e = CommError::PeerFailed { rank, message: String::from_utf8_lossy(message).into_owned() };
                    self.recorder().note_failure(&e);
                    return Err(e);
                }
                _ => {
                    return Err(CommError::Mismatch(format!(
                        "agree: rank {rank} sent a malformed status ({} bytes); \
                         the units' collective sequences differ",
                        p.len()
                    )))
                }
            }
        }
        Ok(())
    }
}

/// Checks that `rank` is a valid rank among `size` units.
pub(crate) fn check_rank(rank: usize, size: usize) -> Result<(), CommError> {
    if rank < size {
        Ok(())
    } else {
        Err(CommError::InvalidRank { rank, size })
    }
}

/// The message carried by a panic payload.
pub(crate) fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "non-string panic payload".to_string()
    }
}
