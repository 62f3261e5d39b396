//! The small dense solvers of the probe calibration ([`super::calibrate`]): a matrix product
//! split over two threads, Frobenius inner products, non-negative least squares in two
//! unknowns (closed form) and in many (FISTA: accelerated projected gradient, step `1/λ_max`),
//! and golden-section search.

use faer::{linalg::matmul::matmul, Accum, Mat, MatMut, MatRef, Par};

/// `dst = lhs · rhs`, split over two threads by columns when large.
pub(crate) fn gemm(dst: MatMut<'_, f32>, lhs: MatRef<'_, f32>, rhs: MatRef<'_, f32>) {
    gemm_acc(dst, Accum::Replace, lhs, rhs, 1.0);
}

/// `dst = alpha · lhs · rhs` (`Accum::Replace`) or `dst += alpha · lhs · rhs` (`Accum::Add`),
/// split over two threads by columns when large.
pub(crate) fn gemm_acc(dst: MatMut<'_, f32>, accum: Accum, lhs: MatRef<'_, f32>, rhs: MatRef<'_, f32>, alpha: f32) {
    let cols = dst.ncols();
    if cols < 2 || lhs.nrows() * lhs.ncols() * cols < (1 << 22) {
        matmul(dst, accum, lhs, rhs, alpha, Par::Seq);
        return;
    }
    let mid = cols / 2;
    let (a, b) = dst.split_at_col_mut(mid);
    let (ra, rb) = (rhs.subcols(0, mid), rhs.subcols(mid, cols - mid));
    std::thread::scope(|s| {
        s.spawn(move || matmul(b, accum, lhs, rb, alpha, Par::Seq));
        matmul(a, accum, lhs, ra, alpha, Par::Seq);
    });
}

pub(crate) fn product(lhs: MatRef<'_, f32>, rhs: MatRef<'_, f32>) -> Mat<f32> {
    let mut out = Mat::<f32>::zeros(lhs.nrows(), rhs.ncols());
    gemm(out.as_mut(), lhs, rhs);
    out
}

pub(crate) fn frob_dot(a: &Mat<f32>, b: &Mat<f32>) -> f64 {
    (0..a.ncols())
        .map(|j| {
            a.col_as_slice(j).iter().zip(b.col_as_slice(j)).map(|(x, y)| f64::from(*x) * f64::from(*y)).sum::<f64>()
        })
        .sum()
}

/// Non-negative least squares in two unknowns from the normal equations.
pub(crate) fn nnls2(g11: f64, g12: f64, g22: f64, r1: f64, r2: f64) -> (f64, f64) {
    let det = g11 * g22 - g12 * g12;
    if det > 1e-12 * g11 * g22 {
        let a = (g22 * r1 - g12 * r2) / det;
        let b = (g11 * r2 - g12 * r1) / det;
        if a >= 0.0 && b >= 0.0 {
            return (a, b);
        }
    }
    let only_a = if g11 > 0.0 { (r1 / g11).max(0.0) } else { 0.0 };
    let only_b = if g22 > 0.0 { (r2 / g22).max(0.0) } else { 0.0 };
    // Pick the one-sided fit with the smaller residual: −2ar1 + a²g11 vs −2br2 + b²g22.
    if -only_a * r1 <= -only_b * r2 {
        (only_a, 0.0)
    } else {
        (0.0, only_b)
    }
}

/// Golden-section search of a unimodal `f` on `[lo, hi]`: (argmin, min).
pub(crate) fn golden(mut lo: f64, mut hi: f64, iterations: usize, mut f: impl FnMut(f64) -> f64) -> (f64, f64) {
    let ratio = (5f64.sqrt() - 1.0) / 2.0;
    let mut x1 = hi - ratio * (hi - lo);
    let mut x2 = lo + ratio * (hi - lo);
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..iterations {
        if f1 <= f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - ratio * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + ratio * (hi - lo);
            f2 = f(x2);
        }
    }
    if f1 <= f2 {
        (x1, f1)
    } else {
        (x2, f2)
    }
}

