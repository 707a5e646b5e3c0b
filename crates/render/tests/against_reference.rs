//! The fast ray caster against the plain reference marcher, analytic cases and invariants.

use sortfirst_render::reference::{self, ReferenceParams};
use sortfirst_render::{render, Classifier, Image, RenderParams, Shading, Visibility};
use sortfirst_scene::{Camera, TransferFunction};
use sortfirst_volume::{BrickedVolume, Scalar, Volume};
use std::path::Path;

mod common;

/// A blobby test volume: two soft spheres and a ramp, values in [0, 1] scaled by `max`.
fn blobs<T: Scalar>(dims: [usize; 3], spacing: [f32; 3], max: f32) -> Volume {
    let mut data = Vec::with_capacity(dims.iter().product());
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let p =
                    [i as f32 / (dims[0] - 1) as f32, j as f32 / (dims[1] - 1) as f32, k as f32 / (dims[2] - 1) as f32];
                let d1 = ((p[0] - 0.4).powi(2) + (p[1] - 0.5).powi(2) + (p[2] - 0.5).powi(2)).sqrt();
                let d2 = ((p[0] - 0.7).powi(2) + (p[1] - 0.3).powi(2) + (p[2] - 0.6).powi(2)).sqrt();
                let v = (1.0 - d1 / 0.35).max(0.0) * 0.9 + (1.0 - d2 / 0.2).max(0.0) * 0.6 + 0.05 * p[0];
                data.push(T::from_f32(v.min(1.0) * max));
            }
        }
    }
    Volume::from_vec(dims, spacing, data).unwrap()
}

fn tf(max: f64, opacity: f64) -> TransferFunction {
    let text = format!(
        r#"[{{"Name":"t","RGBPoints":[0,0,0,1, {h},1,0.5,0, {m},1,1,1],"Points":[0,0,0.5,0, {lo},0,0.5,0, {h},{o},0.5,0, {m},{o2},0.5,0]}}]"#,
        h = max * 0.5,
        m = max,
        lo = max * 0.2,
        o = opacity,
        o2 = (opacity * 1.5).min(1.0)
    );
    TransferFunction::from_json_str(&text, None, Path::new("test-tf")).unwrap()
}

fn camera(vol: &Volume, dir: [f32; 3], parallel: bool) -> Camera {
    let (lo, hi) = vol.world_bounds();
    let up = if dir[0] == 0.0 && dir[1] == 0.0 { [0.0, 1.0, 0.0] } else { [0.0, 0.0, 1.0] };
    let mut c = Camera::looking_at_box(lo, hi, dir, up, 30.0);
    c.parallel_projection = parallel;
    c
}

struct Setup {
    ert: f32,
    shading: Option<Shading>,
    dt: f32,
}

fn fast(vol: &Volume, tf: &TransferFunction, cam: &Camera, brick: usize, s: &Setup, culling: bool) -> Image {
    let bv = BrickedVolume::from_volume(vol, brick).unwrap();
    let cls = Classifier::new(tf, vol.value_range(), vol.value_scale(), bv.mapping(), s.dt, vol.min_spacing());
    let vis = if culling { Visibility::classify(&bv, &cls) } else { Visibility::all(bv.bricks().len()) };
    let params = RenderParams { ert_threshold: s.ert, shading: s.shading, ..RenderParams::default() };
    render(&bv, &vis, &cls, &cam.frame(64, 48), &params).0
}

fn reference(vol: &Volume, tf: &TransferFunction, cam: &Camera, s: &Setup) -> Image {
    let params = ReferenceParams {
        sample_distance: s.dt,
        unit_distance: vol.min_spacing(),
        ert_threshold: s.ert,
        shading: s.shading,
        background: [0.0; 3],
        clip: Default::default(),
    };
    reference::render(vol, tf, &cam.frame(64, 48), &params)
}

fn coverage(img: &Image) -> f32 {
    img.pixels.iter().filter(|p| p[3] > 0.05).count() as f32 / img.pixels.len() as f32
}

