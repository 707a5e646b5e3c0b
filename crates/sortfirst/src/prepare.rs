//! A volume made ready to render: read (a volume file whole, a brick store opened), bricked,
//! and classified for a transfer function, with the documented defaults of sampling.

use crate::error::Error;
use sortfirst_cluster::VolumeSource;
use sortfirst_render::{Classifier, Clip, Visibility};
use sortfirst_scene::{Camera, TransferFunction};
use sortfirst_shadows::LightKind;
use sortfirst_store::{BrickStore, StoreError, ZarrInput};
use sortfirst_volume::bricks::BinMapping;
use sortfirst_volume::{formats, BrickSource, BrickedVolume, GridToWorld, Space, Volume, VolumeHeader, VolumeView};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Default brick edge in cells: as fast as 64 and faster than 16 on the VTK comparison view
/// (docs/benchmarks.md), with finer culling and less data shared between units' frusta.
pub const DEFAULT_BRICK_SIZE: usize = 32;

/// The most samples a ray may take along the volume's longest axis: a sample distance that
/// asks for more is refused as a mistake (a ray would take seconds).
pub const MAX_SAMPLES_PER_RAY: f32 = 1e6;

/// How a volume is bricked and sampled.
#[derive(Clone, Debug, PartialEq)]
pub struct PrepareOptions {
    /// Brick edge in cells (a store keeps the one it was converted with).
    pub brick_size: usize,
    /// World distance between samples; `None`: half the smallest spacing.
    pub sample_distance: Option<f32>,
    /// Opacity unit distance (the length over which a sample's opacity is the table's);
    /// `None`: the smallest spacing.
    pub unit_distance: Option<f32>,
    /// Empty-space skipping by bricks and macrocells (never changes the image).
    pub culling: bool,
    /// Which volume of a file holding a 4-D series to read (from 0); `None`: the file must
    /// hold one volume. A brick store holds one.
    pub time: Option<usize>,
    /// The space cameras and lights are given in: the volume's world (its file's affine) or
    /// its axis-aligned grid.
    pub space: Space,
    /// Which series of a DICOM input to read (`SeriesInstanceUID` or `SeriesNumber`); `None`:
    /// the input must hold one. Other inputs refuse it.
    pub series: Option<String>,
}

impl Default for PrepareOptions {
    fn default() -> Self {
        Self {
            brick_size: DEFAULT_BRICK_SIZE,
            sample_distance: None,
            unit_distance: None,
            culling: true,
            time: None,
            space: Space::World,
            series: None,
        }
    }
}

/// A volume ready to render for one transfer function and sample distance: in memory
/// (bricked) or a brick store read brick by brick.
pub struct Prepared {
    /// Where bricks come from: memory, or a store read as units need them.
    pub source: VolumeSource,
    /// Dims, spacing, origin and value scale of the volume.
    pub header: VolumeHeader,
    /// The transfer function's table for this volume and sample distance.
    pub classifier: Classifier,
    /// Which bricks and macrocells the transfer function leaves empty.
    pub visibility: Visibility,
    /// Reading the input (0 for a store: its bricks are read as units need them).
    pub load_time: Duration,
    /// Bricking (0 for a store).
    pub brick_time: Duration,
    /// Classifying the bricks for the transfer function (the last time).
    pub classify_time: Duration,
    /// How often the bricks were classified: 1 when prepared, one more for each
    /// [`Prepared::reclassify`] (which never bricks again).
    pub classifications: usize,
    /// The map from grid space to the space cameras are given in, when they differ (world
    /// space of a volume whose affine is not its grid's): cameras and lights are moved into
    /// grid space by its inverse before rendering.
    pub world: Option<GridToWorld>,
}

impl Prepared {
    /// The bricks in memory; `None` for a store read brick by brick.
    pub fn in_memory(&self) -> Option<&BrickedVolume> {
        self.source.in_memory()
    }

    /// The bricked volume, for callers that prepared a volume in memory (never a store).
    ///
    /// # Panics
    /// On a store opened brick by brick ([`Prepared::is_store`]).
    pub fn bricked(&self) -> &BrickedVolume {
        self.source.in_memory().expect("a volume prepared in memory")
    }

    /// The box, in the space cameras are given in, that holds the volume (axis-aligned: a
    /// rotated volume's box is the bounding box of its corners).
    pub fn world_bounds(&self) -> ([f32; 3], [f32; 3]) {
        bounds_in(&self.header, self.world.as_ref())
    }

