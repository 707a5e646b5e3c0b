//! Where a volume lies in the world: the affine map from sample indices to world positions
//! that the file's header states (NIfTI sform/qform, NRRD `space directions` and `space
//! origin`, MetaImage `TransformMatrix` and `Offset`, DICOM's patient position and
//! orientation), spacing folded in.
//!
//! World space is RAS millimetres (conventions): `+x` towards the patient's right (R), `+y`
//! anterior (A), `+z` superior (S), as NIfTI, nibabel and 3D Slicer show it. Files in
//! LPS (DICOM, ITK's MetaImage, NRRD `space: left-posterior-superior`) are converted on reading
//! ([`Affine::from_lps`]) and back on writing ([`Affine::to_lps`]).
//!
//! The renderer works in the volume's *grid space* (`origin + (i, j, k) * spacing`,
//! axis-aligned: bricks, bin masks, macrocells, culling and partitions are defined there), and
//! moves the camera, not the volume: [`GridToWorld`] is the rigid map between the two, whose
//! inverse takes a world camera into grid space. A sheared affine, or one whose axis lengths
//! are not the grid's spacing, has no such map and is refused for rendering in world space.

use serde::{Deserialize, Serialize};

/// An affine map from sample indices `(i, j, k)` to world positions (RAS, world units):
/// `world = linear · (i, j, k) + translation`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Affine {
    /// Rows of the 3×3 linear part: `linear[r][c]` is how far world axis `r` moves per step
    /// along index axis `c` (column `c` is index axis `c`'s direction times its spacing).
    pub linear: [[f64; 3]; 3],
    /// The world position of sample `(0, 0, 0)`.
    pub translation: [f64; 3],
}

/// How far off the nearest world axis (in degrees) an index axis may point and still count as
/// aligned with it in [`Affine::orientation`]. NIfTI's quaternions and DICOM's direction
/// cosines are stored in a few decimal digits; a thousandth of a degree is below that.
const ALIGNED_DEGREES: f64 = 1e-3;

/// How far from orthonormal the directions of a renderable affine may be (per entry of
/// `Dᵀ·D − I`): headers store directions to about six digits.
const RIGID_TOLERANCE: f64 = 1e-4;

impl Affine {
    /// The affine of an axis-aligned grid: `origin + (i, j, k) * spacing`.
    pub fn axis_aligned(spacing: [f32; 3], origin: [f32; 3]) -> Self {
        let mut linear = [[0.0; 3]; 3];
        for a in 0..3 {
            linear[a][a] = f64::from(spacing[a]);
        }
        Self { linear, translation: origin.map(f64::from) }
    }

    /// The affine whose world space is LPS (DICOM, ITK): the x and y rows are negated.
    pub fn from_lps(linear: [[f64; 3]; 3], translation: [f64; 3]) -> Self {
        let flip = |r: usize, v: f64| if r < 2 { -v } else { v };
        Self {
            linear: std::array::from_fn(|r| linear[r].map(|v| flip(r, v))),
            translation: std::array::from_fn(|r| flip(r, translation[r])),
        }
    }

    /// This affine with LPS world coordinates: `(linear, translation)` as [`Affine::from_lps`]
    /// takes them.
    pub fn to_lps(&self) -> ([[f64; 3]; 3], [f64; 3]) {
        let lps = Affine::from_lps(self.linear, self.translation);
        (lps.linear, lps.translation)
    }

    /// The 4×4 homogeneous matrix (rows), as nibabel's `img.affine`.
    pub fn matrix(&self) -> [[f64; 4]; 4] {
        let mut m = [[0.0, 0.0, 0.0, 1.0]; 4];
        for (r, row) in m.iter_mut().take(3).enumerate() {
            *row = [self.linear[r][0], self.linear[r][1], self.linear[r][2], self.translation[r]];
        }
        m
    }

