//! Alpha compositing of the units' partial images over the [`Communicator`] (point-to-point
//! `send`/`recv` only, so it runs on the threads, sequential and MPI backends alike).
//!
//! Every unit holds a premultiplied partial image over its screen bounding box ([`Partial`]) and
//! knows every unit's bounding box and the visibility order (each unit computes them from the
//! same k-d tree and camera, by the same arithmetic), so senders and receivers agree on which
//! piece of which rectangle travels where without asking; each piece carries its rectangle and
//! the receiver checks it. Pieces travel as `u16` fixed point, raw or run-length encoded
//! (the `wire` module); compositing is in `f32` with `sortfirst_composite::over`.
//!
//! - **Direct send** ([`direct_send`]): the screen is cut into N horizontal strips, strip `t`
//!   owned by unit `t`. Every unit sends each owner the part of its partial inside its bounding
//!   box ∩ that strip (nothing where that is empty); the owner composites what it receives in
//!   visibility order. The N − 1 exchanges of a unit follow a round-robin tournament: in each
//!   round the units meet in disjoint pairs, the lower rank sending first, so blocking sends
//!   (MPI standard mode) cannot deadlock.
//! - **Binary swap** ([`binary_swap`]): in `log2 p` stages, partners swap halves of their
//!   current screen region (split across its longer side), each keeping one half and
//!   compositing the partner's half of it behind or in front of its own; only the part of a half
//!   inside the sender's (accumulated) bounding box travels. Partners must hold neighbouring
//!   runs of the visibility order: the k-d tree gives that, since at every stage a unit's
//!   group is one subtree, a convex region.
//!
//!   **Any N: fold to a power of two first.** With `p = 2^⌊log2 N⌋`, the tree's nodes at depth
//!   `log2 p` hold one or two units each ([`swap_groups`]); in each pair the second unit sends
//!   its whole partial to the first (its k-d sibling, so the two regions form a box and their
//!   composite is one run of the order) and then idles, and the `p` remaining units swap. We
//!   chose this "reduce to a power of two" over 2-3 swap (Yu et al. 2008) because it is the
//!   textbook baseline the paper argues against (§5.2.2: binary swap leaves units idle for
//!   non-powers of two), it needs no group sizes other than 2, and it moves each extra unit's
//!   pixels once; its cost, `N − p` idle units and one more message on `N − p` links, is what
//!   a fair comparison should show.
//!
//! Both end with each unit holding the composite of one part of the screen (a strip, or a
//! binary-swap region; nothing for a folded unit), which [`crate::frame`] gathers at rank 0.

use crate::error::SortLastError;
use crate::kd::swap_groups;
use crate::wire;
use rayon::prelude::*;

use sortfirst_comm::{Communicator, RoundTraffic};
use sortfirst_composite::{over, pair_exchange, Rect, Rgba};

/// Message tags: one per kind of transfer and per binary-swap stage, so that no transfer can
/// take another's message.
const TAG_DIRECT: u32 = 0x5310;
const TAG_FOLD: u32 = 0x5311;
const TAG_SWAP: u32 = 0x5320;

/// Premultiplied RGBA over a rectangle of the screen, row by row; transparent outside it.
#[derive(Clone, Debug, PartialEq)]
pub struct Partial {
    pub rect: Rect,
    pub pixels: Vec<Rgba>,
}

impl Partial {
    /// A transparent partial over `rect`.
    pub fn transparent(rect: Rect) -> Self {
        Self { rect, pixels: vec![[0.0; 4]; rect.area()] }
    }

    /// The pixel at screen position `(x, y)` (transparent outside the rectangle).
    pub fn get(&self, x: usize, y: usize) -> Rgba {
        if self.rect.contains(x, y) {
            self.pixels[(y - self.rect.y0) * self.rect.width + (x - self.rect.x0)]
        } else {
            [0.0; 4]
        }
    }

    /// The part inside `r`.
    pub fn crop(&self, r: Rect) -> Partial {
        let c = self.rect.intersect(&r);
        let mut pixels = Vec::with_capacity(c.area());
        for y in c.y0..c.y0 + c.height {
            let start = (y - self.rect.y0) * self.rect.width + (c.x0 - self.rect.x0);
            pixels.extend_from_slice(&self.pixels[start..start + c.width]);
        }
        Partial { rect: c, pixels }
    }

