//! Gram matrices of the captured targets, and least squares from them.
//!
//! With `T_c` the p × n matrix of channel c's target pixels (one column per capture), the
//! uncentred Gram `R_c = T_cᵀ T_c` (n × n) is all that the leave-one-out error ([`super::loo`])
//! and the oracle combination `min_λ ‖T_c λ − I‖²` need. It is summed band by band,
//! `R_c = Σ_bands X_cᵀ X_c`, so a region of any size costs one n × n matrix per channel and one
//! band of samples.

use super::factors::CHANNELS;
use faer::{linalg::matmul::matmul, Accum, Mat, Par};

/// `R_c = Σ X_cᵀ X_c` over bands of samples, for the three channels.
pub struct GramAccumulator {
    n: usize,
    gram: Vec<Mat<f64>>,
    band: Vec<Mat<f64>>,
}

impl GramAccumulator {
    pub fn new(n: usize) -> Self {
        GramAccumulator { n, gram: vec![Mat::zeros(n, n); CHANNELS], band: vec![Mat::zeros(0, n); CHANNELS] }
    }

    /// Starts a band of `pixels` samples per capture (their values are then set by [`Self::set`]).
    pub fn begin_band(&mut self, pixels: usize) {
        for x in &mut self.band {
            if x.nrows() != pixels {
                *x = Mat::zeros(pixels, self.n);
            }
        }
    }

    /// Sets the band's sample `pixel` of capture `capture` (linear RGB).
    pub fn set(&mut self, pixel: usize, capture: usize, rgb: &[f32]) {
        for c in 0..CHANNELS {
            self.band[c][(pixel, capture)] = f64::from(rgb[c]);
        }
    }

    /// The band's value of `pixel` for `capture` in `channel`.
    pub fn sample(&self, channel: usize, pixel: usize, capture: usize) -> f64 {
        self.band[channel][(pixel, capture)]
    }

    /// Adds the band's `X_cᵀ X_c` to the sums.
    pub fn end_band(&mut self) {
        for (g, x) in self.gram.iter_mut().zip(&self.band) {
            matmul(g.as_mut(), Accum::Add, x.transpose(), x.as_ref(), 1.0, Par::Seq);
        }
    }

    /// `R_c` per channel, n × n row-major.
    pub fn into_rows(self) -> Vec<Vec<f64>> {
        let n = self.n;
        self.gram.iter().map(|g| (0..n * n).map(|ij| g[(ij / n, ij % n)]).collect()).collect()
    }
}

