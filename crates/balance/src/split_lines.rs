//! Placing the split lines of one level of the mesh along one axis, shared by every balancer.
//!
//! One axis has `g` units of length (pixel rows, grid columns, …) and boundaries `0..=g`; `n`
//! parts are cut by `n − 1` inner lines, line `k` at the fraction `cum[k] / cum[n]` of the
//! axis's cost. The lines are monotone and never cross. When `g ≥ n`, every part keeps at least
//! one unit of length wherever the rules below allow it (see [`feasible_range`]).

use std::cmp::Ordering;

/// The boundaries line `k` of `n` may take so that, given line `k − 1` at `prev`, every part can
/// still get one unit of length: `prev + 1 ..= g − (n − k)` when `g ≥ n`, else `prev ..= g`
/// (some parts must be empty then). Never empty: line `k − 1` respected the same rule.
pub(crate) fn feasible_range(prev: usize, k: usize, n: usize, g: usize) -> (usize, usize) {
    if g >= n {
        (prev + 1, g - (n - k))
    } else {
        (prev, g)
    }
}

/// `num / den` rounded to the nearest integer, halves rounded down.
fn round_half_down(num: u128, den: u128) -> u128 {
    let (q, r) = (num / den, num % den);
    q + u128::from(2 * r > den)
}

/// The boundary nearest the uniform position `g · cum[k] / cum[n]` of line `k` (halves down).
fn uniform_position(g: usize, cum: &[u64], k: usize) -> usize {
    round_half_down(g as u128 * cum[k] as u128, cum[cum.len() - 1] as u128) as usize
}

/// Boundaries `0, b1, …, b(n−1), g`, line `k` placed by `place(k, b(k−1))`, top to bottom.
fn lines(g: usize, n: usize, mut place: impl FnMut(usize, usize) -> usize) -> Vec<usize> {
    let mut bounds = vec![0; n + 1];
    bounds[n] = g;
    for k in 1..n {
        bounds[k] = place(k, bounds[k - 1]);
    }
    bounds
}

/// The uniform split: line `k` at the boundary nearest `g · cum[k] / cum[n]` (halves rounded
/// down), moved into [`feasible_range`] so that no part is empty when `g ≥ n`.
pub(crate) fn uniform_bounds(g: usize, cum: &[u64]) -> Vec<usize> {
    let n = cum.len() - 1;
    lines(g, n, |k, prev| {
        let (lo, hi) = feasible_range(prev, k, n, g);
        uniform_position(g, cum, k).clamp(lo, hi)
    })
}

/// Boundaries (`n + 1`, from `0` to `g`) that cut an axis with integer cost prefix `prefix`
/// (`prefix[b]` = cost of `0..b`, non-decreasing, `g + 1` entries) into parts with cost shares
/// `cum[k + 1] − cum[k]` out of `cum[n]`.
///
/// Line `k` goes to a boundary whose prefix is **closest** to the target `total · cum[k] / cum[n]`
/// (compared exactly in integers), so `|prefix[b] − target|` is at most half the cost of the one
/// unit of length the target falls in. Among the closest boundaries (a run of equal prefixes,
/// i.e. cost-free units, or two runs when the target is exactly halfway), ties are broken by:
/// 1. keeping every part non-empty ([`feasible_range`]) if some closest boundary allows it;
/// 2. then the boundary nearest the uniform position `g · cum[k] / cum[n]`;
/// 3. then the smaller boundary.
///
/// So all-zero costs give [`uniform_bounds`], and cost-free margins are shared out evenly. A
/// part is empty only when `g < n` or when no closest boundary leaves room (a single unit of
/// length holds about a part's share of the cost or more). The choice depends only on the
/// integers in `prefix`, which is what makes the staged and the full computation agree exactly.
pub(crate) fn place_by_prefix(prefix: &[u64], cum: &[u64]) -> Vec<usize> {
    let g = prefix.len() - 1;
    let n = cum.len() - 1;
    let (total, whole) = (prefix[g] as u128, cum[n] as u128);
    lines(g, n, |k, prev| {
        let target = total * cum[k] as u128; // in units of 1 / whole
        let scaled = |p: u64| whole * p as u128;
        let distance = |p: u64| scaled(p).abs_diff(target);
        // First boundary at or past the target; the closest prefix is there or just before it.
        let j = prefix.partition_point(|&p| scaled(p) < target);
        let below = j.checked_sub(1).map(|i| prefix[i]);
        let above = prefix.get(j).copied();
        let (v_lo, v_hi) = match (below, above) {
            (Some(b), Some(a)) => match distance(b).cmp(&distance(a)) {
                Ordering::Less => (b, b),
                Ordering::Greater => (a, a),
                Ordering::Equal => (b, a),
            },
            (Some(b), None) => (b, b),
            (None, Some(a)) => (a, a),
            (None, None) => unreachable!("a prefix has at least one entry"),
        };
        // The closest boundaries: every b with v_lo ≤ prefix[b] ≤ v_hi (contiguous, as prefix is sorted).
        let s_lo = prefix.partition_point(|&p| p < v_lo);
        let s_hi = prefix.partition_point(|&p| p <= v_hi) - 1;
        let (lo, hi) = feasible_range(prev, k, n, g);
        let (lo, hi) = if s_lo.max(lo) <= s_hi.min(hi) {
            (s_lo.max(lo), s_hi.min(hi))
        } else {
            // Closest boundaries at or after `prev` always exist (targets increase with k, and
            // `prev` is closest for line k − 1); keep the lines monotone even for a bad prefix.
            debug_assert!(s_hi >= prev, "closest boundaries lie behind the previous line");
            let hi = s_hi.max(prev);
            (s_lo.max(prev).min(hi), hi)
        };
        uniform_position(g, cum, k).clamp(lo, hi)
    })
}

