//! MAP coefficients for a probe some of whose values are lower bounds (a clipped highlight).
//!
//! Where the camera recorded white, the probe says "at least this bright", not the brightness.
//! Fitting those values as they are makes the fit as dark as the clip; the censored MAP estimate
//! fits them only where the reconstruction falls below them. With `B` the bounded rows and the
//! MAP objective of [`super::map`] written over the columns `X` (the prior's components, and for
//! [`SumRule::Free`] the mean probe `S̄` with the sum `s` as one more unknown),
//!
//! `min_x Σ_{r∉B} (y_r − X_r x)² + Σ_{r∈B} max(0, y_r − X_r x)² + xᵀ D x`,
//!
//! where for `Σλ = 1` `y = S − S̄`, `x = c` (eq. 14's coordinates, `c_j = √n σ_j d_j`) and
//! `D = η diag(σ⁻²)`; for the free sum `y = S`, `x = (s, c)`, `X = [S̄ U_k]` and `D = η diag(1, σ⁻²)`.
//! The objective is convex and piecewise quadratic. Its minimum is found by the active-set
//! (semi-smooth Newton) iteration: a bounded row whose fit lies above its bound is dropped, one
//! whose fit falls below it is kept as a value; each step solves the ridge system with the
//! dropped rows' outer products taken off the full Gram, `(XᵀX − X_Fᵀ X_F + D) x = Xᵀy − X_Fᵀ y_F`
//! (a (k+1)-square Cholesky). When the set stops changing, every dropped row is fitted at or
//! above its bound and every kept one at or below it: the gradient of the censored objective is
//! the kept system's, zero, so the point is the minimum. With no bounded row, or none the fit
//! exceeds, this is [`super::map::solve`] exactly.

use super::map::{self, MapOptions, MapSolution, MapWorkspace, SumRule};
use super::{ChannelPrior, Eta, SolverError};

/// Steps of the active-set iteration before it settles for the best point seen (it converges
/// in a handful on probes; the bound keeps a cycling set from running on).
pub const MAX_STEPS: usize = 64;

/// A bounded solve and how its lower bounds were used.
#[derive(Debug, Clone, PartialEq)]
pub struct Bounded {
    pub solution: MapSolution,
    /// Rows of the probe taken as lower bounds.
    pub bounded: usize,
    /// Of those, the rows the fit puts above their recorded value (brighter than the clip).
    pub raised: usize,
    /// Active-set steps taken.
    pub steps: usize,
    /// Whether the active set settled (else the best point of [`MAX_STEPS`] is returned).
    pub converged: bool,
}

/// Solves the probe `s` (m values) as [`map::solve`] does, taking each value at or above `level`
/// as a lower bound (module docs). The second pass, if asked for, runs on the censored solution.
pub fn solve_bounded(
    prior: &ChannelPrior,
    s: &[f64],
    level: f64,
    opts: &MapOptions,
    ws: &mut MapWorkspace,
) -> Result<Bounded, SolverError> {
    let rows: Vec<usize> = (0..s.len()).filter(|&r| s[r] >= level).collect();
    if rows.is_empty() {
        let solution = map::solve(prior, s, opts, ws)?;
        return Ok(Bounded { solution, bounded: 0, raised: 0, steps: 0, converged: true });
    }
    // η as the plain solve would choose it (GCV on the probe as recorded), then fixed.
    let eta_relative = match opts.eta {
        Eta::Relative(r) => r,
        Eta::Gcv => map::solve(prior, s, &MapOptions { second_pass: None, ..*opts }, ws)?.eta_relative,
    };
    let system = System::new(prior, s, opts.sum, eta_relative)?;
    let (x, raised, steps, converged) = system.minimise(&rows)?;
    let mut solution = system.solution(&x, eta_relative);
    if let Some(factor) = opts.second_pass {
        map::add_second_pass(prior, solution.eta, factor, &mut solution.d, ws);
        let sum = solution.mean_weight + solution.c_sum;
        solution.c_sum = solution.d.iter().zip(&prior.v_sum).map(|(d, v)| d * v).sum();
        solution.mean_weight = sum - solution.c_sum;
    }
    Ok(Bounded { solution, bounded: rows.len(), raised, steps, converged })
}

/// The ridge system over the columns `X` for one probe (module docs).
struct System<'a> {
    prior: &'a ChannelPrior,
    free: bool,
    /// The columns of `X` (m values each).
    cols: Vec<&'a [f64]>,
    /// `y` (m values).
    y: Vec<f64>,
    /// `XᵀX + D`, row-major.
    gram: Vec<f64>,
    /// `Xᵀy`.
    rhs: Vec<f64>,
    /// `yᵀy`.
    yy: f64,
}

