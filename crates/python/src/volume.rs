//! `sortfirst.Volume` (samples from a numpy array) and `sortfirst.open` (any volume file or
//! brick store that the command line reads).

use crate::errors::{from_chain, to_py, value_error};
use numpy::ndarray::{ArrayViewD, Axis};
use numpy::{dtype, PyArrayDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use numpy::{Element, IntoPyArray};
use numpy::{PyArrayDescrMethods, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyModule;
use sortfirst::volume::{formats, Scalar, ScalarType, ValueScale, VoxelData};
use sortfirst::{Volume, VolumeHeader};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Where a volume's samples are: in memory, or a brick store read brick by brick by the units.
#[derive(Clone)]
pub enum Samples {
    Memory(Arc<Volume>),
    Store(PathBuf),
}

/// A volume: samples on a regular grid, with their spacing and origin in world units.
#[pyclass(module = "sortfirst", name = "Volume", frozen)]
pub struct PyVolume {
    pub samples: Samples,
    pub header: VolumeHeader,
}

/// The axis orders an array may have: the first is the slowest-varying.
const AXES: &[&str] = &["zyx", "xyz"];

#[pymethods]
impl PyVolume {
    /// A volume from a 3-D numpy array of uint8, uint16, int16 or float32 samples. `axes`
    /// names the array's axes from first to last: "zyx" (numpy's and zarr's order, x varying
    /// fastest) or "xyz" (nibabel's order); `spacing` and `origin` are given in the same order.
    /// Sample `(i, j, k)` (along x, y, z) lies at `origin + (i, j, k) * spacing`.
    #[new]
    #[pyo3(signature = (array, spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0), axes="zyx"))]
    fn new(array: &Bound<'_, PyAny>, spacing: (f32, f32, f32), origin: (f32, f32, f32), axes: &str) -> PyResult<Self> {
        let xyz = match axes {
            "zyx" => false,
            "xyz" => true,
            _ => return Err(value_error(format!("axes {axes:?}: use one of {}", AXES.join(", ")))),
        };
        let in_xyz = |t: (f32, f32, f32)| if xyz { [t.0, t.1, t.2] } else { [t.2, t.1, t.0] };
        let array = as_ndarray(array)?;
        let volume = from_array(&array, xyz, in_xyz(spacing), in_xyz(origin))?;
        let header = volume.header();
        Ok(Self { samples: Samples::Memory(Arc::new(volume)), header })
    }

    /// Samples along x, y and z.
    #[getter]
    fn dims(&self) -> (usize, usize, usize) {
        let [x, y, z] = self.header.dims;
        (x, y, z)
    }

    /// The shape of `to_numpy()`: `(z, y, x)`.
    #[getter]
    fn shape(&self) -> (usize, usize, usize) {
        let [x, y, z] = self.header.dims;
        (z, y, x)
    }

    /// World distance between samples along x, y and z.
    #[getter]
    fn spacing(&self) -> (f32, f32, f32) {
        crate::triple(self.header.spacing)
    }

    /// World position of sample (0, 0, 0), in x, y, z.
    #[getter]
    fn origin(&self) -> (f32, f32, f32) {
        crate::triple(self.header.origin)
    }

    /// The stored sample type: "u8", "u16", "i16" or "f32".
    #[getter]
    fn dtype(&self) -> &'static str {
        self.header.scalar_type.name()
    }

    /// `(slope, intercept)` from stored values to data units (NIfTI's `scl_slope`/`scl_inter`);
    /// transfer functions are written in data units.
    #[getter]
    fn value_scale(&self) -> (f64, f64) {
        (self.header.value_scale.slope, self.header.value_scale.inter)
    }

    /// Whether the samples are a brick store, read brick by brick as frames need them.
    #[getter]
    fn is_store(&self) -> bool {
        matches!(self.samples, Samples::Store(_))
    }

    /// The world box `((x0, y0, z0), (x1, y1, z1))` from the first to the last sample.
    #[getter]
    fn bounds(&self) -> ((f32, f32, f32), (f32, f32, f32)) {
        let (lo, hi) = sortfirst::prepare::world_bounds(&self.header);
        (crate::triple(lo), crate::triple(hi))
    }

    /// The samples as a new numpy array of shape `(z, y, x)` (not for a brick store).
    fn to_numpy<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let Samples::Memory(volume) = &self.samples else {
            return Err(value_error("to_numpy: a brick store is read brick by brick, never whole"));
        };
        let [x, y, z] = volume.dims();
        fn typed<'py, T: Element + Copy>(py: Python<'py>, v: &[T], shape: [usize; 3]) -> PyResult<Bound<'py, PyAny>> {
            Ok(v.to_vec().into_pyarray(py).reshape(shape)?.into_any())
        }
        match volume.data() {
            VoxelData::U8(v) => typed(py, v, [z, y, x]),
            VoxelData::U16(v) => typed(py, v, [z, y, x]),
            VoxelData::I16(v) => typed(py, v, [z, y, x]),
            VoxelData::F32(v) => typed(py, v, [z, y, x]),
        }
    }

    fn __repr__(&self) -> String {
        let h = &self.header;
        format!(
            "Volume(dims={:?}, dtype={}, spacing={:?}, origin={:?}{})",
            h.dims,
            h.scalar_type,
            h.spacing,
            h.origin,
            if self.is_store() { ", brick store" } else { "" }
        )
    }
}

