//! The static object-space distribution of sort-last rendering (paper §3, Fig. 2): the brick
//! grid cut by a k-d tree into one box of whole bricks per unit, of about equal work, and the
//! visibility order of those boxes for a camera, read from the tree.
//!
//! **Splitting.** A node holding `n ≥ 2` units gives `⌊n/2⌋` to its low side and `⌈n/2⌉` to its
//! high side (any `n`, not only powers of two) and cuts its box in that proportion of work:
//! across the box's longest axis in voxels (among the axes at least two bricks thick), at the
//! brick boundary where the low side's work comes nearest `work · ⌊n/2⌋ / n` (ties: nearest that
//! proportion of the box's bricks). So a cut misses its target by at most the work of one brick
//! slab of the box. A box one brick thick on every axis cannot be cut; its low side is then
//! empty, and so are the regions of those units.
//!
//! **Work** is counted per brick (brick granularity): a brick that the current [`Visibility`]
//! marks non-empty weighs its owned cells, `∏ (owned_hi − owned_lo)` (at least 1 per axis),
//! an empty one nothing. Cells rather than owned positions so that neighbours, which share their
//! boundary positions, do not count them twice. A brick's real cost (its visible macrocells, the
//! rays crossing it) varies with the view; a static distribution cannot follow it (paper §3).
//!
//! **Visibility order.** Every node's two sides are separated by the node's cutting plane, so a
//! ray that crosses it passes the side holding its origin first: for perspective the side holding
//! the eye, for parallel projection the side the view direction points away from. Reading the
//! tree that way at every node gives the regions front to back along every ray, for any camera,
//! inside or outside the volume. Each node's region is convex (a box), which is what makes the
//! order exist (paper §5.2.1, Fig. 6b).

use serde::{Deserialize, Serialize};
use sortfirst_render::Visibility;
use sortfirst_scene::camera::CameraFrame;
use sortfirst_volume::BrickGrid;
use std::ops::Range;

/// A box of whole bricks: grid coordinates `lo[a]..hi[a]` along each axis (half-open). Empty
/// when any axis has `lo == hi`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct BrickBox {
    pub lo: [usize; 3],
    pub hi: [usize; 3],
}

impl BrickBox {
    /// Every brick of `grid`.
    pub fn whole(grid: &BrickGrid) -> Self {
        Self { lo: [0; 3], hi: grid.counts() }
    }

    pub fn is_empty(&self) -> bool {
        (0..3).any(|a| self.hi[a] <= self.lo[a])
    }

    pub fn n_bricks(&self) -> usize {
        (0..3).map(|a| self.hi[a].saturating_sub(self.lo[a])).product()
    }

    /// Whether the brick at grid coordinates `c` lies inside.
    pub fn contains(&self, c: [usize; 3]) -> bool {
        (0..3).all(|a| c[a] >= self.lo[a] && c[a] < self.hi[a])
    }

    /// The indices of the bricks inside, x fastest.
    pub fn bricks<'g>(&self, grid: &'g BrickGrid) -> impl Iterator<Item = usize> + 'g {
        let b = *self;
        let range = move |a: usize| b.lo[a]..b.hi[a].max(b.lo[a]);
        range(2).flat_map(move |z| range(1).flat_map(move |y| range(0).map(move |x| grid.index([x, y, z]))))
    }

    /// The owned positions `[lo, hi]` (voxel coordinates, inclusive) of the box's bricks; `None`
    /// for an empty box.
    pub fn voxel_bounds(&self, grid: &BrickGrid) -> Option<([usize; 3], [usize; 3])> {
        if self.is_empty() {
            return None;
        }
        let (lo, _) = grid.owned(self.lo);
        let (_, hi) = grid.owned(self.hi.map(|h| h - 1));
        Some((lo, hi))
    }

    /// The two sides of a cut across `axis` at brick coordinate `at` (`lo[axis] ≤ at ≤ hi[axis]`):
    /// the bricks below `at` and those from it.
    fn cut(&self, axis: usize, at: usize) -> (Self, Self) {
        let (mut low, mut high) = (*self, *self);
        low.hi[axis] = at;
        high.lo[axis] = at;
        (low, high)
    }
}

