//! The MPI backend (feature `mpi`): one unit per MPI process, on the world
//! communicator, through rsmpi 0.8.
//!
//! [`mpi_rank_and_size`] is always available: it tells, without initialising
//! MPI, whether this process was started by an MPI launcher, so a binary
//! built with MPI still runs as one ordinary process.
//!
//! With the feature, `run_mpi` initialises MPI once, runs the unit function
//! on this rank's `MpiCommunicator`, and makes failures terminate every rank
//! instead of hanging:
//!
//! * the unit function **panics** → this rank prints the panic and calls
//!   `MPI_Abort` on the world communicator (exit code 101), so the launcher
//!   kills every rank;
//! * it **returns an error** → the ranks agree on the outcome on a separate
//!   duplicate communicator (so the agreement cannot match a collective of
//!   the unit code), and every rank returns [`crate::CommError::PeerFailed`]
//!   naming the failed rank; each rank also prints that error on stderr, and
//!   all have printed before any returns. If the other ranks do not reach
//!   the agreement within `MpiOptions::failure_timeout` (they wait in a
//!   collective that the failed rank left), the failed rank prints its error
//!   and aborts (exit code 1).
//!
//! Ranks that succeed wait for the agreement without a timeout: one rank may
//! legitimately finish much later than the others (writing output).

use std::env;

/// Environment variables (rank, size) set by MPI launchers: Open MPI's
/// `mpirun`, and PMI-based launchers (MPICH/Hydra, Intel MPI, Slurm PMI).
const LAUNCHER_VARS: [(&str, &str); 3] = [
    ("OMPI_COMM_WORLD_RANK", "OMPI_COMM_WORLD_SIZE"),
    ("PMI_RANK", "PMI_SIZE"),
    ("MV2_COMM_WORLD_RANK", "MV2_COMM_WORLD_SIZE"),
];

/// `Some((rank, size))` if an MPI launcher started this process (it reads the
/// launcher's environment, `OMPI_COMM_WORLD_SIZE` or `PMI_SIZE`, without
/// initialising MPI); `None` for a plain process.
pub fn mpi_rank_and_size() -> Option<(usize, usize)> {
    rank_and_size_from(|name| env::var(name).ok())
}

fn rank_and_size_from(get: impl Fn(&str) -> Option<String>) -> Option<(usize, usize)> {
    LAUNCHER_VARS.iter().find_map(|(rank_var, size_var)| {
        let size: usize = get(size_var)?.trim().parse().ok()?;
        let rank: usize = get(rank_var)?.trim().parse().ok()?;
        (size >= 1 && rank < size).then_some((rank, size))
    })
}

#[cfg(feature = "mpi")]
pub use imp::{run_mpi, run_mpi_with, MpiCommunicator, MpiOptions};

#[cfg(feature = "mpi")]
mod imp {
    use crate::{check_rank, panic_message, CallRecorder, CommError, Communicator, Traffic};
    use ::mpi::datatype::PartitionMut;
    use ::mpi::topology::{Communicator as MpiComm, SimpleCommunicator};
    use ::mpi::traits::*;
    use ::mpi::{Count, Tag, Threading};
    use std::fmt::Display;
    use std::panic::{catch_unwind, AssertUnwindSafe};
    use std::thread::{self, ThreadId};
    use std::time::{Duration, Instant};

    /// Exit code of all ranks after a unit panicked (Rust's panic code).
    const PANIC_EXIT_CODE: i32 = 101;
    /// Exit code of all ranks after a failed unit could not reach the others.
    const FAILURE_EXIT_CODE: i32 = 1;

    /// This rank's communicator: the MPI world communicator.
    ///
    /// Only [`run_mpi`] creates one, so it never outlives MPI. It is `Send +
    /// Sync` as [`Communicator`] requires, but MPI is initialised
    /// `MPI_THREAD_FUNNELED`: only the thread that called [`run_mpi`] may
    /// communicate, and calls from any other thread return
    /// [`CommError::Backend`] without touching MPI.
    pub struct MpiCommunicator {
        world: SimpleCommunicator,
        rank: usize,
        size: usize,
        owner: ThreadId,
        recorder: CallRecorder,
    }

