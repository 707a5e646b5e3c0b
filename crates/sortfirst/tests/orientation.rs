//! World space: a volume placed by its affine renders as it lies in the world, whatever order
//! its samples are stored in. The same world seen from the same world camera gives the same
//! image when the volume is stored mirrored or transposed; a rotated (oblique) volume matches
//! a plain marcher in this file that samples the world through the affine; every invariant of
//! the grid (units, culling) holds for it; and index space renders the grid as before.

use sortfirst::scene::camera::CameraFrame;
use sortfirst::scene::ColorSpace;
use sortfirst::volume::{Affine, Space};
use sortfirst::{
    Backend, Camera, Distribution, LightKind, Options, PrepareOptions, Renderer, RgbaImage, Shadows, SortLastOptions,
    TransferFunction, Units, Volume,
};

const DIMS: [usize; 3] = [30, 26, 22];
const SPACING: [f32; 3] = [1.0, 1.25, 0.75];

/// Two blobs off every axis of symmetry, so any mirror or transpose shows.
fn field(p: [f64; 3]) -> f64 {
    let blob = |c: [f64; 3], r: f64| (-(0..3).map(|a| (p[a] - c[a]).powi(2)).sum::<f64>() / (r * r)).exp();
    220.0 * blob([10.0, 11.0, 9.0], 8.0) + 160.0 * blob([21.0, 19.0, 12.0], 6.0) + 30.0 * p[0] / 29.0
}

/// The volume with samples `value(i, j, k)` for dims `dims`, spacing `spacing`, placed by `affine`.
fn volume(
    dims: [usize; 3],
    spacing: [f32; 3],
    affine: Option<Affine>,
    value: impl Fn(usize, usize, usize) -> f64,
) -> Volume {
    let mut data = Vec::with_capacity(dims.iter().product());
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                data.push(value(i, j, k).round().clamp(0.0, 255.0) as u8);
            }
        }
    }
    Volume::from_vec(dims, spacing, data).unwrap().with_affine(affine).unwrap()
}

/// The volume stored as the world shows it: index `(i, j, k)` at world `(i, j, k) * spacing`.
fn plain() -> Volume {
    volume(DIMS, SPACING, None, |i, j, k| field([i as f64, j as f64, k as f64]))
}

fn tf() -> TransferFunction {
    let rgb = [0.0, 0.0, 0.0, 0.0, 40.0, 0.9, 0.5, 0.2, 255.0, 1.0, 1.0, 0.8];
    let opacity = [0.0, 0.0, 0.5, 0.0, 40.0, 0.0, 0.5, 0.0, 255.0, 0.3, 0.5, 0.0];
    TransferFunction::from_points("blobs", ColorSpace::Rgb, &rgb, &opacity).unwrap()
}

/// Options without early ray termination, so that two renderings that sample the same world
/// at rounding-different positions differ by rounding alone.
fn options(space: Space) -> Options {
    let mut o = Options { prepare: PrepareOptions { space, ..PrepareOptions::default() }, ..Options::default() };
    o.params.ert_threshold = 1.0;
    o
}

fn render(vol: &Volume, camera: &Camera, space: Space) -> RgbaImage {
    Renderer::from_volume(vol, tf(), options(space)).unwrap().render(camera, 64, 52).unwrap()
}

fn max_diff(a: &RgbaImage, b: &RgbaImage) -> u8 {
    a.pixels.iter().zip(&b.pixels).map(|(x, y)| x.abs_diff(*y)).max().unwrap()
}

/// The plain volume stored mirrored along x, with the affine that puts it back: the same world.
fn mirrored() -> Volume {
    let [nx, _, _] = DIMS;
    let sx = f64::from(SPACING[0]);
    let affine = Affine {
        linear: [[-sx, 0.0, 0.0], [0.0, f64::from(SPACING[1]), 0.0], [0.0, 0.0, f64::from(SPACING[2])]],
        translation: [(nx - 1) as f64 * sx, 0.0, 0.0],
    };
    volume(DIMS, SPACING, Some(affine), |i, j, k| field([(nx - 1 - i) as f64, j as f64, k as f64]))
}

