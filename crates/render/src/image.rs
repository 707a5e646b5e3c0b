//! Images of premultiplied RGBA floats. Screen rectangles and pixels live in
//! `sortfirst-composite`, re-exported here for the ray caster's modules.

use sortfirst_composite::to_u8;
pub use sortfirst_composite::{Rect, Rgba};

/// A `width` × `height` image, row-major, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<Rgba>,
}

impl Image {
    /// Bytes an image of `width` × `height` takes with its 8-bit RGB copy for output: what a
    /// frame of the single-process path allocates, for memory checks.
    pub fn frame_bytes(width: usize, height: usize) -> u64 {
        (width as u64 * height as u64) * (std::mem::size_of::<Rgba>() as u64 + 3)
    }

    /// A transparent black image.
    pub fn new(width: usize, height: usize) -> Self {
        Self { width, height, pixels: vec![[0.0; 4]; width * height] }
    }

    pub fn get(&self, x: usize, y: usize) -> Rgba {
        self.pixels[y * self.width + x]
    }

    /// Copies `src`, the pixels of `rect` row by row, into the image.
    pub fn blit(&mut self, rect: Rect, src: &[Rgba]) {
        debug_assert_eq!(src.len(), rect.area());
        for row in 0..rect.height {
            let dst = (rect.y0 + row) * self.width + rect.x0;
            self.pixels[dst..dst + rect.width].copy_from_slice(&src[row * rect.width..(row + 1) * rect.width]);
        }
    }

    /// 8-bit RGBA as written to PNG: colours as they are (no gamma), clamped to [0, 1], rounded.
    pub fn to_rgba8(&self) -> Vec<u8> {
        self.pixels.iter().flat_map(|&p| sortfirst_composite::to_rgba8(p)).collect()
    }

    /// 8-bit RGB, the background already composited behind the volume (what `render` writes).
    pub fn to_rgb8(&self) -> Vec<u8> {
        self.pixels.iter().flat_map(|p| [p[0], p[1], p[2]].map(to_u8)).collect()
    }

    /// The largest difference of any channel between two images of the same size, in 8-bit
    /// steps after conversion.
    pub fn max_diff_8bit(&self, other: &Image) -> u8 {
        assert_eq!((self.width, self.height), (other.width, other.height));
        self.to_rgba8().iter().zip(other.to_rgba8()).map(|(a, b)| a.abs_diff(b)).max().unwrap_or(0)
    }
}
