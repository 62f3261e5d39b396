//! End to end through the library: a tiny synthetic sweep is imported, trained, relit and scored;
//! bad inputs give errors that name the file and leave no session behind.

use probelight::base::transfer::Transfer;
use probelight::base::LinearImage;
use probelight::image_io;
use probelight::pipeline::eval;
use probelight::pipeline::import::{self, ImportError, ImportOptions, ProbeLocation};
use probelight::pipeline::relight::{self, ProbeSource, RelightOptions, Trained};
use probelight::pipeline::train::{self, TrainOptions};
use probelight::session::Session;
use probelight::solver::MapOptions;
use probelight::synth::{self, SynthOptions};
use std::path::Path;

fn tiny_capture(dir: &Path, captures: usize) -> synth::SynthOutput {
    let opts = SynthOptions {
        scene: "still-life".into(),
        captures,
        width: 120,
        height: 90,
        seed: 5,
        bayer: false,
        ball: probelight::probe::calibrate::BallPreset::Snooker,
        rig: Default::default(),
        extra_truth: 0,
    };
    synth::synthesize(&opts, dir, |_, _| {}).expect("synthesis")
}

fn import_opts(out: &synth::SynthOutput) -> ImportOptions {
    ImportOptions {
        probe: ProbeLocation::InFrame(out.info.probe_box),
        target_box: Some(out.info.target_box),
        transfer: Transfer::Linear,
        focal_px: out.info.focal_px,
        white: None,
    }
}

