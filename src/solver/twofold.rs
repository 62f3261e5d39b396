//! λ's η by two-fold cross-validation along the route `relight` takes (issue 9).
//!
//! The captures split into two interleaved halves, `F_0 = {i even}` and `F_1 = {i odd}`: a sweep
//! stores its captures in the order the light moved, so each half covers the room as the whole
//! does, at half the density. For each fold `f`, a prior is learnt from the probes of `F_f`
//! alone (at the session's rank, at most `|F_f| − 1`), and each capture `j` of the other half is
//! relit from `F_f` exactly as `relight` relights a probe photo:
//!
//! 1. λ over `F_f` by the MAP of [`super::map`] at η, under `relight`'s sum rule: `Σλ` fitted
//!    when the free fit puts it (the mean over the channels) more than the tolerance from 1,
//!    `Σλ = 1` otherwise ([`Route::free_sum_beyond`]; a held-out capture has the captures'
//!    power, but its half-density fit need not say so, and `relight` would act on what it says);
//! 2. at each pixel, the captures of `F_f` that clipped there are replaced by their predictions
//!    from the others of `F_f` at the clip-aware pass's η, kept at least at the stored value
//!    (`max(v̂_s, v_s)`, the censored pass of [`super::clipped`]);
//! 3. the relit value `Σ_{i∈F_f} λ_i z_i` is clipped to [0, 1], as the image `relight` writes.
//!
//! It is scored against capture `j`'s stored value (itself clipped by the sensor, as the truth
//! of `eval` is clipped at white), `PSNR_j(η) = −10 log₁₀(mean over pixels and channels of the
//! squared error)`, and the curve is the mean of `PSNR_j(η)` over all n held-out captures of
//! both folds: the mean of a per-light PSNR, the figure issue 9 judges by.
//!
//! Closed-form leave-one-out ([`super::loo`]) scores the stored values through the whole linear
//! route: the clipped values count at their clipped level, the clip-aware pass and the output's
//! clip are not seen, and every held-out capture keeps its neighbours on the sweep. Along the
//! route the truth of the synthetic scenes wants a smaller η on the scenes with glossy objects,
//! which this criterion follows (docs/history.md, "Two-fold cross-validation along the route").
//!
//! Cost: two priors of n/2 captures, one small Cholesky per clipped pixel and channel for the
//! fills, one projection per held-out capture and channel (m·k), then `|grid| × n × 3` MAP
//! solves from it (two under the sum rule: free, then `Σλ = 1` where the fit is within the
//! tolerance) and `|grid| × n × 3 × P × n/2` multiply-adds over the `P` sampled pixels.

use super::clipped::Restriction;
use super::map;
use super::{ChannelPrior, PriorParams, PriorWorkspace, SolverError};
use faer::{linalg::matmul::matmul, Accum, MatMut, MatRef, Par};

/// The target values of n captures at P sampled pixels, and where the sensor clipped them.
#[derive(Debug, Clone, PartialEq)]
pub struct PixelSamples {
    pub n: usize,
    pub pixels: usize,
    /// `values[(c · P + x) · n + i]`: channel c of pixel x in capture i (linear, white = 1).
    pub values: Vec<f32>,
    /// `clipped[x · n + i]`: bit c set where channel c of pixel x clipped in capture i.
    pub clipped: Vec<u8>,
}

impl PixelSamples {
    /// Room for `pixels` pixels of `n` captures, all zero and unclipped.
    pub fn zeros(n: usize, pixels: usize) -> Self {
        PixelSamples { n, pixels, values: vec![0.0; 3 * pixels * n], clipped: vec![0; pixels * n] }
    }

    fn value(&self, c: usize, x: usize, i: usize) -> f32 {
        self.values[(c * self.pixels + x) * self.n + i]
    }

    fn is_clipped(&self, c: usize, x: usize, i: usize) -> bool {
        self.clipped[x * self.n + i] >> c & 1 == 1
    }
}

/// The criterion at one η (relative to σ₁²): the mean PSNR of the held-out captures, dB.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FoldPoint {
    pub eta: f64,
    pub psnr: f64,
}

/// The probes of the n captures for one channel: `probes[i · m .. (i + 1) · m]`.
pub struct ChannelProbes<'a> {
    pub m: usize,
    pub probes: &'a [f64],
}