fn camera() -> Camera {
    Renderer::from_volume(&plain(), tf(), Options::default()).unwrap().default_camera()
}

#[test]
fn a_volume_stored_mirrored_with_a_mirroring_affine_renders_the_same_world() {
    let flipped = mirrored();
    assert_eq!(flipped.affine().unwrap().orientation().code, "LAS");
    let cam = camera();
    let want = render(&plain(), &cam, Space::World);
    assert!(want.pixels.chunks(4).filter(|p| p[3] > 0).count() > 300, "the blobs are in view");
    let got = render(&flipped, &cam, Space::World);
    assert!(max_diff(&got, &want) <= 1, "mirrored storage differs by {}/255", max_diff(&got, &want));
    // In index space the stored grid is shown as it is: the mirror image.
    let index = render(&flipped, &cam, Space::Index);
    assert!(max_diff(&index, &want) > 40, "index space shows the stored (mirrored) grid");
    // The default camera is computed in world space: the same view of the same world.
    let r = Renderer::from_volume(&flipped, tf(), options(Space::World)).unwrap();
    let d = r.default_camera();
    for a in 0..3 {
        assert!((d.position[a] - cam.position[a]).abs() < 1e-3 && (d.focal_point[a] - cam.focal_point[a]).abs() < 1e-3);
    }
}

#[test]
fn a_volume_stored_z_fastest_with_a_permuting_affine_renders_the_same_world() {
    let [nx, ny, nz] = DIMS;
    let s = SPACING.map(f64::from);
    // Index axis 0 runs along world z, axis 2 along world x.
    let affine = Affine { linear: [[0.0, 0.0, s[0]], [0.0, s[1], 0.0], [s[2], 0.0, 0.0]], translation: [0.0; 3] };
    let spacing = [SPACING[2], SPACING[1], SPACING[0]];
    let transposed = volume([nz, ny, nx], spacing, Some(affine), |a, b, c| field([c as f64, b as f64, a as f64]));
    let cam = camera();
    let want = render(&plain(), &cam, Space::World);
    let got = render(&transposed, &cam, Space::World);
    assert!(max_diff(&got, &want) <= 1, "transposed storage differs by {}/255", max_diff(&got, &want));
    assert!(max_diff(&render(&transposed, &cam, Space::Index), &want) > 40);
}

/// A rotation by `deg` degrees about world axis `axis`.
fn rotation(axis: usize, deg: f64) -> [[f64; 3]; 3] {
    let (s, c) = deg.to_radians().sin_cos();
    let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
    let mut r = [[0.0; 3]; 3];
    r[axis][axis] = 1.0;
    r[u][u] = c;
    r[u][v] = -s;
    r[v][u] = s;
    r[v][v] = c;
    r
}

fn mul(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    std::array::from_fn(|r| std::array::from_fn(|c| (0..3).map(|k| a[r][k] * b[k][c]).sum()))
}

/// An oblique placement: rotated 35° about z and 20° about x, mirrored along y, moved.
fn oblique_affine() -> Affine {
    let r = mul(rotation(0, 20.0), rotation(2, 35.0));
    let s = SPACING.map(f64::from);
    let mirror = [1.0, -1.0, 1.0];
    Affine {
        linear: std::array::from_fn(|row| std::array::from_fn(|c| r[row][c] * s[c] * mirror[c])),
        translation: [-40.0, 12.5, 7.0],
    }
}