#[test]
fn sweep_imports_trains_relights_and_beats_the_baselines() {
    let tmp = tempfile::tempdir().unwrap();
    let cap = tmp.path().join("cap");
    let out = tiny_capture(&cap, 24);
    let session = import::import(&cap, &tmp.path().join("s"), &import_opts(&out), |_, _| {}).unwrap().session;
    assert_eq!(session.captures.len(), 24);
    let report =
        train::train(&session, &TrainOptions { rank: train::Rank::Fixed(16), ..TrainOptions::default() }).unwrap();
    assert_eq!(report.meta.k, 16);
    let trained = Trained::load(&session).unwrap();

    // Relight from a held-out probe photo; the image has the target box's size.
    let photo = cap.join(&out.truth[0].frame);
    let grid = relight::probe_grid(&session, &trained, &ProbeSource::Photo(photo)).unwrap();
    let sols = trained.solve(&grid, &MapOptions::default()).unwrap();
    let png = tmp.path().join("relit.png");
    let opts = RelightOptions::default();
    let written = relight::relight_to_file(&session, &trained, &opts, &sols, &png).unwrap();
    let img = image_io::load(&written.image, Transfer::Linear).unwrap();
    assert_eq!((img.width, img.height), (out.info.target_box.w, out.info.target_box.h));
    assert!(written.preview.exists());
    let exr = tmp.path().join("relit.exr");
    relight::relight_to_file(&session, &trained, &opts, &sols, &exr).unwrap();
    let float = image_io::load(&exr, Transfer::Linear).unwrap();
    // The 16-bit PNG and the float EXR hold the same image (PNG clamped and quantised).
    for (a, b) in img.data.iter().zip(&float.data) {
        assert!((a - b.clamp(0.0, 1.0)).abs() <= 1.0 / 65535.0);
    }

    // The same photo overexposed: its highlight clips, and relighting says so (the photo as
    // taken does not).
    let relit_from = |photo: &Path, name: &str| {
        let source = ProbeSource::Photo(photo.to_owned());
        let grid = relight::probe_grid(&session, &trained, &source).unwrap();
        let out = tmp.path().join(name);
        relight::relight_grid(&session, &trained, &source, &grid, &opts, &out).unwrap()
    };
    let photo = cap.join(&out.truth[0].frame);
    let as_taken = relit_from(&photo, "as-taken.png");
    assert_eq!(as_taken.clipped, 0);
    let mut bright = image_io::load(&photo, Transfer::Linear).unwrap();
    bright.data.iter_mut().for_each(|v| *v = (*v * 40.0).min(1.0));
    let over = tmp.path().join("overexposed.ppm");
    image_io::save_linear(&over, &bright).unwrap();
    let overexposed = relit_from(&over, "overexposed.png");
    let warning = overexposed.warning().unwrap_or_default();
    assert!(overexposed.clipped >= relight::CLIPPED_PROBE_WARNING, "{}", overexposed.clipped);
    assert!(warning.contains(&format!("{} cells of the probe photo are clipped", overexposed.clipped)), "{warning}");
    assert!(!as_taken.warning().unwrap_or_default().contains("clipped"));

    // The overexposed photo's clipped cells are lower bounds: the fit lifts some of them above
    // the clip, and relights closer to the photo as taken (× 40) than fitting them as values.
    assert!(
        overexposed.solved.censored.bounds > 0 && overexposed.solved.censored.raised > 0,
        "{:?}",
        overexposed.solved.censored
    );
    let over_source = ProbeSource::Photo(over.clone());
    let over_grid = relight::probe_grid(&session, &trained, &over_source).unwrap();
    let relit_with = |o: &RelightOptions, source: &ProbeSource, grid: &[f32]| {
        let solved = relight::solve_source(&session, &trained, source, grid, o).unwrap();
        relight::relight_image(&session, &trained, o, &solved.solutions).unwrap()
    };
    let reference = relight::relight_image(&session, &trained, &opts, &as_taken.solved.solutions).unwrap();
    let error = |img: &LinearImage| -> f64 {
        img.data.iter().zip(&reference.data).map(|(a, b)| f64::from(a / 40.0 - b).powi(2)).sum()
    };
    let as_values = RelightOptions { censor_probe: false, ..opts };
    let censored = error(&relit_with(&opts, &over_source, &over_grid));
    let values = error(&relit_with(&as_values, &over_source, &over_grid));
    assert!(censored < values, "censored {censored:.3e} against {values:.3e} as values");
    // A bracket (the ×40 photo, then at 1/4 and 1/16 of its time) fills in the clipped cells:
    // its probe is the ×40 photo's unclipped, and its relight closer still.
    let mut shots = vec![over.clone()];
    for (rel, name) in [(0.25f32, "over-2ev.ppm"), (0.0625, "over-4ev.ppm")] {
        let mut img = image_io::load(&photo, Transfer::Linear).unwrap();
        img.data.iter_mut().for_each(|v| *v = (*v * 40.0 * rel).min(1.0));
        image_io::save_linear(&tmp.path().join(name), &img).unwrap();
        shots.push(tmp.path().join(name));
    }
    let bracket = ProbeSource::Bracket { photos: shots, exposures: vec![1.0 / 60.0, 1.0 / 240.0, 1.0 / 960.0] };
    let bracket_grid = relight::probe_grid(&session, &trained, &bracket).unwrap();
    let taken_grid = relight::probe_grid(&session, &trained, &ProbeSource::Photo(photo.clone())).unwrap();
    let lifted = bracket_grid.iter().filter(|&&v| v > 1.0).count();
    assert!(lifted > 0, "the bracket's probe stays at the clip");
    // Away from the highlight's edge (a cell there may hold pixels clipped in every photo).
    let away: Vec<(f32, f32)> =
        bracket_grid.iter().zip(&taken_grid).filter(|(_, &t)| t < 0.2).map(|(&b, &t)| (b, 40.0 * t)).collect();
    let off = away.iter().filter(|(b, want)| (b - want).abs() > 0.02 * want.max(0.05)).count();
    assert!(off * 50 <= away.len(), "{off} of {} cells off 40 × the photo as taken", away.len());
    let bracketed = error(&relit_with(&opts, &bracket, &bracket_grid));
    assert!(bracketed < censored, "bracketed {bracketed:.3e} against {censored:.3e} censored");

    // Scores: probelight beats the mean image under leave-one-out and on a held-out light, and
    // the oracle bounds every method from above.
    let r = eval::evaluate(&session, &trained, eval::LooEta::Chosen).unwrap();
    let loo = |prefix: &str| r.loo.iter().find(|s| s.method.starts_with(prefix)).unwrap().psnr;
    assert!(loo("probelight") > loo("mean of the other") + 3.0, "{:?}", r.loo);
    let wide = &r.truth[0];
    let score = |prefix: &str| wide.scores.iter().find(|s| s.method.starts_with(prefix)).unwrap().psnr;
    assert!(score("probelight η by GCV") > score("mean image"), "{:?}", wide.scores);
    for s in &wide.scores {
        assert!(s.psnr.is_nan() || s.psnr <= score("oracle") + 1e-6, "{} beats the oracle", s.method);
    }
    // The default route is also scored at other η, so the session's choice can be judged.
    let at: Vec<&str> =
        wide.scores.iter().map(|s| s.method.as_str()).filter(|m| m.starts_with(eval::DEFAULT_AT)).collect();
    assert_eq!(at.len(), 4, "{at:?}");
    assert!(at.iter().any(|m| m.ends_with("--eta gcv (GCV per probe)")));
    for m in &at {
        assert!(score(m).is_finite(), "{m}");
    }
    // The demo's brief table: the same rows where it has them, the default route among them,
    // fewer relit ones.
    let brief = eval::evaluate_rows(&session, &trained, eval::LooEta::Chosen, eval::Rows::Brief).unwrap();
    for (b, a) in brief.truth.iter().zip(&r.truth) {
        assert!(b.scores.len() < a.scores.len());
        for s in &b.scores {
            let full = a.scores.iter().find(|x| x.method == s.method).unwrap_or_else(|| panic!("{}", s.method));
            assert!(full.psnr == s.psnr || (full.psnr.is_nan() && s.psnr.is_nan()), "{}", s.method);
        }
        assert!(b.scores.iter().any(|s| s.method == eval::DEFAULT_ROW));
    }
}

