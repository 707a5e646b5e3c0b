//! [`Renderer`]: a volume prepared once, rendered for any camera and size; the transfer
//! function changed without bricking again.

use crate::error::{Error, SinkError};
use crate::prepare::{self, PrepareOptions, Prepared};
use crate::rgba_image::RgbaImage;
use crate::run::{run_frames_on, Distribution, Frame, Host, KeptUnits, Report, SortFirst, Units, View};
use sortfirst_cluster::Backend;
use sortfirst_render::RenderParams;
use sortfirst_scene::{Camera, TransferFunction};
use sortfirst_volume::{Volume, VolumeHeader, VolumeView};
use std::path::Path;

/// Everything a [`Renderer`] is configured with, each part with its documented default.
#[derive(Clone, Debug, PartialEq)]
pub struct Options {
    /// Brick size, sample and opacity unit distances, empty-space skipping.
    pub prepare: PrepareOptions,
    /// One process, sort-first, sort-last or shadowed units.
    pub distribution: Distribution,
    /// Where units run and how many (ignored by [`Distribution::Single`]).
    pub units: Units,
    /// Early ray termination, shading and background.
    pub params: RenderParams,
}

impl Default for Options {
    /// One process, default bricking and sampling, default render parameters.
    fn default() -> Self {
        Self {
            prepare: PrepareOptions::default(),
            distribution: Distribution::Single,
            units: Units::new(Backend::Threads, 1),
            params: RenderParams::default(),
        }
    }
}

impl Options {
    /// `n` sort-first units as threads of this process, cost-balanced, the rest default.
    pub fn sort_first(n: usize) -> Self {
        Self {
            distribution: Distribution::SortFirst(SortFirst::default()),
            units: Units::new(Backend::Threads, n),
            ..Self::default()
        }
    }
}

/// A volume prepared for rendering (bricked and classified), with its transfer function and
/// options. Each [`Renderer::render`] renders one camera; changing the transfer function
/// classifies the same bricks again.
pub struct Renderer {
    prepared: Prepared,
    tf: TransferFunction,
    options: Options,
    last: Option<Report>,
    /// The units' states (partitions, brick caches) from the last call.
    kept: KeptUnits,
}

impl Renderer {
    /// Opens a volume file (read whole) or a brick store (read brick by brick by every
    /// distribution's units, each within its memory budget). A store always renders on units:
    /// with [`Distribution::Single`] it renders on one sort-first unit.
    pub fn open(path: impl AsRef<Path>, tf: TransferFunction, mut options: Options) -> Result<Self, Error> {
        let path = path.as_ref();
        let prepared = prepare::open(path, &tf, &options.prepare)?;
        if prepared.is_store() && options.distribution == Distribution::Single {
            options.distribution = Distribution::SortFirst(SortFirst::default());
            options.units = Units::new(Backend::Threads, 1);
        }
        Ok(Self { prepared, tf, options, last: None, kept: KeptUnits::default() })
    }

    /// Bricks a volume already in memory.
    pub fn from_volume(volume: &Volume, tf: TransferFunction, options: Options) -> Result<Self, Error> {
        Self::from_view(&volume.view(), tf, options)
    }

    /// Bricks samples borrowed from another program's buffer (e.g. a numpy array): they are
    /// read where they are into the bricks, and not needed afterwards.
    pub fn from_view(view: &VolumeView, tf: TransferFunction, options: Options) -> Result<Self, Error> {
        let prepared = prepare::prepare_view(view, &tf, &options.prepare)?;
        Ok(Self { prepared, tf, options, last: None, kept: KeptUnits::default() })
    }

    /// The volume's dims, spacing, origin and value scale.
    pub fn header(&self) -> &VolumeHeader {
        &self.prepared.header
    }

    /// The bricks, classifier and visibility the frames are rendered from.
    pub fn prepared(&self) -> &Prepared {
        &self.prepared
    }

    /// The options frames are rendered with.
    pub fn options(&self) -> &Options {
        &self.options
    }

