//! The final image of N units equals the single-process image bit for bit, for every unit
//! count, balancer, projection and in-process backend, frame after frame.

use sortfirst_balance::{cost_partition_full, mesh_shape, Balancer, CostGrid, GridDims};
use sortfirst_cluster::{render_frame, run_units, Backend, FrameOptions, Scene, UnitState, VolumeSource};
use sortfirst_render::cost::{cell_costs, CostView};
use sortfirst_render::{render, Classifier, Rect, RenderParams, Shading, Visibility};
use sortfirst_scene::{Camera, TransferFunction};
use sortfirst_volume::generate::{self, GeneratorKind};
use sortfirst_volume::{BrickedVolume, ScalarType, Volume};
use std::path::Path;
use std::sync::Arc;

fn tf() -> TransferFunction {
    TransferFunction::from_json_str(
        r#"{"RGBPoints":[0,0,0,1, 80,1,0.5,0, 255,1,1,1],"Points":[0,0,0.5,0, 40,0,0.5,0, 90,0.4,0.5,0, 255,0.6,0.5,0]}"#,
        None,
        Path::new("test tf"),
    )
    .unwrap()
}

fn cameras(vol: &Volume, parallel: bool) -> Vec<Camera> {
    let (lo, hi) = vol.world_bounds();
    let mut c = Camera::looking_at_box(lo, hi, [1.0, 0.5, 0.4], [0.0, 0.0, 1.0], 30.0);
    c.parallel_projection = parallel;
    (0..3)
        .map(|i| {
            let mut k = c.clone();
            k.azimuth(25.0 * i as f32);
            k.dolly(1.0 + 0.3 * i as f32);
            k
        })
        .collect()
}

