//! Image pieces on the wire: a rectangle of the screen and its pixels, raw or run-length
//! encoded.
//!
//! Two pixel formats travel:
//! - **partials** between units while compositing: premultiplied RGBA as `u16` fixed point,
//!   each channel `round(c / scale · 65535)` with one `scale ≥ 1` per piece (the largest channel,
//!   so shaded colours above 1 survive). A quantisation step is `scale / 65535`, so the few
//!   transfers a pixel makes (one in direct send, at most `⌊log2 N⌋ + 1` in binary swap with its
//!   fold) keep the final image within one 8-bit step of compositing in `f32` throughout, at
//!   half the bytes of `f32` (8-bit pieces would drift by a step per transfer);
//! - **finals** to the display unit: 8-bit RGBA with the background applied (as the
//!   single-process renderer writes them and as `sortfirst-cluster`'s sub-images travel).
//!
//! Layout (little endian): `encoding: u8` (0 raw, 1 run-length), `x0, y0, width, height: u32`,
//! for partials `scale: f32`, then the pixels. Run-length encoding (IceT's active-pixel
//! encoding) codes the pixels row by row, x fastest, as runs `empty: u32, literal: u32, literal
//! pixels` (`sortfirst_composite::encode_runs`), where an empty pixel is the format's
//! transparent value (partials: all channels 0; finals: the background with alpha 0); it is
//! lossless. Decoding checks every length and run against the rectangle, which the receiver
//! checks before allocating anything.

use sortfirst_composite::{decode_runs, encode_runs, over, to_u8, Rect, Rgba};

const RAW: u8 = 0;
const RLE: u8 = 1;
/// `encoding` and the rectangle.
const HEADER: usize = 1 + 16;

/// Bytes per pixel of a partial (`u16` RGBA) and of a final (RGBA8).
const PARTIAL_PIXEL: usize = 8;
const FINAL_PIXEL: usize = 4;

/// The rectangle of a piece, checked by the receiver before the pixels are decoded.
pub(crate) struct Header<'a> {
    pub(crate) rect: Rect,
    rle: bool,
    rest: &'a [u8],
}

/// Reads the encoding and rectangle of `payload`.
pub(crate) fn header(payload: &[u8]) -> Result<Header<'_>, String> {
    if payload.len() < HEADER {
        return Err(format!("{} bytes, shorter than the {HEADER}-byte header", payload.len()));
    }
    let rle = match payload[0] {
        RAW => false,
        RLE => true,
        e => return Err(format!("unknown encoding {e}")),
    };
    let field = |i: usize| u32::from_le_bytes(payload[1 + 4 * i..5 + 4 * i].try_into().expect("4 bytes")) as usize;
    let rect = Rect::new(field(0), field(1), field(2), field(3));
    Ok(Header { rect, rle, rest: &payload[HEADER..] })
}

fn put_header(out: &mut Vec<u8>, rect: Rect, rle: bool) {
    out.push(if rle { RLE } else { RAW });
    for v in [rect.x0, rect.y0, rect.width, rect.height] {
        out.extend_from_slice(&(v as u32).to_le_bytes());
    }
}

/// Appends `pixels` (`bpp` bytes each) raw or run-length encoded, runs of `empty` skipped.
fn put_pixels(out: &mut Vec<u8>, pixels: &[u8], bpp: usize, empty: &[u8], rle: bool) {
    if rle {
        encode_runs(out, pixels, bpp, empty);
    } else {
        out.extend_from_slice(pixels);
    }
}

/// Decodes the `n` pixels (`bpp` bytes each) of `body`, which must hold exactly them.
fn take_pixels(body: &[u8], n: usize, bpp: usize, empty: &[u8], rle: bool) -> Result<Vec<u8>, String> {
    if !rle {
        if body.len() != n * bpp {
            return Err(format!("{} pixel bytes for {n} pixels of {bpp} bytes", body.len()));
        }
        return Ok(body.to_vec());
    }
    decode_runs(body, n, bpp, empty).map_err(|e| e.to_string())
}

