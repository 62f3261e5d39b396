//! The PCA prior of the probe images, one colour channel.
//!
//! `A = [S_1 − S̄ … S_n − S̄]` (m × n). Two routes to its thin SVD `A = U W Vᵀ`:
//!
//! * [`PcaMethod::Gram`]: `K = AᵀA = V W² Vᵀ` (n × n) by a symmetric eigen decomposition, then
//!   `U = A V W⁻¹`. Costs `m n²` for `K` and `n³` for the eigenproblem; in f64 the singular values
//!   are accurate to about `ε σ_1² / σ_i` relative, i.e. ~1e-6 at `σ_i/σ_1 = 1e-6`, which is below
//!   anything the MAP filter `σ²/(σ²+η)` lets through for any useful η.
//! * [`PcaMethod::Svd`]: faer's thin SVD of `A` directly (slower, accurate to ε for every σ).
//!
//! `σ_i = w_i / √n`. The rank `k` keeps the largest components by three rules: `σ_i ≥
//! min_rel_sigma · σ_1` (numerical floor), the smallest `k` whose energy `Σ_{i≤k} σ_i²` reaches
//! `energy · Σ σ²`, and `k ≤ max_rank`. `A 1 = 0`, so every kept column of `V` is orthogonal to
//! the all-ones vector; [`ChannelPrior::v_sum`] keeps `1ᵀ V_k` so callers can use eq. 17 exactly.

use super::{dot, SolverError, MIN_CAPTURES};
use faer::{linalg::matmul::matmul, Accum, Mat, Par, Side};

/// How the thin SVD of the centred probe matrix is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum PcaMethod {
    Gram,
    Svd,
}

/// Parameters of the prior; [`Default`] gives the values the appliance uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PriorParams {
    pub method: PcaMethod,
    /// Hard cap on the rank k.
    pub max_rank: usize,
    /// Components with `σ_i < min_rel_sigma · σ_1` are dropped.
    pub min_rel_sigma: f64,
    /// Keep the smallest k whose share of the total variance reaches this (1.0 keeps all).
    pub energy: f64,
}

impl Default for PriorParams {
    fn default() -> Self {
        PriorParams { method: PcaMethod::Gram, max_rank: 64, min_rel_sigma: 1e-6, energy: 1.0 }
    }
}

/// Scratch memory for training, sized once for (m, n) and reused across channels.
pub struct PriorWorkspace {
    a: Mat<f64>,
    gram: Mat<f64>,
}

impl PriorWorkspace {
    pub fn new(m: usize, n: usize) -> Self {
        PriorWorkspace { a: Mat::zeros(m, n), gram: Mat::zeros(n, n) }
    }
}

/// The probe prior of one colour channel, truncated to rank k.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelPrior {
    /// Number of captures n.
    pub n: usize,
    /// Probe length m.
    pub m: usize,
    /// `S̄`, m values.
    pub mean: Vec<f64>,
    /// `U_k`, column-major m × k (column j contiguous).
    pub u: Vec<f64>,
    /// `σ_1 ≥ … ≥ σ_k > 0`.
    pub sigma: Vec<f64>,
    /// `V_k`, column-major n × k.
    pub v: Vec<f64>,
    /// `1ᵀ V_k` (zero up to rounding, kept so eq. 17 is applied exactly).
    pub v_sum: Vec<f64>,
    /// `Σ σ_i²` over all components, kept or not.
    pub total_variance: f64,
}

impl ChannelPrior {
    /// Learns the prior from the n probe vectors, given column-major as `samples[i*m .. (i+1)*m]`.
    pub fn train(
        samples: &[f64],
        m: usize,
        n: usize,
        params: &PriorParams,
        ws: &mut PriorWorkspace,
    ) -> Result<Self, SolverError> {
        assert_eq!(samples.len(), m * n, "samples must be m × n");
        Self::train_with(|i, col| col.copy_from_slice(&samples[i * m..(i + 1) * m]), m, n, params, ws)
    }

