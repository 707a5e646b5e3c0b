//! The geometry of the proximity policy (§4.2): a unit's view frustum approximated by a cone
//! ([`Cone`]; a semi-infinite [`Cylinder`] for parallel projection) and the brick centres
//! ([`BrickLayout`]) whose distance to its surface ranks the bricks.
//!
//! "The proximity caching method approximates the frustum with a cone and records the distance
//! from the center of each brick to the surface of the cone." Distances here are *signed*:
//! negative inside the bound, zero on its surface, positive outside; a brick with a bounding
//! radius `r` is ranked by `signed_distance(centre) - r` (the distance from its bounding
//! sphere), which for the paper's equal bricks orders them exactly as the centres do.
//!
//! The bounds are infinite away from the eye (no near or far plane): the renderer's culling
//! decides which bricks are *in* the frustum; the bound only ranks the rest by how soon the
//! camera's motion is likely to bring them in.

use glam::Vec3;

/// A circular cone with its apex at the eye, opening along `axis` with `half_angle`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cone {
    apex: Vec3,
    axis: Vec3,
    half_angle: f32,
}

impl Cone {
    /// Panics unless `axis` is finite and non-zero (it is normalised) and `half_angle` is in
    /// `[0, π/2]` (a half-angle of π/2 is the half-space in front of the apex).
    pub fn new(apex: Vec3, axis: Vec3, half_angle: f32) -> Self {
        let axis = axis.try_normalize().expect("Cone::new: the axis must be finite and non-zero");
        assert!(
            (0.0..=std::f32::consts::FRAC_PI_2).contains(&half_angle),
            "Cone::new: half-angle {half_angle} is not in [0, π/2]"
        );
        Cone { apex, axis, half_angle }
    }

    /// The narrowest cone about the mean corner direction that holds the four corner rays of
    /// a (sub-)frustum from `apex`: for a sort-first unit, the rays through the corners of its
    /// screen region. A cone of half-angle below π/2 is convex, so holding the corner rays
    /// it holds the whole pyramid between them. Panics if a direction is zero or they cancel
    /// out; the half-angle is capped at π/2.
    pub fn from_frustum(apex: Vec3, corner_dirs: [Vec3; 4]) -> Self {
        let dirs = corner_dirs.map(|d| d.try_normalize().expect("Cone::from_frustum: zero corner direction"));
        let axis = (dirs[0] + dirs[1] + dirs[2] + dirs[3])
            .try_normalize()
            .expect("Cone::from_frustum: the corner directions cancel out");
        let half_angle = dirs
            .iter()
            .map(|d| d.dot(axis).clamp(-1.0, 1.0).acos())
            .fold(0.0f32, f32::max)
            .min(std::f32::consts::FRAC_PI_2);
        Cone { apex, axis, half_angle }
    }

    pub fn apex(&self) -> Vec3 {
        self.apex
    }

    /// The unit axis.
    pub fn axis(&self) -> Vec3 {
        self.axis
    }

    pub fn half_angle(&self) -> f32 {
        self.half_angle
    }

    /// Signed Euclidean distance from `p` to the cone's surface: negative inside.
    ///
    /// In the half-plane through the axis and `p`, with `x` along the axis and `y ≥ 0` away
    /// from it, the surface is the ray `t (cos θ, sin θ)`, `t ≥ 0`. Where `p` projects onto
    /// that ray the distance is `y cos θ − x sin θ` (negative inside); elsewhere the apex is
    /// the nearest surface point.
    pub fn signed_distance(&self, p: Vec3) -> f32 {
        let v = p - self.apex;
        let x = v.dot(self.axis);
        let y = (v - x * self.axis).length();
        let (s, c) = self.half_angle.sin_cos();
        if x * c + y * s >= 0.0 {
            y * c - x * s
        } else {
            v.length()
        }
    }
}

/// The bound of a parallel-projection frustum: the semi-infinite cylinder of `radius` around
/// `axis`, starting at the disc through `origin` (the centre of the unit's region on the
/// view plane). A cone with its apex far behind the view plane would approximate it too,
/// but distances near the unit would then depend on how far behind the apex is put.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cylinder {
    origin: Vec3,
    axis: Vec3,
    radius: f32,
}