    /// Composites `back`, which lies inside this partial's rectangle, behind it.
    fn composite_behind(&mut self, back: &Partial) {
        if back.rect.is_empty() {
            return;
        }
        debug_assert_eq!(self.rect.intersect(&back.rect), back.rect, "a piece outside its destination");
        let (dx, dy, bw) = (back.rect.x0 - self.rect.x0, back.rect.y0 - self.rect.y0, back.rect.width);
        self.pixels.par_chunks_mut(self.rect.width).skip(dy).zip(back.pixels.par_chunks(bw)).for_each(|(dst, src)| {
            for (d, s) in dst[dx..dx + bw].iter_mut().zip(src) {
                *d = over(*d, *s);
            }
        });
    }
}

/// The partials `(visibility position, piece)`, composited front to back over `rect`, which
/// holds them all.
fn composite_in_order(rect: Rect, mut pieces: Vec<(usize, Partial)>) -> Partial {
    pieces.sort_by_key(|(pos, _)| *pos);
    let mut acc = Partial::transparent(rect);
    for (_, p) in &pieces {
        acc.composite_behind(p);
    }
    acc
}

/// What every unit knows of every unit before compositing.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    pub width: usize,
    pub height: usize,
    /// Each unit's screen bounding box, by rank: its partial is transparent outside.
    pub bboxes: Vec<Rect>,
    /// The ranks front to back.
    pub order: Vec<usize>,
}

impl Layout {
    /// Each rank's position in the visibility order.
    fn positions(&self) -> Vec<usize> {
        let mut pos = vec![0; self.order.len()];
        for (i, &u) in self.order.iter().enumerate() {
            pos[u] = i;
        }
        pos
    }

    fn check(&self, comm: &dyn Communicator, partial: &Partial) {
        debug_assert_eq!(self.bboxes.len(), comm.size(), "one bounding box per unit");
        debug_assert_eq!(self.order.len(), comm.size(), "every unit in the order");
        debug_assert_eq!(partial.rect, self.bboxes[comm.rank()], "the partial covers the unit's bounding box");
        debug_assert_eq!(partial.pixels.len(), partial.rect.area());
    }
}

/// A unit's share of the composited image, and what it sent and received per round.
#[derive(Clone, Debug, PartialEq)]
pub struct Composited {
    /// The composite of every unit's partial over the unit's part of the screen (transparent
    /// outside the rectangle; empty for a unit left with no part).
    pub piece: Partial,
    pub rounds: Vec<RoundTraffic>,
}

/// One round with `partner` ([`pair_exchange`]): sends `out` unless it is empty and receives
/// the piece of `expect` unless that is empty.
fn exchange(
    comm: &dyn Communicator,
    partner: usize,
    tag: u32,
    out: &Partial,
    expect: Rect,
    rle: bool,
) -> Result<(Option<Partial>, RoundTraffic), SortLastError> {
    let mut traffic = RoundTraffic::default();
    let payload = (!out.rect.is_empty()).then(|| wire::encode_partial(out.rect, &out.pixels, rle));
    let got = pair_exchange(comm, partner, tag, payload.as_deref(), !expect.is_empty())?;
    if let Some(p) = &payload {
        traffic.messages_sent += 1;
        traffic.bytes_sent += p.len() as u64;
    }
    let Some(payload) = got else {
        return Ok((None, traffic));
    };
    traffic.messages_received += 1;
    traffic.bytes_received += payload.len() as u64;
    let malformed = |why: String| SortLastError::Malformed { from: partner, what: "compositing piece", why };
    let h = wire::header(&payload).map_err(malformed)?;
    if h.rect != expect {
        return Err(malformed(format!("rectangle {:?}, expected {expect:?}", h.rect)));
    }
    let pixels = wire::decode_partial(&h).map_err(malformed)?;
    Ok((Some(Partial { rect: expect, pixels }), traffic))
}

