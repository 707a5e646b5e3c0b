//! Screen rectangles.

/// A rectangle of pixels: `x0..x0 + width`, `y0..y0 + height` (row 0 at the top). Every empty
/// rectangle an operation returns is `Rect::default()`, so empty rectangles compare equal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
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

    /// The pixels in both (`Rect::default()` if none).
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

    /// The smallest rectangle holding pixel `(x, y)` and this one.
    pub fn including(&self, x: usize, y: usize) -> Rect {
        self.bounding(&Rect::new(x, y, 1, 1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn rectangles_intersect_and_bound(a in (0usize..20, 0usize..20, 0usize..9, 0usize..9), b in (0usize..20, 0usize..20, 0usize..9, 0usize..9)) {
            let (a, b) = (Rect::new(a.0, a.1, a.2, a.3), Rect::new(b.0, b.1, b.2, b.3));
            let (i, u) = (a.intersect(&b), a.bounding(&b));
            for y in 0..30 {
                for x in 0..30 {
                    prop_assert_eq!(i.contains(x, y), a.contains(x, y) && b.contains(x, y));
                    if a.contains(x, y) || b.contains(x, y) {
                        prop_assert!(u.contains(x, y));
                    }
                }
            }
        }
    }

    #[test]
    fn including_a_pixel_grows_to_it() {
        let r = Rect::default().including(3, 4);
        assert_eq!(r, Rect::new(3, 4, 1, 1));
        assert_eq!(r.including(1, 6), Rect::new(1, 4, 3, 3));
    }
}
