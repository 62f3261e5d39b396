//! η for the clip-aware pass's predictions, by censored leave-group-out.
//!
//! Where the captures `S` clipped at a pixel (one channel), their stored values `v_S` are lower
//! bounds of the light: the sensor said "at least white". The clip-aware pass predicts them from
//! the other captures ([`super::clipped::Restriction::predictors`]),
//!
//! `v̂_S(η) = v_S − G⁻¹ (αM v)_S,   G = E_Sᵀ αM E_S`,
//!
//! and keeps `max(v̂_s, v_s)`. The predictions need not share λ's η: λ is judged over the whole
//! target by leave-one-out ([`super::loo`]), the predictions only where captures clipped, which
//! leave-one-out over unclipped values cannot see. The only evidence there is the bound itself, so
//! the criterion is the mean squared shortfall of the predictions below it,
//!
//! `C(η) = (1 / Σ|S|) Σ_{pixels, channels} Σ_{s∈S} max(0, v_s − v̂_s(η))²`:
//!
//! a prediction below a clipped value is wrong by at least that much, one above it may be right.
//! A large η shrinks each prediction towards the mean capture, below the highlight (bias); a
//! small η interpolates the others closely and swings both ways (variance), so `C` has an
//! interior minimum whenever the captures are noisy. Noise-free values in the probes' span give
//! `C → 0` as `η → 0`.

use super::clipped::Restriction;
use super::loo::log_grid;
use super::ChannelPrior;

/// One pixel and channel of the clip map: the captures that clipped there and the value of every
/// capture.
#[derive(Debug, Clone, PartialEq)]
pub struct CensoredSample {
    pub channel: usize,
    /// The captures that clipped (distinct).
    pub excluded: Vec<u16>,
    /// The value in every capture (n).
    pub values: Vec<f32>,
}

/// `C(η)` at one η (relative to σ₁²), as a root mean square in the values' units.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ShortfallPoint {
    pub eta: f64,
    pub rms: f64,
}

/// The η grid the criterion searches (relative to σ₁²): a quarter decade apart from 1e-7 to 1e-2.
pub fn clip_grid() -> Vec<f64> {
    log_grid(1e-7, 1e-2, 21)
}

/// `√C(η)` for each η of `grid` over `samples`, each channel on its own thread. Samples whose
/// restricted system has no answer (every capture clipped) are left out at every η alike.
pub fn shortfall_curve(priors: &[ChannelPrior], samples: &[CensoredSample], grid: &[f64]) -> Vec<ShortfallPoint> {
    let per_channel: Vec<Vec<(f64, u64)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = priors
            .iter()
            .enumerate()
            .map(|(c, prior)| scope.spawn(move || channel_sums(prior, samples.iter().filter(|s| s.channel == c), grid)))
            .collect();
        handles.into_iter().map(|h| h.join().expect("shortfall thread panicked")).collect()
    });
    grid.iter()
        .enumerate()
        .map(|(g, &eta)| {
            let (sum, count) = per_channel.iter().fold((0.0, 0u64), |(s, n), ch| (s + ch[g].0, n + ch[g].1));
            ShortfallPoint { eta, rms: if count == 0 { 0.0 } else { (sum / count as f64).sqrt() } }
        })
        .collect()
}

/// Σ shortfall² and the number of clipped values, per η, for one channel's samples.
fn channel_sums<'a>(
    prior: &ChannelPrior,
    samples: impl Iterator<Item = &'a CensoredSample> + Clone,
    grid: &[f64],
) -> Vec<(f64, u64)> {
    let s1 = prior.sigma[0] * prior.sigma[0];
    let mut short = Vec::new();
    grid.iter()
        .map(|&rel| {
            let r = Restriction::new(prior, rel * s1);
            let (mut sum, mut count) = (0.0, 0u64);
            for s in samples.clone().filter(|s| !s.excluded.is_empty()) {
                if r.shortfall(&s.excluded, &s.values, &mut short).is_err() {
                    continue;
                }
                sum += short.iter().map(|d| d.max(0.0).powi(2)).sum::<f64>();
                count += short.len() as u64;
            }
            (sum, count)
        })
        .collect()
}

