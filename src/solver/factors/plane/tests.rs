use super::*;
use crate::solver::map::{solve, MapOptions, MapWorkspace};
use crate::solver::testutil::{random_probes, Lcg};
use crate::solver::{ChannelPrior, Eta, MapSolution, PriorParams, PriorWorkspace};

fn priors_and_solutions(m: usize, n: usize, rng: &mut Lcg) -> (Vec<ChannelPrior>, Vec<MapSolution>) {
    let mut priors = Vec::new();
    let mut sols = Vec::new();
    for c in 0..CHANNELS {
        let s = random_probes(m, n, 5 + c, rng);
        let params = PriorParams { max_rank: 7 + 2 * c, ..PriorParams::default() };
        let prior = ChannelPrior::train(&s, m, n, &params, &mut PriorWorkspace::new(m, n)).unwrap();
        let probe: Vec<f64> = (0..m).map(|_| rng.uniform()).collect();
        let opts = MapOptions { eta: Eta::Relative(1e-3), ..MapOptions::default() };
        sols.push(solve(&prior, &probe, &opts, &mut MapWorkspace::new(&prior)).unwrap());
        priors.push(prior);
    }
    (priors, sols)
}

/// The relit mosaic is `Σ_i λ_ci M_i[s]` at every sample (c its colour) within the i16 bound, for
/// odd widths (a short odd phase), every CFA cell, values outside [0, 1] within the range, and
/// the two-thread split the same to the bit.
#[test]
fn the_relit_mosaic_is_each_samples_colour_relit() {
    let (m, n) = (60, 20);
    let mut rng = Lcg::new(5);
    let (priors, sols) = priors_and_solutions(m, n, &mut rng);
    let cells: [Cell; 4] = [[[0, 1], [1, 2]], [[2, 1], [1, 0]], [[1, 0], [2, 1]], [[1, 2], [0, 1]]];
    for (width, rows) in [(1usize, 3usize), (13, 3), (18, 2), (35, 5)] {
        for &cell in &cells {
            let range = [(-0.05, 2.0), (-0.05, 1.0), (-0.05, 1.6)];
            let basis = FactorBasis::with_range(&priors, range);
            let mut ws = PlaneWorkspace::new(&basis, rows, width, cell);
            let frames: Vec<Vec<f32>> = (0..n)
                .map(|_| {
                    (0..rows * width)
                        .map(|s| {
                            let (lo, hi) = range[cell[(s / width) & 1][(s % width) & 1]];
                            (lo + (hi - lo) * rng.uniform()) as f32
                        })
                        .collect()
                })
                .collect();
            for (i, f) in frames.iter().enumerate() {
                ws.set_capture(i, f);
                for (s, &v) in f.iter().enumerate() {
                    assert_eq!(ws.value(i, s), v);
                }
            }
            let mut b = vec![0i16; b_len(rows, width, basis.k)];
            let mut mean = vec![0.0f32; rows * width];
            basis.build_plane_band(&mut ws, &mut b, &mut mean);
            let relighter = Relighter::new(&basis, &sols);
            let mut out = vec![0.0f32; rows * width];
            relighter.relight_plane(&b, &mean, &mut out, width, cell);
            let mut par = vec![0.0f32; rows * width];
            relighter.relight_plane_par(&b, &mean, &mut par, width, cell);
            assert_eq!(par, out, "width {width}");
            let bound = relighter.error_bound();
            let lambdas: Vec<Vec<f64>> = sols.iter().zip(&priors).map(|(s, p)| s.lambda(p)).collect();
            for s in 0..rows * width {
                let c = ws.colour(s);
                let direct: f64 = (0..n).map(|i| lambdas[c][i] * f64::from(frames[i][s])).sum();
                let tol = bound[c] + 2e-5 * (1.0 + direct.abs());
                let got = f64::from(out[s]);
                assert!((got - direct).abs() <= tol, "width {width} cell {cell:?} s {s}: {got} vs {direct}");
                assert!(
                    (f64::from(mean[s]) - (0..n).map(|i| f64::from(frames[i][s])).sum::<f64>() / n as f64).abs() < 1e-5
                );
            }
        }
    }
}

#[test]
fn plane_b_index_places_every_value_once_and_a_block_is_one_colour() {
    for (k, width, rows) in [(1usize, 1usize, 2usize), (4, 16, 1), (7, 17, 3), (6, 35, 2)] {
        let mut seen = vec![0u8; b_len(rows, width, k)];
        for row in 0..rows {
            for col in 0..width {
                for j in 0..stored_rank(k) {
                    seen[b_index(row, col, width, j, k)] += 1;
                }
                // Same phase (column parity) and row: the same block or the next ones.
                let block = b_index(row, col, width, 0, k) / block_len(k);
                if col >= 2 {
                    let before = b_index(row, col - 2, width, 0, k) / block_len(k);
                    assert!(block == before || block == before + 1);
                }
            }
        }
        // Every stored value but the phases' padding is reached once, none twice.
        assert!(seen.iter().all(|&s| s <= 1), "k {k} width {width}");
        let padding = rows * (blocks_per_row(width) * LANES - width) * stored_rank(k);
        assert_eq!(seen.iter().filter(|&&s| s == 0).count(), padding, "k {k} width {width}");
        assert_eq!(b_index(0, 3, width.max(4), 3, k), b_index(0, 3, width.max(4), 2, k) + 1);
    }
}

#[test]
fn the_scales_of_a_range_bound_every_value_it_holds() {
    let mut rng = Lcg::new(9);
    let (priors, _) = priors_and_solutions(40, 12, &mut rng);
    let unit = FactorBasis::new(&priors);
    let same = FactorBasis::with_range(&priors, [(0.0, 1.0); CHANNELS]);
    assert_eq!(unit, same);
    let wide = FactorBasis::with_range(&priors, [(-0.5, 2.0); CHANNELS]);
    for c in 0..CHANNELS {
        for j in 0..priors[c].rank() {
            assert!(wide.scales[c][j] >= 2.0 * unit.scales[c][j] * 0.999_999);
            assert!(wide.scales[c][j] <= 2.5 * unit.scales[c][j] * 1.000_001);
        }
    }
}
