//! Order statistics over sets that may be empty.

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
}
