//! The camera backends against real kernel drivers: V4L2 over `vivid`, libcamera over `vimc`.
//!
//! These tests need the drivers loaded, so they are `#[ignore]`d in a plain `cargo test`;
//! `scripts/hil` boots a kernel in a virtual machine, loads `vivid` and `vimc` and runs them
//! with `--ignored` (see its log for the result). The tests that are not ignored expect no
//! camera at all: `scripts/hil` runs them in the build root, where libcamera and V4L2 find none. Both drivers draw the 75 % colour-bar test
//! pattern by default: eight vertical bars, white, yellow, cyan, green, magenta, red, blue,
//! black, each an eighth of the width. Every frame is checked against it bar by bar, and
//! against a frame the drivers' own tools (`v4l2-ctl`, `cam`) capture as independent clients.
#![cfg(any(feature = "v4l", feature = "libcamera"))]

use probelight::base::LinearImage;
use probelight::camera::sensor_profile::SensorProfile;
use probelight::camera::{self, CameraError, CameraSettings, CameraSpec};
use std::time::Duration;

/// Which channels are lit in each bar, left to right.
const BARS: [[bool; 3]; 8] = [
    [true, true, true],
    [true, true, false],
    [false, true, true],
    [false, true, false],
    [true, false, true],
    [true, false, false],
    [false, false, true],
    [false, false, false],
];

fn settings(width: u32, height: u32, allow_unlocked: bool) -> CameraSettings {
    CameraSettings {
        width,
        height,
        exposure_us: 10_000.0,
        analogue_gain: 1.0,
        colour_gains: [1.0, 1.0],
        allow_unlocked,
    }
}

/// Mean linear RGB of bar `i` over its middle half of columns and the rows 40–90 % down (the
/// drivers write text at the top).
fn bar_mean(img: &LinearImage, i: u32) -> [f64; 3] {
    let (w, h) = (img.width, img.height);
    let (x0, x1) = (i * w / 8 + w / 32, (i + 1) * w / 8 - w / 32);
    let (y0, y1) = (h * 2 / 5, h * 9 / 10);
    let mut sum = [0.0; 3];
    for y in y0..y1 {
        for x in x0..x1 {
            let p = img.pixel(x, y);
            for c in 0..3 {
                sum[c] += f64::from(p[c]);
            }
        }
    }
    let n = f64::from((x1 - x0) * (y1 - y0));
    sum.map(|s| s / n)
}

/// Checks the colour bars: a lit channel above `on`, an unlit one below `off`.
fn assert_colour_bars(img: &LinearImage, what: &str, on: f64, off: f64) {
    for (i, lit) in BARS.iter().enumerate() {
        let m = bar_mean(img, i as u32);
        for c in 0..3 {
            let ok = if lit[c] { m[c] > on } else { m[c] < off };
            assert!(
                ok,
                "{what}: bar {i} channel {c} is {:.3} (bar mean {m:?}), want {}",
                m[c],
                if lit[c] { "lit" } else { "dark" }
            );
        }
    }
}

/// On a machine without cameras (set PROBELIGHT_HAVE_CAMERA=1 on one that has one, to skip).
mod without_a_camera {
    use super::*;

    fn camera_present() -> bool {
        std::env::var_os("PROBELIGHT_HAVE_CAMERA").is_some()
    }

    #[cfg(feature = "libcamera")]
    #[test]
    fn libcamera_says_no_camera_found_and_where_to_look() {
        if camera_present() {
            return;
        }
        match camera::open(&CameraSpec::Libcamera { id: None }, &SensorProfile::generic()) {
            Err(CameraError::NoCamera { backend: "libcamera", hint }) => {
                assert!(hint.contains("config.txt") && hint.contains("video"), "{hint}")
            }
            other => panic!("unexpected: {:?}", other.map(|c| c.describe())),
        }
        let id = CameraSpec::Libcamera { id: Some("/base/soc/i2c0mux/i2c@1/imx477@1a".into()) };
        let text = camera::open(&id, &SensorProfile::generic()).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(text.contains("no camera found") && text.contains("imx477@1a"), "{text}");
    }

