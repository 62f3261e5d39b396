//! The appliance: the sweep state machine ([`sweep`]) and the driver that runs it against a
//! camera, an indicator and the session store.

pub mod coverage;
pub mod notify;
pub mod serve;
pub mod setup;
pub mod sweep;

use crate::camera::lock::ExposureLock;
use crate::camera::{Camera, CameraError};
use crate::hw::{HwError, Indicator};
use crate::probe::{self, ProbeBox, ProbeError};
use crate::session::{CaptureMeta, CaptureRecord, Session, SessionError};
use coverage::Coverage;
use std::time::{Duration, Instant};
use sweep::{Action, Event, Outcome, State, Sweep};

#[derive(Debug, thiserror::Error)]
pub enum ApplianceError {
    #[error(transparent)]
    Camera(#[from] CameraError),
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Hw(#[from] HwError),
    #[error("frame {sequence}: {source}")]
    Probe { sequence: u64, source: ProbeError },
    #[error("the exposure lock does not hold: {rejected} frames in a row deviated, last: {last}")]
    LockLost { rejected: u32, last: String },
}

/// Time for the driver: real, or simulated (replay runs as fast as the disk allows).
pub trait Clock {
    fn now_ms(&self) -> u64;
    fn sleep_until(&mut self, ms: u64);
}

pub struct RealClock(Instant);

impl Default for RealClock {
    fn default() -> Self {
        RealClock(Instant::now())
    }
}

impl Clock for RealClock {
    fn now_ms(&self) -> u64 {
        self.0.elapsed().as_millis() as u64
    }
    fn sleep_until(&mut self, ms: u64) {
        let now = self.now_ms();
        if ms > now {
            std::thread::sleep(Duration::from_millis(ms - now));
        }
    }
}

/// A clock that jumps forward instead of sleeping.
#[derive(Default)]
pub struct SimClock(pub u64);

impl Clock for SimClock {
    fn now_ms(&self) -> u64 {
        self.0
    }
    fn sleep_until(&mut self, ms: u64) {
        self.0 = self.0.max(ms);
    }
}

/// What a sweep needs besides the state machine.
pub struct Rig<'a> {
    pub camera: &'a mut dyn Camera,
    pub indicator: &'a mut dyn Indicator,
    pub session: &'a mut Session,
    pub lock: ExposureLock,
    pub probe_box: ProbeBox,
    pub max_rejected: u32,
    pub frame_timeout: Duration,
}

/// How a sweep ended.
#[derive(Debug)]
pub struct SweepReport {
    pub state: State,
    pub stored: usize,
    /// Frames refused by the exposure lock and re-taken.
    pub rejected: u64,
    pub coverage: Coverage,
    /// Why it failed, if it did (what was stored is kept).
    pub error: Option<ApplianceError>,
    /// A replayed recording that ran out ended the sweep after this many frames (done, with
    /// what it had).
    pub ran_out: Option<u64>,
}

/// Takes one capture: frames until one passes the lock, then probe, then the store.
pub(crate) fn capture(
    rig: &mut Rig<'_>,
    rejected: &mut u64,
    coverage: &mut Coverage,
) -> Result<CaptureRecord, ApplianceError> {
    let mut in_row = 0;
    loop {
        let frame = rig.camera.next_frame(rig.frame_timeout)?;
        if let Err(d) = rig.lock.check(&frame.meta) {
            *rejected += 1;
            in_row += 1;
            tracing::warn!(%d, "frame rejected by the exposure lock; re-taking");
            if in_row > rig.max_rejected {
                return Err(ApplianceError::LockLost { rejected: in_row, last: d.to_string() });
            }
            continue;
        }
        let grid = probe::extract(&frame.image, rig.probe_box)
            .map_err(|source| ApplianceError::Probe { sequence: frame.meta.sequence, source })?;
        let meta = CaptureMeta {
            exposure_us: frame.meta.exposure_us,
            analogue_gain: frame.meta.analogue_gain,
            timestamp_ns: Some(frame.meta.timestamp_ns),
            origin: format!("{} #{}", rig.camera.describe(), frame.meta.sequence),
        };
        let record = rig.session.add_capture(&frame.image, &grid, meta)?.clone();
        coverage.add(&grid);
        return Ok(record);
    }
}

/// Runs a sweep to its end. `input` yields operator events (button, console) when polled; in
/// step mode `None` from it ends the sweep. `on_ack` is called once a capture is durable.
pub fn run_sweep(
    rig: &mut Rig<'_>,
    sweep: &mut Sweep,
    clock: &mut dyn Clock,
    mut input: impl FnMut() -> Option<Event>,
    mut on_ack: impl FnMut(&CaptureRecord),
) -> Result<SweepReport, ApplianceError> {
    let mut coverage = Coverage::default();
    let mut rejected = 0u64;
    let mut error = None;
    let mut ran_out = None;
    let mut pending = vec![Event::Start { now_ms: clock.now_ms() }];
    while let Some(event) = pending.pop() {
        let actions = match sweep.handle(event) {
            Outcome::Accepted(a) => a,
            Outcome::Rejected { state, event } => {
                tracing::debug!(?state, ?event, "event ignored");
                vec![]
            }
        };
        for action in actions {
            match action {
                Action::Signal(s) => rig.indicator.signal(s)?,
                Action::Capture => match capture(rig, &mut rejected, &mut coverage) {
                    Ok(record) => {
                        on_ack(&record);
                        pending.push(Event::Stored { now_ms: clock.now_ms() });
                    }
                    Err(ApplianceError::Camera(crate::camera::CameraError::Exhausted { after })) => {
                        tracing::info!(after, "the recording ran out; the sweep ends with what it has");
                        ran_out = Some(after);
                        pending.push(Event::Stop);
                    }
                    Err(e) => {
                        tracing::error!(%e, "capture failed");
                        error = Some(e);
                        pending.push(Event::CaptureFailed);
                    }
                },
                Action::Finished(_) => {}
            }
        }
        if pending.is_empty() && !sweep.finished() {
            if let Some(due) = sweep.next_due_ms() {
                clock.sleep_until(due);
                pending.push(input().unwrap_or(Event::Tick { now_ms: clock.now_ms() }));
            } else if !sweep.in_flight() {
                pending.push(input().unwrap_or(Event::Stop));
            }
        }
    }
    let coverage_path = rig.session.dir.join("coverage.png");
    if coverage.captures > 0 {
        if let Err(e) = crate::image_io::save_preview(&coverage_path, &coverage.figure(), 1.0) {
            tracing::warn!(%e, "cannot write the coverage map");
        }
    }
    Ok(SweepReport { state: sweep.state, stored: coverage.captures, rejected, coverage, error, ran_out })
}
