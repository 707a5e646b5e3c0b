//! The MPI backend end to end: `mpirun -np 4 sortfirst render ... --cluster mpi` gives the same
//! image as the single-process render, for every balancer; a wrong rank count is a clear error
//! on every rank, never a hang; `sortfirst view` serves from rank 0 and renders on every rank. Built only with `--features mpi`; fails (does not skip) when
//! `mpirun` is missing.
#![cfg(feature = "mpi")]

mod common;
use common::*;
use std::process::Command;
use std::time::{Duration, Instant};

fn mpirun(np: usize, args: &[&str]) -> std::process::Output {
    let which = Command::new("sh").args(["-c", "command -v mpirun"]).output().expect("sh");
    assert!(
        which.status.success(),
        "mpirun not found: install openmpi-bin (apt-get install openmpi-bin libopenmpi-dev)"
    );
    let t = Instant::now();
    let out = Command::new("mpirun")
        .args(["--allow-run-as-root", "--oversubscribe", "-np", &np.to_string(), env!("CARGO_BIN_EXE_sortfirst")])
        .args(args)
        .output()
        .expect("run mpirun");
    assert!(t.elapsed() < Duration::from_secs(120), "mpirun took {:?}", t.elapsed());
    out
}

#[test]
fn four_mpi_ranks_equal_the_plain_render() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let one = dir.path().join("one.png");
    run_ok(&["render", &vol, "--tf", "cloud", "--size", "90x70", "-o", one.to_str().unwrap()]);
    let want = png_pixels(&one).2;
    for balance in ["cost", "performance", "static"] {
        let p = dir.path().join(format!("mpi-{balance}.png"));
        let args = [
            "render",
            &vol,
            "--tf",
            "cloud",
            "--size",
            "90x70",
            "-o",
            p.to_str().unwrap(),
            "--units",
            "4",
            "--cluster",
            "mpi",
            "--balance",
            balance,
        ];
        let out = mpirun(4, &args);
        assert_ok(&out, &args);
        assert_eq!(png_pixels(&p).2, want, "{balance}");
    }
}

#[test]
fn three_mpi_ranks_run_sort_last_shadows_and_a_store_within_a_budget() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let store = dir.path().join("v.zarr");
    run_ok(&["convert", &vol, "-o", store.to_str().unwrap(), "--brick-size", "8"]);
    let png = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let base = |input: &str, out: &str| -> Vec<String> {
        ["render", input, "--tf", "cloud", "--size", "72x60", "--ert", "1", "--brick-size", "8", "-o", out]
            .map(String::from)
            .to_vec()
    };
    run_ok(&base(&vol, &png("one.png")).iter().map(String::as_str).collect::<Vec<_>>());
    let want = png_pixels(std::path::Path::new(&png("one.png"))).2;
    let mut shadow_one = base(&vol, &png("shadow-one.png"));
    shadow_one.extend(["--shadows", "--light", "dir:0.3,-1,-0.4"].map(String::from));
    run_ok(&shadow_one.iter().map(String::as_str).collect::<Vec<_>>());
    let shadow_want = png_pixels(std::path::Path::new(&png("shadow-one.png"))).2;
    let runs: [(&str, &[&str], &[u8], u8); 4] = [
        (&vol, &["--distribution", "sort-last"], &want, 1),
        (&vol, &["--distribution", "sort-last", "--composite", "binary-swap", "--rle"], &want, 1),
        (store.to_str().unwrap(), &["--unit-memory", "24KiB", "--occlusion-culling", "on"], &want, 0),
        (&vol, &["--shadows", "--light", "dir:0.3,-1,-0.4"], &shadow_want, 1),
    ];
    for (i, (input, extra, expected, tol)) in runs.into_iter().enumerate() {
        let out_png = png(&format!("mpi{i}.png"));
        let mut args = base(input, &out_png);
        args.extend(["--units", "3", "--cluster", "mpi"].map(String::from));
        args.extend(extra.iter().map(|s| s.to_string()));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = mpirun(3, &args);
        assert_ok(&out, &args);
        let got = png_pixels(std::path::Path::new(&out_png)).2;
        let diff = got.iter().zip(expected).map(|(a, b)| a.abs_diff(*b)).max().unwrap();
        assert!(diff <= tol, "{extra:?}: differs by {diff}/255 from the single-process image");
    }
}