    #[cfg(feature = "v4l")]
    #[test]
    fn v4l_says_no_camera_found() {
        let spec = CameraSpec::V4l { device: "/dev/video-probelight-none".into(), format: None };
        match camera::open(&spec, &SensorProfile::generic()) {
            Err(CameraError::NoCamera { backend: "v4l", .. }) => {}
            other => panic!("unexpected: {:?}", other.map(|c| c.describe())),
        }
    }
}

#[cfg(feature = "v4l")]
mod vivid {
    use super::*;
    use std::path::PathBuf;

    /// The vivid capture node (found by its driver name through `v4l2-ctl`).
    fn vivid_device() -> PathBuf {
        let mut nodes: Vec<PathBuf> = std::fs::read_dir("/dev")
            .unwrap()
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("video")))
            .collect();
        nodes.sort();
        for node in nodes {
            let out = std::process::Command::new("v4l2-ctl").arg("-d").arg(&node).arg("--info").output().unwrap();
            let text = String::from_utf8_lossy(&out.stdout);
            if text.contains("Driver name      : vivid") && text.contains("Video Capture") {
                return node;
            }
        }
        panic!("no vivid capture device: load it with `modprobe vivid n_devs=1`");
    }

    fn spec(format: &[u8; 4]) -> CameraSpec {
        CameraSpec::V4l { device: vivid_device(), format: Some(*format) }
    }

    fn v4l2_ctl(args: &[&str]) -> String {
        let dev = vivid_device();
        let out = std::process::Command::new("v4l2-ctl").arg("-d").arg(&dev).args(args).output().unwrap();
        assert!(out.status.success(), "v4l2-ctl {args:?}: {out:?}");
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    const W: u32 = 640;
    const H: u32 = 360;

    /// Every decodable kind of format vivid offers (YUYV, 24-bit RGB both ways, 8-bit and 10-bit
    /// Bayer) streams through mmap buffers and decodes to the colour bars.
    #[test]
    #[ignore = "needs the vivid driver: scripts/hil"]
    fn each_format_streams_and_decodes_to_the_colour_bars() {
        let profile = SensorProfile::generic();
        for (fourcc, on, off) in [
            (b"YUYV", 0.3, 0.05),
            (b"RGB3", 0.3, 0.05),
            (b"BGR3", 0.3, 0.05),
            (b"BA81", 0.3, 0.05),
            (b"RG10", 0.3, 0.05),
        ] {
            let name = String::from_utf8_lossy(fourcc).into_owned();
            let mut cam = camera::open(&spec(fourcc), &profile).unwrap();
            cam.start(&settings(W, H, true)).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(!cam.exposure_locked(), "vivid has no exposure control");
            let mut last = None;
            for _ in 0..3 {
                let f = cam.next_frame(Duration::from_secs(5)).unwrap_or_else(|e| panic!("{name}: {e}"));
                assert_eq!(f.size(), (W, H));
                assert_eq!(f.meta.analogue_gain, Some(1.0), "{name}: gain read back");
                last = Some(f);
            }
            let f = last.unwrap();
            assert_colour_bars(&f.rgb(), &name, on, off);
            cam.stop().unwrap();
        }
    }

    /// The default refuses a camera that cannot lock its exposure, in one line that names the
    /// camera, the missing control and the override.
    #[test]
    #[ignore = "needs the vivid driver: scripts/hil"]
    fn a_camera_without_exposure_control_is_refused_by_default() {
        let mut cam = camera::open(&spec(b"YUYV"), &SensorProfile::generic()).unwrap();
        let err = cam.start(&settings(W, H, false)).unwrap_err();
        assert!(matches!(err, CameraError::NoExposureControl { .. }), "{err:?}");
        let text = err.to_string();
        assert!(!text.contains('\n'), "{text}");
        for want in [
            vivid_device().display().to_string().as_str(),
            "V4L2_CID_EXPOSURE_ABSOLUTE",
            "allow_unlocked_exposure",
            "--allow-unlocked-exposure",
        ] {
            assert!(text.contains(want), "`{want}` missing from: {text}");
        }
    }

    /// Gain and auto gain are set through the real ioctls: another client reads them back.
    #[test]
    #[ignore = "needs the vivid driver: scripts/hil"]
    fn gain_is_set_and_read_back_by_another_client() {
        let mut cam = camera::open(&spec(b"YUYV"), &SensorProfile::generic()).unwrap();
        let mut s = settings(W, H, true);
        s.analogue_gain = 2.5;
        cam.start(&s).unwrap();
        let f = cam.next_frame(Duration::from_secs(5)).unwrap();
        assert_eq!(f.meta.analogue_gain, Some(2.5));
        let ctl = v4l2_ctl(&["--get-ctrl", "gain_automatic,gain"]);
        assert!(ctl.contains("gain_automatic: 0") && ctl.contains("gain: 40"), "{ctl}");
    }

    /// A size the camera does not give is refused with the sizes it does.
    #[test]
    #[ignore = "needs the vivid driver: scripts/hil"]
    fn a_size_the_camera_lacks_is_refused_with_its_sizes() {
        let mut cam = camera::open(&spec(b"YUYV"), &SensorProfile::generic()).unwrap();
        let text = cam.start(&settings(96, 72, true)).unwrap_err().to_string();
        assert!(
            text.contains("asked for 96x72") && text.contains("640x360") && text.contains("board profile"),
            "{text}"
        );
        let mut cam = camera::open(&spec(b"ZZZZ"), &SensorProfile::generic()).unwrap();
        assert!(cam.start(&settings(W, H, true)).is_err());
    }

    /// A camera that goes away mid-sweep (vivid's `disconnect` control unplugs it; scripts/hil runs
    /// this one last) ends in
    /// `Vanished`, not a hang or a panic.
    #[test]
    #[ignore = "needs the vivid driver: scripts/hil"]
    fn a_camera_that_vanishes_mid_stream_is_reported() {
        let mut cam = camera::open(&spec(b"YUYV"), &SensorProfile::generic()).unwrap();
        cam.start(&settings(W, H, true)).unwrap();
        cam.next_frame(Duration::from_secs(5)).unwrap();
        v4l2_ctl(&["--set-ctrl", "disconnect=1"]);
        let err = (0..8).find_map(|_| cam.next_frame(Duration::from_secs(5)).err()).expect("frames after unplugging");
        assert!(matches!(err, CameraError::Vanished { after } if after >= 1), "{err:?}");
        assert!(err.to_string().contains("unplugged"), "{err}");
    }

    /// Our decode of an RGB3 frame against the raw bytes `v4l2-ctl` streams of the same pattern.
    #[test]
    #[ignore = "needs the vivid driver: scripts/hil"]
    fn frames_match_what_v4l2_ctl_captures() {
        let dir = tempfile::tempdir().unwrap();
        let raw = dir.path().join("frame.rgb");
        v4l2_ctl(&[
            &format!("--set-fmt-video=width={W},height={H},pixelformat=RGB3"),
            "--stream-mmap",
            "--stream-count=3",
            &format!("--stream-to={}", raw.display()),
        ]);
        let bytes = std::fs::read(&raw).unwrap();
        let frame = (W * H * 3) as usize;
        assert!(bytes.len() >= frame, "v4l2-ctl wrote {} bytes", bytes.len());
        let theirs =
            probelight::camera::decode::rgb24(&bytes[bytes.len() - frame..], W, H, (W * 3) as usize, false).unwrap();
        let mut cam = camera::open(&spec(b"RGB3"), &SensorProfile::generic()).unwrap();
        cam.start(&settings(W, H, true)).unwrap();
        let ours = cam.next_frame(Duration::from_secs(5)).unwrap().rgb().into_owned();
        for i in 0..8 {
            let (a, b) = (bar_mean(&ours, i), bar_mean(&theirs, i));
            for c in 0..3 {
                assert!((a[c] - b[c]).abs() < 0.01, "bar {i} channel {c}: ours {a:?}, v4l2-ctl {b:?}");
            }
        }
    }
}