    /// The world position of index position `ijk`.
    pub fn apply(&self, ijk: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|r| (0..3).map(|c| self.linear[r][c] * ijk[c]).sum::<f64>() + self.translation[r])
    }

    /// Column `c`: the world step of one sample along index axis `c`.
    pub fn column(&self, c: usize) -> [f64; 3] {
        std::array::from_fn(|r| self.linear[r][c])
    }

    /// The length of each column: the spacing the affine implies along each index axis.
    pub fn column_lengths(&self) -> [f64; 3] {
        std::array::from_fn(|c| norm(self.column(c)))
    }

    /// The determinant of the linear part: negative for a mirror image of RAS (e.g. LAS, the
    /// radiological storage order).
    pub fn determinant(&self) -> f64 {
        det3(&self.linear)
    }

    /// Why the affine cannot place a volume (a non-finite entry, or axes that collapse to a
    /// plane), if it cannot.
    pub fn check(&self) -> Result<(), String> {
        if self.linear.iter().flatten().chain(&self.translation).any(|v| !v.is_finite()) {
            return Err("the index-to-world transform has a non-finite entry".into());
        }
        let lengths = self.column_lengths();
        let scale = lengths.iter().product::<f64>();
        if scale.is_nan() || scale <= 0.0 || self.determinant().abs() <= 1e-9 * scale {
            return Err(format!(
                "the index-to-world transform is singular (its axes {:?} do not span space)",
                self.linear
            ));
        }
        Ok(())
    }

    /// The anatomical orientation: for each index axis, the world direction it points nearest
    /// to (`R`/`L`, `A`/`P`, `S`/`I`), as nibabel's `aff2axcodes` (`"RAS"`, `"LPS"`, `"LAS"`…),
    /// and how many degrees the index axis farthest from its world axis is off it (0 for an
    /// axis-aligned volume; beyond [`ALIGNED_DEGREES`] the volume is oblique).
    pub fn orientation(&self) -> Orientation {
        let mut code = String::new();
        let mut off_axis: f64 = 0.0;
        for c in 0..3 {
            let col = self.column(c);
            let (axis, value) =
                (0..3).map(|r| (r, col[r])).max_by(|a, b| a.1.abs().total_cmp(&b.1.abs())).unwrap_or((0, 0.0));
            let letters = [['R', 'L'], ['A', 'P'], ['S', 'I']];
            code.push(letters[axis][usize::from(value < 0.0)]);
            let cos = (value.abs() / norm(col)).clamp(0.0, 1.0);
            off_axis = off_axis.max(cos.acos().to_degrees());
        }
        Orientation { code, off_axis_degrees: off_axis }
    }

    /// The rigid map from the grid space of a volume with this affine (`origin + index *
    /// spacing`) to world space, or why there is none: the index axes must be orthogonal and
    /// their lengths the grid's spacing (within [`RIGID_TOLERANCE`]).
    pub fn grid_to_world(&self, spacing: [f32; 3], origin: [f32; 3]) -> Result<GridToWorld, String> {
        self.check()?;
        let s = spacing.map(f64::from);
        let rotation: [[f64; 3]; 3] = std::array::from_fn(|r| std::array::from_fn(|c| self.linear[r][c] / s[c]));
        for a in 0..3 {
            for b in 0..3 {
                let dot: f64 = (0..3).map(|r| rotation[r][a] * rotation[r][b]).sum();
                let expected = if a == b { 1.0 } else { 0.0 };
                if (dot - expected).abs() > RIGID_TOLERANCE {
                    return Err(if a == b {
                        format!(
                            "the index-to-world transform steps {:.6} along index axis {a}, but the spacing \
                             there is {}; a volume renders in world space only when they agree",
                            norm(self.column(a)),
                            spacing[a]
                        )
                    } else {
                        format!(
                            "index axes {a} and {b} are not perpendicular in world space (a sheared grid, as \
                             a tilted CT gantry writes); it renders in index space only"
                        )
                    });
                }
            }
        }
        Ok(GridToWorld { rotation, grid_origin: origin.map(f64::from), world_origin: self.translation })
    }
}

/// The orientation code of an affine and its obliquity ([`Affine::orientation`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Orientation {
    /// Three letters, one per index axis: the world direction it points nearest to.
    pub code: String,
    /// The largest angle between an index axis and its nearest world axis, in degrees.
    pub off_axis_degrees: f64,
}

impl Orientation {
    /// Whether an index axis points off its world axis by more than a thousandth of a degree.
    pub fn is_oblique(&self) -> bool {
        self.off_axis_degrees > ALIGNED_DEGREES
    }
}

impl std::fmt::Display for Orientation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.is_oblique() {
            write!(f, "oblique (nearest {}, {:.2}° off axis)", self.code, self.off_axis_degrees)
        } else {
            f.write_str(&self.code)
        }
    }
}

/// The rigid map from a volume's grid space to world space: `world = rotation · (grid −
/// grid_origin) + world_origin`, `rotation` orthonormal (a proper rotation, or one with a
/// mirror when the volume is stored as a mirror image of the world).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridToWorld {
    /// Rows; column `c` is the world direction of grid axis `c`.
    pub rotation: [[f64; 3]; 3],
    pub grid_origin: [f64; 3],
    pub world_origin: [f64; 3],
}

