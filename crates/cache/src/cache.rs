//! [`BrickCache`]: one render unit's resident bricks, kept inside a byte [`Budget`] by a
//! [`Policy`], loaded on background threads (§4.2).
//!
//! # A frame
//!
//! [`BrickCache::begin_frame`] takes the frame's [`FrameRequest`]: the bricks the unit's
//! frustum needs, already culled for the transfer function (culled bricks are never requested
//! and, not being candidates, never precached, so never loaded), in the order the renderer
//! will use them (front to back). The cache issues their loads at once, in that order, while
//! the budget allows, and then the proximity policy's precaches; the loads run in the
//! background while the caller takes the bricks from the returned [`Frame`]:
//!
//! - [`Frame::next_group`]: the next *group*: the longest run of requested bricks, in request
//!   order, that the budget can hold at once, all resident. Taking a group releases the one
//!   before. When the frame's bricks fit in the budget (the usual case) there is one group.
//! - [`Frame::next_batch`]: releases the bricks served before and returns the next brick once
//!   resident and every following one already resident: rendering overlaps the loads still
//!   running (a renderer that carries its rays between passes).
//! - [`Frame::next_ready`]: the next single brick in request order, as soon as it is resident;
//!   it stays in use until [`Frame::release`]. For a renderer that draws brick by brick, as
//!   the paper's slice-based renderer does.
//!
//! Every requested brick is served exactly once, with the loader's value, in request order.
//! A brick in use (served and not released, or issued and not yet served) is never evicted.
//!
//! # Streaming
//!
//! When the requested bricks together exceed the budget ([`FrameStats::streamed`]) they come
//! in several groups; each later group's bricks are loaded into the room the released earlier
//! groups leave. The picture is still exact if the renderer renders the groups in order and
//! carries each ray's state (accumulated colour and opacity, and its sample index) from one
//! group to the next: groups are consecutive runs of a front-to-back brick order, so along
//! every ray all the bricks of group `k` come before those of group `k + 1`, and
//! front-to-back compositing of the groups one after the other performs the very same
//! operations, in the same order, as compositing all bricks at once. A renderer that only
//! walks the bricks it has must treat bricks of *later* groups as "not yet" (stop the ray
//! there, to resume) rather than as empty, and bricks of earlier groups as done.
//!
//! # Memory
//!
//! A load reserves its bytes before it starts, evicting first if need be; so the bytes
//! resident plus those being loaded never exceed the budget, background loads included.
//! Values are `Arc`s: the renderer must drop its clones of a brick when it releases it (or
//! takes the next group), or the memory outlives the cache's accounting.

use crate::budget::{Budget, Ledger};
use crate::cone::{BrickLayout, ViewBound};
use crate::loader::{Done, Failure, Loader, Pool, Priority};
use crate::policy::{sort_for_eviction, sort_for_precache, Evictable, Policy};
use crate::stats::FrameStats;
use std::sync::Arc;
use std::time::Instant;
use thiserror::Error;

/// Background loader threads unless told otherwise.
pub const DEFAULT_THREADS: usize = 2;

const NONE: usize = usize::MAX;

/// How a cache is set up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CacheConfig {
    pub budget: Budget,
    pub policy: Policy,
    /// Background loader threads; 0 loads synchronously, on the caller's thread, which makes
    /// every statistic but the durations reproducible.
    pub threads: usize,
}

impl CacheConfig {
    /// [`DEFAULT_THREADS`] background threads.
    pub fn new(budget: Budget, policy: Policy) -> Self {
        CacheConfig { budget, policy, threads: DEFAULT_THREADS }
    }

    pub fn with_threads(self, threads: usize) -> Self {
        CacheConfig { threads, ..self }
    }
}

/// What one frame of one unit needs.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameRequest {
    /// The bricks the unit's frustum intersects, culled for the transfer function, in the
    /// order the renderer uses them (front to back). Repeats are ignored.
    pub bricks: Vec<usize>,
    /// The unit's frustum as a cone (or cylinder): the proximity policy ranks by it. Without
    /// it nothing is precached and eviction falls back to LRU order.
    pub bound: Option<ViewBound>,
    /// The bricks that may be precached: every brick *not* culled for the transfer function.
    /// `None`: all bricks. Bricks outside it rank as infinitely far (evicted first).
    pub candidates: Option<Vec<usize>>,
    /// Precache nothing after this request: it is not the frame's last (a unit that requests its
    /// bricks chunk by chunk, culling occluded ones in between, precaches after the last chunk).
    pub skip_precache: bool,
    /// Bricks to load in the background once the requested ones are issued, in this order,
    /// beyond the policy's precache limit but within the budget (evicting only bricks farther
    /// from the bound): what a unit that shows what it holds lacked this frame, for the next.
    pub ahead: Vec<usize>,
}

