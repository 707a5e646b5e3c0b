//! Random request sequences, budgets, sizes, policies and thread counts: the budget holds at
//! every step (inside background loads too), bricks in use stay resident, every requested
//! brick is served once, in order, with its own value, and culled bricks are never loaded.

mod common;

use common::{Probe, TestLoader, Tracked};
use glam::Vec3;
use proptest::prelude::*;
use sortfirst_cache::*;
use std::sync::atomic::Ordering::SeqCst;

#[derive(Clone, Debug)]
struct FrameCase {
    bricks: Vec<usize>,
    apex: [f32; 3],
    axis: [f32; 3],
    angle: f32,
    by_group: bool,
    /// next_ready mode: whether each served brick is kept in use (cycled).
    hold: Vec<bool>,
}

#[derive(Clone, Debug)]
struct Case {
    sizes: Vec<usize>,
    centres: Vec<[f32; 3]>,
    budget: usize,
    policy: Policy,
    /// Not culled for the transfer function.
    candidates: Vec<usize>,
    frames: Vec<FrameCase>,
}

fn policy() -> impl Strategy<Value = Policy> {
    prop_oneof![Just(Policy::Lru), (0usize..5).prop_map(|precache| Policy::Proximity { precache })]
}

fn case() -> impl Strategy<Value = Case> {
    (1usize..16).prop_flat_map(|n| {
        (
            prop::collection::vec(0usize..=30, n),
            prop::collection::vec(prop::array::uniform3(-10.0f32..10.0), n),
            0usize..=70,
            policy(),
            prop::collection::vec(any::<bool>(), n),
            prop::collection::vec(frame(n), 1..8),
        )
            .prop_map(|(sizes, centres, extra, policy, keep, frames)| {
                let budget = sizes.iter().copied().max().unwrap_or(0) + extra;
                let candidates: Vec<usize> = (0..sizes.len()).filter(|&b| keep[b]).collect();
                // Requests only name bricks the transfer function keeps.
                let frames = frames
                    .into_iter()
                    .map(|mut f| {
                        f.bricks.retain(|b| keep[*b]);
                        f
                    })
                    .collect();
                Case { sizes, centres, budget, policy, candidates, frames }
            })
    })
}

fn frame(n: usize) -> impl Strategy<Value = FrameCase> {
    (
        prop::collection::vec(0..n, 0..14),
        prop::array::uniform3(-15.0f32..15.0),
        prop::array::uniform3(-1.0f32..1.0),
        0.05f32..1.4,
        any::<bool>(),
        prop::collection::vec(any::<bool>(), 1..5),
    )
        .prop_map(|(bricks, apex, axis, angle, by_group, hold)| FrameCase {
            bricks,
            apex,
            axis,
            angle,
            by_group,
            hold,
        })
}

fn request(case: &Case, f: &FrameCase) -> FrameRequest {
    let axis = Vec3::from(f.axis);
    let axis = if axis.length() < 0.1 { Vec3::Z } else { axis };
    FrameRequest::new(f.bricks.clone())
        .with_bound(Cone::new(Vec3::from(f.apex), axis, f.angle))
        .with_candidates(case.candidates.clone())
}

fn dedup(bricks: &[usize]) -> Vec<usize> {
    let mut seen = std::collections::HashSet::new();
    bricks.iter().copied().filter(|b| seen.insert(*b)).collect()
}

fn check_budget(cache: &BrickCache<Tracked, TestLoader>, probe: &Probe) -> Result<(), TestCaseError> {
    prop_assert!(cache.resident_bytes() <= cache.committed_bytes());
    prop_assert!(cache.committed_bytes() <= cache.budget());
    prop_assert!(probe.live.load(SeqCst) <= cache.budget(), "live {} > budget", probe.live.load(SeqCst));
    prop_assert_eq!(probe.over.load(SeqCst), 0, "a load started above the budget");
    Ok(())
}

