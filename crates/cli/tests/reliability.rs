//! Bad, absurd and hostile input from the command line: nothing the user has is lost, nothing
//! hangs, aborts or exits 0 with a wrong result, and every refusal names its cause and fix.
//! (docs/reliability.md lists the classes of input and what each gets.)

mod common;

use common::{run_ok, small_volume, sortfirst};
use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

/// Runs `args` (with `env`), asserting it fails quickly with an error containing every one of
/// `needles` (case-insensitive), without a panic or an abort.
fn refused_with(env: &[(&str, &str)], args: &[&str], needles: &[&str]) -> String {
    let start = Instant::now();
    let out = sortfirst().args(args).envs(env.iter().copied()).output().expect("run sortfirst");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    // 1: refused by the tool; 2: by the flag parser. Never killed by a signal or an abort.
    assert!(matches!(out.status.code(), Some(1 | 2)), "{args:?} must fail with status 1 or 2: {:?}\n{err}", out.status);
    assert!(!err.contains("panicked"), "{args:?} panicked:\n{err}");
    for n in needles {
        assert!(err.to_lowercase().contains(&n.to_lowercase()), "{args:?}: `{n}` not in:\n{err}");
    }
    assert!(start.elapsed() < Duration::from_secs(30), "{args:?} took {:?} to refuse", start.elapsed());
    err
}

fn refused(args: &[&str], needles: &[&str]) -> String {
    refused_with(&[], args, needles)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn mkfifo(path: &Path) {
    let c = std::ffi::CString::new(s(path)).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0, "mkfifo {}", path.display());
}

/// The entries of `dir` whose names start with a dot (temporaries), recursively.
fn temporaries(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if e.file_name().to_string_lossy().starts_with('.') {
            found.push(p.clone());
        }
        if p.is_dir() {
            found.extend(temporaries(&p));
        }
    }
    found
}

const RENDER_SMALL: [&str; 4] = ["--tf", "grey-ramp", "--size", "48x40"];

// ---- data loss ------------------------------------------------------------------------------

#[test]
fn an_output_fifo_is_written_in_place_and_stays_a_fifo() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let fifo = dir.path().join("out.fifo");
    mkfifo(&fifo);
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read(fifo).unwrap())
    };
    let mut args = vec!["render", &vol];
    args.extend(RENDER_SMALL);
    args.extend(["-o", s(&fifo)]);
    run_ok(&args);
    let bytes = reader.join().unwrap();
    assert!(bytes.starts_with(b"\x89PNG"), "the reader got a PNG through the FIFO");
    assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo(), "still a FIFO");
    assert!(temporaries(dir.path()).is_empty(), "no temporary left: {:?}", temporaries(dir.path()));
}

#[test]
fn a_character_device_is_written_in_place() {
    // /dev/null and /dev/full are only opened for writing (the rule keeps them devices; without
    // it the PNG was renamed over them, as root).
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let mut args = vec!["render", &vol];
    args.extend(RENDER_SMALL);
    args.extend(["-o", "/dev/null", "--stats", "/dev/stderr"]);
    let out = sortfirst().args(&args).output().unwrap();
    common::assert_ok(&out, &args);
    assert!(std::fs::metadata("/dev/null").unwrap().file_type().is_char_device());
    assert!(String::from_utf8_lossy(&out.stderr).contains("\"render_ms\""), "the stats went to /dev/stderr");
    // A device that refuses the bytes is an error, and stays the device.
    let mut args = vec!["render", &vol];
    args.extend(RENDER_SMALL);
    args.extend(["-o", "/dev/full"]);
    refused(&args, &["/dev/full", "no space left"]);
    assert!(std::fs::metadata("/dev/full").unwrap().file_type().is_char_device());
}

