//! Where the units run: threads in one process, one after another in one process, or MPI ranks.

use crate::error::ClusterError;
use sortfirst_comm::{Communicator, UnitError, UnitOutcome};

/// An execution backend (`--cluster threads|sequential|mpi`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Backend {
    /// Units run concurrently as threads of one process.
    Threads,
    /// Units take turns in one process, each timed alone with the whole machine: a virtual
    /// cluster whose frame time is the slowest unit plus the modelled communication.
    Sequential,
    /// One unit per MPI rank (`mpirun -np N`); needs the `mpi` feature.
    Mpi,
}

impl std::str::FromStr for Backend {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "threads" => Ok(Backend::Threads),
            "sequential" => Ok(Backend::Sequential),
            "mpi" => Ok(Backend::Mpi),
            other => Err(format!("`{other}`: expected threads, sequential or mpi")),
        }
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Backend::Threads => "threads",
            Backend::Sequential => "sequential",
            Backend::Mpi => "mpi",
        })
    }
}

/// The most units the in-process backends run (threads, or turns in one process). Each unit is
/// a thread with its own state; more than this in one process is a typo, not a cluster. Under
/// MPI the number of ranks decides.
pub const MAX_IN_PROCESS_UNITS: usize = 1024;

/// Checks that `n` units can share a screen of `pixels` pixels on `backend`: at least one, no
/// more than the pixels, and in one process at most [`MAX_IN_PROCESS_UNITS`].
pub fn check_units(backend: Backend, n: usize, pixels: usize) -> Result<(), ClusterError> {
    if n == 0 {
        return Err(ClusterError::Config("--units must be at least 1".into()));
    }
    if n > pixels {
        return Err(ClusterError::Config(format!(
            "--units {n}: more units than the image has pixels ({pixels}); use at most {pixels} or a larger --size"
        )));
    }
    if backend != Backend::Mpi && n > MAX_IN_PROCESS_UNITS {
        return Err(ClusterError::Config(format!(
            "--units {n}: the {backend} backend runs at most {MAX_IN_PROCESS_UNITS} units in one process; \
             run more under mpirun with --cluster mpi"
        )));
    }
    Ok(())
}

/// Runs `unit` on `n` units of `backend` and returns what rank 0 returned (in-process
/// backends) or what this rank returned (MPI, where `n` must equal the number of ranks).
/// A unit that fails makes the whole run fail with an error naming the unit.
pub fn run_units<T, F>(backend: Backend, n: usize, unit: F) -> Result<T, ClusterError>
where
    T: Send,
    F: Fn(&dyn Communicator) -> Result<T, ClusterError> + Sync,
{
    check_units(backend, n, usize::MAX)?;
    match backend {
        Backend::Threads => first_result(sortfirst_comm::run_threads(n, unit)),
        Backend::Sequential => first_result(sortfirst_comm::run_sequential(n, unit)),
        Backend::Mpi => run_mpi(n, unit),
    }
}

/// Rank 0's result, or the error of the unit that failed first (not merely because a peer
/// failed).
fn first_result<T>(outcomes: Vec<UnitOutcome<T, ClusterError>>) -> Result<T, ClusterError> {
    let (mut own, mut peer, mut rank0) = (None, None, None);
    for o in outcomes {
        match o.result {
            Ok(v) if o.rank == 0 => rank0 = Some(v),
            Ok(_) => {}
            Err(e) => {
                let is_peer =
                    matches!(&e, UnitError::Returned(ClusterError::Comm(sortfirst_comm::CommError::PeerFailed { .. })));
                let err = ClusterError::Unit { rank: o.rank, message: e.to_string() };
                if is_peer {
                    peer.get_or_insert(err)
                } else {
                    own.get_or_insert(err)
                };
            }
        }
    }
    if let Some(e) = own.or(peer) {
        return Err(e);
    }
    rank0.ok_or_else(|| ClusterError::Config("rank 0 returned no result".into()))
}

#[cfg(feature = "mpi")]
fn run_mpi<T, F>(n: usize, unit: F) -> Result<T, ClusterError>
where
    F: Fn(&dyn Communicator) -> Result<T, ClusterError>,
{
    sortfirst_comm::run_mpi(|comm| {
        if comm.size() != n {
            return Err(ClusterError::Config(format!(
                "--units {n} but mpirun started {} ranks: pass -np {n} or --units {}",
                comm.size(),
                comm.size()
            )));
        }
        unit(comm)
    })
    .map_err(ClusterError::from)
}

#[cfg(not(feature = "mpi"))]
fn run_mpi<T, F>(_n: usize, _unit: F) -> Result<T, ClusterError>
where
    F: Fn(&dyn Communicator) -> Result<T, ClusterError>,
{
    Err(ClusterError::Config(
        "this build has no MPI: rebuild with `--features mpi` (needs an MPI library, e.g. Debian's libopenmpi-dev)"
            .into(),
    ))
}
