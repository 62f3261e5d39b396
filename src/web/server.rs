//! Listening sockets and a fixed pool of workers. Each connection carries one request
//! ([`super::http`]), read under a timeout; when every worker is busy and the queue is full a new
//! connection is answered 503 at once, so a burst of clients cannot grow threads or memory.

use super::http::{self, Head, Request, Response};
use super::listen::resolve;
use std::io::Write;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

/// Workers answering requests (a relight keeps one busy for milliseconds).
const WORKERS: usize = 2;
/// Connections that may wait for a worker.
const QUEUE: usize = 16;
/// How long a client may take to send its whole request (a slow sender cannot hold a worker
/// longer than this).
const READ_TIMEOUT: Duration = Duration::from_secs(10);
const WRITE_TIMEOUT: Duration = Duration::from_secs(20);
/// How often the accept loops look at the stop flag.
const POLL: Duration = Duration::from_millis(50);

/// What answers requests: the routes, and the body limit per head.
pub trait Handler: Send + Sync + 'static {
    fn max_body(&self, head: &Head) -> usize;
    fn handle(&self, req: &Request) -> Response;
}

/// Bound listeners, not yet serving.
pub struct Server {
    listeners: Vec<TcpListener>,
}

/// A running server: where it listens, and its threads.
pub struct Running {
    pub addrs: Vec<SocketAddr>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

impl Server {
    /// Binds every spec it can; the ones that fail are returned with why (the box goes on
    /// without them, like a console whose indicator does not light).
    pub fn bind(specs: &[String]) -> (Server, Vec<(String, String)>) {
        let mut listeners = Vec::new();
        let mut failed = Vec::new();
        for spec in specs {
            match resolve(spec) {
                Ok(addrs) => match TcpListener::bind(&addrs[..]) {
                    Ok(l) => listeners.push(l),
                    Err(e) => failed.push((spec.clone(), e.to_string())),
                },
                Err(e) => failed.push((spec.clone(), e.to_string())),
            }
        }
        (Server { listeners }, failed)
    }

    pub fn is_empty(&self) -> bool {
        self.listeners.is_empty()
    }

    /// Starts the accept loops and the workers.
    pub fn spawn(self, handler: Arc<dyn Handler>) -> std::io::Result<Running> {
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = mpsc::sync_channel::<TcpStream>(QUEUE);
        let rx = Arc::new(Mutex::new(rx));
        let mut threads = Vec::new();
        let mut addrs = Vec::new();
        for _ in 0..WORKERS {
            let (rx, handler) = (rx.clone(), handler.clone());
            threads.push(std::thread::Builder::new().name("web".into()).spawn(move || worker(&rx, handler.as_ref()))?);
        }
        for l in self.listeners {
            addrs.push(l.local_addr()?);
            l.set_nonblocking(true)?;
            let (tx, stop) = (tx.clone(), stop.clone());
            threads.push(std::thread::Builder::new().name("web-accept".into()).spawn(move || accept(&l, &tx, &stop))?);
        }
        Ok(Running { addrs, stop, threads })
    }
}

impl Running {
    /// Stops accepting, lets the workers finish what they hold, and joins them.
    pub fn shutdown(self) {
        self.stop.store(true, Ordering::SeqCst);
        for t in self.threads {
            let _ = t.join();
        }
    }
}

fn accept(listener: &TcpListener, tx: &SyncSender<TcpStream>, stop: &AtomicBool) {
    while !stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, _)) => match tx.try_send(stream) {
                Ok(()) => {}
                Err(TrySendError::Full(mut s)) => {
                    let _ = s.set_write_timeout(Some(Duration::from_secs(1)));
                    let _ = Response::text(503, "busy; try again").write_to(&mut s, false);
                }
                Err(TrySendError::Disconnected(_)) => return,
            },
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::thread::sleep(POLL),
            Err(e) => {
                tracing::warn!(%e, "web accept");
                std::thread::sleep(POLL);
            }
        }
    }
    // Dropping the sender (with the other listeners') ends the workers.
}