/// The strip of rows that unit `unit` of `n` owns in direct send.
pub fn direct_send_tile(unit: usize, n: usize, width: usize, height: usize) -> Rect {
    let (y0, y1) = (unit * height / n, (unit + 1) * height / n);
    Rect::new(0, y0, width, y1 - y0).intersect(&Rect::full(width, height))
}

/// Rounds of a round-robin tournament among `n` units: `n − 1` for even `n`, `n` for odd.
fn tournament_rounds(n: usize) -> usize {
    if n < 2 {
        0
    } else {
        n - 1 + n % 2
    }
}

/// `rank`'s partner in round `round` of the tournament (the circle method: with `m = n` rounded
/// up to even, unit `m − 1` meets `round`, and every other unit `i` meets `2·round − i` mod
/// `m − 1`); `None` when it meets the dummy unit `n` of an odd `n`, i.e. sits the round out.
fn tournament_partner(rank: usize, round: usize, n: usize) -> Option<usize> {
    let m = n + n % 2;
    let q = if rank == m - 1 {
        round
    } else if rank == round {
        m - 1
    } else {
        (2 * round + (m - 1) - rank) % (m - 1)
    };
    (q < n).then_some(q)
}

/// Direct send (see the module docs): returns this unit's strip, composited.
pub fn direct_send(
    comm: &dyn Communicator,
    layout: &Layout,
    partial: Partial,
    rle: bool,
) -> Result<Composited, SortLastError> {
    layout.check(comm, &partial);
    let (n, me) = (comm.size(), comm.rank());
    let (w, h) = (layout.width, layout.height);
    let pos = layout.positions();
    let my_tile = direct_send_tile(me, n, w, h);
    let mut pieces = vec![(pos[me], partial.crop(my_tile))];
    let mut rounds = Vec::new();
    for round in 0..tournament_rounds(n) {
        let Some(q) = tournament_partner(me, round, n) else { continue };
        let out = partial.crop(direct_send_tile(q, n, w, h));
        let (got, traffic) = exchange(comm, q, TAG_DIRECT, &out, layout.bboxes[q].intersect(&my_tile), rle)?;
        rounds.push(traffic);
        pieces.extend(got.map(|p| (pos[q], p)));
    }
    let rect = pieces.iter().fold(Rect::default(), |r, (_, p)| r.bounding(&p.rect));
    Ok(Composited { piece: composite_in_order(rect, pieces), rounds })
}

/// Binary swap with folding to a power of two (see the module docs): returns this unit's part
/// of the screen, composited (nothing for a folded unit).
pub fn binary_swap(
    comm: &dyn Communicator,
    layout: &Layout,
    partial: Partial,
    rle: bool,
) -> Result<Composited, SortLastError> {
    layout.check(comm, &partial);
    let me = comm.rank();
    let groups = swap_groups(comm.size());
    let pos = layout.positions();
    let v = groups.iter().position(|g| g.contains(&me)).expect("the groups hold every rank");
    let mut rounds = Vec::new();

    // Fold the second unit of a pair into the first.
    let group = groups[v].clone();
    let mut held = if group.len() == 2 {
        let (keeper, extra) = (group.start, group.start + 1);
        if me == extra {
            let (_, traffic) = exchange(comm, keeper, TAG_FOLD, &partial, Rect::default(), rle)?;
            rounds.push(traffic);
            return Ok(Composited { piece: Partial::transparent(Rect::default()), rounds });
        }
        let nothing = Partial::transparent(Rect::default());
        let (got, traffic) = exchange(comm, extra, TAG_FOLD, &nothing, layout.bboxes[extra], rle)?;
        rounds.push(traffic);
        let rect = partial.rect.bounding(&layout.bboxes[extra]);
        let mut pieces = vec![(pos[keeper], partial)];
        pieces.extend(got.map(|p| (pos[extra], p)));
        composite_in_order(rect, pieces)
    } else {
        partial
    };

    let plan = SwapPlan::new(layout, &groups);
    for stage in 0..plan.stages() {
        let w = v ^ (1 << stage);
        let (mine, theirs) = halves(plan.region[stage][v], v, w);
        debug_assert_eq!(held.rect, plan.held[stage][v]);
        let out = held.crop(theirs);
        let expect = plan.held[stage][w].intersect(&mine);
        let (got, traffic) = exchange(comm, groups[w].start, TAG_SWAP + stage as u32, &out, expect, rle)?;
        rounds.push(traffic);
        // The two groups are each one run of the order; their first units place them.
        let first = |x: usize| pos[groups[x >> stage << stage].start];
        let mut pieces = vec![(first(v), held.crop(mine))];
        pieces.extend(got.map(|p| (first(w), p)));
        held = composite_in_order(plan.held[stage + 1][v], pieces);
    }
    Ok(Composited { piece: held, rounds })
}

