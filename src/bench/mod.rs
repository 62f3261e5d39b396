//! `probelight bench`: speed and memory figures, measured on the machine it runs on.
//!
//! Nothing here asserts a time; it reports medians of repeated runs. Inputs are synthetic but
//! shaped like real ones: probe vectors are positive mixtures of smooth-spectrum patterns plus
//! sensor-level noise (singular values spanning several decades), factors are random i16.

pub mod capture;
pub mod clip;

use crate::probe::mask_indices;
use crate::solver::factors::{b_len, FactorBasis, Relighter, CHANNELS};
use crate::solver::map::{self, MapOptions, MapWorkspace};
use crate::solver::{ChannelPrior, Eta, MapSolution, PcaMethod, PriorParams, PriorWorkspace};
use std::time::Instant;

/// A tiny deterministic generator (SplitMix64).
/// n probe vectors of length m per channel (column-major), values in [0, 1].
pub fn probe_data(m: usize, n: usize, seed: u64) -> Vec<f64> {
    let mut rng = crate::rng::Rng::new(seed);
    let patterns: Vec<Vec<f64>> = (0..40).map(|_| (0..m).map(|_| rng.uniform()).collect()).collect();
    let mut s = vec![0.0; m * n];
    for i in 0..n {
        for (q, p) in patterns.iter().enumerate() {
            let w = rng.uniform() / (1.0 + q as f64).powi(2) / 3.0;
            for r in 0..m {
                s[i * m + r] += w * p[r];
            }
        }
        for r in 0..m {
            s[i * m + r] += 2e-4 * (rng.uniform() - 0.5);
        }
    }
    s
}

/// Median of `reps` timings of `f`, in seconds.
pub fn median_seconds(reps: usize, f: impl FnMut()) -> f64 {
    let t = sorted_seconds(reps, f);
    t[t.len() / 2]
}

/// The times of `reps` runs of `f` (at least one), shortest first.
pub fn sorted_seconds(reps: usize, mut f: impl FnMut()) -> Vec<f64> {
    let mut t: Vec<f64> = (0..reps.max(1))
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t
}

/// Trains the three channel priors in parallel (as `train` does) and returns them.
pub fn train_three(data: &[f64], m: usize, n: usize, method: PcaMethod, rank: usize) -> Vec<ChannelPrior> {
    let params = PriorParams { method, max_rank: rank, ..PriorParams::default() };
    std::thread::scope(|s| {
        let h: Vec<_> = (0..CHANNELS)
            .map(|_| {
                s.spawn(|| {
                    ChannelPrior::train(data, m, n, &params, &mut PriorWorkspace::new(m, n)).expect("bench data trains")
                })
            })
            .collect();
        h.into_iter().map(|h| h.join().expect("bench thread")).collect()
    })
}

/// Read bandwidth in bytes/s over `buf` with `threads` threads (best of `REPS`).
pub fn read_bandwidth(buf: &[u64], threads: usize) -> f64 {
    let chunk = buf.len().div_ceil(threads);
    let t = sorted_seconds(REPS, || {
        let total: u64 = std::thread::scope(|s| {
            let h: Vec<_> =
                buf.chunks(chunk).map(|c| s.spawn(move || c.iter().fold(0u64, |a, &x| a.wrapping_add(x)))).collect();
            h.into_iter().map(|h| h.join().expect("bandwidth thread")).fold(0, u64::wrapping_add)
        });
        std::hint::black_box(total);
    });
    (buf.len() * 8) as f64 / t[0]
}

/// Runs of the bandwidth and relight figures: both are reported at their best, so that they are
/// compared alike (the relight's median is printed too).
const REPS: usize = 5;

/// Relights a `width × height` image from random rank-`k` factors with two threads, as
/// `relight` does. Returns (best seconds, median seconds, bytes of factors read).
pub fn relight_in_memory(
    width: usize,
    height: usize,
    k: usize,
    priors: &[ChannelPrior],
    sols: &[MapSolution],
) -> (f64, f64, usize) {
    let basis = FactorBasis::new(priors);
    assert_eq!(basis.k, k, "priors must have rank k");
    let relighter = Relighter::new(&basis, sols);
    let mut rng = crate::rng::Rng::new(9);
    let b: Vec<i16> = (0..b_len(height, width, k)).map(|_| ((rng.uniform() - 0.5) * 20000.0) as i16).collect();
    let mean: Vec<f32> = (0..width * height * CHANNELS).map(|_| rng.uniform() as f32).collect();
    let mut out = vec![0.0f32; width * height * CHANNELS];
    let t = sorted_seconds(REPS, || {
        relighter.relight_band_par(&b, &mean, &mut out, width);
    });
    std::hint::black_box(&out);
    (t[0], t[t.len() / 2], b.len() * 2 + mean.len() * 4)
}