fn worker(rx: &Mutex<Receiver<TcpStream>>, handler: &dyn Handler) {
    loop {
        let next = rx.lock().unwrap_or_else(std::sync::PoisonError::into_inner).recv();
        let Ok(stream) = next else { return };
        serve_one(stream, handler);
    }
}

/// Reads from a stream until a deadline for the whole request, not per read.
struct Deadline<'a> {
    stream: &'a TcpStream,
    until: std::time::Instant,
}

impl std::io::Read for Deadline<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let left = self.until.saturating_duration_since(std::time::Instant::now());
        if left.is_zero() {
            return Err(std::io::ErrorKind::TimedOut.into());
        }
        self.stream.set_read_timeout(Some(left))?;
        let mut s: &TcpStream = self.stream;
        s.read(buf)
    }
}

fn serve_one(mut stream: TcpStream, handler: &dyn Handler) {
    let _ = stream.set_nonblocking(false);
    let _ = stream.set_write_timeout(Some(WRITE_TIMEOUT));
    let mut timed = Deadline { stream: &stream, until: std::time::Instant::now() + READ_TIMEOUT };
    let (response, head_only) = match http::read_request(&mut timed, |h| handler.max_body(h)) {
        Ok(req) => {
            let head_only = req.head.method == http::Method::Head;
            let answer = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| handler.handle(&req)));
            (
                answer.unwrap_or_else(|_| Response::text(500, "the request failed inside the box; see its log")),
                head_only,
            )
        }
        Err(refusal) => (Response::from(refusal), false),
    };
    if let Err(e) = response.write_to(&mut stream, head_only) {
        tracing::debug!(%e, "web write");
    }
    let _ = stream.flush();
    let _ = stream.shutdown(std::net::Shutdown::Both);
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;

    struct Echo;
    impl Handler for Echo {
        fn max_body(&self, _: &Head) -> usize {
            4
        }
        fn handle(&self, req: &Request) -> Response {
            if req.head.path == "/panic" {
                panic!("a handler bug");
            }
            Response::text(200, format!("{} {}", req.head.path, req.body.len()))
        }
    }

    fn get(addr: SocketAddr, raw: &[u8]) -> String {
        let mut s = TcpStream::connect(addr).unwrap();
        s.write_all(raw).unwrap();
        let mut out = String::new();
        s.read_to_string(&mut out).unwrap();
        out
    }

    #[test]
    fn one_request_a_connection_bounded_and_a_panic_is_a_500() {
        let (server, failed) = Server::bind(&["127.0.0.1:0".into(), "nonsense".into(), "no-such-if0:80".into()]);
        assert_eq!(failed.len(), 2, "{failed:?}");
        let running = server.spawn(Arc::new(Echo)).unwrap();
        let addr = running.addrs[0];
        assert!(get(addr, b"GET /a HTTP/1.1\r\n\r\n").ends_with("\r\n\r\n/a 0"));
        assert!(get(addr, b"POST /b HTTP/1.1\r\nContent-Length: 3\r\n\r\nabc").ends_with("/b 3"));
        assert!(get(addr, b"POST /b HTTP/1.1\r\nContent-Length: 5\r\n\r\nabcde").starts_with("HTTP/1.1 413"));
        assert!(get(addr, b"GET /panic HTTP/1.1\r\n\r\n").starts_with("HTTP/1.1 500"));
        let head = get(addr, b"HEAD /a HTTP/1.1\r\n\r\n");
        assert!(head.starts_with("HTTP/1.1 200") && head.ends_with("\r\n\r\n"), "{head}");
        // The server still answers after all of that.
        assert!(get(addr, b"GET /c HTTP/1.1\r\n\r\n").ends_with("/c 0"));
        running.shutdown();
        assert!(TcpStream::connect(addr).is_err(), "the listener closed");
    }
}
