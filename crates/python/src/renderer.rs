//! `sortfirst.Renderer`: a volume bricked once and rendered for any camera, size and transfer
//! function, in one process or on sort-first, sort-last or shadowed units. The GIL is released
//! while bricking and rendering.

use crate::camera::PyCamera;
use crate::errors::{to_py, value_error};
use crate::transfer::{transfer_function, PyTransferFunction};
use crate::volume::{with_array, PyVolume, Samples};
use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray3};
use pyo3::prelude::*;
use pyo3::types::PyModule;
use serde_json::{json, Value};
use sortfirst::volume::memory::parse_bytes;
use sortfirst::volume::Space;
use sortfirst::{
    Backend, Balancer, CacheChoice, Distribution, Options, PrepareOptions, RenderParams, Renderer, Shading, Shadows,
    SortFirst, SortLast, UnitMemory, Units,
};
use std::sync::{Mutex, MutexGuard};

/// The distributions by name (`distribution=`).
const DISTRIBUTIONS: &[&str] = &["single", "sort-first", "sort-last", "shadows"];

/// Renders a volume: bricked once when built, then any camera at any size; a new transfer
/// function classifies the same bricks again. Renders of one renderer run one at a time;
/// renderers in different threads render in parallel (the GIL is released).
///
/// `Renderer(volume, tf)` bricks `volume` (a `Volume`) for rendering with `tf` (a
/// `TransferFunction`, a built-in preset name or a ParaView preset file; default grey-ramp).
/// Keyword arguments:
///
/// - `units`, `cluster` ("threads" or "sequential"): render units and where they run.
/// - `distribution`: "single" (one process; the default for one unit and a volume in
///   memory), "sort-first" (the default otherwise), "sort-last" or "shadows" (half-angle
///   slicing with a light).
/// - `balance` (sort-first): "cost" (the default), "ray-length", "performance" or "static".
/// - `shade`: Blinn-Phong shading with a headlight; `ert`: early ray termination threshold
///   in (0, 1] (1: off); `background`: r, g, b in [0, 1].
/// - `brick_size`, `sample_distance`, `unit_distance` (default: half the smallest spacing
///   and the smallest spacing), `culling` (empty-space skipping; never changes the image).
/// - `unit_memory`: each unit's brick budget, bytes or text such as "256MiB".
/// - `space`: where cameras and lights are given: "world" (the default: the scanner's frame,
///   RAS millimetres, where the volume's `affine` puts it, so a mirrored or rotated scan is
///   seen as the patient lies) or "index" (the axis-aligned grid, origin + index * spacing).
///
/// A setting that the chosen distribution cannot honour raises `ValueError`.
#[pyclass(module = "sortfirst", name = "Renderer", frozen)]
pub struct PyRenderer {
    renderer: Mutex<Renderer>,
}

