//! Shared by the page's tests: a plain HTTP client over std's TcpStream (one request per
//! connection, as the box answers) and `probelight serve` on the sim board with its page on a
//! free port.
#![allow(dead_code)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A response: status, headers (names lowercased), body.
#[derive(Debug)]
pub struct Reply {
    pub status: u16,
    pub headers: Vec<(String, String)>,
    pub body: Vec<u8>,
}

impl Reply {
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_str())
    }
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_slice(&self.body).unwrap_or_else(|e| panic!("not JSON ({e}): {}", self.text()))
    }
}

/// Sends raw bytes, reads the whole answer.
pub fn raw(addr: &str, bytes: &[u8]) -> Reply {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(600))).unwrap();
    // The server may answer (and close) before it has read everything we send.
    let _ = s.write_all(bytes);
    // Read until the response is complete by its own framing (chromedriver keeps connections
    // open whatever the request says), or to the end of the stream.
    let mut out = Vec::new();
    let mut buf = [0u8; 65536];
    loop {
        if complete(&out) {
            break;
        }
        match s.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => out.extend_from_slice(&buf[..n]),
        }
    }
    parse(&out)
}

fn complete(out: &[u8]) -> bool {
    let Some(end) = out.windows(4).position(|w| w == b"\r\n\r\n") else { return false };
    let head = String::from_utf8_lossy(&out[..end]).to_ascii_lowercase();
    let body = &out[end + 4..];
    if let Some(len) = head.lines().find_map(|l| l.strip_prefix("content-length:")) {
        return body.len() >= len.trim().parse::<usize>().unwrap_or(0);
    }
    head.contains("transfer-encoding: chunked") && body.ends_with(b"0\r\n\r\n")
}

fn parse(out: &[u8]) -> Reply {
    let end = out.windows(4).position(|w| w == b"\r\n\r\n").unwrap_or_else(|| panic!("no head in {out:?}"));
    let head = String::from_utf8_lossy(&out[..end]).into_owned();
    let mut lines = head.split("\r\n");
    let status = lines.next().unwrap().split(' ').nth(1).unwrap().parse().unwrap();
    let headers = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(n, v)| (n.trim().to_ascii_lowercase(), v.trim().to_owned()))
        .collect();
    let mut r = Reply { status, headers, body: out[end + 4..].to_vec() };
    if r.header("transfer-encoding") == Some("chunked") {
        r.body = unchunk(&r.body);
    }
    r
}

/// The body of a chunked response (chromedriver's).
fn unchunk(mut b: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    while let Some(eol) = b.windows(2).position(|w| w == b"\r\n") {
        let size_text = String::from_utf8_lossy(&b[..eol]);
        let size = usize::from_str_radix(size_text.split(';').next().unwrap().trim(), 16).unwrap();
        if size == 0 {
            break;
        }
        out.extend_from_slice(&b[eol + 2..eol + 2 + size]);
        b = &b[eol + 2 + size + 2..];
    }
    out
}

pub fn request(addr: &str, method: &str, path: &str, headers: &[(&str, &str)], body: &[u8]) -> Reply {
    let mut req =
        format!("{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Length: {}\r\n", body.len());
    for (n, v) in headers {
        req.push_str(&format!("{n}: {v}\r\n"));
    }
    req.push_str("\r\n");
    let mut bytes = req.into_bytes();
    bytes.extend_from_slice(body);
    raw(addr, &bytes)
}

pub fn get(addr: &str, path: &str) -> Reply {
    request(addr, "GET", path, &[], b"")
}

/// `probelight serve` on the sim board with its console on stdin/stdout and its page on a free
/// port; the console's `web` line gives the address and token.
pub struct Box {
    pub child: Child,
    pub stdin: Option<ChildStdin>,
    pub lines: Receiver<String>,
    pub addr: String,
    pub token: String,
    pub seen: Vec<String>,
}

impl Box {
    pub fn start(dir: &Path, extra: &[&str]) -> Box {
        let mut child = Command::new(env!("CARGO_BIN_EXE_probelight"))
            .args(["serve", "--board"])
            .arg(root().join("board/sim.toml"))
            .arg("--sessions")
            .arg(dir.join("sessions"))
            .args(["--listen", "127.0.0.1:0"])
            .args(extra)
            .env("TMPDIR", dir)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let stdin = child.stdin.take();
        let mut b = Box { child, stdin, lines: rx, addr: String::new(), token: String::new(), seen: Vec::new() };
        let line = b.wait_for(|l| l.starts_with("evt web http://"), Duration::from_secs(30));
        let rest = line.trim_start_matches("evt web http://");
        let (addr, token) = rest.split_once("/ token ").unwrap();
        b.addr = addr.to_owned();
        b.token = token.to_owned();
        b
    }

    /// Waits for a console line that `want` accepts.
    pub fn wait_for(&mut self, want: impl Fn(&str) -> bool, timeout: Duration) -> String {
        let until = Instant::now() + timeout;
        loop {
            let left = until.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    self.seen.push(l.clone());
                    if want(&l) {
                        return l;
                    }
                }
                Err(_) => panic!("no such console line within {timeout:?}; saw {:#?}", self.seen),
            }
        }
    }

    pub fn type_line(&mut self, line: &str) {
        let s = self.stdin.as_mut().unwrap();
        s.write_all(format!("{line}\n").as_bytes()).unwrap();
        s.flush().unwrap();
    }

    pub fn post(&self, path: &str, token: Option<&str>) -> Reply {
        match token {
            Some(t) => request(&self.addr, "POST", path, &[("X-Token", t)], b""),
            None => request(&self.addr, "POST", path, &[], b""),
        }
    }

    /// Polls the status until `want` accepts it.
    pub fn status_until(&self, want: impl Fn(&serde_json::Value) -> bool, timeout: Duration) -> serde_json::Value {
        let until = Instant::now() + timeout;
        loop {
            let s = get(&self.addr, "/api/status").json();
            if want(&s) {
                return s;
            }
            assert!(Instant::now() < until, "status never got there: {s}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Closes the console (the box stops) and waits for it.
    pub fn stop(mut self) -> Vec<String> {
        drop(self.stdin.take());
        let until = Instant::now() + Duration::from_secs(60);
        while self.child.try_wait().unwrap().is_none() {
            assert!(Instant::now() < until, "serve did not stop");
            std::thread::sleep(Duration::from_millis(50));
        }
        while let Ok(l) = self.lines.recv_timeout(Duration::from_millis(200)) {
            self.seen.push(l);
        }
        std::mem::take(&mut self.seen)
    }
}

impl Drop for Box {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
