//! Recorded fixtures: the synthetic sweep in `tests/fixtures/still-life-16` and the damaged
//! images in `tests/bad-inputs` (see tests/fixtures/README.md).

use probelight::base::transfer::Transfer;
use probelight::image_io;
use probelight::session::eval;
use probelight::session::import::{self, ImportOptions, ProbeLocation};
use probelight::session::relight::Trained;
use probelight::session::train::{self, TrainOptions};
use probelight::solver::Eta;
use probelight::synth::{self, SceneInfo, SynthOptions};
use std::path::{Path, PathBuf};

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

#[test]
fn the_recorded_sweep_relights_better_than_the_baselines() {
    let info = scene_info();
    let tmp = tempfile::tempdir().unwrap();
    let opts = ImportOptions {
        probe: ProbeLocation::InFrame(info.probe_box),
        target_box: Some(info.target_box),
        transfer: Transfer::Linear,
        focal_px: probelight::camera::replay::hints(&fixture()).focal_px,
    };
    let session = import::import(&fixture(), &tmp.path().join("s"), &opts, |_, _| {}).unwrap();
    assert_eq!(session.manifest.truth.as_deref().map(|p| p.ends_with("truth")), Some(true));
    train::train(&session, &TrainOptions { rank: 15, ..TrainOptions::default() }).unwrap();
    let trained = Trained::load(&session).unwrap();
    let report = eval::evaluate(&session, &trained, Eta::Auto).unwrap();
    assert_eq!(report.truth.len(), 6);
    for light in &report.truth {
        let psnr = |prefix: &str| light.scores.iter().find(|s| s.method.starts_with(prefix)).unwrap().psnr;
        let ours = psnr("probelight η=auto (GCV)");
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
