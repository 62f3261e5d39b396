//! Recorded fixtures: the synthetic sweep in `tests/fixtures/still-life-16` and the damaged
//! images in `tests/bad-inputs` (see tests/fixtures/README.md).

use probelight::base::transfer::Transfer;
use probelight::image_io;
use probelight::pipeline::eval;
use probelight::pipeline::import::{self, ImportOptions, ProbeLocation};
use probelight::pipeline::relight::sum_rule::SumChoice;
use probelight::pipeline::relight::{self, ClipMode, ProbeSource, RelightOptions, Trained};
use probelight::pipeline::train::{self, TrainOptions};
use probelight::session::Session;
use probelight::solver::SumRule;
use probelight::synth::{self, SceneInfo, SynthOptions};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/still-life-16")
}

fn scene_info() -> SceneInfo {
    serde_json::from_slice(&std::fs::read(fixture().join("scene.json")).unwrap()).unwrap()
}

#[test]
fn the_renderer_reproduces_the_recorded_sweep() {
    let info = scene_info();
    let tmp = tempfile::tempdir().unwrap();
    let opts = SynthOptions {
        scene: info.scene.clone(),
        captures: info.captures,
        width: info.width,
        height: info.height,
        seed: info.seed,
        bayer: false,
        ball: probelight::probe::calibrate::BallPreset::Snooker,
        rig: Default::default(),
        extra_truth: 0,
    };
    synth::synthesize(&opts, tmp.path(), |_, _| {}).unwrap();
    let lsb = 1.0 / 4095.0;
    for i in 1..=info.captures {
        let name = format!("frame_{i:04}.ppm");
        let want = image_io::load(&fixture().join(&name), Transfer::Linear).unwrap();
        let got = image_io::load(&tmp.path().join(&name), Transfer::Linear).unwrap();
        let worst = want.data.iter().zip(&got.data).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        if worst > 1.5 * lsb {
            let actual = fixture().join(format!("frame_{i:04}.actual.ppm"));
            image_io::save_linear(&actual, &got).unwrap();
            panic!("{name} differs by {worst} (> 1.5 LSB); wrote {}", actual.display());
        }
    }
}

/// The recorded sweep imported and trained at rank 15 once for the tests that relight it (under
/// the target directory, kept between the tests of this binary).
fn trained_fixture() -> &'static Session {
    static TRAINED: OnceLock<Session> = OnceLock::new();
    TRAINED.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fixture-still-life-16");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let session = import_fixture(&dir.join("s"));
        train::train(&session, &TrainOptions { rank: train::Rank::Fixed(15), ..TrainOptions::default() }).unwrap();
        session
    })
}

fn import_fixture(dir: &Path) -> Session {
    let info = scene_info();
    let opts = ImportOptions {
        probe: ProbeLocation::InFrame(info.probe_box),
        target_box: Some(info.target_box),
        transfer: Transfer::Linear,
        focal_px: probelight::camera::replay::hints(&fixture()).focal_px,
        white: None,
    };
    import::import(&fixture(), dir, &opts, |_, _| {}).unwrap().session
}

#[test]
fn the_recorded_sweep_relights_better_than_the_baselines() {
    let session = trained_fixture();
    assert_eq!(session.manifest.truth.as_deref().map(|p| p.ends_with("truth")), Some(true));
    let trained = Trained::load(session).unwrap();
    let report = eval::evaluate(session, &trained, eval::LooEta::Chosen).unwrap();
    assert_eq!(report.truth.len(), 6);
    for light in &report.truth {
        let psnr = |prefix: &str| light.scores.iter().find(|s| s.method.starts_with(prefix)).unwrap().psnr;
        let ours = psnr("probelight η by GCV");
        assert!(ours > psnr("mean image") + 3.0, "{}: {ours} vs the mean image", light.light);
        assert!(ours > 15.0, "{}: {ours} dB", light.light);
        for s in &light.scores {
            // A row a light has no source for (the synthetic probe of a photo-only light) is NaN.
            assert!(
                s.psnr.is_nan() || s.psnr <= psnr("oracle") + 1e-6,
                "{}: {} beats the oracle",
                light.light,
                s.method
            );
        }
    }
}

