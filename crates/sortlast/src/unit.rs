//! What one sort-last unit renders: only the bricks of its region, into the screen rectangle its
//! region can cover.
//!
//! A unit ray-casts with the frame's [`Visibility`] restricted to its region (every brick outside
//! marked empty), so the ray caster passes over the other units' bricks exactly as it passes over
//! culled ones: the samples of every ray stay on the one lattice `t_k = k · dt`, each sample is
//! taken by the unit owning the brick the brick walk assigns it to, and, the regions being
//! convex, a ray's samples of one region form one run. Compositing the units' partial rays in
//! visibility order therefore composites every sample of the single-process ray once, in order.

use crate::kd::BrickBox;
use glam::Vec3;
use sortfirst_render::Visibility;
use sortfirst_volume::BrickSource;

/// `vis` with every brick outside `region` marked empty (the macrocell tables are kept: the ray
/// caster reads them only for non-empty bricks).
pub fn restrict(source: &impl BrickSource, vis: &Visibility, region: &BrickBox) -> Visibility {
    let grid = source.grid();
    let mut out = vis.clone();
    for (b, nonempty) in out.brick_nonempty.iter_mut().enumerate() {
        *nonempty &= region.contains(grid.coords(b));
    }
    out
}

/// The world box of `vis`'s non-empty bricks inside `region`, widened by one voxel (the ray
/// caster may assign a sample a rounding error outside its brick); `None` if there are none.
pub fn content_box(source: &impl BrickSource, vis: &Visibility, region: &BrickBox) -> Option<[Vec3; 2]> {
    let grid = source.grid();
    let (origin, spacing) = (source.origin(), source.spacing());
    let mut bounds: Option<[Vec3; 2]> = None;
    for b in region.bricks(grid).filter(|&b| vis.brick_nonempty[b]) {
        // The union of the bricks' boxes is the box of the union of their positions (monotone).
        let (lo, hi) = grid.world_box(grid.coords(b), origin, spacing, 1.0);
        let (lo, hi) = (Vec3::from(lo), Vec3::from(hi));
        let [blo, bhi] = bounds.get_or_insert([lo, hi]);
        *blo = blo.min(lo);
        *bhi = bhi.max(hi);
    }
    bounds
}
