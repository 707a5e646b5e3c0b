//! Where a unit's bricks come from, for every distribution (sort-first, sort-last, shadows): a
//! volume bricked in memory, or a brick store on disk read brick by brick. Both answer the
//! geometry and the bin masks of every brick without loading any; a unit's [`BrickCache`]
//! loads the bricks it needs through [`SourceLoader`] within its budget, and [`Resident`] is
//! what a unit renders one pass from: only the bricks it holds then.
//!
//! The one part of this crate that knows volumes: the cache itself stays generic.
//!
//! [`BrickCache`]: crate::BrickCache

use crate::{BrickCache, BrickLayout, CacheConfig, Loader};
use glam::Vec3;
use sortfirst_store::{BrickStore, StoreError};
use sortfirst_volume::bricks::BinMapping;
use sortfirst_volume::{
    BinMask, Brick, BrickGrid, BrickSource, BrickedVolume, LevelBricks, LodBrick, LodMap, VolumeError, VolumeHeader,
};
use std::sync::Arc;

/// The volume a scene renders. Cheap to clone (the data is shared).
#[derive(Clone)]
pub struct VolumeSource {
    grid: BrickGrid,
    spacing: [f32; 3],
    origin: [f32; 3],
    bricks: Bricks,
    /// Every level's bricks numbered as one list (one level but for a multiscale store opened
    /// with its levels): the ids caches and requests use.
    levels: Arc<LevelBricks>,
}

#[derive(Clone)]
enum Bricks {
    Memory(Arc<BrickedVolume>),
    /// The store's levels, finest first.
    Store(Arc<[Arc<BrickStore>]>),
}

impl VolumeSource {
    pub fn memory(volume: Arc<BrickedVolume>) -> Self {
        Self {
            grid: *volume.grid(),
            spacing: volume.spacing(),
            origin: volume.origin(),
            levels: Arc::new(LevelBricks::single(*volume.grid())),
            bricks: Bricks::Memory(volume),
        }
    }

    /// One level of a store.
    pub fn store(store: Arc<BrickStore>) -> Self {
        Self::store_levels(vec![store]).expect("one level is a pyramid")
    }

    /// The levels of a multiscale store, finest first (`BrickStore::open_level` of each): what
    /// levels of detail choose from. Errors if they are not a pyramid of halvings with one
    /// brick size.
    pub fn store_levels(stores: Vec<Arc<BrickStore>>) -> Result<Self, VolumeError> {
        let levels = LevelBricks::new(stores.iter().map(|s| s.grid()).collect())?;
        let header = stores[0].header();
        Ok(Self {
            grid: stores[0].grid(),
            spacing: header.spacing,
            origin: header.origin,
            levels: Arc::new(levels),
            bricks: Bricks::Store(stores.into()),
        })
    }

    /// The bricks of every level, numbered as one list.
    pub fn levels(&self) -> &LevelBricks {
        &self.levels
    }

    /// Every level's bin mapping and its bricks' bin masks, finest first (what
    /// `Visibility::levels` classifies).
    pub fn level_bins(&self) -> Vec<(BinMapping, Vec<BinMask>)> {
        match &self.bricks {
            Bricks::Memory(v) => vec![(*v.mapping(), self.bins())],
            Bricks::Store(levels) => levels
                .iter()
                .map(|s| (s.bin_mapping(), (0..s.grid().n_bricks()).map(|b| s.brick_bins(b)).collect()))
                .collect(),
        }
    }

    /// The volume in memory, if it is.
    pub fn in_memory(&self) -> Option<&BrickedVolume> {
        match &self.bricks {
            Bricks::Memory(v) => Some(v),
            Bricks::Store(_) => None,
        }
    }

    /// Bytes of brick `id`'s stored samples (what a unit's budget counts).
    pub fn brick_bytes(&self, id: usize) -> usize {
        match &self.bricks {
            Bricks::Memory(v) => v.bricks()[id].size_bytes(),
            Bricks::Store(levels) => {
                let (level, b) = self.levels.level_of(id);
                let grid = self.levels.grid(level);
                let (_, ext) = grid.stored(grid.coords(b));
                ext.iter().product::<usize>() * levels[level].header().scalar_type.size_bytes()
            }
        }
    }

    /// Bytes of the largest brick: the smallest budget a cache of this source can work with.
    pub fn largest_brick_bytes(&self) -> usize {
        (0..self.grid.n_bricks()).map(|b| self.brick_bytes(b)).max().unwrap_or(0)
    }

    /// A cache of `config` whose bricks are loaded from this source.
    pub fn cache(&self, config: CacheConfig) -> SourceCache {
        BrickCache::new(SourceLoader(self.clone()), self.layout(), config)
    }

    /// Every brick's bin mask, in brick order (the finest level).
    pub fn bins(&self) -> Vec<BinMask> {
        match &self.bricks {
            Bricks::Memory(v) => v.bricks().iter().map(|b| b.bins).collect(),
            Bricks::Store(s) => (0..self.grid.n_bricks()).map(|b| s[0].brick_bins(b)).collect(),
        }
    }