#[test]
fn dash_writes_the_image_to_standard_output_and_the_messages_to_standard_error() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let mut args = vec!["render", &vol];
    args.extend(RENDER_SMALL);
    args.extend(["-o", "-"]);
    let out = sortfirst().args(&args).output().unwrap();
    common::assert_ok(&out, &args);
    assert!(out.stdout.starts_with(b"\x89PNG"), "stdout holds the PNG and nothing before it");
    let file = dir.path().join("same.png");
    std::fs::write(&file, &out.stdout).unwrap();
    let (w, h, _) = common::png_pixels(&file);
    assert_eq!((w, h), (48, 40));
    assert!(String::from_utf8_lossy(&out.stderr).contains("wrote -"), "the messages went to stderr");
}

#[test]
fn directories_sockets_and_symlinks_to_them_are_refused_as_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let sub = dir.path().join("sub.png");
    std::fs::create_dir(&sub).unwrap();
    let sock = dir.path().join("s.png");
    let _listener = std::os::unix::net::UnixListener::bind(&sock).unwrap();
    let link = dir.path().join("link.png");
    std::os::unix::fs::symlink(&sub, &link).unwrap();
    for (out, what) in [(&sub, "directory"), (&sock, "socket"), (&link, "directory (through a symlink)")] {
        let mut args = vec!["render", &vol];
        args.extend(RENDER_SMALL);
        args.extend(["-o", s(out)]);
        refused(&args, &[what]);
    }
    assert!(sub.is_dir() && link.symlink_metadata().unwrap().file_type().is_symlink());
    assert!(sock.symlink_metadata().unwrap().file_type().is_socket());
}

#[test]
fn a_symlink_to_a_regular_file_replaces_the_file_and_keeps_the_link() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let real = dir.path().join("real.png");
    std::fs::write(&real, b"old").unwrap();
    let link = dir.path().join("link.png");
    std::os::unix::fs::symlink(&real, &link).unwrap();
    let mut args = vec!["render", &vol];
    args.extend(RENDER_SMALL);
    args.extend(["-o", s(&link)]);
    run_ok(&args);
    assert!(link.symlink_metadata().unwrap().file_type().is_symlink(), "the link stays a link");
    assert!(std::fs::read(&real).unwrap().starts_with(b"\x89PNG"), "its target holds the image");
}

#[test]
fn a_detached_header_never_overwrites_another_volumes_data_file() {
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("vict.raw");
    std::fs::write(&victim, b"someone else's samples").unwrap();
    for name in ["vict.nhdr", "vict.mhd"] {
        let out = dir.path().join(name);
        refused(&["generate", "shells", "--dims", "8,8,8", "-o", s(&out)], &["vict.raw", "exists", "not part of"]);
        assert!(!out.exists());
    }
    assert_eq!(std::fs::read(&victim).unwrap(), b"someone else's samples");
    // Replacing a detached volume's own data file is fine.
    let own = dir.path().join("own.nhdr");
    run_ok(&["generate", "shells", "--dims", "8,8,8", "-o", s(&own)]);
    run_ok(&["generate", "cloud", "--dims", "9,8,8", "-o", s(&own)]);
    assert!(std::fs::read_to_string(&own).unwrap().contains("sizes: 9 8 8"));
    assert!(temporaries(dir.path()).is_empty());
}

#[test]
fn two_outputs_naming_the_same_file_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let same = dir.path().join("same.png");
    let alias = dir.path().join(".").join("same.png");
    let mut args = vec!["render", &vol];
    args.extend(RENDER_SMALL);
    args.extend(["-o", s(&same), "--stats", s(&alias)]);
    refused(&args, &["--stats", "-o", "same file"]);
    assert!(!same.exists(), "refused before anything was written");
    let frames = dir.path().join("frames");
    let stats = frames.join("frame_00001.png");
    refused(
        &[
            "animate",
            &vol,
            "--tf",
            "grey-ramp",
            "--orbit",
            "5,3",
            "--size",
            "16x16",
            "-o",
            s(&frames),
            "--stats",
            s(&stats),
        ],
        &["same file"],
    );
}

#[test]
fn an_image_name_must_say_png() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let jpg = dir.path().join("x.jpg");
    let mut args = vec!["render", &vol];
    args.extend(RENDER_SMALL);
    args.extend(["-o", s(&jpg)]);
    refused(&args, &[".png"]);
    assert!(!jpg.exists());
}