/// What `relight` does that the criterion follows: the session's rank, the clip-aware pass's η
/// and the sum rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Route {
    /// The prior's rank (at most `|F_f| − 1` is used).
    pub rank: usize,
    /// The clip-aware pass's relative η; `None`: no fills, as when no capture clipped.
    pub clip_eta: Option<f64>,
    /// `Some(t)`: `Σλ` fitted where the free fit puts it more than `t` from 1
    /// ([`map::keeps_free`], `relight --sum auto`); `None`: `Σλ = 1` always (`--sum one`).
    pub free_sum_beyond: Option<f64>,
}

/// Fewer captures than this, and each half holds too few to learn a prior worth scoring.
pub const MIN_CAPTURES: usize = 24;

/// The curve over `grid` (relative η): three channels of probes, the sampled targets and the
/// route. The two folds run on two threads.
pub fn curve(
    channels: &[ChannelProbes; 3],
    samples: &PixelSamples,
    route: &Route,
    grid: &[f64],
) -> Result<Vec<FoldPoint>, SolverError> {
    let n = samples.n;
    if n < MIN_CAPTURES {
        return Err(SolverError::TooFewCaptures { got: n, min: MIN_CAPTURES });
    }
    let folds: Vec<Result<Vec<f64>, SolverError>> = std::thread::scope(|scope| {
        let handles: Vec<_> =
            (0..2).map(|fold| scope.spawn(move || fold_sums(channels, samples, route, grid, fold))).collect();
        handles.into_iter().map(|h| h.join().expect("two-fold thread panicked")).collect()
    });
    let mut total = vec![0.0; grid.len()];
    for f in folds {
        total.iter_mut().zip(f?).for_each(|(t, s)| *t += s);
    }
    Ok(grid.iter().zip(total).map(|(&eta, s)| FoldPoint { eta, psnr: s / n as f64 }).collect())
}

/// The point of highest mean PSNR (the larger η on a tie); `None` for an empty curve.
pub fn choose(curve: &[FoldPoint]) -> Option<FoldPoint> {
    curve.iter().copied().filter(|p| p.psnr.is_finite()).fold(None, |best, p| match best {
        Some(b) if b.psnr > p.psnr => Some(b),
        _ => Some(p),
    })
}

/// The curve's PSNR at the grid point nearest `eta` (in log), e.g. at leave-one-out's choice.
pub fn psnr_near(curve: &[FoldPoint], eta: f64) -> Option<f64> {
    let gap = |p: &FoldPoint| (p.eta.ln() - eta.ln()).abs();
    curve.iter().min_by(|a, b| gap(a).total_cmp(&gap(b))).map(|p| p.psnr)
}

