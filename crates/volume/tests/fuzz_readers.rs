//! Mutation fuzzing of every volume reader: NIfTI-1 (`.nii`, `.nii.gz`), NRRD (`.nrrd`,
//! `.nhdr` + data, raw and gzip), MetaImage (`.mha`, `.mhd` + data, raw and zlib), raw + JSON
//! sidecar, files named without a known extension (format detected from the bytes), and DICOM
//! series (a directory of slice files, one of which is mutated).
//!
//! Seeds are small volumes of every sample type written by this crate's own writers, in both
//! byte orders and with and without compression (NIfTI and raw also with a value scale). A case
//! picks a seed and one of its files and applies 1 to 4 mutations ([`sortfirst_fuzz::mutate`]):
//! to the file's bytes, or for a compressed file sometimes to its decompressed bytes, which are
//! then compressed again (so the mutation reaches the header behind the gzip of a `.nii.gz`, or
//! the sample count of a gzip data file). The files are written to a fresh temporary directory
//! and read with [`read_volume`] and [`read_header`].
//!
//! The property: the readers return `Ok` or `Err`, never panic, hang or allocate beyond the
//! memory limit (`SORTFIRST_MEMORY_LIMIT=64MiB`, set before any case; the capped allocator
//! aborts on any single allocation above 256 MiB). When `read_volume` succeeds, the volume
//! keeps its invariants (dims in range and matching the sample count, finite positive spacing,
//! finite origin and value scale, finite float samples, the value range their minimum and
//! maximum) and `read_header` gives the same header.
//!
//! `SORTFIRST_FUZZ_CASES=N` runs N cases per target (see `docs/fuzzing.md`).

// The DICOM series writer of `tests/dicom.rs`; this target uses part of it.
#[allow(dead_code)]
mod dicom_writer;

use flate2::read::{MultiGzDecoder, ZlibDecoder};
use flate2::write::{GzEncoder, ZlibEncoder};
use proptest::prelude::*;
use sortfirst_fuzz::mutate::{apply_all, mutations, At, Mutation};
use sortfirst_fuzz::{escape, fuzz, set_env_once, Outcome};
use sortfirst_volume::formats::{read_header, read_volume, write_volume_with, WriteOptions};
use sortfirst_volume::memory::LIMIT_ENV;
use sortfirst_volume::volume::MAX_DIM;
use sortfirst_volume::{ScalarType, ValueScale, Volume, VolumeHeader, VoxelData};
use std::io::{Read, Write};
use std::path::Path;
use std::sync::OnceLock;

#[global_allocator]
static ALLOC: sortfirst_fuzz::CappedAlloc = sortfirst_fuzz::CappedAlloc;

/// Cases per target in CI.
const CI_CASES: u32 = 1500;

/// Words of the text headers, for inserted tokens.
const VOCABULARY: &[&str] = &[
    "NRRD0004",
    "type: ",
    "sizes: ",
    "dimension: ",
    "encoding: ",
    "gzip",
    "raw",
    "endian: ",
    "big",
    "little",
    "byte skip: ",
    "data file: ",
    "LIST",
    "space directions: ",
    "(1,0,0)",
    "none",
    "space origin: ",
    "line skip: ",
    "spacings: ",
    "float",
    "uchar",
    "ushort",
    "short",
    "int",
    "double",
    "NDims = ",
    "DimSize = ",
    "ElementType = ",
    "MET_FLOAT",
    "MET_UCHAR",
    "MET_DOUBLE",
    "ElementDataFile = ",
    "LOCAL",
    "HeaderSize = ",
    "CompressedData = True",
    "CompressedDataSize = ",
    "BinaryDataByteOrderMSB = True",
    "ElementSpacing = ",
    "Offset = ",
    "ElementNumberOfChannels = ",
    "ObjectType = ",
    "\"dims\"",
    "\"dtype\"",
    "\"f32\"",
    "\"u16\"",
    "\"byte_order\"",
    "\"big\"",
    "\"data_file\"",
    "\"value_scale\"",
    "\"slope\"",
    "\"spacing\"",
    "n+1\0",
    "ni1\0",
    "\u{1f}\u{8b}",
    ": ",
    " = ",
    ",",
    "(",
    ")",
    "[",
    "]",
    "{",
    "}",
    "\"",
    "#",
];

