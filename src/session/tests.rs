use super::*;
use crate::base::{Rect, Transfer};

pub fn manifest(w: u32, h: u32) -> Manifest {
    Manifest {
        format_version: FORMAT_VERSION,
        width: w,
        height: h,
        probe_box: Some(Rect { x: 0, y: 0, w: 16, h: 16 }),
        target_box: None,
        transfer: Transfer::Linear,
        source: "test".into(),
        truth: None,
        focal_px: None,
        exposure_unlocked: false,
    }
}

#[test]
fn captures_round_trip_and_survive_reopen() {
    let dir = tempfile::tempdir().unwrap();
    let sdir = dir.path().join("s");
    let mut s = Session::create(&sdir, manifest(20, 18)).unwrap();
    let mut frame = LinearImage::new(20, 18);
    frame.data.iter_mut().enumerate().for_each(|(i, x)| *x = (i % 7) as f32 / 7.0);
    let probe: Vec<f32> = (0..PROBE_LEN).map(|i| (i % 11) as f32 / 10.0).collect();
    for _ in 0..3 {
        s.add_capture(&frame, &probe, CaptureMeta::default()).unwrap();
    }
    drop(s);
    let s = Session::open(&sdir).unwrap();
    assert_eq!(s.captures.len(), 3);
    assert_eq!(s.captures[2].seq, 3);
    let p = s.probe(1).unwrap();
    let want = ProbeVector::encode(&probe).unwrap().vector.decode();
    assert_eq!(p, want);
    let f = s.frame_reader(0).unwrap().read_all().unwrap();
    assert!((f.data[5] - frame.data[5]).abs() < 1e-4);
}

#[test]
fn an_unlocked_exposure_is_recorded_once_and_old_manifests_read_as_locked() {
    let dir = tempfile::tempdir().unwrap();
    let sdir = dir.path().join("s");
    let mut s = Session::create(&sdir, manifest(20, 18)).unwrap();
    let text = std::fs::read_to_string(sdir.join(MANIFEST)).unwrap();
    assert!(!text.contains("exposure_unlocked"), "a locked session's manifest stays as before: {text}");
    assert!(!Session::open(&sdir).unwrap().manifest.exposure_unlocked);
    s.mark_exposure_unlocked().unwrap();
    s.mark_exposure_unlocked().unwrap();
    let reopened = Session::open(&sdir).unwrap();
    assert!(reopened.manifest.exposure_unlocked);
    let text = std::fs::read_to_string(sdir.join(MANIFEST)).unwrap();
    assert!(text.contains("\"exposure_unlocked\": true"), "{text}");
}

#[test]
fn wrong_sizes_newer_formats_and_non_sessions_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let sdir = dir.path().join("s");
    let mut s = Session::create(&sdir, manifest(20, 18)).unwrap();
    let err = s.add_capture(&LinearImage::new(21, 18), &vec![0.0; PROBE_LEN], CaptureMeta::default());
    assert!(matches!(err, Err(SessionError::FrameSize { got_w: 21, .. })));
    assert!(s.captures.is_empty());
    assert!(matches!(Session::create(&sdir, manifest(20, 18)), Err(SessionError::Exists { .. })));
    // What a kill during an older creation left (empty frames/ and probes/) is taken over;
    // anything else is refused.
    let half = dir.path().join("half");
    std::fs::create_dir_all(half.join("frames")).unwrap();
    std::fs::create_dir_all(half.join("probes")).unwrap();
    let taken = Session::create(&half, manifest(20, 18)).unwrap();
    assert!(taken.captures.is_empty() && half.join(MANIFEST).exists());
    let busy = dir.path().join("busy");
    std::fs::create_dir_all(busy.join("frames")).unwrap();
    std::fs::write(busy.join("frames/000001.ppm"), b"x").unwrap();
    assert!(matches!(Session::create(&busy, manifest(20, 18)), Err(SessionError::Exists { .. })));
    assert!(!dir.path().join(".half.creating").exists());
    let mut m = manifest(20, 18);
    m.format_version = 7;
    std::fs::write(sdir.join(MANIFEST), serde_json::to_vec(&m).unwrap()).unwrap();
    assert!(matches!(Session::open(&sdir), Err(SessionError::NewerFormat { found: 7, .. })));
    assert!(matches!(Session::open(dir.path()), Err(SessionError::NotASession { .. })));
}
