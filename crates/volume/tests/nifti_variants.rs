//! NIfTI as other tools write it: header/image pairs (NIfTI-1 `ni1`, Analyze 7.5 without a
//! magic), NIfTI-2 single files in both byte orders, and 4-D series read one volume at a time.
//! Each file is made here from its header layout (nifti1.h, nifti2.h) and read against the
//! volume it was made from.

use flate2::write::GzEncoder;
use sortfirst_volume::formats::{read_header, read_volume, read_volume_at, time_points, write_volume};
use sortfirst_volume::{Volume, VolumeError, VoxelData};
use std::io::Write;
use std::path::{Path, PathBuf};

const DIMS: [usize; 3] = [5, 4, 3];
const SPACING: [f32; 3] = [0.5, 1.25, 0.7];

fn volume(seed: u16) -> Volume {
    let n = DIMS.iter().product::<usize>();
    let data = (0..n as u16).map(|i| i.wrapping_mul(2477).wrapping_add(seed.wrapping_mul(7919))).collect();
    let v = Volume::from_vec(DIMS, SPACING, data).unwrap();
    assert!(matches!(v.data(), VoxelData::U16(_)));
    v
}

fn samples_le(v: &Volume) -> Vec<u8> {
    v.data().to_bytes(false)
}

/// A NIfTI-1 single file of `v` written by this crate.
fn nii(dir: &Path, v: &Volume) -> Vec<u8> {
    let p = dir.join("src.nii");
    write_volume(&p, v).unwrap();
    std::fs::read(p).unwrap()
}

