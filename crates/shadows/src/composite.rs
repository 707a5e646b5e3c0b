//! Direct-send compositing of the units' eye-space intermediate images (paper §5.2.2), for any
//! number of units and any light-partition shape.
//!
//! A unit's intermediate image holds per eye pixel a [`Fragment`]: the premultiplied RGBA of
//! the samples it took along that pixel's ray, and the first slice it took one at (its *key*).
//! A light region's samples along one eye ray are one run of consecutive slices (the region's
//! sub-frustum is convex, and a line meets a convex set in one segment), and so are a band's
//! (a band is convex too); runs sorted by key therefore composite in slice order, and
//! compositing them reproduces the one-unit image (up to float reassociation).
//!
//! Two stages, as in the paper, so that a band is complete before bands meet:
//! 1. **within a band**: band `r` with `n_r` units cuts the eye image into `n_r` strips of rows;
//!    each unit sends every other unit of the band its fragments in that unit's strip and
//!    composites the band's fragments of its own strip;
//! 2. **across bands**: the image is cut into `N` strips; every unit sends each unit the part of
//!    its band strip inside that unit's final strip, and each unit composites one fragment per
//!    band for every pixel of its final strip.
//!
//! The final strips are gathered at rank 0. Only the bounding box of a block's non-empty
//! fragments travels. Point-to-point messages go pair by pair in lexicographic order of the
//! pair (the lower rank sends first), which cannot deadlock even where sends block until
//! received (MPI standard mode): the smallest pending pair can always proceed.

use crate::ShadowError;
use sortfirst_comm::Communicator;
use sortfirst_composite::{over, pair_exchange, Rect, Rgba};
use sortfirst_render::Image;
use std::ops::Range;

/// What one unit composited along one eye ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Fragment {
    pub rgba: Rgba,
    /// The first slice with a composited sample; `u32::MAX` for none.
    pub key: u32,
}

impl Fragment {
    pub const EMPTY: Fragment = Fragment { rgba: [0.0; 4], key: u32::MAX };

    fn is_empty(&self) -> bool {
        self.key == u32::MAX
    }

    /// Composites the sample `c` (premultiplied, lit) of slice `k`: under the fragment front to
    /// back, over it back to front.
    #[inline]
    pub fn add(&mut self, c: Rgba, k: u32, back_to_front: bool) {
        self.rgba = if back_to_front { over(c, self.rgba) } else { over(self.rgba, c) };
        self.key = self.key.min(k);
    }

    /// `self` followed by `later` (a later run of slices).
    fn then(self, later: Fragment, back_to_front: bool) -> Fragment {
        let (front, back) = if back_to_front { (later, self) } else { (self, later) };
        Fragment { rgba: over(front.rgba, back.rgba), key: self.key.min(later.key) }
    }
}

/// The fragments of one pixel from several runs, composited in slice order.
fn merge(runs: &mut [Fragment], back_to_front: bool) -> Fragment {
    runs.sort_unstable_by_key(|f| f.key);
    runs.iter().filter(|f| !f.is_empty()).fold(Fragment::EMPTY, |acc, &f| acc.then(f, back_to_front))
}

/// Rows `[h · i / parts, h · (i + 1) / parts)`: strip `i` of `parts` of `h` rows.
fn strip(h: usize, parts: usize, i: usize) -> Range<usize> {
    h * i / parts..h * (i + 1) / parts
}

fn overlap(a: &Range<usize>, b: &Range<usize>) -> Range<usize> {
    a.start.max(b.start)..a.end.min(b.end).max(a.start.max(b.start))
}

/// Bytes of a block header (x0, y0, width, height as u32) and of one fragment on the wire.
const HEADER_BYTES: usize = 16;
const FRAGMENT_BYTES: usize = 20;

/// The fragments of rows `rows` of `frags` (full rows of `width`, starting at row
/// `first_row`), as the bounding box of the non-empty ones.
fn encode(frags: &[Fragment], width: usize, first_row: usize, rows: Range<usize>) -> Vec<u8> {
    let at = |x: usize, y: usize| &frags[(y - first_row) * width + x];
    let mut rect = Rect::default();
    for y in rows.clone() {
        for x in 0..width {
            if !at(x, y).is_empty() {
                rect = rect.including(x, y);
            }
        }
    }
    let mut out = Vec::with_capacity(HEADER_BYTES + rect.area() * FRAGMENT_BYTES);
    for v in [rect.x0, rect.y0, rect.width, rect.height] {
        out.extend_from_slice(&(v as u32).to_le_bytes());
    }
    for y in rect.y0..rect.y0 + rect.height {
        for x in rect.x0..rect.x0 + rect.width {
            let f = at(x, y);
            for c in f.rgba {
                out.extend_from_slice(&c.to_le_bytes());
            }
            out.extend_from_slice(&f.key.to_le_bytes());
        }
    }
    out
}