/// The halves of `r` for partners `v` and `w` (`(v's, w's)`): across the longer side, the lower
/// virtual rank taking the top or left half.
fn halves(r: Rect, v: usize, w: usize) -> (Rect, Rect) {
    let (first, second) = if r.width >= r.height {
        let half = r.width / 2;
        (Rect::new(r.x0, r.y0, half, r.height), Rect::new(r.x0 + half, r.y0, r.width - half, r.height))
    } else {
        let half = r.height / 2;
        (Rect::new(r.x0, r.y0, r.width, half), Rect::new(r.x0, r.y0 + half, r.width, r.height - half))
    };
    let (first, second) = (first.intersect(&r), second.intersect(&r));
    if v < w {
        (first, second)
    } else {
        (second, first)
    }
}

/// Every virtual unit's screen region and the rectangle its data cover, before each stage of
/// binary swap (and after the last): what each unit computes alike for itself and its partners,
/// so both ends of a transfer know its rectangle.
struct SwapPlan {
    /// `[stage][virtual unit]`.
    region: Vec<Vec<Rect>>,
    held: Vec<Vec<Rect>>,
}

impl SwapPlan {
    fn new(layout: &Layout, groups: &[std::ops::Range<usize>]) -> Self {
        let p = groups.len();
        let mut region = vec![vec![Rect::full(layout.width, layout.height); p]];
        let mut held: Vec<Vec<Rect>> = vec![groups
            .iter()
            .map(|g| g.clone().fold(Rect::default(), |r, u| r.bounding(&layout.bboxes[u])))
            .collect()];
        for stage in 0..p.trailing_zeros() as usize {
            let partner = |v: usize| v ^ (1 << stage);
            let next_region: Vec<Rect> = (0..p).map(|v| halves(region[stage][v], v, partner(v)).0).collect();
            let next_held = (0..p)
                .map(|v| {
                    let mine = next_region[v];
                    held[stage][v].intersect(&mine).bounding(&held[stage][partner(v)].intersect(&mine))
                })
                .collect();
            region.push(next_region);
            held.push(next_held);
        }
        Self { region, held }
    }

    fn stages(&self) -> usize {
        self.region.len() - 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sortfirst_comm::{run_sequential, run_threads};

    #[test]
    fn tournament_meets_every_pair_once() {
        for n in 1..24 {
            let mut met = vec![vec![0; n]; n];
            for round in 0..tournament_rounds(n) {
                for (u, row) in met.iter_mut().enumerate() {
                    if let Some(q) = tournament_partner(u, round, n) {
                        assert_ne!(q, u);
                        assert_eq!(tournament_partner(q, round, n), Some(u), "n={n} round {round}");
                        row[q] += 1;
                    }
                }
            }
            for (u, row) in met.iter().enumerate() {
                for (q, &times) in row.iter().enumerate() {
                    assert_eq!(times, usize::from(u != q), "n={n}: {u} met {q} {times} times");
                }
            }
        }
    }

    #[test]
    fn halves_split_the_region() {
        let r = Rect::new(3, 4, 7, 5);
        let (a, b) = halves(r, 0, 1);
        assert_eq!((a, b), (Rect::new(3, 4, 3, 5), Rect::new(6, 4, 4, 5)));
        assert_eq!(halves(r, 1, 0), (b, a));
        let (a, b) = halves(Rect::new(0, 0, 1, 1), 0, 1);
        assert!(a.is_empty() && b == Rect::new(0, 0, 1, 1));
    }

    /// A deterministic partial for `unit`: a rectangle somewhere on a `w` × `h` screen with
    /// pixels of all kinds, transparent ones included.
    fn synthetic(unit: usize, w: usize, h: usize) -> Partial {
        let mut s = (unit as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let mut next = move |m: usize| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s % m as u64) as usize
        };
        if unit % 5 == 4 {
            return Partial::transparent(Rect::default());
        }
        let (x0, y0) = (next(w), next(h));
        let rect = Rect::new(x0, y0, 1 + next(w - x0), 1 + next(h - y0));
        let pixels = (0..rect.area())
            .map(|_| {
                if next(4) == 0 {
                    [0.0; 4]
                } else {
                    let a = next(1000) as f32 / 999.0;
                    [0.9 * a, next(100) as f32 / 99.0 * a, 0.3 * a, a]
                }
            })
            .collect();
        Partial { rect, pixels }
    }

