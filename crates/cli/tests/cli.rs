//! The command-line tool end to end: generate, info, render on one and on several units,
//! animate, and clear errors for bad input.

mod common;
use common::*;
use std::path::Path;

#[test]
fn render_on_units_equals_the_plain_render() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let one = dir.path().join("one.png");
    run_ok(&["render", &vol, "--tf", "cloud", "--size", "96x80", "--shade", "-o", one.to_str().unwrap()]);
    let (w, h, want) = png_pixels(&one);
    assert_eq!((w, h), (96, 80));
    assert!(want.iter().any(|&c| c > 0), "the image shows the volume");
    for (backend, balance, n) in
        [("threads", "cost", "3"), ("sequential", "performance", "5"), ("threads", "static", "8")]
    {
        let p = dir.path().join(format!("{backend}-{balance}-{n}.png"));
        let stdout = run_ok(&[
            "render",
            &vol,
            "--tf",
            "cloud",
            "--size",
            "96x80",
            "--shade",
            "-o",
            p.to_str().unwrap(),
            "--units",
            n,
            "--cluster",
            backend,
            "--balance",
            balance,
        ]);
        assert!(stdout.contains("modelled on gigabit"), "the per-unit table is printed:\n{stdout}");
        assert_eq!(png_pixels(&p).2, want, "{backend} {balance} {n} units");
    }
}

#[test]
fn a_brick_store_renders_within_a_unit_budget_as_the_volume_in_memory() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let store = dir.path().join("shells.zarr");
    run_ok(&["convert", &vol, "-o", store.to_str().unwrap(), "--brick-size", "8"]);
    let one = dir.path().join("one.png");
    run_ok(&["render", &vol, "--tf", "cloud", "--size", "80x64", "--brick-size", "8", "-o", one.to_str().unwrap()]);
    let want = png_pixels(&one).2;
    // A store on one and on three units; a volume in memory through a budget of a few bricks
    // (streamed), with occlusion culling, on LRU.
    let runs: [(&str, &[&str]); 3] = [
        (store.to_str().unwrap(), &["--unit-memory", "16KiB"]),
        (store.to_str().unwrap(), &["--units", "3", "--unit-memory", "64KiB", "--occlusion-culling", "on"]),
        (
            &vol,
            &["--units", "2", "--unit-memory", "12KiB", "--cache", "lru", "--occlusion-culling", "on", "--chunks", "3"],
        ),
    ];
    for (i, (input, extra)) in runs.iter().enumerate() {
        let p = dir.path().join(format!("run{i}.png"));
        let mut args =
            vec!["render", input, "--tf", "cloud", "--size", "80x64", "--brick-size", "8", "-o", p.to_str().unwrap()];
        args.extend_from_slice(extra);
        let stdout = run_ok(&args);
        assert!(stdout.contains("high water"), "the cache is reported:\n{stdout}");
        assert_eq!(png_pixels(&p).2, want, "run {i}: {extra:?}");
        if i == 2 {
            assert!(stdout.contains("STREAMED"), "a 12 KiB budget streams the frame:\n{stdout}");
        }
    }
    // A budget smaller than a brick is refused with the sizes.
    let out = sortfirst()
        .args(["render", store.to_str().unwrap(), "--tf", "cloud", "--unit-memory", "100B", "-o", "x.png"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("smaller than one brick"), "{err}");
}

/// The largest per-channel difference of two equal-sized images.
fn max_diff(a: &[u8], b: &[u8]) -> u8 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| x.abs_diff(*y)).max().unwrap_or(0)
}