#[test]
fn synthetic_lights_and_envmaps_render_with_the_calibrated_ball() {
    let tmp = tempfile::tempdir().unwrap();
    let cap = tmp.path().join("cap");
    let out = tiny_capture(&cap, 8);
    let session = import::import(&cap, &tmp.path().join("s"), &import_opts(&out), |_, _| {}).unwrap().session;
    let calibration =
        probelight::probe::calibrate::CalibOptions { rounds: 2, light_iterations: 60, ..Default::default() };
    let report = train::train(&session, &TrainOptions { calibration, ..TrainOptions::default() }).unwrap();
    // The default rank is chosen with η by leave-one-out, over ranks up to the captures less one,
    // and recorded with its curve.
    let m = &report.meta;
    assert_eq!(report.rank_cap, 7);
    let ranks: Vec<usize> = m.rank_curve.iter().map(|p| p.rank).collect();
    assert_eq!(ranks, probelight::solver::loo::rank_grid(7));
    let chosen = probelight::solver::loo::choose_on_curve(&m.rank_curve).unwrap();
    assert_eq!((m.k, m.session_eta), (chosen.rank, Some(chosen.eta)));
    assert!(m.ranks.iter().all(|&r| r == m.k));
    let trained = Trained::load(&session).unwrap();
    assert_eq!(trained.priors[0].rank(), m.k);
    let env = tmp.path().join("venice.hdr");
    std::fs::write(&env, probelight::probe::envmap::BUILTIN[0].1).unwrap();
    let mask: std::collections::HashSet<usize> = probelight::probe::mask_indices().into_iter().collect();
    let mut energies = Vec::new();
    for source in [
        ProbeSource::Light { direction: [0.2, 0.8, 0.5], spread_deg: 0.0 },
        ProbeSource::Light { direction: [0.2, 0.8, 0.5], spread_deg: 30.0 },
        ProbeSource::Envmap { path: env, yaw: 0.5 },
    ] {
        let grid = relight::probe_grid(&session, &trained, &source).unwrap();
        assert!(grid.iter().all(|x| x.is_finite() && *x >= 0.0), "{source:?}");
        assert!(grid.chunks_exact(3).enumerate().all(|(i, p)| mask.contains(&i) || p == [0.0; 3]));
        energies.push(grid.iter().map(|&x| f64::from(x)).sum::<f64>());
    }
    // A unit-power light comes out at the captures' exposure: comparable to the mean probe.
    let mean: f64 = trained.priors.iter().map(|p| p.mean.iter().sum::<f64>()).sum();
    for e in &energies {
        assert!(*e > 0.2 * mean && *e < 5.0 * mean, "probe energy {e} against the mean probe's {mean}");
    }
    for bad in [
        ProbeSource::Light { direction: [0.0, 0.0, 0.0], spread_deg: 0.0 },
        ProbeSource::Light { direction: [0.0, 1.0, 0.0], spread_deg: 120.0 },
        ProbeSource::Light { direction: [0.0, 1.0, 0.0], spread_deg: f64::NAN },
    ] {
        assert!(relight::probe_grid(&session, &trained, &bad).is_err(), "{bad:?}");
    }
}

