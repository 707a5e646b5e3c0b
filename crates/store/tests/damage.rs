//! A damaged store gives errors that say where the damage is: the brick (index and grid
//! coordinates) and the chunk for chunk damage, the field for metadata damage. Never a panic,
//! never wrong samples. For multiscale stores (format 4: sharded level arrays and ghost shells)
//! and for the single-array stores of format 3 and before (a fixture written by that version).

mod common;

use common::{quiet, test_volume};
use sortfirst_store::{convert_volume, BrickStore, Codec, StoreError};
use sortfirst_volume::ScalarType;
use std::path::{Path, PathBuf};

/// A 37×20×13 u16 store with brick 8 (5×3×2 bricks and chunks; level 0 in two shards, one
/// per chunk layer, and the shells of each brick layer in one shard).
fn make(dir: &Path, codec: Codec) -> PathBuf {
    let out = dir.join(format!("{codec}.zarr"));
    convert_volume(&test_volume([37, 20, 13], ScalarType::U16), &out, 8, codec, &mut quiet()).unwrap();
    out
}

/// A copy in `dir` of the format-3 fixture: Shepp–Logan 37×20×13 u16, brick 8, zstd, one chunk
/// file per brick (`sortfirst convert --generate shepp-logan --dims 37,20,13 --type u16
/// --brick-size 8` of that version).
fn format3(dir: &Path) -> PathBuf {
    let out = dir.join(format!("f3-{}.zarr", std::fs::read_dir(dir).unwrap().count()));
    let from = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/format3.zarr");
    copy_dir(&from, &out);
    out
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &to.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

/// The file of chunk (x, y, z) of a format-3 store.
fn chunk_file(store: &Path, c: [usize; 3]) -> PathBuf {
    store.join(format!("c/{}/{}/{}", c[2], c[1], c[0]))
}

/// The shard file of level 0 holding chunk layer `z`.
fn shard_file(store: &Path, z: usize) -> PathBuf {
    store.join(format!("0/c/{z}/0/0"))
}

/// The byte range of inner chunk (x, y, z) in its level-0 shard of a store with brick 8
/// (8×8 chunks per shard layer): the shard index at the file's end is (offset, length) as
/// little-endian u64 per inner chunk, z-y-x order, then a crc32c.
fn inner_chunk_bytes(store: &Path, c: [usize; 3]) -> std::ops::Range<usize> {
    let bytes = std::fs::read(shard_file(store, c[2])).unwrap();
    let n = 8 * 8;
    let index = &bytes[bytes.len() - 4 - 16 * n..bytes.len() - 4];
    let k = 16 * (c[0] + 8 * c[1]);
    let word = |at: usize| u64::from_le_bytes(index[at..at + 8].try_into().unwrap()) as usize;
    let (offset, len) = (word(k), word(k + 8));
    offset..offset + len
}

/// What reading `brick` (at `coords`) gives: the chunk error's chunk and key.
fn chunk_error(s: &BrickStore, brick: usize, coords: [usize; 3], missing: bool) -> ([usize; 3], String) {
    let err = s.read_brick(brick).unwrap_err();
    let text = err.to_string();
    assert!(text.contains(&format!("brick {brick} (grid coordinates {coords:?})")), "{text}");
    assert!(text.contains(&s.path().display().to_string()), "{text}");
    match err {
        StoreError::MissingChunk { brick: b, coords: c, chunk, key, .. } if missing => {
            assert_eq!((b, c), (brick, coords));
            (chunk, key)
        }
        StoreError::CorruptChunk { brick: b, coords: c, chunk, key, .. } if !missing => {
            assert_eq!((b, c), (brick, coords));
            (chunk, key)
        }
        other => panic!("brick {brick}: unexpected {other:?}"),
    }
}

#[test]
fn an_overwritten_inner_chunk_is_reported_with_its_brick() {
    let dir = tempfile::tempdir().unwrap();
    for codec in Codec::ALL {
        let store = make(dir.path(), codec);
        let file = shard_file(&store, 0);
        let mut bytes = std::fs::read(&file).unwrap();
        // Same length, different bytes in chunk [1, 0, 0] only: only its checksum can tell.
        let r = inner_chunk_bytes(&store, [1, 0, 0]);
        let mid = (r.start + r.end) / 2;
        for b in &mut bytes[mid..mid + 4] {
            *b ^= 0x5a;
        }
        std::fs::write(&file, &bytes).unwrap();
        let s = BrickStore::open(&store).unwrap();
        assert_eq!(chunk_error(&s, 1, [1, 0, 0], false), ([1, 0, 0], "0/c/0/0/0".to_string()), "{codec}");
        // Brick 0 reads its ghost layer from its shell, not from chunk [1, 0, 0]: it reads; the
        // neighbours' chunks do not.
        assert!(s.read_brick(0).is_ok(), "{codec}");
        assert!(s.read_brick_from_chunks(0).is_err(), "{codec}");
        assert!(s.read_volume().is_err(), "{codec}: the whole volume does not read");
    }
}

#[test]
fn a_truncated_or_deleted_shard_is_reported_with_its_brick() {
    let dir = tempfile::tempdir().unwrap();
    for codec in Codec::ALL {
        let store = make(dir.path(), codec);
        let file = shard_file(&store, 0);
        let bytes = std::fs::read(&file).unwrap();
        std::fs::write(&file, &bytes[..bytes.len() / 3]).unwrap();
        let s = BrickStore::open(&store).unwrap();
        for (brick, coords) in [(0, [0, 0, 0]), (7, [2, 1, 0])] {
            assert_eq!(chunk_error(&s, brick, coords, false), (coords, "0/c/0/0/0".to_string()), "{codec}");
        }
        assert!(s.read_brick(15).is_ok(), "{codec}: a brick of the other shard reads");

        std::fs::remove_file(&file).unwrap();
        let s = BrickStore::open(&store).unwrap();
        assert_eq!(chunk_error(&s, 1, [1, 0, 0], true), ([1, 0, 0], "0/c/0/0/0".to_string()), "{codec}");
        let shells = store.join("ghosts/0/c/1/0/0/0");
        std::fs::remove_file(&shells).unwrap();
        assert_eq!(chunk_error(&s, 16, [1, 0, 1], true), ([1, 0, 1], "ghosts/0/c/1/0/0/0".to_string()), "{codec}");
    }
}

#[test]
fn every_shard_is_written_even_all_zero() {
    // zarrs stores no inner chunk equal to the fill value, but every shard file is written, so
    // that a missing shard always means damage.
    let dir = tempfile::tempdir().unwrap();
    let vol = sortfirst_volume::Volume::from_vec([9, 9, 9], [1.0; 3], vec![0u8; 729]).unwrap();
    let out = dir.path().join("zeros.zarr");
    convert_volume(&vol, &out, 4, Codec::Zstd, &mut quiet()).unwrap();
    let s = BrickStore::open(&out).unwrap();
    for i in 0..s.grid().n_bricks() {
        assert_eq!(s.read_brick(i).unwrap(), s.read_brick_from_chunks(i).unwrap());
    }
    for z in 0..3 {
        assert!(out.join(format!("0/c/{z}/0/0")).is_file(), "shard of chunk layer {z}");
    }
    for z in 0..2 {
        assert!(out.join(format!("ghosts/0/c/{z}/0/0/0")).is_file(), "shells of brick layer {z}");
    }
}

/// Brick 1 (coordinates [1, 0, 0]) of the format-3 fixture owns chunk [1, 0, 0]; brick 0 reads
/// it for its high ghost layer; brick 3 (stored x 23..=33) does not touch it.
fn check_format3_chunk_error(store: &Path, expect_missing: bool) {
    let s = BrickStore::open(store).unwrap();
    for (brick, coords) in [(1usize, [1usize, 0, 0]), (0, [0, 0, 0])] {
        assert_eq!(chunk_error(&s, brick, coords, expect_missing), ([1, 0, 0], "c/0/0/1".to_string()));
    }
    assert!(s.read_brick(3).is_ok(), "an undamaged brick still reads");
    assert!(s.read_volume().is_err(), "the whole volume does not read");
}

#[test]
fn a_format_3_store_opens_and_reads_the_volume() {
    let dir = tempfile::tempdir().unwrap();
    let s = BrickStore::open(&format3(dir.path())).unwrap();
    assert_eq!((s.format_version(), s.levels(), s.level()), (3, 1, 0));
    let vol = sortfirst_volume::generate::generate(
        sortfirst_volume::generate::GeneratorKind::SheppLogan,
        [37, 20, 13],
        ScalarType::U16,
    )
    .unwrap();
    common::assert_store_matches(&s, &vol, 8, "format 3");
}

#[test]
fn damaged_format_3_chunks_are_reported_with_their_brick() {
    let dir = tempfile::tempdir().unwrap();
    let store = format3(dir.path());
    let file = chunk_file(&store, [1, 0, 0]);
    let mut bytes = std::fs::read(&file).unwrap();
    let mid = bytes.len() / 2;
    for b in &mut bytes[mid..mid + 8] {
        *b ^= 0x5a;
    }
    std::fs::write(&file, &bytes).unwrap();
    check_format3_chunk_error(&store, false);

    let store = format3(dir.path());
    let file = chunk_file(&store, [1, 0, 0]);
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&file, &bytes[..bytes.len() / 3]).unwrap();
    check_format3_chunk_error(&store, false);

    let store = format3(dir.path());
    std::fs::remove_file(chunk_file(&store, [1, 0, 0])).unwrap();
    check_format3_chunk_error(&store, true);
}