/// The plain world-space marcher: each pixel's world ray, sampled at `t_k = k * dt` where the
/// affine's inverse puts it inside the grid, trilinear on the samples, the transfer function
/// evaluated exactly, opacity corrected for `dt`, composited front to back (no termination).
fn world_reference(
    vol: &Volume,
    affine: &Affine,
    tf: &TransferFunction,
    frame: &CameraFrame,
    dt: f64,
    unit: f64,
) -> Vec<u8> {
    let inv = invert(affine.linear);
    let to_index = |p: [f64; 3]| -> [f64; 3] {
        let d: [f64; 3] = std::array::from_fn(|r| p[r] - affine.translation[r]);
        std::array::from_fn(|r| (0..3).map(|c| inv[r][c] * d[c]).sum())
    };
    let dims = vol.dims();
    let mut out = Vec::with_capacity(frame.width * frame.height * 4);
    for y in 0..frame.height {
        for x in 0..frame.width {
            let ray = frame.ray(x, y);
            let o: [f64; 3] = ray.origin.to_array().map(f64::from);
            let d: [f64; 3] = ray.dir.to_array().map(f64::from);
            let (mut color, mut alpha) = ([0.0f64; 3], 0.0f64);
            for k in 0..4000 {
                let t = k as f64 * dt;
                let q = to_index(std::array::from_fn(|a| o[a] + t * d[a]));
                if (0..3).any(|a| q[a] < 0.0 || q[a] > (dims[a] - 1) as f64) {
                    continue;
                }
                let v = trilinear(vol, q);
                let a = tf.opacity(v).clamp(0.0, 1.0);
                if a <= 0.0 {
                    continue;
                }
                let a = 1.0 - (1.0 - a).powf(dt / unit);
                let c = tf.color(v);
                for i in 0..3 {
                    color[i] += (1.0 - alpha) * c[i] * a;
                }
                alpha += (1.0 - alpha) * a;
            }
            out.extend(color.iter().chain([&alpha]).map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8));
        }
    }
    out
}

fn trilinear(vol: &Volume, q: [f64; 3]) -> f64 {
    let dims = vol.dims();
    let i0: [usize; 3] = std::array::from_fn(|a| (q[a].floor() as usize).min(dims[a] - 2));
    let f: [f64; 3] = std::array::from_fn(|a| q[a] - i0[a] as f64);
    let mut v = 0.0;
    for n in 0..8 {
        let (di, dj, dk) = (n & 1, n >> 1 & 1, n >> 2 & 1);
        let w = [di, dj, dk].iter().zip(f).map(|(&b, f)| if b == 1 { f } else { 1.0 - f }).product::<f64>();
        v += w * f64::from(vol.get(i0[0] + di, i0[1] + dj, i0[2] + dk));
    }
    v
}

fn invert(m: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    std::array::from_fn(|r| {
        std::array::from_fn(|c| {
            let (r1, r2, c1, c2) = ((c + 1) % 3, (c + 2) % 3, (r + 1) % 3, (r + 2) % 3);
            (m[r1][c1] * m[r2][c2] - m[r1][c2] * m[r2][c1]) / det
        })
    })
}

#[test]
fn an_oblique_volume_matches_a_world_space_marcher_given_the_same_affine() {
    let affine = oblique_affine();
    assert!(affine.orientation().is_oblique());
    let vol = volume(DIMS, SPACING, Some(affine), |i, j, k| field([i as f64, j as f64, k as f64]));
    let r = Renderer::from_volume(&vol, tf(), options(Space::World)).unwrap();
    let mut cam = r.default_camera();
    cam.azimuth(25.0).elevation(10.0);
    let (w, h) = (56, 44);
    let got = Renderer::from_volume(&vol, tf(), options(Space::World)).unwrap().render(&cam, w, h).unwrap();
    let dt = 0.5 * 0.75;
    let want = world_reference(&vol, &affine, &tf(), &cam.frame(w, h), dt, 0.75);
    let covered = want.chunks(4).filter(|p| p[3] > 8).count();
    assert!(covered > 120, "the oblique volume is in view ({covered} pixels)");
    let diffs: Vec<u8> = got.pixels.iter().zip(&want).map(|(a, b)| a.abs_diff(*b)).collect();
    let worst = *diffs.iter().max().unwrap();
    // The renderer classifies through its 4096-entry table; the marcher evaluates exactly.
    assert!(worst <= 3, "differs from the world-space marcher by {worst}/255");
    // Without the affine (index space) the picture is elsewhere.
    let index = Renderer::from_volume(&vol, tf(), options(Space::Index)).unwrap().render(&cam, w, h).unwrap();
    assert!(index.pixels.iter().zip(&want).any(|(a, b)| a.abs_diff(*b) > 40));
}

