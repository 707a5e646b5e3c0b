//! Nested spherical shells for visibility tests: three thin shells of distinct values with empty
//! space between, so that a transfer function making one value opaque must hide everything
//! inside that shell, and making it transparent must reveal the next one.

/// The shells from the inside out: `(radius, value)`, radius in units of the half-extent of the
/// normalised cube `[-1, 1]^3` (the outer shell stays inside the volume, the border is empty).
pub const SHELLS: [(f64, f64); 3] = [(0.3, 0.9), (0.6, 0.6), (0.9, 0.3)];

/// Thickness of every shell: 4% of the half-extent.
pub const THICKNESS: f64 = 0.04;

/// The value at `p` in `[-1, 1]^3`: a shell's value within `THICKNESS / 2` of its radius, else 0.
pub fn density(p: [f64; 3]) -> f64 {
    let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    SHELLS.iter().find(|&&(radius, _)| (r - radius).abs() <= THICKNESS / 2.0).map_or(0.0, |&(_, value)| value)
}
