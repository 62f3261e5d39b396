//! The ball learnt from its own captures: a shading curve and an albedo map fitted to the
//! captured probes at their lights, for the matte balls the Phong + Fresnel model renders badly.
//!
//! A real matte ball is not Lambertian: its shading falls off flatter than `n·l` (rough
//! surfaces, Oren–Nayar), and it carries marks a uniform albedo cannot render. Channel `c` of
//! cell `p` under distant grey radiance `L` of colour `γ` is modelled as
//!
//! `Ŝ_pc(L) = γ_c ρ_pc Σ_s w_s Σ_k f(n_s·d_k) L_k Δω`
//!
//! with `s` the cell's samples (normals `n_s`, weights `w_s`), `d_k` the set's directions and
//! `f` a shading curve, piecewise linear over `x = n·d ∈ [X0, 1]` ([`KNOTS`] knots, zero below
//! `X0`): `f(x) = Σ_m f_m h_m(x)` with hat functions `h_m`. For a Lambertian ball `f(x) = x/π`
//! and `ρ` is its albedo. Captures `i` with lights `L_i` (and grey gains `κ_i`, which absorb
//! the error of the lights' estimated power) give
//!
//! `S_ipc ≈ κ_i γ_ic ρ_pc Σ_m f_m A_ipm`,  `A_ipm = Σ_s w_s Σ_k h_m(n_s·d_k) L_ik Δω`,
//!
//! fitted by alternating least squares: `ρ` per cell in closed form, shrunk towards the mean
//! albedo where no capture lit the cell (`μ`); `f` by its normal equations with a second-
//! difference penalty `τ‖Δ²f‖²`, so it stays smooth where no sample fell; `κ` per capture.
//! Clipped entries (at [`super::model::CENSOR_LEVEL`] or above) are left out. Scale is fixed by
//! `median κ = 1` and a mean albedo of 1.

use super::directions::DirectionSet;
use super::geometry::BallView;
use super::model::CENSOR_LEVEL;
use crate::base::Vec3;
use serde::{Deserialize, Serialize};

/// Knots of the shading curve.
pub const KNOTS: usize = 27;
/// The curve's lower end in `n·d` (below it `f = 0`): a light just behind the terminator still
/// reaches a rough ball's rim and the pixels a cell averages.
pub const X0: f64 = -0.3;
/// Alternating rounds.
const ROUNDS: usize = 30;
/// The round from which lights are refined (the curve and albedo settle first).
const REFINE_FROM: usize = 5;
/// Gauss–Newton steps of a light's direction.
const LIGHT_ITERATIONS: usize = 8;
/// At most this many captures are fitted (spread evenly over the sweep).
pub const FITTED: usize = 64;
/// The albedo's shrinkage towards the mean, relative to a cell's mean light `Σ_i (κ_i γ_ic x_ip)²`.
const ALBEDO_SHRINK: f64 = 0.1;
/// The curve's second-difference penalty relative to the largest diagonal of its normal equations.
const SMOOTHING: f64 = 1e-3;
/// A cell is rendered when at least this share of its samples lies on the ball.
const ON_BALL: f64 = 0.5;

/// One capture's light for the fit: a distant point light and its colour.
pub struct Light {
    pub direction: Vec3,
    pub colour: [f64; 3],
}

/// The learnt ball (module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearntBall {
    /// The grid cells it renders, row-major in the 64 × 64 grid.
    pub cells: Vec<usize>,
    /// Per cell, its normal as the captures' shading shows it.
    pub normals: Vec<Vec3>,
    /// `f_m` at the knots `X0 + m (1 − X0)/(KNOTS − 1)`.
    pub shading: Vec<f64>,
    /// `ρ_pc` per cell of [`Self::cells`].
    pub albedo: Vec<[f32; 3]>,
    /// Share of the fitted probes' energy it misses, `Σ‖S − Ŝ‖² / Σ‖S‖²`.
    pub misfit: f64,
    /// Every capture's light direction as this ball sees it (set by the caller; empty: the
    /// calibration's estimates stand).
    #[serde(default)]
    pub lights: Vec<Vec3>,
}

/// The grid cells a learnt ball of `view` renders: those of the probe mask at least
/// half on the ball (a probe picture's ball fills them all; in a frame the crop's rim
/// shows background).
pub fn cells_of(view: &BallView) -> Vec<usize> {
    super::mask_indices()
        .into_iter()
        .filter(|&c| view.cell(c).filter(|(s, _)| s.is_some()).map(|(_, w)| w).sum::<f64>() >= ON_BALL)
        .collect()
}