#[test]
fn bad_inputs_are_named_and_leave_nothing_behind() {
    let tmp = tempfile::tempdir().unwrap();
    let cap = tmp.path().join("cap");
    let out = tiny_capture(&cap, 4);
    let opts = import_opts(&out);
    let target = tmp.path().join("s");
    let leftovers = |t: &Path| t.exists() || t.with_extension("importing").exists();

    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    assert!(matches!(import::import(&empty, &target, &opts, |_, _| {}), Err(ImportError::Empty { .. })));

    // A truncated frame: the error names it; no session directory stays.
    let frame = cap.join("frame_0003.ppm");
    let bytes = std::fs::read(&frame).unwrap();
    std::fs::write(&frame, &bytes[..bytes.len() / 3]).unwrap();
    let err = import::import(&cap, &target, &opts, |_, _| {}).unwrap_err().to_string();
    assert!(err.contains("frame_0003.ppm"), "{err}");
    assert!(!leftovers(&target));

    // A frame of another size.
    image_io::save_linear(&frame, &LinearImage::new(60, 45)).unwrap();
    let err = import::import(&cap, &target, &opts, |_, _| {}).unwrap_err();
    assert!(matches!(err, ImportError::MixedSizes { got_w: 60, .. }), "{err}");
    assert!(!leftovers(&target));

    // A probe box outside the frame.
    std::fs::write(&frame, &bytes).unwrap();
    let mut outside = opts.clone();
    outside.probe = ProbeLocation::InFrame(probelight::base::Rect { x: 110, y: 0, w: 40, h: 40 });
    let err = import::import(&cap, &target, &outside, |_, _| {}).unwrap_err().to_string();
    assert!(err.contains("outside"), "{err}");

    // Too few captures to train.
    let few = tmp.path().join("few");
    std::fs::create_dir(&few).unwrap();
    for name in ["frame_0001.ppm", "frame_0002.ppm"] {
        std::fs::copy(cap.join(name), few.join(name)).unwrap();
    }
    assert!(matches!(import::import(&few, &target, &opts, |_, _| {}), Err(ImportError::TooFew { got: 2, .. })));
}

#[test]
fn a_torn_log_tail_is_dropped_and_the_session_still_trains() {
    let tmp = tempfile::tempdir().unwrap();
    let cap = tmp.path().join("cap");
    let out = tiny_capture(&cap, 5);
    let sdir = tmp.path().join("s");
    import::import(&cap, &sdir, &import_opts(&out), |_, _| {}).unwrap();
    let log = sdir.join("captures.log");
    let mut bytes = std::fs::read(&log).unwrap();
    let torn: &[u8] = b"0badc0de {\"seq\":6,\"fra";
    bytes.extend_from_slice(torn);
    std::fs::write(&log, &bytes).unwrap();
    let session = Session::open(&sdir).unwrap();
    assert_eq!(session.captures.len(), 5);
    assert_eq!(session.dropped_tail, Some(torn.len()));
    train::train(&session, &TrainOptions::default()).unwrap();
    // A damaged frame is caught by its band checksum when training streams it.
    let frame = sdir.join(&session.captures[2].frame);
    let mut f = std::fs::read(&frame).unwrap();
    let at = f.len() / 2;
    f[at] ^= 0xff;
    std::fs::write(&frame, &f).unwrap();
    let err = train::train(&session, &TrainOptions::default()).unwrap_err().to_string();
    assert!(err.contains("checksum") && err.contains("000003.plf"), "{err}");
}

