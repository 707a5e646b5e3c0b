//! Per-pixel rendering cost for load balancing (paper §4.3): the world length of a pixel's ray
//! inside the non-empty bricks for the current transfer function, on a reduced grid where one
//! cost cell stands for `factor × factor` pixels (its ray passes through the block's centre).

use crate::dda::{intersect_box, Dda};
use crate::image::Rect;
use crate::visibility::Visibility;
use glam::Vec3;
use sortfirst_scene::camera::CameraFrame;
use sortfirst_scene::Ray;
use sortfirst_volume::BrickSource;

/// Cost cells per axis for a `width` × `height` screen at `factor` pixels per cell.
pub fn grid_dims(width: usize, height: usize, factor: usize) -> (usize, usize) {
    (width.div_ceil(factor), height.div_ceil(factor))
}

/// Costs of the cost cells `cells` (a rectangle in cost-grid coordinates), row by row.
pub fn cell_costs<S: BrickSource + ?Sized>(
    source: &S,
    vis: &Visibility,
    frame: &CameraFrame,
    factor: usize,
    cells: Rect,
) -> Vec<f32> {
    let mut out = Vec::with_capacity(cells.area());
    for cy in cells.y0..cells.y0 + cells.height {
        for cx in cells.x0..cells.x0 + cells.width {
            // The centre of the block's pixels (edge blocks may be smaller).
            let x0 = cx * factor;
            let y0 = cy * factor;
            let x1 = ((cx + 1) * factor).min(frame.width);
            let y1 = ((cy + 1) * factor).min(frame.height);
            let ray = frame.ray_through(0.5 * (x0 + x1) as f32, 0.5 * (y0 + y1) as f32);
            out.push(ray_cost(source, vis, ray));
        }
    }
    out
}

/// World length of `ray` inside non-empty bricks.
pub fn ray_cost<S: BrickSource + ?Sized>(source: &S, vis: &Visibility, ray: Ray) -> f32 {
    let grid = source.grid();
    let dims = grid.dims();
    let inv_spacing = Vec3::from(source.spacing()).recip();
    let o = (ray.origin - Vec3::from(source.origin())) * inv_spacing;
    let d = ray.dir * inv_spacing;
    let far = Vec3::new(dims[0] as f32 - 1.0, dims[1] as f32 - 1.0, dims[2] as f32 - 1.0);
    let Some((t0, t1)) = intersect_box(o, d, far) else {
        return 0.0;
    };
    let mut dda = Dda::new(o, d, d.recip(), t0, Vec3::ZERO, grid.brick_size() as f32, grid.counts(), far);
    let mut t = t0;
    let mut cost = 0.0;
    loop {
        let t_end = dda.exit_t().min(t1);
        if vis.brick_nonempty[dda.index()] {
            cost += (t_end - t).max(0.0);
        }
        if t_end >= t1 || !dda.advance() {
            return cost;
        }
        t = t_end;
    }
}
