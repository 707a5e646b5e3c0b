//! File formats: round trips of every format x every sample type, hand-written headers in the
//! variants other tools write, a corpus of malformed files (each with its own error variant and
//! field), and the streaming writer's temporary-file behaviour.

use flate2::write::{GzEncoder, ZlibEncoder};
use sortfirst_volume::formats::{
    create_writer, read_header, read_volume, write_volume, write_volume_with, Format, WriteOptions,
};
use sortfirst_volume::{ScalarType, ValueScale, Volume, VolumeError, VolumeHeader, VoxelData};
use std::io::Write;
use std::path::{Path, PathBuf};

const DIMS: [usize; 3] = [5, 4, 3];
const SPACING: [f32; 3] = [0.5, 1.25, 0.7];
const ORIGIN: [f32; 3] = [-10.5, 3.0, 7.25];

/// Samples covering each type's extremes, negatives and fractions.
fn values(t: ScalarType, n: usize) -> VoxelData {
    match t {
        ScalarType::U8 => VoxelData::U8(
            (0..n)
                .map(|i| match i {
                    0 => 0,
                    1 => 255,
                    _ => (i * 37 % 256) as u8,
                })
                .collect(),
        ),
        ScalarType::U16 => VoxelData::U16(
            (0..n)
                .map(|i| match i {
                    0 => 0,
                    1 => 65535,
                    _ => (i * 4099 % 65536) as u16,
                })
                .collect(),
        ),
        ScalarType::I16 => VoxelData::I16(
            (0..n)
                .map(|i| match i {
                    0 => -32768,
                    1 => 32767,
                    2 => 0,
                    3 => -1,
                    _ => ((i as i32 * 2671) % 65536 - 32768) as i16,
                })
                .collect(),
        ),
        ScalarType::F32 => VoxelData::F32(
            (0..n)
                .map(|i| match i {
                    0 => 0.0,
                    1 => f32::MAX,
                    2 => f32::MIN,
                    3 => f32::MIN_POSITIVE,
                    _ => (i as f32 - 30.0) * 0.37 + 1.0 / 3.0,
                })
                .collect(),
        ),
    }
}

fn header(t: ScalarType) -> VolumeHeader {
    VolumeHeader {
        dims: DIMS,
        spacing: SPACING,
        origin: ORIGIN,
        scalar_type: t,
        value_scale: ValueScale::default(),
        affine: None,
    }
}

fn sample(t: ScalarType) -> Volume {
    Volume::new(&header(t), values(t, DIMS.iter().product())).unwrap()
}

/// Names in `dir`, sorted.
fn listing(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    names
}

/// Writes `name` for every type with `options`, reads it back and compares everything the
/// format keeps; checks exactly `files` were left in the directory. Returns the last directory
/// for format-specific checks.
fn round_trip(name: &str, options: WriteOptions, files: &[&str], keeps_origin: bool) {
    for t in ScalarType::ALL {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(name);
        let v = sample(t);
        let ctx = format!("{name} {t} {options:?}");
        write_volume_with(&path, &v, options).unwrap_or_else(|e| panic!("{ctx}: write: {e}"));
        assert_eq!(listing(dir.path()), files, "{ctx}: files written");
        let back = read_volume(&path).unwrap_or_else(|e| panic!("{ctx}: read: {e}"));
        assert_eq!(back.scalar_type(), t, "{ctx}");
        assert_eq!(back.dims(), DIMS, "{ctx}");
        assert_eq!(back.spacing(), SPACING, "{ctx}");
        let origin = if keeps_origin { ORIGIN } else { [0.0; 3] };
        assert_eq!(back.origin(), origin, "{ctx}");
        assert_eq!(back.data(), v.data(), "{ctx}");
        assert_eq!(read_header(&path).unwrap(), back.header(), "{ctx}: read_header");
    }
}

const LE: WriteOptions = WriteOptions { big_endian: false, compress: false };
const BE: WriteOptions = WriteOptions { big_endian: true, compress: false };
const LE_Z: WriteOptions = WriteOptions { big_endian: false, compress: true };
const BE_Z: WriteOptions = WriteOptions { big_endian: true, compress: true };

#[test]
fn raw_round_trips_every_type_and_byte_order() {
    round_trip("v.raw", LE, &["v.raw", "v.raw.json"], true);
    round_trip("v.raw", BE, &["v.raw", "v.raw.json"], true);
    round_trip("v.json", LE, &["v.json", "v.raw"], true);
}

