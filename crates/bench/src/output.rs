//! The output rules of the `sortfirst` tool and its benchmarks: the check every command makes
//! of its outputs before it starts working, and the writers of reports and images, all through
//! the one output writer of `sortfirst_volume::output` (a temporary name renamed into place; a
//! FIFO, a device or `-` written in place; a directory or socket refused).

use anyhow::{bail, Context, Result};
use sortfirst_render::Image;
use sortfirst_volume::output::{self, OutputFile, Target};
use std::path::Path;

/// What an output path will receive.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A PNG image: a regular file's name must end `.png`, so the name says what it holds.
    Png,
    /// A text report (JSON, CSV, Markdown, SVG).
    Text,
}

/// Checks the outputs `(flag, path, kind)` of a command before any work is done: each may be
/// written by the output rules, a regular image file is named `.png`, and no two name the same
/// file. An output of `-` takes standard output; the messages then go to standard error.
pub fn check_outputs(outputs: &[(&str, &Path, Kind)]) -> Result<()> {
    for &(flag, path, kind) in outputs {
        let target = Target::of(path).with_context(|| format!("{flag} {}", path.display()))?;
        if kind == Kind::Png && matches!(target, Target::File(_)) && !has_extension(path, "png") {
            bail!(
                "{flag} {}: images are written as PNG; name the file .png (or give - for standard output)",
                path.display()
            );
        }
    }
    output::check_distinct(outputs.iter().map(|&(flag, path, _)| (flag, path)))?;
    if outputs.iter().any(|&(_, path, _)| Target::of(path).is_ok_and(|t| t == Target::Stdout)) {
        output::claim_stdout()?;
    }
    Ok(())
}

fn has_extension(path: &Path, ext: &str) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case(ext))
}

/// Writes an image as an 8-bit RGB PNG (opaque: the background is composited in).
pub fn write_png(path: &Path, image: &Image) -> Result<()> {
    Ok(sortfirst::write_png_rgb(path, image.width, image.height, &image.to_rgb8())?)
}

/// Writes text (JSON, Markdown, CSV, SVG).
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    OutputFile::write_all(path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))
}