/// Starts `args`, waits until a temporary file appears in `dir`, sends `signal` and checks the
/// process died of it leaving no temporary behind.
fn interrupted_leaves_nothing(dir: &Path, args: &[&str], signal: libc::c_int) {
    let mut child = sortfirst().args(args).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let start = Instant::now();
    while temporaries(dir).is_empty() {
        assert!(start.elapsed() < Duration::from_secs(60), "no temporary file appeared for {args:?}");
        assert!(child.try_wait().unwrap().is_none(), "{args:?} ended before it could be interrupted");
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: signalling our own child.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, signal) }, 0);
    let status = child.wait().unwrap();
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(status.signal(), Some(signal), "{args:?} ends of the signal");
    assert!(temporaries(dir).is_empty(), "{args:?} left {:?}", temporaries(dir));
}

#[test]
fn sigint_and_sigterm_remove_temporary_files_and_directories() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("big.nii");
    interrupted_leaves_nothing(
        dir.path(),
        &["generate", "cloud", "--dims", "400,400,400", "-o", s(&out)],
        libc::SIGINT,
    );
    assert!(!out.exists());
    let store = dir.path().join("big.zarr");
    interrupted_leaves_nothing(
        dir.path(),
        &["convert", "--generate", "cloud", "--dims", "400,400,400", "-o", s(&store)],
        libc::SIGTERM,
    );
    assert!(!store.exists());
}

// ---- hangs and crashes from unbounded numbers -----------------------------------------------

#[test]
fn absurd_unit_and_thread_counts_are_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let out = dir.path().join("x.png");
    let render = |extra: &[&str], needles: &[&str]| {
        let mut args = vec!["render", &vol, "--tf", "grey-ramp", "-o", s(&out)];
        args.extend(extra);
        refused(&args, needles);
    };
    render(&["--units", "100000000"], &["--units 100000000"]);
    render(&["--units", "5000", "--size", "64x64"], &["more units than the image has pixels", "4096"]);
    render(&["--units", "2000", "--cluster", "sequential"], &["at most 1024"]);
    render(&["--units", "2", "--loader-threads", "100000"], &["--loader-threads 100000", "per core"]);
    refused(&["--threads", "100000", "info", &vol], &["--threads 100000", "per core"]);
    refused(&["--threads", "0", "info", &vol], &["at least 1"]);
}

#[test]
fn absurd_frame_counts_are_refused_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let frames = dir.path().join("frames");
    let json = dir.path().join("p.json");
    let animate = |extra: &[&str], needles: &[&str]| {
        let mut args = vec!["animate", &vol, "--tf", "grey-ramp", "--size", "16x16", "-o", s(&frames)];
        args.extend(extra);
        refused(&args, needles);
    };
    animate(&["--orbit", "2,1000000000000"], &["1000000000000 frames", "1000000"]);
    animate(&["--explore", "1000000000000"], &["--explore", "1000000"]);
    animate(&["--explore", "0"], &["0 frames"]);
    refused(&["path", &vol, "--explore", "100000000000", "-o", s(&json)], &["1000000"]);
    refused(&["path", &vol, "--orbit", "2,100000000000", "-o", s(&json)], &["1000000"]);
    for time in ["1e12", "1e300"] {
        let cam = r#"{"position": [100, 0, 0], "focal_point": [20, 18, 16], "view_up": [0, 0, 1]}"#;
        let path = dir.path().join(format!("path-{time}.json"));
        std::fs::write(
            &path,
            format!(r#"{{"keyframes": [{{"time": 0, "camera": {cam}}}, {{"time": {time}, "camera": {cam}}}]}}"#),
        )
        .unwrap();
        animate(&["--path", s(&path)], &["keyframes[1].time", "frame numbers"]);
    }
    assert!(!json.exists() && !frames.exists());
}

