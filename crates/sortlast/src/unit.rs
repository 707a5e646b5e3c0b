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
    let mut bounds: Option<([usize; 3], [usize; 3])> = None;
    for b in region.bricks(grid).filter(|&b| vis.brick_nonempty[b]) {
        let (lo, hi) = grid.owned(grid.coords(b));
        let (blo, bhi) = bounds.get_or_insert((lo, hi));
        *blo = std::array::from_fn(|a| blo[a].min(lo[a]));
        *bhi = std::array::from_fn(|a| bhi[a].max(hi[a]));
    }
    let (lo, hi) = bounds?;
    let (origin, spacing) = (Vec3::from(source.origin()), Vec3::from(source.spacing()));
    let world = |v: [usize; 3], pad: f32| origin + (Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32) + pad) * spacing;
    Some([world(lo, -1.0), world(hi, 1.0)])
}
