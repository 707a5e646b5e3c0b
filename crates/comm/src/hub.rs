//! The shared in-memory hub behind both in-process backends.
//!
//! [`crate::run_threads`] and [`crate::run_sequential`] differ only in
//! [`Mode`]: the mailboxes, collective slots, failure poisoning, deadlock
//! detection and the unit runner below are the same code.
//!
//! All state lives under one `Mutex`; every unit has its own `Condvar` (only
//! that unit's thread ever waits on it, so wake-ups are targeted). A blocked
//! unit re-checks its condition whenever the state changes (`epoch` moves):
//!
//! * `Concurrent`: every state change wakes the blocked units.
//! * `Baton`: only the unit holding the baton runs. When it would block it
//!   passes the baton round robin to the next live unit that can make
//!   progress (one that has not started, or is blocked but has not yet seen
//!   the latest state); that unit re-checks its condition.
//!
//! Failure: the runner *poisons* the hub when a unit returns an error or
//! panics; a waiter that finds a finished unit missing from what it waits for
//! poisons it too. Poisoning is a state change, so every blocked or later call
//! returns the poison error. A deadlock (every live unit blocked and none can
//! progress) poisons the hub with [`CommError::Deadlock`].

use crate::{check_rank, panic_message, CallRecorder, CommError, CommStats, Communicator, Traffic};
use std::collections::{HashMap, VecDeque};
use std::fmt;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Condvar, Mutex, MutexGuard};
use std::task::Poll;

/// Stack size of a unit thread: render code may recurse (trees, traversal).
const UNIT_STACK_BYTES: usize = 8 << 20;

/// How the units of a hub are scheduled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Mode {
    /// All unit threads run at once.
    Concurrent,
    /// Exactly one unit runs at any moment (the baton holder).
    Baton,
}

/// Which collective a slot is for (root included: roots must match too).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Gather { root: usize },
    AllGather,
    Broadcast { root: usize },
    Barrier,
}

impl fmt::Display for Kind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Kind::Gather { root } => write!(f, "gather(root {root})"),
            Kind::AllGather => write!(f, "all_gather"),
            Kind::Broadcast { root } => write!(f, "broadcast(root {root})"),
            Kind::Barrier => write!(f, "barrier"),
        }
    }
}

/// What a unit must see before it may leave a collective.
#[derive(Debug, Clone, Copy)]
enum Wait {
    /// Nothing: contribute and go (gather non-root, broadcast root).
    Nothing,
    /// Every unit has joined (gather root, all_gather, barrier).
    All,
    /// The given root has joined (broadcast non-root).
    Root(usize),
}

/// One collective call, identified by its position in the units' collective
/// sequences.
struct Slot {
    kind: Kind,
    parts: Vec<Option<Vec<u8>>>,
    joined: Vec<bool>,
    left: usize,
}

#[derive(Default)]
struct Unit {
    finished: bool,
    blocked: Option<Blocked>,
}

struct Blocked {
    /// The epoch at which this unit last found its condition false.
    seen_epoch: u64,
    /// What it waits for (for deadlock reports).
    what: String,
}

struct State {
    poison: Option<CommError>,
    /// Incremented on every change that can unblock a unit.
    epoch: u64,
    units: Vec<Unit>,
    /// The baton holder (`Mode::Baton` only).
    baton: usize,
    next_seq: Vec<u64>,
    slots: HashMap<u64, Slot>,
    mailboxes: HashMap<(usize, usize, u32), VecDeque<Vec<u8>>>,
}

/// Shared mailboxes and collective slots for `n` units of one process.
pub(crate) struct Hub {
    n: usize,
    mode: Mode,
    state: Mutex<State>,
    conds: Vec<Condvar>,
}

