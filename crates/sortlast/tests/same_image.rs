//! The sort-last image equals the single-process image, for every unit count, compositing
//! method, encoding, in-process backend and projection, with the camera outside and inside the
//! volume.
//!
//! Tolerances: with early ray termination off, every sample is composited once and in order,
//! so only float reassociation and the `u16` pieces on the wire differ: within one 8-bit step.
//! With it on (0.99), the single-process ray stops at the first sample where its opacity
//! reaches 0.99, while each unit stops its own partial ray when *that* partial's opacity does;
//! a partial's opacity never exceeds the whole ray's at the same sample, so the units composite
//! every sample the single ray does, plus samples behind it whose total weight is at most the
//! transmittance left, `1 − 0.99`: within `1 − 0.99 + 1/255`.

use sortfirst_cache::VolumeSource;
use sortfirst_comm::{run_sequential, run_threads, Communicator, NetworkModel, UnitOutcome};
use sortfirst_render::{render, Classifier, RenderParams, Shading, Visibility};
use sortfirst_scene::{Camera, TransferFunction};
use sortfirst_sortlast::{
    render_frame_sort_last, CompositeMethod, Scene, SortLastError, SortLastOptions, SortLastOutput, SortLastState,
};
use sortfirst_volume::generate::{self, GeneratorKind};
use sortfirst_volume::{BrickedVolume, ScalarType, Volume};
use std::sync::Arc;

const UNITS: [usize; 6] = [1, 2, 3, 5, 7, 8];

struct Fixture {
    vol: Volume,
    bv: BrickedVolume,
    src: VolumeSource,
    cls: Classifier,
    vis: Visibility,
}

fn fixture(kind: GeneratorKind, dims: [usize; 3], brick_size: usize) -> Fixture {
    let vol = generate::generate(kind, dims, ScalarType::U8).unwrap();
    let bv = BrickedVolume::from_volume(&vol, brick_size).unwrap();
    let tf = TransferFunction::builtin("grey-ramp").unwrap();
    let cls = Classifier::new(&tf, vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    Fixture { vol, src: VolumeSource::memory(Arc::new(bv.clone())), bv, cls, vis }
}

/// Perspective: outside the volume, and inside it (every box reaching behind the eye takes the
/// whole screen); parallel: two directions.
fn cameras(vol: &Volume, parallel: bool) -> Vec<Camera> {
    let (lo, hi) = vol.world_bounds();
    let mut c = Camera::looking_at_box(lo, hi, [1.0, 0.5, 0.4], [0.0, 0.0, 1.0], 30.0);
    c.parallel_projection = parallel;
    let mut other = c.clone();
    if parallel {
        other.azimuth(130.0).elevation(-40.0);
    } else {
        other.azimuth(200.0).dolly(8.0);
    }
    vec![c, other]
}

fn run<T: Send>(
    sequential: bool,
    n: usize,
    f: impl Fn(&dyn Communicator) -> Result<T, SortLastError> + Sync,
) -> Vec<UnitOutcome<T, SortLastError>> {
    if sequential {
        run_sequential(n, f)
    } else {
        run_threads(n, f)
    }
}

/// Rank 0's outputs of one run of `cams` on `n` units.
fn sort_last(scene: &Scene, cams: &[Camera], n: usize, opts: SortLastOptions, sequential: bool) -> Vec<SortLastOutput> {
    let outcomes = run(sequential, n, |comm| {
        let mut state = SortLastState::new(scene, comm.size(), comm.rank())?;
        let mut out = Vec::new();
        for c in cams {
            out.extend(render_frame_sort_last(comm, scene, &mut state, c, &opts)?);
        }
        Ok(out)
    });
    let mut results = outcomes.into_iter().map(|o| o.result.unwrap_or_else(|e| panic!("unit {}: {e}", o.rank)));
    let first = results.next().unwrap();
    assert!(results.all(|r| r.is_empty()), "only rank 0 returns output");
    first
}

/// The largest channel difference, in [0, 1] units.
fn max_diff(a: &[u8], b: &[u8]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| x.abs_diff(*y)).max().unwrap_or(0) as f32 / 255.0
}

