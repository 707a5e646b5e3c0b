//! Makes rank 2 fail on purpose, to check that every rank ends with an error
//! naming rank 2 and that `mpirun` never hangs. Needs at least 3 ranks; the
//! mode is the first argument:
//!
//! * `agree`: rank 2's local step fails; all ranks call `agree`, learn it,
//!   and return the error.
//! * `return`: rank 2 returns an error, the others succeed; `run_mpi`'s final
//!   agreement makes every rank return `PeerFailed { rank: 2 }`.
//! * `stuck`: rank 2 returns an error while the others wait in an all-gather
//!   it never joins: rank 2 gives up after 3 s and aborts all ranks.
//! * `panic`: rank 2 panics while the others wait in a barrier: it aborts all
//!   ranks at once.
//!
//! Each rank that returns prints `rank R: error: ...`; the exit code is 3
//! (1 or 101 after an abort).
//!
//! ```text
//! mpirun --allow-run-as-root --oversubscribe -np 4 target/debug/examples/mpi_failtest return
//! ```

use sortfirst_comm::{mpi_rank_and_size, run_mpi_with, Communicator, MpiOptions};
use std::io::Write;
use std::process::ExitCode;
use std::time::Duration;

/// One line on stderr in a single write, so ranks' lines do not interleave.
fn report(line: &str) {
    let _ = std::io::stderr().write_all(format!("{line}\n").as_bytes());
}

fn unit(c: &dyn Communicator, mode: &str) -> Result<(), String> {
    let me = c.rank();
    if c.size() < 3 {
        return Err(format!("mpi_failtest needs at least 3 ranks, got {}", c.size()));
    }
    c.barrier().map_err(|e| e.to_string())?;
    match mode {
        "agree" => {
            let local = if me == 2 { Err("rank 2 could not load its data (on purpose)".to_string()) } else { Ok(()) };
            c.agree(local).map_err(|e| e.to_string())?;
            Err("agree did not report rank 2's failure".into())
        }
        "return" => {
            if me == 2 {
                return Err("rank 2 fails on purpose".into());
            }
            Ok(())
        }
        "stuck" => {
            if me == 2 {
                return Err("rank 2 fails on purpose before the all-gather".into());
            }
            c.all_gather(b"cost").map_err(|e| e.to_string())?;
            Ok(())
        }
        "panic" => {
            if me == 2 {
                panic!("rank 2 panics on purpose");
            }
            c.barrier().map_err(|e| e.to_string())?;
            Ok(())
        }
        other => Err(format!("unknown mode {other:?}: agree, return, stuck or panic")),
    }
}

fn main() -> ExitCode {
    let mode = std::env::args().nth(1).unwrap_or_else(|| "return".into());
    let rank = mpi_rank_and_size().map_or(0, |(r, _)| r);
    let options = MpiOptions { failure_timeout: Duration::from_secs(3) };
    match run_mpi_with(options, |c: &dyn Communicator| unit(c, &mode)) {
        Ok(()) => {
            println!("rank {rank}: no failure (mode {mode})");
            ExitCode::SUCCESS
        }
        Err(e) => {
            report(&format!("rank {rank}: error: {e}"));
            ExitCode::from(3)
        }
    }
}
