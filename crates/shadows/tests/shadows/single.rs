use crate::common::{blobs, bounds, diff, linear_extinction_tf, prepare, reference, Along};
use sortfirst_render::{render, RenderParams};
use sortfirst_scene::Camera;
use sortfirst_shadows::{render_shadowed, Light, ShadowError, ShadowParams};
use sortfirst_volume::Volume;

const SPACINGS: [f32; 4] = [2.0, 1.0, 0.5, 0.25];

fn params(spacing: f32, light_resolution: usize) -> ShadowParams {
    ShadowParams { slice_spacing: Some(spacing), light_resolution, shadows: true, ..ShadowParams::default() }
}

/// Errors must shrink with the spacing (allowing 5% noise between neighbours) and end below
/// `finest` (max abs channel difference).
fn assert_converges(what: &str, errors: &[(f32, f32)], finest: f32) {
    eprintln!("{what}: (max, mean) abs error for spacings {SPACINGS:?}: {errors:?}");
    for w in errors.windows(2) {
        assert!(w[1].1 <= w[0].1 * 1.05, "{what}: mean error grew {errors:?}");
    }
    let last = errors.last().unwrap();
    assert!(last.0 < finest, "{what}: finest max error {} ≥ {finest}", last.0);
    assert!(errors[0].1 > 2.0 * last.1, "{what}: no convergence {errors:?}");
}

/// (a) Shadows off (transmittance 1, white light, intensity 1, no ambient): the slices are an
/// emission–absorption integral on a tilted lattice, converging to the plain ray-cast image.
#[test]
fn shadows_off_converges_to_the_ray_caster() {
    let vol = blobs(40);
    let tf = linear_extinction_tf(0.6, 255.0, [0.9, 0.4, 0.1]);
    let (bv, cls, vis) = prepare(&vol, &tf, 8, 0.5);
    let (_, cls_fine, _) = prepare(&vol, &tf, 8, 0.05);
    let (lo, hi) = bounds(&bv);
    let frame = Camera::looking_at_box(lo, hi, [0.3, -1.0, 0.4], [0.0, 0.0, 1.0], 30.0).frame(48, 48);
    let rp = RenderParams { ert_threshold: 1.0, shading: None, ..RenderParams::default() };
    let (want, _) = render(&bv, &vis, &cls_fine, &frame, &rp);
    let light = Light::directional([1.0, 0.5, -0.3]);
    let errors: Vec<(f32, f32)> = SPACINGS
        .iter()
        .map(|&s| {
            let p = ShadowParams { shadows: false, ..params(s, 64) };
            let (img, _) = render_shadowed(&bv, &vis, &cls, &frame, &light, &p).unwrap();
            diff(&img, &want)
        })
        .collect();
    assert_converges("shadows off vs ray caster", &errors, 1.5 / 255.0);
}

/// (b) The light at the camera: a point light at the camera position (perspective), or a
/// directional light along the view direction with a parallel camera. The light ray through a
/// sample is then the eye ray, so there is no visible shadow in the sense that the light
/// transmittance at every sample equals its eye transmittance `T(t)`, and the exact image is
/// `∫ T(t)² σ(t) c(t) dt` along each eye ray. Half-angle slicing (here the slices are
/// perpendicular to the view direction) converges to it as the spacing shrinks; the error
/// that remains at the finest spacing is the light buffer's bilinear resolution.
#[test]
fn light_at_the_camera_converges_to_the_squared_transmittance_integral() {
    let vol = blobs(40);
    let tf = linear_extinction_tf(0.5, 255.0, [0.2, 0.5, 0.9]);
    let (bv, cls, vis) = prepare(&vol, &tf, 8, 0.5);
    let (lo, hi) = bounds(&bv);
    let perspective = Camera::looking_at_box(lo, hi, [-0.4, -1.0, 0.3], [0.0, 0.0, 1.0], 30.0);
    let parallel = Camera { parallel_projection: true, parallel_scale: 36.0, ..perspective.clone() };
    for (name, cam) in [("point light at a perspective camera", perspective), ("headlight, parallel camera", parallel)]
    {
        let frame = cam.frame(40, 40);
        let light =
            if cam.parallel_projection { Light::directional(frame.forward.into()) } else { Light::point(cam.position) };
        let want = reference(&vol, &tf, &frame, Along::Eye, 0.02);
        let errors: Vec<(f32, f32)> = SPACINGS
            .iter()
            .map(|&s| {
                let (img, stats) = render_shadowed(&bv, &vis, &cls, &frame, &light, &params(s, 256)).unwrap();
                assert!(!stats.back_to_front);
                diff(&img, &want)
            })
            .collect();
        assert_converges(name, &errors, 2.0 / 255.0);
    }
}

/// (d) The light behind the volume (opposite hemisphere): a directional light travelling
/// towards a parallel camera along its rays. The slices are visited back to front for the eye;
/// the exact image is `∫ T(t) T_behind(t) σ(t) c(t) dt`, `T_behind` the transmittance from the
/// sample to the far side of the volume.
#[test]
fn backlight_converges_to_the_exact_integral() {
    let vol = blobs(40);
    let tf = linear_extinction_tf(0.5, 255.0, [0.9, 0.9, 0.3]);
    let (bv, cls, vis) = prepare(&vol, &tf, 8, 0.5);
    let (lo, hi) = bounds(&bv);
    let cam = Camera {
        parallel_projection: true,
        parallel_scale: 36.0,
        ..Camera::looking_at_box(lo, hi, [0.5, -1.0, 0.2], [0.0, 0.0, 1.0], 30.0)
    };
    let frame = cam.frame(40, 40);
    let light = Light::directional((-frame.forward).into());
    let want = reference(&vol, &tf, &frame, Along::Behind, 0.02);
    let errors: Vec<(f32, f32)> = SPACINGS
        .iter()
        .map(|&s| {
            let (img, stats) = render_shadowed(&bv, &vis, &cls, &frame, &light, &params(s, 256)).unwrap();
            assert!(stats.back_to_front);
            diff(&img, &want)
        })
        .collect();
    assert_converges("backlight", &errors, 2.0 / 255.0);
}

