//! Probe calibration: the ball's material, learnt from the captured probes with the lights unknown.
//!
//! A synthetic probe (a light, an environment map) only relights well if it looks like the
//! captured probes, so the ball's reflectance must be the session's own. The model, per channel c
//! and masked grid pixel p, for capture i:
//!
//! `S_ic(p) ≈ Σ_k [a_c D_pk + b_c G_pk(e, ior)] L_ik`,   `L_ik ≥ 0`
//!
//! * `L_i` is the capture's distant radiance on a [`DirectionSet`] (grey: one spotlight, whose
//!   colour and the camera's channel gains go into `a_c`, `b_c`);
//! * `D_pk = mean_s (1/π) max(n_s·d_k, 0) Δω`, the Lambertian response averaged over the cell's
//!   samples ([`BallView`]);
//! * `G_pk = mean_s F(n_s·v_s; ior) lobe_{e'}(r_s, d_k) Δω` for `n_s·d_k > 0`, the normalised Phong
//!   lobe around the mirror direction `r_s` with the basis-blurred exponent `e' = eE/(e+E)`, and
//!   the dielectric Fresnel curve of index `ior` (a large index is a flat, metal-like curve);
//! * so `a_c/b_c` is the diffuse albedo relative to the Fresnel weight, `ior` gives `F0`, `e` the
//!   lobe's sharpness. The overall scale of `a, b` against `L` is fixed by making the median
//!   capture's light power `Σ_k L_ik Δω` one: a unit-power light rendered with the calibrated
//!   material then sits at the captured probes' exposure.
//!
//! The fit alternates (docs/method.md):
//! 1. lights for fixed material: `min Σ_c ‖S_ic − M_c L_i‖²`, `L_i ≥ 0`, all captures at once by
//!    accelerated projected gradient (FISTA) on the shared Gram `Q = Σ_c M_cᵀM_c` (`M_c = a_c D +
//!    b_c G`), warm-started between rounds;
//! 2. material for fixed lights: `a_c, b_c ≥ 0` in closed form (a 2 × 2 non-negative least squares
//!    per channel on `X_D = D L`, `X_G = G L`), `e` and `ior` by golden-section search in log.
//!
//! A cell the camera clipped (at [`super::model::CENSOR_LEVEL`] of white or above) recorded a
//! lower bound: it enters both steps as `max(0, v − Ŝ)²` (censored least squares). The light
//! step has it in its gradient at every iteration (`model::solve_grey_lights`); the
//! material step sees the clipped entries raised to the current model where it lies above them
//! (`model::Data::uncensor`), as does the walk towards the preset's exponent below.
//!
//! It runs on an even subset of the captures (`fit_captures`), then estimates every capture's
//! light once: its power, its dominant direction and spread (the densest 10° cap of `L_i`, then
//! the weighted mean and RMS angle within 25° of it), its colour (per-channel gains of the fitted
//! probe), and how much of the probe the model explains. The dominant directions bound the region
//! the sweep lit the ball from (their spherical convex hull, [`lit_region`]), which environment
//! maps are cut to.

pub use super::ball_preset::BallPreset;
use super::ball_preset::Start;
use super::brdf::fresnel_dielectric;
pub use super::calibration::{Calibration, LightEstimate};
use super::directions::DirectionSet;
use super::geometry::BallView;
use super::light_estimate::{estimates, in_region, lit_region, median_of, variance_about_mean, Estimates};
pub use super::model::fit_cells;
use super::model::{lobe_matrix, BallModel, Data};
use super::nnls::product;
use crate::base::PROBE_LEN;
use faer::Mat;
use problem::{Lobe, Params, Problem};

mod problem;