#[test]
fn sort_last_and_shadowed_units_match_their_single_process_images() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let png = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let base = ["render", &vol, "--tf", "cloud", "--size", "72x60", "--ert", "1"];
    let run = |out: &str, extra: &[&str]| {
        let mut args = base.to_vec();
        args.extend_from_slice(&["-o", out]);
        args.extend_from_slice(extra);
        run_ok(&args)
    };
    run(&png("one.png"), &[]);
    let want = png_pixels(Path::new(&png("one.png"))).2;
    for extra in [
        &["--distribution", "sort-last", "--units", "3"][..],
        &[
            "--distribution",
            "sort-last",
            "--units",
            "5",
            "--composite",
            "binary-swap",
            "--rle",
            "--cluster",
            "sequential",
        ],
    ] {
        let stdout = run(&png("sl.png"), extra);
        assert!(stdout.contains("sort-last (") && stdout.contains("modelled on gigabit"), "{stdout}");
        // Compositing adds the units' partial rays in another order of floating-point sums.
        assert!(max_diff(&png_pixels(Path::new(&png("sl.png"))).2, &want) <= 1, "{extra:?}");
    }
    // The same from a brick store, which these renderers read whole.
    let store = dir.path().join("v.zarr");
    run_ok(&["convert", &vol, "-o", store.to_str().unwrap()]);
    let from_store = |out: &str, extra: &[&str]| {
        let mut args =
            vec!["render", store.to_str().unwrap(), "--tf", "cloud", "--size", "72x60", "--ert", "1", "-o", out];
        args.extend_from_slice(extra);
        run_ok(&args)
    };
    from_store(&png("sl-store.png"), &["--distribution", "sort-last", "--units", "3"]);
    run(&png("sl3.png"), &["--distribution", "sort-last", "--units", "3"]);
    assert_eq!(png_pixels(Path::new(&png("sl-store.png"))).2, png_pixels(Path::new(&png("sl3.png"))).2);
    from_store(&png("sh-store.png"), &["--shadows", "--light", "dir:0.3,-1,-0.4"]);
    run(&png("sh1.png"), &["--shadows", "--light", "dir:0.3,-1,-0.4"]);
    assert_eq!(png_pixels(Path::new(&png("sh-store.png"))).2, png_pixels(Path::new(&png("sh1.png"))).2);
    let stdout = run(&png("sh3.png"), &["--shadows", "--light", "dir:0.3,-1,-0.4", "--units", "3"]);
    assert!(stdout.contains("slices"), "{stdout}");
    let (one, three) = (png_pixels(Path::new(&png("sh1.png"))).2, png_pixels(Path::new(&png("sh3.png"))).2);
    assert!(max_diff(&one, &three) <= 1, "3 shadowed units differ from 1");
    assert!(max_diff(&one, &want) > 1, "shadows change the image");
    let bad = sortfirst()
        .args(["render", &vol, "--tf", "cloud", "--shadows", "--light", "up:1,2", "-o", "x.png"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && err.contains("dir:X,Y,Z"), "{err}");
}

#[test]
fn info_reports_dims_and_bricks() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let out = run_ok(&["info", &vol, "--tf", "cloud", "--brick-size", "16"]);
    assert!(out.contains("40 x 36 x 32"), "{out}");
    assert!(out.contains("non-empty:"), "{out}");
}

#[test]
fn animate_writes_frames_and_one_csv_row_per_unit_per_frame() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let frames = dir.path().join("frames");
    let csv = dir.path().join("stats.csv");
    run_ok(&[
        "animate",
        &vol,
        "--tf",
        "cloud",
        "--orbit",
        "10,6",
        "--skip",
        "2",
        "--units",
        "3",
        "--size",
        "64x48",
        "-o",
        frames.to_str().unwrap(),
        "--stats",
        csv.to_str().unwrap(),
    ]);
    assert_eq!(std::fs::read_dir(&frames).unwrap().count(), 3);
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 1 + 3 * 3, "{text}");
}

