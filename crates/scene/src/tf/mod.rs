//! Transfer functions in ParaView's preset JSON: colour nodes `RGBPoints` (x, r, g, b)
//! interpolated in the preset's `ColorSpace` as vtkColorTransferFunction does, and opacity nodes
//! `Points` (x, opacity, midpoint, sharpness) with the semantics of VTK's `vtkPiecewiseFunction`.
//! `x` is in data units. Values outside the nodes clamp to the end nodes.
//!
//! Other fields ParaView writes (`Creator`, `NanColor`, `IndexedColors`, `Annotations`, ...)
//! are accepted and ignored; `HSVWrap` (0/1 or a boolean) is read for HSV.

mod builtin;
mod color;
mod piecewise;

pub use builtin::{BUILTIN_PRESETS_JSON, HU_RANGE};
pub use color::ColorSpace;

use crate::error::{parse_json_as, read_text, JsonKind, SceneError};
use piecewise::{locate, vtk_segment, Span};
use serde::Deserialize;
use std::path::Path;

/// An opacity node with VTK's midpoint and sharpness (towards the next node).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OpacityNode {
    pub x: f64,
    pub opacity: f64,
    pub midpoint: f64,
    pub sharpness: f64,
}

/// A colour node.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColorNode {
    pub x: f64,
    pub rgb: [f64; 3],
}

/// A transfer function: colour and opacity as functions of the data value.
///
/// Invariants: at least one colour node and one opacity node, each list sorted by `x`,
/// colours and opacities in `[0, 1]`, midpoints and sharpness in `[0, 1]`.
#[derive(Clone, Debug, PartialEq)]
pub struct TransferFunction {
    pub name: String,
    pub color_space: ColorSpace,
    pub colors: Vec<ColorNode>,
    pub opacities: Vec<OpacityNode>,
}

/// One preset as ParaView writes it (fields not listed are ignored).
#[derive(Deserialize)]
#[serde(rename_all = "PascalCase")]
struct PresetJson {
    name: Option<String>,
    color_space: Option<String>,
    #[serde(rename = "HSVWrap")]
    hsv_wrap: Option<serde_json::Value>,
    #[serde(rename = "RGBPoints")]
    rgb_points: Option<Vec<f64>>,
    points: Option<Vec<f64>>,
}

impl TransferFunction {
    /// Reads a ParaView preset file (one preset or a list) and picks the preset named `name`,
    /// or the first when `name` is `None`.
    pub fn from_json_file(path: &Path, name: Option<&str>) -> Result<Self, SceneError> {
        Self::from_json_str(&read_text(path)?, name, path)
    }

    /// Parses preset JSON text (one preset or a list) and picks the preset named `name`, or the
    /// first when `name` is `None`; `origin` names the text in errors.
    pub fn from_json_str(text: &str, name: Option<&str>, origin: &Path) -> Result<Self, SceneError> {
        // Parsed by its outer shape rather than as an untagged enum, so that serde's message
        // (with line and column) survives.
        let presets: Vec<PresetJson> = if text.trim_start().starts_with('[') {
            parse_json_as(text, origin, JsonKind::TransferFunction)?
        } else {
            vec![parse_json_as(text, origin, JsonKind::TransferFunction)?]
        };
        let preset = match name {
            None => presets.first(),
            Some(n) => presets.iter().find(|p| p.name.as_deref() == Some(n)),
        };
        match (preset, name) {
            (Some(p), _) => Self::from_preset(p, origin),
            (None, None) => Err(SceneError::field(origin, "presets", "the file holds no preset")),
            (None, Some(n)) => Err(SceneError::NoSuchPreset {
                path: origin.into(),
                name: n.to_string(),
                available: presets
                    .iter()
                    .map(|p| p.name.as_deref().unwrap_or("<unnamed>"))
                    .collect::<Vec<_>>()
                    .join(", "),
            }),
        }
    }

