//! Order statistics over sets that may be empty, the standard error of a mean, and the 3x3
//! linear algebra of the scene's normalisation.

/// The median (the upper one of an even count) of `v`, reordering it; `None` when `v` is empty
/// or holds a NaN.
pub fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() || v.iter().any(|x| x.is_nan()) {
        return None;
    }
    let k = v.len() / 2;
    v.select_nth_unstable_by(k, f64::total_cmp);
    Some(v[k])
}

/// The weighted median of `v` (value, weight): the least value at which the weights of it and
/// those below it reach half the total, reordering `v`; `None` when no weight is positive or a
/// value or weight is NaN. Negative weights count as 0.
pub fn weighted_median(v: &mut [(f64, f64)]) -> Option<f64> {
    if v.iter().any(|(x, w)| x.is_nan() || w.is_nan()) {
        return None;
    }
    let total: f64 = v.iter().map(|p| p.1.max(0.0)).sum();
    if !(total > 0.0 && total.is_finite()) {
        return None;
    }
    v.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
    let mut below = 0.0;
    for &(x, w) in v.iter() {
        below += w.max(0.0);
        if below >= 0.5 * total {
            return Some(x);
        }
    }
    v.last().map(|p| p.0)
}

/// The standard error of the mean of `v`: its sample standard deviation over the square root
/// of its count; 0 with fewer than two values.
pub fn standard_error(v: &[f64]) -> f64 {
    let n = v.len() as f64;
    if v.len() < 2 {
        return 0.0;
    }
    let mean = v.iter().sum::<f64>() / n;
    (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt()
}

/// The least eigenvalue of a symmetric 3x3 matrix (the closed form by the characteristic
/// polynomial's trigonometric roots).
pub fn symmetric_min_eigenvalue(a: [[f64; 3]; 3]) -> f64 {
    let p1 = a[0][1].powi(2) + a[0][2].powi(2) + a[1][2].powi(2);
    let q = (a[0][0] + a[1][1] + a[2][2]) / 3.0;
    if p1 == 0.0 {
        return a[0][0].min(a[1][1]).min(a[2][2]);
    }
    let p2 = (a[0][0] - q).powi(2) + (a[1][1] - q).powi(2) + (a[2][2] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    let b = [0, 1, 2].map(|i| [0, 1, 2].map(|j| (a[i][j] - if i == j { q } else { 0.0 }) / p));
    let det = b[0][0] * (b[1][1] * b[2][2] - b[1][2] * b[2][1]) - b[0][1] * (b[1][0] * b[2][2] - b[1][2] * b[2][0])
        + b[0][2] * (b[1][0] * b[2][1] - b[1][1] * b[2][0]);
    let phi = (det / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
    // The roots are q + 2p cos(phi + 2k pi / 3); k = 1 gives the least.
    q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos()
}

/// Solves the 3x3 system a x = b (Cramer's rule); None when a is singular.
pub fn solve3(a: [[f64; 3]; 3], b: [f64; 3]) -> Option<[f64; 3]> {
    let det3 = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det3(a);
    if d.is_nan() || d.abs() <= 1e-12 {
        return None;
    }
    Some([0, 1, 2].map(|k| {
        let mut m = a;
        for i in 0..3 {
            m[i][k] = b[i];
        }
        det3(m) / d
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_empty_and_odd_and_even_sets() {
        assert_eq!(median(&mut []), None);
        assert_eq!(median(&mut [f64::NAN, 1.0]), None);
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), Some(3.0));
    }

    #[test]
    fn weighted_median_follows_the_weights() {
        assert_eq!(weighted_median(&mut []), None);
        assert_eq!(weighted_median(&mut [(1.0, 0.0), (2.0, -1.0)]), None);
        assert_eq!(weighted_median(&mut [(1.0, f64::NAN)]), None);
        assert_eq!(weighted_median(&mut [(3.0, 1.0), (1.0, 1.0), (2.0, 1.0)]), Some(2.0));
        // One heavy value outweighs many light ones, and a far outlier moves nothing.
        assert_eq!(weighted_median(&mut [(5.0, 10.0), (1.0, 1.0), (2.0, 1.0), (3.0, 1.0)]), Some(5.0));
        assert_eq!(weighted_median(&mut [(1.0, 1.0), (2.0, 1.0), (3.0, 1.0), (1e9, 1.0)]), Some(2.0));
    }

    #[test]
    fn standard_error_of_a_mean() {
        assert_eq!(standard_error(&[]), 0.0);
        assert_eq!(standard_error(&[5.0]), 0.0);
        // Sample variance of 1, 2, 3, 4 is 5/3; over 4 values: sqrt(5/12).
        assert!((standard_error(&[1.0, 2.0, 3.0, 4.0]) - (5.0f64 / 12.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn least_eigenvalue_and_solve_agree_with_known_matrices() {
        assert!((symmetric_min_eigenvalue([[2.0, 0.0, 0.0], [0.0, 5.0, 0.0], [0.0, 0.0, 3.0]]) - 2.0).abs() < 1e-12);
        // [[2, 1, 0], [1, 2, 0], [0, 0, 4]]: eigenvalues 1, 3, 4.
        assert!((symmetric_min_eigenvalue([[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 4.0]]) - 1.0).abs() < 1e-12);
        let a = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]];
        let x = solve3(a, [1.0, 2.0, 3.0]).unwrap();
        for i in 0..3 {
            let r: f64 = (0..3).map(|j| a[i][j] * x[j]).sum();
            assert!((r - [1.0, 2.0, 3.0][i]).abs() < 1e-12);
        }
        assert!(solve3([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]], [1.0; 3]).is_none());
    }
}