/// Every configuration against the single-process image, within `tol`.
fn check_all(fx: &Fixture, params: RenderParams, tol: f32) {
    let (w, h) = (64, 48);
    let scene = Scene { volume: &fx.src, visibility: &fx.vis, classifier: &fx.cls, params, width: w, height: h };
    for parallel in [false, true] {
        let cams = cameras(&fx.vol, parallel);
        let want: Vec<Vec<u8>> =
            cams.iter().map(|c| render(&fx.bv, &fx.vis, &fx.cls, &c.frame(w, h), &params).0.to_rgba8()).collect();
        for (c, img) in want.iter().enumerate() {
            let shown = img.chunks(4).filter(|p| p[3] > 0).count();
            assert!(shown > w * h / 8, "parallel={parallel} camera {c}: the test image must show the volume ({shown})");
        }
        for sequential in [false, true] {
            for n in UNITS {
                for method in [CompositeMethod::DirectSend, CompositeMethod::BinarySwap] {
                    for rle in [false, true] {
                        let got = sort_last(&scene, &cams, n, SortLastOptions { method, rle }, sequential);
                        assert_eq!(got.len(), cams.len());
                        for (c, (g, wnt)) in got.iter().zip(&want).enumerate() {
                            let d = max_diff(&g.image, wnt);
                            assert!(
                                d <= tol,
                                "sequential={sequential} n={n} {method} rle={rle} parallel={parallel} camera {c}: \
                                 differs by {d} > {tol}"
                            );
                            assert_eq!(g.report.units.len(), n);
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn equals_the_single_process_image_without_early_ray_termination() {
    let fx = fixture(GeneratorKind::SheppLogan, [48, 48, 48], 8);
    let params = RenderParams { ert_threshold: 1.0, shading: Some(Shading::default()), ..Default::default() };
    check_all(&fx, params, 1.0 / 255.0);
}

#[test]
fn within_the_termination_threshold_with_early_ray_termination() {
    let fx = fixture(GeneratorKind::SheppLogan, [56, 52, 60], 16);
    let params = RenderParams::default();
    // The rays must actually terminate for this to test anything.
    let (lo, hi) = fx.vol.world_bounds();
    let cam = Camera::looking_at_box(lo, hi, [1.0, 0.5, 0.4], [0.0, 0.0, 1.0], 30.0);
    let (_, stats) = render(&fx.bv, &fx.vis, &fx.cls, &cam.frame(64, 48), &params);
    assert!(stats.rays_terminated > 100, "only {} rays terminated", stats.rays_terminated);
    check_all(&fx, params, 1.0 - params.ert_threshold + 1.0 / 255.0 + 1e-6);
}

#[test]
fn binary_swap_equals_direct_send() {
    let fx = fixture(GeneratorKind::SheppLogan, [48, 48, 48], 8);
    let (w, h) = (64, 48);
    let params = RenderParams { ert_threshold: 1.0, ..Default::default() };
    let scene = Scene { volume: &fx.src, visibility: &fx.vis, classifier: &fx.cls, params, width: w, height: h };
    let cams = cameras(&fx.vol, false);
    for n in UNITS {
        let ds = sort_last(&scene, &cams, n, SortLastOptions { method: CompositeMethod::DirectSend, rle: true }, false);
        let bs = sort_last(&scene, &cams, n, SortLastOptions { method: CompositeMethod::BinarySwap, rle: true }, false);
        for (a, b) in ds.iter().zip(&bs) {
            assert!(max_diff(&a.image, &b.image) <= 1.0 / 255.0, "n={n}");
        }
    }
}

#[test]
fn the_background_is_applied_once() {
    let fx = fixture(GeneratorKind::SheppLogan, [48, 48, 48], 16);
    let (w, h) = (64, 48);
    let params = RenderParams { ert_threshold: 1.0, background: [0.2, 0.5, 0.9], ..Default::default() };
    let scene = Scene { volume: &fx.src, visibility: &fx.vis, classifier: &fx.cls, params, width: w, height: h };
    let cams = cameras(&fx.vol, false);
    let want = render(&fx.bv, &fx.vis, &fx.cls, &cams[0].frame(w, h), &params).0.to_rgba8();
    for n in [3, 8] {
        for method in [CompositeMethod::DirectSend, CompositeMethod::BinarySwap] {
            for rle in [false, true] {
                let got = sort_last(&scene, &cams[..1], n, SortLastOptions { method, rle }, true);
                assert!(max_diff(&got[0].image, &want) <= 1.0 / 255.0, "n={n} {method} rle={rle}");
            }
        }
    }
}

#[test]
fn units_render_only_their_bricks_inside_their_bounding_boxes() {
    let fx = fixture(GeneratorKind::SheppLogan, [48, 48, 48], 8);
    let (w, h) = (64, 48);
    let params = RenderParams { ert_threshold: 1.0, ..Default::default() };
    let scene = Scene { volume: &fx.src, visibility: &fx.vis, classifier: &fx.cls, params, width: w, height: h };
    for n in [2, 5, 7] {
        let states: Vec<SortLastState> = (0..n).map(|r| SortLastState::new(&scene, n, r).unwrap()).collect();
        // The restricted visibilities split the non-empty bricks among the units.
        for b in 0..fx.vis.brick_nonempty.len() {
            let holders = states.iter().filter(|s| s.visibility().brick_nonempty[b]).count();
            assert_eq!(holders, usize::from(fx.vis.brick_nonempty[b]), "brick {b}");
        }
        for parallel in [false, true] {
            for cam in cameras(&fx.vol, parallel) {
                let frame = cam.frame(w, h);
                let rects = states[0].screen_rects(&frame);
                for (u, s) in states.iter().enumerate() {
                    assert_eq!(s.screen_rects(&frame), rects, "every unit computes the same boxes");
                    let (img, _) = render(&fx.bv, s.visibility(), &fx.cls, &frame, &params);
                    for y in 0..h {
                        for x in 0..w {
                            if !rects[u].contains(x, y) {
                                assert_eq!(
                                    img.get(x, y),
                                    [0.0; 4],
                                    "n={n} unit {u}: ({x}, {y}) outside {:?}",
                                    rects[u]
                                );
                            }
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn reports_account_for_bricks_pixels_and_traffic() {
    let fx = fixture(GeneratorKind::SheppLogan, [48, 48, 48], 8);
    let (w, h) = (96, 72);
    let params = RenderParams::default();
    let scene = Scene { volume: &fx.src, visibility: &fx.vis, classifier: &fx.cls, params, width: w, height: h };
    let cams = cameras(&fx.vol, false);
    let n = 5;
    for method in [CompositeMethod::DirectSend, CompositeMethod::BinarySwap] {
        let raw = sort_last(&scene, &cams[..1], n, SortLastOptions { method, rle: false }, true).remove(0).report;
        let rle = sort_last(&scene, &cams[..1], n, SortLastOptions { method, rle: true }, true).remove(0).report;
        for r in [&raw, &rle] {
            assert_eq!(r.units.iter().map(|u| u.bricks_held).sum::<usize>(), fx.vis.n_nonempty());
            let bytes: u64 = r.units.iter().map(|u| u.bytes_held).sum();
            let all: u64 = fx
                .bv
                .bricks()
                .iter()
                .zip(&fx.vis.brick_nonempty)
                .filter(|(_, &ne)| ne)
                .map(|(b, _)| b.size_bytes() as u64)
                .sum();
            assert_eq!(bytes, all);
            for u in &r.units {
                assert_eq!(u.bbox_pixels, u.bbox[2] * u.bbox[3]);
                let sent: u64 = u.composite_rounds.iter().map(|t| t.bytes_sent).sum();
                let received: u64 = u.composite_rounds.iter().map(|t| t.bytes_received).sum();
                assert_eq!((sent, received), (u.composite_bytes_sent, u.composite_bytes_received), "unit {}", u.rank);
            }
            let sent: u64 = r.units.iter().map(|u| u.composite_bytes_sent).sum();
            let received: u64 = r.units.iter().map(|u| u.composite_bytes_received).sum();
            assert!(sent > 0 && sent == received, "{method}: sent {sent}, received {received}");
            // A slower network takes longer.
            let (g, d) = (r.modelled_ms(&NetworkModel::gigabit()), r.modelled_ms(&NetworkModel::ddr_infiniband()));
            assert!(g > d && d > 0.0, "{method}: gigabit {g} ms, DDR {d} ms");
        }
        // Run-length encoding pays off on partial images with empty pixels.
        let bytes =
            |r: &sortfirst_sortlast::SortLastReport| r.units.iter().map(|u| u.composite_bytes_sent).sum::<u64>();
        assert!(bytes(&rle) < bytes(&raw), "{method}: rle {} vs raw {}", bytes(&rle), bytes(&raw));
        let gathered = |r: &sortfirst_sortlast::SortLastReport| r.units.iter().map(|u| u.gather_bytes).sum::<usize>();
        assert!(gathered(&rle) < gathered(&raw), "{method}");
    }
}

#[test]
fn a_state_for_another_unit_count_is_refused() {
    let fx = fixture(GeneratorKind::Shells, [24, 24, 24], 8);
    let scene = Scene {
        volume: &fx.src,
        visibility: &fx.vis,
        classifier: &fx.cls,
        params: RenderParams::default(),
        width: 16,
        height: 16,
    };
    assert!(matches!(SortLastState::new(&scene, 2, 2), Err(SortLastError::Config(_))));
    let cams = cameras(&fx.vol, false);
    let outcomes = run_threads(3, |comm: &dyn Communicator| {
        let mut state = SortLastState::new(&scene, 2, comm.rank().min(1))?;
        render_frame_sort_last(comm, &scene, &mut state, &cams[0], &SortLastOptions::default()).map(|_| ())
    });
    for o in outcomes {
        let e = o.result.unwrap_err().to_string();
        assert!(e.contains("unit") && e.contains("of 2"), "{e}");
    }
}