#[test]
fn a_brick_index_past_the_end_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let s = BrickStore::open(&make(dir.path(), Codec::None)).unwrap();
    let err = s.read_brick(30).unwrap_err();
    assert!(matches!(err, StoreError::NoSuchBrick { brick: 30, n_bricks: 30, .. }), "{err}");
}

/// Edits the `zarr.json` holding the sortfirst attributes of `store` (level 0's; a format-3
/// store's only one) as JSON.
fn edit_metadata(store: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let file = level0_json(store);
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&file, serde_json::to_string(&v).unwrap()).unwrap();
}

fn level0_json(store: &Path) -> PathBuf {
    let level0 = store.join("0/zarr.json");
    if level0.is_file() {
        level0
    } else {
        store.join("zarr.json")
    }
}

fn open_error_field(store: &Path) -> String {
    match BrickStore::open(store) {
        Err(StoreError::Metadata { field, .. }) => field,
        other => panic!("expected a metadata error, got {other:?}"),
    }
}

#[test]
fn damaged_metadata_names_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let fresh = || {
        let p = make(dir.path(), Codec::Zstd);
        let q = dir.path().join(format!("m{}.zarr", std::fs::read_dir(dir.path()).unwrap().count()));
        std::fs::rename(&p, &q).unwrap();
        q
    };

    let s = fresh();
    edit_metadata(&s, |v| {
        v["attributes"]["sortfirst"].as_object_mut().unwrap().remove("spacing");
    });
    assert_eq!(open_error_field(&s), "sortfirst.spacing");

    let s = fresh();
    edit_metadata(&s, |v| v["attributes"]["sortfirst"]["bricks"]["bins"][7] = serde_json::json!("00ff"));
    assert_eq!(open_error_field(&s), "sortfirst.bricks.bins[7]");
    let err = BrickStore::open(&s).unwrap_err().to_string();
    assert!(err.contains("bins[7]") && err.contains("00ff"), "{err}");

    // An edit of the header fails the checksum; without one (format 1), the Zarr data type.
    let s = fresh();
    edit_metadata(&s, |v| v["attributes"]["sortfirst"]["scalar_type"] = serde_json::json!("u8"));
    assert_eq!(open_error_field(&s), "sortfirst.checksum");
    // Format 1 is a single-array store: in a multiscale store its version is an error.
    edit_metadata(&s, |v| {
        let a = v["attributes"]["sortfirst"].as_object_mut().unwrap();
        a.insert("format_version".into(), serde_json::json!(1));
        a.remove("checksum");
    });
    assert_eq!(open_error_field(&s), "sortfirst.format_version");
    let s = format3(dir.path());
    edit_metadata(&s, |v| v["attributes"]["sortfirst"]["scalar_type"] = serde_json::json!("u8"));
    edit_metadata(&s, |v| {
        let a = v["attributes"]["sortfirst"].as_object_mut().unwrap();
        a.insert("format_version".into(), serde_json::json!(1));
        a.remove("checksum");
    });
    assert_eq!(open_error_field(&s), "data_type");

    let s = fresh();
    edit_metadata(&s, |v| v["attributes"]["sortfirst"]["brick_size"] = serde_json::json!(16));
    assert_eq!(open_error_field(&s), "sortfirst.bricks.counts");

    let s = fresh();
    edit_metadata(&s, |v| {
        v["attributes"].as_object_mut().unwrap().remove("sortfirst");
    });
    assert_eq!(open_error_field(&s), "sortfirst");

    let s = fresh();
    std::fs::remove_file(s.join("0/zarr.json")).unwrap();
    assert_eq!(open_error_field(&s), "0/zarr.json");

    let s = fresh();
    std::fs::remove_file(s.join("zarr.json")).unwrap();
    assert_eq!(open_error_field(&s), "zarr.json");

    let s = fresh();
    std::fs::write(s.join("zarr.json"), "{ not json").unwrap();
    assert_eq!(open_error_field(&s), "zarr.json");
    let err = BrickStore::open(&s).unwrap_err();
    assert!(err.to_string().contains(&s.display().to_string()), "{err}");

    // The root group's own fields: its level count against the OME-Zarr datasets.
    let s = fresh();
    let root = s.join("zarr.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&root).unwrap()).unwrap();
    v["attributes"]["sortfirst"]["levels"] = serde_json::json!(7);
    std::fs::write(&root, v.to_string()).unwrap();
    assert_eq!(open_error_field(&s), "sortfirst.levels");
    v["attributes"].as_object_mut().unwrap().remove("sortfirst");
    std::fs::write(&root, v.to_string()).unwrap();
    let err = BrickStore::open(&s).unwrap_err().to_string();
    assert!(err.contains("OME-Zarr image without sortfirst brick masks") && err.contains("sortfirst convert"), "{err}");
}