    /// The default camera ([`default_camera`]) of the volume's [`Prepared::world_bounds`].
    pub fn default_camera(&self) -> Camera {
        default_camera(self.world_bounds())
    }

    /// `camera`, given in the space cameras are given in, in grid space, where the bricks are.
    pub fn camera_in_grid(&self, camera: &Camera) -> Camera {
        match &self.world {
            None => camera.clone(),
            Some(m) => camera.moved(|p| m.point_to_grid(p), |v| m.direction_to_grid(v), m.mirrors()),
        }
    }

    /// `clip` with its plane, given where cameras are given, in grid space (the crop box is
    /// in the volume's own index axes already).
    pub fn clip_in_grid(&self, clip: Clip) -> Clip {
        let Some(m) = &self.world else { return clip };
        let f32s = |v: [f64; 3]| v.map(|x| x as f32);
        let plane = clip
            .plane
            .map(|[p, n]| [f32s(m.point_to_grid(p.map(f64::from))), f32s(m.direction_to_grid(n.map(f64::from)))]);
        Clip { plane, ..clip }
    }

    /// `light`, given where cameras are given, in grid space ([`Prepared::camera_in_grid`]).
    pub fn light_in_grid(&self, light: LightKind) -> LightKind {
        let Some(m) = &self.world else { return light };
        let f32s = |v: [f64; 3]| v.map(|x| x as f32);
        match light {
            LightKind::Directional { dir } => {
                LightKind::Directional { dir: f32s(m.direction_to_grid(dir.map(f64::from))) }
            }
            LightKind::Point { position } => {
                LightKind::Point { position: f32s(m.point_to_grid(position.map(f64::from))) }
            }
        }
    }

    /// Whether the bricks are read from a store as needed.
    pub fn is_store(&self) -> bool {
        self.source.in_memory().is_none()
    }

    /// Classifies the same bricks for another transfer function (or sampling): no brick is
    /// read or built again.
    pub fn reclassify(&mut self, tf: &TransferFunction, opts: &PrepareOptions) -> Result<(), Error> {
        let t = Instant::now();
        let (classifier, visibility) = classify(&self.source, &self.header, tf, opts)?;
        self.classifier = classifier;
        self.visibility = visibility;
        self.classify_time = t.elapsed();
        self.classifications += 1;
        Ok(())
    }
}

/// The box of a volume with this header in `space`: its grid box, or in world space the
/// bounding box of its corners where its affine puts them. Errors as [`grid_to_world`].
pub fn world_bounds(h: &VolumeHeader, space: Space) -> Result<([f32; 3], [f32; 3]), Error> {
    Ok(bounds_in(h, grid_to_world(h, space)?.as_ref()))
}

fn bounds_in(h: &VolumeHeader, world: Option<&GridToWorld>) -> ([f32; 3], [f32; 3]) {
    if world.is_none() {
        return (h.origin, std::array::from_fn(|a| h.origin[a] + (h.dims[a] as f32 - 1.0) * h.spacing[a]));
    }
    let (lo, hi) = h.world_box();
    (lo.map(|v| v as f32), hi.map(|v| v as f32))
}

/// The map from the grid space of a volume with header `h` to `space`, when they differ: `None`
/// for index space, for a volume without an affine, and for one whose affine is its grid's.
/// An affine that is not rigid in the grid's spacing (sheared, or scaled otherwise) has no
/// such map: world space is refused for it, index space renders it.
pub fn grid_to_world(h: &VolumeHeader, space: Space) -> Result<Option<GridToWorld>, Error> {
    let (Space::World, Some(affine)) = (space, h.affine) else { return Ok(None) };
    let map = affine.grid_to_world(h.spacing, h.origin).map_err(|m| Error::Setting {
        name: "space",
        message: format!("world: {m}; render it with --space index (its axis-aligned grid)"),
    })?;
    Ok((!map.is_identity()).then_some(map))
}

/// The default view of a volume: its whole world box from the front right, z up, 30° view
/// angle.
pub fn default_camera(bounds: ([f32; 3], [f32; 3])) -> Camera {
    Camera::looking_at_box(bounds.0, bounds.1, [0.6, 1.0, 0.35], [0.0, 0.0, 1.0], 30.0)
}

/// Whether `path` is a brick store (a Zarr array directory, as `sortfirst convert` writes), or
/// meant as one: a `.zarr` path, or any directory that holds no DICOM series (volume files are
/// files), so that opening it says what is missing rather than "Is a directory".
pub fn is_store(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("zarr")) || (path.is_dir() && !formats::is_dicom_dir(path))
}