/// How a seed file is stored.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Encoding {
    Plain,
    /// A whole gzip file (`.nii.gz`, a `.raw.gz` data file).
    Gzip,
    /// A whole zlib stream (a MetaImage `.zraw` data file).
    Zlib,
}

/// One file of a seed: its name, its bytes as written, and how they are stored.
struct SeedFile {
    name: String,
    bytes: Vec<u8>,
    encoding: Encoding,
}

/// A volume as one writer wrote it: the file to open and every file written.
struct Seed {
    what: String,
    open: String,
    files: Vec<SeedFile>,
}

/// A small volume of type `t` with extremes, negatives and fractions.
fn seed_volume(t: ScalarType, scaled: bool) -> Volume {
    let dims = [3, 4, 2];
    let n = 24;
    let data = match t {
        ScalarType::U8 => VoxelData::U8((0..n).map(|i| (i * 37 % 256) as u8).collect()),
        ScalarType::U16 => VoxelData::U16((0..n).map(|i| (i * 4099 % 65536) as u16).collect()),
        ScalarType::I16 => VoxelData::I16((0..n).map(|i| (i as i16 - 12) * 2500).collect()),
        ScalarType::F32 => VoxelData::F32((0..n).map(|i| (i as f32 - 10.0) * 0.37).collect()),
    };
    let value_scale = if scaled { ValueScale { slope: 0.5, inter: -1024.0 } } else { ValueScale::default() };
    let header = VolumeHeader {
        dims,
        spacing: [0.5, 1.25, 2.0],
        origin: [-3.0, 0.5, 7.25],
        scalar_type: t,
        value_scale,
        affine: None,
    };
    Volume::new(&header, data).expect("seed volume")
}

fn decode(bytes: &[u8], encoding: Encoding) -> Vec<u8> {
    let mut out = Vec::new();
    match encoding {
        Encoding::Plain => out.extend_from_slice(bytes),
        Encoding::Gzip => {
            MultiGzDecoder::new(bytes).read_to_end(&mut out).expect("seed gzip");
        }
        Encoding::Zlib => {
            ZlibDecoder::new(bytes).read_to_end(&mut out).expect("seed zlib");
        }
    }
    out
}

fn encode(bytes: &[u8], encoding: Encoding) -> Vec<u8> {
    match encoding {
        Encoding::Plain => bytes.to_vec(),
        Encoding::Gzip => {
            let mut e = GzEncoder::new(Vec::new(), flate2::Compression::fast());
            e.write_all(bytes).expect("in memory");
            e.finish().expect("in memory")
        }
        Encoding::Zlib => {
            let mut e = ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
            e.write_all(bytes).expect("in memory");
            e.finish().expect("in memory")
        }
    }
}

/// Every seed of one family: `names` are the file names to write (each in every type, both
/// byte orders, and compressed where `compress`), `scale` whether the format keeps a value
/// scale. A name without a known extension (`detect`) is written as `as_name` and renamed.
fn write_seeds(names: &[(&str, bool)], scale: bool) -> Vec<Seed> {
    let mut seeds = Vec::new();
    for &(name, compress) in names {
        for t in ScalarType::ALL {
            for big_endian in [false, true] {
                let dir = tempfile::tempdir().expect("temporary directory");
                let options = WriteOptions { big_endian, compress };
                let volume = seed_volume(t, scale && big_endian);
                write_volume_with(&dir.path().join(name), &volume, options).expect("seed written");
                let mut files: Vec<SeedFile> = std::fs::read_dir(dir.path())
                    .expect("listing")
                    .map(|e| {
                        let e = e.expect("entry");
                        let name = e.file_name().to_string_lossy().into_owned();
                        let bytes = std::fs::read(e.path()).expect("seed file");
                        let encoding = if name.ends_with(".gz") {
                            Encoding::Gzip
                        } else if name.ends_with(".zraw") {
                            Encoding::Zlib
                        } else {
                            Encoding::Plain
                        };
                        SeedFile { name, bytes, encoding }
                    })
                    .collect();
                files.sort_by(|a, b| a.name.cmp(&b.name));
                seeds.push(Seed { what: format!("{name} {t} big_endian={big_endian}"), open: name.into(), files });
            }
        }
    }
    seeds
}

