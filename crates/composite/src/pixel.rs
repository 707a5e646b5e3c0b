//! Premultiplied RGBA, the compositing operator, and 8-bit quantisation.

/// Premultiplied RGBA (`[r, g, b, a]`), colours already multiplied by their opacity.
pub type Rgba = [f32; 4];

/// Premultiplied `front` over `back`: `front + (1 − front.alpha) · back`, every channel. Every
/// mode composites with it (sort-last's pieces, the shadows' fragments and samples, a final
/// piece over its background), so compositing the same pixels in the same order gives the same
/// bits whichever mode does it.
#[inline]
pub fn over(front: Rgba, back: Rgba) -> Rgba {
    let k = 1.0 - front[3];
    std::array::from_fn(|c| front[c] + k * back[c])
}

/// [`over`] for opacity alone (a light buffer's texel): `front + (1 − front) · back`, the same
/// arithmetic as [`over`]'s alpha channel.
#[inline]
pub fn over_alpha(front: f32, back: f32) -> f32 {
    front + (1.0 - front) * back
}

/// The 8-bit value of a channel: as it is (no gamma), clamped to [0, 1], rounded to nearest.
#[inline]
pub fn to_u8(c: f32) -> u8 {
    (c.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// A pixel in 8 bits ([`to_u8`] per channel).
#[inline]
pub fn to_rgba8(p: Rgba) -> [u8; 4] {
    p.map(to_u8)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pixel() -> impl Strategy<Value = Rgba> {
        (0.0f32..=1.0, [0.0f32..=1.0, 0.0f32..=1.0, 0.0f32..=1.0]).prop_map(|(a, c)| [c[0] * a, c[1] * a, c[2] * a, a])
    }

    proptest! {
        #[test]
        fn over_is_associative(a in pixel(), b in pixel(), c in pixel()) {
            let (l, r) = (over(over(a, b), c), over(a, over(b, c)));
            for i in 0..4 {
                prop_assert!((l[i] - r[i]).abs() <= 1e-6, "{:?} vs {:?}", l, r);
            }
        }

        #[test]
        fn over_alpha_is_overs_alpha_channel(a in pixel(), b in pixel()) {
            prop_assert_eq!(over_alpha(a[3], b[3]).to_bits(), over(a, b)[3].to_bits());
        }
    }

    #[test]
    fn quantisation_clamps_and_rounds() {
        assert_eq!([-1.0, 0.0, 0.5 / 255.0, 1.0, 7.0].map(to_u8), [0, 0, 1, 255, 255]);
        assert_eq!(to_rgba8([0.2, 0.4, 0.6, 1.0]), [51, 102, 153, 255]);
        // A transparent front leaves the back as it is; an opaque one hides it.
        let back = [0.25, 0.5, 0.125, 0.5];
        assert_eq!(over([0.0; 4], back), back);
        assert_eq!(over([0.1, 0.2, 0.3, 1.0], back), [0.1, 0.2, 0.3, 1.0]);
    }
}
