use super::*;
use crate::solver::map::{solve, MapOptions, MapWorkspace};
use crate::solver::testutil::{random_probes, Lcg};
use crate::solver::{Eta, PriorParams, PriorWorkspace};

#[test]
fn low_rank_relight_equals_the_sum_of_weighted_captures() {
    // 3 rows of 13 pixels: each row ends in a padded block.
    let (m, n, width, rows) = (80, 24, 13, 3);
    let pixels = width * rows;
    let mut rng = Lcg::new(31);
    let mut priors = Vec::new();
    let mut probes = Vec::new();
    for c in 0..CHANNELS {
        let s = random_probes(m, n, 6 + c, &mut rng);
        let params = PriorParams { max_rank: 10 + c, ..PriorParams::default() };
        priors.push(ChannelPrior::train(&s, m, n, &params, &mut PriorWorkspace::new(m, n)).unwrap());
        probes.push((0..m).map(|_| rng.uniform()).collect::<Vec<_>>());
    }
    // Frames in [0, 1], interleaved RGB.
    let frames: Vec<Vec<f32>> =
        (0..n).map(|_| (0..pixels * CHANNELS).map(|_| rng.uniform() as f32).collect()).collect();
    let basis = FactorBasis::new(&priors);
    let mut ws = basis.band_workspace(pixels);
    for (i, f) in frames.iter().enumerate() {
        ws.set_capture(i, f);
    }
    let mut b = vec![0i16; b_len(rows, width, basis.k)];
    let mut mean = vec![0.0f32; pixels * CHANNELS];
    basis.build_band(&mut ws, width, &mut b, &mut mean);

    let opts = MapOptions { eta: Eta::Relative(1e-3), ..MapOptions::default() };
    let sols: Vec<MapSolution> = (0..CHANNELS)
        .map(|c| solve(&priors[c], &probes[c], &opts, &mut MapWorkspace::new(&priors[c])).unwrap())
        .collect();
    let relighter = Relighter::new(&basis, &sols);
    let mut out = vec![0.0f32; pixels * CHANNELS];
    relighter.relight_band(&b, &mean, &mut out, width);
    // The portable loop and the dispatched one (AVX2 where the CPU has it, with integer
    // weights) agree within the bound.
    let mut portable = vec![0.0f32; pixels * CHANNELS];
    relight_rows(&relighter, &b, &mean, &mut portable, width);
    let bound = relighter.error_bound();
    for (i, (a, p)) in out.iter().zip(&portable).enumerate() {
        assert!(f64::from((a - p).abs()) <= bound[i % CHANNELS] + 1e-5 * (1.0 + f64::from(p.abs())), "{a} vs {p}");
    }
    // Split over two threads (1 row and 2 rows), the band is the same to the bit.
    let mut par = vec![0.0f32; pixels * CHANNELS];
    relighter.relight_band_par(&b, &mean, &mut par, width);
    assert_eq!(par, out);

    for c in 0..CHANNELS {
        let lambda = sols[c].lambda(&priors[c]);
        for p in 0..pixels {
            let direct: f64 = (0..n).map(|i| lambda[i] * f64::from(frames[i][p * CHANNELS + c])).sum();
            let got = f64::from(out[p * CHANNELS + c]);
            // Quantisation bound plus f32 rounding of n-term sums.
            let tol = bound[c] + 1e-5 * (1.0 + direct.abs());
            assert!((got - direct).abs() <= tol, "c{c} p{p}: {got} vs {direct} (tol {tol})");
        }
        assert!(bound[c] < 1e-3, "bound {}", bound[c]);
    }
}

#[test]
fn b_index_places_every_value_once() {
    for (k, width, rows) in [(1usize, 13usize, 2usize), (4, 8, 1), (7, 17, 3)] {
        let mut seen = vec![0u8; b_len(rows, width, k)];
        for row in 0..rows {
            for col in 0..blocks_per_row(width) * LANES {
                for c in 0..CHANNELS {
                    for j in 0..stored_rank(k) {
                        seen[b_index(row, col, width, c, j, k)] += 1;
                    }
                }
            }
        }
        assert!(seen.iter().all(|&s| s == 1), "k {k} width {width}");
        // A lane's pair of components sits side by side.
        assert_eq!(b_index(0, 3, width, 1, 3, k), b_index(0, 3, width, 1, 2, k) + 1);
    }
}

#[test]
fn block_dots_match_scalar_for_odd_ranks() {
    for k in [1usize, 5, 67] {
        let kp = stored_rank(k);
        let b: Vec<i16> = (0..block_len(k) as i32).map(|i| (i * 977 % 65535 - 32767) as i16).collect();
        let e: Vec<f32> = (0..CHANNELS * kp).map(|i| (i as f32 * 0.37).sin()).collect();
        let got = block_dots(&b, &e, kp);
        for c in 0..CHANNELS {
            for lane in 0..LANES {
                let want: f64 =
                    (0..kp).map(|j| f64::from(b[b_index(0, lane, LANES, c, j, k)]) * f64::from(e[c * kp + j])).sum();
                assert!((f64::from(got[c][lane]) - want).abs() < 1e-3 * want.abs().max(1.0), "k {k} c {c} lane {lane}");
            }
        }
    }
}

#[test]
fn round_i16_is_round_then_clamp_everywhere() {
    let reference = |v: f32| v.round().clamp(-32767.0, 32767.0) as i16;
    let mut values =
        vec![0.0, -0.0, 0.5, -0.5, 1.5, -2.5, 0.49999997, -0.49999997, 32766.5, 32767.0, 32767.5, 1e9, -1e9];
    values.extend([f32::INFINITY, f32::NEG_INFINITY, f32::MIN_POSITIVE, 8388607.5, 16777216.0]);
    // Every half between ±40000, the floats on each side of it, and a spread of others.
    for h in -80_000..80_000 {
        let v = h as f32 * 0.5;
        values.extend([v, f32::from_bits(v.to_bits() + 1), f32::from_bits(v.to_bits().saturating_sub(1))]);
    }
    let mut x = 0.1f32;
    for _ in 0..100_000 {
        x = (x * 1.618_034 + 0.37).fract();
        values.push((x - 0.5) * 80_000.0);
    }
    for v in values {
        assert_eq!(round_i16(v), reference(v), "{v:e}");
    }
    assert_eq!(round_i16(f32::NAN), 0);
}
