//! Images of premultiplied RGBA floats, and screen rectangles.

/// A rectangle of pixels: `x0..x0 + width`, `y0..y0 + height` (row 0 at the top).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct Rect {
    pub x0: usize,
    pub y0: usize,
    pub width: usize,
    pub height: usize,
}

impl Rect {
    pub fn new(x0: usize, y0: usize, width: usize, height: usize) -> Self {
        Self { x0, y0, width, height }
    }

    /// The whole `width` × `height` screen.
    pub fn full(width: usize, height: usize) -> Self {
        Self::new(0, 0, width, height)
    }

    pub fn area(&self) -> usize {
        self.width * self.height
    }

    pub fn is_empty(&self) -> bool {
        self.width == 0 || self.height == 0
    }

    pub fn contains(&self, x: usize, y: usize) -> bool {
        x >= self.x0 && x < self.x0 + self.width && y >= self.y0 && y < self.y0 + self.height
    }

    /// The pixels in both (empty if none).
    pub fn intersect(&self, o: &Rect) -> Rect {
        let (x0, y0) = (self.x0.max(o.x0), self.y0.max(o.y0));
        let x1 = (self.x0 + self.width).min(o.x0 + o.width);
        let y1 = (self.y0 + self.height).min(o.y0 + o.height);
        if x1 <= x0 || y1 <= y0 {
            return Rect::default();
        }
        Rect::new(x0, y0, x1 - x0, y1 - y0)
    }

    /// The smallest rectangle holding both (an empty one adds nothing).
    pub fn bounding(&self, o: &Rect) -> Rect {
        if o.is_empty() {
            return *self;
        }
        if self.is_empty() {
            return *o;
        }
        let (x0, y0) = (self.x0.min(o.x0), self.y0.min(o.y0));
        let x1 = (self.x0 + self.width).max(o.x0 + o.width);
        let y1 = (self.y0 + self.height).max(o.y0 + o.height);
        Rect::new(x0, y0, x1 - x0, y1 - y0)
    }
}

/// Premultiplied RGBA, front-to-back accumulated (`[r, g, b, a]`).
pub type Rgba = [f32; 4];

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
        self.pixels.iter().flat_map(|p| p.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8)).collect()
    }

    /// 8-bit RGB, the background already composited behind the volume (what `render` writes).
    pub fn to_rgb8(&self) -> Vec<u8> {
        self.pixels.iter().flat_map(|p| [p[0], p[1], p[2]].map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8)).collect()
    }

    /// The largest difference of any channel between two images of the same size, in 8-bit
    /// steps after conversion.
    pub fn max_diff_8bit(&self, other: &Image) -> u8 {
        assert_eq!((self.width, self.height), (other.width, other.height));
        self.to_rgba8().iter().zip(other.to_rgba8()).map(|(a, b)| a.abs_diff(b)).max().unwrap_or(0)
    }
}
