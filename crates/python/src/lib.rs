//! The `sortfirst` Python package's native module: numpy volumes in, RGBA8 numpy images out,
//! over the library facade (`crates/sortfirst`). The Python side (`python/sortfirst`)
//! re-exports it with type stubs.

mod camera;
mod errors;
mod renderer;
mod transfer;
mod volume;

use pyo3::prelude::*;

/// A triple as Python shows it: a tuple.
fn triple([x, y, z]: [f32; 3]) -> (f32, f32, f32) {
    (x, y, z)
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<volume::PyVolume>()?;
    m.add_class::<renderer::PyRenderer>()?;
    m.add_class::<transfer::PyTransferFunction>()?;
    m.add_class::<camera::PyCamera>()?;
    m.add_function(wrap_pyfunction!(volume::open, m)?)?;
    m.add_function(wrap_pyfunction!(volume::time_points, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