    /// Learns the prior from probe vectors that `fill(i, column)` writes straight into the
    /// workspace, so the caller needs no m × n copy of its own.
    pub fn train_with(
        mut fill: impl FnMut(usize, &mut [f64]),
        m: usize,
        n: usize,
        params: &PriorParams,
        ws: &mut PriorWorkspace,
    ) -> Result<Self, SolverError> {
        assert!(ws.a.nrows() == m && ws.a.ncols() == n, "workspace sized for another (m, n)");
        if n < MIN_CAPTURES {
            return Err(SolverError::TooFewCaptures { got: n, min: MIN_CAPTURES });
        }
        let mut column = vec![0.0; m];
        let mut mean = vec![0.0; m];
        for j in 0..n {
            fill(j, &mut column);
            if let Some(element) = column.iter().position(|x| !x.is_finite()) {
                return Err(SolverError::NonFinite { capture: j, element });
            }
            for ((d, s), x) in ws.a.col_mut(j).iter_mut().zip(mean.iter_mut()).zip(&column) {
                *d = *x;
                *s += x;
            }
        }
        let inv_n = 1.0 / n as f64;
        mean.iter_mut().for_each(|s| *s *= inv_n);
        for j in 0..n {
            for (d, mu) in ws.a.col_mut(j).iter_mut().zip(&mean) {
                *d -= mu;
            }
        }
        let (w, v_full) = match params.method {
            PcaMethod::Gram => gram_route(ws)?,
            PcaMethod::Svd => svd_route(ws)?,
        };
        let total_variance: f64 = w.iter().map(|w| w * w).sum::<f64>() * inv_n;
        let w1 = w.first().copied().unwrap_or(0.0);
        if w1.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) || !total_variance.is_finite() {
            return Err(SolverError::NoVariance);
        }
        let k = choose_rank(&w, params, total_variance * n as f64);
        let sqrt_n = (n as f64).sqrt();
        let sigma: Vec<f64> = w[..k].iter().map(|w| w / sqrt_n).collect();
        let mut v = vec![0.0; n * k];
        for j in 0..k {
            for i in 0..n {
                v[j * n + i] = v_full[(i, j)];
            }
        }
        // U_k = A V_k W_k⁻¹.
        let mut u = vec![0.0; m * k];
        {
            let vk = faer::MatRef::from_column_major_slice(&v, n, k);
            let dst = faer::MatMut::from_column_major_slice_mut(&mut u, m, k);
            matmul(dst, Accum::Replace, ws.a.as_ref(), vk, 1.0, Par::Seq);
        }
        for j in 0..k {
            let inv = 1.0 / w[j];
            u[j * m..(j + 1) * m].iter_mut().for_each(|x| *x *= inv);
        }
        let v_sum = (0..k).map(|j| v[j * n..(j + 1) * n].iter().sum()).collect();
        Ok(ChannelPrior { n, m, mean, u, sigma, v, v_sum, total_variance })
    }

    /// Rank k of the prior.
    pub fn rank(&self) -> usize {
        self.sigma.len()
    }

    /// The prior keeping its first `k` components (all of them if it has fewer).
    pub fn truncated(&self, k: usize) -> ChannelPrior {
        let k = k.min(self.rank());
        ChannelPrior {
            n: self.n,
            m: self.m,
            mean: self.mean.clone(),
            u: self.u[..k * self.m].to_vec(),
            sigma: self.sigma[..k].to_vec(),
            v: self.v[..k * self.n].to_vec(),
            v_sum: self.v_sum[..k].to_vec(),
            total_variance: self.total_variance,
        }
    }

    /// Column j of `U_k`.
    pub fn u_col(&self, j: usize) -> &[f64] {
        &self.u[j * self.m..(j + 1) * self.m]
    }

    /// Column j of `V_k`.
    pub fn v_col(&self, j: usize) -> &[f64] {
        &self.v[j * self.n..(j + 1) * self.n]
    }

    /// `p = U_kᵀ (S − S̄)` into `p` (k values); returns `‖S − S̄‖²`. `centred` is scratch of length m.
    pub fn project(&self, s: &[f64], centred: &mut [f64], p: &mut [f64]) -> Result<f64, SolverError> {
        assert_eq!(s.len(), self.m);
        assert_eq!(p.len(), self.rank());
        if let Some(element) = s.iter().position(|x| !x.is_finite()) {
            return Err(SolverError::NonFiniteProbe { element });
        }
        for ((c, x), mu) in centred.iter_mut().zip(s).zip(&self.mean) {
            *c = x - mu;
        }
        for (j, pj) in p.iter_mut().enumerate() {
            *pj = dot(self.u_col(j), centred);
        }
        Ok(dot(centred, centred))
    }
}

fn choose_rank(w: &[f64], params: &PriorParams, total_w2: f64) -> usize {
    let floor = params.min_rel_sigma * w[0];
    let mut k = 0;
    let mut energy = 0.0;
    for &wi in w {
        if k >= params.max_rank || wi < floor || wi <= 0.0 {
            break;
        }
        k += 1;
        energy += wi * wi;
        if energy >= params.energy * total_w2 {
            break;
        }
    }
    k.max(1)
}

/// Returns `w` (descending) and `V` (n × n, columns matching `w`).
fn gram_route(ws: &mut PriorWorkspace) -> Result<(Vec<f64>, Mat<f64>), SolverError> {
    let n = ws.gram.nrows();
    matmul(ws.gram.as_mut(), Accum::Replace, ws.a.transpose(), ws.a.as_ref(), 1.0, Par::Seq);
    let evd = ws.gram.self_adjoint_eigen(Side::Lower).map_err(|_| SolverError::EigenFailed)?;
    let s = evd.S().column_vector();
    let vecs = evd.U();
    // faer sorts eigenvalues ascending; reverse to descending singular values.
    let mut w = Vec::with_capacity(n);
    let mut v = Mat::zeros(n, n);
    for j in 0..n {
        let src = n - 1 - j;
        w.push(s[src].max(0.0).sqrt());
        for i in 0..n {
            v[(i, j)] = vecs[(i, src)];
        }
    }
    Ok((w, v))
}

