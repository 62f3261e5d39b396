//! One ground-truth light scored: every row of `eval`'s truth table for it, in the table's order.
//!
//! The closed-form rows weigh the captures by a λ and take `‖Tλ − I‖² = λᵀRλ − 2λᵀb + ‖I‖²`
//! from the Gram ([`Light::closed_form`]); the relit rows go through the factors as `relight`
//! does and compare the image, clipped at white, with the truth ([`Light::relit`]).

use super::{
    nearest_probe, psnr_of, EvalError, LightScores, Rows, Score, BRACKET_ROW, CLIPPED_AS_VALUES_ROW, CLIP_AWARE_ROW,
    DEFAULT_AT, DEFAULT_ROW, ETA_SWEEP, FREE_ROW, HALF_ONE_ROW, HALF_ROW, NOT_CLIP_AWARE_ROW, RESTRICTED_ROW,
    SAME_CLIP_ETA_ROW, SYNTHETIC_DEFAULT_ROW, SYNTHETIC_ROW,
};
use crate::base::LinearImage;
use crate::image_io;
use crate::pipeline::relight::sum_rule::SumChoice;
use crate::pipeline::relight::{self, ClipEta, ClipMode, EtaChoice, ProbeSource, RelightOptions, Trained};
use crate::probe;
use crate::session::truth::TruthLight;
use crate::session::Session;
use crate::solver::factors::CHANNELS;
use crate::solver::gram;
use crate::solver::map::MapOptions;
use crate::solver::Eta;
use std::path::Path;

/// What every light's rows share: the session, its Gram over the relit region, the captures'
/// probes and the leave-one-out η.
pub(super) struct Scoring<'a> {
    pub session: &'a Session,
    pub trained: &'a Trained,
    /// The uncentred target Gram `R = TᵀT` per channel (n × n, row-major).
    pub raw: &'a [Vec<f64>],
    /// The captures' probes, for the nearest-capture baseline.
    pub grids: &'a [Vec<f32>],
    /// Samples in the relit region (pixels × channels).
    pub values: f64,
    pub loo_eta: f64,
    pub rows: Rows,
}

/// One truth light: its target, `b = Tᵀ I` and `‖I‖²` per channel, and its probe photo.
struct Light<'a> {
    s: &'a Scoring<'a>,
    truth: &'a LinearImage,
    rhs: Vec<&'a [f64]>,
    norms: Vec<f64>,
    photo: std::path::PathBuf,
    grid: Vec<f32>,
    scores: Vec<Score>,
}

impl Scoring<'_> {
    /// Every row of the truth table for `entry` (its target `truth`, `rhs[c]` its `b` in
    /// channel `c`, paths relative to `base`).
    pub fn light(
        &self,
        entry: &TruthLight,
        truth: &LinearImage,
        rhs: Vec<&[f64]>,
        base: &Path,
    ) -> Result<LightScores, EvalError> {
        let photo = base.join(&entry.frame);
        let image = image_io::load(&photo, self.session.manifest.transfer)?;
        let bx = self.session.manifest.probe_box.ok_or_else(|| EvalError::TruthNoProbeBox { path: photo.clone() })?;
        let grid =
            probe::extract(&image, bx).map_err(|source| EvalError::TruthProbe { path: photo.clone(), source })?;
        let norms = (0..CHANNELS)
            .map(|c| truth.data.iter().skip(c).step_by(CHANNELS).map(|&v| f64::from(v).powi(2)).sum())
            .collect();
        let mut light = Light { s: self, truth, rhs, norms, photo, grid, scores: Vec::new() };
        light.map_rows()?;
        let synthetic = light.synthetic_source(entry);
        let synthetic_grid =
            synthetic.as_ref().map(|src| relight::probe_grid(self.session, self.trained, src)).transpose()?;
        light.synthetic_rows(synthetic.as_ref().zip(synthetic_grid.as_ref()))?;
        light.clip_mode_rows()?;
        let relit = match (&synthetic, &synthetic_grid) {
            (Some(src), Some(g)) => light.relit(src, g, &RelightOptions::default(), 1.0)?,
            _ => f64::NAN,
        };
        light.push(SYNTHETIC_DEFAULT_ROW.into(), relit);
        light.photo_routes()?;
        light.bracket_row(entry, base)?;
        light.photo_at_other_eta()?;
        light.baselines();
        Ok(LightScores { light: entry.name.clone(), scores: light.scores })
    }
}

