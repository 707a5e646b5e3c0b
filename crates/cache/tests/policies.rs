//! The policies with known geometry and sequences: LRU order, proximity ranking by cone
//! distance, streaming, errors, and Table 1's measure on a rotating camera.

mod common;

use common::{TestError, TestLoader, Tracked};
use glam::Vec3;
use sortfirst_cache::*;
use std::f32::consts::{FRAC_PI_4, TAU};

type Cache = BrickCache<Tracked, TestLoader>;

fn cache(sizes: Vec<usize>, centres: Vec<Vec3>, budget: usize, policy: Policy, threads: usize) -> Cache {
    let (loader, _) = TestLoader::new(sizes, budget);
    BrickCache::new(
        loader,
        BrickLayout::new(centres),
        CacheConfig::new(Budget::bytes(budget), policy).with_threads(threads),
    )
}

/// Serves the whole frame group by group; returns the groups' bricks and the statistics.
fn serve(cache: &mut Cache, req: &FrameRequest) -> (Vec<Vec<usize>>, FrameStats) {
    let mut groups = Vec::new();
    let stats = cache
        .run_frame(req, |g| {
            assert!(g.iter().all(|s| s.value.brick == s.brick));
            groups.push(g.iter().map(|s| s.brick).collect());
        })
        .unwrap();
    (groups, stats)
}

#[test]
fn lru_evicts_the_least_recently_used() {
    let mut c = cache(vec![1; 4], vec![Vec3::ZERO; 4], 3, Policy::Lru, 0);
    let (_, s) = serve(&mut c, &FrameRequest::new(vec![0, 1, 2]));
    assert_eq!((s.misses, s.hits, s.evictions), (3, 0, 0));
    let (_, s) = serve(&mut c, &FrameRequest::new(vec![0]));
    assert_eq!((s.misses, s.hits), (0, 1));
    // Used last: 1, then 2, then 0. Brick 3 displaces 1.
    let (_, s) = serve(&mut c, &FrameRequest::new(vec![3]));
    assert_eq!((s.misses, s.evictions), (1, 1));
    assert_eq!(c.resident_bricks(), [0, 2, 3]);
    // Now 2 is the oldest.
    serve(&mut c, &FrameRequest::new(vec![1]));
    assert_eq!(c.resident_bricks(), [0, 1, 3]);
    // LRU never loads ahead.
    assert_eq!(s.precached, 0);
}

/// Apex at the origin, looking along +z, 45°: a brick at `(x, 0, 10)` with `x > 10` lies
/// `(x − 10)·cos 45°` outside.
fn cone() -> Cone {
    Cone::new(Vec3::ZERO, Vec3::Z, FRAC_PI_4)
}

#[test]
fn proximity_precaches_nearest_first_and_evicts_farthest_first() {
    // Brick 0 inside; bricks 1..=5 outside at 4, 1, 5, 2, 3 steps of cos 45°.
    let xs = [0.0, 14.0, 11.0, 15.0, 12.0, 13.0];
    let centres: Vec<Vec3> = xs.iter().map(|&x| Vec3::new(x, 0.0, 10.0)).collect();
    let (loader, probe) = TestLoader::new(vec![1; 6], 4);
    let config = CacheConfig::new(Budget::bytes(4), Policy::Proximity { precache: 2 }).with_threads(0);
    let mut c = BrickCache::new(loader, BrickLayout::new(centres), config);
    let req = |bricks: Vec<usize>| FrameRequest::new(bricks).with_bound(cone()).with_candidates((0..6).collect());

    let (_, s) = serve(&mut c, &req(vec![0]));
    assert_eq!(probe.log(), [0, 2, 4], "the requested brick, then the two nearest");
    assert_eq!((s.misses, s.precached), (1, 2));

    // One slot left: the next nearest (5) comes in; 1 and 3 would need a farther brick out.
    let (_, s) = serve(&mut c, &req(vec![0]));
    assert_eq!(probe.log(), [0, 2, 4, 5]);
    assert_eq!((s.hits, s.precached, s.evictions), (1, 1, 0));
    assert_eq!(c.resident_bricks(), [0, 2, 4, 5]);

    // Brick 3 is needed: the farthest resident brick not in use (5) goes.
    let (_, s) = serve(&mut c, &req(vec![3]));
    assert_eq!((s.misses, s.evictions, s.precached), (1, 1, 0));
    assert_eq!(c.resident_bricks(), [0, 2, 3, 4]);

    // Brick 1 is needed: now 3 is the farthest not in use.
    serve(&mut c, &req(vec![1]));
    assert_eq!(c.resident_bricks(), [0, 1, 2, 4]);
}

