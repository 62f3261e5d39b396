//! The appliance end to end: `probelight serve` with the replay camera, the sim button (signals)
//! and its console on a pseudo-terminal driven by a real serial client. On an empty store, with
//! a recording that says nothing of where the ball is (as a real camera says nothing), a button
//! press alone starts a sweep into a new dated session and finds the ball; captures arrive,
//! `train` and `relight` over the console write an image; SIGKILL in the middle of a sweep and a
//! restart lose nothing acknowledged; SIGTERM stops it cleanly.

use probelight::session::Session;
use serialport::{SerialPort, TTYPort};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// How long a step may take before the test calls it hung: a liveness bound, not a speed
/// figure (training calibrates the ball for about 26 s on 2 cores, longer beside other tests).
const LIVENESS: Duration = Duration::from_secs(300);

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

struct Box_ {
    child: Child,
    master: TTYPort,
    _slave: TTYPort,
    pending: String,
}

/// The fixture's frames without its `scene.json` (boxes, truth), as a camera would give them.
fn hintless_recording(dir: &Path) -> PathBuf {
    let rec = dir.join("camera");
    std::fs::create_dir_all(&rec).unwrap();
    for entry in std::fs::read_dir(root().join("tests/fixtures/still-life-16")).unwrap() {
        let path = entry.unwrap().path();
        if path.file_name().unwrap().to_string_lossy().starts_with("frame_") {
            std::fs::copy(&path, rec.join(path.file_name().unwrap())).unwrap();
        }
    }
    rec
}

fn board(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(root().join("board/sim.toml"))
        .unwrap()
        .replace(
            "replay:../tests/fixtures/still-life-16",
            &format!("replay-loop:{}", hintless_recording(dir).display()),
        )
        .replace("interval_ms = 250", "interval_ms = 20")
        .replace("captures = 120", "captures = 6");
    let p = dir.join("board.toml");
    std::fs::write(&p, text).unwrap();
    p
}

impl Box_ {
    fn start(board: &Path, sessions: &Path) -> Self {
        let mut b = Self::start_silent(board, sessions);
        b.send("config set echo off");
        b.wait_for("ok echo=off", Duration::from_secs(5));
        b
    }

