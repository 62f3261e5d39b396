//! Power loss and full disks: the sweep process is killed with SIGKILL at arbitrary moments, and
//! run on a filesystem that fills up. Nothing acknowledged (`captured N` on stdout) may be lost,
//! and the session must always open.

use probelight::session::Session;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn sweep(session: &Path, captures: usize) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_probelight"));
    c.arg("sweep")
        .arg("--board")
        .arg(root().join("board/sim.toml"))
        .arg("--session")
        .arg(session)
        .arg("--camera")
        .arg(format!("replay-loop:{}", root().join("tests/fixtures/still-life-16").display()))
        .args(["--captures", &captures.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

/// Every record of the session opens with its checksums intact; returns the sequence numbers.
fn verify(session: &Path) -> Vec<u32> {
    let s = Session::open(session).expect("a killed session must open");
    for i in 0..s.captures.len() {
        s.frame_reader(i).and_then(|mut r| Ok(r.read_all()?)).expect("acknowledged frame intact");
        s.probe(i).expect("acknowledged probe intact");
    }
    let seqs: Vec<u32> = s.captures.iter().map(|c| c.seq).collect();
    assert_eq!(seqs, (1..=seqs.len() as u32).collect::<Vec<_>>(), "sequence numbers are contiguous");
    seqs
}

#[test]
fn sigkill_at_random_moments_loses_no_acknowledged_capture() {
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path().join("s");
    let mut acked_total = 0u32;
    let mut state = 0x2545_f491_4f6c_dd1du64;
    for round in 0..12 {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let delay = Duration::from_millis(40 + state % 360);
        let mut child = sweep(&session, 100_000).spawn().unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        let reader = std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if let Some(seq) = line.strip_prefix("captured ").and_then(|s| s.parse::<u32>().ok()) {
                    let _ = tx.send(seq);
                }
            }
        });
        std::thread::sleep(delay);
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        reader.join().unwrap();
        let acked: Vec<u32> = rx.try_iter().collect();
        let seqs = verify(&session);
        if let Some(&last) = acked.last() {
            assert!(seqs.len() as u32 >= last, "round {round}: acknowledged {last}, only {} kept", seqs.len());
            acked_total = acked_total.max(last);
        }
    }
    assert!(acked_total > 0, "the sweeps must have acknowledged something before being killed");
}

#[test]
fn a_full_disk_stops_the_sweep_with_a_clear_error_and_keeps_what_was_written() {
    let tmp = tempfile::tempdir().unwrap();
    let mnt = tmp.path().join("small");
    std::fs::create_dir(&mnt).unwrap();
    // A 1 MiB tmpfs; needs root (CI and the development machines run as root).
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=1m", "tmpfs"])
        .arg(&mnt)
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !mounted {
        eprintln!("skipped: cannot mount a tmpfs here (not root?)");
        return;
    }
    let session = mnt.join("s");
    let out = sweep(&session, 100_000).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let acked = String::from_utf8_lossy(&out.stdout).lines().filter(|l| l.starts_with("captured ")).count();
    let seqs = verify(&session);
    let _ = Command::new("umount").arg(&mnt).status();
    assert!(!out.status.success(), "the sweep must fail on a full disk");
    assert!(stderr.contains("disk is full"), "{stderr}");
    assert!(acked > 0 && seqs.len() >= acked, "acknowledged {acked}, kept {}", seqs.len());
}

#[test]
fn sigkill_during_session_creation_never_bricks_the_path() {
    // Kills early in a fresh sweep land before, during and just after the session is created;
    // whatever is left, the next sweep on the same path (the unit restarting it) just works.
    let tmp = tempfile::tempdir().unwrap();
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut opened_after_kill = 0;
    for round in 0..16 {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let session = tmp.path().join(format!("s{round}"));
        let mut child = sweep(&session, 2).spawn().unwrap();
        std::thread::sleep(Duration::from_millis(state % 80));
        let _ = child.kill();
        child.wait().unwrap();
        if session.exists() {
            verify(&session);
            opened_after_kill += 1;
        }
        let out = sweep(&session, 2).output().unwrap();
        assert!(out.status.success(), "round {round}: {}", String::from_utf8_lossy(&out.stderr));
        assert_eq!(verify(&session).len(), 2, "round {round}");
        let leftovers: Vec<_> = std::fs::read_dir(tmp.path())
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().ends_with(".creating"))
            .collect();
        assert!(leftovers.is_empty(), "round {round}: a staging directory stayed behind");
    }
    assert!(opened_after_kill > 0, "no kill landed after the session existed");
}
