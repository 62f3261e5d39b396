use super::*;
use crate::probe::ball::render_view;
use crate::probe::brdf::{Material, Specular};

/// The model of a dielectric ball of material `m` (lobe weight 1) as `view` sees it.
fn model_of(m: &Material, view: &BallView, set: &DirectionSet) -> (Vec<usize>, BallModel) {
    let cells = fit_cells(view);
    let px = Pixels::new(view, &cells);
    let (d, g) = (diffuse_matrix(&px, set), lobe_matrix(&px, set, m.exponent, 1.5));
    (cells.clone(), BallModel::from_parts(cells, set.clone(), d, g, m.diffuse, [1.0; 3]))
}

/// The model renders what the scene renderer renders (same material, same view), and a
/// fit through it gives the probe back.
#[test]
fn the_model_renders_as_the_ball_renderer_and_fits_its_probes() {
    let view = BallView::orthographic();
    let set = DirectionSet::fibonacci(512);
    let m = Material { diffuse: [0.3, 0.2, 0.1], specular: Specular::Dielectric { ior: 1.5 }, exponent: 30.0 };
    let (cells, model) = model_of(&m, &view, &set);
    let l = set.disc_light(Vec3::new(0.3, 0.6, 0.7), 25f64.to_radians(), [1.0, 0.8, 0.6], 1.0);
    let ours = model.render(&l);
    let theirs = render_view(&m, &view, &set, &l);
    for c in 0..3 {
        let (mut e, mut n) = (0.0, 0.0);
        for (p, &cell) in cells.iter().enumerate() {
            e += (ours[c][p] - f64::from(theirs[cell * 3 + c])).powi(2);
            n += f64::from(theirs[cell * 3 + c]).powi(2);
        }
        assert!(e < 1e-3 * n, "channel {c}: relative error {}", (e / n).sqrt());
    }
    let fit = model.fit(&[theirs.as_slice()], 300);
    let back = fit.probe(&model, 0, 1);
    let (mut e, mut n) = (0.0, 0.0);
    for (p, &cell) in cells.iter().enumerate() {
        e += (back[p] - f64::from(theirs[cell * 3 + 1])).powi(2);
        n += f64::from(theirs[cell * 3 + 1]).powi(2);
    }
    assert!(e < 1e-3 * n, "refit misses {}", (e / n).sqrt());
}

/// A light fitted through probes whose highlight clipped gives the highlight back above
/// white when the clipped cells are lower bounds; fitted as values, the highlight is cut
/// flat and the light spread to match.
#[test]
fn a_fit_through_clipped_probes_takes_white_as_a_lower_bound() {
    let view = BallView::orthographic();
    let set = DirectionSet::fibonacci(512);
    let m = Material { diffuse: [0.1; 3], specular: Specular::Dielectric { ior: 1.5 }, exponent: 30.0 };
    let (cells, model) = model_of(&m, &view, &set);
    let l = set.disc_light(Vec3::new(-0.2, 0.5, 0.8), 12f64.to_radians(), [1.0; 3], 1.0);
    let mut truth = render_view(&m, &view, &set, &l);
    let top = truth.iter().cloned().fold(0.0f32, f32::max);
    truth.iter_mut().for_each(|x| *x *= 4.0 / top);
    let clipped: Vec<f32> = truth.iter().map(|x| x.min(1.0)).collect();
    let at_white: Vec<usize> = (0..cells.len()).filter(|&p| clipped[cells[p] * 3 + 1] >= 1.0).collect();
    assert!(at_white.len() >= 4, "{} cells clip", at_white.len());
    // Error of the fitted probe against the unclipped truth, relative to the truth.
    let error = |censor: bool| {
        let mut data = Data::new(&[clipped.as_slice()], &cells, censor);
        assert_eq!(data.censored() > 0, censor);
        let fit = model.fit_data(&mut data, 400);
        let back = fit.probe(&model, 0, 1);
        let (mut e, mut n) = (0.0, 0.0);
        for (p, &cell) in cells.iter().enumerate() {
            e += (back[p] - f64::from(truth[cell * 3 + 1])).powi(2);
            n += f64::from(truth[cell * 3 + 1]).powi(2);
        }
        let peak = at_white.iter().map(|&p| back[p]).fold(0.0, f64::max);
        ((e / n).sqrt(), peak)
    };
    let (censored, censored_peak) = error(true);
    let (as_values, values_peak) = error(false);
    assert!(censored_peak > 2.0, "the highlight comes back to {censored_peak:.2} (truth 4)");
    assert!(values_peak < 1.5, "fitted as values the highlight stays near white: {values_peak:.2}");
    assert!(censored < 0.5 * as_values, "relative error {censored:.3} censored, {as_values:.3} as values");
}

