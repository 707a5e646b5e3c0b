//! Stage 3 of a frame: each unit's sub-image, as 8-bit RGBA, gathered at the display unit and
//! pasted into the final image; and the partition drawn over an image (`--show-partition`).

use crate::error::ClusterError;
use sortfirst_balance::Partition;
use sortfirst_render::image::Rgba;
use sortfirst_render::Rect;

/// A unit's sub-image on the wire: its rectangle (4 × u32) and its pixels (RGBA8, row-major).
pub fn encode(rect: Rect, pixels: &[Rgba]) -> Vec<u8> {
    let mut out = Vec::with_capacity(16 + pixels.len() * 4);
    for v in [rect.x0, rect.y0, rect.width, rect.height] {
        out.extend_from_slice(&(v as u32).to_le_bytes());
    }
    for p in pixels {
        out.extend(p.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8));
    }
    out
}

/// Pastes a sub-image into the `width` × `height` RGBA8 image `image`.
pub fn paste(image: &mut [u8], width: usize, height: usize, payload: &[u8]) -> Result<(), ClusterError> {
    let bad = |why: &str| ClusterError::Config(format!("malformed sub-image: {why}"));
    if payload.len() < 16 {
        return Err(bad("shorter than its header"));
    }
    let field = |i: usize| u32::from_le_bytes(payload[4 * i..4 * i + 4].try_into().expect("4 bytes")) as usize;
    let rect = Rect::new(field(0), field(1), field(2), field(3));
    if rect.x0 + rect.width > width || rect.y0 + rect.height > height {
        return Err(bad("rectangle outside the screen"));
    }
    if payload.len() != 16 + rect.area() * 4 {
        return Err(bad("pixel count disagrees with its rectangle"));
    }
    let px = &payload[16..];
    for row in 0..rect.height {
        let dst = ((rect.y0 + row) * width + rect.x0) * 4;
        image[dst..dst + rect.width * 4].copy_from_slice(&px[row * rect.width * 4..(row + 1) * rect.width * 4]);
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
