//! VTK's piecewise-function machinery shared by colour and opacity: which two nodes surround a
//! value, and the midpoint/sharpness curve between them. Follows vtkPiecewiseFunction::GetTable
//! (`Common/DataModel/vtkPiecewiseFunction.cxx`), checked against its source.

/// Where a value lies relative to a sorted list of nodes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Span {
    /// At or before the first node (also NaN): the first node's value.
    First,
    /// After the last node: the last node's value.
    Last,
    /// Between nodes `lower` and `lower + 1`, at normalised position `s` in `(0, 1]`.
    Between { lower: usize, s: f64 },
}

/// Locates `x` among nodes sorted by `node_x`, as VTK does: a value equal to a node's x belongs
/// to the segment ending there (so with duplicate x values, a step, the lower segment wins),
/// which keeps `x2 > x1` in every segment.
pub(crate) fn locate<T>(nodes: &[T], x: f64, node_x: impl Fn(&T) -> f64) -> Span {
    let idx = nodes.partition_point(|n| node_x(n) < x);
    if idx == 0 {
        Span::First
    } else if idx == nodes.len() {
        Span::Last
    } else {
        let (x1, x2) = (node_x(&nodes[idx - 1]), node_x(&nodes[idx]));
        // In halves: nodes a finite distance apart whose difference overflows (-1e308 and
        // 1e308) made `s` inf / inf = NaN; halving is exact, so `s` is otherwise unchanged.
        Span::Between { lower: idx - 1, s: (0.5 * x - 0.5 * x1) / (0.5 * x2 - 0.5 * x1) }
    }
}

/// VTK's interpolation between two nodes at normalised position `s` in `[0, 1]`: the midpoint
/// (of the lower node) moves where the value is halfway, sharpness 0 is linear, 1 is a step at the
/// midpoint, and between the two a Hermite curve whose flat ends widen with sharpness. The
/// midpoint is kept within `[1e-5, 1 - 1e-5]`, as VTK does, to avoid dividing by zero.
pub(crate) fn vtk_segment(y1: f64, y2: f64, midpoint: f64, sharpness: f64, s: f64) -> f64 {
    let midpoint = midpoint.clamp(0.00001, 0.99999);
    let mut s = if s < midpoint { 0.5 * s / midpoint } else { 0.5 + 0.5 * (s - midpoint) / (1.0 - midpoint) };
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
    fn midpoint_moves_the_half_value() {
        assert!((vtk_segment(0.0, 1.0, 0.25, 0.0, 0.25) - 0.5).abs() < 1e-12);
        assert_eq!(vtk_segment(0.0, 1.0, 0.5, 1.0, 0.49), 0.0);
        assert_eq!(vtk_segment(0.0, 1.0, 0.5, 1.0, 0.51), 1.0);
        let v = vtk_segment(0.0, 1.0, 0.5, 0.5, 0.5);
        assert!((v - 0.5).abs() < 1e-12);
    }

    #[test]
    fn sharpness_flattens_the_ends() {
        // Sharpness 0.5: below the linear ramp before the midpoint, above it after.
        assert!(vtk_segment(0.0, 1.0, 0.5, 0.5, 0.25) < 0.25);
        assert!(vtk_segment(0.0, 1.0, 0.5, 0.5, 0.75) > 0.75);
        // Endpoints are hit exactly.
        assert_eq!(vtk_segment(0.2, 0.9, 0.3, 0.5, 0.0), 0.2);
        assert!((vtk_segment(0.2, 0.9, 0.3, 0.5, 1.0) - 0.9).abs() < 1e-12);
    }

    #[test]
    fn extreme_midpoints_stay_finite() {
        for m in [0.0, 1.0] {
            for s in [0.0, 0.5, 1.0] {
                assert!(vtk_segment(0.0, 1.0, m, 0.0, s).is_finite());
            }
        }
    }

    #[test]
    fn a_value_on_a_node_belongs_to_the_segment_ending_there() {
        let xs = [0.0, 10.0, 10.0, 20.0];
        assert_eq!(locate(&xs, -1.0, |x| *x), Span::First);
        assert_eq!(locate(&xs, 0.0, |x| *x), Span::First);
        assert_eq!(locate(&xs, 10.0, |x| *x), Span::Between { lower: 0, s: 1.0 });
        assert_eq!(locate(&xs, 15.0, |x| *x), Span::Between { lower: 2, s: 0.5 });
        assert_eq!(locate(&xs, 21.0, |x| *x), Span::Last);
        assert_eq!(locate(&xs, f64::NAN, |x| *x), Span::First);
    }
}
