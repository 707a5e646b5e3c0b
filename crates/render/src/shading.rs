//! Blinn–Phong shading from central-difference gradients, with a headlight (the light at the
//! camera). Off by default: classification alone is the paper's rendering.

/// Blinn–Phong coefficients. Lighting is two-sided: a gradient's sign does not matter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shading {
    pub ambient: f32,
    pub diffuse: f32,
    pub specular: f32,
    pub shininess: f32,
}

impl Default for Shading {
    fn default() -> Self {
        Self { ambient: 0.3, diffuse: 0.7, specular: 0.25, shininess: 24.0 }
    }
}

impl Shading {
    /// The lit colour for premultiplied `rgb` at a sample with world-space gradient `g`, seen
    /// along unit `view_dir` with the light at the eye. A zero gradient gets ambient plus diffuse.
    #[inline]
    pub fn shade(&self, rgb: [f32; 3], alpha: f32, g: [f32; 3], view_dir: [f32; 3]) -> [f32; 3] {
        let len2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
        let (diff, spec) = if len2 > 1e-12 {
            let inv = 1.0 / len2.sqrt();
            // Headlight: light and half vector both along -view_dir.
            let ndotl = ((g[0] * view_dir[0] + g[1] * view_dir[1] + g[2] * view_dir[2]) * inv).abs();
            (ndotl, ndotl.powf(self.shininess))
        } else {
            (1.0, 0.0)
        };
        let k = self.ambient + self.diffuse * diff;
        let s = self.specular * spec * alpha;
        [rgb[0] * k + s, rgb[1] * k + s, rgb[2] * k + s]
    }
}
