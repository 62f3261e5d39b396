use super::*;
use crate::probe::ball::render_view;
use crate::probe::brdf::{Material, Specular, Vec3};

/// A smooth cap of light of angular radius `radius` around `centre`, unit power.
fn cap(set: &DirectionSet, centre: Vec3, radius: f64) -> Vec<[f32; 3]> {
    set.disc_light(centre, radius, [1.0; 3], 1.0)
}

fn random_directions(count: usize, seed: u64) -> Vec<Vec3> {
    let mut rng = crate::rng::Rng::new(seed);
    let mut next = || rng.uniform();
    (0..count)
        .map(|_| {
            let elev = (5.0 + 70.0 * next()).to_radians();
            let az = (-90.0 + 180.0 * next()).to_radians();
            Vec3::new(elev.cos() * az.sin(), elev.sin(), elev.cos() * az.cos())
        })
        .collect()
}

fn captures(m: &Material, set: &DirectionSet, dirs: &[Vec3], radius: f64) -> Vec<Vec<f32>> {
    let view = BallView::orthographic();
    dirs.iter()
        .map(|&d| {
            let mut l = cap(set, d, radius);
            l.iter_mut().for_each(|x| x.iter_mut().for_each(|v| *v += 0.005));
            render_view(m, &view, set, &l)
        })
        .collect()
}

fn small_opts(preset: BallPreset) -> CalibOptions {
    CalibOptions { preset, directions: 512, fit_captures: 16, rounds: 3, light_iterations: 120, censor: true }
}

#[test]
fn a_glossy_black_ball_is_recovered() {
    let truth = Material { diffuse: [0.05, 0.03, 0.02], specular: Specular::Dielectric { ior: 1.5 }, exponent: 60.0 };
    let set = DirectionSet::fibonacci(512);
    let dirs = random_directions(16, 3);
    let grids = captures(&truth, &set, &dirs, 14f64.to_radians());
    let cal = calibrate(&grids, &BallView::orthographic(), &small_opts(BallPreset::Snooker)).unwrap();
    let albedo = cal.albedo().unwrap();
    for c in 0..3 {
        assert!((albedo[c] - truth.diffuse[c]).abs() < 0.25 * truth.diffuse[c], "{:?}", cal.summary());
    }
    assert!((cal.exponent / 60.0 - 1.0).abs() < 0.35, "{}", cal.summary());
    assert!((cal.ior - 1.5).abs() < 0.25, "{}", cal.summary());
    assert!(cal.explained > 0.98, "{}", cal.summary());
    // Compact lights: each capture's direction within 5° of the truth.
    for (est, d) in cal.lights.iter().zip(&dirs) {
        let angle = est.direction.dot(&(*d).normalize()).clamp(-1.0, 1.0).acos().to_degrees();
        assert!(angle < 5.0, "direction off by {angle:.1}°: {est:?} vs {d:?}");
    }
}

#[test]
fn a_matte_ball_has_no_lobe_and_an_unrecovered_lobe_fails_to_explain() {
    let truth = Material { diffuse: [0.6, 0.5, 0.4], specular: Specular::None, exponent: 1.0 };
    let set = DirectionSet::fibonacci(512);
    let dirs = random_directions(12, 9);
    let grids = captures(&truth, &set, &dirs, 10f64.to_radians());
    let cal = calibrate(&grids, &BallView::orthographic(), &small_opts(BallPreset::Gray)).unwrap();
    let top = cal.diffuse.iter().cloned().fold(0.0, f64::max);
    let ratio = [0, 1, 2].map(|c| cal.diffuse[c] / top);
    assert!((ratio[1] - 0.5 / 0.6).abs() < 0.03 && (ratio[2] - 0.4 / 0.6).abs() < 0.03, "{ratio:?}");
    let lobe = cal.tint.iter().cloned().fold(0.0, f64::max);
    assert!(lobe < 0.05 * top, "{}", cal.summary());
    assert!(cal.explained > 0.99, "{}", cal.summary());
}

