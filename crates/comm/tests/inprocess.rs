//! Tests of the two in-process backends, `threads` and `sequential`, held to
//! the same contract: results of every operation for N in {1, 2, 3, 5, 8, 16,
//! 64}, stats, failure propagation without hangs, deadlock and mismatch
//! detection, and (sequential) one unit at a time with honest compute times.
//! Every run goes through `with_timeout`, so a hang fails the test instead of
//! blocking the suite.

use sortfirst_comm::{run_sequential, run_threads, selftest, CommError, Communicator, UnitError, UnitOutcome};
use std::fmt;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::Mutex;
use std::time::{Duration, Instant};

const SIZES: [usize; 7] = [1, 2, 3, 5, 8, 16, 64];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Backend {
    Threads,
    Sequential,
}

const BACKENDS: [Backend; 2] = [Backend::Threads, Backend::Sequential];

impl Backend {
    fn run<T, E, F>(self, n: usize, f: F) -> Vec<UnitOutcome<T, E>>
    where
        T: Send,
        E: fmt::Display + Send,
        F: Fn(&dyn Communicator) -> Result<T, E> + Sync,
    {
        match self {
            Backend::Threads => run_threads(n, f),
            Backend::Sequential => run_sequential(n, f),
        }
    }
}

/// Runs `f` on another thread and fails the test if it takes longer than
/// `secs` (a hang), re-raising its panic otherwise.
fn with_timeout<R: Send + 'static>(secs: u64, what: &str, f: impl FnOnce() -> R + Send + 'static) -> R {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)));
    });
    match rx.recv_timeout(Duration::from_secs(secs)) {
        Ok(Ok(r)) => r,
        Ok(Err(panic)) => std::panic::resume_unwind(panic),
        Err(RecvTimeoutError::Timeout) => panic!("{what}: no result within {secs} s (hang)"),
        Err(RecvTimeoutError::Disconnected) => panic!("{what}: test thread vanished"),
    }
}

/// Error type of the test units: a deliberate failure, or a comm error.
#[derive(Debug, Clone, PartialEq)]
enum TestError {
    Boom(String),
    Comm(CommError),
}

impl fmt::Display for TestError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TestError::Boom(m) => write!(f, "{m}"),
            TestError::Comm(e) => write!(f, "{e}"),
        }
    }
}

impl From<CommError> for TestError {
    fn from(e: CommError) -> Self {
        TestError::Comm(e)
    }
}

fn comm_error<T: fmt::Debug>(o: &UnitOutcome<T, TestError>) -> &CommError {
    match &o.result {
        Err(UnitError::Returned(TestError::Comm(e))) => e,
        other => panic!("unit {}: expected a comm error, got {other:?}", o.rank),
    }
}

#[test]
fn selftest_passes_on_every_size() {
    for backend in BACKENDS {
        for n in SIZES {
            let outcomes =
                with_timeout(120, &format!("{backend:?} n={n}"), move || backend.run(n, selftest::run_checks));
            assert_eq!(outcomes.len(), n);
            for (r, o) in outcomes.iter().enumerate() {
                assert_eq!(o.rank, r);
                if let Err(e) = &o.result {
                    panic!("{backend:?} n={n} rank {r}: {e}");
                }
                assert_eq!(o.stats.calls, 15, "{backend:?} n={n} rank {r}: total calls");
            }
        }
    }
}

#[test]
fn zero_units_run_nothing() {
    for backend in BACKENDS {
        let outcomes = backend.run(0, |_c: &dyn Communicator| -> Result<(), CommError> { panic!("must not run") });
        assert!(outcomes.is_empty());
    }
}