/// A partial on the wire (see the module docs).
pub(crate) fn encode_partial(rect: Rect, pixels: &[Rgba], rle: bool) -> Vec<u8> {
    debug_assert_eq!(pixels.len(), rect.area());
    let scale = pixels.iter().flatten().fold(1.0f32, |m, &c| m.max(c));
    let k = 65535.0 / scale;
    let bytes: Vec<u8> =
        pixels.iter().flatten().flat_map(|&c| ((c * k).round().clamp(0.0, 65535.0) as u16).to_le_bytes()).collect();
    let mut out = Vec::with_capacity(HEADER + 4 + bytes.len());
    put_header(&mut out, rect, rle);
    out.extend_from_slice(&scale.to_le_bytes());
    put_pixels(&mut out, &bytes, PARTIAL_PIXEL, &[0; PARTIAL_PIXEL], rle);
    out
}

/// The pixels of a partial whose header is `h`.
pub(crate) fn decode_partial(h: &Header) -> Result<Vec<Rgba>, String> {
    let Some((scale, body)) = h.rest.split_first_chunk::<4>() else {
        return Err("the scale is cut off".into());
    };
    let scale = f32::from_le_bytes(*scale);
    if !(scale.is_finite() && scale >= 1.0) {
        return Err(format!("scale {scale} is not a finite number of at least 1"));
    }
    let bytes = take_pixels(body, h.rect.area(), PARTIAL_PIXEL, &[0; PARTIAL_PIXEL], h.rle)?;
    let k = scale / 65535.0;
    Ok(bytes
        .chunks_exact(PARTIAL_PIXEL)
        .map(|p| std::array::from_fn(|c| u16::from_le_bytes([p[2 * c], p[2 * c + 1]]) as f32 * k))
        .collect())
}

/// An empty final pixel: the background, transparent.
pub(crate) fn background_pixel(background: [f32; 3]) -> [u8; FINAL_PIXEL] {
    [to_u8(background[0]), to_u8(background[1]), to_u8(background[2]), 0]
}

/// A final piece on the wire: `pixels` with `background` behind them, in 8 bits.
pub(crate) fn encode_final(rect: Rect, pixels: &[Rgba], background: [f32; 3], rle: bool) -> Vec<u8> {
    debug_assert_eq!(pixels.len(), rect.area());
    let bytes: Vec<u8> = pixels
        .iter()
        .flat_map(|&p| {
            // Over the background with alpha 0, so that the alpha channel stays the piece's.
            let [r, g, b, _] = over(p, [background[0], background[1], background[2], 0.0]);
            [r, g, b, p[3]].map(to_u8)
        })
        .collect();
    let mut out = Vec::with_capacity(HEADER + bytes.len());
    put_header(&mut out, rect, rle);
    put_pixels(&mut out, &bytes, FINAL_PIXEL, &background_pixel(background), rle);
    out
}

