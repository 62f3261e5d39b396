use super::*;
use std::io::{Read, Write};
use std::sync::atomic::AtomicUsize;

/// Echoes the path and the body's length; `/panic` panics, `/slow` takes 300 ms, `/events`
/// streams a counter.
struct Echo {
    ticks: Arc<AtomicUsize>,
}

impl Handler for Echo {
    fn max_body(&self, _: &Head) -> usize {
        4
    }
    fn work(&self, head: &Head) -> Work {
        if head.path == "/slow" {
            Work::Exclusive
        } else {
            Work::Inline
        }
    }
    fn handle(&self, req: &Request) -> Response {
        match req.head.path.as_str() {
            "/panic" => panic!("a handler bug"),
            "/slow" => std::thread::sleep(Duration::from_millis(300)),
            _ => {}
        }
        Response::text(200, format!("{} {}", req.head.path, req.body.len()))
    }
    fn events(&self, head: &Head) -> Option<EventSource> {
        let ticks = self.ticks.clone();
        (head.path == "/events").then(|| {
            Box::new(move || {
                let n = ticks.fetch_add(1, Ordering::SeqCst);
                // News on every other tick: the quiet ones send nothing.
                n.is_multiple_of(2).then(|| format!("{{\"n\":{n}}}"))
            }) as EventSource
        })
    }
}

fn start() -> (Running, SocketAddr) {
    let (server, failed) = Server::bind(&["127.0.0.1:0".into(), "nonsense".into(), "no-such-if0:80".into()]);
    assert_eq!(failed.len(), 2, "{failed:?}");
    let running = server.spawn(Arc::new(Echo { ticks: Arc::default() })).unwrap();
    let addr = running.addrs[0];
    (running, addr)
}

/// Sends `raw` and reads to the end (every request here asks for `Connection: close` or is
/// refused, so the server closes).
fn exchange(addr: SocketAddr, raw: &[u8]) -> String {
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let _ = s.write_all(raw);
    let mut out = Vec::new();
    let _ = s.read_to_end(&mut out);
    String::from_utf8_lossy(&out).into_owned()
}

#[test]
fn requests_are_bounded_and_a_panic_is_a_500() {
    let (running, addr) = start();
    let get = |raw: &[u8]| exchange(addr, raw);
    assert!(get(b"GET /a HTTP/1.1\r\nConnection: close\r\n\r\n").ends_with("\r\n\r\n/a 0"));
    assert!(get(b"POST /b HTTP/1.1\r\nConnection: close\r\nContent-Length: 3\r\n\r\nabc").ends_with("/b 3"));
    assert!(get(b"POST /b HTTP/1.1\r\nContent-Length: 5\r\n\r\nabcde").starts_with("HTTP/1.1 413"));
    assert!(
        get(b"POST /b HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n3\r\nabc\r\n0\r\n\r\n").starts_with("HTTP/1.1 411")
    );
    assert!(get(b"GET /panic HTTP/1.1\r\nConnection: close\r\n\r\n").starts_with("HTTP/1.1 500"));
    assert!(get(b"DELETE /a HTTP/1.1\r\n\r\n").starts_with("HTTP/1.1 405"));
    assert!(get(b"GET http://x/a HTTP/1.1\r\n\r\n").starts_with("HTTP/1.1 400"));
    let huge = format!("GET / HTTP/1.1\r\nX-Pad: {}\r\n\r\n", "a".repeat(2 * MAX_HEAD));
    assert!(get(huge.as_bytes()).starts_with("HTTP/1.1 431"));
    let many: String = (0..=MAX_HEADERS).map(|i| format!("h{i}: v\r\n")).collect();
    assert!(get(format!("GET / HTTP/1.1\r\n{many}\r\n").as_bytes()).starts_with("HTTP/1.1 431"));
    let head = get(b"HEAD /a HTTP/1.1\r\nConnection: close\r\n\r\n");
    assert!(head.starts_with("HTTP/1.1 200") && head.ends_with("\r\n\r\n"), "{head}");
    assert!(head.to_ascii_lowercase().contains("cache-control: no-store"), "{head}");
    // The server still answers after all of that.
    assert!(get(b"GET /c HTTP/1.1\r\nConnection: close\r\n\r\n").ends_with("/c 0"));
    running.shutdown();
    assert!(std::net::TcpStream::connect(addr).is_err(), "the listener closed");
}