/// Decodes a block from unit `from` and writes it into `dst` (full rows of `width` starting
/// at row `first_row`); the block must lie inside rows `rows`.
fn decode_into(
    bytes: &[u8],
    from: usize,
    width: usize,
    rows: &Range<usize>,
    dst: &mut [Fragment],
    first_row: usize,
) -> Result<(), ShadowError> {
    let bad = |what: &str| ShadowError::Malformed { from, what: what.to_string() };
    let word = |i: usize| u32::from_le_bytes(bytes[4 * i..4 * i + 4].try_into().expect("4 bytes")) as usize;
    if bytes.len() < HEADER_BYTES {
        return Err(bad("shorter than its header"));
    }
    let r = Rect::new(word(0), word(1), word(2), word(3));
    if r.is_empty() {
        return if bytes.len() == HEADER_BYTES { Ok(()) } else { Err(bad("an empty block with pixels")) };
    }
    let inside = r.x0.checked_add(r.width).is_some_and(|x1| x1 <= width)
        && r.y0 >= rows.start
        && r.y0.checked_add(r.height).is_some_and(|y1| y1 <= rows.end);
    if !inside {
        return Err(bad("block outside the rows it should cover"));
    }
    if bytes.len() != HEADER_BYTES + r.area() * FRAGMENT_BYTES {
        return Err(bad("length disagrees with its rectangle"));
    }
    let mut px = bytes[HEADER_BYTES..].chunks_exact(FRAGMENT_BYTES);
    for y in r.y0..r.y0 + r.height {
        for x in r.x0..r.x0 + r.width {
            let c = px.next().expect("length checked");
            let f = |i: usize| f32::from_le_bytes(c[4 * i..4 * i + 4].try_into().expect("4 bytes"));
            let rgba = [f(0), f(1), f(2), f(3)];
            if rgba.iter().any(|v| !v.is_finite()) {
                return Err(bad("non-finite colour"));
            }
            let key = u32::from_le_bytes(c[16..20].try_into().expect("4 bytes"));
            dst[(y - first_row) * width + x] = Fragment { rgba, key };
        }
    }
    Ok(())
}

/// Message tags of the two stages.
const TAG_BAND: u32 = 0x5348_0001;
const TAG_ACROSS: u32 = 0x5348_0002;

/// Sends `out[p]` to every peer `p` that has one and receives from every peer `p` with
/// `expect[p]`, pair by pair in lexicographic order of the pair (see the module docs).
fn exchange(
    comm: &dyn Communicator,
    tag: u32,
    out: &[Option<Vec<u8>>],
    expect: &[bool],
) -> Result<Vec<Option<Vec<u8>>>, ShadowError> {
    let me = comm.rank();
    let mut got = vec![None; comm.size()];
    for peer in (0..comm.size()).filter(|&p| p != me) {
        got[peer] = pair_exchange(comm, peer, tag, out[peer].as_deref(), expect[peer])?;
    }
    Ok(got)
}

/// The band and the position in it of every unit, for a light partition of `shape`.
fn placement(shape: &[usize]) -> Vec<(usize, usize, usize)> {
    let mut out = Vec::new();
    let mut first = 0;
    for (band, &n) in shape.iter().enumerate() {
        out.extend((0..n).map(|col| (band, col, first)));
        first += n;
    }
    out
}

/// Composites the units' intermediate images (`frags`: this unit's, `width × height`) by
/// direct send for a light partition of `shape` (units per band) and gathers the final image
/// at rank 0 (`Some` there, `None` elsewhere).
pub(crate) fn direct_send(
    comm: &dyn Communicator,
    shape: &[usize],
    width: usize,
    height: usize,
    frags: &[Fragment],
    back_to_front: bool,
) -> Result<Option<Image>, ShadowError> {
    let (n, me) = (comm.size(), comm.rank());
    let place = placement(shape);
    if place.len() != n {
        return Err(ShadowError::Comm(sortfirst_comm::CommError::Mismatch(format!(
            "a light partition of {} units on {n}",
            place.len()
        ))));
    }
    let band_strip = |u: usize| {
        let (band, col, _) = place[u];
        strip(height, shape[band], col)
    };
    let (band, _, first) = place[me];
    let band_units = first..first + shape[band];

    // Stage 1: within the band.
    let mine = band_strip(me);
    let mut out = vec![None; n];
    let mut expect = vec![false; n];
    for u in band_units.clone().filter(|&u| u != me) {
        out[u] = Some(encode(frags, width, 0, band_strip(u)));
        expect[u] = true;
    }
    let got = exchange(comm, TAG_BAND, &out, &expect)?;
    let rows_len = mine.len() * width;
    let mut layers = vec![frags[mine.start * width..mine.end * width].to_vec()];
    for u in band_units.filter(|&u| u != me) {
        let mut layer = vec![Fragment::EMPTY; rows_len];
        decode_into(got[u].as_deref().unwrap_or_default(), u, width, &mine, &mut layer, mine.start)?;
        layers.push(layer);
    }
    let band_image = merge_layers(&layers, rows_len, back_to_front);

    // Stage 2: across bands, into the final strips.
    let fin = strip(height, n, me);
    let mut out = vec![None; n];
    let mut expect = vec![false; n];
    for u in (0..n).filter(|&u| u != me) {
        let part = overlap(&mine, &strip(height, n, u));
        if !part.is_empty() {
            out[u] = Some(encode(&band_image, width, mine.start, part));
        }
        expect[u] = !overlap(&band_strip(u), &fin).is_empty();
    }
    let got = exchange(comm, TAG_ACROSS, &out, &expect)?;
    let fin_len = fin.len() * width;
    let mut layers = vec![vec![Fragment::EMPTY; fin_len]; shape.len()];
    let own = overlap(&mine, &fin);
    if !own.is_empty() {
        layers[band][(own.start - fin.start) * width..(own.end - fin.start) * width]
            .copy_from_slice(&band_image[(own.start - mine.start) * width..(own.end - mine.start) * width]);
    }
    for u in (0..n).filter(|&u| expect[u]) {
        let rows = overlap(&band_strip(u), &fin);
        decode_into(got[u].as_deref().unwrap_or_default(), u, width, &rows, &mut layers[place[u].0], fin.start)?;
    }
    let final_strip = merge_layers(&layers, fin_len, back_to_front);

    // The final strips at rank 0.
    let all = comm.gather(&encode(&final_strip, width, fin.start, fin.clone()), 0)?;
    let Some(all) = all else {
        return Ok(None);
    };
    let mut image = vec![Fragment::EMPTY; width * height];
    for (u, bytes) in all.iter().enumerate() {
        decode_into(bytes, u, width, &strip(height, n, u), &mut image, 0)?;
    }
    Ok(Some(Image { width, height, pixels: image.iter().map(|f| f.rgba).collect() }))
}

