//! Where a unit's bricks come from: a volume bricked in memory, or a brick store on disk read
//! brick by brick. Both answer the geometry and the bin masks of every brick without loading
//! any; a unit's cache loads the bricks it needs through [`SourceLoader`].

use glam::Vec3;
use sortfirst_cache::{BrickLayout, Cone, Cylinder, Loader, ViewBound};
use sortfirst_composite::Rect;
use sortfirst_scene::camera::CameraFrame;
use sortfirst_store::{BrickStore, StoreError};
use sortfirst_volume::bricks::BinMapping;
use sortfirst_volume::{BinMask, Brick, BrickGrid, BrickSource, BrickedVolume, VolumeHeader};
use std::sync::Arc;

/// The volume a scene renders. Cheap to clone (the data is shared).
#[derive(Clone)]
pub struct VolumeSource {
    grid: BrickGrid,
    spacing: [f32; 3],
    origin: [f32; 3],
    bricks: Bricks,
}

#[derive(Clone)]
enum Bricks {
    Memory(Arc<BrickedVolume>),
    Store(Arc<BrickStore>),
}

impl VolumeSource {
    pub fn memory(volume: Arc<BrickedVolume>) -> Self {
        Self {
            grid: *volume.grid(),
            spacing: volume.spacing(),
            origin: volume.origin(),
            bricks: Bricks::Memory(volume),
        }
    }

    pub fn store(store: Arc<BrickStore>) -> Self {
        let header = store.header();
        Self { grid: store.grid(), spacing: header.spacing, origin: header.origin, bricks: Bricks::Store(store) }
    }

    /// The volume in memory, if it is.
    pub fn in_memory(&self) -> Option<&BrickedVolume> {
        match &self.bricks {
            Bricks::Memory(v) => Some(v),
            Bricks::Store(_) => None,
        }
    }

    /// Bytes of brick `b`'s stored samples (what a unit's budget counts).
    pub fn brick_bytes(&self, b: usize) -> usize {
        match &self.bricks {
            Bricks::Memory(v) => v.bricks()[b].size_bytes(),
            Bricks::Store(s) => {
                let (_, ext) = self.grid.stored(self.grid.coords(b));
                ext.iter().product::<usize>() * s.header().scalar_type.size_bytes()
            }
        }
    }

    /// Every brick's bin mask, in brick order.
    pub fn bins(&self) -> Vec<BinMask> {
        match &self.bricks {
            Bricks::Memory(v) => v.bricks().iter().map(|b| b.bins).collect(),
            Bricks::Store(s) => (0..self.grid.n_bricks()).map(|b| s.brick_bins(b)).collect(),
        }
    }

    pub fn mapping(&self) -> BinMapping {
        match &self.bricks {
            Bricks::Memory(v) => *v.mapping(),
            Bricks::Store(s) => s.bin_mapping(),
        }
    }

    /// Brick centres and bounding radii in world space, for the proximity policy.
    pub fn layout(&self) -> BrickLayout {
        let (centres, radii) = (0..self.grid.n_bricks())
            .map(|b| {
                let (lo, hi) = self.grid.world_box(self.grid.coords(b), self.origin, self.spacing, 0.0);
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
                let h: VolumeHeader = s.header();
                format!("{} ({:?} {}, {} bricks)", s.path().display(), h.dims, h.scalar_type, self.grid.n_bricks())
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
                let data = s.read_brick(brick)?;
                let c = src.grid.coords(brick);
                Brick::from_stored(data, &src.grid, &s.bin_mapping(), c)
                    .map(Arc::new)
                    .map_err(|e| StoreError::volume(s.path(), &format!("brick {brick} {c:?}"), e))
            }
        }
    }
}

/// The bound of the rays of `rect` the proximity policy ranks bricks by: a cone from the eye,
/// or a cylinder for parallel projection.
pub fn view_bound(frame: &CameraFrame, rect: Rect) -> ViewBound {
    let (x0, y0) = (rect.x0 as f32, rect.y0 as f32);
    let (x1, y1) = ((rect.x0 + rect.width) as f32, (rect.y0 + rect.height) as f32);
    let corners = [(x0, y0), (x1, y0), (x0, y1), (x1, y1)].map(|(x, y)| frame.ray_through(x, y));
    if frame.parallel {
        Cylinder::from_parallel(corners.map(|r| r.origin), frame.forward).into()
    } else {
        Cone::from_frustum(frame.position, corners.map(|r| r.dir)).into()
    }
}
