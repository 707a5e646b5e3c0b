use crate::common::{blobs, bounds, linear_extinction_tf, prepare};
use sortfirst_comm::{run_sequential, run_threads, CommError, Communicator};
use sortfirst_render::{Classifier, Clip, Visibility};
use sortfirst_scene::camera::CameraFrame;
use sortfirst_scene::Camera;
use sortfirst_shadows::{
    light_costs, render_shadowed, render_shadowed_unit, HybridParams, Light, ShadowError, ShadowParams, SliceGeometry,
    UnitFrame,
};
use sortfirst_volume::BrickedVolume;

/// The blobs bricked by 8 and classified for a linear extinction, seen from the front right.
struct Blobs {
    bv: BrickedVolume,
    cls: Classifier,
    vis: Visibility,
    frame: CameraFrame,
    lo: [f32; 3],
    hi: [f32; 3],
}

fn blobs_scene() -> Blobs {
    let vol = blobs(40);
    let tf = linear_extinction_tf(0.7, 255.0, [0.9, 0.3, 0.2]);
    let (bv, cls, vis) = prepare(&vol, &tf, 8, 0.5);
    let (lo, hi) = bounds(&bv);
    let cam = Camera::looking_at_box(lo, hi, [0.4, -1.0, 0.5], [0.0, 0.0, 1.0], 30.0);
    Blobs { bv, cls, vis, frame: cam.frame(48, 40), lo, hi }
}

/// The N-unit image equals the one-unit image within 1/255 per channel, for N in
/// {1, 2, 3, 4, 5, 8}, on both in-process backends, for a light in the same hemisphere
/// (directional) and in the opposite one (a point light behind the volume), with and without
/// the per-piece cost term. Every eye sample of the one-unit image is taken by exactly one
/// unit (the eye sample counts add up), and the units' pieces cover the non-empty bricks.
#[test]
fn n_units_equal_one_unit() {
    let Blobs { bv, cls, vis, frame, .. } = blobs_scene();
    let params =
        ShadowParams { slice_spacing: Some(0.75), light_resolution: 64, shadows: true, ..ShadowParams::default() };
    let lights = [Light::directional([0.6, 0.7, -0.4]), Light::point([-20.0, 110.0, 60.0])];
    for (li, light) in lights.iter().enumerate() {
        let (want, one) = render_shadowed(&bv, &vis, &cls, &frame, light, &params).unwrap();
        assert_eq!(one.back_to_front, li == 1);
        for n in [1usize, 2, 3, 4, 5, 8] {
            for (backend, piece_weight) in [("threads", 0.0f32), ("sequential", 40.0)] {
                let hybrid = HybridParams { piece_weight, ..HybridParams::default() };
                let unit = |comm: &dyn Communicator| {
                    render_shadowed_unit(comm, &bv, &vis, &cls, &frame, light, &params, &hybrid)
                };
                let outcomes = if backend == "threads" { run_threads(n, unit) } else { run_sequential(n, unit) };
                let frames: Vec<UnitFrame> = outcomes.into_iter().map(|o| o.result.unwrap()).collect();
                let got = frames[0].image.as_ref().expect("the image at rank 0");
                assert!(frames[1..].iter().all(|f| f.image.is_none()));
                let d = got.max_diff_8bit(&want);
                assert!(d <= 1, "light {li}, {n} units on {backend}: differs by {d}/255");
                let samples: u64 = frames.iter().map(|f| f.stats.slicing.eye_samples).sum();
                assert_eq!(samples, one.eye_samples, "light {li}, {n} units: eye samples");
                let pieces: usize = frames.iter().map(|f| f.stats.pieces).sum();
                // Every non-empty brick lies in the light frustum, so in some unit's piece set.
                assert!(pieces >= vis.n_nonempty(), "pieces {pieces} of {} bricks", vis.n_nonempty());
                if n > 1 {
                    assert!(frames.iter().all(|f| f.stats.composite_bytes_sent > 0));
                }
                eprintln!(
                    "light {li}, {n} units ({backend}, piece weight {piece_weight}): {d}/255; pieces {:?}, \
                     render ms {:?}, composite KiB sent {:?}",
                    frames.iter().map(|f| f.stats.pieces).collect::<Vec<_>>(),
                    frames.iter().map(|f| f.stats.render_ms.round()).collect::<Vec<_>>(),
                    frames.iter().map(|f| f.stats.composite_bytes_sent / 1024).collect::<Vec<_>>(),
                );
            }
        }
    }
}

