//! Least-squares fits and correlations of benchmark measurements.

/// A least-squares fit `y = Σ coef_j x_j`, with standard errors and R².
pub struct Fit {
    pub coef: Vec<f64>,
    pub se: Vec<f64>,
    pub r2: f64,
    pub n: usize,
}

/// Weighted least squares `y ≈ X β` (row `i` weighted by `w[i]`; all 1 without `w`) by the
/// normal equations on columns scaled to unit maximum (the cost column is ~10⁶ times the
/// intercept's), with the standard errors of `β` from `σ² (XᵀWX)⁻¹`, `σ²` the weighted
/// residual variance, and R² on the unweighted residuals; `None` if there are no more rows
/// than columns or `XᵀWX` is singular.
pub fn least_squares(x: &[Vec<f64>], y: &[f64], w: Option<&[f64]>) -> Option<Fit> {
    let (n, k) = (y.len(), x.first()?.len());
    if n <= k {
        return None;
    }
    let weight = |i: usize| w.map_or(1.0, |w| w[i]);
    let scale: Vec<f64> = (0..k)
        .map(|j| x.iter().map(|r| r[j].abs()).fold(0.0, f64::max))
        .map(|m| if m > 0.0 { m } else { 1.0 })
        .collect();
    let xs = |i: usize, j: usize| x[i][j] / scale[j];
    // [XᵀWX | I], reduced to [I | (XᵀWX)⁻¹] by Gauss–Jordan with partial pivoting.
    let mut a = vec![vec![0.0; 2 * k]; k];
    for (r, row) in a.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().take(k).enumerate() {
            *v = (0..n).map(|i| weight(i) * xs(i, r) * xs(i, c)).sum();
        }
        row[k + r] = 1.0;
    }
    for c in 0..k {
        let p = (c..k).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c].abs() < 1e-12 {
            return None;
        }
        a.swap(c, p);
        let pivot = a[c][c];
        a[c].iter_mut().for_each(|v| *v /= pivot);
        let pivot_row = a[c].clone();
        for i in (0..k).filter(|&i| i != c) {
            let f = a[i][c];
            a[i].iter_mut().zip(&pivot_row).for_each(|(v, p)| *v -= f * p);
        }
    }
    let inv = |i: usize, j: usize| a[i][k + j];
    let xty: Vec<f64> = (0..k).map(|j| (0..n).map(|i| weight(i) * xs(i, j) * y[i]).sum()).collect();
    let beta: Vec<f64> = (0..k).map(|i| (0..k).map(|j| inv(i, j) * xty[j]).sum()).collect();
    let residual = |i: usize| y[i] - (0..k).map(|j| xs(i, j) * beta[j]).sum::<f64>();
    let rss: f64 = (0..n).map(|i| residual(i).powi(2)).sum();
    let weighted_rss: f64 = (0..n).map(|i| weight(i) * residual(i).powi(2)).sum();
    let mean = y.iter().sum::<f64>() / n as f64;
    let tss: f64 = y.iter().map(|y| (y - mean).powi(2)).sum();
    let sigma2 = weighted_rss / (n - k) as f64;
    Some(Fit {
        coef: (0..k).map(|j| beta[j] / scale[j]).collect(),
        se: (0..k).map(|j| (sigma2 * inv(j, j)).sqrt() / scale[j]).collect(),
        r2: if tss > 0.0 { 1.0 - rss / tss } else { 1.0 },
        n,
    })
}

/// Pearson's correlation of `a` and `b` (equal lengths); 0 when either is constant.
pub fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len()) as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma).powi(2);
        sbb += (y - mb).powi(2);
    }
    if saa > 0.0 && sbb > 0.0 {
        sab / (saa * sbb).sqrt()
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::{least_squares, pearson};

    #[test]
    fn least_squares_recovers_an_exact_plane() {
        let x: Vec<Vec<f64>> = (0..20).map(|i| vec![1e5 * (i as f64 + 1.0), ((i * 7) % 5) as f64, 1.0]).collect();
        let y: Vec<f64> = x.iter().map(|r| 2e-5 * r[0] + 0.5 * r[1] + 3.0).collect();
        let f = least_squares(&x, &y, None).unwrap();
        for (c, want) in f.coef.iter().zip([2e-5, 0.5, 3.0]) {
            assert!((c - want).abs() <= 1e-9 * want.abs().max(1.0), "{c} vs {want}");
        }
        assert!(f.r2 > 0.999_999);
        // Exact data fit exactly under any weights.
        let w: Vec<f64> = y.iter().map(|y| 1.0 / (y * y)).collect();
        let g = least_squares(&x, &y, Some(&w)).unwrap();
        assert!((g.coef[1] - 0.5).abs() < 1e-9 && (g.coef[2] - 3.0).abs() < 1e-9, "{:?}", g.coef);
        assert!(least_squares(&x[..3], &y[..3], None).is_none());
    }

    #[test]
    fn pearson_of_lines_and_constants() {
        let a = [1.0, 2.0, 3.0, 4.0];
        assert!((pearson(&a, &[3.0, 5.0, 7.0, 9.0]) - 1.0).abs() < 1e-12);
        assert!((pearson(&a, &[9.0, 7.0, 5.0, 3.0]) + 1.0).abs() < 1e-12);
        assert_eq!(pearson(&a, &[2.0; 4]), 0.0);
    }
}