fn put(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn same(a: &Volume, b: &Volume) {
    assert_eq!((a.dims(), a.spacing(), a.value_scale()), (b.dims(), b.spacing(), b.value_scale()));
    assert_eq!(a.data(), b.data());
}

#[test]
fn nifti1_and_analyze_pairs_read_from_either_file() {
    let dir = tempfile::tempdir().unwrap();
    let v = volume(1);
    let file = nii(dir.path(), &v);
    let mut hdr = file[..348].to_vec();
    hdr[344..348].copy_from_slice(b"ni1\0");
    hdr[108..112].copy_from_slice(&0f32.to_le_bytes()); // vox_offset: the .img starts with samples
    put(dir.path(), "pair.img", &samples_le(&v));
    let h = put(dir.path(), "pair.hdr", &hdr);
    same(&read_volume(&h).unwrap(), &v);
    same(&read_volume(&dir.path().join("pair.img")).unwrap(), &v);
    // Analyze 7.5: the same layout without a magic (SPM's scale factor in `funused1`).
    hdr[344..348].copy_from_slice(&[0; 4]);
    hdr[112..116].copy_from_slice(&2.5f32.to_le_bytes());
    put(dir.path(), "ANALYZE.IMG", &samples_le(&v));
    let h = put(dir.path(), "ANALYZE.HDR", &hdr);
    let a = read_volume(&h).unwrap();
    assert_eq!((a.value_scale().slope, a.value_scale().inter), (2.5, 0.0));
    assert_eq!(a.data(), v.data());
    // The pair's image missing: the message names it.
    let lone = put(dir.path(), "lone.hdr", &hdr);
    let e = read_volume(&lone).unwrap_err().to_string();
    assert!(e.contains("lone.img") && e.contains("No such file"), "{e}");
    // A single-file magic under a pair's name, and a pair's magic in a single file.
    let mut single = file.clone();
    let p = put(dir.path(), "single.hdr", &single);
    assert!(read_volume(&p).unwrap_err().to_string().contains("rename it .nii"));
    single[344..348].copy_from_slice(b"ni1\0");
    let p = put(dir.path(), "pairmagic.nii", &single);
    assert!(read_volume(&p).unwrap_err().to_string().contains("the header of a .hdr/.img pair"));
    // Pairs are read, not written.
    let e = write_volume(&dir.path().join("out.hdr"), &v).unwrap_err().to_string();
    assert!(e.contains("write a single .nii"), "{e}");
}

/// A NIfTI-2 single file of `v` (u16), in either byte order, `vox_offset` 544.
fn nifti2(v: &Volume, big_endian: bool, slope: f64) -> Vec<u8> {
    let mut b = vec![0u8; 544];
    let mut put = |at: usize, le: &[u8]| {
        let mut x = le.to_vec();
        if big_endian {
            x.reverse();
        }
        b[at..at + x.len()].copy_from_slice(&x);
    };
    put(0, &540i32.to_le_bytes());
    put(12, &512i16.to_le_bytes()); // datatype u16
    put(14, &16i16.to_le_bytes()); // bitpix
    let [nx, ny, nz] = v.dims().map(|d| d as i64);
    for (i, d) in [3, nx, ny, nz, 1, 1, 1, 1].into_iter().enumerate() {
        put(16 + 8 * i, &d.to_le_bytes());
    }
    let [sx, sy, sz] = v.spacing().map(f64::from);
    for (i, p) in [1.0, sx, sy, sz, 1.0, 1.0, 1.0, 1.0].into_iter().enumerate() {
        put(104 + 8 * i, &p.to_le_bytes());
    }
    put(168, &544i64.to_le_bytes());
    put(176, &slope.to_le_bytes());
    put(184, &(-3.0f64).to_le_bytes());
    b[4..12].copy_from_slice(b"n+2\0\r\n\x1a\n");
    b.extend(v.data().to_bytes(big_endian));
    b
}

#[test]
fn nifti2_single_files_read_in_both_byte_orders_and_gzipped() {
    let dir = tempfile::tempdir().unwrap();
    let v = volume(2);
    for (be, name) in [(false, "le.nii"), (true, "be.nii")] {
        let p = put(dir.path(), name, &nifti2(&v, be, 0.5));
        let got = read_volume(&p).unwrap();
        assert_eq!(got.data(), v.data(), "{name}");
        assert_eq!((got.dims(), got.spacing()), (v.dims(), v.spacing()));
        assert_eq!((got.value_scale().slope, got.value_scale().inter), (0.5, -3.0));
    }
    let mut gz = GzEncoder::new(Vec::new(), flate2::Compression::fast());
    gz.write_all(&nifti2(&v, false, 1.0)).unwrap();
    let p = put(dir.path(), "v2.nii.gz", &gz.finish().unwrap());
    assert_eq!(read_volume(&p).unwrap().data(), v.data());
    // No extension at all: told apart by its magic.
    let p = put(dir.path(), "noext", &nifti2(&v, false, 1.0));
    assert_eq!(read_volume(&p).unwrap().data(), v.data());
}

/// A 4-D NIfTI-1 file of `vols` (dim[0] = 4, dim[4] = their count).
fn series(dir: &Path, vols: &[Volume]) -> Vec<u8> {
    let mut file = nii(dir, &vols[0]);
    file[40..42].copy_from_slice(&4i16.to_le_bytes());
    file[48..50].copy_from_slice(&(vols.len() as i16).to_le_bytes());
    for v in &vols[1..] {
        file.extend(samples_le(v));
    }
    file
}

#[test]
fn a_4d_series_is_read_one_volume_at_a_time() {
    let dir = tempfile::tempdir().unwrap();
    let vols = [volume(3), volume(4), volume(5)];
    let file = series(dir.path(), &vols);
    let mut gz = GzEncoder::new(Vec::new(), flate2::Compression::fast());
    gz.write_all(&file).unwrap();
    let gz = gz.finish().unwrap();
    for (name, bytes) in [("s.nii", &file), ("s.nii.gz", &gz)] {
        let p = put(dir.path(), name, bytes);
        assert_eq!(time_points(&p).unwrap(), 3);
        assert_eq!(read_header(&p).unwrap().dims, DIMS);
        let e = read_volume(&p).unwrap_err().to_string();
        assert!(e.contains("a 4-D series of 3 volumes; pick one (--time T, T from 0 to 2)"), "{e}");
        for (t, v) in vols.iter().enumerate() {
            same(&read_volume_at(&p, Some(t)).unwrap(), v);
        }
        let e = read_volume_at(&p, Some(3)).unwrap_err().to_string();
        assert!(e.contains("volume 3 asked for; the file holds 3 (0 to 2)"), "{e}");
    }
    // A series short of its last volume is truncated, whichever volume is read.
    let short = put(dir.path(), "short.nii", &file[..file.len() - 10]);
    assert!(matches!(read_volume_at(&short, Some(0)), Err(VolumeError::Truncated { .. })));
    let mut gz = GzEncoder::new(Vec::new(), flate2::Compression::fast());
    gz.write_all(&file[..file.len() - 10]).unwrap();
    let short = put(dir.path(), "short.nii.gz", &gz.finish().unwrap());
    assert!(matches!(read_volume_at(&short, Some(1)), Err(VolumeError::Truncated { .. })));
    // A 3-D file holds volume 0 only; five dimensions are refused with the field.
    let one = put(dir.path(), "one.nii", &nii(dir.path(), &vols[0]));
    same(&read_volume_at(&one, Some(0)).unwrap(), &vols[0]);
    assert!(read_volume_at(&one, Some(1)).is_err());
    let mut five = file.clone();
    five[40..42].copy_from_slice(&5i16.to_le_bytes());
    five[50..52].copy_from_slice(&2i16.to_le_bytes());
    let p = put(dir.path(), "five.nii", &five);
    let e = read_volume(&p).unwrap_err().to_string();
    assert!(e.contains("dim[5] is 2: only 3-D volumes and 4-D series"), "{e}");
}
