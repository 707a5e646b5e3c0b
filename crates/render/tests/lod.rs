//! Levels of detail in the ray caster: regions of the finest brick grid sampled from coarser
//! levels' bricks. The levels here are built independently of the store's pyramid: level `n`
//! samples the analytic field at its voxel centres (fine position `2ⁿ·i + (2ⁿ − 1)/2`), so a
//! wrong placement of a level shows as a shifted image.

use sortfirst_render::{render, Classifier, Clip, Image, RenderParams, Shading, Visibility};
use sortfirst_scene::{Camera, TransferFunction};
use sortfirst_volume::lod::level_voxels;
use sortfirst_volume::{Brick, BrickGrid, BrickSource, BrickedVolume, LevelBricks, LodBrick, LodMap, Volume};
use std::path::Path;

const BRICK: usize = 8;

/// A volume's levels in memory, each region sampled from the brick `map` gives it.
struct Levels {
    levels: Vec<BrickedVolume>,
    ids: LevelBricks,
    map: LodMap,
}

impl Levels {
    /// Levels 0..n of the field `f` (of fine voxel coordinates) on `dims`, bricks of [`BRICK`].
    fn new(dims: [usize; 3], n: u8, f: impl Fn(f32, f32, f32) -> f32) -> Self {
        Self::bricked(dims, n, BRICK, f)
    }

    fn bricked(dims: [usize; 3], n: u8, brick: usize, f: impl Fn(f32, f32, f32) -> f32) -> Self {
        let mut levels = Vec::new();
        let mut d = dims;
        for level in 0..n {
            let (scale, offset) = level_voxels(level);
            let mut data = Vec::with_capacity(d.iter().product());
            for z in 0..d[2] {
                for y in 0..d[1] {
                    for x in 0..d[0] {
                        let at = |i: usize| i as f32 * scale + offset;
                        data.push(f(at(x), at(y), at(z)).round().clamp(0.0, 255.0) as u8);
                    }
                }
            }
            let vol = Volume::from_vec(d, [1.0; 3], data).unwrap();
            levels.push(BrickedVolume::from_volume(&vol, brick).unwrap());
            d = d.map(|x| x.div_ceil(2));
        }
        let ids = LevelBricks::new(levels.iter().map(|l| *l.grid()).collect()).unwrap();
        let map = LodMap::new(&ids, |_| 0);
        Self { levels, ids, map }
    }

    fn with_levels(mut self, level_of: impl Fn([usize; 3]) -> u8) -> Self {
        let g = *self.levels[0].grid();
        self.map = LodMap::new(&self.ids, |r| level_of(g.coords(r)));
        self
    }

    fn classified(&self, cls: &Classifier, cull: bool) -> Visibility {
        let bins: Vec<_> =
            self.levels.iter().map(|l| (*l.mapping(), l.bricks().iter().map(|b| b.bins).collect())).collect();
        Visibility::levels(&bins, cls, cull)
    }
}

impl BrickSource for Levels {
    fn grid(&self) -> &BrickGrid {
        self.levels[0].grid()
    }
    fn spacing(&self) -> [f32; 3] {
        self.levels[0].spacing()
    }
    fn origin(&self) -> [f32; 3] {
        self.levels[0].origin()
    }
    fn brick(&self, id: usize) -> Option<&Brick> {
        let (level, b) = self.ids.level_of(id);
        self.levels[level].bricks().get(b)
    }
    fn lod(&self, region: usize) -> LodBrick {
        self.map.get(region)
    }
}

fn tf(opacity: f32) -> TransferFunction {
    let text = format!(
        r#"{{"RGBPoints":[0,0.1,0.2,1, 128,1,0.5,0.1, 255,1,1,0.8],"Points":[0,0,0.5,0, 60,0,0.5,0, 140,{opacity},0.5,0, 255,{opacity},0.5,0]}}"#
    );
    TransferFunction::from_json_str(&text, None, Path::new("test tf")).unwrap()
}

fn image(src: &Levels, cls: &Classifier, vis: &Visibility, cam: &Camera, params: &RenderParams) -> Image {
    render(src, vis, cls, &cam.frame(96, 80), params).0
}

fn camera(dims: [usize; 3]) -> Camera {
    let hi = dims.map(|d| d as f32 - 1.0);
    Camera::looking_at_box([0.0; 3], hi, [0.6, -1.0, 0.45], [0.0, 0.0, 1.0], 30.0)
}