impl Cylinder {
    /// Panics unless `axis` is finite and non-zero and `radius` is finite and `>= 0`.
    pub fn new(origin: Vec3, axis: Vec3, radius: f32) -> Self {
        let axis = axis.try_normalize().expect("Cylinder::new: the axis must be finite and non-zero");
        assert!(radius.is_finite() && radius >= 0.0, "Cylinder::new: bad radius {radius}");
        Cylinder { origin, axis, radius }
    }

    /// The narrowest cylinder along `axis` holding the four corner rays of a parallel
    /// frustum, given by where they start (`corner_origins`, on the view plane).
    pub fn from_parallel(corner_origins: [Vec3; 4], axis: Vec3) -> Self {
        let axis = axis.try_normalize().expect("Cylinder::from_parallel: zero axis");
        let flat = corner_origins.map(|p| p - p.dot(axis) * axis);
        let centre = (flat[0] + flat[1] + flat[2] + flat[3]) / 4.0;
        let radius = flat.iter().map(|p| p.distance(centre)).fold(0.0f32, f32::max);
        // Put the start disc where the corners start (their mean position along the axis).
        let along = corner_origins.iter().map(|p| p.dot(axis)).sum::<f32>() / 4.0;
        Cylinder { origin: centre + along * axis, axis, radius }
    }

    pub fn origin(&self) -> Vec3 {
        self.origin
    }

    pub fn axis(&self) -> Vec3 {
        self.axis
    }

    pub fn radius(&self) -> f32 {
        self.radius
    }

    /// Signed Euclidean distance from `p` to the cylinder's surface (side and start disc):
    /// negative inside.
    pub fn signed_distance(&self, p: Vec3) -> f32 {
        let v = p - self.origin;
        let x = v.dot(self.axis);
        let r = (v - x * self.axis).length();
        match (x >= 0.0, r <= self.radius) {
            (true, true) => -(self.radius - r).min(x),
            (true, false) => r - self.radius,
            (false, true) => -x,
            (false, false) => (r - self.radius).hypot(x),
        }
    }
}

/// What approximates a unit's frustum this frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ViewBound {
    /// Perspective projection.
    Cone(Cone),
    /// Parallel projection.
    Cylinder(Cylinder),
}

impl ViewBound {
    pub fn signed_distance(&self, p: Vec3) -> f32 {
        match self {
            ViewBound::Cone(c) => c.signed_distance(p),
            ViewBound::Cylinder(c) => c.signed_distance(p),
        }
    }
}

impl From<Cone> for ViewBound {
    fn from(c: Cone) -> Self {
        ViewBound::Cone(c)
    }
}

impl From<Cylinder> for ViewBound {
    fn from(c: Cylinder) -> Self {
        ViewBound::Cylinder(c)
    }
}

/// Every brick's centre (world space) and bounding radius, indexed by brick: given once, when
/// the cache is made.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BrickLayout {
    centres: Vec<Vec3>,
    radii: Vec<f32>,
}

impl BrickLayout {
    /// Bricks ranked by their centres (radius 0), as in the paper.
    pub fn new(centres: Vec<Vec3>) -> Self {
        let radii = vec![0.0; centres.len()];
        BrickLayout { centres, radii }
    }

    /// Bricks ranked by their bounding spheres. Panics if the lengths differ.
    pub fn with_radii(centres: Vec<Vec3>, radii: Vec<f32>) -> Self {
        assert_eq!(centres.len(), radii.len(), "BrickLayout: {} centres but {} radii", centres.len(), radii.len());
        BrickLayout { centres, radii }
    }

