//! Rendering a screen rectangle in passes, each with the bricks resident at the time, every ray
//! carrying its state (colour, opacity, sample index, brick DDA) from one pass to the next.
//!
//! A unit whose bricks do not all fit in its memory budget renders them group by group (paper
//! §4.2: its cache streams), and a unit that culls occluded bricks renders them chunk by chunk
//! (§5.1: between chunks it tests which bricks are still visible). In a pass a ray marches
//! through the bricks held until it finishes or reaches a non-empty brick the pass does not
//! hold, where it waits for a later pass. Because a waiting ray resumes with its own brick DDA,
//! it performs exactly the operations, in exactly the order, of a ray marched in one go: the
//! image of any sequence of passes that eventually holds every brick a ray reaches equals the
//! one-pass image bit for bit. Passes in a front-to-back brick order
//! ([`crate::frustum::sort_front_to_back`]) need each brick once; any order is still exact, it
//! may only need more passes.

use crate::classify::Classifier;
use crate::image::{Rect, Rgba};
use crate::raycast::{dispatch, tiles, Kernel, KernelFn, Marcher, RenderParams, RenderStats, Simd, Slot};
use crate::visibility::Visibility;
use rayon::prelude::*;
use sortfirst_scene::camera::CameraFrame;
use sortfirst_volume::BrickSource;

/// The rays of one screen rectangle between passes.
pub struct RegionRays {
    rect: Rect,
    /// Tiles (relative to `rect`) for threads.
    tiles: Vec<Tile>,
}

/// The rays of one tile, row by row, each with a word saying what it waits for: a pass (and an
/// occlusion test) reads the words and touches only the rays it can advance, rather than every
/// ray's whole state (a brick DDA, about a hundred bytes).
struct Tile {
    rect: Rect,
    slots: Vec<Slot>,
    /// Per slot: [`DONE`], [`FRESH`] or the brick it waits in front of.
    waits: Vec<usize>,
    /// Slots not done.
    open: usize,
}

/// Bytes a resumable ray keeps between passes (its state and its wait word), for memory checks.
pub const RAY_BYTES: usize = std::mem::size_of::<Slot>() + std::mem::size_of::<usize>();

const DONE: usize = usize::MAX;
const FRESH: usize = usize::MAX - 1;

fn wait_of(slot: &Slot) -> usize {
    match slot {
        Slot::Fresh => FRESH,
        Slot::Waiting(w) => w.brick(),
        Slot::Done(_) => DONE,
    }
}

impl RegionRays {
    /// The rays of `rect` (screen pixels), none started, in tiles of `tile_size` for threads.
    pub fn new(rect: Rect, tile_size: usize) -> Self {
        let tiles = tiles(rect, tile_size)
            .into_iter()
            .map(|t| Tile { rect: t, slots: vec![Slot::Fresh; t.area()], waits: vec![FRESH; t.area()], open: t.area() })
            .collect();
        Self { rect, tiles }
    }

    pub fn rect(&self) -> Rect {
        self.rect
    }

    /// Rays not yet finished.
    pub fn open(&self) -> usize {
        self.tiles.iter().map(|t| t.open).sum()
    }

    /// The distinct bricks that waiting rays stopped in front of, ascending.
    pub fn awaited_bricks(&self) -> Vec<usize> {
        let mut b: Vec<usize> =
            self.tiles.iter().flat_map(|t| t.waits.iter().copied().filter(|&w| w < FRESH)).collect();
        b.sort_unstable();
        b.dedup();
        b
    }

    /// Which pixels still have an open ray, to test screen footprints against.
    pub fn open_pixels(&self) -> OpenPixels {
        let (w, h) = (self.rect.width, self.rect.height);
        let mut open = vec![0u32; w * h];
        for t in self.tiles.iter().filter(|t| t.open > 0) {
            for (row, waits) in t.waits.chunks_exact(t.rect.width).enumerate() {
                let start = (t.rect.y0 + row) * w + t.rect.x0;
                for (o, &wait) in open[start..start + t.rect.width].iter_mut().zip(waits) {
                    *o = u32::from(wait != DONE);
                }
            }
        }
        OpenPixels::new(self.rect, open)
    }

