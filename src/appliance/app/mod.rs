//! The appliance's application layer: one session store, the current session, the camera, the
//! indicator, the sweep and its coverage, and the operations the console offers on them (sweep,
//! capture, probe box, train, relight, sessions). [`super::serve`] is the console loop over it;
//! captures go through the one sweep driver ([`super::drive`]) like `probelight sweep`'s.

use super::coverage::Coverage;
use super::sweep::{Event, Mode, State, Sweep};
use super::{capture, Carrier, Clock, RealClock, Rig};
use crate::base::Rect;
use crate::board::{Board, SweepMode};
use crate::camera::lock::ExposureLock;
use crate::camera::sensor_profile::SensorProfile;
use crate::camera::{self, Camera, CameraSpec};
use crate::console::{Code, Reply};
use crate::hw::{Indicator, Press, Signal};
use crate::pipeline::relight;
use crate::session::store::Store;
use crate::session::Session;
use crate::session::SessionError;
use std::path::PathBuf;
use std::time::Duration;

mod operations;

/// The appliance's state behind the console and the button.
pub struct Appliance {
    pub(super) board: Board,
    camera_spec: CameraSpec,
    profile: SensorProfile,
    pub(super) store: Store,
    /// The session sweeps, train and relight use; `None` until one exists or is chosen.
    current: Option<String>,
    /// The next button press starts a new session rather than adding to the current one: at
    /// start and after every sweep, until a session is chosen on the console.
    press_starts_new: bool,
    session: Option<Session>,
    camera: Option<Box<dyn Camera>>,
    indicator: Box<dyn Indicator>,
    /// The last signal given to the indicator.
    shown: Signal,
    sweep: Option<Sweep>,
    pub(super) coverage: Coverage,
    rejected: u64,
    pub(super) eta: relight::EtaChoice,
    pub(super) clock: RealClock,
    events: Vec<String>,
    relit: u32,
    pub echo: bool,
}

pub(super) fn io_reply(e: impl std::fmt::Display) -> Reply {
    Reply::err(Code::Io, e.to_string())
}

