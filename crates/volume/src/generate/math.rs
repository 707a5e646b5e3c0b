//! Elementary functions computed with `+`, `-`, `*` and exact rounding only, so that generated
//! volumes are the same bit for bit on every machine: the platform's `sin`/`cos` (libm) may differ
//! in the last bit between systems, and a last-bit difference can flip a quantised voxel.

use std::f64::consts::FRAC_2_PI;

/// The first 33 bits of pi/2 (fdlibm's `pio2_1`, 1.5707963267341256): `k * PIO2_HI` is exact
/// for `|k| < 2^20`.
const PIO2_HI: f64 = f64::from_bits(0x3FF9_21FB_5440_0000);
/// pi/2 - `PIO2_HI` (fdlibm's `pio2_1t`, 6.077100506506192e-11).
const PIO2_LO: f64 = f64::from_bits(0x3DD0_B461_1A62_6331);

/// `1 / ((2n) (2n + 1))`: the ratios of successive terms of the sine series.
const SIN_STEPS: [f64; 8] =
    [1.0 / 6.0, 1.0 / 20.0, 1.0 / 42.0, 1.0 / 72.0, 1.0 / 110.0, 1.0 / 156.0, 1.0 / 210.0, 1.0 / 272.0];
/// `1 / ((2n - 1) (2n))`: the ratios of successive terms of the cosine series.
const COS_STEPS: [f64; 8] =
    [1.0 / 2.0, 1.0 / 12.0, 1.0 / 30.0, 1.0 / 56.0, 1.0 / 90.0, 1.0 / 132.0, 1.0 / 182.0, 1.0 / 240.0];

/// `(sin x, cos x)`, accurate to a few ulps for `|x| < 1e5` (the generators stay far below).
///
/// Cody–Waite reduction to `r` in `[-pi/4, pi/4]` and the quadrant, then Taylor polynomials in
/// Horner form whose truncation error at `|r| = pi/4` is below 1e-17.
pub(crate) fn sin_cos(x: f64) -> (f64, f64) {
    let k = (x * FRAC_2_PI).round();
    let r = (x - k * PIO2_HI) - k * PIO2_LO;
    let r2 = r * r;
    // sin r = r (1 - r^2/(2*3) (1 - r^2/(4*5) (1 - ...))), the same nesting for cos.
    let mut s = 1.0;
    for d in SIN_STEPS.iter().rev() {
        s = 1.0 - r2 * d * s;
    }
    let s = r * s;
    let mut c = 1.0;
    for d in COS_STEPS.iter().rev() {
        c = 1.0 - r2 * d * c;
    }
    match (k as i64).rem_euclid(4) {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sin_cos_matches_std() {
        let mut worst = 0.0f64;
        for n in -200_000..=200_000 {
            let x = n as f64 * 2.5e-4;
            let (s, c) = sin_cos(x);
            worst = worst.max((s - x.sin()).abs()).max((c - x.cos()).abs());
        }
        assert!(worst < 1e-15, "largest error {worst:e}");
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
    }
}
