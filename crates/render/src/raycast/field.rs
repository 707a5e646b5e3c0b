//! Sampling: a brick's stored block (owned voxels plus ghost layers) as a trilinear field, one
//! sample at a time, and its central-difference gradient for shading. The batched kernels in
//! [`super::kernel`] compute the same samples eight at a time.

use super::ray::Ray;
use glam::Vec3;
use sortfirst_volume::{Brick, Scalar};

/// The stored block of a brick as a trilinear field: where it starts and its extent.
pub(super) struct FieldGeometry {
    /// First stored voxel (voxel coordinates).
    pub(super) slo: Vec3,
    pub(super) sx: usize,
    pub(super) sxy: usize,
    /// Largest first voxel of a cell per axis (`extent - 2`) and largest coordinate (`extent - 1`).
    pub(super) max_cell: [usize; 3],
    pub(super) lim: Vec3,
    /// Whether voxel offsets (and so extents) fit `i32` lanes: any brick under 2^31 stored
    /// voxels (the x86-64 SIMD kernel's gathers).
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub(super) offsets_fit_i32: bool,
}

impl FieldGeometry {
    pub(super) fn new(brick: &Brick) -> Self {
        let vec = |v: [usize; 3]| Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32);
        let ext = brick.stored_dims;
        FieldGeometry {
            slo: vec(brick.stored_lo),
            sx: ext[0],
            sxy: ext[0] * ext[1],
            max_cell: ext.map(|e| e - 2),
            lim: vec(ext.map(|e| e - 1)),
            offsets_fit_i32: ext.iter().product::<usize>() <= i32::MAX as usize,
        }
    }
}

/// A brick's stored samples as a trilinear field in stored-voxel coordinates, for one ray.
pub(crate) struct Field<'a, T> {
    pub(super) data: &'a [T],
    pub(super) g: &'a FieldGeometry,
    /// The ray origin relative to the first stored voxel.
    pub(super) ol: Vec3,
}

impl<T: Scalar> Field<'_, T> {
    /// The sample position of `ray` at `t` in stored-voxel coordinates.
    #[inline(always)]
    pub(super) fn position(&self, ray: &Ray, t: f32) -> Vec3 {
        self.ol + ray.d * t
    }

    /// The first stored voxel of the cell of `p` (clamped to the stored block) and the position
    /// inside it.
    #[inline(always)]
    fn cell(&self, p: Vec3) -> (usize, [f32; 3]) {
        let g = self.g;
        let (ix, fx) = cell_and_fraction(p.x, g.lim.x, g.max_cell[0]);
        let (iy, fy) = cell_and_fraction(p.y, g.lim.y, g.max_cell[1]);
        let (iz, fz) = cell_and_fraction(p.z, g.lim.z, g.max_cell[2]);
        (ix + g.sx * iy + g.sxy * iz, [fx, fy, fz])
    }

    /// Trilinear interpolation in the cell whose first voxel is `b` (from [`Field::cell`]).
    #[inline(always)]
    fn trilinear(&self, b: usize, [fx, fy, fz]: [f32; 3]) -> f32 {
        let (sx, sxy) = (self.g.sx, self.g.sxy);
        debug_assert!(b + sxy + sx + 1 < self.data.len());
        // SAFETY: `b` comes from `cell`, whose clamping keeps every corner of the cell inside
        // the stored block: `ix <= sx - 2`, `iy <= sy - 2`, `iz <= sz - 2` and
        // `data.len() == sx * sy * sz`, so the farthest corner `b + sxy + sx + 1` is in bounds.
        let at = |o: usize| unsafe { self.data.get_unchecked(b + o) }.to_f32();
        let c000 = at(0);
        let c100 = at(1);
        let c010 = at(sx);
        let c110 = at(sx + 1);
        let c001 = at(sxy);
        let c101 = at(sxy + 1);
        let c011 = at(sxy + sx);
        let c111 = at(sxy + sx + 1);
        let c00 = c000 + fx * (c100 - c000);
        let c10 = c010 + fx * (c110 - c010);
        let c01 = c001 + fx * (c101 - c001);
        let c11 = c011 + fx * (c111 - c011);
        let c0 = c00 + fy * (c10 - c00);
        let c1 = c01 + fy * (c11 - c01);
        c0 + fz * (c1 - c0)
    }

    /// Trilinear sample at `p` (clamped to the stored block).
    #[inline(always)]
    pub(super) fn sample(&self, p: Vec3) -> f32 {
        let (b, f) = self.cell(p);
        self.trilinear(b, f)
    }

    /// Central differences of the trilinear field, one voxel either side, per voxel (inlined,
    /// so that it is compiled inside the kernel's [`super::kernel::Kernel::call`]).
    #[inline(always)]
    pub(super) fn gradient(&self, p: Vec3) -> Vec3 {
        let f = |q: Vec3| self.sample(q);
        Vec3::new(
            (f(p + Vec3::X) - f(p - Vec3::X)) * 0.5,
            (f(p + Vec3::Y) - f(p - Vec3::Y)) * 0.5,
            (f(p + Vec3::Z) - f(p - Vec3::Z)) * 0.5,
        )
    }
}

/// The cell of coordinate `x` clamped to `[0, lim]` (at most `max_cell`) and the position inside
/// it, in `[0, 1]`.
#[inline(always)]
fn cell_and_fraction(x: f32, lim: f32, max_cell: usize) -> (usize, f32) {
    // Written as comparisons so NaN becomes 0 and each clamp is one instruction.
    let x = if x > 0.0 { x } else { 0.0 };
    let x = if x < lim { x } else { lim };
    // SAFETY: x is finite and in [0, lim], lim < 2^31 (a stored block extent).
    let i = (unsafe { x.to_int_unchecked::<u32>() } as usize).min(max_cell);
    (i, x - i as f32)
}