#[test]
fn a_preview_relight_is_the_box_downsampled_full_relight() {
    use probelight::pipeline::preview::Preview;
    let tmp = tempfile::tempdir().unwrap();
    let cap = tmp.path().join("cap");
    let out = tiny_capture(&cap, 16);
    let session = import::import(&cap, &tmp.path().join("s"), &import_opts(&out), |_, _| {}).unwrap().session;
    train::train(&session, &TrainOptions { rank: train::Rank::Fixed(8), ..TrainOptions::default() }).unwrap();
    // The preview is the factors' relight downsampled; the clip-aware pass is the full relight's.
    let trained = Trained::load(&session).unwrap();
    let off = RelightOptions { clip_mode: relight::ClipMode::Off, ..RelightOptions::default() };
    let grid = session.probe(3).unwrap();
    let sols = trained.solve(&grid, &MapOptions::default()).unwrap();
    let region = trained.meta.region;
    let (w, h) = (region.w as usize, region.h as usize);
    let mut full = vec![0f32; w * h * 3];
    relight::relight_stream(&session, &trained, &off, &sols, 7, |y, rows| {
        let start = y as usize * w * 3;
        full[start..start + rows.len()].copy_from_slice(rows);
        Ok(())
    })
    .unwrap();
    // 3 divides neither side of every target box; 7 leaves partial blocks on both.
    for f in [1u32, 3, 7] {
        let preview = Preview::load(&session, &trained, f).unwrap();
        let fu = f as usize;
        assert_eq!((preview.width as usize, preview.height as usize), (w.div_ceil(fu), h.div_ceil(fu)));
        let img = preview.relight(&sols);
        let bound = preview.error_bound(&sols);
        let mut worst = 0f64;
        for py in 0..h.div_ceil(fu) {
            for px in 0..w.div_ceil(fu) {
                for c in 0..3 {
                    let (mut sum, mut count) = (0f64, 0f64);
                    for y in py * fu..((py + 1) * fu).min(h) {
                        for x in px * fu..((px + 1) * fu).min(w) {
                            sum += f64::from(full[(y * w + x) * 3 + c]);
                            count += 1.0;
                        }
                    }
                    let got = f64::from(img.data[(py * preview.width as usize + px) * 3 + c]);
                    let err = (got - sum / count).abs();
                    assert!(err <= bound[c] + 1e-5, "factor {f} pixel {px},{py} c{c}: off by {err} > {}", bound[c]);
                    worst = worst.max(err);
                }
            }
        }
        if f == 1 {
            assert!(worst < 1e-5, "at factor 1 the preview is the relight itself, off by {worst}");
        }
    }
}

/// Import options for the white tests' frames: the ball's box in the corner, linear codes.
fn white_test_options(white: Option<u32>) -> ImportOptions {
    ImportOptions {
        probe: ProbeLocation::InFrame(probelight::base::Rect { x: 0, y: 0, w: 24, h: 24 }),
        target_box: None,
        transfer: Transfer::Linear,
        focal_px: None,
        white,
    }
}

/// Capture `i`'s stored frame (w × h, RGB) and its clipped flags per pixel.
fn frame_and_flags(session: &Session, i: usize, w: u32, h: u32) -> (Vec<f32>, Vec<u8>) {
    let mut rgb = vec![0.0f32; (w * h * 3) as usize];
    let mut flags = vec![0u8; (w * h) as usize];
    session.frame_reader(i).unwrap().read_rows_clipped(0, h, 0, w, &mut rgb, &mut flags).unwrap();
    (rgb, flags)
}

