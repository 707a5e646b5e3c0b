//! Where a unit's bricks come from: [`VolumeSource`] and [`SourceLoader`] live in
//! `sortfirst-cache` (shared with sort-last and the shadowed units); what is sort-first's own is
//! the bound of a screen rectangle's rays that the proximity policy ranks bricks by.

use sortfirst_cache::{Cone, Cylinder, ViewBound};
use sortfirst_composite::Rect;
use sortfirst_scene::camera::CameraFrame;

pub use sortfirst_cache::source::{SourceLoader, VolumeSource};

/// The bound of the rays of `rect` the proximity policy ranks bricks by: a cone from the eye,
/// or a cylinder for parallel projection.
pub fn view_bound(frame: &CameraFrame, rect: Rect) -> ViewBound {
    let (x0, y0) = (rect.x0 as f32, rect.y0 as f32);
    let (x1, y1) = ((rect.x0 + rect.width) as f32, (rect.y0 + rect.height) as f32);
    let corners = [(x0, y0), (x1, y0), (x0, y1), (x1, y1)].map(|(x, y)| frame.ray_through(x, y));
    if frame.parallel {
        Cylinder::from_parallel(corners.map(|r| r.origin), frame.forward).into()
    } else {
        Cone::from_frustum(frame.position, corners.map(|r| r.dir)).into()
    }
}