/// The work of every brick (see the module docs): its owned cells if `vis` marks it non-empty,
/// else 0.
pub fn brick_work(grid: &BrickGrid, vis: &Visibility) -> Vec<u64> {
    debug_assert_eq!(vis.n_regions(), grid.n_bricks());
    (0..grid.n_bricks())
        .map(|b| {
            if !vis.brick_nonempty[b] {
                return 0;
            }
            let (lo, hi) = grid.owned(grid.coords(b));
            (0..3).map(|a| (hi[a] - lo[a]).max(1) as u64).product()
        })
        .collect()
}

/// Units on the low side of a node holding `n` units: `⌊n/2⌋` (the high side takes `⌈n/2⌉`).
/// [`swap_groups`] relies on this numbering.
fn low_units(n: usize) -> usize {
    n / 2
}

/// Where the rays of a frame come from, in voxel coordinates (`(p − origin) / spacing`, the
/// coordinates of [`BrickGrid::boundary`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Viewpoint {
    /// Perspective: every ray starts at the eye.
    Eye([f32; 3]),
    /// Parallel projection: every ray runs along this direction.
    Direction([f32; 3]),
}

impl Viewpoint {
    /// The viewpoint of `frame` over a volume with `origin` and `spacing` (positive, so a
    /// direction keeps its signs).
    pub fn of(frame: &CameraFrame, origin: [f32; 3], spacing: [f32; 3]) -> Self {
        if frame.parallel {
            Viewpoint::Direction(frame.forward.to_array())
        } else {
            Viewpoint::Eye(std::array::from_fn(|a| (frame.position[a] - origin[a]) / spacing[a]))
        }
    }

    /// Whether rays meet the low side of a plane across `axis` at voxel coordinate `plane`
    /// before its high side.
    fn low_side_first(&self, axis: usize, plane: f32) -> bool {
        match self {
            Viewpoint::Eye(e) => e[axis] < plane,
            Viewpoint::Direction(d) => d[axis] >= 0.0,
        }
    }
}

#[derive(Clone, Copy, Debug)]
enum Node {
    Leaf {
        unit: usize,
    },
    /// Bricks with coordinate `< at` along `axis` are in `low`, the others in `high` (node
    /// indices).
    Split {
        axis: usize,
        at: usize,
        low: usize,
        high: usize,
    },
}

/// The k-d tree of a static distribution of the bricks among `n_units` units. Unit `u`'s region
/// is [`KdTree::region`]`(u)`; the regions are disjoint, convex and cover the grid. Units are
/// numbered left to right along the tree: a node's low side holds the lower ranks.
#[derive(Clone, Debug)]
pub struct KdTree {
    grid: BrickGrid,
    nodes: Vec<Node>,
    regions: Vec<BrickBox>,
    work: Vec<u64>,
}

impl KdTree {
    /// Splits `grid` among `n_units ≥ 1` units by `work` (one entry per brick, e.g.
    /// [`brick_work`]).
    pub fn new(grid: &BrickGrid, work: &[u64], n_units: usize) -> Self {
        assert!(n_units >= 1, "a distribution needs at least one unit");
        assert_eq!(work.len(), grid.n_bricks(), "one work entry per brick");
        let mut tree = Self {
            grid: *grid,
            nodes: Vec::with_capacity(2 * n_units - 1),
            regions: vec![BrickBox::default(); n_units],
            work: vec![0; n_units],
        };
        tree.build(work, BrickBox::whole(grid), 0..n_units);
        tree
    }

    /// Adds the subtree of `units` over `bx`; returns its node index.
    fn build(&mut self, work: &[u64], bx: BrickBox, units: Range<usize>) -> usize {
        let grid = self.grid;
        let idx = self.nodes.len();
        if units.len() == 1 {
            self.nodes.push(Node::Leaf { unit: units.start });
            self.regions[units.start] = bx;
            self.work[units.start] = bx.bricks(&grid).map(|b| work[b]).sum();
            return idx;
        }
        let n_low = low_units(units.len());
        let (axis, at) = choose_cut(&grid, work, &bx, n_low, units.len());
        let (low_box, high_box) = bx.cut(axis, at);
        // A placeholder until the children's indices are known.
        self.nodes.push(Node::Leaf { unit: units.start });
        let low = self.build(work, low_box, units.start..units.start + n_low);
        let high = self.build(work, high_box, units.start + n_low..units.end);
        self.nodes[idx] = Node::Split { axis, at, low, high };
        idx
    }

    pub fn n_units(&self) -> usize {
        self.regions.len()
    }

