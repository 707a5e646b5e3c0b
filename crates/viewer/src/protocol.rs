//! The messages between the page and the server.
//!
//! The page sends JSON text ([`ClientMessage`]); the server answers with JSON text (`hello`
//! when the page connects, `error` for a message it cannot use) and with frames as binary
//! messages: a little-endian `u32` length, that many bytes of JSON ([`FrameHeader`]), then the
//! encoded image (JPEG while interacting, PNG for the still).

use serde::{Deserialize, Serialize};
use sortfirst::Camera;

/// The largest message the server reads from a page (a ParaView preset of thousands of nodes
/// fits; anything larger is refused and closes nothing but that message).
pub const MAX_MESSAGE_BYTES: usize = 256 * 1024;

/// The largest image side a page may ask for.
pub const MAX_SIDE: u32 = 4096;

/// What a page sends.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ClientMessage {
    /// Render this view. A newer request of the same page replaces one not yet started.
    Render(RenderRequest),
}

/// One view to render.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RenderRequest {
    /// The page's number for the request, echoed in the frame.
    pub seq: u64,
    /// The camera, as `--camera` JSON (VTK names), in the volume's world space.
    pub camera: Camera,
    /// The full-resolution size of the view (the canvas) in pixels.
    pub width: u32,
    pub height: u32,
    /// The user is dragging or scrolling: a fast reduced frame; otherwise the full still.
    #[serde(default)]
    pub interacting: bool,
    /// The transfer function.
    pub tf: TfChoice,
    /// Blinn–Phong shading with a headlight.
    #[serde(default)]
    pub shade: bool,
    /// Volumetric shadows by half-angle slicing on the hybrid partition (`--shadows`, its
    /// default light), which is what lights them: `shade` is then not used.
    #[serde(default)]
    pub shadows: bool,
    /// Colour behind the volume, r, g, b in [0, 1].
    #[serde(default)]
    pub background: [f32; 3],
    /// Crop box `[lo, hi]` as fractions of the volume's extent along its index axes.
    #[serde(default)]
    pub crop: Option<[[f32; 3]; 2]>,
    /// Clip plane `[point, normal]` in world space; the side the normal points to is shown.
    #[serde(default)]
    pub clip_plane: Option<[[f32; 3]; 2]>,
}

/// A transfer function: a built-in preset by name, or a ParaView preset (one object, or a
/// list whose first preset is taken), optionally with its x range moved to `window`
/// (window/level).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TfChoice {
    #[serde(default)]
    pub preset: Option<String>,
    #[serde(default)]
    pub paraview: Option<serde_json::Value>,
    /// The data values the preset's first and last node move to.
    #[serde(default)]
    pub window: Option<[f64; 2]>,
}

/// What the server sends when a page connects.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Hello {
    #[serde(rename = "type")]
    pub kind: String,
    /// The volume's name (its file name) and shape.
    pub volume: String,
    pub dims: [usize; 3],
    /// The camera `sortfirst render` uses without `--camera`.
    pub default_camera: Camera,
    /// The built-in presets, as ParaView preset JSON (a list).
    pub presets: serde_json::Value,
    /// The transfer function the command line gave.
    pub tf: TfChoice,
    /// The histogram of the samples in data units: `bins` counts over `[lo, hi]`.
    pub histogram: Histogram,
    /// The units that render: how many, where, and how the screen is balanced among them
    /// (`balance`: sort-first's balancer, `cost`, `ray-length`, `performance` or `static`).
    pub units: usize,
    pub cluster: String,
    pub distribution: String,
    #[serde(default)]
    pub balance: Option<String>,
}

/// Sample counts over equal bins of a value range.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Histogram {
    pub range: [f64; 2],
    pub bins: Vec<u64>,
}

/// What the server says about a message it could not use; the connection stays open.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ErrorReply {
    #[serde(rename = "type")]
    pub kind: String,
    pub message: String,
}

impl ErrorReply {
    pub fn new(message: impl Into<String>) -> Self {
        Self { kind: "error".into(), message: message.into() }
    }
}

/// The header of a frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameHeader {
    /// The request's `seq`.
    pub seq: u64,
    /// The image's size (reduced while interacting).
    pub width: usize,
    pub height: usize,
    /// `interactive` (reduced, lossy) or `still` (full size, lossless).
    pub quality: Quality,
    /// `jpeg` or `png`.
    pub format: String,
    /// Wall time of the frame on the units, and of encoding it.
    pub render_ms: f64,
    pub encode_ms: f64,
    /// The frame's stages (balance, render, gather…) and the slowest unit's compute time in
    /// each (ms).
    pub stages: Vec<(String, f64)>,
    /// Each unit's part (sort-first): its screen rectangle in this image's pixels and what it
    /// did.
    pub units: Vec<UnitReport>,
}

/// The two qualities of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Quality {
    Interactive,
    Still,
}

/// One unit's part of a frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UnitReport {
    pub rank: usize,
    /// x0, y0, width, height.
    pub region: [usize; 4],
    pub render_ms: f64,
    pub load_ms: f64,
    pub bricks: usize,
    pub loaded: usize,
    pub cache_hits: usize,
    pub cache_misses: usize,
}

/// A frame as the binary message the page reads.
pub fn encode_frame(header: &FrameHeader, image: &[u8]) -> Vec<u8> {
    let json = serde_json::to_vec(header).expect("a frame header serialises");
    let mut out = Vec::with_capacity(4 + json.len() + image.len());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(image);
    out
}

/// The header and image of a binary frame message, or `None` if it is not one.
pub fn decode_frame(bytes: &[u8]) -> Option<(FrameHeader, &[u8])> {
    let len = u32::from_le_bytes(bytes.get(..4)?.try_into().ok()?) as usize;
    let json = bytes.get(4..4 + len)?;
    Some((serde_json::from_slice(json).ok()?, &bytes[4 + len..]))
}

/// Checks a request the page sent can be rendered: a sane size, a camera that makes a view.
pub fn check_request(r: &RenderRequest) -> Result<(), String> {
    if r.width == 0 || r.height == 0 || r.width > MAX_SIDE || r.height > MAX_SIDE {
        return Err(format!("size {}x{}: each side must be 1 to {MAX_SIDE}", r.width, r.height));
    }
    r.camera.validate(std::path::Path::new("camera")).map_err(|e| e.to_string())?;
    if r.background.iter().any(|c| !(0.0..=1.0).contains(c)) {
        return Err(format!("background {:?}: each channel in [0, 1]", r.background));
    }
    sortfirst::render::Clip { crop: r.crop, plane: r.clip_plane }.check()?;
    if r.tf.preset.is_some() == r.tf.paraview.is_some() {
        return Err("tf: give one of `preset` (a built-in name) or `paraview` (a preset object)".into());
    }
    if let Some([lo, hi]) = r.tf.window {
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(format!("tf window [{lo}, {hi}]: finite, low below high"));
        }
    }
    Ok(())
}
