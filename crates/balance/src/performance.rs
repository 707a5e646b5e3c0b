//! The performance-based balancer the paper compares against (§4.3, §6.2): the heuristic that
//! gives units that were slower in the previous frame less screen, in the manner of Equalizer's
//! load equalizer.

use crate::mesh::{assert_valid_shape, cumulative, equal_parts};
use crate::partition::Partition;
use crate::split_lines::damped_by_prefix;

/// The default damping (the paper gives none): lines move half-way to where the last frame's
/// times say they belong.
pub const DEFAULT_DAMPING: f64 = 0.5;

/// The next partition from the previous one and each unit's render time in it.
///
/// Each unit's time is taken as spread uniformly over its region's pixels. Summing these
/// densities over the previous regions gives a time per pixel row; the horizontal lines move so
/// that band `r` gets `shape[r] / N` of the total time. Then, per new band, the densities of the
/// previous regions clipped to the band's rows give a time per pixel column, and the band's
/// vertical lines (those of the same band in `prev`) move to equal shares of the band's time.
///
/// A line moves from its old position `old` towards that ideal position by the fraction
/// `damping` ∈ (0, 1] — `old + damping · (ideal − old)`, rounded to the nearest pixel: 1 jumps
/// straight there; smaller values trade speed for stability, since the uniform-density guess
/// overshoots when the cost is concentrated near a line, which makes undamped lines oscillate
/// (0.5, [`DEFAULT_DAMPING`], is a common choice). Lines lie on pixel boundaries (this balancer
/// needs no cost grid), keep every region at least one pixel wide and high when the screen has
/// room (`height ≥ R`, `width ≥ shape[r]`), and stay where they were when there is no time to
/// go by. Non-finite or negative times count as 0.
///
/// If `prev` is of another screen size or shape, the result is the uniform partition.
///
/// # Panics
/// If `unit_times.len() != prev.n_units()`, `damping` is not in (0, 1], the screen is empty,
/// or `shape` is invalid.
pub fn performance_partition(
    prev: &Partition,
    unit_times: &[f64],
    width: usize,
    height: usize,
    shape: &[usize],
    damping: f64,
) -> Partition {
    assert_valid_shape(shape);
    assert_eq!(unit_times.len(), prev.n_units(), "one time per unit of the previous partition");
    assert!(damping > 0.0 && damping <= 1.0, "damping {damping} must lie in (0, 1]");
    if (prev.width(), prev.height()) != (width, height) || prev.shape() != shape {
        return Partition::uniform(width, height, shape);
    }
    let regions = prev.regions();
    let density: Vec<f64> = regions
        .iter()
        .zip(unit_times)
        .map(|(r, &t)| if t.is_finite() && t > 0.0 && r.area() > 0 { t / r.area() as f64 } else { 0.0 })
        .collect();

    let mut row_time = vec![0.0; height];
    for (r, &d) in regions.iter().zip(&density) {
        row_time[r.y0..r.y0 + r.height].iter_mut().for_each(|t| *t += d * r.width as f64);
    }
    let row_bounds = damped_by_prefix(&prefix(&row_time), &cumulative(shape), prev.row_bounds(), damping);

    let col_bounds = row_bounds
        .windows(2)
        .enumerate()
        .map(|(band, rows)| {
            let mut col_time = vec![0.0; width];
            for (r, &d) in regions.iter().zip(&density) {
                let overlap = (r.y0 + r.height).min(rows[1]).saturating_sub(r.y0.max(rows[0]));
                col_time[r.x0..r.x0 + r.width].iter_mut().for_each(|t| *t += d * overlap as f64);
            }
            damped_by_prefix(&prefix(&col_time), &equal_parts(shape[band]), prev.col_bounds(band), damping)
        })
        .collect();
    Partition::from_valid_bounds(width, height, row_bounds, col_bounds)
}

