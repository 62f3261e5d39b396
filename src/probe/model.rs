//! The calibrated ball as a linear map from distant radiance to its probe cells, and the
//! non-negative light fit through it.
//!
//! On the cells `p` the ball fills ([`fit_cells`]) and a [`DirectionSet`] `k`, channel `c` of a
//! probe under radiance `L` (per channel) is
//!
//! `Ŝ_c = M_c L_c`,   `M_c = a_c D + b_c G(e, ior)`
//!
//! with `D` the Lambertian and `G` the Fresnel-weighted Phong lobe matrices (see
//! [`super::calibrate`] for their entries). The light fit solves grey lights `L_i ≥ 0`
//! for given probes, all captures at once (`min Σ_c ‖S_ic − M_c L_i‖²`, FISTA on
//! `Q = Σ_c M_cᵀ M_c`), then a gain `κ_ic` per channel and capture (the light's colour), so
//! the model's own version of capture `i` is `Ŝ_ic = κ_ic M_c L_i`.

use super::brdf::{fresnel_dielectric, reflect, Vec3};
use super::directions::DirectionSet;
use super::geometry::BallView;
use super::mask_indices;
use super::nnls::{fista, fista_adjusted, gemm_acc, product};
use faer::{Accum, Mat};

pub(super) const CHANNELS: usize = 3;

mod pixels;
pub(crate) use pixels::Pixels;
pub use pixels::{MERGED, MERGE_ABOVE};

/// Grid radius (of 32) beyond which cells are left out of the fit: the outline's last pixels mix
/// ball and background (an off-axis ball images as an ellipse, a fitted circle is not exact).
pub const FIT_RADIUS: f64 = 29.5;

/// The mask cells the fit uses: inside [`FIT_RADIUS`], every sample on the ball.
pub fn fit_cells(view: &BallView) -> Vec<usize> {
    let c = crate::base::PROBE_RES as f64 / 2.0;
    mask_indices()
        .into_iter()
        .filter(|&cell| {
            let (x, y) = ((cell % 64) as f64 + 0.5 - c, (cell / 64) as f64 + 0.5 - c);
            x * x + y * y <= FIT_RADIUS * FIT_RADIUS && view.cell(cell).all(|(s, _)| s.is_some())
        })
        .collect()
}

/// `D` (m × N).
pub(crate) fn diffuse_matrix(px: &Pixels, set: &DirectionSet) -> Mat<f32> {
    let w = set.solid_angle / std::f64::consts::PI;
    Mat::from_fn(px.samples.len(), set.len(), |p, k| {
        let d = set.dirs[k];
        (w * px.samples[p].iter().map(|(n, _, sw)| sw * (*n).dot(&d).max(0.0)).sum::<f64>()) as f32
    })
}

/// `G(e, ior)` (m × N), lobe values below 1e-4 of the peak dropped.
pub(crate) fn lobe_matrix(px: &Pixels, set: &DirectionSet, exponent: f64, ior: f64) -> Mat<f32> {
    let e = set.effective_exponent(exponent);
    let norm = (e + 1.0) / (2.0 * std::f64::consts::PI) * set.solid_angle;
    let c_min = (1e-4f64.ln() / e).exp();
    let mut g = Mat::<f32>::zeros(px.samples.len(), set.len());
    let band = YBand::new(set, c_min);
    for (p, samples) in px.samples.iter().enumerate() {
        for &(n, v, sw) in samples {
            let cos_v = n.dot(&v);
            if cos_v <= 0.0 {
                continue;
            }
            let r = reflect(v, n);
            let f = fresnel_dielectric(cos_v, ior) * norm * sw;
            let near = band.around(set, r);
            for (k, &d) in set.dirs.iter().enumerate().skip(near.start).take(near.len()) {
                let c = r.dot(&d);
                if c > c_min && n.dot(&d) > 0.0 {
                    g[(p, k)] += (f * (e * c.ln()).exp()) as f32;
                }
            }
        }
    }
    g
}

/// The directions a lobe about `r` can reach, when the set is ordered by falling `y` (as
/// [`DirectionSet::fibonacci`] is): `r·d > c_min` means an angle below `θ = acos c_min`, so
/// `d.y` lies within `[cos(α + θ), cos(α − θ)]` for `α = acos r.y`; the rest of the set is
/// never looked at. The band is widened by `1e-6` so that rounding cannot leave out a direction
/// the full scan would take: `G` comes out the same to the last bit.
struct YBand {
    /// `θ`, or `None` when the set is not ordered (every direction is scanned).
    theta: Option<f64>,
}

