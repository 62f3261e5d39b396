//! Mosaic factors against RGB factors of the same raw session: the same λ relights the same
//! image, at odd sizes and every CFA order.

use super::*;
use crate::pipeline::relight::stream::relight_stream;
use crate::pipeline::relight::{ClipMode, RelightOptions, Trained};
use crate::pipeline::train::factor_pass;
use crate::sensor::profile::Cfa;
use crate::sensor::RawMosaic;
use crate::session::factors::{FactorMeta, FactorWriter};
use crate::session::manifest::Manifest;
use crate::session::packed_frame::Source;
use crate::session::CaptureMeta;
use crate::solver::factors::FactorBasis;
use crate::solver::map::{solve, MapOptions, MapWorkspace};
use crate::solver::testutil::{random_probes, Lcg};
use crate::solver::{ChannelPrior, Eta, MapSolution, PriorParams, PriorWorkspace};
use std::path::Path;

const N: usize = 14;

fn profile(cfa: Cfa) -> SensorProfile {
    SensorProfile { name: "t".into(), bits: 10, black_level: 64.0, white_level: 1000.0, cfa, colour_matrix: None }
}

/// A raw session of `N` captures, 43 × 35 with a 27 × 19 target box at (5, 4): a smooth scene
/// under a moving light, gains varying per capture; `clamps`: some codes at white and below black.
fn raw_session(dir: &Path, cfa: Cfa, clamps: bool, probes: &[f64], m: usize) -> Session {
    let (w, h) = (43u32, 35u32);
    let target = Rect { x: 5, y: 4, w: 27, h: 19 };
    let manifest = Manifest::for_camera(w, h, Rect { x: 33, y: 24, w: 8, h: 8 }, Some(target), "t".into());
    let mut s = Session::create(dir, manifest).unwrap();
    let mask = crate::probe::mask_indices();
    for i in 0..N {
        let t = i as f64 / N as f64;
        let codes = (0..w * h)
            .map(|p| {
                let (x, y) = (f64::from(p % w) / f64::from(w), f64::from(p / w) / f64::from(h));
                let d = (x - t).powi(2) + (y - 0.5 + 0.3 * t).powi(2);
                let v = 0.1 + 0.8 * (-4.0 * d).exp() * (1.0 + 0.2 * (9.0 * x + 5.0 * y).sin());
                let code = 64.0 + v * 800.0;
                let code = if clamps && d < 0.01 {
                    1023.0
                } else if clamps && x < 0.2 && y < 0.25 {
                    40.0
                } else {
                    code
                };
                code.round() as u16
            })
            .collect();
        let mosaic =
            RawMosaic { width: w, height: h, codes, profile: profile(cfa), gains: [1.5 + 0.05 * i as f64, 1.2] };
        let mut grid = vec![0.0f32; crate::base::PROBE_LEN];
        for (j, &g) in mask.iter().take(m).enumerate() {
            for c in 0..3 {
                grid[g * 3 + c] = probes[j * N + i] as f32;
            }
        }
        s.add_frame(Source::Bayer(&mosaic), &grid, CaptureMeta::default()).unwrap();
    }
    s
}

fn train_factors(s: &Session, priors: &[ChannelPrior], mosaic: bool) {
    let plan = if mosaic { plan(s).unwrap() } else { None };
    assert_eq!(plan.is_some(), mosaic, "a raw session of one sensor keeps mosaic factors");
    let basis = plan.as_ref().map_or_else(|| FactorBasis::new(priors), |m| FactorBasis::with_range(priors, m.range));
    let mut writer = FactorWriter::create(&s.dir).unwrap();
    let clip = factor_pass::run(s, &basis, &mut writer, 6, plan.as_ref().map(|m| (m.plane, m.cell()))).unwrap();
    let meta = FactorMeta {
        n: N,
        k: basis.k,
        ranks: priors.iter().map(ChannelPrior::rank).collect(),
        m: priors[0].m,
        region: s.manifest.region(),
        prior_crc: 0,
        b_crc: 0,
        mean_crc: 0,
        sigma1: priors.iter().map(|p| p.sigma[0]).collect(),
        energy: vec![1.0; 3],
        b_layout: String::new(),
        session_eta: Some(1e-3),
        loo_eta: None,
        eta_curve: Vec::new(),
        clip: Some(clip),
        rank_curve: Vec::new(),
        clip_eta: None,
        clip_curve: Vec::new(),
        mosaic: plan,
    };
    writer.commit(priors, meta).unwrap();
}