    /// Unit `unit`'s box of bricks.
    pub fn region(&self, unit: usize) -> BrickBox {
        self.regions[unit]
    }

    /// Every unit's box, by rank.
    pub fn regions(&self) -> &[BrickBox] {
        &self.regions
    }

    /// The work inside unit `unit`'s box.
    pub fn work(&self, unit: usize) -> u64 {
        self.work[unit]
    }

    /// The units front to back along every ray from `view`: at each node, the side the rays
    /// reach first, then the other.
    pub fn order(&self, view: Viewpoint) -> Vec<usize> {
        let mut out = Vec::with_capacity(self.n_units());
        let mut stack = vec![0];
        while let Some(i) = stack.pop() {
            match self.nodes[i] {
                Node::Leaf { unit } => out.push(unit),
                Node::Split { axis, at, low, high } => {
                    let plane = self.grid.boundary(axis, at);
                    let (first, second) = if view.low_side_first(axis, plane) { (low, high) } else { (high, low) };
                    stack.push(second);
                    stack.push(first);
                }
            }
        }
        out
    }
}

/// The cut of `bx` for `n_low` of `n` units on its low side: `(axis, brick coordinate)`.
fn choose_cut(grid: &BrickGrid, work: &[u64], bx: &BrickBox, n_low: usize, n: usize) -> (usize, usize) {
    let extent = |a: usize| grid.boundary(a, bx.hi[a]) - grid.boundary(a, bx.lo[a]);
    let axis =
        (0..3).filter(|&a| bx.hi[a] >= bx.lo[a] + 2).max_by(|&a, &b| extent(a).total_cmp(&extent(b)).then(b.cmp(&a)));
    let Some(axis) = axis else {
        // Nothing to cut: everything to the high side.
        return (0, bx.lo[0]);
    };
    let slabs = slab_work(grid, work, bx, axis);
    let total: u64 = slabs.iter().sum();
    let (lo, hi) = (bx.lo[axis], bx.hi[axis]);
    // Compare `below / total` with `n_low / n` exactly, in integers.
    let (n, n_low) = (n as u128, n_low as u128);
    let mut below = 0u64;
    let mut best = (u128::MAX, u128::MAX, lo + 1);
    for at in lo + 1..hi {
        below += slabs[at - 1 - lo];
        let miss = (below as u128 * n).abs_diff(total as u128 * n_low);
        let geometric = ((at - lo) as u128 * n).abs_diff((hi - lo) as u128 * n_low);
        if (miss, geometric) < (best.0, best.1) {
            best = (miss, geometric, at);
        }
    }
    (axis, best.2)
}

/// The work of each slab of `bx` across `axis` (one brick thick), from `bx.lo[axis]`.
fn slab_work(grid: &BrickGrid, work: &[u64], bx: &BrickBox, axis: usize) -> Vec<u64> {
    let mut slabs = vec![0u64; bx.hi[axis] - bx.lo[axis]];
    for b in bx.bricks(grid) {
        slabs[grid.coords(b)[axis] - bx.lo[axis]] += work[b];
    }
    slabs
}