impl<'a> System<'a> {
    fn new(prior: &'a ChannelPrior, s: &[f64], sum: SumRule, eta_relative: f64) -> Result<Self, SolverError> {
        if let Some(element) = s.iter().position(|x| !x.is_finite()) {
            return Err(SolverError::NonFiniteProbe { element });
        }
        let eta = eta_relative * prior.sigma[0] * prior.sigma[0];
        let free = sum == SumRule::Free;
        let mut cols: Vec<&[f64]> = Vec::with_capacity(prior.rank() + 1);
        let mut penalty = Vec::with_capacity(prior.rank() + 1);
        if free {
            cols.push(&prior.mean);
            penalty.push(eta);
        }
        for j in 0..prior.rank() {
            cols.push(prior.u_col(j));
            penalty.push(eta / (prior.sigma[j] * prior.sigma[j]).max(f64::MIN_POSITIVE));
        }
        let y: Vec<f64> = if free { s.to_vec() } else { s.iter().zip(&prior.mean).map(|(x, m)| x - m).collect() };
        let q = cols.len();
        let mut xtx = vec![0.0; q * q];
        for a in 0..q {
            for b in a..q {
                let v = super::dot(cols[a], cols[b]);
                xtx[a * q + b] = v;
                xtx[b * q + a] = v;
            }
        }
        let mut gram = xtx;
        for (a, p) in penalty.iter().enumerate() {
            gram[a * q + a] += p;
        }
        let rhs: Vec<f64> = cols.iter().map(|c| super::dot(c, &y)).collect();
        let yy = super::dot(&y, &y);
        Ok(System { prior, free, cols, y, gram, rhs, yy })
    }

    fn q(&self) -> usize {
        self.cols.len()
    }

    /// `X_r x`.
    fn fit(&self, r: usize, x: &[f64]) -> f64 {
        self.cols.iter().zip(x).map(|(c, xi)| c[r] * xi).sum()
    }

    /// The ridge solution with the rows `dropped` left out.
    fn solve_without(&self, dropped: &[usize]) -> Result<Vec<f64>, SolverError> {
        let q = self.q();
        let mut m = self.gram.clone();
        let mut b = self.rhs.clone();
        let mut xr = vec![0.0; q];
        for &r in dropped {
            for (v, c) in xr.iter_mut().zip(&self.cols) {
                *v = c[r];
            }
            for a in 0..q {
                b[a] -= xr[a] * self.y[r];
                for c in 0..q {
                    m[a * q + c] -= xr[a] * xr[c];
                }
            }
        }
        super::chol::factor(&mut m, q, 0.0).ok_or(SolverError::MaskedSingular)?;
        super::chol::apply(&m, &mut b, q);
        Ok(b)
    }

    /// The censored objective at `x` over the bounded `rows` (module docs).
    fn objective(&self, x: &[f64], rows: &[usize]) -> f64 {
        let q = self.q();
        let quad: f64 = (0..q).map(|a| x[a] * (0..q).map(|b| self.gram[a * q + b] * x[b]).sum::<f64>()).sum();
        let penalised = self.yy - 2.0 * super::dot(x, &self.rhs) + quad;
        rows.iter().fold(penalised, |acc, &r| {
            let e = self.y[r] - self.fit(r, x);
            acc - e * e + e.max(0.0).powi(2)
        })
    }

    /// The active-set iteration: `(x, rows raised, steps, converged)`.
    fn minimise(&self, rows: &[usize]) -> Result<(Vec<f64>, usize, usize, bool), SolverError> {
        let mut dropped: Vec<usize> = Vec::new();
        let mut best: Option<(f64, Vec<f64>, usize)> = None;
        for step in 1..=MAX_STEPS {
            let x = self.solve_without(&dropped)?;
            let next: Vec<usize> = rows.iter().copied().filter(|&r| self.fit(r, &x) > self.y[r]).collect();
            if next == dropped {
                return Ok((x, next.len(), step, true));
            }
            let f = self.objective(&x, rows);
            if best.as_ref().is_none_or(|(b, _, _)| f < *b) {
                best = Some((f, x, dropped.len()));
            }
            dropped = next;
        }
        let (_, x, raised) = best.ok_or(SolverError::MaskedSingular)?;
        Ok((x, raised, MAX_STEPS, false))
    }

    /// `x` as the factors take it: `d_j = c_j / (√n σ_j)`, `Σλ = s` (or 1).
    fn solution(&self, x: &[f64], eta_relative: f64) -> MapSolution {
        let prior = self.prior;
        let (sum, c) = if self.free { (x[0], &x[1..]) } else { (1.0, x) };
        let sqrt_n = (prior.n as f64).sqrt();
        let d: Vec<f64> = c.iter().zip(&prior.sigma).map(|(ci, s)| ci / (sqrt_n * s)).collect();
        let c_sum: f64 = d.iter().zip(&prior.v_sum).map(|(d, v)| d * v).sum();
        let eta = eta_relative * prior.sigma[0] * prior.sigma[0];
        MapSolution { d, c_sum, mean_weight: sum - c_sum, eta, eta_relative }
    }
}

#[cfg(test)]
mod tests;