impl Hub {
    pub(crate) fn new(n: usize, mode: Mode) -> Self {
        Self {
            n,
            mode,
            state: Mutex::new(State {
                poison: None,
                epoch: 0,
                units: (0..n).map(|_| Unit::default()).collect(),
                baton: 0,
                next_seq: vec![0; n],
                slots: HashMap::new(),
                mailboxes: HashMap::new(),
            }),
            conds: (0..n).map(|_| Condvar::new()).collect(),
        }
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic never happens while the lock is held by this module, but
        // stay usable if it did: the state is only ever updated consistently.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn wait_on<'a>(&self, rank: usize, st: MutexGuard<'a, State>) -> MutexGuard<'a, State> {
        self.conds[rank].wait(st).unwrap_or_else(|e| e.into_inner())
    }

    /// Records a state change and wakes whoever must re-check.
    fn bump(&self, st: &mut State) {
        st.epoch += 1;
        if self.mode == Mode::Concurrent {
            for (r, u) in st.units.iter().enumerate() {
                if u.blocked.is_some() {
                    self.conds[r].notify_one();
                }
            }
        }
    }

    fn poison_locked(&self, st: &mut State, e: CommError) {
        if st.poison.is_none() {
            st.poison = Some(e);
            self.bump(st);
        }
    }

    /// Marks the hub failed with `e` unless it already failed (first wins).
    pub(crate) fn poison(&self, e: CommError) {
        let mut st = self.lock();
        self.poison_locked(&mut st, e);
    }

    fn check_poison(st: &State) -> Result<(), CommError> {
        match &st.poison {
            Some(e) => Err(e.clone()),
            None => Ok(()),
        }
    }

    /// Hands the baton to the next live unit after `from` that can make
    /// progress. There is always one unless every live unit is deadlocked
    /// (already reported) or all have finished.
    fn pass_baton(&self, st: &mut State, from: usize) {
        for k in 1..=self.n {
            let r = (from + k) % self.n;
            let u = &st.units[r];
            let can_progress = u.blocked.as_ref().is_none_or(|b| b.seen_epoch < st.epoch);
            if !u.finished && can_progress {
                st.baton = r;
                self.conds[r].notify_one();
                return;
            }
        }
    }

    /// `Some(description)` if every live unit is blocked at the current epoch:
    /// none can change the state, so none can ever progress.
    fn deadlock(st: &State) -> Option<String> {
        let mut waits = Vec::new();
        for (r, u) in st.units.iter().enumerate() {
            if u.finished {
                continue;
            }
            match &u.blocked {
                Some(b) if b.seen_epoch == st.epoch => {
                    waits.push(format!("unit {r} waits for {}", b.what));
                }
                _ => return None,
            }
        }
        Some(waits.join("; "))
    }

