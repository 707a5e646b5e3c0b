//! Mutation fuzzing of the sort-last wire: compositing pieces (`u16` partials, raw or
//! run-length encoded) between units, final pieces (RGBA8) and statistics records gathered at
//! rank 0, each decoded by the unit that receives it.
//!
//! The decoders are private to the crate, so they are reached the way a corrupt peer reaches
//! them: whole frames of [`render_frame_sort_last`] on 2, 3 or 5 thread units (direct send and
//! binary swap, raw and run-length), one unit of which talks through a [`Tamper`]
//! communicator that applies 1 to 4 byte-level mutations ([`sortfirst_fuzz::mutate`]) to one
//! of the messages it sends (a compositing piece, its final piece or its statistics record).
//! The seeds are thus every message an honest frame sends, encoded by the crate's encoders.
//!
//! The property: no unit panics or hangs, and none allocates more than the bytes and the
//! screen justify (the capped allocator aborts on any single allocation above 256 MiB); a
//! corrupt message gives an error (naming its sender) on the unit that received it, or, when
//! it still decodes, a frame whose image has the screen's size.
//!
//! `SORTFIRST_FUZZ_CASES=N` runs N cases (see `docs/fuzzing.md`).

use proptest::prelude::*;
use sortfirst_cache::VolumeSource;
use sortfirst_comm::{run_threads, CallRecorder, CommError, Communicator, UnitError};
use sortfirst_fuzz::mutate::{apply_all, mutations, At, Mutation};
use sortfirst_fuzz::{escape, fuzz, Outcome};
use sortfirst_render::{Classifier, RenderParams, Visibility};
use sortfirst_scene::{Camera, TransferFunction};
use sortfirst_sortlast::{
    render_frame_sort_last, CompositeMethod, Scene, SortLastError, SortLastOptions, SortLastState,
};
use sortfirst_volume::generate::{self, GeneratorKind};
use sortfirst_volume::{BrickedVolume, ScalarType};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::sync::{Mutex, OnceLock};

#[global_allocator]
static ALLOC: sortfirst_fuzz::CappedAlloc = sortfirst_fuzz::CappedAlloc;

/// Cases in CI.
const CI_CASES: u32 = 1500;

const WIDTH: usize = 24;
const HEIGHT: usize = 18;

/// A communicator that passes everything through, except the `target`-th message this unit
/// sends (counting `send`, `gather` and `all_gather` payloads), which it mutates.
struct Tamper<'a> {
    inner: &'a dyn Communicator,
    target: Option<usize>,
    mutations: &'a [Mutation],
    sent: AtomicUsize,
    /// The bytes sent in place of the target message.
    tampered: Mutex<Option<Vec<u8>>>,
}

impl<'a> Tamper<'a> {
    fn new(inner: &'a dyn Communicator, target: Option<usize>, mutations: &'a [Mutation]) -> Self {
        Self { inner, target, mutations, sent: AtomicUsize::new(0), tampered: Mutex::new(None) }
    }

    fn outgoing(&self, data: &[u8]) -> Vec<u8> {
        let i = self.sent.fetch_add(1, Ordering::SeqCst);
        if Some(i) != self.target {
            return data.to_vec();
        }
        let bad = apply_all(data, self.mutations);
        *self.tampered.lock().expect("not poisoned") = Some(bad.clone());
        bad
    }
}

impl Communicator for Tamper<'_> {
    fn rank(&self) -> usize {
        self.inner.rank()
    }
    fn size(&self) -> usize {
        self.inner.size()
    }
    fn backend(&self) -> &'static str {
        self.inner.backend()
    }
    fn gather(&self, data: &[u8], root: usize) -> Result<Option<Vec<Vec<u8>>>, CommError> {
        self.inner.gather(&self.outgoing(data), root)
    }
    fn all_gather(&self, data: &[u8]) -> Result<Vec<Vec<u8>>, CommError> {
        self.inner.all_gather(&self.outgoing(data))
    }
    fn broadcast(&self, data: Option<&[u8]>, root: usize) -> Result<Vec<u8>, CommError> {
        self.inner.broadcast(data, root)
    }
    fn send(&self, dest: usize, tag: u32, data: &[u8]) -> Result<(), CommError> {
        self.inner.send(dest, tag, &self.outgoing(data))
    }
    fn recv(&self, src: usize, tag: u32) -> Result<Vec<u8>, CommError> {
        self.inner.recv(src, tag)
    }
    fn barrier(&self) -> Result<(), CommError> {
        self.inner.barrier()
    }
    fn recorder(&self) -> &CallRecorder {
        self.inner.recorder()
    }
}

struct Fixture {
    src: VolumeSource,
    cls: Classifier,
    vis: Visibility,
    camera: Camera,
}

