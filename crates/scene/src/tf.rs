//! Transfer functions in ParaView's preset JSON: colour nodes `RGBPoints` (x, r, g, b) and
//! opacity nodes `Points` (x, opacity, midpoint, sharpness) with the semantics of VTK's
//! `vtkPiecewiseFunction`. `x` is in data units. Values outside the nodes clamp to the end nodes.

use crate::error::{read_json, SceneError};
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

/// How colours between nodes are interpolated (ParaView's `ColorSpace`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColorSpace {
    Rgb,
}

/// A transfer function: colour and opacity as functions of the data value.
///
/// Invariants: at least one colour node and one opacity node, each list sorted by `x`,
/// opacities in `[0, 1]`, midpoints in `(0, 1)`, sharpness in `[0, 1]`.
#[derive(Clone, Debug, PartialEq)]
pub struct TransferFunction {
    pub name: String,
    pub color_space: ColorSpace,
    pub colors: Vec<ColorNode>,
    pub opacities: Vec<OpacityNode>,
}

/// One preset as ParaView writes it.
#[derive(Deserialize)]
#[serde(rename_all = "PascalCase")]
struct PresetJson {
    name: Option<String>,
    color_space: Option<String>,
    #[serde(rename = "RGBPoints")]
    rgb_points: Option<Vec<f64>>,
    points: Option<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum PresetFile {
    Many(Vec<PresetJson>),
    One(PresetJson),
}

impl TransferFunction {
    /// Reads a ParaView preset file (one preset or a list) and picks the preset named `name`,
    /// or the first when `name` is `None`.
    pub fn from_json_file(path: &Path, name: Option<&str>) -> Result<Self, SceneError> {
        let file: PresetFile = read_json(path)?;
        let presets = match file {
            PresetFile::Many(v) => v,
            PresetFile::One(p) => vec![p],
        };
        if presets.is_empty() {
            return Err(SceneError::field(path, "presets", "the file holds no preset"));
        }
        let idx = match name {
            None => 0,
            Some(n) => presets
                .iter()
                .position(|p| p.name.as_deref() == Some(n))
                .ok_or_else(|| SceneError::NoSuchPreset {
                    path: path.into(),
                    name: n.to_string(),
                    available: presets
                        .iter()
                        .map(|p| p.name.clone().unwrap_or_else(|| "<unnamed>".into()))
                        .collect::<Vec<_>>()
                        .join(", "),
                })?,
        };
        Self::from_preset(&presets[idx], path)
    }

    /// Parses preset JSON text (for built-in presets and tests).
    pub fn from_json_str(text: &str, name: Option<&str>, origin: &Path) -> Result<Self, SceneError> {
        let file: PresetFile = serde_json::from_str(text).map_err(|source| SceneError::Json {
            path: origin.into(),
            source,
        })?;
        let presets = match file {
            PresetFile::Many(v) => v,
            PresetFile::One(p) => vec![p],
        };
        let p = match name {
            None => presets.first(),
            Some(n) => presets.iter().find(|p| p.name.as_deref() == Some(n)),
        }
        .ok_or_else(|| SceneError::field(origin, "Name", "no such preset"))?;
        Self::from_preset(p, origin)
    }

    fn from_preset(p: &PresetJson, path: &Path) -> Result<Self, SceneError> {
        let name = p.name.clone().unwrap_or_default();
        let color_space = match p.color_space.as_deref().unwrap_or("RGB") {
            s if s.eq_ignore_ascii_case("rgb") => ColorSpace::Rgb,
            other => {
                return Err(SceneError::field(path, "ColorSpace", format!("`{other}` is not supported (use RGB)")));
            }
        };
        let rgb = p
            .rgb_points
            .as_ref()
            .ok_or_else(|| SceneError::field(path, "RGBPoints", "missing"))?;
        if rgb.is_empty() || rgb.len() % 4 != 0 {
            return Err(SceneError::field(path, "RGBPoints", format!("needs x, r, g, b quadruples; has {} numbers", rgb.len())));
        }
        let colors: Vec<ColorNode> = rgb
            .chunks_exact(4)
            .map(|c| ColorNode {
                x: c[0],
                rgb: [c[1], c[2], c[3]],
            })
            .collect();
        let opacities: Vec<OpacityNode> = match &p.points {
            Some(pts) => {
                if pts.is_empty() || pts.len() % 4 != 0 {
                    return Err(SceneError::field(path, "Points", format!("needs x, opacity, midpoint, sharpness quadruples; has {} numbers", pts.len())));
                }
                pts.chunks_exact(4)
                    .map(|c| OpacityNode {
                        x: c[0],
                        opacity: c[1],
                        midpoint: c[2],
                        sharpness: c[3],
                    })
                    .collect()
            }
            None => return Err(SceneError::field(path, "Points", "missing: a volume preset needs opacity points")),
        };
        let tf = TransferFunction {
            name,
            color_space,
            colors,
            opacities,
        };
        tf.validate(path)?;
        Ok(tf)
    }