#[test]
fn bricked_equals_reference_for_many_brick_sizes_types_and_cameras() {
    let vols = [
        ("u8", blobs::<u8>([40, 36, 30], [1.0, 1.0, 1.0], 255.0), 255.0),
        ("u16 aniso", blobs::<u16>([35, 29, 24], [0.8, 1.0, 1.7], 4095.0), 4095.0),
        ("f32 aniso", blobs::<f32>([33, 34, 20], [1.0, 0.6, 1.3], 1.0), 1.0),
    ];
    for (name, vol, max) in &vols {
        let tf = tf(*max, 0.3);
        for (dir, parallel) in [([1.0, 0.6, 0.4], false), ([-0.3, -1.0, 0.5], true), ([0.0, 0.0, 1.0], false)] {
            let cam = camera(vol, dir, parallel);
            for ert in [1.0, 0.99] {
                let s = Setup { ert, shading: None, dt: vol.min_spacing() * 0.5 };
                let want = reference(vol, &tf, &cam, &s);
                assert!(
                    coverage(&want) > 0.05,
                    "{name}: the test image must show the volume (coverage {})",
                    coverage(&want)
                );
                for brick in [8, 17, 32, 33] {
                    let got = fast(vol, &tf, &cam, brick, &s, true);
                    let case = format!("{name}-dir{dir:?}-parallel{parallel}-ert{ert}-brick{brick}")
                        .replace([' ', '[', ']', ','], "");
                    common::assert_close(&case, &got, &want, 1);
                }
            }
        }
    }
}

#[test]
fn shaded_render_equals_shaded_reference() {
    let vol = blobs::<u8>([40, 36, 30], [1.0, 1.2, 0.9], 255.0);
    let tf = tf(255.0, 0.5);
    let cam = camera(&vol, [1.0, -0.7, 0.5], false);
    let s = Setup { ert: 1.0, shading: Some(Shading::default()), dt: 0.45 };
    let want = reference(&vol, &tf, &cam, &s);
    for brick in [8, 17] {
        common::assert_close(&format!("shaded-brick{brick}"), &fast(&vol, &tf, &cam, brick, &s, true), &want, 1);
    }
}

#[test]
fn culling_never_changes_the_image() {
    for brick in [4, 9, 16] {
        let vol = blobs::<u16>([37, 31, 29], [1.0; 3], 4095.0);
        let tf = tf(4095.0, 0.6);
        let cam = camera(&vol, [0.8, 0.5, -0.3], false);
        let s = Setup { ert: 0.99, shading: Some(Shading::default()), dt: 0.37 };
        let on = fast(&vol, &tf, &cam, brick, &s, true);
        let off = fast(&vol, &tf, &cam, brick, &s, false);
        assert_eq!(on.pixels, off.pixels, "brick {brick}");
    }
}

