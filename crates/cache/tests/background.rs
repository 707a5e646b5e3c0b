//! Background loading: loads overlap with the caller's rendering, and precaches land between
//! frames.

mod common;

use common::TestLoader;
use glam::Vec3;
use sortfirst_cache::*;
use std::time::Duration;

#[test]
fn loads_overlap_with_rendering() {
    let (mut loader, probe) = TestLoader::new(vec![1; 6], 10);
    loader.delay = Duration::from_millis(30);
    let config = CacheConfig::new(Budget::bytes(10), Policy::Lru);
    assert_eq!(config.threads, DEFAULT_THREADS);
    let mut c = BrickCache::new(loader, BrickLayout::new(vec![Vec3::ZERO; 6]), config);
    let mut f = c.begin_frame(&FrameRequest::new((0..6).collect())).unwrap();
    let mut order = Vec::new();
    while let Some(s) = f.next_ready().unwrap() {
        order.push(s.brick);
        std::thread::sleep(Duration::from_millis(30)); // "render" the brick
        f.release(s.brick);
    }
    let s = f.finish();
    assert_eq!(order, [0, 1, 2, 3, 4, 5]);
    assert_eq!((s.misses, s.bytes_loaded), (6, 6));
    assert!(s.load_time >= Duration::from_millis(6 * 30), "{:?}", s.load_time);
    assert!(s.waited < s.load_time, "waited {:?} of {:?}", s.waited, s.load_time);
    assert!(s.hidden() > Duration::ZERO);
    assert_eq!(probe.log().len(), 6);
}

#[test]
fn precaches_finish_in_the_background() {
    let (mut loader, probe) = TestLoader::new(vec![1; 4], 10);
    loader.delay = Duration::from_millis(20);
    let centres = vec![
        Vec3::new(0.0, 0.0, 10.0),
        Vec3::new(11.0, 0.0, 10.0),
        Vec3::new(12.0, 0.0, 10.0),
        Vec3::new(13.0, 0.0, 10.0),
    ];
    let config = CacheConfig::new(Budget::bytes(10), Policy::Proximity { precache: 3 }).with_threads(2);
    let mut c = BrickCache::new(loader, BrickLayout::new(centres), config);
    let cone = Cone::new(Vec3::ZERO, Vec3::Z, std::f32::consts::FRAC_PI_4);
    let first = c.run_frame(&FrameRequest::new(vec![0]).with_bound(cone), |_| {}).unwrap();
    assert_eq!(first.misses, 1);
    std::thread::sleep(Duration::from_millis(300));
    // The camera turned: the three precached bricks are now needed, and are there.
    let second = c.run_frame(&FrameRequest::new(vec![1, 2, 3]).with_bound(cone), |_| {}).unwrap();
    assert_eq!((second.hits, second.misses), (3, 0));
    assert_eq!(first.precached + second.precached, 3);
    assert_eq!(probe.log().len(), 4);
    assert!(c.committed_bytes() <= 10);
}

#[test]
fn a_cache_can_move_to_the_render_thread() {
    fn send<T: Send>() {}
    send::<BrickCache<common::Tracked, TestLoader>>();
    send::<FrameStats>();
}