fn max_diff(a: &Image, b: &Image) -> f32 {
    a.pixels
        .iter()
        .zip(&b.pixels)
        .map(|(p, q)| (0..4).map(|c| (p[c] - q[c]).abs()).fold(0.0, f32::max))
        .fold(0.0, f32::max)
}

/// The field the smooth tests look at: values from about 20 to 235, varying over tens of voxels.
fn smooth(x: f32, y: f32, z: f32) -> f32 {
    128.0 + 60.0 * (x / 9.0).sin() * (y / 11.0).cos() + 45.0 * (z / 7.0 + 1.0).sin()
}

/// The finest level through the levels' source is today's image, bit for bit.
#[test]
fn the_finest_level_is_the_plain_image() {
    let dims = [40, 36, 30];
    let src = Levels::new(dims, 3, smooth);
    let cls = Classifier::new(&tf(0.5), [0.0, 255.0], Default::default(), src.levels[0].mapping(), 0.5, 1.0);
    let params = RenderParams { shading: Some(Shading::default()), ..Default::default() };
    let plain =
        render(&src.levels[0], &Visibility::classify(&src.levels[0], &cls), &cls, &camera(dims).frame(96, 80), &params)
            .0;
    let lod = image(&src, &cls, &src.classified(&cls, true), &camera(dims), &params);
    assert_eq!(plain.pixels, lod.pixels);
}

/// In a field of one value, every level holds that value: a coarse level's fewer samples,
/// opacity-corrected for the steps each stands for (the last of a region for the steps left),
/// give the finest level's colour to rounding, at any level and any mix of levels.
#[test]
fn coarse_samples_are_opacity_corrected() {
    let dims = [48, 40, 44];
    let src = || Levels::new(dims, 4, |_, _, _| 150.0);
    let cls = Classifier::new(&tf(0.3), [0.0, 255.0], Default::default(), src().levels[0].mapping(), 0.5, 1.0);
    let params = RenderParams { ert_threshold: 1.0, ..Default::default() };
    let cam = camera(dims);
    let fine = src();
    let want = image(&fine, &cls, &fine.classified(&cls, true), &cam, &params);
    let seen = want.pixels.iter().filter(|p| p[3] > 0.5).count();
    assert!(seen > 1000, "the slab is seen: {seen} pixels");
    type Choice = Box<dyn Fn([usize; 3]) -> u8>;
    let choices: Vec<(&str, Choice)> = vec![
        ("level 1", Box::new(|_| 1)),
        ("level 3", Box::new(|_| 3)),
        (
            "levels 0 and 2, a checkerboard",
            Box::new(|c: [usize; 3]| if (c[0] + c[1] + c[2]).is_multiple_of(2) { 0 } else { 2 }),
        ),
        ("levels 0 to 3 by x", Box::new(|c: [usize; 3]| (c[0] % 4) as u8)),
    ];
    for (name, choice) in choices {
        let src = src().with_levels(choice);
        assert!(src.map.level_counts().len() > 1, "{name}");
        let got = image(&src, &cls, &src.classified(&cls, true), &cam, &params);
        let d = max_diff(&got, &want);
        assert!(d < 2e-4, "{name}: differs from the finest level by {d}");
    }
    // Without the correction (every coarse sample standing for one step), the slab would be far
    // more transparent: the test tells.
    let uncorrected = Classifier::new(&tf(0.3), [0.0, 255.0], Default::default(), src().levels[0].mapping(), 1.0, 1.0);
    let half = image(&fine, &uncorrected, &fine.classified(&uncorrected, true), &cam, &params);
    assert!(max_diff(&half, &want) > 0.05);
}