/// Relights a `width × height` raw frame from random rank-`k` mosaic factors with two threads
/// as `relight` does, 32 rows a band: the relit mosaic, then its demosaic to RGB. Returns (best
/// seconds, median seconds, best seconds of the relit mosaic alone, bytes of factors read).
pub fn relight_mosaic_in_memory(
    width: usize,
    height: usize,
    k: usize,
    priors: &[ChannelPrior],
    sols: &[MapSolution],
) -> (f64, f64, f64, usize) {
    use crate::pipeline::relight::mosaic::Demosaic;
    use crate::session::factors::MosaicFactors;
    use crate::solver::factors::plane;
    let basis = FactorBasis::new(priors);
    assert_eq!(basis.k, k, "priors must have rank k");
    let relighter = Relighter::new(&basis, sols);
    let mut rng = crate::rng::Rng::new(9);
    let b: Vec<i16> = (0..plane::b_len(height, width, k)).map(|_| ((rng.uniform() - 0.5) * 20000.0) as i16).collect();
    let mean: Vec<f32> = (0..width * height).map(|_| rng.uniform() as f32).collect();
    let frame = crate::base::Rect { x: 0, y: 0, w: width as u32, h: height as u32 };
    let mosaic = MosaicFactors {
        plane: frame,
        cfa: crate::sensor::profile::Cfa::Rggb,
        colour_matrix: None,
        range: [(0.0, 1.0); CHANNELS],
    };
    let cell = mosaic.cell();
    let mut out = vec![0.0f32; width * 32];
    let bands = |demosaic: bool, out: &mut Vec<f32>| {
        let mut d = Demosaic::new(&mosaic, frame);
        let mut y = 0;
        while y < height {
            let rows = 32.min(height - y);
            let o = &mut out[..rows * width];
            let (bb, mb) =
                (&b[plane::b_len(y, width, k)..plane::b_len(y + rows, width, k)], &mean[y * width..(y + rows) * width]);
            relighter.relight_plane_par(bb, mb, o, width, plane::shifted(cell, y));
            if demosaic {
                d.push(o, &mut |_, rgb| {
                    std::hint::black_box(rgb);
                    Ok(())
                })
                .expect("the sink takes every row");
            }
            y += rows;
        }
    };
    let t = sorted_seconds(REPS, || bands(true, &mut out));
    let alone = sorted_seconds(REPS, || bands(false, &mut out));
    std::hint::black_box(&out);
    (t[0], t[t.len() / 2], alone[0], b.len() * 2 + mean.len() * 4)
}

/// A line of the report.
pub struct Figure {
    pub what: String,
    pub value: String,
}

/// Runs the in-memory benchmarks (prior, coefficients, relight, bandwidth).
pub fn run_compute(mut report: impl FnMut(Figure)) {
    let m = mask_indices().len();
    let mut fig = |what: String, value: String| report(Figure { what, value });
    for n in [272usize, 1000] {
        let data = probe_data(m, n, n as u64);
        let reps = if n > 500 { 3 } else { 7 };
        let gram = median_seconds(reps, || {
            std::hint::black_box(train_three(&data, m, n, PcaMethod::Gram, 64));
        });
        fig(format!("probe prior, m = {m}, n = {n}, 3 channels, Gram + eigen (f64)"), format!("{:.1} ms", gram * 1e3));
        if n <= 272 {
            let svd = median_seconds(3, || {
                std::hint::black_box(train_three(&data, m, n, PcaMethod::Svd, 64));
            });
            fig(format!("probe prior, m = {m}, n = {n}, 3 channels, thin SVD (f64)"), format!("{:.1} ms", svd * 1e3));
        }
    }
    let n = 272;
    let data = probe_data(m, n, 5);
    let priors = train_three(&data, m, n, PcaMethod::Gram, 64);
    let probe: Vec<f64> =
        data[7 * m..8 * m].iter().zip(&data[90 * m..91 * m]).map(|(a, b)| 0.6 * a + 0.4 * b).collect();
    let mut ws: Vec<MapWorkspace> = priors.iter().map(MapWorkspace::new).collect();
    let opts = MapOptions { eta: Eta::Gcv, ..MapOptions::default() };
    let mut sols = Vec::new();
    let per = median_seconds(9, || {
        sols = (0..CHANNELS)
            .map(|c| map::solve(&priors[c], &probe, &opts, &mut ws[c]).expect("bench probe solves"))
            .collect();
    });
    fig("coefficients for one probe, 3 channels, η = auto (GCV), k = 64".into(), format!("{:.3} ms", per * 1e3));
    let per_lambda = median_seconds(9, || {
        for (s, p) in sols.iter().zip(&priors) {
            std::hint::black_box(s.lambda(p));
        }
    });
    fig("λ (n = 272) from d, 3 channels".into(), format!("{:.3} ms", per_lambda * 1e3));

    let big = vec![1u64; 2 << 27]; // 2 GiB
    let bw1 = read_bandwidth(&big, 1);
    let bw2 = read_bandwidth(&big, 2);
    fig(
        format!("memory read bandwidth, 2 GiB, 1 thread / 2 threads, best of {REPS}"),
        format!("{:.1} / {:.1} GB/s", bw1 / 1e9, bw2 / 1e9),
    );
    drop(big);
    for (w, h) in [(708usize, 560usize), (2592, 1944)] {
        let (best, median, bytes) = relight_in_memory(w, h, 64, &priors, &sols);
        fig(
            format!("relight {w}x{h} from i16 factors, k = 64, 2 threads, best / median of {REPS}"),
            format!(
                "{:.1} / {:.1} ms ({:.2} GB read; at best {:.0} % of the 2-thread bandwidth)",
                best * 1e3,
                median * 1e3,
                bytes as f64 / 1e9,
                100.0 * bytes as f64 / best / bw2
            ),
        );
    }
    let (w, h) = (2592usize, 1944usize);
    let (best, median, alone, bytes) = relight_mosaic_in_memory(w, h, 64, &priors, &sols);
    fig(
        format!("relight {w}x{h} from i16 mosaic factors and demosaic, k = 64, 2 threads, best / median of {REPS}"),
        format!(
            "{:.1} / {:.1} ms ({:.2} GB read; the relit mosaic alone {:.1} ms, {:.0} % of the 2-thread bandwidth)",
            best * 1e3,
            median * 1e3,
            bytes as f64 / 1e9,
            alone * 1e3,
            100.0 * bytes as f64 / alone / bw2
        ),
    );
}

/// Peak resident memory of this process so far, in bytes (Linux `VmHWM`).
pub fn peak_rss() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}
