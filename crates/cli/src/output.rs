//! Files the tool writes: PNG images and JSON/CSV/Markdown reports, each written to a temporary
//! name and renamed into place, so an interrupted run never leaves a half-written file.

use anyhow::{Context, Result};
use sortfirst_render::Image;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes `bytes` through `write` into a temporary sibling of `path`, then renames it.
pub fn write_atomically(path: &Path, write: impl FnOnce(&mut std::fs::File) -> Result<()>) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create directory {}", dir.display()))?;
    }
    let name = path.file_name().with_context(|| format!("{} is not a file path", path.display()))?;
    let tmp: PathBuf = path.with_file_name(format!(".{}.tmp-{}", name.to_string_lossy(), std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
        write(&mut f)?;
        f.flush()?;
        Ok(())
    })();
    match result {
        Ok(()) => std::fs::rename(&tmp, path)
            .with_context(|| format!("cannot rename {} to {}", tmp.display(), path.display())),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

/// Writes an image as an 8-bit RGB PNG (opaque: the background is composited in).
pub fn write_png(path: &Path, image: &Image) -> Result<()> {
    write_png_rgb(path, image.width, image.height, &image.to_rgb8())
}

/// Writes an RGBA8 image (as the cluster gathers it) as an 8-bit RGB PNG, dropping alpha.
pub fn write_png_rgba8(path: &Path, width: usize, height: usize, rgba: &[u8]) -> Result<()> {
    let rgb: Vec<u8> = rgba.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
    write_png_rgb(path, width, height, &rgb)
}

fn write_png_rgb(path: &Path, width: usize, height: usize, rgb: &[u8]) -> Result<()> {
    write_atomically(path, |f| {
        let mut enc = png::Encoder::new(std::io::BufWriter::new(f), width as u32, height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header()?;
        w.write_image_data(rgb)?;
        w.finish()?;
        Ok(())
    })
    .with_context(|| format!("writing {}", path.display()))
}

/// Writes text (JSON, Markdown, CSV).
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    write_atomically(path, |f| Ok(f.write_all(text.as_bytes())?)).with_context(|| format!("writing {}", path.display()))
}