/// Directions of the calibration's lights (6.3° apart).
pub const DIRECTIONS: usize = 1024;
/// Directions synthetic probes are rendered on (4.5° apart): as the scene renderer's, so a
/// synthetic ball's highlight is as sharp as a rendered scene's.
pub const RENDER_DIRECTIONS: usize = 2048;
/// The broadest lobe the fit starts from (see [`calibrate`]).
const START_EXPONENT: f64 = 8.0;
/// `auto`: a ball whose diffuse weight is below this share of its lobe's (at normal incidence)
/// is a mirror.
const CLASS_RATIO: f64 = 0.05;
/// `auto`: a ball that a model without a lobe explains within this share of the probes' energy
/// of the glossy model is matte.
const MATTE_TOLERANCE: f64 = 2e-3;
/// How much worse than the best fit (relative) a fit nearer the preset's lobe may be.
const PRIOR_TOLERANCE: f64 = 0.02;
/// Fresnel reflectance at normal incidence of a varnish of index 1.5.
pub const VARNISH_F0: f64 = 0.04;

/// What the fit may spend.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibOptions {
    pub preset: BallPreset,
    pub directions: usize,
    /// Captures the material is fitted on (an even subset when there are more).
    pub fit_captures: usize,
    /// Alternations between lights and material.
    pub rounds: usize,
    /// Projected-gradient iterations per light solve.
    pub light_iterations: usize,
    /// Whether probe cells at white ([`super::model::CENSOR_LEVEL`]) are fitted as lower bounds
    /// (true) or as values. A highlight the camera clipped carries less than the light; fitted
    /// as a value it shrinks the lobe's weight against the diffuse one.
    pub censor: bool,
}

