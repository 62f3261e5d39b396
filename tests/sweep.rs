//! Sweeps through the replay camera into a real session store, with the sim indicator.

use probelight::appliance::sweep::{Event, Mode, State, Sweep};
use probelight::appliance::ApplianceError;
use probelight::appliance::{run_sweep, Rig, SimClock};
use probelight::base::transfer::Transfer;
use probelight::camera::lock::ExposureLock;
use probelight::camera::replay::ReplayCamera;
use probelight::camera::Camera;
use probelight::camera::{CameraError, CameraSettings};
use probelight::hw::sim::SimIndicator;
use probelight::hw::Signal;
use probelight::session::{Manifest, Session};
use probelight::synth::SceneInfo;
use std::path::{Path, PathBuf};
use std::time::Duration;

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/still-life-16")
}

fn info() -> SceneInfo {
    serde_json::from_slice(&std::fs::read(fixture().join("scene.json")).unwrap()).unwrap()
}

fn settings(info: &SceneInfo) -> CameraSettings {
    CameraSettings {
        width: info.width,
        height: info.height,
        exposure_us: 10_000.0,
        analogue_gain: 1.0,
        colour_gains: [1.0, 1.0],
        allow_unlocked: false,
    }
}

fn new_session(dir: &Path, info: &SceneInfo) -> Session {
    let m = Manifest::for_camera(info.width, info.height, info.probe_box, Some(info.target_box), "sweep test".into());
    Session::create(dir, m).unwrap()
}

/// A camera unplugged after `after` frames: the replay, looping, then `Vanished`.
struct Unplugged {
    inner: ReplayCamera,
    after: u64,
    delivered: u64,
}

impl Camera for Unplugged {
    fn start(&mut self, s: &CameraSettings) -> Result<(), CameraError> {
        self.inner.start(s)
    }
    fn next_frame(&mut self, timeout: Duration) -> Result<probelight::camera::Frame, CameraError> {
        if self.delivered == self.after {
            return Err(CameraError::Vanished { after: self.delivered });
        }
        self.delivered += 1;
        self.inner.next_frame(timeout)
    }
    fn stop(&mut self) -> Result<(), CameraError> {
        self.inner.stop()
    }
    fn describe(&self) -> String {
        "unplugged replay".into()
    }
}

fn sweep_from(
    recording: &Path,
    target: usize,
    session: &mut Session,
) -> (probelight::appliance::SweepReport, Vec<Signal>, Vec<u32>) {
    let camera = ReplayCamera::open(recording, false).unwrap();
    sweep_with(Box::new(camera), target, session)
}

fn sweep_with(
    mut camera: Box<dyn Camera>,
    target: usize,
    session: &mut Session,
) -> (probelight::appliance::SweepReport, Vec<Signal>, Vec<u32>) {
    let info = info();
    camera.start(&settings(&info)).unwrap();
    let indicator = SimIndicator::default();
    let mut ind = indicator.clone();
    let mut rig = Rig {
        camera: camera.as_mut(),
        indicator: &mut ind,
        session,
        lock: ExposureLock::new(settings(&info)),
        probe_box: info.probe_box,
        max_rejected: 3,
        frame_timeout: Duration::from_secs(1),
    };
    let mut sweep = Sweep::new(Mode::Continuous { interval_ms: 250 }, target, 0);
    let mut acks = Vec::new();
    let report = run_sweep(&mut rig, &mut sweep, &mut SimClock::default(), || None, |r| acks.push(r.seq)).unwrap();
    (report, indicator.signals(), acks)
}

#[test]
fn a_continuous_sweep_stores_every_capture_and_guides_the_light() {
    let tmp = tempfile::tempdir().unwrap();
    let mut session = new_session(&tmp.path().join("s"), &info());
    let (report, signals, acks) = sweep_from(&fixture(), 10, &mut session);
    assert_eq!(report.state, State::Done);
    assert_eq!(report.stored, 10);
    assert_eq!(acks, (1..=10).collect::<Vec<_>>());
    assert_eq!(report.rejected, 0);
    // MoveOn at the start, then HoldStill/MoveOn per capture, Done at the end.
    assert_eq!(signals.first(), Some(&Signal::MoveOn));
    assert_eq!(signals.iter().filter(|s| **s == Signal::HoldStill).count(), 10);
    assert_eq!(signals.last(), Some(&Signal::Done));
    assert!(report.coverage.lit_fraction(0.5) > 0.0);
    assert!(session.dir.join("coverage.png").exists());
    let reopened = Session::open(&session.dir).unwrap();
    assert_eq!(reopened.captures.len(), 10);
}

