//! [`Loader`]: where brick values come from, and the pool of background threads that calls it.
//!
//! The loader is the unit's "upload": in the paper, copying a brick from system memory into a
//! GPU texture (§4.2, about 2 ms per 125³ brick, §6.5); here, whatever makes a value (reading a
//! brick store, decompressing, building a texture). It is called from background threads, so
//! it is `Send + Sync`, and its [`Loader::bytes`] are known before a load starts, so that the
//! cache can reserve them against its budget first.
//!
//! With `threads = 0` every load runs on the caller's thread when it is issued: loading is
//! synchronous and the statistics of a frame sequence are reproducible. With `threads > 0`
//! loads run on that many worker threads, those the renderer needs now ahead of precaching.

use std::collections::VecDeque;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Makes the value of a brick.
pub trait Loader<V>: Send + Sync + 'static {
    /// What a failed load reports; the cache wraps it with the brick's index.
    type Error: std::error::Error + Send + 'static;

    /// The bytes `brick`'s value takes. Asked once per brick, when the cache is made; the
    /// budget counts these.
    fn bytes(&self, brick: usize) -> usize;

    /// Makes `brick`'s value. May run on a background thread; a panic is caught and reported
    /// as [`crate::CacheError::LoaderPanicked`].
    fn load(&self, brick: usize) -> Result<Arc<V>, Self::Error>;
}

/// Why a load produced no value.
#[derive(Debug)]
pub(crate) enum Failure<E> {
    Error(E),
    Panicked(String),
}

/// A finished load.
pub(crate) struct Done<V, E> {
    pub brick: usize,
    pub result: Result<Arc<V>, Failure<E>>,
    /// How long the load ran.
    pub elapsed: Duration,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Priority {
    /// The renderer needs it this frame.
    Demand,
    /// Loaded ahead.
    Precache,
}

fn run<V, L: Loader<V>>(loader: &L, brick: usize) -> Done<V, L::Error> {
    let start = Instant::now();
    let result = match catch_unwind(AssertUnwindSafe(|| loader.load(brick))) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(Failure::Error(e)),
        Err(payload) => Err(Failure::Panicked(
            payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "non-string panic payload".to_owned()),
        )),
    };
    Done { brick, result, elapsed: start.elapsed() }
}

#[derive(Default)]
struct Queue {
    demand: VecDeque<usize>,
    precache: VecDeque<usize>,
    shutdown: bool,
}

struct Shared {
    queue: Mutex<Queue>,
    ready: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Queue> {
        // Workers never panic while holding the lock (loads run outside it).
        self.queue.lock().unwrap_or_else(|e| e.into_inner())
    }
}

struct Workers<V, E> {
    shared: Arc<Shared>,
    done: Receiver<Done<V, E>>,
    handles: Vec<JoinHandle<()>>,
}

/// Runs loads inline (`threads = 0`) or on worker threads.
pub(crate) struct Pool<V, L: Loader<V>> {
    loader: Arc<L>,
    workers: Option<Workers<V, L::Error>>,
}

impl<V: Send + Sync + 'static, L: Loader<V>> Pool<V, L> {
    pub(crate) fn new(loader: Arc<L>, threads: usize) -> Self {
        let workers = (threads > 0).then(|| {
            let shared = Arc::new(Shared { queue: Mutex::new(Queue::default()), ready: Condvar::new() });
            let (tx, rx) = channel();
            let handles = (0..threads)
                .map(|i| {
                    let (shared, tx, loader) = (Arc::clone(&shared), tx.clone(), Arc::clone(&loader));
                    std::thread::Builder::new()
                        .name(format!("brick-loader-{i}"))
                        .spawn(move || worker(&*loader, &shared, &tx))
                        .expect("spawning a brick loader thread")
                })
                .collect();
            Workers { shared, done: rx, handles }
        });
        Pool { loader, workers }
    }

    /// Starts loading `brick`. Inline, the load runs now and its result is returned.
    pub(crate) fn submit(&mut self, brick: usize, priority: Priority) -> Option<Done<V, L::Error>> {
        match &self.workers {
            None => Some(run(&*self.loader, brick)),
            Some(w) => {
                let mut q = w.shared.lock();
                match priority {
                    Priority::Demand => q.demand.push_back(brick),
                    Priority::Precache => q.precache.push_back(brick),
                }
                drop(q);
                w.shared.ready.notify_one();
                None
            }
        }
    }

    /// A finished load, if one is waiting.
    pub(crate) fn try_recv(&mut self) -> Option<Done<V, L::Error>> {
        self.workers.as_ref()?.done.try_recv().ok()
    }

    /// Waits for a finished load. `None` only if no worker can send one (never while loads
    /// are in flight, since workers catch the loader's panics).
    pub(crate) fn recv(&mut self) -> Option<Done<V, L::Error>> {
        self.workers.as_ref()?.done.recv().ok()
    }

    /// Moves a queued precache of `brick` ahead of the other precaches and behind the demand
    /// loads: the renderer now needs it.
    pub(crate) fn promote(&mut self, brick: usize) {
        if let Some(w) = &self.workers {
            let mut q = w.shared.lock();
            if let Some(i) = q.precache.iter().position(|&b| b == brick) {
                q.precache.remove(i);
                q.demand.push_back(brick);
            }
        }
    }

    /// The precaches queued and not yet started, in queue order.
    pub(crate) fn queued_precaches(&self) -> Vec<usize> {
        self.workers.as_ref().map(|w| w.shared.lock().precache.iter().copied().collect()).unwrap_or_default()
    }

    /// Removes `brick` from the precache queue if no worker has started it.
    pub(crate) fn cancel_precache(&mut self, brick: usize) -> bool {
        let Some(w) = &self.workers else { return false };
        let mut q = w.shared.lock();
        match q.precache.iter().position(|&b| b == brick) {
            Some(i) => {
                q.precache.remove(i);
                true
            }
            None => false,
        }
    }
}

impl<V, L: Loader<V>> Drop for Pool<V, L> {
    fn drop(&mut self) {
        if let Some(w) = self.workers.take() {
            w.shared.lock().shutdown = true;
            w.shared.ready.notify_all();
            for h in w.handles {
                let _ = h.join();
            }
        }
    }
}

fn worker<V, L: Loader<V>>(loader: &L, shared: &Shared, done: &Sender<Done<V, L::Error>>) {
    loop {
        let brick = {
            let mut q = shared.lock();
            loop {
                if q.shutdown {
                    return;
                }
                if let Some(b) = q.demand.pop_front().or_else(|| q.precache.pop_front()) {
                    break b;
                }
                q = shared.ready.wait(q).unwrap_or_else(|e| e.into_inner());
            }
        };
        if done.send(run(loader, brick)).is_err() {
            return;
        }
    }
}
