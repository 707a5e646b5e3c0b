//! One ray in voxel coordinates, the state it carries (colour, sample index, brick DDA) and the
//! sample lattice `t_k = k * dt` every ray shares.

use crate::dda::Dda;
use crate::image::Rgba;
use glam::Vec3;
use sortfirst_volume::bricks::MACROCELL;

/// A ray in voxel coordinates, with what every brick it crosses needs.
pub(crate) struct Ray {
    pub(super) o: Vec3,
    pub(super) d: Vec3,
    pub(super) inv_d: Vec3,
    /// The world direction (for shading).
    pub(super) dir: Vec3,
    /// Per axis: the ray moves up (1), down (-1) or not at all (0), and 1.0 where it moves up ...
    pub(super) step: [i32; 3],
    pub(super) up: [f32; 3],
    /// ... and the change of `t` per macrocell, and its smallest value: the ray stays within
    /// `n` macrocells (per axis) of where it is for `n` times that.
    pub(super) macro_t_delta: [f32; 3],
    pub(super) macro_t_min: f32,
}

impl Ray {
    /// Inlined, so that it is compiled inside the kernel's `Kernel::call` with the march.
    #[inline(always)]
    pub(super) fn new(o: Vec3, d: Vec3, dir: Vec3) -> Self {
        let inv_d = d.recip();
        let macro_t_delta = [0, 1, 2].map(|a| (MACROCELL as f32 * inv_d[a]).abs());
        let step = [0, 1, 2].map(|a| {
            if d[a] > 0.0 {
                1
            } else if d[a] < 0.0 {
                -1
            } else {
                0
            }
        });
        Ray {
            o,
            d,
            inv_d,
            dir,
            step,
            up: step.map(|s| if s > 0 { 1.0 } else { 0.0 }),
            macro_t_delta,
            macro_t_min: macro_t_delta[0].min(macro_t_delta[1]).min(macro_t_delta[2]),
        }
    }
}

/// A box in voxel coordinates.
#[derive(Clone, Copy, Debug)]
pub(super) struct Bounds {
    pub(super) lo: Vec3,
    pub(super) hi: Vec3,
}

impl Bounds {
    /// The smallest box holding both.
    pub(super) fn union(self, o: Bounds) -> Bounds {
        Bounds { lo: self.lo.min(o.lo), hi: self.hi.max(o.hi) }
    }

    /// The part of `[ta, tb]` where `ray` is inside the box (slabs; where the ray does not
    /// move along an axis, inside means between the faces), if any. Rounding moves the ends by
    /// far less than the voxel the boxes here are widened by.
    #[inline(always)]
    pub(super) fn clip(&self, ray: &Ray, ta: f32, tb: f32) -> Option<(f32, f32)> {
        let (mut t0, mut t1) = (ta, tb);
        for a in 0..3 {
            if ray.step[a] == 0 {
                if ray.o[a] < self.lo[a] || ray.o[a] > self.hi[a] {
                    return None;
                }
            } else {
                let ta = (self.lo[a] - ray.o[a]) * ray.inv_d[a];
                let tb = (self.hi[a] - ray.o[a]) * ray.inv_d[a];
                let (near, far) = if ta < tb { (ta, tb) } else { (tb, ta) };
                t0 = if near > t0 { near } else { t0 };
                t1 = if far < t1 { far } else { t1 };
            }
        }
        (t0 < t1).then_some((t0, t1))
    }
}

/// The accumulated colour of a ray and where it is on its sample lattice.
#[derive(Clone, Debug)]
pub(super) struct RayState {
    /// Premultiplied colour and opacity.
    pub(super) rgba: Rgba,
    /// Index of the next sample: `t = k * dt`.
    pub(super) k: u32,
    pub(super) done: bool,
}

/// Where one ray stands between the passes of [`crate::passes::render_pass`].
#[derive(Clone, Debug)]
pub(crate) enum Slot {
    /// Not started.
    Fresh,
    /// Stopped in front of the brick its DDA is on, which the last pass did not hold.
    Waiting(Waiting),
    /// Finished (terminated or out of the volume): its colour over the background.
    Done(Rgba),
}

/// A ray stopped in front of a brick: everything needed to go on exactly as if it had not
/// stopped (the brick DDA itself, not a position to restart it from, so that every later
/// boundary falls where it would have).
#[derive(Clone, Debug)]
pub(crate) struct Waiting {
    pub(super) state: RayState,
    pub(super) dda: Dda,
    /// Where the segment in the awaited brick starts, and where the ray leaves the visible box.
    pub(super) t: f32,
    pub(super) t1: f32,
    /// Where a coarse level's last sample stops standing for the steps after it (the clip's
    /// end: see `march::Coarse`).
    pub(super) tw: f32,
}

impl Waiting {
    /// The brick the ray waits for.
    pub(crate) fn brick(&self) -> usize {
        self.dda.index()
    }
}

/// The sample lattice of every ray: sample `k` at `t = k * dt`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Lattice {
    pub(super) dt: f32,
    inv_dt: f32,
}

impl Lattice {
    pub(super) fn new(dt: f32) -> Self {
        Lattice { dt, inv_dt: 1.0 / dt }
    }

    /// The first sample index `k' >= k` with `k' * dt >= t`: an estimate, then corrected with
    /// the float expression that places samples, so skipping to `t` equals marching to it
    /// (whatever the estimate: `n * dt` grows with `n`).
    #[inline(always)]
    pub(super) fn skip_to(&self, k: u32, t: f32) -> u32 {
        let dt = self.dt;
        // One past the truncation, so at least `ceil(t / dt)` and at most one more (`ceil` is a
        // libm call on x86-64 CPUs before SSE4.1, the scalar kernel's target).
        let mut n = ((t * self.inv_dt) as u32).saturating_add(1).max(k);
        while n > k && (n - 1) as f32 * dt >= t {
            n -= 1;
        }
        while (n as f32) * dt < t {
            n += 1;
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skip_to_matches_the_sampling_loop() {
        for &dt in &[0.5f32, 0.3, 0.123] {
            for i in 0..500 {
                let t = i as f32 * 0.0371;
                let mut k = 0u32;
                while (k as f32) * dt < t {
                    k += 1;
                }
                assert_eq!(Lattice::new(dt).skip_to(0, t), k, "t {t} dt {dt}");
            }
        }
    }
}
