//! The communicator self-test on the MPI world communicator: the same checks
//! as the in-process backends' tests (`sortfirst_comm::selftest`), plus the
//! MPI backend's own rules. Exits non-zero on any failure.
//!
//! ```text
//! cargo build -p sortfirst-comm --features mpi --example mpi_selftest
//! mpirun --allow-run-as-root --oversubscribe -np 4 target/debug/examples/mpi_selftest
//! ```

use sortfirst_comm::{mpi_rank_and_size, run_mpi, selftest, CommError, Communicator};
use std::io::Write;
use std::process::ExitCode;

/// One line on stderr in a single write, so ranks' lines do not interleave.
fn report(line: &str) {
    let _ = std::io::stderr().write_all(format!("{line}\n").as_bytes());
}

fn checks(c: &dyn Communicator) -> Result<(usize, usize), String> {
    let me = c.rank();
    if c.backend() != "mpi" {
        return Err(format!("rank {me}: backend {:?}", c.backend()));
    }
    // The launcher's view, read without MPI, agrees with MPI's.
    if let Some(launched) = mpi_rank_and_size() {
        if launched != (c.rank(), c.size()) {
            return Err(format!("rank {me}: launcher says {launched:?}, MPI says size {}", c.size()));
        }
    }
    selftest::run_checks(c)?;
    // MPI is funneled: another thread is refused without touching MPI.
    let from_other_thread = std::thread::scope(|s| s.spawn(|| c.barrier()).join())
        .map_err(|_| format!("rank {me}: barrier on another thread panicked"))?;
    if !matches!(from_other_thread, Err(CommError::Backend(_))) {
        return Err(format!("rank {me}: barrier on another thread gave {from_other_thread:?}"));
    }
    // And the group still works afterwards.
    selftest::run_checks(c)?;
    Ok((me, c.size()))
}

fn main() -> ExitCode {
    let rank = mpi_rank_and_size().map_or(0, |(r, _)| r);
    match run_mpi(checks) {
        Ok((rank, size)) => {
            println!("rank {rank} of {size}: mpi selftest passed");
            ExitCode::SUCCESS
        }
        Err(e) => {
            report(&format!("rank {rank}: mpi selftest failed: {e}"));
            ExitCode::FAILURE
        }
    }
}