#[test]
fn raw_file_holds_the_samples_in_the_chosen_byte_order() {
    let dir = tempfile::tempdir().unwrap();
    let v = sample(ScalarType::I16);
    for (options, big) in [(LE, false), (BE, true)] {
        let path = dir.path().join("v.raw");
        write_volume_with(&path, &v, options).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), v.data().to_bytes(big));
        let sidecar = std::fs::read_to_string(dir.path().join("v.raw.json")).unwrap();
        assert!(sidecar.contains(if big { "\"big\"" } else { "\"little\"" }), "{sidecar}");
        // The sidecar path reads the same volume.
        let back = read_volume(&dir.path().join("v.raw.json")).unwrap();
        assert_eq!(back.data(), v.data());
    }
}

#[test]
fn raw_sidecar_defaults_and_alternative_name() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("a.raw"), [1u8, 2, 3, 4, 5, 6]).unwrap();
    std::fs::write(dir.path().join("a.json"), r#"{"dims": [3, 2, 1], "dtype": "uint8"}"#).unwrap();
    for p in ["a.raw", "a.json"] {
        let v = read_volume(&dir.path().join(p)).unwrap();
        assert_eq!(v.dims(), [3, 2, 1]);
        assert_eq!(v.spacing(), [1.0; 3]);
        assert_eq!(v.origin(), [0.0; 3]);
        assert_eq!(v.data(), &VoxelData::U8(vec![1, 2, 3, 4, 5, 6]));
    }
    // data_file is relative to the sidecar.
    std::fs::create_dir(dir.path().join("sub")).unwrap();
    std::fs::write(dir.path().join("sub/d.bin"), 513u16.to_be_bytes()).unwrap();
    std::fs::write(
        dir.path().join("b.json"),
        r#"{"dims":[1,1,1],"dtype":"u16","byte_order":"big","data_file":"sub/d.bin","spacing":[2,3,4]}"#,
    )
    .unwrap();
    let v = read_volume(&dir.path().join("b.json")).unwrap();
    assert_eq!(v.data(), &VoxelData::U16(vec![513]));
    assert_eq!(v.spacing(), [2.0, 3.0, 4.0]);
}

#[test]
fn nifti_round_trips_plain_and_gzip_in_both_byte_orders() {
    // NIfTI's origin is not read (conventions: axis-aligned, origin 0).
    round_trip("v.nii", LE, &["v.nii"], false);
    round_trip("v.nii", BE, &["v.nii"], false);
    round_trip("v.nii.gz", LE, &["v.nii.gz"], false);
    round_trip("v.nii.gz", BE, &["v.nii.gz"], false);
}

#[test]
fn nifti_files_are_read_by_the_nifti_crate() {
    use nifti::NiftiObject;
    let dir = tempfile::tempdir().unwrap();
    for (name, options) in [("v.nii", LE), ("v.nii.gz", LE), ("be.nii", BE)] {
        for t in ScalarType::ALL {
            let path = dir.path().join(name);
            let v = sample(t);
            write_volume_with(&path, &v, options).unwrap();
            let obj = nifti::ReaderOptions::new().read_file(&path).unwrap_or_else(|e| panic!("{name} {t}: {e}"));
            let h = obj.header();
            assert_eq!(&h.dim[..4], &[3, 5, 4, 3], "{name} {t}");
            assert_eq!(&h.pixdim[1..4], &SPACING, "{name} {t}");
            assert_eq!(h.vox_offset, 352.0);
            assert_eq!(h.bitpix as usize, t.size_bytes() * 8);
            assert_eq!(
                h.endianness,
                if options.big_endian { nifti::Endianness::Big } else { nifti::Endianness::Little }
            );
            assert_eq!(obj.volume().raw_data(), &v.data().to_bytes(options.big_endian)[..], "{name} {t}");
        }
    }
}

