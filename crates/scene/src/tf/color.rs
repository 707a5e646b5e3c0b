//! Colour interpolation between two transfer-function nodes, in the colour spaces ParaView's
//! `ColorSpace` names, computed exactly as VTK does (vtkColorTransferFunction::GetTable, with the
//! colour conversions of vtkMath), so a preset looks the same here as in ParaView.
//!
//! Sources (VTK, Kitware): `Rendering/Core/vtkColorTransferFunction.cxx` for the per-space
//! interpolation and Moreland's diverging (Msh) interpolation; `Common/Core/vtkMath.cxx` for
//! RGBToHSV/HSVToRGB and RGBToXYZ/XYZToLab/LabToXYZ/XYZToRGB (sRGB gamma, D65 white
//! `(0.9505, 1.000, 1.089)`, 2° observer). RGB values are the gamma-encoded sRGB values the
//! preset holds, as in VTK.

use std::f64::consts::PI;

/// How colours between nodes are interpolated (ParaView's `ColorSpace`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColorSpace {
    /// Component-wise linear in RGB.
    Rgb,
    /// Linear in hue, saturation and value. With `wrap` the hue takes the short way round the
    /// colour wheel (VTK's HSVWrap); ParaView's presets default to no wrap (`"HSVWrap": 0`).
    Hsv { wrap: bool },
    /// Linear in CIELAB.
    Lab,
    /// Moreland's diverging interpolation in Msh (polar CIELAB): two saturated end colours of
    /// distinct hue pass through a neutral white in between.
    Diverging,
}

impl ColorSpace {
    /// The colour space ParaView's `ColorSpace` string names (case-insensitive), or `None`.
    pub fn from_paraview(name: &str, hsv_wrap: bool) -> Option<Self> {
        let known = [
            ("RGB", ColorSpace::Rgb),
            ("HSV", ColorSpace::Hsv { wrap: hsv_wrap }),
            ("Lab", ColorSpace::Lab),
            ("Diverging", ColorSpace::Diverging),
        ];
        known.into_iter().find(|(n, _)| n.eq_ignore_ascii_case(name)).map(|(_, cs)| cs)
    }

    /// The names [`ColorSpace::from_paraview`] accepts.
    pub const PARAVIEW_NAMES: &'static [&'static str] = &["RGB", "HSV", "Lab", "Diverging"];

    /// The colour at `s` in `[0, 1]` between `a` (at 0) and `b` (at 1), clamped to `[0, 1]`.
    pub fn interpolate(self, a: [f64; 3], b: [f64; 3], s: f64) -> [f64; 3] {
        let rgb = match self {
            ColorSpace::Rgb => lerp3(a, b, s),
            ColorSpace::Hsv { wrap } => {
                let mut h1 = rgb_to_hsv(a);
                let mut h2 = rgb_to_hsv(b);
                if wrap && (h1[0] - h2[0]).abs() > 0.5 {
                    if h1[0] > h2[0] {
                        h1[0] -= 1.0;
                    } else {
                        h2[0] -= 1.0;
                    }
                }
                let mut hsv = lerp3(h1, h2, s);
                if hsv[0] < 0.0 {
                    hsv[0] += 1.0;
                }
                hsv_to_rgb(hsv)
            }
            ColorSpace::Lab => lab_to_rgb(lerp3(rgb_to_lab(a), rgb_to_lab(b), s)),
            ColorSpace::Diverging => diverging(a, b, s),
        };
        rgb.map(|c| c.clamp(0.0, 1.0))
    }
}

fn lerp3(a: [f64; 3], b: [f64; 3], s: f64) -> [f64; 3] {
    std::array::from_fn(|i| (1.0 - s) * a[i] + s * b[i])
}

/// vtkMath::RGBToHSV: hue in `[0, 1)`, hue 0 for greys.
fn rgb_to_hsv([r, g, b]: [f64; 3]) -> [f64; 3] {
    let cmax = r.max(g).max(b);
    let cmin = r.min(g).min(b);
    let v = cmax;
    let s = if v > 0.0 { (cmax - cmin) / cmax } else { 0.0 };
    let h = if s > 0.0 {
        let span = cmax - cmin;
        let h = if r == cmax {
            (g - b) / span / 6.0
        } else if g == cmax {
            1.0 / 3.0 + (b - r) / span / 6.0
        } else {
            2.0 / 3.0 + (r - g) / span / 6.0
        };
        if h < 0.0 {
            h + 1.0
        } else {
            h
        }
    } else {
        0.0
    };
    [h, s, v]
}

/// vtkMath::HSVToRGB.
fn hsv_to_rgb([h, s, v]: [f64; 3]) -> [f64; 3] {
    let sixth = 1.0 / 6.0;
    let pure = if h > sixth && h <= 2.0 * sixth {
        [(2.0 * sixth - h) / sixth, 1.0, 0.0]
    } else if h > 2.0 * sixth && h <= 0.5 {
        [0.0, 1.0, (h - 2.0 * sixth) / sixth]
    } else if h > 0.5 && h <= 4.0 * sixth {
        [0.0, (4.0 * sixth - h) / sixth, 1.0]
    } else if h > 4.0 * sixth && h <= 5.0 * sixth {
        [(h - 4.0 * sixth) / sixth, 0.0, 1.0]
    } else if h > 5.0 * sixth && h <= 1.0 {
        [1.0, 0.0, (1.0 - h) / sixth]
    } else {
        [1.0, h / sixth, 0.0]
    };
    pure.map(|c| (s * c + (1.0 - s)) * v)
}

/// D65 reference white of vtkMath's XYZ <-> Lab conversions.
const WHITE: [f64; 3] = [0.9505, 1.000, 1.089];