    /// Blocks `rank` until `ready` says `Ready`, the hub is poisoned, or a
    /// deadlock is detected. `Ready(Err)` poisons the hub. Returns the lock.
    fn wait_until<'a>(
        &'a self,
        rank: usize,
        mut st: MutexGuard<'a, State>,
        what: &dyn Fn() -> String,
        mut ready: impl FnMut(&State) -> Poll<Result<(), CommError>>,
    ) -> Result<MutexGuard<'a, State>, CommError> {
        loop {
            if let Err(e) = Self::check_poison(&st) {
                st.units[rank].blocked = None;
                return Err(e);
            }
            if let Poll::Ready(r) = ready(&st) {
                st.units[rank].blocked = None;
                return match r {
                    Ok(()) => Ok(st),
                    Err(e) => {
                        self.poison_locked(&mut st, e.clone());
                        Err(e)
                    }
                };
            }
            let epoch = st.epoch;
            st.units[rank].blocked = Some(Blocked { seen_epoch: epoch, what: what() });
            if let Some(d) = Self::deadlock(&st) {
                self.poison_locked(&mut st, CommError::Deadlock(d));
                continue;
            }
            match self.mode {
                Mode::Concurrent => {
                    while st.epoch == epoch {
                        st = self.wait_on(rank, st);
                    }
                }
                Mode::Baton => {
                    self.pass_baton(&mut st, rank);
                    while st.baton != rank {
                        st = self.wait_on(rank, st);
                    }
                }
            }
        }
    }

    /// Called by a unit thread before it runs unit code: in `Baton` mode,
    /// waits for the baton.
    fn start(&self, rank: usize) {
        if self.mode == Mode::Baton {
            let mut st = self.lock();
            while st.baton != rank {
                st = self.wait_on(rank, st);
            }
        }
    }

    /// Called by a unit thread after its unit code returned (or panicked):
    /// waiters on this unit re-check, and the baton moves on.
    fn finish(&self, rank: usize) {
        let mut st = self.lock();
        st.units[rank].finished = true;
        st.units[rank].blocked = None;
        self.bump(&mut st);
        if self.mode == Mode::Baton && st.baton == rank {
            self.pass_baton(&mut st, rank);
        }
    }

    /// One collective call of `rank`: contributes `data`, waits as `wait`
    /// says, then lets `take` read the slot.
    fn collective<R>(
        &self,
        rank: usize,
        kind: Kind,
        data: Option<&[u8]>,
        wait: Wait,
        take: impl FnOnce(&mut Slot) -> R,
    ) -> Result<R, CommError> {
        let n = self.n;
        let mut st = self.lock();
        Self::check_poison(&st)?;
        let seq = st.next_seq[rank];
        st.next_seq[rank] += 1;
        let slot =
            st.slots.entry(seq).or_insert_with(|| Slot { kind, parts: vec![None; n], joined: vec![false; n], left: 0 });
        if slot.kind != kind {
            let e = CommError::Mismatch(format!(
                "collective #{seq}: unit {rank} called {kind} but another unit called {}",
                slot.kind
            ));
            self.poison_locked(&mut st, e.clone());
            return Err(e);
        }
        slot.parts[rank] = data.map(<[u8]>::to_vec);
        slot.joined[rank] = true;
        self.bump(&mut st);

        let what = || format!("{kind} #{seq}");
        let mut st = self.wait_until(rank, st, &what, |st| {
            let slot = &st.slots[&seq];
            let missing = match wait {
                Wait::Nothing => None,
                Wait::All => (0..n).find(|&r| !slot.joined[r]),
                Wait::Root(root) => (!slot.joined[root]).then_some(root),
            };
            match missing {
                None => Poll::Ready(Ok(())),
                Some(r) if st.units[r].finished => Poll::Ready(Err(CommError::PeerFailed {
                    rank: r,
                    message: format!("returned before joining {kind} #{seq}"),
                })),
                Some(_) => Poll::Pending,
            }
        })?;
        let slot = st.slots.get_mut(&seq).expect("a slot lives until all units left it");
        let result = take(slot);
        slot.left += 1;
        if slot.left == n {
            st.slots.remove(&seq);
        }
        Ok(result)
    }

    fn gather(&self, rank: usize, data: &[u8], root: usize) -> Result<Option<Vec<Vec<u8>>>, CommError> {
        check_rank(root, self.n)?;
        let kind = Kind::Gather { root };
        if rank == root {
            self.collective(rank, kind, Some(data), Wait::All, |slot| {
                Some(slot.parts.iter_mut().map(|p| p.take().unwrap_or_default()).collect())
            })
        } else {
            self.collective(rank, kind, Some(data), Wait::Nothing, |_| None)
        }
    }

    fn all_gather(&self, rank: usize, data: &[u8]) -> Result<Vec<Vec<u8>>, CommError> {
        self.collective(rank, Kind::AllGather, Some(data), Wait::All, |slot| {
            slot.parts.iter().map(|p| p.clone().unwrap_or_default()).collect()
        })
    }

    fn broadcast(&self, rank: usize, data: Option<&[u8]>, root: usize) -> Result<Vec<u8>, CommError> {
        check_rank(root, self.n)?;
        let kind = Kind::Broadcast { root };
        if rank == root {
            let data = data.ok_or_else(|| CommError::Mismatch(format!("broadcast: root {root} passed no data")))?;
            self.collective(rank, kind, Some(data), Wait::Nothing, |_| data.to_vec())
        } else {
            self.collective(rank, kind, None, Wait::Root(root), |slot| slot.parts[root].clone().unwrap_or_default())
        }
    }

    fn barrier(&self, rank: usize) -> Result<(), CommError> {
        self.collective(rank, Kind::Barrier, None, Wait::All, |_| ())
    }

    fn send(&self, rank: usize, dest: usize, tag: u32, data: &[u8]) -> Result<(), CommError> {
        check_rank(dest, self.n)?;
        let mut st = self.lock();
        Self::check_poison(&st)?;
        st.mailboxes.entry((rank, dest, tag)).or_default().push_back(data.to_vec());
        self.bump(&mut st);
        Ok(())
    }

    fn recv(&self, rank: usize, src: usize, tag: u32) -> Result<Vec<u8>, CommError> {
        check_rank(src, self.n)?;
        let key = (src, rank, tag);
        let st = self.lock();
        let what = || format!("a message from unit {src} with tag {tag}");
        let mut st = self.wait_until(rank, st, &what, |st| {
            if st.mailboxes.get(&key).is_some_and(|q| !q.is_empty()) {
                Poll::Ready(Ok(()))
            } else if st.units[src].finished {
                Poll::Ready(Err(CommError::PeerFailed {
                    rank: src,
                    message: format!("returned without sending the message with tag {tag} that unit {rank} waits for"),
                }))
            } else {
                Poll::Pending
            }
        })?;
        let queue = st.mailboxes.get_mut(&key).expect("checked non-empty");
        let msg = queue.pop_front().expect("checked non-empty");
        if queue.is_empty() {
            st.mailboxes.remove(&key);
        }
        Ok(msg)
    }
}

