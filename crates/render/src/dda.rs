//! Ray traversal of regular grids: the box a ray crosses and a 3D DDA that yields, front to
//! back, the cells (bricks or macrocells) a ray passes through and where it leaves each.

use glam::Vec3;

/// The parametric interval where the ray `o + t d` is inside `[0, far]` with `t >= 0`.
#[inline]
pub fn intersect_box(o: Vec3, d: Vec3, far: Vec3) -> Option<(f32, f32)> {
    let mut t0 = 0.0f32;
    let mut t1 = f32::INFINITY;
    for a in 0..3 {
        if d[a] == 0.0 {
            if o[a] < 0.0 || o[a] > far[a] {
                return None;
            }
        } else {
            let inv = 1.0 / d[a];
            let ta = (0.0 - o[a]) * inv;
            let tb = (far[a] - o[a]) * inv;
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
    }
    (t0 < t1 && far.min_element() > 0.0).then_some((t0, t1))
}

/// A 3D DDA over a grid of cells of `size` starting at `lo`, the last cell per axis ending at
/// `far`: yields the cells a ray crosses, front to back, and the `t` where it leaves each.
pub struct Dda {
    cell: [i32; 3],
    step: [i32; 3],
    t_next: [f32; 3],
    counts: [i32; 3],
    o: Vec3,
    inv_d: Vec3,
    lo: Vec3,
    size: f32,
    far: Vec3,
}

impl Dda {
    /// The DDA of the ray `o + t d` (`inv_d = 1 / d`, per component) from parameter `t`.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub fn new(o: Vec3, d: Vec3, inv_d: Vec3, t: f32, lo: Vec3, size: f32, counts: [usize; 3], far: Vec3) -> Self {
        let p = o + d * t;
        let inv_size = 1.0 / size;
        let mut dda = Dda {
            cell: [0; 3],
            step: [0; 3],
            t_next: [f32::INFINITY; 3],
            counts: counts.map(|c| c as i32),
            o,
            inv_d,
            lo,
            size,
            far,
        };
        for a in 0..3 {
            // `max`/`min` map NaN to 0, so the value is finite and within the grid.
            let c = ((p[a] - lo[a]) * inv_size).floor().max(0.0).min((counts[a] - 1) as f32);
            // SAFETY: c is finite and in [0, counts - 1].
            dda.cell[a] = unsafe { c.to_int_unchecked::<i32>() };
            dda.step[a] = if d[a] > 0.0 {
                1
            } else if d[a] < 0.0 {
                -1
            } else {
                0
            };
            dda.t_next[a] = dda.next_boundary_t(a);
        }
        dda
    }

    #[inline]
    fn next_boundary_t(&self, a: usize) -> f32 {
        let c = match self.step[a] {
            1 => self.cell[a] + 1,
            -1 => self.cell[a],
            _ => return f32::INFINITY,
        };
        let x = (self.lo[a] + c as f32 * self.size).min(self.far[a]);
        (x - self.o[a]) * self.inv_d[a]
    }

    #[inline]
    pub fn exit_t(&self) -> f32 {
        self.t_next[0].min(self.t_next[1]).min(self.t_next[2])
    }

    #[inline]
    pub fn cell_usize(&self) -> [usize; 3] {
        self.cell.map(|c| c as usize)
    }

    /// Steps into the next cell; `false` when the ray leaves the grid.
    #[inline]
    pub fn advance(&mut self) -> bool {
        let a = if self.t_next[0] <= self.t_next[1] && self.t_next[0] <= self.t_next[2] {
            0
        } else if self.t_next[1] <= self.t_next[2] {
            1
        } else {
            2
        };
        self.cell[a] += self.step[a];
        if self.cell[a] < 0 || self.cell[a] >= self.counts[a] {
            return false;
        }
        self.t_next[a] = self.next_boundary_t(a);
        true
    }
}
