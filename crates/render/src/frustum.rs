//! The bricks a screen region's sub-frustum touches: what a sort-first unit must load (paper
//! §4.1, Fig. 4). Conservative: every brick a ray of the region can sample is included.

use crate::image::Rect;
use crate::visibility::Visibility;
use glam::Vec3;
use sortfirst_scene::camera::CameraFrame;
use sortfirst_volume::BrickSource;

/// A half-space `n · (p - p0) >= 0`.
struct Plane {
    n: Vec3,
    p0: Vec3,
}

/// The side planes (and, for perspective, the plane through the eye) bounding the rays of
/// `rect`, facing inwards.
fn planes(frame: &CameraFrame, rect: Rect) -> Vec<Plane> {
    let aspect = frame.width as f32 / frame.height as f32;
    let sx = |x: usize| (2.0 * x as f32 / frame.width as f32 - 1.0) * aspect * frame.half_height;
    let sy = |y: usize| (1.0 - 2.0 * y as f32 / frame.height as f32) * frame.half_height;
    let (l, r) = (sx(rect.x0), sx(rect.x0 + rect.width));
    let (t, b) = (sy(rect.y0), sy(rect.y0 + rect.height));
    let (f, rt, up, eye) = (frame.forward, frame.right, frame.up, frame.position);
    if frame.parallel {
        return vec![
            Plane { n: rt, p0: eye + l * rt },
            Plane { n: -rt, p0: eye + r * rt },
            Plane { n: -up, p0: eye + t * up },
            Plane { n: up, p0: eye + b * up },
            Plane { n: f, p0: eye },
        ];
    }
    let dir = |x: f32, y: f32| f + x * rt + y * up;
    // Each side plane contains the eye and two corner directions; the normal is flipped to
    // face the region's centre ray.
    let centre = dir(0.5 * (l + r), 0.5 * (t + b));
    let side = |a: Vec3, c: Vec3| {
        let n = a.cross(c);
        Plane { n: if n.dot(centre) >= 0.0 { n } else { -n }, p0: eye }
    };
    vec![
        side(dir(l, t), dir(l, b)),
        side(dir(r, t), dir(r, b)),
        side(dir(l, t), dir(r, t)),
        side(dir(l, b), dir(r, b)),
        Plane { n: f, p0: eye },
    ]
}

/// The non-empty bricks whose box (widened by one voxel, for the ghost layer) meets the
/// sub-frustum of `rect`, in brick-index order.
pub fn frustum_bricks<S: BrickSource + ?Sized>(
    source: &S,
    vis: &Visibility,
    frame: &CameraFrame,
    rect: Rect,
) -> Vec<usize> {
    if rect.is_empty() {
        return Vec::new();
    }
    let planes = planes(frame, rect);
    let grid = source.grid();
    let spacing = Vec3::from(source.spacing());
    let origin = Vec3::from(source.origin());
    (0..grid.n_bricks())
        .filter(|&b| vis.brick_nonempty[b])
        .filter(|&b| {
            let (lo, hi) = grid.owned(grid.coords(b));
            let lo = origin + (Vec3::new(lo[0] as f32, lo[1] as f32, lo[2] as f32) - 1.0) * spacing;
            let hi = origin + (Vec3::new(hi[0] as f32, hi[1] as f32, hi[2] as f32) + 1.0) * spacing;
            planes.iter().all(|p| {
                // The box corner farthest along the normal.
                let v = Vec3::select(p.n.cmpge(Vec3::ZERO), hi, lo);
                p.n.dot(v - p.p0) >= 0.0
            })
        })
        .collect()
}

/// Sorts `bricks` into a front-to-back visibility order for the rays of `frame`: along every
/// ray, bricks appear in the order the ray crosses them. For perspective the grid is split into
/// the octants around the eye's brick (each axis: the eye's brick and beyond it, then the bricks
/// before it), octants in increasing bit order, and within an octant lexicographically by the
/// steps away from the eye along z, y, x; a ray from the eye only ever moves away from it, so it
/// never returns to an earlier octant or step. For parallel projection the single octant is
/// given by the view direction.
pub fn sort_front_to_back<S: BrickSource + ?Sized>(source: &S, frame: &CameraFrame, bricks: &mut [usize]) {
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
    let key = |b: usize| -> (u32, i64, i64, i64) {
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
        (octant, steps[2], steps[1], steps[0])
    };
    bricks.sort_by_key(|&b| key(b));
}