#[test]
fn nifti_scl_slope_becomes_the_value_scale() {
    let dir = tempfile::tempdir().unwrap();
    let scale = ValueScale { slope: 2.5, inter: -1024.0 };
    let h = VolumeHeader { value_scale: scale, ..header(ScalarType::I16) };
    let v = Volume::new(&h, values(ScalarType::I16, 60)).unwrap();
    let path = dir.path().join("ct.nii.gz");
    write_volume(&path, &v).unwrap();
    let back = read_volume(&path).unwrap();
    assert_eq!(back.value_scale(), scale);
    assert_eq!(back.data(), v.data(), "stored values are kept, not scaled");

    // scl_slope 0 means "unset": identity.
    let plain = dir.path().join("p.nii");
    write_volume(&plain, &v).unwrap();
    let mut bytes = std::fs::read(&plain).unwrap();
    bytes[112..116].copy_from_slice(&0f32.to_le_bytes());
    std::fs::write(&plain, &bytes).unwrap();
    assert_eq!(read_volume(&plain).unwrap().value_scale(), ValueScale::default());

    // The raw sidecar keeps it too; NRRD and MetaImage refuse it rather than drop it.
    let raw = dir.path().join("ct.raw");
    write_volume(&raw, &v).unwrap();
    assert_eq!(read_volume(&raw).unwrap().value_scale(), scale);
    for name in ["ct.nrrd", "ct.mha"] {
        let e = write_volume(&dir.path().join(name), &v).unwrap_err();
        assert!(matches!(e, VolumeError::Unsupported { .. }), "{name}: {e}");
        assert!(e.to_string().contains("value scale"), "{e}");
    }
}

#[test]
fn nrrd_round_trips_attached_detached_raw_and_gzip() {
    round_trip("v.nrrd", LE, &["v.nrrd"], true);
    round_trip("v.nrrd", BE, &["v.nrrd"], true);
    round_trip("v.nrrd", LE_Z, &["v.nrrd"], true);
    round_trip("v.nrrd", BE_Z, &["v.nrrd"], true);
    round_trip("v.nhdr", LE, &["v.nhdr", "v.raw"], true);
    round_trip("v.nhdr", BE, &["v.nhdr", "v.raw"], true);
    round_trip("v.nhdr", LE_Z, &["v.nhdr", "v.raw.gz"], true);
}

#[test]
fn metaimage_round_trips_attached_detached_raw_and_compressed() {
    round_trip("v.mha", LE, &["v.mha"], true);
    round_trip("v.mha", BE, &["v.mha"], true);
    round_trip("v.mha", LE_Z, &["v.mha"], true);
    round_trip("v.mhd", LE, &["v.mhd", "v.raw"], true);
    round_trip("v.mhd", BE, &["v.mhd", "v.raw"], true);
    round_trip("v.mhd", BE_Z, &["v.mhd", "v.zraw"], true);
}

#[test]
fn compressed_metaimage_states_its_compressed_size() {
    let dir = tempfile::tempdir().unwrap();
    let v = sample(ScalarType::U16);
    for name in ["v.mha", "v.mhd"] {
        let path = dir.path().join(name);
        write_volume_with(&path, &v, LE_Z).unwrap();
        let text = String::from_utf8_lossy(&std::fs::read(&path).unwrap()).into_owned();
        let size: u64 = text
            .lines()
            .find_map(|l| l.strip_prefix("CompressedDataSize = "))
            .expect("CompressedDataSize written")
            .parse()
            .unwrap();
        let stored = if name == "v.mha" {
            std::fs::metadata(&path).unwrap().len() - (text.find("LOCAL\n").unwrap() + 6) as u64
        } else {
            std::fs::metadata(dir.path().join("v.zraw")).unwrap().len()
        };
        assert_eq!(size, stored, "{name}");
    }
}

#[test]
fn hand_written_nrrd_headers_in_other_tools_styles() {
    let dir = tempfile::tempdir().unwrap();
    // Attached, `spacings`, comments, key:=value, CRLF lines, byte skip.
    let mut f = b"NRRD0005\r\n# a comment\r\ntype: unsigned short int\r\ndimension: 3\r\nsizes: 2 1 1\r\n\
spacings: 0.5 2 3\r\nendian: big\r\nencoding: raw\r\nbyte skip: 3\r\nsome key:=some: value\r\n\r\n"
        .to_vec();
    f.extend_from_slice(&[9, 9, 9, 0x01, 0x02, 0xff, 0xfe]);
    std::fs::write(dir.path().join("a.nrrd"), &f).unwrap();
    let v = read_volume(&dir.path().join("a.nrrd")).unwrap();
    assert_eq!(v.data(), &VoxelData::U16(vec![0x0102, 0xfffe]));
    assert_eq!(v.spacing(), [0.5, 2.0, 3.0]);

    // Detached, data file in a subdirectory, byte skip -1 (data at the end), off-axis directions
    // give the spacing by their length.
    std::fs::create_dir(dir.path().join("data")).unwrap();
    std::fs::write(dir.path().join("data/b.img"), [7u8, 7, 1, 2, 3, 4]).unwrap();
    std::fs::write(
        dir.path().join("b.nhdr"),
        "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 1\nspace: left-posterior-superior\n\
         space directions: (0,3,4) (1, 0, 0) (0,0,2)\nspace origin: (1,2,3)\nencoding: raw\n\
         data file: data/b.img\nbyte skip: -1\n",
    )
    .unwrap();
    let v = read_volume(&dir.path().join("b.nhdr")).unwrap();
    assert_eq!(v.data(), &VoxelData::U8(vec![1, 2, 3, 4]));
    assert_eq!(v.spacing(), [5.0, 1.0, 2.0]);
    assert_eq!(v.origin(), [1.0, 2.0, 3.0]);

    // gzip with a byte skip, which applies to the decompressed data.
    let mut gz = GzEncoder::new(Vec::new(), flate2::Compression::fast());
    gz.write_all(&[0, 0, 1, 0, 0, 0, 0x00, 0x00, 0x20, 0x41]).unwrap();
    let mut f = b"NRRD0004\ntype: float\ndimension: 3\nsizes: 1 1 2\nencoding: gz\nbyte skip: 2\n\n".to_vec();
    f.extend_from_slice(&gz.finish().unwrap());
    std::fs::write(dir.path().join("c.nrrd"), &f).unwrap();
    let v = read_volume(&dir.path().join("c.nrrd")).unwrap();
    assert_eq!(v.data(), &VoxelData::F32(vec![f32::from_bits(1), 10.0]));
}