/// A relit region and its i16 bound per channel.
type Relit = (Vec<f32>, [f64; 3]);

fn relit(s: &Session, sols: &[MapSolution], clip_mode: ClipMode) -> Relit {
    let trained = Trained::load(s).unwrap();
    let opts = RelightOptions { clip_mode, ..RelightOptions::default() };
    let mut img = Vec::new();
    let streamed = relight_stream(s, &trained, &opts, sols, 5, |y, rows| {
        assert_eq!(y as usize * trained.meta.region.w as usize * 3, img.len(), "rows in order");
        img.extend_from_slice(rows);
        Ok(())
    })
    .unwrap();
    (img, streamed.error_bound)
}

/// The same raw session trained both ways on the same priors (the mosaic's first), and λ per
/// channel for one probe.
fn trained_pair(cfa: Cfa, clamps: bool) -> (tempfile::TempDir, Session, Session, Vec<MapSolution>) {
    let tmp = tempfile::tempdir().unwrap();
    let mut rng = Lcg::new(3);
    let m = 50;
    let data = random_probes(m, N, 5, &mut rng);
    let params = PriorParams { max_rank: 8, ..PriorParams::default() };
    let prior = ChannelPrior::train(&data, m, N, &params, &mut PriorWorkspace::new(m, N)).unwrap();
    let priors = vec![prior.clone(), prior.clone(), prior];
    let opts = MapOptions { eta: Eta::Relative(1e-3), ..MapOptions::default() };
    let sols: Vec<MapSolution> = (0..3)
        .map(|c| {
            let probe: Vec<f64> = (0..m).map(|j| data[j * N + c] * 0.6 + data[j * N + 5] * 0.4).collect();
            solve(&priors[c], &probe, &opts, &mut MapWorkspace::new(&priors[c])).unwrap()
        })
        .collect();
    let (a, b) = (tmp.path().join("mosaic"), tmp.path().join("rgb"));
    let (sa, sb) = (raw_session(&a, cfa, clamps, &data, m), raw_session(&b, cfa, clamps, &data, m));
    train_factors(&sa, &priors, true);
    train_factors(&sb, &priors, false);
    (tmp, sa, sb, sols)
}

/// The mosaic route's relit image, then the RGB route's, with the same λ.
fn both_routes(cfa: Cfa, clamps: bool, clip_mode: ClipMode) -> (Relit, Relit) {
    let (_tmp, sa, sb, sols) = trained_pair(cfa, clamps);
    (relit(&sa, &sols, clip_mode), relit(&sb, &sols, clip_mode))
}

