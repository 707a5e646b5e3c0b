//! The bricks of a sub-frustum suffice to render its region, and the pixel cost is the ray
//! length inside non-empty bricks.

use sortfirst_render::cost::{cell_costs, ray_cost};
use sortfirst_render::frustum::frustum_bricks;
use sortfirst_render::{render_region, Classifier, Rect, RenderParams, Visibility};
use sortfirst_scene::{Camera, Ray, TransferFunction};
use sortfirst_volume::{Brick, BrickGrid, BrickSource, BrickedVolume, Volume};
use std::collections::HashSet;
use std::path::Path;

/// Only the listed bricks are resident; asking for another panics in the ray caster.
struct Subset<'a> {
    full: &'a BrickedVolume,
    resident: HashSet<usize>,
}

impl BrickSource for Subset<'_> {
    fn grid(&self) -> &BrickGrid {
        self.full.grid()
    }
    fn spacing(&self) -> [f32; 3] {
        self.full.spacing()
    }
    fn origin(&self) -> [f32; 3] {
        self.full.origin()
    }
    fn brick(&self, b: usize) -> Option<&Brick> {
        self.resident.contains(&b).then(|| self.full.brick(b)).flatten()
    }
}

fn ball(dims: [usize; 3]) -> Volume {
    let c: Vec<f32> = dims.iter().map(|&d| (d - 1) as f32 / 2.0).collect();
    let mut data = Vec::new();
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let r = ((i as f32 - c[0]).powi(2) + (j as f32 - c[1]).powi(2) + (k as f32 - c[2]).powi(2)).sqrt();
                data.push(if r < c[0] * 0.9 { (255.0 * (1.0 - r / c[0])) as u8 } else { 0 });
            }
        }
    }
    Volume::from_vec(dims, [1.0, 1.0, 1.5], data).unwrap()
}

fn tf() -> TransferFunction {
    TransferFunction::from_json_str(
        r#"{"RGBPoints":[0,1,1,1, 255,1,0,0],"Points":[0,0,0.5,0, 20,0,0.5,0, 255,0.5,0.5,0]}"#,
        None,
        Path::new("t"),
    )
    .unwrap()
}