    /// Started, and nothing typed on its console.
    fn start_silent(board: &Path, sessions: &Path) -> Self {
        let (mut master, slave) = TTYPort::pair().expect("pty pair");
        master.set_timeout(Duration::from_millis(50)).unwrap();
        let tty = slave.name().unwrap();
        let child = Command::new(env!("CARGO_BIN_EXE_probelight"))
            .args(["serve", "--board"])
            .arg(board)
            .arg("--sessions")
            .arg(sessions)
            .args(["--console", &tty])
            // Its own temporary directory, so a test can see that nothing is written there.
            .env("TMPDIR", sessions.parent().unwrap().join("tmp"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut b = Box_ { child, master, _slave: slave, pending: String::new() };
        b.wait_for("evt ready", Duration::from_secs(20));
        b
    }

    fn send(&mut self, line: &str) {
        self.master.write_all(format!("{line}\r\n").as_bytes()).unwrap();
    }

    /// Lines up to and including the first that starts with `prefix`.
    fn wait_for(&mut self, prefix: &str, limit: Duration) -> Vec<String> {
        let t0 = Instant::now();
        let mut lines = Vec::new();
        let mut buf = [0u8; 512];
        loop {
            while let Some(pos) = self.pending.find("\r\n") {
                let line: String = self.pending.drain(..pos + 2).collect();
                let line = line.trim_end().to_owned();
                let done = line.starts_with(prefix);
                lines.push(line);
                if done {
                    return lines;
                }
            }
            assert!(t0.elapsed() < limit, "no `{prefix}` within {limit:?}; got {lines:?}");
            if let Ok(n) = self.master.read(&mut buf) {
                self.pending.push_str(&String::from_utf8_lossy(&buf[..n]));
            }
        }
    }

    fn signal(&self, sig: &str) {
        assert!(Command::new("kill").args([sig, &self.child.id().to_string()]).status().unwrap().success());
    }
}

fn captured(lines: &[String]) -> Vec<u32> {
    lines.iter().filter_map(|l| l.strip_prefix("evt captured ")?.parse().ok()).collect()
}

#[test]
fn the_appliance_captures_trains_relights_and_survives_sigkill() {
    let tmp = tempfile::tempdir().unwrap();
    let board = board(tmp.path());
    let sessions = tmp.path().join("sessions");
    std::fs::create_dir_all(tmp.path().join("tmp")).unwrap();
    let mut app = Box_::start_silent(&board, &sessions);

    // On the empty store a short button press, and nothing else, starts a sweep with the
    // board's settings (6 captures) into a new session named by the date and time.
    app.signal("-USR1");
    let lines = app.wait_for("evt sweep done", LIVENESS);
    assert_eq!(captured(&lines), vec![1, 2, 3, 4, 5, 6], "{lines:?}");
    let names = probelight::session::store::Store::new(sessions.clone()).unwrap().list().unwrap();
    let [name] = &names[..] else { panic!("one session: {names:?}") };
    assert!(name.len() == 15 && name.as_bytes()[8] == b'-', "named by date and time: {name}");
    let session = sessions.join(name);
    assert!(Session::open(&session).unwrap().manifest.probe_box.is_some(), "the ball was found");
    app.send("config set echo off");
    app.wait_for("ok echo=off", Duration::from_secs(5));

    app.send("train rank 5");
    let lines = app.wait_for("ok trained", LIVENESS);
    assert!(lines.last().unwrap().contains("n=6"), "{lines:?}");
    app.send("relight light 0 1 1 40");
    let lines = app.wait_for("ok wrote", LIVENESS);
    // `ok wrote PATH`, then a warning when the light lies outside what six captures span.
    let rel = lines.last().unwrap().trim_start_matches("ok wrote ").split_whitespace().next().unwrap().to_owned();
    assert!(session.join(&rel).exists(), "{rel}");
    // A built-in map is decoded from memory: nothing is written to the temporary directory.
    app.send("relight envmap venice-sunset");
    let lines = app.wait_for("ok wrote", LIVENESS);
    let rel = lines.last().unwrap().trim_start_matches("ok wrote ").split_whitespace().next().unwrap().to_owned();
    assert!(rel.contains("envmap-venice-sunset") && session.join(&rel).exists(), "{rel}");
    assert_eq!(std::fs::read_dir(tmp.path().join("tmp")).unwrap().count(), 0, "files left in TMPDIR");
    app.send("relight envmap ../../etc/passwd");
    assert!(app.wait_for("err", Duration::from_secs(5)).last().unwrap().starts_with("err name"));

    // A second sweep, killed with SIGKILL after a few acknowledged captures.
    app.send("sweep start continuous 30 n 200");
    let lines = app.wait_for("evt captured 10", LIVENESS);
    let acked = *captured(&lines).last().unwrap();
    app.child.kill().unwrap();
    app.child.wait().unwrap();
    let kept = Session::open(&session).unwrap().captures.len();
    assert!(kept as u32 >= acked, "acknowledged {acked}, kept {kept}");

    // Restarted, it resumes the session and answers; SIGTERM stops it cleanly.
    let mut again = Box_::start(&board, &sessions);
    again.send("status");
    let status = again.wait_for("ok state=", Duration::from_secs(5));
    assert!(status.last().unwrap().contains(&format!("session={name}")), "the last session is current: {status:?}");
    again.send("sweep start continuous 20 n 3");
    let lines = again.wait_for("evt sweep done", LIVENESS);
    assert_eq!(captured(&lines).first().copied(), Some(kept as u32 + 1), "numbering continues: {lines:?}");
    again.signal("-TERM");
    again.wait_for("evt stopped", Duration::from_secs(10));
    let status = again.child.wait().unwrap();
    assert!(status.success(), "{status}");
    assert_eq!(Session::open(&session).unwrap().captures.len(), kept + 3);
}
