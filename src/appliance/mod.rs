//! The appliance: the sweep state machine ([`sweep`]) and the driver that runs it against a
//! camera, an indicator and the session store.

mod app;
pub mod config;
pub mod coverage;
pub mod live;
pub mod notify;
pub mod serve;
pub use app::Appliance;
pub mod setup;
pub mod sweep;

use crate::base::Rect;
use crate::camera::lock::ExposureLock;
use crate::camera::{Camera, CameraError, Pixels};
use crate::hw::{HwError, Indicator, Signal};
use crate::probe::{self, ProbeError};
use crate::session::packed_frame::Source;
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
    pub probe_box: Rect,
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
        // A raw frame is demosaiced only in the probe box; the session keeps its mosaic.
        let grid = probe::extract(&frame.rgb_within(rig.probe_box), rig.probe_box)
            .map_err(|source| ApplianceError::Probe { sequence: frame.meta.sequence, source })?;
        let meta = CaptureMeta {
            exposure_us: frame.meta.exposure_us,
            analogue_gain: frame.meta.analogue_gain,
            timestamp_ns: Some(frame.meta.timestamp_ns),
            origin: format!("{} #{}", rig.camera.describe(), frame.meta.sequence),
        };
        let source = match &frame.pixels {
            Pixels::Rgb(img) => Source::Rgb(img),
            Pixels::Raw(raw) => Source::Bayer(raw),
        };
        let record = rig.session.add_frame(source, &grid, meta)?.clone();
        coverage.add(&grid);
        return Ok(record);
    }
}

/// What carries out a sweep's actions: `run_sweep` here, the console appliance in `serve`.
pub trait Carrier {
    fn signal(&mut self, s: Signal) -> Result<(), ApplianceError>;
    /// Takes one capture and gives the event it ends in: `Stored`, `Stop` when a replayed
    /// recording ran out, `CaptureFailed`.
    fn capture(&mut self) -> Event;
    /// The sweep reached `state` (done, stopped or failed) after `taken` captures.
    fn finished(&mut self, _state: State, _taken: usize) {}
}

/// Feeds `event` to the sweep and carries out its actions, feeding back the events they end
/// in, until none is left. `Err(state)`: the sweep refused `event` itself in `state` (events
/// fed back that it refuses are dropped).
pub fn drive(sweep: &mut Sweep, event: Event, carrier: &mut impl Carrier) -> Result<Result<(), State>, ApplianceError> {
    let mut pending = vec![event];
    let mut first = true;
    while let Some(event) = pending.pop() {
        let actions = match sweep.handle(event) {
            Outcome::Accepted(a) => a,
            Outcome::Rejected { state, .. } if first => return Ok(Err(state)),
            Outcome::Rejected { state, event } => {
                tracing::debug!(?state, ?event, "event ignored");
                vec![]
            }
        };
        first = false;
        for action in actions {
            match action {
                Action::Signal(s) => carrier.signal(s)?,
                Action::Capture => pending.push(carrier.capture()),
                Action::Finished(state) => carrier.finished(state, sweep.taken),
            }
        }
    }
    Ok(Ok(()))
}

/// `run_sweep`'s carrier: the rig, the clock, and what the sweep gathers.
struct RigCarrier<'r, 'a, A> {
    rig: &'r mut Rig<'a>,
    clock: &'r mut dyn Clock,
    on_ack: A,
    coverage: Coverage,
    rejected: u64,
    error: Option<ApplianceError>,
    ran_out: Option<u64>,
}

impl<A: FnMut(&CaptureRecord)> Carrier for RigCarrier<'_, '_, A> {
    fn signal(&mut self, s: Signal) -> Result<(), ApplianceError> {
        Ok(self.rig.indicator.signal(s)?)
    }

    fn capture(&mut self) -> Event {
        match capture(self.rig, &mut self.rejected, &mut self.coverage) {
            Ok(record) => {
                (self.on_ack)(&record);
                Event::Stored { now_ms: self.clock.now_ms() }
            }
            Err(ApplianceError::Camera(CameraError::Exhausted { after })) => {
                tracing::info!(after, "the recording ran out; the sweep ends with what it has");
                self.ran_out = Some(after);
                Event::Stop
            }
            Err(e) => {
                tracing::error!(%e, "capture failed");
                self.error = Some(e);
                Event::CaptureFailed
            }
        }
    }
}