#[pymethods]
impl PyRenderer {
    #[new]
    #[pyo3(text_signature = "(volume, tf=None, *, units=1, cluster='threads', distribution=None, balance=None, \
        shade=False, ert=None, background=(0, 0, 0), brick_size=32, sample_distance=None, unit_distance=None, \
        culling=True, unit_memory=None, space='world')")]
    #[pyo3(signature = (volume, tf=None, *, units=1, cluster="threads", distribution=None, balance=None,
        shade=false, ert=None, background=(0.0, 0.0, 0.0), brick_size=sortfirst::DEFAULT_BRICK_SIZE,
        sample_distance=None, unit_distance=None, culling=true, unit_memory=None, space="world"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        volume: PyRef<'_, PyVolume>,
        tf: Option<&Bound<'_, PyAny>>,
        units: usize,
        cluster: &str,
        distribution: Option<&str>,
        balance: Option<&str>,
        shade: bool,
        ert: Option<f32>,
        background: (f32, f32, f32),
        brick_size: usize,
        sample_distance: Option<f32>,
        unit_distance: Option<f32>,
        culling: bool,
        unit_memory: Option<&Bound<'_, PyAny>>,
        space: &str,
    ) -> PyResult<Self> {
        let space = match space {
            "world" => Space::World,
            "index" => Space::Index,
            _ => return Err(value_error(format!("space {space:?}: use \"world\" or \"index\""))),
        };
        let tf = match tf {
            Some(t) => transfer_function(t)?,
            None => sortfirst::TransferFunction::builtin("grey-ramp").expect("the built-in grey-ramp preset"),
        };
        let unit_memory = unit_memory.map(bytes).transpose()?;
        let is_store = matches!(volume.samples, Samples::Store(_));
        let backend = match cluster {
            "threads" => Backend::Threads,
            "sequential" => Backend::Sequential,
            "mpi" => {
                return Err(value_error(
                    "cluster \"mpi\": the Python package runs units as threads or sequential turns; MPI ranks run \
                     the sortfirst command line under mpirun",
                ))
            }
            _ => return Err(value_error(format!("cluster {cluster:?}: use \"threads\" or \"sequential\""))),
        };
        if units == 0 {
            return Err(value_error("units 0: at least one unit renders"));
        }
        let on_units = units > 1 || is_store || unit_memory.is_some() || balance.is_some();
        let name = distribution.unwrap_or(if on_units { "sort-first" } else { "single" });
        let memory = UnitMemory { unit_memory, ..UnitMemory::default() };
        let refuse = |what: &str, given: bool| match given {
            true => Err(value_error(format!("{what} is for sort-first units, not distribution {name:?}"))),
            false => Ok(()),
        };
        let distribution = match name {
            "single" => {
                if on_units {
                    return Err(value_error(
                        "distribution \"single\" renders in one process from memory: leave out units, unit_memory \
                         and balance (a brick store always renders on units)",
                    ));
                }
                Distribution::Single
            }
            "sort-first" => {
                let mut sf = SortFirst::default();
                if let Some(b) = balance {
                    sf.frame.balancer = Balancer::ALL.into_iter().find(|x| x.name() == b).ok_or_else(|| {
                        value_error(format!("balance {b:?}: use one of cost, ray-length, performance, static"))
                    })?;
                }
                sf.cache = CacheChoice { unit_memory, ..CacheChoice::default() };
                Distribution::SortFirst(sf)
            }
            "sort-last" => {
                refuse("balance", balance.is_some())?;
                Distribution::SortLast(SortLast { memory, ..SortLast::default() })
            }
            "shadows" => {
                refuse("balance", balance.is_some())?;
                if shade {
                    return Err(value_error(
                        "shade is for ray casting; distribution \"shadows\" renders by half-angle slicing, lit by \
                         its light",
                    ));
                }
                if ert.is_some_and(|e| e < 1.0) {
                    return Err(value_error(
                        "ert: distribution \"shadows\" renders by half-angle slicing, which has no early ray \
                         termination; leave ert out",
                    ));
                }
                Distribution::Shadows(Shadows { memory, ..Shadows::default() })
            }
            other => {
                return Err(value_error(format!("distribution {other:?}: use one of {}", DISTRIBUTIONS.join(", "))))
            }
        };
        let params = render_params(shade, ert, background)?;
        let options = Options {
            prepare: PrepareOptions {
                brick_size,
                sample_distance,
                unit_distance,
                culling,
                time: None,
                series: None,
                space,
            },
            distribution,
            units: Units::new(backend, units),
            params,
        };
        let renderer = match &volume.samples {
            Samples::Memory(v) => {
                let v = v.clone();
                py.detach(move || Renderer::from_volume(&v, tf, options))
            }
            // Read in place, holding the GIL: no Python code writes the array meanwhile.
            Samples::Array { array, xyz } => {
                with_array(py, array, *xyz, &volume.header, |view| Renderer::from_view(view, tf, options))?
            }
            Samples::Store(path) => {
                let path = path.clone();
                py.detach(move || Renderer::open(path, tf, options))
            }
        }
        .map_err(to_py)?;
        Ok(Self { renderer: Mutex::new(renderer) })
    }

    /// Renders `camera` (a `Camera` or a dict of camera JSON; default: `default_camera()`) at
    /// `size = (width, height)` pixels: a numpy array of shape (height, width, 4), uint8 RGBA,
    /// row 0 at the top: red, green and blue with the background composited behind the volume
    /// (the pixels of the command line's PNG), alpha the volume's opacity.
    #[pyo3(signature = (camera=None, size=(512, 512)), text_signature = "(self, camera=None, size=(512, 512))")]
    fn render<'py>(
        &self,
        py: Python<'py>,
        camera: Option<&Bound<'py, PyAny>>,
        size: (usize, usize),
    ) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let cam = match camera {
            Some(c) => crate::camera::camera(c)?,
            None => self.lock()?.default_camera(),
        };
        let (width, height) = size;
        if width == 0 || height == 0 {
            return Err(value_error(format!("size {size:?}: width and height must be at least 1")));
        }
        let image = py.detach(|| self.lock_detached()?.render(&cam, width, height).map_err(Failure::Render))?;
        let pixels = Array3::from_shape_vec((height, width, 4), image.pixels)
            .map_err(|e| value_error(format!("the image: {e}")))?;
        Ok(pixels.into_pyarray(py))
    }

    /// The default view: the whole volume from the front right, z up, 30° view angle (what
    /// `sortfirst render` shows without `--camera`).
    fn default_camera(&self) -> PyResult<PyCamera> {
        Ok(PyCamera { camera: self.lock()?.default_camera() })
    }

    /// The transfer function; setting it (a `TransferFunction`, preset name or file)
    /// classifies the same bricks again (no bricking).
    #[getter]
    fn tf(&self) -> PyResult<PyTransferFunction> {
        Ok(PyTransferFunction { tf: self.lock()?.transfer_function().clone() })
    }

    #[setter]
    fn set_tf(&self, py: Python<'_>, tf: &Bound<'_, PyAny>) -> PyResult<()> {
        let tf = transfer_function(tf)?;
        py.detach(|| self.lock_detached()?.set_transfer_function(tf).map_err(Failure::Render))?;
        Ok(())
    }

    /// Blinn-Phong shading with a headlight.
    #[getter]
    fn shade(&self) -> PyResult<bool> {
        Ok(self.lock()?.options().params.shading.is_some())
    }

    #[setter]
    fn set_shade(&self, shade: bool) -> PyResult<()> {
        let mut r = self.lock()?;
        if shade && matches!(r.options().distribution, Distribution::Shadows(_)) {
            return Err(value_error("shade is for ray casting; distribution \"shadows\" is lit by its light"));
        }
        let p = r.options().params;
        r.set_params(RenderParams { shading: shade.then(Shading::default), ..p });
        Ok(())
    }

    /// Early ray termination threshold in (0, 1] (1: off).
    #[getter]
    fn ert(&self) -> PyResult<f32> {
        Ok(self.lock()?.options().params.ert_threshold)
    }

    #[setter]
    fn set_ert(&self, ert: f32) -> PyResult<()> {
        let mut r = self.lock()?;
        let p = r.options().params;
        r.set_params(RenderParams {
            ert_threshold: render_params(false, Some(ert), (0.0, 0.0, 0.0))?.ert_threshold,
            ..p
        });
        Ok(())
    }

    /// Levels of detail (a multiscale brick store on sort-first units): each brick at the
    /// coarsest level whose voxels project to at most this many pixels; 0 (the default)
    /// renders every brick at the finest level, as the command line's `--lod-error`.
    #[getter]
    fn lod_error(&self) -> PyResult<f32> {
        Ok(self.lock()?.options().params.lod_error)
    }

    #[setter]
    fn set_lod_error(&self, pixels: f32) -> PyResult<()> {
        if !(pixels.is_finite() && pixels >= 0.0) {
            return Err(value_error(format!("lod_error {pixels}: pixels, 0 or more (0: the finest level everywhere)")));
        }
        let mut r = self.lock()?;
        let p = r.options().params;
        r.set_params(RenderParams { lod_error: pixels, ..p });
        Ok(())
    }

    /// The colour behind the volume, r, g, b in [0, 1].
    #[getter]
    fn background(&self) -> PyResult<(f32, f32, f32)> {
        Ok(crate::triple(self.lock()?.options().params.background))
    }

    #[setter]
    fn set_background(&self, rgb: (f32, f32, f32)) -> PyResult<()> {
        let mut r = self.lock()?;
        let p = r.options().params;
        r.set_params(RenderParams { background: checked_background(rgb)?, ..p });
        Ok(())
    }

    /// The distribution frames are rendered by: "single", "sort-first", "sort-last" or
    /// "shadows".
    #[getter]
    fn distribution(&self) -> PyResult<&'static str> {
        Ok(match self.lock()?.options().distribution {
            Distribution::Single => "single",
            Distribution::SortFirst(_) => "sort-first",
            Distribution::SortLast(_) => "sort-last",
            Distribution::Shadows(_) => "shadows",
        })
    }

    /// How many units render each frame (1 for "single").
    #[getter]
    fn units(&self) -> PyResult<usize> {
        Ok(self.lock()?.options().units.count)
    }

    /// Preparing the volume: `load_ms` (reading the file), `brick_ms` (bricking, once),
    /// `classify_ms` (the last classification), `classifications` (1 when built, one more per
    /// transfer-function change; the bricks are never built again).
    #[getter]
    fn prepare_stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let value = prepare_stats(&*self.lock()?);
        to_python(py, &value)
    }

    /// The last frame: `distribution`, `wall_ms`, `stages` (name and each unit's compute ms:
    /// balance/render/gather for sort-first, render/composite/gather for sort-last and shadows),
    /// `units` (one record per unit: times, bricks, cache hits and loads) and `prepare`
    /// (`prepare_stats`). None before the first frame.
    #[getter]
    fn last_stats<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let r = self.lock()?;
        let Some(report) = r.last_report() else { return Ok(None) };
        let stages: Vec<Value> = report
            .stages()
            .iter()
            .map(|s| json!({"name": s.name, "unit_ms": s.units.iter().map(|u| u.compute_ms).collect::<Vec<_>>()}))
            .collect();
        let record = serde_json::to_value(report).map_err(|e| value_error(format!("the frame's report: {e}")))?;
        // Every report is a record of fields; the one-process frame is its own only unit.
        let Value::Object(mut out) = record else { return Err(value_error("the frame's report is not a record")) };
        let units = match report {
            sortfirst::Report::Single(_) => Value::Array(vec![Value::Object(out.clone())]),
            _ => out.remove("units").unwrap_or_default(),
        };
        out.insert("distribution".into(), r.options().distribution.name().into());
        out.insert("wall_ms".into(), report.wall_ms().into());
        out.insert("stages".into(), stages.into());
        out.insert("units".into(), units);
        out.insert("prepare".into(), prepare_stats(&r));
        let out = Value::Object(out);
        to_python(py, &out).map(Some)
    }

    fn __repr__(&self) -> PyResult<String> {
        let r = self.lock()?;
        let o = r.options();
        Ok(format!(
            "Renderer({} on {} unit(s), tf {:?}, volume {:?})",
            o.distribution.name(),
            o.units.count,
            r.transfer_function().name,
            r.header().dims
        ))
    }
}