impl YBand {
    fn new(set: &DirectionSet, c_min: f64) -> Self {
        let ordered = set.dirs.windows(2).all(|w| w[0].y >= w[1].y);
        YBand { theta: ordered.then(|| c_min.clamp(-1.0, 1.0).acos()) }
    }

    fn around(&self, set: &DirectionSet, r: Vec3) -> std::ops::Range<usize> {
        let Some(theta) = self.theta else { return 0..set.len() };
        let alpha = r.y.clamp(-1.0, 1.0).acos();
        let hi = (alpha - theta).max(0.0).cos() + 1e-6;
        let lo = (alpha + theta).min(std::f64::consts::PI).cos() - 1e-6;
        set.dirs.partition_point(|d| d.y > hi)..set.dirs.partition_point(|d| d.y >= lo)
    }
}

/// A probe cell at or above this (linear, white = 1) is taken as clipped: the camera recorded
/// white or most of the cell's pixels at white, so the value is a lower bound of the light, not
/// the light. (A cell is the area mean of a few pixels; a partly clipped one below the level is
/// kept as it is.)
pub const CENSOR_LEVEL: f32 = 0.98;

/// The probes of some captures, per channel, as m × n matrices (rows: the model's cells), and
/// which entries were clipped.
#[derive(Clone)]
pub(crate) struct Data {
    pub(crate) s: [Mat<f32>; CHANNELS],
    /// The clipped entries (channel, cell row, capture) with their captured values: each stands
    /// in the fit for `max(captured, model)`, so a model above white costs nothing there
    /// ([`Data::uncensor`]).
    censored: Vec<(u8, u32, u32, f32)>,
}

impl Data {
    /// The probes on `mask`; with `censor`, the entries at [`CENSOR_LEVEL`] or above are lower
    /// bounds, otherwise every entry is a value.
    pub(crate) fn new(grids: &[&[f32]], mask: &[usize], censor: bool) -> Self {
        let ch = |c: usize| Mat::from_fn(mask.len(), grids.len(), |p, i| grids[i][mask[p] * CHANNELS + c]);
        let mut censored = Vec::new();
        for (i, g) in grids.iter().enumerate().filter(|_| censor) {
            for (p, &cell) in mask.iter().enumerate() {
                for c in 0..CHANNELS {
                    let v = g[cell * CHANNELS + c];
                    if v >= CENSOR_LEVEL {
                        censored.push((c as u8, p as u32, i as u32, v));
                    }
                }
            }
        }
        Data { s: [ch(0), ch(1), ch(2)], censored }
    }
    pub(crate) fn n(&self) -> usize {
        self.s[0].ncols()
    }
    /// How many entries were clipped.
    pub(crate) fn censored(&self) -> usize {
        self.censored.len()
    }
    /// `Σ_c w_c S_c`.
    pub(crate) fn combine(&self, w: [f64; 3]) -> Mat<f32> {
        let (m, n) = (self.s[0].nrows(), self.n());
        Mat::from_fn(m, n, |p, i| (0..CHANNELS).map(|c| w[c] as f32 * self.s[c][(p, i)]).sum())
    }
    /// Sets each clipped entry to `max(captured, a_c X_D + b_c X_G)`, the model's value where it
    /// lies above what the camera could record (an EM step for a lower bound: the least-squares
    /// fit then sees no residual where the model is brighter than white, and the full residual
    /// where it is darker).
    pub(crate) fn uncensor(&mut self, a: [f64; 3], b: [f64; 3], xd: &Mat<f32>, xg: &Mat<f32>) {
        for &(c, p, i, v) in &self.censored {
            let (c, p, i) = (c as usize, p as usize, i as usize);
            let model = a[c] * f64::from(xd[(p, i)]) + b[c] * f64::from(xg[(p, i)]);
            self.s[c][(p, i)] = v.max(model as f32);
        }
    }
}

