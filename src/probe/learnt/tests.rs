use super::*;

/// A rough ball with a stain: `S_pc = κ ρ_pc max(n·l, 0)^0.8 / π`, which no Lambertian
/// ball renders, at the given lights.
fn rough(normals: &[Vec3], cells: &[usize], lights: &[Vec3], gains: &[f64]) -> Vec<Vec<f32>> {
    lights
        .iter()
        .zip(gains)
        .map(|(l, k)| {
            let mut g = vec![0.0f32; crate::base::PROBE_LEN];
            for (p, (&cell, n)) in cells.iter().zip(normals).enumerate() {
                let stain = if p % 97 < 9 { 0.6 } else { 1.0 };
                let shade = n.dot(&l.normalize()).max(0.0).powf(0.8) / std::f64::consts::PI;
                for c in 0..3 {
                    g[cell * 3 + c] = (k * stain * [0.9, 0.8, 0.7][c] * shade) as f32;
                }
            }
            g
        })
        .collect()
}

fn dome(n: usize) -> Vec<Vec3> {
    crate::synth::rig::dome_directions(n)
}

#[test]
fn hats_are_a_partition_of_unity_on_the_curve() {
    for i in 0..200 {
        let x = X0 + 1e-9 + i as f64 * (1.0 - X0) / 200.0;
        let h = hats(x).unwrap();
        assert!((h[0].1 + h[1].1 - 1.0).abs() < 1e-12 && h[1].0 == h[0].0 + 1 && h[1].0 < KNOTS);
        // The knots' own x reproduce x: the hats interpolate a linear function exactly.
        let back: f64 = h.iter().map(|&(m, w)| w * knot(m)).sum();
        assert!((back - x).abs() < 1e-9);
    }
    assert!(hats(X0 - 0.1).is_none());
}

#[test]
fn a_rough_stained_ball_is_learnt_and_rendered_at_a_light_it_was_not_fitted_at() {
    let view = BallView::orthographic();
    let cells = cells_of(&view);
    let normals = cell_normals(&view, &cells);
    let lights = dome(16);
    let gains: Vec<f64> = (0..16).map(|i| 0.8 + 0.03 * i as f64).collect();
    let grids = rough(&normals, &cells, &lights, &gains);
    let refs: Vec<&[f32]> = grids.iter().map(Vec::as_slice).collect();
    let fit: Vec<Light> = lights.iter().map(|&d| Light { direction: d, colour: [1.0; 3] }).collect();
    let (ball, _) = LearntBall::fit(&view, &cells, &refs, &fit, false).unwrap();
    assert!(ball.misfit < 5e-4, "misfit {}", ball.misfit);
    // A new light, rendered: within 3 % of the truth after one gain (the fit's scale is its own).
    let new = Vec3::new(0.35, 0.25, 0.9).normalize();
    let truth = &rough(&normals, &cells, &[new], &[1.0])[0];
    let set = DirectionSet::fibonacci(4096);
    let got = ball.render(&set, &set.disc_light(new, 0.0, [1.0; 3], 1.0));
    let rel = |a: &[f32]| {
        let (mut ab, mut aa, mut bb) = (0.0, 0.0, 0.0);
        for &cell in &cells {
            for c in 0..3 {
                let (x, y) = (f64::from(a[cell * 3 + c]), f64::from(truth[cell * 3 + c]));
                ab += x * y;
                aa += x * x;
                bb += y * y;
            }
        }
        ((bb - ab * ab / aa) / bb).sqrt()
    };
    let learnt = rel(&got);
    assert!(learnt < 0.03, "learnt ball misses {learnt}");
    // A Lambertian ball of uniform albedo misses this ball's shading and stain by far more.
    let mut lambert = vec![0.0f32; crate::base::PROBE_LEN];
    for (&cell, n) in cells.iter().zip(&normals) {
        for c in 0..3 {
            lambert[cell * 3 + c] = n.dot(&new).max(0.0) as f32;
        }
    }
    let model = rel(&lambert);
    assert!(model > 3.0 * learnt && model > 0.08, "Lambert {model} against learnt {learnt}");
}

#[test]
fn a_lights_direction_is_found_again_on_the_learnt_ball() {
    let view = BallView::orthographic();
    let cells = cells_of(&view);
    let normals = cell_normals(&view, &cells);
    let lights = dome(16);
    let grids = rough(&normals, &cells, &lights, &[1.0; 16]);
    let refs: Vec<&[f32]> = grids.iter().map(Vec::as_slice).collect();
    // Fitted from lights 6° off their truth, with refinement: the directions come back.
    let tilt = |d: Vec3| (d + Vec3::new(0.1, -0.05, 0.0)).normalize();
    let fit: Vec<Light> = lights.iter().map(|&d| Light { direction: tilt(d), colour: [1.0; 3] }).collect();
    let (ball, dirs) = LearntBall::fit(&view, &cells, &refs, &fit, true).unwrap();
    for (d, l) in dirs.iter().zip(&lights) {
        let deg = d.dot(l).clamp(-1.0, 1.0).acos().to_degrees();
        assert!(deg < 1.0, "{deg}° off");
    }
    let unrefined = lights.iter().map(|&l| tilt(l).dot(&l).acos().to_degrees()).fold(0.0, f64::max);
    assert!(unrefined > 4.0);
    // And a probe's own light from a start 8° off.
    let start = (lights[3] + Vec3::new(0.0, 0.14, 0.0)).normalize();
    let got = ball.light_of(&grids[3], start);
    assert!(got.dot(&lights[3]).acos().to_degrees() < 1.0);
}
