//! Mutation fuzzing for sortfirst's tests, on stable Rust: proptest draws mutations of valid
//! seed inputs (made by the project's own writers and encoders), and each target feeds the
//! mutated bytes to a real public reader or decoder and checks it returns `Ok` (with the
//! result's invariants) or an error — never a panic, an abort, a hang or a huge allocation.
//!
//! What this crate gives each target (a test file in the owning crate's `tests/`):
//! - [`mutate`]: the mutations and their strategies;
//! - [`fuzz`]: runs `cases()` cases with failure persistence off (nothing is written into the
//!   source tree), a watchdog that aborts with the case's description when one case runs past
//!   [`CASE_TIMEOUT_S`] seconds (a hang), and a report of executions and time on long runs;
//! - [`CappedAlloc`]: a global allocator that refuses any single allocation above
//!   [`ALLOC_CAP`], so an input that makes a reader allocate beyond the memory limit aborts the
//!   run with the case on stderr instead of passing unnoticed on a large machine;
//! - [`set_env_once`]: sets `SORTFIRST_MEMORY_LIMIT` (or any variable) once per process,
//!   before the cases run.
//!
//! Case counts: each target passes a default small enough for CI (a few seconds);
//! `SORTFIRST_FUZZ_CASES=N` runs `N` cases per target instead, and then each target prints its
//! count and time on stderr (past the harness's capture).

pub mod mutate;

use proptest::strategy::Strategy;
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use std::alloc::{GlobalAlloc, Layout, System};
use std::collections::HashMap;
use std::fmt::Debug;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, Once, OnceLock};
use std::thread::ThreadId;
use std::time::{Duration, Instant};

/// The environment variable that sets the number of cases of every target.
pub const CASES_ENV: &str = "SORTFIRST_FUZZ_CASES";

/// The longest one case may run before the watchdog takes it for a hang (seconds). Cases are
/// inputs of a few KiB: a reader takes milliseconds on them.
pub const CASE_TIMEOUT_S: u64 = 20;

/// The largest single allocation [`CappedAlloc`] grants. Targets run with a memory limit of
/// 64 MiB; nothing they read legitimately needs a buffer near this.
pub const ALLOC_CAP: usize = 256 << 20;

/// The number of cases to run: `SORTFIRST_FUZZ_CASES` when set, else `default`.
pub fn cases(default: u32) -> u32 {
    std::env::var(CASES_ENV).ok().and_then(|s| s.trim().parse().ok()).unwrap_or(default)
}

/// Sets `key` to `value` for this process the first time it is called for `key` (later calls
/// for the same key do nothing, so targets running in parallel agree), before the target's
/// cases run: readers read the memory limit at every check.
pub fn set_env_once(key: &'static str, value: &'static str) {
    static SET: Mutex<Vec<&'static str>> = Mutex::new(Vec::new());
    let mut set = SET.lock().unwrap_or_else(|e| e.into_inner());
    if !set.contains(&key) {
        std::env::set_var(key, value);
        set.push(key);
    }
}

/// What a reader made of a case whose properties held.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// The reader returned `Ok` and the result kept its invariants.
    Accepted,
    /// The reader returned an error.
    Rejected,
}

impl Outcome {
    /// `Accepted` for `Ok`, `Rejected` for `Err`.
    pub fn of<T, E>(r: &Result<T, E>) -> Outcome {
        if r.is_ok() {
            Outcome::Accepted
        } else {
            Outcome::Rejected
        }
    }
}

/// Runs `cases(default_cases)` cases of `strategy` through `test`, which returns `Err` for a
/// broken property; a panic inside `test` fails the case too, with its message. On failure
/// proptest shrinks the case and this panics with the smallest one found. When
/// `SORTFIRST_FUZZ_CASES` is set, prints on success
/// `fuzz <target>: <n> cases (<a> accepted, <r> rejected) in <t> s`.
pub fn fuzz<S>(target: &str, default_cases: u32, strategy: S, test: impl Fn(&S::Value) -> Result<Outcome, String>)
where
    S: Strategy,
    S::Value: Debug,
{
    let n = cases(default_cases);
    let config = Config { cases: n, failure_persistence: None, max_shrink_iters: 4096, ..Config::default() };
    let mut runner = TestRunner::new(config);
    watchdog();
    let accepted = AtomicU64::new(0);
    let rejected = AtomicU64::new(0);
    let start = Instant::now();
    let result = runner.run(&strategy, |case| {
        let _slot = Slot::enter(target, &case);
        match catch_unwind(AssertUnwindSafe(|| test(&case))) {
            Ok(Ok(outcome)) => {
                let counter = if outcome == Outcome::Accepted { &accepted } else { &rejected };
                counter.fetch_add(1, Ordering::Relaxed);
                Ok(())
            }
            Ok(Err(why)) => Err(TestCaseError::fail(why)),
            Err(panic) => Err(TestCaseError::fail(format!("panicked: {}", panic_message(&*panic)))),
        }
    });
    match result {
        Ok(()) => {
            if std::env::var_os(CASES_ENV).is_some() {
                report(&format!(
                    "fuzz {target}: {n} cases ({} accepted, {} rejected) in {:.1} s\n",
                    accepted.load(Ordering::Relaxed),
                    rejected.load(Ordering::Relaxed),
                    start.elapsed().as_secs_f64()
                ));
            }
        }
        Err(e) => panic!("fuzz target {target} failed: {e}"),
    }
}

