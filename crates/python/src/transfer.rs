//! `sortfirst.TransferFunction`: a built-in preset, a ParaView preset file, or ParaView's flat
//! node lists given in code.

use crate::errors::{from_chain, value_error};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyModule};
use sortfirst::scene::{ColorSpace, SceneError};
use sortfirst::TransferFunction;
use std::path::{Path, PathBuf};

/// A transfer function: colour and opacity nodes over data values (after the volume's value
/// scale, e.g. Hounsfield units for CT), in ParaView's conventions.
#[pyclass(module = "sortfirst", name = "TransferFunction", frozen, from_py_object)]
#[derive(Clone)]
pub struct PyTransferFunction {
    pub tf: TransferFunction,
}

#[pymethods]
impl PyTransferFunction {
    /// A built-in preset by name (see `TransferFunction.presets()`).
    #[staticmethod]
    fn from_preset(name: &str) -> PyResult<Self> {
        let tf = TransferFunction::builtin_preset(name).map_err(|e| from_chain(&e))?;
        Ok(Self { tf })
    }

    /// The preset named `name` (default: the first) of a ParaView preset JSON file.
    #[staticmethod]
    #[pyo3(signature = (path, name=None))]
    fn from_file(path: PathBuf, name: Option<&str>) -> PyResult<Self> {
        let tf = TransferFunction::from_json_file(&path, name).map_err(|e| from_chain(&e))?;
        Ok(Self { tf })
    }

    /// ParaView's flat lists: `rgb_points` as `x, r, g, b, ...` and `points` as
    /// `x, opacity, midpoint, sharpness, ...` (data units; colours, opacities, midpoints and
    /// sharpness in [0, 1]); `color_space` one of RGB, HSV, Lab, Diverging.
    #[staticmethod]
    #[pyo3(signature = (rgb_points, points, color_space="RGB", name=""))]
    fn from_points(rgb_points: Vec<f64>, points: Vec<f64>, color_space: &str, name: &str) -> PyResult<Self> {
        let space = ColorSpace::from_paraview(color_space, false).ok_or_else(|| {
            value_error(format!("color_space {color_space:?}: use one of {}", ColorSpace::PARAVIEW_NAMES.join(", ")))
        })?;
        let tf = TransferFunction::from_points(name, space, &rgb_points, &points).map_err(|e| from_chain(&e))?;
        Ok(Self { tf })
    }

    /// A preset as a dict, as ParaView's JSON holds it (`RGBPoints`, `Points`, optional
    /// `ColorSpace` and `Name`).
    #[staticmethod]
    fn from_dict(value: &Bound<'_, PyDict>) -> PyResult<Self> {
        transfer_function(value.as_any()).map(|tf| Self { tf })
    }

    /// The names of the built-in presets.
    #[staticmethod]
    fn presets() -> Vec<&'static str> {
        TransferFunction::builtin_names().to_vec()
    }

    /// The preset's name.
    #[getter]
    fn name(&self) -> &str {
        &self.tf.name
    }

    /// The colour nodes as ParaView's flat `RGBPoints` list.
    #[getter]
    fn rgb_points(&self) -> Vec<f64> {
        self.tf.colors.iter().flat_map(|c| [c.x, c.rgb[0], c.rgb[1], c.rgb[2]]).collect()
    }

    /// The opacity nodes as ParaView's flat `Points` list.
    #[getter]
    fn points(&self) -> Vec<f64> {
        self.tf.opacities.iter().flat_map(|o| [o.x, o.opacity, o.midpoint, o.sharpness]).collect()
    }

    /// The data range its nodes span, `(lo, hi)`.
    #[getter]
    fn x_range(&self) -> (f64, f64) {
        self.tf.x_range()
    }

    /// The same function with its nodes moved from the data range `src` to `dst` (e.g. a u8
    /// preset for f32 data in [0, 1]: `tf.rescaled((0, 255), (0, 1))`).
    fn rescaled(&self, src: (f64, f64), dst: (f64, f64)) -> Self {
        Self { tf: self.tf.rescaled(src, dst) }
    }

    fn __repr__(&self) -> String {
        format!(
            "TransferFunction({:?}: {} colour and {} opacity nodes over {:?})",
            self.tf.name,
            self.tf.colors.len(),
            self.tf.opacities.len(),
            self.tf.x_range()
        )
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.tf == other.tf
    }
}

/// A transfer function argument: a `TransferFunction`, a built-in preset name, the path of a
/// ParaView preset file (the command line's `--tf`), or a preset as a dict (`RGBPoints`,
/// `Points`, optional `ColorSpace`, `Name`: what ParaView's JSON holds).
pub fn transfer_function(arg: &Bound<'_, PyAny>) -> PyResult<TransferFunction> {
    if let Ok(tf) = arg.cast::<PyTransferFunction>() {
        return Ok(tf.get().tf.clone());
    }
    if arg.is_instance_of::<PyDict>() {
        let json: String = PyModule::import(arg.py(), "json")?.call_method1("dumps", (arg,))?.extract()?;
        return TransferFunction::from_json_str(&json, None, Path::new("tf")).map_err(|e| from_chain(&e));
    }
    let spec: String = arg.call_method0("__fspath__").unwrap_or_else(|_| arg.clone()).extract().map_err(|_| {
        value_error(format!(
            "tf: expected a TransferFunction, a preset name, a preset file or a preset dict, got {}",
            arg.get_type().name().map(|n| n.to_string()).unwrap_or_default()
        ))
    })?;
    TransferFunction::from_name_or_file(&spec, None).map_err(|e| match e {
        SceneError::UnknownTransferFunction { spec, available } => {
            value_error(format!("tf {spec:?}: no such file, and not a built-in preset (built-ins: {available})"))
        }
        e => from_chain(&e),
    })
}