    /// Changes the render parameters (early ray termination, shading, background) of later
    /// frames; the bricks and classification stay.
    pub fn set_params(&mut self, params: RenderParams) {
        self.options.params = params;
    }

    /// Changes how later frames are split among units (ray casting, or shadowed frames on the
    /// hybrid partition); the bricks and classification stay. A store renders on units: one
    /// process becomes one sort-first unit, as in [`Renderer::open`].
    pub fn set_distribution(&mut self, distribution: Distribution) {
        self.options.distribution = distribution;
        if self.prepared.is_store() && self.options.distribution == Distribution::Single {
            self.options.distribution = Distribution::SortFirst(SortFirst::default());
            self.options.units = Units::new(Backend::Threads, 1);
        }
    }

    /// The transfer function frames are classified with.
    pub fn transfer_function(&self) -> &TransferFunction {
        &self.tf
    }

    /// Classifies the bricks for `tf`: later frames use it. No brick is read or built again.
    pub fn set_transfer_function(&mut self, tf: TransferFunction) -> Result<(), Error> {
        self.prepared.reclassify(&tf, &self.options.prepare)?;
        self.tf = tf;
        Ok(())
    }

    /// The default view: the whole volume from the front right, z up, 30° view angle (what
    /// `sortfirst render` shows without `--camera`).
    pub fn default_camera(&self) -> Camera {
        self.prepared.default_camera()
    }

    /// Renders `camera` at `width` × `height` pixels.
    pub fn render(&mut self, camera: &Camera, width: usize, height: usize) -> Result<RgbaImage, Error> {
        let mut pixels = vec![0u8; width * height * 4];
        self.render_into(camera, width, height, &mut pixels)?;
        Ok(RgbaImage { width, height, pixels })
    }

    /// Renders `camera` at `width` × `height` pixels into `out`, RGBA8 row-major from the top
    /// (`width * height * 4` bytes).
    pub fn render_into(&mut self, camera: &Camera, width: usize, height: usize, out: &mut [u8]) -> Result<(), Error> {
        if out.len() != width * height * 4 {
            return Err(Error::Buffer { got: out.len(), width, height });
        }
        self.render_frames(std::slice::from_ref(camera), width, height, |frame| {
            out.copy_from_slice(&frame.rgba);
            Ok(())
        })
    }

    /// Renders `cameras` in order at `width` × `height` pixels; `sink` receives each frame
    /// (under MPI at rank 0 only). Units keep their brick caches and partitions from frame to
    /// frame, and from call to call while the size, the options and the transfer function
    /// stay the same.
    pub fn render_frames(
        &mut self,
        cameras: &[Camera],
        width: usize,
        height: usize,
        sink: impl FnMut(Frame) -> Result<(), SinkError> + Send,
    ) -> Result<(), Error> {
        self.render_frames_on(Host::Start, cameras, width, height, sink)
    }

    /// [`Renderer::render_frames`] on `host`: with [`Host::On`], on the communicator this
    /// process's unit already runs on (a session under `mpirun`: every rank's renderer makes
    /// the same call with the same settings; `sink` receives the frames at rank 0).
    pub fn render_frames_on(
        &mut self,
        host: Host,
        cameras: &[Camera],
        width: usize,
        height: usize,
        mut sink: impl FnMut(Frame) -> Result<(), SinkError> + Send,
    ) -> Result<(), Error> {
        let view = View { width, height, params: self.options.params };
        let mut last = None;
        let (distribution, units) = (&self.options.distribution, self.options.units);
        run_frames_on(&self.prepared, &view, cameras, distribution, units, &mut self.kept, host, |frame| {
            last = Some(frame.report.clone());
            sink(frame)
        })?;
        self.last = last;
        Ok(())
    }

    /// The report of the last frame rendered (its units' stages and times).
    pub fn last_report(&self) -> Option<&Report> {
        self.last.as_ref()
    }
}