    // SAFETY: the only non-thread-safe member is the world communicator
    // handle. It is a constant handle whose drop does nothing, and every use
    // of it goes through `mpi_thread()`, which refuses any thread but the one
    // that initialised MPI, as MPI_THREAD_FUNNELED requires.
    unsafe impl Send for MpiCommunicator {}
    // SAFETY: as for `Send`; the recorder is a `Mutex`.
    unsafe impl Sync for MpiCommunicator {}

    impl MpiCommunicator {
        fn new(world: SimpleCommunicator) -> Self {
            Self {
                rank: world.rank() as usize,
                size: world.size() as usize,
                world,
                owner: thread::current().id(),
                recorder: CallRecorder::new(),
            }
        }

        /// The world communicator, if the caller is the MPI thread.
        fn mpi_thread(&self) -> Result<&SimpleCommunicator, CommError> {
            if thread::current().id() == self.owner {
                Ok(&self.world)
            } else {
                Err(CommError::Backend(
                    "MPI is initialised MPI_THREAD_FUNNELED: communicate only from the thread \
                     that called run_mpi"
                        .into(),
                ))
            }
        }

        fn rank_arg(&self, rank: usize) -> Result<::mpi::Rank, CommError> {
            check_rank(rank, self.size)?;
            Ok(rank as ::mpi::Rank)
        }
    }

    /// A zero-length slice whose pointer is a real address.
    ///
    /// An empty Rust slice points at the dangling address 1, and Open MPI's
    /// `MPI_IN_PLACE` *is* `(void *)1`: an empty payload would be taken for
    /// "in place" (an error at a non-root, silent misbehaviour at the root).
    static PAD: [u8; 1] = [0];

    fn real_ptr(data: &[u8]) -> &[u8] {
        if data.is_empty() {
            &PAD[..0]
        } else {
            data
        }
    }

    /// A zeroed receive buffer of `len` bytes backed by a real allocation
    /// even when `len` is 0 (see [`real_ptr`]); use `&mut buf[..len]`.
    fn recv_buffer(len: usize) -> Vec<u8> {
        vec![0u8; len.max(1)]
    }

    /// `len` as an MPI element count.
    fn count(len: usize) -> Result<Count, CommError> {
        Count::try_from(len)
            .map_err(|_| CommError::Backend(format!("a {len}-byte message exceeds MPI's int count limit")))
    }

    /// Displacements of consecutive parts of `counts`, checked against MPI's
    /// `int` limit; and the total length.
    fn displacements(counts: &[Count]) -> Result<(Vec<Count>, usize), CommError> {
        let mut displs = Vec::with_capacity(counts.len());
        let mut at: Count = 0;
        for &c in counts {
            displs.push(at);
            at = at
                .checked_add(c)
                .ok_or_else(|| CommError::Backend("gathered data exceed MPI's int displacement limit".into()))?;
        }
        Ok((displs, at as usize))
    }

    /// Splits the receive buffer of a varcount gather into the parts.
    fn split(buf: &[u8], counts: &[Count], displs: &[Count]) -> Vec<Vec<u8>> {
        counts.iter().zip(displs).map(|(&c, &d)| buf[d as usize..(d + c) as usize].to_vec()).collect()
    }

    impl Communicator for MpiCommunicator {
        fn rank(&self) -> usize {
            self.rank
        }

        fn size(&self) -> usize {
            self.size
        }

        fn backend(&self) -> &'static str {
            "mpi"
        }