#[test]
fn hand_written_metaimage_headers_in_other_tools_styles() {
    let dir = tempfile::tempdir().unwrap();
    // HeaderSize -1, ElementSize, Origin, MSB flag by its other name.
    std::fs::write(dir.path().join("a.img"), [0xaa, 0xbb, 0xff, 0x80]).unwrap();
    std::fs::write(
        dir.path().join("a.mhd"),
        "ObjectType = Image\nNDims = 3\nDimSize = 1 1 1\nElementSize = 2 2 2\nOrigin = 1 2 3\n\
         ElementByteOrderMSB = True\nHeaderSize = -1\nElementType = MET_SHORT\nElementDataFile = a.img\n",
    )
    .unwrap();
    let v = read_volume(&dir.path().join("a.mhd")).unwrap();
    assert_eq!(v.data(), &VoxelData::I16(vec![-128]));
    assert_eq!(v.spacing(), [2.0; 3]);
    assert_eq!(v.origin(), [1.0, 2.0, 3.0]);

    // Compressed without CompressedDataSize, attached.
    let mut z = ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
    z.write_all(&[1, 2, 3, 4]).unwrap();
    let mut f =
        b"NDims = 3\nDimSize = 2 2 1\nCompressedData = True\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n"
            .to_vec();
    f.extend_from_slice(&z.finish().unwrap());
    std::fs::write(dir.path().join("b.mha"), &f).unwrap();
    assert_eq!(read_volume(&dir.path().join("b.mha")).unwrap().data(), &VoxelData::U8(vec![1, 2, 3, 4]));
}

#[test]
fn format_comes_from_the_name_or_the_first_bytes() {
    let cases = [
        ("a.raw", Some(Format::Raw)),
        ("a.raw.json", Some(Format::Raw)),
        ("a.NII.GZ", Some(Format::Nifti)),
        ("a.nii", Some(Format::Nifti)),
        ("a.nhdr", Some(Format::Nrrd)),
        ("a.nrrd", Some(Format::Nrrd)),
        ("a.mha", Some(Format::MetaImage)),
        ("a.mhd", Some(Format::MetaImage)),
        ("a.png", None),
        ("a.gz", None),
    ];
    for (name, f) in cases {
        assert_eq!(Format::from_path(Path::new(name)), f, "{name}");
    }
    let dir = tempfile::tempdir().unwrap();
    let v = sample(ScalarType::U8);
    for (name, renamed) in [("v.nii.gz", "v.vol1"), ("v.nii", "v.vol2"), ("v.nrrd", "v.vol3"), ("v.mha", "v.vol4")] {
        write_volume(&dir.path().join(name), &v).unwrap();
        std::fs::rename(dir.path().join(name), dir.path().join(renamed)).unwrap();
        assert_eq!(read_volume(&dir.path().join(renamed)).unwrap().data(), v.data(), "{name}");
    }
    std::fs::write(dir.path().join("junk.bin"), b"hello").unwrap();
    assert!(matches!(read_volume(&dir.path().join("junk.bin")), Err(VolumeError::Unsupported { .. })));
    assert!(matches!(create_writer(&dir.path().join("x.png"), &v.header()), Err(VolumeError::Unsupported { .. })));
}