/// Pastes a final piece into the `width` × `height` RGBA8 `image`.
pub(crate) fn paste_final(
    image: &mut [u8],
    width: usize,
    height: usize,
    payload: &[u8],
    background: [f32; 3],
) -> Result<(), String> {
    let h = header(payload)?;
    let r = h.rect;
    if r.x0.saturating_add(r.width) > width || r.y0.saturating_add(r.height) > height {
        return Err(format!("rectangle {r:?} outside the {width}x{height} screen"));
    }
    let px = take_pixels(h.rest, r.area(), FINAL_PIXEL, &background_pixel(background), h.rle)?;
    let row_bytes = r.width * FINAL_PIXEL;
    for (row, src) in px.chunks_exact(row_bytes.max(1)).take(r.height).enumerate() {
        let dst = ((r.y0 + row) * width + r.x0) * FINAL_PIXEL;
        image[dst..dst + row_bytes].copy_from_slice(src);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Pixels with runs of transparent ones, as partial images have.
    fn pixels() -> impl Strategy<Value = (Rect, Vec<Rgba>)> {
        (0usize..5, 0usize..5, 0usize..12, 0usize..9).prop_flat_map(|(x0, y0, w, h)| {
            let n = w * h;
            let px = prop_oneof![
                2 => Just([0.0f32; 4]),
                3 => [0.0f32..1.2, 0.0f32..1.2, 0.0f32..1.2, 0.0f32..1.0],
            ];
            (Just(Rect::new(x0, y0, w, h)), proptest::collection::vec(px, n))
        })
    }

    proptest! {
        #[test]
        fn partials_round_trip_within_a_quantisation_step((rect, px) in pixels(), rle in any::<bool>()) {
            let payload = encode_partial(rect, &px, rle);
            let h = header(&payload).unwrap();
            prop_assert_eq!(h.rect, rect);
            let got = decode_partial(&h).unwrap();
            prop_assert_eq!(got.len(), px.len());
            for (g, p) in got.iter().zip(&px) {
                for c in 0..4 {
                    prop_assert!((g[c] - p[c]).abs() <= 1.2 / 65535.0, "{:?} vs {:?}", g, p);
                }
                // Empty stays exactly empty.
                if *p == [0.0; 4] {
                    prop_assert_eq!(*g, [0.0; 4]);
                }
            }
            // The run-length and raw encodings decode to the same pixels.
            let other = encode_partial(rect, &px, !rle);
            prop_assert_eq!(decode_partial(&header(&other).unwrap()).unwrap(), got);
        }

        #[test]
        fn finals_round_trip_exactly((rect, px) in pixels(), rle in any::<bool>(), bg in [0.0f32..1.0, 0.0f32..1.0, 0.0f32..1.0]) {
            let (w, h) = (rect.x0 + rect.width, rect.y0 + rect.height);
            let mut want = vec![7u8; w * h * 4];
            paste_final(&mut want, w, h, &encode_final(rect, &px, bg, false), bg).unwrap();
            let mut got = vec![7u8; w * h * 4];
            let payload = encode_final(rect, &px, bg, rle);
            paste_final(&mut got, w, h, &payload, bg).unwrap();
            prop_assert_eq!(&got, &want);
            for y in 0..h {
                for x in 0..w {
                    let i = (y * w + x) * 4;
                    if rect.contains(x, y) {
                        let [r, g, b, a] = px[(y - rect.y0) * rect.width + (x - rect.x0)];
                        let k = 1.0 - a;
                        let expect = [r + k * bg[0], g + k * bg[1], b + k * bg[2], a].map(to_u8);
                        prop_assert_eq!(&got[i..i + 4], &expect[..]);
                    } else {
                        prop_assert_eq!(&got[i..i + 4], &[7u8; 4][..]);
                    }
                }
            }
        }
    }

    #[test]
    fn run_length_encoding_skips_empty_pixels() {
        let mut px = vec![[0.0f32; 4]; 100];
        px[50] = [0.5, 0.25, 0.0, 0.5];
        let raw = encode_partial(Rect::new(0, 0, 10, 10), &px, false);
        let rle = encode_partial(Rect::new(0, 0, 10, 10), &px, true);
        assert_eq!(raw.len(), HEADER + 4 + 100 * 8);
        // Two runs: 50 empty + 1 literal, then 49 empty + 0 literals.
        assert_eq!(rle.len(), HEADER + 4 + 2 * 8 + 8);
    }

    #[test]
    fn malformed_pieces_are_reported_not_panicked_on() {
        let rect = Rect::new(1, 2, 3, 2);
        let px = vec![[0.1, 0.2, 0.3, 0.4]; 6];
        let good = encode_partial(rect, &px, true);
        let decode = |p: &[u8]| header(p).and_then(|h| decode_partial(&h));
        assert!(decode(&good).is_ok());
        for cut in [0, 5, HEADER, HEADER + 3, HEADER + 4, good.len() - 1] {
            let e = decode(&good[..cut]).unwrap_err();
            assert!(!e.is_empty(), "cut at {cut}");
        }
        let mut bad = good.clone();
        bad[0] = 9;
        assert!(decode(&bad).unwrap_err().contains("encoding"));
        let mut bad = good.clone();
        bad[HEADER..HEADER + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        assert!(decode(&bad).unwrap_err().contains("scale"));
        // A run longer than the rectangle.
        let mut bad = good.clone();
        bad[HEADER + 4..HEADER + 8].copy_from_slice(&1000u32.to_le_bytes());
        assert!(decode(&bad).unwrap_err().contains("overrun"));
        // Trailing bytes.
        let mut bad = good.clone();
        bad.push(0);
        assert!(decode(&bad).unwrap_err().contains("after the last run"));
        // A final piece outside the screen, or with a huge rectangle.
        let fin = encode_final(rect, &px, [0.0; 3], false);
        let mut img = vec![0u8; 4 * 4 * 4];
        assert!(paste_final(&mut img, 4, 4, &fin, [0.0; 3]).is_ok());
        assert!(paste_final(&mut img, 3, 4, &fin, [0.0; 3]).unwrap_err().contains("outside"));
        let mut huge = fin.clone();
        huge[9..13].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(paste_final(&mut img, 4, 4, &huge, [0.0; 3]).is_err());
    }
}