/// The attributes of a store as JSON.
fn sortfirst_attributes(store: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(level0_json(store)).unwrap();
    serde_json::from_str::<serde_json::Value>(&text).unwrap()["attributes"]["sortfirst"].clone()
}

/// A brick whose range is not a single value and whose maximum (if it is the volume's) another
/// brick reaches too, so that narrowing its range to its minimum keeps `value_range` the union
/// of the ranges.
fn inner_brick(store: &Path) -> usize {
    let a = sortfirst_attributes(store);
    let vr: Vec<f64> = serde_json::from_value(a["value_range"].clone()).unwrap();
    let ranges: Vec<[f64; 2]> = serde_json::from_value(a["bricks"]["ranges"].clone()).unwrap();
    let max_elsewhere = |i: usize| ranges.iter().enumerate().any(|(j, q)| j != i && q[1] == vr[1]);
    (0..ranges.len()).find(|&i| ranges[i][0] < ranges[i][1] && max_elsewhere(i)).expect("an inner brick")
}

/// Narrows brick `b`'s range to its minimum and its mask to that one bin, consistently (the
/// bin of the minimum is the lowest bit of its old mask).
fn narrow_brick(v: &mut serde_json::Value, b: usize) {
    let s = &mut v["attributes"]["sortfirst"]["bricks"];
    let lo = s["ranges"][b][0].clone();
    s["ranges"][b] = serde_json::json!([lo, lo]);
    let mask = s["bins"][b].as_str().unwrap().to_string();
    let words: Vec<u64> =
        (0..4).map(|w| u64::from_str_radix(&mask[64 - 16 * (w + 1)..64 - 16 * w], 16).unwrap()).collect();
    let lowest = (0..256).find(|&bin| words[bin / 64] >> (bin % 64) & 1 == 1).unwrap();
    let mut narrowed = [0u64; 4];
    narrowed[lowest / 64] = 1 << (lowest % 64);
    s["bins"][b] = serde_json::json!(narrowed.iter().rev().map(|w| format!("{w:016x}")).collect::<String>());
}