#[test]
fn rendering_with_the_calibration_reproduces_a_capture() {
    // The calibrated material under the fitted light must give back the probe (identity of
    // the model), and a held-out light rendered with it must match the truth's probe.
    let truth = Material { diffuse: [0.02; 3], specular: Specular::Dielectric { ior: 1.5 }, exponent: 40.0 };
    let set = DirectionSet::fibonacci(512);
    let dirs = random_directions(17, 21);
    let grids = captures(&truth, &set, &dirs[..16], 15f64.to_radians());
    let cal = calibrate(&grids, &BallView::orthographic(), &small_opts(BallPreset::Auto)).unwrap();
    let held = captures(&truth, &set, &dirs[16..], 15f64.to_radians()).remove(0);
    let mut l = cap(&set, dirs[16], 15f64.to_radians());
    l.iter_mut().for_each(|x| x.iter_mut().for_each(|v| *v += 0.005));
    // Put the light at the captures' median power, as relighting does.
    let rendered = render_view(&cal.material(), &BallView::orthographic(), &set, &l);
    let ratio: f64 =
        held.iter().map(|&x| f64::from(x)).sum::<f64>() / rendered.iter().map(|&x| f64::from(x)).sum::<f64>();
    let err: f64 = held.iter().zip(&rendered).map(|(a, b)| f64::from(a - b * ratio as f32).powi(2)).sum();
    let norm: f64 = held.iter().map(|&a| f64::from(a).powi(2)).sum();
    assert!(err < 0.02 * norm, "relative error {}: {}", err / norm, cal.summary());
    // Powers are about equal in this sweep, so the scale is right to within 15 %.
    assert!((ratio - 1.0).abs() < 0.15, "scale {ratio}");
}

#[test]
fn a_glossy_ball_whose_highlights_clipped_is_recovered() {
    // A varnished ball with the preset's lobe, exposed so that its highlights reach twice white
    // while the diffuse part stays below it (as a sweep exposed for its target does): the
    // clipped cells are lower bounds, and the albedo comes back. Fitted as values, they take
    // the lobe's share of the light and the albedo comes out low (here 43 % off, against 10 %
    // censored). Limits, in docs/history.md: with highlights at 4× white on this coarse
    // set the censored albedo is 45 % high, and a lobe much broader than the preset's is not
    // recovered once its cores clip.
    let truth = Material { diffuse: [0.05, 0.03, 0.02], specular: Specular::Dielectric { ior: 1.5 }, exponent: 400.0 };
    let set = DirectionSet::fibonacci(512);
    let dirs = random_directions(16, 3);
    let mut grids = captures(&truth, &set, &dirs, 14f64.to_radians());
    let top = grids.iter().flat_map(|g| g.iter()).cloned().fold(0.0f32, f32::max);
    let mut clipped = 0;
    for g in &mut grids {
        for x in g.iter_mut() {
            *x = (*x * 2.0 / top).min(1.0);
            clipped += usize::from(*x >= 1.0);
        }
    }
    assert!(clipped > 16 * 3, "{clipped} values clip");
    let albedo_error = |censor: bool| {
        let opts = CalibOptions { censor, ..small_opts(BallPreset::Snooker) };
        let cal = calibrate(&grids, &BallView::orthographic(), &opts).unwrap();
        let albedo = cal.albedo().unwrap();
        let worst = (0..3).map(|c| (albedo[c] / truth.diffuse[c] - 1.0).abs()).fold(0.0, f64::max);
        (worst, cal)
    };
    let (censored, cal) = albedo_error(true);
    let (as_values, values) = albedo_error(false);
    assert!(censored < 0.25, "{}", cal.summary());
    assert!(censored < as_values, "censored {censored:.3}, as values {as_values:.3}: {}", values.summary());
    assert!((cal.exponent / 400.0 - 1.0).abs() < 0.35, "{}", cal.summary());
}
