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
///
/// Boundary parameters advance by a constant step per cell (the last cell, which may be
/// shorter, is computed exactly). The small rounding this leaves only moves where one cell's
/// span ends and the next begins, identically for a given ray, so images do not depend on it;
/// bricks and macrocells keep one voxel of slack for it.
pub struct Dda {
    cell: [i32; 3],
    step: [i32; 3],
    t_next: [f32; 3],
    t_delta: [f32; 3],
    counts: [i32; 3],
    /// Linear index of `cell` (x fastest) and its change per step along each axis.
    index: isize,
    stride: [isize; 3],
    /// The ray in the grid's frame, for the exact last boundary.
    far_t: [f32; 3],
}

impl Dda {
    /// The DDA of the ray `o + t d` (`inv_d = 1 / d`, per component) from parameter `t`.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub fn new(o: Vec3, d: Vec3, inv_d: Vec3, t: f32, lo: Vec3, size: f32, counts: [usize; 3], far: Vec3) -> Self {
        let p = o + d * t;
        let inv_size = 1.0 / size;
        let mut cell = [0i32; 3];
        let mut step = [0i32; 3];
        let mut t_next = [f32::INFINITY; 3];
        let mut t_delta = [f32::INFINITY; 3];
        let mut far_t = [f32::INFINITY; 3];
        let stride = [1, counts[0] as isize, (counts[0] * counts[1]) as isize];
        for a in 0..3 {
            // `max`/`min` map NaN to 0, so the value is finite and within the grid.
            let c = ((p[a] - lo[a]) * inv_size).floor().max(0.0).min((counts[a] - 1) as f32);
            // SAFETY: c is finite and in [0, counts - 1].
            cell[a] = unsafe { c.to_int_unchecked::<i32>() };
            if d[a] > 0.0 {
                step[a] = 1;
                let x = (lo[a] + (cell[a] + 1) as f32 * size).min(far[a]);
                t_next[a] = (x - o[a]) * inv_d[a];
                t_delta[a] = size * inv_d[a];
                far_t[a] = (far[a] - o[a]) * inv_d[a];
            } else if d[a] < 0.0 {
                step[a] = -1;
                t_next[a] = (lo[a] + cell[a] as f32 * size - o[a]) * inv_d[a];
                t_delta[a] = -size * inv_d[a];
            }
        }
        let index = cell[0] as isize + stride[1] * cell[1] as isize + stride[2] * cell[2] as isize;
        Dda { cell, step, t_next, t_delta, counts: counts.map(|c| c as i32), index, stride, far_t }
    }

    /// Where the ray leaves the current cell.
    #[inline]
    pub fn exit_t(&self) -> f32 {
        self.t_next[0].min(self.t_next[1]).min(self.t_next[2])
    }

    /// Linear index of the current cell (x fastest).
    #[inline]
    pub fn index(&self) -> usize {
        self.index as usize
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
        let c = self.cell[a] + self.step[a];
        if c < 0 || c >= self.counts[a] {
            return false;
        }
        self.cell[a] = c;
        self.index += self.step[a] as isize * self.stride[a];
        self.t_next[a] =
            if self.step[a] > 0 && c == self.counts[a] - 1 { self.far_t[a] } else { self.t_next[a] + self.t_delta[a] };
        true
    }
}