/// Boundaries (`n + 1`, from `0` to `g`) moved from `old` towards the positions where the real
/// cost prefix `prefix` (non-decreasing, `g + 1` entries, linear inside each unit of length)
/// reaches the shares `cum[k] / cum[n]`: line `k` goes to `round(old + damping · (ideal − old))`,
/// then into [`feasible_range`]. With no cost at all the lines stay where they were.
pub(crate) fn damped_by_prefix(prefix: &[f64], cum: &[u64], old: &[usize], damping: f64) -> Vec<usize> {
    let g = prefix.len() - 1;
    let n = cum.len() - 1;
    debug_assert_eq!(old.len(), n + 1);
    let total = prefix[g];
    lines(g, n, |k, prev| {
        let from = old[k] as f64;
        let ideal = if total > 0.0 { crossing(prefix, total * cum[k] as f64 / cum[n] as f64) } else { from };
        let moved = (from + damping * (ideal - from)).round().max(0.0) as usize;
        let (lo, hi) = feasible_range(prev, k, n, g);
        moved.clamp(lo, hi)
    })
}

/// The real position where the piecewise-linear `prefix` first reaches `target`.
fn crossing(prefix: &[f64], target: f64) -> f64 {
    let i = prefix.partition_point(|&p| p < target);
    if i == 0 {
        return 0.0;
    }
    if i == prefix.len() {
        return (prefix.len() - 1) as f64;
    }
    let (a, b) = (prefix[i - 1], prefix[i]);
    (i - 1) as f64 + (target - a) / (b - a)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `0, 1, …, g`: the prefix of a unit cost per unit of length.
    fn identity_prefix(g: usize) -> Vec<u64> {
        (0..=g as u64).collect()
    }

    #[test]
    fn uniform_positions_round_half_down() {
        assert_eq!(uniform_bounds(10, &[0, 1, 2, 3, 4]), vec![0, 2, 5, 7, 10]);
        assert_eq!(uniform_bounds(3, &[0, 1, 2]), vec![0, 1, 3]);
        // A unit cost everywhere: the closest boundaries are the nearest ones.
        assert_eq!(place_by_prefix(&identity_prefix(10), &[0, 1, 2, 3, 4]), vec![0, 2, 5, 7, 10]);
        // Fewer units of length than parts: empty parts, monotone lines.
        assert_eq!(uniform_bounds(2, &[0, 1, 2, 3, 4]), vec![0, 0, 1, 1, 2]);
    }

    #[test]
    fn parts_kept_non_empty() {
        // Shares 3 : 1 : 1 of 3 units: nearest positions 1.8 → 2 and 2.4 → 2 would empty part 1.
        assert_eq!(uniform_bounds(3, &[0, 3, 4, 5]), vec![0, 1, 2, 3]);
        // Zero cost: every boundary is closest, so the non-empty one is taken.
        assert_eq!(place_by_prefix(&[0, 0, 0, 0], &[0, 3, 4, 5]), vec![0, 1, 2, 3]);
        // A unit cost: boundary 2 alone is closest to 1.8 and to 2.4; part 1 stays empty.
        assert_eq!(place_by_prefix(&identity_prefix(3), &[0, 3, 4, 5]), vec![0, 2, 2, 3]);
    }

    #[test]
    fn zero_cost_is_uniform_and_hot_cell_spreads_the_rest() {
        assert_eq!(place_by_prefix(&[0; 11], &[0, 1, 2, 3, 4]), vec![0, 2, 5, 7, 10]);
        // All the cost in unit 0 (more than a part's share): the target 1/4 is closest to boundary
        // 0, so part 0 is empty; the lines with ties spread over the cost-free rest.
        let hot_first = [0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1];
        assert_eq!(place_by_prefix(&hot_first, &[0, 1, 2, 3, 4]), vec![0, 0, 5, 7, 10]);
        // All the cost in the last unit: the target 3/4 is closest to boundary 10.
        let hot_last = [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1];
        assert_eq!(place_by_prefix(&hot_last, &[0, 1, 2, 3, 4]), vec![0, 2, 5, 10, 10]);
    }

    #[test]
    fn closest_prefix_wins() {
        // Costs 1, 1, 6, 1, 1: halves at 5 of 10 → boundary 2 (prefix 2, distance 3) or 3 (8, 3): tie,
        // both closest; the uniform position 2.5 rounds half down to 2.
        assert_eq!(place_by_prefix(&[0, 1, 2, 8, 9, 10], &[0, 1, 2]), vec![0, 2, 5]);
        assert_eq!(place_by_prefix(&[0, 1, 2, 3, 9, 10], &[0, 1, 2]), vec![0, 3, 5]);
    }

    #[test]
    fn damped_moves_part_of_the_way() {
        let prefix: Vec<f64> = (0..=10).map(|x| x as f64).collect();
        assert_eq!(damped_by_prefix(&prefix, &[0, 1, 2], &[0, 9, 10], 0.5), vec![0, 7, 10]);
        assert_eq!(damped_by_prefix(&prefix, &[0, 1, 2], &[0, 9, 10], 1.0), vec![0, 5, 10]);
        assert_eq!(damped_by_prefix(&[0.0; 11], &[0, 1, 2], &[0, 9, 10], 1.0), vec![0, 9, 10]);
    }
}