// ---------------------------------------------------------------------------------------------
// Malformed files: each gives its own variant, naming the field.

/// A temporary directory with helpers to write files into it.
struct Corpus(tempfile::TempDir);

impl Corpus {
    fn new() -> Self {
        Self(tempfile::tempdir().unwrap())
    }
    fn put(&self, name: &str, bytes: impl AsRef<[u8]>) -> PathBuf {
        let p = self.0.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    }
    /// A valid file of `sample(t)` written by the crate, as bytes.
    fn written(&self, name: &str, t: ScalarType) -> Vec<u8> {
        let p = self.0.path().join(format!("tmp-{name}"));
        write_volume(&p, &sample(t)).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::remove_file(&p).unwrap();
        bytes
    }
}

/// The error reading `path`, checked to name `field` and the file.
fn error_naming(path: &Path, field: &str) -> VolumeError {
    let e = match read_volume(path) {
        Ok(_) => panic!("{} read without error", path.display()),
        Err(e) => e,
    };
    let msg = e.to_string();
    assert!(msg.contains(field), "`{msg}` does not name `{field}`");
    let name = path.file_name().unwrap().to_string_lossy().into_owned();
    assert!(msg.contains(&name) || matches!(e, VolumeError::TooLarge { .. }), "`{msg}` does not name the file");
    e
}

const SIDECAR_U16: &str = r#"{"dims":[5,4,3],"dtype":"u16"}"#;

#[test]
fn truncated_and_oversize_raw() {
    let c = Corpus::new();
    c.put("t.raw.json", SIDECAR_U16);
    let p = c.put("t.raw", [0u8; 100]);
    let e = error_naming(&p, "120");
    assert!(matches!(e, VolumeError::Truncated { expected: 120, found: 100, .. }), "{e}");

    c.put("o.raw.json", SIDECAR_U16);
    let p = c.put("o.raw", [0u8; 130]);
    let e = error_naming(&p, "dims");
    assert!(matches!(e, VolumeError::SizeMismatch { expected: 120, found: 130, .. }), "{e}");
}

#[test]
fn zero_negative_and_absurd_dimensions() {
    let c = Corpus::new();
    c.put("z.raw", []);
    let p = c.put("z.raw.json", r#"{"dims":[0,4,3],"dtype":"u8"}"#);
    assert!(matches!(error_naming(&p, "dims"), VolumeError::BadField { .. }));

    let p = c.put("n.nrrd", "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 5 -4 3\nencoding: raw\n\n");
    let e = error_naming(&p, "sizes");
    assert!(matches!(e, VolumeError::BadField { .. }), "{e}");
    assert!(e.to_string().contains("-4"), "{e}");

    // Within MAX_DIM per axis but 1e15 bytes: the header reads, the volume does not (and
    // nothing is allocated: the data file is 3 bytes).
    let p =
        c.put("huge.nrrd", "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 100000 100000 100000\nencoding: raw\n\nabc");
    assert_eq!(read_header(&p).unwrap().dims, [100000; 3]);
    let e = read_volume(&p).unwrap_err();
    assert!(matches!(e, VolumeError::TooLarge { .. }), "{e}");

    let p = c.put("huge.mhd", "NDims = 3\nDimSize = 99999999 2 2\nElementType = MET_UCHAR\nElementDataFile = x.raw\n");
    assert!(matches!(error_naming(&p, "DimSize"), VolumeError::BadField { .. }));

    let mut nii = c.written("n.nii", ScalarType::U8);
    nii[44..46].copy_from_slice(&(-4i16).to_le_bytes());
    let p = c.put("neg.nii", &nii);
    assert!(matches!(error_naming(&p, "dim"), VolumeError::BadField { .. }));
}

#[test]
fn unknown_type_in_each_format() {
    let c = Corpus::new();
    c.put("a.raw", [0u8; 60 * 4]);
    let p = c.put("a.raw.json", r#"{"dims":[5,4,3],"dtype":"i32"}"#);
    let e = error_naming(&p, "dtype");
    assert!(matches!(e, VolumeError::UnknownType { .. }), "{e}");

    let p = c.put("a.nrrd", "NRRD0004\ntype: double\ndimension: 3\nsizes: 1 1 1\nencoding: raw\n\n12345678");
    assert!(matches!(error_naming(&p, "type"), VolumeError::UnknownType { .. }));

    let p = c.put("a.mha", "NDims = 3\nDimSize = 1 1 1\nElementType = MET_DOUBLE\nElementDataFile = LOCAL\n12345678");
    assert!(matches!(error_naming(&p, "ElementType"), VolumeError::UnknownType { .. }));

    // NIfTI: int32 (8), float64 (64) and RGB (128) are valid NIfTI types this crate does not hold.
    for code in [8i16, 64, 128] {
        let mut nii = c.written("a.nii", ScalarType::F32);
        nii[70..72].copy_from_slice(&code.to_le_bytes());
        let p = c.put(&format!("t{code}.nii"), &nii);
        let e = error_naming(&p, "datatype");
        assert!(matches!(e, VolumeError::UnknownType { .. }), "{e}");
        assert!(e.to_string().contains(&code.to_string()), "{e}");
    }
}

/// Bytes that are no gzip or zlib stream.
fn noise(n: usize) -> Vec<u8> {
    let mut x = 0x2545_f491u32;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            x as u8
        })
        .collect()
}