impl FrameRequest {
    pub fn new(bricks: Vec<usize>) -> Self {
        FrameRequest { bricks, bound: None, candidates: None, skip_precache: false, ahead: Vec::new() }
    }

    pub fn with_ahead(self, ahead: Vec<usize>) -> Self {
        FrameRequest { ahead, ..self }
    }

    pub fn with_bound(self, bound: impl Into<ViewBound>) -> Self {
        FrameRequest { bound: Some(bound.into()), ..self }
    }

    pub fn with_candidates(self, candidates: Vec<usize>) -> Self {
        FrameRequest { candidates: Some(candidates), ..self }
    }

    pub fn without_precache(self) -> Self {
        FrameRequest { skip_precache: true, ..self }
    }
}

/// A requested brick handed to the renderer.
#[derive(Debug)]
pub struct ServedBrick<V> {
    pub brick: usize,
    pub value: Arc<V>,
}

impl<V> Clone for ServedBrick<V> {
    fn clone(&self) -> Self {
        ServedBrick { brick: self.brick, value: Arc::clone(&self.value) }
    }
}

/// Why the cache could not serve a frame.
#[derive(Debug, Error)]
pub enum CacheError<E: std::error::Error + 'static> {
    #[error("loading brick {brick} failed: {source}")]
    Load {
        brick: usize,
        #[source]
        source: E,
    },
    #[error("loading brick {brick} panicked: {message}")]
    LoaderPanicked { brick: usize, message: String },
    #[error("brick {brick} takes {bytes} bytes, more than the whole cache budget of {budget} bytes")]
    BrickTooLarge { brick: usize, bytes: usize, budget: usize },
    #[error("brick index {brick} is out of range: the layout has {bricks} bricks")]
    UnknownBrick { brick: usize, bricks: usize },
    #[error(
        "brick {brick} ({bytes} bytes) cannot be loaded: {held} of the budget's {budget} bytes are held by bricks \
         served and not released"
    )]
    Stalled { brick: usize, bytes: usize, held: usize, budget: usize },
    #[error("the frame was abandoned after a brick failed to load")]
    FrameAborted,
    #[error("the background loader threads are gone")]
    WorkerLost,
}

enum State<V> {
    Absent,
    Loading { precache: bool },
    Resident(Arc<V>),
}

struct Entry<V> {
    state: State<V>,
    last_used: u64,
}

/// Why room is made: the demand load of the brick being issued, or a precache of a brick at
/// this proximity distance (which only evicts bricks strictly farther, and none requested).
#[derive(Clone, Copy)]
enum Room {
    Demand,
    Precache(f32),
}

struct FrameState<E: std::error::Error + 'static> {
    active: bool,
    /// The distinct requested bricks, in request order.
    order: Vec<usize>,
    /// Positions `< issued` are issued (pinned until released), `< cursor` served.
    issued: usize,
    cursor: usize,
    has_bound: bool,
    skip_precache: bool,
    candidates: Vec<usize>,
    ahead: Vec<usize>,
    precache_done: bool,
    aborted: bool,
    pending: Option<CacheError<E>>,
    stats: FrameStats,
}

/// One render unit's brick cache. See the [module documentation](crate::cache) for a frame's course.
pub struct BrickCache<V: Send + Sync + 'static, L: Loader<V>> {
    policy: Policy,
    threads: usize,
    layout: BrickLayout,
    sizes: Vec<usize>,
    ledger: Ledger,
    entries: Vec<Entry<V>>,
    pool: Pool<V, L>,
    in_flight: usize,
    tick: u64,
    /// Per brick: its position in this frame's order, or `NONE`.
    pos: Vec<usize>,
    pinned: Vec<bool>,
    /// Requested this frame, resident when the frame began, evicted before its turn.
    soft_evicted: Vec<bool>,
    /// Proximity keys this frame (`+∞` for non-candidates).
    dist: Vec<f32>,
    frame: FrameState<L::Error>,
}

