//! The Marschner–Lobb test signal (Marschner & Lobb, "An evaluation of reconstruction filters for
//! volume rendering", IEEE Visualization 1994): a slow ramp along z modulated by radial ripples
//! close to the Nyquist rate of a 40^3 grid, so any reconstruction error shows as distorted rings.
//!
//! `rho(x, y, z) = (1 - sin(pi z / 2) + alpha (1 + rho_r(sqrt(x^2 + y^2)))) / (2 (1 + alpha))`,
//! `rho_r(r) = cos(2 pi f_M cos(pi r / 2))`, on `[-1, 1]^3`, values in `[0, 1]`.

use super::math::sin_cos;
use std::f64::consts::{FRAC_PI_2, PI};

/// The ripple frequency `f_M` of the original paper.
pub const F_M: f64 = 6.0;
/// The ripple amplitude `alpha` of the original paper.
pub const ALPHA: f64 = 0.25;

/// The signal at `p` in `[-1, 1]^3`, in `[0, 1]`.
pub fn density(p: [f64; 3]) -> f64 {
    let [x, y, z] = p;
    let r = (x * x + y * y).sqrt();
    let rho_r = sin_cos(2.0 * PI * F_M * sin_cos(FRAC_PI_2 * r).1).1;
    (1.0 - sin_cos(FRAC_PI_2 * z).0 + ALPHA * (1.0 + rho_r)) / (2.0 * (1.0 + ALPHA))
}