/// The per-piece term adds `piece_weight` per brick crossed by some cell ray, in total.
#[test]
fn piece_term_adds_the_weight_once_per_brick() {
    let vol = blobs(32);
    let tf = linear_extinction_tf(0.7, 255.0, [1.0; 3]);
    let (bv, cls, vis) = prepare(&vol, &tf, 8, 0.5);
    let (lo, hi) = bounds(&bv);
    let frame = Camera::looking_at_box(lo, hi, [0.0, -1.0, 0.2], [0.0, 0.0, 1.0], 30.0).frame(16, 16);
    let params = ShadowParams { light_resolution: 96, ..ShadowParams::default() };
    let geom = SliceGeometry::new(&bv, &cls, &frame, &Light::directional([0.2, 0.3, -1.0]), &params).unwrap();
    let total = |w: f32| {
        let g = light_costs(&bv, &vis, &geom, &HybridParams { piece_weight: w, ..HybridParams::default() }).unwrap();
        g.cells().iter().map(|&c| c as f64).sum::<f64>()
    };
    let added = (total(10.0) - total(0.0)) / 10.0;
    let n = vis.n_nonempty() as f64;
    // Directional light over a tight frame at 4 texels per cell: every non-empty brick is
    // crossed by some cell ray.
    assert!((added - n).abs() < 1e-2 * n, "added {added} pieces, {n} non-empty bricks");
    let bad = HybridParams { piece_weight: f32::NAN, ..HybridParams::default() };
    assert!(matches!(light_costs(&bv, &vis, &geom, &bad), Err(ShadowError::BadParams { .. })));
}

/// A unit failing (here: garbage instead of a compositing message) fails the frame on every
/// unit with an error, never a panic or a hang.
#[test]
fn a_bad_peer_is_an_error() {
    let vol = blobs(24);
    let tf = linear_extinction_tf(0.7, 255.0, [1.0; 3]);
    let (bv, cls, vis) = prepare(&vol, &tf, 8, 0.5);
    let (lo, hi) = bounds(&bv);
    let frame = Camera::looking_at_box(lo, hi, [0.0, -1.0, 0.2], [0.0, 0.0, 1.0], 30.0).frame(16, 16);
    let params =
        ShadowParams { light_resolution: 32, slice_spacing: Some(1.0), shadows: true, ..ShadowParams::default() };
    let light = Light::directional([0.2, 0.3, -1.0]);
    let outcomes = run_threads(2, |comm: &dyn Communicator| -> Result<(), ShadowError> {
        if comm.rank() == 1 {
            // Rank 1 sends nonsense on every tag rank 0 may wait on, then leaves.
            for tag in [0x5348_0001, 0x5348_0002] {
                comm.send(0, tag, &[1, 2, 3])?;
            }
            return Err(ShadowError::Comm(CommError::Backend("rank 1 gives up".into())));
        }
        render_shadowed_unit(comm, &bv, &vis, &cls, &frame, &light, &params, &HybridParams::default()).map(|_| ())
    });
    assert!(outcomes.iter().all(|o| o.result.is_err()));
}

/// A crop box and a clip plane cut the volume for the eye and the light alike (what lies
/// outside neither shows nor casts a shadow): they change the image, N units equal one unit
/// with them (within 1/255, every eye sample taken once), and a plane that cuts nothing leaves
/// the image as it is, bit for bit.
#[test]
fn crop_and_clip_cut_the_shadowed_volume_on_any_units() {
    let Blobs { bv, cls, vis, frame, lo, hi } = blobs_scene();
    let light = Light::directional([0.6, 0.7, -0.4]);
    let params = ShadowParams { slice_spacing: Some(0.75), light_resolution: 64, ..ShadowParams::default() };
    let (plain, _) = render_shadowed(&bv, &vis, &cls, &frame, &light, &params).unwrap();
    let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, (lo[2] + hi[2]) / 2.0];
    let clip = Clip { crop: Some([[0.0, 0.1, 0.0], [0.7, 1.0, 1.0]]), plane: Some([centre, [0.2, 0.3, 1.0]]) };
    let cut_params = ShadowParams { clip, ..params };
    let (cut, one) = render_shadowed(&bv, &vis, &cls, &frame, &light, &cut_params).unwrap();
    assert!(cut.max_diff_8bit(&plain) > 20, "the cut shows");
    let behind = [lo[0] - 1e3, lo[1] - 1e3, lo[2] - 1e3];
    let nothing = ShadowParams { clip: Clip { crop: None, plane: Some([behind, [1.0, 1.0, 1.0]]) }, ..params };
    let (uncut, _) = render_shadowed(&bv, &vis, &cls, &frame, &light, &nothing).unwrap();
    assert_eq!(uncut.pixels, plain.pixels, "a plane behind the volume cuts nothing");
    for n in [2usize, 3, 5] {
        let unit = |comm: &dyn Communicator| {
            render_shadowed_unit(comm, &bv, &vis, &cls, &frame, &light, &cut_params, &HybridParams::default())
        };
        let frames: Vec<UnitFrame> = run_threads(n, unit).into_iter().map(|o| o.result.unwrap()).collect();
        let d = frames[0].image.as_ref().unwrap().max_diff_8bit(&cut);
        assert!(d <= 1, "{n} units: differ by {d}/255");
        let samples: u64 = frames.iter().map(|f| f.stats.slicing.eye_samples).sum();
        assert_eq!(samples, one.eye_samples, "{n} units: eye samples");
    }
}
