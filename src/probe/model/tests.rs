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
