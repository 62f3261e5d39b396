//! The alternating steps of the learnt ball's fit ([`super::LearntBall::fit`]).

use super::{hats, Light, ALBEDO_SHRINK, CENSOR_LEVEL, KNOTS, SMOOTHING};
use crate::base::Vec3;

/// One cell's moments `A_pm` under one light of unit power: zero but at the knots `m` and
/// `m + 1`, whose weights are kept in f32 as a dense moment vector holds them; `None` where
/// the light does not reach the cell. The fit's sums over it are the dense ones term for term.
pub(super) type Hat = Option<(usize, [f32; 2])>;

/// Each cell's [`Hat`] under a light from `d`.
pub(super) fn hats_at(normals: &[Vec3], d: Vec3) -> Vec<Hat> {
    normals.iter().map(|n| hats(n.dot(&d)).map(|[(m, w0), (_, w1)]| (m, [w0 as f32, w1 as f32]))).collect()
}

/// `Σ_m f_m A_pm`.
pub(super) fn dot(f: &[f64], a: &Hat) -> f64 {
    a.map_or(0.0, |(m, w)| f[m] * f64::from(w[0]) + f[m + 1] * f64::from(w[1]))
}

pub(super) type Probe<'a> = dyn Fn(usize, usize, usize) -> f32 + 'a;

/// `ρ_pc`, shrunk towards the channel's mean where the cell saw little light.
pub(super) fn fit_albedo(a: &[Vec<Hat>], f: &[f64], kappa: &[f64], lights: &[Light], s: &Probe, rho: &mut [[f64; 3]]) {
    let cells = rho.len();
    let mut num = vec![[0.0f64; 3]; cells];
    let mut den = vec![[0.0f64; 3]; cells];
    for (i, ai) in a.iter().enumerate() {
        for (p, ap) in ai.iter().enumerate() {
            let x = dot(f, ap);
            for c in 0..3 {
                let v = s(i, p, c);
                if v < CENSOR_LEVEL {
                    let m = kappa[i] * lights[i].colour[c] * x;
                    num[p][c] += m * f64::from(v);
                    den[p][c] += m * m;
                }
            }
        }
    }
    for c in 0..3 {
        let mean_den = den.iter().map(|d| d[c]).sum::<f64>() / cells as f64;
        let mean_rho = num.iter().map(|x| x[c]).sum::<f64>() / den.iter().map(|d| d[c]).sum::<f64>().max(1e-300);
        let mu = ALBEDO_SHRINK * mean_den;
        for p in 0..cells {
            rho[p][c] = (num[p][c] + mu * mean_rho) / (den[p][c] + mu).max(1e-300);
        }
    }
}

/// `f` by its normal equations with the smoothness penalty.
pub(super) fn fit_shading(a: &[Vec<Hat>], rho: &[[f64; 3]], kappa: &[f64], lights: &[Light], s: &Probe, f: &mut [f64]) {
    let mut ata = [[0.0f64; KNOTS]; KNOTS];
    let mut atb = [0.0f64; KNOTS];
    for (i, ai) in a.iter().enumerate() {
        for (p, ap) in ai.iter().enumerate() {
            let Some((m0, w)) = *ap else { continue };
            // The knots the light reaches, in order (a zero weight adds nothing).
            let pairs = [(m0, f64::from(w[0])), (m0 + 1, f64::from(w[1]))];
            let nz = &pairs[..if w[1] != 0.0 { 2 } else { 1 }];
            for c in 0..3 {
                let v = s(i, p, c);
                if v >= CENSOR_LEVEL {
                    continue;
                }
                let g = kappa[i] * lights[i].colour[c] * rho[p][c];
                for &(m, x) in nz {
                    atb[m] += g * x * f64::from(v);
                    for &(q, y) in nz {
                        ata[m][q] += g * g * x * y;
                    }
                }
            }
        }
    }
    let scale = (0..KNOTS).map(|m| ata[m][m]).fold(0.0, f64::max).max(1e-300);
    let tau = SMOOTHING * scale;
    for m in 1..KNOTS - 1 {
        let idx = [m - 1, m, m + 1];
        let w = [1.0, -2.0, 1.0];
        for (u, &r) in idx.iter().enumerate() {
            for (v, &q) in idx.iter().enumerate() {
                ata[r][q] += tau * w[u] * w[v];
            }
        }
    }
    // A tiny ridge keeps knots no sample reached determined.
    for (m, row) in ata.iter_mut().enumerate() {
        row[m] += 1e-9 * scale;
    }
    if let Some(x) = solve_dense(ata, atb) {
        f.copy_from_slice(&x);
    }
}

/// `κ_i`, the least-squares grey gain of each capture.
pub(super) fn fit_gains(a: &[Vec<Hat>], f: &[f64], rho: &[[f64; 3]], lights: &[Light], s: &Probe, kappa: &mut [f64]) {
    for (i, ai) in a.iter().enumerate() {
        let (mut num, mut den) = (0.0, 0.0);
        for (p, ap) in ai.iter().enumerate() {
            let x = dot(f, ap);
            for c in 0..3 {
                let v = s(i, p, c);
                if v < CENSOR_LEVEL {
                    let m = lights[i].colour[c] * rho[p][c] * x;
                    num += m * f64::from(v);
                    den += m * m;
                }
            }
        }
        if den > 0.0 {
            kappa[i] = num / den;
        }
    }
}

/// `median κ = 1`, mean albedo 1, the curve taking the scale.
pub(super) fn normalise(f: &mut [f64], rho: &mut [[f64; 3]], kappa: &mut [f64]) {
    let med = crate::probe::light_estimate::median_of(kappa);
    let mean = rho.iter().flatten().sum::<f64>() / (3 * rho.len()).max(1) as f64;
    if med > 0.0 && mean > 0.0 {
        kappa.iter_mut().for_each(|k| *k /= med);
        rho.iter_mut().flatten().for_each(|r| *r /= mean);
        f.iter_mut().for_each(|x| *x *= med * mean);
    }
}

/// Solves the symmetric system by Gaussian elimination with partial pivoting.
pub(super) fn solve_dense<const N: usize>(mut m: [[f64; N]; N], mut b: [f64; N]) -> Option<[f64; N]> {
    for col in 0..N {
        let piv = (col..N).max_by(|&x, &y| m[x][col].abs().total_cmp(&m[y][col].abs()))?;
        if m[piv][col] == 0.0 {
            return None;
        }
        m.swap(col, piv);
        b.swap(col, piv);
        for r in col + 1..N {
            let k = m[r][col] / m[col][col];
            for c in col..N {
                m[r][c] -= k * m[col][c];
            }
            b[r] -= k * b[col];
        }
    }
    let mut x = [0.0; N];
    for r in (0..N).rev() {
        x[r] = (b[r] - (r + 1..N).map(|c| m[r][c] * x[c]).sum::<f64>()) / m[r][r];
    }
    Some(x)
}