        /// Gathers the counts at the root, then the bytes with
        /// `MPI_Gatherv`.
        fn gather(&self, data: &[u8], root: usize) -> Result<Option<Vec<Vec<u8>>>, CommError> {
            self.recorder.record(|| {
                let world = self.mpi_thread()?;
                let root_process = world.process_at_rank(self.rank_arg(root)?);
                let own = count(data.len())?;
                if self.rank == root {
                    let mut counts = vec![0 as Count; self.size];
                    root_process.gather_into_root(&own, &mut counts[..]);
                    let (displs, total) = displacements(&counts)?;
                    let mut buf = recv_buffer(total);
                    {
                        let mut partition = PartitionMut::new(&mut buf[..total], &counts[..], &displs[..]);
                        root_process.gather_varcount_into_root(real_ptr(data), &mut partition);
                    }
                    let parts = split(&buf, &counts, &displs);
                    let traffic = Traffic::gather(self.rank, root, data.len(), Some(&parts));
                    Ok((Some(parts), traffic))
                } else {
                    root_process.gather_into(&own);
                    root_process.gather_varcount_into(real_ptr(data));
                    Ok((None, Traffic::gather(self.rank, root, data.len(), None)))
                }
            })
        }

        /// Exchanges the counts with `MPI_Allgather`, then the bytes with
        /// `MPI_Allgatherv`.
        fn all_gather(&self, data: &[u8]) -> Result<Vec<Vec<u8>>, CommError> {
            self.recorder.record(|| {
                let world = self.mpi_thread()?;
                let own = count(data.len())?;
                let mut counts = vec![0 as Count; self.size];
                world.all_gather_into(&own, &mut counts[..]);
                // Every rank knows every count, so all fail here alike.
                let (displs, total) = displacements(&counts)?;
                let mut buf = recv_buffer(total);
                {
                    let mut partition = PartitionMut::new(&mut buf[..total], &counts[..], &displs[..]);
                    world.all_gather_varcount_into(real_ptr(data), &mut partition);
                }
                let parts = split(&buf, &counts, &displs);
                let traffic = Traffic::all_gather(self.rank, &parts);
                Ok((parts, traffic))
            })
        }

        /// Broadcasts the length, then the bytes, with `MPI_Bcast`.
        fn broadcast(&self, data: Option<&[u8]>, root: usize) -> Result<Vec<u8>, CommError> {
            self.recorder.record(|| {
                let world = self.mpi_thread()?;
                let root_process = world.process_at_rank(self.rank_arg(root)?);
                let mut buf = if self.rank == root {
                    data.ok_or_else(|| CommError::Mismatch(format!("broadcast: root {root} passed no data")))?.to_vec()
                } else {
                    Vec::new()
                };
                let mut len = buf.len() as u64;
                root_process.broadcast_into(&mut len);
                let len = usize::try_from(len).map_err(|_| CommError::Backend(format!("broadcast of {len} bytes")))?;
                count(len)?;
                buf.resize(len, 0);
                if len > 0 {
                    root_process.broadcast_into(&mut buf[..]);
                }
                let traffic = Traffic::broadcast(self.rank, root, self.size, len);
                Ok((buf, traffic))
            })
        }

        /// `MPI_Send` (standard mode: may block until matched for large
        /// messages).
        fn send(&self, dest: usize, tag: u32, data: &[u8]) -> Result<(), CommError> {
            self.recorder.record(|| {
                let world = self.mpi_thread()?;
                let dest = self.rank_arg(dest)?;
                let tag =
                    Tag::try_from(tag).map_err(|_| CommError::Backend(format!("tag {tag} exceeds MPI's tag range")))?;
                count(data.len())?;
                world.process_at_rank(dest).send_with_tag(real_ptr(data), tag);
                Ok(((), Traffic::send(data.len())))
            })
        }

        /// Matched probe and receive of the whole message.
        fn recv(&self, src: usize, tag: u32) -> Result<Vec<u8>, CommError> {
            self.recorder.record(|| {
                let world = self.mpi_thread()?;
                let src = self.rank_arg(src)?;
                let tag =
                    Tag::try_from(tag).map_err(|_| CommError::Backend(format!("tag {tag} exceeds MPI's tag range")))?;
                let (msg, _status) = world.process_at_rank(src).receive_vec_with_tag::<u8>(tag);
                let traffic = Traffic::recv(msg.len());
                Ok((msg, traffic))
            })
        }