/// The text of a panic payload.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "(a panic without a message)".into()
    }
}

/// `bytes` as a Rust byte-string literal body (printable ASCII as is, the rest escaped), for
/// failure messages that a regression test can copy.
pub fn escape(bytes: &[u8]) -> String {
    bytes.iter().flat_map(|&b| std::ascii::escape_default(b)).map(char::from).collect()
}

/// What each test thread is running now, for the watchdog and the allocator's report.
fn slots() -> &'static Mutex<HashMap<ThreadId, (Instant, String)>> {
    static SLOTS: OnceLock<Mutex<HashMap<ThreadId, (Instant, String)>>> = OnceLock::new();
    SLOTS.get_or_init(Default::default)
}

/// The current case of one thread, registered while it runs.
struct Slot;

impl Slot {
    fn enter(target: &str, case: &impl Debug) -> Slot {
        let mut what = format!("{target}: {case:?}");
        what.truncate(4000);
        let entry = (Instant::now(), what);
        slots().lock().unwrap_or_else(|e| e.into_inner()).insert(std::thread::current().id(), entry);
        Slot
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        slots().lock().unwrap_or_else(|e| e.into_inner()).remove(&std::thread::current().id());
    }
}

/// Starts (once) the thread that aborts the process when a case runs past
/// [`CASE_TIMEOUT_S`], after printing it: a hung reader otherwise hangs CI silently.
fn watchdog() {
    static START: Once = Once::new();
    START.call_once(|| {
        std::thread::spawn(|| loop {
            std::thread::sleep(Duration::from_millis(250));
            let slots = slots().lock().unwrap_or_else(|e| e.into_inner());
            if let Some((t, what)) = slots.values().find(|(t, _)| t.elapsed().as_secs() >= CASE_TIMEOUT_S) {
                let secs = t.elapsed().as_secs_f64();
                report(&format!("fuzz watchdog: a case has run {secs:.0} s, taken for a hang:\n{what}\n"));
                std::process::abort();
            }
        });
    });
}

/// A global allocator (the system's) that refuses any single allocation larger than
/// [`ALLOC_CAP`]: it prints the size and the cases running, then returns null, which aborts
/// the process (or makes a `try_reserve` fail). Declare it in a fuzz target with
/// `#[global_allocator] static ALLOC: sortfirst_fuzz::CappedAlloc = sortfirst_fuzz::CappedAlloc;`.
pub struct CappedAlloc;

// SAFETY: delegates to `System`, except that over-large requests get null, which the
// `GlobalAlloc` contract allows for any request.
unsafe impl GlobalAlloc for CappedAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() > ALLOC_CAP {
            refused(layout.size());
            return std::ptr::null_mut();
        }
        // SAFETY: the caller's obligations on `layout` are passed on unchanged.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if layout.size() > ALLOC_CAP {
            refused(layout.size());
            return std::ptr::null_mut();
        }
        // SAFETY: as in `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > ALLOC_CAP {
            refused(new_size);
            return std::ptr::null_mut();
        }
        // SAFETY: as in `alloc`; `ptr` came from `System` with `layout`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Reports a refused allocation and the cases running (small allocations only; `try_lock`, as
/// the allocating thread may hold the lock).
fn refused(size: usize) {
    report(&format!("fuzz allocator: refused an allocation of {size} bytes (cap {ALLOC_CAP})\n"));
    if let Ok(slots) = slots().try_lock() {
        for (_, what) in slots.values() {
            report(&format!("  running: {what}\n"));
        }
    }
}

/// Writes to the process's stderr directly: `eprintln!` in a test thread (and in threads it
/// spawns) goes to the harness's capture, which an abort discards.
fn report(text: &str) {
    use std::io::Write;
    let _ = std::io::stderr().write_all(text.as_bytes());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escape_makes_a_byte_string_body() {
        assert_eq!(escape(b"a\n\x00\xff\""), "a\\n\\x00\\xff\\\"");
    }

    #[test]
    fn a_failing_property_fails_the_run() {
        let r = catch_unwind(|| fuzz("always-fails", 5, proptest::prelude::any::<u8>(), |_| Err("no".into())));
        let message = panic_message(&*r.unwrap_err());
        assert!(message.contains("always-fails") && message.contains("no"), "{message}");
    }

    #[test]
    fn a_panicking_case_fails_with_its_message() {
        let r = catch_unwind(|| fuzz("panics", 5, proptest::prelude::any::<u8>(), |_| panic!("boom")));
        let message = panic_message(&*r.unwrap_err());
        assert!(message.contains("boom"), "{message}");
    }
}
