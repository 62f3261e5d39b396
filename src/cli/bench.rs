//! `probelight bench`: the compute figures in this process, and the store figures (peak resident
//! memory of training and relighting a large session) each in a child process of its own, so that
//! one phase's allocations do not count against another's.

use super::CliResult;
use probelight::base::LinearImage;
use probelight::base::Rect;
use probelight::base::PROBE_LEN;
use probelight::bench;
use probelight::pipeline::relight::{self, ProbeSource, Trained};
use probelight::pipeline::train::{self, TrainOptions};
use probelight::session::packed_frame::Source;
use probelight::session::{CaptureMeta, Manifest, Session};
use probelight::solver::MapOptions;
use std::path::Path;
use std::time::Instant;

pub fn compute() -> CliResult {
    println!(
        "probelight bench (release build, {} threads available)",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    bench::run_compute(|f| println!("  {:<78} {}", f.what, f.value));
    Ok(())
}

/// The capture figures ([`probelight::bench::capture`]), scratch files in `dir`.
pub fn capture(dir: &Path, width: u32, height: u32) -> CliResult {
    std::fs::create_dir_all(dir)?;
    println!("probelight bench --capture: a {width}x{height} RGGB 12-bit sensor frame of a spotlit room (shot and read noise)");
    bench::capture::run(dir, width, height, |what, value| println!("  {what}: {value}"))?;
    Ok(())
}

/// The clip-aware pass's figures ([`probelight::bench::clip`]), scratch files in `dir`.
pub fn clip(dir: &Path) -> CliResult {
    std::fs::create_dir_all(dir)?;
    println!("probelight bench --clip: relighting the pixels that clipped in some captures");
    bench::clip::run(dir, |f| println!("  {:<100} {}", f.what, f.value))?;
    Ok(())
}

/// Where the relight phase leaves the seconds from its start to its first relit image, for
/// [`store`]'s "last capture to first relit image".
const FIRST_IMAGE: &str = "first-image.seconds";

/// Runs the store phases in child processes; closes with the time from the last capture stored
/// (the setup phase's end) to the first relit image written: the training phase's whole time,
/// then the relight phase's to its first image.
pub fn store(dir: &Path, captures: usize, width: u32, height: u32, raw: bool) -> CliResult {
    let exe = std::env::current_exe()?;
    let mut train_s = 0.0;
    for phase in ["setup", "train", "relight"] {
        let t0 = Instant::now();
        let status = std::process::Command::new(&exe)
            .args(["bench-phase", phase, "--dir"])
            .arg(dir)
            .args(["--captures", &captures.to_string(), "--width", &width.to_string(), "--height", &height.to_string()])
            .args(raw.then_some("--raw"))
            .status()?;
        if !status.success() {
            return Err(format!("bench phase {phase} failed ({status})").into());
        }
        if phase == "train" {
            train_s = t0.elapsed().as_secs_f64();
        }
    }
    let first: f64 = std::fs::read_to_string(dir.join(FIRST_IMAGE))?.trim().parse()?;
    println!("  last capture to first relit image: {:.1} s", train_s + first);
    Ok(())
}

fn report(phase: &str, secs: f64) {
    let rss = bench::peak_rss().map_or("unknown".into(), |b| format!("{:.1} MB", b as f64 / 1e6));
    println!("  {phase:<78} {secs:.2} s, peak resident {rss}");
}

/// One phase, in its own process.
pub fn phase(name: &str, dir: &Path, captures: usize, width: u32, height: u32, raw: bool) -> CliResult {
    let session_dir = dir.join("session");
    let t0 = Instant::now();
    match name {
        "setup" => setup(&session_dir, captures, width, height, raw)?,
        "train" => {
            let s = Session::open(&session_dir)?;
            // At the fixed rank the figures have always been given at (the frames are synthetic
            // noise, so an automatic choice would measure an arbitrary rank).
            let r = train::train(&s, &TrainOptions { rank: train::Rank::Fixed(64), ..TrainOptions::default() })?;
            report(
                &format!(
                    "train {captures} x {width}x{height}, k = {} (calibration {:.1} s, prior {:.0} ms, rank and η {:.1} s, typed route {:.1} s, factors {:.1} s, two-fold η {:.1} s)",
                    r.meta.k,
                    r.calibration.seconds,
                    r.prior_seconds * 1e3,
                    r.eta_seconds,
                    r.route_seconds,
                    r.factor_seconds - r.fold_seconds,
                    r.fold_seconds
                ),
                t0.elapsed().as_secs_f64(),
            );
        }
        "relight" => {
            let s = Session::open(&session_dir)?;
            let trained = Trained::load(&s)?;
            let grid = relight::probe_grid(
                &s,
                &trained,
                &ProbeSource::Light { direction: [0.3, 0.6, 0.7], spread_deg: 10.0 },
            )?;
            let sols = trained.solve(&grid, &MapOptions::default())?;
            let t1 = Instant::now();
            relight::relight_to_file(&s, &trained, &Default::default(), &sols, &dir.join("relit.png"))?;
            std::fs::write(dir.join(FIRST_IMAGE), t0.elapsed().as_secs_f64().to_string())?;
            report(
                &format!(
                    "relight {width}x{height} to 16-bit PNG + preview, streamed from disk ({:.2} s in the stream)",
                    t1.elapsed().as_secs_f64()
                ),
                t0.elapsed().as_secs_f64(),
            );
            // The relight itself: the stored factors streamed (from the page cache after the
            // first pass) and relit, the clipped pixels patched, nothing encoded; best of 3.
            let mut best = f64::INFINITY;
            for _ in 0..3 {
                let t = Instant::now();
                relight::stream::relight_stream(&s, &trained, &Default::default(), &sols, 32, |_, _| Ok(()))?;
                best = best.min(t.elapsed().as_secs_f64());
            }
            println!("  factor bytes: {}", probelight::session::factors::streamed_bytes(&s.dir)?);
            println!("  relight {width}x{height}: {:.1} ms", best * 1e3);
        }
        other => return Err(format!("unknown bench phase {other}").into()),
    }
    Ok(())
}

/// The bench's session: `captures` frames of `width` × `height`, raw sensor frames with the
/// spotlight's pool moving over the sweep, or smooth RGB frames of a few low-frequency patterns
/// mixed per capture; probes from [`bench::probe_data`].
fn setup(session_dir: &Path, captures: usize, width: u32, height: u32, raw: bool) -> CliResult {
    let t0 = Instant::now();
    if session_dir.exists() {
        std::fs::remove_dir_all(session_dir)?;
    }
    let manifest = Manifest::for_camera(width, height, Rect { x: 0, y: 0, w: 64, h: 64 }, None, "bench".into());
    let mut s = Session::create(session_dir, manifest)?;
    let mask = probelight::probe::mask_indices();
    let data = bench::probe_data(mask.len(), captures, 3);
    let grid_of = |i: usize| {
        let mut grid = vec![0.0f32; PROBE_LEN];
        for (j, &g) in mask.iter().enumerate() {
            for c in 0..3 {
                grid[g * 3 + c] = data[i * mask.len() + j] as f32;
            }
        }
        grid
    };
    if raw {
        // The capture bench's sensor frames, the spotlight's pool moving over the sweep;
        for i in 0..captures {
            let t = i as f64 / captures.max(1) as f64;
            let spot = (0.2 + 0.6 * t, 0.5 + 0.3 * (12.0 * t).sin());
            let mosaic = bench::capture::sensor_frame(width, height, i as u64, spot);
            s.add_frame(Source::Bayer(&mosaic), &grid_of(i), CaptureMeta::default())?;
        }
    } else {
        // Smooth frames: a few low-frequency patterns mixed per capture.
        let (w, h) = (width as usize, height as usize);
        let patterns: Vec<Vec<f32>> = (0..4)
            .map(|q| {
                (0..w * h)
                    .map(|i| {
                        let (x, y) = ((i % w) as f32 / w as f32, (i / w) as f32 / h as f32);
                        0.5 + 0.5 * ((q as f32 + 1.0) * 3.1 * x + (q as f32 * 1.7 + 0.5) * y).sin()
                    })
                    .collect()
            })
            .collect();
        for i in 0..captures {
            let wts: Vec<f32> = (0..4).map(|q| ((i * 7 + q * 13) % 17) as f32 / 17.0 / 4.0).collect();
            let mut frame = LinearImage::new(width, height);
            for (p, px) in frame.data.chunks_exact_mut(3).enumerate() {
                let v: f32 = (0..4).map(|q| wts[q] * patterns[q][p]).sum();
                px.copy_from_slice(&[v, 0.9 * v, 0.8 * v]);
            }
            s.add_capture(&frame, &grid_of(i), CaptureMeta::default())?;
        }
    }
    let bytes: u64 =
        s.captures.iter().filter_map(|c| std::fs::metadata(s.dir.join(&c.frame)).ok()).map(|m| m.len()).sum();
    println!(
        "  frames on disk: {:.1} MB ({:.2} MB a capture)",
        bytes as f64 / 1e6,
        bytes as f64 / 1e6 / captures.max(1) as f64
    );
    report(&format!("setup: {captures} captures of {width}x{height} written"), t0.elapsed().as_secs_f64());
    Ok(())
}