/// Frames from a sensor that clips at code 60000 of 16-bit files: without `--white` the import
/// points at the plateau and no sample is clipped; with `--white 60000` the plateau is stored at
/// the largest code (clipped, every channel) and every sample scaled by 65535/60000.
#[test]
fn white_marks_a_sensor_that_clips_below_the_files_largest_code() {
    let tmp = tempfile::tempdir().unwrap();
    let cap = tmp.path().join("cap");
    std::fs::create_dir_all(&cap).unwrap();
    let (w, h, white) = (64u32, 48u32, 60000u32);
    let code = |i: usize, x: u32, y: u32, c: usize| -> u32 {
        if i == 1 && (40..56).contains(&x) && (30..40).contains(&y) {
            white
        } else {
            (x * 37 + y * 91 + c as u32 * 13 + i as u32 * 7919) % 50000 + 1000
        }
    };
    for i in 0..4 {
        let mut data = Vec::with_capacity((w * h * 3) as usize);
        for y in 0..h {
            for x in 0..w {
                data.extend((0..3).map(|c| code(i, x, y, c) as f32 / 65535.0));
            }
        }
        image_io::save_linear(&cap.join(format!("f{i}.ppm")), &LinearImage { width: w, height: h, data }).unwrap();
    }
    let opts = white_test_options;
    let read = |session: &Session, i: usize| frame_and_flags(session, i, w, h);
    let plain = import::import(&cap, &tmp.path().join("plain"), &opts(None), |_, _| {}).unwrap();
    assert_eq!(plain.white, None, "60000 is no shifted sensor's white: only noted");
    let p = plain.plateau.expect("the plateau at 60000 is noted");
    assert_eq!((p.code, p.samples), (white, 16 * 10 * 3));
    assert!(p.frame.ends_with("f1.ppm"), "{}", p.frame.display());
    assert!(read(&plain.session, 1).1.iter().all(|&f| f == 0), "nothing clips without --white");

    let marked = import::import(&cap, &tmp.path().join("marked"), &opts(Some(white)), |_, _| {}).unwrap();
    assert_eq!(marked.plateau, None);
    for i in 0..4 {
        let (rgb, flags) = read(&marked.session, i);
        for y in 0..h {
            for x in 0..w {
                let px = (y * w + x) as usize;
                let on_plateau = code(i, x, y, 0) == white;
                assert_eq!(flags[px], if on_plateau { 0b111 } else { 0 }, "frame {i} at {x},{y}");
                for c in 0..3 {
                    let want = (code(i, x, y, c) as f32 / white as f32).min(1.0);
                    assert!(
                        (rgb[px * 3 + c] - want).abs() < 2e-5,
                        "frame {i} at {x},{y}: {} vs {want}",
                        rgb[px * 3 + c]
                    );
                }
            }
        }
    }
    let refused = |white, path: &Path| import::import(path, &tmp.path().join("x"), &opts(Some(white)), |_, _| {});
    assert!(matches!(refused(70000, &cap), Err(ImportError::WhiteTooLarge { largest: 65535, .. })));
    assert!(matches!(refused(0, &cap), Err(ImportError::WhiteTooLarge { .. })));
    let exr = tmp.path().join("exr");
    std::fs::create_dir_all(&exr).unwrap();
    for i in 0..4 {
        let img = image_io::load(&cap.join(format!("f{i}.ppm")), Transfer::Linear).unwrap();
        image_io::save_linear(&exr.join(format!("f{i}.exr")), &img).unwrap();
    }
    let err = refused(white, &exr).unwrap_err();
    assert!(matches!(err, ImportError::WhiteOnFloat { .. }), "{err}");
    assert!(!tmp.path().join("x").exists(), "a refused import leaves nothing behind");
}

