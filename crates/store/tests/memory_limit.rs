//! Inputs that do not fit the memory limit are refused before anything is read or written. In a
//! file of its own: it sets SORTFIRST_MEMORY_LIMIT, which would disturb tests running beside it.

use sortfirst_store::{convert, convert_generated, convert_volume, BrickStore, Codec, StoreError};
use sortfirst_volume::generate::GeneratorKind;
use sortfirst_volume::{formats, memory, ScalarType, Volume};

#[test]
fn too_large_inputs_are_refused_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let vol = Volume::from_vec([32, 32, 32], [1.0; 3], vec![7u16; 32 * 32 * 32]).unwrap();
    let file = dir.path().join("big.raw");
    formats::write_volume(&file, &vol).unwrap();
    let small = dir.path().join("small.zarr");
    convert_volume(&vol, &small, 8, Codec::Zstd, &mut |_, _| {}).unwrap();

    // 64 KiB samples; 16 KiB limit.
    std::env::set_var(memory::LIMIT_ENV, "16KiB");
    let out = dir.path().join("big.zarr");
    let err = convert(&file, &out, 8, Codec::Zstd, &mut |_, _| {}).unwrap_err();
    assert!(matches!(err, StoreError::TooLarge { .. }), "{err:?}");
    let text = err.to_string();
    assert!(text.contains("big.raw") && text.contains("does not fit in memory"), "{text}");
    assert!(!out.exists());

    // A generated volume streams: only a slab (8 planes of 32x32 f32 = 32 KiB) must fit.
    std::env::set_var(memory::LIMIT_ENV, "1MiB");
    convert_generated(GeneratorKind::Shells, [32, 32, 32], ScalarType::U16, None, &out, 8, Codec::Zstd, &mut |_, _| {})
        .unwrap();
    std::env::set_var(memory::LIMIT_ENV, "16KiB");
    let err = convert_generated(
        GeneratorKind::Shells,
        [32, 32, 32],
        ScalarType::U16,
        None,
        &dir.path().join("g.zarr"),
        8,
        Codec::Zstd,
        &mut |_, _| {},
    )
    .unwrap_err();
    assert!(matches!(err, StoreError::TooLarge { .. }), "{err:?}");

    // Bricks read fine under the limit; the whole volume does not.
    let store = BrickStore::open(&small).unwrap();
    assert!(store.read_brick(0).is_ok());
    let err = store.read_volume().unwrap_err();
    assert!(matches!(err, StoreError::TooLarge { .. }), "{err:?}");
    let err = store.read_bricked().unwrap_err();
    assert!(matches!(err, StoreError::TooLarge { .. }), "{err:?}");
    assert!(err.to_string().contains("the bricks do not fit in memory"), "{err}");
    let why = std::error::Error::source(&err).map(|e| e.to_string()).unwrap_or_default();
    assert!(why.contains("every brick of the store") && why.contains("SORTFIRST_MEMORY_LIMIT"), "{why}");
    std::env::remove_var(memory::LIMIT_ENV);
}