#[test]
fn homogeneous_block_gives_the_closed_form_opacity() {
    // A 20-voxel-long block of value 200 inside zeros, seen along x with a parallel camera.
    let dims = [30, 12, 12];
    let mut data = vec![0u8; dims.iter().product()];
    for k in 2..10 {
        for j in 2..10 {
            for i in 5..25 {
                data[i + dims[0] * (j + dims[1] * k)] = 200;
            }
        }
    }
    let vol = Volume::from_vec(dims, [1.0; 3], data).unwrap();
    let a = 0.1;
    let text = format!(
        r#"{{"RGBPoints":[0,1,1,1, 255,1,1,1],"Points":[0,0,0.5,0, 199,0,0.5,1, 200,{a},0.5,0, 255,{a},0.5,0]}}"#
    );
    let tf = TransferFunction::from_json_str(&text, None, Path::new("block")).unwrap();
    let cam = Camera {
        position: [-50.0, 5.5, 5.5],
        focal_point: [0.0, 5.5, 5.5],
        view_up: [0.0, 0.0, 1.0],
        view_angle: 30.0,
        parallel_projection: true,
        parallel_scale: 2.0,
        mirrored: false,
    };
    let dt = 0.5;
    let s = Setup { ert: 1.0, shading: None, dt };
    let bv = BrickedVolume::from_volume(&vol, 8).unwrap();
    let cls = Classifier::new(&tf, vol.value_range(), vol.value_scale(), bv.mapping(), dt, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    let frame = cam.frame(5, 5);
    let img = render(&bv, &vis, &cls, &frame, &RenderParams { ert_threshold: s.ert, ..Default::default() }).0;
    // The ray at the centre crosses voxels 5..=24 at value 200 (the trilinear ramps to 0 lie
    // in [4, 5] and [24, 25]; there the value is below 200, so opacity 0).
    // Samples at t = 50 + x with x on the lattice x = k * 0.5 - 50, value exactly 200 for
    // x in [5, 24]: 39 samples.
    let n = 39.0;
    let want = 1.0 - (1.0f64 - a).powf(n * dt as f64);
    let got = img.get(2, 2)[3] as f64;
    assert!((got - want).abs() < 1e-4, "alpha {got}, closed form {want}");
}

#[test]
fn transparent_tf_gives_black_and_needs_no_brick() {
    let vol = blobs::<u8>([30, 30, 30], [1.0; 3], 255.0);
    let text = r#"{"RGBPoints":[0,1,1,1, 255,1,1,1],"Points":[0,0,0.5,0, 255,0,0.5,0]}"#;
    let tf = TransferFunction::from_json_str(text, None, Path::new("clear")).unwrap();
    let bv = BrickedVolume::from_volume(&vol, 8).unwrap();
    let cls = Classifier::new(&tf, vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    assert_eq!(vis.n_nonempty(), 0);
    let (img, stats) =
        render(&bv, &vis, &cls, &camera(&vol, [1.0, 1.0, 1.0], false).frame(32, 32), &RenderParams::default());
    assert!(img.pixels.iter().all(|p| *p == [0.0; 4]));
    assert_eq!(stats.samples, 0);
}

#[test]
fn image_is_identical_for_any_thread_count_and_tile_size() {
    let vol = blobs::<u8>([40, 36, 30], [1.0; 3], 255.0);
    let tf = tf(255.0, 0.4);
    let bv = BrickedVolume::from_volume(&vol, 16).unwrap();
    let cls = Classifier::new(&tf, vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    let frame = camera(&vol, [1.0, 0.3, 0.2], false).frame(70, 50);
    let mut images = Vec::new();
    for threads in [1, 2, 5] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        for tile in [1, 7, 16, 64] {
            let params = RenderParams { tile_size: tile, shading: Some(Shading::default()), ..Default::default() };
            images.push(pool.install(|| render(&bv, &vis, &cls, &frame, &params).0));
        }
    }
    assert!(coverage(&images[0]) > 0.05, "coverage {}", coverage(&images[0]));
    for img in &images[1..] {
        assert_eq!(img.pixels, images[0].pixels);
    }
}

#[test]
fn a_crop_box_and_a_clip_plane_match_the_reference_and_keep_culling_exact() {
    let vol = blobs::<u8>([40, 36, 30], [1.0, 1.2, 0.9], 255.0);
    let tf = tf(255.0, 0.5);
    let cam = camera(&vol, [1.0, -0.7, 0.5], false);
    let clips = [
        sortfirst_render::Clip { crop: Some([[0.0, 0.1, 0.0], [0.45, 1.0, 0.9]]), plane: None },
        sortfirst_render::Clip { crop: None, plane: Some([[20.0, 21.0, 13.0], [-1.0, 0.4, 0.2]]) },
        sortfirst_render::Clip {
            crop: Some([[0.0, 0.3, 0.0], [1.0, 1.0, 0.8]]),
            plane: Some([[18.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
        },
    ];
    let full = {
        let s = Setup { ert: 1.0, shading: None, dt: 0.45 };
        fast(&vol, &tf, &cam, 8, &s, true)
    };
    for (n, clip) in clips.iter().enumerate() {
        let bv = BrickedVolume::from_volume(&vol, 8).unwrap();
        let cls = Classifier::new(&tf, vol.value_range(), vol.value_scale(), bv.mapping(), 0.45, vol.min_spacing());
        let frame = cam.frame(64, 48);
        let params = RenderParams { ert_threshold: 1.0, clip: *clip, ..RenderParams::default() };
        let on = render(&bv, &Visibility::classify(&bv, &cls), &cls, &frame, &params).0;
        let off = render(&bv, &Visibility::all(bv.bricks().len()), &cls, &frame, &params).0;
        assert_eq!(on.pixels, off.pixels, "clip {n}: culling changed the image");
        let rp = ReferenceParams {
            sample_distance: 0.45,
            unit_distance: vol.min_spacing(),
            ert_threshold: 1.0,
            shading: None,
            background: [0.0; 3],
            clip: *clip,
        };
        let want = reference::render(&vol, &tf, &frame, &rp);
        common::assert_close(&format!("clip{n}"), &on, &want, 1);
        let removed =
            full.pixels.iter().zip(&on.pixels).filter(|(a, b)| (0..4).any(|c| (a[c] - b[c]).abs() > 0.05)).count();
        assert!(removed > 50, "clip {n} removes part of the picture ({removed} pixels)");
    }
}
