//! The 3D Shepp–Logan head phantom, "Modified Shepp-Logan" contrast: CT-like, with a bright
//! skull that occludes almost everything inside it.
//!
//! Source: the table of `phantom3d.m` by Matthias Schabel (MATLAB Central File Exchange 9416,
//! 2005), which takes the ellipsoids of Kak & Slaney's 3D extension of Shepp & Logan's 1974
//! phantom with the higher-contrast intensities of Toft (1996, pp. 199–200), as MATLAB's
//! 2D `phantom('Modified Shepp-Logan')` does. The value at a point is the sum of the intensities
//! `A` of the ellipsoids containing it, clamped to `[0, 1]`: 1 for the skull, 0.2 for the brain,
//! 0 for the two dark ventricles, 0.3 for the small bright features.
//!
//! Like `phantom3d`, a point `p` lies in an ellipsoid when `q = R p` satisfies
//! `sum(((q - centre) / semi_axes)^2) <= 1`, with `R` the z-x-z Euler rotation of angles
//! (`phi`, `theta`, `psi`); the centre is thus given in the rotated frame. Table axes: `x` along
//! `i`, `y` along `j`, `z` along `k`.

use super::math::sin_cos;
use std::sync::LazyLock;

/// The ellipsoids, one row each:
/// `A, a, b, c, x0, y0, z0, phi, theta, psi` = additive intensity, semi-axes along x, y, z,
/// centre, Euler angles in degrees. Coordinates in the normalised cube `[-1, 1]^3`.
#[rustfmt::skip]
pub const ELLIPSOIDS: [[f64; 10]; 10] = [
    //  A      a       b      c      x0      y0      z0    phi  theta  psi
    [ 1.0, 0.6900, 0.920, 0.810,  0.00,  0.0000,  0.00,   0.0, 0.0,  0.0],
    [-0.8, 0.6624, 0.874, 0.780,  0.00, -0.0184,  0.00,   0.0, 0.0,  0.0],
    [-0.2, 0.1100, 0.310, 0.220,  0.22,  0.0000,  0.00, -18.0, 0.0, 10.0],
    [-0.2, 0.1600, 0.410, 0.280, -0.22,  0.0000,  0.00,  18.0, 0.0, 10.0],
    [ 0.1, 0.2100, 0.250, 0.410,  0.00,  0.3500, -0.15,   0.0, 0.0,  0.0],
    [ 0.1, 0.0460, 0.046, 0.050,  0.00,  0.1000,  0.25,   0.0, 0.0,  0.0],
    [ 0.1, 0.0460, 0.046, 0.050,  0.00, -0.1000,  0.25,   0.0, 0.0,  0.0],
    [ 0.1, 0.0460, 0.023, 0.050, -0.08, -0.6050,  0.00,   0.0, 0.0,  0.0],
    [ 0.1, 0.0230, 0.023, 0.020,  0.00, -0.6060,  0.00,   0.0, 0.0,  0.0],
    [ 0.1, 0.0230, 0.046, 0.020,  0.06, -0.6050,  0.00,   0.0, 0.0,  0.0],
];

/// An ellipsoid ready for the inside test: intensity, rotation rows, centre, 1 / semi-axes.
struct Ellipsoid {
    intensity: f64,
    rotation: [[f64; 3]; 3],
    centre: [f64; 3],
    inv_axes: [f64; 3],
}

static PREPARED: LazyLock<Vec<Ellipsoid>> = LazyLock::new(|| ELLIPSOIDS.iter().map(prepare).collect());

fn prepare(row: &[f64; 10]) -> Ellipsoid {
    let [(sphi, cphi), (sth, cth), (spsi, cpsi)] = [row[7], row[8], row[9]].map(|deg| sin_cos(deg.to_radians()));
    Ellipsoid {
        intensity: row[0],
        rotation: [
            [cpsi * cphi - cth * sphi * spsi, cpsi * sphi + cth * cphi * spsi, spsi * sth],
            [-spsi * cphi - cth * sphi * cpsi, -spsi * sphi + cth * cphi * cpsi, cpsi * sth],
            [sth * sphi, -sth * cphi, cth],
        ],
        centre: [row[4], row[5], row[6]],
        inv_axes: [1.0 / row[1], 1.0 / row[2], 1.0 / row[3]],
    }
}

/// The phantom at `p` in the normalised cube `[-1, 1]^3`, in `[0, 1]`.
pub fn density(p: [f64; 3]) -> f64 {
    let mut sum = 0.0;
    for e in PREPARED.iter() {
        let mut d = 0.0;
        for a in 0..3 {
            let r = e.rotation[a];
            let q = r[0] * p[0] + r[1] * p[1] + r[2] * p[2];
            let t = (q - e.centre[a]) * e.inv_axes[a];
            d += t * t;
        }
        if d <= 1.0 {
            sum += e.intensity;
        }
    }
    sum.clamp(0.0, 1.0)
}