#[test]
fn bad_input_gives_a_clear_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("bad.raw");
    std::fs::write(&raw, [0u8; 10]).unwrap();
    std::fs::write(dir.path().join("bad.raw.json"), r#"{"dims":[4,4,4],"dtype":"u8"}"#).unwrap();
    let cases: [(&[&str], &str); 4] = [
        (&["info", raw.to_str().unwrap()], "truncated"),
        (&["render", raw.to_str().unwrap(), "--tf", "no-such-tf", "-o", "x.png"], "built-in"),
        (&["generate", "cloud", "--dims", "0,4,4", "-o", "x.raw"], "at least 1"),
        (&["render", raw.to_str().unwrap(), "--tf", "cloud", "--size", "10", "-o", "x.png"], "WIDTHxHEIGHT"),
    ];
    for (args, needle) in cases {
        let out = sortfirst().args(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} must fail");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
        assert!(err.to_lowercase().contains(&needle.to_lowercase()), "{args:?}: `{needle}` not in: {err}");
    }
}

/// The "non-empty:" line's "N of M bricks".
fn nonempty_counts(info: &str) -> String {
    let line =
        info.lines().find(|l| l.starts_with("non-empty:")).unwrap_or_else(|| panic!("no non-empty line:\n{info}"));
    line.split(" bricks").next().unwrap().trim_start_matches("non-empty:").trim().to_string()
}

/// `info`, `path` and `convert` take a store as `render` does (they said "Is a directory").
#[test]
fn info_path_and_convert_accept_a_store() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    run_ok(&["convert", &vol, "-o", &p("s.zarr"), "--brick-size", "8"]);

    let info = run_ok(&["info", &p("s.zarr"), "--tf", "cloud"]);
    assert!(info.contains("40 x 36 x 32") && info.contains("brick store, format 4"), "{info}");
    assert!(info.contains("levels:      4 (OME-Zarr v0.5 multiscale; coarser: 20x18x16, 10x9x8, 5x5x4)"), "{info}");
    assert!(info.contains("(5 x 5 x 4) of 8 cells"), "{info}");
    let of_file = run_ok(&["info", &vol, "--tf", "cloud", "--brick-size", "8"]);
    assert_eq!(nonempty_counts(&info), nonempty_counts(&of_file), "the masks cull as the bricked file does");
    let verified = run_ok(&["info", &p("s.zarr"), "--verify"]);
    assert!(verified.contains("verified:    100 bricks"), "{verified}");
    let out = sortfirst().args(["info", &p("s.zarr"), "--brick-size", "16"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("fixed at 8 cells"), "{err}");

    run_ok(&["path", &p("s.zarr"), "--orbit", "10,4", "-o", &p("from-store.json")]);
    run_ok(&["path", &vol, "--orbit", "10,4", "-o", &p("from-file.json")]);
    assert_eq!(std::fs::read(p("from-store.json")).unwrap(), std::fs::read(p("from-file.json")).unwrap());

    // Rebricked, then back to a volume file: the same samples render the same image.
    run_ok(&["convert", &p("s.zarr"), "-o", &p("t.zarr"), "--brick-size", "16", "--codec", "none"]);
    assert!(run_ok(&["info", &p("t.zarr")]).contains("of 16 cells"));
    run_ok(&["convert", &p("t.zarr"), "-o", &p("back.nrrd")]);
    let render = |input: &str, png: &str| {
        run_ok(&["render", input, "--tf", "cloud", "--size", "48x40", "-o", &p(png)]);
        png_pixels(Path::new(&p(png))).2
    };
    assert_eq!(render(&p("back.nrrd"), "back.png"), render(&vol, "vol.png"));
    let out = sortfirst().args(["convert", &p("s.zarr"), "-o", &p("x.nii"), "--brick-size", "8"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--brick-size applies to a store output"), "{err}");
}

/// Zeroed masks in level 0's zarr.json rendered a black image with exit 0; now the store is refused
/// with the field and the fix.
#[test]
fn a_store_with_zeroed_masks_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let store = dir.path().join("z.zarr");
    run_ok(&["convert", &vol, "-o", store.to_str().unwrap(), "--brick-size", "8"]);
    let file = store.join("0/zarr.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    for m in v["attributes"]["sortfirst"]["bricks"]["bins"].as_array_mut().unwrap() {
        *m = serde_json::json!("0".repeat(64));
    }
    std::fs::write(&file, serde_json::to_string(&v).unwrap()).unwrap();
    let png = dir.path().join("z.png");
    let out = sortfirst()
        .args(["render", store.to_str().unwrap(), "--tf", "cloud", "--size", "48x40", "-o", png.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a store with zeroed masks rendered:\n{err}");
    assert!(err.contains("sortfirst.bricks.bins[0]") && err.contains("re-run `sortfirst convert`"), "{err}");
    assert!(!png.exists());
}

/// `convert` removes the temporary directory a killed convert to the same destination left,
/// when its process is gone, and prints it.
#[test]
fn convert_removes_and_prints_stale_partials() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length.
    assert_eq!(unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) }, 0);
    let host = String::from_utf8_lossy(&buf[..buf.iter().position(|&b| b == 0).unwrap()]).into_owned();
    let pid_max: u64 = std::fs::read_to_string("/proc/sys/kernel/pid_max").unwrap().trim().parse().unwrap();
    let stale = dir.path().join(format!(".v.zarr.partial-{host}-{}-0", pid_max + 1));
    std::fs::create_dir_all(stale.join("c/0/0")).unwrap();
    let out = run_ok(&["convert", &vol, "-o", dir.path().join("v.zarr").to_str().unwrap()]);
    assert!(out.contains(&format!("removed stale partial store {}", stale.display())), "{out}");
    assert!(!stale.exists());
}

