//! A fractal-noise cloud with little occlusion: fractional Brownian motion (fBm) of 3D gradient
//! noise, thresholded so that most of the volume is empty or faint with wispy structure, inside a
//! soft spherical falloff so the border of the volume is exactly empty.
//!
//! The noise is Perlin's improved gradient noise (SIGGRAPH 2002) with the permutation table
//! replaced by an integer hash of the lattice point, so it needs no random number generator and
//! is the same on every machine.

/// Number of noise octaves summed.
const OCTAVES: u32 = 6;
/// Lattice cells of the first octave across the half-extent of the cube.
const BASE_FREQUENCY: f64 = 3.0;
/// Noise below this (after the falloff) is empty space.
const THRESHOLD: f64 = -0.05;
/// Scale from noise above the threshold to density.
const GAIN: f64 = 2.0;
/// The falloff is 1 inside this radius (of the half-extent)...
const FALLOFF_INNER: f64 = 0.5;
/// ...and 0 from this radius on, so the border (radius >= 1) is empty.
const FALLOFF_OUTER: f64 = 0.98;

/// The cloud's density at `p` in `[-1, 1]^3`, in `[0, 1]`.
pub fn density(p: [f64; 3]) -> f64 {
    let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    let falloff = 1.0 - smoothstep(FALLOFF_INNER, FALLOFF_OUTER, r);
    if falloff <= 0.0 {
        return 0.0;
    }
    // The falloff thins the cloud towards its edge rather than dimming it.
    ((fbm(p) - THRESHOLD - 0.25 * (1.0 - falloff)) * GAIN * falloff).clamp(0.0, 1.0)
}

/// Sum of `OCTAVES` octaves of noise, each of twice the frequency and half the amplitude of the
/// last, normalised to about `[-1, 1]`.
fn fbm(p: [f64; 3]) -> f64 {
    let (mut sum, mut amplitude, mut frequency, mut norm) = (0.0, 1.0, BASE_FREQUENCY, 0.0);
    for octave in 0..OCTAVES {
        // A per-octave offset keeps the octaves' lattices from lining up at the origin.
        let shift = 17.31 * octave as f64;
        sum += amplitude * gradient_noise(p.map(|c| c * frequency + shift), octave);
        norm += amplitude;
        amplitude *= 0.5;
        frequency *= 2.0;
    }
    sum / norm
}

/// Gradient noise at `p` (lattice units), in about `[-1, 1]`, 0 at every lattice point.
fn gradient_noise(p: [f64; 3], seed: u32) -> f64 {
    let cell = p.map(f64::floor);
    let f: [f64; 3] = std::array::from_fn(|a| p[a] - cell[a]);
    let c = cell.map(|v| v as i64);
    let w = f.map(fade);
    let mut acc = 0.0;
    for corner in 0..8 {
        let o = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
        let g = gradient(hash([c[0] + o[0], c[1] + o[1], c[2] + o[2]], seed));
        let mut dot = 0.0;
        let mut weight = 1.0;
        for a in 0..3 {
            let d = f[a] - o[a] as f64;
            dot += g[a] * d;
            weight *= if o[a] == 1 { w[a] } else { 1.0 - w[a] };
        }
        acc += weight * dot;
    }
    acc
}

/// One of the 12 edge directions of a cube (Perlin 2002), picked by the hash's top bits.
fn gradient(h: u64) -> [f64; 3] {
    const G: [[f64; 3]; 16] = [
        [1.0, 1.0, 0.0],
        [-1.0, 1.0, 0.0],
        [1.0, -1.0, 0.0],
        [-1.0, -1.0, 0.0],
        [1.0, 0.0, 1.0],
        [-1.0, 0.0, 1.0],
        [1.0, 0.0, -1.0],
        [-1.0, 0.0, -1.0],
        [0.0, 1.0, 1.0],
        [0.0, -1.0, 1.0],
        [0.0, 1.0, -1.0],
        [0.0, -1.0, -1.0],
        [1.0, 1.0, 0.0],
        [-1.0, 1.0, 0.0],
        [0.0, -1.0, 1.0],
        [0.0, -1.0, -1.0],
    ];
    G[(h >> 60) as usize]
}

/// A well-mixed 64-bit hash of a lattice point: a linear combination with odd constants, then
/// the SplitMix64 finaliser.
fn hash(c: [i64; 3], seed: u32) -> u64 {
    let mut h = (c[0] as u64)
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add((c[1] as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F))
        .wrapping_add((c[2] as u64).wrapping_mul(0x1656_67B1_9E37_79F9))
        .wrapping_add((seed as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93));
    h ^= h >> 30;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 27;
    h = h.wrapping_mul(0x94D0_49BB_1331_11EB);
    h ^ (h >> 31)
}

/// Perlin's quintic fade `6t^5 - 15t^4 + 10t^3`: C2-continuous noise.
fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// 0 below `lo`, 1 above `hi`, the cubic Hermite ramp between.
fn smoothstep(lo: f64, hi: f64, x: f64) -> f64 {
    let t = ((x - lo) / (hi - lo)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_vanishes_on_the_lattice_and_stays_bounded() {
        assert_eq!(gradient_noise([3.0, -2.0, 7.0], 1), 0.0);
        let mut extreme = 0.0f64;
        for n in 0..20_000 {
            let t = n as f64 * 0.0137;
            extreme = extreme.max(gradient_noise([t, 0.7 * t - 3.1, 5.3 - 0.3 * t], 2).abs());
        }
        assert!(extreme > 0.3 && extreme <= 1.5, "noise extreme {extreme}");
    }

    #[test]
    fn hash_spreads_neighbours() {
        let a = hash([0, 0, 0], 0);
        assert_ne!(a, hash([1, 0, 0], 0));
        assert_ne!(a, hash([0, 0, 0], 1));
    }
}
