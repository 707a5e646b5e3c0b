//! Where volumes lie in the world: the affine each reader takes from its header (NIfTI sform,
//! qform and nibabel's fallbacks, NRRD spaces, MetaImage's ITK conventions, the raw sidecar),
//! each writer's round trip of rotated, mirrored and oblique affines, and 4-D NRRD and
//! MetaImage series read one volume at a time. Expected affines are worked out by hand from the
//! format's definition (quoted beside each), not by the code under test.

use flate2::write::GzEncoder;
use sortfirst_volume::formats::{read_header, read_volume, read_volume_at, time_points, write_volume};
use sortfirst_volume::{Affine, Volume, VolumeError};
use std::io::Write;
use std::path::{Path, PathBuf};

const DIMS: [usize; 3] = [5, 4, 3];
const SPACING: [f32; 3] = [0.5, 1.25, 0.7];

fn volume(seed: u16) -> Volume {
    let n = DIMS.iter().product::<usize>();
    let data = (0..n as u16).map(|i| i.wrapping_mul(2477).wrapping_add(seed.wrapping_mul(7919))).collect();
    Volume::from_vec(DIMS, SPACING, data).unwrap()
}

fn put(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn affine(linear: [[f64; 3]; 3], translation: [f64; 3]) -> Affine {
    Affine { linear, translation }
}

fn close(a: &Affine, b: &Affine, tolerance: f64) {
    let (ma, mb) = (a.matrix(), b.matrix());
    for r in 0..4 {
        for c in 0..4 {
            assert!((ma[r][c] - mb[r][c]).abs() <= tolerance, "{ma:?}\n!=\n{mb:?}");
        }
    }
}

/// Rotated by 30° about z with the spacing as axis lengths (rigid), mirrored (LAS-like, x
/// negated), oblique about two axes with a mirror, and sheared (not rigid).
fn affines() -> Vec<Affine> {
    let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    let [sx, sy, sz] = SPACING.map(f64::from);
    let rotated = affine([[c * sx, -s * sy, 0.0], [s * sx, c * sy, 0.0], [0.0, 0.0, sz]], [10.25, -20.5, 3.0]);
    let mirrored = affine([[-sx, 0.0, 0.0], [0.0, sy, 0.0], [0.0, 0.0, sz]], [90.0, -126.0, -72.0]);
    // x about 30° then about x by 20°, third axis mirrored: columns stay orthogonal.
    let (c2, s2) = (20f64.to_radians().cos(), 20f64.to_radians().sin());
    let r = [[c, -s * c2, -s * s2], [s, c * c2, c * s2], [0.0, -s2, c2]];
    let oblique = affine(std::array::from_fn(|i| [r[i][0] * sx, r[i][1] * sy, -r[i][2] * sz]), [-1.5, 2.5, 40.0]);
    let sheared = affine([[sx, 0.3, 0.0], [0.0, sy, 0.0], [0.1, 0.0, sz]], [0.0, 1.0, 2.0]);
    vec![rotated, mirrored, oblique, sheared]
}

#[test]
fn every_writer_keeps_the_affine() {
    let dir = tempfile::tempdir().unwrap();
    for (n, a) in affines().into_iter().enumerate() {
        let v = volume(1).with_affine(Some(a)).unwrap();
        for name in ["v.nii", "v.nii.gz", "v.nrrd", "v.nhdr", "v.mha", "v.mhd", "v.raw"] {
            let sub = dir.path().join(format!("{n}{}", name.replace('.', "_")));
            std::fs::create_dir(&sub).unwrap();
            let p = sub.join(name);
            write_volume(&p, &v).unwrap();
            let back = read_volume(&p).unwrap();
            assert_eq!(back.data(), v.data(), "{name}");
            let got = back.affine().unwrap_or_else(|| panic!("{name}: no affine"));
            if name.contains(".nii") {
                // srow_x/y/z are single precision: exactly the affine rounded to f32.
                let rounded = Affine {
                    linear: a.linear.map(|r| r.map(|x| f64::from(x as f32))),
                    translation: a.translation.map(|x| f64::from(x as f32)),
                };
                assert_eq!(got, rounded, "{name} {n}");
                assert_eq!(back.spacing(), SPACING, "{name}: pixdim stays the spacing");
            } else if name.contains(".m") {
                // MetaImage stores unit directions and their lengths: their product is the
                // column again within f64 rounding.
                close(&got, &a, 1e-12);
            } else {
                // NRRD and raw print each f64 in the digits that read back as itself.
                assert_eq!(got, a, "{name} {n}");
            }
        }
    }
}

/// The qform this crate writes beside the sform is the same map when the affine is rigid, and
/// is left out (`qform_code` 0) when it is not.
#[test]
fn the_nifti_qform_is_written_for_rigid_affines() {
    let dir = tempfile::tempdir().unwrap();
    for (n, a) in affines().into_iter().enumerate() {
        let p = dir.path().join(format!("{n}.nii"));
        write_volume(&p, &volume(1).with_affine(Some(a)).unwrap()).unwrap();
        let mut bytes = std::fs::read(&p).unwrap();
        let qform_code = i16::from_le_bytes([bytes[252], bytes[253]]);
        assert_eq!(qform_code, if n == 3 { 0 } else { 1 }, "affine {n}");
        if qform_code == 1 {
            bytes[254..256].copy_from_slice(&0i16.to_le_bytes()); // sform_code 0: the qform is used
            let q = read_header(&put(dir.path(), "q.nii", &bytes)).unwrap().affine.unwrap();
            close(&q, &a, 1e-5);
        }
    }
}

/// A NIfTI-1 file of `v` written by this crate, then patched at NIfTI-1 offsets.
fn nifti(v: &Volume, patch: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.nii");
    write_volume(&p, v).unwrap();
    let mut b = std::fs::read(p).unwrap();
    patch(&mut b);
    b
}

fn set_f32s(b: &mut [u8], at: usize, vs: &[f32]) {
    for (i, v) in vs.iter().enumerate() {
        b[at + 4 * i..at + 4 * i + 4].copy_from_slice(&v.to_le_bytes());
    }
}

fn set_i16(b: &mut [u8], at: usize, v: i16) {
    b[at..at + 2].copy_from_slice(&v.to_le_bytes());
}

#[test]
fn nifti_affines_follow_nibabel() {
    let dir = tempfile::tempdir().unwrap();
    let v = volume(2);
    let read = |name: &str, bytes: Vec<u8>| read_header(&put(dir.path(), name, &bytes)).unwrap().affine.unwrap();
    // The sform, as stored.
    let sform = read(
        "s.nii",
        nifti(&v, |b| {
            set_f32s(b, 280, &[0.0, -1.25, 0.0, 7.0]);
            set_f32s(b, 296, &[0.5, 0.0, 0.0, -8.0]);
            set_f32s(b, 312, &[0.0, 0.0, 0.7, 9.0]);
        }),
    );
    assert_eq!(sform, affine([[0.0, -1.25, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0, f64::from(0.7f32)]], [7.0, -8.0, 9.0]));
    // The qform: quaternion (b, c, d) = (0, 0, sin 45°) turns x onto y (90° about z); qfac -1
    // (pixdim[0]) negates the third column; qoffset is the translation.
    let q = read(
        "q.nii",
        nifti(&v, |b| {
            set_i16(b, 254, 0); // sform_code
            set_f32s(b, 76, &[-1.0]);
            set_f32s(b, 256, &[0.0, 0.0, std::f32::consts::FRAC_1_SQRT_2]);
            set_f32s(b, 268, &[1.0, 2.0, 3.0]);
        }),
    );
    close(&q, &affine([[0.0, -1.25, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0, -0.7]], [1.0, 2.0, 3.0]), 1e-6);
    // qfac 0 is taken as 1; b, c, d of unit length give a = 0 (180° about x).
    let q = read(
        "q0.nii",
        nifti(&v, |b| {
            set_i16(b, 254, 0);
            set_f32s(b, 76, &[0.0]);
            set_f32s(b, 256, &[1.0, 0.0, 0.0]);
        }),
    );
    close(&q, &affine([[0.5, 0.0, 0.0], [0.0, -1.25, 0.0], [0.0, 0.0, -0.7]], [0.0; 3]), 1e-6);
    // Neither: nibabel's shape_zoom_affine, x flipped, the centre (dims - 1) / 2 = (2, 1.5, 1)
    // at 0: translation -(centre * (-0.5, 1.25, 0.7)).
    let none = nifti(&v, |b| {
        set_i16(b, 252, 0);
        set_i16(b, 254, 0);
    });
    let base = affine([[-0.5, 0.0, 0.0], [0.0, 1.25, 0.0], [0.0, 0.0, 0.7]], [1.0, -1.875, -0.7]);
    close(&read("none.nii", none.clone()), &base, 1e-6);
    // Analyze 7.5 (no magic): the same, unless SPM's 1-based `origin` (offset 253) is set and
    // sensible; origin (3, 2, 1) puts voxel (2, 1, 0) at 0.
    let mut hdr = none[..348].to_vec();
    hdr[344..348].copy_from_slice(&[0; 4]);
    hdr[108..112].copy_from_slice(&0f32.to_le_bytes());
    put(dir.path(), "a.img", &v.data().to_bytes(false));
    put(dir.path(), "b.img", &v.data().to_bytes(false));
    close(&read("a.hdr", hdr.clone()), &base, 1e-6);
    for (i, o) in [3i16, 2, 1].into_iter().enumerate() {
        set_i16(&mut hdr, 253 + 2 * i, o);
    }
    close(&read("b.hdr", hdr), &affine(base.linear, [1.0, -1.25, 0.0]), 1e-6);
    // A singular sform is refused, naming its fields.
    let p = put(dir.path(), "bad.nii", &nifti(&v, |b| set_f32s(b, 296, &[0.0; 4])));
    let e = read_volume(&p).unwrap_err().to_string();
    assert!(e.contains("srow_x, srow_y, srow_z") && e.contains("singular"), "{e}");
}

/// An NRRD header over `DIMS` u16 samples with the given extra lines.
fn nrrd(lines: &str, v: &Volume) -> Vec<u8> {
    let mut b = format!("NRRD0004\ntype: ushort\ndimension: 3\nsizes: 5 4 3\nencoding: raw\n{lines}\n\n").into_bytes();
    b.extend(v.data().to_bytes(false));
    b
}

#[test]
fn nrrd_spaces_are_taken_to_ras() {
    let dir = tempfile::tempdir().unwrap();
    let v = volume(3);
    let dirs = "space directions: (0,2,0) (-3,0,0) (0,0,4)\nspace origin: (10,20,30)";
    let read = |name: &str, extra: &str| {
        let p = put(dir.path(), name, &nrrd(extra, &v));
        let h = read_header(&p).unwrap();
        // The spacing and origin stay the grid's: the directions' lengths, the origin as written.
        assert_eq!((h.spacing, h.origin), ([2.0, 3.0, 4.0], [10.0, 20.0, 30.0]), "{extra}");
        h.affine
    };
    let ras = affine([[0.0, -3.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 4.0]], [10.0, 20.0, 30.0]);
    for space in ["RAS", "right-anterior-superior", "3D-right-handed"] {
        assert_eq!(read("ras.nrrd", &format!("space: {space}\n{dirs}")), Some(ras), "{space}");
    }
    // LPS: x and y negated; LAS: x negated.
    let lps = affine([[0.0, 3.0, 0.0], [-2.0, 0.0, 0.0], [0.0, 0.0, 4.0]], [-10.0, -20.0, 30.0]);
    for space in ["LPS", "left-posterior-superior"] {
        assert_eq!(read("lps.nrrd", &format!("space: {space}\n{dirs}")), Some(lps), "{space}");
    }
    let las = affine([[0.0, 3.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 4.0]], [-10.0, 20.0, 30.0]);
    assert_eq!(read("las.nrrd", &format!("space: left-anterior-superior\n{dirs}")), Some(las));
    // No anatomical space: no affine (as before).
    for extra in ["space dimension: 3", "space: 3D-left-handed", "space: scanner-xyz"] {
        assert_eq!(read("plain.nrrd", &format!("{extra}\n{dirs}")), None, "{extra}");
    }
    let p = put(dir.path(), "sp.nrrd", &nrrd("spacings: 1 2 3", &v));
    assert_eq!(read_header(&p).unwrap().affine, None);
    // Singular directions are refused, naming the field.
    let p = put(dir.path(), "bad.nrrd", &nrrd("space: RAS\nspace directions: (1,0,0) (2,0,0) (0,0,1)", &v));
    let e = read_header(&p).unwrap_err().to_string();
    assert!(e.contains("space directions") && e.contains("singular"), "{e}");
}

/// Without an affine the NRRD and MetaImage writers write the headers they always wrote.
#[test]
fn headers_without_an_affine_are_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let v = volume(4);
    let p = dir.path().join("v.nhdr");
    write_volume(&p, &v).unwrap();
    assert_eq!(
        std::fs::read_to_string(&p).unwrap(),
        "NRRD0004\n# written by sortfirst\ntype: ushort\ndimension: 3\nspace dimension: 3\nsizes: 5 4 3\n\
         space directions: (0.5,0,0) (0,1.25,0) (0,0,0.7)\nspace origin: (0,0,0)\nkinds: domain domain domain\n\
         endian: little\nencoding: raw\ndata file: v.raw\n"
    );
    let p = dir.path().join("m.mhd");
    write_volume(&p, &v).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(
        text.contains("TransformMatrix = 1 0 0 0 1 0 0 0 1\nOffset = 0 0 0\nCenterOfRotation = 0 0 0\nElementSpacing = 0.5 1.25 0.7\n"),
        "{text}"
    );
    let p = dir.path().join("r.raw");
    write_volume(&p, &v).unwrap();
    assert!(!std::fs::read_to_string(dir.path().join("r.raw.json")).unwrap().contains("affine"));
}

