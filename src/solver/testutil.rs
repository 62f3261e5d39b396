//! Test data and references computed another way than the solver does.
#![cfg(test)]

/// The project's generator ([`crate::rng::Rng`]) under the name the solver tests use.
pub type Lcg = crate::rng::Rng;

/// n probe vectors of length m (column-major), made of `rank` positive random patterns mixed with
/// positive weights, plus noise at 1e-6: values around 0..1, singular values spread over decades.
pub fn random_probes(m: usize, n: usize, rank: usize, rng: &mut Lcg) -> Vec<f64> {
    random_probes_with_noise(m, n, rank, 1e-6, rng)
}

/// As [`random_probes`] with a given noise level (0 gives exact rank).
pub fn random_probes_with_noise(m: usize, n: usize, rank: usize, noise: f64, rng: &mut Lcg) -> Vec<f64> {
    let patterns: Vec<Vec<f64>> = (0..rank).map(|_| (0..m).map(|_| rng.uniform()).collect()).collect();
    let mut s = vec![0.0; m * n];
    for i in 0..n {
        for (q, pat) in patterns.iter().enumerate() {
            let w = rng.uniform() / (1.0 + q as f64);
            for r in 0..m {
                s[i * m + r] += w * pat[r];
            }
        }
        for r in 0..m {
            s[i * m + r] += noise * rng.normal();
        }
    }
    s
}

/// λ from the dense normal equations `(AᵀA + nη I) x = Aᵀ(S − S̄)`, `λ = x + (1 − Σx)/n`,
/// solved by Gaussian elimination with partial pivoting on the n × n system.
pub fn dense_map_reference(s: &[f64], m: usize, n: usize, probe: &[f64], eta: f64) -> Vec<f64> {
    let mean: Vec<f64> = (0..m).map(|r| (0..n).map(|i| s[i * m + r]).sum::<f64>() / n as f64).collect();
    let a = |r: usize, i: usize| s[i * m + r] - mean[r];
    let mut sys = vec![vec![0.0; n + 1]; n];
    for i in 0..n {
        for j in 0..n {
            sys[i][j] = (0..m).map(|r| a(r, i) * a(r, j)).sum::<f64>() + if i == j { n as f64 * eta } else { 0.0 };
        }
        sys[i][n] = (0..m).map(|r| a(r, i) * (probe[r] - mean[r])).sum();
    }
    let x = gauss_solve(sys);
    let sum: f64 = x.iter().sum();
    x.iter().map(|xi| xi + (1.0 - sum) / n as f64).collect()
}

/// λ with the sum rule dropped, in the span of the columns `basis` (n-vectors): `λ = Q y` with
/// `(QᵀPᵀPQ + nη QᵀQ) y = QᵀPᵀ probe`, P the raw probes (m × n, column-major); the unit basis
/// gives `(PᵀP + nηI)⁻¹ Pᵀ probe`.
pub fn dense_free_reference(s: &[f64], m: usize, n: usize, probe: &[f64], eta: f64, basis: &[Vec<f64>]) -> Vec<f64> {
    let pq: Vec<Vec<f64>> =
        basis.iter().map(|q| (0..m).map(|r| (0..n).map(|i| s[i * m + r] * q[i]).sum()).collect()).collect();
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let k = basis.len();
    let mut sys = vec![vec![0.0; k + 1]; k];
    for a in 0..k {
        for b in 0..k {
            sys[a][b] = dot(&pq[a], &pq[b]) + n as f64 * eta * dot(&basis[a], &basis[b]);
        }
        sys[a][k] = dot(&pq[a], probe);
    }
    let y = gauss_solve(sys);
    (0..n).map(|i| basis.iter().zip(&y).map(|(q, yj)| q[i] * yj).sum()).collect()
}

/// Solves the augmented system `[M | b]` in place.
pub fn gauss_solve(mut sys: Vec<Vec<f64>>) -> Vec<f64> {
    let n = sys.len();
    for col in 0..n {
        let piv = (col..n).max_by(|&a, &b| sys[a][col].abs().total_cmp(&sys[b][col].abs())).unwrap(); // ok: test-only module (#![cfg(test)])
        sys.swap(col, piv);
        for row in col + 1..n {
            let f = sys[row][col] / sys[col][col];
            for c in col..=n {
                sys[row][c] -= f * sys[col][c];
            }
        }
    }
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let s: f64 = (row + 1..n).map(|c| sys[row][c] * x[c]).sum();
        x[row] = (sys[row][n] - s) / sys[row][row];
    }
    x
}
