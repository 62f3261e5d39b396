//! What relighting the clipped pixels costs ([`crate::pipeline::relight::clip_relight`]): a clip map for a
//! 2592×1944 region of n = 272 captures with 1 % and 10 % of its pixels clipping somewhere, in
//! highlights of 16 × 16 pixels that clip in 2 to 6 captures (a pixel's pattern is its highlight's,
//! plus one capture for a quarter of its pixels, so a highlight holds a few patterns), and the
//! pass over it timed after the factors would have relit each band.

use super::{probe_data, sorted_seconds, train_three, Figure};
use crate::pipeline::relight::clip_relight::{ClipMode, ClipRelight};
use crate::pipeline::relight::predictors::EstimateCache;
use crate::probe::mask_indices;
use crate::rng::Rng;
use crate::session::clip_map::{ClipMeta, ClipWriter};
use crate::solver::factors::CHANNELS;
use crate::solver::map::{self, MapOptions, MapWorkspace};
use crate::solver::{Eta, PcaMethod};
use std::path::Path;
use std::sync::Arc;

const BLOCK: u32 = 16;

/// Runs the clip-map figures with scratch files in `dir`.
pub fn run(dir: &Path, mut report: impl FnMut(Figure)) -> std::io::Result<()> {
    let (w, h, n) = (2592u32, 1944u32, 272usize);
    let m = mask_indices().len();
    let data = probe_data(m, n, 11);
    let priors = train_three(&data, m, n, PcaMethod::Gram, 64);
    let probe: Vec<f64> =
        data[3 * m..4 * m].iter().zip(&data[50 * m..51 * m]).map(|(a, b)| 0.5 * a + 0.5 * b).collect();
    let opts = MapOptions { eta: Eta::Relative(1e-3), ..MapOptions::default() };
    let sols: Vec<_> = priors
        .iter()
        .map(|p| map::solve(p, &probe, &opts, &mut MapWorkspace::new(p)).expect("bench probe solves"))
        .collect();
    for share in [0.01, 0.10] {
        let path = dir.join("clip.bin");
        let meta = write_clip_map(&path, (w, h, n), share)?;
        let bytes = std::fs::metadata(&path)?.len();
        // A pass with a fresh cache computes every pattern's predictors; the next relight of the
        // loaded session at the same η takes the predictions the last pass kept.
        let kept = Arc::new(EstimateCache::default());
        let pass = |mode: ClipMode, cache: Arc<EstimateCache>| {
            let mut pass =
                ClipRelight::open(dir, meta, &priors, cache, &sols, mode, None).expect("bench clip map opens");
            let mut out = vec![0.0f32; 16 * w as usize * CHANNELS];
            for y in (0..h).step_by(16) {
                let rows = 16.min(h - y) as usize;
                out.resize(rows * w as usize * CHANNELS, 0.0);
                pass.patch(y * w, &mut out).expect("bench clip map reads");
            }
            pass.finish().expect("bench clip map checks")
        };
        for mode in [ClipMode::Censored, ClipMode::Restricted] {
            let mut solves = 0;
            let cold = sorted_seconds(3, || solves = pass(mode, Arc::default()).solves);
            pass(mode, Arc::clone(&kept));
            let reused = sorted_seconds(3, || assert!(pass(mode, Arc::clone(&kept)).reused, "bench predictions kept"));
            report(Figure {
                what: format!(
                    "clipped pixels, {w}x{h}, n = {n}, {:.0} % of pixels ({:.1} captures each), {mode}, best of 3",
                    100.0 * meta.fraction(),
                    meta.mean_captures()
                ),
                value: format!(
                    "{:.0} ms ({} predictor solves), {:.0} ms with the last relight's predictions (clip map {:.0} MB)",
                    cold[0] * 1e3,
                    solves,
                    reused[0] * 1e3,
                    bytes as f64 / 1e6
                ),
            });
        }
        std::fs::remove_file(&path)?;
    }
    Ok(())
}

/// Writes a clip map at `path` for a `w × h` region of `n` captures where a `share` of the
/// 16 × 16 highlights clip (each in its own 2 to 6 captures, a quarter of its pixels in one more).
fn write_clip_map(path: &Path, (w, h, n): (u32, u32, usize), share: f64) -> std::io::Result<ClipMeta> {
    let (bw, bh) = (w.div_ceil(BLOCK), h.div_ceil(BLOCK));
    let mut rng = Rng::new(7);
    let lit: Vec<bool> = (0..bw * bh).map(|_| rng.uniform() < share).collect();
    let patterns: Vec<Vec<u16>> = (0..bw * bh)
        .map(|_| {
            let q = 2 + (rng.uniform() * 5.0) as usize;
            let first = (rng.uniform() * (n - q - 1) as f64) as u16;
            (first..first + q as u16).collect()
        })
        .collect();
    let mut writer = ClipWriter::create(path, n, u64::from(w) * u64::from(h)).map_err(std::io::Error::other)?;
    let mut list: Vec<(u16, u8)> = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let b = ((y / BLOCK) * bw + x / BLOCK) as usize;
            if !lit[b] {
                continue;
            }
            list.clear();
            list.extend(patterns[b].iter().map(|&i| (i, 0b111)));
            if (x + 3 * y) % 4 == 0 {
                let extra = patterns[b][patterns[b].len() - 1] + 1;
                list.push((extra, 0b111));
            }
            let seed = f64::from(x) * 0.37 + f64::from(y) * 0.11;
            writer
                .push(y * w + x, &list, |i, c| (0.5 + 0.45 * (seed + i as f64 * 0.7 + c as f64).sin()) as f32)
                .map_err(std::io::Error::other)?;
        }
    }
    writer.finish().map_err(std::io::Error::other)
}
