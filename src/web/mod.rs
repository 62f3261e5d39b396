//! The page on the box: `probelight serve` (the appliance, live) and `probelight view SESSION`
//! (one session, on a laptop) answer HTTP with plain HTML, CSS and JavaScript built into the
//! binary, and a small JSON and image API under `/api/`.
//!
//! * [`message`]: a request as the routes see it and their response; [`service`]: the
//!   server (hyper on a current-thread runtime), its limits, and where each route runs.
//! * [`routes`]: every path and parameter checked into a [`routes::Route`].
//! * [`relight`]: a session's preview factors held in memory, relit per request.
//! * [`auth`]: the token actions need; pages that only read need none.
//!
//! The page follows the box through `/api/events`, the status as server-sent events (one each
//! time it changes), so a tab costs one idle connection instead of a request every 500 ms.
//!
//! Actions (start and stop a sweep, train, select, delete) are console commands carried out on
//! the appliance's own loop ([`crate::appliance::live`]); the page never touches a session the
//! appliance is writing except through read-only opens.

pub mod auth;
mod images;
pub mod listen;
pub mod message;
pub mod relight;
pub mod routes;
pub mod service;

use crate::appliance::live::{LiveError, LiveHandle};
use crate::console::command::{Command, SweepCmd};
use crate::console::{Code, Reply};
use crate::session::store::Store;
use crate::session::Session;
use message::{Head, Request, Response};
use routes::{Action, Route};
use std::sync::Mutex;
use std::time::Duration;

const INDEX: &str = include_str!("assets/index.html");
const APP_JS: &str = include_str!("assets/app.js");
const STYLE: &str = include_str!("assets/style.css");

/// How long an action may wait for the appliance (a training runs for tens of seconds).
const TRAIN_WAIT: Duration = Duration::from_secs(30 * 60);
const ACTION_WAIT: Duration = Duration::from_secs(60);

/// The last thumbnail made: (session, capture seq) and its JPEG.
type Thumb = Option<((String, u32), Vec<u8>)>;

/// What the page serves.
pub struct Web {
    store: Store,
    /// `view SESSION`: only this session is shown.
    only: Option<String>,
    /// Actions need it; `None` refuses every action.
    token: Option<String>,
    /// The running appliance (`serve`); `None` for `view`.
    live: Option<LiveHandle>,
    relights: relight::Cache,
    thumb: Mutex<Thumb>,
}

impl Web {
    pub fn new(store: Store, only: Option<String>, token: Option<String>, live: Option<LiveHandle>) -> Self {
        Web { store, only, token, live, relights: relight::Cache::default(), thumb: Mutex::new(None) }
    }

    fn visible(&self, name: &str) -> Result<(), Response> {
        let shown = self.only.as_deref().is_none_or(|o| o == name);
        if shown && self.store.exists(name) {
            Ok(())
        } else {
            Err(Response::text(404, format!("no session `{name}`")))
        }
    }

    fn open(&self, name: &str) -> Result<Session, Response> {
        self.visible(name)?;
        Session::open_read_only(&self.store.path(name)).map_err(|e| Response::text(500, e.to_string()))
    }

    fn status(&self) -> Response {
        Response::json(&status_value(self.live.as_ref(), self.token.is_some(), self.only.as_deref()))
    }

    fn coverage(&self) -> Response {
        let Some(live) = &self.live else {
            return Response::text(404, "no sweep here: `probelight view` shows a stored session");
        };
        match images::png8(&live.snapshot().coverage.figure()) {
            Ok(bytes) => Response::new(200, "image/png", bytes),
            Err(e) => Response::text(500, e.to_string()),
        }
    }

    fn sessions(&self) -> Response {
        let names = match &self.only {
            Some(o) => vec![o.clone()],
            None => match self.store.list() {
                Ok(n) => n,
                Err(e) => return Response::text(500, e.to_string()),
            },
        };
        let list: Vec<serde_json::Value> = names.iter().filter_map(|n| self.summary(n, false).ok()).collect();
        Response::json(&list)
    }

