//! Stores give back exactly what they were made from, brick by brick, for every codec, voxel
//! type and awkward shape, and each way of making one gives the same store.

mod common;

use common::{assert_store_matches, quiet, test_volume};
use sortfirst_store::{convert, convert_generated, convert_volume, export, BrickStore, Codec, MirrorAxis, StoreError};
use sortfirst_volume::generate::{self, GeneratorKind};
use sortfirst_volume::{formats, Scalar, ScalarType, Volume};

#[test]
fn every_codec_type_and_shape_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    // Non-cubic dims not divisible by the brick size; dims - 1 divisible by it (a last chunk
    // layer one plane thick that no brick owns); a volume thinner than a brick; one sample.
    let shapes: [([usize; 3], &[usize]); 4] =
        [([37, 20, 13], &[8, 17]), ([17, 9, 33], &[8, 2]), ([3, 40, 2], &[16]), ([1, 1, 1], &[2])];
    let mut n = 0;
    for t in ScalarType::ALL {
        for (dims, sizes) in shapes {
            let vol = test_volume(dims, t);
            for &bs in sizes {
                for codec in Codec::ALL {
                    let what = format!("{t} {dims:?} brick {bs} {codec}");
                    let out = dir.path().join(format!("s{n}.zarr"));
                    n += 1;
                    let mut calls = Vec::new();
                    let summary =
                        convert_volume(&vol, &out, bs, codec, &mut |d, total| calls.push((d, total))).unwrap();
                    assert_eq!(calls.last(), Some(&(dims[2], dims[2])), "{what}: progress");
                    assert!(calls.windows(2).all(|w| w[0].0 < w[1].0), "{what}: progress increases");
                    assert_eq!(summary.value_range, vol.value_range(), "{what}");
                    assert_eq!(summary.levels.len(), sortfirst_store::pyramid::level_count(dims, bs), "{what}");
                    assert_eq!(summary.levels[0], dims, "{what}");
                    assert!(summary.stored_bytes > 0);
                    let store = BrickStore::open(&out).unwrap();
                    assert_store_matches(&store, &vol, bs, &what);
                    // Without the decoded-chunk cache, too.
                    let uncached = BrickStore::open_with_cache(&out, 0).unwrap();
                    for i in 0..store.grid().n_bricks() {
                        assert_eq!(uncached.read_brick(i).unwrap(), store.read_brick(i).unwrap(), "{what}: {i}");
                        // The shell gives the samples the neighbouring chunks give.
                        assert_eq!(
                            store.read_brick_from_chunks(i).unwrap(),
                            store.read_brick(i).unwrap(),
                            "{what}: {i}"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn generated_streaming_equals_converting_the_generated_volume() {
    let dir = tempfile::tempdir().unwrap();
    for (kind, t, dims, bs) in [
        (GeneratorKind::SheppLogan, ScalarType::I16, [30, 26, 21], 8),
        (GeneratorKind::Cloud, ScalarType::U8, [24, 17, 40], 16),
        (GeneratorKind::MarschnerLobb, ScalarType::F32, [19, 19, 19], 6),
        (GeneratorKind::Shells, ScalarType::U16, [16, 16, 17], 4),
    ] {
        let what = format!("{kind} {t} {dims:?} brick {bs}");
        let a = dir.path().join(format!("{kind}-{t}-gen.zarr"));
        let b = dir.path().join(format!("{kind}-{t}-vol.zarr"));
        let vol = generate::generate(kind, dims, t).unwrap();
        let sa = convert_generated(kind, dims, t, None, &a, bs, Codec::Zstd, &mut quiet()).unwrap();
        let sb = convert_volume(&vol, &b, bs, Codec::Zstd, &mut quiet()).unwrap();
        assert_eq!(sa.value_range, sb.value_range, "{what}");
        let (sa_store, sb_store) = (BrickStore::open(&a).unwrap(), BrickStore::open(&b).unwrap());
        assert_store_matches(&sa_store, &vol, bs, &what);
        assert_store_matches(&sb_store, &vol, bs, &what);
        // The same metadata, byte for byte, at every level.
        let meta = |p: &std::path::Path, f: &str| std::fs::read_to_string(p.join(f)).unwrap();
        for level in 0..sa.levels.len() {
            let f = format!("{level}/zarr.json");
            assert_eq!(meta(&a, &f), meta(&b, &f), "{what}: {f}");
        }
    }
}

#[test]
fn a_mirrored_store_is_the_generated_volume_and_its_mirror_image_back_to_back() {
    /// The generated volume `half` followed along `axis` by its mirror image, built sample by
    /// sample from the definition.
    fn doubled<T: Scalar>(half: &Volume, axis: MirrorAxis) -> Volume {
        let dims = half.dims();
        let stored = axis.doubled(dims);
        let back = |i: usize, n: usize| if i < n { i } else { 2 * n - 1 - i };
        let mut data = Vec::with_capacity(stored.iter().product());
        for k in 0..stored[2] {
            for j in 0..stored[1] {
                for i in 0..stored[0] {
                    data.push(T::from_f32(half.get(back(i, dims[0]), back(j, dims[1]), back(k, dims[2]))));
                }
            }
        }
        Volume::from_vec(stored, [1.0; 3], data).unwrap()
    }
    let dir = tempfile::tempdir().unwrap();
    // Brick 4 does not divide 9 or 10: chunk layers and bricks straddle the mirror plane.
    let dims = [9, 10, 9];
    for (axis, t, kind) in [
        (MirrorAxis::X, ScalarType::U8, GeneratorKind::SheppLogan),
        (MirrorAxis::Y, ScalarType::U16, GeneratorKind::Cloud),
        (MirrorAxis::Z, ScalarType::F32, GeneratorKind::MarschnerLobb),
        (MirrorAxis::Z, ScalarType::I16, GeneratorKind::SheppLogan),
    ] {
        let what = format!("{kind} {t} mirrored along {axis:?}");
        let half = generate::generate(kind, dims, t).unwrap();
        let expected = match t {
            ScalarType::U8 => doubled::<u8>(&half, axis),
            ScalarType::U16 => doubled::<u16>(&half, axis),
            ScalarType::I16 => doubled::<i16>(&half, axis),
            ScalarType::F32 => doubled::<f32>(&half, axis),
        };
        let out = dir.path().join(format!("{axis:?}-{t}.zarr"));
        let summary = convert_generated(kind, dims, t, Some(axis), &out, 4, Codec::Zstd, &mut quiet()).unwrap();
        assert_eq!(summary.header.dims, axis.doubled(dims), "{what}");
        assert_eq!(summary.value_range, expected.value_range(), "{what}");
        assert_store_matches(&BrickStore::open(&out).unwrap(), &expected, 4, &what);
    }
    // A doubled dimension past the limit is refused before anything is written.
    let out = dir.path().join("too-long.zarr");
    let err = convert_generated(
        GeneratorKind::Shells,
        [4, 4, sortfirst_volume::volume::MAX_DIM as usize],
        ScalarType::U8,
        Some(MirrorAxis::Z),
        &out,
        4,
        Codec::Zstd,
        &mut quiet(),
    )
    .unwrap_err();
    assert!(matches!(err, StoreError::InvalidArgument { argument: "dims", .. }), "{err}");
    assert!(!out.exists());
    assert_eq!("Y".parse::<MirrorAxis>(), Ok(MirrorAxis::Y));
    assert!("w".parse::<MirrorAxis>().unwrap_err().contains("expected x, y or z"));
}

#[test]
fn converting_a_file_keeps_spacing_origin_and_scale() {
    let dir = tempfile::tempdir().unwrap();
    let vol = test_volume([21, 14, 9], ScalarType::I16);
    let mut header = vol.header();
    header.origin = [1.5, -2.0, 0.25];
    header.value_scale = sortfirst_volume::ValueScale { slope: 0.5, inter: -3.0 };
    let vol = sortfirst_volume::Volume::new(&header, vol.data().clone()).unwrap();
    let file = dir.path().join("ct.raw");
    formats::write_volume(&file, &vol).unwrap();
    let from_file = formats::read_volume(&file).unwrap();
    let out = dir.path().join("ct.zarr");
    let summary = convert(&file, &out, 8, Codec::BloscLz4, &mut quiet()).unwrap();
    assert_eq!(summary.header, from_file.header());
    let store = BrickStore::open(&out).unwrap();
    assert_store_matches(&store, &from_file, 8, "raw file");
}

#[test]
fn convert_refuses_existing_output_bad_brick_size_and_missing_input() {
    let dir = tempfile::tempdir().unwrap();
    let vol = test_volume([5, 5, 5], ScalarType::U8);
    let out = dir.path().join("a.zarr");
    std::fs::create_dir(&out).unwrap();
    let err = convert_volume(&vol, &out, 4, Codec::Zstd, &mut quiet()).unwrap_err();
    assert!(matches!(err, StoreError::Exists { .. }), "{err}");
    assert!(err.to_string().contains("a.zarr"), "{err}");

    let out = dir.path().join("b.zarr");
    let err = convert_volume(&vol, &out, 1, Codec::Zstd, &mut quiet()).unwrap_err();
    assert!(matches!(err, StoreError::InvalidArgument { argument: "brick_size", .. }), "{err}");
    assert!(!out.exists());
    // Nothing left behind, not even the temporary directory.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);

    let err = convert(&dir.path().join("nope.raw"), &out, 4, Codec::Zstd, &mut quiet()).unwrap_err();
    assert!(matches!(err, StoreError::Input { .. }), "{err}");
    assert!(err.to_string().contains("nope.raw"), "{err}");

    let err = BrickStore::open(&dir.path().join("missing.zarr")).unwrap_err();
    assert!(err.to_string().contains("missing.zarr"), "{err}");
}

#[test]
fn codec_names_parse() {
    for c in Codec::ALL {
        assert_eq!(c.name().parse::<Codec>(), Ok(c));
    }
    assert!("lzma".parse::<Codec>().is_err());
}

#[test]
fn bricks_read_from_many_threads_equal_bricks_read_in_order() {
    use rayon::prelude::*;
    let dir = tempfile::tempdir().unwrap();
    let vol = test_volume([45, 38, 29], ScalarType::F32);
    let out = dir.path().join("par.zarr");
    convert_volume(&vol, &out, 8, Codec::BloscLz4, &mut quiet()).unwrap();
    let ordered = BrickStore::open_with_cache(&out, 0).unwrap();
    let want: Vec<_> = (0..ordered.grid().n_bricks()).map(|i| ordered.read_brick(i).unwrap()).collect();
    // A cache of a few chunks, so threads race on evictions and on decoding the same chunk.
    let shared = std::sync::Arc::new(BrickStore::open_with_cache(&out, 5 * 8 * 8 * 8 * 4).unwrap());
    let pool = rayon::ThreadPoolBuilder::new().num_threads(4).build().unwrap();
    for _ in 0..3 {
        // Backwards, so that threads start at different ends of the grid.
        let n = want.len();
        let got: Vec<_> = pool
            .install(|| (0..n).into_par_iter().map(|i| (n - 1 - i, shared.read_brick(n - 1 - i).unwrap())).collect());
        for (i, data) in got {
            assert!(data == want[i], "brick {i} read in parallel differs");
        }
    }
    // Bricks read from their shells pass the decoded-chunk cache by; assembled from chunks,
    // they race on it.
    assert_eq!(shared.cache_stats().misses, 0);
    let n = want.len();
    for _ in 0..3 {
        let got: Vec<_> = pool.install(|| {
            (0..n).into_par_iter().map(|i| (n - 1 - i, shared.read_brick_from_chunks(n - 1 - i).unwrap())).collect()
        });
        for (i, data) in got {
            assert!(data == want[i], "brick {i} assembled in parallel differs");
        }
    }
    let stats = shared.cache_stats();
    assert!(stats.hits > 0 && stats.bytes <= 5 * 8 * 8 * 8 * 4, "{stats:?}");
    // And from plain threads.
    std::thread::scope(|s| {
        for t in 0..3 {
            let (shared, want) = (&shared, &want);
            s.spawn(move || {
                for i in (t..want.len()).step_by(3) {
                    assert!(shared.read_brick(i).unwrap() == want[i], "brick {i} read by thread {t} differs");
                }
            });
        }
    });
}

/// A store converts again, read slab by slab: to another brick size and codec (the metadata
/// recomputed from the samples), and back to a volume file, with header and samples kept.
#[test]
fn a_store_converts_to_another_store_and_to_a_volume_file() {
    let dir = tempfile::tempdir().unwrap();
    let vol = test_volume([37, 20, 13], ScalarType::I16);
    let mut header = vol.header();
    header.origin = [1.5, -2.0, 0.25];
    header.value_scale = sortfirst_volume::ValueScale { slope: 0.5, inter: -3.0 };
    let vol = Volume::new(&header, vol.data().clone()).unwrap();
    let first = dir.path().join("first.zarr");
    convert_volume(&vol, &first, 8, Codec::Zstd, &mut quiet()).unwrap();

    let again = dir.path().join("again.zarr");
    let summary = convert(&first, &again, 5, Codec::BloscLz4, &mut quiet()).unwrap();
    assert_eq!((summary.header, summary.brick_size), (vol.header(), 5));
    assert_store_matches(&BrickStore::open(&again).unwrap(), &vol, 5, "store to store");

    // Raw + sidecar keeps the origin and the value scale (NIfTI drops the origin).
    let file = dir.path().join("back.raw");
    let mut planes = Vec::new();
    let written = export(&first, &file, &mut |done, _| planes.push(done)).unwrap();
    assert_eq!(written, vol.header());
    assert_eq!(planes, [8, 13], "one chunk layer at a time");
    let back = formats::read_volume(&file).unwrap();
    assert_eq!(back.header(), vol.header());
    assert!(back.data() == vol.data(), "samples differ after store -> raw");

    // Not a Zarr array: says what is missing, never "Is a directory".
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let err = convert(&empty, &dir.path().join("x.zarr"), 8, Codec::Zstd, &mut quiet()).unwrap_err();
    assert!(err.to_string().contains("no zarr.json in it"), "{err}");
}

/// A rotated NRRD keeps its affine through a store and back to a file (convert's two ways),
/// exactly: the store and NRRD write each f64 in the digits that read back as itself.
#[test]
fn the_affine_survives_a_store_and_back() {
    let dir = tempfile::tempdir().unwrap();
    let vol = test_volume([9, 7, 5], ScalarType::U16);
    let (c, s) = (0.6, 0.8);
    let affine = sortfirst_volume::Affine {
        linear: [[c * 0.5, -s * 2.0, 0.0], [s * 0.5, c * 2.0, 0.0], [0.0, 0.0, -1.5]],
        translation: [-12.25, 30.0, 4.5],
    };
    let src = dir.path().join("rotated.nrrd");
    formats::write_volume(&src, &vol.clone().with_affine(Some(affine)).unwrap()).unwrap();
    let store = dir.path().join("rotated.zarr");
    convert(&src, &store, 4, Codec::Zstd, &mut quiet()).unwrap();
    assert_eq!(BrickStore::open(&store).unwrap().header().affine, Some(affine));
    for name in ["back.nrrd", "back.raw"] {
        let out = dir.path().join(name);
        export(&store, &out, &mut quiet()).unwrap();
        let back = formats::read_volume(&out).unwrap();
        assert_eq!((back.affine(), back.data()), (Some(affine), vol.data()), "{name}");
    }
    // Without an affine the store has none either.
    let plain = dir.path().join("plain.zarr");
    convert_volume(&vol, &plain, 4, Codec::Zstd, &mut quiet()).unwrap();
    assert_eq!(BrickStore::open(&plain).unwrap().header().affine, None);
    assert!(!std::fs::read_to_string(plain.join("zarr.json")).unwrap().contains("affine"));
}
