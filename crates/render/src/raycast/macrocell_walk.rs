//! Empty-space skipping inside one brick: a DDA over the brick's macrocells that yields the
//! intervals of a ray segment crossing runs of consecutive non-empty macrocells, leaping over
//! empty runs. Which samples an interval holds is the caller's business (the ray caster takes
//! them on its lattice), so another renderer walking the same bricks can reuse it.
//!
//! The intervals cover every part of the segment that a non-empty macrocell (or rounding at the
//! brick's faces) may make visible; what lies between them is proved transparent by the
//! macrocells' value ranges.

use super::ray::{Bounds, Ray};
use crate::visibility::MacroCells;
use glam::Vec3;
use sortfirst_volume::bricks::MACROCELL;
use sortfirst_volume::Brick;

/// A ray leaps over empty macrocells, rather than stepping through them, from a macrocell at
/// least this far (in macrocells) from any non-empty one: a leap costs a few steps.
const LEAP_DISTANCE: u8 = 3;

/// The macrocells of one brick as the walk needs them, gathered once per frame.
pub(super) struct MacrocellGrid<'a> {
    /// Per macrocell (x fastest): [`MacroCells::empty_distance`].
    distance: &'a [u8],
    /// The box of the non-empty macrocells (`None` if all are empty): outside it the brick is
    /// transparent.
    pub(super) occupied: Option<Bounds>,
    /// Owned range (voxel coordinates): the macrocell grid starts at `lo`, its last cells end
    /// at `hi`.
    lo: Vec3,
    hi: Vec3,
    /// Macrocells per axis, less one (as floats, for clamping, and as integers), and the linear
    /// index stride of each axis.
    last_cell: Vec3,
    last: [i32; 3],
    stride: [usize; 3],
}

impl<'a> MacrocellGrid<'a> {
    pub(super) fn new(brick: &Brick, cells: &'a MacroCells) -> Self {
        let counts = brick.macro_counts;
        assert_eq!(cells.len(), counts.iter().product::<usize>(), "one entry per macrocell");
        let vec = |v: [usize; 3]| Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32);
        // The macrocell index range of the non-empty cells, then their voxel extent.
        let range = cells.nonempty_box();
        // Widened by a voxel: a sample the brick DDA gives this brick may lie a rounding error
        // outside the brick, where none of its macrocells proves it transparent, so the box
        // must not cut it off.
        let occupied = range.map(|(cl, ch)| Bounds {
            lo: vec(std::array::from_fn(|a| brick.owned_lo[a] + cl[a] * MACROCELL)) - 1.0,
            hi: vec(std::array::from_fn(|a| (brick.owned_lo[a] + (ch[a] + 1) * MACROCELL).min(brick.owned_hi[a])))
                + 1.0,
        });
        MacrocellGrid {
            distance: cells.distances(),
            occupied,
            lo: vec(brick.owned_lo),
            hi: vec(brick.owned_hi),
            last_cell: vec(counts.map(|n| n - 1)),
            last: counts.map(|n| n as i32 - 1),
            stride: [1, counts[0], counts[0] * counts[1]],
        }
    }
}

/// The intervals `[start, end)` of a ray segment through one brick that cross runs of
/// non-empty macrocells, front to back (see the module's opening). Also counts the macrocell
/// segments walked and those of them skipped as empty, up to where the caller stopped.
pub(super) struct MacrocellRuns<'a> {
    grid: &'a MacrocellGrid<'a>,
    ray: &'a Ray,
    walk: MacroWalk,
    /// Where the current cell's segment starts, and where the segment ends.
    t: f32,
    tb: f32,
    /// Start of the current run of non-empty macrocells, if the ray is in one.
    run: Option<f32>,
    /// No cell left to walk: only the current run, if any, remains to be yielded.
    finished: bool,
    pub(super) segments: u64,
    pub(super) skipped: u64,
}

impl<'a> MacrocellRuns<'a> {
    /// The runs along `[ta, tb)` of `ray`, a segment the brick DDA gives this brick; only its
    /// part in the box of the non-empty macrocells is walked.
    #[inline(always)]
    pub(super) fn new(grid: &'a MacrocellGrid<'a>, ray: &'a Ray, ta: f32, tb: f32) -> Self {
        let clipped = grid.occupied.and_then(|b| b.clip(ray, ta, tb));
        let (ta, tb) = clipped.unwrap_or((ta, tb));
        MacrocellRuns {
            grid,
            ray,
            walk: if clipped.is_some() { MacroWalk::new(grid, ray, ta) } else { MacroWalk::NOWHERE },
            t: ta,
            tb,
            run: None,
            finished: clipped.is_none(),
            segments: 0,
            skipped: 0,
        }
    }