#[test]
fn a_camera_that_vanishes_mid_sweep_fails_cleanly_and_keeps_what_was_stored() {
    let tmp = tempfile::tempdir().unwrap();
    let mut session = new_session(&tmp.path().join("s"), &info());
    let camera = Unplugged { inner: ReplayCamera::open(&fixture(), true).unwrap(), after: 12, delivered: 0 };
    let (report, signals, acks) = sweep_with(Box::new(camera), 40, &mut session);
    assert_eq!(report.state, State::Failed);
    assert_eq!(report.stored, 12);
    assert_eq!(acks.len(), 12);
    assert!(
        matches!(report.error, Some(ApplianceError::Camera(CameraError::Vanished { after: 12 }))),
        "{:?}",
        report.error
    );
    assert_eq!(signals.last(), Some(&Signal::Error));
    assert_eq!(Session::open(&session.dir).unwrap().captures.len(), 12);
}

#[test]
fn a_recording_that_runs_out_ends_the_sweep_done_with_what_it_had() {
    let tmp = tempfile::tempdir().unwrap();
    let mut session = new_session(&tmp.path().join("s"), &info());
    let (report, signals, acks) = sweep_from(&fixture(), 40, &mut session);
    assert_eq!(report.state, State::Done, "{:?}", report.error);
    assert!(report.error.is_none());
    assert_eq!((report.stored, report.ran_out), (16, Some(16)));
    assert_eq!(acks.len(), 16);
    assert_eq!(signals.last(), Some(&Signal::Done));
}

#[test]
fn frames_that_break_the_exposure_lock_are_rejected_and_retaken() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("rec");
    std::fs::create_dir(&rec).unwrap();
    for e in std::fs::read_dir(fixture()).unwrap() {
        let p = e.unwrap().path();
        if p.is_file() {
            std::fs::copy(&p, rec.join(p.file_name().unwrap())).unwrap();
        }
    }
    // Frame 3 was taken with auto exposure still on.
    let j = rec.join("frame_0003.json");
    let text = std::fs::read_to_string(&j).unwrap().replace("\"exposure_us\": 10000.0", "\"exposure_us\": 14000.0");
    assert!(text.contains("14000"));
    std::fs::write(&j, text).unwrap();
    let mut session = new_session(&tmp.path().join("s"), &info());
    let (report, _, _) = sweep_from(&rec, 6, &mut session);
    assert_eq!(report.state, State::Done);
    assert_eq!((report.stored, report.rejected), (6, 1));
    let origins: Vec<String> =
        Session::open(&session.dir).unwrap().captures.iter().map(|c| c.meta.origin.clone()).collect();
    assert!(origins.iter().all(|o| !o.ends_with("#3")), "{origins:?}");
}

#[test]
fn step_mode_takes_a_capture_per_trigger_and_stops_when_input_ends() {
    let tmp = tempfile::tempdir().unwrap();
    let info = info();
    let mut session = new_session(&tmp.path().join("s"), &info);
    let mut camera = ReplayCamera::open(&fixture(), false).unwrap();
    camera.start(&settings(&info)).unwrap();
    let mut ind = SimIndicator::default();
    let mut rig = Rig {
        camera: &mut camera,
        indicator: &mut ind,
        session: &mut session,
        lock: ExposureLock::new(settings(&info)),
        probe_box: info.probe_box,
        max_rejected: 3,
        frame_timeout: Duration::from_secs(1),
    };
    let mut sweep = Sweep::new(Mode::Step, 100, 0);
    let mut script = vec![Event::Trigger, Event::Trigger, Event::Trigger].into_iter();
    let report = run_sweep(&mut rig, &mut sweep, &mut SimClock::default(), || script.next(), |_| {}).unwrap();
    assert_eq!((report.state, report.stored), (State::Done, 3));
}