#[test]
fn in_process_sends_are_buffered_and_matched_by_tag() {
    for backend in BACKENDS {
        for n in SIZES {
            let outcomes = with_timeout(60, "tags", move || {
                backend.run(n, |c: &dyn Communicator| -> Result<(), TestError> {
                    let (me, n) = (c.rank(), c.size());
                    let next = (me + 1) % n;
                    let prev = (me + n - 1) % n;
                    for tag in [1u32, 2, 2] {
                        c.send(next, tag, &[me as u8, tag as u8])?;
                    }
                    // Receive out of order: tag 2 twice (FIFO), then tag 1.
                    for tag in [2u32, 2, 1] {
                        let m = c.recv(prev, tag)?;
                        if m != [prev as u8, tag as u8] {
                            return Err(TestError::Boom(format!("got {m:?} for tag {tag}")));
                        }
                    }
                    Ok(())
                })
            });
            for o in &outcomes {
                assert!(o.result.is_ok(), "{backend:?} n={n}: {o:?}");
            }
        }
    }
}

/// Ranks that take part in the failure tests: the one in the middle fails.
fn failing_rank(n: usize) -> usize {
    n / 2
}

#[derive(Clone, Copy, Debug)]
enum Failure {
    Error,
    Panic,
    EarlyOk,
}

fn check_failure(backend: Backend, n: usize, failure: Failure) {
    let bad = failing_rank(n);
    let failed_at: &'static Mutex<Option<Instant>> = Box::leak(Box::new(Mutex::new(None)));
    let noticed: &'static Mutex<Vec<Instant>> = Box::leak(Box::new(Mutex::new(Vec::new())));
    let outcomes = with_timeout(30, &format!("{backend:?} n={n} {failure:?}"), move || {
        backend.run(n, move |c: &dyn Communicator| -> Result<(), TestError> {
            c.all_gather(&[c.rank() as u8])?;
            if c.rank() == bad {
                *failed_at.lock().unwrap() = Some(Instant::now());
                match failure {
                    Failure::Error => return Err(TestError::Boom(format!("boom at {bad}"))),
                    Failure::Panic => panic!("kaboom at {bad}"),
                    Failure::EarlyOk => return Ok(()),
                }
            }
            std::thread::sleep(Duration::from_millis(2));
            let r = c.all_gather(&[1, 2, 3]);
            noticed.lock().unwrap().push(Instant::now());
            r?;
            Ok(())
        })
    });
    let label = format!("{backend:?} n={n} {failure:?}");
    match (failure, &outcomes[bad].result) {
        (Failure::Error, Err(UnitError::Returned(TestError::Boom(m)))) => {
            assert!(m.contains("boom"), "{label}")
        }
        (Failure::Panic, Err(UnitError::Panicked(m))) => assert!(m.contains("kaboom"), "{label}"),
        (Failure::EarlyOk, Ok(())) => {}
        (_, other) => panic!("{label}: failing unit ended with {other:?}"),
    }
    let expected_message = match failure {
        Failure::Error => "boom at",
        Failure::Panic => "panicked: kaboom at",
        Failure::EarlyOk => "returned before joining all_gather",
    };
    for o in outcomes.iter().filter(|o| o.rank != bad) {
        match comm_error(o) {
            CommError::PeerFailed { rank, message } => {
                assert_eq!(*rank, bad, "{label}: unit {} names the wrong rank", o.rank);
                assert!(message.contains(expected_message), "{label}: unit {}: message {message:?}", o.rank);
            }
            e => panic!("{label}: unit {}: {e:?}", o.rank),
        }
    }
    let failed_at = failed_at.lock().unwrap().expect("the failing unit ran");
    for t in noticed.lock().unwrap().iter() {
        let delay = t.saturating_duration_since(failed_at);
        assert!(delay < Duration::from_secs(1), "{label}: a unit noticed after {delay:?}");
    }
}

#[test]
fn a_unit_returning_an_error_fails_the_others_quickly() {
    for backend in BACKENDS {
        for n in SIZES {
            check_failure(backend, n, Failure::Error);
        }
    }
}

#[test]
fn a_panicking_unit_fails_the_others_quickly() {
    for backend in BACKENDS {
        for n in SIZES {
            check_failure(backend, n, Failure::Panic);
        }
    }
}

