//! `sortfirst.Volume` (samples from a numpy array) and `sortfirst.open` (any volume file or
//! brick store that the command line reads).

use crate::errors::{from_chain, to_py, value_error};
use numpy::ndarray::{ArrayViewD, Axis};
use numpy::{dtype, Element, IntoPyArray, PyArray2, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods};
use numpy::{PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{IntoPyDict, PyModule};
use sortfirst::volume::{formats, Affine, Scalar, ScalarType, ValueScale, VoxelData};
use sortfirst::{Volume, VolumeHeader, VolumeView};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Where a volume's samples are: ours in memory, the caller's numpy array (read in place when
/// bricking), or a brick store read brick by brick by the units.
pub enum Samples {
    Memory(Arc<Volume>),
    /// An array whose memory order is x fastest, y, then z; `xyz`: its axes are x, y, z.
    Array {
        array: Py<PyUntypedArray>,
        xyz: bool,
    },
    Store(PathBuf),
}

/// A volume: samples on a regular grid, with their spacing and origin in world units.
///
/// `Volume(array, spacing=(1, 1, 1), origin=(0, 0, 0), axes="zyx", affine=None)`: a volume
/// from a 3-D numpy array of uint8, uint16, int16 or float32 samples (NaN and infinities
/// refused). `axes` names the array's axes from first to last: "zyx" (numpy's and zarr's
/// order, x varying fastest) or "xyz" (nibabel's order); `spacing` and `origin` are given in
/// the same order.
/// Sample `(i, j, k)` (along x, y, z) lies at `origin + (i, j, k) * spacing` in the grid.
/// `affine`, a 4×4 array-like, places it in the world (RAS): it maps the index `(i, j, k)`
/// along x, y, z to world, whatever `axes` says, as nibabel's `img.affine` does for its
/// `(x, y, z)` arrays (pass `img.affine` with `img.get_fdata()` and `axes="xyz"`, or with its
/// transpose and `axes="zyx"`). An array
/// whose memory order is x fastest (C-ordered "zyx", Fortran-ordered "xyz") is not copied:
/// each `Renderer` made from the volume bricks it as it is then; another order is copied
/// now.
#[pyclass(module = "sortfirst", name = "Volume", frozen)]
pub struct PyVolume {
    pub samples: Samples,
    pub header: VolumeHeader,
}

/// The axis orders an array may have: the first is the slowest-varying.
const AXES: &[&str] = &["zyx", "xyz"];

#[pymethods]
impl PyVolume {
    #[new]
    #[pyo3(signature = (array, spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0), axes="zyx", affine=None))]
    #[pyo3(text_signature = "(array, spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0), axes='zyx', affine=None)")]
    fn new(
        array: &Bound<'_, PyAny>,
        spacing: (f32, f32, f32),
        origin: (f32, f32, f32),
        axes: &str,
        affine: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let xyz = match axes {
            "zyx" => false,
            "xyz" => true,
            _ => return Err(value_error(format!("axes {axes:?}: use one of {}", AXES.join(", ")))),
        };
        let in_xyz = |t: (f32, f32, f32)| if xyz { [t.0, t.1, t.2] } else { [t.2, t.1, t.0] };
        let affine = affine.map(affine_of).transpose()?;
        let array = as_ndarray(array)?;
        from_array(&array, xyz, in_xyz(spacing), in_xyz(origin), affine)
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

    /// The 4×4 index-to-world affine (RAS, float64), as nibabel's `img.affine`: it maps the
    /// index `(i, j, k)` along x, y, z to world. The file's (or the one given to `Volume`), else
    /// the grid's, `diag(spacing)` with `origin` as translation.
    #[getter]
    fn affine<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        numpy::ndarray::arr2(&self.header.world_affine().matrix()).into_pyarray(py)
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

    /// The world box `((x0, y0, z0), (x1, y1, z1))` that holds every sample: where the
    /// volume's affine puts its corners (RAS), else its grid from the first to the last sample.
    #[getter]
    fn bounds(&self) -> ((f32, f32, f32), (f32, f32, f32)) {
        let (lo, hi) = self.header.world_box();
        (crate::triple(lo.map(|v| v as f32)), crate::triple(hi.map(|v| v as f32)))
    }

    /// The samples as a new numpy array of shape `(z, y, x)` (not for a brick store).
    fn to_numpy<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let volume = match &self.samples {
            Samples::Memory(volume) => volume,
            Samples::Array { array, xyz } => {
                let a = array.bind(py).as_any().clone();
                let zyx = if *xyz { a.call_method0("transpose")? } else { a };
                let kwargs = [("copy", true)].into_py_dict(py)?;
                return PyModule::import(py, "numpy")?.getattr("array")?.call((zyx,), Some(&kwargs));
            }
            Samples::Store(_) => {
                return Err(value_error("to_numpy: a brick store is read brick by brick, never whole"));
            }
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

/// Opens a volume file (NIfTI-1/-2 and their .hdr/.img pairs, Analyze 7.5, NRRD, MetaImage,
/// raw with a JSON sidecar), a DICOM series (a directory of slice files, a DICOMDIR, one file)
/// or a brick store (`sortfirst convert`'s Zarr directory), as the command line does. `time`
/// picks one volume of a 4-D file (from 0); without it such a file raises `ValueError` with its
/// count (`time_points(path)` tells it). `series` picks a DICOM series by UID or number; without
/// it a path holding several raises `ValueError` listing them.
#[pyfunction]
#[pyo3(signature = (path, time=None, series=None))]
pub fn open(py: Python<'_>, path: PathBuf, time: Option<usize>, series: Option<String>) -> PyResult<PyVolume> {
    if sortfirst::prepare::is_store(&path) {
        if time.is_some() || series.is_some() {
            return Err(value_error(format!(
                "time or series: {} is a brick store, which holds one volume",
                path.display()
            )));
        }
        let header = sortfirst::prepare::read_header(&path).map_err(to_py)?;
        return Ok(PyVolume { samples: Samples::Store(path), header });
    }
    let options = formats::ReadOptions { time, series };
    let volume = py
        .detach(|| formats::read_volume_with(&path, &options))
        .map_err(|e| to_py(sortfirst::Error::Read { path: path.clone(), source: e.into() }))?;
    let header = volume.header();
    Ok(PyVolume { samples: Samples::Memory(Arc::new(volume)), header })
}

/// How many volumes a file holds: 1, or the length of a 4-D series (1 for a brick store and a
/// DICOM series; `series` picks the DICOM series, whose headers are then read to check it).
#[pyfunction]
#[pyo3(signature = (path, series=None))]
pub fn time_points(path: PathBuf, series: Option<String>) -> PyResult<usize> {
    if sortfirst::prepare::is_store(&path) {
        return Ok(1);
    }
    let read =
        |e: sortfirst::volume::VolumeError| to_py(sortfirst::Error::Read { path: path.clone(), source: e.into() });
    if series.is_some() {
        formats::read_header_with(&path, &formats::ReadOptions { time: None, series }).map_err(read)?;
    }
    formats::time_points(&path).map_err(read)
}

/// `value` as a numpy array (`numpy.asarray` for other array-likes).
fn as_ndarray<'py>(value: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyUntypedArray>> {
    if let Ok(a) = value.cast::<PyUntypedArray>() {
        return Ok(a.clone());
    }
    let a = PyModule::import(value.py(), "numpy")?.call_method1("asarray", (value,))?;
    a.cast_into::<PyUntypedArray>().map_err(|e| value_error(format!("array: {e}")))
}

/// The affine of a 4×4 array-like (rows; the last `[0, 0, 0, 1]`), checked usable.
fn affine_of(value: &Bound<'_, PyAny>) -> PyResult<Affine> {
    let kwargs = [("dtype", "float64")].into_py_dict(value.py())?;
    let a = PyModule::import(value.py(), "numpy")?.getattr("asarray")?.call((value,), Some(&kwargs))?;
    let a: Bound<'_, PyArrayDyn<f64>> = a.cast_into().map_err(|e| value_error(format!("affine: {e}")))?;
    let m = a.readonly();
    let m = m.as_array();
    if m.shape() != [4, 4] || [m[[3, 0]], m[[3, 1]], m[[3, 2]], m[[3, 3]]] != [0.0, 0.0, 0.0, 1.0] {
        return Err(value_error(format!(
            "affine: expected a 4x4 matrix whose last row is [0, 0, 0, 1] (index to world), got shape {:?}",
            m.shape()
        )));
    }
    let affine = Affine {
        linear: std::array::from_fn(|r| std::array::from_fn(|c| m[[r, c]])),
        translation: std::array::from_fn(|r| m[[r, 3]]),
    };
    affine.check().map_err(|e| value_error(format!("affine: {e}")))?;
    Ok(affine)
}

/// The volume of a 3-D array whose axes are x, y, z (`xyz`) or z, y, x, with `spacing` and
/// `origin` in x, y, z and the index-to-world `affine`: the array itself when x varies fastest
/// in memory, else a copy.
fn from_array(
    array: &Bound<'_, PyUntypedArray>,
    xyz: bool,
    spacing: [f32; 3],
    origin: [f32; 3],
    affine: Option<Affine>,
) -> PyResult<PyVolume> {
    if array.ndim() != 3 {
        return Err(value_error(format!("array: a volume needs a 3-D array, this one has shape {:?}", array.shape())));
    }
    let scalar_type = scalar_type(array)?;
    let shape = array.shape();
    let dims = if xyz { [shape[0], shape[1], shape[2]] } else { [shape[2], shape[1], shape[0]] };
    let header = VolumeHeader { dims, spacing, origin, scalar_type, value_scale: ValueScale::default(), affine };
    header.validate_shape(Path::new("array"), "shape", "spacing").map_err(|e| from_chain(&e))?;
    let copied = match scalar_type {
        ScalarType::U8 => typed::<u8>(array, xyz, &header)?,
        ScalarType::U16 => typed::<u16>(array, xyz, &header)?,
        ScalarType::I16 => typed::<i16>(array, xyz, &header)?,
        ScalarType::F32 => typed::<f32>(array, xyz, &header)?,
    };
    let samples = match copied {
        Some(volume) => Samples::Memory(Arc::new(volume)),
        None => Samples::Array { array: array.clone().unbind(), xyz },
    };
    Ok(PyVolume { samples, header })
}

/// The sample type of `array`, if it is one a volume holds.
fn scalar_type(array: &Bound<'_, PyUntypedArray>) -> PyResult<ScalarType> {
    let py = array.py();
    let dt = array.dtype();
    for (t, equiv) in [
        (ScalarType::U8, dtype::<u8>(py)),
        (ScalarType::U16, dtype::<u16>(py)),
        (ScalarType::I16, dtype::<i16>(py)),
        (ScalarType::F32, dtype::<f32>(py)),
    ] {
        if dt.is_equiv_to(&equiv) {
            return Ok(t);
        }
    }
    Err(value_error(format!(
        "array: dtype {dt} is not supported; use uint8, uint16, int16 or float32 (e.g. array.astype(numpy.float32))"
    )))
}

/// Checks the samples of `array` (finite floats); `None` when they can be read in place,
/// else a copy in x-fastest order.
fn typed<T: Scalar + Element>(
    array: &Bound<'_, PyUntypedArray>,
    xyz: bool,
    header: &VolumeHeader,
) -> PyResult<Option<Volume>> {
    let array: &Bound<'_, PyArrayDyn<T>> = array.cast().map_err(|e| value_error(format!("array: {e}")))?;
    let readonly = array.readonly();
    let zyx = in_memory_order(readonly.as_array(), xyz);
    if let Some(s) = zyx.as_slice() {
        VolumeView::new(header.clone(), T::wrap_slice(s)).map_err(|e| from_chain(&e))?;
        return Ok(None);
    }
    let memory =
        || format!("array {:?} {} (a copy: its memory order is not x fastest)", header.dims, header.scalar_type);
    sortfirst::volume::memory::check_fits(&memory(), header.data_bytes()).map_err(|e| from_chain(&e))?;
    let data: Vec<T> = zyx.iter().copied().collect();
    VolumeView::new(header.clone(), T::wrap_slice(&data)).map_err(|e| from_chain(&e))?;
    Volume::new(header, T::wrap(data)).map(Some).map_err(|e| from_chain(&e))
}

/// The array's axes as z, y, x: the order in which x varies fastest when it is C-contiguous.
fn in_memory_order<T>(view: ArrayViewD<'_, T>, xyz: bool) -> ArrayViewD<'_, T> {
    if xyz {
        view.reversed_axes()
    } else {
        view
    }
}

/// Runs `f` on the samples of an array read in place (the GIL held, so that no Python code
/// writes them meanwhile), after checking it still has the volume's shape and layout.
pub fn with_array<R>(
    py: Python<'_>,
    array: &Py<PyUntypedArray>,
    xyz: bool,
    header: &VolumeHeader,
    f: impl FnOnce(&VolumeView) -> R,
) -> PyResult<R> {
    fn typed_view<T: Scalar + Element, R>(
        array: &Bound<'_, PyUntypedArray>,
        xyz: bool,
        header: &VolumeHeader,
        f: impl FnOnce(&VolumeView) -> R,
    ) -> PyResult<R> {
        let array: &Bound<'_, PyArrayDyn<T>> = array.cast().map_err(|e| value_error(format!("array: {e}")))?;
        let readonly = array.readonly();
        let zyx = in_memory_order(readonly.as_array(), xyz);
        let dims = [zyx.len_of(Axis(2)), zyx.len_of(Axis(1)), zyx.len_of(Axis(0))];
        let slice = zyx.as_slice().filter(|_| zyx.ndim() == 3 && dims == header.dims).ok_or_else(|| {
            value_error("array: its shape or memory layout changed since the Volume was made; make a new Volume")
        })?;
        let view = VolumeView::new(header.clone(), T::wrap_slice(slice)).map_err(|e| from_chain(&e))?;
        Ok(f(&view))
    }
    let a = array.bind(py);
    match header.scalar_type {
        ScalarType::U8 => typed_view::<u8, R>(a, xyz, header, f),
        ScalarType::U16 => typed_view::<u16, R>(a, xyz, header, f),
        ScalarType::I16 => typed_view::<i16, R>(a, xyz, header, f),
        ScalarType::F32 => typed_view::<f32, R>(a, xyz, header, f),
    }
}
