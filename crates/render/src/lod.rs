//! The level of detail of each region for a frame: the coarsest level whose voxels, where the
//! region comes nearest the eye, project to at most the allowed number of pixels (`--lod-error`).
//! From the camera and the volume's geometry alone, so every unit of a frame chooses the same
//! levels and the N-unit image stays the 1-unit image.

use glam::Vec3;
use sortfirst_scene::camera::CameraFrame;
use sortfirst_volume::{BrickSource, LevelBricks, LodMap};

/// The levels for `frame` of the regions of `source` (a volume with the levels `levels`):
/// region `r` at the largest level `n` with `2ⁿ · s / p(r) <= max_pixels`, where `s` is the
/// volume's largest spacing and `p(r)` the world size of a pixel at the region's nearest depth
/// (its box's corner nearest the eye's plane). A region reaching the eye's plane stays at level
/// 0, and `max_pixels` 0 (or below one voxel's projection) keeps every region at level 0.
pub fn choose_levels<S: BrickSource + ?Sized>(
    source: &S,
    levels: &LevelBricks,
    frame: &CameraFrame,
    max_pixels: f32,
) -> LodMap {
    let grid = source.grid();
    let (origin, spacing) = (source.origin(), source.spacing());
    let voxel = spacing.iter().copied().fold(0.0f32, f32::max);
    // World size of a pixel at depth 1 (perspective) or anywhere (parallel).
    let pixel = 2.0 * frame.half_height / frame.height as f32;
    let coarsest = levels.levels().saturating_sub(1) as u8;
    LodMap::new(levels, |r| {
        if max_pixels.is_nan() || max_pixels <= 0.0 || coarsest == 0 {
            return 0;
        }
        let (lo, hi) = grid.world_box(grid.coords(r), origin, spacing, 0.0);
        let (lo, hi) = (Vec3::from(lo), Vec3::from(hi));
        let depth = if frame.parallel {
            1.0
        } else {
            (0..8)
                .map(|i| {
                    let c = Vec3::new(
                        if i & 1 == 0 { lo.x } else { hi.x },
                        if i & 2 == 0 { lo.y } else { hi.y },
                        if i & 4 == 0 { lo.z } else { hi.z },
                    );
                    (c - frame.position).dot(frame.forward)
                })
                .fold(f32::INFINITY, f32::min)
        };
        if depth.is_nan() || depth <= 0.0 {
            return 0;
        }
        // Pixels one level-0 voxel covers there; each level doubles it.
        let pixels = voxel / (pixel * depth);
        let mut level = 0u8;
        while level < coarsest && pixels * (2u64 << level) as f32 <= max_pixels {
            level += 1;
        }
        level
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use sortfirst_scene::Camera;
    use sortfirst_volume::{BrickGrid, BrickedVolume, ScalarType};

    fn pyramid(dims: [usize; 3], bs: usize) -> LevelBricks {
        let mut grids = vec![BrickGrid::new(dims, bs, 1).unwrap()];
        for _ in 0..3 {
            let d = grids.last().unwrap().dims().map(|d| d.div_ceil(2));
            grids.push(BrickGrid::new(d, bs, 1).unwrap());
        }
        LevelBricks::new(grids).unwrap()
    }

    /// Levels grow with distance, 0 keeps level 0, and the voxels of the level chosen project to
    /// at most the allowed pixels where the region is nearest the eye.
    #[test]
    fn levels_follow_the_projected_voxel_size() {
        let vol = sortfirst_volume::generate::generate(
            sortfirst_volume::generate::GeneratorKind::SheppLogan,
            [128, 128, 128],
            ScalarType::U8,
        )
        .unwrap();
        let bv = BrickedVolume::from_volume(&vol, 16).unwrap();
        let levels = pyramid([128, 128, 128], 16);
        let (lo, hi) = vol.world_bounds();
        let cam = Camera::looking_at_box(lo, hi, [0.2, -1.0, 0.3], [0.0, 0.0, 1.0], 30.0);
        let frame = cam.frame(256, 256);
        assert!(choose_levels(&bv, &levels, &frame, 0.0).is_finest());
        let map = choose_levels(&bv, &levels, &frame, 2.0);
        let counts = map.level_counts();
        assert!(counts.len() > 1 && counts[0] > 0, "a mix of levels at 256 px for 128 voxels: {counts:?}");
        let coarser = choose_levels(&bv, &levels, &frame, 8.0);
        let grid = bv.grid();
        let depth = |r: usize| {
            let (l, h) = grid.world_box(grid.coords(r), bv.origin(), bv.spacing(), 0.0);
            let c = (Vec3::from(l) + Vec3::from(h)) * 0.5;
            (c - frame.position).dot(frame.forward)
        };
        for r in 0..grid.n_bricks() {
            assert!(coarser.get(r).level >= map.get(r).level, "region {r}: a larger error never refines");
            for q in 0..grid.n_bricks() {
                if depth(q) > depth(r) + 40.0 {
                    assert!(map.get(q).level >= map.get(r).level, "farther region {q} finer than {r}");
                }
            }
        }
        // Far enough away, everything is at the coarsest level.
        let far = Camera { position: [0.0, -1e5, 0.0], ..cam }.frame(256, 256);
        assert_eq!(choose_levels(&bv, &levels, &far, 1.0).level_counts(), vec![0, 0, 0, grid.n_bricks()]);
    }
}