/// Hat weights of `x` on the knots: `(m, h_m(x))` for the two knots about it.
fn hats(x: f64) -> Option<[(usize, f64); 2]> {
    if x <= X0 {
        return None;
    }
    let t = ((x.min(1.0) - X0) / (1.0 - X0) * (KNOTS - 1) as f64).min((KNOTS - 1) as f64 - 1e-9);
    // t > 0 here: truncation is the floor (and not a call to libm's).
    let m = t as usize;
    let u = t - m as f64;
    Some([(m, 1.0 - u), (m + 1, u)])
}

/// `A_pm` for each cell normal under the lights `lit` (direction, `L_k Δω`).
fn moments(normals: &[Vec3], lit: &[(Vec3, f64)]) -> Vec<[f32; KNOTS]> {
    normals
        .iter()
        .map(|n| {
            let mut a = [0.0f64; KNOTS];
            for &(d, e) in lit {
                if let Some(h) = hats(n.dot(&d)) {
                    for (m, hw) in h {
                        a[m] += e * hw;
                    }
                }
            }
            a.map(|x| x as f32)
        })
        .collect()
}

/// The mean normal of each cell's samples on the ball.
fn cell_normals(view: &BallView, cells: &[usize]) -> Vec<Vec3> {
    cells
        .iter()
        .map(|&cell| {
            let n = view.cell(cell).filter_map(|(s, w)| s.map(|s| s.n * w)).fold(Vec3::zeros(), |a, b| a + b);
            if n.norm() > 0.0 {
                n.normalize()
            } else {
                Vec3::z()
            }
        })
        .collect()
}

fn dot(f: &[f64], a: &[f32; KNOTS]) -> f64 {
    f.iter().zip(a).map(|(x, y)| x * f64::from(*y)).sum()
}

impl LearntBall {
    /// Fits the ball to the probe grids `grids` (64 × 64 × 3) lit by `lights`, on `cells` of
    /// `view`; `None` without captures.
    ///
    /// With `refine`, each capture's light direction is fitted too (from the round
    /// `REFINE_FROM` on, [`Self::light_of`]): a matte ball's estimated lights are off by up to
    /// 11° on the real gray ball, and the sphere's known normals pin a light down once the
    /// shading curve is right. The directions used are returned beside the ball.
    pub fn fit(
        view: &BallView,
        cells: &[usize],
        grids: &[&[f32]],
        lights: &[Light],
        refine: bool,
    ) -> Option<(Self, Vec<Vec3>)> {
        let n = grids.len().min(lights.len());
        if n == 0 || cells.is_empty() {
            return None;
        }
        let normals = cell_normals(view, cells);
        let mut dirs: Vec<Vec3> = lights[..n].iter().map(|l| l.direction.normalize()).collect();
        let mut a: Vec<Vec<Hat>> = dirs.iter().map(|&d| hats_at(&normals, d)).collect();
        let s = |i: usize, p: usize, c: usize| grids[i][cells[p] * 3 + c];
        // Start from Lambert: f(x) = max(x, 0)/π, ρ = 1, κ = 1.
        let mut f: Vec<f64> = (0..KNOTS).map(|m| knot(m).max(0.0) / std::f64::consts::PI).collect();
        let mut rho = vec![[1.0f64; 3]; cells.len()];
        let mut kappa = vec![1.0f64; n];
        for round in 0..ROUNDS {
            fit_albedo(&a, &f, &kappa, lights, &s, &mut rho);
            fit_shading(&a, &rho, &kappa, lights, &s, &mut f);
            fit_gains(&a, &f, &rho, lights, &s, &mut kappa);
            normalise(&mut f, &mut rho, &mut kappa);
            if refine && round >= REFINE_FROM {
                let ball = LearntBall {
                    cells: cells.to_vec(),
                    normals: normals.clone(),
                    shading: f.clone(),
                    albedo: rho.iter().map(|r| r.map(|x| x as f32)).collect(),
                    misfit: 0.0,
                    lights: Vec::new(),
                };
                dirs = ball.lights_of(&grids[..n], &dirs);
                for (ai, &d) in a.iter_mut().zip(&dirs) {
                    *ai = hats_at(&normals, d);
                }
            }
        }
        let (mut miss, mut energy) = (0.0, 0.0);
        for i in 0..n {
            for (p, ap) in a[i].iter().enumerate() {
                let x = steps::dot(&f, ap);
                for c in 0..3 {
                    let v = f64::from(s(i, p, c));
                    if v < f64::from(CENSOR_LEVEL) {
                        let e = v - kappa[i] * lights[i].colour[c] * rho[p][c] * x;
                        miss += e * e;
                        energy += v * v;
                    }
                }
            }
        }
        let ball = LearntBall {
            cells: cells.to_vec(),
            normals,
            shading: f,
            albedo: rho.iter().map(|r| r.map(|x| x as f32)).collect(),
            misfit: if energy > 0.0 { miss / energy } else { 1.0 },
            lights: Vec::new(),
        };
        Some((ball, dirs))
    }

