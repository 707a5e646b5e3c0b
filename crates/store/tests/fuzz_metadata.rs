//! Mutation fuzzing of opening and reading a brick store: mostly its metadata (`zarr.json`:
//! the Zarr array metadata and the `sortfirst` attributes), sometimes one of its chunks.
//!
//! Seeds: small stores written by [`convert_volume`] (u8, i16, f32; brick sizes 2 and 4; every
//! codec). A case copies a seed's files into a fresh temporary directory with 1 to 4
//! mutations ([`sortfirst_fuzz::mutate`]) applied to `zarr.json` (three cases in four; text
//! mutations, including replacing every occurrence of one number so that fields which must
//! agree, such as the brick size and the chunk shape, change together) or to one chunk file,
//! then opens it with [`BrickStore::open_with_cache`] and, when it opens, reads every brick,
//! the whole volume and the bricked volume.
//!
//! The property: never a panic, hang or allocation beyond the memory limit
//! (`SORTFIRST_MEMORY_LIMIT=64MiB`; the capped allocator aborts on any single allocation above
//! 256 MiB); a store that opens answers every brick's bins and range, and every brick read has
//! the sample count and type of its stored region.
//!
//! `SORTFIRST_FUZZ_CASES=N` runs N cases (see `docs/fuzzing.md`).

use proptest::prelude::*;
use sortfirst_fuzz::mutate::{apply_all, mutations, At, Mutation};
use sortfirst_fuzz::{escape, fuzz, set_env_once, Outcome};
use sortfirst_store::{convert_volume, BrickStore, Codec};
use sortfirst_volume::memory::LIMIT_ENV;
use sortfirst_volume::{BrickSource, ScalarType, ValueScale, Volume, VolumeHeader, VoxelData};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

#[global_allocator]
static ALLOC: sortfirst_fuzz::CappedAlloc = sortfirst_fuzz::CappedAlloc;

/// Cases in CI.
const CI_CASES: u32 = 500;

const VOCABULARY: &[&str] = &[
    "\"sortfirst\"",
    "\"format_version\"",
    "\"dims\"",
    "\"scalar_type\"",
    "\"spacing\"",
    "\"origin\"",
    "\"value_scale\"",
    "\"value_range\"",
    "\"brick_size\"",
    "\"ghost\"",
    "\"n_bins\"",
    "\"bricks\"",
    "\"counts\"",
    "\"bins\"",
    "\"ranges\"",
    "\"shape\"",
    "\"data_type\"",
    "\"chunk_grid\"",
    "\"chunk_shape\"",
    "\"codecs\"",
    "\"fill_value\"",
    "\"uint8\"",
    "\"int16\"",
    "\"float32\"",
    "\"float64\"",
    "\"zstd\"",
    "\"bytes\"",
    "\"crc32c\"",
    "\"v2\"",
    "\".\"",
    "\"regular\"",
    "\"rectangular\"",
    "\"sharding_indexed\"",
    "\"transpose\"",
    "\"NaN\"",
    "\"Infinity\"",
    "\"ffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffff\"",
    "null",
    "true",
    "[",
    "]",
    "{",
    "}",
    ",",
    ":",
    "\"",
];

/// A store as files: paths relative to the store's directory, and their bytes.
struct Seed {
    what: String,
    files: Vec<(PathBuf, Vec<u8>)>,
}

fn seed_volume(t: ScalarType) -> Volume {
    let dims = [5, 4, 3];
    let n = 60;
    let data = match t {
        ScalarType::U8 => VoxelData::U8((0..n).map(|i| (i * 37 % 256) as u8).collect()),
        ScalarType::U16 => VoxelData::U16((0..n).map(|i| (i * 4099 % 65536) as u16).collect()),
        ScalarType::I16 => VoxelData::I16((0..n).map(|i| (i as i16 - 30) * 1000).collect()),
        ScalarType::F32 => VoxelData::F32((0..n).map(|i| (i as f32 - 10.0) * 0.37).collect()),
    };
    let value_scale =
        if t == ScalarType::I16 { ValueScale { slope: 0.5, inter: -1024.0 } } else { ValueScale::default() };
    let header = VolumeHeader {
        dims,
        spacing: [0.5, 1.25, 2.0],
        origin: [1.0, -2.0, 0.5],
        scalar_type: t,
        value_scale,
        affine: None,
    };
    Volume::new(&header, data).expect("seed volume")
}

/// Every file under `dir`, relative to it.
fn files_under(dir: &Path, rel: &Path, out: &mut Vec<(PathBuf, Vec<u8>)>) {
    for e in std::fs::read_dir(dir.join(rel)).expect("listing") {
        let e = e.expect("entry");
        let rel = rel.join(e.file_name());
        if e.file_type().expect("file type").is_dir() {
            files_under(dir, &rel, out);
        } else {
            out.push((rel, std::fs::read(e.path()).expect("store file")));
        }
    }
}

