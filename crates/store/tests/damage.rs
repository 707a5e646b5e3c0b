//! A damaged store gives errors that say where the damage is: the brick (index and grid
//! coordinates) and the chunk for chunk damage, the field for metadata damage. Never a panic,
//! never wrong samples.

mod common;

use common::{quiet, test_volume};
use sortfirst_store::{convert_volume, BrickStore, Codec, StoreError};
use sortfirst_volume::ScalarType;
use std::path::{Path, PathBuf};

/// A 37×20×13 u16 store with brick 8 (5×3×2 bricks, 5×3×2 chunks).
fn make(dir: &Path, codec: Codec) -> PathBuf {
    let out = dir.join(format!("{codec}.zarr"));
    convert_volume(&test_volume([37, 20, 13], ScalarType::U16), &out, 8, codec, &mut quiet()).unwrap();
    out
}

/// The file of chunk (x, y, z).
fn chunk_file(store: &Path, c: [usize; 3]) -> PathBuf {
    store.join(format!("c/{}/{}/{}", c[2], c[1], c[0]))
}

/// Brick 1 (coordinates [1, 0, 0]) owns chunk [1, 0, 0]; brick 0 reads it for its high ghost
/// layer; brick 3 (stored x 23..=33) does not touch it.
fn check_chunk_error(store: &Path, codec: Codec, expect_missing: bool) {
    let s = BrickStore::open(store).unwrap();
    for (brick, coords) in [(1usize, [1usize, 0, 0]), (0, [0, 0, 0])] {
        let err = s.read_brick(brick).unwrap_err();
        match &err {
            StoreError::MissingChunk { brick: b, coords: c, chunk, key, .. } if expect_missing => {
                assert_eq!((*b, *c, *chunk, key.as_str()), (brick, coords, [1, 0, 0], "c/0/0/1"), "{codec}");
            }
            StoreError::CorruptChunk { brick: b, coords: c, chunk, key, .. } if !expect_missing => {
                assert_eq!((*b, *c, *chunk, key.as_str()), (brick, coords, [1, 0, 0], "c/0/0/1"), "{codec}");
            }
            other => panic!("{codec}: brick {brick}: unexpected {other:?}"),
        }
        let text = err.to_string();
        assert!(text.contains(&format!("brick {brick} (grid coordinates {coords:?})")), "{text}");
        assert!(text.contains("chunk [1, 0, 0]") && text.contains(&store.display().to_string()), "{text}");
    }
    assert!(s.read_brick(3).is_ok(), "{codec}: an undamaged brick still reads");
    assert!(s.read_volume().is_err(), "{codec}: the whole volume does not read");
}

#[test]
fn an_overwritten_chunk_is_reported_with_its_brick() {
    let dir = tempfile::tempdir().unwrap();
    for codec in Codec::ALL {
        let store = make(dir.path(), codec);
        let file = chunk_file(&store, [1, 0, 0]);
        let mut bytes = std::fs::read(&file).unwrap();
        // Same length, different bytes: only the checksum can tell.
        let mid = bytes.len() / 2;
        for b in &mut bytes[mid..mid + 8] {
            *b ^= 0x5a;
        }
        std::fs::write(&file, &bytes).unwrap();
        check_chunk_error(&store, codec, false);
    }
}

#[test]
fn a_truncated_chunk_is_reported_with_its_brick() {
    let dir = tempfile::tempdir().unwrap();
    for codec in Codec::ALL {
        let store = make(dir.path(), codec);
        let file = chunk_file(&store, [1, 0, 0]);
        let bytes = std::fs::read(&file).unwrap();
        std::fs::write(&file, &bytes[..bytes.len() / 3]).unwrap();
        check_chunk_error(&store, codec, false);
    }
}

#[test]
fn a_deleted_chunk_is_reported_with_its_brick() {
    let dir = tempfile::tempdir().unwrap();
    for codec in Codec::ALL {
        let store = make(dir.path(), codec);
        std::fs::remove_file(chunk_file(&store, [1, 0, 0])).unwrap();
        check_chunk_error(&store, codec, true);
    }
}

#[test]
fn an_all_zero_chunk_is_still_written() {
    // Zarr skips chunks equal to the fill value by default; the store writes them, so that a
    // missing chunk always means damage.
    let dir = tempfile::tempdir().unwrap();
    let vol = sortfirst_volume::Volume::from_vec([9, 9, 9], [1.0; 3], vec![0u8; 729]).unwrap();
    let out = dir.path().join("zeros.zarr");
    convert_volume(&vol, &out, 4, Codec::Zstd, &mut quiet()).unwrap();
    let s = BrickStore::open(&out).unwrap();
    for i in 0..s.grid().n_bricks() {
        assert!(s.read_brick(i).is_ok());
    }
    assert!(chunk_file(&out, [2, 2, 2]).is_file());
}

#[test]
fn a_brick_index_past_the_end_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let s = BrickStore::open(&make(dir.path(), Codec::None)).unwrap();
    let err = s.read_brick(30).unwrap_err();
    assert!(matches!(err, StoreError::NoSuchBrick { brick: 30, n_bricks: 30, .. }), "{err}");
}

/// Edits the `zarr.json` of `store` as JSON.
fn edit_metadata(store: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let file = store.join("zarr.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&file, serde_json::to_string(&v).unwrap()).unwrap();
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
    std::fs::remove_file(s.join("zarr.json")).unwrap();
    assert_eq!(open_error_field(&s), "zarr.json");

    let s = fresh();
    std::fs::write(s.join("zarr.json"), "{ not json").unwrap();
    let err = BrickStore::open(&s).unwrap_err();
    assert!(matches!(err, StoreError::Zarr { .. }), "{err:?}");
    assert!(err.to_string().contains(&s.display().to_string()), "{err}");
}

/// The attributes of a store as JSON.
fn sortfirst_attributes(store: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(store.join("zarr.json")).unwrap();
    serde_json::from_str::<serde_json::Value>(&text).unwrap()["attributes"]["sortfirst"].clone()
}

/// A brick whose maximum is below the volume's and above its own minimum, so that narrowing
/// its range to its minimum keeps `value_range` the union of the ranges.
fn inner_brick(store: &Path) -> usize {
    let a = sortfirst_attributes(store);
    let vr: Vec<f64> = serde_json::from_value(a["value_range"].clone()).unwrap();
    let ranges: Vec<[f64; 2]> = serde_json::from_value(a["bricks"]["ranges"].clone()).unwrap();
    ranges.iter().position(|r| r[1] < vr[1] && r[0] < r[1]).expect("an inner brick")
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
    let s = make(dir.path(), Codec::Zstd);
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