/// vtkMath::RGBToLab: sRGB (gamma-encoded) to CIELAB via XYZ.
fn rgb_to_lab(rgb: [f64; 3]) -> [f64; 3] {
    let [r, g, b] = rgb.map(|c| if c > 0.04045 { ((c + 0.055) / 1.055).powf(2.4) } else { c / 12.92 });
    let xyz = [
        r * 0.4124 + g * 0.3576 + b * 0.1805,
        r * 0.2126 + g * 0.7152 + b * 0.0722,
        r * 0.0193 + g * 0.1192 + b * 0.9505,
    ];
    let [fx, fy, fz] = std::array::from_fn(|i| {
        let v = xyz[i] / WHITE[i];
        if v > 0.008856 {
            v.cbrt()
        } else {
            7.787 * v + 16.0 / 116.0
        }
    });
    [116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)]
}

/// vtkMath::LabToRGB: CIELAB to sRGB via XYZ; out-of-gamut colours are scaled down to a maximum
/// of 1 and negative components cut to 0, as VTK does.
fn lab_to_rgb([l, a, b]: [f64; 3]) -> [f64; 3] {
    let fy = (l + 16.0) / 116.0;
    let f = [a / 500.0 + fy, fy, fy - b / 200.0];
    let [x, y, z] = std::array::from_fn(|i| {
        let c = f[i].powi(3);
        WHITE[i] * if c > 0.008856 { c } else { (f[i] - 16.0 / 116.0) / 7.787 }
    });
    let linear = [
        x * 3.2406 + y * -1.5372 + z * -0.4986,
        x * -0.9689 + y * 1.8758 + z * 0.0415,
        x * 0.0557 + y * -0.2040 + z * 1.0570,
    ];
    let rgb = linear.map(|c| if c > 0.0031308 { 1.055 * c.powf(1.0 / 2.4) - 0.055 } else { 12.92 * c });
    let max = rgb[0].max(rgb[1]).max(rgb[2]);
    let scale = if max > 1.0 { 1.0 / max } else { 1.0 };
    rgb.map(|c| (c * scale).max(0.0))
}

/// vtkColorTransferFunctionInterpolateDiverging (Moreland, "Diverging Color Maps for Scientific
/// Visualization", 2009).
fn diverging(a: [f64; 3], b: [f64; 3], mut s: f64) -> [f64; 3] {
    let mut m1 = lab_to_msh(rgb_to_lab(a));
    let mut m2 = lab_to_msh(rgb_to_lab(b));
    // Two distinct saturated colours: put a white of the larger magnitude (at least 88) between.
    if m1[1] > 0.05 && m2[1] > 0.05 && angle_diff(m1[2], m2[2]) > 0.33 * PI {
        let white = [m1[0].max(m2[0]).max(88.0), 0.0, 0.0];
        if s < 0.5 {
            m2 = white;
            s *= 2.0;
        } else {
            m1 = white;
            s = 2.0 * s - 1.0;
        }
    }
    // An unsaturated end has no meaningful hue: pick one that keeps the change perceptually even.
    if m1[1] < 0.05 && m2[1] > 0.05 {
        m1[2] = adjust_hue(m2, m1[0]);
    } else if m2[1] < 0.05 && m1[1] > 0.05 {
        m2[2] = adjust_hue(m1, m2[0]);
    }
    lab_to_rgb(msh_to_lab(lerp3(m1, m2, s)))
}

fn lab_to_msh([l, a, b]: [f64; 3]) -> [f64; 3] {
    let m = (l * l + a * a + b * b).sqrt();
    let s = if m > 0.001 { (l / m).acos() } else { 0.0 };
    let h = if s > 0.001 { b.atan2(a) } else { 0.0 };
    [m, s, h]
}

fn msh_to_lab([m, s, h]: [f64; 3]) -> [f64; 3] {
    [m * s.cos(), m * s.sin() * h.cos(), m * s.sin() * h.sin()]
}

/// The smaller angle between two orientations.
fn angle_diff(a1: f64, a2: f64) -> f64 {
    let d = (a1 - a2).abs() % (2.0 * PI);
    if d > PI {
        2.0 * PI - d
    } else {
        d
    }
}

/// A hue for an unsaturated colour of magnitude `unsat_m` next to the saturated `msh`.
fn adjust_hue([m, s, h]: [f64; 3], unsat_m: f64) -> f64 {
    if m >= unsat_m - 0.1 {
        h
    } else {
        let spin = s * (unsat_m * unsat_m - m * m).sqrt() / (m * s.sin());
        if h > -0.3 * PI {
            h + spin
        } else {
            h - spin
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= tol)
    }

    #[test]
    fn lab_of_black_and_white_is_vtks() {
        assert!(close(rgb_to_lab([0.0; 3]), [0.0; 3], 1e-9));
        assert!(close(rgb_to_lab([1.0; 3]), [100.0, 0.0, 0.0], 1e-9));
    }

    #[test]
    fn conversions_round_trip() {
        for rgb in [[0.2, 0.5, 0.9], [1.0, 0.0, 0.0], [0.7, 0.7, 0.1], [0.03, 0.01, 0.02]] {
            assert!(close(hsv_to_rgb(rgb_to_hsv(rgb)), rgb, 1e-12), "{rgb:?}");
            // vtkMath's matrices are inverse to four decimals only (amplified 12.92x near black).
            assert!(close(lab_to_rgb(rgb_to_lab(rgb)), rgb, 5e-4), "{rgb:?}");
        }
    }

    #[test]
    fn angle_diff_takes_the_short_way() {
        assert!((angle_diff(0.1, 2.0 * PI - 0.1) - 0.2).abs() < 1e-12);
        assert!((angle_diff(-3.0, 3.0) - (2.0 * PI - 6.0)).abs() < 1e-12);
    }
}