/// Grey lights for the material `M_c = a_c D + b_c G`: `min Σ_c ‖S_c − M_c L‖²`, `L ≥ 0`, by
/// FISTA warm-started from `l`. A clipped entry of `data` counts only where the model lies
/// below it (`max(0, v − m·L)²`, censored least squares).
#[allow(clippy::too_many_arguments)]
pub(crate) fn solve_grey_lights(
    d: &Mat<f32>,
    dtd: &Mat<f32>,
    g: &Mat<f32>,
    a: [f64; 3],
    b: [f64; 3],
    data: &Data,
    l: &mut Mat<f32>,
    iterations: usize,
) {
    let nd = d.ncols();
    let sa: f64 = a.iter().map(|x| x * x).sum();
    let sb: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
    let sc: f64 = b.iter().map(|x| x * x).sum();
    // `Q = sa DᵀD + sb (DᵀG + GᵀD) + sc GᵀG`, built in place from `DᵀG` so that no second
    // N × N product is held beside it (4 MB each at N = 1024).
    let mut q = product(d.transpose(), g.as_ref());
    for j in 0..nd {
        for i in 0..=j {
            let cross = f64::from(q[(i, j)]) + f64::from(q[(j, i)]);
            let v = (sa * f64::from(dtd[(i, j)]) + sb * cross) as f32;
            q[(i, j)] = v;
            q[(j, i)] = v;
        }
    }
    gemm_acc(q.as_mut(), Accum::Add, g.transpose(), g.as_ref(), sc as f32);
    let rhs_d = product(d.transpose(), data.combine(a).as_ref());
    let rhs_g = product(g.transpose(), data.combine(b).as_ref());
    let rhs = Mat::<f32>::from_fn(nd, data.n(), |k, i| rhs_d[(k, i)] + rhs_g[(k, i)]);
    if data.censored.is_empty() {
        fista(&q, &rhs, l, iterations);
        return;
    }
    // Censored entries: the data there is `max(captured, M_c y)`, so `Σ_c M_cᵀ S_c` moves by
    // `(max(v, m·y) − s) m` with `m = a_c D_p + b_c G_p`, the entry's model row. The channels
    // of one cell and capture share `D_p·y_i` and `G_p·y_i`, and their moves add up to
    // `(Σ_c δ_c a_c) D_p + (Σ_c δ_c b_c) G_p`: one pair of row products per cell and capture,
    // not per channel (a white highlight clips all three).
    let groups = censored_by_cell(&data.censored);
    // The rows of D and G at the clipped cells as contiguous columns (N × cells each), for the
    // clipped entries' products: only those cells, not the whole ball (11 MB each on a
    // 300-pixel ball).
    let mut col_of = vec![usize::MAX; d.nrows()];
    let mut cells = Vec::new();
    for group in &groups {
        if col_of[group.p] == usize::MAX {
            col_of[group.p] = cells.len();
            cells.push(group.p);
        }
    }
    let rows_of = |m: &Mat<f32>| Mat::<f32>::from_fn(nd, cells.len(), |k, j| m[(cells[j], k)]);
    let (dt, gt) = (rows_of(d), rows_of(g));
    fista_adjusted(&q, &rhs, l, iterations, |y, r| {
        for &ClippedCell { p, i, ref channels } in &groups {
            let at = col_of[p];
            let (dp, gp, yi) = (dt.col_as_slice(at), gt.col_as_slice(at), y.col_as_slice(i));
            let (mut yd, mut yg) = (0.0f32, 0.0f32);
            for ((x, z), w) in dp.iter().zip(gp).zip(yi) {
                yd += x * w;
                yg += z * w;
            }
            let (mut move_d, mut move_g) = (0.0f32, 0.0f32);
            for &(c, v) in channels {
                let (ac, bc) = (a[c] as f32, b[c] as f32);
                let delta = v.max(ac * yd + bc * yg) - data.s[c][(p, i)];
                move_d += delta * ac;
                move_g += delta * bc;
            }
            if move_d != 0.0 || move_g != 0.0 {
                let ri = r.col_as_slice_mut(i);
                for k in 0..nd {
                    ri[k] += move_d * dp[k] + move_g * gp[k];
                }
            }
        }
    });
}

/// The clipped channels of one cell `p` in one capture `i`, with their captured values.
struct ClippedCell {
    p: usize,
    i: usize,
    channels: Vec<(usize, f32)>,
}

/// The censored entries `(c, p, i, v)` grouped by cell and capture, in capture order.
fn censored_by_cell(censored: &[(u8, u32, u32, f32)]) -> Vec<ClippedCell> {
    let mut sorted: Vec<_> = censored.iter().map(|&(c, p, i, v)| (i as usize, p as usize, c as usize, v)).collect();
    sorted.sort_by_key(|&(i, p, c, _)| (i, p, c));
    let mut groups: Vec<ClippedCell> = Vec::new();
    for (i, p, c, v) in sorted {
        match groups.last_mut() {
            Some(g) if g.p == p && g.i == i => g.channels.push((c, v)),
            _ => groups.push(ClippedCell { p, i, channels: vec![(c, v)] }),
        }
    }
    groups
}

/// Lights fitted through a [`BallModel`]: grey `L_i` (directions × captures), `X_D = D L`,
/// `X_G = G L` and the per-channel gains `κ_ic`.
pub struct LightFit {
    pub lights: Mat<f32>,
    pub(crate) xd: Mat<f32>,
    pub(crate) xg: Mat<f32>,
    pub kappa: Vec<[f64; 3]>,
}

