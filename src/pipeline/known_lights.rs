//! Leave-one-out against known light directions: what RTI and photometric-stereo users check.
//!
//! Given an RTI light file (`.lp`: the count, then `filename x y z` per capture) for a session
//! whose captures were lit by known, compact lights, every capture `j` in turn is held out and
//! relit from the other captures `r` by four routes, each a combination `Σ_{i∈r} λ_i I_i`:
//!
//! * **probe photo**: the MAP estimate for capture `j`'s own probe, with the prior learnt again
//!   without `j`, at the session's η;
//! * **`--light`**: the ball calibrated again from the other captures' probes alone, rendered
//!   under a small light at `j`'s known direction, solved as `relight --light` solves;
//! * **PTM** (Malzbender et al. 2001): per pixel the biquadratic
//!   `I(l) = a₀l_u² + a₁l_v² + a₂l_ul_v + a₃l_u + a₄l_v + a₅` fitted by least squares to the
//!   other captures at their known `(l_u, l_v)`; its prediction at `l_j` is linear in the images,
//!   `λ_i = φ(l_j)ᵀ(ΦᵀΦ)⁻¹φ(l_i)`;
//! * **nearest light**: the capture whose known direction is nearest.
//!
//! Scores are PSNR over the relit region against capture `j`'s own frame after one best gain `g`
//! over all channels (the captures' light power is not known to the routes): with the target
//! Gram `R`, `min_g ‖g T_rλ − T_j‖² = R_jj − (λᵀR_rj)²/(λᵀR_rrλ)` summed over channels.

use crate::base::Vec3;
use crate::pipeline::calib::SessionCalibration;
use crate::pipeline::relight::{self, Trained};
use crate::pipeline::train::{train_priors, TrainError};
use crate::pipeline::typed_route::{self, TypedRoute};
use crate::probe::calibrate::{self, CalibOptions, RENDER_DIRECTIONS};
use crate::probe::directions::DirectionSet;
use crate::probe::geometry::BallView;
use crate::session::{Session, SessionError};
use crate::solver::factors::CHANNELS;
use crate::solver::map::{MapOptions, MapWorkspace};
use crate::solver::{ChannelPrior, Eta, PriorParams};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum KnownLightsError {
    #[error("{path}: {source}")]
    LpFile { path: PathBuf, source: crate::session::lp::LpError },
    #[error("{path} lists no light for {name} (capture {seq})")]
    Unlisted { path: PathBuf, name: String, seq: u32 },
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error(transparent)]
    Relight(#[from] relight::RelightError),
    #[error("calibrating without capture {held}: {source}")]
    Calibrate { held: usize, source: calibrate::CalibError },
    #[error("need at least 7 captures with known lights (PTM fits 6 coefficients from the others), got {0}")]
    TooFew(usize),
}

/// Parses the RTI light file `path` holds ([`crate::session::lp::parse`]), its errors naming it.
pub fn parse_lp(text: &str, path: &Path) -> Result<Vec<(String, Vec3)>, KnownLightsError> {
    crate::session::lp::parse(text).map_err(|source| KnownLightsError::LpFile { path: path.to_owned(), source })
}

/// File name of a path as written in an `.lp` (RTI tools write bare names or relative paths).
fn base_name(s: &str) -> &str {
    s.rsplit(['/', '\\']).next().unwrap_or(s)
}

/// Each capture's known direction, matched by the file name it was imported from.
pub fn directions_for(session: &Session, lp: &[(String, Vec3)], path: &Path) -> Result<Vec<Vec3>, KnownLightsError> {
    session
        .captures
        .iter()
        .map(|rec| {
            let name = base_name(if rec.meta.origin.is_empty() { &rec.frame } else { &rec.meta.origin });
            lp.iter().find(|(n, _)| base_name(n) == name).map(|(_, d)| *d).ok_or_else(|| KnownLightsError::Unlisted {
                path: path.to_owned(),
                name: name.to_owned(),
                seq: rec.seq,
            })
        })
        .collect()
}

/// PTM's basis at a light direction.
fn ptm_basis(d: Vec3) -> [f64; 6] {
    let (u, v) = (d[0], d[1]);
    [u * u, v * v, u * v, u, v, 1.0]
}

/// PTM's prediction at `at` from lights `dirs` as weights on the images (see the module docs).
pub fn ptm_weights(dirs: &[Vec3], at: Vec3) -> Option<Vec<f64>> {
    let phi: Vec<[f64; 6]> = dirs.iter().map(|&d| ptm_basis(d)).collect();
    let mut m = [[0.0; 6]; 6];
    for p in &phi {
        for a in 0..6 {
            for b in 0..6 {
                m[a][b] += p[a] * p[b];
            }
        }
    }
    let x = solve6(m, ptm_basis(at))?;
    Some(phi.iter().map(|p| p.iter().zip(&x).map(|(a, b)| a * b).sum()).collect())
}