    fn from_preset(p: &PresetJson, path: &Path) -> Result<Self, SceneError> {
        let hsv_wrap = match &p.hsv_wrap {
            None => false,
            Some(serde_json::Value::Bool(b)) => *b,
            Some(v) if v.as_f64().is_some() => v.as_f64() != Some(0.0),
            Some(v) => return Err(SceneError::field(path, "HSVWrap", format!("`{v}` is not 0, 1 or a boolean"))),
        };
        let space = p.color_space.as_deref().unwrap_or("RGB");
        let color_space = ColorSpace::from_paraview(space, hsv_wrap).ok_or_else(|| {
            SceneError::field(
                path,
                "ColorSpace",
                format!("`{space}` is not supported (use one of {})", ColorSpace::PARAVIEW_NAMES.join(", ")),
            )
        })?;
        let rgb = p.rgb_points.as_deref().ok_or_else(|| {
            SceneError::field(
                path,
                "RGBPoints",
                "missing (a categorical preset with only `IndexedColors` cannot colour a volume)",
            )
        })?;
        let pts = p
            .points
            .as_deref()
            .ok_or_else(|| SceneError::field(path, "Points", "missing: a volume preset needs opacity points"))?;
        Self::from_lists(p.name.as_deref().unwrap_or_default(), color_space, rgb, pts, path)
    }

    /// A transfer function from ParaView's flat lists given in code: `rgb_points` as
    /// `x, r, g, b, ...` and `points` as `x, opacity, midpoint, sharpness, ...` (data units),
    /// checked as a preset file is.
    pub fn from_points(
        name: &str,
        color_space: ColorSpace,
        rgb_points: &[f64],
        points: &[f64],
    ) -> Result<Self, SceneError> {
        Self::from_lists(name, color_space, rgb_points, points, Path::new("the transfer function"))
    }

    fn from_lists(
        name: &str,
        color_space: ColorSpace,
        rgb: &[f64],
        pts: &[f64],
        path: &Path,
    ) -> Result<Self, SceneError> {
        let colors = quadruples(rgb, "RGBPoints", "x, r, g, b", path)?
            .map(|[x, r, g, b]| ColorNode { x, rgb: [r, g, b] })
            .collect();
        let opacities = quadruples(pts, "Points", "x, opacity, midpoint, sharpness", path)?
            .map(|[x, opacity, midpoint, sharpness]| OpacityNode { x, opacity, midpoint, sharpness })
            .collect();
        let tf = TransferFunction { name: name.to_string(), color_space, colors, opacities };
        tf.validate(path)?;
        Ok(tf)
    }

    /// Checks the invariants of the type.
    pub fn validate(&self, path: &Path) -> Result<(), SceneError> {
        if self.colors.is_empty() || self.opacities.is_empty() {
            return Err(SceneError::field(path, "RGBPoints/Points", "need at least one node each"));
        }
        if !finite_ascending(self.colors.iter().map(|c| c.x)) {
            return Err(SceneError::field(path, "RGBPoints", "x values must be finite and ascending"));
        }
        if !finite_ascending(self.opacities.iter().map(|o| o.x)) {
            return Err(SceneError::field(path, "Points", "x values must be finite and ascending"));
        }
        let unit = 0.0..=1.0;
        for c in &self.colors {
            if c.rgb.iter().any(|v| !unit.contains(v)) {
                return Err(SceneError::field(
                    path,
                    "RGBPoints",
                    format!("node at x = {}: colour components must be in [0, 1]", c.x),
                ));
            }
        }
        for o in &self.opacities {
            let problem = if !unit.contains(&o.opacity) {
                "opacity must be in [0, 1]"
            } else if !unit.contains(&o.midpoint) {
                "midpoint must be in [0, 1]"
            } else if !unit.contains(&o.sharpness) {
                "sharpness must be in [0, 1]"
            } else {
                continue;
            };
            return Err(SceneError::field(path, "Points", format!("node at x = {}: {problem}", o.x)));
        }
        Ok(())
    }

    /// Opacity at data value `x` (VTK piecewise-function semantics).
    pub fn opacity(&self, x: f64) -> f64 {
        let n = &self.opacities;
        match locate(n, x, |o| o.x) {
            Span::First => n[0].opacity,
            Span::Last => n[n.len() - 1].opacity,
            Span::Between { lower, s } => {
                let (a, b) = (n[lower], n[lower + 1]);
                vtk_segment(a.opacity, b.opacity, a.midpoint, a.sharpness, s)
            }
        }
    }

