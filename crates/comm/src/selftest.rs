//! A self-test of a [`Communicator`], run by every unit: the same checks for
//! every backend (the in-process tests and the `mpi_selftest` example use
//! it), so all backends are held to one contract.
//!
//! It checks the results of `barrier`, `gather` (two roots, payloads of
//! different sizes, empty ones and a large one), `all_gather`, `broadcast`, a
//! `send`/`recv` ring with three tags (one message empty) and `agree`, and after each call that
//! [`Communicator::take_stats`] reports exactly the logical traffic
//! documented on [`crate::CommStats`]. It resets the stats as it goes.

use crate::{CommStats, Communicator};

/// The deterministic payload of `rank` for check `salt`; some are empty.
pub fn payload(rank: usize, salt: usize) -> Vec<u8> {
    let len = (rank * 5 + salt) % 11;
    (0..len).map(|i| (rank * 31 + i * 7 + salt * 13) as u8).collect()
}

/// A large payload (tens of KiB, differing per rank), like a sub-image.
pub fn large_payload(rank: usize) -> Vec<u8> {
    let len = 40_000 + rank * 1_237;
    (0..len).map(|i| (i * 13 + rank * 7) as u8).collect()
}

macro_rules! ensure {
    ($cond:expr, $($fmt:tt)+) => {
        if !$cond {
            return Err(format!($($fmt)+));
        }
    };
}

/// Expected logical traffic of one call, to compare with the stats.
#[derive(Default)]
struct Expect {
    sent: (u64, u64),
    received: (u64, u64),
}

fn check_stats(comm: &dyn Communicator, what: &str, calls: u64, e: Expect) -> Result<(), String> {
    let s: CommStats = comm.take_stats();
    let me = comm.rank();
    ensure!(
        s.calls == calls
            && (s.messages_sent, s.bytes_sent) == e.sent
            && (s.messages_received, s.bytes_received) == e.received,
        "rank {me}: {what}: stats {s:?}, expected {calls} calls, sent (messages, bytes) {:?}, \
         received {:?}",
        e.sent,
        e.received
    );
    ensure!(s.comm_time_s >= 0.0 && s.compute_time_s >= 0.0, "rank {me}: {what}: negative time in {s:?}");
    Ok(())
}

fn len(v: &[u8]) -> u64 {
    v.len() as u64
}

/// Runs all checks on `comm`; every unit of the group must call it (it is a
/// sequence of collectives). Returns a message naming the rank and the
/// failed check.
pub fn run_checks(comm: &dyn Communicator) -> Result<(), String> {
    let n = comm.size();
    let me = comm.rank();
    ensure!(n >= 1 && me < n, "rank {me} out of range for size {n}");
    fn err(me: usize, what: &str) -> impl Fn(crate::CommError) -> String + '_ {
        move |e| format!("rank {me}: {what}: {e}")
    }
    let others = (n - 1) as u64;
    comm.take_stats();

    comm.barrier().map_err(err(me, "barrier"))?;
    check_stats(comm, "barrier", 1, Expect::default())?;

    // Gathers at the first and the last rank, small and large payloads.
    for (salt, root, large) in [(1, 0, false), (2, n - 1, false), (0, 0, true)] {
        let make = |r: usize| if large { large_payload(r) } else { payload(r, salt) };
        let what = format!("gather(root {root}, salt {salt})");
        let mine = make(me);
        let got = comm.gather(&mine, root).map_err(err(me, &what))?;
        if me == root {
            let want: Vec<Vec<u8>> = (0..n).map(make).collect();
            ensure!(got.as_ref() == Some(&want), "rank {me}: {what}: wrong payloads at root");
            let bytes = (0..n).filter(|&r| r != root).map(|r| len(&make(r))).sum();
            check_stats(comm, &what, 1, Expect { received: (others, bytes), ..Expect::default() })?;
        } else {
            ensure!(got.is_none(), "rank {me}: {what}: non-root received data");
            let sent = if n > 1 { (1, len(&mine)) } else { (0, 0) };
            check_stats(comm, &what, 1, Expect { sent, ..Expect::default() })?;
        }
    }

    // All-gather, then an all-gather of empty payloads.
    let mine = payload(me, 3);
    let got = comm.all_gather(&mine).map_err(err(me, "all_gather"))?;
    let want: Vec<Vec<u8>> = (0..n).map(|r| payload(r, 3)).collect();
    ensure!(got == want, "rank {me}: all_gather: wrong payloads");
    let theirs = (0..n).filter(|&r| r != me).map(|r| len(&payload(r, 3))).sum();
    check_stats(comm, "all_gather", 1, Expect { sent: (others, len(&mine) * others), received: (others, theirs) })?;
    let got = comm.all_gather(&[]).map_err(err(me, "empty all_gather"))?;
    ensure!(got == vec![Vec::<u8>::new(); n], "rank {me}: empty all_gather: {got:?}");
    check_stats(comm, "empty all_gather", 1, Expect { sent: (others, 0), received: (others, 0) })?;

    // Broadcast from the middle rank.
    let root = n / 2;
    let data = payload(root, 4);
    let data = if data.is_empty() { vec![42] } else { data };
    let arg = (me == root).then_some(&data[..]);
    let got = comm.broadcast(arg, root).map_err(err(me, "broadcast"))?;
    ensure!(got == data, "rank {me}: broadcast: got {got:?}, want {data:?}");
    let e = if n == 1 {
        Expect::default()
    } else if me == root {
        Expect { sent: (others, len(&data) * others), ..Expect::default() }
    } else {
        Expect { received: (1, len(&data)), ..Expect::default() }
    };
    check_stats(comm, "broadcast", 1, e)?;

    // A ring with two tags: even ranks send first, odd ranks receive first,
    // so this is correct even where a send blocks until it is matched.
    let next = (me + 1) % n;
    let prev = (me + n - 1) % n;
    let msg = |r: usize, tag: u32| {
        let mut m = payload(r, tag as usize);
        m.push(tag as u8);
        m
    };
    let sends = |comm: &dyn Communicator| -> Result<(), String> {
        for tag in [10, 11] {
            comm.send(next, tag, &msg(me, tag)).map_err(err(me, "ring send"))?;
        }
        comm.send(next, 12, &[]).map_err(err(me, "ring send (empty)"))
    };
    let recvs = |comm: &dyn Communicator| -> Result<(), String> {
        for tag in [10, 11] {
            let got = comm.recv(prev, tag).map_err(err(me, "ring recv"))?;
            ensure!(got == msg(prev, tag), "rank {me}: ring recv from {prev} tag {tag}: got {got:?}");
        }
        let got = comm.recv(prev, 12).map_err(err(me, "ring recv (empty)"))?;
        ensure!(got.is_empty(), "rank {me}: empty message arrived as {got:?}");
        Ok(())
    };
    if me & 1 == 0 {
        sends(comm)?;
        recvs(comm)?;
    } else {
        recvs(comm)?;
        sends(comm)?;
    }
    let sent = len(&msg(me, 10)) + len(&msg(me, 11));
    let received = len(&msg(prev, 10)) + len(&msg(prev, 11));
    check_stats(comm, "ring", 6, Expect { sent: (3, sent), received: (3, received) })?;

    comm.agree(Ok(())).map_err(err(me, "agree"))?;
    check_stats(comm, "agree", 1, Expect { sent: (others, others), received: (others, others) })?;

    comm.barrier().map_err(err(me, "final barrier"))?;
    let total = comm.total_stats();
    ensure!(total.calls >= 15, "rank {me}: total stats count {} calls", total.calls);
    Ok(())
}