#[test]
fn a_frame_larger_than_the_memory_limit_is_refused_with_its_size() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let out = dir.path().join("x.png");
    let limit = [("SORTFIRST_MEMORY_LIMIT", "1GiB")];
    let base = ["render", &vol, "--tf", "grey-ramp", "--size", "32768x32768", "-o", s(&out)];
    refused_with(&limit, &base, &["32768x32768 frame", "memory limit", "smaller --size"]);
    for extra in
        [&["--units", "4"][..], &["--units", "3", "--distribution", "sort-last"], &["--shadows", "--units", "2"]]
    {
        let mut args = base.to_vec();
        args.extend(extra);
        refused_with(&limit, &args, &["32768x32768 frame", "memory limit"]);
    }
}

// ---- wrong results that exited 0 ------------------------------------------------------------

/// A NIfTI file of the small volume with `pixdim[1]` (bytes 80..84) set to `value`.
fn nifti_with_pixdim(dir: &Path, value: f32) -> PathBuf {
    let p = dir.join(format!("pixdim{value}.nii"));
    run_ok(&["generate", "shells", "--dims", "16,16,16", "-o", s(&p)]);
    let mut bytes = std::fs::read(&p).unwrap();
    bytes[80..84].copy_from_slice(&value.to_le_bytes());
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn spacings_outside_the_documented_range_are_refused_in_every_format() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    for (value, needle) in [(1e17f32, "outside 1e-6..1e6"), (1e-9, "outside 1e-6..1e6"), (-2.0, "positive")] {
        let nii = nifti_with_pixdim(dir.path(), value);
        refused(&["info", s(&nii)], &["pixdim", needle]);
        refused(&["render", s(&nii), "--tf", "grey-ramp", "-o", s(&out)], &["pixdim", needle]);
    }
    // The same rule for NRRD (negative spacing was refused there already) and raw + sidecar.
    let nrrd = dir.path().join("v.nrrd");
    run_ok(&["generate", "shells", "--dims", "8,8,8", "-o", s(&nrrd)]);
    let text = std::fs::read(&nrrd).unwrap();
    let patched = String::from_utf8_lossy(&text).replacen("(1,0,0)", "(1e17,0,0)", 1);
    std::fs::write(&nrrd, patched.as_bytes()).unwrap();
    refused(&["info", s(&nrrd)], &["space directions", "outside 1e-6..1e6"]);
    assert!(!out.exists());
}

#[test]
fn a_camera_path_through_its_focal_point_names_the_degenerate_frame() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    // From one side of the focal point to the other, straight through it at time 5.
    let path = dir.path().join("through.json");
    std::fs::write(
        &path,
        r#"{"keyframes": [
          {"time": 0, "camera": {"position": [-80, 18, 16], "focal_point": [20, 18, 16], "view_up": [0, 0, 1]}},
          {"time": 10, "camera": {"position": [120, 18, 16], "focal_point": [20, 18, 16], "view_up": [0, 0, 1]}}]}"#,
    )
    .unwrap();
    let frames = dir.path().join("frames");
    refused(
        &["animate", &vol, "--tf", "grey-ramp", "--path", s(&path), "--size", "16x16", "-o", s(&frames)],
        &["frame 5", "focal_point", "degenerate"],
    );
    assert!(!frames.exists(), "no frame written");
}

#[test]
fn float_values_whose_range_overflows_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("huge.raw");
    let values: Vec<u8> =
        [-3.4e38f32, 3.4e38, 0.0, 1.0].iter().cycle().take(64).flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&raw, values).unwrap();
    std::fs::write(dir.path().join("huge.raw.json"), r#"{"dims": [4, 4, 4], "dtype": "f32"}"#).unwrap();
    let info = run_ok(&["info", s(&raw)]);
    let numbers_ok = !info.contains("NaN") && !info.contains("inf ..") && !info.contains(".. inf");
    assert!(info.contains("-3.4000e38 ..") && numbers_ok, "{info}");
    assert!(info.contains("renders:     no"), "{info}");
    assert!(info.contains("overflows single precision"), "{info}");
    let out = dir.path().join("x.png");
    refused(&["render", s(&raw), "--tf", "grey-ramp", "-o", s(&out)], &["overflows single precision"]);
}

