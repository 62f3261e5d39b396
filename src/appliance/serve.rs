//! `probelight serve`: the appliance. One loop reads console bytes, polls the button, paces the
//! sweep, pings the watchdog and watches for SIGTERM. Captures run inside the loop, so when a
//! stop is asked for no capture is half done: a capture is either acknowledged (its log record is
//! on disk) or was never started.

use super::app::{io_reply, Appliance};
use super::config::Settings;
use super::live::Live;
use super::notify::Notifier;
use super::sweep::Event;
use super::Clock;
use crate::console::command::{Command, SweepCmd};
use crate::console::transport::ConsoleIo;
use crate::console::Code;
use crate::console::{event, Console, Handler, Reply};
use crate::hw::Button;
use crate::pipeline::relight::ProbeSource;
use crate::session::store::Store;
use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

impl Handler for Appliance {
    fn handle(&mut self, cmd: Command) -> Reply {
        match cmd {
            Command::Help(_) => crate::console::help(None),
            Command::Status => Reply::ok(self.status_line()),
            Command::Sweep(SweepCmd::Start { interval_ms, step, captures }) => {
                self.start_sweep(interval_ms, step, captures)
            }
            Command::Sweep(SweepCmd::Pause) => self.apply(Event::Pause),
            Command::Sweep(SweepCmd::Resume) => self.apply(Event::Resume { now_ms: self.clock.now_ms() }),
            Command::Sweep(SweepCmd::Stop) => self.apply(Event::Stop),
            Command::Capture => self.apply(Event::Trigger),
            Command::Rect(b) => self.set_probe_box(b),
            Command::Train { rank } => self.train(rank),
            Command::RelightLight { direction, spread_deg } => {
                self.relight(ProbeSource::Light { direction, spread_deg: spread_deg.unwrap_or(0.0) }, "light")
            }
            Command::RelightEnvmap(name) => match envmap_source(&self.store, name.clone()) {
                Ok(source) => self.relight(source, &format!("envmap-{name}")),
                Err(r) => r,
            },
            Command::RelightLastProbe => self.relight(ProbeSource::Image("last-probe".into()), "last-probe"),
            Command::Eta(v) => {
                self.eta = v;
                Reply::ok(format!("eta={}", self.eta))
            }
            Command::Sessions => match self.store.list() {
                Ok(names) => Reply::ok(names.join(" ")),
                Err(e) => io_reply(e),
            },
            Command::SessionSelect(name) => self.select(name),
            Command::SessionDelete(name) => self.delete(name),
            Command::ConfigGet(key) => Settings { board: &mut self.board, echo: &mut self.echo }.get(&key),
            Command::ConfigSet(key, value) => {
                Settings { board: &mut self.board, echo: &mut self.echo }.set(&key, &value)
            }
            Command::Coverage => match self.write_coverage() {
                Ok(_) => Reply::ok(format!(
                    "lit={:.0}% captures={} file=coverage.png",
                    100.0 * self.coverage.lit_share(),
                    self.coverage.captures
                )),
                Err(r) => r,
            },
        }
    }
}

/// Runs the appliance until SIGTERM (`stop`) or the console closes.
pub fn run(
    app: &mut Appliance,
    io: &mut dyn ConsoleIo,
    button: &mut dyn Button,
    notifier: &mut Notifier,
    stop: &AtomicBool,
    mut live: Option<&mut Live>,
) -> io::Result<()> {
    let mut console = Console::default();
    let mut buf = [0u8; 256];
    io.write(&event("ready"))?;
    notifier.ready();
    let mut last_status = String::new();
    while !stop.load(Ordering::SeqCst) {
        let Some(n) = io.read(&mut buf, Duration::from_millis(20))? else { break };
        let mut out = Vec::new();
        console.echo = app.echo;
        console.feed(&buf[..n], app, &mut out);
        match button.poll(Duration::ZERO) {
            Ok(Some(p)) => app.on_press(p),
            Ok(None) => {}
            Err(e) => tracing::warn!(%e, "button"),
        }
        if let Some(l) = live.as_deref_mut() {
            l.run_jobs(app);
        }
        app.tick();
        let events = app.take_events();
        for e in &events {
            out.extend(event(e));
        }
        if let Some(l) = live.as_deref_mut() {
            l.publish(app, &events);
        }
        if !out.is_empty() {
            io.write(&out)?;
        }
        notifier.tick();
        let status = app.status_line();
        if status != last_status {
            notifier.status(&status);
            last_status = status;
        }
    }
    notifier.stopping();
    app.shutdown();
    let mut out = Vec::new();
    for e in app.take_events() {
        out.extend(event(&e));
    }
    out.extend(event("stopped"));
    io.write(&out)
}

/// The probe source for `relight envmap NAME`: a built-in map, or `NAME.hdr` in the store's
/// `envmaps/` directory.
fn envmap_source(store: &Store, name: String) -> Result<ProbeSource, Reply> {
    if crate::probe::envmap::BUILTIN.iter().any(|(n, _)| *n == name) {
        return Ok(ProbeSource::BuiltinEnvmap { name, yaw: 0.0 });
    }
    let path = store.root().join("envmaps").join(format!("{name}.hdr"));
    if !path.exists() {
        let built_in: Vec<&str> = crate::probe::envmap::BUILTIN.iter().map(|(n, _)| *n).collect();
        return Err(Reply::err(Code::Name, format!("no environment map `{name}` (built in: {})", built_in.join(", "))));
    }
    Ok(ProbeSource::Envmap { path, yaw: 0.0 })
}