#[test]
fn a_unit_returning_early_fails_the_others_quickly() {
    for backend in BACKENDS {
        for n in SIZES {
            check_failure(backend, n, Failure::EarlyOk);
        }
    }
}

#[test]
fn after_a_failure_every_later_call_fails_too() {
    for backend in BACKENDS {
        let outcomes = with_timeout(30, "later calls", move || {
            backend.run(4, |c: &dyn Communicator| -> Result<usize, TestError> {
                if c.rank() == 3 {
                    return Err(TestError::Boom("three".into()));
                }
                let first = c.barrier().unwrap_err();
                let mut failures = 0;
                for e in [
                    c.barrier().err(),
                    c.all_gather(b"x").err(),
                    c.gather(b"x", 0).err(),
                    c.broadcast(Some(b"x"), c.rank()).err(),
                    c.send(0, 1, b"x").err(),
                    c.recv(0, 1).err(),
                ] {
                    if e.as_ref() == Some(&first) {
                        failures += 1;
                    }
                }
                assert!(matches!(first, CommError::PeerFailed { rank: 3, .. }), "{first:?}");
                Ok(failures)
            })
        });
        for o in &outcomes[..3] {
            assert!(matches!(o.result, Ok(6)), "{backend:?}: {o:?}");
        }
    }
}

#[test]
fn agree_names_the_lowest_failed_rank_everywhere() {
    for backend in BACKENDS {
        for n in SIZES {
            let outcomes = with_timeout(60, "agree", move || {
                backend.run(n, |c: &dyn Communicator| -> Result<(), TestError> {
                    c.agree(Ok(()))?;
                    let me = c.rank();
                    let local = if me == 2 || me == 3 { Err(format!("bad input at {me}")) } else { Ok(()) };
                    c.agree(local)?;
                    Ok(())
                })
            });
            for o in &outcomes {
                if n <= 2 {
                    assert!(o.result.is_ok(), "{backend:?} n={n}: {o:?}");
                } else {
                    assert_eq!(
                        comm_error(o),
                        &CommError::PeerFailed { rank: 2, message: "bad input at 2".into() },
                        "{backend:?} n={n}"
                    );
                }
            }
        }
    }
}

#[test]
fn mismatched_collectives_are_reported() {
    for backend in BACKENDS {
        let outcomes = with_timeout(30, "mismatch", move || {
            backend.run(4, |c: &dyn Communicator| -> Result<(), TestError> {
                if c.rank() == 1 {
                    c.barrier()?;
                } else {
                    c.all_gather(b"cost")?;
                }
                Ok(())
            })
        });
        let errors: Vec<&CommError> = outcomes.iter().map(comm_error).collect();
        assert!(
            errors.iter().all(|e| matches!(e, CommError::Mismatch(m) if m.contains("barrier"))),
            "{backend:?}: {errors:?}"
        );
        // Different roots are a mismatch too.
        let outcomes = with_timeout(30, "root mismatch", move || {
            backend.run(3, |c: &dyn Communicator| -> Result<(), TestError> {
                c.gather(b"x", c.rank().min(1))?;
                c.barrier()?;
                Ok(())
            })
        });
        assert!(outcomes
            .iter()
            .any(|o| matches!(o.result, Err(UnitError::Returned(TestError::Comm(CommError::Mismatch(_)))))));
        assert!(outcomes.iter().all(|o| o.result.is_err()), "{backend:?}: {outcomes:?}");
    }
}

#[test]
fn deadlocks_are_detected_instead_of_hanging() {
    for backend in BACKENDS {
        for n in SIZES {
            let outcomes = with_timeout(30, &format!("deadlock {backend:?} n={n}"), move || {
                backend.run(n, |c: &dyn Communicator| -> Result<(), TestError> {
                    // Everyone receives first: nobody ever sends.
                    c.recv((c.rank() + 1) % c.size(), 9)?;
                    Ok(())
                })
            });
            for o in &outcomes {
                match comm_error(o) {
                    CommError::Deadlock(m) => assert!(m.contains("tag 9"), "{m}"),
                    e => panic!("{backend:?} n={n}: {e:?}"),
                }
            }
        }
    }
}