#[test]
fn a_wrong_rank_count_fails_on_every_rank_with_its_reason() {
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let p = dir.path().join("x.png");
    let out = mpirun(
        3,
        &[
            "render",
            &vol,
            "--tf",
            "cloud",
            "--size",
            "32x32",
            "-o",
            p.to_str().unwrap(),
            "--units",
            "4",
            "--cluster",
            "mpi",
        ],
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--units 4 but mpirun started 3 ranks"), "{err}");
    assert!(!p.exists());
}

/// `sortfirst view` under `mpirun -np 2`: rank 0 serves, both ranks render. A still over the
/// WebSocket equals `sortfirst render` of the same camera byte for byte, with both units
/// reporting; an interactive frame is a reduced JPEG; a second still after it is the first.
#[test]
fn the_viewer_serves_from_rank_0_and_renders_on_every_rank() {
    use std::io::{BufRead, BufReader};
    use tungstenite::Message;
    let dir = tempfile::tempdir().unwrap();
    let vol = small_volume(dir.path());
    let mut child = Command::new("mpirun")
        .args(["--allow-run-as-root", "--oversubscribe", "-np", "2", env!("CARGO_BIN_EXE_sortfirst")])
        .args(["view", &vol, "--tf", "cloud", "--cluster", "mpi", "--units", "2", "--port", "0"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("run mpirun");
    // Ends the session however the test ends: mpirun takes its ranks with it.
    struct Kill(std::process::Child);
    impl Drop for Kill {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let stdout = child.stdout.take().unwrap();
    let _session = Kill(child);
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line).unwrap();
    let url =
        line.split_whitespace().find(|w| w.starts_with("http://")).unwrap_or_else(|| panic!("no URL in {line:?}"));
    assert!(line.contains("2 MPI ranks"), "{line}");
    let (host, token) = url.trim_start_matches("http://").split_once("/?token=").unwrap();
    let (mut ws, _) = tungstenite::connect(format!("ws://{host}/ws?token={token}")).unwrap();
    let hello = read_message(&mut ws).unwrap_err();
    assert_eq!(
        (hello["type"].as_str(), hello["cluster"].as_str(), hello["units"].as_u64()),
        (Some("hello"), Some("mpi"), Some(2))
    );
    let camera = hello["default_camera"].clone();
    let cam = dir.path().join("cam.json");
    std::fs::write(&cam, camera.to_string()).unwrap();
    let out = dir.path().join("cli.png");
    run_ok(&[
        "render",
        &vol,
        "--tf",
        "cloud",
        "--camera",
        cam.to_str().unwrap(),
        "--size",
        "80x64",
        "-o",
        out.to_str().unwrap(),
    ]);
    let want = std::fs::read(&out).unwrap();
    let mut frames = Vec::new();
    for (seq, interacting) in [(1, false), (2, true), (3, false)] {
        let r = serde_json::json!({"type": "render", "seq": seq, "camera": camera, "width": 80, "height": 64,
            "interacting": interacting, "tf": {"preset": "cloud"}});
        ws.send(Message::Text(r.to_string().into())).unwrap();
        let (header, image) = read_message(&mut ws).unwrap_or_else(|text| panic!("expected a frame, got {text}"));
        assert_eq!(header["seq"], seq);
        assert_eq!(header["units"].as_array().unwrap().len(), 2, "both ranks' units report");
        frames.push((header, image));
    }
    assert_eq!(frames[0].1, want, "the still is the PNG `sortfirst render` writes");
    assert_eq!(frames[2].1, want, "and again after interacting");
    let (h, jpeg) = &frames[1];
    assert_eq!((h["quality"].as_str(), h["format"].as_str()), (Some("interactive"), Some("jpeg")));
    assert!(h["width"].as_u64().unwrap() < 80 && jpeg[..2] == [0xff, 0xd8]);
}

/// The viewer's next message: a frame (its JSON header and image) or a text message.
fn read_message<S: std::io::Read + std::io::Write>(
    ws: &mut tungstenite::WebSocket<S>,
) -> Result<(serde_json::Value, Vec<u8>), serde_json::Value> {
    loop {
        match ws.read().unwrap() {
            tungstenite::Message::Text(t) => return Err(serde_json::from_str(t.as_str()).unwrap()),
            tungstenite::Message::Binary(b) => {
                let n = u32::from_le_bytes(b[..4].try_into().unwrap()) as usize;
                return Ok((serde_json::from_slice(&b[4..4 + n]).unwrap(), b[4 + n..].to_vec()));
            }
            _ => {}
        }
    }
}