/// Solves the 6 × 6 system `M x = b` by Gaussian elimination with partial pivoting.
fn solve6(mut m: [[f64; 6]; 6], mut b: [f64; 6]) -> Option<[f64; 6]> {
    let scale = (0..6).map(|i| m[i][i].abs()).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
    for col in 0..6 {
        let piv = (col..6).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))?;
        if m[piv][col].abs() < 1e-12 * scale {
            return None;
        }
        m.swap(col, piv);
        b.swap(col, piv);
        for r in col + 1..6 {
            let f = m[r][col] / m[col][col];
            for c in col..6 {
                m[r][c] -= f * m[col][c];
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = [0.0; 6];
    for r in (0..6).rev() {
        x[r] = (b[r] - (r + 1..6).map(|c| m[r][c] * x[c]).sum::<f64>()) / m[r][r];
    }
    Some(x)
}

/// The routes compared, in table order.
pub const ROUTES: [&str; 8] = [
    "probe photo",
    "--light at the known direction",
    "PTM",
    "nearest light",
    "mean of the others",
    "--light on the model ball",
    "--light on the learnt ball",
    "--light from the captured probes",
];

/// The rows of [`ROUTES`] for each typed-light route, in [`TypedRoute`] order.
const ROUTE_ROWS: [(TypedRoute, usize); 3] =
    [(TypedRoute::Model, 5), (TypedRoute::Learnt, 6), (TypedRoute::Captured, 7)];

/// PSNR (dB, peak 1) per route and held-out capture.
#[derive(Debug, Clone)]
pub struct KnownLightsReport {
    pub n: usize,
    /// The route `--light` takes in this session (row 1 is its row).
    pub route: TypedRoute,
    /// `psnr[route][capture]`.
    pub psnr: Vec<Vec<f64>>,
}

impl KnownLightsReport {
    pub fn mean(&self, route: usize) -> f64 {
        let v = &self.psnr[route];
        v.iter().sum::<f64>() / v.len() as f64
    }

    pub fn table(&self) -> String {
        let mut s = format!(
            "| relit from the other {} captures | mean PSNR (dB) | worst PSNR (dB) |\n|---|---|---|\n",
            self.n - 1
        );
        for (r, name) in ROUTES.iter().enumerate() {
            let worst = self.psnr[r].iter().cloned().fold(f64::INFINITY, f64::min);
            let name = if r == 1 { format!("{name} ({})", self.route.describe()) } else { (*name).to_owned() };
            s.push_str(&format!("| {name} | {:.2} | {:.2} |\n", self.mean(r), worst));
        }
        s
    }
}

/// Runs the comparison (see the module docs) for `session`, trained and calibrated, with the
/// known directions `dirs` (one per capture).
pub fn evaluate(
    session: &Session,
    trained: &Trained,
    dirs: &[Vec3],
    opts: &CalibOptions,
) -> Result<KnownLightsReport, KnownLightsError> {
    let n = session.captures.len();
    if n < 7 {
        return Err(KnownLightsError::TooFew(n));
    }
    let cal = trained
        .calibration
        .as_ref()
        .ok_or_else(|| relight::RelightError::NotCalibrated { path: session.dir.clone() })?;
    let eta = trained.meta.session_eta.ok_or_else(|| SessionError::NotTrained { path: session.dir.clone() })?;
    let rendered_eta = trained.meta.rendered_eta().unwrap_or(eta);
    let grids = (0..n).map(|i| session.probe(i)).collect::<Result<Vec<_>, _>>()?;
    let raw = crate::pipeline::grams::target_gram(session, n, 1)?;
    let region = session.manifest.region();
    let values = (region.w as usize * region.h as usize * CHANNELS) as f64;
    let route = LightRoute {
        session,
        cal,
        view: cal.view(session),
        opts,
        set: DirectionSet::fibonacci(RENDER_DIRECTIONS),
        mask: &trained.mask,
        eta: rendered_eta,
    };
    let params = PriorParams { max_rank: trained.meta.k.max(1), ..PriorParams::default() };
    let mut psnr = vec![Vec::with_capacity(n); ROUTES.len()];
    for j in 0..n {
        let rest: Vec<usize> = (0..n).filter(|&i| i != j).collect();
        let rest_grids: Vec<Vec<f32>> = rest.iter().map(|&i| grids[i].clone()).collect();
        let priors = train_priors(&rest_grids, &params)?;
        let score = |lambdas: &[Vec<f64>]| held_out_psnr(&raw, &rest, j, values, lambdas);
        let lambdas = |sols: &[crate::solver::MapSolution]| -> Vec<Vec<f64>> {
            sols.iter().zip(&priors).map(|(s, p)| s.lambda(p)).collect()
        };
        let photo = photo_solutions(&priors, &grids[j], &trained.mask, eta)?;
        psnr[0].push(score(&lambdas(&photo)));
        let held = HeldOut { index: j, direction: dirs[j], grids: &rest_grids };
        let light = route.solutions(&held, &priors)?;
        psnr[5].push(score(&lambdas(&light)));
        // PTM, the nearest light and the mean.
        let rest_dirs: Vec<Vec3> = rest.iter().map(|&i| dirs[i]).collect();
        let ptm = ptm_weights(&rest_dirs, dirs[j]).unwrap_or_else(|| vec![1.0 / rest.len() as f64; rest.len()]);
        psnr[2].push(score(&vec![ptm; CHANNELS]));
        let near = (0..rest.len())
            .max_by(|&a, &b| rest_dirs[a].dot(&dirs[j]).total_cmp(&rest_dirs[b].dot(&dirs[j])))
            .unwrap_or(0);
        let one_hot: Vec<f64> = (0..rest.len()).map(|i| if i == near { 1.0 } else { 0.0 }).collect();
        psnr[3].push(score(&vec![one_hot; CHANNELS]));
        psnr[4].push(score(&vec![vec![1.0 / rest.len() as f64; rest.len()]; CHANNELS]));
        let refs: Vec<&[f32]> = rest_grids.iter().map(Vec::as_slice).collect();
        let learnt = typed_route::fit_learnt(session, cal, &refs, &rest_dirs, false).map(|(b, _)| b);
        let probes = [
            learnt.as_ref().map(|b| b.render(&route.set, &route.set.disc_light(dirs[j], 0.0, [1.0; 3], 1.0))),
            typed_route::captured_weights(&rest_dirs, dirs[j]).map(|w| typed_route::combine(&refs, &w)),
        ];
        for ((r, row), grid) in ROUTE_ROWS[1..].iter().zip(probes) {
            let Some(grid) = grid else {
                psnr[*row].push(f64::NAN);
                continue;
            };
            let eta = route_eta(cal, *r);
            let keep = typed_route::rows(session, cal, *r, learnt.as_ref());
            let sols = relight::solve_on_ball(&priors, &trained.mask, &keep, &grid, Some(eta), 0.0, eta)?;
            psnr[*row].push(score(&lambdas(&sols)));
        }
        let own = ROUTE_ROWS.iter().find(|(r, _)| *r == cal.route()).map_or(5, |(_, row)| *row);
        let v = psnr[own][j];
        psnr[1].push(v);
    }
    Ok(KnownLightsReport { n, route: cal.route(), psnr })
}

/// PSNR of capture `j` predicted as `Σ_x λ_x I_{rest_x}` (λ per channel, after one best gain),
/// in closed form from the uncentred Gram `raw` (n × n per channel, row-major) over `values`
/// samples: `‖I_j‖² − (λᵀb)²/(λᵀRλ)` with `R` the rest's Gram and `b` their products with `I_j`.
pub(crate) fn held_out_psnr(raw: &[Vec<f64>], rest: &[usize], j: usize, values: f64, lambdas: &[Vec<f64>]) -> f64 {
    let n = rest.len() + 1;
    let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
    for (ch, lam) in lambdas.iter().enumerate() {
        let r = &raw[ch];
        for (x, &p) in rest.iter().enumerate() {
            b += lam[x] * r[p * n + j];
            for (y, &q) in rest.iter().enumerate() {
                a += lam[x] * r[p * n + q] * lam[y];
            }
        }
        c += r[j * n + j];
    }
    let err = if a > 0.0 { c - b * b / a } else { c };
    crate::pipeline::eval::psnr_of(err.max(0.0) / values)
}

/// The η a route's probes are solved at: the one `train` chose for the session's route, else
/// that route's best in `train`'s comparison, else `1e-2`.
fn route_eta(cal: &SessionCalibration, route: TypedRoute) -> f64 {
    match &cal.typed_route {
        Some(c) if c.route == route => c.eta,
        Some(c) => c.best_of(route).map_or(1e-2, |s| s.eta),
        None => 1e-2,
    }
}

/// The probe photo's MAP solutions on the rest's priors, its clipped values lower bounds as
/// `relight` takes them.
fn photo_solutions(
    priors: &[ChannelPrior],
    grid: &[f32],
    mask: &[usize],
    eta: f64,
) -> Result<Vec<crate::solver::MapSolution>, KnownLightsError> {
    (0..CHANNELS)
        .map(|c| {
            let s = crate::probe::channel_vector(grid, mask, c);
            crate::solver::bounded::solve_bounded(
                &priors[c],
                &s,
                f64::from(crate::probe::model::CENSOR_LEVEL),
                &MapOptions { eta: Eta::Relative(eta), ..MapOptions::default() },
                &mut MapWorkspace::new(&priors[c]),
            )
            .map(|b| b.solution)
            .map_err(|source| relight::RelightError::Solver { channel: c, source }.into())
        })
        .collect()
}

/// The capture left out: its index and known light direction, and the other captures' probes.
struct HeldOut<'a> {
    index: usize,
    direction: Vec3,
    grids: &'a [Vec<f32>],
}