fn fixture() -> Fixture {
    let vol = generate::generate(GeneratorKind::SheppLogan, [20, 18, 22], ScalarType::U8).expect("generated");
    let bv = BrickedVolume::from_volume(&vol, 8).expect("bricked");
    let tf = TransferFunction::builtin("grey-ramp").expect("built-in");
    let cls = Classifier::new(&tf, vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    let (lo, hi) = vol.world_bounds();
    let camera = Camera::looking_at_box(lo, hi, [1.0, 0.5, 0.4], [0.0, 0.0, 1.0], 30.0);
    Fixture { src: VolumeSource::memory(Arc::new(bv)), cls, vis, camera }
}

/// A frame's configuration, and how many messages each unit sends in an honest frame.
#[derive(Debug)]
struct Config {
    n: usize,
    opts: SortLastOptions,
    messages: Vec<usize>,
}

/// One frame on `n` units; unit `tamperer` corrupts its `target`-th message. Returns each
/// unit's outcome, the messages each unit sent, and the corrupt bytes.
#[allow(clippy::type_complexity)]
fn frame(
    fx: &Fixture,
    n: usize,
    opts: SortLastOptions,
    tamperer: usize,
    target: Option<usize>,
    mutations: &[Mutation],
) -> (Vec<Result<usize, UnitError<SortLastError>>>, Vec<usize>, Option<Vec<u8>>) {
    let scene = Scene {
        volume: &fx.src,
        visibility: &fx.vis,
        classifier: &fx.cls,
        params: RenderParams { ert_threshold: 1.0, background: [0.1, 0.2, 0.3], ..Default::default() },
        width: WIDTH,
        height: HEIGHT,
    };
    let sent = Mutex::new(vec![0; n]);
    let tampered = Mutex::new(None);
    let outcomes = run_threads(n, |comm| {
        let target = if comm.rank() == tamperer { target } else { None };
        let t = Tamper::new(comm, target, mutations);
        let mut state = SortLastState::new(&scene, n, comm.rank())?;
        let result = render_frame_sort_last(&t, &scene, &mut state, &fx.camera, &opts);
        sent.lock().expect("not poisoned")[comm.rank()] = t.sent.load(Ordering::SeqCst);
        if let Some(bad) = t.tampered.lock().expect("not poisoned").take() {
            *tampered.lock().expect("not poisoned") = Some(bad);
        }
        Ok(result?.map_or(0, |out| out.image.len()))
    });
    let sent = sent.into_inner().expect("not poisoned");
    (outcomes.into_iter().map(|o| o.result).collect(), sent, tampered.into_inner().expect("not poisoned"))
}

fn configs(fx: &Fixture) -> Vec<Config> {
    let mut out = Vec::new();
    for n in [2, 3, 5] {
        for method in [CompositeMethod::DirectSend, CompositeMethod::BinarySwap] {
            for rle in [false, true] {
                let opts = SortLastOptions { method, rle };
                let (results, messages, _) = frame(fx, n, opts, 0, None, &[]);
                for (rank, r) in results.iter().enumerate() {
                    assert!(r.is_ok(), "honest frame on {n} units, {opts:?}: unit {rank}: {:?}", r.as_ref().err());
                }
                out.push(Config { n, opts, messages });
            }
        }
    }
    out
}

#[derive(Debug, Clone)]
struct Case {
    config: At,
    tamperer: At,
    message: At,
    mutations: Vec<Mutation>,
}

fn case() -> impl Strategy<Value = Case> {
    (any::<u64>(), any::<u64>(), any::<u64>(), mutations(4, false, &[])).prop_map(|(c, t, m, mutations)| Case {
        config: At(c),
        tamperer: At(t),
        message: At(m),
        mutations,
    })
}

fn run_case(fx: &Fixture, configs: &[Config], case: &Case) -> Result<Outcome, String> {
    let config = &configs[case.config.index(configs.len())];
    let tamperer = case.tamperer.index(config.n);
    let message = case.message.index(config.messages[tamperer]);
    let (results, _, bad) = frame(fx, config.n, config.opts, tamperer, Some(message), &case.mutations);
    let context = || {
        let bytes = bad.as_deref().map_or("(none sent)".to_string(), escape);
        format!("{} units, {:?}: unit {tamperer}'s message {message} as b\"{bytes}\"", config.n, config.opts)
    };
    for (rank, r) in results.iter().enumerate() {
        match r {
            Err(UnitError::Panicked(m)) => return Err(format!("unit {rank} panicked: {m}; {}", context())),
            Ok(len) if rank == 0 && *len != WIDTH * HEIGHT * 4 => {
                return Err(format!("rank 0's image has {len} bytes; {}", context()))
            }
            _ => {}
        }
    }
    Ok(if results.iter().all(Result::is_ok) { Outcome::Accepted } else { Outcome::Rejected })
}

#[test]
fn fuzz_sort_last_wire() {
    static FIXTURE: OnceLock<(Fixture, Vec<Config>)> = OnceLock::new();
    let (fx, configs) = FIXTURE.get_or_init(|| {
        let fx = fixture();
        let configs = configs(&fx);
        (fx, configs)
    });
    fuzz("sort-last wire", CI_CASES, case(), |c| run_case(fx, configs, c));
}