/// Per pixel, the fragments of all `layers` (each `len` long) composited in slice order.
fn merge_layers(layers: &[Vec<Fragment>], len: usize, back_to_front: bool) -> Vec<Fragment> {
    let mut runs = Vec::with_capacity(layers.len());
    (0..len)
        .map(|i| {
            runs.clear();
            runs.extend(layers.iter().map(|l| l[i]));
            merge(&mut runs, back_to_front)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn arb_fragment() -> impl Strategy<Value = Rgba> {
        (0.0f32..1.0, 0.0f32..1.0, 0.0f32..1.0, 0.0f32..1.0).prop_map(|(r, g, b, a)| [r * a, g * a, b * a, a])
    }

    proptest! {
        /// Compositing runs of samples and then the runs in key order equals compositing all
        /// samples in slice order, in both directions (the operator is associative).
        #[test]
        fn runs_composite_like_the_samples(samples in prop::collection::vec(arb_fragment(), 1..24), cut in 0usize..24, cut2 in 0usize..24, btf: bool) {
            let n = samples.len();
            let (a, b) = (cut.min(n).min(cut2.min(n)), cut.min(n).max(cut2.min(n)));
            let mut whole = Fragment::EMPTY;
            let mut runs = [Fragment::EMPTY; 3];
            for (k, &c) in samples.iter().enumerate() {
                whole.add(c, k as u32, btf);
                let run = if k < a { 0 } else if k < b { 1 } else { 2 };
                runs[run].add(c, k as u32, btf);
            }
            runs.reverse(); // the order runs arrive in does not matter
            let merged = merge(&mut runs, btf);
            for i in 0..4 {
                prop_assert!((merged.rgba[i] - whole.rgba[i]).abs() < 1e-5);
            }
            prop_assert_eq!(merged.key, 0);
        }
    }

    #[test]
    fn blocks_round_trip_and_reject_bad_peers() {
        let (w, h) = (7, 6);
        let mut frags = vec![Fragment::EMPTY; w * h];
        frags[2 * w + 3] = Fragment { rgba: [0.1, 0.2, 0.3, 0.4], key: 5 };
        frags[4 * w + 1] = Fragment { rgba: [0.5, 0.0, 0.0, 0.5], key: 9 };
        let bytes = encode(&frags, w, 0, 0..h);
        assert_eq!(bytes.len(), HEADER_BYTES + 3 * 3 * FRAGMENT_BYTES);
        let mut back = vec![Fragment::EMPTY; w * h];
        decode_into(&bytes, 1, w, &(0..h), &mut back, 0).unwrap();
        assert_eq!(back, frags);
        assert_eq!(encode(&frags, w, 0, 5..6).len(), HEADER_BYTES);
        assert!(decode_into(&bytes, 1, w, &(3..h), &mut back, 0).is_err(), "outside its rows");
        for cut in 0..bytes.len() {
            assert!(decode_into(&bytes[..cut], 1, w, &(0..h), &mut back, 0).is_err());
        }
        let mut nan = bytes.clone();
        nan[HEADER_BYTES..HEADER_BYTES + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        assert!(matches!(decode_into(&nan, 2, w, &(0..h), &mut back, 0), Err(ShadowError::Malformed { from: 2, .. })));
    }
}