/// What the `--light` route needs of the session, the same for every held-out capture: its
/// calibration and view of the ball, the calibration options, the render directions, the
/// probe mask and the rendered probes' η.
struct LightRoute<'a> {
    session: &'a Session,
    cal: &'a SessionCalibration,
    view: BallView,
    opts: &'a CalibOptions,
    set: DirectionSet,
    mask: &'a [usize],
    eta: f64,
}

impl LightRoute<'_> {
    /// `--light` at the held-out capture's known direction, from a ball calibrated without it,
    /// as `relight --light` renders and solves it: at the fold's exposure and η, cut to where
    /// the other captures' lights reached, `Σλ` the share kept.
    fn solutions(
        &self,
        held: &HeldOut,
        priors: &[ChannelPrior],
    ) -> Result<Vec<crate::solver::MapSolution>, KnownLightsError> {
        let (session, cal, set) = (self.session, self.cal, &self.set);
        let ball =
            calibrate::calibrate(held.grids, &self.view, &CalibOptions { preset: cal.ball.preset, ..*self.opts })
                .map_err(|source| KnownLightsError::Calibrate { held: held.index, source })?;
        let mut fold = SessionCalibration {
            ball,
            typed_light_misfit: None,
            typed_light_gain: None,
            typed_route: None,
            ..cal.clone()
        };
        let check = crate::pipeline::typed_light::check(session, &fold, held.grids);
        fold.typed_light_misfit = check.map(|c| c.misfit);
        fold.typed_light_gain = check.map(|c| c.gain);
        let (radiance, kept) = fold.ball.reached(set, &set.disc_light(held.direction, 0.0, [1.0; 3], fold.exposure()));
        let grid = relight::synthetic_grid(session, &fold, set, &radiance, false);
        let keep = crate::pipeline::calib::ball_rows(session, &fold);
        Ok(relight::solve_at_power(&grid, kept, |unit| {
            relight::solve_on_ball(priors, self.mask, &keep, unit, Some(self.eta), 0.0, self.eta)
        })?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ptm_reproduces_a_biquadratic_exactly() {
        // Images that are a biquadratic in (l_u, l_v): PTM's prediction is the biquadratic's value.
        let dirs = crate::synth::rig::dome_directions(11);
        let f = |d: Vec3| 0.3 + 0.5 * d[0] - 0.2 * d[1] + 0.7 * d[0] * d[0] + 0.1 * d[0] * d[1] - 0.4 * d[1] * d[1];
        let at = Vec3::new(0.2, 0.6, 0.7).normalize();
        let w = ptm_weights(&dirs, at).unwrap();
        let got: f64 = w.iter().zip(&dirs).map(|(w, &d)| w * f(d)).sum();
        assert!((got - f(at)).abs() < 1e-9, "{got} vs {}", f(at));
        // The weights reproduce the constant image too: they sum to one.
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        // Five lights cannot fix six coefficients.
        assert!(ptm_weights(&dirs[..5], at).is_none());
    }

    #[test]
    fn a_light_files_errors_name_it_and_its_line() {
        let p = Path::new("x.lp");
        let ok = parse_lp("1\nsub/frame_0002.ppm 0.6 0 0.8\n", p).unwrap();
        assert_eq!(base_name(&ok[0].0), "frame_0002.ppm");
        let err = parse_lp("1\na.ppm 0 x 1\n", p).unwrap_err().to_string();
        assert_eq!(err, "x.lp: line 2: `x` is not a number");
    }
}
