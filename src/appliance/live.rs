//! What the running appliance shows to other threads (the web page): a snapshot it republishes
//! from its loop, and a queue of console commands it carries out there. The appliance stays the
//! one owner of the session and the camera: a command from the page runs between two captures,
//! exactly as if it had been typed on the console.

use super::app::Appliance;
use super::coverage::Coverage;
use crate::console::command::Command;
use crate::console::{Handler, Reply};
use crate::hw::Signal;
use std::collections::VecDeque;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

/// Events the snapshot keeps (the newest).
pub const EVENTS_KEPT: usize = 64;
/// Commands that may wait for the loop at once; more are refused as busy.
const QUEUE: usize = 4;

/// The appliance as the page sees it.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Snapshot {
    /// Bumped on every change, so pollers can skip an unchanged one.
    pub version: u64,
    #[serde(flatten)]
    pub view: View,
    /// Console event lines with their number, oldest first.
    pub events: VecDeque<(u64, String)>,
    #[serde(skip)]
    pub coverage: Coverage,
}

/// A console command from another thread and where its reply goes.
struct Job {
    cmd: Command,
    reply: SyncSender<Reply>,
}

/// The appliance's end: publishes and carries out.
pub struct Live {
    shared: Arc<Mutex<Snapshot>>,
    jobs: Receiver<Job>,
    next_event: u64,
    /// Text the console may show but the snapshot must not (the page's token).
    secret: Option<String>,
}

/// The other threads' end: reads the snapshot, sends commands.
#[derive(Clone)]
pub struct LiveHandle {
    shared: Arc<Mutex<Snapshot>>,
    jobs: SyncSender<Job>,
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum LiveError {
    #[error("the appliance is busy with other commands; try again")]
    Busy,
    #[error("the appliance has stopped")]
    Stopped,
    #[error("the appliance did not answer within {0} s")]
    Timeout(u64),
}

/// A linked pair.
pub fn channel() -> (Live, LiveHandle) {
    let shared = Arc::new(Mutex::new(Snapshot::default()));
    let (tx, rx) = mpsc::sync_channel(QUEUE);
    (Live { shared: shared.clone(), jobs: rx, next_event: 0, secret: None }, LiveHandle { shared, jobs: tx })
}

fn lock(m: &Mutex<Snapshot>) -> MutexGuard<'_, Snapshot> {
    // A panicked reader leaves a snapshot that is still whole: keep using it.
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Live {
    /// Keeps `secret` out of the published events (it is replaced by `…`): the console is the
    /// trusted channel that shows the token, the page is not.
    pub fn hide(&mut self, secret: &str) {
        self.secret = Some(secret.to_owned());
    }

    /// Carries out the queued commands (without waiting for more).
    pub fn run_jobs(&mut self, app: &mut Appliance) {
        while let Ok(job) = self.jobs.try_recv() {
            let reply = app.handle(job.cmd);
            // The console sees what the page did.
            app.announce(format!("web {reply}"));
            // The asker may have given up waiting; the command still ran.
            let _ = job.reply.send(reply);
        }
    }

    /// Republishes the appliance's state with `events` (the lines just written to the console).
    pub fn publish(&mut self, app: &Appliance, events: &[String]) {
        let view = app.view();
        let mut s = lock(&self.shared);
        let changed = !events.is_empty() || s.view != view || s.coverage.captures != app.coverage.captures;
        if !changed {
            return;
        }
        for e in events {
            self.next_event += 1;
            let shown = match &self.secret {
                Some(t) if !t.is_empty() => e.replace(t.as_str(), "…"),
                _ => e.clone(),
            };
            s.events.push_back((self.next_event, shown));
            if s.events.len() > EVENTS_KEPT {
                s.events.pop_front();
            }
        }
        if s.coverage.captures != app.coverage.captures {
            s.coverage = app.coverage.clone();
        }
        s.version += 1;
        s.view = view;
    }
}

/// The appliance's state fields of a [`Snapshot`] ([`Appliance::view`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct View {
    /// `status`'s line on the console.
    pub status: String,
    pub state: String,
    pub taken: usize,
    pub target: usize,
    pub rejected: u64,
    pub session: String,
    /// Captures stored in the current session (this sweep's and earlier ones).
    pub stored: usize,
    pub lit_share: f64,
    pub indicator: Signal,
}

impl Default for View {
    fn default() -> Self {
        View {
            status: String::new(),
            state: "idle".into(),
            taken: 0,
            target: 0,
            rejected: 0,
            session: String::new(),
            stored: 0,
            lit_share: 0.0,
            indicator: Signal::Idle,
        }
    }
}

impl LiveHandle {
    /// A copy of the latest snapshot.
    pub fn snapshot(&self) -> Snapshot {
        lock(&self.shared).clone()
    }

    /// Runs `cmd` on the appliance's loop and waits up to `timeout` for its reply.
    pub fn command(&self, cmd: Command, timeout: Duration) -> Result<Reply, LiveError> {
        let (tx, rx) = mpsc::sync_channel(1);
        self.jobs.try_send(Job { cmd, reply: tx }).map_err(|e| match e {
            mpsc::TrySendError::Full(_) => LiveError::Busy,
            mpsc::TrySendError::Disconnected(_) => LiveError::Stopped,
        })?;
        rx.recv_timeout(timeout).map_err(|e| match e {
            RecvTimeoutError::Timeout => LiveError::Timeout(timeout.as_secs()),
            RecvTimeoutError::Disconnected => LiveError::Stopped,
        })
    }
}