/// Seeds renamed so their names say nothing: the reader detects the format from the bytes.
fn detect_seeds() -> Vec<Seed> {
    let mut seeds = write_seeds(&[("v.nii", false), ("v.nii.gz", false), ("v.nrrd", false), ("v.mha", false)], false);
    for s in &mut seeds {
        for f in &mut s.files {
            f.name = "volume".into();
        }
        s.open = "volume".into();
    }
    seeds
}

/// DICOM series of 4 slices of 6×5, one seed per transfer syntax (and one mixing them all), opened
/// as their directory.
fn dicom_seeds() -> Vec<Seed> {
    let series = |uid: &str| {
        dicom_writer::Series::regular(
            uid,
            1,
            [6, 5, 4],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, -1.0],
            [0.7, 0.9],
            [1.0, 2.0, 3.0],
            1.5,
            |i, j, k| (i as i16 - 3) * 1000 + (j * 10 + k) as i16,
        )
    };
    let syntaxes = dicom_writer::Syntax::ALL;
    (0..=syntaxes.len())
        .map(|n| {
            let dir = tempfile::tempdir().expect("temporary directory");
            let pick = |k: usize| syntaxes.get(n).copied().unwrap_or(syntaxes[k % syntaxes.len()]);
            let files = series(&format!("1.2.3.{n}")).write(dir.path(), pick);
            let files = files
                .iter()
                .map(|p| SeedFile {
                    name: p.file_name().expect("named").to_string_lossy().into_owned(),
                    bytes: std::fs::read(p).expect("seed file"),
                    encoding: Encoding::Plain,
                })
                .collect();
            Seed { what: format!("DICOM series {:?}", syntaxes.get(n)), open: String::new(), files }
        })
        .collect()
}

/// A case: which seed, which of its files, whether to mutate the decompressed bytes of a
/// compressed file, and the mutations.
#[derive(Debug, Clone)]
struct Case {
    seed: At,
    file: At,
    inner: bool,
    mutations: Vec<Mutation>,
}

fn case(text: bool) -> impl Strategy<Value = Case> {
    (any::<u64>(), any::<u64>(), any::<bool>(), mutations(4, text, VOCABULARY))
        .prop_map(|(seed, file, inner, mutations)| Case { seed: At(seed), file: At(file), inner, mutations })
}

/// Writes the case's files into `dir`; returns the path to open and the mutated file's name
/// and bytes (as written, and before compression when mutated inside).
fn build(seeds: &[Seed], case: &Case, dir: &Path) -> (std::path::PathBuf, String, Vec<u8>) {
    let seed = &seeds[case.seed.index(seeds.len())];
    let chosen = case.file.index(seed.files.len());
    let mut described = (String::new(), Vec::new());
    for (i, f) in seed.files.iter().enumerate() {
        let bytes = if i != chosen {
            f.bytes.clone()
        } else if case.inner && f.encoding != Encoding::Plain {
            let inner = apply_all(&decode(&f.bytes, f.encoding), &case.mutations);
            described = (format!("{} (inside its compression) of {}", f.name, seed.what), inner.clone());
            encode(&inner, f.encoding)
        } else {
            let mutated = apply_all(&f.bytes, &case.mutations);
            described = (format!("{} of {}", f.name, seed.what), mutated.clone());
            mutated
        };
        std::fs::write(dir.join(&f.name), bytes).expect("case file");
    }
    (dir.join(&seed.open), described.0, described.1)
}