fn seeds() -> Vec<Seed> {
    let mut seeds = Vec::new();
    for (t, brick_size, codec) in [
        (ScalarType::U8, 2, Codec::None),
        (ScalarType::I16, 4, Codec::Zstd),
        (ScalarType::F32, 2, Codec::BloscLz4),
        (ScalarType::U16, 4, Codec::None),
    ] {
        let dir = tempfile::tempdir().expect("temporary directory");
        let out = dir.path().join("s.zarr");
        convert_volume(&seed_volume(t), &out, brick_size, codec, &mut |_, _| {}).expect("seed store");
        let mut files = Vec::new();
        files_under(&out, Path::new(""), &mut files);
        // zarr.json first: a case picks it three times in four.
        files.sort_by_key(|(p, _)| (p != Path::new("zarr.json"), p.clone()));
        assert_eq!(files[0].0, Path::new("zarr.json"), "a store has its zarr.json");
        seeds.push(Seed { what: format!("{t} brick {brick_size} {codec}"), files });
    }
    seeds
}

/// A case: which seed, whether to mutate a chunk rather than `zarr.json` (and which), and
/// the mutations.
#[derive(Debug, Clone)]
struct Case {
    seed: At,
    chunk: Option<At>,
    mutations: Vec<Mutation>,
}

fn case() -> impl Strategy<Value = Case> {
    let chunk = prop_oneof![3 => Just(None), 1 => any::<u64>().prop_map(|c| Some(At(c)))];
    (any::<u64>(), chunk, mutations(4, true, VOCABULARY)).prop_map(|(seed, chunk, mutations)| Case {
        seed: At(seed),
        chunk,
        mutations,
    })
}

/// Opens the store and reads everything it serves; `Err` when a property fails.
fn exercise(path: &Path) -> Result<Outcome, String> {
    let Ok(store) = BrickStore::open_with_cache(path, 0) else { return Ok(Outcome::Rejected) };
    let grid = store.grid();
    let header = store.header();
    if grid.dims() != header.dims || header.dims.contains(&0) {
        return Err(format!("grid {grid:?} for header {header:?}"));
    }
    let [lo, hi] = store.value_range();
    if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
        return Err(format!("value range [{lo}, {hi}]"));
    }
    for b in 0..grid.n_bricks() {
        let range = store.brick_range(b);
        let _ = store.brick_bins(b);
        if !(range[0] <= range[1] && range[0] >= lo && range[1] <= hi) {
            return Err(format!("brick {b}: range {range:?} outside [{lo}, {hi}]"));
        }
        if let Ok(data) = store.read_brick(b) {
            let (_, ext) = grid.stored(grid.coords(b));
            if data.len() != ext.iter().product::<usize>() || data.scalar_type() != header.scalar_type {
                return Err(format!(
                    "brick {b}: {} {} samples for the stored extent {ext:?}",
                    data.len(),
                    data.scalar_type()
                ));
            }
        }
    }
    if let Ok(v) = store.read_volume() {
        if v.header() != header {
            return Err(format!("read_volume's header {:?}, the store's {header:?}", v.header()));
        }
    }
    if let Ok(bv) = store.read_bricked() {
        if bv.grid() != &grid {
            return Err(format!("read_bricked's grid {:?}, the store's {grid:?}", bv.grid()));
        }
    }
    Ok(Outcome::Accepted)
}

fn run_case(seeds: &[Seed], case: &Case) -> Result<Outcome, String> {
    let seed = &seeds[case.seed.index(seeds.len())];
    let chosen = case.chunk.map_or(0, |c| 1 + c.index(seed.files.len() - 1));
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let root = dir.path().join("s.zarr");
    let mut mutated = Vec::new();
    for (i, (rel, bytes)) in seed.files.iter().enumerate() {
        let file = root.join(rel);
        std::fs::create_dir_all(file.parent().expect("a parent")).map_err(|e| e.to_string())?;
        let bytes = if i == chosen {
            mutated = apply_all(bytes, &case.mutations);
            &mutated
        } else {
            bytes
        };
        std::fs::write(&file, bytes).map_err(|e| e.to_string())?;
    }
    exercise(&root).map_err(|e| {
        let name = seed.files[chosen].0.display();
        format!("{e}; {name} of {}, mutated to b\"{}\"", seed.what, escape(&mutated))
    })
}

#[test]
fn fuzz_store_metadata() {
    set_env_once(LIMIT_ENV, "64MiB");
    static SEEDS: OnceLock<Vec<Seed>> = OnceLock::new();
    let seeds = SEEDS.get_or_init(seeds);
    fuzz("store metadata", CI_CASES, case(), |c| run_case(seeds, c));
}