    /// The finished image of the rectangle (row-major premultiplied colour over the
    /// background), or `None` while a ray is open.
    pub fn into_pixels(self) -> Option<Vec<Rgba>> {
        let w = self.rect.width;
        let mut out = vec![[0.0f32; 4]; self.rect.area()];
        for Tile { rect: t, slots, .. } in self.tiles {
            for (i, s) in slots.into_iter().enumerate() {
                let Slot::Done(c) = s else { return None };
                out[(t.y0 + i / t.width) * w + t.x0 + i % t.width] = c;
            }
        }
        Some(out)
    }
}

/// One pass over the open rays of `rays` with the bricks `volume` holds; the others wait.
pub fn render_pass<S: BrickSource + ?Sized>(
    rays: &mut RegionRays,
    volume: &S,
    vis: &Visibility,
    cls: &Classifier,
    frame: &CameraFrame,
    params: &RenderParams,
) -> RenderStats {
    let marcher = Marcher::new(volume, vis, cls, params);
    let simd = Simd::selected();
    let rect = rays.rect;
    rays.tiles
        .par_iter_mut()
        .filter(|tile| tile.open > 0)
        .map(|tile| dispatch(simd, PassTile { marcher: &marcher, frame, rect, tile, params }))
        .reduce(RenderStats::default, |mut a, b| {
            a.add(&b);
            a
        })
}

/// The open rays of one tile (of the rectangle `rect`) that a pass can advance.
struct PassTile<'a> {
    marcher: &'a Marcher<'a>,
    frame: &'a CameraFrame,
    rect: Rect,
    tile: &'a mut Tile,
    params: &'a RenderParams,
}

impl KernelFn for PassTile<'_> {
    type Output = RenderStats;

    #[inline(always)]
    fn run<K: Kernel>(self, kernel: K) -> RenderStats {
        let mut stats = RenderStats::default();
        let (tile, rect, marcher) = (self.tile, self.rect, self.marcher);
        let t = tile.rect;
        for (i, (slot, wait)) in tile.slots.iter_mut().zip(tile.waits.iter_mut()).enumerate() {
            // Done, or still waiting: not even its ray is needed.
            if *wait == DONE || (*wait != FRESH && !marcher.holds(*wait)) {
                continue;
            }
            let ray = self.frame.ray(rect.x0 + t.x0 + i % t.width, rect.y0 + t.y0 + i / t.width);
            let s = std::mem::replace(slot, Slot::Fresh);
            *slot = marcher.march::<true, K>(kernel, ray.origin, ray.dir, self.params.background, s, &mut stats);
            *wait = wait_of(slot);
            tile.open -= usize::from(*wait == DONE);
        }
        stats
    }
}

/// The open pixels of a rectangle as a summed-area table: whether any pixel of a screen
/// rectangle is open is one lookup, so every brick's footprint can be tested between chunks.
pub struct OpenPixels {
    rect: Rect,
    /// `(width + 1) × (height + 1)`: open pixels above and left of each corner.
    sat: Vec<u32>,
}

impl OpenPixels {
    fn new(rect: Rect, open: Vec<u32>) -> Self {
        let (w, h) = (rect.width, rect.height);
        let mut sat = vec![0u32; (w + 1) * (h + 1)];
        for y in 0..h {
            let mut row = 0;
            for x in 0..w {
                row += open[y * w + x];
                sat[(y + 1) * (w + 1) + x + 1] = sat[y * (w + 1) + x + 1] + row;
            }
        }
        Self { rect, sat }
    }

    /// Open pixels in `r` (screen pixels; the part outside the rectangle counts none).
    pub fn count(&self, r: Rect) -> u32 {
        let c = r.intersect(&self.rect);
        if c.is_empty() {
            return 0;
        }
        let w = self.rect.width + 1;
        let (x0, y0) = (c.x0 - self.rect.x0, c.y0 - self.rect.y0);
        let (x1, y1) = (x0 + c.width, y0 + c.height);
        self.sat[y1 * w + x1] + self.sat[y0 * w + x0] - self.sat[y0 * w + x1] - self.sat[y1 * w + x0]
    }

    /// All pixels of the rectangle.
    pub fn total(&self) -> u32 {
        self.count(self.rect)
    }
}