/// A MetaImage header over `DIMS` u16 samples (attached) with the given extra lines.
fn mha(ndims: usize, extra: &str, vols: &[Volume]) -> Vec<u8> {
    let mut b =
        format!("ObjectType = Image\nNDims = {ndims}\n{extra}\nElementType = MET_USHORT\nElementDataFile = LOCAL\n")
            .into_bytes();
    for v in vols {
        b.extend(v.data().to_bytes(false));
    }
    b
}

/// ITK reads `TransformMatrix` a column at a time (MetaImageIO: direction of axis `i` is values
/// `3i..3i+3`) in LPS: a matrix that is not symmetric tells the two orders apart.
#[test]
fn metaimage_transform_matrix_is_read_as_itk_does() {
    let dir = tempfile::tempdir().unwrap();
    let v = volume(5);
    let extra = "DimSize = 5 4 3\nTransformMatrix = 0 1 0 -1 0 0 0 0 1\nOffset = 10 20 30\nElementSpacing = 2 3 4\n\
                 AnatomicalOrientation = RAI";
    let p = put(dir.path(), "r.mha", &mha(3, extra, std::slice::from_ref(&v)));
    let h = read_header(&p).unwrap();
    assert_eq!((h.spacing, h.origin), ([2.0, 3.0, 4.0], [10.0, 20.0, 30.0]));
    // Index axis 0 steps 2 mm along LPS +y (posterior), axis 1 3 mm along LPS -x (right).
    let a = h.affine.unwrap();
    assert_eq!(a.apply([1.0, 0.0, 0.0]), [-10.0, -22.0, 30.0]);
    assert_eq!(a.apply([0.0, 1.0, 0.0]), [-7.0, -20.0, 30.0]);
    assert_eq!(a.orientation().code, "PRS");
    // No TransformMatrix: no affine; a singular one is refused, naming the field.
    let p = put(dir.path(), "n.mha", &mha(3, "DimSize = 5 4 3", std::slice::from_ref(&v)));
    assert_eq!(read_header(&p).unwrap().affine, None);
    let bad = "DimSize = 5 4 3\nRotation = 1 0 0 1 0 0 0 0 1";
    let e = read_header(&put(dir.path(), "b.mha", &mha(3, bad, std::slice::from_ref(&v)))).unwrap_err().to_string();
    assert!(e.contains("Rotation") && e.contains("singular"), "{e}");
    // A zero spacing is named as the spacing, not as the singular affine it makes.
    let zero = "DimSize = 5 4 3\nTransformMatrix = 1 0 0 0 1 0 0 0 1\nElementSpacing = 1 0 1";
    let e = read_header(&put(dir.path(), "z.mha", &mha(3, zero, &[v]))).unwrap_err().to_string();
    assert!(e.contains("ElementSpacing") && e.contains("positive"), "{e}");
}