/// Frames of a 12-bit sensor shifted into 16-bit files (codes × 16): where many pile up on 65520
/// and none goes above, the import takes 65520 as the white by itself, marks what sits there as
/// clipped and scales the rest by 65535/65520; `--white 65535` keeps the files' own white; one
/// piled frame, or a frame the sample missed with a code above 65520, is not evidence enough.
#[test]
fn a_shifted_12_bit_sensors_white_is_taken_from_the_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let (w, h) = (64u32, 48u32);
    // 26 frames: the white's sample (24 spread over them) leaves out frames 12 and 24.
    let write = |name: &str, piled: &dyn Fn(usize) -> bool, above: Option<usize>| {
        let cap = tmp.path().join(name);
        std::fs::create_dir_all(&cap).unwrap();
        for i in 0..26 {
            let mut data = Vec::with_capacity((w * h * 3) as usize);
            for y in 0..h {
                for x in 0..w {
                    for c in 0..3u32 {
                        let code12 = if piled(i) && (40..56).contains(&x) && (30..40).contains(&y) {
                            4095
                        } else {
                            (x * 37 + y * 91 + c * 13 + i as u32 * 797) % 3000 + 100
                        };
                        let code = if above == Some(i) && (x, y) == (1, 1) { 65535 } else { code12 * 16 };
                        data.push(code as f32 / 65535.0);
                    }
                }
            }
            image_io::save_linear(&cap.join(format!("f{i:02}.png")), &LinearImage { width: w, height: h, data })
                .unwrap();
        }
        cap
    };
    let opts = white_test_options;
    let frame = |session: &Session, i: usize| frame_and_flags(session, i, w, h);
    let in_patch = |px: usize| (40..56).contains(&(px as u32 % w)) && (30..40).contains(&(px as u32 / w));
    let every_third = |i: usize| i.is_multiple_of(3);
    let cap = write("cap", &every_third, None);

    let auto = import::import(&cap, &tmp.path().join("auto"), &opts(None), |_, _| {}).unwrap();
    let found = auto.white.expect("seven of the 24 sampled frames pile up on 65520");
    assert_eq!((found.code, found.bits, found.piled, found.sampled), (65520, 12, 7, 24));
    assert_eq!(auto.plateau, None, "a white taken needs no note");
    for i in [0, 1, 12, 25] {
        let (rgb, flags) = frame(&auto.session, i);
        for px in 0..(w * h) as usize {
            let clipped = every_third(i) && in_patch(px);
            assert_eq!(flags[px], if clipped { 0b111 } else { 0 }, "frame {i}, pixel {px}");
            if !clipped {
                let (x, y) = (px as u32 % w, px as u32 / w);
                let want = ((x * 37 + y * 91 + i as u32 * 797) % 3000 + 100) as f32 * 16.0 / 65520.0;
                assert!((rgb[px * 3] - want).abs() < 2e-5, "frame {i}, pixel {px}: {} vs {want}", rgb[px * 3]);
            }
        }
    }

    // --white 65535 keeps the files' own white: nothing clipped, the plateau only noted.
    let kept = import::import(&cap, &tmp.path().join("kept"), &opts(Some(65535)), |_, _| {}).unwrap();
    assert_eq!((kept.white, kept.plateau.as_ref().map(|p| p.code)), (None, None));
    assert!(frame(&kept.session, 0).1.iter().all(|&f| f == 0));

    // One piled frame is no evidence: noted, not taken.
    let once = write("once", &|i| i == 5, None);
    let one = import::import(&once, &tmp.path().join("one"), &opts(None), |_, _| {}).unwrap();
    assert_eq!((one.white, one.plateau.as_ref().map(|p| p.code)), (None, Some(65520)));
    assert!(frame(&one.session, 5).1.iter().all(|&f| f == 0));

    // Frame 12, which the sample leaves out, holds 65535: the files use their whole range, and
    // the import runs again at the format's white, scaling nothing.
    let over = write("over", &every_third, Some(12));
    let full = import::import(&over, &tmp.path().join("full"), &opts(None), |_, _| {}).unwrap();
    assert_eq!(full.white, None);
    assert_eq!(full.session.captures.len(), 26);
    let (rgb, flags) = frame(&full.session, 0);
    assert!(flags.iter().all(|&f| f == 0), "nothing is clipped below the format's white");
    let want = 100.0 * 16.0 / 65535.0;
    assert!((rgb[0] - want).abs() < 2e-5, "unscaled: {} vs {want}", rgb[0]);
    assert!(!tmp.path().join("full.importing").exists());
}