#[test]
fn a_4d_file_renders_the_volume_that_time_picks() {
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    run_ok(&["generate", "shells", "--dims", "24,20,16", "-o", &path("a.nii")]);
    run_ok(&["generate", "shepp-logan", "--dims", "24,20,16", "-o", &path("b.nii")]);
    // The series [a, b]: a's header with dim[0] = 4 and dim[4] = 2, then both volumes' samples.
    let mut series = std::fs::read(path("a.nii")).unwrap();
    series[40..42].copy_from_slice(&4i16.to_le_bytes());
    series[48..50].copy_from_slice(&2i16.to_le_bytes());
    series.extend_from_slice(&std::fs::read(path("b.nii")).unwrap()[352..]);
    std::fs::write(path("ab.nii"), series).unwrap();

    let info = run_ok(&["info", &path("ab.nii"), "--time", "1"]);
    assert!(info.contains("series:      2 volumes along time; this is volume 1"), "{info}");
    let render = |input: &str, extra: &[&str], out: &str| {
        let mut args = vec!["render", input, "--tf", "grey-ramp", "--size", "48x40", "-o", out];
        args.extend_from_slice(extra);
        run_ok(&args);
        png_pixels(Path::new(out)).2
    };
    let b = render(&path("b.nii"), &[], &path("b.png"));
    assert_eq!(render(&path("ab.nii"), &["--time", "1"], &path("ab1.png")), b);
    let a = render(&path("a.nii"), &[], &path("a.png"));
    assert_ne!(a, b);
    run_ok(&["convert", &path("ab.nii"), "--time", "0", "-o", &path("a0.nrrd")]);
    assert_eq!(render(&path("a0.nrrd"), &[], &path("a0.png")), a);

    let out =
        sortfirst().args(["render", &path("ab.nii"), "--tf", "grey-ramp", "-o", &path("x.png")]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("a 4-D series of 2 volumes; pick one (--time T"), "{err}");
    let out = sortfirst().args(["info", &path("ab.nii"), "--time", "2"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("volume 2 asked for; the file holds 2"), "{err}");
}

#[test]
fn a_mirrored_nrrd_renders_the_world_by_default_and_its_grid_with_space_index() {
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    run_ok(&["generate", "shepp-logan", "--dims", "24,20,16", "-o", &path("grid.nrrd")]);
    // The same samples declared as an LPS scan: x and y point left and posterior, so the
    // world (RAS) sees them mirrored in x and y.
    let raw = std::fs::read(path("grid.nrrd")).unwrap();
    let end = raw.windows(2).position(|w| w == b"\n\n").unwrap() + 2;
    let text = String::from_utf8_lossy(&raw[..end]).to_string();
    assert!(text.contains("space directions"), "{text}");
    let lps: String =
        text.lines().filter(|l| !l.starts_with("space")).map(|l| format!("{l}\n")).collect::<String>().replace(
            "\n\n",
            "\nspace: left-posterior-superior\nspace directions: (1,0,0) (0,1,0) (0,0,1)\nspace origin: (0,0,0)\n\n",
        );
    let mut file = lps.into_bytes();
    file.extend_from_slice(&raw[end..]);
    std::fs::write(path("lps.nrrd"), file).unwrap();

    let info = run_ok(&["info", &path("lps.nrrd")]);
    assert!(info.contains("orientation: LPS"), "{info}");
    assert!(run_ok(&["info", &path("grid.nrrd")]).contains("orientation: none in the file"));
    let render = |input: &str, extra: &[&str], out: &str| {
        let mut args = vec!["render", input, "--tf", "grey-ramp", "--size", "48x40", "-o", out];
        args.extend_from_slice(extra);
        run_ok(&args);
        png_pixels(Path::new(out)).2
    };
    let grid = render(&path("grid.nrrd"), &[], &path("grid.png"));
    assert_eq!(
        render(&path("lps.nrrd"), &["--space", "index"], &path("index.png")),
        grid,
        "index space: today's image"
    );
    let world = render(&path("lps.nrrd"), &[], &path("world.png"));
    assert!(max_diff(&world, &grid) > 40, "world space shows the volume mirrored in x and y");
    // A path written in world space (`sortfirst path`) looks at the world box.
    run_ok(&["path", &path("lps.nrrd"), "--orbit", "10,2", "-o", &path("p.json")]);
    let p = std::fs::read_to_string(path("p.json")).unwrap();
    assert!(p.contains("-11.5") || p.contains("-9.5"), "the focal point is the world box's centre: {p:.300}");
}

#[test]
fn a_crop_box_and_a_clip_plane_render_the_same_on_units_and_cut_shadowed_frames() {
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    run_ok(&["generate", "shepp-logan", "--dims", "32,30,28", "-o", &path("v.nrrd")]);
    let vol = path("v.nrrd");
    let render = |extra: &[&str], out: &str| {
        let mut args = vec!["render", vol.as_str(), "--tf", "ct-bone", "--size", "56x44", "-o", out];
        args.extend_from_slice(extra);
        run_ok(&args);
        png_pixels(Path::new(out)).2
    };
    let clip = ["--crop", "0,0.6,0.1,1,0,1", "--clip-plane", "15,14,13,0.2,-1,0.3"];
    let one = render(&clip, &path("one.png"));
    assert_ne!(one, render(&[], &path("plain.png")), "the clip cuts the picture");
    let units: Vec<&str> = clip.iter().copied().chain(["--units", "3"]).collect();
    assert_eq!(render(&units, &path("three.png")), one, "3 sort-first units");
    // Shadowed frames cut the same way: the cut shows, and 2 units render it as one does.
    let shadowed = |extra: &[&str], out: &str| {
        let args: Vec<&str> = ["--shadows", "--ert", "1"].into_iter().chain(extra.iter().copied()).collect();
        render(&args, out)
    };
    let shadow_one = shadowed(&clip, &path("s-one.png"));
    assert_ne!(shadow_one, shadowed(&[], &path("s-plain.png")), "the clip cuts the shadowed picture");
    let two: Vec<&str> = clip.iter().copied().chain(["--units", "2"]).collect();
    let shadow_two = shadowed(&two, &path("s-two.png"));
    let most = shadow_two.iter().zip(&shadow_one).map(|(a, b)| a.abs_diff(*b)).max().unwrap();
    assert!(most <= 1, "2 shadowed units differ from one by {most}/255");
    let out = sortfirst()
        .args(["render", &path("v.nrrd"), "--tf", "ct-bone", "--crop", "0.5,0.4,0,1,0,1", "-o", &path("b.png")])
        .output()
        .unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("low < high"));
}