    /// Checks the invariants of the type.
    pub fn validate(&self, path: &Path) -> Result<(), SceneError> {
        if self.colors.is_empty() || self.opacities.is_empty() {
            return Err(SceneError::field(path, "RGBPoints/Points", "need at least one node each"));
        }
        if self.colors.windows(2).any(|w| !(w[0].x <= w[1].x)) {
            return Err(SceneError::field(path, "RGBPoints", "x values must be finite and ascending"));
        }
        if self.opacities.windows(2).any(|w| !(w[0].x <= w[1].x)) {
            return Err(SceneError::field(path, "Points", "x values must be finite and ascending"));
        }
        for c in &self.colors {
            if !c.x.is_finite() || c.rgb.iter().any(|v| !(0.0..=1.0).contains(v)) {
                return Err(SceneError::field(path, "RGBPoints", format!("node at x = {}: colour components must be in [0, 1]", c.x)));
            }
        }
        for o in &self.opacities {
            if !o.x.is_finite() || !(0.0..=1.0).contains(&o.opacity) {
                return Err(SceneError::field(path, "Points", format!("node at x = {}: opacity must be in [0, 1]", o.x)));
            }
            if !(o.midpoint > 0.0 && o.midpoint < 1.0) && o.midpoint != 0.5 {
                return Err(SceneError::field(path, "Points", format!("node at x = {}: midpoint must be in (0, 1)", o.x)));
            }
            if !(0.0..=1.0).contains(&o.sharpness) {
                return Err(SceneError::field(path, "Points", format!("node at x = {}: sharpness must be in [0, 1]", o.x)));
            }
        }
        Ok(())
    }

    /// Opacity at data value `x` (VTK piecewise-function semantics).
    pub fn opacity(&self, x: f64) -> f64 {
        let n = &self.opacities;
        if x <= n[0].x {
            return n[0].opacity;
        }
        let last = n[n.len() - 1];
        if x >= last.x {
            return last.opacity;
        }
        let i = n.partition_point(|p| p.x <= x) - 1;
        let (a, b) = (n[i], n[i + 1]);
        vtk_segment(a.opacity, b.opacity, a.midpoint, a.sharpness, (x - a.x) / (b.x - a.x))
    }

    /// Colour at data value `x`.
    pub fn color(&self, x: f64) -> [f64; 3] {
        let n = &self.colors;
        if x <= n[0].x {
            return n[0].rgb;
        }
        let last = n[n.len() - 1];
        if x >= last.x {
            return last.rgb;
        }
        let i = n.partition_point(|p| p.x <= x) - 1;
        let (a, b) = (n[i], n[i + 1]);
        let s = (x - a.x) / (b.x - a.x);
        std::array::from_fn(|c| a.rgb[c] + s * (b.rgb[c] - a.rgb[c]))
    }

    /// The data-value interval over which the function has nodes.
    pub fn x_range(&self) -> (f64, f64) {
        let lo = self.colors[0].x.min(self.opacities[0].x);
        let hi = self.colors[self.colors.len() - 1].x.max(self.opacities[self.opacities.len() - 1].x);
        (lo, hi)
    }
}

/// VTK's interpolation between two nodes at normalised position `s` in `[0, 1]`: the midpoint
/// moves where the value is halfway, sharpness 0 is linear, 1 is a step at the midpoint, and
/// between the two a Hermite curve whose flat ends widen with sharpness.
fn vtk_segment(y1: f64, y2: f64, midpoint: f64, sharpness: f64, s: f64) -> f64 {
    let mut s = if s < midpoint {
        0.5 * s / midpoint
    } else {
        0.5 + 0.5 * (s - midpoint) / (1.0 - midpoint)
    };
    if sharpness > 0.99 {
        return if s < 0.5 { y1 } else { y2 };
    }
    if sharpness < 0.01 {
        return (1.0 - s) * y1 + s * y2;
    }
    if s < 0.5 {
        s = 0.5 * (s * 2.0).powf(1.0 + 10.0 * sharpness);
    } else if s > 0.5 {
        s = 1.0 - 0.5 * ((1.0 - s) * 2.0).powf(1.0 + 10.0 * sharpness);
    }
    let ss = s * s;
    let sss = ss * s;
    let h1 = 2.0 * sss - 3.0 * ss + 1.0;
    let h2 = -2.0 * sss + 3.0 * ss;
    let h3 = sss - 2.0 * ss + s;
    let h4 = sss - ss;
    let t = (1.0 - sharpness) * (y2 - y1);
    let y = h1 * y1 + h2 * y2 + h3 * t + h4 * t;
    y.clamp(y1.min(y2), y1.max(y2))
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

    #[test]
    fn midpoint_moves_the_half_value() {
        assert!((vtk_segment(0.0, 1.0, 0.25, 0.0, 0.25) - 0.5).abs() < 1e-12);
        assert_eq!(vtk_segment(0.0, 1.0, 0.5, 1.0, 0.49), 0.0);
        assert_eq!(vtk_segment(0.0, 1.0, 0.5, 1.0, 0.51), 1.0);
        let v = vtk_segment(0.0, 1.0, 0.5, 0.5, 0.5);
        assert!((v - 0.5).abs() < 1e-12);
    }
}