impl<V: Send + Sync + 'static, L: Loader<V>> BrickCache<V, L> {
    /// A cache of `layout.len()` bricks; asks `loader` for every brick's size once.
    pub fn new(loader: L, layout: BrickLayout, config: CacheConfig) -> Self {
        let n = layout.len();
        let sizes = (0..n).map(|b| loader.bytes(b)).collect();
        let loader = Arc::new(loader);
        BrickCache {
            policy: config.policy,
            threads: config.threads,
            layout,
            sizes,
            ledger: Ledger::new(config.budget),
            entries: (0..n).map(|_| Entry { state: State::Absent, last_used: 0 }).collect(),
            pool: Pool::new(loader, config.threads),
            in_flight: 0,
            tick: 0,
            pos: vec![NONE; n],
            pinned: vec![false; n],
            soft_evicted: vec![false; n],
            dist: vec![f32::INFINITY; n],
            frame: FrameState {
                active: false,
                order: Vec::new(),
                issued: 0,
                cursor: 0,
                has_bound: false,
                skip_precache: false,
                candidates: Vec::new(),
                ahead: Vec::new(),
                precache_done: false,
                aborted: false,
                pending: None,
                stats: FrameStats::default(),
            },
        }
    }

    /// The number of bricks.
    pub fn len(&self) -> usize {
        self.sizes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.sizes.is_empty()
    }

    pub fn policy(&self) -> Policy {
        self.policy
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    pub fn layout(&self) -> &BrickLayout {
        &self.layout
    }

    pub fn budget(&self) -> usize {
        self.ledger.budget()
    }

    /// The bytes `brick` takes, as the loader said.
    pub fn brick_bytes(&self, brick: usize) -> usize {
        self.sizes[brick]
    }

    /// Bytes of resident values.
    pub fn resident_bytes(&self) -> usize {
        self.ledger.resident()
    }

    /// Resident bytes plus those reserved by loads in flight; never more than the budget.
    pub fn committed_bytes(&self) -> usize {
        self.ledger.committed()
    }

    /// The most bytes ever committed at once.
    pub fn high_water_bytes(&self) -> usize {
        self.ledger.peak()
    }

    pub fn is_resident(&self, brick: usize) -> bool {
        matches!(self.entries[brick].state, State::Resident(_))
    }

    pub fn is_loading(&self, brick: usize) -> bool {
        matches!(self.entries[brick].state, State::Loading { .. })
    }

    /// The value of `brick` if it is resident (a look, not a use: the policy does not see it).
    pub fn resident(&self, brick: usize) -> Option<&V> {
        match &self.entries[brick].state {
            State::Resident(v) => Some(v),
            _ => None,
        }
    }

    /// The resident bricks, ascending.
    pub fn resident_bricks(&self) -> Vec<usize> {
        (0..self.len()).filter(|&b| self.is_resident(b)).collect()
    }

    /// Starts a frame: checks the request, collects finished background loads, issues the
    /// requested bricks' loads in request order (as far as the budget allows) and then the
    /// precaches. Loader errors surface from the [`Frame`]'s methods.
    pub fn begin_frame(&mut self, request: &FrameRequest) -> Result<Frame<'_, V, L>, CacheError<L::Error>> {
        let n = self.len();
        let budget = self.budget();
        for &brick in &request.bricks {
            if brick >= n {
                return Err(CacheError::UnknownBrick { brick, bricks: n });
            }
            if self.sizes[brick] > budget {
                return Err(CacheError::BrickTooLarge { brick, bytes: self.sizes[brick], budget });
            }
        }
        if let Some(&brick) = request.candidates.iter().flatten().chain(&request.ahead).find(|&&b| b >= n) {
            return Err(CacheError::UnknownBrick { brick, bricks: n });
        }
        // A frame whose handle was leaked (`mem::forget`) is ended here.
        self.end_frame();

        let f = &mut self.frame;
        f.active = true;
        f.order.clear();
        f.issued = 0;
        f.cursor = 0;
        f.precache_done = false;
        f.aborted = false;
        f.pending = None;
        f.stats = FrameStats::default();
        f.has_bound = false;
        f.skip_precache = request.skip_precache;
        f.candidates.clear();
        f.ahead.clone_from(&request.ahead);
        for &b in &request.bricks {
            if self.pos[b] == NONE {
                self.pos[b] = f.order.len();
                f.order.push(b);
            }
        }
        let total: u128 = f.order.iter().map(|&b| self.sizes[b] as u128).sum();
        f.stats.requested = f.order.len();
        f.stats.streamed = total > budget as u128;
        if self.policy.uses_distance() {
            self.dist.fill(f32::INFINITY);
            if let Some(bound) = &request.bound {
                f.has_bound = true;
                match &request.candidates {
                    Some(c) => f.candidates.extend_from_slice(c),
                    None => f.candidates.extend(0..n),
                }
                for &b in f.candidates.iter().chain(&f.order).chain(&f.ahead) {
                    self.dist[b] = self.layout.distance(bound, b);
                }
            }
        }
        self.ledger.begin_frame();
        let started = self.collect_ready().and_then(|()| self.issue());
        if let Err(e) = started {
            self.frame.pending = Some(e);
        }
        Ok(Frame { cache: self, finished: false })
    }

    /// Serves a whole frame group by group: `render` is called once per group, in order (one
    /// group unless the frame streams); each group is released when `render` returns.
    pub fn run_frame<F>(&mut self, request: &FrameRequest, mut render: F) -> Result<FrameStats, CacheError<L::Error>>
    where
        F: FnMut(&[ServedBrick<V>]),
    {
        let mut frame = self.begin_frame(request)?;
        while let Some(group) = frame.next_group()? {
            render(&group);
        }
        Ok(frame.finish())
    }

    // ---- frame internals ----

    fn check_frame(&mut self) -> Result<(), CacheError<L::Error>> {
        if let Some(e) = self.frame.pending.take() {
            return Err(e);
        }
        if self.frame.aborted {
            return Err(CacheError::FrameAborted);
        }
        Ok(())
    }

    /// Issues requested bricks in order while they fit, then (once all are issued) the
    /// precaches.
    fn issue(&mut self) -> Result<(), CacheError<L::Error>> {
        if self.frame.aborted {
            return Ok(());
        }
        while self.frame.issued < self.frame.order.len() {
            let b = self.frame.order[self.frame.issued];
            match self.entries[b].state {
                State::Resident(_) => self.frame.stats.hits += 1,
                State::Loading { .. } => {
                    self.frame.stats.hits += 1;
                    self.pool.promote(b);
                }
                State::Absent => {
                    if !self.make_room(self.sizes[b], Room::Demand) {
                        return Ok(());
                    }
                    self.frame.stats.misses += 1;
                    if self.soft_evicted[b] {
                        self.frame.stats.reloaded += 1;
                    }
                    self.pinned[b] = true;
                    self.frame.issued += 1;
                    self.start_load(b, Priority::Demand)?;
                    continue;
                }
            }
            self.pinned[b] = true;
            self.frame.issued += 1;
        }
        if !self.frame.precache_done {
            self.frame.precache_done = true;
            self.precache()?;
        }
        Ok(())
    }

    fn start_load(&mut self, b: usize, priority: Priority) -> Result<(), CacheError<L::Error>> {
        let reserved = self.ledger.reserve(self.sizes[b]);
        assert!(reserved, "internal: loading brick {b} without room");
        self.entries[b].state = State::Loading { precache: priority == Priority::Precache };
        self.in_flight += 1;
        match self.pool.submit(b, priority) {
            Some(done) => {
                self.frame.stats.waited += done.elapsed;
                self.handle(done)
            }
            None => Ok(()),
        }
    }

    /// Frees `bytes` of budget by evicting, in the policy's order, if that can free enough;
    /// true if `bytes` fit now.
    fn make_room(&mut self, bytes: usize, room: Room) -> bool {
        if self.ledger.free() >= bytes {
            return true;
        }
        let issued = self.frame.issued;
        let (mut first, mut last) = (Vec::new(), Vec::new());
        for (b, e) in self.entries.iter().enumerate() {
            if !matches!(e.state, State::Resident(_)) || self.pinned[b] {
                continue;
            }
            let item = Evictable { brick: b, bytes: self.sizes[b], dist: self.dist[b], last_used: e.last_used };
            let requested = self.pos[b] != NONE;
            match room {
                // Requested this frame and not yet issued: needed later in this frame, so
                // evicted only when nothing else frees enough, latest-needed first.
                Room::Demand if requested && self.pos[b] >= issued => last.push(item),
                Room::Demand => first.push(item),
                Room::Precache(d) if !requested && item.dist > d => first.push(item),
                Room::Precache(_) => {}
            }
        }
        let evictable: usize = first.iter().chain(&last).map(|e| e.bytes).sum();
        if self.ledger.free() + evictable < bytes {
            if matches!(room, Room::Precache(_)) {
                return false;
            }
            // Queued, unstarted precaches give their reservations back if that suffices.
            let queued = self.pool.queued_precaches();
            let cancellable: usize = queued.iter().map(|&b| self.sizes[b]).sum();
            if self.ledger.free() + evictable + cancellable < bytes {
                return false;
            }
            for &b in queued.iter().rev() {
                if self.ledger.free() + evictable >= bytes {
                    break;
                }
                if self.pool.cancel_precache(b) {
                    self.ledger.cancel(self.sizes[b]);
                    self.entries[b].state = State::Absent;
                    self.in_flight -= 1;
                }
            }
            if self.ledger.free() + evictable < bytes {
                return false;
            }
        }
        sort_for_eviction(self.policy, &mut first);
        last.sort_by(|a, b| self.pos[b.brick].cmp(&self.pos[a.brick]));
        // A frame that streams evicts a sixteenth of the budget at a time among the bricks it
        // no longer needs: every eviction scans all bricks, and a streamed frame would
        // otherwise scan once per brick it loads.
        let streaming = matches!(room, Room::Demand) && self.frame.stats.streamed;
        let target = if streaming { bytes.max(self.budget() / 16) } else { bytes };
        for item in first {
            if self.ledger.free() >= target {
                break;
            }
            self.evict(item.brick);
        }
        for item in last {
            if self.ledger.free() >= bytes {
                break;
            }
            self.evict(item.brick);
        }
        debug_assert!(self.ledger.free() >= bytes);
        true
    }

    fn evict(&mut self, b: usize) {
        debug_assert!(!self.pinned[b]);
        self.entries[b].state = State::Absent;
        self.ledger.evict(self.sizes[b]);
        self.frame.stats.evictions += 1;
        if self.pos[b] != NONE && self.pos[b] >= self.frame.issued {
            self.soft_evicted[b] = true;
        }
    }

    /// The proximity policy's loads ahead: the nearest candidates neither requested nor
    /// resident nor loading, at most the policy's limit, each only if it fits after evicting
    /// bricks farther than itself.
    fn precache(&mut self) -> Result<(), CacheError<L::Error>> {
        if self.frame.skip_precache {
            return Ok(());
        }
        for i in 0..self.frame.ahead.len() {
            let b = self.frame.ahead[i];
            if self.pos[b] != NONE || !matches!(self.entries[b].state, State::Absent) || self.sizes[b] > self.budget() {
                continue;
            }
            if self.make_room(self.sizes[b], Room::Precache(self.dist[b])) {
                self.start_load(b, Priority::Precache)?;
            }
        }
        let limit = self.policy.precache_limit();
        if limit == 0 || !self.frame.has_bound {
            return Ok(());
        }
        let mut candidates: Vec<(usize, f32)> = self
            .frame
            .candidates
            .iter()
            .filter(|&&b| self.pos[b] == NONE && matches!(self.entries[b].state, State::Absent))
            .map(|&b| (b, self.dist[b]))
            .collect();
        sort_for_precache(&mut candidates);
        candidates.dedup_by_key(|c| c.0);
        let mut started = 0;
        for (b, d) in candidates {
            if started == limit {
                break;
            }
            if !self.make_room(self.sizes[b], Room::Precache(d)) {
                continue;
            }
            started += 1;
            self.start_load(b, Priority::Precache)?;
        }
        Ok(())
    }

    fn handle(&mut self, done: Done<V, L::Error>) -> Result<(), CacheError<L::Error>> {
        let b = done.brick;
        self.in_flight -= 1;
        self.frame.stats.load_time += done.elapsed;
        let State::Loading { precache } = self.entries[b].state else {
            panic!("internal: a load finished for brick {b}, which was not loading");
        };
        match done.result {
            Ok(value) => {
                self.ledger.commit(self.sizes[b]);
                self.entries[b].state = State::Resident(value);
                self.tick += 1;
                self.entries[b].last_used = self.tick;
                self.frame.stats.bytes_loaded += self.sizes[b];
                if precache {
                    self.frame.stats.precached += 1;
                }
                Ok(())
            }
            Err(failure) => {
                self.ledger.cancel(self.sizes[b]);
                self.entries[b].state = State::Absent;
                if self.frame.active && self.pinned[b] {
                    self.frame.aborted = true;
                    return Err(match failure {
                        Failure::Error(source) => CacheError::Load { brick: b, source },
                        Failure::Panicked(message) => CacheError::LoaderPanicked { brick: b, message },
                    });
                }
                self.frame.stats.precache_failures += 1;
                Ok(())
            }
        }
    }

    fn collect_ready(&mut self) -> Result<(), CacheError<L::Error>> {
        while let Some(done) = self.pool.try_recv() {
            self.handle(done)?;
        }
        Ok(())
    }

    fn wait_one(&mut self) -> Result<(), CacheError<L::Error>> {
        debug_assert!(self.in_flight > 0);
        let start = Instant::now();
        let done = self.pool.recv().ok_or(CacheError::WorkerLost)?;
        self.frame.stats.waited += start.elapsed();
        self.handle(done)
    }

    fn serve(&mut self) -> ServedBrick<V> {
        let b = self.frame.order[self.frame.cursor];
        let State::Resident(value) = &self.entries[b].state else { unreachable!("serving a brick not resident") };
        let value = Arc::clone(value);
        self.frame.cursor += 1;
        self.frame.stats.served += 1;
        self.tick += 1;
        self.entries[b].last_used = self.tick;
        ServedBrick { brick: b, value }
    }

    fn stalled(&self) -> CacheError<L::Error> {
        let brick = self.frame.order[self.frame.cursor];
        let held = (0..self.len()).filter(|&b| self.pinned[b]).map(|b| self.sizes[b]).sum();
        CacheError::Stalled { brick, bytes: self.sizes[brick], held, budget: self.budget() }
    }

    fn next_ready(&mut self) -> Result<Option<ServedBrick<V>>, CacheError<L::Error>> {
        self.check_frame()?;
        if self.frame.cursor == self.frame.order.len() {
            return Ok(None);
        }
        loop {
            self.collect_ready()?;
            self.issue()?;
            let b = self.frame.order[self.frame.cursor];
            if self.frame.cursor < self.frame.issued {
                if self.is_resident(b) {
                    return Ok(Some(self.serve()));
                }
                self.wait_one()?;
            } else if self.in_flight > 0 {
                // Room is held by loads of bricks not in use; wait for them to land.
                self.wait_one()?;
            } else {
                return Err(self.stalled());
            }
        }
    }

    fn loading_in_group(&self) -> usize {
        let f = &self.frame;
        f.order[f.cursor..f.issued].iter().filter(|&&b| self.is_loading(b)).count()
    }

    fn next_group(&mut self) -> Result<Option<Vec<ServedBrick<V>>>, CacheError<L::Error>> {
        self.check_frame()?;
        self.release_served();
        if self.frame.cursor == self.frame.order.len() {
            return Ok(None);
        }
        // Extend the group as far as the budget allows: wait for loads not in use (they hold
        // room that eviction can take once they land), never for releases.
        loop {
            self.collect_ready()?;
            self.issue()?;
            if self.frame.issued == self.frame.order.len() || self.in_flight == self.loading_in_group() {
                break;
            }
            self.wait_one()?;
        }
        if self.frame.issued == self.frame.cursor {
            return Err(self.stalled());
        }
        while self.loading_in_group() > 0 {
            self.wait_one()?;
        }
        let end = self.frame.issued;
        let mut group = Vec::with_capacity(end - self.frame.cursor);
        while self.frame.cursor < end {
            group.push(self.serve());
        }
        self.frame.stats.groups += 1;
        Ok(Some(group))
    }

    fn next_batch(&mut self, min: usize) -> Result<Option<Vec<ServedBrick<V>>>, CacheError<L::Error>> {
        self.check_frame()?;
        self.release_served();
        let Some(first) = self.next_ready()? else { return Ok(None) };
        let mut batch = vec![first];
        loop {
            self.collect_ready()?;
            self.issue()?;
            while self.frame.cursor < self.frame.issued && self.is_resident(self.frame.order[self.frame.cursor]) {
                batch.push(self.serve());
            }
            // Wait for more only while the next brick is on its way (issued, loading).
            let f = &self.frame;
            if batch.len() >= min || f.cursor == f.issued || !self.is_loading(f.order[f.cursor]) {
                break;
            }
            self.wait_one()?;
        }
        self.frame.stats.groups += 1;
        Ok(Some(batch))
    }

    fn release(&mut self, brick: usize) -> bool {
        let served = brick < self.len() && self.pos[brick] != NONE && self.pos[brick] < self.frame.cursor;
        let was = served && self.pinned[brick];
        if served {
            self.pinned[brick] = false;
        }
        was
    }

    fn release_served(&mut self) {
        for &b in &self.frame.order[..self.frame.cursor] {
            self.pinned[b] = false;
        }
    }

    fn end_frame(&mut self) -> FrameStats {
        if !self.frame.active {
            return self.frame.stats.clone();
        }
        for &b in &self.frame.order {
            self.pinned[b] = false;
            self.soft_evicted[b] = false;
            self.pos[b] = NONE;
        }
        self.frame.active = false;
        // Nothing is pinned now, so a failure here is only counted.
        let _ = self.collect_ready();
        self.frame.stats.resident_bytes = self.ledger.resident();
        self.frame.stats.high_water_bytes = self.ledger.frame_peak();
        self.frame.stats.clone()
    }
}

