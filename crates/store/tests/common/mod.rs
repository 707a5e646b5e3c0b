//! Helpers shared by the integration tests: test volumes of every type and the check that a
//! store serves exactly the bricks `BrickedVolume::from_volume` cuts.
#![allow(dead_code)]

use sortfirst_store::BrickStore;
use sortfirst_volume::{BrickSource, BrickedVolume, Scalar, ScalarType, Volume};

/// A deterministic volume of type `t` whose bricks have different value ranges: a ramp that
/// wraps, plus rare spikes (so some bricks' masks reach far), negative values for i16 and f32.
pub fn test_volume(dims: [usize; 3], t: ScalarType) -> Volume {
    fn build<T: Scalar>(dims: [usize; 3], f: impl Fn(usize, usize, usize) -> f32) -> Volume {
        let mut data = Vec::with_capacity(dims.iter().product());
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    data.push(T::from_f32(f(i, j, k)));
                }
            }
        }
        Volume::from_vec(dims, [0.5, 1.0, 2.0], data).unwrap()
    }
    let base = |i: usize, j: usize, k: usize| {
        let ramp = ((i * 7 + j * 13 + k * 29) % 50) as f32;
        let h = (i.wrapping_mul(73_856_093) ^ j.wrapping_mul(19_349_663) ^ k.wrapping_mul(83_492_791)) % 211;
        if h == 0 {
            ramp + 180.0
        } else {
            ramp
        }
    };
    match t {
        ScalarType::U8 => build::<u8>(dims, base),
        ScalarType::U16 => build::<u16>(dims, |i, j, k| base(i, j, k) * 200.0 + 3.0),
        ScalarType::I16 => build::<i16>(dims, |i, j, k| base(i, j, k) * 100.0 - 1024.0),
        ScalarType::F32 => build::<f32>(dims, |i, j, k| base(i, j, k) * 0.013 - 0.4),
    }
}

/// Every brick of `store` equals the corresponding brick of `BrickedVolume::from_volume`:
/// samples, bin mask and value range; and so do the header, grid and mapping.
pub fn assert_store_matches(store: &BrickStore, vol: &Volume, bs: usize, what: &str) {
    let bv = BrickedVolume::from_volume(vol, bs).unwrap();
    assert_eq!(store.header(), vol.header(), "{what}: header");
    assert_eq!(&store.grid(), bv.grid(), "{what}: grid");
    assert_eq!(&store.bin_mapping(), bv.mapping(), "{what}: mapping");
    assert_eq!(store.value_range(), vol.value_range(), "{what}: value range");
    for (i, b) in bv.bricks().iter().enumerate() {
        let data = store.read_brick(i).unwrap_or_else(|e| panic!("{what}: brick {i}: {e}"));
        assert_eq!(data.len(), b.data.len(), "{what}: sample count of brick {i} {:?}", b.coords);
        if let Some(at) = (0..data.len()).find(|&n| data.get_f32(n).to_bits() != b.data.get_f32(n).to_bits()) {
            panic!(
                "{what}: brick {i} {:?}: sample {at} is {}, expected {}",
                b.coords,
                data.get_f32(at),
                b.data.get_f32(at)
            );
        }
        assert_eq!(data.scalar_type(), b.data.scalar_type(), "{what}: type of brick {i}");
        assert_eq!(store.brick_bins(i), b.bins, "{what}: bins of brick {i} {:?}", b.coords);
        assert_eq!(store.brick_range(i), b.range, "{what}: range of brick {i} {:?}", b.coords);
    }
    assert!(store.read_volume().unwrap().data() == vol.data(), "{what}: whole volume differs");
    // Every brick read at once: the bricked volume itself (macrocell ranges too).
    let read = store.read_bricked().unwrap();
    assert_eq!(
        (read.grid(), read.mapping(), read.spacing(), read.origin()),
        (bv.grid(), bv.mapping(), bv.spacing(), bv.origin()),
        "{what}"
    );
    for (i, (r, b)) in read.bricks().iter().zip(bv.bricks()).enumerate() {
        assert!(r == b, "{what}: brick {i} {:?} read with every brick differs", b.coords);
    }
}

/// A progress callback that ignores its calls.
pub fn quiet() -> impl FnMut(usize, usize) {
    |_, _| {}
}
