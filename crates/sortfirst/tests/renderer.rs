//! The facade: every distribution and backend renders the one-process image, a transfer
//! function change classifies the same bricks again, and errors keep their causes.

use sortfirst::volume::generate::{generate, GeneratorKind};
use sortfirst::volume::ScalarType;
use sortfirst::{
    Backend, CompositeMethod, Distribution, Error, Options, Renderer, Report, Shading, Shadows, SortLastOptions,
    TransferFunction, Units,
};
use std::error::Error as _;

fn volume() -> sortfirst::Volume {
    generate(GeneratorKind::SheppLogan, [40, 36, 32], ScalarType::U16).expect("a small phantom")
}

fn tf(name: &str) -> TransferFunction {
    TransferFunction::builtin(name).expect("a built-in preset")
}

fn with(distribution: Distribution, backend: Backend, n: usize) -> Options {
    Options { distribution, units: Units::new(backend, n), ..Options::default() }
}

/// Options without early ray termination: sort-last units stop their partial rays on their
/// own, so only without it do their images match one process's within rounding.
fn no_ert(mut options: Options) -> Options {
    options.params.ert_threshold = 1.0;
    options
}

#[test]
fn every_sort_first_backend_and_unit_count_renders_the_one_process_image() {
    let vol = volume();
    let mut one = Renderer::from_volume(&vol, tf("ct-bone"), Options::default()).unwrap();
    let camera = one.default_camera();
    let want = one.render(&camera, 61, 47).unwrap();
    assert!(want.pixels.chunks(4).any(|p| p[0] > 0), "the image shows the phantom");
    for (backend, n) in [(Backend::Threads, 1), (Backend::Threads, 4), (Backend::Sequential, 5)] {
        let mut options = Options::sort_first(n);
        options.units.backend = backend;
        let got = Renderer::from_volume(&vol, tf("ct-bone"), options).unwrap().render(&camera, 61, 47).unwrap();
        assert_eq!(got, want, "{n} sort-first units on {backend}");
    }
}

#[test]
fn sort_last_renders_the_one_process_image_within_one_step() {
    let vol = volume();
    let mut one = Renderer::from_volume(&vol, tf("ct-skin"), no_ert(Options::default())).unwrap();
    let camera = one.default_camera();
    let want = one.render(&camera, 50, 40).unwrap();
    for method in [CompositeMethod::DirectSend, CompositeMethod::BinarySwap] {
        let sl = Distribution::SortLast(SortLastOptions { method, rle: true }.into());
        let mut r = Renderer::from_volume(&vol, tf("ct-skin"), no_ert(with(sl, Backend::Threads, 3))).unwrap();
        let got = r.render(&camera, 50, 40).unwrap();
        let diff = got.pixels.iter().zip(&want.pixels).map(|(a, b)| a.abs_diff(*b)).max().unwrap();
        assert!(diff <= 1, "{method}: differs by {diff}/255");
        assert!(matches!(r.last_report(), Some(Report::SortLast(rep)) if rep.units.len() == 3));
    }
}

#[test]
fn a_new_transfer_function_reclassifies_the_same_bricks() {
    let vol = volume();
    let mut r = Renderer::from_volume(&vol, tf("ct-bone"), Options::sort_first(2)).unwrap();
    let camera = r.default_camera();
    let bone = r.render(&camera, 40, 30).unwrap();
    let bricks: *const _ = r.prepared().bricked();
    r.set_transfer_function(tf("ct-skin")).unwrap();
    assert!(std::ptr::eq(r.prepared().bricked(), bricks), "the bricks were built again");
    let skin = r.render(&camera, 40, 30).unwrap();
    assert_ne!(skin, bone);
    let fresh = Renderer::from_volume(&vol, tf("ct-skin"), Options::sort_first(2)).unwrap().render(&camera, 40, 30);
    assert_eq!(skin, fresh.unwrap());
}

