//! The bricks a screen region's sub-frustum touches: what a sort-first unit must load (paper
//! §4.1, Fig. 4). Conservative: every brick a ray of the region can sample is included.

use crate::image::Rect;
use crate::visibility::Visibility;
use glam::Vec3;
use sortfirst_scene::camera::{CameraFrame, PixelOrder};
use sortfirst_volume::BrickSource;

/// The non-empty bricks whose box (widened by one voxel, for the ghost layer) meets the
/// sub-frustum of `rect`, in brick-index order: regions of the finest level, each non-empty
/// if the brick of its level of detail ([`BrickSource::lod`]) is.
pub fn frustum_bricks<S: BrickSource + ?Sized>(
    source: &S,
    vis: &Visibility,
    frame: &CameraFrame,
    rect: Rect,
) -> Vec<usize> {
    if rect.is_empty() {
        return Vec::new();
    }
    let planes = frame.sub_frustum(rect.x0, rect.x0 + rect.width, rect.y0, rect.y0 + rect.height);
    let grid = source.grid();
    (0..grid.n_bricks())
        .filter(|&b| vis.brick_nonempty[source.lod(b).id])
        .filter(|&b| {
            let (lo, hi) = grid.world_box(grid.coords(b), source.origin(), source.spacing(), 1.0);
            let (lo, hi) = (Vec3::from(lo), Vec3::from(hi));
            planes.iter().all(|p| {
                // The box corner farthest along the normal.
                let v = Vec3::select(p.normal.cmpge(Vec3::ZERO), hi, lo);
                p.normal.dot(v - p.point) >= 0.0
            })
        })
        .collect()
}

/// Sorts `bricks` into a front-to-back visibility order for the rays of `frame`: along every
/// ray, bricks appear in the order the ray crosses them. For perspective the grid is split into
/// the octants around the eye's brick (each axis: the eye's brick and beyond it, then the bricks
/// before it), octants in increasing bit order, and within an octant lexicographically by the
/// steps away from the eye, the axis most aligned with the view direction first (so that runs
/// of the order are slabs across the view: [`depth_chunks`]); a ray from the eye only ever moves
/// away from it along every axis, so it never returns to an earlier octant or step, whatever the
/// order of the axes. For parallel projection the single octant is given by the view direction.
pub fn sort_front_to_back<S: BrickSource + ?Sized>(source: &S, frame: &CameraFrame, bricks: &mut [usize]) {
    let key = order_key(source, frame);
    bricks.sort_by_key(|&b| key(b));
}

/// The key [`sort_front_to_back`] sorts by: (octant, steps along the major axis, then along
/// the other two).
fn order_key<'a, S: BrickSource + ?Sized>(
    source: &'a S,
    frame: &'a CameraFrame,
) -> impl Fn(usize) -> (u32, [i64; 3]) + 'a {
    let grid = source.grid();
    let counts = grid.counts().map(|c| c as i64);
    let spacing = Vec3::from(source.spacing());
    let origin = Vec3::from(source.origin());
    let bs = grid.brick_size() as f32;
    // The eye's brick along each axis (may lie outside the grid), or the view direction's sign.
    let eye: [i64; 3] = std::array::from_fn(|a| {
        let v = (frame.position[a] - origin[a]) / spacing[a] / bs;
        v.floor().clamp(-1.0, counts[a] as f32) as i64
    });
    let axes = axes_by_alignment(frame);
    move |b: usize| {
        let c = grid.coords(b).map(|x| x as i64);
        let mut octant = 0u32;
        let mut steps = [0i64; 3];
        for a in 0..3 {
            if frame.parallel {
                steps[a] = if frame.forward[a] >= 0.0 { c[a] } else { counts[a] - 1 - c[a] };
            } else if c[a] >= eye[a] {
                steps[a] = c[a] - eye[a];
            } else {
                octant |= 1 << a;
                steps[a] = eye[a] - 1 - c[a];
            }
        }
        (octant, axes.map(|a| steps[a]))
    }
}

/// The axes, most aligned with the view direction first (ties to the higher axis).
fn axes_by_alignment(frame: &CameraFrame) -> [usize; 3] {
    let mut axes = [2, 1, 0];
    axes.sort_by(|&a, &b| frame.forward[b].abs().total_cmp(&frame.forward[a].abs()));
    axes
}

/// Cuts a [`sort_front_to_back`] order into at most `n_chunks` consecutive chunks of whole
/// slabs (bricks of one octant at one step along the axis most aligned with the view), as
/// evenly as the slabs allow: the depth layers between which a unit tests for occlusion (§5.1).
pub fn depth_chunks<'o, S: BrickSource + ?Sized>(
    source: &S,
    frame: &CameraFrame,
    order: &'o [usize],
    n_chunks: usize,
) -> Vec<&'o [usize]> {
    let key = order_key(source, frame);
    let slab = |b: usize| {
        let (octant, steps) = key(b);
        (octant, steps[0])
    };
    // Where each slab starts in the order.
    let mut starts: Vec<usize> = (0..order.len()).filter(|&i| i == 0 || slab(order[i]) != slab(order[i - 1])).collect();
    starts.push(order.len());
    let n_slabs = starts.len() - 1;
    let n = n_chunks.clamp(1, n_slabs.max(1));
    (0..n).map(|c| &order[starts[c * n_slabs / n]..starts[(c + 1) * n_slabs / n]]).filter(|c| !c.is_empty()).collect()
}