impl GridToWorld {
    /// Whether the map is the identity (world space is grid space), so nothing needs to move.
    pub fn is_identity(&self) -> bool {
        let eye = |r: usize, c: usize| if r == c { 1.0 } else { 0.0 };
        (0..9).all(|n| self.rotation[n / 3][n % 3] == eye(n / 3, n % 3)) && self.grid_origin == self.world_origin
    }

    /// Whether the map mirrors (its rotation has determinant −1): a camera taken into grid
    /// space then sees a mirror image unless its frame is made left-handed.
    pub fn mirrors(&self) -> bool {
        det3(&self.rotation) < 0.0
    }

    /// The grid-space position of world point `w`.
    pub fn point_to_grid(&self, w: [f64; 3]) -> [f64; 3] {
        let d: [f64; 3] = std::array::from_fn(|r| w[r] - self.world_origin[r]);
        let g = self.direction_to_grid(d);
        std::array::from_fn(|c| g[c] + self.grid_origin[c])
    }

    /// The grid-space direction of world direction `v` (the rotation's transpose).
    pub fn direction_to_grid(&self, v: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|c| (0..3).map(|r| self.rotation[r][c] * v[r]).sum())
    }

    /// The world position of grid point `g`.
    pub fn point_to_world(&self, g: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|r| {
            (0..3).map(|c| self.rotation[r][c] * (g[c] - self.grid_origin[c])).sum::<f64>() + self.world_origin[r]
        })
    }
}

fn norm(v: [f64; 3]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn det3(m: &[[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orientation_codes_follow_nibabel() {
        assert_eq!(Affine::axis_aligned([1.0; 3], [0.0; 3]).orientation().code, "RAS");
        let las =
            Affine { linear: [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation: [90.0, 0.0, 0.0] };
        assert_eq!(las.orientation().code, "LAS");
        assert!(las.determinant() < 0.0);
        let lps = Affine::from_lps([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], [1.0, 2.0, 3.0]);
        assert_eq!(lps.orientation().code, "LPS");
        assert_eq!(lps.translation, [-1.0, -2.0, 3.0]);
        assert_eq!(lps.to_lps(), ([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], [1.0, 2.0, 3.0]));
        // z fastest: index axis 0 runs along world z.
        let permuted = Affine { linear: [[0.0, 0.0, 2.0], [0.0, 1.0, 0.0], [3.0, 0.0, 0.0]], translation: [0.0; 3] };
        assert_eq!(permuted.orientation().code, "SAR");
        let (c, s) = (45f64.to_radians().cos(), 45f64.to_radians().sin());
        let oblique = Affine { linear: [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], translation: [0.0; 3] };
        let o = oblique.orientation();
        assert!(o.is_oblique() && (o.off_axis_degrees - 45.0).abs() < 1e-9, "{o:?}");
        assert!(o.to_string().starts_with("oblique"));
    }

    #[test]
    fn grid_to_world_inverts_and_refuses_shear_and_wrong_spacing() {
        let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
        let a = Affine {
            linear: [[2.0 * c, -3.0 * s, 0.0], [2.0 * s, 3.0 * c, 0.0], [0.0, 0.0, -1.5]],
            translation: [10.0, -20.0, 5.0],
        };
        let m = a.grid_to_world([2.0, 3.0, 1.5], [1.0, 1.0, 1.0]).unwrap();
        assert!(m.mirrors() && !m.is_identity());
        for ijk in [[0.0, 0.0, 0.0], [4.0, -2.0, 7.0]] {
            let grid: [f64; 3] = [1.0 + 2.0 * ijk[0], 1.0 + 3.0 * ijk[1], 1.0 + 1.5 * ijk[2]];
            let w = m.point_to_world(grid);
            let expected = a.apply(ijk);
            let back = m.point_to_grid(w);
            for r in 0..3 {
                assert!((w[r] - expected[r]).abs() < 1e-9 && (back[r] - grid[r]).abs() < 1e-9);
            }
        }
        assert!(Affine::axis_aligned([2.0, 1.0, 1.0], [3.0; 3])
            .grid_to_world([2.0, 1.0, 1.0], [3.0; 3])
            .unwrap()
            .is_identity());
        let err = a.grid_to_world([2.0, 3.0, 1.0], [0.0; 3]).unwrap_err();
        assert!(err.contains("spacing"), "{err}");
        let sheared = Affine { linear: [[1.0, 0.3, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation: [0.0; 3] };
        let err = sheared.grid_to_world([1.0, 1.044, 1.0], [0.0; 3]).unwrap_err();
        assert!(err.contains("perpendicular"), "{err}");
        let singular = Affine { linear: [[1.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]], translation: [0.0; 3] };
        assert!(singular.check().unwrap_err().contains("singular"));
    }
}