    /// [`Self::light_of`] for each grid from its start, half of them on a second thread (each
    /// light is fitted on its own: the same directions as one by one).
    pub fn lights_of(&self, grids: &[&[f32]], starts: &[Vec3]) -> Vec<Vec3> {
        let mut out: Vec<Vec3> = starts.iter().take(grids.len()).copied().collect();
        let half = crate::base::bands::first_half(out.len());
        let (d0, d1) = out.split_at_mut(half);
        let (g0, g1) = grids[..d0.len() + d1.len()].split_at(d0.len());
        crate::base::bands::on_two_threads(((d0, g0), (d1, g1)), |(d, g)| {
            for (d, g) in d.iter_mut().zip(g) {
                *d = self.light_of(g, *d);
            }
        });
        out
    }

    /// The direction of the point light that renders `grid` best from `start`: Gauss–Newton
    /// on the light's two tangent angles and its gain, `min Σ_pc (S_pc − κ ρ_pc f(n_p·l))²`
    /// (clipped entries left out), steps of at most 0.1 rad.
    pub fn light_of(&self, grid: &[f32], start: Vec3) -> Vec3 {
        let step = (1.0 - X0) / (KNOTS - 1) as f64;
        let mut l = start.normalize();
        let mut kappa = 1.0;
        for _ in 0..LIGHT_ITERATIONS {
            let t = if l.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() };
            let u = (t - l * l.dot(&t)).normalize();
            let v = l.cross(&u);
            let (mut jtj, mut jtr) = ([[0.0f64; 3]; 3], [0.0f64; 3]);
            for (p, n) in self.normals.iter().enumerate() {
                let Some(h) = hats(n.dot(&l)) else { continue };
                let val: f64 = h.iter().map(|&(m, w)| w * self.shading[m]).sum();
                let slope = (self.shading[h[1].0] - self.shading[h[0].0]) / step;
                // Channel c's row of J is r_c q with q = (f, κ f′ n·u, κ f′ n·v): the channels
                // enter JᵀJ through Σ_c r_c² and Jᵀr through Σ_c r_c res_c alone.
                let (mut rr, mut rres) = (0.0f64, 0.0f64);
                for c in 0..3 {
                    let y = grid[self.cells[p] * 3 + c];
                    if y >= CENSOR_LEVEL {
                        continue;
                    }
                    let r = f64::from(self.albedo[p][c]);
                    rr += r * r;
                    rres += r * (f64::from(y) - kappa * r * val);
                }
                let q = [val, kappa * slope * n.dot(&u), kappa * slope * n.dot(&v)];
                // JᵀJ's upper triangle (the lower one is the same products).
                for a in 0..3 {
                    jtr[a] += q[a] * rres;
                    for b in a..3 {
                        jtj[a][b] += rr * q[a] * q[b];
                    }
                }
            }
            for a in 1..3 {
                for b in 0..a {
                    jtj[a][b] = jtj[b][a];
                }
            }
            for (a, row) in jtj.iter_mut().enumerate() {
                row[a] *= 1.0 + 1e-3;
            }
            let Some(d) = solve_dense(jtj, jtr) else { break };
            kappa += d[0];
            let len = d[1].hypot(d[2]);
            let k = if len > 0.1 { 0.1 / len } else { 1.0 };
            l = (l + u * (d[1] * k) + v * (d[2] * k)).normalize();
            if len < 1e-5 {
                break;
            }
        }
        l
    }

    /// The probe grid (64 × 64 × 3, zero off [`Self::cells`]) under `radiance` on `set`.
    pub fn render(&self, set: &DirectionSet, radiance: &[[f32; 3]]) -> Vec<f32> {
        let mut grid = vec![0.0f32; crate::base::PROBE_LEN];
        for c in 0..3 {
            let lit: Vec<(Vec3, f64)> = set
                .dirs
                .iter()
                .zip(radiance)
                .filter(|(_, r)| r[c] > 0.0)
                .map(|(&d, r)| (d, f64::from(r[c]) * set.solid_angle))
                .collect();
            let a = moments(&self.normals, &lit);
            for (p, ap) in a.iter().enumerate() {
                grid[self.cells[p] * 3 + c] = (f64::from(self.albedo[p][c]) * dot(&self.shading, ap)) as f32;
            }
        }
        grid
    }
}

/// The knot `m`'s `x`.
fn knot(m: usize) -> f64 {
    X0 + m as f64 * (1.0 - X0) / (KNOTS - 1) as f64
}

mod steps;
use steps::{fit_albedo, fit_gains, fit_shading, hats_at, normalise, solve_dense, Hat};

#[cfg(test)]
mod tests;
