//! Files the tool writes: PNG images and JSON/CSV/Markdown reports, through the one output
//! writer of `sortfirst_volume::output` (a temporary name renamed into place; a FIFO, a device
//! or `-` written in place; a directory or socket refused). The check every command makes of
//! its outputs before it starts working, and the text writer, are the benchmarks' too
//! (`sortfirst_bench::output`).

use anyhow::Result;
use std::path::Path;

pub use sortfirst_bench::output::{check_outputs, write_text, Kind};

/// Writes an RGBA8 image (as every distribution gives it) as an 8-bit RGB PNG, dropping alpha.
pub fn write_png_rgba8(path: &Path, width: usize, height: usize, rgba: &[u8]) -> Result<()> {
    Ok(sortfirst::write_png_rgb(path, width, height, &sortfirst::rgb_of(rgba))?)
}

/// A frame sink of the library from one of the tool's closures: its error, with every cause,
/// becomes the library's sink error.
pub fn sink<T>(mut f: impl FnMut(T) -> Result<()>) -> impl FnMut(T) -> Result<(), sortfirst::SinkError> {
    move |frame| f(frame).map_err(|e| format!("{e:#}").into())
}