#[test]
fn an_oblique_volume_renders_the_same_on_any_units_and_with_culling_off() {
    let vol = volume(DIMS, SPACING, Some(oblique_affine()), |i, j, k| field([i as f64, j as f64, k as f64]));
    let mut one = Renderer::from_volume(&vol, tf(), Options::default()).unwrap();
    let cam = one.default_camera();
    let want = one.render(&cam, 61, 47).unwrap();
    for n in [2, 5] {
        let got = Renderer::from_volume(&vol, tf(), Options::sort_first(n)).unwrap().render(&cam, 61, 47).unwrap();
        assert_eq!(got, want, "{n} sort-first units");
    }
    let mut no_culling = Options::default();
    no_culling.prepare.culling = false;
    let got = Renderer::from_volume(&vol, tf(), no_culling).unwrap().render(&cam, 61, 47).unwrap();
    assert_eq!(got, want, "culling off");
}

#[test]
fn index_space_and_an_axis_aligned_affine_render_the_grid_bit_for_bit() {
    let cam = camera();
    let want = render(&plain(), &cam, Space::World);
    let aligned = plain().with_affine(Some(Affine::axis_aligned(SPACING, [0.0; 3]))).unwrap();
    assert_eq!(render(&aligned, &cam, Space::World), want, "an affine that is the grid's moves nothing");
    assert_eq!(
        render(
            &volume(DIMS, SPACING, Some(oblique_affine()), |i, j, k| field([i as f64, j as f64, k as f64])),
            &cam,
            Space::Index
        ),
        want
    );
}

#[test]
fn a_sheared_affine_is_refused_in_world_space_and_renders_in_index_space() {
    let mut affine = Affine::axis_aligned(SPACING, [0.0; 3]);
    affine.linear[0][1] = 0.4;
    let vol = plain().with_affine(Some(affine)).unwrap();
    let err = Renderer::from_volume(&vol, tf(), options(Space::World)).err().expect("refused");
    let msg = format!("{err}");
    assert!(msg.contains("perpendicular") && msg.contains("--space index"), "{msg}");
    assert_eq!(render(&vol, &camera(), Space::Index), render(&plain(), &camera(), Space::World));
}

#[test]
fn sort_last_and_shadows_see_the_world_too() {
    let vol = volume(DIMS, SPACING, Some(oblique_affine()), |i, j, k| field([i as f64, j as f64, k as f64]));
    let cam = Renderer::from_volume(&vol, tf(), options(Space::World)).unwrap().default_camera();
    let want = Renderer::from_volume(&vol, tf(), options(Space::World)).unwrap().render(&cam, 50, 40).unwrap();
    let mut sl = options(Space::World);
    sl.distribution = Distribution::SortLast(SortLastOptions::default().into());
    sl.units = Units::new(Backend::Threads, 3);
    let got = Renderer::from_volume(&vol, tf(), sl).unwrap().render(&cam, 50, 40).unwrap();
    assert!(max_diff(&got, &want) <= 1, "sort-last differs by {}/255", max_diff(&got, &want));
    // A light given in world space lights the mirrored storage as it lights the plain one.
    let flipped = mirrored();
    let lit = |vol: &Volume| {
        let mut o = options(Space::World);
        let light = Some(LightKind::Directional { dir: [1.0, 0.3, -0.5] });
        o.distribution = Distribution::Shadows(Shadows { light, ..Shadows::default() });
        o.units = Units::new(Backend::Threads, 2);
        Renderer::from_volume(vol, tf(), o).unwrap().render(&camera(), 50, 40).unwrap()
    };
    let (a, b) = (lit(&plain()), lit(&flipped));
    assert!(a.pixels.chunks(4).filter(|p| p[3] > 0).count() > 100);
    // The mirror is exact in floating point (x ↦ 29 − x): so is the image.
    assert_eq!(a, b, "shadowed: the mirrored storage differs by {}/255", max_diff(&a, &b));
}