/// Runs a sweep to its end. `input` yields operator events (button, console) when polled; in
/// step mode `None` from it ends the sweep. `on_ack` is called once a capture is durable.
pub fn run_sweep(
    rig: &mut Rig<'_>,
    sweep: &mut Sweep,
    clock: &mut dyn Clock,
    mut input: impl FnMut() -> Option<Event>,
    on_ack: impl FnMut(&CaptureRecord),
) -> Result<SweepReport, ApplianceError> {
    let start = Event::Start { now_ms: clock.now_ms() };
    let mut c =
        RigCarrier { rig, clock, on_ack, coverage: Coverage::default(), rejected: 0, error: None, ran_out: None };
    let mut next = Some(start);
    while let Some(event) = next.take() {
        if let Err(state) = drive(sweep, event, &mut c)? {
            tracing::debug!(?state, "event ignored");
        }
        if sweep.finished() {
            break;
        }
        if let Some(due) = sweep.next_due_ms() {
            c.clock.sleep_until(due);
            next = Some(input().unwrap_or(Event::Tick { now_ms: c.clock.now_ms() }));
        } else if !sweep.in_flight() {
            next = Some(input().unwrap_or(Event::Stop));
        }
    }
    let RigCarrier { rig, coverage, rejected, error, ran_out, .. } = c;
    let coverage_path = rig.session.dir.join("coverage.png");
    if coverage.captures > 0 {
        if let Err(e) = crate::image_io::save_preview(&coverage_path, &coverage.figure(), 1.0) {
            tracing::warn!(%e, "cannot write the coverage map");
        }
    }
    Ok(SweepReport { state: sweep.state, stored: coverage.captures, rejected, coverage, error, ran_out })
}

#[cfg(test)]
mod tests {
    use super::sweep::Mode;
    use super::*;

    /// A carrier that stores every capture, or fails the `fail_at`-th, and records signals.
    #[derive(Default)]
    struct Fake {
        signals: Vec<Signal>,
        captures: usize,
        fail_at: Option<usize>,
        finished: Option<(State, usize)>,
        broken_light: bool,
    }

    impl Carrier for Fake {
        fn signal(&mut self, s: Signal) -> Result<(), ApplianceError> {
            if self.broken_light {
                return Err(HwError::Indicator { name: "fake".into(), source: "gone".into() }.into());
            }
            self.signals.push(s);
            Ok(())
        }
        fn capture(&mut self) -> Event {
            self.captures += 1;
            if self.fail_at == Some(self.captures) {
                Event::CaptureFailed
            } else {
                Event::Stored { now_ms: 0 }
            }
        }
        fn finished(&mut self, state: State, taken: usize) {
            self.finished = Some((state, taken));
        }
    }

    #[test]
    fn drive_feeds_back_what_the_actions_end_in() {
        // Step mode: start arms, each trigger captures once and is stored.
        let mut sweep = Sweep::new(Mode::Step, 2, 0);
        let mut c = Fake::default();
        assert_eq!(drive(&mut sweep, Event::Start { now_ms: 0 }, &mut c).unwrap(), Ok(()));
        assert_eq!(c.captures, 0);
        drive(&mut sweep, Event::Trigger, &mut c).unwrap().unwrap();
        assert_eq!((c.captures, sweep.taken), (1, 1));
        drive(&mut sweep, Event::Trigger, &mut c).unwrap().unwrap();
        assert_eq!(c.finished, Some((State::Done, 2)), "the second capture completes the sweep");
        assert!(!c.signals.is_empty());
        // A finished sweep refuses a trigger, in the state it is in.
        assert_eq!(drive(&mut sweep, Event::Trigger, &mut c).unwrap(), Err(State::Done));
        assert_eq!(c.captures, 2);
    }

    #[test]
    fn drive_ends_a_sweep_whose_capture_fails_and_passes_on_a_dead_light() {
        let mut sweep = Sweep::new(Mode::Step, 5, 0);
        let mut c = Fake { fail_at: Some(1), ..Fake::default() };
        drive(&mut sweep, Event::Start { now_ms: 0 }, &mut c).unwrap().unwrap();
        drive(&mut sweep, Event::Trigger, &mut c).unwrap().unwrap();
        assert_eq!(c.finished, Some((State::Failed, 0)));
        let mut sweep = Sweep::new(Mode::Step, 5, 0);
        let mut dead = Fake { broken_light: true, ..Fake::default() };
        assert!(matches!(drive(&mut sweep, Event::Start { now_ms: 0 }, &mut dead), Err(ApplianceError::Hw(_))));
    }
}