    /// The number of bricks.
    pub fn len(&self) -> usize {
        self.centres.len()
    }

    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }

    pub fn centre(&self, brick: usize) -> Vec3 {
        self.centres[brick]
    }

    pub fn radius(&self, brick: usize) -> f32 {
        self.radii[brick]
    }

    /// The proximity key of `brick`: its bounding sphere's signed distance to `bound`.
    pub fn distance(&self, bound: &ViewBound, brick: usize) -> f32 {
        bound.signed_distance(self.centres[brick]) - self.radii[brick]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f32::consts::FRAC_PI_4;

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() <= 1e-4 * (1.0 + a.abs().max(b.abs()))
    }

    #[test]
    fn cone_distances_with_known_geometry() {
        let c = Cone::new(Vec3::ZERO, Vec3::Z, FRAC_PI_4);
        let h = std::f32::consts::FRAC_1_SQRT_2;
        // On the axis, 10 in: the surface is 10·sin45° away.
        assert!(close(c.signed_distance(Vec3::new(0.0, 0.0, 10.0)), -10.0 * h));
        // On the surface.
        assert!(close(c.signed_distance(Vec3::new(10.0, 0.0, 10.0)), 0.0));
        // Outside, beside the surface: (x − z)·cos45°.
        assert!(close(c.signed_distance(Vec3::new(13.0, 0.0, 10.0)), 3.0 * h));
        // Behind the apex: the apex is nearest.
        assert!(close(c.signed_distance(Vec3::new(0.0, 3.0, -4.0)), 5.0));
    }

    #[test]
    fn from_frustum_holds_the_corners_on_its_surface() {
        let corners = [
            Vec3::new(-1.0, -1.0, 2.0),
            Vec3::new(1.0, -1.0, 2.0),
            Vec3::new(1.0, 1.0, 2.0),
            Vec3::new(-1.0, 1.0, 2.0),
        ];
        let apex = Vec3::new(1.0, 2.0, 3.0);
        let c = Cone::from_frustum(apex, corners);
        assert!(close(c.axis().dot(Vec3::Z), 1.0));
        for d in corners {
            assert!(c.signed_distance(apex + 5.0 * d).abs() < 1e-4);
        }
        // The edge midpoints of the pyramid are inside.
        assert!(c.signed_distance(apex + Vec3::new(0.0, 1.0, 2.0)) < 0.0);
    }

    #[test]
    fn cylinder_distances() {
        let c = Cylinder::from_parallel(
            [
                Vec3::new(-3.0, -4.0, 0.0),
                Vec3::new(3.0, -4.0, 0.0),
                Vec3::new(3.0, 4.0, 0.0),
                Vec3::new(-3.0, 4.0, 0.0),
            ],
            Vec3::Z,
        );
        assert!(close(c.radius(), 5.0));
        assert!(close(c.signed_distance(Vec3::new(0.0, 0.0, 100.0)), -5.0));
        assert!(close(c.signed_distance(Vec3::new(0.0, 0.0, 1.0)), -1.0));
        assert!(close(c.signed_distance(Vec3::new(8.0, 0.0, 100.0)), 3.0));
        assert!(close(c.signed_distance(Vec3::new(0.0, 0.0, -2.0)), 2.0));
        assert!(close(c.signed_distance(Vec3::new(8.0, 0.0, -4.0)), 5.0));
    }

    proptest! {
        /// The signed distance is the distance to the surface: moving `p` by `d` changes it by
        /// at most `|d|` (1-Lipschitz), and its sign says inside or outside.
        #[test]
        fn cone_distance_is_lipschitz_and_signed(
            p in prop::array::uniform3(-50.0f32..50.0), d in prop::array::uniform3(-2.0f32..2.0),
            angle in 0.05f32..1.5, axis in prop::array::uniform3(-1.0f32..1.0),
        ) {
            let axis = Vec3::from(axis);
            prop_assume!(axis.length() > 0.1);
            let c = Cone::new(Vec3::ONE, axis, angle);
            let (p, d) = (Vec3::from(p), Vec3::from(d));
            let (a, b) = (c.signed_distance(p), c.signed_distance(p + d));
            prop_assert!((a - b).abs() <= d.length() * 1.001 + 1e-3);
            prop_assume!(a.abs() > 1e-3);
            let v = p - Vec3::ONE;
            let inside = v.length() > 1e-3 && v.normalize().dot(c.axis()).clamp(-1.0, 1.0).acos() < angle;
            prop_assert_eq!(inside, a < 0.0, "p {:?} d {}", p, a);
        }

        #[test]
        fn cylinder_distance_is_lipschitz(
            p in prop::array::uniform3(-50.0f32..50.0), d in prop::array::uniform3(-2.0f32..2.0), r in 0.0f32..20.0,
        ) {
            let c = Cylinder::new(Vec3::ZERO, Vec3::new(1.0, 1.0, 0.0), r);
            let (p, d) = (Vec3::from(p), Vec3::from(d));
            prop_assert!((c.signed_distance(p) - c.signed_distance(p + d)).abs() <= d.length() * 1.001 + 1e-3);
        }
    }
}