#[test]
fn bad_gzip_in_each_compressed_format() {
    let c = Corpus::new();
    let p = c.put("r.nii.gz", noise(500));
    let e = read_volume(&p).unwrap_err();
    assert!(matches!(e, VolumeError::BadGzip { .. }), "{e}");
    assert!(e.to_string().contains("r.nii.gz"), "{e}");

    // A gzip magic followed by noise.
    let mut g = vec![0x1f, 0x8b];
    g.extend(noise(500));
    let p = c.put("g.nii.gz", &g);
    assert!(matches!(read_volume(&p), Err(VolumeError::BadGzip { .. })));

    let mut f = b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 5 4 3\nencoding: gzip\n\n".to_vec();
    f.extend(noise(200));
    let p = c.put("g.nrrd", &f);
    assert!(matches!(read_volume(&p), Err(VolumeError::BadGzip { .. })));

    let mut f =
        b"NDims = 3\nDimSize = 5 4 3\nCompressedData = True\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n"
            .to_vec();
    f.extend(noise(200));
    let p = c.put("g.mha", &f);
    assert!(matches!(read_volume(&p), Err(VolumeError::BadGzip { .. })));

    // A valid stream with a corrupt checksum.
    let mut gz = c.written("v.nii.gz", ScalarType::U8);
    let n = gz.len();
    gz[n - 8] ^= 0xff;
    let p = c.put("crc.nii.gz", &gz);
    assert!(matches!(read_volume(&p), Err(VolumeError::BadGzip { .. })));
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut e = GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

#[test]
fn compressed_data_of_the_wrong_size() {
    let c = Corpus::new();
    let nii = c.written("v.nii", ScalarType::U16);
    let mut long = nii.clone();
    long.extend_from_slice(&[0; 10]);
    let p = c.put("long.nii.gz", gzip(&long));
    let e = error_naming(&p, "dim");
    assert!(matches!(e, VolumeError::SizeMismatch { expected: 120, found: 130, .. }), "{e}");
    let p = c.put("short.nii.gz", gzip(&nii[..nii.len() - 10]));
    assert!(matches!(read_volume(&p), Err(VolumeError::Truncated { expected: 120, found: 110, .. })));

    let head = b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 5 4 3\nencoding: gzip\n\n".to_vec();
    let p = c.put("long.nrrd", [head.clone(), gzip(&[1; 61])].concat());
    assert!(matches!(error_naming(&p, "sizes"), VolumeError::SizeMismatch { expected: 60, found: 61, .. }));
    let p = c.put("short.nrrd", [head, gzip(&[1; 59])].concat());
    assert!(matches!(read_volume(&p), Err(VolumeError::Truncated { expected: 60, found: 59, .. })));

    // A compressed MetaImage whose CompressedDataSize disagrees with the file.
    let mut mha = Vec::new();
    write_volume_with(&c.0.path().join("z.mha"), &sample(ScalarType::U8), LE_Z).unwrap();
    mha.extend(std::fs::read(c.0.path().join("z.mha")).unwrap());
    mha.extend_from_slice(b"extra");
    let p = c.put("z2.mha", &mha);
    assert!(matches!(error_naming(&p, "CompressedDataSize"), VolumeError::SizeMismatch { .. }));
}

#[test]
fn malformed_sidecar_json() {
    let c = Corpus::new();
    c.put("m.raw", [0u8; 60]);
    let p = c.put("m.raw.json", r#"{"dims": [5, 4, 3], "dtype": "u8""#);
    let e = read_volume(&c.0.path().join("m.raw")).unwrap_err();
    assert!(matches!(e, VolumeError::Json { .. }), "{e}");
    assert!(e.to_string().contains("m.raw.json"), "{e}");

    std::fs::write(&p, r#"{"dims": [5, 4, 3]}"#).unwrap();
    assert!(matches!(error_naming(&p, "dtype"), VolumeError::BadField { .. }));
    std::fs::write(&p, r#"{"dims": [5, 4, 3], "dtype": "u8", "byte_order": "middle"}"#).unwrap();
    assert!(matches!(error_naming(&p, "byte_order"), VolumeError::BadField { .. }));
    std::fs::write(&p, r#"{"dims": [5, 4], "dtype": "u8"}"#).unwrap();
    assert!(matches!(error_naming(&p, "dims"), VolumeError::BadField { .. }));

    let p = c.put("lonely.raw", [0u8; 4]);
    assert!(matches!(error_naming(&p, "sidecar"), VolumeError::BadField { .. }));
}

#[test]
fn missing_and_unsupported_header_fields() {
    let c = Corpus::new();
    let p = c.put("s.nrrd", "NRRD0004\ntype: uchar\ndimension: 3\nencoding: raw\n\n");
    assert!(matches!(error_naming(&p, "sizes"), VolumeError::BadField { .. }));
    let p = c.put("e.nrrd", "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 1 1 1\nencoding: ascii\n\n1");
    assert!(matches!(error_naming(&p, "encoding"), VolumeError::Unsupported { .. }));
    let p = c.put("d.nrrd", "NRRD0004\ntype: uchar\ndimension: 2\nsizes: 1 1\nencoding: raw\n\n1");
    assert!(matches!(error_naming(&p, "dimension"), VolumeError::BadField { .. }));
    let p = c.put("m.nrrd", "NRRD0004x\n");
    assert!(matches!(read_volume(&p), Err(VolumeError::BadField { .. })));
    let p = c.put("magic.nrrd", "NRRX0004\ntype: uchar\n");
    assert!(matches!(error_naming(&p, "magic"), VolumeError::BadField { .. }));

    let p = c.put("2d.mhd", "NDims = 2\nDimSize = 4 4\nElementType = MET_UCHAR\nElementDataFile = x.raw\n");
    assert!(matches!(error_naming(&p, "NDims"), VolumeError::BadField { .. }));
    let p = c.put("nofile.mhd", "NDims = 3\nDimSize = 4 4 4\nElementType = MET_UCHAR\n");
    assert!(matches!(error_naming(&p, "ElementDataFile"), VolumeError::BadField { .. }));
    let p = c.put("list.mhd", "NDims = 3\nDimSize = 4 4 4\nElementType = MET_UCHAR\nElementDataFile = LIST\n");
    assert!(matches!(error_naming(&p, "ElementDataFile"), VolumeError::Unsupported { .. }));

    let mut nii = c.written("v.nii", ScalarType::U8);
    nii[40..42].copy_from_slice(&2i16.to_le_bytes());
    let p = c.put("2d.nii", &nii);
    assert!(matches!(error_naming(&p, "dim"), VolumeError::BadField { .. }));
    nii[40..42].copy_from_slice(&4i16.to_le_bytes());
    nii[48..50].copy_from_slice(&1i16.to_le_bytes());
    let p = c.put("4d1.nii", &nii);
    assert_eq!(read_volume(&p).unwrap().dims(), DIMS, "dim[0] = 4 with dim[4] = 1 is one volume");
    nii[48..50].copy_from_slice(&2i16.to_le_bytes());
    let p = c.put("4d2.nii", &nii);
    assert!(matches!(error_naming(&p, "dim"), VolumeError::BadField { .. }));
    let p = c.put("short.nii", &nii[..200]);
    assert!(matches!(error_naming(&p, "sizeof_hdr"), VolumeError::BadField { .. }));
    let nii = c.written("v.nii", ScalarType::U8);
    let p = c.put("trunc.nii", &nii[..nii.len() - 1]);
    assert!(matches!(read_volume(&p), Err(VolumeError::Truncated { expected: 60, found: 59, .. })));

    let missing = c.0.path().join("absent.nrrd");
    assert!(matches!(read_volume(&missing), Err(VolumeError::Io { .. })));
}

// ---------------------------------------------------------------------------------------------
// The streaming writer.

#[test]
fn slabs_stream_to_the_same_file_as_a_whole_volume() {
    let dir = tempfile::tempdir().unwrap();
    let v = sample(ScalarType::F32);
    let VoxelData::F32(all) = v.data() else { unreachable!() };
    let plane = DIMS[0] * DIMS[1];
    // Distinct stems: `a.mhd` writes `a.raw`, which must not be another volume's file.
    for name in ["a.raw", "b.nii.gz", "c.nrrd", "d.mhd"] {
        let path = dir.path().join(name);
        let mut w = create_writer(&path, &v.header()).unwrap();
        for z in all.chunks(plane) {
            w.write_slab(&VoxelData::F32(z.to_vec())).unwrap();
        }
        w.finish().unwrap();
        assert_eq!(read_volume(&path).unwrap().data(), v.data(), "{name}");
    }
}

#[test]
fn an_unfinished_writer_leaves_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let v = sample(ScalarType::U16);
    let VoxelData::U16(all) = v.data() else { unreachable!() };
    let plane = DIMS[0] * DIMS[1];
    for name in ["a.raw", "a.nii", "a.nii.gz", "a.nhdr", "a.nrrd", "a.mhd", "a.mha"] {
        let path = dir.path().join(name);
        // Dropped without finish.
        let mut w = create_writer(&path, &v.header()).unwrap();
        w.write_slab(&VoxelData::U16(all[..plane].to_vec())).unwrap();
        assert_eq!(listing(dir.path()).len(), 1, "{name}: one temporary file while writing");
        drop(w);
        assert!(listing(dir.path()).is_empty(), "{name}: {:?}", listing(dir.path()));

        // Finished too early.
        let mut w = create_writer(&path, &v.header()).unwrap();
        w.write_slab(&VoxelData::U16(all[..2 * plane].to_vec())).unwrap();
        let e = w.finish().unwrap_err();
        assert!(matches!(e, VolumeError::SizeMismatch { expected: 120, found: 80, .. }), "{name}: {e}");
        assert!(listing(dir.path()).is_empty(), "{name}: {:?}", listing(dir.path()));
    }
}

#[test]
fn writer_rejects_slabs_that_do_not_fit() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.nrrd");
    let h = header(ScalarType::U8);
    let mut w = create_writer(&path, &h).unwrap();
    assert!(matches!(w.write_slab(&VoxelData::U16(vec![0; 20])), Err(VolumeError::Invalid(_))));
    assert!(matches!(w.write_slab(&VoxelData::U8(vec![0; 7])), Err(VolumeError::Invalid(_))));
    assert!(matches!(w.write_slab(&VoxelData::U8(vec![0; 80])), Err(VolumeError::Invalid(_))));
    w.write_slab(&VoxelData::U8(vec![0; 60])).unwrap();
    w.finish().unwrap();
    assert_eq!(listing(dir.path()), ["a.nrrd"]);

    let bad = VolumeHeader { dims: [0, 1, 1], ..h.clone() };
    assert!(matches!(create_writer(&dir.path().join("b.nrrd"), &bad), Err(VolumeError::BadField { .. })));
    let e = write_volume_with(&dir.path().join("c.raw"), &sample(ScalarType::U8), LE_Z).unwrap_err();
    assert!(matches!(e, VolumeError::Unsupported { .. }), "{e}");
    let e = write_volume_with(&dir.path().join("c.nii"), &sample(ScalarType::U8), LE_Z).unwrap_err();
    assert!(matches!(e, VolumeError::Unsupported { .. }), "{e}");
    assert_eq!(listing(dir.path()), ["a.nrrd"]);
}

#[test]
fn a_written_file_replaces_an_existing_one() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.mha");
    write_volume(&path, &sample(ScalarType::U8)).unwrap();
    write_volume(&path, &sample(ScalarType::F32)).unwrap();
    assert_eq!(read_volume(&path).unwrap().scalar_type(), ScalarType::F32);
    assert_eq!(listing(dir.path()), ["a.mha"]);
}

// ---------------------------------------------------------------------------------------------
// A real file, when the test data is available.

#[test]
#[ignore = "needs SORTFIRST_TEST_DATA (the MRI head); .ci/run runs it"]
fn mri_head_reads_as_the_mni152_template() {
    let dir = std::env::var_os("SORTFIRST_TEST_DATA")
        .expect("SORTFIRST_TEST_DATA must name the folder holding mni152_t1_1mm.nii.gz");
    let path = Path::new(&dir).join("mni152_t1_1mm.nii.gz");
    let h = read_header(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(h.dims, [197, 233, 189]);
    assert_eq!(h.scalar_type, ScalarType::U8);
    assert_eq!(h.spacing, [1.0; 3]);
    let v = read_volume(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(v.header(), h);
    assert_eq!(v.voxel_count(), 197 * 233 * 189);
    assert!(v.value_range()[1] > v.value_range()[0], "the template is not blank");
}