impl Light<'_> {
    fn all(&self) -> bool {
        self.s.rows == Rows::All
    }

    fn push(&mut self, method: String, psnr: f64) {
        self.scores.push(Score { method, psnr, worst: psnr });
    }

    /// PSNR of `Σ λ_i I_i` (λ per channel) against the truth, from the Gram in closed form.
    fn closed_form(&self, lambdas: &[Vec<f64>]) -> f64 {
        let (raw, n) = (self.s.raw, self.s.trained.meta.n);
        let mut total = 0.0;
        for c in 0..CHANNELS {
            let lam = &lambdas[c];
            let quad: f64 = (0..n).map(|i| lam[i] * (0..n).map(|j| raw[c][i * n + j] * lam[j]).sum::<f64>()).sum();
            let lin: f64 = lam.iter().zip(self.rhs[c]).map(|(a, b)| a * b).sum();
            total += quad - 2.0 * lin + self.norms[c];
        }
        psnr_of(total.max(0.0) / self.s.values)
    }

    /// PSNR of a relit image (times `gain`) against the truth, clipped at white as the camera
    /// would record it.
    fn image_psnr(&self, img: &LinearImage, gain: f32) -> f64 {
        let sq: f64 =
            img.data.iter().zip(&self.truth.data).map(|(a, b)| f64::from((gain * a).clamp(0.0, 1.0) - b).powi(2)).sum();
        psnr_of(sq / self.s.values)
    }

    /// `grid` of `source` relit through the factors as `relight` does under `opts`, scored.
    fn relit(&self, source: &ProbeSource, grid: &[f32], opts: &RelightOptions, gain: f32) -> Result<f64, EvalError> {
        let (session, trained) = (self.s.session, self.s.trained);
        let solved = relight::solve_source(session, trained, source, grid, opts)?;
        Ok(self.image_psnr(&relight::relight_image(session, trained, opts, &solved.solutions)?, gain))
    }

    /// The photo's MAP λ on every cell at `eta` (closed form, no sum rule).
    fn map_lambdas(&self, eta: Eta, second_pass: Option<f64>) -> Result<Vec<Vec<f64>>, EvalError> {
        let trained = self.s.trained;
        let sols = trained.solve(&self.grid, &MapOptions { eta, second_pass, ..MapOptions::default() })?;
        Ok(sols.iter().zip(&trained.priors).map(|(s, p)| s.lambda(p)).collect())
    }

    /// The probe photo's MAP estimate in closed form: η by GCV (with and without the second
    /// pass), leave-one-out's, the sweep, and the pseudo-inverse.
    fn map_rows(&mut self) -> Result<(), EvalError> {
        let loo_eta = self.s.loo_eta;
        let mut rows = vec![
            ("probelight η by GCV".to_owned(), Eta::Gcv, None),
            ("probelight η by GCV + second pass".to_owned(), Eta::Gcv, Some(0.1)),
            (format!("probelight η={loo_eta:.1e} (session LOO)"), Eta::Relative(loo_eta), None),
        ];
        rows.extend(ETA_SWEEP.iter().map(|&rel| (format!("probelight η={rel:.0e}"), Eta::Relative(rel), None)));
        rows.push(("η=0 (pseudo-inverse)".to_owned(), Eta::Relative(0.0), None));
        for (name, eta, second) in rows {
            let psnr = self.closed_form(&self.map_lambdas(eta, second)?);
            self.push(name, psnr);
        }
        Ok(())
    }

    /// The rendered probe of the light as the truth describes it: a typed light, or a built-in
    /// map; none without a calibration.
    fn synthetic_source(&self, entry: &TruthLight) -> Option<ProbeSource> {
        self.s.trained.calibration.as_ref()?;
        match (&entry.light, &entry.envmap) {
            (Some(spec), _) => Some(ProbeSource::Light { direction: spec.direction, spread_deg: spec.spread_deg }),
            (None, Some((name, _))) if probe::envmap::BUILTIN.iter().any(|(n, _)| n == name) => {
                Some(ProbeSource::BuiltinEnvmap { name: name.clone(), yaw: 0.0 })
            }
            _ => None,
        }
    }

    /// The rendered probe solved on the ball's cells, in closed form: at the session's rendered
    /// η, by the discrepancy rule, and over part of the sweep.
    fn synthetic_rows(&mut self, synthetic: Option<(&ProbeSource, &Vec<f32>)>) -> Result<(), EvalError> {
        let (session, trained) = (self.s.session, self.s.trained);
        let rendered_eta = trained.meta.rendered_eta().unwrap_or(self.s.loo_eta);
        let at = |eta: Option<f64>| -> Result<f64, EvalError> {
            let Some((src, g)) = synthetic else { return Ok(f64::NAN) };
            let power = 1.0 - relight::light_cut(trained, src);
            let sols = trained.solve_synthetic(session, src, g, eta, rendered_eta, power)?;
            Ok(self.closed_form(&sols.iter().zip(&trained.priors).map(|(s, p)| s.lambda(p)).collect::<Vec<_>>()))
        };
        let mut rows = vec![
            (SYNTHETIC_ROW.to_owned(), at(Some(rendered_eta))?),
            ("synthetic probe, discrepancy η (--eta gcv)".to_owned(), at(None)?),
        ];
        for &rel in &ETA_SWEEP[1..4] {
            rows.push((format!("synthetic probe η={rel:.0e}"), at(Some(rel))?));
        }
        rows.into_iter().for_each(|(name, psnr)| self.push(name, psnr));
        Ok(())
    }

    /// The photo relit through the factors at the session's η with `Σλ = 1`, in each clip mode
    /// (the brief table: without the clip-aware pass only); none without a clip map.
    fn clip_mode_rows(&mut self) -> Result<(), EvalError> {
        let (session, trained) = (self.s.session, self.s.trained);
        if trained.meta.clip.is_none() {
            return Ok(());
        }
        let eta = Eta::Relative(trained.meta.session_eta.unwrap_or(self.s.loo_eta));
        let sols = trained.solve(&self.grid, &MapOptions { eta, ..MapOptions::default() })?;
        let modes = [
            (ClipMode::Censored, CLIP_AWARE_ROW),
            (ClipMode::Restricted, RESTRICTED_ROW),
            (ClipMode::Off, NOT_CLIP_AWARE_ROW),
        ];
        let all = self.all();
        for (clip_mode, name) in modes.into_iter().filter(|&(m, _)| all || m == ClipMode::Off) {
            let opts = RelightOptions { clip_mode, ..RelightOptions::default() };
            let psnr = self.image_psnr(&relight::relight_image(session, trained, &opts, &sols)?, 1.0);
            self.push(name.into(), psnr);
        }
        Ok(())
    }

    /// The photo relit as `relight` does (the brief table stops there), with the sum always
    /// fitted, at half power (both sum rules), with the clipped values at λ's η, and with its
    /// clipped cells as values.
    fn photo_routes(&mut self) -> Result<(), EvalError> {
        let source = ProbeSource::Photo(self.photo.clone());
        let half: Vec<f32> = self.grid.iter().map(|v| 0.5 * v).collect();
        let routes = [
            (DEFAULT_ROW, SumChoice::Auto, &self.grid, 1.0),
            (FREE_ROW, SumChoice::Free, &self.grid, 1.0),
            (HALF_ROW, SumChoice::Auto, &half, 2.0),
            (HALF_ONE_ROW, SumChoice::One, &half, 2.0),
        ];
        let all = self.all();
        let mut rows = Vec::new();
        for (name, sum, grid, gain) in routes.into_iter().take(if all { 4 } else { 1 }) {
            let opts = RelightOptions { sum, ..RelightOptions::default() };
            rows.push((name, self.relit(&source, grid, &opts, gain)?));
            if all && name == DEFAULT_ROW && self.s.trained.meta.clip_eta.is_some() {
                let same = RelightOptions { clip_eta: ClipEta::Same, ..opts };
                rows.push((SAME_CLIP_ETA_ROW, self.relit(&source, grid, &same, gain)?));
            }
        }
        if all {
            let values = RelightOptions { censor_probe: false, ..RelightOptions::default() };
            rows.push((CLIPPED_AS_VALUES_ROW, self.relit(&source, &self.grid, &values, 1.0)?));
        }
        rows.into_iter().for_each(|(name, psnr)| self.push(name.into(), psnr));
        Ok(())
    }

    /// The photo merged with its bracket, where the truth has one (its probe clipped).
    fn bracket_row(&mut self, entry: &TruthLight, base: &Path) -> Result<(), EvalError> {
        let psnr = if entry.brackets.is_empty() {
            f64::NAN
        } else {
            let photos = std::iter::once(self.photo.clone()).chain(entry.brackets.iter().map(|b| base.join(&b.frame)));
            let exposures = std::iter::once(1.0).chain(entry.brackets.iter().map(|b| b.exposure)).collect();
            let bracket = ProbeSource::Bracket { photos: photos.collect(), exposures };
            let opts = RelightOptions::default();
            let grid = relight::probe_grid(self.s.session, self.s.trained, &bracket)?;
            self.relit(&bracket, &grid, &opts, 1.0)?
        };
        self.push(BRACKET_ROW.into(), psnr);
        Ok(())
    }

    /// The default route at other η: what the session's choice of η is measured against.
    fn photo_at_other_eta(&mut self) -> Result<(), EvalError> {
        if !self.all() {
            return Ok(());
        }
        let source = ProbeSource::Photo(self.photo.clone());
        let mut etas: Vec<(String, EtaChoice)> =
            ETA_SWEEP[1..4].iter().map(|&rel| (format!("{DEFAULT_AT} η={rel:.0e}"), EtaChoice::Given(rel))).collect();
        etas.push((format!("{DEFAULT_AT} --eta gcv (GCV per probe)"), EtaChoice::Gcv));
        for (name, eta) in etas {
            let psnr = self.relit(&source, &self.grid, &RelightOptions { eta, ..RelightOptions::default() }, 1.0)?;
            self.push(name, psnr);
        }
        Ok(())
    }

    /// The nearest capture in probe space, the mean image, and the oracle (least squares on
    /// the truth itself: the best any λ can do).
    fn baselines(&mut self) {
        let (n, raw) = (self.s.trained.meta.n, self.s.raw);
        let q = nearest_probe(self.s.grids, usize::MAX, Some(&self.grid));
        let one_hot: Vec<f64> = (0..n).map(|i| if i == q { 1.0 } else { 0.0 }).collect();
        let nearest = self.closed_form(&vec![one_hot; CHANNELS]);
        self.push("nearest capture".into(), nearest);
        let mean = self.closed_form(&vec![vec![1.0 / n as f64; n]; CHANNELS]);
        self.push("mean image".into(), mean);
        let oracle: Vec<Vec<f64>> = (0..CHANNELS).map(|c| gram::least_squares(&raw[c], self.rhs[c], n)).collect();
        let oracle = self.closed_form(&oracle);
        self.push("oracle (least squares on the truth)".into(), oracle);
    }
}
