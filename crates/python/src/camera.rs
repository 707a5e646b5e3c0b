//! `sortfirst.Camera`: VTK's camera (position, focal point, view up, vertical view angle,
//! optional parallel projection), the same fields as the command line's `--camera` JSON, with
//! VTK's moves (azimuth, elevation, roll, dolly, zoom, pan).

use crate::errors::{from_chain, value_error};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyModule};
use sortfirst::Camera;
use std::path::{Path, PathBuf};

/// A camera in VTK's conventions; world coordinates are the volume's (sample `(i, j, k)` at
/// `origin + (i, j, k) * spacing`).
#[pyclass(module = "sortfirst", name = "Camera", from_py_object)]
#[derive(Clone)]
pub struct PyCamera {
    pub camera: Camera,
}

impl PyCamera {
    fn checked(camera: Camera) -> PyResult<Self> {
        camera.validate(Path::new("camera")).map_err(|e| from_chain(&e))?;
        Ok(Self { camera })
    }
}

#[pymethods]
impl PyCamera {
    #[new]
    #[pyo3(signature = (position, focal_point, view_up=(0.0, 0.0, 1.0), view_angle=30.0, parallel_projection=false, parallel_scale=1.0))]
    #[pyo3(
        text_signature = "(position, focal_point, view_up=(0.0, 0.0, 1.0), view_angle=30.0, parallel_projection=False, parallel_scale=1.0)"
    )]
    fn new(
        position: [f32; 3],
        focal_point: [f32; 3],
        view_up: (f32, f32, f32),
        view_angle: f32,
        parallel_projection: bool,
        parallel_scale: f32,
    ) -> PyResult<Self> {
        Self::checked(Camera {
            position,
            focal_point,
            view_up: view_up.into(),
            view_angle,
            parallel_projection,
            parallel_scale,
            mirrored: false,
        })
    }

    /// A camera from a dict with the fields of camera JSON (`position`, `focal_point`,
    /// `view_up`, optional `view_angle`, `parallel_projection`, `parallel_scale`).
    #[staticmethod]
    fn from_dict(value: &Bound<'_, PyDict>) -> PyResult<Self> {
        camera_from_mapping(value.as_any()).map(|camera| Self { camera })
    }

    /// A camera JSON file, as `--camera` reads it.
    #[staticmethod]
    fn from_file(path: PathBuf) -> PyResult<Self> {
        Camera::from_json_file(&path).map(|camera| Self { camera }).map_err(|e| from_chain(&e))
    }

    /// The camera as a dict (the fields of camera JSON).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        PyModule::import(py, "json")?.call_method1("loads", (self.camera.to_json(),))
    }

    /// The camera as camera JSON text (what `--camera` reads).
    fn to_json(&self) -> String {
        self.camera.to_json()
    }

    #[getter]
    fn position(&self) -> (f32, f32, f32) {
        crate::triple(self.camera.position)
    }
    #[setter]
    fn set_position(&mut self, v: [f32; 3]) -> PyResult<()> {
        self.update(|c| c.position = v)
    }
    #[getter]
    fn focal_point(&self) -> (f32, f32, f32) {
        crate::triple(self.camera.focal_point)
    }
    #[setter]
    fn set_focal_point(&mut self, v: [f32; 3]) -> PyResult<()> {
        self.update(|c| c.focal_point = v)
    }
    #[getter]
    fn view_up(&self) -> (f32, f32, f32) {
        crate::triple(self.camera.view_up)
    }
    #[setter]
    fn set_view_up(&mut self, v: [f32; 3]) -> PyResult<()> {
        self.update(|c| c.view_up = v)
    }
    /// Vertical field of view in degrees (perspective projection).
    #[getter]
    fn view_angle(&self) -> f32 {
        self.camera.view_angle
    }
    #[setter]
    fn set_view_angle(&mut self, v: f32) -> PyResult<()> {
        self.update(|c| c.view_angle = v)
    }
    #[getter]
    fn parallel_projection(&self) -> bool {
        self.camera.parallel_projection
    }
    #[setter]
    fn set_parallel_projection(&mut self, v: bool) -> PyResult<()> {
        self.update(|c| c.parallel_projection = v)
    }
    /// Half the view height in world units (parallel projection).
    #[getter]
    fn parallel_scale(&self) -> f32 {
        self.camera.parallel_scale
    }
    #[setter]
    fn set_parallel_scale(&mut self, v: f32) -> PyResult<()> {
        self.update(|c| c.parallel_scale = v)
    }

    /// Distance from the position to the focal point.
    #[getter]
    fn distance(&self) -> f32 {
        self.camera.distance()
    }

    /// Rotates the position about the view up through the focal point (degrees), as VTK.
    fn azimuth(mut slf: PyRefMut<'_, Self>, degrees: f32) -> PyResult<PyRefMut<'_, Self>> {
        slf.update(|c| {
            c.azimuth(degrees);
        })?;
        Ok(slf)
    }

    /// Rotates the position (and the view up with it) about the right axis through the focal
    /// point (degrees), as VTK's Elevation then OrthogonalizeViewUp.
    fn elevation(mut slf: PyRefMut<'_, Self>, degrees: f32) -> PyResult<PyRefMut<'_, Self>> {
        slf.update(|c| {
            c.elevation(degrees);
        })?;
        Ok(slf)
    }

    /// Rotates the view up about the view direction (degrees), as VTK.
    fn roll(mut slf: PyRefMut<'_, Self>, degrees: f32) -> PyResult<PyRefMut<'_, Self>> {
        slf.update(|c| {
            c.roll(degrees);
        })?;
        Ok(slf)
    }

    /// Moves the position towards the focal point by `factor` (> 1: closer), as VTK.
    fn dolly(mut slf: PyRefMut<'_, Self>, factor: f32) -> PyResult<PyRefMut<'_, Self>> {
        slf.update(|c| {
            c.dolly(factor);
        })?;
        Ok(slf)
    }

    /// Narrows the view angle (or the parallel scale) by `factor` (> 1: zoom in), as VTK.
    fn zoom(mut slf: PyRefMut<'_, Self>, factor: f32) -> PyResult<PyRefMut<'_, Self>> {
        slf.update(|c| {
            c.zoom(factor);
        })?;
        Ok(slf)
    }

    /// Moves position and focal point by `dx` along the image's right and `dy` along its up
    /// (world units in the view plane).
    fn pan(mut slf: PyRefMut<'_, Self>, dx: f32, dy: f32) -> PyResult<PyRefMut<'_, Self>> {
        slf.update(|c| {
            c.pan(dx, dy);
        })?;
        Ok(slf)
    }

    fn __repr__(&self) -> String {
        let c = &self.camera;
        format!(
            "Camera(position={:?}, focal_point={:?}, view_up={:?}, view_angle={})",
            c.position, c.focal_point, c.view_up, c.view_angle
        )
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.camera == other.camera
    }
}

impl PyCamera {
    /// Applies `change` and keeps it only if the camera stays usable.
    fn update(&mut self, change: impl FnOnce(&mut Camera)) -> PyResult<()> {
        let mut c = self.camera.clone();
        change(&mut c);
        self.camera = Self::checked(c)?.camera;
        Ok(())
    }
}

/// A camera from a mapping with the fields of camera JSON, checked.
fn camera_from_mapping(value: &Bound<'_, PyAny>) -> PyResult<Camera> {
    let json: String = PyModule::import(value.py(), "json")?.call_method1("dumps", (value,))?.extract()?;
    let camera: Camera = serde_json::from_str(&json).map_err(|e| value_error(format!("camera: {e} (in {json})")))?;
    PyCamera::checked(camera).map(|c| c.camera)
}

/// A camera argument: a `Camera` or a dict with the fields of camera JSON.
pub fn camera(arg: &Bound<'_, PyAny>) -> PyResult<Camera> {
    if let Ok(c) = arg.cast::<PyCamera>() {
        return Ok(c.borrow().camera.clone());
    }
    if arg.is_instance_of::<PyDict>() {
        return camera_from_mapping(arg);
    }
    Err(value_error(format!(
        "camera: expected a Camera or a dict with position, focal_point and view_up, got {}",
        arg.get_type().name().map(|n| n.to_string()).unwrap_or_default()
    )))
}