/// The point of least shortfall (the smaller η on a tie); `None` for an empty curve.
pub fn choose(curve: &[ShortfallPoint]) -> Option<ShortfallPoint> {
    curve.iter().copied().filter(|p| p.rms.is_finite()).fold(None, |best, p| match best {
        Some(b) if b.rms <= p.rms => Some(b),
        _ => Some(p),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::testutil::{random_probes_with_noise, Lcg};
    use crate::solver::{PcaMethod, PriorParams, PriorWorkspace};

    /// A prior over `n` captures of rank-5 probes (+ noise `noise / 5`), and per pixel the values
    /// `v_i = w·S_i` of the clean probes (+ noise of standard deviation `noise`), clipped at their
    /// 80th percentile as a sensor would.
    fn scene(noise: f64, seed: u64) -> (ChannelPrior, Vec<CensoredSample>) {
        let (m, n) = (30, 24);
        let mut rng = Lcg::new(seed);
        let s = random_probes_with_noise(m, n, 5, 0.0, &mut rng);
        let noisy: Vec<f64> = s.iter().map(|x| x + 0.2 * noise * rng.normal()).collect();
        let params = PriorParams { method: PcaMethod::Gram, ..PriorParams::default() };
        let prior = ChannelPrior::train(&noisy, m, n, &params, &mut PriorWorkspace::new(m, n)).unwrap();
        let samples = (0..40)
            .map(|_| {
                let w: Vec<f64> = (0..m).map(|_| rng.uniform() - 0.3).collect();
                let mut v: Vec<f32> = (0..n)
                    .map(|i| {
                        let clean: f64 = s[i * m..(i + 1) * m].iter().zip(&w).map(|(a, b)| a * b).sum();
                        (clean + noise * rng.normal()) as f32
                    })
                    .collect();
                let mut sorted = v.clone();
                sorted.sort_by(f32::total_cmp);
                let white = sorted[n * 4 / 5];
                let excluded: Vec<u16> = (0..n as u16).filter(|&i| v[usize::from(i)] >= white).collect();
                v.iter_mut().for_each(|x| *x = x.min(white));
                CensoredSample { channel: 0, excluded, values: v }
            })
            .collect();
        (prior, samples)
    }

    #[test]
    fn noise_free_values_want_the_smallest_eta_and_noise_moves_the_choice_up() {
        let grid = clip_grid();
        let (prior, clean) = scene(0.0, 21);
        let curve = shortfall_curve(std::slice::from_ref(&prior), &clean, &grid);
        assert_eq!(curve.len(), grid.len());
        // In the span, without noise, the others predict a clipped value from above or exactly.
        let low = choose(&curve).unwrap();
        assert!(low.eta <= 1e-6, "noise-free choice {low:?}");
        assert!(curve[grid.len() - 1].rms > 10.0 * low.rms.max(1e-9), "shrinkage falls short: {curve:?}");
        let (prior, noisy) = scene(0.05, 21);
        let noisy_pick = choose(&shortfall_curve(std::slice::from_ref(&prior), &noisy, &grid)).unwrap();
        assert!(noisy_pick.eta > 1e-5, "noisy choice {noisy_pick:?} should regularise");
    }

    #[test]
    fn the_curve_is_each_samples_shortfall_computed_from_its_predictors() {
        let (prior, samples) = scene(0.02, 5);
        let grid = [1e-4, 1e-2];
        let curve = shortfall_curve(std::slice::from_ref(&prior), &samples, &grid);
        for (point, &rel) in curve.iter().zip(&grid) {
            let r = Restriction::new(&prior, rel * prior.sigma[0] * prior.sigma[0]);
            let (mut sum, mut count) = (0.0, 0.0);
            for s in &samples {
                let (n, q) = (s.values.len(), s.excluded.len());
                let mut p = vec![0.0; n * q];
                r.predictors(&s.excluded, &mut p).unwrap();
                for (a, &i) in s.excluded.iter().enumerate() {
                    let pred: f64 = p[a * n..(a + 1) * n].iter().zip(&s.values).map(|(w, &v)| w * f64::from(v)).sum();
                    sum += (f64::from(s.values[usize::from(i)]) - pred).max(0.0).powi(2);
                    count += 1.0;
                }
            }
            let want = (sum / count).sqrt();
            assert!((point.rms - want).abs() < 1e-9 * want.max(1.0), "η {rel}: {} vs {want}", point.rms);
        }
        // Samples of a channel with no prior are ignored; a channel with no samples counts nothing.
        assert_eq!(shortfall_curve(std::slice::from_ref(&prior), &[], &grid)[0].rms, 0.0);
    }

    #[test]
    fn the_choice_is_the_least_shortfall_and_the_smaller_eta_on_a_tie() {
        let p = |eta, rms| ShortfallPoint { eta, rms };
        assert_eq!(choose(&[p(1e-6, 0.3), p(1e-5, 0.1), p(1e-4, 0.1), p(1e-3, 0.2)]), Some(p(1e-5, 0.1)));
        assert_eq!(choose(&[p(1e-6, f64::NAN), p(1e-5, 0.4)]), Some(p(1e-5, 0.4)));
        assert_eq!(choose(&[]), None);
    }
}
