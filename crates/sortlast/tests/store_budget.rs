//! Sort-last units whose bricks come through a cache (a brick store, or a memory budget) render
//! the in-memory sort-last image bit for bit: with a budget that holds the unit's region (its
//! bricks stay resident after the first frame) and with one too small for it (the region's
//! bricks stream through the budget, pass by pass, every frame). The budget is never exceeded,
//! and a budget that cannot hold one brick is refused with the flag that fixes it.

use sortfirst_cache::{Budget, CacheConfig, Policy, VolumeSource};
use sortfirst_comm::{run_threads, Communicator};
use sortfirst_render::{Classifier, RenderParams, Visibility};
use sortfirst_scene::{Camera, TransferFunction};
use sortfirst_sortlast::{
    render_frame_sort_last, CompositeMethod, Scene, SortLastError, SortLastOptions, SortLastOutput, SortLastState,
};
use sortfirst_store::{convert_volume, BrickStore, Codec};
use sortfirst_volume::generate::{self, GeneratorKind};
use sortfirst_volume::{BrickSource, BrickedVolume, ScalarType, Volume};
use std::sync::Arc;

const W: usize = 61;
const H: usize = 47;

struct Fixture {
    vol: Volume,
    memory: VolumeSource,
    cls: Classifier,
    vis: Visibility,
}

fn fixture() -> Fixture {
    let vol = generate::generate(GeneratorKind::SheppLogan, [40, 36, 32], ScalarType::U8).unwrap();
    let bv = BrickedVolume::from_volume(&vol, 8).unwrap();
    let tf = TransferFunction::builtin("grey-ramp").unwrap();
    let cls = Classifier::new(&tf, vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    Fixture { vol, memory: VolumeSource::memory(Arc::new(bv)), cls, vis }
}

/// Two views, each rendered twice (the second time a region that fits is all resident).
fn cameras(vol: &Volume) -> Vec<Camera> {
    let (lo, hi) = vol.world_bounds();
    let c = Camera::looking_at_box(lo, hi, [1.0, 0.5, 0.4], [0.0, 0.0, 1.0], 30.0);
    let mut other = c.clone();
    other.azimuth(140.0).elevation(-25.0);
    vec![c.clone(), c, other.clone(), other]
}

fn scene<'a>(fx: &'a Fixture, volume: &'a VolumeSource) -> Scene<'a> {
    let params = RenderParams { background: [0.1, 0.2, 0.3], ..RenderParams::default() };
    Scene { volume, visibility: &fx.vis, classifier: &fx.cls, params, width: W, height: H }
}

/// Rank 0's frames on `n` units, each unit with a cache of `budget` bytes (or none).
fn frames(scene: &Scene, cams: &[Camera], n: usize, budget: Option<usize>) -> Vec<SortLastOutput> {
    let opts = SortLastOptions { method: CompositeMethod::BinarySwap, rle: true };
    let outcomes = run_threads(n, |comm: &dyn Communicator| {
        let mut state = match budget {
            Some(b) => {
                let config = CacheConfig::new(Budget::bytes(b), Policy::Lru).with_threads(1);
                SortLastState::with_cache(scene, comm.size(), comm.rank(), config)?
            }
            None => SortLastState::new(scene, comm.size(), comm.rank())?,
        };
        let mut out = Vec::new();
        for c in cams {
            out.extend(render_frame_sort_last(comm, scene, &mut state, c, &opts)?);
        }
        Ok::<_, SortLastError>(out)
    });
    let mut results = outcomes.into_iter().map(|o| o.result.unwrap_or_else(|e| panic!("unit {}: {e}", o.rank)));
    results.next().unwrap()
}

fn store(fx: &Fixture, dir: &std::path::Path) -> VolumeSource {
    let path = dir.join("v.zarr");
    convert_volume(&fx.vol, &path, 8, Codec::Zstd, &mut |_, _| {}).unwrap();
    VolumeSource::store(Arc::new(BrickStore::open_with_cache(&path, 0).unwrap()))
}

#[test]
fn a_store_renders_the_in_memory_sort_last_image_bit_for_bit_within_the_budget() {
    let fx = fixture();
    let cams = cameras(&fx.vol);
    let dir = tempfile::tempdir().unwrap();
    let stored = store(&fx, dir.path());
    assert_eq!(Visibility::from_bins(stored.bins(), &fx.cls).brick_nonempty, fx.vis.brick_nonempty);
    let brick = fx.memory.largest_brick_bytes();
    for n in [1, 3] {
        let want = frames(&scene(&fx, &fx.memory), &cams, n, None);
        let shown = want[0].image.chunks(4).filter(|p| p[3] > 0).count();
        assert!(shown > W * H / 8, "the test image must show the volume ({shown})");
        // The largest region's bytes: a budget that holds it, and one that holds a fraction.
        let held = want[0].report.units.iter().map(|u| u.bytes_held as usize).max().unwrap();
        for (source, what) in [(&stored, "store"), (&fx.memory, "memory")] {
            for budget in [held, (held / 4).max(brick)] {
                let got = frames(&scene(&fx, source), &cams, n, Some(budget));
                assert_eq!(got.len(), want.len());
                for (f, (g, w)) in got.iter().zip(&want).enumerate() {
                    assert!(g.image == w.image, "{what}, n={n}, budget {budget}: frame {f} differs");
                    for u in &g.report.units {
                        let c = u.cache.as_ref().expect("a unit with a budget reports its cache");
                        assert_eq!(c.budget_bytes, budget);
                        assert!(c.high_water_bytes <= budget, "unit {}: {} > {budget}", u.rank, c.high_water_bytes);
                        if budget >= u.bytes_held as usize {
                            assert!(!c.streamed, "unit {}: its region fits", u.rank);
                            if f % 2 == 1 {
                                assert_eq!(c.misses, 0, "unit {}: a region that fits stays resident", u.rank);
                            }
                        }
                    }
                }
                if budget < held {
                    let streamed = got.iter().flat_map(|o| &o.report.units).any(|u| u.cache.unwrap().streamed);
                    assert!(streamed, "{what}, n={n}: a budget of {budget} < {held} streams");
                }
            }
        }
    }
}

#[test]
fn a_store_without_a_budget_or_with_one_smaller_than_a_brick_is_refused() {
    let fx = fixture();
    let dir = tempfile::tempdir().unwrap();
    let stored = store(&fx, dir.path());
    let scene = scene(&fx, &stored);
    let e = SortLastState::new(&scene, 2, 0).err().expect("a store needs a budget").to_string();
    assert!(e.contains("--unit-memory"), "{e}");
    let small = CacheConfig::new(Budget::bytes(stored.largest_brick_bytes() - 1), Policy::Lru);
    let e = SortLastState::with_cache(&scene, 2, 0, small).err().expect("smaller than a brick").to_string();
    assert!(e.contains("smaller than one brick") && e.contains("--unit-memory"), "{e}");
    // Each unit holds only its region's bricks.
    let states: Vec<SortLastState> =
        (0..3).map(|r| SortLastState::new(&self::scene(&fx, &fx.memory), 3, r).unwrap()).collect();
    let mut all: Vec<usize> = states.iter().flat_map(|s| s.held().iter().copied()).collect();
    all.sort_unstable();
    let nonempty: Vec<usize> = (0..stored.grid().n_bricks()).filter(|&b| fx.vis.brick_nonempty[b]).collect();
    assert_eq!(all, nonempty, "the regions' bricks are the non-empty bricks, each held once");
}