fn svd_route(ws: &mut PriorWorkspace) -> Result<(Vec<f64>, Mat<f64>), SolverError> {
    let svd = ws.a.thin_svd().map_err(|_| SolverError::SvdFailed)?;
    let s = svd.S().column_vector();
    let w = (0..s.nrows()).map(|i| s[i]).collect();
    Ok((w, svd.V().to_owned()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::testutil::{random_probes, random_probes_with_noise, Lcg};

    fn train(samples: &[f64], m: usize, n: usize, method: PcaMethod) -> ChannelPrior {
        let params = PriorParams { method, max_rank: n, ..PriorParams::default() };
        ChannelPrior::train(samples, m, n, &params, &mut PriorWorkspace::new(m, n)).unwrap()
    }

    #[test]
    fn gram_and_svd_routes_agree_and_reconstruct_a() {
        let (m, n) = (200, 30);
        // Exact rank 8: both routes keep 8 components and must reproduce A to rounding.
        let s = random_probes_with_noise(m, n, 8, 0.0, &mut Lcg::new(7));
        let g = train(&s, m, n, PcaMethod::Gram);
        let d = train(&s, m, n, PcaMethod::Svd);
        assert_eq!(g.rank(), 8);
        assert_eq!(d.rank(), 8);
        for (a, b) in g.sigma.iter().zip(&d.sigma) {
            assert!((a - b).abs() <= 1e-12 * g.sigma[0], "{a} vs {b}");
        }
        // U W Vᵀ = A, checked column by column.
        for i in 0..n {
            for r in 0..m {
                let rec: f64 =
                    (0..g.rank()).map(|j| g.u_col(j)[r] * g.sigma[j] * (n as f64).sqrt() * g.v_col(j)[i]).sum();
                let a = s[i * m + r] - g.mean[r];
                assert!((rec - a).abs() < 1e-10, "A[{r},{i}] = {a}, U W Vᵀ = {rec}");
            }
        }
    }

    #[test]
    fn columns_are_orthonormal_and_v_is_orthogonal_to_ones() {
        let (m, n) = (150, 20);
        let s = random_probes(m, n, 50, &mut Lcg::new(3));
        let p = train(&s, m, n, PcaMethod::Gram);
        for a in 0..p.rank() {
            for b in 0..p.rank() {
                let want = if a == b { 1.0 } else { 0.0 };
                assert!((dot(p.u_col(a), p.u_col(b)) - want).abs() < 1e-9);
                assert!((dot(p.v_col(a), p.v_col(b)) - want).abs() < 1e-9);
            }
            assert!(p.v_sum[a].abs() < 1e-9);
        }
        // At most n − 1 components: the centred matrix has rank ≤ n − 1.
        assert!(p.rank() < n);
    }

    #[test]
    fn gram_singular_values_are_accurate_down_to_the_floor() {
        // Full rank with a noise floor: σ spans several decades. The Gram route's error on σ_i is
        // about ε σ_1² / σ_i, so compare against the SVD route at a tolerance of 1e-9 σ_1.
        let (m, n) = (300, 40);
        let s = random_probes_with_noise(m, n, 10, 1e-4, &mut Lcg::new(17));
        let g = train(&s, m, n, PcaMethod::Gram);
        let d = train(&s, m, n, PcaMethod::Svd);
        assert!(d.sigma[d.rank() - 1] < 1e-3 * d.sigma[0], "the data must span decades");
        for (a, b) in g.sigma.iter().zip(&d.sigma) {
            assert!((a - b).abs() <= 1e-9 * d.sigma[0], "{a} vs {b}");
        }
    }

    #[test]
    fn rank_rules_cap_and_energy() {
        let (m, n) = (100, 25);
        let s = random_probes(m, n, 5, &mut Lcg::new(11));
        let mut ws = PriorWorkspace::new(m, n);
        let capped = PriorParams { max_rank: 3, ..PriorParams::default() };
        assert_eq!(ChannelPrior::train(&s, m, n, &capped, &mut ws).unwrap().rank(), 3);
        // The data has 5 strong directions plus tiny noise: 99.9 % energy needs at most 5.
        let energy = PriorParams { energy: 0.999, max_rank: n, ..PriorParams::default() };
        let k = ChannelPrior::train(&s, m, n, &energy, &mut ws).unwrap().rank();
        assert!((1..=5).contains(&k), "k = {k}");
    }

    #[test]
    fn bad_data_is_a_typed_error() {
        let (m, n) = (10, 4);
        let mut ws = PriorWorkspace::new(m, n);
        let mut s = vec![0.5; m * n];
        let p = PriorParams::default();
        assert_eq!(ChannelPrior::train(&s, m, n, &p, &mut ws), Err(SolverError::NoVariance));
        s[2 * m + 3] = f64::NAN;
        assert_eq!(ChannelPrior::train(&s, m, n, &p, &mut ws), Err(SolverError::NonFinite { capture: 2, element: 3 }));
        let mut ws2 = PriorWorkspace::new(m, 2);
        assert_eq!(
            ChannelPrior::train(&s[..2 * m], m, 2, &p, &mut ws2),
            Err(SolverError::TooFewCaptures { got: 2, min: 3 })
        );
    }
}
