//! A unit with a memory budget renders the uncached image bit for bit, whatever its policy,
//! budget, precache limit, loader threads or occlusion culling; a brick store renders as the
//! volume in memory; a working set larger than the budget streams through it.

use sortfirst_cache::{Budget, CacheConfig, Policy};
use sortfirst_cluster::{render_frame, run_units, Backend, FrameOptions, FrameReport, Scene, UnitState, VolumeSource};
use sortfirst_render::{render, Classifier, RenderParams, Visibility};
use sortfirst_scene::{Camera, TransferFunction};
use sortfirst_store::{convert_volume, BrickStore, Codec};
use sortfirst_volume::generate::{self, GeneratorKind};
use sortfirst_volume::{BrickSource, BrickedVolume, ScalarType, Volume};
use std::path::Path;
use std::sync::Arc;

fn tf(opaque: bool) -> TransferFunction {
    let points = if opaque {
        "0,0,0.5,0, 40,0,0.5,0, 60,1,0.5,0, 255,1,0.5,0"
    } else {
        "0,0,0.5,0, 40,0,0.5,0, 90,0.4,0.5,0, 255,0.6,0.5,0"
    };
    let json = format!(r#"{{"RGBPoints":[0,0,0,1, 80,1,0.5,0, 255,1,1,1],"Points":[{points}]}}"#);
    TransferFunction::from_json_str(&json, None, Path::new("test tf")).unwrap()
}

/// A short rotation: bricks enter and leave the units' frusta.
fn cameras(vol: &Volume) -> Vec<Camera> {
    let (lo, hi) = vol.world_bounds();
    let c = Camera::looking_at_box(lo, hi, [1.0, 0.5, 0.4], [0.0, 0.0, 1.0], 30.0);
    (0..4)
        .map(|i| {
            let mut k = c.clone();
            k.azimuth(20.0 * i as f32);
            k
        })
        .collect()
}

struct Setup {
    vol: Volume,
    bv: BrickedVolume,
    cls: Classifier,
    vis: Visibility,
}

fn setup(opaque: bool) -> Setup {
    let vol = generate::generate(GeneratorKind::SheppLogan, [48, 44, 40], ScalarType::U8).unwrap();
    let bv = BrickedVolume::from_volume(&vol, 8).unwrap();
    let cls = Classifier::new(&tf(opaque), vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    Setup { vol, bv, cls, vis }
}

const W: usize = 57;
const H: usize = 43;

/// The frames' images and reports on `n` units of `backend`.
fn run(
    source: &VolumeSource,
    s: &Setup,
    cams: &[Camera],
    n: usize,
    backend: Backend,
    cache: Option<CacheConfig>,
    opts: &FrameOptions,
) -> Result<Vec<(Vec<u8>, FrameReport)>, sortfirst_cluster::ClusterError> {
    let scene = Scene {
        volume: source,
        visibility: &s.vis,
        classifier: &s.cls,
        params: RenderParams::default(),
        width: W,
        height: H,
    };
    run_units(backend, n, |comm| {
        let mut state = match cache {
            Some(c) => UnitState::with_cache(comm.size(), W, H, source, c),
            None => UnitState::new(comm.size(), W, H),
        };
        let mut out = Vec::new();
        for c in cams {
            if let Some(o) = render_frame(comm, &scene, c, &mut state, opts)? {
                out.push((o.image, o.report));
            }
        }
        Ok(out)
    })
}

fn uncached(s: &Setup, cams: &[Camera]) -> Vec<Vec<u8>> {
    cams.iter().map(|c| render(&s.bv, &s.vis, &s.cls, &c.frame(W, H), &RenderParams::default()).0.to_rgba8()).collect()
}

#[test]
fn every_policy_budget_precache_and_culling_gives_the_uncached_image_bit_for_bit() {
    let s = setup(false);
    let cams = cameras(&s.vol);
    let want = uncached(&s, &cams);
    let source = VolumeSource::memory(Arc::new(s.bv.clone()));
    let nonempty: usize =
        (0..s.bv.bricks().len()).filter(|&b| s.vis.brick_nonempty[b]).map(|b| s.bv.bricks()[b].size_bytes()).sum();
    let largest = s.bv.bricks().iter().map(|b| b.size_bytes()).max().unwrap();
    // Everything fits; a third of the non-empty bricks (evictions); three bricks (streaming).
    let budgets = [nonempty * 2, nonempty / 3, largest * 3];
    let mut streamed = false;
    for policy in [Policy::Lru, Policy::Proximity { precache: 0 }, Policy::Proximity { precache: 3 }] {
        for &budget in &budgets {
            for threads in [0, 2] {
                for occlusion_chunks in [None, Some(4)] {
                    let config = CacheConfig::new(Budget::bytes(budget), policy).with_threads(threads);
                    let opts = FrameOptions { occlusion_chunks, ..FrameOptions::default() };
                    let what = format!("{policy} budget {budget} threads {threads} occlusion {occlusion_chunks:?}");
                    let got = run(&source, &s, &cams, 3, Backend::Sequential, Some(config), &opts).unwrap();
                    assert_eq!(got.len(), cams.len());
                    for (f, ((img, report), w)) in got.iter().zip(&want).enumerate() {
                        assert!(img == w, "{what}: frame {f} differs from the uncached image");
                        for u in &report.units {
                            let c = u.cache.as_ref().expect("a unit with a budget reports its cache");
                            assert!(c.high_water_bytes <= budget, "{what}: unit {} went over its budget", u.rank);
                            assert_eq!(c.budget_bytes, budget);
                            streamed |= c.streamed;
                            if c.streamed {
                                assert!(c.groups > 1, "{what}: a streamed frame comes in several groups");
                            }
                        }
                    }
                }
            }
        }
    }
    assert!(streamed, "the three-brick budget must make some frame stream");
}

#[test]
fn occlusion_culling_drops_hidden_bricks_skips_their_loads_and_keeps_the_image() {
    let s = setup(true);
    let cams = cameras(&s.vol);
    let want = uncached(&s, &cams);
    let source = VolumeSource::memory(Arc::new(s.bv.clone()));
    let budget = s.bv.size_bytes() as usize;
    let config = CacheConfig::new(Budget::bytes(budget), Policy::Lru).with_threads(0);
    let mut culled = 0;
    let mut skipped = 0;
    for (cache, n) in [(None, 1), (None, 4), (Some(config), 1), (Some(config), 4)] {
        let opts = FrameOptions { occlusion_chunks: Some(6), ..FrameOptions::default() };
        let got = run(&source, &s, &cams, n, Backend::Threads, cache, &opts).unwrap();
        for (f, ((img, report), w)) in got.iter().zip(&want).enumerate() {
            assert!(img == w, "cache {} n {n}: frame {f}: culling changed the image", cache.is_some());
            culled += report.units.iter().map(|u| u.bricks_culled).sum::<usize>();
            if cache.is_some() && f == 0 {
                skipped += report.units.iter().map(|u| u.loads_skipped).sum::<usize>();
            }
            assert!(report.units.iter().all(|u| u.chunks > 1 && u.chunks <= 6));
        }
    }
    assert!(culled > 0, "an opaque volume hides bricks behind its front");
    assert!(skipped > 0, "hidden bricks of the first frame are never loaded");
}

#[test]
fn a_brick_store_renders_as_the_volume_in_memory_within_a_small_budget() {
    let s = setup(false);
    let cams = cameras(&s.vol);
    let want = uncached(&s, &cams);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("v.zarr");
    convert_volume(&s.vol, &path, 8, Codec::Zstd, &mut |_, _| {}).unwrap();
    let store = Arc::new(BrickStore::open_with_cache(&path, 0).unwrap());
    let source = VolumeSource::store(store);
    // A store's bins give the same culling as the bricks in memory.
    let vis = Visibility::from_bins(source.bins(), &s.cls);
    assert_eq!(vis.brick_nonempty, s.vis.brick_nonempty);
    let budget = (s.bv.size_bytes() / 8) as usize;
    for policy in [Policy::Lru, Policy::Proximity { precache: 4 }] {
        let config = CacheConfig::new(Budget::bytes(budget), policy);
        let opts = FrameOptions { occlusion_chunks: Some(3), ..FrameOptions::default() };
        let got = run(&source, &s, &cams, 2, Backend::Threads, Some(config), &opts).unwrap();
        for (f, ((img, report), w)) in got.iter().zip(&want).enumerate() {
            assert!(img == w, "{policy}: frame {f} from the store differs");
            assert!(report.units.iter().all(|u| u.cache.as_ref().unwrap().high_water_bytes <= budget));
        }
    }
    // Without a budget a store cannot be rendered: the error says what to give.
    let err = run(&source, &s, &cams[..1], 1, Backend::Sequential, None, &FrameOptions::default()).unwrap_err();
    assert!(err.to_string().contains("--unit-memory"), "{err}");
    // A missing shard (of the centre brick, which every view needs) fails the frame with an
    // error naming the brick (a store opened after the damage: an open store keeps the shard
    // files it has read open).
    let c = source.grid().counts().map(|n| n / 2);
    std::fs::remove_file(path.join(format!("0/c/{}/{}/{}", c[2], c[1] / 8, c[0] / 8))).unwrap();
    let source = VolumeSource::store(Arc::new(BrickStore::open_with_cache(&path, 0).unwrap()));
    let config = CacheConfig::new(Budget::bytes(budget), Policy::Lru);
    let err = run(&source, &s, &cams[..1], 2, Backend::Threads, Some(config), &FrameOptions::default()).unwrap_err();
    let msg = format!("{err:#}");
    // The shard holds a layer of bricks: the first of them loaded is named, with the shard.
    let key = format!("(key `0/c/{}/{}/{}`), which is missing", c[2], c[1] / 8, c[0] / 8);
    assert!(msg.contains("needs chunk") && msg.contains(&key), "{msg}");
}