/// Least squares `min ‖Tλ − I‖²` from `R = TᵀT` (n × n row-major) and `b = TᵀI`, by Cholesky of
/// `R + εI` with `ε = 1e-10 · trace(R)/n` to keep it definite when captures are collinear.
pub fn least_squares(r: &[f64], b: &[f64], n: usize) -> Vec<f64> {
    let eps = 1e-10 * (0..n).map(|i| r[i * n + i]).sum::<f64>() / n as f64;
    let mut l = Mat::<f64>::zeros(n, n);
    for j in 0..n {
        let d = r[j * n + j] + eps - (0..j).map(|k| l[(j, k)] * l[(j, k)]).sum::<f64>();
        let d = d.max(eps).sqrt();
        l[(j, j)] = d;
        for i in j + 1..n {
            let s = r[i * n + j] - (0..j).map(|k| l[(i, k)] * l[(j, k)]).sum::<f64>();
            l[(i, j)] = s / d;
        }
    }
    let mut y = vec![0.0; n];
    for i in 0..n {
        y[i] = (b[i] - (0..i).map(|k| l[(i, k)] * y[k]).sum::<f64>()) / l[(i, i)];
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        x[i] = (y[i] - (i + 1..n).map(|k| l[(k, i)] * x[k]).sum::<f64>()) / l[(i, i)];
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::testutil::Lcg;

    /// Random p × n samples per channel, as interleaved RGB rows per capture.
    fn samples(p: usize, n: usize, rng: &mut Lcg) -> Vec<Vec<[f32; 3]>> {
        (0..n)
            .map(|_| (0..p).map(|_| [rng.uniform() as f32, rng.uniform() as f32, rng.uniform() as f32]).collect())
            .collect()
    }

    #[test]
    fn banded_gram_equals_the_sum_over_all_pixels() {
        let (p, n) = (37, 5);
        let mut rng = Lcg::new(4);
        let t = samples(p, n, &mut rng);
        let mut acc = GramAccumulator::new(n);
        // Bands of uneven size, the last shorter.
        for (start, end) in [(0, 10), (10, 13), (13, 30), (30, 37)] {
            acc.begin_band(end - start);
            for i in 0..n {
                for px in start..end {
                    acc.set(px - start, i, &t[i][px]);
                }
            }
            assert_eq!(acc.sample(2, 0, 1), f64::from(t[1][start][2]));
            acc.end_band();
        }
        let rows = acc.into_rows();
        for c in 0..CHANNELS {
            for i in 0..n {
                for j in 0..n {
                    let direct: f64 = (0..p).map(|px| f64::from(t[i][px][c]) * f64::from(t[j][px][c])).sum();
                    assert!((rows[c][i * n + j] - direct).abs() < 1e-12 * direct.max(1.0), "c {c} ({i}, {j})");
                }
            }
        }
    }

    #[test]
    fn least_squares_meets_the_normal_equations_and_recovers_an_exact_combination() {
        let (p, n) = (60, 6);
        let mut rng = Lcg::new(8);
        let t: Vec<Vec<f64>> = (0..n).map(|_| (0..p).map(|_| rng.uniform()).collect()).collect();
        let want: Vec<f64> = (0..n).map(|_| rng.uniform() - 0.5).collect();
        let target: Vec<f64> = (0..p).map(|px| (0..n).map(|i| want[i] * t[i][px]).sum()).collect();
        let r: Vec<f64> = (0..n * n).map(|ij| (0..p).map(|px| t[ij / n][px] * t[ij % n][px]).sum()).collect();
        let b: Vec<f64> = (0..n).map(|i| (0..p).map(|px| t[i][px] * target[px]).sum()).collect();
        let got = least_squares(&r, &b, n);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-6, "{got:?} vs {want:?}");
        }
        // A target outside the span: the residual is orthogonal to every capture.
        let noisy: Vec<f64> = target.iter().map(|v| v + 0.1 * rng.normal()).collect();
        let b: Vec<f64> = (0..n).map(|i| (0..p).map(|px| t[i][px] * noisy[px]).sum()).collect();
        let x = least_squares(&r, &b, n);
        for i in 0..n {
            let resid: f64 =
                (0..p).map(|px| t[i][px] * (noisy[px] - (0..n).map(|k| x[k] * t[k][px]).sum::<f64>())).sum();
            assert!(resid.abs() < 1e-8, "capture {i}: {resid}");
        }
    }

    #[test]
    fn collinear_captures_stay_finite() {
        let n = 3;
        // Captures 0 and 1 identical: R is singular.
        let t = [[1.0, 2.0, 0.5, 0.1], [1.0, 2.0, 0.5, 0.1], [0.3, 0.1, 0.9, 0.4]];
        let r: Vec<f64> = (0..n * n).map(|ij| (0..4).map(|px| t[ij / n][px] * t[ij % n][px]).sum()).collect();
        let b: Vec<f64> = (0..n).map(|i| (0..4).map(|px| t[i][px] * t[0][px]).sum()).collect();
        let x = least_squares(&r, &b, n);
        assert!(x.iter().all(|v| v.is_finite()));
        assert!((x[0] + x[1] - 1.0).abs() < 1e-4 && x[2].abs() < 1e-4, "{x:?}");
    }
}