/// The header of a volume file, a brick store or a plain Zarr v3 array, reading no sample.
pub fn read_header(path: &Path) -> Result<VolumeHeader, Error> {
    if is_store(path) {
        let input =
            ZarrInput::open(path).map_err(|source| Error::OpenZarr { path: path.into(), source: source.into() })?;
        return Ok(input.header());
    }
    formats::read_header(path).map_err(|source| Error::Read { path: path.into(), source: source.into() })
}

/// The volume file reader's choice of volume, from `opts`.
fn read_options(opts: &PrepareOptions) -> formats::ReadOptions {
    formats::ReadOptions { time: opts.time, series: opts.series.clone() }
}

/// Opens `path` (a volume file, read whole, or a brick store, opened) and prepares it for `tf`.
pub fn open(path: &Path, tf: &TransferFunction, opts: &PrepareOptions) -> Result<Prepared, Error> {
    if is_store(path) {
        return prepare_store(path, tf, opts);
    }
    let t = Instant::now();
    let vol = formats::read_volume_with(path, &read_options(opts))
        .map_err(|source| Error::Read { path: path.into(), source: source.into() })?;
    let load_time = t.elapsed();
    Ok(Prepared { load_time, ..prepare(&vol, tf, opts)? })
}

/// [`open`], but every brick of a brick store is read into memory (after checking the bricks
/// fit the memory limit; the volume is never whole and unbricked): for a caller that wants
/// every brick in memory (every distribution also renders a store brick by brick, within its
/// units' budgets, from [`open`]).
pub fn open_in_memory(path: &Path, tf: &TransferFunction, opts: &PrepareOptions) -> Result<Prepared, Error> {
    if !is_store(path) {
        return open(path, tf, opts);
    }
    one_volume(opts)?;
    let t = Instant::now();
    let (bricked, header) = read_store_bricked(path)?;
    let load_time = t.elapsed();
    Ok(Prepared { load_time, ..prepare_bricked(Arc::new(bricked), header, tf, opts, Duration::ZERO)? })
}

/// Refuses a time step or a DICOM series for a brick store, which holds one volume.
fn one_volume(opts: &PrepareOptions) -> Result<(), Error> {
    match (opts.time, &opts.series) {
        (Some(t), _) => Err(Error::Setting { name: "time", message: format!("{t}: a brick store holds one volume") }),
        (_, Some(s)) => {
            Err(Error::Setting { name: "series", message: format!("{s}: a brick store holds one volume, no series") })
        }
        (None, None) => Ok(()),
    }
}

/// Every brick of the store at `path` in memory, and its header (the store's brick size).
pub fn read_store_bricked(path: &Path) -> Result<(BrickedVolume, VolumeHeader), Error> {
    let store =
        BrickStore::open(path).map_err(|source| Error::OpenStore { path: path.into(), source: source.into() })?;
    let bricked =
        store.read_bricked().map_err(|source| Error::ReadStore { path: path.into(), source: source.into() })?;
    Ok((bricked, store.header()))
}

/// Bricks `volume` and classifies the bricks for `tf`.
pub fn prepare(volume: &Volume, tf: &TransferFunction, opts: &PrepareOptions) -> Result<Prepared, Error> {
    prepare_view(&volume.view(), tf, opts)
}

/// Bricks samples borrowed from elsewhere (read where they are, never copied whole) and
/// classifies the bricks for `tf`.
pub fn prepare_view(view: &VolumeView, tf: &TransferFunction, opts: &PrepareOptions) -> Result<Prepared, Error> {
    let t = Instant::now();
    let bricked = BrickedVolume::from_view(view, opts.brick_size).map_err(|e| Error::Brick(e.into()))?;
    prepare_bricked(Arc::new(bricked), view.header().clone(), tf, opts, t.elapsed())
}

/// Classifies the bricks of `bricked` (the volume of `header`, bricked in `brick_time`) for `tf`.
pub fn prepare_bricked(
    bricked: Arc<BrickedVolume>,
    header: VolumeHeader,
    tf: &TransferFunction,
    opts: &PrepareOptions,
    brick_time: Duration,
) -> Result<Prepared, Error> {
    classified(VolumeSource::memory(bricked), header, tf, opts, brick_time)
}

