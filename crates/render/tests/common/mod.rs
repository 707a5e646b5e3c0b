//! Test helpers: images written where a person can look at them when a comparison fails.

use sortfirst_render::Image;
use std::path::PathBuf;

/// Writes `img` as `target/test-output/NAME.png` and returns the path.
pub fn save_png(name: &str, img: &Image) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/test-output");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}.png"));
    let f = std::fs::File::create(&path).unwrap();
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), img.width as u32, img.height as u32);
    enc.set_color(png::ColorType::Rgba);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().unwrap();
    w.write_image_data(&img.to_rgba8()).unwrap();
    path
}

/// Asserts `got` is within `tol` 8-bit steps of `want`; on failure writes both images and
/// their difference (amplified ×16) next to each other under target/test-output.
pub fn assert_close(name: &str, got: &Image, want: &Image, tol: u8) {
    let diff = got.max_diff_8bit(want);
    if diff > tol {
        let mut d = want.clone();
        for (p, (a, b)) in d.pixels.iter_mut().zip(got.pixels.iter().zip(&want.pixels)) {
            *p = std::array::from_fn(|c| if c == 3 { 1.0 } else { ((a[c] - b[c]).abs() * 16.0).min(1.0) });
        }
        let a = save_png(&format!("{name}-actual"), got);
        save_png(&format!("{name}-expected"), want);
        save_png(&format!("{name}-difference"), &d);
        panic!("{name}: max difference {diff}/255 exceeds {tol}; images at {}", a.parent().unwrap().display());
    }
}