    /// Direct send and binary swap agree with compositing everything on one unit, for any
    /// unit count, order and encoding, on both in-process backends.
    #[test]
    fn both_methods_equal_compositing_in_one_place() {
        let (w, h) = (37, 23);
        for n in [1, 2, 3, 4, 5, 6, 7, 8, 11] {
            let partials: Vec<Partial> = (0..n).map(|u| synthetic(u, w, h)).collect();
            // Units in a scrambled order, except that binary swap needs each subtree's units
            // together: reverse some of the tree's sides.
            let mut order: Vec<usize> = (0..n).collect();
            let groups = swap_groups(n);
            if n > 1 {
                let half = groups[groups.len() / 2].start;
                order.rotate_left(half);
                order[..n - half].reverse();
            }
            let layout = Layout { width: w, height: h, bboxes: partials.iter().map(|p| p.rect).collect(), order };
            let mut want = Partial::transparent(Rect::full(w, h));
            for &u in &layout.order {
                want.composite_behind(&partials[u]);
            }
            for rle in [false, true] {
                for binary in [false, true] {
                    let unit = |comm: &dyn Communicator| {
                        let mine = partials[comm.rank()].clone();
                        if binary {
                            binary_swap(comm, &layout, mine, rle)
                        } else {
                            direct_send(comm, &layout, mine, rle)
                        }
                    };
                    for outcomes in [run_threads(n, unit), run_sequential(n, unit)] {
                        let mut covered = vec![0; w * h];
                        for o in outcomes {
                            let done = o.result.unwrap();
                            let r = done.piece.rect;
                            for y in r.y0..r.y0 + r.height {
                                for x in r.x0..r.x0 + r.width {
                                    covered[y * w + x] += 1;
                                    let (g, e) = (done.piece.get(x, y), want.get(x, y));
                                    for c in 0..4 {
                                        assert!(
                                            (g[c] - e[c]).abs() < 1e-3,
                                            "n={n} binary={binary} rle={rle} ({x},{y}): {g:?} vs {e:?}"
                                        );
                                    }
                                }
                            }
                        }
                        for (i, &c) in covered.iter().enumerate() {
                            assert!(c <= 1, "pixel {i} composited by {c} units");
                            if c == 0 {
                                assert_eq!(want.pixels[i], [0.0; 4], "pixel {i} with content composited by no unit");
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_wrong_rectangle_is_reported_with_its_sender() {
        let (w, h) = (8, 8);
        let layout =
            Layout { width: w, height: h, bboxes: vec![Rect::full(w, h), Rect::full(w, h)], order: vec![0, 1] };
        let outcomes = run_threads(2, |comm: &dyn Communicator| {
            if comm.rank() == 1 {
                // Unit 1 sends unit 0 a piece of the wrong rectangle.
                let bad = wire::encode_partial(Rect::new(0, 0, 2, 2), &[[0.0; 4]; 4], false);
                comm.send(0, TAG_DIRECT, &bad)?;
                return Ok(None);
            }
            direct_send(comm, &layout, Partial::transparent(Rect::full(w, h)), false).map(Some)
        });
        let e = outcomes.into_iter().next().unwrap().result.unwrap_err().to_string();
        assert!(e.contains("unit 1") && e.contains("rectangle"), "{e}");
    }
}