/// Zeroing the masks culled every brick and rendered black with exit 0; now the store does not
/// open, and the error names the field and the fix.
#[test]
fn zeroed_bin_masks_are_refused_at_open() {
    let dir = tempfile::tempdir().unwrap();
    let s = make(dir.path(), Codec::Zstd);
    edit_metadata(&s, |v| {
        for m in v["attributes"]["sortfirst"]["bricks"]["bins"].as_array_mut().unwrap() {
            *m = serde_json::json!("0".repeat(64));
        }
    });
    assert_eq!(open_error_field(&s), "sortfirst.bricks.bins[0]");
    let err = BrickStore::open(&s).unwrap_err().to_string();
    assert!(err.contains(&s.display().to_string()) && err.contains("re-run `sortfirst convert`"), "{err}");
    assert!(err.contains("missing: "), "the bins the mask lacks are named: {err}");
}

/// An edit that keeps the fields consistent with each other (a brick's range and mask both
/// narrowed), or one of the header, fails the checksum.
#[test]
fn a_consistent_edit_fails_the_checksum() {
    let dir = tempfile::tempdir().unwrap();
    let s = make(dir.path(), Codec::Zstd);
    assert!(BrickStore::open(&s).unwrap().is_checksummed());
    let b = inner_brick(&s);
    edit_metadata(&s, |v| narrow_brick(v, b));
    assert_eq!(open_error_field(&s), "sortfirst.checksum");
    let err = BrickStore::open(&s).unwrap_err().to_string();
    assert!(err.contains("re-run `sortfirst convert`"), "{err}");

    let s = dir.path().join("spacing.zarr");
    convert_volume(&test_volume([37, 20, 13], ScalarType::U16), &s, 8, Codec::Zstd, &mut quiet()).unwrap();
    edit_metadata(&s, |v| v["attributes"]["sortfirst"]["spacing"][0] = serde_json::json!(3.0));
    assert_eq!(open_error_field(&s), "sortfirst.checksum");
}