/// The sum rule: a captured probe keeps `Σλ = 1`; a probe photo at three times the captures'
/// power is solved with `Σλ` fitted near 3, and relights to exactly three times what the same photo
/// at its own power relights to under a fitted sum (the free solve is linear in the probe).
#[test]
fn a_probe_three_times_as_bright_fits_its_sum() {
    let session = trained_fixture();
    let trained = Trained::load(session).unwrap();
    // The bright probe is the photo's grid times 3, not a camera's: its values above white are
    // values, not a clip, so they are fitted as such (and the solve stays linear in the probe).
    let mut opts = RelightOptions { clip_mode: ClipMode::Off, censor_probe: false, ..RelightOptions::default() };
    let photo = ProbeSource::Photo(fixture().join("truth/held-out-wide_frame.ppm"));
    let solve =
        |opts: &RelightOptions, grid: &[f32]| relight::solve_source(session, &trained, &photo, grid, opts).unwrap();
    for i in [0, 5, 11] {
        let own = solve(&opts, &session.probe(i).unwrap());
        assert_eq!(own.sum, SumRule::One, "capture {i}: {}", own.sum_by);
    }
    let grid = relight::probe_grid(session, &trained, &photo).unwrap();
    let bright: Vec<f32> = grid.iter().map(|v| 3.0 * v).collect();
    let auto = solve(&opts, &bright);
    assert_eq!(auto.sum, SumRule::Free, "{}", auto.sum_by);
    let sums: Vec<f64> = auto.solutions.iter().map(|s| s.mean_weight + s.c_sum).collect();
    assert!(sums.iter().all(|s| *s > 2.0 && *s < 4.5), "Σλ per channel {sums:?} for a probe 3× as bright");
    let relit_bright = relight::relight_image(session, &trained, &opts, &auto.solutions).unwrap();
    opts.sum = SumChoice::Free;
    let plain = solve(&opts, &grid);
    assert_eq!(plain.sum, SumRule::Free);
    let relit_plain = relight::relight_image(session, &trained, &opts, &plain.solutions).unwrap();
    for (a, b) in relit_bright.data.iter().zip(&relit_plain.data) {
        assert!((a - 3.0 * b).abs() <= 1e-4 * (1.0 + a.abs()), "{a} against 3 × {b}");
    }
    opts.sum = SumChoice::One;
    let one = solve(&opts, &bright);
    assert_eq!(one.sum, SumRule::One);
    assert!(one.solutions.iter().all(|s| (s.mean_weight + s.c_sum - 1.0).abs() < 1e-9));
}

macro_rules! bad_input {
    ($($test:ident => $file:literal,)*) => {$(
        #[test]
        fn $test() {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bad-inputs").join($file);
            let err = image_io::load(&path, Transfer::Auto).expect_err("a damaged image must not load");
            assert!(err.to_string().contains($file), "error does not name the file: {err}");
        }
    )*};
}

bad_input! {
    truncated_png => "truncated.png",
    garbage_jpeg => "garbage.jpg",
    empty_tiff => "empty.tif",
    header_only_ppm => "header-only.ppm",
    huge_header_ppm => "huge-header.ppm",
    bad_crc_png => "bad-crc.png",
    truncated_jpeg => "truncated.jpg",
    decompression_bomb_png => "bomb.png",
}

#[test]
fn a_decompression_bomb_is_refused_from_its_header_by_the_budget() {
    // 10900 × 10900 grey, 115 kB on disk, under the pixel limit: decoding would take gigabytes.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bad-inputs/bomb.png");
    match image_io::load(&path, Transfer::Auto) {
        Err(image_io::ImageIoError::OverBudget { width: 10900, height: 10900, need_mb, budget_mb, .. }) => {
            assert!(need_mb > budget_mb, "{need_mb} MB within {budget_mb} MB");
        }
        other => panic!("expected the budget to refuse it, got {other:?}"),
    }
}