#[test]
fn the_probe_is_found_automatically_in_the_first_frames() {
    use probelight::image_io;
    use probelight::probe::locate::{iou, locate};
    let info = info();
    let frames: Vec<_> = (1..=8)
        .map(|i| image_io::load(&fixture().join(format!("frame_{i:04}.ppm")), Transfer::Linear).unwrap())
        .collect();
    let found = locate(&frames).expect("the ball is found");
    let overlap = iou(found, info.probe_box);
    assert!(overlap > 0.6, "found {found}, truth {}, IoU {overlap:.2}", info.probe_box);
    // Frames without a ball (a flat grey card under changing light) give no answer.
    let flat: Vec<_> = frames
        .iter()
        .enumerate()
        .map(|(i, f)| probelight::base::LinearImage { data: vec![0.2 + 0.05 * i as f32; f.data.len()], ..f.clone() })
        .collect();
    assert_eq!(locate(&flat), None);
}

#[test]
fn a_raw_bayer_recording_is_demosaiced_on_the_way_in() {
    use probelight::image_io;
    use probelight::synth::{self, SynthOptions};
    let tmp = tempfile::tempdir().unwrap();
    let (rgb, raw) = (tmp.path().join("rgb"), tmp.path().join("raw"));
    let opts = |bayer| SynthOptions {
        scene: "still-life".into(),
        captures: 4,
        width: 96,
        height: 72,
        seed: 3,
        bayer,
        ball: probelight::probe::calibrate::BallPreset::Snooker,
        rig: Default::default(),
        extra_truth: 0,
    };
    let info = synth::synthesize(&opts(false), &rgb, |_, _| {}).unwrap().info;
    synth::synthesize(&opts(true), &raw, |_, _| {}).unwrap();
    assert!(raw.join("frame_0001.pgm").exists() && !raw.join("frame_0001.ppm").exists());
    let mut session = new_session(&tmp.path().join("s"), &info);
    let (report, _, _) = sweep_from(&raw, 4, &mut session);
    assert_eq!((report.state, report.stored), (State::Done, 4));
    // The session keeps the sensor's mosaic, packed at its 12 bits, and only the target box and
    // the ball: its frame reads back as the camera's demosaiced frame, value for value.
    let path = session.dir.join(&session.captures[0].frame);
    let stored_bytes = std::fs::metadata(&path).unwrap().len();
    let pixels = |r: probelight::base::Rect| u64::from(r.w) * u64::from(r.h);
    let kept: u64 = session.manifest.stored_regions().unwrap().iter().map(|r| pixels(*r)).sum();
    assert!(
        stored_bytes < kept * 3 / 2 + 4096,
        "{stored_bytes} bytes for {kept} kept pixels (16-bit RGB would take {})",
        pixels(session.manifest.region()) * 6
    );
    let mut camera = ReplayCamera::open(&raw, false).unwrap();
    camera.start(&settings(&info)).unwrap();
    let first = camera.next_frame(Duration::from_secs(1)).unwrap();
    assert!(first.raw().is_some());
    let image = first.rgb();
    let t = info.target_box;
    let mut rows = vec![0.0f32; t.w as usize * t.h as usize * 3];
    session.frame_reader(0).unwrap().read_rows(t.y, t.y + t.h, t.x, t.w, &mut rows).unwrap();
    for (i, v) in rows.iter().enumerate() {
        let (px, c) = (i / 3, i % 3);
        let (x, y) = (t.x + px as u32 % t.w, t.y + px as u32 / t.w);
        assert_eq!(*v, image.pixel(x, y)[c], "({x}, {y}) channel {c}");
    }
    // The demosaiced frame matches the RGB rendering of the same exposure (same noise draws):
    // exactly at each pixel's own colour, closely elsewhere.
    let truth = image_io::load(&rgb.join("frame_0001.ppm"), Transfer::Linear).unwrap();
    let mse: f64 = (0..t.h)
        .flat_map(|y| (0..t.w).map(move |x| (x, y)))
        .flat_map(|(x, y)| (0..3).map(move |c| (x, y, c)))
        .map(|(x, y, c)| {
            f64::from(rows[((y * t.w + x) * 3 + c) as usize] - truth.pixel(t.x + x, t.y + y)[c as usize]).powi(2)
        })
        .sum::<f64>()
        / rows.len() as f64;
    let psnr = -10.0 * mse.log10();
    assert!(psnr > 25.0, "demosaiced vs RGB: {psnr:.1} dB");
    let own = image.pixel(10, 10)[0]; // (10, 10) is a red site of RGGB
    assert!((own - truth.pixel(10, 10)[0]).abs() < 2e-4, "{own} vs {}", truth.pixel(10, 10)[0]);
}