/// Opens a volume file (NIfTI, NRRD, MetaImage, VTK, raw with a sidecar) or a brick store
/// (`sortfirst convert`'s Zarr directory), as the command line does.
#[pyfunction]
pub fn open(py: Python<'_>, path: PathBuf) -> PyResult<PyVolume> {
    if sortfirst::prepare::is_store(&path) {
        let header = sortfirst::prepare::read_header(&path).map_err(to_py)?;
        return Ok(PyVolume { samples: Samples::Store(path), header });
    }
    let volume = py
        .detach(|| formats::read_volume(&path))
        .map_err(|e| to_py(sortfirst::Error::Read { path: path.clone(), source: e.into() }))?;
    let header = volume.header();
    Ok(PyVolume { samples: Samples::Memory(Arc::new(volume)), header })
}

/// `value` as a numpy array (`numpy.asarray` for other array-likes).
fn as_ndarray<'py>(value: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyUntypedArray>> {
    if let Ok(a) = value.cast::<PyUntypedArray>() {
        return Ok(a.clone());
    }
    let a = PyModule::import(value.py(), "numpy")?.call_method1("asarray", (value,))?;
    a.cast_into::<PyUntypedArray>().map_err(|e| value_error(format!("array: {e}")))
}

/// The volume of a 3-D array whose axes are x, y, z (`xyz`) or z, y, x, with `spacing` and
/// `origin` in x, y, z.
fn from_array(array: &Bound<'_, PyUntypedArray>, xyz: bool, spacing: [f32; 3], origin: [f32; 3]) -> PyResult<Volume> {
    if array.ndim() != 3 {
        return Err(value_error(format!("array: a volume needs a 3-D array, this one has shape {:?}", array.shape())));
    }
    let py = array.py();
    let dt = array.dtype();
    if dt.is_equiv_to(&dtype::<u8>(py)) {
        typed::<u8>(array, xyz, spacing, origin)
    } else if dt.is_equiv_to(&dtype::<u16>(py)) {
        typed::<u16>(array, xyz, spacing, origin)
    } else if dt.is_equiv_to(&dtype::<i16>(py)) {
        typed::<i16>(array, xyz, spacing, origin)
    } else if dt.is_equiv_to(&dtype::<f32>(py)) {
        typed::<f32>(array, xyz, spacing, origin)
    } else {
        Err(value_error(format!(
            "array: dtype {dt} is not supported; use uint8, uint16, int16 or float32 (e.g. array.astype(numpy.float32))"
        )))
    }
}

fn typed<T: Scalar + Element>(
    array: &Bound<'_, PyUntypedArray>,
    xyz: bool,
    spacing: [f32; 3],
    origin: [f32; 3],
) -> PyResult<Volume> {
    let array: &Bound<'_, PyArrayDyn<T>> = array.cast().map_err(|e| value_error(format!("array: {e}")))?;
    let readonly: PyReadonlyArrayDyn<'_, T> = array.readonly();
    let view = readonly.as_array();
    // Our order: x varies fastest, i.e. a C-ordered (z, y, x) array.
    let zyx: ArrayViewD<'_, T> = if xyz { view.reversed_axes() } else { view };
    let [nz, ny, nx] = [zyx.len_of(Axis(0)), zyx.len_of(Axis(1)), zyx.len_of(Axis(2))];
    let header =
        VolumeHeader { dims: [nx, ny, nz], spacing, origin, scalar_type: T::TYPE, value_scale: ValueScale::default() };
    let origin_name = Path::new("array");
    header.validate(origin_name, "shape", "spacing").map_err(|e| from_chain(&e))?;
    let data: Vec<T> = match zyx.as_slice() {
        Some(s) => s.to_vec(),
        None => zyx.iter().copied().collect(),
    };
    if T::TYPE == ScalarType::F32 {
        check_finite(&data, [nx, ny])?;
    }
    Volume::new(&header, T::wrap(data)).map_err(|e| from_chain(&e))
}

/// Refuses samples that are NaN or infinite, naming how many and where the first is.
fn check_finite<T: Scalar>(data: &[T], [nx, ny]: [usize; 2]) -> PyResult<()> {
    let bad = data.iter().filter(|v| !v.to_f32().is_finite()).count();
    if bad == 0 {
        return Ok(());
    }
    let first = data.iter().position(|v| !v.to_f32().is_finite()).unwrap_or(0);
    let (x, y, z) = (first % nx, first / nx % ny, first / (nx * ny));
    Err(value_error(format!(
        "array: {bad} samples are NaN or infinite (the first at x={x}, y={y}, z={z}); replace them first, e.g. \
         numpy.nan_to_num(array, nan=array[numpy.isfinite(array)].min())"
    )))
}