#[test]
fn shadowed_frames_are_composited_over_the_background() {
    let vol = volume();
    let background = [1.0, 0.5, 0.25];
    let mut options = with(Distribution::Shadows(Shadows::default()), Backend::Threads, 2);
    options.params.background = background;
    let mut r = Renderer::from_volume(&vol, tf("ct-bone"), options).unwrap();
    let camera = r.default_camera();
    let image = r.render(&camera, 48, 36).unwrap();
    // The default view leaves the image's corners outside the volume.
    assert_eq!(image.pixels[..3], [255, 128, 64]);
    assert!(matches!(r.last_report(), Some(Report::Shadows(rep)) if rep.units.len() == 2));
    // Gradient shading is for ray casting: refused, not ignored.
    let mut shaded = r.options().params;
    shaded.shading = Some(Shading::default());
    r.set_params(shaded);
    let err = r.render(&camera, 48, 36).unwrap_err();
    assert!(matches!(err, Error::Unsupported(_)) && err.to_string().contains("shading"), "{err}");
}

#[test]
fn a_wrong_buffer_and_a_missing_file_are_errors_with_their_causes() {
    let vol = volume();
    let mut r = Renderer::from_volume(&vol, tf("ct-bone"), Options::default()).unwrap();
    let camera = r.default_camera();
    let mut small = vec![0u8; 10];
    let err = r.render_into(&camera, 8, 8, &mut small).unwrap_err();
    assert!(err.to_string().contains("256"), "{err}");
    let err = Renderer::open("/nonexistent/head.nii.gz", tf("ct-bone"), Options::default()).err().unwrap();
    assert!(err.to_string().contains("/nonexistent/head.nii.gz"), "{err}");
    assert!(err.source().is_some(), "the cause is kept: {err:?}");
}

#[test]
fn a_store_renders_on_units_as_the_volume_in_memory() {
    let vol = volume();
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("v.zarr");
    sortfirst::store::convert_volume(&vol, &store, 16, Default::default(), &mut |_, _| {}).unwrap();
    let mut from_store = Renderer::open(&store, tf("ct-bone"), Options::default()).unwrap();
    assert!(matches!(from_store.options().distribution, Distribution::SortFirst(_)), "a store renders on units");
    let camera = from_store.default_camera();
    let got = from_store.render(&camera, 45, 33).unwrap();
    let mut options = Options::default();
    options.prepare.brick_size = 16;
    let want = Renderer::from_volume(&vol, tf("ct-bone"), options.clone()).unwrap().render(&camera, 45, 33).unwrap();
    assert_eq!(got, want);
    let want = Renderer::from_volume(&vol, tf("ct-bone"), no_ert(options)).unwrap().render(&camera, 45, 33).unwrap();
    // Sort-last units read the store brick by brick too, within their budgets (the memory
    // limit shared among them), and give the in-memory sort-last image bit for bit.
    let sl = Distribution::SortLast(SortLastOptions { method: CompositeMethod::DirectSend, rle: false }.into());
    let mut streamed = Renderer::open(&store, tf("ct-bone"), no_ert(with(sl.clone(), Backend::Sequential, 2))).unwrap();
    assert!(streamed.prepared().is_store());
    let got = streamed.render(&camera, 45, 33).unwrap();
    let diff = got.pixels.iter().zip(&want.pixels).map(|(a, b)| a.abs_diff(*b)).max().unwrap();
    assert!(diff <= 1, "sort-last from the store differs by {diff}/255");
    let mut options = no_ert(with(sl, Backend::Sequential, 2));
    options.prepare.brick_size = 16;
    let in_memory = Renderer::from_volume(&vol, tf("ct-bone"), options).unwrap().render(&camera, 45, 33).unwrap();
    assert_eq!(got, in_memory, "sort-last from the store equals sort-last from memory");
}

#[test]
fn transfer_functions_from_lists_are_checked_as_files_are() {
    use sortfirst::scene::ColorSpace;
    let ok = TransferFunction::from_points(
        "ramp",
        ColorSpace::Rgb,
        &[0.0, 0.0, 0.0, 0.0, 255.0, 1.0, 1.0, 1.0],
        &[0.0, 0.0, 0.5, 0.0, 255.0, 1.0, 0.5, 0.0],
    );
    assert!(ok.is_ok());
    let err =
        TransferFunction::from_points("bad", ColorSpace::Rgb, &[0.0, 0.0, 0.0], &[0.0, 0.0, 0.5, 0.0]).unwrap_err();
    assert!(err.to_string().contains("RGBPoints"), "{err}");
}

