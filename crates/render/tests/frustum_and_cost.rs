//! The bricks of a sub-frustum suffice to render its region; the paper's pixel cost is the ray
//! length inside non-empty bricks, the predicted cost counts the work the ray caster does; rendering in passes over groups of bricks, and culling bricks whose
//! screen footprint holds no open ray, give the one-pass image bit for bit.

use sortfirst_render::cost::{cell_costs, ray_cost, CostView, Estimate};
use sortfirst_render::frustum::{brick_footprint, depth_chunks, frustum_bricks, sort_front_to_back};
use sortfirst_render::{render_pass, render_region, Classifier, Rect, RegionRays, RenderParams, Shading, Visibility};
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
    let mut none = vis.clone();
    none.brick_nonempty.fill(false);
    let (lo, hi) = vol.world_bounds();
    let frame = Camera::looking_at_box(lo, hi, [1.0, 0.2, 0.1], [0.0, 0.0, 1.0], 30.0).frame(16, 16);
    assert!(cell_costs(&bv, &none, &frame, 4, Rect::full(4, 4)).iter().all(|&c| c == 0.0));
    assert!(cell_costs(&bv, &vis, &frame, 4, Rect::full(4, 4)).iter().any(|&c| c > 10.0));
}

#[test]
fn front_to_back_order_matches_every_rays_crossing_order() {
    let vol = ball([40, 36, 30]);
    let bv = BrickedVolume::from_volume(&vol, 6).unwrap();
    // Eyes outside the grid, inside it, and a parallel view.
    let cams = cameras(&vol);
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

/// Cameras that exercise the orders: outside the volume, inside it (several octants), parallel.
fn cameras(vol: &Volume) -> Vec<Camera> {
    let (lo, hi) = vol.world_bounds();
    let centre = glam::Vec3::from(lo).lerp(glam::Vec3::from(hi), 0.5);
    vec![
        Camera::looking_at_box(lo, hi, [0.7, -1.0, 0.4], [0.0, 0.0, 1.0], 30.0),
        Camera {
            position: (centre + glam::Vec3::new(3.0, -2.0, 1.0)).into(),
            focal_point: [0.0, 0.0, 0.0],
            view_up: [0.0, 0.0, 1.0],
            view_angle: 100.0,
            parallel_projection: false,
            parallel_scale: 1.0,
            mirrored: false,
        },
        Camera {
            parallel_projection: true,
            parallel_scale: 30.0,
            ..Camera::looking_at_box(lo, hi, [-0.3, 0.8, -0.5], [0.0, 0.0, 1.0], 30.0)
        },
    ]
}

/// Renders `rect` in passes over `groups` (each pass holds one group), then repeats passes over
/// the bricks the open rays wait for until none is open; returns the pixels and the passes run
/// after the groups.
fn render_in_passes(
    bv: &BrickedVolume,
    vis: &Visibility,
    cls: &Classifier,
    frame: &sortfirst_scene::camera::CameraFrame,
    rect: Rect,
    params: &RenderParams,
    groups: &[Vec<usize>],
) -> (Vec<[f32; 4]>, usize) {
    let mut rays = RegionRays::new(rect, 7);
    for g in groups {
        let sub = Subset { full: bv, resident: g.iter().copied().collect() };
        render_pass(&mut rays, &sub, vis, cls, frame, params);
    }
    let mut extra = 0;
    while rays.open() > 0 {
        let sub = Subset { full: bv, resident: rays.awaited_bricks().into_iter().collect() };
        render_pass(&mut rays, &sub, vis, cls, frame, params);
        extra += 1;
        assert!(extra < 10_000, "passes do not converge");
    }
    (rays.into_pixels().expect("every ray finished"), extra)
}

#[test]
fn passes_over_any_grouping_of_bricks_give_the_one_pass_image_bit_for_bit() {
    let vol = ball([40, 36, 30]);
    let bv = BrickedVolume::from_volume(&vol, 6).unwrap();
    let cls = Classifier::new(&tf(), vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    let shaded = RenderParams { shading: Some(Shading::default()), ..RenderParams::default() };
    let no_ert = RenderParams { ert_threshold: 1.0, ..RenderParams::default() };
    for (ci, cam) in cameras(&vol).into_iter().enumerate() {
        let frame = cam.frame(36, 28);
        for (pi, params) in [RenderParams::default(), shaded, no_ert].iter().enumerate() {
            for rect in [Rect::full(36, 28), Rect::new(5, 3, 20, 17)] {
                let (want, _) = render_region(&bv, &vis, &cls, &frame, rect, params);
                let mut order = frustum_bricks(&bv, &vis, &frame, rect);
                sort_front_to_back(&bv, &frame, &mut order);
                // Front-to-back groups: every ray is finished after the last group.
                for n_groups in [1, 3, 7, order.len()] {
                    let size = order.len().div_ceil(n_groups).max(1);
                    let groups: Vec<Vec<usize>> = order.chunks(size).map(|c| c.to_vec()).collect();
                    let (got, extra) = render_in_passes(&bv, &vis, &cls, &frame, rect, params, &groups);
                    assert_eq!(extra, 0, "camera {ci}: a front-to-back order needs no extra pass");
                    assert!(got == want, "camera {ci} params {pi} rect {rect:?}: {n_groups} front-to-back groups");
                }
                // A scrambled order: more passes, the same image.
                let mut scrambled = order.clone();
                scrambled.reverse();
                scrambled.rotate_left(order.len() / 3);
                let groups: Vec<Vec<usize>> = scrambled.chunks(5).map(|c| c.to_vec()).collect();
                let (got, _) = render_in_passes(&bv, &vis, &cls, &frame, rect, params, &groups);
                assert!(got == want, "camera {ci} params {pi} rect {rect:?}: scrambled groups");
            }
        }
    }
}

#[test]
fn depth_chunks_cut_the_order_into_whole_slabs() {
    let vol = ball([40, 36, 30]);
    let bv = BrickedVolume::from_volume(&vol, 6).unwrap();
    for cam in cameras(&vol) {
        let frame = cam.frame(24, 20);
        let mut order: Vec<usize> = (0..bv.bricks().len()).collect();
        sort_front_to_back(&bv, &frame, &mut order);
        for n in [1, 2, 3, 6, 100] {
            let chunks = depth_chunks(&bv, &frame, &order, n);
            assert!(!chunks.is_empty() && chunks.len() <= n);
            assert_eq!(chunks.concat(), order, "chunks are consecutive runs of the order");
        }
        // One chunk per slab when asked for many: no slab is split, so a chunk's bricks share
        // their step along the major axis.
        let major = (0..3).max_by(|&a, &b| frame.forward[a].abs().total_cmp(&frame.forward[b].abs())).unwrap();
        if !cam.parallel_projection && cam.view_angle > 60.0 {
            continue; // eye inside: slabs are per octant
        }
        for chunk in depth_chunks(&bv, &frame, &order, 1000) {
            let first = bv.grid().coords(chunk[0])[major];
            assert!(chunk.iter().all(|&b| bv.grid().coords(b)[major] == first));
        }
    }
}

#[test]
fn a_bricks_footprint_holds_every_pixel_whose_ray_meets_it() {
    let vol = ball([40, 36, 30]);
    let bv = BrickedVolume::from_volume(&vol, 6).unwrap();
    let (w, h) = (30, 22);
    for cam in cameras(&vol) {
        let frame = cam.frame(w, h);
        for b in 0..bv.bricks().len() {
            let (lo, hi) = bv.grid().owned(bv.grid().coords(b));
            let to_world = |v: [usize; 3], e: f32| {
                glam::Vec3::from(bv.origin())
                    + (glam::Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32) + e) * glam::Vec3::from(bv.spacing())
            };
            let (lo, hi) = (to_world(lo, -1.0), to_world(hi, 1.0));
            let fp = brick_footprint(&bv, &frame, b);
            for py in 0..h {
                for px in 0..w {
                    let ray = frame.ray(px, py);
                    let (o, d) = (ray.origin, ray.dir);
                    let t0 = ((lo - o) / d).min((hi - o) / d).max_element().max(0.0);
                    let t1 = ((lo - o) / d).max((hi - o) / d).min_element();
                    if t0 < t1 {
                        assert!(
                            fp.contains(px, py),
                            "brick {b}: ray ({px},{py}) meets it outside its footprint {fp:?}"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn culling_bricks_behind_finished_rays_never_changes_the_image() {
    let vol = ball([48, 48, 40]);
    let bv = BrickedVolume::from_volume(&vol, 8).unwrap();
    // Opaque enough that rays terminate early, so later chunks lose bricks.
    let opaque = TransferFunction::from_json_str(
        r#"{"RGBPoints":[0,1,1,1, 255,1,0,0],"Points":[0,0,0.5,0, 20,0,0.5,0, 30,1,0.5,0, 255,1,0.5,0]}"#,
        None,
        Path::new("t"),
    )
    .unwrap();
    for (ti, tf) in [tf(), opaque].iter().enumerate() {
        let cls = Classifier::new(tf, vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
        let vis = Visibility::classify(&bv, &cls);
        let params = RenderParams::default();
        for cam in cameras(&vol) {
            let frame = cam.frame(40, 30);
            let rect = Rect::new(4, 2, 30, 25);
            let (want, _) = render_region(&bv, &vis, &cls, &frame, rect, &params);
            let mut order = frustum_bricks(&bv, &vis, &frame, rect);
            sort_front_to_back(&bv, &frame, &mut order);
            let mut rays = RegionRays::new(rect, 16);
            let mut culled = 0;
            for chunk in depth_chunks(&bv, &frame, &order, 6) {
                let open = rays.open_pixels();
                let keep: HashSet<usize> =
                    chunk.iter().copied().filter(|&b| open.count(brick_footprint(&bv, &frame, b)) > 0).collect();
                culled += chunk.len() - keep.len();
                render_pass(&mut rays, &Subset { full: &bv, resident: keep }, &vis, &cls, &frame, &params);
            }
            assert_eq!(rays.open(), 0, "culled bricks were needed");
            assert!(rays.into_pixels().unwrap() == want, "tf {ti}: culling changed the image");
            if ti == 1 && !cam.parallel_projection && cam.view_angle < 60.0 {
                assert!(culled > 0, "the opaque ball hides bricks behind its front");
            }
        }
    }
}

/// The cost view of `frame` over `source`'s bricks, `factor` pixels per cost cell.
fn view<'a, S: BrickSource + ?Sized>(
    source: &'a S,
    vis: &'a Visibility,
    cls: &'a Classifier,
    params: &'a RenderParams,
    frame: &'a sortfirst_scene::camera::CameraFrame,
    factor: usize,
) -> CostView<'a, S> {
    CostView { source, vis, cls, params, frame, factor }
}

/// The estimate with one ray per cost cell, through the cell's centre.
const PER_CELL: Estimate = Estimate { stride: 4, spacing: 1 };

/// A transfer function that makes the ball's core nearly opaque, so rays stop early (after a
/// dozen samples or so).
fn opaque_tf() -> TransferFunction {
    TransferFunction::from_json_str(
        r#"{"RGBPoints":[0,1,1,1, 255,1,0,0],"Points":[0,0,0.5,0, 20,0,0.5,0, 60,0.5,0.5,0, 255,0.5,0.5,0]}"#,
        None,
        Path::new("opaque"),
    )
    .unwrap()
}

#[test]
fn predicted_work_counts_what_the_ray_caster_does() {
    let vol = ball([40, 36, 30]);
    let bv = BrickedVolume::from_volume(&vol, 6).unwrap();
    let (w, h) = (24, 20);
    for (name, tf) in [("translucent", tf()), ("opaque", opaque_tf())] {
        let cls = Classifier::new(&tf, vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
        let vis = Visibility::classify(&bv, &cls);
        let params = RenderParams::default();
        for cam in cameras(&vol) {
            let frame = cam.frame(w, h);
            // Factor 1: one estimate per pixel, through the pixel's own ray.
            let work = view(&bv, &vis, &cls, &params, &frame, 1).work(Rect::full(w, h), PER_CELL);
            let (mut est, mut real) = ([0.0f64; 3], [0.0f64; 3]);
            for y in 0..h {
                for x in 0..w {
                    let (_, st) = render_region(&bv, &vis, &cls, &frame, Rect::new(x, y, 1, 1), &params);
                    let c = &work[y * w + x];
                    assert_eq!(c.pixels, 1.0);
                    est[0] += c.samples as f64;
                    est[1] += c.brick_segments as f64;
                    est[2] += c.macro_segments as f64;
                    real[0] += st.samples as f64;
                    real[1] += st.brick_segments as f64;
                    real[2] += st.macro_segments as f64;
                }
            }
            assert!(real[0] > 200.0, "{name}: the view must sample the ball ({} samples)", real[0]);
            for (i, what) in ["samples", "brick segments", "macrocell segments"].iter().enumerate() {
                let err = (est[i] - real[i]).abs() / real[i];
                assert!(
                    err < 0.1,
                    "{name}: {what} estimated {} vs {} taken ({:.1}% off)",
                    est[i],
                    real[i],
                    err * 100.0
                );
            }
            // The paper's cost sees neither empty macrocells nor early termination: where rays
            // stop at an opaque core it predicts far more samples than are taken.
            let lengths: f64 = cell_costs(&bv, &vis, &frame, 1, Rect::full(w, h)).iter().map(|&c| c as f64).sum();
            if name == "opaque" {
                assert!(lengths / 0.5 > 1.5 * real[0], "ray length {lengths} vs {} samples", real[0]);
            }
        }
    }
}

#[test]
fn predicted_work_beyond_the_bricks_held_is_the_ray_length() {
    let vol = ball([40, 36, 30]);
    let bv = BrickedVolume::from_volume(&vol, 6).unwrap();
    let cls = Classifier::new(&opaque_tf(), vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    let nothing = Subset { full: &bv, resident: HashSet::new() };
    let params = RenderParams::default();
    let frame = cameras(&vol)[0].frame(16, 12);
    let cells = Rect::full(4, 3);
    let work = view(&nothing, &vis, &cls, &params, &frame, 4).work(cells, PER_CELL);
    let lengths = cell_costs(&bv, &vis, &frame, 4, cells);
    assert!(lengths.iter().any(|&l| l > 10.0));
    for (i, (c, &l)) in work.iter().zip(&lengths).enumerate() {
        assert_eq!(c.pixels, 16.0);
        assert!((c.samples * 0.5 - l).abs() <= 1e-3 * l + 1e-3, "cell {i}: {} samples vs length {l}", c.samples);
        assert_eq!(c.macro_segments, 0.0, "cell {i}: no brick held, no macrocell walked");
    }
    // Held, the opaque core stops the rays: fewer samples than the length says.
    let held = view(&bv, &vis, &cls, &params, &frame, 4).work(cells, PER_CELL);
    let (a, b): (f32, f32) = (held.iter().map(|c| c.samples).sum(), work.iter().map(|c| c.samples).sum());
    assert!(a < 0.8 * b, "held {a} vs not held {b}");
}

#[test]
fn predicted_costs_are_zero_where_nothing_is_visible_and_count_edge_cells_pixels() {
    let vol = ball([40, 36, 30]);
    let bv = BrickedVolume::from_volume(&vol, 6).unwrap();
    let cls = Classifier::new(&tf(), vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    let mut none = vis.clone();
    none.brick_nonempty.fill(false);
    let params = RenderParams::default();
    // 18 x 14 pixels in cells of 4: the last column and row of cells are 2 pixels wide.
    let frame = cameras(&vol)[0].frame(18, 14);
    let cells = Rect::full(5, 4);
    assert!(view(&bv, &none, &cls, &params, &frame, 4).predicted(cells).iter().all(|&c| c == 0.0));
    let work = view(&bv, &vis, &cls, &params, &frame, 4).work(cells, PER_CELL);
    assert_eq!(work[0].pixels, 16.0);
    assert_eq!(work[4].pixels, 8.0);
    assert_eq!(work[19].pixels, 4.0);
    assert!(view(&bv, &vis, &cls, &params, &frame, 4).predicted(cells).iter().any(|&c| c > 100.0));
}

#[test]
fn a_block_of_cells_shares_one_estimate_whoever_asks() {
    let vol = ball([40, 36, 30]);
    let bv = BrickedVolume::from_volume(&vol, 6).unwrap();
    let cls = Classifier::new(&tf(), vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
    let vis = Visibility::classify(&bv, &cls);
    let params = RenderParams::default();
    let frame = cameras(&vol)[0].frame(40, 30);
    let how = Estimate::DEFAULT;
    assert_eq!(how.spacing, 2);
    let all = Rect::full(10, 8);
    let work = view(&bv, &vis, &cls, &params, &frame, 4).work(all, how);
    let strip = |c: &sortfirst_render::cost::CellWork| [c.samples, c.brick_segments, c.macro_segments, c.rays];
    for cy in 0..8 {
        for cx in 0..10 {
            let corner = &work[(cy & !1) * 10 + (cx & !1)];
            assert_eq!(strip(&work[cy * 10 + cx]), strip(corner), "cell ({cx}, {cy}) shares its block's ray");
        }
    }
    assert!(work.iter().any(|c| c.samples > 0.0));
    // A unit whose region starts inside a block computes that block as the others do.
    let part = Rect::new(3, 1, 5, 6);
    let got = view(&bv, &vis, &cls, &params, &frame, 4).work(part, how);
    for (i, c) in got.iter().enumerate() {
        let (cx, cy) = (part.x0 + i % part.width, part.y0 + i / part.width);
        assert_eq!(c, &work[cy * 10 + cx], "cell ({cx}, {cy})");
    }
}
