//! The console's operations on a session: train, relight, the probe box, selecting and
//! deleting sessions, the coverage map.

use super::{io_reply, Appliance};
use crate::base::Rect;
use crate::console::{Code, Reply};
use crate::pipeline::relight::{self, ProbeSource, Trained};
use crate::pipeline::train::{self, TrainOptions};
use crate::session::SessionError;
use std::path::PathBuf;
use std::time::Duration;

/// Why a relight asked on the console failed.
#[derive(Debug, thiserror::Error)]
enum ConsoleRelightError {
    #[error("the session has no captures")]
    NoCaptures,
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Relight(#[from] relight::RelightError),
    #[error("{path}: {source}")]
    Dir { path: PathBuf, source: std::io::Error },
}

impl Appliance {
    pub(in crate::appliance) fn train(&mut self, rank: Option<u32>) -> Reply {
        if self.sweeping() {
            return Reply::err(Code::State, "a sweep is running; `sweep stop` first");
        }
        let budget = self.board.storage.band_budget_mib << 20;
        let session = match self.existing_session() {
            Ok(s) => s,
            Err(r) => return r,
        };
        let opts = TrainOptions {
            rank: rank.map_or(train::Rank::Auto, |r| train::Rank::Fixed(r as usize)),
            band_budget: budget,
            ..TrainOptions::default()
        };
        match train::train(session, &opts) {
            Ok(r) => {
                let b = &r.calibration.ball;
                let text = format!(
                    "trained n={} k={} in {:.1} s; ball {} exponent {:.0} explains {:.1}%",
                    r.meta.n,
                    r.meta.k,
                    r.calibration.seconds + r.prior_seconds + r.factor_seconds + r.eta_seconds,
                    b.preset,
                    b.exponent,
                    100.0 * b.explained
                );
                self.events.push(text.clone());
                Reply::ok(text)
            }
            Err(e) => Reply::err(Code::Train, e.to_string()),
        }
    }

    pub(in crate::appliance) fn relight(&mut self, source: ProbeSource, kind: &str) -> Reply {
        let opts = relight::RelightOptions { eta: self.eta, ..relight::RelightOptions::default() };
        let number = self.relit + 1;
        let session = match self.existing_session() {
            Ok(s) => s,
            Err(r) => return r,
        };
        let trained = match Trained::load(session) {
            Ok(t) => t,
            Err(SessionError::NotTrained { .. }) => {
                return Reply::err(Code::State, "the session is not trained yet: type `train`")
            }
            Err(e) => return Reply::err(Code::State, e.to_string()),
        };
        let result = (|| -> Result<(PathBuf, relight::Relit), ConsoleRelightError> {
            let grid = match &source {
                ProbeSource::Image(p) if p.as_os_str() == "last-probe" => {
                    let last = session.captures.len().checked_sub(1).ok_or(ConsoleRelightError::NoCaptures)?;
                    session.probe(last)?
                }
                other => relight::probe_grid(session, &trained, other)?,
            };
            let dir = session.dir.join("relit");
            std::fs::create_dir_all(&dir).map_err(|source| ConsoleRelightError::Dir { path: dir.clone(), source })?;
            let name = format!("{kind}-{number}.png");
            let relit = relight::relight_grid(session, &trained, &source, &grid, &opts, &dir.join(&name))?;
            Ok((PathBuf::from("relit").join(name), relit))
        })();
        match result {
            Ok((rel, relit)) => {
                self.relit += 1;
                let warning = relit.warning().map_or(String::new(), |w| format!(" (warning: {w})"));
                let sum = if relit.solved.sum == crate::solver::SumRule::Free {
                    " (Σλ fitted: the probe's power is not the captures')"
                } else {
                    ""
                };
                Reply::ok(format!("wrote {}{sum}{warning}", rel.display()))
            }
            Err(e) => Reply::err(Code::Relight, e.to_string()),
        }
    }

    /// `probe box [X Y SIZE]`: the new session's probe box, given or found in a frame.
    pub(in crate::appliance) fn set_probe_box(&mut self, b: Option<[u32; 4]>) -> Reply {
        let name = self.current_name();
        if self.session.as_ref().is_some_and(|s| !s.captures.is_empty()) || self.store.exists(&name) {
            return Reply::err(Code::State, "this session already has its probe box; select a new session");
        }
        self.press_starts_new = false;
        let bx = match b {
            Some([x, y, w, h]) => Rect { x, y, w, h },
            None => {
                let timeout = Duration::from_millis(self.board.camera.frame_timeout_ms);
                let cam = match self.open_camera() {
                    Ok(c) => c,
                    Err(r) => return r,
                };
                match crate::appliance::setup::locate_probe(cam.as_mut(), timeout) {
                    Ok(Some(found)) => found,
                    Ok(None) => return Reply::err(Code::Probe, "could not find the ball; give `probe box X Y SIZE`"),
                    Err(e) => return Reply::err(Code::Camera, e.to_string()),
                }
            }
        };
        match self.session(Some(bx)) {
            Ok(_) => Reply::ok(format!("probe box {bx}")),
            Err(r) => r,
        }
    }

    /// `session NAME`: the session the next sweep, train and relight use.
    pub(in crate::appliance) fn select(&mut self, name: String) -> Reply {
        if self.sweeping() {
            return Reply::err(Code::State, "a sweep is running");
        }
        self.current = Some(name.clone());
        self.press_starts_new = false;
        self.forget_session();
        Reply::ok(format!("session={name}"))
    }

    /// `session delete NAME`.
    pub(in crate::appliance) fn delete(&mut self, name: String) -> Reply {
        let is_current = self.current.as_deref() == Some(name.as_str());
        if is_current && self.sweeping() {
            return Reply::err(Code::State, "cannot delete the session being captured");
        }
        if !self.store.exists(&name) {
            return Reply::err(Code::Name, format!("no session `{name}`"));
        }
        if is_current {
            self.current = None;
            self.forget_session();
        }
        match self.store.delete(&name) {
            Ok(()) => Reply::ok(format!("deleted {name}")),
            Err(e) => io_reply(e),
        }
    }

    pub(in crate::appliance) fn write_coverage(&mut self) -> Result<PathBuf, Reply> {
        let Some(name) = self.current.as_deref().filter(|n| self.store.exists(n)) else {
            return Err(Reply::err(Code::State, "no session yet: press the button or type `sweep start`"));
        };
        let path = self.store.path(name).join("coverage.png");
        crate::image_io::save_preview(&path, &self.coverage.figure(), 1.0).map_err(io_reply)?;
        Ok(path)
    }
}