#[test]
fn precaching_only_displaces_farther_bricks() {
    // 0 inside, 1 just outside (0.7), 2 far outside (7.1).
    let centres = vec![Vec3::new(0.0, 0.0, 10.0), Vec3::new(11.0, 0.0, 10.0), Vec3::new(20.0, 0.0, 10.0)];
    let (loader, probe) = TestLoader::new(vec![1; 3], 2);
    let config = CacheConfig::new(Budget::bytes(2), Policy::Proximity { precache: 1 }).with_threads(0);
    let mut c = BrickCache::new(loader, BrickLayout::new(centres), config);
    let req = |bricks: Vec<usize>| FrameRequest::new(bricks).with_bound(cone());

    // Both slots in use: nothing precached.
    let (_, s) = serve(&mut c, &req(vec![0, 2]));
    assert_eq!((s.precached, c.resident_bricks()), (0, vec![0, 2]));
    // Brick 2 no longer needed and farther than 1: it makes room for 1.
    let (_, s) = serve(&mut c, &req(vec![0]));
    assert_eq!((s.precached, s.evictions), (1, 1));
    assert_eq!(c.resident_bricks(), [0, 1]);
    // 2 is farther than everything resident: it does not displace them.
    let (_, s) = serve(&mut c, &req(vec![0]));
    assert_eq!((s.precached, s.evictions), (0, 0));
    assert_eq!(probe.log(), [0, 2, 1]);
}

#[test]
fn bricks_culled_for_the_transfer_function_are_never_precached() {
    let centres = vec![Vec3::new(0.0, 0.0, 10.0), Vec3::new(11.0, 0.0, 10.0), Vec3::new(12.0, 0.0, 10.0)];
    let (loader, probe) = TestLoader::new(vec![1; 3], 10);
    let config = CacheConfig::new(Budget::bytes(10), Policy::Proximity { precache: 5 }).with_threads(0);
    let mut c = BrickCache::new(loader, BrickLayout::new(centres), config);
    // Brick 1 (the nearest) is culled.
    let (_, s) = serve(&mut c, &FrameRequest::new(vec![0]).with_bound(cone()).with_candidates(vec![0, 2]));
    assert_eq!((s.precached, probe.log()), (1, vec![0, 2]));
}

#[test]
fn a_request_without_precache_loads_only_its_bricks() {
    // A unit requesting its bricks chunk by chunk precaches after the last chunk only.
    let centres = vec![Vec3::new(0.0, 0.0, 10.0), Vec3::new(11.0, 0.0, 10.0), Vec3::new(12.0, 0.0, 10.0)];
    let (loader, probe) = TestLoader::new(vec![1; 3], 10);
    let config = CacheConfig::new(Budget::bytes(10), Policy::Proximity { precache: 5 }).with_threads(0);
    let mut c = BrickCache::new(loader, BrickLayout::new(centres), config);
    let (_, s) = serve(&mut c, &FrameRequest::new(vec![0]).with_bound(cone()).without_precache());
    assert_eq!((s.misses, s.precached, probe.log()), (1, 0, vec![0]));
    let (_, s) = serve(&mut c, &FrameRequest::new(vec![0]).with_bound(cone()));
    assert_eq!((s.hits, s.precached, probe.log()), (1, 2, vec![0, 1, 2]));
    // Two requests of one frame add up.
    let mut both = FrameStats { misses: 1, high_water_bytes: 3, ..FrameStats::default() };
    both.merge(&FrameStats { hits: 2, misses: 1, high_water_bytes: 2, resident_bytes: 2, ..FrameStats::default() });
    assert_eq!((both.misses, both.hits, both.high_water_bytes, both.resident_bytes), (2, 2, 3, 2));
}