/// Runs the case; returns every frame's statistics.
fn run(case: &Case, threads: usize) -> Result<Vec<FrameStats>, TestCaseError> {
    let (loader, probe) = TestLoader::new(case.sizes.clone(), case.budget);
    let layout = BrickLayout::new(case.centres.iter().map(|&c| Vec3::from(c)).collect());
    let config = CacheConfig::new(Budget::bytes(case.budget), case.policy).with_threads(threads);
    let mut cache = BrickCache::new(loader, layout, config);
    let mut all = Vec::new();
    for f in &case.frames {
        let req = request(case, f);
        let expected = dedup(&f.bricks);
        let mut frame = cache.begin_frame(&req).unwrap();
        let mut served = Vec::new();
        if f.by_group {
            while let Some(group) = frame.next_group().unwrap() {
                check_budget(frame.cache(), &probe)?;
                let bytes: usize = group.iter().map(|s| case.sizes[s.brick]).sum();
                prop_assert!(bytes <= case.budget);
                for s in &group {
                    prop_assert!(frame.cache().is_resident(s.brick));
                    prop_assert_eq!(s.value.brick, s.brick);
                    served.push(s.brick);
                }
            }
        } else {
            let mut held: Vec<ServedBrick<Tracked>> = Vec::new();
            let mut k = 0;
            loop {
                match frame.next_ready() {
                    Ok(Some(s)) => {
                        prop_assert_eq!(s.value.brick, s.brick);
                        served.push(s.brick);
                        if f.hold[k % f.hold.len()] {
                            held.push(s);
                        } else {
                            prop_assert!(frame.release(s.brick));
                        }
                        k += 1;
                    }
                    Ok(None) => break,
                    Err(CacheError::Stalled { held: bytes, .. }) => {
                        prop_assert!(!held.is_empty() && bytes > 0);
                        for h in held.drain(..) {
                            prop_assert!(frame.release(h.brick));
                        }
                    }
                    Err(e) => panic!("unexpected error: {e}"),
                }
                // In use, so never evicted.
                for h in &held {
                    prop_assert!(frame.cache().is_resident(h.brick), "brick {} in use was evicted", h.brick);
                }
                check_budget(frame.cache(), &probe)?;
            }
        }
        let stats = frame.finish();
        check_budget(&cache, &probe)?;
        prop_assert_eq!(&served, &expected);
        prop_assert_eq!(stats.requested, expected.len());
        prop_assert_eq!(stats.served, expected.len());
        prop_assert_eq!(stats.hits + stats.misses, expected.len());
        prop_assert!(stats.reloaded <= stats.misses);
        let total: usize = expected.iter().map(|&b| case.sizes[b]).sum();
        prop_assert_eq!(stats.streamed, total > case.budget);
        if !stats.streamed && f.by_group && !expected.is_empty() {
            prop_assert_eq!(stats.groups, 1);
        }
        prop_assert!(stats.high_water_bytes <= case.budget);
        prop_assert_eq!(stats.resident_bytes, cache.resident_bytes());
        if case.policy == Policy::Lru {
            prop_assert_eq!(stats.precached, 0);
        }
        all.push(stats);
    }
    // Culled bricks are never loaded.
    for b in probe.log() {
        prop_assert!(case.candidates.contains(&b), "culled brick {} was loaded", b);
    }
    prop_assert!(cache.high_water_bytes() <= case.budget);
    drop(cache);
    prop_assert_eq!(probe.live.load(SeqCst), 0);
    Ok(all)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(192))]

    #[test]
    fn synchronous_cache_keeps_every_invariant(case in case()) {
        run(&case, 0)?;
    }

    #[test]
    fn background_cache_keeps_every_invariant(case in case(), threads in 1usize..=3) {
        run(&case, threads)?;
    }

    /// With `threads = 0` a replay gives the same statistics, and `simulate` (no values) gives
    /// the same as a cache of real values served group by group.
    #[test]
    fn synchronous_replay_is_deterministic(mut case in case()) {
        for f in &mut case.frames {
            f.by_group = true;
        }
        let a: Vec<_> = run(&case, 0)?.iter().map(FrameStats::without_times).collect();
        let b: Vec<_> = run(&case, 0)?.iter().map(FrameStats::without_times).collect();
        prop_assert_eq!(&a, &b);
        let layout = BrickLayout::new(case.centres.iter().map(|&c| Vec3::from(c)).collect());
        let frames: Vec<_> = case.frames.iter().map(|f| request(&case, f)).collect();
        let sim = simulate(case.policy, Budget::bytes(case.budget), &layout, &case.sizes, &frames).unwrap();
        let sim: Vec<_> = sim.iter().map(FrameStats::without_times).collect();
        prop_assert_eq!(&a, &sim);
    }
}