/// `min ½ xᵀQx − rhsᵀx` over `x ≥ 0`, every column at once (FISTA with step `1/λ_max(Q)`),
/// with the gradient restart of O'Donoghue and Candès (2015): a column whose step went uphill
/// against its momentum, `(y − x_new)ᵀ(x_new − x_old) > 0`, starts its momentum again. On these
/// ill-conditioned light fits plain FISTA oscillates; restarted, it converges several times
/// faster, and a light fit left short of convergence is too smooth (its highlights too broad,
/// which the fit then makes up with a stronger lobe).
pub(crate) fn fista(q: &Mat<f32>, rhs: &Mat<f32>, x: &mut Mat<f32>, iterations: usize) {
    fista_adjusted(q, rhs, x, iterations, |_, _| {});
}

/// As [`fista`], with the linear term depending on the point: `adjust(y, r)` turns `r = rhs`
/// into the one at `y` before each step (a censored least-squares fit raises the data where the
/// model at `y` lies above a lower bound, which moves `Mᵀs` by the rows of those entries).
pub(crate) fn fista_adjusted(
    q: &Mat<f32>,
    rhs: &Mat<f32>,
    x: &mut Mat<f32>,
    iterations: usize,
    mut adjust: impl FnMut(&Mat<f32>, &mut Mat<f32>),
) {
    let (nd, n) = (q.nrows(), rhs.ncols());
    // λ_max by power iteration.
    let mut v = Mat::<f32>::from_fn(nd, 1, |i, _| 1.0 + (i % 7) as f32 * 0.01);
    let mut lmax = 0.0f64;
    for _ in 0..40 {
        let w = product(q.as_ref(), v.as_ref());
        let norm = w.col_as_slice(0).iter().map(|x| f64::from(*x).powi(2)).sum::<f64>().sqrt();
        if norm <= 0.0 || !norm.is_finite() {
            return;
        }
        lmax = norm;
        v = Mat::from_fn(nd, 1, |i, _| (f64::from(w[(i, 0)]) / norm) as f32);
    }
    let step = (1.0 / (1.05 * lmax)) as f32;
    let mut y = x.clone();
    let mut grad = Mat::<f32>::zeros(nd, n);
    let mut t = vec![1.0f64; n];
    let mut r = rhs.clone();
    for _ in 0..iterations {
        gemm(grad.as_mut(), q.as_ref(), y.as_ref());
        r.copy_from(rhs);
        adjust(&y, &mut r);
        for (j, tj) in t.iter_mut().enumerate() {
            let (xc, yc, gc, rc) =
                (x.col_as_slice_mut(j), y.col_as_slice_mut(j), grad.col_as_slice(j), r.col_as_slice(j));
            let mut uphill = 0.0f64;
            for k in 0..nd {
                let new = (yc[k] - step * (gc[k] - rc[k])).max(0.0);
                // `y − x_new` is the step times the gradient mapping (the gradient where no
                // bound is active).
                uphill += f64::from(yc[k] - new) * f64::from(new - xc[k]);
                yc[k] = new;
            }
            let t_next = if uphill > 0.0 { 1.0 } else { (1.0 + (1.0 + 4.0 * *tj * *tj).sqrt()) / 2.0 };
            let momentum = if uphill > 0.0 { 0.0 } else { ((*tj - 1.0) / t_next) as f32 };
            for k in 0..nd {
                let new = yc[k];
                yc[k] = new + momentum * (new - xc[k]);
                xc[k] = new;
            }
            *tj = t_next;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nnls_and_golden_section_agree_with_brute_force() {
        let (a, b) = nnls2(2.0, 0.5, 1.0, 1.0, -3.0);
        assert!(b == 0.0 && (a - 0.5).abs() < 1e-12);
        let (x, _) = golden(0.0, 4.0, 40, |x| (x - 1.3f64).powi(2));
        assert!((x - 1.3).abs() < 1e-6);
        // FISTA on a small positive-definite system whose solution has a zero component.
        let q = Mat::<f32>::from_fn(3, 3, |i, j| if i == j { 2.0 } else { 0.5 });
        let rhs = Mat::<f32>::from_fn(3, 1, |i, _| [1.0, 2.0, -3.0][i]);
        let mut x = Mat::<f32>::zeros(3, 1);
        fista(&q, &rhs, &mut x, 500);
        // KKT: x₂ = 0, and [2 .5; .5 2] x = [1, 2] → x = (0.2667, 0.9333).
        assert!((x[(0, 0)] - 0.26667).abs() < 1e-3 && (x[(1, 0)] - 0.93333).abs() < 1e-3 && x[(2, 0)] == 0.0, "{x:?}");
    }
}