#[test]
fn batches_serve_every_brick_once_in_order_within_the_budget() {
    for threads in [0, 2] {
        for budget in [25, 1000] {
            let mut c = cache(vec![10; 12], vec![Vec3::ZERO; 12], budget, Policy::Lru, threads);
            let req = FrameRequest::new((0..12).rev().collect());
            let mut frame = c.begin_frame(&req).unwrap();
            let mut served = Vec::new();
            while let Some(batch) = frame.next_batch(3).unwrap() {
                assert!(!batch.is_empty() && batch.len() <= budget / 10, "a batch fits the budget");
                assert!(batch.iter().all(|s| s.value.brick == s.brick));
                served.extend(batch.iter().map(|s| s.brick));
            }
            let s = frame.finish();
            assert_eq!(served, (0..12).rev().collect::<Vec<_>>(), "threads {threads} budget {budget}");
            assert!(s.high_water_bytes <= budget && s.groups >= 1);
            assert_eq!(s.streamed, budget < 120);
            if budget == 1000 {
                assert!(s.groups <= 4, "batches of at least 3 of the 12 bricks: {} batches", s.groups);
            }
            if threads == 0 && budget == 1000 {
                assert_eq!(s.groups, 1, "synchronous loads are all resident at once");
            }
        }
    }
}

#[test]
fn a_working_set_over_the_budget_streams_in_groups() {
    for threads in [0, 2] {
        let mut c = cache(vec![10; 10], vec![Vec3::ZERO; 10], 35, Policy::Lru, threads);
        let req = FrameRequest::new((0..10).collect());
        let (groups, s) = serve(&mut c, &req);
        assert_eq!(groups, [vec![0, 1, 2], vec![3, 4, 5], vec![6, 7, 8], vec![9]]);
        assert!(s.streamed);
        assert_eq!((s.groups, s.served, s.misses, s.reloaded), (4, 10, 10, 0));
        assert!(s.high_water_bytes <= 35);
        // Again: 7, 8 and 9 are resident, but the first group needs their room; they come
        // back, last.
        let (groups, s) = serve(&mut c, &req);
        assert_eq!(groups.concat(), (0..10).collect::<Vec<_>>());
        assert_eq!((s.hits, s.misses, s.reloaded), (0, 10, 3));
        // A frame that fits is one group.
        let (groups, s) = serve(&mut c, &FrameRequest::new(vec![9, 8]));
        assert_eq!((groups.len(), s.streamed, s.hits), (1, false, 2));
    }
}

#[test]
fn next_ready_stalls_while_bricks_in_use_hold_the_budget() {
    let mut c = cache(vec![10; 3], vec![Vec3::ZERO; 3], 20, Policy::Lru, 0);
    let mut f = c.begin_frame(&FrameRequest::new(vec![0, 1, 2])).unwrap();
    let a = f.next_ready().unwrap().unwrap();
    let b = f.next_ready().unwrap().unwrap();
    assert_eq!((a.brick, b.brick), (0, 1));
    let e = f.next_ready().unwrap_err();
    assert!(matches!(e, CacheError::Stalled { brick: 2, bytes: 10, held: 20, budget: 20 }), "{e}");
    drop(a);
    assert!(f.release(0));
    assert!(!f.release(0));
    assert_eq!(f.next_ready().unwrap().unwrap().brick, 2);
    assert!(f.next_ready().unwrap().is_none());
    assert!(f.cache().is_resident(1), "brick 1 is in use");
    let s = f.finish();
    assert_eq!((s.served, s.evictions, s.streamed), (3, 1, true));
}

#[test]
fn loader_errors_name_the_brick() {
    for threads in [0, 1, 3] {
        let (mut loader, _) = TestLoader::new(vec![1; 6], 10);
        loader.fail = Some(3);
        let config = CacheConfig::new(Budget::bytes(10), Policy::Lru).with_threads(threads);
        let mut c = BrickCache::new(loader, BrickLayout::new(vec![Vec3::ZERO; 6]), config);
        let mut f = c.begin_frame(&FrameRequest::new(vec![1, 3, 5])).unwrap();
        let err = loop {
            match f.next_ready() {
                Ok(Some(s)) => assert_ne!(s.brick, 3),
                Ok(None) => panic!("brick 3's failure was not reported"),
                Err(e) => break e,
            }
        };
        match &err {
            CacheError::Load { brick: 3, source: TestError(3) } => {}
            e => panic!("wrong error {e:?}"),
        }
        assert_eq!(err.to_string(), "loading brick 3 failed: disk error under brick 3");
        assert!(matches!(f.next_ready(), Err(CacheError::FrameAborted)));
        drop(f);
        // The cache carries on.
        let s = c.run_frame(&FrameRequest::new(vec![1, 5]), |_| {}).unwrap();
        assert_eq!(s.served, 2);
        assert!(matches!(c.run_frame(&FrameRequest::new(vec![3]), |_| {}), Err(CacheError::Load { brick: 3, .. })));
        assert_eq!(c.committed_bytes(), c.resident_bytes());
    }
}