/// The region and bricks loaded of each unit of a sort-first frame.
fn regions_and_loads(r: &Renderer) -> (Vec<[usize; 4]>, usize) {
    let Some(Report::SortFirst(rep)) = r.last_report() else { panic!("a sort-first report") };
    (rep.units.iter().map(|u| u.region).collect(), rep.units.iter().map(|u| u.bricks_loaded).sum())
}

#[test]
fn units_keep_their_partitions_and_caches_from_call_to_call() {
    let vol = volume();
    let camera = Renderer::from_volume(&vol, tf("ct-bone"), Options::default()).unwrap().default_camera();
    let want = Renderer::from_volume(&vol, tf("ct-bone"), Options::default()).unwrap().render(&camera, 64, 48).unwrap();
    // Performance balancing splits by the previous frame's times: the first frame of a run is
    // the uniform split, the next one moves it, also when the next frame is the next call.
    let mut options = with(Distribution::SortFirst(Default::default()), Backend::Sequential, 4);
    if let Distribution::SortFirst(s) = &mut options.distribution {
        s.frame.balancer = sortfirst::Balancer::Performance;
    }
    let mut r = Renderer::from_volume(&vol, tf("ct-bone"), options).unwrap();
    assert_eq!(r.render(&camera, 64, 48).unwrap(), want);
    let (uniform, _) = regions_and_loads(&r);
    assert_eq!(r.render(&camera, 64, 48).unwrap(), want);
    let (balanced, _) = regions_and_loads(&r);
    assert_ne!(balanced, uniform, "the second call balances by the first call's times");
    // Another size starts from the uniform split of that size.
    r.render(&camera, 32, 24).unwrap();
    let mut fresh = Renderer::from_volume(&vol, tf("ct-bone"), r.options().clone()).unwrap();
    fresh.render(&camera, 32, 24).unwrap();
    assert_eq!(regions_and_loads(&r).0, regions_and_loads(&fresh).0);

    // A store's units keep their caches: the same view again loads no brick.
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("v.zarr");
    sortfirst::store::convert_volume(&vol, &store, 16, Default::default(), &mut |_, _| {}).unwrap();
    let mut r =
        Renderer::open(&store, tf("ct-bone"), with(Distribution::SortFirst(Default::default()), Backend::Threads, 3))
            .unwrap();
    let first = r.render(&camera, 45, 33).unwrap();
    let loads = regions_and_loads(&r).1;
    assert!(loads >= 8, "the first frame loads its bricks ({loads})");
    assert_eq!(r.render(&camera, 45, 33).unwrap(), first);
    // (A brick precached ahead during the first call may still arrive during the second.)
    let again = regions_and_loads(&r).1;
    assert!(again * 4 <= loads, "the second call finds them in the units' caches: {again} loads after {loads}");
    // And at another size (a viewer's interactive frames), the units keep their caches too:
    // the uniform split of that size, the image of a fresh renderer, no brick loaded again.
    let small = r.render(&camera, 30, 22).unwrap();
    let (regions, reloads) = regions_and_loads(&r);
    let mut fresh = Renderer::open(&store, tf("ct-bone"), r.options().clone()).unwrap();
    assert_eq!(fresh.render(&camera, 30, 22).unwrap(), small);
    assert_eq!(regions, regions_and_loads(&fresh).0);
    assert!(reloads * 4 <= loads, "another size finds the bricks in the caches: {reloads} loads after {loads}");
    // A new transfer function classifies again, and the units start afresh with it.
    r.set_transfer_function(tf("ct-skin")).unwrap();
    let skin = r.render(&camera, 45, 33).unwrap();
    let mut fresh = Renderer::open(&store, tf("ct-skin"), r.options().clone()).unwrap();
    assert_eq!(skin, fresh.render(&camera, 45, 33).unwrap());
}
