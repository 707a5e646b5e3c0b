//! Running the `sortfirst` binary in tests.

use std::path::Path;
use std::process::{Command, Output};

pub fn sortfirst() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sortfirst"))
}

/// Runs the binary, asserting success; returns stdout.
pub fn run_ok(args: &[&str]) -> String {
    let out = sortfirst().args(args).output().expect("run sortfirst");
    assert_ok(&out, args);
    String::from_utf8_lossy(&out.stdout).into_owned()
}

pub fn assert_ok(out: &Output, what: &[&str]) {
    assert!(
        out.status.success(),
        "sortfirst {what:?} failed:\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The pixels of an 8-bit RGB PNG.
pub fn png_pixels(path: &Path) -> (u32, u32, Vec<u8>) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).expect("open png")));
    let mut reader = dec.read_info().expect("png header");
    let mut buf = vec![0; reader.output_buffer_size().expect("size")];
    let info = reader.next_frame(&mut buf).expect("png data");
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

/// A small generated volume file in `dir`.
pub fn small_volume(dir: &Path) -> String {
    let p = dir.join("shells.nrrd");
    run_ok(&["generate", "shells", "--dims", "40,36,32", "-o", p.to_str().unwrap()]);
    p.to_str().unwrap().to_string()
}