#[test]
fn a_kept_alive_connection_carries_several_requests_and_an_idle_one_is_closed() {
    let (running, addr) = start();
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(HEAD_TIMEOUT * 2)).unwrap();
    let mut buf = vec![0u8; 4096];
    for path in ["/one", "/two"] {
        s.write_all(format!("GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").as_bytes()).unwrap();
        let n = s.read(&mut buf).unwrap();
        let text = String::from_utf8_lossy(&buf[..n]);
        assert!(text.starts_with("HTTP/1.1 200") && text.ends_with(&format!("{path} 0")), "{text}");
    }
    let idle = std::time::Instant::now();
    assert_eq!(s.read(&mut buf).unwrap_or(0), 0, "the server closes an idle connection");
    let waited = idle.elapsed();
    assert!(waited >= HEAD_TIMEOUT - Duration::from_millis(500), "closed after {waited:?}");
    running.shutdown();
}

#[test]
fn one_connection_over_the_limit_is_told_why_and_the_others_stay_served() {
    let (running, addr) = start();
    let held: Vec<std::net::TcpStream> =
        (0..MAX_CONNECTIONS).map(|_| std::net::TcpStream::connect(addr).unwrap()).collect();
    // The server takes them in order; wait until it holds all of them.
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let over = loop {
        let answer = exchange(addr, b"GET /a HTTP/1.1\r\nConnection: close\r\n\r\n");
        if answer.starts_with("HTTP/1.1 503") || std::time::Instant::now() > deadline {
            break answer;
        }
    };
    assert!(over.starts_with("HTTP/1.1 503") && over.contains("256 connections"), "{over}");
    // The ones held are served.
    let mut first = &held[0];
    first.write_all(b"GET /held HTTP/1.1\r\nConnection: close\r\n\r\n").unwrap();
    let mut text = String::new();
    first.read_to_string(&mut text).unwrap();
    assert!(text.ends_with("/held 0"), "{text}");
    drop(held);
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        let answer = exchange(addr, b"GET /a HTTP/1.1\r\nConnection: close\r\n\r\n");
        if answer.ends_with("/a 0") {
            break;
        }
        assert!(std::time::Instant::now() < deadline, "closed connections free their places: {answer}");
    }
    running.shutdown();
}

#[test]
fn slow_routes_take_turns_and_events_stream_until_the_server_stops() {
    let (running, addr) = start();
    let start = std::time::Instant::now();
    let slow: Vec<_> = (0..3)
        .map(|_| std::thread::spawn(move || exchange(addr, b"GET /slow HTTP/1.1\r\nConnection: close\r\n\r\n")))
        .collect();
    // An inline route is answered while the slow ones wait their turn.
    std::thread::sleep(Duration::from_millis(50));
    let quick = std::time::Instant::now();
    assert!(exchange(addr, b"GET /q HTTP/1.1\r\nConnection: close\r\n\r\n").ends_with("/q 0"));
    let quick = quick.elapsed();
    for t in slow {
        assert!(t.join().unwrap().ends_with("/slow 0"));
    }
    let all = start.elapsed();
    assert!(all >= Duration::from_millis(900), "three exclusive routes ran one at a time ({all:?})");
    assert!(quick < Duration::from_millis(300), "the inline route did not wait for them ({quick:?})");

    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(b"GET /events HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    let mut got = String::new();
    let mut buf = [0u8; 1024];
    while got.matches("data: ").count() < 3 {
        let n = s.read(&mut buf).unwrap();
        assert!(n > 0, "the stream ended early: {got}");
        got.push_str(&String::from_utf8_lossy(&buf[..n]));
    }
    assert!(got.starts_with("HTTP/1.1 200") && got.contains("text/event-stream"), "{got}");
    assert!(got.contains("data: {\"n\":0}\n\n") && got.contains("data: {\"n\":2}\n\n"), "{got}");
    assert!(!got.contains("\"n\":1"), "a quiet tick sends nothing: {got}");
    let stopping = std::thread::spawn(move || running.shutdown());
    let mut rest = Vec::new();
    let _ = s.read_to_end(&mut rest);
    stopping.join().unwrap();
    assert!(std::net::TcpStream::connect(addr).is_err(), "stopped with a stream open");
}