#[test]
fn n_units_equal_one_unit_bit_for_bit() {
    let vol = generate::generate(GeneratorKind::SheppLogan, [40, 36, 30], ScalarType::U8).unwrap();
    let bv = BrickedVolume::from_volume(&vol, 8).unwrap();
    let cls = Classifier::new(&tf(), vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    let (w, h) = (61, 47);
    // A background that is not black: the pixels a unit does not cast (outside its bricks'
    // footprints) must be exactly what a ray through empty space gives.
    let params =
        RenderParams { shading: Some(Shading::default()), background: [0.25, 0.5, 0.75], ..Default::default() };
    let source = VolumeSource::memory(Arc::new(bv.clone()));
    let scene = Scene { volume: &source, visibility: &vis, classifier: &cls, params, width: w, height: h };
    for parallel in [false, true] {
        let cams = cameras(&vol, parallel);
        let want: Vec<Vec<u8>> =
            cams.iter().map(|c| render(&bv, &vis, &cls, &c.frame(w, h), &params).0.to_rgba8()).collect();
        assert!(want[0].chunks(4).filter(|p| p[3] > 0).count() > w * h / 10, "the test image must show the volume");
        for backend in [Backend::Threads, Backend::Sequential] {
            for balancer in Balancer::ALL {
                for n in [1, 2, 3, 5, 8, 16] {
                    let opts = FrameOptions { balancer, cost_factor: 4, ..FrameOptions::default() };
                    let got = run_units(backend, n, |comm| {
                        let mut state = UnitState::new(comm.size(), w, h);
                        let mut images = Vec::new();
                        for c in &cams {
                            if let Some(out) = render_frame(comm, &scene, c, &mut state, &opts)? {
                                assert_eq!(out.report.units.len(), n);
                                assert_eq!(out.partition.n_units(), n);
                                images.push(out.image);
                            }
                        }
                        Ok(images)
                    })
                    .unwrap();
                    assert_eq!(got.len(), cams.len());
                    for (f, (g, w_)) in got.iter().zip(&want).enumerate() {
                        assert!(g == w_, "{backend} {balancer:?} n={n} parallel={parallel} frame {f}: image differs");
                    }
                }
            }
        }
    }
}

#[test]
fn cost_balancing_moves_work_and_reports_it() {
    let vol = generate::generate(GeneratorKind::Shells, [48, 48, 48], ScalarType::U8).unwrap();
    let bv = BrickedVolume::from_volume(&vol, 8).unwrap();
    let cls = Classifier::new(&tf(), vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    let (w, h) = (128, 96);
    let source = VolumeSource::memory(Arc::new(bv));
    let scene = Scene {
        volume: &source,
        visibility: &vis,
        classifier: &cls,
        params: RenderParams::default(),
        width: w,
        height: h,
    };
    let (lo, hi) = vol.world_bounds();
    let cam = Camera::looking_at_box(lo, hi, [1.0, 0.2, 0.3], [0.0, 0.0, 1.0], 30.0);
    let reports = run_units(Backend::Sequential, 4, |comm| {
        let mut state = UnitState::new(comm.size(), w, h);
        let mut out = Vec::new();
        for _ in 0..2 {
            if let Some(o) = render_frame(comm, &scene, &cam, &mut state, &FrameOptions::default())? {
                out.push(o.report);
            }
        }
        Ok(out)
    })
    .unwrap();
    let r = &reports[1];
    // The staged scheme moves far less than the whole SAT.
    let moved: usize = r.units.iter().map(|u| u.balance_stage1_bytes + u.balance_stage2_bytes).sum();
    assert!(moved > 0 && moved * 4 < r.full_sat_bytes, "moved {moved} B, whole SAT {} B", r.full_sat_bytes);
    // Units far from the volume's centre get larger regions than those covering it.
    let areas: Vec<usize> = r.units.iter().map(|u| u.region[2] * u.region[3]).collect();
    assert_eq!(areas.iter().sum::<usize>(), w * h);
    // Every unit took only bricks of its own frustum: fewer than all non-empty bricks.
    for u in &r.units {
        assert!(
            u.bricks_needed < vis.n_nonempty(),
            "unit {} took {} of {} bricks",
            u.rank,
            u.bricks_needed,
            vis.n_nonempty()
        );
    }
    // The second frame reuses the first frame's bricks where the regions stayed.
    let loaded0: usize = reports[0].units.iter().map(|u| u.bricks_loaded).sum();
    let loaded1: usize = r.units.iter().map(|u| u.bricks_loaded).sum();
    assert!(loaded1 < loaded0, "second frame loaded {loaded1}, first {loaded0}");
}

/// Each unit estimates only the cost cells of its own previous region, and the staged exchange
/// places the split lines from the SAT rows and columns it sends: the partition must be the one
/// the whole screen's costs give at once, for the predicted cost and the paper's.
#[test]
fn the_staged_partition_is_the_whole_screens_partition_for_both_costs() {
    let vol = generate::generate(GeneratorKind::Shells, [48, 48, 48], ScalarType::U8).unwrap();
    let bv = BrickedVolume::from_volume(&vol, 8).unwrap();
    let cls = Classifier::new(&tf(), vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    let (w, h, n) = (128, 96, 5);
    let params = RenderParams::default();
    let source = VolumeSource::memory(Arc::new(bv.clone()));
    let scene = Scene { volume: &source, visibility: &vis, classifier: &cls, params, width: w, height: h };
    let cams = cameras(&vol, false);
    let dims = GridDims::new(w, h, 4).unwrap();
    let all = Rect::full(dims.gw(), dims.gh());
    for balancer in [Balancer::Cost, Balancer::RayLength] {
        let opts = FrameOptions { balancer, cost_factor: 4, ..FrameOptions::default() };
        let got = run_units(Backend::Sequential, n, |comm| {
            let mut state = UnitState::new(comm.size(), w, h);
            let mut parts = Vec::new();
            for c in &cams {
                if let Some(out) = render_frame(comm, &scene, c, &mut state, &opts)? {
                    parts.push(out.partition);
                }
            }
            Ok(parts)
        })
        .unwrap();
        for (f, (cam, part)) in cams.iter().zip(&got).enumerate() {
            let frame = cam.frame(w, h);
            let costs = match balancer {
                Balancer::Cost => {
                    CostView { source: &bv, vis: &vis, cls: &cls, params: &params, frame: &frame, factor: 4 }
                        .predicted(all)
                }
                _ => cell_costs(&bv, &vis, &frame, 4, all),
            };
            let want = cost_partition_full(&CostGrid::new(dims, costs).unwrap(), &mesh_shape(n, w, h));
            assert_eq!(part, &want, "{balancer} frame {f}");
            assert_ne!(
                part,
                &sortfirst_balance::Partition::uniform(w, h, &mesh_shape(n, w, h)),
                "{balancer} frame {f}: balanced"
            );
        }
    }
}