/// The units of the tree's nodes at depth `⌊log2 n⌋`, left to right: `2^⌊log2 n⌋` contiguous
/// rank ranges of one or two units each. (Node sizes halve by floor and ceiling, so at depth `d`
/// they are `⌊n/2^d⌋` or `⌈n/2^d⌉`, which for `2^d ≤ n < 2^(d+1)` is 1 or 2; no node above that
/// depth holds fewer than two units, so the tree down to it is a perfect binary tree.) Binary
/// swap folds each pair, which are sibling leaves with a convex union, into one unit.
pub fn swap_groups(n_units: usize) -> Vec<Range<usize>> {
    fn descend(units: Range<usize>, depth: u32, out: &mut Vec<Range<usize>>) {
        if depth == 0 {
            out.push(units);
        } else {
            let mid = units.start + low_units(units.len());
            descend(units.start..mid, depth - 1, out);
            descend(mid..units.end, depth - 1, out);
        }
    }
    assert!(n_units >= 1, "at least one unit");
    let mut out = Vec::with_capacity(n_units);
    descend(0..n_units, n_units.ilog2(), &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A grid and a work per brick: `dims` voxels, `bs` brick size, and each brick's work from
    /// `weights` (cycled; 0 = empty brick).
    fn setup(dims: [usize; 3], bs: usize, weights: &[u64]) -> (BrickGrid, Vec<u64>) {
        let grid = BrickGrid::new(dims, bs, 1).unwrap();
        let work = (0..grid.n_bricks()).map(|b| weights[b % weights.len()]).collect();
        (grid, work)
    }

    /// The part `[t0, t1]` of the ray `o + t d`, `t ≥ 0`, inside the box `[lo, hi]`.
    fn clip(o: [f32; 3], d: [f32; 3], lo: [f32; 3], hi: [f32; 3]) -> Option<(f32, f32)> {
        let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
        for a in 0..3 {
            if d[a] == 0.0 {
                if o[a] < lo[a] || o[a] > hi[a] {
                    return None;
                }
            } else {
                let (ta, tb) = ((lo[a] - o[a]) / d[a], (hi[a] - o[a]) / d[a]);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
        }
        (t0 < t1).then_some((t0, t1))
    }

    fn grid_strategy() -> impl Strategy<Value = ([usize; 3], usize, Vec<u64>, usize)> {
        (
            [2usize..70, 2usize..70, 2usize..70],
            prop_oneof![Just(4usize), Just(8), Just(16)],
            proptest::collection::vec(prop_oneof![Just(0u64), 1u64..1000], 1..9),
            1usize..40,
        )
    }

    #[test]
    fn small_cases() {
        // 4 × 1 × 1 bricks of equal work among 2, 3 and 4 units.
        let (grid, work) = setup([33, 9, 9], 8, &[1]);
        let t = KdTree::new(&grid, &work, 2);
        assert_eq!(t.region(0), BrickBox { lo: [0, 0, 0], hi: [2, 1, 1] });
        assert_eq!(t.region(1), BrickBox { lo: [2, 0, 0], hi: [4, 1, 1] });
        assert_eq!(t.order(Viewpoint::Eye([40.0, 4.0, 4.0])), vec![1, 0]);
        assert_eq!(t.order(Viewpoint::Eye([-3.0, 4.0, 4.0])), vec![0, 1]);
        assert_eq!(t.order(Viewpoint::Direction([-1.0, 0.0, 0.0])), vec![1, 0]);
        let t = KdTree::new(&grid, &work, 3);
        // One unit low, two high: the low third is 1.33 bricks, so the cut is after brick 1.
        assert_eq!(t.region(0).hi[0], 1);
        assert_eq!((t.region(1).lo[0], t.region(1).hi[0], t.region(2).hi[0]), (1, 2, 4));
        let t = KdTree::new(&grid, &work, 1);
        assert_eq!(t.region(0), BrickBox::whole(&grid));
        assert_eq!(t.order(Viewpoint::Eye([0.0; 3])), vec![0]);
        // More units than bricks: the surplus regions are empty.
        let t = KdTree::new(&grid, &work, 6);
        assert_eq!(t.regions().iter().filter(|r| !r.is_empty()).count(), 4);
        assert_eq!(t.regions().iter().map(|r| r.n_bricks()).sum::<usize>(), 4);
    }

    #[test]
    fn swap_groups_are_the_bottom_of_a_perfect_tree() {
        assert_eq!(swap_groups(1), vec![0..1]);
        assert_eq!(swap_groups(3), vec![0..1, 1..3]);
        assert_eq!(swap_groups(5), vec![0..1, 1..2, 2..3, 3..5]);
        assert_eq!(swap_groups(7), vec![0..1, 1..3, 3..5, 5..7]);
        for n in 1..300 {
            let g = swap_groups(n);
            assert!(g.len().is_power_of_two() && g.len() <= n && 2 * g.len() > n, "n={n}");
            assert!(g.iter().all(|r| (1..=2).contains(&r.len())));
            assert_eq!(g[0].start, 0);
            assert_eq!(g.last().unwrap().end, n);
            assert!(g.windows(2).all(|w| w[0].end == w[1].start));
        }
    }

    proptest! {
        #[test]
        fn regions_are_disjoint_and_cover_the_grid((dims, bs, weights, n) in grid_strategy()) {
            let (grid, work) = setup(dims, bs, &weights);
            let t = KdTree::new(&grid, &work, n);
            let mut owner = vec![usize::MAX; grid.n_bricks()];
            for (u, r) in t.regions().iter().enumerate() {
                for b in r.bricks(&grid) {
                    prop_assert_eq!(owner[b], usize::MAX, "brick {} in units {} and {}", b, owner[b], u);
                    owner[b] = u;
                }
                prop_assert_eq!(t.work(u), r.bricks(&grid).map(|b| work[b]).sum::<u64>());
            }
            prop_assert!(owner.iter().all(|&o| o != usize::MAX), "a brick has no unit");
        }

        #[test]
        fn every_cut_misses_its_share_by_at_most_one_slab((dims, bs, weights, n) in grid_strategy()) {
            let (grid, work) = setup(dims, bs, &weights);
            let t = KdTree::new(&grid, &work, n);
            // Walk the tree with each node's box and units.
            let mut stack = vec![(0usize, BrickBox::whole(&grid), n)];
            while let Some((i, bx, units)) = stack.pop() {
                let Node::Split { axis, at, low, high } = t.nodes[i] else { continue };
                let n_low = low_units(units);
                let (lb, hb) = bx.cut(axis, at);
                if bx.hi[axis] >= bx.lo[axis] + 2 {
                    let slabs = slab_work(&grid, &work, &bx, axis);
                    let total: u64 = slabs.iter().sum();
                    let below: u64 = slabs[..at - bx.lo[axis]].iter().sum();
                    let target = total as f64 * n_low as f64 / units as f64;
                    let heaviest = *slabs.iter().max().unwrap() as f64;
                    prop_assert!((below as f64 - target).abs() <= heaviest + 1e-9,
                        "cut at {} misses {} by more than a slab ({})", at, target, heaviest);
                    // The longest axis among those that can be cut.
                    let ext = |a: usize| grid.boundary(a, bx.hi[a]) - grid.boundary(a, bx.lo[a]);
                    prop_assert!((0..3).all(|a| bx.hi[a] < bx.lo[a] + 2 || ext(a) <= ext(axis)));
                } else {
                    prop_assert!((0..3).all(|a| bx.hi[a] < bx.lo[a] + 2), "a cuttable box was not cut");
                }
                stack.push((low, lb, n_low));
                stack.push((high, hb, units - n_low));
            }
        }

        #[test]
        fn order_is_front_to_back_along_every_ray(
            (dims, bs, weights, n) in grid_strategy(),
            eye in [-40.0f32..110.0, -40.0f32..110.0, -40.0f32..110.0],
            dirs in proptest::collection::vec([-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0], 40),
            parallel in any::<bool>(),
        ) {
            let (grid, work) = setup(dims, bs, &weights);
            let t = KdTree::new(&grid, &work, n);
            let boxes: Vec<Option<([f32; 3], [f32; 3])>> = t
                .regions()
                .iter()
                .map(|r| r.voxel_bounds(&grid).map(|(lo, hi)| (lo.map(|v| v as f32), hi.map(|v| v as f32))))
                .collect();
            let view_dir = dirs[0];
            prop_assume!(view_dir.iter().any(|v| v.abs() > 1e-3));
            let view = if parallel { Viewpoint::Direction(view_dir) } else { Viewpoint::Eye(eye) };
            let order = t.order(view);
            let mut sorted = order.clone();
            sorted.sort_unstable();
            prop_assert_eq!(sorted, (0..n).collect::<Vec<_>>());
            let mut pos = vec![0; n];
            for (i, &u) in order.iter().enumerate() {
                pos[u] = i;
            }
            for (k, d) in dirs.iter().enumerate().skip(1) {
                // Parallel: rays along the view direction from points around the eye.
                let (o, d) = if parallel { ([eye[0] + d[0] * 30.0, eye[1] + d[1] * 30.0, eye[2] + d[2] * 30.0], view_dir) } else { (eye, *d) };
                let mut hits: Vec<(f32, f32, usize)> = boxes
                    .iter()
                    .enumerate()
                    .filter_map(|(u, b)| b.and_then(|(lo, hi)| clip(o, d, lo, hi)).map(|(t0, t1)| (t0, t1, u)))
                    .filter(|(t0, t1, _)| t1 - t0 > 1e-3)
                    .collect();
                hits.sort_by(|a, b| a.0.total_cmp(&b.0));
                for w in hits.windows(2) {
                    prop_assert!(pos[w[0].2] < pos[w[1].2],
                        "ray {}: unit {} (t {}..{}) is crossed before unit {} (t {}..{}) but comes after it",
                        k, w[0].2, w[0].0, w[0].1, w[1].2, w[1].0, w[1].1);
                }
            }
        }
    }
}
