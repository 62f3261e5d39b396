//! Rendering the probe ball under distant radiance, and the shading integral it shares with the
//! scene renderer.
//!
//! For a direction set with radiance `L_k` (see [`super::directions`]) and visibility `V_k`:
//!
//! `L_o = Σ_k V_k L_k Δω [ρ_d/π max(n·d_k, 0) + F(n·v) lobe_{e'}(r, d_k)]`, `e' = eE/(e+E)`.
//!
//! The ball is seen orthographically along −Z (the grid's pixel (x, y) has the normal
//! `(u, w, √(1 − u² − w²))` with `u, w ∈ [−1, 1]`), and a ball has no cast shadows on itself.

use super::brdf::{reflect, Material, Vec3};
use super::directions::DirectionSet;
use super::geometry::BallView;
use super::in_mask;
use crate::base::{bands, PROBE_LEN, PROBE_RES};

/// Indices of the directions with any radiance, so that sparse lights cost little.
pub fn active(radiance: &[[f32; 3]]) -> Vec<usize> {
    (0..radiance.len()).filter(|&k| radiance[k].iter().any(|&x| x != 0.0)).collect()
}

/// Outgoing radiance at a point with unit normal `n` towards unit `v`.
pub fn shade(
    m: &Material,
    n: Vec3,
    v: Vec3,
    set: &DirectionSet,
    radiance: &[[f32; 3]],
    active: &[usize],
    mut visible: impl FnMut(usize) -> bool,
) -> [f64; 3] {
    let cos_v = n.dot(&v);
    if cos_v <= 0.0 {
        return [0.0; 3];
    }
    let r = reflect(v, n);
    let f = m.fresnel(cos_v);
    let lobe = Material { exponent: set.effective_exponent(m.exponent), ..*m };
    let has_spec = f.iter().any(|&x| x > 0.0);
    let cutoff = lobe.lobe_cutoff();
    let inv_pi = 1.0 / std::f64::consts::PI;
    let mut out = [0.0; 3];
    for &k in active {
        let d = set.dirs[k];
        let cos_l = n.dot(&d);
        if cos_l <= 0.0 || !visible(k) {
            continue;
        }
        let spec = if has_spec && r.dot(&d) > cutoff { lobe.lobe(r, d) } else { 0.0 };
        let l = radiance[k];
        for c in 0..3 {
            out[c] += f64::from(l[c]) * set.solid_angle * (m.diffuse[c] * inv_pi * cos_l + f[c] * spec);
        }
    }
    out
}

/// The probe grid (64 × 64 × 3, zero outside the mask) of a ball of material `m` filling the
/// grid, seen orthographically.
pub fn render_ball(m: &Material, set: &DirectionSet, radiance: &[[f32; 3]]) -> Vec<f32> {
    render_view(m, &BallView::orthographic(), set, radiance)
}

/// The probe grid of a ball of material `m` as `view` sees it: each cell is the weighted mean of
/// its samples, as the probe crop is an area average (samples off the ball count as black).
/// The grid's rows are independent: the two halves render on two threads
/// ([`bands::on_two_threads`]).
pub fn render_view(m: &Material, view: &BallView, set: &DirectionSet, radiance: &[[f32; 3]]) -> Vec<f32> {
    let act = active(radiance);
    let mut grid = vec![0.0f32; PROBE_LEN];
    let row_len = PROBE_RES * 3;
    let first = bands::first_half(PROBE_RES);
    let (top, bottom) = grid.split_at_mut(first * row_len);
    bands::on_two_threads(((0, top), (first, bottom)), |(y0, rows)| {
        for (dy, row) in rows.chunks_exact_mut(row_len).enumerate() {
            let y = y0 + dy;
            for x in 0..PROBE_RES {
                if !in_mask(x, y) {
                    continue;
                }
                let cell = y * PROBE_RES + x;
                let mut rgb = [0.0f64; 3];
                for (s, weight) in view.cell(cell) {
                    let Some(s) = s else { continue };
                    let o = shade(m, s.n, s.v, set, radiance, &act, |_| true);
                    for c in 0..3 {
                        rgb[c] += weight * o[c];
                    }
                }
                for c in 0..3 {
                    row[x * 3 + c] = rgb[c] as f32;
                }
            }
        }
    });
    grid
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::probe::brdf::Specular;

    #[test]
    fn white_furnace_gives_albedo_plus_fresnel() {
        // Uniform radiance 1 on a ball: diffuse gives ρ_d, the lobe gives F(n·v) (a mirror's).
        let set = DirectionSet::fibonacci(4096);
        let rad = vec![[1.0f32; 3]; set.len()];
        let m = Material { diffuse: [0.5, 0.3, 0.1], specular: Specular::None, exponent: 1.0 };
        let grid = render_ball(&m, &set, &rad);
        let centre = (32 * PROBE_RES + 32) * 3;
        for c in 0..3 {
            assert!((f64::from(grid[centre + c]) - m.diffuse[c]).abs() < 5e-3, "{}", grid[centre + c]);
        }
        let ball = render_ball(&Material { diffuse: [0.0; 3], ..Material::SNOOKER_BALL }, &set, &rad);
        // Near the centre n·v ≈ 1, so the reflectance is the Fresnel 0.04 of n = 1.5.
        assert!((f64::from(ball[centre]) - 0.04).abs() < 4e-3, "{}", ball[centre]);
    }

    #[test]
    fn a_light_behind_the_viewer_makes_a_highlight_at_the_centre() {
        let set = DirectionSet::fibonacci(4096);
        let rad = set.lobe_light(Vec3::z(), 200.0, [1.0; 3], 1.0);
        let grid = render_ball(&Material::SNOOKER_BALL, &set, &rad);
        let at = |x: usize, y: usize| grid[(y * PROBE_RES + x) * 3];
        assert!(at(32, 32) > 10.0 * at(50, 32), "centre {} vs side {}", at(32, 32), at(50, 32));
    }
}
