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

/// A grid for [`Dda`]: cells of `size` from `lo`, `counts` per axis, the last cell per axis
/// ending at `far`. Built once for the many rays that walk the same grid.
#[derive(Clone, Copy, Debug)]
pub struct DdaGrid {
    lo: Vec3,
    size: f32,
    inv_size: f32,
    /// The last cell index per axis, as a float (for clamping) and as an integer.
    last: Vec3,
    last_cell: [i32; 3],
    /// Linear index stride of each axis (x fastest).
    stride: [isize; 3],
    far: Vec3,
}

impl DdaGrid {
    pub fn new(lo: Vec3, size: f32, counts: [usize; 3], far: Vec3) -> Self {
        DdaGrid {
            lo,
            size,
            inv_size: 1.0 / size,
            last: Vec3::new((counts[0] - 1) as f32, (counts[1] - 1) as f32, (counts[2] - 1) as f32),
            last_cell: counts.map(|c| c as i32 - 1),
            stride: [1, counts[0] as isize, (counts[0] * counts[1]) as isize],
            far,
        }
    }
}

/// A 3D DDA over a grid of cells of `size` starting at `lo`, the last cell per axis ending at
/// `far`: yields the cells a ray crosses, front to back, and the `t` where it leaves each.
///
/// Boundary parameters advance by a constant step per cell (the last cell, which may be
/// shorter, is computed exactly). The small rounding this leaves only moves where one cell's
/// span ends and the next begins, identically for a given ray, so images do not depend on it;
/// bricks and macrocells keep one voxel of slack for it.
#[derive(Clone, Debug)]
pub struct Dda {
    t_next: [f32; 3],
    t_delta: [f32; 3],
    /// Steps left along each axis before the ray leaves the grid (`i32::MAX` where it does not
    /// move), so leaving is one test rather than a cell comparison per direction.
    left: [i32; 3],
    /// Linear index of the current cell (x fastest) and its change per step along each axis
    /// (signed by the ray's direction).
    index: isize,
    stride: [isize; 3],
    /// Where the ray leaves the grid along each axis it moves up (the exact last boundary),
    /// infinite for the others.
    far_t: [f32; 3],
}

impl Dda {
    /// The DDA of the ray `o + t d` (`inv_d = 1 / d`, per component) from parameter `t`.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub fn new(o: Vec3, d: Vec3, inv_d: Vec3, t: f32, lo: Vec3, size: f32, counts: [usize; 3], far: Vec3) -> Self {
        Self::in_grid(&DdaGrid::new(lo, size, counts, far), o, d, inv_d, t)
    }

    /// [`Dda::new`] on a prepared grid. Inlined, so that the ray caster's kernels compile it
    /// with their instruction sets.
    #[inline(always)]
    pub fn in_grid(grid: &DdaGrid, o: Vec3, d: Vec3, inv_d: Vec3, t: f32) -> Self {
        let p = o + d * t;
        let size = grid.size;
        let mut dda = Dda {
            t_next: [f32::INFINITY; 3],
            t_delta: [f32::INFINITY; 3],
            left: [i32::MAX; 3],
            index: 0,
            stride: grid.stride,
            far_t: [f32::INFINITY; 3],
        };
        for a in 0..3 {
            // `max`/`min` map NaN to 0, so the value is finite and within the grid; clamped to
            // `[0, last]` (`last` a whole number), truncation is `floor`, without the libm call
            // `floor` is on x86-64 CPUs before SSE4.1 (the scalar kernel's target).
            let c = ((p[a] - grid.lo[a]) * grid.inv_size).max(0.0).min(grid.last[a]);
            // SAFETY: c is finite and in [0, counts - 1].
            let c = unsafe { c.to_int_unchecked::<i32>() };
            dda.index += grid.stride[a] * c as isize;
            if d[a] > 0.0 {
                dda.left[a] = grid.last_cell[a] - c;
                let x = (grid.lo[a] + (c + 1) as f32 * size).min(grid.far[a]);
                dda.t_next[a] = (x - o[a]) * inv_d[a];
                dda.t_delta[a] = size * inv_d[a];
                dda.far_t[a] = (grid.far[a] - o[a]) * inv_d[a];
            } else if d[a] < 0.0 {
                dda.left[a] = c;
                dda.stride[a] = -grid.stride[a];
                dda.t_next[a] = (grid.lo[a] + c as f32 * size - o[a]) * inv_d[a];
                dda.t_delta[a] = -size * inv_d[a];
            }
        }
        dda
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
        // The axis of the nearest boundary, ties to the lowest axis.
        let [x, y, z] = self.t_next;
        let (yz, m) = if y <= z { (1, y) } else { (2, z) };
        let a = if x <= m { 0 } else { yz };
        // Constant indices only, so the state can stay in registers.
        let mut inside = false;
        for i in 0..3 {
            if i == a && self.left[i] != 0 {
                inside = true;
                self.left[i] -= 1;
                self.index += self.stride[i];
                // Entering the last cell upwards: its far side is the grid's far face, exactly.
                self.t_next[i] = if self.left[i] == 0 && self.far_t[i] < f32::INFINITY {
                    self.far_t[i]
                } else {
                    self.t_next[i] + self.t_delta[i]
                };
            }
        }
        inside
    }
}