#[test]
fn a_session_of_raw_mosaics_relights_as_one_of_sixteen_bit_rgb_frames_does() {
    use probelight::pipeline::relight::{relight_stream, ClipMode, RelightOptions, Trained};
    use probelight::pipeline::train::{train, TrainOptions};
    use probelight::solver::map::MapOptions;
    use probelight::solver::Eta;
    use probelight::synth::{self, SynthOptions};
    let tmp = tempfile::tempdir().unwrap();
    let raw = tmp.path().join("raw");
    let opts = SynthOptions {
        scene: "still-life".into(),
        captures: 14,
        width: 96,
        height: 72,
        seed: 5,
        bayer: true,
        ball: probelight::probe::calibrate::BallPreset::Snooker,
        rig: Default::default(),
        extra_truth: 0,
    };
    let info = synth::synthesize(&opts, &raw, |_, _| {}).unwrap().info;
    let mut packed = new_session(&tmp.path().join("packed"), &info);
    // A version-1 session (as older builds made) stores 16-bit RGB PPM frames.
    let mut m = Manifest::for_camera(info.width, info.height, info.probe_box, Some(info.target_box), "v1".into());
    m.format_version = 1;
    let mut ppm = Session::create(&tmp.path().join("ppm"), m).unwrap();
    for s in [&mut packed, &mut ppm] {
        let (report, _, _) = sweep_from(&raw, 14, s);
        assert_eq!(report.stored, 14);
    }
    assert!(packed.captures[0].frame.ends_with(".plf") && ppm.captures[0].frame.ends_with(".ppm"));
    let mut topts = TrainOptions::default();
    topts.calibration.fit_captures = 6;
    topts.calibration.rounds = 2;
    let mut out = Vec::new();
    for s in [&packed, &ppm] {
        train(s, &topts).unwrap();
        // The factors are compared: a mosaic marks clipping by its raw sites, demosaiced RGB by
        // its channels, so the clip-aware pass may differ between the two forms.
        let trained = Trained::load(s).unwrap();
        let off = RelightOptions { clip_mode: ClipMode::Off, ..RelightOptions::default() };
        let grid = packed.probe(3).unwrap();
        let sol = trained.solve(&grid, &MapOptions { eta: Eta::Relative(1e-3), ..MapOptions::default() }).unwrap();
        let lambda_l1: f64 = sol
            .iter()
            .zip(&trained.priors)
            .map(|(c, p)| c.lambda(p).iter().map(|l| l.abs()).sum::<f64>())
            .fold(0.0, f64::max);
        let mut img = Vec::new();
        let bound = relight_stream(s, &trained, &off, &sol, 16, |_, rows| {
            img.extend_from_slice(rows);
            Ok(())
        })
        .unwrap()
        .error_bound;
        out.push((img, bound, lambda_l1));
    }
    let ((a, bound_a, l1), (b, bound_b, _)) = (&out[0], &out[1]);
    assert_eq!(a.len(), b.len());
    // The two differ by the PPM's 16-bit rounding of each capture (at most half a code, times
    // Σ|λ|) and by each session's own rounding of its factors.
    let limit = l1 * 0.5 / 65535.0 + bound_a.iter().chain(bound_b).fold(0.0f64, |m, &x| m.max(x)) * 2.0 + 1e-5;
    let worst = a.iter().zip(b).map(|(x, y)| f64::from(x - y).abs()).fold(0.0, f64::max);
    assert!(worst <= limit, "relit images differ by {worst:.2e}, bound {limit:.2e}");
    assert!(a.iter().any(|&x| x > 0.01), "the relit image is not empty");
}