#[test]
fn receiving_from_a_finished_unit_fails() {
    for backend in BACKENDS {
        let outcomes = with_timeout(30, "finished sender", move || {
            backend.run(2, |c: &dyn Communicator| -> Result<(), TestError> {
                if c.rank() == 0 {
                    c.recv(1, 4)?;
                }
                Ok(())
            })
        });
        assert!(outcomes[1].result.is_ok());
        assert!(
            matches!(comm_error(&outcomes[0]), CommError::PeerFailed { rank: 1, message } if message.contains("tag 4"))
        );
    }
}

#[test]
fn invalid_ranks_are_rejected() {
    for backend in BACKENDS {
        let outcomes = with_timeout(30, "invalid", move || {
            backend.run(2, |c: &dyn Communicator| -> Result<(), TestError> {
                let want = CommError::InvalidRank { rank: 2, size: 2 };
                assert_eq!(c.send(2, 0, b"").unwrap_err(), want);
                assert_eq!(c.recv(2, 0).unwrap_err(), want);
                assert_eq!(c.gather(b"", 2).unwrap_err(), want);
                assert_eq!(c.broadcast(Some(b""), 2).unwrap_err(), want);
                // Still usable afterwards.
                c.barrier()?;
                Ok(())
            })
        });
        assert!(outcomes.iter().all(|o| o.result.is_ok()), "{outcomes:?}");
    }
}

/// A mixed, matched communication pattern: collectives with rotating roots,
/// shifted point-to-point exchanges, payloads of varying size.
fn stress(c: &dyn Communicator, rounds: usize, probe: Option<&Probe>) -> Result<(), TestError> {
    let (me, n) = (c.rank(), c.size());
    let compute = || {
        if let Some(p) = probe {
            p.compute();
        }
    };
    for round in 0..rounds {
        compute();
        let root = (round * 7) % n;
        let mine = vec![me as u8; (me + round) % 5];
        if let Some(parts) = c.gather(&mine, root)? {
            for (r, p) in parts.iter().enumerate() {
                if p.len() != (r + round) % 5 || p.iter().any(|&b| b != r as u8) {
                    return Err(TestError::Boom(format!("round {round}: bad part {r}")));
                }
            }
        }
        compute();
        let all = c.all_gather(&(round as u32).to_le_bytes())?;
        if all.iter().any(|p| p[..] != (round as u32).to_le_bytes()) {
            return Err(TestError::Boom(format!("round {round}: bad all_gather")));
        }
        compute();
        let shift = 1 + round % n.max(1);
        let to = (me + shift) % n;
        let from = (me + n - shift % n) % n;
        c.send(to, round as u32, &[me as u8, round as u8])?;
        compute();
        let m = c.recv(from, round as u32)?;
        if m != [from as u8, round as u8] {
            return Err(TestError::Boom(format!("round {round}: bad message {m:?}")));
        }
        let b = c.broadcast((me == root).then_some(&[round as u8; 3][..]), root)?;
        if b != [round as u8; 3] {
            return Err(TestError::Boom(format!("round {round}: bad broadcast")));
        }
        compute();
        if round % 3 == 0 {
            c.barrier()?;
        }
    }
    Ok(())
}

/// Counts the units that are inside unit code at once.
#[derive(Default)]
struct Probe {
    running: AtomicUsize,
    max: AtomicUsize,
    pause: Duration,
}

impl Probe {
    fn compute(&self) {
        let now = self.running.fetch_add(1, Ordering::SeqCst) + 1;
        self.max.fetch_max(now, Ordering::SeqCst);
        if self.pause.is_zero() {
            std::hint::black_box((0..2000u64).sum::<u64>());
        } else {
            std::thread::sleep(self.pause);
        }
        self.running.fetch_sub(1, Ordering::SeqCst);
    }
}