/// Why the appliance could not start: its board's sensor profile, or its session store.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error(transparent)]
    Board(#[from] crate::board::BoardError),
    #[error(transparent)]
    Store(#[from] SessionError),
}

impl Appliance {
    pub fn new(
        board: Board,
        sessions_root: PathBuf,
        camera_spec: CameraSpec,
        indicator: Box<dyn Indicator>,
    ) -> Result<Self, StartError> {
        let profile = board.sensor_profile()?;
        let store = Store::new(sessions_root)?;
        let current = store.newest()?;
        Ok(Appliance {
            board,
            camera_spec,
            profile,
            store,
            current,
            press_starts_new: true,
            session: None,
            camera: None,
            indicator,
            shown: Signal::Idle,
            sweep: None,
            coverage: Coverage::default(),
            rejected: 0,
            eta: relight::EtaChoice::Session,
            clock: RealClock::default(),
            events: Vec::new(),
            relit: 0,
            echo: true,
        })
    }

    /// Queues an event line for the console (written after `ready`, when queued before the
    /// loop starts).
    pub fn announce(&mut self, line: String) {
        self.events.push(line);
    }

    /// Event lines waiting to be written.
    pub fn take_events(&mut self) -> Vec<String> {
        std::mem::take(&mut self.events)
    }

    fn sweeping(&self) -> bool {
        self.sweep.as_ref().is_some_and(|s| !s.finished())
    }

    /// The current session's name, a new dated one if there is none yet.
    fn current_name(&mut self) -> String {
        let name = self.current.clone().unwrap_or_else(|| self.store.dated_name(unix_now()));
        self.current = Some(name.clone());
        name
    }

    fn session_dir(&mut self) -> PathBuf {
        let name = self.current_name();
        self.store.path(&name)
    }

    fn open_camera(&mut self) -> Result<&mut Box<dyn Camera>, Reply> {
        if self.camera.is_none() {
            let mut cam =
                camera::open(&self.camera_spec, &self.profile).map_err(|e| Reply::err(Code::Camera, e.to_string()))?;
            cam.start(&self.board.camera_settings()).map_err(|e| Reply::err(Code::Camera, e.to_string()))?;
            self.camera = Some(cam);
        }
        self.camera.as_mut().ok_or_else(|| Reply::err(Code::Camera, "no camera"))
    }

    /// The current session, opened or created. A new one takes `probe_box`, else the
    /// recording's, else the ball found in the camera's view (the indicator says when it is
    /// not found).
    fn session(&mut self, probe_box: Option<Rect>) -> Result<&mut Session, Reply> {
        if self.session.is_none() {
            let dir = self.session_dir();
            let new = !crate::session::store::is_session(&dir);
            let probe_box = match probe_box {
                None if new && self.camera_spec.hints().probe_box.is_none() => Some(self.locate_ball()?),
                given => given,
            };
            let s = super::setup::open_or_create(
                &dir,
                (self.board.camera.width, self.board.camera.height),
                &self.camera_spec,
                probe_box,
                None,
                format!("probelight serve on {}", self.board.name),
                "`probe box X Y SIZE` or `probe box auto`",
            )
            .map_err(|e| match e {
                super::setup::SetupError::Session(e) => io_reply(e),
                super::setup::SetupError::NoProbeBox { .. } => Reply::err(Code::State, e.to_string()),
                other => Reply::err(Code::Range, other.to_string()),
            })?;
            self.session = Some(s);
        }
        self.session.as_mut().ok_or_else(|| Reply::err(Code::State, "no session"))
    }

    /// The current session if it exists (train and relight never create one).
    fn existing_session(&mut self) -> Result<&mut Session, Reply> {
        let exists = self.session.is_some() || self.current.as_deref().is_some_and(|n| self.store.exists(n));
        if !exists {
            return Err(Reply::err(Code::State, "no session yet: press the button or type `sweep start`"));
        }
        self.session(None)
    }

    /// The ball in the camera's next frames, for a new session; when it is not there the
    /// indicator shows [`Signal::NoBall`] and the reply says what to do.
    fn locate_ball(&mut self) -> Result<Rect, Reply> {
        let timeout = Duration::from_millis(self.board.camera.frame_timeout_ms);
        let cam = self.open_camera()?;
        match super::setup::locate_probe(cam.as_mut(), timeout) {
            Ok(Some(found)) => Ok(found),
            Ok(None) => {
                let _ = Carrier::signal(self, Signal::NoBall);
                Err(Reply::err(
                    Code::Probe,
                    "ball not found in the camera's view: put the whole ball in the frame and press again, or give `probe box X Y SIZE`",
                ))
            }
            Err(e) => Err(Reply::err(Code::Camera, e.to_string())),
        }
    }

    /// Feeds the sweep one event and carries out what it asks for.
    pub(super) fn apply(&mut self, ev: Event) -> Reply {
        let Some(mut sweep) = self.sweep.take() else {
            return Reply::err(Code::State, "no sweep; `sweep start`");
        };
        let result = super::drive(&mut sweep, ev, self);
        self.sweep = Some(sweep);
        match result {
            Ok(Ok(())) => Reply::ok(self.status_line()),
            Ok(Err(state)) => Reply::err(Code::State, format!("not now: the sweep is {state:?}")),
            Err(e) => io_reply(e),
        }
    }

    fn capture_one(&mut self) -> Event {
        let probe_box = match self.session(None) {
            Ok(s) => s.manifest.probe_box,
            Err(r) => {
                self.events.push(format!("error {r}"));
                return Event::CaptureFailed;
            }
        };
        if self.open_camera().is_err() || probe_box.is_none() {
            self.events.push("error camera unavailable".into());
            return Event::CaptureFailed;
        }
        let (Some(cam), Some(session), Some(bx)) = (self.camera.as_mut(), self.session.as_mut(), probe_box) else {
            return Event::CaptureFailed;
        };
        let mut rig = Rig {
            camera: cam.as_mut(),
            indicator: self.indicator.as_mut(),
            session,
            lock: ExposureLock::new(self.board.camera_settings()),
            probe_box: bx,
            max_rejected: self.board.camera.max_rejected,
            frame_timeout: Duration::from_millis(self.board.camera.frame_timeout_ms),
        };
        match capture(&mut rig, &mut self.rejected, &mut self.coverage) {
            Ok(record) => {
                self.events.push(format!("captured {}", record.seq));
                Event::Stored { now_ms: self.clock.now_ms() }
            }
            Err(crate::appliance::ApplianceError::Camera(crate::camera::CameraError::Exhausted { after })) => {
                self.events.push(format!("note the recording ran out after {after} frames"));
                Event::Stop
            }
            Err(e) => {
                self.events.push(format!("error {e}"));
                Event::CaptureFailed
            }
        }
    }

    pub(super) fn start_sweep(&mut self, interval_ms: Option<u32>, step: bool, captures: Option<u32>) -> Reply {
        if self.sweeping() {
            return Reply::err(Code::State, "a sweep is running; `sweep stop` first");
        }
        let already = match self.session(None) {
            Ok(s) => s.captures.len(),
            Err(r) => return r,
        };
        if let Err(r) = self.open_camera() {
            return r;
        }
        if let (Some(session), Some(cam)) = (self.session.as_mut(), self.camera.as_ref()) {
            match super::setup::note_exposure(session, cam.as_ref()) {
                Ok(true) => self
                    .events
                    .push(format!("warning {} cannot lock its exposure; session recorded as unlocked", cam.describe())),
                Ok(false) => {}
                Err(e) => return io_reply(e),
            }
        }
        let mode = if step || (interval_ms.is_none() && self.board.sweep.mode == SweepMode::Step) {
            Mode::Step
        } else {
            Mode::Continuous { interval_ms: interval_ms.map_or(self.board.sweep.interval_ms, u64::from) }
        };
        let target = captures.map_or(self.board.sweep.captures, |n| n as usize);
        self.sweep = Some(Sweep::new(mode, already + target, already));
        self.rejected = 0;
        self.apply(Event::Start { now_ms: self.clock.now_ms() })
    }

    /// Continuous sweeps: a capture when one is due.
    pub fn tick(&mut self) {
        let due = self.sweep.as_ref().and_then(Sweep::next_due_ms);
        if due.is_some_and(|d| self.clock.now_ms() >= d) {
            let now = self.clock.now_ms();
            let _ = self.apply(Event::Tick { now_ms: now });
        }
    }

    /// Short press: start a sweep (into a new session named by the date and time, unless one
    /// was chosen on the console since the last sweep), or take a capture in step mode. Long
    /// press: stop and train.
    pub fn on_press(&mut self, press: Press) {
        let reply = match (press, self.sweeping()) {
            (Press::Short, false) => self.start_new_sweep(),
            (Press::Short, true) => self.apply(Event::Trigger),
            (Press::Long, running) => {
                if running {
                    let _ = self.apply(Event::Stop);
                }
                self.train(None)
            }
        };
        self.events.push(format!("button {press:?} {reply}").to_lowercase());
    }

    fn start_new_sweep(&mut self) -> Reply {
        if !self.press_starts_new && self.current.is_some() {
            return self.start_sweep(None, false, None);
        }
        let before = self.current.replace(self.store.dated_name(unix_now()));
        self.forget_session();
        let reply = self.start_sweep(None, false, None);
        if matches!(reply, Reply::Err { .. }) {
            // Nothing was created: the previous session stays the current one.
            self.current = before;
            self.forget_session();
        }
        reply
    }

    /// Drops what belongs to the current session (it is opened again when next used).
    fn forget_session(&mut self) {
        self.session = None;
        self.sweep = None;
        self.coverage = Coverage::default();
    }

    /// The current session's name as `status` shows it (`(new)` before there is one).
    fn current_label(&self) -> &str {
        self.current.as_deref().unwrap_or("(new)")
    }

    pub(super) fn status_line(&self) -> String {
        let (state, taken, target) = self.sweep.as_ref().map_or((State::Idle, 0, 0), |s| (s.state, s.taken, s.target));
        format!(
            "state={} captures={taken}/{target} rejected={} session={} eta={} lit={:.0}%",
            format!("{state:?}").to_lowercase(),
            self.rejected,
            self.current_label(),
            self.eta,
            100.0 * self.coverage.lit_share()
        )
    }

    /// What [`super::live::Live`] publishes.
    pub fn view(&self) -> super::live::View {
        let (state, taken, target) = self.sweep.as_ref().map_or((State::Idle, 0, 0), |s| (s.state, s.taken, s.target));
        super::live::View {
            status: self.status_line(),
            state: format!("{state:?}").to_lowercase(),
            taken,
            target,
            rejected: self.rejected,
            session: self.current_label().to_owned(),
            stored: self.session.as_ref().map_or(0, |s| s.captures.len()),
            lit_share: self.coverage.lit_share(),
            indicator: self.shown,
        }
    }

    /// The session store's root.
    pub fn store(&self) -> &Store {
        &self.store
    }

    /// Ends a running sweep and releases the camera (SIGTERM, end of input).
    pub fn shutdown(&mut self) {
        if self.sweeping() {
            let _ = self.apply(Event::Stop);
        }
        if let Some(mut c) = self.camera.take() {
            let _ = c.stop();
        }
        let _ = self.indicator.signal(Signal::Idle);
        self.shown = Signal::Idle;
    }
}

/// Seconds since 1970 (0 on a clock set before it).
fn unix_now() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs())
}

impl Carrier for Appliance {
    fn signal(&mut self, s: Signal) -> Result<(), super::ApplianceError> {
        // The console keeps working when the light does not: warn, go on.
        self.shown = s;
        if let Err(e) = self.indicator.signal(s) {
            tracing::warn!(%e, "indicator");
        }
        Ok(())
    }

    fn capture(&mut self) -> Event {
        self.capture_one()
    }

    fn finished(&mut self, state: State, taken: usize) {
        self.events.push(format!("sweep {} {taken}", format!("{state:?}").to_lowercase()));
        self.press_starts_new = true;
        let _ = self.write_coverage();
    }
}