    /// A session's summary; with `lights`, each capture's fitted light.
    fn summary(&self, name: &str, lights: bool) -> Result<serde_json::Value, Response> {
        let s = self.open(name)?;
        let meta = crate::session::factors::load_meta(&s.dir).ok();
        let cal = crate::pipeline::calib::load(&s).ok().flatten();
        let mut v = serde_json::json!({
            "name": name,
            "captures": s.captures.len(),
            "width": s.manifest.width,
            "height": s.manifest.height,
            "trained": meta.is_some(),
            "rank": meta.as_ref().map(|m| m.k),
            "session_eta": meta.as_ref().and_then(|m| m.session_eta),
            "ball": cal.as_ref().map(|c| c.ball.summary()),
        });
        if lights {
            v["lights"] = cal
                .as_ref()
                .map(|c| {
                    c.ball
                        .lights
                        .iter()
                        .map(|l| {
                            serde_json::json!({
                                "direction": [l.direction.x, l.direction.y, l.direction.z],
                                "spread_deg": l.spread_deg,
                                "colour": l.colour,
                                "power": l.power,
                            })
                        })
                        .collect::<Vec<_>>()
                })
                .into();
        }
        Ok(v)
    }

    /// A capture's thumbnail (the last capture when `capture` is `None`), cached by seq.
    fn thumb(&self, name: &str, capture: Option<usize>) -> Response {
        let s = match self.open(name) {
            Ok(s) => s,
            Err(r) => return r,
        };
        let Some(i) = capture.or_else(|| s.captures.len().checked_sub(1)) else {
            return Response::text(404, format!("session `{name}` has no captures yet"));
        };
        let Some(rec) = s.captures.get(i) else {
            return Response::text(404, format!("session `{name}` has {} captures", s.captures.len()));
        };
        let key = (name.to_owned(), rec.seq);
        let mut cached = self.thumb.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some((k, bytes)) = cached.as_ref() {
            if *k == key {
                return Response::new(200, "image/jpeg", bytes.clone());
            }
        }
        let frame = match s.frame_reader(i).and_then(|mut r| Ok(r.read_all()?)) {
            Ok(f) => f,
            Err(e) => return Response::text(500, e.to_string()),
        };
        match images::encode(&images::shrink(&frame, images::THUMB_SIDE), routes::Format::Jpeg) {
            Ok(bytes) => {
                *cached = Some((key, bytes.clone()));
                Response::new(200, "image/jpeg", bytes).with("X-Capture", rec.seq.to_string())
            }
            Err(e) => Response::text(500, e.to_string()),
        }
    }

    fn last_capture(&self) -> Response {
        match &self.live {
            Some(live) => self.thumb(&live.snapshot().view.session, None),
            None => Response::text(404, "no sweep here: `probelight view` shows a stored session"),
        }
    }

    fn envmaps(&self) -> Response {
        let mut names: Vec<String> = crate::probe::envmap::BUILTIN.iter().map(|(n, _)| (*n).to_owned()).collect();
        names.extend(relight::stored_envmaps(&self.store));
        Response::json(&names)
    }

    fn action(&self, head: &Head, action: &Action) -> Response {
        let (Some(live), Some(token)) = (&self.live, &self.token) else {
            return Response::text(403, "this page is read-only: actions run on the box (`probelight serve`)");
        };
        let Some(given) = head.header("x-token") else {
            return Response::text(401, "this action needs the token the box's console shows (header X-Token)");
        };
        if !auth::matches(token, given) {
            return Response::text(403, "wrong token: the box's console shows it when `serve` starts");
        }
        let (cmd, wait) = match action {
            Action::SweepStart => {
                (Command::Sweep(SweepCmd::Start { interval_ms: None, step: false, captures: None }), ACTION_WAIT)
            }
            Action::SweepStop => (Command::Sweep(SweepCmd::Stop), ACTION_WAIT),
            Action::Train => (Command::Train { rank: None }, TRAIN_WAIT),
            Action::Select(n) => (Command::SessionSelect(n.clone()), ACTION_WAIT),
            Action::Delete(n) => (Command::SessionDelete(n.clone()), ACTION_WAIT),
        };
        match live.command(cmd, wait) {
            Ok(reply) => {
                if let Action::Delete(n) = action {
                    self.relights.forget(n);
                }
                reply_response(&reply)
            }
            Err(e @ LiveError::Busy) => Response::text(503, e.to_string()),
            Err(e) => Response::text(500, e.to_string()),
        }
    }
}

