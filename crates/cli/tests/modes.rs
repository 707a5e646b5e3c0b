//! One validated mode per command: a flag that the chosen mode cannot honour is refused with
//! what to do instead, never silently ignored; what a mode can honour, it does (the shadowed
//! renderer's background, every distribution's `animate --stats`).

mod common;
use common::*;

/// Runs `render` on a small volume with `extra`; the exit status and standard error.
fn render(extra: &[&str]) -> (bool, String) {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let out = dir.path().join("x.png");
    let mut args = vec!["render", &vol, "--tf", "cloud", "--size", "40x30", "-o", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    let o = sortfirst().args(&args).output().unwrap();
    (o.status.success(), String::from_utf8_lossy(&o.stderr).into_owned())
}

fn refused(extra: &[&str], says: &[&str]) {
    let (ok, err) = render(extra);
    assert!(!ok, "{extra:?} was accepted");
    for s in says {
        assert!(err.contains(s), "{extra:?}: `{s}` not in: {err}");
    }
}

#[test]
fn flags_a_mode_cannot_honour_are_refused() {
    // One process: flags of units.
    refused(&["--balance", "static"], &["--balance", "--units"]);
    refused(&["--network", "ddr"], &["--network", "--units"]);
    refused(&["--show-partition"], &["--show-partition", "--units"]);
    // Sort-first: sort-last's and shadows' flags.
    refused(&["--units", "2", "--composite", "binary-swap"], &["--composite", "sort-last"]);
    refused(&["--units", "2", "--rle"], &["--rle", "sort-last"]);
    refused(&["--units", "2", "--light", "dir:0,0,-1"], &["--light", "--shadows"]);
    refused(&["--ambient", "0.3"], &["--ambient", "--shadows"]);
    // Sort-last: sort-first's flags.
    refused(&["--units", "2", "--distribution", "sort-last", "--cache", "lru"], &["--cache", "sort-first", "LRU"]);
    refused(&["--units", "2", "--distribution", "sort-last", "--balance", "static"], &["--balance", "sort-first"]);
    refused(&["--units", "2", "--distribution", "sort-last", "--occlusion-culling", "on"], &["--occlusion-culling"]);
    // Shadows: ray casting's and the other distributions' flags.
    refused(&["--shadows", "--shade"], &["--shade", "half-angle slicing"]);
    refused(&["--shadows", "--ert", "0.5"], &["--ert", "--ert 1"]);
    refused(&["--shadows", "--units", "2", "--precache", "2"], &["--precache", "sort-first"]);
    // A budget smaller than one brick: named, with the fix.
    refused(&["--units", "2", "--distribution", "sort-last", "--unit-memory", "1KiB"], &["unit memory", "one brick"]);
    refused(&["--shadows", "--units", "2", "--unit-memory", "1KiB"], &["unit memory", "one brick"]);
    refused(&["--shadows", "--units", "2", "--distribution", "sort-last"], &["--shadows", "sort-last"]);
    refused(&["--shadows", "--piece-weight", "2"], &["--piece-weight", "--units"]);
}

#[test]
fn demo_refuses_sort_last() {
    for extra in [&["--distribution", "sort-last"][..], &["--rle"]] {
        let o = sortfirst()
            .args(["demo", "--dims", "8", "--size", "8x8", "-o", "/nonexistent/demo"])
            .args(extra)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains("demo renders on sort-first units"), "{extra:?}: {err}");
    }
}

#[test]
fn what_a_mode_honours_is_accepted() {
    for extra in [
        &["--shadows", "--ert", "1"][..],
        &["--shadows", "--units", "2", "--piece-weight", "0.5", "--cost-factor", "2"],
        &["--units", "2", "--distribution", "sort-last", "--composite", "binary-swap", "--network", "ddr"],
        &["--units", "2", "--balance", "static", "--cache", "lru", "--unit-memory", "1MiB"],
        // Every distribution's units load their bricks within a budget.
        &["--units", "2", "--distribution", "sort-last", "--unit-memory", "1MiB", "--loader-threads", "0"],
        &["--shadows", "--units", "2", "--unit-memory", "1MiB"],
        &["--ert", "0.9", "--shade", "--background", "0.1,0.2,0.3"],
    ] {
        let (ok, err) = render(extra);
        assert!(ok, "{extra:?}: {err}");
    }
}

#[test]
fn shadowed_frames_show_the_background() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let out = dir.path().join("bg.png");
    let o = out.to_str().unwrap();
    for units in ["1", "3"] {
        let args = ["render", &vol, "--tf", "cloud", "--size", "40x30", "--shadows", "--units", units];
        run_ok(&[&args[..], &["--background", "1,0.5,0", "-o", o]].concat());
        let (w, _, px) = png_pixels(&out);
        // The default view leaves the image's corners outside the volume.
        assert_eq!(px[..3], [255, 128, 0], "{units} unit(s)");
        assert_eq!(px[(w as usize - 1) * 3..w as usize * 3], [255, 128, 0], "{units} unit(s)");
    }
}

#[test]
fn animate_writes_statistics_for_every_distribution() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    for (name, extra, header) in [
        ("sf", &["--units", "2"][..], "frame,unit,x0,y0,width,height,balance_ms"),
        ("sl", &["--units", "2", "--distribution", "sort-last"], "frame,unit,x0,y0,width,height,bricks_held"),
        ("sh", &["--units", "2", "--shadows"], "frame,unit,light_x0"),
    ] {
        let frames = dir.path().join(name);
        let stats = dir.path().join(format!("{name}.csv"));
        let mut args = vec![
            "animate",
            &vol,
            "--tf",
            "cloud",
            "--size",
            "32x24",
            "--orbit",
            "30,3",
            "-o",
            frames.to_str().unwrap(),
        ];
        args.extend_from_slice(&["--stats", stats.to_str().unwrap()]);
        args.extend_from_slice(extra);
        run_ok(&args);
        let csv = std::fs::read_to_string(&stats).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert!(lines[0].starts_with(header), "{name}: {}", lines[0]);
        // A row per unit per frame, each with the header's columns.
        assert_eq!(lines.len(), 1 + 3 * 2, "{name}: {csv}");
        let columns = lines[0].split(',').count();
        assert!(lines[1..].iter().all(|l| l.split(',').count() == columns), "{name}: {csv}");
        assert_eq!(std::fs::read_dir(&frames).unwrap().count(), 3, "{name}");
    }
}