    /// Walks the current cell: the run it ends, if it is empty and one was open.
    #[inline(always)]
    fn visit(&mut self) -> Option<(f32, f32)> {
        let (a, t_exit) = self.walk.exit();
        self.segments += 1;
        // SAFETY: `MacroWalk` keeps `index` on a cell of the brick's macrocell grid, and
        // `distance` has one entry per cell (checked in `MacrocellGrid::new`).
        let distance = unsafe { *self.grid.distance.get_unchecked(self.walk.index) };
        let mut ended = None;
        if distance == 0 {
            self.run.get_or_insert(self.t);
        } else {
            self.skipped += 1;
            ended = self.run.take().map(|start| (start, self.t));
            if distance >= LEAP_DISTANCE {
                // Every cell within `distance - 1` of this one is empty, and so is the ray for
                // that many cells' worth of `t` past this cell's exit: leap there.
                let t_leap = t_exit + (distance - 1) as f32 * self.ray.macro_t_min;
                if t_leap >= self.tb {
                    self.finished = true;
                    return ended;
                }
                if t_leap > t_exit {
                    self.walk = MacroWalk::new(self.grid, self.ray, t_leap);
                    self.t = t_leap;
                    return ended;
                }
            }
        }
        if t_exit >= self.tb {
            self.finished = true;
        } else if !self.walk.step(a, &self.ray.macro_t_delta) {
            // Rounding ended the walk before `tb`: the rest belongs to this brick, and is
            // sampled rather than proved empty.
            self.run.get_or_insert(t_exit);
            self.finished = true;
        } else {
            self.t = t_exit;
        }
        ended
    }
}

impl Iterator for MacrocellRuns<'_> {
    type Item = (f32, f32);

    #[inline(always)]
    fn next(&mut self) -> Option<(f32, f32)> {
        while !self.finished {
            if let Some(run) = self.visit() {
                return Some(run);
            }
        }
        self.run.take().map(|start| (start, self.tb))
    }
}

/// A 3D DDA over the macrocells of one brick, started where a ray enters the brick. Unlike
/// the brick DDA, where a cell's span ends only decides what is skipped (and macrocell ranges
/// have a voxel of slack for it), so boundaries advance by a constant step throughout.
struct MacroWalk {
    /// Where the ray leaves the current cell along each axis (infinite where it does not move).
    t_next: [f32; 3],
    /// Steps left along each axis before the ray leaves the brick.
    left: [u32; 3],
    /// Change of `index` per step along each axis (signed by the ray's direction).
    stride: [isize; 3],
    /// Linear index of the current cell (x fastest).
    index: usize,
}

impl MacroWalk {
    /// The walk of a segment that misses every non-empty macrocell: never visited.
    const NOWHERE: MacroWalk = MacroWalk { t_next: [f32::INFINITY; 3], left: [0; 3], stride: [0; 3], index: 0 };

    #[inline(always)]
    fn new(grid: &MacrocellGrid, ray: &Ray, t: f32) -> Self {
        let size = MACROCELL as f32;
        let p = ray.o + ray.d * t;
        let mut walk = MacroWalk { t_next: [f32::INFINITY; 3], left: [0; 3], stride: [0; 3], index: 0 };
        for a in 0..3 {
            // The entry cell, clamped to the brick (rounding may put `p` just outside it);
            // written as comparisons so NaN becomes cell 0.
            let x = (p[a] - grid.lo[a]) * (1.0 / size);
            let x = if x > 0.0 { x } else { 0.0 };
            let x = if x < grid.last_cell[a] { x } else { grid.last_cell[a] };
            // SAFETY: x is finite and in [0, counts - 1].
            let c = unsafe { x.to_int_unchecked::<i32>() };
            walk.index += c as usize * grid.stride[a];
            // The boundary ahead: the far side of the cell moving up (the last cell may be
            // shorter), the near side moving down.
            let x = grid.lo[a] + (c as f32 + ray.up[a]) * size;
            let x = if x < grid.hi[a] { x } else { grid.hi[a] };
            let t = (x - ray.o[a]) * ray.inv_d[a];
            walk.t_next[a] = if ray.step[a] != 0 { t } else { f32::INFINITY };
            let up = ray.step[a] > 0;
            walk.left[a] = if up { grid.last[a] - c } else { c } as u32;
            walk.stride[a] = if up { grid.stride[a] as isize } else { -(grid.stride[a] as isize) };
        }
        walk
    }

    /// The axis of the nearest boundary (ties to the lowest axis) and where the ray crosses it.
    #[inline(always)]
    fn exit(&self) -> (usize, f32) {
        let [x, y, z] = self.t_next;
        let (yz, m) = if y <= z { (1, y) } else { (2, z) };
        if x <= m {
            (0, x)
        } else {
            (yz, m)
        }
    }

    /// Steps across the boundary of axis `a`; `false` when that leaves the brick.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // indexing by the loop constant keeps the state in registers
    fn step(&mut self, a: usize, t_delta: &[f32; 3]) -> bool {
        // Constant indices only, so the state stays in registers.
        let mut inside = false;
        for i in 0..3 {
            if i == a && self.left[i] > 0 {
                inside = true;
                self.left[i] -= 1;
                self.index = self.index.wrapping_add_signed(self.stride[i]);
                self.t_next[i] += t_delta[i];
            }
        }
        inside
    }
}