/// Opens the brick store at `path` and classifies its bricks for `tf` from the bin masks in its
/// metadata (no brick is read). Its brick size is the one it was converted with.
pub fn prepare_store(path: &Path, tf: &TransferFunction, opts: &PrepareOptions) -> Result<Prepared, Error> {
    one_volume(opts)?;
    // The store's decoded-chunk cache (shared by the units of a process, outside their
    // budgets): a brick's ghost layer comes from its neighbours' chunks, so loading neighbours
    // one after another decodes each chunk once rather than up to 27 times.
    let open = |level| {
        BrickStore::open_level(path, level, sortfirst_store::DEFAULT_CACHE_BYTES)
            .map_err(|source| Error::OpenStore { path: path.into(), source: source.into() })
    };
    let store = open(0)?;
    let header = store.header();
    // Every level, for levels of detail (a store before format 4 has one).
    let mut stores = vec![Arc::new(store)];
    for level in 1..stores[0].levels() {
        stores.push(Arc::new(open(level)?));
    }
    let source = VolumeSource::store_levels(stores).map_err(|e| Error::OpenStore {
        path: path.into(),
        source: StoreError::Metadata { path: path.into(), field: "levels".into(), message: e.to_string() }.into(),
    })?;
    let m = source.mapping();
    sortfirst_volume::volume::check_renderable_range([m.min, m.max])
        .map_err(|source| Error::StoreRange { path: path.into(), source: source.into() })?;
    classified(source, header, tf, opts, Duration::ZERO)
}

/// The bricks of `source` (the volume of `header`, bricked in `brick_time`) classified for `tf`.
fn classified(
    source: VolumeSource,
    header: VolumeHeader,
    tf: &TransferFunction,
    opts: &PrepareOptions,
    brick_time: Duration,
) -> Result<Prepared, Error> {
    let t = Instant::now();
    let world = grid_to_world(&header, opts.space)?;
    let (classifier, visibility) = classify(&source, &header, tf, opts)?;
    Ok(Prepared {
        world,
        source,
        header,
        classifier,
        visibility,
        load_time: Duration::ZERO,
        brick_time,
        classify_time: t.elapsed(),
        classifications: 1,
    })
}

/// The classifier of `tf` for the bricks of `source` and their visibility: from the bricks
/// themselves in memory (macrocells too), from the bin masks of a store.
fn classify(
    source: &VolumeSource,
    header: &VolumeHeader,
    tf: &TransferFunction,
    opts: &PrepareOptions,
) -> Result<(Classifier, Visibility), Error> {
    let m = source.mapping();
    let classifier = classifier_for(header, [m.min, m.max], &m, tf, opts)?;
    let n = source.grid().n_bricks();
    let visibility = match (opts.culling, source.in_memory()) {
        _ if source.levels().levels() > 1 => Visibility::levels(&source.level_bins(), &classifier, opts.culling),
        (false, _) => Visibility::all(n),
        (true, Some(bricked)) => Visibility::classify(bricked, &classifier),
        (true, None) => Visibility::from_bins(source.bins(), &classifier),
    };
    Ok((classifier, visibility))
}

/// The classifier of `tf` for a volume with `header` and stored value `range`, bricked with
/// bin `mapping`; the sample and unit distances default as [`PrepareOptions`] says.
pub fn classifier_for(
    header: &VolumeHeader,
    range: [f32; 2],
    mapping: &BinMapping,
    tf: &TransferFunction,
    opts: &PrepareOptions,
) -> Result<Classifier, Error> {
    let min_spacing = header.spacing.iter().copied().fold(f32::INFINITY, f32::min);
    let dt = opts.sample_distance.unwrap_or(min_spacing * 0.5);
    let unit = opts.unit_distance.unwrap_or(min_spacing);
    if !(dt.is_finite() && dt > 0.0) {
        return Err(Error::Setting { name: "sample distance", message: format!("{dt}: must be positive") });
    }
    if !(unit.is_finite() && unit > 0.0) {
        return Err(Error::Setting { name: "opacity unit distance", message: format!("{unit}: must be positive") });
    }
    let steps = header.dims.iter().map(|&d| d as f32).fold(0.0, f32::max) * min_spacing / dt;
    if steps > MAX_SAMPLES_PER_RAY {
        return Err(Error::Setting {
            name: "sample distance",
            message: format!("{dt}: over a million samples per ray; use a larger distance"),
        });
    }
    Ok(Classifier::new(tf, range, header.value_scale, mapping, dt, unit))
}