/// What `/api/status` answers: the appliance's snapshot (`serve`) or the one session shown
/// (`view`), and whether actions are open.
fn status_value(live: Option<&LiveHandle>, actions: bool, only: Option<&str>) -> serde_json::Value {
    match live {
        Some(live) => {
            let mut v = serde_json::to_value(live.snapshot()).unwrap_or_default();
            v["mode"] = "serve".into();
            v["actions"] = actions.into();
            v
        }
        None => serde_json::json!({ "mode": "view", "session": only, "actions": false }),
    }
}

/// A console reply as a response: `ok` is 200, a state conflict 409, a bad name 404.
fn reply_response(reply: &Reply) -> Response {
    match reply {
        Reply::Ok(t) => Response::text(200, t.clone()),
        Reply::Err { code, message } => {
            let status = match code {
                Code::State => 409,
                Code::Name => 404,
                Code::Range | Code::Syntax => 400,
                _ => 500,
            };
            Response::text(status, format!("{code}: {message}"))
        }
    }
}

impl service::Handler for Web {
    fn max_body(&self, head: &Head) -> usize {
        routes::max_body(head)
    }

    fn work(&self, head: &Head) -> service::Work {
        match routes::route(head) {
            // A refusal, a file built in, the status: answered at once.
            Err(_) | Ok(Route::Asset(_) | Route::Status | Route::Events) => service::Work::Inline,
            Ok(Route::Relight { .. }) => service::Work::Exclusive,
            Ok(_) => service::Work::Blocking,
        }
    }

    fn events(&self, head: &Head) -> Option<service::EventSource> {
        if !matches!(routes::route(head), Ok(Route::Events)) {
            return None;
        }
        let (live, actions, only) = (self.live.clone(), self.token.is_some(), self.only.clone());
        let mut last = String::new();
        Some(Box::new(move || {
            let now = status_value(live.as_ref(), actions, only.as_deref()).to_string();
            (now != last).then(|| {
                last.clone_from(&now);
                now
            })
        }))
    }

    fn handle(&self, req: &Request) -> Response {
        let route = match routes::route(&req.head) {
            Ok(r) => r,
            Err(refusal) => return refusal.into(),
        };
        match route {
            Route::Asset("index.html") => Response::new(200, "text/html; charset=utf-8", INDEX.into()),
            Route::Asset("app.js") => Response::new(200, "text/javascript; charset=utf-8", APP_JS.into()),
            Route::Asset(_) => Response::new(200, "text/css; charset=utf-8", STYLE.into()),
            Route::Status | Route::Events => self.status(),
            Route::Coverage => self.coverage(),
            Route::LastCapture => self.last_capture(),
            Route::Sessions => self.sessions(),
            Route::Session(name) => match self.summary(&name, true) {
                Ok(v) => Response::json(&v),
                Err(r) => r,
            },
            Route::Thumb { session, capture } => self.thumb(&session, capture),
            Route::Envmaps => self.envmaps(),
            Route::Relight { session, spec } => match self.open(&session) {
                Ok(s) => self.relights.relight(&self.store, &s, &session, &spec, &req.body),
                Err(r) => r,
            },
            Route::Action(a) => self.action(&req.head, &a),
        }
    }
}