#[test]
fn frustum_bricks_suffice_for_every_region() {
    let vol = ball([48, 48, 32]);
    let bv = BrickedVolume::from_volume(&vol, 8).unwrap();
    let cls = Classifier::new(&tf(), vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    for parallel in [false, true] {
        let (lo, hi) = vol.world_bounds();
        let mut cam = Camera::looking_at_box(lo, hi, [0.7, -1.0, 0.4], [0.0, 0.0, 1.0], 30.0);
        cam.parallel_projection = parallel;
        let frame = cam.frame(60, 40);
        let params = RenderParams::default();
        let (full, _) = render_region(&bv, &vis, &cls, &frame, Rect::full(60, 40), &params);
        let mut total = 0;
        for (x0, y0, w, h) in [(0, 0, 30, 20), (30, 0, 30, 20), (0, 20, 17, 20), (17, 20, 43, 20), (25, 10, 5, 7)] {
            let rect = Rect::new(x0, y0, w, h);
            let bricks = frustum_bricks(&bv, &vis, &frame, rect);
            total += bricks.len();
            assert!(bricks.len() < vis.n_nonempty() || (w == 60 && h == 40), "a sub-frustum takes fewer bricks");
            let sub = Subset { full: &bv, resident: bricks.into_iter().collect() };
            let (part, _) = render_region(&sub, &vis, &cls, &frame, rect, &params);
            for y in 0..h {
                for x in 0..w {
                    assert_eq!(
                        part[y * w + x],
                        full[(y0 + y) * 60 + x0 + x],
                        "pixel ({}, {}) parallel {parallel}",
                        x0 + x,
                        y0 + y
                    );
                }
            }
        }
        assert!(total > 0);
    }
}

#[test]
fn cost_is_the_ray_length_inside_non_empty_bricks() {
    // A homogeneous volume: every brick non-empty, so the cost is the box chord.
    let vol = Volume::from_vec([20, 10, 10], [2.0, 1.0, 1.0], vec![100u8; 2000]).unwrap();
    let bv = BrickedVolume::from_volume(&vol, 4).unwrap();
    let cls = Classifier::new(&tf(), [0.0, 255.0], vol.value_scale(), bv.mapping(), 0.5, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    assert_eq!(vis.n_nonempty(), bv.bricks().len());
    let ray = Ray { origin: glam::Vec3::new(-5.0, 4.5, 4.5), dir: glam::Vec3::X };
    let c = ray_cost(&bv, &vis, ray);
    assert!((c - 38.0).abs() < 1e-3, "cost {c}, chord 38");
    // With nothing visible the cost is zero everywhere.
    let none =
        Visibility { brick_nonempty: vec![false; bv.bricks().len()], macro_nonempty: vis.macro_nonempty.clone() };
    let (lo, hi) = vol.world_bounds();
    let frame = Camera::looking_at_box(lo, hi, [1.0, 0.2, 0.1], [0.0, 0.0, 1.0], 30.0).frame(16, 16);
    assert!(cell_costs(&bv, &none, &frame, 4, Rect::full(4, 4)).iter().all(|&c| c == 0.0));
    assert!(cell_costs(&bv, &vis, &frame, 4, Rect::full(4, 4)).iter().any(|&c| c > 10.0));
}

#[test]
fn front_to_back_order_matches_every_rays_crossing_order() {
    use sortfirst_render::frustum::sort_front_to_back;
    let vol = ball([40, 36, 30]);
    let bv = BrickedVolume::from_volume(&vol, 6).unwrap();
    let (lo, hi) = vol.world_bounds();
    let centre = glam::Vec3::from(lo).lerp(glam::Vec3::from(hi), 0.5);
    // Eyes outside the grid, inside it, and a parallel view.
    let cams = [
        Camera::looking_at_box(lo, hi, [0.7, -1.0, 0.4], [0.0, 0.0, 1.0], 30.0),
        Camera {
            position: (centre + glam::Vec3::new(3.0, -2.0, 1.0)).into(),
            focal_point: [0.0, 0.0, 0.0],
            view_up: [0.0, 0.0, 1.0],
            view_angle: 120.0,
            parallel_projection: false,
            parallel_scale: 1.0,
        },
        Camera {
            parallel_projection: true,
            parallel_scale: 30.0,
            ..Camera::looking_at_box(lo, hi, [-0.3, 0.8, -0.5], [0.0, 0.0, 1.0], 30.0)
        },
    ];
    for cam in cams {
        let frame = cam.frame(24, 20);
        let mut order: Vec<usize> = (0..bv.bricks().len()).collect();
        sort_front_to_back(&bv, &frame, &mut order);
        let mut rank = vec![0; order.len()];
        for (i, &b) in order.iter().enumerate() {
            rank[b] = i;
        }
        for py in 0..20 {
            for px in 0..24 {
                let ray = frame.ray(px, py);
                // The bricks the ray crosses, by fine stepping through the box.
                let mut last: Option<usize> = None;
                for s in 0..4000 {
                    let p = ray.origin + ray.dir * (s as f32 * 0.05);
                    let v = (p - glam::Vec3::from(bv.origin())) / glam::Vec3::from(bv.spacing());
                    if v.cmplt(glam::Vec3::ZERO).any() || v.cmpgt(glam::Vec3::new(39.0, 35.0, 29.0)).any() {
                        continue;
                    }
                    let c = [0, 1, 2].map(|a| ((v[a] / 6.0) as usize).min(bv.grid().counts()[a] - 1));
                    let b = bv.grid().index(c);
                    if let Some(l) = last {
                        assert!(rank[b] >= rank[l], "ray ({px},{py}) crosses brick {l} then {b} against the order");
                    }
                    last = Some(b);
                }
            }
        }
    }
}