/// `0, v0, v0 + v1, …`.
fn prefix(values: &[f64]) -> Vec<f64> {
    std::iter::once(0.0)
        .chain(values.iter().scan(0.0, |acc, &v| {
            *acc += v;
            Some(*acc)
        }))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::mesh_shape;
    use crate::partition::tests::{arb_partition, assert_covers_screen};
    use proptest::prelude::*;

    /// Per-pixel cost → each unit's time (its region's total cost).
    fn times(p: &Partition, cost: &impl Fn(usize, usize) -> f64) -> Vec<f64> {
        p.regions()
            .iter()
            .map(|r| {
                (r.y0..r.y0 + r.height)
                    .flat_map(|y| (r.x0..r.x0 + r.width).map(move |x| (x, y)))
                    .map(|(x, y)| cost(x, y))
                    .sum()
            })
            .collect()
    }

    fn imbalance(t: &[f64]) -> f64 {
        let max = t.iter().copied().fold(f64::MIN, f64::max);
        let mean = t.iter().sum::<f64>() / t.len() as f64;
        max / mean - 1.0
    }

    #[test]
    fn slow_unit_gets_less_screen() {
        let shape = [2, 2];
        let p = Partition::uniform(200, 100, &shape);
        for slow in 0..4 {
            let mut t = vec![1.0; 4];
            t[slow] = 3.0;
            for damping in [0.5, 1.0] {
                let next = performance_partition(&p, &t, 200, 100, &shape, damping);
                assert_covers_screen(&next);
                assert!(next.region(slow).area() < p.region(slow).area(), "slow unit {slow}: {next:?}");
                for fast in (0..4).filter(|&u| u != slow) {
                    assert!(next.region(fast).area() >= next.region(slow).area());
                }
            }
        }
    }

    #[test]
    fn equal_times_keep_the_partition() {
        let p = Partition::uniform(300, 200, &[3, 3]);
        assert_eq!(performance_partition(&p, &[2.0; 6], 300, 200, &[3, 3], 0.5), p);
        assert_eq!(performance_partition(&p, &[0.0; 6], 300, 200, &[3, 3], 1.0), p);
        // Another screen or shape starts over from the uniform split.
        assert_eq!(performance_partition(&p, &[1.0; 6], 200, 200, &[3, 3], 0.5), Partition::uniform(200, 200, &[3, 3]));
        assert_eq!(performance_partition(&p, &[1.0; 6], 300, 200, &[2, 4], 0.5), Partition::uniform(300, 200, &[2, 4]));
    }

    #[test]
    fn converges_for_a_static_cost() {
        let (w, h) = (320, 240);
        let shape = mesh_shape(9, w, h);
        // A bright blob off centre on a dim background, plus a fixed per-unit overhead.
        let cost = |x: usize, y: usize| {
            let (dx, dy) = ((x as f64 - 90.0) / 50.0, (y as f64 - 150.0) / 40.0);
            0.05 + (-(dx * dx + dy * dy)).exp()
        };
        let mut p = Partition::uniform(w, h, &shape);
        let start = imbalance(&times(&p, &cost));
        let mut history = Vec::new();
        for _ in 0..60 {
            let t = times(&p, &cost);
            history.push(imbalance(&t));
            p = performance_partition(&p, &t, w, h, &shape, DEFAULT_DAMPING);
            assert_covers_screen(&p);
        }
        let end = imbalance(&times(&p, &cost));
        println!("imbalance (max/mean − 1): start {start:.3}, end {end:.3}; history {history:.3?}");
        assert!(start > 1.0 && end < 0.1, "start {start}, end {end}");
        // Settled: a fixed point (every line's damped move rounds to zero).
        assert!(history[history.len() - 10..].windows(2).all(|h| h[0] == h[1]));
        assert_eq!(performance_partition(&p, &times(&p, &cost), w, h, &shape, DEFAULT_DAMPING), p);
    }

    proptest! {
        #[test]
        fn covers_every_pixel_once(
            p in arb_partition(), seed in any::<u64>(), damping in 0.05f64..=1.0, kind in 0u8..3,
        ) {
            let n = p.n_units();
            let t: Vec<f64> = (0..n).map(|u| match kind {
                0 => 0.0,
                1 => f64::from(u8::from(u as u64 == seed % n as u64)) * 10.0,
                _ => ((seed >> (u % 60)) & 0xf) as f64,
            }).collect();
            let next = performance_partition(&p, &t, p.width(), p.height(), &p.shape(), damping);
            assert_covers_screen(&next);
            // Every region keeps a pixel when the screen has room.
            let shape = p.shape();
            if p.height() >= shape.len() && shape.iter().all(|&s| p.width() >= s) {
                prop_assert!(next.regions().iter().all(|r| !r.is_empty()), "{:?}", next);
            }
        }

        #[test]
        fn uniform_restart_covers_every_pixel(w in 1usize..300, h in 1usize..300, n in 1usize..40) {
            let shape = mesh_shape(n, w, h);
            let prev = Partition::uniform(7, 5, &[1]);
            let next = performance_partition(&prev, &[1.0], w, h, &shape, 0.7);
            assert_covers_screen(&next);
        }
    }
}