/// The MRI head (`SORTFIRST_TEST_DATA`), as its file places it.
fn head() -> Volume {
    let dir = std::env::var("SORTFIRST_TEST_DATA").expect("SORTFIRST_TEST_DATA names the directory of the MRI head");
    sortfirst::volume::formats::read_volume(&std::path::Path::new(&dir).join("mni152_t1_1mm.nii.gz")).unwrap()
}

/// `vol`'s samples rearranged: sample `(i, j, k)` of the result is `vol`'s sample `at(i, j, k)`.
fn rearranged(vol: &Volume, dims: [usize; 3], at: impl Fn(usize, usize, usize) -> (usize, usize, usize)) -> Vec<u8> {
    let sortfirst::volume::VoxelData::U8(src) = vol.data() else { panic!("the head is u8") };
    let mut out = Vec::with_capacity(src.len());
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let (a, b, c) = at(i, j, k);
                out.push(src[vol.index(a, b, c)]);
            }
        }
    }
    out
}

#[test]
#[ignore = "needs the MRI head: SORTFIRST_TEST_DATA"]
fn mri_head_stored_mirrored_or_transposed_with_its_affine_renders_the_same_world_through_files() {
    let original = head();
    let a = original.affine().expect("the head's sform");
    let [nx, ny, nz] = original.dims();
    let dir = tempfile::tempdir().unwrap();
    // Flipped along x on disk, the header's x column negated and its origin moved to the far
    // end: the same world. Written as NIfTI (sform), read back.
    let mut flip = a;
    for r in 0..3 {
        flip.translation[r] += a.linear[r][0] * (nx - 1) as f64;
        flip.linear[r][0] = -a.linear[r][0];
    }
    let flipped = Volume::from_vec(
        original.dims(),
        original.spacing(),
        rearranged(&original, [nx, ny, nz], |i, j, k| (nx - 1 - i, j, k)),
    )
    .unwrap()
    .with_affine(Some(flip))
    .unwrap();
    let nii = dir.path().join("flipped.nii.gz");
    sortfirst::volume::formats::write_volume(&nii, &flipped).unwrap();
    let flipped = sortfirst::volume::formats::read_volume(&nii).unwrap();
    assert_eq!(flipped.affine().unwrap().orientation().code, "LAS");
    // Transposed (z fastest): index axis 0 is world z. Written as NRRD, read back.
    let s = original.spacing();
    let mut perm = Affine { linear: [[0.0; 3]; 3], translation: a.translation };
    for r in 0..3 {
        perm.linear[r] = [a.linear[r][2], a.linear[r][1], a.linear[r][0]];
    }
    let transposed =
        Volume::from_vec([nz, ny, nx], [s[2], s[1], s[0]], rearranged(&original, [nz, ny, nx], |i, j, k| (k, j, i)))
            .unwrap()
            .with_affine(Some(perm))
            .unwrap();
    let nrrd = dir.path().join("transposed.nrrd");
    sortfirst::volume::formats::write_volume(&nrrd, &transposed).unwrap();
    let transposed = sortfirst::volume::formats::read_volume(&nrrd).unwrap();
    assert_eq!(transposed.affine().unwrap().orientation().code, "SAR");

    let tf = TransferFunction::builtin("grey-ramp").unwrap();
    let render = |v: &Volume| {
        let mut o = options(Space::World);
        o.params.ert_threshold = 1.0;
        let mut r = Renderer::from_volume(v, tf.clone(), o).unwrap();
        let cam = Renderer::from_volume(&original, tf.clone(), options(Space::World)).unwrap().default_camera();
        r.render(&cam, 160, 140).unwrap()
    };
    let want = render(&original);
    assert!(want.pixels.chunks(4).filter(|p| p[3] > 0).count() > 1500, "the head is in view");
    for (name, v) in [("flipped NIfTI", &flipped), ("transposed NRRD", &transposed)] {
        let got = render(v);
        let d = max_diff(&got, &want);
        assert!(d <= 1, "{name}: differs by {d}/255");
    }
}