/// A block under a thin slab that covers its left half, f32 values: the slab `1.0` on z-planes
/// 36..=39 for `x ≤ 20`, the block `0.5` on `[6, 42] × [20, 50] × [6, 26]`.
fn slab_and_block() -> Volume {
    let (nx, ny, nz) = (48, 64, 48);
    let data: Vec<f32> = (0..nx * ny * nz)
        .map(|i| {
            let (x, y, z) = (i % nx, (i / nx) % ny, i / (nx * ny));
            if (36..=39).contains(&z) && x <= 20 {
                1.0
            } else if (6..=42).contains(&x) && (20..=50).contains(&y) && (6..=26).contains(&z) {
                0.5
            } else {
                0.0
            }
        })
        .collect();
    Volume::from_vec([nx, ny, nz], [1.0; 3], data).unwrap()
}

/// (c) Analytic shadow: a directional light from above, tilted in y, through a thin
/// homogeneous slab over the left half of a block; a parallel camera looks at the block's side
/// along +y (the eye rays miss the slab). Left and right columns of the block see the same
/// block, so the ratio of their brightness is the slab's transmittance along the light,
/// `exp(−∫σ ds) = exp(−κ · 4 / cos θ)` (extinction `κ · value`; the trilinear profile across
/// the slab integrates to 4 voxels: 3 flat plus two half ramps). In the same hemisphere (light
/// tilted away from the eye) and in the opposite one (tilted towards it).
#[test]
fn slab_shadow_matches_the_closed_form() {
    let vol = slab_and_block();
    let kappa = 0.25;
    let tf = linear_extinction_tf(kappa, 1.0, [1.0; 3]);
    let (bv, cls, vis) = prepare(&vol, &tf, 16, 0.5);
    let cam = Camera {
        position: [24.0, -40.0, 16.0],
        focal_point: [24.0, 24.0, 16.0],
        view_up: [0.0, 0.0, 1.0],
        view_angle: 30.0,
        parallel_projection: true,
        parallel_scale: 26.0,
        mirrored: false,
    };
    // 52 × 52 pixels over 52 world units: pixel x ↔ world x + 1.5, pixel y ↔ 41.5 − world z.
    let frame = cam.frame(52, 52);
    for tilt in [0.3f32, -0.3] {
        let light = Light::directional([0.0, tilt, -1.0]);
        let (img, stats) = render_shadowed(&bv, &vis, &cls, &frame, &light, &params(0.25, 256)).unwrap();
        assert_eq!(stats.back_to_front, tilt < 0.0);
        let cos = 1.0 / (1.0 + tilt as f64 * tilt as f64).sqrt();
        let want = (-kappa * 4.0 / cos).exp();
        let mut ratios = Vec::new();
        for z in 10..=22 {
            for x in 9..=15 {
                let py = (41.5 - z as f32).floor() as usize;
                let shadowed = img.get((x as f32 + 1.5) as usize, py)[0] as f64;
                let lit = img.get(((48 - x) as f32 + 1.5) as usize, py)[0] as f64;
                assert!(lit > 0.05, "lit block pixel too dark: {lit}");
                ratios.push(shadowed / lit);
            }
        }
        let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
        let spread = ratios.iter().map(|r| (r - mean).abs()).fold(0.0, f64::max);
        eprintln!("slab shadow, tilt {tilt}: measured transmittance {mean:.4} (± {spread:.4}), closed form {want:.4}");
        assert!((mean / want - 1.0).abs() < 0.02, "tilt {tilt}: measured {mean}, closed form {want}");
        assert!(spread < 0.01 * want + 1e-3, "tilt {tilt}: ratios vary by {spread}");
    }
}

/// The view is refused when the slicing cannot order it; bad parameters are errors.
#[test]
fn unusable_views_and_parameters_are_errors() {
    let vol = blobs(16);
    let tf = linear_extinction_tf(0.5, 255.0, [1.0; 3]);
    let (bv, cls, vis) = prepare(&vol, &tf, 8, 0.5);
    let (lo, hi) = bounds(&bv);
    let cam = Camera::looking_at_box(lo, hi, [0.0, -1.0, 0.0], [0.0, 0.0, 1.0], 30.0);
    let frame = cam.frame(8, 8);
    let ok = ShadowParams::default();
    let inside = Light::point([7.0, 7.0, 7.0]);
    assert!(matches!(render_shadowed(&bv, &vis, &cls, &frame, &inside, &ok), Err(ShadowError::Geometry(_))));
    let inside_cam = Camera { position: [7.0, 7.0, 7.0], ..cam.clone() }.frame(8, 8);
    let light = Light::directional([0.0, 1.0, 0.0]);
    assert!(matches!(render_shadowed(&bv, &vis, &cls, &inside_cam, &light, &ok), Err(ShadowError::Geometry(_))));
    for p in [
        ShadowParams { slice_spacing: Some(0.0), ..ok },
        ShadowParams { slice_spacing: Some(1e-9), ..ok },
        ShadowParams { light_resolution: 0, ..ok },
    ] {
        assert!(matches!(render_shadowed(&bv, &vis, &cls, &frame, &light, &p), Err(ShadowError::BadParams { .. })));
    }
}
