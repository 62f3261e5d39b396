//! Power cuts at every durable-write step (the injector of [`super::atomic::fault`]): the session
//! always reopens, nothing acknowledged is lost, and numbering goes on.

use super::tests::manifest;
use super::*;

/// What the box does when it comes back: open the session, or create it if it never was.
fn reboot(dir: &Path) -> Session {
    match Session::open(dir) {
        Ok(s) => s,
        Err(SessionError::NotASession { .. }) => Session::create(dir, manifest(20, 18)).unwrap(),
        Err(e) => panic!("the session does not open after a power cut: {e}"),
    }
}

#[test]
fn a_power_cut_at_any_write_loses_nothing_acknowledged_and_the_session_comes_back() {
    use super::atomic::fault;
    let mut frame = LinearImage::new(20, 18);
    frame.data.iter_mut().enumerate().for_each(|(i, x)| *x = (i % 13) as f32 / 13.0);
    let probe: Vec<f32> = (0..PROBE_LEN).map(|i| (i % 5) as f32 / 4.0).collect();
    let mut cut_at = 0;
    loop {
        let dir = tempfile::tempdir().unwrap();
        let sdir = dir.path().join("s");
        fault::arm(Some(cut_at));
        let mut acked = 0;
        if let Ok(mut s) = Session::create(&sdir, manifest(20, 18)) {
            for _ in 0..3 {
                if s.add_capture(&frame, &probe, CaptureMeta::default()).is_err() {
                    break;
                }
                acked += 1;
            }
        }
        let finished = !fault::dead();
        fault::arm(None);

        let mut s = reboot(&sdir);
        let n = s.captures.len();
        assert!(n >= acked && n <= acked + 1, "cut at step {cut_at}: acknowledged {acked}, found {n}");
        for i in 0..n {
            s.frame_reader(i).unwrap().read_all().unwrap();
            s.probe(i).unwrap();
        }
        // It takes the next capture, and numbering goes on from what it kept.
        s.add_capture(&frame, &probe, CaptureMeta::default()).unwrap();
        let again = Session::open(&sdir).unwrap();
        assert_eq!(again.captures.len(), n + 1, "cut at step {cut_at}");
        assert_eq!(again.captures[n].seq as usize, n + 1);
        again.frame_reader(n).unwrap().read_all().unwrap();
        if finished {
            assert_eq!(acked, 3);
            break;
        }
        cut_at += 1;
    }
    assert!(cut_at > 20, "only {cut_at} steps were cut");

    // A frame torn behind the log's back (a disk that lost a write it acknowledged) is caught
    // by its checksums, naming the file.
    let dir = tempfile::tempdir().unwrap();
    let sdir = dir.path().join("s");
    let mut s = Session::create(&sdir, manifest(20, 18)).unwrap();
    s.add_capture(&frame, &probe, CaptureMeta::default()).unwrap();
    let path = sdir.join(&s.captures[0].frame);
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 7;
    bytes[last] ^= 0x5a;
    std::fs::write(&path, &bytes).unwrap();
    let err = Session::open(&sdir).unwrap().frame_reader(0).and_then(|mut r| Ok(r.read_all()?)).unwrap_err();
    assert!(err.to_string().contains("000001.plf"), "{err}");
}