/// The page's preview of mosaic factors (each channel the mean of its colour's samples over
/// whole CFA tiles) is the box-downsampled relight, up to what the demosaic's interpolation
/// moves within a block; at a block side of 1 it takes 2 (a tile), and a last block one pixel
/// wide or tall borrows the colours it lacks.
#[test]
fn the_preview_of_mosaic_factors_is_the_box_downsampled_relight() {
    use crate::pipeline::preview::Preview;
    let (_tmp, sa, _, sols) = trained_pair(Cfa::Bggr, false);
    let (full, _) = relit(&sa, &sols, ClipMode::Off);
    let trained = Trained::load(&sa).unwrap();
    assert_eq!(Preview::load(&sa, &trained, 1).unwrap().factor, 2);
    let preview = Preview::load(&sa, &trained, 4).unwrap();
    assert_eq!((preview.width, preview.height, preview.factor), (7, 5, 4));
    let img = preview.relight(&sols);
    let (w, h) = (27usize, 19usize);
    let mut worst = 0.0f32;
    for py in 0..5 {
        for px in 0..7 {
            for c in 0..3 {
                let (mut sum, mut count) = (0.0f32, 0);
                for y in py * 4..(py * 4 + 4).min(h) {
                    for x in px * 4..(px * 4 + 4).min(w) {
                        sum += full[(y * w + x) * 3 + c];
                        count += 1;
                    }
                }
                let want = sum / count as f32;
                let got = img.data[(py * 7 + px) * 3 + c];
                worst = worst.max((got - want).abs() / want.abs().max(0.05));
            }
        }
    }
    eprintln!("preview against the box-downsampled relight: up to {:.1} %", worst * 100.0);
    assert!(worst < 0.05, "{worst}");
}

#[test]
fn mosaic_factors_relight_as_the_demosaiced_captures_do_at_every_cfa_order() {
    for cfa in [Cfa::Rggb, Cfa::Bggr, Cfa::Grbg, Cfa::Gbrg] {
        let ((a, bound_a), (b, bound_b)) = both_routes(cfa, false, ClipMode::Off);
        assert_eq!(a.len(), 27 * 19 * 3);
        assert_eq!(a.len(), b.len());
        let mut worst = 0.0f64;
        for (i, (&x, &y)) in a.iter().zip(&b).enumerate() {
            let c = i % 3;
            let tol = bound_a[c] + bound_b[c] + 1e-5 * (1.0 + f64::from(y.abs()));
            let d = f64::from((x - y).abs());
            worst = worst.max(d / tol);
            assert!(d <= tol, "{cfa:?} value {i}: mosaic {x} vs rgb {y} (bound {tol})");
        }
        eprintln!("{cfa:?}: largest difference {worst:.3} of the i16 bound");
        assert!(a.iter().any(|&x| x > 0.05), "the relight is not black");
    }
}

/// Where a capture's code lies outside black..white, the camera's decode clamps it per capture
/// and the mosaic route once on the relit sum: the images differ there (the note says by how
/// much), and most values still agree.
#[test]
fn where_a_clamp_bites_the_two_routes_part() {
    let ((a, bound_a), (b, bound_b)) = both_routes(Cfa::Grbg, true, ClipMode::Off);
    let (mut agree, mut part, mut largest) = (0, 0, 0.0f32);
    for (i, (&x, &y)) in a.iter().zip(&b).enumerate() {
        let tol = bound_a[i % 3] + bound_b[i % 3] + 1e-5 * (1.0 + f64::from(y.abs()));
        if f64::from((x - y).abs()) <= tol {
            agree += 1;
        } else {
            part += 1;
            largest = largest.max((x - y).abs());
        }
    }
    eprintln!("clamps: {part} of {} values differ beyond the bound, by up to {largest:.4}", a.len());
    assert!(part > 0 && agree > part, "{part} differ, {agree} agree");
    // With the clip-aware pass the mosaic's clipped samples are relit from the others.
    let ((c, _), _) = both_routes(Cfa::Grbg, true, ClipMode::Censored);
    assert!(c.iter().all(|v| v.is_finite()));
    assert_ne!(c, a, "the clip-aware pass changed the clipped samples");
}

#[test]
fn the_plane_is_the_region_and_its_neighbours_where_stored() {
    let stored = Rect { x: 9, y: 4, w: 22, h: 12 };
    assert_eq!(grown_within(Rect { x: 10, y: 5, w: 20, h: 10 }, stored), stored);
    assert_eq!(grown_within(Rect { x: 9, y: 4, w: 5, h: 3 }, stored), Rect { x: 9, y: 4, w: 6, h: 4 });
    assert!(diagonal(None) && diagonal(Some([[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.5]])));
    assert!(!diagonal(Some([[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])));
}