    pub fn mapping(&self) -> BinMapping {
        match &self.bricks {
            Bricks::Memory(v) => *v.mapping(),
            Bricks::Store(s) => s[0].bin_mapping(),
        }
    }

    /// Brick centres and bounding radii in world space, for the proximity policy: every id of
    /// every level.
    pub fn layout(&self) -> BrickLayout {
        let (centres, radii) = (0..self.levels.n_ids())
            .map(|id| {
                let (level, b) = self.levels.level_of(id);
                let (origin, spacing) = match &self.bricks {
                    Bricks::Store(s) if level > 0 => {
                        let h = s[level].header();
                        (h.origin, h.spacing)
                    }
                    _ => (self.origin, self.spacing),
                };
                let grid = self.levels.grid(level);
                let (lo, hi) = grid.world_box(grid.coords(b), origin, spacing, 0.0);
                let (lo, hi) = (Vec3::from(lo), Vec3::from(hi));
                ((lo + hi) * 0.5, (hi - lo).length() * 0.5)
            })
            .unzip();
        BrickLayout::with_radii(centres, radii)
    }

    /// What the store's header says (for a volume in memory: its geometry).
    pub fn describe(&self) -> String {
        match &self.bricks {
            Bricks::Memory(v) => format!("{:?} in memory, {} bricks", v.grid().dims(), v.bricks().len()),
            Bricks::Store(s) => {
                let h: VolumeHeader = s[0].header();
                format!("{} ({:?} {}, {} bricks)", s[0].path().display(), h.dims, h.scalar_type, self.grid.n_bricks())
            }
        }
    }
}

/// The geometry, and the bricks of a volume in memory (none of a store: those come through a
/// cache).
impl BrickSource for VolumeSource {
    fn grid(&self) -> &BrickGrid {
        &self.grid
    }

    fn spacing(&self) -> [f32; 3] {
        self.spacing
    }

    fn origin(&self) -> [f32; 3] {
        self.origin
    }

    fn brick(&self, brick_idx: usize) -> Option<&Brick> {
        self.in_memory().and_then(|v| v.bricks().get(brick_idx))
    }
}

/// A unit's brick cache: bricks loaded from a [`VolumeSource`] into a budget.
pub type SourceCache = BrickCache<Brick, SourceLoader>;

/// Loads bricks for a unit's cache: a copy of the in-memory brick (the paper's upload to the
/// GPU), or a read from the store with the brick's bins and macrocell ranges computed from its
/// samples.
pub struct SourceLoader(pub VolumeSource);

impl Loader<Brick> for SourceLoader {
    type Error = StoreError;

    fn bytes(&self, brick: usize) -> usize {
        self.0.brick_bytes(brick)
    }

    fn load(&self, brick: usize) -> Result<Arc<Brick>, StoreError> {
        let src = &self.0;
        match &src.bricks {
            Bricks::Memory(v) => Ok(Arc::new(v.bricks()[brick].clone())),
            Bricks::Store(s) => {
                let (level, b) = src.levels.level_of(brick);
                s[level].load_brick(b).map(Arc::new)
            }
        }
    }
}

/// The bricks a unit holds for one pass: a [`BrickSource`] that answers only for them, so a unit
/// provably renders from the bricks of its own share (its sub-frustum, k-d region or slices) and,
/// with a cache, from the bricks its budget holds, and nothing else: asking for any other gives
/// `None`.
pub struct Resident<'a> {
    source: &'a VolumeSource,
    held: Vec<Option<&'a Brick>>,
    /// The frame's levels of detail, if it has any.
    lod: Option<&'a LodMap>,
}

impl<'a> Resident<'a> {
    /// `bricks` (ids of any level) with their samples.
    pub fn new(source: &'a VolumeSource, bricks: impl IntoIterator<Item = (usize, &'a Brick)>) -> Self {
        let mut held = vec![None; source.levels().n_ids()];
        for (b, brick) in bricks {
            held[b] = Some(brick);
        }
        Self { source, held, lod: None }
    }

    /// The same bricks, each region sampled from the brick `lod` chooses for it.
    pub fn with_lod(self, lod: Option<&'a LodMap>) -> Self {
        Self { lod, ..self }
    }

    /// The listed bricks of a volume in memory (none of a store).
    pub fn of_memory(source: &'a VolumeSource, bricks: &[usize]) -> Self {
        Self::new(source, bricks.iter().filter_map(|&b| source.brick(b).map(|brick| (b, brick))))
    }
}

impl BrickSource for Resident<'_> {
    fn grid(&self) -> &BrickGrid {
        self.source.grid()
    }

    fn spacing(&self) -> [f32; 3] {
        self.source.spacing()
    }

    fn origin(&self) -> [f32; 3] {
        self.source.origin()
    }

    fn brick(&self, brick_idx: usize) -> Option<&Brick> {
        self.held[brick_idx]
    }

    fn lod(&self, region: usize) -> LodBrick {
        self.lod.map_or(LodBrick::finest(region), |m| m.get(region))
    }
}
