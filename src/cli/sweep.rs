//! `probelight sweep`: a sweep with the board's camera into a session, as the box runs it.
//! Each durable capture prints `captured SEQ` on stdout (flushed), which scripts and the crash
//! tests read as the acknowledgement.

use super::CliResult;
use probelight::appliance::sweep::{Event, Mode, Sweep};
use probelight::appliance::{run_sweep, Clock, RealClock, Rig, SimClock, SweepReport};
use probelight::base::Rect;
use probelight::board::{Board, SweepMode};
use probelight::camera::lock::ExposureLock;
use probelight::camera::{self, Camera, CameraSpec};
use probelight::hw;
use probelight::session::Session;
use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::time::Duration;

/// Where the probe box comes from.
pub enum BoxChoice {
    Default,
    Auto,
    Given(Rect),
}

pub struct SweepArgs {
    pub board: PathBuf,
    pub session: PathBuf,
    pub camera: Option<String>,
    pub probe_box: BoxChoice,
    pub target_box: Option<Rect>,
    pub captures: Option<usize>,
    pub realtime: bool,
    pub allow_unlocked_exposure: bool,
}

pub fn run(a: SweepArgs) -> CliResult {
    let board = Board::load(&a.board)?;
    let spec: CameraSpec = match &a.camera {
        Some(c) => c.parse()?,
        None => board.camera_spec()?,
    };
    let hints = spec.hints();
    let profile = board.sensor_profile()?;
    let mut cam = camera::open(&spec, &profile)?;
    let mut settings = board.camera_settings();
    settings.allow_unlocked |= a.allow_unlocked_exposure;
    cam.start(&settings)?;
    let mut session = open_session(&a, &board, &spec, cam.as_mut())?;
    if probelight::appliance::setup::note_exposure(&mut session, cam.as_ref())? {
        eprintln!("warning: {} cannot lock its exposure; the session is recorded as unlocked", cam.describe());
    }
    let probe_box = session.manifest.probe_box.ok_or("the session has no probe box")?;
    let mut indicator = hw::open_indicator(&board.indicator)?;
    let target = a.captures.unwrap_or(board.sweep.captures);
    let mode = match board.sweep.mode {
        SweepMode::Continuous => Mode::Continuous { interval_ms: board.sweep.interval_ms },
        SweepMode::Step => Mode::Step,
    };
    let already = session.captures.len();
    let mut sweep = Sweep::new(mode, target, already);
    eprintln!(
        "sweeping with {} into {} ({} captures there, {} wanted)",
        cam.describe(),
        a.session.display(),
        already,
        target
    );
    let mut rig = Rig {
        camera: cam.as_mut(),
        indicator: indicator.as_mut(),
        session: &mut session,
        lock: ExposureLock::new(settings),
        probe_box,
        max_rejected: board.camera.max_rejected,
        frame_timeout: Duration::from_millis(board.camera.frame_timeout_ms),
    };
    let mut clock: Box<dyn Clock> =
        if hints.recorded && !a.realtime { Box::new(SimClock::default()) } else { Box::new(RealClock::default()) };
    // Step mode: each line on stdin is a trigger; `stop` or end of input ends the sweep.
    let stdin = std::io::stdin();
    let mut lines = stdin.lock().lines();
    let step = mode == Mode::Step;
    let input = || {
        if !step {
            return None;
        }
        match lines.next() {
            Some(Ok(l)) if l.trim() == "stop" => Some(Event::Stop),
            Some(Ok(_)) => Some(Event::Trigger),
            _ => None,
        }
    };
    let mut out = std::io::stdout();
    let report = run_sweep(&mut rig, &mut sweep, clock.as_mut(), input, |r| {
        let _ = writeln!(out, "captured {}", r.seq);
        let _ = out.flush();
    })?;
    cam.stop()?;
    finish(&report, &session)
}

/// The session to sweep into: the one at `a.session`, resumed, or a new one with the probe box
/// given, the camera's hint, or found in its first frames.
fn open_session(
    a: &SweepArgs,
    board: &Board,
    spec: &CameraSpec,
    cam: &mut dyn Camera,
) -> Result<Session, Box<dyn std::error::Error + Send + Sync>> {
    if probelight::session::store::is_session(&a.session) {
        let s = Session::open(&a.session)?;
        if let Some(bytes) = s.dropped_tail {
            eprintln!(
                "resuming {}: dropped a torn record of {bytes} bytes from an interrupted capture",
                a.session.display()
            );
        }
        return Ok(s);
    }
    let chosen = match a.probe_box {
        BoxChoice::Given(b) => Some(b),
        BoxChoice::Default => spec.hints().probe_box,
        BoxChoice::Auto => {
            let timeout = Duration::from_millis(board.camera.frame_timeout_ms);
            let found = probelight::appliance::setup::locate_probe(cam, timeout)?
                .ok_or("could not find the ball in the first frames: give --probe-box X,Y,SIZE")?;
            eprintln!("found the probe at {found} (correct it with --probe-box X,Y,SIZE if it is off)");
            Some(found)
        }
    };
    Ok(probelight::appliance::setup::open_or_create(
        &a.session,
        (board.camera.width, board.camera.height),
        spec,
        chosen,
        a.target_box,
        format!("sweep on board {}", board.name),
        "give --probe-box X,Y,SIZE or --probe-box auto",
    )?)
}

/// What the sweep did, in the lines it prints; an error if it stopped on one.
fn finish(report: &SweepReport, session: &Session) -> CliResult {
    eprintln!(
        "sweep {:?}: {} stored, {} frames rejected by the exposure lock, {:.0} % of the probe lit (coverage map: {})",
        report.state,
        report.stored,
        report.rejected,
        100.0 * report.coverage.lit_share(),
        session.dir.join("coverage.png").display()
    );
    if let Some(after) = report.ran_out {
        eprintln!(
            "the recording ran out after {after} frames: the sweep is done with {} captures",
            session.captures.len()
        );
    }
    match &report.error {
        Some(e) => {
            Err(format!("the sweep stopped: {e} ({} captures were stored and kept)", session.captures.len()).into())
        }
        None => Ok(()),
    }
}