/// Why a render (with the GIL released) failed.
enum Failure {
    Poisoned,
    Render(sortfirst::Error),
}

impl From<Failure> for PyErr {
    fn from(f: Failure) -> PyErr {
        match f {
            Failure::Poisoned => poisoned(),
            Failure::Render(e) => to_py(e),
        }
    }
}

fn poisoned() -> PyErr {
    pyo3::exceptions::PyRuntimeError::new_err("the renderer failed in another thread and cannot be used")
}

impl PyRenderer {
    fn lock(&self) -> PyResult<MutexGuard<'_, Renderer>> {
        self.renderer.lock().map_err(|_| poisoned())
    }

    fn lock_detached(&self) -> Result<MutexGuard<'_, Renderer>, Failure> {
        self.renderer.lock().map_err(|_| Failure::Poisoned)
    }
}

/// Render parameters from the arguments, checked as the command line checks its flags.
fn render_params(shade: bool, ert: Option<f32>, background: (f32, f32, f32)) -> PyResult<RenderParams> {
    Ok(RenderParams {
        ert_threshold: checked_ert(ert.unwrap_or(sortfirst::render::DEFAULT_ERT_THRESHOLD))?,
        shading: shade.then(Shading::default),
        background: checked_background(background)?,
        ..RenderParams::default()
    })
}