    /// Colour at data value `x`, interpolated in the function's colour space. (ParaView's
    /// `RGBPoints` carry no midpoint or sharpness, so the position between nodes is linear.)
    pub fn color(&self, x: f64) -> [f64; 3] {
        let n = &self.colors;
        match locate(n, x, |c| c.x) {
            Span::First => n[0].rgb,
            Span::Last => n[n.len() - 1].rgb,
            Span::Between { lower, s } => self.color_space.interpolate(n[lower].rgb, n[lower + 1].rgb, s),
        }
    }

    /// The data-value interval over which the function has nodes.
    pub fn x_range(&self) -> (f64, f64) {
        let lo = self.colors[0].x.min(self.opacities[0].x);
        let hi = self.colors[self.colors.len() - 1].x.max(self.opacities[self.opacities.len() - 1].x);
        (lo, hi)
    }

    /// The same function with every node's x mapped linearly from the interval `from` onto `to`
    /// (values outside `from` map by the same line), so that a preset made for one data range
    /// can be applied to data in another: `tf.color(v)` equals `tf.rescaled(from, to).color(v')`
    /// for `v'` the image of `v`. A reversed `to` mirrors the function (node order and midpoints
    /// are mirrored too, so the invariants hold and the curve shapes are kept).
    ///
    /// # Panics
    /// If `from` is empty (`from.0 == from.1`) or any bound is not finite.
    pub fn rescaled(&self, from: (f64, f64), to: (f64, f64)) -> TransferFunction {
        let finite = [from.0, from.1, to.0, to.1].iter().all(|v| v.is_finite());
        assert!(finite && from.0 != from.1, "rescaled: bad intervals {from:?} -> {to:?}");
        let scale = (to.1 - to.0) / (from.1 - from.0);
        let map = |x: f64| to.0 + (x - from.0) * scale;
        let mut colors: Vec<ColorNode> = self.colors.iter().map(|c| ColorNode { x: map(c.x), ..*c }).collect();
        let mut opacities: Vec<OpacityNode> =
            self.opacities.iter().map(|o| OpacityNode { x: map(o.x), ..*o }).collect();
        if scale < 0.0 {
            colors.reverse();
            // A segment's shape belongs to its lower node; mirrored, the other end of the
            // segment is the lower one, and the midpoint is measured from the other side.
            let shapes: Vec<(f64, f64)> = opacities.iter().map(|o| (o.midpoint, o.sharpness)).collect();
            opacities.reverse();
            let n = opacities.len();
            for (j, o) in opacities.iter_mut().enumerate() {
                let (midpoint, sharpness) = if j + 1 < n { shapes[n - 2 - j] } else { (0.5, 0.0) };
                o.midpoint = 1.0 - midpoint;
                o.sharpness = sharpness;
            }
        }
        TransferFunction { name: self.name.clone(), color_space: self.color_space, colors, opacities }
    }
}

/// Splits a flat ParaView node list into quadruples, or names `field` if its length is wrong.
fn quadruples<'a>(
    values: &'a [f64],
    field: &str,
    layout: &str,
    path: &Path,
) -> Result<impl Iterator<Item = [f64; 4]> + 'a, SceneError> {
    let chunks = values.chunks_exact(4);
    if values.is_empty() || !chunks.remainder().is_empty() {
        return Err(SceneError::field(path, field, format!("needs {layout} quadruples; has {} numbers", values.len())));
    }
    Ok(chunks.map(|c| [c[0], c[1], c[2], c[3]]))
}

/// Whether the values are all finite and never decrease (equal x values make a step).
fn finite_ascending(mut xs: impl Iterator<Item = f64>) -> bool {
    let mut prev = f64::NEG_INFINITY;
    xs.all(|x| {
        let ok = x.is_finite() && x >= prev;
        prev = x;
        ok
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_ramp_and_clamping() {
        let text = r#"[{"Name":"r","RGBPoints":[0,0,0,0, 100,1,1,1],"Points":[10,0,0.5,0, 110,1,0.5,0]}]"#;
        let tf = TransferFunction::from_json_str(text, Some("r"), Path::new("t.json")).unwrap();
        assert_eq!(tf.opacity(0.0), 0.0);
        assert!((tf.opacity(60.0) - 0.5).abs() < 1e-12);
        assert_eq!(tf.opacity(500.0), 1.0);
        assert_eq!(tf.color(50.0), [0.5, 0.5, 0.5]);
    }
}