/// Mixed levels on a smooth field: within 0.1 of the finest level, and no seam where regions of
/// different levels meet: no pixel of the mix is more than 0.02 (5 of 255) farther from the
/// finest image than the coarse level alone is. (A gap or a doubled step at a face between
/// levels would change the one-value field of `coarse_samples_are_opacity_corrected` by far
/// more than its 2·10⁻⁴.)
#[test]
fn mixed_levels_have_no_cracks() {
    let dims = [64, 56, 48];
    let cam = camera(dims);
    let params = RenderParams::default();
    let fine = Levels::new(dims, 3, smooth);
    let cls = Classifier::new(&tf(0.4), [0.0, 255.0], Default::default(), fine.levels[0].mapping(), 0.5, 1.0);
    let want = image(&fine, &cls, &fine.classified(&cls, true), &cam, &params);
    for coarse in [1u8, 2] {
        let all = Levels::new(dims, 3, smooth).with_levels(|_| coarse);
        let alone = max_diff(&image(&all, &cls, &all.classified(&cls, true), &cam, &params), &want);
        let mixed =
            Levels::new(dims, 3, smooth)
                .with_levels(|c| if (c[0] + c[1] + c[2]).is_multiple_of(2) { 0 } else { coarse });
        let got = image(&mixed, &cls, &mixed.classified(&cls, true), &cam, &params);
        let all_img = image(&all, &cls, &all.classified(&cls, true), &cam, &params);
        let d = max_diff(&got, &want);
        // Per pixel: the mix is no farther from the finest image than the coarse level alone.
        let seam = (0..want.pixels.len())
            .map(|i| {
                (0..4)
                    .map(|c| {
                        (got.pixels[i][c] - want.pixels[i][c]).abs() - (all_img.pixels[i][c] - want.pixels[i][c]).abs()
                    })
                    .fold(f32::MIN, f32::max)
            })
            .fold(f32::MIN, f32::max);
        eprintln!("level {coarse}: alone {alone:.4}, mixed with level 0 {d:.4}, worst pixel beyond alone {seam:.4}");
        assert!(d < 0.1, "level {coarse} mixed with 0: {d} from the finest");
        assert!(seam <= 0.02, "level {coarse} mixed with 0: a pixel {seam} farther than level {coarse} alone");
    }
}

/// Culling (bricks, macrocells, the visible box) never changes an image of mixed levels, nor
/// does a crop box move a coarse level's samples: on the smooth field, and on a phantom with
/// empty space around it in bricks of 32 (where rays leap over runs of empty macrocells, and
/// regions reach past the coarse levels' far faces), seen from the front, from behind and
/// along a far face.
#[test]
fn culling_never_changes_an_image_of_mixed_levels() {
    let dims = [130, 117, 97];
    let phantom = sortfirst_volume::generate::generate(
        sortfirst_volume::generate::GeneratorKind::SheppLogan,
        dims,
        sortfirst_volume::ScalarType::U8,
    )
    .unwrap();
    let at = |x: f32, y: f32, z: f32| {
        let i = |v: f32, d: usize| (v.round().max(0.0) as usize).min(d - 1);
        phantom.get(i(x, dims[0]), i(y, dims[1]), i(z, dims[2]))
    };
    type Field<'a> = &'a dyn Fn(f32, f32, f32) -> f32;
    let fields: [(&str, usize, Field); 2] = [("smooth", BRICK, &smooth), ("phantom", 32, &at)];
    for (name, brick, field) in fields {
        // Every level mixed, the regions at the far x face at level 1.
        let src = Levels::bricked(dims, 4, brick, field).with_levels(|c| {
            if c[0] == 4 {
                1
            } else {
                ((c[0] / 2 + c[1] + c[2] / 3) % 4) as u8
            }
        });
        let cls = Classifier::new(&tf(0.6), [0.0, 255.0], Default::default(), src.levels[0].mapping(), 0.5, 1.0);
        let front = camera(dims);
        let mut behind = front.clone();
        behind.azimuth(180.0);
        // Rays along y inside the sliver between the coarse levels' far x face (fine x 128.5
        // at level 1) and the volume's (129).
        let grazing = Camera { position: [128.6, -60.0, 48.0], focal_point: [128.95, 58.0, 48.0], ..front.clone() };
        for cam in [front, behind, grazing] {
            for clip in [Clip::default(), Clip { crop: Some([[0.1, 0.2, 0.0], [0.8, 0.9, 0.7]]), plane: None }] {
                for shading in [None, Some(Shading::default())] {
                    let params = RenderParams { clip, shading, ..Default::default() };
                    let culled = image(&src, &cls, &src.classified(&cls, true), &cam, &params);
                    let all = image(&src, &cls, &src.classified(&cls, false), &cam, &params);
                    assert!(culled.pixels.iter().filter(|p| p[3] > 0.0).count() > 300, "{name}");
                    assert_eq!(culled.pixels, all.pixels, "{name} clip {clip:?} shading {}", shading.is_some());
                }
            }
        }
    }
}
