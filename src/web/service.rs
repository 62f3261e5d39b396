//! The page's server: hyper's HTTP/1.1 on a tokio current-thread runtime in a thread of its
//! own, so an idle or slow connection costs a task and a buffer of a few kB, not a worker.
//!
//! What it holds to, whatever the clients do:
//!
//! * at most [`MAX_CONNECTIONS`] open connections; one more is answered 503 and closed;
//! * a request head within [`HEAD_TIMEOUT`], [`MAX_HEAD`] bytes and [`MAX_HEADERS`] headers
//!   (hyper answers 431 beyond them); the same timeout closes a kept-alive connection that
//!   sends no next request;
//! * a body only with `Content-Length` (411 otherwise), within the route's limit (413) and
//!   [`BODY_TIMEOUT`] (408);
//! * a route runs by what it costs ([`Handler::work`]): inline on the runtime (the page's files,
//!   the status), or on a bounded blocking pool, the relights one at a time, so a slow relight
//!   never stalls the files or the status;
//! * a stream of server-sent events ([`Handler::events`]) costs one connection and a poll of
//!   its source every [`EVENT_TICK`].

use super::listen::resolve;
use super::message::{refuse, Head, Refusal, Request, Response, MAX_HEAD, MAX_HEADERS};
use http_body_util::{BodyExt, Either, Full, Limited};
use hyper::body::{Bytes, Frame, Incoming};
use hyper::server::conn::http1;
use hyper_util::rt::{TokioIo, TokioTimer};
use std::convert::Infallible;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::task::{Context, Poll};
use std::thread::JoinHandle;
use std::time::Duration;
use tokio::io::AsyncWriteExt;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{watch, OwnedSemaphorePermit, Semaphore};
use tokio::task::JoinSet;

/// Connections open at once; the next is told 503 and closed.
pub const MAX_CONNECTIONS: usize = 256;
/// How long a client may take over a request head, and how long a kept-alive connection may
/// wait for its next request.
pub const HEAD_TIMEOUT: Duration = Duration::from_secs(10);
/// How long a client may take over a body (an upload of up to 24 MiB).
pub const BODY_TIMEOUT: Duration = Duration::from_secs(60);
/// Threads for the routes that read sessions, relight or wait on the appliance.
const BLOCKING_THREADS: usize = 4;
/// A connection's read buffer grows to at most this (hyper's minimum is 8 KiB).
const MAX_BUF: usize = 64 * 1024;
/// How often an event stream asks its source for news.
pub const EVENT_TICK: Duration = Duration::from_millis(250);
/// A comment line on a quiet stream this often, so proxies and browsers keep it.
pub const EVENT_KEEPALIVE: Duration = Duration::from_secs(15);
/// How long shutting down waits for the requests in flight.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(5);

/// Where a route runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Work {
    /// On the runtime's thread: cheap and never blocks (a file built into the binary, a snapshot).
    Inline,
    /// On the blocking pool: reads files, encodes images or waits on the appliance.
    Blocking,
    /// On the blocking pool, one at a time (a relight: it fills the memory bandwidth).
    Exclusive,
}

/// The next event of a stream: its data (one line), or `None` when nothing changed.
pub type EventSource = Box<dyn FnMut() -> Option<String> + Send>;

/// What answers requests.
pub trait Handler: Send + Sync + 'static {
    /// The largest body the route of `head` takes (0: none).
    fn max_body(&self, head: &Head) -> usize;
    /// Where the route of `head` runs.
    fn work(&self, head: &Head) -> Work;
    fn handle(&self, req: &Request) -> Response;
    /// For a path that streams server-sent events, the source of its events.
    fn events(&self, head: &Head) -> Option<EventSource>;
}

/// Bound listeners, not yet serving.
pub struct Server {
    listeners: Vec<std::net::TcpListener>,
}

/// A running server: where it listens, and its thread.
pub struct Running {
    pub addrs: Vec<SocketAddr>,
    stop: watch::Sender<bool>,
    stopping: Arc<AtomicBool>,
    thread: JoinHandle<()>,
}

