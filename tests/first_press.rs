//! A box fresh out of the package: an empty session store, a camera that carries no hints (a
//! real one says nothing of where the ball is), and nobody at the console. The button alone
//! must start a sweep into a new session named by the date and time, finding the ball itself,
//! and the next press after that sweep must start the next session. Without a ball in view the
//! indicator shows its own pattern and the events (which the console and the page show) say why.

use probelight::appliance::Appliance;
use probelight::board::Board;
use probelight::hw::sim::SimIndicator;
use probelight::hw::{Press, Signal};
use probelight::session::Session;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/still-life-16")
}

/// The fixture's frames and their metadata, without its `scene.json` (the boxes, the truth).
fn hintless_recording(dir: &Path) -> PathBuf {
    let rec = dir.join("camera");
    std::fs::create_dir_all(&rec).unwrap();
    for entry in std::fs::read_dir(fixture()).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if name.starts_with("frame_") {
            std::fs::copy(&path, rec.join(&name)).unwrap();
        }
    }
    rec
}

/// The same frames with the picture replaced by a flat grey card: no ball anywhere.
fn recording_without_a_ball(dir: &Path) -> PathBuf {
    let rec = hintless_recording(dir);
    for entry in std::fs::read_dir(&rec).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "ppm") {
            let img = probelight::image_io::load(&path, probelight::base::Transfer::Linear).unwrap();
            let flat = probelight::base::LinearImage { data: vec![0.3; img.data.len()], ..img };
            let mut file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
            probelight::image_io::write_ppm16(&mut file, &flat, |_, _| {}).unwrap();
        }
    }
    rec
}

fn appliance(dir: &Path, camera: &Path, indicator: &SimIndicator) -> Appliance {
    let mut board = Board::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("board/sim.toml")).unwrap();
    board.sweep.captures = 4;
    board.sweep.interval_ms = 1;
    let spec = format!("replay-loop:{}", camera.display()).parse().unwrap();
    Appliance::new(board, dir.join("sessions"), spec, Box::new(indicator.clone())).unwrap()
}

/// Ticks the appliance until an event starts with `prefix`; all events so far.
fn run_until(app: &mut Appliance, events: &mut Vec<String>, prefix: &str) {
    let t0 = Instant::now();
    while !events.iter().any(|e| e.starts_with(prefix)) {
        assert!(t0.elapsed() < Duration::from_secs(120), "no `{prefix}` event; got {events:?}");
        app.tick();
        events.extend(app.take_events());
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn is_dated(name: &str) -> bool {
    let b = name.as_bytes();
    b.len() >= 15 && b[8] == b'-' && b[..8].iter().chain(&b[9..15]).all(u8::is_ascii_digit)
}

#[test]
fn the_first_press_on_an_empty_store_sweeps_into_a_new_dated_session_and_the_next_press_into_another() {
    let tmp = tempfile::tempdir().unwrap();
    let camera = hintless_recording(tmp.path());
    let light = SimIndicator::default();
    let mut app = appliance(tmp.path(), &camera, &light);
    assert!(app.store().list().unwrap().is_empty());
    assert!(app.view().status.contains("session=(new)"), "{}", app.view().status);

    let mut events = Vec::new();
    app.on_press(Press::Short);
    events.extend(app.take_events());
    run_until(&mut app, &mut events, "sweep done");
    let names = app.store().list().unwrap();
    assert_eq!(names.len(), 1, "{names:?}");
    assert!(is_dated(&names[0]), "{names:?}");
    let first = Session::open(&app.store().path(&names[0])).unwrap();
    assert_eq!(first.captures.len(), 4);
    // The box found is where the recording's ball is (its scene.json, which the box never saw).
    let truth = probelight::base::Rect { x: 71, y: 37, w: 23, h: 23 };
    let found = first.manifest.probe_box.expect("a probe box");
    let overlap = probelight::probe::locate::iou(found, truth);
    assert!(overlap > 0.6, "found {found}, truth {truth}, IoU {overlap:.2}");
    assert!(light.signals().contains(&Signal::HoldStill) && light.signals().last() == Some(&Signal::Done));

    // The next press starts the next session, not more captures in the first.
    events.clear();
    app.on_press(Press::Short);
    events.extend(app.take_events());
    run_until(&mut app, &mut events, "sweep done");
    let names = app.store().list().unwrap();
    assert_eq!(names.len(), 2, "{names:?}");
    assert!(names.iter().all(|n| is_dated(n)), "{names:?}");
    assert_eq!(Session::open(&app.store().path(&names[0])).unwrap().captures.len(), 4, "the first is untouched");
    for name in &names {
        assert_eq!(Session::open(&app.store().path(name)).unwrap().captures.len(), 4, "{name}");
    }
    assert_eq!(app.view().session, names[1], "the newer session is the current one");
}

#[test]
fn without_a_ball_in_view_the_light_says_so_and_nothing_is_stored() {
    let tmp = tempfile::tempdir().unwrap();
    let camera = recording_without_a_ball(tmp.path());
    let light = SimIndicator::default();
    let mut app = appliance(tmp.path(), &camera, &light);
    app.on_press(Press::Short);
    let events = app.take_events();
    assert_eq!(light.signals().last(), Some(&Signal::NoBall), "{:?}", light.signals());
    assert_eq!(app.view().indicator, Signal::NoBall, "the page shows the pattern too");
    let why = events.iter().find(|e| e.contains("ball not found")).unwrap_or_else(|| panic!("{events:?}"));
    assert!(why.contains("probe box"), "it says what to do: {why}");
    assert!(app.store().list().unwrap().is_empty(), "no session was created");
    assert!(app.view().status.contains("session=(new)"), "{}", app.view().status);
}
