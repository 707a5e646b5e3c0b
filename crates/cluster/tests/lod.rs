//! Levels of detail on sort-first units, from a multiscale store: the levels are chosen from
//! the camera alone, so N units give the 1-unit image bit for bit at any `lod_error`, with any
//! balancer, budget or occlusion culling, and culling never changes the image; coarse levels
//! load fewer bytes.

use sortfirst_balance::Balancer;
use sortfirst_cache::{Budget, CacheConfig, Policy};
use sortfirst_cluster::{render_frame, run_units, Backend, FrameOptions, FrameReport, Scene, UnitState, VolumeSource};
use sortfirst_render::lod::choose_levels;
use sortfirst_render::{Classifier, RenderParams, Visibility};
use sortfirst_scene::{Camera, TransferFunction};
use sortfirst_store::{convert_volume, BrickStore, Codec};
use sortfirst_volume::generate::{self, GeneratorKind};
use sortfirst_volume::{ScalarType, Volume};
use std::path::Path;
use std::sync::Arc;

const W: usize = 96;
const H: usize = 80;

struct Setup {
    _dir: tempfile::TempDir,
    vol: Volume,
    source: VolumeSource,
    cls: Classifier,
}

fn setup() -> Setup {
    let vol = generate::generate(GeneratorKind::SheppLogan, [96, 88, 80], ScalarType::U8).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("v.zarr");
    convert_volume(&vol, &path, 8, Codec::Zstd, &mut |_, _| {}).unwrap();
    let levels = BrickStore::open(&path).unwrap().levels();
    assert!(levels >= 4, "the store has a pyramid: {levels} levels");
    let stores = (0..levels).map(|l| Arc::new(BrickStore::open_level(&path, l, 0).unwrap())).collect();
    let source = VolumeSource::store_levels(stores).unwrap();
    let tf = TransferFunction::from_json_str(
        r#"{"RGBPoints":[0,0,0,1, 80,1,0.5,0, 255,1,1,1],"Points":[0,0,0.5,0, 40,0,0.5,0, 90,0.03,0.5,0, 255,0.06,0.5,0]}"#,
        None,
        Path::new("test tf"),
    )
    .unwrap();
    let m = source.mapping();
    let cls = Classifier::new(&tf, [m.min, m.max], vol.value_scale(), &m, 0.5, 1.0);
    Setup { _dir: dir, vol, source, cls }
}

/// A short orbit and dolly, near enough that the front of the volume stays fine and the back
/// goes coarse.
fn cameras(vol: &Volume) -> Vec<Camera> {
    let (lo, hi) = vol.world_bounds();
    let c = Camera::looking_at_box(lo, hi, [1.0, 0.6, 0.4], [0.0, 0.0, 1.0], 30.0);
    (0..3)
        .map(|i| {
            let mut k = c.clone();
            k.azimuth(15.0 * i as f32);
            k.dolly(1.4 + 0.2 * i as f32);
            k
        })
        .collect()
}

fn run(
    s: &Setup,
    vis: &Visibility,
    lod_error: f32,
    n: usize,
    budget: usize,
    opts: &FrameOptions,
) -> Vec<(Vec<u8>, FrameReport)> {
    let params = RenderParams { lod_error, ..RenderParams::default() };
    let scene = Scene { volume: &s.source, visibility: vis, classifier: &s.cls, params, width: W, height: H };
    let cams = cameras(&s.vol);
    let config = CacheConfig::new(Budget::bytes(budget), Policy::Proximity { precache: 4 });
    run_units(Backend::Threads, n, |comm| {
        let mut state = UnitState::with_cache(comm.size(), W, H, &s.source, config);
        let mut out = Vec::new();
        for c in &cams {
            if let Some(f) = render_frame(comm, &scene, c, &mut state, opts)? {
                out.push((f.image, f.report));
            }
        }
        Ok(out)
    })
    .unwrap()
}

/// Bytes the first (cold) frame loads.
fn loaded(frames: &[(Vec<u8>, FrameReport)]) -> u64 {
    frames[0].1.units.iter().map(|u| u.bytes_loaded).sum()
}

