//! Small dense Cholesky solves (k × k row-major, k up to a few hundred), shared by the masked
//! and the restricted MAP systems.

/// Factors symmetric positive-definite `m` (k × k row-major) in place: its lower triangle becomes
/// `L` with `m = L Lᵀ`. `None` when a pivot is not above `min_pivot` (or is not finite).
pub fn factor(m: &mut [f64], k: usize, min_pivot: f64) -> Option<()> {
    debug_assert_eq!(m.len(), k * k);
    for j in 0..k {
        let mut d = m[j * k + j];
        for p in 0..j {
            d -= m[j * k + p] * m[j * k + p];
        }
        if !(d > min_pivot && d.is_finite()) {
            return None;
        }
        let d = d.sqrt();
        m[j * k + j] = d;
        for i in j + 1..k {
            let mut v = m[i * k + j];
            for p in 0..j {
                v -= m[i * k + p] * m[j * k + p];
            }
            m[i * k + j] = v / d;
        }
    }
    Some(())
}

/// Solves `L Lᵀ x = b` in place, with `L` as [`factor`] left it.
pub fn apply(l: &[f64], b: &mut [f64], k: usize) {
    for i in 0..k {
        let v = b[i] - (0..i).map(|p| l[i * k + p] * b[p]).sum::<f64>();
        b[i] = v / l[i * k + i];
    }
    for i in (0..k).rev() {
        let v = b[i] - (i + 1..k).map(|p| l[p * k + i] * b[p]).sum::<f64>();
        b[i] = v / l[i * k + i];
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn solves_a_positive_definite_system_and_refuses_a_singular_one() {
        let mut m = vec![4.0, 2.0, 0.4, 2.0, 3.0, 0.5, 0.4, 0.5, 2.0];
        let a = m.clone();
        let x = [1.0, -2.0, 0.5];
        let mut b: Vec<f64> = (0..3).map(|i| (0..3).map(|j| a[i * 3 + j] * x[j]).sum()).collect();
        super::factor(&mut m, 3, 0.0).unwrap();
        super::apply(&m, &mut b, 3);
        for (got, want) in b.iter().zip(x) {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
        let mut singular = vec![1.0, 1.0, 1.0, 1.0];
        assert!(super::factor(&mut singular, 2, 1e-12).is_none());
    }
}