#[test]
fn flags_out_of_their_range_are_refused_with_the_range() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let out = dir.path().join("x.png");
    for ert in ["NaN", "2", "-1", "0"] {
        let flag = format!("--ert={ert}");
        refused(&["render", &vol, "--tf", "grey-ramp", &flag, "-o", s(&out)], &["(0, 1]"]);
    }
    refused(&["render", &vol, "--tf", "grey-ramp", "--preset", "nope", "-o", s(&out)], &["--preset nope", "built-in"]);
    refused(
        &["render", &vol, "--tf", "grey-ramp", "--units", "2", "--cost-factor", "0", "-o", s(&out)],
        &["at least 1"],
    );
    refused(&["info", &vol, "--tf", "cloud", "--preset", "nope"], &["--preset nope"]);
    for size in ["100000", "1"] {
        refused(&["render", &vol, "--tf", "grey-ramp", "--brick-size", size, "-o", s(&out)], &["between 2 and 512"]);
        refused(&["info", &vol, "--brick-size", size], &["between 2 and 512"]);
        let store = dir.path().join(format!("b{size}.zarr"));
        refused(&["convert", &vol, "-o", s(&store), "--brick-size", size], &["between 2 and 512"]);
    }
    assert!(!out.exists());
}

#[test]
fn json_inputs_are_read_with_a_cap() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let out = dir.path().join("x.png");
    refused(&["render", &vol, "--tf", "/dev/zero", "-o", s(&out)], &["/dev/zero", "longer than"]);
    refused(&["render", &vol, "--tf", "grey-ramp", "--camera", "/dev/zero", "-o", s(&out)], &["longer than"]);
    let frames = dir.path().join("frames");
    refused(&["animate", &vol, "--tf", "grey-ramp", "--path", "/dev/zero", "-o", s(&frames)], &["longer than"]);
}

// ---- messages that named the wrong cause ----------------------------------------------------

#[test]
fn far_cameras_and_lights_are_refused_for_what_they_are() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let out = dir.path().join("x.png");
    let cam = dir.path().join("far.json");
    std::fs::write(&cam, r#"{"position": [1e20, 0, 0], "focal_point": [20, 18, 16], "view_up": [0, 0, 1]}"#).unwrap();
    let err = refused(&["render", &vol, "--tf", "grey-ramp", "--camera", s(&cam), "-o", s(&out)], &["position", "1e9"]);
    assert!(!err.contains("parallel"), "the view up is not the cause:\n{err}");
    let err = refused(
        &[
            "render",
            &vol,
            "--tf",
            "grey-ramp",
            "--shadows",
            "--light",
            "point:1e30,0,0",
            "--size",
            "16x16",
            "-o",
            s(&out),
        ],
        &["point light", "1e9", "dir:"],
    );
    assert!(!err.contains("along the slices"), "{err}");
}

#[test]
fn a_json_file_of_another_kind_is_named_as_such() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let frames = dir.path().join("frames");
    let tf = dir.path().join("tf.json");
    std::fs::write(
        &tf,
        r#"[{"Name": "x", "RGBPoints": [0, 0, 0, 0, 255, 1, 1, 1], "Points": [0, 0, 0.5, 0, 255, 1, 0.5, 0]}]"#,
    )
    .unwrap();
    let animate = |p: &Path, needles: &[&str]| {
        refused(&["animate", &vol, "--tf", "grey-ramp", "--path", s(p), "--size", "16x16", "-o", s(&frames)], needles)
    };
    animate(&tf, &["holds a transfer function", "--tf"]);
    let list = dir.path().join("list.json");
    let cam = r#"{"position": [100, 0, 0], "focal_point": [20, 18, 16], "view_up": [0, 0, 1]}"#;
    std::fs::write(&list, format!(r#"[{{"time": 0, "camera": {cam}}}]"#)).unwrap();
    animate(&list, &["bare list of keyframes", "wrap"]);
    let out = dir.path().join("x.png");
    let cam_file = dir.path().join("cam.json");
    std::fs::write(&cam_file, cam).unwrap();
    refused(&["render", &vol, "--tf", s(&cam_file), "-o", s(&out)], &["holds a camera", "--camera"]);
}