/// The screen pixels whose rays can meet the world box `lo..hi`, as a rectangle: the
/// bounding rectangle of the projections of its 8 corners, widened by a pixel for rounding and
/// clamped to the screen. For perspective, a box reaching to or behind the eye's plane takes the
/// whole screen, and one wholly behind it none.
pub fn screen_footprint(frame: &CameraFrame, lo: Vec3, hi: Vec3) -> Rect {
    let full = Rect::full(frame.width, frame.height);
    let corners: [Vec3; 8] = std::array::from_fn(|i| {
        let pick = |bit: usize, a: usize| if i & bit != 0 { hi[a] } else { lo[a] };
        Vec3::new(pick(1, 0), pick(2, 1), pick(4, 2))
    });
    if !frame.parallel {
        let depth = corners.map(|c| frame.depth(c));
        if depth.iter().all(|&d| d < 0.0) {
            return Rect::default();
        }
        if depth.iter().any(|&d| d <= 0.0) {
            return full;
        }
    }
    // Continuous pixel coordinates (pixel `p` has its centre at `p + 0.5`).
    let mut u = [0.0f32; 8];
    let mut v = [0.0f32; 8];
    for (i, &c) in corners.iter().enumerate() {
        (u[i], v[i]) = frame.to_pixel(c, PixelOrder::Scaled);
    }
    if u.iter().chain(&v).any(|x| !x.is_finite()) {
        return full;
    }
    // Pixels with centres in [min, max], and one more each side; the casts saturate.
    let span = |p: &[f32; 8], len: usize| {
        let min = p.iter().copied().fold(f32::INFINITY, f32::min);
        let max = p.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let first = ((min.floor() - 1.0).max(0.0) as usize).min(len);
        let end = ((max.ceil() + 1.0).max(0.0) as usize).min(len);
        (first, end.max(first))
    };
    let (x0, x1) = span(&u, frame.width);
    let (y0, y1) = span(&v, frame.height);
    if x1 == x0 || y1 == y0 {
        return Rect::default();
    }
    Rect::new(x0, y0, x1 - x0, y1 - y0)
}

/// [`screen_footprint`] of brick `b`'s owned box widened by one voxel (what its samples span).
pub fn brick_footprint<S: BrickSource + ?Sized>(source: &S, frame: &CameraFrame, b: usize) -> Rect {
    let grid = source.grid();
    let (lo, hi) = grid.world_box(grid.coords(b), source.origin(), source.spacing(), 1.0);
    screen_footprint(frame, Vec3::from(lo), Vec3::from(hi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use sortfirst_scene::Camera;

    fn frame(position: [f32; 3], parallel: bool) -> CameraFrame {
        let cam = Camera {
            position,
            focal_point: [0.0; 3],
            view_up: [0.0, 0.0, 1.0],
            view_angle: 40.0,
            parallel_projection: parallel,
            parallel_scale: 20.0,
            mirrored: false,
        };
        cam.frame(80, 60)
    }

    /// Every pixel whose ray meets the box lies in the rectangle, and the rectangle is not
    /// much larger than the pixels that do.
    #[test]
    fn rect_holds_every_pixel_whose_ray_meets_the_box() {
        let boxes = [
            [Vec3::new(-5.0, -5.0, -5.0), Vec3::new(5.0, 5.0, 5.0)],
            [Vec3::new(2.0, -9.0, 1.0), Vec3::new(6.0, -1.0, 3.0)],
            [Vec3::new(-30.0, 20.0, -4.0), Vec3::new(-20.0, 30.0, 4.0)],
        ];
        for parallel in [false, true] {
            for pos in [[60.0, 10.0, 20.0], [-25.0, 40.0, 5.0], [3.0, -70.0, -30.0]] {
                let f = frame(pos, parallel);
                for b in boxes {
                    let r = screen_footprint(&f, b[0], b[1]);
                    let mut hit = None::<Rect>;
                    for py in 0..f.height {
                        for px in 0..f.width {
                            let ray = f.ray(px, py);
                            let o = ray.origin;
                            let inv = ray.dir.recip();
                            let (ta, tb) = ((b[0] - o) * inv, (b[1] - o) * inv);
                            let t0 = ta.min(tb).max_element().max(0.0);
                            let t1 = ta.max(tb).min_element();
                            if t0 < t1 {
                                assert!(r.contains(px, py), "pixel ({px}, {py}) meets {b:?} but is outside {r:?}");
                                let h = hit.get_or_insert(Rect::new(px, py, 1, 1));
                                let (x1, y1) = ((h.x0 + h.width).max(px + 1), (h.y0 + h.height).max(py + 1));
                                (h.x0, h.y0) = (h.x0.min(px), h.y0.min(py));
                                (h.width, h.height) = (x1 - h.x0, y1 - h.y0);
                            }
                        }
                    }
                    if let Some(h) = hit {
                        assert!(r.width <= h.width + 4 && r.height <= h.height + 4, "{r:?} much larger than {h:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn boxes_at_or_behind_the_eye() {
        let f = frame([10.0, 0.0, 0.0], false);
        // Around the eye: everything.
        assert_eq!(screen_footprint(&f, Vec3::splat(-20.0), Vec3::splat(20.0)), Rect::full(80, 60));
        // Wholly behind it: nothing.
        assert!(screen_footprint(&f, Vec3::new(12.0, -1.0, -1.0), Vec3::new(14.0, 1.0, 1.0)).is_empty());
        // Off screen to the side: nothing.
        assert!(screen_footprint(&f, Vec3::new(-1.0, 200.0, -1.0), Vec3::new(1.0, 202.0, 1.0)).is_empty());
    }
}