/// A frame in progress; ends (releasing every brick) when finished or dropped.
pub struct Frame<'a, V: Send + Sync + 'static, L: Loader<V>> {
    cache: &'a mut BrickCache<V, L>,
    finished: bool,
}

impl<V: Send + Sync + 'static, L: Loader<V>> Frame<'_, V, L> {
    /// The next requested brick in request order, once resident (blocking on its load); it
    /// stays in use until [`Frame::release`]. `None` when all are served. Fails with
    /// [`CacheError::Stalled`] if it cannot fit because bricks still in use hold the budget
    /// (release some and call again), and with a load error if its load failed.
    pub fn next_ready(&mut self) -> Result<Option<ServedBrick<V>>, CacheError<L::Error>> {
        self.cache.next_ready()
    }

    /// Releases every brick served so far and returns the next group: the longest run of the
    /// remaining bricks, in request order, that fits in the budget, all resident (blocking on
    /// their loads). `None` when all are served.
    pub fn next_group(&mut self) -> Result<Option<Vec<ServedBrick<V>>>, CacheError<L::Error>> {
        self.cache.next_group()
    }

    /// Releases every brick served so far and returns the next *batch*: the next requested
    /// bricks in request order, as many as are resident, waiting for loads in progress until
    /// the batch has `min` bricks (or the budget holds no more). For a renderer that carries
    /// its rays from pass to pass: it renders what has arrived while the loader threads bring
    /// the rest, so loading overlaps rendering within a frame; `min` bounds the number of
    /// passes. `None` when all are served.
    pub fn next_batch(&mut self, min: usize) -> Result<Option<Vec<ServedBrick<V>>>, CacheError<L::Error>> {
        self.cache.next_batch(min)
    }

    /// Ends the use of a served brick: it may now be evicted. False if it was not in use.
    pub fn release(&mut self, brick: usize) -> bool {
        self.cache.release(brick)
    }

    /// Releases every brick served so far.
    pub fn release_served(&mut self) {
        self.cache.release_served()
    }

    /// Requested bricks not yet served.
    pub fn remaining(&self) -> usize {
        self.cache.frame.order.len() - self.cache.frame.cursor
    }

    /// The statistics so far (`resident_bytes` and `high_water_bytes` are set at the end).
    pub fn stats(&self) -> &FrameStats {
        &self.cache.frame.stats
    }

    pub fn cache(&self) -> &BrickCache<V, L> {
        self.cache
    }

    /// Ends the frame and returns its statistics. Bricks not served are simply not served;
    /// their loads, if started, finish in the background.
    pub fn finish(mut self) -> FrameStats {
        self.finished = true;
        self.cache.end_frame()
    }
}

impl<V: Send + Sync + 'static, L: Loader<V>> Drop for Frame<'_, V, L> {
    fn drop(&mut self) {
        if !self.finished {
            self.cache.end_frame();
        }
    }
}