/// A unit's communicator on a [`Hub`].
struct HubComm<'h> {
    hub: &'h Hub,
    rank: usize,
    backend: &'static str,
    recorder: CallRecorder,
}

impl Communicator for HubComm<'_> {
    fn rank(&self) -> usize {
        self.rank
    }

    fn size(&self) -> usize {
        self.hub.n
    }

    fn backend(&self) -> &'static str {
        self.backend
    }

    fn gather(&self, data: &[u8], root: usize) -> Result<Option<Vec<Vec<u8>>>, CommError> {
        self.recorder.record(|| {
            let parts = self.hub.gather(self.rank, data, root)?;
            let traffic = Traffic::gather(self.rank, root, data.len(), parts.as_deref());
            Ok((parts, traffic))
        })
    }

    fn all_gather(&self, data: &[u8]) -> Result<Vec<Vec<u8>>, CommError> {
        self.recorder.record(|| {
            let parts = self.hub.all_gather(self.rank, data)?;
            let traffic = Traffic::all_gather(self.rank, &parts);
            Ok((parts, traffic))
        })
    }

    fn broadcast(&self, data: Option<&[u8]>, root: usize) -> Result<Vec<u8>, CommError> {
        self.recorder.record(|| {
            let out = self.hub.broadcast(self.rank, data, root)?;
            let traffic = Traffic::broadcast(self.rank, root, self.hub.n, out.len());
            Ok((out, traffic))
        })
    }

    fn send(&self, dest: usize, tag: u32, data: &[u8]) -> Result<(), CommError> {
        self.recorder.record(|| {
            self.hub.send(self.rank, dest, tag, data)?;
            Ok(((), Traffic::send(data.len())))
        })
    }

    fn recv(&self, src: usize, tag: u32) -> Result<Vec<u8>, CommError> {
        self.recorder.record(|| {
            let msg = self.hub.recv(self.rank, src, tag)?;
            let traffic = Traffic::recv(msg.len());
            Ok((msg, traffic))
        })
    }

    fn barrier(&self) -> Result<(), CommError> {
        self.recorder.record(|| {
            self.hub.barrier(self.rank)?;
            Ok(((), Traffic::none()))
        })
    }

    fn recorder(&self) -> &CallRecorder {
        &self.recorder
    }
}