impl LightFit {
    /// The model's version of capture `i`, channel `c`, on the model's cells:
    /// `κ_ic (a_c X_D + b_c X_G)_i`.
    #[cfg(test)]
    pub fn probe(&self, model: &BallModel, i: usize, c: usize) -> Vec<f64> {
        let k = self.kappa[i][c];
        (0..self.xd.nrows())
            .map(|p| k * (model.a[c] * f64::from(self.xd[(p, i)]) + model.b[c] * f64::from(self.xg[(p, i)])))
            .collect()
    }
}

/// The calibrated ball as a linear operator on radiance over a direction set (module docs).
pub struct BallModel {
    /// The mask cells the model covers ([`fit_cells`]).
    pub cells: Vec<usize>,
    pub set: DirectionSet,
    d: Mat<f32>,
    dtd: Mat<f32>,
    g: Mat<f32>,
    pub a: [f64; 3],
    pub b: [f64; 3],
}

impl BallModel {
    #[cfg(test)]
    pub(crate) fn from_parts(
        cells: Vec<usize>,
        set: DirectionSet,
        d: Mat<f32>,
        g: Mat<f32>,
        a: [f64; 3],
        b: [f64; 3],
    ) -> Self {
        let dtd = product(d.transpose(), d.as_ref());
        Self::with_gram(cells, set, d, dtd, g, a, b)
    }

    /// The model from its parts: the fitted cells, the direction set, `D`, `G`, the scales, and
    /// `DᵀD` already formed (the calibration has it).
    pub(crate) fn with_gram(
        cells: Vec<usize>,
        set: DirectionSet,
        d: Mat<f32>,
        dtd: Mat<f32>,
        g: Mat<f32>,
        a: [f64; 3],
        b: [f64; 3],
    ) -> Self {
        BallModel { cells, set, d, dtd, g, a, b }
    }

    /// `Ŝ_c = M_c L_c` for radiance on the model's set, per channel on [`Self::cells`].
    #[cfg(test)]
    pub fn render(&self, radiance: &[[f32; 3]]) -> [Vec<f64>; 3] {
        assert_eq!(radiance.len(), self.set.len(), "radiance on the model's direction set");
        [0, 1, 2].map(|c| {
            let l = Mat::<f32>::from_fn(self.set.len(), 1, |k, _| radiance[k][c]);
            let (xd, xg) = (product(self.d.as_ref(), l.as_ref()), product(self.g.as_ref(), l.as_ref()));
            (0..self.cells.len())
                .map(|p| self.a[c] * f64::from(xd[(p, 0)]) + self.b[c] * f64::from(xg[(p, 0)]))
                .collect()
        })
    }

    /// Grey lights and per-channel gains for the probe grids (64 × 64 × 3 each), from zero.
    #[cfg(test)]
    pub fn fit(&self, grids: &[&[f32]], iterations: usize) -> LightFit {
        self.fit_data(&mut Data::new(grids, &self.cells, true), iterations)
    }

    /// Grey lights and per-channel gains, from zero, for probes gathered on the model's cells. Clipped entries are
    /// lower bounds in the light fit ([`solve_grey_lights`]); `data` keeps them raised to the
    /// fitted model where it lies above them ([`Data::uncensor`]).
    pub(crate) fn fit_data(&self, data: &mut Data, iterations: usize) -> LightFit {
        let mut l = Mat::<f32>::zeros(self.set.len(), data.n());
        solve_grey_lights(&self.d, &self.dtd, &self.g, self.a, self.b, data, &mut l, iterations);
        if data.censored() > 0 {
            let (xd, xg) = (product(self.d.as_ref(), l.as_ref()), product(self.g.as_ref(), l.as_ref()));
            data.uncensor(self.a, self.b, &xd, &xg);
        }
        self.gains(data, l)
    }

    /// `κ_ic`, the least-squares gain of each channel's model probe against the data.
    pub(crate) fn gains(&self, data: &Data, l: Mat<f32>) -> LightFit {
        let xd = product(self.d.as_ref(), l.as_ref());
        let xg = product(self.g.as_ref(), l.as_ref());
        let kappa = (0..data.n())
            .map(|i| {
                [0, 1, 2].map(|c| {
                    let s = data.s[c].col_as_slice(i);
                    let (mut mm, mut sm) = (0.0, 0.0);
                    for p in 0..self.cells.len() {
                        let x = self.a[c] * f64::from(xd[(p, i)]) + self.b[c] * f64::from(xg[(p, i)]);
                        mm += x * x;
                        sm += x * f64::from(s[p]);
                    }
                    if mm > 0.0 {
                        sm / mm
                    } else {
                        0.0
                    }
                })
            })
            .collect();
        LightFit { lights: l, xd, xg, kappa }
    }
}

#[cfg(test)]
mod tests;