#[test]
fn n_units_equal_one_unit_at_any_level_of_detail() {
    let s = setup();
    let levels = s.source.level_bins();
    let vis = Visibility::levels(&levels, &s.cls, true);
    let big = 64 << 20;
    let lod_error = 1.5;
    // The levels mix: some regions fine, some coarse, in every frame.
    for c in cameras(&s.vol) {
        let counts = choose_levels(&s.source, s.source.levels(), &c.frame(W, H), lod_error).level_counts();
        eprintln!("levels per region {counts:?}");
        assert!(counts.len() >= 2 && counts[0] > 0 && counts[1] > 0, "levels per region {counts:?}");
    }
    let finest = run(&s, &vis, 0.0, 1, big, &FrameOptions::default());
    let want = run(&s, &vis, lod_error, 1, big, &FrameOptions::default());
    for (a, _) in &finest {
        assert!(a.chunks(4).filter(|p| p[3] > 0).count() > W * H / 8, "the volume is seen");
    }
    // Coarse levels change the image, a little: the mean absolute difference of the 8-bit
    // channels of the frame with the most coarse regions.
    let (a, b) = (&finest[0].0, &want[0].0);
    let mean = a.iter().zip(b).map(|(x, y)| x.abs_diff(*y) as f64).sum::<f64>() / a.len() as f64;
    assert!(mean > 0.0 && mean < 2.0, "mean channel difference {mean}");
    assert!(
        loaded(&want) < loaded(&finest) * 3 / 4,
        "coarse levels load less: {} against {}",
        loaded(&want),
        loaded(&finest)
    );
    let small = 96 << 10;
    for n in [2, 3, 5, 8] {
        for balancer in Balancer::ALL {
            for (budget, occlusion) in [(big, None), (small, Some(3))] {
                let opts = FrameOptions { balancer, occlusion_chunks: occlusion, ..FrameOptions::default() };
                let got = run(&s, &vis, lod_error, n, budget, &opts);
                for (f, ((g, report), (w, _))) in got.iter().zip(&want).enumerate() {
                    assert!(
                        g == w,
                        "{balancer:?} n={n} budget {budget} occlusion {occlusion:?} frame {f}: image differs"
                    );
                    assert!(report.units.iter().all(|u| u.cache.as_ref().unwrap().high_water_bytes <= budget));
                }
            }
        }
    }
    // Culling nothing gives the same image.
    let all = Visibility::levels(&levels, &s.cls, false);
    let got = run(&s, &all, lod_error, 3, big, &FrameOptions::default());
    for (f, ((g, _), (w, _))) in got.iter().zip(&want).enumerate() {
        assert!(g == w, "culling changed frame {f}");
    }
}

/// A unit holding the coarsest level whole shows its first frame without a load: every region
/// drawn from that level (the image of the coarsest level everywhere, bit for bit, with no
/// cache miss), while the bricks the frame lacked load in the background; frame after frame
/// it refines, to the finest level's image once they have all arrived.
#[test]
fn a_pinned_level_shows_frames_without_waiting_and_refines() {
    let s = setup();
    let vis = Visibility::levels(&s.source.level_bins(), &s.cls, true);
    let big = 64 << 20;
    let coarsest = s.source.levels().levels() - 1;
    let finest = run(&s, &vis, 0.0, 2, big, &FrameOptions::default());
    let coarse = run(&s, &vis, 1e9, 2, big, &FrameOptions::default());
    let camera = cameras(&s.vol)[0].clone();
    let params = RenderParams { show_resident: true, ..RenderParams::default() };
    let scene = Scene { volume: &s.source, visibility: &vis, classifier: &s.cls, params, width: W, height: H };
    let config = CacheConfig::new(Budget::bytes(big), Policy::Proximity { precache: 4 });
    let (first, misses, refined, frames) = run_units(Backend::Threads, 2, |comm| {
        let mut state = UnitState::with_pinned_level(comm.size(), W, H, &s.source, &vis, config, coarsest)?;
        let opts = FrameOptions::default();
        let out = render_frame(comm, &scene, &camera, &mut state, &opts)?;
        let first = out.map(|f| {
            let misses: usize = f.report.units.iter().map(|u| u.cache.as_ref().unwrap().misses).sum();
            (f.image, misses)
        });
        // Later frames of the same view, until the finest image (the loads run meanwhile).
        let mut last = None;
        for n in 1..=2000 {
            let agreed = comm.all_gather(&[u8::from(last.as_ref() == Some(&finest[0].0))])?;
            if agreed.iter().all(|v| v[0] == 1) {
                return Ok(first.map(|(image, misses)| (image, misses, last, n)).unwrap_or_default());
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
            let out = render_frame(comm, &scene, &camera, &mut state, &opts)?;
            last = Some(out.map_or_else(|| finest[0].0.clone(), |f| f.image));
        }
        Ok(first.map(|(image, misses)| (image, misses, last, 0)).unwrap_or_default())
    })
    .unwrap();
    eprintln!("refined in {frames} frames");
    assert_eq!(misses, 0, "the first frame loads nothing before it shows");
    assert!(first == coarse[0].0, "the first frame is the coarsest level everywhere");
    assert!(first != finest[0].0);
    assert!(frames > 0 && refined.as_ref() == Some(&finest[0].0), "refined to the finest image ({frames} frames)");
    // The bricks a frame lacked load behind it (3 frames here; the bound leaves a slow machine
    // 2.5 s of frames for the loads to land): with the policy's precaches alone the frames did
    // not refine within 2,000.
    assert!(frames <= 250, "refined in {frames} frames");
    // A level the store lacks is a clear error.
    let err = UnitState::with_pinned_level(1, W, H, &s.source, &vis, config, 99).err().unwrap().to_string();
    assert!(err.contains("pinned level 99"), "{err}");
}