        fn barrier(&self) -> Result<(), CommError> {
            self.recorder.record(|| {
                self.mpi_thread()?.barrier();
                Ok(((), Traffic::none()))
            })
        }

        fn recorder(&self) -> &CallRecorder {
            &self.recorder
        }
    }

    /// Writes `line` to stderr in one write, so that the lines of different
    /// ranks, merged by the launcher, do not interleave.
    fn report(line: &str) {
        use std::io::Write;
        let mut buf = String::with_capacity(line.len() + 1);
        buf.push_str(line);
        buf.push('\n');
        let _ = std::io::stderr().write_all(buf.as_bytes());
    }

    /// Options of [`run_mpi_with`].
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub struct MpiOptions {
        /// How long a rank whose unit function failed waits for the other
        /// ranks to reach the final agreement before it aborts them all.
        pub failure_timeout: Duration,
    }

    impl Default for MpiOptions {
        /// A 10 s failure timeout.
        fn default() -> Self {
            Self { failure_timeout: Duration::from_secs(10) }
        }
    }

    /// [`run_mpi_with`] with default options.
    pub fn run_mpi<T, E, F>(f: F) -> Result<T, CommError>
    where
        E: Display,
        F: FnOnce(&dyn Communicator) -> Result<T, E>,
    {
        run_mpi_with(MpiOptions::default(), f)
    }

    /// Initialises MPI (once per process; a second call returns
    /// [`CommError::Backend`]), runs `f` on this rank's communicator, agrees
    /// with all ranks on the outcome, finalises MPI and returns: `Ok` on
    /// every rank if every rank's `f` succeeded, otherwise
    /// [`CommError::PeerFailed`] naming the lowest failed rank on every rank.
    /// A rank whose `f` failed *because* it received `PeerFailed` reports the
    /// original failure. On panic, or if a failed rank cannot reach the
    /// others within `options.failure_timeout`, all ranks are aborted (see the
    /// module documentation): `mpirun` never hangs.
    pub fn run_mpi_with<T, E, F>(options: MpiOptions, f: F) -> Result<T, CommError>
    where
        E: Display,
        F: FnOnce(&dyn Communicator) -> Result<T, E>,
    {
        let (universe, _provided) = ::mpi::initialize_with_threading(Threading::Funneled)
            .ok_or_else(|| CommError::Backend("MPI is already initialised: call run_mpi once per process".into()))?;
        let world = universe.world();
        // A separate context for the final agreement, so that it can never
        // match a collective that the unit code left unfinished.
        let verdict_comm = world.duplicate();
        let comm = MpiCommunicator::new(world);
        let result = match catch_unwind(AssertUnwindSafe(|| f(&comm))) {
            Ok(result) => result,
            Err(payload) => {
                let message = panic_message(payload.as_ref());
                report(&format!(
                    "sortfirst-comm: rank {} of {} panicked: {message}; aborting all ranks",
                    comm.rank, comm.size
                ));
                comm.world.abort(PANIC_EXIT_CODE);
            }
        };
        let local = result.as_ref().err().map(|e| match comm.recorder.peer_failure() {
            Some(CommError::PeerFailed { rank, message }) => (rank, message),
            _ => (comm.rank, e.to_string()),
        });
        let verdict = final_verdict(&comm, &verdict_comm, local.as_ref(), options.failure_timeout);
        if let Some(e) = &verdict {
            // Every rank reports the failure before any rank may exit: once
            // one rank exits non-zero, mpirun kills the others.
            report(&format!("sortfirst-comm: rank {} of {}: {e}", comm.rank, comm.size));
            verdict_comm.barrier();
        }
        drop(verdict_comm);
        drop(comm);
        drop(universe); // MPI_Finalize
        match (result, verdict) {
            (Ok(value), None) => Ok(value),
            (_, Some(e)) => Err(e),
            (Err(e), None) => Err(CommError::Backend(format!("the agreement lost this rank's failure: {e}"))),
        }
    }

    /// The final agreement: every rank contributes `[failed, origin rank,
    /// message length]` through a non-blocking all-gather on `vc` (polled, so
    /// a failed rank can give up after `timeout`), then the chosen failure's
    /// message is broadcast from a rank that holds it.
    fn final_verdict(
        comm: &MpiCommunicator,
        vc: &SimpleCommunicator,
        local: Option<&(usize, String)>,
        timeout: Duration,
    ) -> Option<CommError> {
        let n = comm.size;
        let mine: [i64; 3] = match local {
            None => [0, 0, 0],
            Some((origin, message)) => [1, *origin as i64, message.len() as i64],
        };
        let mut all = vec![0i64; 3 * n];
        ::mpi::request::scope(|scope| {
            let mut request = vc.immediate_all_gather_into(scope, &mine[..], &mut all[..]);
            let start = Instant::now();
            loop {
                match request.test() {
                    Ok(_status) => break,
                    Err(pending) => request = pending,
                }
                if let Some((_, message)) = local {
                    if start.elapsed() > timeout {
                        report(&format!(
                            "sortfirst-comm: rank {} of {n} failed: {message}; the other ranks did \
                             not reach the end of the run within {timeout:?} (they wait in \
                             communication this rank left); aborting all ranks",
                            comm.rank
                        ));
                        comm.world.abort(FAILURE_EXIT_CODE);
                    }
                }
                thread::sleep(Duration::from_millis(1));
            }
        });
        // (reporting rank, origin, message length) of each failed rank.
        let failed =
            all.chunks_exact(3).enumerate().filter(|(_, e)| e[0] != 0).map(|(r, e)| (r, e[1] as usize, e[2] as usize));
        // The lowest origin; a rank reporting its own failure holds the
        // original message, so prefer it, then the lowest reporting rank.
        let (reporter, origin, len) = failed.min_by_key(|&(r, origin, _)| (origin, r != origin, r))?;
        let mut buf = if reporter == comm.rank {
            local.map(|(_, m)| m.as_bytes().to_vec()).unwrap_or_default()
        } else {
            vec![0u8; len]
        };
        if len > 0 {
            vc.process_at_rank(reporter as ::mpi::Rank).broadcast_into(&mut buf[..]);
        }
        Some(CommError::PeerFailed { rank: origin, message: String::from_utf8_lossy(&buf).into_owned() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env_of(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let map: HashMap<String, String> = pairs.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        move |name| map.get(name).cloned()
    }

    #[test]
    fn detects_launchers_from_the_environment() {
        assert_eq!(rank_and_size_from(env_of(&[])), None);
        let ompi = env_of(&[("OMPI_COMM_WORLD_RANK", "2"), ("OMPI_COMM_WORLD_SIZE", "4")]);
        assert_eq!(rank_and_size_from(ompi), Some((2, 4)));
        let pmi = env_of(&[("PMI_RANK", "0"), ("PMI_SIZE", "1")]);
        assert_eq!(rank_and_size_from(pmi), Some((0, 1)));
        let broken = env_of(&[("PMI_RANK", "5"), ("PMI_SIZE", "4")]);
        assert_eq!(rank_and_size_from(broken), None);
        let garbage = env_of(&[("OMPI_COMM_WORLD_RANK", "x"), ("OMPI_COMM_WORLD_SIZE", "4")]);
        assert_eq!(rank_and_size_from(garbage), None);
    }

    #[test]
    fn this_test_process_was_not_started_by_mpirun() {
        if env::var_os("OMPI_COMM_WORLD_SIZE").is_none() && env::var_os("PMI_SIZE").is_none() {
            assert_eq!(mpi_rank_and_size(), None);
        }
    }
}
