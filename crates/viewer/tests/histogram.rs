//! A store's histogram for the page's transfer-function editor: of its finest level that is
//! small enough to read whole, over the finest level's value range.

use sortfirst::store::{convert_volume, Codec};
use sortfirst::volume::generate::{generate, GeneratorKind};
use sortfirst::volume::ScalarType;
use sortfirst_viewer::{histogram, store_histogram, HISTOGRAM_BINS};

#[test]
fn a_store_is_binned_from_its_finest_level_that_fits() {
    let vol = generate(GeneratorKind::SheppLogan, [64, 64, 56], ScalarType::U8).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("v.zarr");
    convert_volume(&vol, &path, 16, Codec::Zstd, &mut |_, _| {}).unwrap();
    let whole = histogram(&vol);
    assert_eq!(store_histogram(&path, u64::MAX).unwrap(), whole, "level 0 when it fits");
    // Level 1 (32x32x28) when level 0 does not: the same range and bins, an eighth the samples.
    let coarse = store_histogram(&path, 64 * 64 * 56 - 1).unwrap();
    assert_eq!(coarse.range, whole.range);
    assert_eq!(coarse.bins.len(), HISTOGRAM_BINS);
    assert_eq!(coarse.bins.iter().sum::<u64>(), 32 * 32 * 28);
    // The background (the phantom's most common value) stays the largest bin.
    let top = |b: &[u64]| (0..b.len()).max_by_key(|&i| b[i]).unwrap();
    assert_eq!(top(&coarse.bins), top(&whole.bins));
    assert!(store_histogram(&path, 10).unwrap().bins.is_empty(), "no level small enough");
}
