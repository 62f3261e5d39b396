//! The page under load, measured from outside: `probelight view` in a process of its own on
//! 127.0.0.1, with clients that hold connections and trickle bytes (as a browser's preconnects
//! and idle tabs do), a burst of ordinary requests, and an upload cut off half-way. Bounded in
//! count and time (about 25 s); every figure is printed.

use probelight::base::Rect;
use probelight::session::{Manifest, Session};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const SLOW_CLIENTS: usize = 64;
const SLOW_FOR: Duration = Duration::from_secs(20);

/// `probelight view` over one empty session, the address it printed, and its output (kept open
/// so that a later line does not meet a closed pipe).
fn view(dir: &std::path::Path) -> (Child, String, BufReader<std::process::ChildStdout>) {
    let bx = Rect { x: 8, y: 8, w: 32, h: 32 };
    Session::create(&dir.join("s"), Manifest::for_camera(64, 64, bx, None, "load test".into())).unwrap();
    std::fs::create_dir_all(dir.join("tmp")).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_probelight"))
        .args(["view", "s", "--listen", "127.0.0.1:0"])
        .current_dir(dir)
        .env("TMPDIR", dir.join("tmp"))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    out.read_line(&mut line).unwrap();
    let addr = line.split("http://").nth(1).and_then(|r| r.split('/').next()).unwrap_or_else(|| panic!("{line}"));
    (child, addr.to_owned(), out)
}

/// One request on a connection of its own; the status, or `None` if no whole answer came
/// within `limit`.
fn get(addr: &str, path: &str, limit: Duration) -> Option<u16> {
    let mut s = TcpStream::connect(addr).ok()?;
    s.set_read_timeout(Some(limit)).ok()?;
    s.write_all(format!("GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").as_bytes()).ok()?;
    let mut out = Vec::new();
    s.read_to_end(&mut out).ok()?;
    let text = String::from_utf8_lossy(&out);
    let status = text.split(' ').nth(1)?.parse().ok()?;
    let (head, body) = text.split_once("\r\n\r\n")?;
    let length: usize = head
        .lines()
        .find_map(|l| l.to_ascii_lowercase().strip_prefix("content-length:").map(|v| v.trim().to_owned()))?
        .parse()
        .ok()?;
    (body.len() == length).then_some(status)
}

/// A client that opens a connection, sends a request line and then one byte a second, and
/// opens another when the server closes it.
fn trickle(addr: String, until: Instant, closed: Arc<AtomicBool>) {
    while Instant::now() < until {
        let Ok(mut s) = TcpStream::connect(&addr) else { continue };
        let _ = s.write_all(b"GET / HTTP/1.1\r\n");
        while Instant::now() < until && s.write_all(b"X").is_ok() {
            std::thread::sleep(Duration::from_secs(1));
        }
        closed.store(true, Ordering::SeqCst);
    }
}

/// The process's resident memory now and at its peak, in kB.
fn memory(child: &Child) -> (u64, u64) {
    let status = std::fs::read_to_string(format!("/proc/{}/status", child.id())).unwrap();
    let kb = |key: &str| {
        status.lines().find_map(|l| l.strip_prefix(key)).and_then(|v| v.trim().trim_end_matches(" kB").parse().ok())
    };
    (kb("VmRSS:").unwrap_or(0), kb("VmHWM:").unwrap_or(0))
}

#[test]
fn the_page_answers_through_slow_clients_a_burst_and_a_cut_upload() {
    let tmp = tempfile::tempdir().unwrap();
    let (mut child, addr, _out) = view(tmp.path());
    let (idle_rss, _) = memory(&child);

    // 64 slow clients for 20 s while a normal client asks for the page every second.
    let until = Instant::now() + SLOW_FOR;
    let closed = Arc::new(AtomicBool::new(false));
    let slow: Vec<_> = (0..SLOW_CLIENTS)
        .map(|_| {
            let (addr, closed) = (addr.clone(), closed.clone());
            std::thread::spawn(move || trickle(addr, until, closed))
        })
        .collect();
    let (mut asked, mut answered, mut worst) = (0, 0, Duration::ZERO);
    while Instant::now() + Duration::from_secs(1) < until {
        let t = Instant::now();
        asked += 1;
        if get(&addr, "/", Duration::from_secs(1)) == Some(200) {
            answered += 1;
            worst = worst.max(t.elapsed());
        }
        std::thread::sleep(Duration::from_secs(1).saturating_sub(t.elapsed()));
    }
    let (_, slow_peak) = memory(&child);
    for t in slow {
        t.join().unwrap();
    }
    eprintln!("{SLOW_CLIENTS} slow clients: {answered} of {asked} answered within 1 s (slowest {worst:?})");
    assert!(answered * 100 >= asked * 95, "{answered} of {asked}");
    assert!(closed.load(Ordering::SeqCst), "the server closes a head that never ends");

    // 512 requests from 16 clients at once: none lost.
    let start = Instant::now();
    let burst: Vec<_> = (0..16)
        .map(|i| {
            let addr = addr.clone();
            std::thread::spawn(move || {
                let paths = ["/", "/api/status", "/api/sessions", "/app.js"];
                (0..32).filter(|j| get(&addr, paths[(i + j) % 4], Duration::from_secs(10)) == Some(200)).count()
            })
        })
        .collect();
    let served: usize = burst.into_iter().map(|t| t.join().unwrap()).sum();
    let (rss, peak) = memory(&child);
    eprintln!(
        "burst: {served} of 512 in {:?}; resident {idle_rss} kB idle, {rss} kB after, peak {peak} kB (peak under the slow clients {slow_peak} kB)",
        start.elapsed()
    );
    assert_eq!(served, 512);
    assert!(peak <= 32 * 1024, "peak resident {peak} kB");

    // An upload cut off half-way: nothing is written, and the page still answers.
    let before: Vec<_> = std::fs::read_dir(tmp.path().join("s")).unwrap().map(|e| e.unwrap().file_name()).collect();
    let mut s = TcpStream::connect(&addr).unwrap();
    s.write_all(b"POST /api/sessions/s/relight?kind=photo HTTP/1.1\r\nHost: x\r\nContent-Length: 1000000\r\n\r\n")
        .unwrap();
    s.write_all(&vec![0x55; 400_000]).unwrap();
    drop(s);
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(get(&addr, "/api/status", Duration::from_secs(5)), Some(200));
    let after: Vec<_> = std::fs::read_dir(tmp.path().join("s")).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(before, after, "the session is as it was");
    assert_eq!(std::fs::read_dir(tmp.path().join("tmp")).unwrap().count(), 0, "nothing left in TMPDIR");

    stop(&mut child);
}

/// SIGTERM, as systemd stops the page; `view` ends on it.
fn stop(child: &mut Child) {
    let _ = Command::new("kill").arg(child.id().to_string()).status();
    let done = Instant::now() + Duration::from_secs(10);
    while Instant::now() < done {
        if let Ok(Some(status)) = child.try_wait() {
            assert!(status.success(), "view ended with {status}");
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    panic!("view did not stop on SIGTERM");
}
