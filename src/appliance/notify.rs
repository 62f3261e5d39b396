//! systemd's notify protocol, spoken directly (no libsystemd): datagrams to `$NOTIFY_SOCKET`
//! (a path, or an abstract socket when it starts with `@`). `READY=1` once the appliance
//! answers, `STATUS=…` as the sweep goes, `WATCHDOG=1` at half of `$WATCHDOG_USEC`, `STOPPING=1`
//! on the way out. Without `NOTIFY_SOCKET` every call is a no-op.

use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::time::{Duration, Instant};

pub struct Notifier {
    target: Option<Target>,
    socket: Option<UnixDatagram>,
    watchdog: Option<Duration>,
    last_ping: Instant,
}

enum Target {
    Path(PathBuf),
    Abstract(Vec<u8>),
}

impl Notifier {
    /// From the environment systemd gives a `Type=notify` service.
    pub fn from_env() -> Self {
        let target = std::env::var_os("NOTIFY_SOCKET").map(|s| {
            let bytes = s.as_encoded_bytes();
            match bytes.strip_prefix(b"@") {
                Some(name) => Target::Abstract(name.to_vec()),
                None => Target::Path(PathBuf::from(s)),
            }
        });
        let watchdog =
            std::env::var("WATCHDOG_USEC").ok().and_then(|v| v.parse::<u64>().ok()).map(Duration::from_micros);
        Self::new(target, watchdog)
    }

    /// To an explicit socket path (tests).
    #[cfg(test)]
    pub fn to_path(path: PathBuf, watchdog: Option<Duration>) -> Self {
        Self::new(Some(Target::Path(path)), watchdog)
    }

    fn new(target: Option<Target>, watchdog: Option<Duration>) -> Self {
        let socket = target.as_ref().and_then(|_| UnixDatagram::unbound().ok());
        Notifier { target, socket, watchdog, last_ping: Instant::now() }
    }

    #[cfg(test)]
    pub fn enabled(&self) -> bool {
        self.socket.is_some()
    }

    fn send(&self, msg: &str) {
        let (Some(sock), Some(target)) = (&self.socket, &self.target) else { return };
        let result = match target {
            Target::Path(p) => sock.send_to(msg.as_bytes(), p),
            Target::Abstract(name) => {
                use std::os::linux::net::SocketAddrExt;
                std::os::unix::net::SocketAddr::from_abstract_name(name)
                    .and_then(|a| sock.send_to_addr(msg.as_bytes(), &a))
            }
        };
        if let Err(e) = result {
            tracing::warn!(%e, "cannot notify systemd");
        }
    }

    pub fn ready(&self) {
        self.send("READY=1");
    }

    pub fn status(&self, text: &str) {
        self.send(&format!("STATUS={}", text.replace('\n', " ")));
    }

    pub fn stopping(&self) {
        self.send("STOPPING=1");
    }

    /// Pings the watchdog if half its interval has passed; call often.
    pub fn tick(&mut self) {
        if let Some(wd) = self.watchdog {
            if self.last_ping.elapsed() >= wd / 2 {
                self.send("WATCHDOG=1");
                self.last_ping = Instant::now();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_reach_the_socket_and_the_watchdog_is_paced() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let server = UnixDatagram::bind(&path).unwrap();
        server.set_read_timeout(Some(Duration::from_secs(1))).unwrap();
        let mut n = Notifier::to_path(path, Some(Duration::from_millis(40)));
        assert!(n.enabled());
        n.ready();
        n.status("capturing 3/272");
        n.tick(); // too early: nothing
        std::thread::sleep(Duration::from_millis(25));
        n.tick();
        n.stopping();
        let mut got = Vec::new();
        let mut buf = [0u8; 128];
        for _ in 0..4 {
            let len = server.recv(&mut buf).unwrap();
            got.push(String::from_utf8_lossy(&buf[..len]).into_owned());
        }
        assert_eq!(got, ["READY=1", "STATUS=capturing 3/272", "WATCHDOG=1", "STOPPING=1"]);
    }

    #[test]
    fn without_a_socket_nothing_happens() {
        let n = Notifier::new(None, None);
        assert!(!n.enabled());
        n.ready();
    }
}