/// The lobe matrix scans only the band of directions a lobe can reach: the same matrix, to the
/// last bit, as the scan of every direction (a set out of order is scanned whole), for a sharp
/// lobe and a wide one.
#[test]
fn the_lobe_matrix_of_the_band_is_the_full_scans() {
    let view = BallView::orthographic();
    let cells = fit_cells(&view);
    let px = Pixels::new(&view, &cells);
    let set = DirectionSet::fibonacci(1024);
    // The same directions out of order: k ↦ (k · 389) mod 1024 (389 is prime to 1024).
    let order: Vec<usize> = (0..set.len()).map(|k| k * 389 % set.len()).collect();
    let mut shuffled = set.clone();
    shuffled.dirs = order.iter().map(|&k| set.dirs[k]).collect();
    for (exponent, ior) in [(400.0, 1.5), (20.0, 1.33), (1.0, 2.0)] {
        let banded = lobe_matrix(&px, &set, exponent, ior);
        let full = lobe_matrix(&px, &shuffled, exponent, ior);
        let mut reached = 0;
        for p in 0..cells.len() {
            for (j, &k) in order.iter().enumerate() {
                assert_eq!(banded[(p, k)].to_bits(), full[(p, j)].to_bits(), "exponent {exponent}: cell {p} dir {k}");
                reached += usize::from(banded[(p, k)] != 0.0);
            }
        }
        assert!(reached > cells.len(), "exponent {exponent}: the lobe reaches some directions");
    }
}

/// A ball 300 pixels across: its cells' samples are merged to at most four each, every cell
/// keeps its weight, and `D` and `G` move by little against the unmerged samples'.
#[test]
fn a_large_balls_samples_merge_and_its_matrices_barely_move() {
    use crate::probe::geometry::{CameraModel, Circle};
    let camera = CameraModel { width: 400, height: 400, focal_px: None };
    let view = BallView::new(&Circle { cx: 200.0, cy: 200.0, r: 150.0 }, &camera);
    let cells = fit_cells(&view);
    let merged = Pixels::new(&view, &cells);
    let full = Pixels {
        samples: cells.iter().map(|&c| view.cell(c).filter_map(|(s, w)| s.map(|s| (s.n, s.v, w))).collect()).collect(),
    };
    assert!(full.samples.iter().all(|s| s.len() > MERGE_ABOVE), "every cell of this ball is merged");
    for (m, f) in merged.samples.iter().zip(&full.samples) {
        assert!(m.len() <= MERGED * MERGED);
        let (wm, wf) = (m.iter().map(|s| s.2).sum::<f64>(), f.iter().map(|s| s.2).sum::<f64>());
        assert!((wm - wf).abs() < 1e-12, "the cell's weight is kept: {wm} against {wf}");
        assert!(m.iter().all(|(n, v, _)| (n.norm() - 1.0).abs() < 1e-12 && (v.norm() - 1.0).abs() < 1e-12));
    }
    let set = DirectionSet::fibonacci(1024);
    let relative = |a: &Mat<f32>, b: &Mat<f32>| {
        let (mut e, mut n) = (0.0f64, 0.0f64);
        for j in 0..a.ncols() {
            for i in 0..a.nrows() {
                e += f64::from(a[(i, j)] - b[(i, j)]).powi(2);
                n += f64::from(b[(i, j)]).powi(2);
            }
        }
        (e / n).sqrt()
    };
    let d = relative(&diffuse_matrix(&merged, &set), &diffuse_matrix(&full, &set));
    let g = relative(&lobe_matrix(&merged, &set, 400.0, 1.5), &lobe_matrix(&full, &set, 400.0, 1.5));
    // Measured: D by 1.9e-4, G (exponent 400) by 8.6e-3 of its norm.
    assert!(d < 1e-3 && g < 2e-2, "D moves by {d:.1e}, G by {g:.1e}");
}