fn checked_ert(ert: f32) -> PyResult<f32> {
    if ert > 0.0 && ert <= 1.0 {
        Ok(ert)
    } else {
        Err(value_error(format!("ert {ert}: must be in (0, 1] (1 turns early ray termination off)")))
    }
}

fn checked_background((r, g, b): (f32, f32, f32)) -> PyResult<[f32; 3]> {
    let rgb = [r, g, b];
    if rgb.iter().all(|c| (0.0..=1.0).contains(c)) {
        Ok(rgb)
    } else {
        Err(value_error(format!("background {rgb:?}: each of r, g, b must be in [0, 1]")))
    }
}

/// A byte count: an int, or text such as "256MiB" or "1.5G".
fn bytes(value: &Bound<'_, PyAny>) -> PyResult<u64> {
    if let Ok(n) = value.extract::<u64>() {
        return Ok(n);
    }
    let text: String =
        value.extract().map_err(|_| value_error("unit_memory: expected bytes as an int or text such as \"256MiB\""))?;
    parse_bytes(&text).ok_or_else(|| {
        value_error(format!("unit_memory {text:?}: expected bytes such as 268435456, \"256MiB\" or \"2G\""))
    })
}

fn prepare_stats(r: &Renderer) -> Value {
    let p = r.prepared();
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    json!({
        "load_ms": ms(p.load_time),
        "brick_ms": ms(p.brick_time),
        "classify_ms": ms(p.classify_time),
        "classifications": p.classifications,
    })
}

/// A JSON value as Python objects (dicts, lists, numbers, strings).
fn to_python<'py>(py: Python<'py>, value: &Value) -> PyResult<Bound<'py, PyAny>> {
    PyModule::import(py, "json")?.call_method1("loads", (value.to_string(),))
}