/// How one unit of an in-process run ended.
#[derive(Debug)]
pub struct UnitOutcome<T, E> {
    /// The unit's rank.
    pub rank: usize,
    /// What the unit function returned, or its panic.
    pub result: Result<T, UnitError<E>>,
    /// The unit's stats over the whole run ([`Communicator::total_stats`]
    /// when it finished); `compute_time_s` is its total compute time.
    pub stats: CommStats,
}

/// Why a unit of an in-process run failed.
#[derive(Debug)]
pub enum UnitError<E> {
    /// The unit function returned this error.
    Returned(E),
    /// The unit function panicked with this message.
    Panicked(String),
}

impl<E: fmt::Display> fmt::Display for UnitError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            UnitError::Returned(e) => write!(f, "{e}"),
            UnitError::Panicked(m) => write!(f, "panicked: {m}"),
        }
    }
}

impl<E: fmt::Debug + fmt::Display> std::error::Error for UnitError<E> {}

/// Runs `f` on `n` units of a hub in `mode`, one scoped OS thread per unit,
/// and returns their outcomes in rank order.
///
/// A unit that returns `Err` or panics poisons the hub with
/// [`CommError::PeerFailed`] naming it (or, if its failure followed a
/// `PeerFailed` it received, naming the original failure), so the other units
/// are never left waiting.
pub(crate) fn run_units<T, E, F>(n: usize, mode: Mode, backend: &'static str, f: &F) -> Vec<UnitOutcome<T, E>>
where
    T: Send,
    E: fmt::Display + Send,
    F: Fn(&dyn Communicator) -> Result<T, E> + Sync,
{
    let hub = Hub::new(n, mode);
    let hub = &hub;
    std::thread::scope(|s| {
        let mut handles = Vec::with_capacity(n);
        for rank in 0..n {
            let spawned = std::thread::Builder::new()
                .name(format!("{backend}-unit-{rank}"))
                .stack_size(UNIT_STACK_BYTES)
                .spawn_scoped(s, move || run_unit(hub, rank, backend, f));
            match spawned {
                Ok(h) => handles.push(Some(h)),
                Err(e) => {
                    // The unit never runs: fail the group so nobody waits on it.
                    hub.poison(CommError::PeerFailed { rank, message: format!("could not start its thread: {e}") });
                    hub.finish(rank);
                    handles.push(None);
                }
            }
        }
        handles
            .into_iter()
            .enumerate()
            .map(|(rank, h)| match h {
                Some(h) => h.join().expect("the unit runner catches panics"),
                None => UnitOutcome {
                    rank,
                    result: Err(UnitError::Panicked("could not start the unit's thread".into())),
                    stats: CommStats::default(),
                },
            })
            .collect()
    })
}

fn run_unit<T, E, F>(hub: &Hub, rank: usize, backend: &'static str, f: &F) -> UnitOutcome<T, E>
where
    E: fmt::Display,
    F: Fn(&dyn Communicator) -> Result<T, E>,
{
    hub.start(rank);
    let comm = HubComm { hub, rank, backend, recorder: CallRecorder::new() };
    comm.recorder.restart_clock();
    let result = catch_unwind(AssertUnwindSafe(|| f(&comm)));
    let stats = comm.recorder.totals();
    let result = match result {
        Ok(Ok(value)) => Ok(value),
        Ok(Err(e)) => {
            let cause =
                comm.recorder.peer_failure().unwrap_or_else(|| CommError::PeerFailed { rank, message: e.to_string() });
            hub.poison(cause);
            Err(UnitError::Returned(e))
        }
        Err(payload) => {
            let message = panic_message(payload.as_ref());
            let cause = comm
                .recorder
                .peer_failure()
                .unwrap_or_else(|| CommError::PeerFailed { rank, message: format!("panicked: {message}") });
            hub.poison(cause);
            Err(UnitError::Panicked(message))
        }
    };
    hub.finish(rank);
    UnitOutcome { rank, result, stats }
}
