//! The shape of the two-level mesh (paper §4.3): how many horizontal bands, and how many units
//! in each band.
//!
//! A shape is a list of units per band, top to bottom, every entry at least 1, summing to the
//! number of units `N`. The paper chooses a two-level hierarchy (a ragged 2-D array) over strips
//! because a unit's data loading grows with the side surface of its view frustum, i.e. with its
//! region's perimeter: near-square regions load the fewest bricks twice while the mesh still
//! needs only two communication stages for load balancing (Fig. 5).

use std::cmp::Ordering;

/// The mesh shape for `n_units` on a `width` × `height` screen: the row count whose uniform
/// split has the shortest total length of split lines (hence near-square regions), with the
/// units spread over the rows as evenly as possible, the extra units in the bottom rows
/// (5 units on a wide screen → `[2, 3]`; 16 on 1920×1080 → `[5, 5, 6]`).
///
/// With `R` rows the uniform split's lines are `(R − 1)` horizontal lines of length `W` plus
/// `N − R` vertical lines of length `H / R`; the total `(R − 1)·W + (N − R)·H / R` is least
/// near `R = sqrt(N·H / W)`, where regions are square. It is minimised exactly (rational
/// arithmetic), ties going to fewer rows. When the screen has at least `N` pixels the row count
/// is restricted to `ceil(N / W) ..= min(H, N)`, so that every band has a pixel row and every
/// unit a pixel column: the uniform partition of this shape then has no empty region.
///
/// # Panics
/// If `n_units`, `width` or `height` is 0.
pub fn mesh_shape(n_units: usize, width: usize, height: usize) -> Vec<usize> {
    assert!(n_units >= 1 && width >= 1 && height >= 1, "mesh_shape needs units and a non-empty screen");
    let (lo, hi) = (n_units.div_ceil(width), height.min(n_units));
    let (lo, hi) = if lo <= hi { (lo, hi) } else { (1, n_units) };
    let rows = (lo..=hi)
        .min_by(|&a, &b| compare_cut_length(n_units, width, height, a, b))
        .expect("the row range is not empty");
    spread(n_units, rows)
}

/// Compares the total split-line length `(r − 1)·W + (N − r)·H / r` of `a` and `b` rows, exactly
/// (both sides multiplied by `a·b`).
fn compare_cut_length(n: usize, width: usize, height: usize, a: usize, b: usize) -> Ordering {
    let scaled = |r: usize, other: usize| {
        let (r, other, n, w, h) = (r as u128, other as u128, n as u128, width as u128, height as u128);
        ((r - 1) * w * r + (n - r) * h) * other
    };
    scaled(a, b).cmp(&scaled(b, a))
}

/// `n` units over `rows` rows, as evenly as possible, the remainder in the bottom rows.
fn spread(n: usize, rows: usize) -> Vec<usize> {
    let (base, extra) = (n / rows, n % rows);
    (0..rows).map(|r| base + usize::from(r >= rows - extra)).collect()
}

/// Checks a shape's contract: at least one band, at least one unit in every band.
///
/// # Panics
/// If the shape breaks it (a caller's bug, not a runtime condition).
pub(crate) fn assert_valid_shape(shape: &[usize]) {
    assert!(
        !shape.is_empty() && shape.iter().all(|&n| n >= 1),
        "a mesh shape needs bands of at least one unit: {shape:?}"
    );
}

/// Cumulative weights `0, s0, s0 + s1, …, N` of a shape: the horizontal split line `k` sits at the
/// fraction `cum[k] / N` of the cost (band `r` gets `shape[r] / N` of it).
pub(crate) fn cumulative(shape: &[usize]) -> Vec<u64> {
    std::iter::once(0)
        .chain(shape.iter().scan(0u64, |acc, &n| {
            *acc += n as u64;
            Some(*acc)
        }))
        .collect()
}

/// Cumulative weights of `n` equal parts: `0, 1, …, n` (the columns of one band).
pub(crate) fn equal_parts(n: usize) -> Vec<u64> {
    (0..=n as u64).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn examples() {
        assert_eq!(mesh_shape(5, 1920, 1080), vec![2, 3]);
        assert_eq!(mesh_shape(16, 1920, 1080), vec![5, 5, 6]);
        assert_eq!(mesh_shape(16, 1000, 1000), vec![4, 4, 4, 4]);
        assert_eq!(mesh_shape(1, 7, 3), vec![1]);
        assert_eq!(mesh_shape(4, 1, 100), vec![1, 1, 1, 1]);
        assert_eq!(mesh_shape(4, 100, 1), vec![4]);
    }

    #[test]
    fn cumulative_weights() {
        assert_eq!(cumulative(&[2, 3]), vec![0, 2, 5]);
        assert_eq!(equal_parts(3), vec![0, 1, 2, 3]);
    }

    proptest! {
        #[test]
        fn shape_sums_to_n_and_is_even(n in 1usize..200, w in 1usize..400, h in 1usize..400) {
            let shape = mesh_shape(n, w, h);
            prop_assert_eq!(shape.iter().sum::<usize>(), n);
            let (min, max) = (*shape.iter().min().unwrap(), *shape.iter().max().unwrap());
            prop_assert!(min >= 1 && max - min <= 1);
            prop_assert!(shape.windows(2).all(|p| p[0] <= p[1]), "extra units go to the bottom rows");
            if n <= w * h {
                prop_assert!(shape.len() <= h && max <= w, "{:?} on {}x{}", shape, w, h);
            }
        }
    }
}