/// The invariants of a volume a reader returned.
fn check_volume(v: &Volume) -> Result<(), String> {
    let dims = v.dims();
    if dims.iter().any(|&d| d == 0 || d as u64 > MAX_DIM) {
        return Err(format!("dims {dims:?} out of range"));
    }
    if v.data().len() != dims.iter().product::<usize>() {
        return Err(format!("{} samples for dims {dims:?}", v.data().len()));
    }
    if v.spacing().iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(format!("spacing {:?}", v.spacing()));
    }
    if v.origin().iter().any(|o| !o.is_finite()) {
        return Err(format!("origin {:?}", v.origin()));
    }
    let vs = v.value_scale();
    if !(vs.slope.is_finite() && vs.slope != 0.0 && vs.inter.is_finite()) {
        return Err(format!("value scale {vs:?}"));
    }
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for i in 0..v.data().len() {
        let x = v.data().get_f32(i);
        if !x.is_finite() {
            return Err(format!("sample {i} is {x}"));
        }
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if v.value_range() != [lo, hi] {
        return Err(format!("value range {:?}, samples span [{lo}, {hi}]", v.value_range()));
    }
    Ok(())
}

/// One case: build its files, read them, check the result.
fn run_case(seeds: &[Seed], case: &Case) -> Result<Outcome, String> {
    let dir = tempfile::tempdir().map_err(|e| format!("temporary directory: {e}"))?;
    let (path, what, bytes) = build(seeds, case, dir.path());
    let context = || format!("{what}, mutated bytes b\"{}\"", escape(&bytes));
    let header = read_header(&path);
    let volume = read_volume(&path);
    match &volume {
        Ok(v) => {
            check_volume(v).map_err(|e| format!("{e}; {}", context()))?;
            match header {
                Ok(h) if h == v.header() => {}
                other => return Err(format!("read_header gave {other:?}, the volume {:?}; {}", v.header(), context())),
            }
        }
        Err(e) => {
            // Readers name the file at fault (the crate's invariant).
            let message = e.to_string();
            if !message.contains(&dir.path().display().to_string()) {
                return Err(format!("the error `{message}` names no file of the case; {}", context()));
            }
        }
    }
    Ok(Outcome::of(&volume))
}

fn target(name: &str, seeds: &'static OnceLock<Vec<Seed>>, make: fn() -> Vec<Seed>, text: bool) {
    set_env_once(LIMIT_ENV, "64MiB");
    let seeds = seeds.get_or_init(make);
    fuzz(name, CI_CASES, case(text), |c| run_case(seeds, c));
}

#[test]
fn fuzz_nifti() {
    static SEEDS: OnceLock<Vec<Seed>> = OnceLock::new();
    target("nifti", &SEEDS, || write_seeds(&[("v.nii", false), ("v.nii.gz", false)], true), false);
}

#[test]
fn fuzz_nrrd() {
    static SEEDS: OnceLock<Vec<Seed>> = OnceLock::new();
    let make = || write_seeds(&[("v.nrrd", false), ("v.nrrd", true), ("v.nhdr", false), ("v.nhdr", true)], false);
    target("nrrd", &SEEDS, make, true);
}

#[test]
fn fuzz_metaimage() {
    static SEEDS: OnceLock<Vec<Seed>> = OnceLock::new();
    let make = || write_seeds(&[("v.mha", false), ("v.mha", true), ("v.mhd", false), ("v.mhd", true)], false);
    target("metaimage", &SEEDS, make, true);
}

#[test]
fn fuzz_raw_json() {
    static SEEDS: OnceLock<Vec<Seed>> = OnceLock::new();
    target("raw+json", &SEEDS, || write_seeds(&[("v.raw", false)], true), true);
}

#[test]
fn fuzz_dicom() {
    static SEEDS: OnceLock<Vec<Seed>> = OnceLock::new();
    target("dicom", &SEEDS, dicom_seeds, false);
}

#[test]
fn fuzz_detected_format() {
    static SEEDS: OnceLock<Vec<Seed>> = OnceLock::new();
    target("detected format", &SEEDS, detect_seeds, false);
}