/// What NIfTI's 4-D test checks, for NRRD and MetaImage: the count, each volume, the refusals.
fn check_series(p: &Path, vols: &[Volume]) {
    assert_eq!(time_points(p).unwrap(), vols.len(), "{}", p.display());
    assert_eq!(read_header(p).unwrap().dims, DIMS);
    let e = read_volume(p).unwrap_err().to_string();
    assert!(e.contains("a 4-D series of 3 volumes; pick one (--time T, T from 0 to 2)"), "{e}");
    for (t, v) in vols.iter().enumerate() {
        let got = read_volume_at(p, Some(t)).unwrap();
        assert_eq!((got.data(), got.dims()), (v.data(), v.dims()), "{} volume {t}", p.display());
    }
    let e = read_volume_at(p, Some(3)).unwrap_err().to_string();
    assert!(e.contains("volume 3 asked for; the file holds 3 (0 to 2)"), "{e}");
}

#[test]
fn nrrd_and_metaimage_4d_series_are_read_one_volume_at_a_time() {
    let dir = tempfile::tempdir().unwrap();
    let vols = [volume(6), volume(7), volume(8)];
    let samples: Vec<u8> = vols.iter().flat_map(|v| v.data().to_bytes(false)).collect();
    let header = |encoding: &str, kinds: &str| {
        format!(
            "NRRD0004\ntype: ushort\ndimension: 4\nsizes: 5 4 3 3\nspace: LPS\n\
             space directions: (0.5,0,0) (0,1.25,0) (0,0,0.7) none\nkinds: {kinds}\nencoding: {encoding}\n\n"
        )
        .into_bytes()
    };
    let raw = [header("raw", "domain domain domain time"), samples.clone()].concat();
    let mut gz = GzEncoder::new(Vec::new(), flate2::Compression::fast());
    gz.write_all(&samples).unwrap();
    let gzipped = [header("gzip", "space space space list"), gz.finish().unwrap()].concat();
    for (name, bytes) in [("s.nrrd", &raw), ("g.nrrd", &gzipped)] {
        let p = put(dir.path(), name, bytes);
        check_series(&p, &vols);
        let h = read_header(&p).unwrap();
        assert_eq!(h.spacing, SPACING);
        assert_eq!(h.affine.unwrap().orientation().code, "LPS");
    }
    // Spacings of a series: the first three.
    let mut s =
        b"NRRD0004\ntype: ushort\ndimension: 4\nsizes: 5 4 3 3\nspacings: 0.5 1.25 0.7 nan\nencoding: raw\n\n".to_vec();
    s.extend(&samples);
    let p = put(dir.path(), "sp.nrrd", &s);
    check_series(&p, &vols);
    assert_eq!(read_header(&p).unwrap().spacing, SPACING);
    // The series axis first (a vector per voxel) is refused, naming `kinds`.
    let first = [header("raw", "vector domain domain domain"), samples.clone()].concat();
    let e = read_header(&put(dir.path(), "f.nrrd", &first)).unwrap_err().to_string();
    assert!(e.contains("field `kinds`") && e.contains("last"), "{e}");
    // A series short of its last volume is truncated.
    let short = put(dir.path(), "short.nrrd", &raw[..raw.len() - 10]);
    assert!(matches!(read_volume_at(&short, Some(0)), Err(VolumeError::Truncated { .. })));

    // MetaImage NDims = 4, DimSize x y z t, spacing and offset of four numbers, a 4×4 matrix.
    let extra = "DimSize = 5 4 3 3\nElementSpacing = 0.5 1.25 0.7 2\nOffset = 1 2 3 0\n\
                 TransformMatrix = 1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1";
    let p = put(dir.path(), "s.mha", &mha(4, extra, &vols));
    check_series(&p, &vols);
    let h = read_header(&p).unwrap();
    assert_eq!((h.spacing, h.origin), (SPACING, [1.0, 2.0, 3.0]));
    assert_eq!(h.affine.unwrap().translation, [-1.0, -2.0, 3.0]);
    let p = put(dir.path(), "five.mha", &mha(5, "DimSize = 5 4 3 3 1", &vols));
    let e = read_header(&p).unwrap_err().to_string();
    assert!(e.contains("NDims") && e.contains("is 5"), "{e}");
}

#[test]
fn a_raw_sidecar_affine_must_be_one() {
    let dir = tempfile::tempdir().unwrap();
    let v = volume(9);
    put(dir.path(), "v.raw", &v.data().to_bytes(false));
    let sidecar = |affine: &str| {
        let json = format!("{{\"dims\": [5, 4, 3], \"dtype\": \"u16\", \"affine\": {affine}}}");
        put(dir.path(), "v.raw.json", json.as_bytes());
        read_header(&dir.path().join("v.raw"))
    };
    let a = sidecar("[[0, -2, 0, 1], [1, 0, 0, 2], [0, 0, 3, 3], [0, 0, 0, 1]]").unwrap().affine.unwrap();
    assert_eq!(a, affine([[0.0, -2.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 3.0]], [1.0, 2.0, 3.0]));
    let e = sidecar("[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]").unwrap_err().to_string();
    assert!(e.contains("affine") && e.contains("last row"), "{e}");
    let e = sidecar("[[1, 0, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]").unwrap_err().to_string();
    assert!(e.contains("affine") && e.contains("singular"), "{e}");
}
