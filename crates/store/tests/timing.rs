//! Timings (not pass/fail tests), run by hand:
//! `cargo test -p sortfirst-store --test timing -- --ignored --nocapture`.
//!
//! `read_brick_timing` converts a 256³ u8 Shepp–Logan phantom with bricks of 32 and 64 for each
//! codec and times `read_brick` over every brick: in grid order with the default decoded-chunk
//! cache (128 MiB), without the cache, and in a shuffled order with a 4 MiB cache.
//! `convert_generated_throughput` times streaming a 512×512×256 phantom into a store.

use sortfirst_store::{convert_volume, BrickStore, Codec, DEFAULT_CACHE_BYTES};
use sortfirst_volume::generate::{self, GeneratorKind};
use sortfirst_volume::ScalarType;
use std::time::Instant;

fn per_brick_us(store: &BrickStore, order: &[usize]) -> f64 {
    store.clear_cache();
    let t = Instant::now();
    let mut bytes = 0;
    for &b in order {
        bytes += store.read_brick(b).unwrap().size_bytes();
    }
    assert!(bytes > 0);
    t.elapsed().as_secs_f64() * 1e6 / order.len() as f64
}

#[test]
#[ignore = "timing report, run by hand"]
fn read_brick_timing() {
    let dims = [256; 3];
    let vol = generate::generate(GeneratorKind::SheppLogan, dims, ScalarType::U8).unwrap();
    let dir = tempfile::tempdir().unwrap();
    println!("256^3 u8 Shepp-Logan, {} rayon threads", rayon::current_num_threads());
    println!(
        "{:>5} {:>9} {:>9} {:>9} {:>10} {:>10} {:>10} {:>9}",
        "brick", "codec", "MiB", "convert", "seq us", "nocache us", "rand4M us", "hit rate"
    );
    for bs in [32, 64] {
        for codec in Codec::ALL {
            let out = dir.path().join(format!("{bs}-{codec}.zarr"));
            let t = Instant::now();
            let summary = convert_volume(&vol, &out, bs, codec, &mut |_, _| {}).unwrap();
            let convert_s = t.elapsed().as_secs_f64();
            let store = BrickStore::open_with_cache(&out, DEFAULT_CACHE_BYTES).unwrap();
            let n = store.grid().n_bricks();
            let seq: Vec<usize> = (0..n).collect();
            let mut shuffled = seq.clone();
            let mut x = 0x9e37_79b9_7f4a_7c15u64;
            for i in (1..n).rev() {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                shuffled.swap(i, (x % (i as u64 + 1)) as usize);
            }
            // Warm the page cache so all rows time decoding, not the disk.
            per_brick_us(&store, &seq);
            let before = store.cache_stats();
            let seq_us = per_brick_us(&store, &seq);
            let after = store.cache_stats();
            let hit_rate = (after.hits - before.hits) as f64
                / ((after.hits + after.misses) - (before.hits + before.misses)) as f64;
            let nocache = BrickStore::open_with_cache(&out, 0).unwrap();
            let nocache_us = per_brick_us(&nocache, &seq);
            let small = BrickStore::open_with_cache(&out, 4 << 20).unwrap();
            let random_us = per_brick_us(&small, &shuffled);
            println!(
                "{bs:>5} {:>9} {:>9.2} {:>8.2}s {seq_us:>10.0} {nocache_us:>10.0} {random_us:>10.0} {:>8.0}%",
                codec.name(),
                summary.stored_bytes as f64 / (1 << 20) as f64,
                convert_s,
                hit_rate * 100.0
            );
        }
    }
}

#[test]
#[ignore = "timing report, run by hand"]
fn convert_generated_throughput() {
    let dir = tempfile::tempdir().unwrap();
    let dims = [512, 512, 256];
    let t = Instant::now();
    let vol = generate::generate(GeneratorKind::SheppLogan, dims, ScalarType::U8).unwrap();
    let gen_s = t.elapsed().as_secs_f64();
    for bs in [32, 64] {
        let t = Instant::now();
        let s = sortfirst_store::convert_generated(
            GeneratorKind::SheppLogan,
            dims,
            ScalarType::U8,
            None,
            &dir.path().join(format!("g{bs}.zarr")),
            bs,
            Codec::Zstd,
            &mut |_, _| {},
        )
        .unwrap();
        let conv_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        convert_volume(&vol, &dir.path().join(format!("v{bs}.zarr")), bs, Codec::Zstd, &mut |_, _| {}).unwrap();
        let write_s = t.elapsed().as_secs_f64();
        println!(
            "{dims:?} brick {bs}: generate {gen_s:.2}s; convert_generated {conv_s:.2}s; convert_volume (write only) {write_s:.2}s; {} levels, {:.1} MiB, zarr.json {} KiB",
            s.levels.len(),
            s.stored_bytes as f64 / (1 << 20) as f64,
            std::fs::metadata(dir.path().join(format!("g{bs}.zarr/zarr.json"))).unwrap().len() / 1024
        );
    }
}