/// Σ over the held-out half of `PSNR_j(η)`, per η of `grid`, for the fold that trains on the
/// captures `i ≡ fold (mod 2)`.
fn fold_sums(
    channels: &[ChannelProbes; 3],
    samples: &PixelSamples,
    route: &Route,
    grid: &[f64],
    fold: usize,
) -> Result<Vec<f64>, SolverError> {
    let (n, px) = (samples.n, samples.pixels);
    let train: Vec<usize> = (0..n).filter(|i| i % 2 == fold).collect();
    let held: Vec<usize> = (0..n).filter(|i| i % 2 != fold).collect();
    let nt = train.len();
    let params = PriorParams { max_rank: route.rank.clamp(1, nt - 1), ..PriorParams::default() };
    let mut priors = Vec::with_capacity(3);
    for ch in channels {
        let m = ch.m;
        let fill = |a: usize, col: &mut [f64]| col.copy_from_slice(&ch.probes[train[a] * m..(train[a] + 1) * m]);
        priors.push(ChannelPrior::train_with(fill, m, nt, &params, &mut PriorWorkspace::new(m, nt))?);
    }
    let z = filled_values(&priors, samples, &train, route.clip_eta);
    let mut sums = vec![0.0; grid.len()];
    let mut centred: Vec<Vec<f64>> = priors.iter().map(|p| vec![0.0; p.m]).collect();
    let mut projected: Vec<Vec<f64>> = priors.iter().map(|p| vec![0.0; p.rank()]).collect();
    let mut scratch = Vec::new();
    // Per channel, λ at each η as the columns of an nt × |grid| matrix, and the relit samples.
    let mut lambdas: Vec<Vec<f64>> = priors.iter().map(|_| vec![0.0; nt * grid.len()]).collect();
    let mut relit = vec![0.0f64; px * grid.len()];
    for &j in &held {
        // The projection does not depend on η: once per capture and channel.
        for (c, prior) in priors.iter().enumerate() {
            let m = channels[c].m;
            prior.project(&channels[c].probes[j * m..(j + 1) * m], &mut centred[c], &mut projected[c])?;
        }
        for (g, &rel) in grid.iter().enumerate() {
            // MAP after the projection (map::solve's route), under relight's sum rule.
            let one = || priors.iter().zip(&projected).map(|(prior, p)| map::from_projection(prior, p, rel, 1.0));
            let solutions: Vec<map::MapSolution> = match route.free_sum_beyond {
                None => one().collect(),
                Some(tolerance) => {
                    let free: Vec<map::MapSolution> = (0..priors.len())
                        .map(|c| {
                            scratch.clone_from(&projected[c]);
                            map::from_projection_free(&priors[c], &centred[c], &mut scratch, rel)
                        })
                        .collect();
                    if map::keeps_free(map::mean_sum(&free), tolerance) {
                        free
                    } else {
                        one().collect()
                    }
                }
            };
            for (c, (prior, solution)) in priors.iter().zip(&solutions).enumerate() {
                lambdas[c][g * nt..(g + 1) * nt].copy_from_slice(&solution.lambda(prior));
            }
        }
        let mut err = vec![0.0; grid.len()];
        for (c, lambda) in lambdas.iter().enumerate() {
            // The relit samples at every η at once: Zᵀ Λ (px × |grid|).
            let zc = MatRef::from_column_major_slice(&z[c * px * nt..(c + 1) * px * nt], nt, px);
            let lam = MatRef::from_column_major_slice(lambda, nt, grid.len());
            let out = MatMut::from_column_major_slice_mut(&mut relit, px, grid.len());
            matmul(out, Accum::Replace, zc.transpose(), lam, 1.0, Par::Seq);
            for (g, e) in err.iter_mut().enumerate() {
                for x in 0..px {
                    *e += (relit[g * px + x].clamp(0.0, 1.0) - f64::from(samples.value(c, x, j))).powi(2);
                }
            }
        }
        for (s, e) in sums.iter_mut().zip(err) {
            *s += psnr(e / (3 * px) as f64);
        }
    }
    Ok(sums)
}

/// `z[(c · P + x) · nt + a]`: the training half's values (captures `train`), each clipped one
/// raised to what the restricted MAP at `clip_eta` (relative to σ₁²) predicts where that is
/// above it, as relight's clip-aware pass fills them; the stored values without a clip η.
fn filled_values(priors: &[ChannelPrior], samples: &PixelSamples, train: &[usize], clip_eta: Option<f64>) -> Vec<f64> {
    let (px, nt) = (samples.pixels, train.len());
    let mut z = vec![0.0f64; 3 * px * nt];
    let mut values = vec![0.0f32; nt];
    let mut short = Vec::new();
    for (c, prior) in priors.iter().enumerate() {
        let restriction = clip_eta.map(|rel| Restriction::new(prior, rel * prior.sigma[0] * prior.sigma[0]));
        for x in 0..px {
            values.iter_mut().zip(train).for_each(|(v, &i)| *v = samples.value(c, x, i));
            let row = &mut z[(c * px + x) * nt..(c * px + x + 1) * nt];
            row.iter_mut().zip(&values).for_each(|(z, &v)| *z = f64::from(v));
            let Some(r) = &restriction else { continue };
            let clipped: Vec<u16> = (0..nt).filter(|&a| samples.is_clipped(c, x, train[a])).map(|a| a as u16).collect();
            // A pixel clipped in the whole half, or a singular system, keeps its stored values.
            if clipped.is_empty() || r.shortfall(&clipped, &values, &mut short).is_err() {
                continue;
            }
            for (&a, d) in clipped.iter().zip(&short) {
                let a = usize::from(a);
                row[a] = (row[a] - d).max(row[a]);
            }
        }
    }
    z
}

/// `−10 log₁₀ mse`, at most 100 dB (an exact fit scores the cap, so means stay finite).
fn psnr(mse: f64) -> f64 {
    if mse > 0.0 {
        (-10.0 * mse.log10()).min(100.0)
    } else {
        100.0
    }
}

#[cfg(test)]
#[path = "twofold/tests.rs"]
mod tests;