#[test]
fn loader_panics_are_reported_and_precache_failures_counted() {
    let (mut loader, _) = TestLoader::new(vec![1; 3], 10);
    loader.panic_on = Some(2);
    loader.fail = Some(1);
    let centres = vec![Vec3::new(0.0, 0.0, 10.0), Vec3::new(11.0, 0.0, 10.0), Vec3::new(12.0, 0.0, 10.0)];
    let config = CacheConfig::new(Budget::bytes(10), Policy::Proximity { precache: 1 }).with_threads(0);
    let mut c = BrickCache::new(loader, BrickLayout::new(centres), config);
    // The precache of brick 1 fails: counted, not an error.
    let s = c.run_frame(&FrameRequest::new(vec![0]).with_bound(cone()), |_| {}).unwrap();
    assert_eq!((s.precache_failures, s.precached), (1, 0));
    match c.run_frame(&FrameRequest::new(vec![2]), |_| {}) {
        Err(CacheError::LoaderPanicked { brick: 2, message }) => assert!(message.contains("on purpose")),
        r => panic!("expected a panic report, got {r:?}"),
    }
}

#[test]
fn bad_requests_are_refused_before_loading() {
    let mut c = cache(vec![5, 50], vec![Vec3::ZERO; 2], 20, Policy::Lru, 0);
    assert!(matches!(
        c.begin_frame(&FrameRequest::new(vec![0, 1])).err(),
        Some(CacheError::BrickTooLarge { brick: 1, bytes: 50, budget: 20 })
    ));
    assert!(matches!(
        c.begin_frame(&FrameRequest::new(vec![7])).err(),
        Some(CacheError::UnknownBrick { brick: 7, bricks: 2 })
    ));
    assert!(matches!(
        c.begin_frame(&FrameRequest::new(vec![0]).with_candidates(vec![2])).err(),
        Some(CacheError::UnknownBrick { brick: 2, .. })
    ));
    assert_eq!(c.committed_bytes(), 0);
}

/// Bricks on a ring around a camera that turns by one brick per frame: LRU misses a brick on
/// every frame, proximity caching (2 per frame) loads them before they are needed (Table 1's
/// contrast, in miniature).
#[test]
fn proximity_smooths_loading_on_a_rotating_camera() {
    let n = 72;
    let centres: Vec<Vec3> = (0..n)
        .map(|i| {
            let a = i as f32 / n as f32 * TAU;
            Vec3::new(a.cos(), a.sin(), 0.0) * 20.0
        })
        .collect();
    let layout = BrickLayout::new(centres.clone());
    let half = 25f32.to_radians();
    let frames: Vec<FrameRequest> = (0..100)
        .map(|k| {
            let a = (k as f32 + 0.5) / n as f32 * TAU;
            let c = Cone::new(Vec3::ZERO, Vec3::new(a.cos(), a.sin(), 0.0), half);
            // Front to back is immaterial here; the unit needs what its cone holds.
            let bricks = (0..n).filter(|&b| c.signed_distance(centres[b]) <= 0.0).collect();
            FrameRequest::new(bricks).with_bound(c)
        })
        .collect();
    let sizes = vec![1; n];
    let budget = Budget::bytes(24);
    let lru = simulate(Policy::Lru, budget, &layout, &sizes, &frames).unwrap();
    let prox = simulate(Policy::Proximity { precache: 2 }, budget, &layout, &sizes, &frames).unwrap();
    let (l, p) = (percent_frames_above(&lru[1..], 0), percent_frames_above(&prox[1..], 0));
    assert!(l > 90.0, "LRU misses on {l}% of frames");
    assert!(p < 5.0, "proximity misses on {p}% of frames");
    assert!(prox.iter().all(|s| s.high_water_bytes <= 24 && !s.streamed));
    assert_eq!(lru.iter().map(|s| s.precached).sum::<usize>(), 0);
}
