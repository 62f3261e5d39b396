//! Starting the page: beside the appliance (`serve`) or over one stored session (`view`).

use super::CliResult;
use probelight::appliance::live::{self, Live};
use probelight::appliance::Appliance;
use probelight::session::store::Store;
use probelight::session::Session;
use probelight::web::service::{Running, Server};
use probelight::web::{auth, Web};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Binds the page for `serve` and tells the console where it is and the token actions need.
/// No address bound is not an error: the box works without its page.
pub fn start_for_serve(
    app: &mut Appliance,
    sessions: &Path,
    listen: &[String],
    token: Option<String>,
) -> Result<(Option<Live>, Option<Running>), Box<dyn std::error::Error + Send + Sync>> {
    if listen.is_empty() {
        return Ok((None, None));
    }
    let (server, failed) = Server::bind(listen);
    for (spec, why) in failed {
        app.announce(format!("warning web {spec}: {why}"));
    }
    if server.is_empty() {
        return Ok((None, None));
    }
    let token = match token {
        Some(t) => t,
        None => auth::generate()?,
    };
    let (mut live, handle) = live::channel();
    live.hide(&token);
    let web = Web::new(Store::new(sessions.to_owned())?, None, Some(token.clone()), Some(handle));
    let running = server.spawn(Arc::new(web))?;
    for a in &running.addrs {
        app.announce(format!("web http://{a}/ token {token}"));
    }
    Ok((Some(live), Some(running)))
}

/// `probelight view SESSION`: the pages over one session, read-only, until Ctrl-C.
pub fn view(session: &Path, listen: &[String]) -> CliResult {
    Session::open_read_only(session)?;
    let name = session
        .file_name()
        .and_then(|n| n.to_str())
        .filter(|n| probelight::console::command::valid_name(n).is_ok())
        .ok_or_else(|| {
            format!(
                "{}: the page serves sessions whose folder name is 1–64 of A-Z a-z 0-9 . _ - (rename the folder)",
                session.display()
            )
        })?
        .to_owned();
    let root = session.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let (server, failed) = Server::bind(listen);
    for (spec, why) in &failed {
        eprintln!("warning: cannot listen on {spec}: {why}");
    }
    if server.is_empty() {
        return Err("no address to listen on: give --listen ADDR:PORT".into());
    }
    let web = Web::new(Store::new(root.to_owned())?, Some(name.clone()), None, None);
    let running = server.spawn(Arc::new(web))?;
    for a in &running.addrs {
        println!("viewing {name} at http://{a}/ (Ctrl-C to stop)");
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, stop.clone())?;
    }
    while !stop.load(Ordering::SeqCst) {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    running.shutdown();
    Ok(())
}
