//! Stage 3 of a frame: each unit's sub-image, as 8-bit RGBA with runs of empty pixels encoded
//! by their length, gathered at the display unit and pasted into the final image; and the
//! partition drawn over an image (`--show-partition`).

use crate::error::ClusterError;
use sortfirst_balance::Partition;
use sortfirst_composite::{decode_runs, encode_runs, to_rgba8, to_u8, Rect, Rgba};

/// A unit's sub-image on the wire: its rectangle (4 × u32), the RGBA8 value of an empty pixel
/// (the background with alpha 0), then runs (`sortfirst_composite::encode_runs`): a u32 count
/// of empty pixels, a u32 count of literal pixels and those pixels (RGBA8), until the rectangle
/// (row-major) is covered. Empty space, often most of a unit's region, costs 8 bytes a run
/// instead of 4 a pixel.
pub fn encode(rect: Rect, pixels: &[Rgba], background: [f32; 3]) -> Vec<u8> {
    let empty = [to_u8(background[0]), to_u8(background[1]), to_u8(background[2]), 0];
    let mut out = Vec::with_capacity(28 + pixels.len());
    for v in [rect.x0, rect.y0, rect.width, rect.height] {
        out.extend_from_slice(&(v as u32).to_le_bytes());
    }
    out.extend_from_slice(&empty);
    let px: Vec<u8> = pixels.iter().flat_map(|&p| to_rgba8(p)).collect();
    encode_runs(&mut out, &px, 4, &empty);
    out
}

/// Pastes a sub-image ([`encode`]) into the `width` × `height` RGBA8 image `image`.
pub fn paste(image: &mut [u8], width: usize, height: usize, payload: &[u8]) -> Result<(), ClusterError> {
    let bad = |why: &str| ClusterError::Config(format!("malformed sub-image: {why}"));
    if payload.len() < 20 {
        return Err(bad("shorter than its header"));
    }
    let field = |i: usize| u32::from_le_bytes(payload[4 * i..4 * i + 4].try_into().expect("4 bytes")) as usize;
    let rect = Rect::new(field(0), field(1), field(2), field(3));
    if rect.x0.checked_add(rect.width).is_none_or(|x| x > width)
        || rect.y0.checked_add(rect.height).is_none_or(|y| y > height)
    {
        return Err(bad("rectangle outside the screen"));
    }
    let empty: [u8; 4] = payload[16..20].try_into().expect("4 bytes");
    let px = decode_runs(&payload[20..], rect.area(), 4, &empty).map_err(|e| bad(&e.to_string()))?;
    let row_bytes = rect.width * 4;
    for (row, src) in px.chunks_exact(row_bytes.max(1)).take(rect.height).enumerate() {
        let dst = ((rect.y0 + row) * width + rect.x0) * 4;
        image[dst..dst + row_bytes].copy_from_slice(src);
    }
    Ok(())
}

/// Draws the region boundaries of `partition` into an RGBA8 image, one colour per band.
pub fn draw_partition(image: &mut [u8], width: usize, partition: &Partition) {
    const COLOURS: [[u8; 3]; 4] = [[255, 220, 0], [0, 220, 255], [255, 80, 200], [120, 255, 80]];
    for (u, r) in partition.regions().iter().enumerate() {
        if r.is_empty() {
            continue;
        }
        let c = COLOURS[u % COLOURS.len()];
        let mut put = |x: usize, y: usize| {
            let i = (y * width + x) * 4;
            image[i..i + 3].copy_from_slice(&c);
            image[i + 3] = 255;
        };
        for x in r.x0..r.x0 + r.width {
            put(x, r.y0);
            put(x, r.y0 + r.height - 1);
        }
        for y in r.y0..r.y0 + r.height {
            put(r.x0, y);
            put(r.x0 + r.width - 1, y);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sub_images_round_trip_and_empty_runs_shrink_them() {
        let bg = [0.2, 0.4, 0.6];
        let rect = Rect::new(3, 2, 7, 5);
        let empty = [bg[0], bg[1], bg[2], 0.0];
        let pixels: Vec<Rgba> = (0..rect.area())
            .map(|i| if i % 9 < 5 { empty } else { [0.1 * (i % 7) as f32, 0.5, 1.0, 0.25 + 0.01 * i as f32] })
            .collect();
        let (w, h) = (12, 9);
        for px in [pixels.clone(), vec![empty; rect.area()], vec![[1.0, 0.0, 0.0, 1.0]; rect.area()]] {
            let payload = encode(rect, &px, bg);
            let mut got = vec![7u8; w * h * 4];
            paste(&mut got, w, h, &payload).unwrap();
            for y in 0..h {
                for x in 0..w {
                    let p = &got[(y * w + x) * 4..(y * w + x) * 4 + 4];
                    if rect.contains(x, y) {
                        let want = px[(y - rect.y0) * rect.width + x - rect.x0].map(|c| (c * 255.0).round() as u8);
                        assert_eq!(p, want, "pixel ({x}, {y})");
                    } else {
                        assert_eq!(p, [7; 4], "outside the rectangle");
                    }
                }
            }
        }
        assert_eq!(encode(rect, &vec![empty; rect.area()], bg).len(), 28, "an empty sub-image is one run");
        // Malformed payloads are errors, not panics.
        let good = encode(rect, &pixels, bg);
        let mut img = vec![0u8; w * h * 4];
        for cut in [0, 10, 19, 21, 27, good.len() - 1] {
            assert!(paste(&mut img, w, h, &good[..cut]).is_err(), "cut at {cut}");
        }
        let mut extra = good.clone();
        extra.push(0);
        assert!(paste(&mut img, w, h, &extra).is_err());
        assert!(paste(&mut img, 5, 5, &good).is_err(), "rectangle outside the screen");
    }
}
