//! A shadowed unit whose bricks come through a cache (from a brick store, or from memory within
//! a budget) renders the image of the unit holding every brick bit for bit: its sweep takes each
//! brick when the slices reach it and releases it once they have passed, so a budget far smaller
//! than the unit's bricks suffices, and is never exceeded. A budget that cannot hold the bricks
//! one slice needs is refused before rendering, saying how much it needs.

use crate::common::{blobs, bounds, linear_extinction_tf, prepare};
use sortfirst_cache::{Budget, CacheConfig, Policy, SourceCache, VolumeSource};
use sortfirst_comm::{run_threads, Communicator, UnitError};
use sortfirst_render::Image;
use sortfirst_scene::Camera;
use sortfirst_shadows::{
    render_shadowed_unit, render_shadowed_unit_cached, HybridParams, Light, ShadowError, ShadowParams, UnitStats,
};
use sortfirst_store::{convert_volume, BrickStore, Codec};
use std::sync::Arc;

fn bits(img: &Image) -> Vec<u32> {
    img.pixels.iter().flat_map(|p| p.map(f32::to_bits)).collect()
}

#[test]
fn a_store_sweeps_through_a_tight_budget_and_renders_the_same_image_bit_for_bit() {
    let vol = blobs(40);
    let tf = linear_extinction_tf(0.7, 255.0, [0.9, 0.3, 0.2]);
    let (bv, cls, vis) = prepare(&vol, &tf, 8, 0.5);
    let (lo, hi) = bounds(&bv);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("v.zarr");
    convert_volume(&vol, &path, 8, Codec::Zstd, &mut |_, _| {}).unwrap();
    let stored = VolumeSource::store(Arc::new(BrickStore::open_with_cache(&path, 0).unwrap()));
    let memory = VolumeSource::memory(Arc::new(bv.clone()));
    let cam = Camera::looking_at_box(lo, hi, [0.4, -1.0, 0.5], [0.0, 0.0, 1.0], 30.0);
    let frame = cam.frame(48, 40);
    let params =
        ShadowParams { slice_spacing: Some(0.75), light_resolution: 64, shadows: true, ..ShadowParams::default() };
    let hybrid = HybridParams::default();
    let lights = [Light::directional([0.6, 0.7, -0.4]), Light::point([-20.0, 110.0, 60.0])];
    let brick = memory.largest_brick_bytes();
    for (li, light) in lights.iter().enumerate() {
        for n in [1usize, 3] {
            let want = run_threads(n, |comm: &dyn Communicator| {
                render_shadowed_unit(comm, &bv, &vis, &cls, &frame, light, &params, &hybrid)
            });
            let want = want.into_iter().next().unwrap().result.unwrap().image.unwrap();
            // Two frames per unit with one cache; `budget(rank)` bytes each.
            let cached = |source: &VolumeSource, budget: &(dyn Fn(usize) -> usize + Sync)| {
                run_threads(n, |comm: &dyn Communicator| {
                    let config = CacheConfig::new(Budget::bytes(budget(comm.rank())), Policy::Lru).with_threads(1);
                    let mut cache: SourceCache = source.cache(config);
                    let mut out = Vec::new();
                    for _ in 0..2 {
                        let f = render_shadowed_unit_cached(
                            comm, source, &mut cache, &vis, &cls, &frame, light, &params, &hybrid,
                        )?;
                        out.push((f.image, f.stats));
                    }
                    Ok::<_, ShadowError>(out)
                })
            };
            // One brick per unit cannot hold a slice's bricks: the error says what would.
            let needed: Vec<usize> = cached(&stored, &|_| brick)
                .into_iter()
                .map(|o| match o.result {
                    Err(UnitError::Returned(ShadowError::Budget { needed, budget, .. })) => {
                        assert_eq!(budget as usize, brick);
                        needed as usize
                    }
                    // Its own check passed (it checks before any message): one brick suffices.
                    Ok(_) | Err(UnitError::Returned(ShadowError::Comm(_))) => brick,
                    Err(e) => panic!("unit {}: {e}", o.rank),
                })
                .collect();
            for (source, what) in [(&stored, "store"), (&memory, "memory")] {
                let tight = |rank: usize| needed[rank];
                let roomy = |_: usize| bv.size_bytes() as usize;
                for (budget, name) in [(&tight as &(dyn Fn(usize) -> usize + Sync), "tight"), (&roomy, "roomy")] {
                    let outcomes = cached(source, budget);
                    let units: Vec<Vec<(Option<Image>, UnitStats)>> = outcomes
                        .into_iter()
                        .map(|o| o.result.unwrap_or_else(|e| panic!("unit {}: {e}", o.rank)))
                        .collect();
                    for (f, (image, _)) in units[0].iter().enumerate() {
                        let got = image.as_ref().expect("the image at rank 0");
                        let same = bits(got) == bits(&want);
                        assert!(same, "light {li}, {n} units, {what}, {name} budget: frame {f} differs");
                    }
                    for (rank, frames) in units.iter().enumerate() {
                        for (f, (_, stats)) in frames.iter().enumerate() {
                            let c = stats.cache.expect("a cached unit reports its cache");
                            assert_eq!(c.budget_bytes, budget(rank));
                            assert!(
                                c.high_water_bytes <= c.budget_bytes,
                                "unit {rank}: {} > {}",
                                c.high_water_bytes,
                                c.budget_bytes
                            );
                            let bytes: usize = stats.bricks_read * brick;
                            if name == "tight" && c.misses + c.hits > 0 && needed[rank] < bytes / 2 {
                                assert!(c.streamed, "light {li}, unit {rank}: {} of ~{bytes} bytes", needed[rank]);
                            }
                            if name == "roomy" && f == 1 {
                                assert_eq!(c.misses, 0, "unit {rank}: bricks that fit stay resident");
                            }
                        }
                    }
                    eprintln!(
                        "light {li}, {n} units, {what}, {name}: budgets {:?} (bricks ~{:?}), misses {:?}",
                        (0..n).map(budget).collect::<Vec<_>>(),
                        units.iter().map(|u| u[0].1.bricks_read * brick).collect::<Vec<_>>(),
                        units
                            .iter()
                            .map(|u| u.iter().map(|(_, s)| s.cache.unwrap().misses).collect::<Vec<_>>())
                            .collect::<Vec<_>>(),
                    );
                }
            }
        }
    }
}