#[test]
fn a_world_clip_plane_and_a_crop_box_keep_every_invariant() {
    let clip = sortfirst::render::Clip {
        crop: Some([[0.0, 0.2, 0.0], [0.8, 1.0, 1.0]]),
        plane: Some([[12.0, 14.0, 8.0], [0.7, -0.5, 0.3]]),
    };
    let clipped = |mut o: Options| {
        o.params.clip = clip;
        o
    };
    let cam = camera();
    // The world plane cuts the mirrored storage where it cuts the plain one (the crop box is
    // in each volume's own axes, so it is left out here).
    let plane_only = |mut o: Options| {
        o.params.clip = sortfirst::render::Clip { crop: None, ..clip };
        o
    };
    let flipped = mirrored();
    let plain_cut =
        Renderer::from_volume(&plain(), tf(), plane_only(options(Space::World))).unwrap().render(&cam, 64, 52).unwrap();
    let mirrored_cut =
        Renderer::from_volume(&flipped, tf(), plane_only(options(Space::World))).unwrap().render(&cam, 64, 52).unwrap();
    assert!(
        max_diff(&plain_cut, &mirrored_cut) <= 1,
        "the plane moved with the mirror: {}",
        max_diff(&plain_cut, &mirrored_cut)
    );
    assert!(max_diff(&plain_cut, &render(&plain(), &cam, Space::World)) > 40, "the plane cuts the picture");
    // Units, culling and sort-last on the oblique volume, clipped.
    let vol = volume(DIMS, SPACING, Some(oblique_affine()), |i, j, k| field([i as f64, j as f64, k as f64]));
    let cam = Renderer::from_volume(&vol, tf(), Options::default()).unwrap().default_camera();
    let want = Renderer::from_volume(&vol, tf(), clipped(Options::default())).unwrap().render(&cam, 61, 47).unwrap();
    for n in [3, 4] {
        let got =
            Renderer::from_volume(&vol, tf(), clipped(Options::sort_first(n))).unwrap().render(&cam, 61, 47).unwrap();
        assert_eq!(got, want, "{n} sort-first units, clipped");
    }
    let mut no_culling = clipped(Options::default());
    no_culling.prepare.culling = false;
    assert_eq!(Renderer::from_volume(&vol, tf(), no_culling).unwrap().render(&cam, 61, 47).unwrap(), want);
    let mut sl = clipped(options(Space::World));
    sl.distribution = Distribution::SortLast(SortLastOptions::default().into());
    sl.units = Units::new(Backend::Threads, 3);
    let one = Renderer::from_volume(&vol, tf(), clipped(options(Space::World))).unwrap().render(&cam, 61, 47).unwrap();
    let got = Renderer::from_volume(&vol, tf(), sl).unwrap().render(&cam, 61, 47).unwrap();
    assert!(max_diff(&got, &one) <= 1, "sort-last, clipped: {}", max_diff(&got, &one));
    // Shadowed frames cut the same (world) volume: the cut shows, and 3 units equal one.
    let shadowed = |options: Options, n: usize| {
        let o = Options {
            distribution: Distribution::Shadows(Shadows::default()),
            units: Units::new(Backend::Threads, n),
            ..options
        };
        Renderer::from_volume(&vol, tf(), o).unwrap().render(&cam, 30, 20).unwrap()
    };
    let cut = shadowed(clipped(options(Space::World)), 1);
    assert!(max_diff(&cut, &shadowed(options(Space::World), 1)) > 20, "the cut shows in shadowed frames");
    let three = shadowed(clipped(options(Space::World)), 3);
    assert!(max_diff(&three, &cut) <= 1, "3 shadowed units, clipped: {}", max_diff(&three, &cut));
}
