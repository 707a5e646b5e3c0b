//! A rendered image as 8-bit RGBA, and its PNG file written through the project's output
//! writer (a temporary renamed into place; a FIFO, device or `-` written in place).

use crate::error::Error;
use sortfirst_volume::output::OutputFile;
use std::path::Path;

/// An 8-bit RGBA image, row-major from the top, the background composited behind the volume
/// (colours as they are: no gamma).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbaImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height * 4` bytes.
    pub pixels: Vec<u8>,
}

impl RgbaImage {
    /// The colours without alpha (what a PNG of `sortfirst render` holds).
    pub fn to_rgb8(&self) -> Vec<u8> {
        rgb_of(&self.pixels)
    }

    /// Writes the image as an 8-bit RGB PNG (opaque: alpha dropped), byte for byte as
    /// `sortfirst render` writes it.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<(), Error> {
        write_png_rgb(path.as_ref(), self.width, self.height, &self.to_rgb8())
    }
}

/// RGB of RGBA8 pixels.
pub fn rgb_of(rgba: &[u8]) -> Vec<u8> {
    rgba.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect()
}

/// 8-bit RGB pixels as the bytes of a PNG file: what `sortfirst render` writes, so that any
/// other place that sends an image (the viewer's stills) sends the same bytes.
pub fn encode_png_rgb(width: usize, height: usize, rgb: &[u8]) -> Result<Vec<u8>, png::EncodingError> {
    let mut bytes = Vec::new();
    let mut enc = png::Encoder::new(&mut bytes, width as u32, height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header()?;
    w.write_image_data(rgb)?;
    w.finish()?;
    Ok(bytes)
}

/// Writes 8-bit RGB pixels as a PNG through the output writer.
pub fn write_png_rgb(path: &Path, width: usize, height: usize, rgb: &[u8]) -> Result<(), Error> {
    (|| -> std::io::Result<()> {
        let bytes = encode_png_rgb(width, height, rgb).map_err(std::io::Error::other)?;
        let mut out = OutputFile::create(path).map_err(std::io::Error::other)?;
        std::io::Write::write_all(&mut out, &bytes)?;
        out.commit().map_err(std::io::Error::other)?;
        Ok(())
    })()
    .map_err(|source| Error::Write { path: path.into(), source })
}