#[test]
fn matched_mixed_patterns_complete_on_every_size() {
    for backend in BACKENDS {
        for n in SIZES {
            let outcomes = with_timeout(120, &format!("stress {backend:?} n={n}"), move || {
                backend.run(n, |c: &dyn Communicator| stress(c, 12, None))
            });
            for o in &outcomes {
                assert!(o.result.is_ok(), "{backend:?} n={n}: {o:?}");
            }
        }
    }
}

#[test]
fn sequential_runs_exactly_one_unit_at_a_time() {
    for n in SIZES {
        let probe: &'static Probe = Box::leak(Box::default());
        let outcomes = with_timeout(120, &format!("one at a time n={n}"), move || {
            run_sequential(n, move |c: &dyn Communicator| stress(c, 6, Some(probe)))
        });
        for o in &outcomes {
            assert!(o.result.is_ok(), "n={n}: {o:?}");
        }
        assert_eq!(probe.max.load(Ordering::SeqCst), 1, "n={n}: units overlapped");
    }
}

#[test]
fn the_concurrency_probe_does_see_concurrent_threads() {
    // Guards the test above: the same probe does see overlap with threads.
    let probe: &'static Probe = Box::leak(Box::new(Probe { pause: Duration::from_millis(20), ..Probe::default() }));
    let outcomes = with_timeout(120, "threads overlap", move || {
        run_threads(8, move |c: &dyn Communicator| stress(c, 5, Some(probe)))
    });
    assert!(outcomes.iter().all(|o| o.result.is_ok()));
    assert!(probe.max.load(Ordering::SeqCst) >= 2, "threads never overlapped");
}

#[test]
fn sequential_reports_each_units_own_compute_time() {
    const N: usize = 4;
    const FRAMES: usize = 3;
    let unit_ms = |rank: usize| 10 * (rank as u64 + 1);
    let start = Instant::now();
    let outcomes = with_timeout(60, "compute times", move || {
        run_sequential(N, move |c: &dyn Communicator| -> Result<Vec<f64>, TestError> {
            let mut frames = Vec::new();
            c.take_stats();
            for _ in 0..FRAMES {
                std::thread::sleep(Duration::from_millis(unit_ms(c.rank())));
                c.gather(&[0; 16], 0)?;
                c.all_gather(&[1; 4])?;
                frames.push(c.take_stats().compute_time_s);
            }
            Ok(frames)
        })
    });
    let wall = start.elapsed();
    let all_ms: u64 = (0..N).map(unit_ms).sum::<u64>() * FRAMES as u64;
    assert!(wall >= Duration::from_millis(all_ms), "units cannot have taken turns: {wall:?} for {all_ms} ms of sleeps");
    for o in &outcomes {
        let own = unit_ms(o.rank) as f64 / 1000.0;
        let frames = o.result.as_ref().expect("unit ok");
        for (i, &t) in frames.iter().enumerate() {
            // The other units' turns (60..90 ms per frame) must not count.
            assert!(t >= own && t < own + 0.045, "unit {} frame {i}: compute {t:.4} s, own sleep {own} s", o.rank);
        }
        let total = o.stats.compute_time_s;
        assert!(total >= own * FRAMES as f64 && total < own * FRAMES as f64 + 0.1, "{total}");
        assert_eq!(o.stats.calls, 2 * FRAMES as u64);
        let gather_bytes = if o.rank == 0 { 0 } else { 16 };
        assert_eq!(o.stats.bytes_sent, (gather_bytes + 4 * 3) * FRAMES as u64);
    }
}

#[test]
fn backend_names() {
    let names = with_timeout(30, "names", || {
        let t = run_threads(1, |c: &dyn Communicator| -> Result<_, CommError> { Ok(c.backend()) });
        let s = run_sequential(1, |c: &dyn Communicator| -> Result<_, CommError> { Ok(c.backend()) });
        (t[0].result.as_ref().copied().unwrap(), s[0].result.as_ref().copied().unwrap())
    });
    assert_eq!(names, ("threads", "sequential"));
}