/// A store of format 1 (before the checksum) still opens; a mask edited consistently with its
/// range is caught when the brick is read, by every reader.
#[test]
fn a_version_1_store_opens_and_its_masks_are_checked_on_read() {
    let dir = tempfile::tempdir().unwrap();
    let s = format3(dir.path());
    let b = inner_brick(&s);
    edit_metadata(&s, |v| {
        let a = v["attributes"]["sortfirst"].as_object_mut().unwrap();
        a.insert("format_version".into(), serde_json::json!(1));
        a.remove("checksum");
    });
    let store = BrickStore::open(&s).unwrap();
    assert_eq!((store.format_version(), store.is_checksummed()), (1, false));
    assert!(store.read_bricked().is_ok(), "an unedited version 1 store reads");

    edit_metadata(&s, |v| narrow_brick(v, b));
    let store = BrickStore::open(&s).expect("consistent fields, no checksum: opens");
    let coords = store.grid().coords(b);
    let err = store.read_brick(b).unwrap_err();
    match &err {
        StoreError::BrickMetadata { brick, coords: c, field, .. } => {
            assert_eq!((*brick, *c, field.as_str()), (b, coords, format!("sortfirst.bricks.bins[{b}]").as_str()));
        }
        other => panic!("expected a brick metadata error, got {other:?}"),
    }
    let text = err.to_string();
    assert!(text.contains(&format!("brick {b} (grid coordinates {coords:?})")), "{text}");
    assert!(text.contains("lacks bins") && text.contains("re-run `sortfirst convert`"), "{text}");
    assert!(matches!(store.read_bricked(), Err(StoreError::BrickMetadata { brick, .. }) if brick == b));
    assert!(store.read_brick(if b == 0 { 1 } else { 0 }).is_ok(), "other bricks still read");
}
