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
        if inside(e, p) {
            sum += e.intensity;
        }
    }
    sum.clamp(0.0, 1.0)
}

/// Whether `p` lies in `e`: `sum(((R p − centre) / semi_axes)²) <= 1`, the one test of
/// [`density`] and [`fill_row`].
#[inline]
fn inside(e: &Ellipsoid, p: [f64; 3]) -> bool {
    let mut d = 0.0;
    for a in 0..3 {
        let r = e.rotation[a];
        let q = r[0] * p[0] + r[1] * p[1] + r[2] * p[2];
        let t = (q - e.centre[a]) * e.inv_axes[a];
        d += t * t;
    }
    d <= 1.0
}

/// [`density`] along one row: `out[i] = density([xs[i], y, z])` bit for bit, for `xs` the
/// row's evenly spaced, increasing coordinates `(2i − last) / last` (as the generators
/// sample). Along a row each ellipsoid covers one interval, found from the roots of its
/// quadratic; the voxels within two of either root are tested exactly as [`density`] tests
/// them (where rounding can decide), the voxels between are inside, and every voxel's
/// intensities are summed in the table's order, as [`density`] sums them. About a hundred
/// times faster than testing every voxel against every ellipsoid.
pub fn fill_row(xs: &[f64], y: f64, z: f64, out: &mut [f64]) {
    let n = xs.len();
    out.fill(0.0);
    if n == 0 {
        return;
    }
    let last = (n - 1).max(1) as f64;
    let index_of = |x: f64| (x * last + last) / 2.0;
    for e in PREPARED.iter() {
        // d(x) = Σ (α x + β)², the test's quantity along the row.
        let (mut qa, mut qb, mut qc) = (0.0, 0.0, 0.0);
        for a in 0..3 {
            let r = e.rotation[a];
            let alpha = r[0] * e.inv_axes[a];
            let beta = (r[1] * y + r[2] * z - e.centre[a]) * e.inv_axes[a];
            qa += alpha * alpha;
            qb += 2.0 * alpha * beta;
            qc += beta * beta;
        }
        let disc = qb * qb - 4.0 * qa * (qc - 1.0);
        let vertex = -qb / (2.0 * qa);
        let (x0, x1) = if disc >= 0.0 {
            let s = disc.sqrt();
            ((-qb - s) / (2.0 * qa), (-qb + s) / (2.0 * qa))
        } else if qc - qb * qb / (4.0 * qa) <= 1.0 + 1e-6 {
            (vertex, vertex)
        } else {
            continue;
        };
        let lo = index_of(x0).floor();
        let hi = index_of(x1).ceil();
        if hi < -2.0 || lo > n as f64 + 2.0 {
            continue;
        }
        let clamp = |v: f64| v.clamp(0.0, (n - 1) as f64) as usize;
        let test = |range: std::ops::RangeInclusive<usize>, out: &mut [f64]| {
            for i in range {
                if inside(e, [xs[i], y, z]) {
                    out[i] += e.intensity;
                }
            }
        };
        if hi - lo <= 6.0 {
            test(clamp(lo - 2.0)..=clamp(hi + 2.0), out);
            continue;
        }
        // Below lo − 2 and above hi + 2: outside; the zones around the roots: tested; between:
        // inside. Each voxel gets the ellipsoid's intensity once, in table order.
        let (a, b) = (lo - 2.0, lo + 2.0);
        let (c, d) = (hi - 2.0, hi + 2.0);
        if b >= 0.0 && a <= (n - 1) as f64 {
            test(clamp(a)..=clamp(b), out);
        }
        let (inner_lo, inner_hi) = (b + 1.0, c - 1.0);
        if inner_hi >= 0.0 && inner_lo <= (n - 1) as f64 && inner_lo <= inner_hi {
            for v in &mut out[clamp(inner_lo)..=clamp(inner_hi)] {
                *v += e.intensity;
            }
        }
        if d >= 0.0 && c <= (n - 1) as f64 {
            test(clamp(c)..=clamp(d), out);
        }
    }
    for v in out.iter_mut() {
        *v = v.clamp(0.0, 1.0);
    }
}

#[cfg(test)]
mod row_tests {
    use super::*;
    use crate::generate::normalized_coord;

    /// Row by row equals voxel by voxel, bit for bit, on grids of many sizes and parities
    /// (every row of small ones; rows through the small features of a large one).
    #[test]
    fn rows_equal_the_voxel_test() {
        let check = |nx: usize, ny: usize, nz: usize, rows: &dyn Fn(usize, usize) -> bool| {
            let xs: Vec<f64> = (0..nx).map(|i| normalized_coord(i, nx)).collect();
            let mut out = vec![0.0; nx];
            for k in 0..nz {
                for j in 0..ny {
                    if !rows(j, k) {
                        continue;
                    }
                    let (y, z) = (normalized_coord(j, ny), normalized_coord(k, nz));
                    fill_row(&xs, y, z, &mut out);
                    for (i, &x) in xs.iter().enumerate() {
                        assert_eq!(out[i].to_bits(), density([x, y, z]).to_bits(), "{nx}x{ny}x{nz} at ({i}, {j}, {k})");
                    }
                }
            }
        };
        for (nx, ny, nz) in [(1, 1, 1), (2, 2, 2), (3, 5, 4), (37, 20, 13), (64, 64, 64), (97, 61, 33), (255, 16, 9)] {
            check(nx, ny, nz, &|_, _| true);
        }
        check(2048, 512, 512, &|j, k| (j * 7 + k * 13) % 97 == 0);
    }
}