impl Server {
    /// Binds every spec it can; the ones that fail are returned with why (the box goes on
    /// without them, like a console whose indicator does not light).
    pub fn bind(specs: &[String]) -> (Server, Vec<(String, String)>) {
        let mut listeners = Vec::new();
        let mut failed = Vec::new();
        for spec in specs {
            match resolve(spec) {
                Ok(addrs) => match std::net::TcpListener::bind(&addrs[..]) {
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

    /// Starts the runtime's thread, which accepts on every listener.
    pub fn spawn(self, handler: Arc<dyn Handler>) -> std::io::Result<Running> {
        let mut addrs = Vec::new();
        for l in &self.listeners {
            addrs.push(l.local_addr()?);
            l.set_nonblocking(true)?;
        }
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_io()
            .enable_time()
            .max_blocking_threads(BLOCKING_THREADS)
            .thread_name("web-route")
            .build()?;
        let (stop, stop_rx) = watch::channel(false);
        let stopping = Arc::new(AtomicBool::new(false));
        let shared = Arc::new(Shared {
            handler,
            exclusive: Arc::new(Semaphore::new(1)),
            open: Arc::new(Semaphore::new(MAX_CONNECTIONS)),
            stopping: stopping.clone(),
        });
        let listeners = self.listeners;
        let thread = std::thread::Builder::new().name("web".into()).spawn(move || {
            runtime.block_on(serve(listeners, shared, stop_rx));
            runtime.shutdown_timeout(SHUTDOWN_GRACE);
        })?;
        Ok(Running { addrs, stop, stopping, thread })
    }
}

impl Running {
    /// Stops accepting, lets the requests in flight finish (for at most a few seconds), ends
    /// the event streams and joins the thread.
    pub fn shutdown(self) {
        self.stopping.store(true, Ordering::SeqCst);
        let _ = self.stop.send(true);
        let _ = self.thread.join();
    }
}

struct Shared {
    handler: Arc<dyn Handler>,
    exclusive: Arc<Semaphore>,
    open: Arc<Semaphore>,
    stopping: Arc<AtomicBool>,
}

async fn serve(listeners: Vec<std::net::TcpListener>, shared: Arc<Shared>, stop: watch::Receiver<bool>) {
    let mut loops = JoinSet::new();
    for l in listeners {
        match TcpListener::from_std(l) {
            Ok(l) => {
                loops.spawn(accept(l, shared.clone(), stop.clone()));
            }
            Err(e) => tracing::warn!(%e, "web listener"),
        }
    }
    while loops.join_next().await.is_some() {}
}

async fn accept(listener: TcpListener, shared: Arc<Shared>, mut stop: watch::Receiver<bool>) {
    let mut connections = JoinSet::new();
    loop {
        tokio::select! {
            _ = stop.changed() => break,
            Some(_) = connections.join_next(), if !connections.is_empty() => {}
            got = listener.accept() => match got {
                Ok((stream, _)) => match shared.open.clone().try_acquire_owned() {
                    Ok(permit) => {
                        connections.spawn(connection(stream, shared.clone(), stop.clone(), permit));
                    }
                    Err(_) => {
                        connections.spawn(refuse_busy(stream));
                    }
                },
                // Out of descriptors, or a connection reset before it was taken: go on.
                Err(e) => {
                    tracing::warn!(%e, "web accept");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            },
        }
    }
    drop(listener);
    let drained = async { while connections.join_next().await.is_some() {} };
    let _ = tokio::time::timeout(SHUTDOWN_GRACE, drained).await;
}

/// One connection over the limit: a 503 that says why, then closed.
async fn refuse_busy(mut stream: TcpStream) {
    let body = format!("the box holds {MAX_CONNECTIONS} connections already; close some tabs or try again");
    let answer = format!(
        "HTTP/1.1 503 Service Unavailable\r\nContent-Type: text/plain; charset=utf-8\r\nContent-Length: {}\r\nConnection: close\r\nRetry-After: 5\r\n\r\n{body}",
        body.len()
    );
    let _ = tokio::time::timeout(Duration::from_secs(1), stream.write_all(answer.as_bytes())).await;
    let _ = stream.shutdown().await;
}

async fn connection(
    stream: TcpStream,
    shared: Arc<Shared>,
    mut stop: watch::Receiver<bool>,
    _permit: OwnedSemaphorePermit,
) {
    let _ = stream.set_nodelay(true);
    let service = hyper::service::service_fn(move |req| {
        let shared = shared.clone();
        async move { Ok::<_, Infallible>(answer(req, &shared).await) }
    });
    let mut builder = http1::Builder::new();
    builder
        .timer(TokioTimer::new())
        .header_read_timeout(HEAD_TIMEOUT)
        .max_header_size(MAX_HEAD)
        .max_headers(MAX_HEADERS)
        .max_buf_size(MAX_BUF);
    let conn = builder.serve_connection(TokioIo::new(stream), service);
    tokio::pin!(conn);
    tokio::select! {
        done = conn.as_mut() => {
            if let Err(e) = done {
                tracing::debug!(%e, "web connection");
            }
        }
        _ = stop.changed() => {
            conn.as_mut().graceful_shutdown();
            let _ = conn.await;
        }
    }
}

type Body = Either<Full<Bytes>, EventBody>;

async fn answer(req: hyper::Request<Incoming>, shared: &Shared) -> hyper::Response<Body> {
    let target = req.uri().to_string();
    let head = match Head::from_parts(
        req.method().as_str(),
        &target,
        req.headers().iter().map(|(n, v)| (n.as_str(), v.as_bytes())),
    ) {
        Ok(head) => head,
        Err(refusal) => return closing(reply(refusal.into())),
    };
    if let Some(source) = shared.handler.events(&head) {
        return event_stream(source, shared.stopping.clone());
    }
    let body = match read_body(req.into_body(), &head, shared.handler.max_body(&head)).await {
        Ok(body) => body,
        Err(refusal) => return closing(reply(refusal.into())),
    };
    let request = Request { head, body };
    let response = match shared.handler.work(&request.head) {
        Work::Inline => guarded(shared.handler.as_ref(), &request),
        Work::Blocking => blocking(shared.handler.clone(), request).await,
        Work::Exclusive => {
            let Ok(_turn) = shared.exclusive.clone().acquire_owned().await else {
                return reply(Response::text(503, "the box is shutting down"));
            };
            blocking(shared.handler.clone(), request).await
        }
    };
    reply(response)
}

/// The body, if the head announces one the route takes: refused when chunked, over the
/// route's limit or slower than [`BODY_TIMEOUT`].
async fn read_body(body: Incoming, head: &Head, max_body: usize) -> Result<Vec<u8>, Refusal> {
    if head.header("transfer-encoding").is_some() {
        return Err(refuse(411, "send the body with Content-Length"));
    }
    let Some(length) = head.header("content-length") else { return Ok(Vec::new()) };
    let n: usize = length.parse().map_err(|_| refuse(400, "a bad Content-Length"))?;
    if n > max_body {
        return Err(refuse(413, format!("the body is over {max_body} bytes")));
    }
    let collected = tokio::time::timeout(BODY_TIMEOUT, Limited::new(body, max_body).collect())
        .await
        .map_err(|_| refuse(408, "the body came too slowly"))?
        .map_err(|_| refuse(400, "the connection closed inside the body"))?;
    Ok(collected.to_bytes().to_vec())
}

/// The route's answer, or a 500 if it panicked (the box goes on).
fn guarded(handler: &dyn Handler, req: &Request) -> Response {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| handler.handle(req)))
        .unwrap_or_else(|_| Response::text(500, "the request failed inside the box; see its log"))
}

async fn blocking(handler: Arc<dyn Handler>, req: Request) -> Response {
    // A blocking task fails only when the runtime is shutting down (a panic is caught inside).
    tokio::task::spawn_blocking(move || guarded(handler.as_ref(), &req))
        .await
        .unwrap_or_else(|_| Response::text(503, "the box is shutting down"))
}

fn reply(r: Response) -> hyper::Response<Body> {
    let status = hyper::StatusCode::from_u16(r.status).unwrap_or(hyper::StatusCode::INTERNAL_SERVER_ERROR);
    let mut builder = hyper::Response::builder().status(status);
    for (name, value) in r.sent_headers() {
        builder = builder.header(name, value);
    }
    builder.body(Either::Left(Full::new(Bytes::from(r.body)))).unwrap_or_else(|_| {
        let mut failed = hyper::Response::new(Either::Left(Full::new(Bytes::from_static(b"a bad header"))));
        *failed.status_mut() = hyper::StatusCode::INTERNAL_SERVER_ERROR;
        failed
    })
}

/// A refusal before the body was read: the connection closes after it, so what the client
/// still sends is never read.
fn closing(mut r: hyper::Response<Body>) -> hyper::Response<Body> {
    r.headers_mut().insert(hyper::header::CONNECTION, hyper::header::HeaderValue::from_static("close"));
    r
}

fn event_stream(source: EventSource, stopping: Arc<AtomicBool>) -> hyper::Response<Body> {
    let mut tick = tokio::time::interval(EVENT_TICK);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let body = EventBody { source, tick, quiet: Duration::ZERO, stopping };
    // The headers every answer carries, from the one place that says them.
    let (parts, _) = reply(Response::new(200, "text/event-stream", Vec::new())).into_parts();
    hyper::Response::from_parts(parts, Either::Right(body))
}

/// A stream of server-sent events: `data: …` whenever the source has news, a comment when it
/// has been quiet for [`EVENT_KEEPALIVE`], the end when the server stops.
pub struct EventBody {
    source: EventSource,
    tick: tokio::time::Interval,
    quiet: Duration,
    stopping: Arc<AtomicBool>,
}

impl hyper::body::Body for EventBody {
    type Data = Bytes;
    type Error = Infallible;

    fn poll_frame(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Result<Frame<Bytes>, Infallible>>> {
        loop {
            if self.tick.poll_tick(cx).is_pending() {
                return Poll::Pending;
            }
            if self.stopping.load(Ordering::SeqCst) {
                return Poll::Ready(None);
            }
            if let Some(data) = (self.source)() {
                self.quiet = Duration::ZERO;
                let line = format!("data: {}\n\n", data.replace(['\r', '\n'], " "));
                return Poll::Ready(Some(Ok(Frame::data(Bytes::from(line)))));
            }
            self.quiet += EVENT_TICK;
            if self.quiet >= EVENT_KEEPALIVE {
                self.quiet = Duration::ZERO;
                return Poll::Ready(Some(Ok(Frame::data(Bytes::from_static(b": quiet\n\n")))));
            }
        }
    }
}

#[cfg(test)]
mod tests;