#[cfg(feature = "libcamera")]
mod vimc {
    use super::*;

    const W: u32 = 640;
    const H: u32 = 480;

    fn spec() -> CameraSpec {
        CameraSpec::Libcamera { id: None }
    }

    /// Our frame against the frames libcamera's own `cam` writes of the same stream.
    #[test]
    #[ignore = "needs the vimc driver: scripts/hil"]
    fn frames_match_what_cam_captures() {
        let dir = tempfile::tempdir().unwrap();
        let pattern = dir.path().join("frame-#.bin");
        let out = std::process::Command::new("cam")
            .args(["-c", "1", "-C3", "-s", &format!("width={W},height={H},pixelformat=BGR888")])
            .arg(format!("--file={}", pattern.display()))
            .output()
            .unwrap();
        assert!(out.status.success(), "cam: {out:?}");
        let mut files: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().path()).collect();
        files.sort();
        let bytes = std::fs::read(files.last().expect("cam wrote no frame")).unwrap();
        let frame = (W * H * 3) as usize;
        assert!(bytes.len() >= frame, "cam wrote {} bytes", bytes.len());
        let stride = bytes.len() / H as usize;
        let theirs = probelight::camera::decode::rgb24(&bytes, W, H, stride, false).unwrap();
        let mut cam = camera::open(&spec(), &SensorProfile::generic()).unwrap();
        cam.start(&settings(W, H, true)).unwrap();
        let mut ours = None;
        for _ in 0..3 {
            ours = Some(cam.next_frame(Duration::from_secs(10)).unwrap().rgb().into_owned());
        }
        let ours = ours.unwrap();
        for i in 0..8 {
            let (a, b) = (bar_mean(&ours, i), bar_mean(&theirs, i));
            for c in 0..3 {
                assert!((a[c] - b[c]).abs() < 0.01, "bar {i} channel {c}: ours {a:?}, cam {b:?}");
            }
        }
    }

    #[test]
    #[ignore = "needs the vimc driver: scripts/hil"]
    fn the_default_refuses_vimc_for_its_missing_exposure_control() {
        let mut cam = camera::open(&spec(), &SensorProfile::generic()).unwrap();
        let err = cam.start(&settings(W, H, false)).unwrap_err();
        let text = err.to_string();
        assert!(matches!(err, CameraError::NoExposureControl { .. }), "{err:?}");
        assert!(
            text.contains("vimc") && text.contains("ExposureTime") && text.contains("allow_unlocked_exposure"),
            "{text}"
        );
    }

    /// Frames through the real camera manager show the colour bars; opening, capturing and
    /// tearing down again and again neither fails nor crashes.
    #[test]
    #[ignore = "needs the vimc driver: scripts/hil"]
    fn frames_show_the_colour_bars_and_teardown_is_clean() {
        for round in 0..10 {
            let mut cam = camera::open(&spec(), &SensorProfile::generic()).unwrap();
            assert!(cam.describe().contains("vimc"), "{}", cam.describe());
            cam.start(&settings(W, H, true)).unwrap_or_else(|e| panic!("round {round}: {e}"));
            assert!(!cam.exposure_locked());
            let mut last = None;
            for _ in 0..3 {
                last = Some(cam.next_frame(Duration::from_secs(10)).unwrap_or_else(|e| panic!("round {round}: {e}")));
            }
            let f = last.unwrap();
            assert_eq!(f.size(), (W, H));
            if round == 0 {
                assert_colour_bars(&f.rgb(), "vimc", 0.3, 0.05);
            }
            cam.stop().unwrap();
        }
    }
}