impl Default for CalibOptions {
    fn default() -> Self {
        CalibOptions {
            preset: BallPreset::Auto,
            directions: DIRECTIONS,
            fit_captures: 48,
            rounds: 3,
            light_iterations: 150,
            censor: true,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibError {
    #[error("calibration needs at least 3 captures, got {0}")]
    TooFew(usize),
    #[error("the captured probes are black (or not finite): check the probe box and the exposure")]
    NoSignal,
}

/// Calibrates the ball from the captured probe grids (64 × 64 × 3 each) as `view` sees them.
pub fn calibrate(grids: &[Vec<f32>], view: &BallView, opts: &CalibOptions) -> Result<Calibration, CalibError> {
    let n = grids.len();
    if n < 3 {
        return Err(CalibError::TooFew(n));
    }
    assert!(grids.iter().all(|g| g.len() == PROBE_LEN), "probe grids are 64 × 64 × 3");
    let mask = fit_cells(view);
    let energy: f64 = grids.iter().flat_map(|g| g.iter()).map(|&x| f64::from(x).powi(2)).sum();
    if !(energy.is_finite() && energy > 0.0) {
        return Err(CalibError::NoSignal);
    }
    let set = DirectionSet::fibonacci(opts.directions.max(64));
    let problem = Problem::new(view, &mask, set);
    let subset = crate::base::evenly(n, opts.fit_captures.max(3));
    let sub: Vec<&[f32]> = subset.iter().map(|&i| grids[i].as_slice()).collect();
    let captured = Data::new(&sub, &mask, opts.censor);
    let mut fitted = fit_material(&problem, &captured, opts, energy);
    walk_to_prior(&problem, &mut fitted, energy, opts);
    let (preset, params) = (fitted.start.preset, fitted.params);

    // Every capture's light, with the final material; their dominant directions bound the
    // region the sweep lit (`light_estimate::lit_region`). (Fitting the lights again within that
    // region was tried: it moved the lights' power by −3.5 % on a clean matte ball, whose power
    // the whole-sphere fit gets to 0.3 %, so it is not done.)
    let all: Vec<&[f32]> = grids.iter().map(|g| g.as_slice()).collect();
    let mut data = Data::new(&all, &mask, opts.censor);
    let g = lobe_matrix(&problem.px, &problem.set, params.exponent, params.ior);
    let Problem { set: dirs, d, dtd, .. } = problem;
    let model = BallModel::with_gram(mask.clone(), dirs, d, dtd, g, params.a, params.b);
    let fit = model.fit_data(&mut data, opts.light_iterations);
    let Estimates { lights, median, resid, energy: energy_all } = estimates(&model, &data, &fit, params.a, params.b);
    let variance = variance_about_mean(&data, mask.len(), n);
    // The final lights were solved for all captures; rescale so the median capture has power 1.
    let params = Params { a: params.a.map(|x| x * median), b: params.b.map(|x| x * median), ..params };
    let set = &model.set;
    let region = lit_region(&lights.iter().map(|l| l.direction).collect::<Vec<_>>());
    let coverage = set.dirs.iter().map(|&d| if in_region(&region, d) { 1.0 } else { 0.0 }).collect();
    Ok(Calibration {
        coverage,
        region,
        preset,
        diffuse: params.a,
        tint: params.b,
        ior: params.ior,
        exponent: params.exponent,
        explained: 1.0 - resid / energy_all.max(1e-300),
        explained_variance: if variance > 0.0 { 1.0 - resid / variance } else { 0.0 },
        directions: set.len(),
        lights,
    })
}

/// A material fitted to the captured subset: the start it came from, its parameters and
/// residual, the subset's lights, and the probes with their clipped entries as the fit raised them.
struct Fitted {
    start: Start,
    params: Params,
    resid: f64,
    l: Mat<f32>,
    data: Data,
}

/// The material from the preset's starts. The Fresnel curve cannot be told from light behind
/// the ball (only the rim sees either), nor a varnished black ball from a mirror by the probes
/// alone: `auto` fits the dielectric model and a lobe-free one; the ball is matte when the
/// latter does as well, a mirror when its diffuse part is negligible against its lobe (refitted
/// with a metal's flat curve).
fn fit_material(problem: &Problem, captured: &Data, opts: &CalibOptions, energy: f64) -> Fitted {
    let set = &problem.set;
    let fit = |start: Start| {
        let mut params = Params {
            a: [start.diffuse; 3],
            b: [start.spec; 3],
            // The first lights are solved with a broad lobe, so they come out as compact as the
            // data allows; the lobe then narrows to what the probes show. Starting sharp would
            // let broad lights and a too-sharp lobe explain the same highlights (lobe ⊛ light is
            // all the data sees), and the fit would stay there: the fitted lobe is the broadest
            // consistent one.
            exponent: start.exponent.min(START_EXPONENT),
            ior: start.ior,
            matte: start.preset == BallPreset::Gray,
        };
        // Each start sees the probes as captured: the clipped entries are raised to its own
        // model's values as it goes.
        let mut data = captured.clone();
        let mut l = Mat::<f32>::zeros(set.len(), data.n());
        let resid = rounds(problem, &mut data, &mut params, &mut l, opts.rounds.max(1), opts.light_iterations);
        Fitted { start, params, resid, l, data }
    };
    let starts = opts.preset.starts();
    let first = fit(starts[0]);
    if opts.preset != BallPreset::Auto {
        return first;
    }
    let lobe = first.params.b.iter().sum::<f64>() * fresnel_dielectric(1.0, first.params.ior);
    let diffuse = first.params.a.iter().sum::<f64>();
    // A matte ball is explained as well without any lobe.
    let matte = fit(BallPreset::Gray.starts()[0]);
    if matte.resid <= first.resid + MATTE_TOLERANCE * energy {
        matte
    } else if diffuse < CLASS_RATIO * lobe {
        fit(starts[1])
    } else {
        first
    }
}

/// Lobe and light blur trade against each other (the probes show their convolution): from the
/// broadest consistent lobe, move towards the preset's exponent while the residual, with the
/// lights solved again, stays within tolerance of the best. The preset is the prior.
fn walk_to_prior(problem: &Problem, fitted: &mut Fitted, energy: f64, opts: &CalibOptions) {
    let set = &problem.set;
    let target = fitted.start.exponent;
    let Fitted { params, resid, l, data, .. } = fitted;
    if params.matte || target <= params.exponent * 1.2 {
        return;
    }
    // The residual where the walk starts, on the probes as the last round left them (their
    // clipped entries raised to its model).
    let xd = product(problem.d.as_ref(), l.as_ref());
    let resid = problem.scales(data, &xd, l, params.exponent, params.ior, false).1.min(*resid);
    let tolerance = resid * (1.0 + PRIOR_TOLERANCE) + 1e-6 * energy;
    let steps = 4;
    for j in 1..=steps {
        let e = (params.exponent.ln() + (target.ln() - params.exponent.ln()) * j as f64 / steps as f64).exp();
        let mut cand_l = l.clone();
        let mut cand = Params { exponent: e, ..*params };
        let mut cand_data = data.clone();
        let g = lobe_matrix(&problem.px, set, e, cand.ior);
        // Lights, then scales, then lights again with the new scales, at the fixed exponent;
        // the clipped entries follow the candidate's model.
        for _ in 0..2 {
            problem.lights(&cand_data, &cand, &g, &mut cand_l, opts.light_iterations / 2 + 1);
            let xd = product(problem.d.as_ref(), cand_l.as_ref());
            cand = problem.scales_with(&cand_data, &xd, &cand_l, &g, Lobe { exponent: e, ior: cand.ior }, false).0;
            if cand_data.censored() > 0 {
                let xg = product(g.as_ref(), cand_l.as_ref());
                cand_data.uncensor(cand.a, cand.b, &xd, &xg);
            }
        }
        let xd = product(problem.d.as_ref(), cand_l.as_ref());
        let (scaled, r) = problem.scales_with(&cand_data, &xd, &cand_l, &g, Lobe { exponent: e, ior: cand.ior }, false);
        if r > tolerance {
            break;
        }
        cand = scaled;
        normalise(&mut cand, &mut cand_l, set.solid_angle);
        *params = cand;
        *l = cand_l;
        *data = cand_data;
    }
}

/// Alternates lights and material `count` times; returns the last residual.
fn rounds(
    problem: &Problem,
    data: &mut Data,
    params: &mut Params,
    l: &mut Mat<f32>,
    count: usize,
    iterations: usize,
) -> f64 {
    let mut resid = f64::INFINITY;
    // The lobe matrix of the last lobe made, which the next step often needs again.
    let mut last: Option<(Lobe, Mat<f32>)> = None;
    fn lobe_at<'a>(problem: &Problem, last: &'a mut Option<(Lobe, Mat<f32>)>, lobe: Lobe) -> &'a Mat<f32> {
        if last.as_ref().is_some_and(|(at, _)| *at != lobe) {
            *last = None;
        }
        &last.get_or_insert_with(|| (lobe, lobe_matrix(&problem.px, &problem.set, lobe.exponent, lobe.ior))).1
    }
    for _ in 0..count {
        let g = lobe_at(problem, &mut last, Lobe::of(params));
        problem.lights(data, params, g, l, iterations);
        let (next, r) = problem.material(data, l, params, g);
        *params = next;
        resid = r;
        normalise(params, l, problem.set.solid_angle);
        if data.censored() > 0 {
            let g = lobe_at(problem, &mut last, Lobe::of(params));
            let (xd, xg) = (product(problem.d.as_ref(), l.as_ref()), product(g.as_ref(), l.as_ref()));
            data.uncensor(params.a, params.b, &xd, &xg);
        }
    }
    resid
}

/// Scales the lights so the median capture's power is one, and the material the other way.
fn normalise(params: &mut Params, l: &mut Mat<f32>, solid_angle: f64) {
    let powers: Vec<f64> =
        (0..l.ncols()).map(|i| l.col_as_slice(i).iter().map(|&x| f64::from(x)).sum::<f64>() * solid_angle).collect();
    let median = median_of(&powers);
    if !(median > 0.0 && median.is_finite()) {
        return;
    }
    for i in 0..l.ncols() {
        l.col_as_slice_mut(i).iter_mut().for_each(|x| *x = (f64::from(*x) / median) as f32);
    }
    params.a = params.a.map(|x| x * median);
    params.b = params.b.map(|x| x * median);
}

#[cfg(test)]
mod tests;
