//! Cameras: one trait, backends chosen in one place ([`open`]).
//!
//! * `replay:DIR` (always built): plays recorded frames (`frame_NNNN.ppm` + `frame_NNNN.json`, as
//!   `probelight synth` and a real box write them) with their metadata, so tests on x86 run the
//!   same path as the device.
//! * `v4l:/dev/videoN` (feature `v4l`): V4L2/UVC cameras, raw Bayer, YUYV or MJPEG.
//! * `libcamera[:ID]` (feature `libcamera`): libcamera sensors, raw stream where offered.
//!
//! Every backend delivers linear RGB relative to white plus the metadata the sensor reported;
//! [`lock::ExposureLock`] verifies each frame against the locked settings.

pub mod decode;
#[cfg(feature = "libcamera")]
mod libcamera_backend;
pub mod lock;
// The libcamera backend's, tested in every build.
#[cfg_attr(not(feature = "libcamera"), allow(dead_code))]
pub mod raw_format;
pub mod replay;
/// The sensor profile, now on the floor below ([`crate::sensor::profile`]), under its old path.
pub use crate::sensor::profile as sensor_profile;
pub use crate::sensor::RawMosaic;
#[cfg(feature = "v4l")]
mod v4l_backend;

use crate::base::LinearImage;
use std::path::PathBuf;
use std::time::Duration;

/// Settings a sweep locks for its whole duration.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CameraSettings {
    pub width: u32,
    pub height: u32,
    pub exposure_us: f64,
    pub analogue_gain: f64,
    /// Red and blue white-balance gains (green is 1).
    pub colour_gains: [f64; 2],
    /// Capture even when the camera has no exposure control to lock (its brightness may then
    /// drift over the sweep); the session is recorded as unlocked. Off by default: such a
    /// camera is refused with [`CameraError::NoExposureControl`].
    #[serde(default)]
    pub allow_unlocked: bool,
}

/// What the sensor reported for a frame (`None`: the backend cannot tell).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameMeta {
    pub sequence: u64,
    pub timestamp_ns: u64,
    pub exposure_us: Option<f64>,
    pub analogue_gain: Option<f64>,
    pub colour_gains: Option<[f64; 2]>,
}

/// A frame as the camera gave it, and its metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub pixels: Pixels,
    pub meta: FrameMeta,
}

/// A frame's pixels: linear RGB relative to white, or a raw sensor's mosaic, demosaiced only
/// where it is read ([`Frame::rgb`], [`Frame::rgb_within`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Pixels {
    Rgb(LinearImage),
    Raw(RawMosaic),
}

impl Frame {
    pub fn size(&self) -> (u32, u32) {
        match &self.pixels {
            Pixels::Rgb(img) => (img.width, img.height),
            Pixels::Raw(raw) => (raw.width, raw.height),
        }
    }

    /// The whole frame as linear RGB (a raw frame demosaiced).
    pub fn rgb(&self) -> std::borrow::Cow<'_, LinearImage> {
        match &self.pixels {
            Pixels::Rgb(img) => std::borrow::Cow::Borrowed(img),
            Pixels::Raw(raw) => std::borrow::Cow::Owned(raw.demosaic()),
        }
    }

    /// The frame as linear RGB where only `rect`'s pixels are filled in (black elsewhere), each as
    /// [`Frame::rgb`] gives it: a raw frame demosaics only that much (the probe box of a
    /// 2592×1944 frame in about a millisecond, against 120 ms for all of it).
    pub fn rgb_within(&self, rect: crate::base::Rect) -> std::borrow::Cow<'_, LinearImage> {
        match &self.pixels {
            Pixels::Rgb(img) => std::borrow::Cow::Borrowed(img),
            Pixels::Raw(raw) => std::borrow::Cow::Owned(raw.demosaic_within(rect)),
        }
    }

    /// The raw mosaic, for a raw frame.
    pub fn raw(&self) -> Option<&RawMosaic> {
        match &self.pixels {
            Pixels::Raw(raw) => Some(raw),
            Pixels::Rgb(_) => None,
        }
    }
}

/// What a camera can fail with; the hardware backends' own cases are built with them.
#[derive(Debug, thiserror::Error)]
#[cfg_attr(not(any(feature = "v4l", feature = "libcamera")), allow(dead_code))]
pub enum CameraError {
    #[error("no camera found by {backend}: {hint}")]
    NoCamera { backend: &'static str, hint: String },
    #[error("the {backend} backend is not built in; rebuild with `--features {feature}`")]
    NotBuilt { backend: &'static str, feature: &'static str },
    #[error("cannot parse camera `{spec}`: use replay:DIR, v4l:/dev/videoN[@FOURCC] or libcamera[:ID]")]
    BadSpec { spec: String },
    #[error("the camera stopped delivering frames after frame {after} (unplugged?)")]
    Vanished { after: u64 },
    #[error("the recording ran out after frame {after}")]
    Exhausted { after: u64 },
    #[error("no frame within {0:?}")]
    Timeout(Duration),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("frame {path}: {source}")]
    Frame { path: PathBuf, source: crate::hw::BoxError },
    #[error(
        "{camera} has no {control} control, so its exposure cannot be locked and the captures' brightness may drift; to capture anyway set `allow_unlocked_exposure = true` under [camera] in the board profile (or pass --allow-unlocked-exposure); the session is then recorded as unlocked"
    )]
    NoExposureControl { camera: String, control: &'static str },
    #[error(transparent)]
    RawFormat(#[from] raw_format::RawFormatError),
    #[error("the camera refused the settings: {0}")]
    Settings(#[source] crate::hw::BoxError),
    #[error("camera device error: {0}")]
    Device(#[source] crate::hw::BoxError),
    #[error("camera not started")]
    NotStarted,
}

/// A camera backend.
pub trait Camera: Send {
    /// Configures the sensor with locked settings and starts streaming.
    fn start(&mut self, settings: &CameraSettings) -> Result<(), CameraError>;
    /// The next frame, waiting at most `timeout`.
    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, CameraError>;
    /// Stops streaming.
    fn stop(&mut self) -> Result<(), CameraError>;
    /// A line for status output.
    fn describe(&self) -> String;
    /// Whether the exposure is locked while streaming (false: started with
    /// [`CameraSettings::allow_unlocked`] on a camera without an exposure control).
    fn exposure_locked(&self) -> bool {
        true
    }
}

/// Which backend, as given by `--camera` or the board profile.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraSpec {
    Replay {
        dir: PathBuf,
        looping: bool,
    },
    /// A V4L2 device, with the pixel format to ask for (a FourCC such as `YUYV`, `RGB3`,
    /// `BA81`); without one, raw Bayer is preferred, then YUYV, 24-bit RGB and MJPEG.
    V4l {
        device: PathBuf,
        format: Option<[u8; 4]>,
    },
    Libcamera {
        id: Option<String>,
    },
}

/// What a camera spec says before the first frame. A recording from `probelight synth` carries
/// (in its `scene.json`) the boxes, the camera's focal length and its ground truth; a live
/// camera carries none of these.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Hints {
    pub probe_box: Option<crate::base::Rect>,
    pub target_box: Option<crate::base::Rect>,
    /// Focal length in pixels (principal point at the frame centre).
    pub focal_px: Option<f64>,
    /// The recording's ground truth (`truth/`, holding `lights.json`).
    pub truth: Option<PathBuf>,
    /// The frames are a recording, not the sensor's: a sweep over them may run on a simulated
    /// clock.
    pub recorded: bool,
}

impl CameraSpec {
    pub fn hints(&self) -> Hints {
        match self {
            CameraSpec::Replay { dir, .. } => replay::hints(dir),
            _ => Hints::default(),
        }
    }
}

impl std::str::FromStr for CameraSpec {
    type Err = CameraError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || CameraError::BadSpec { spec: s.to_owned() };
        let (kind, rest) = s.split_once(':').map_or((s, None), |(k, r)| (k, Some(r)));
        match (kind, rest) {
            ("replay", Some(dir)) if !dir.is_empty() => Ok(CameraSpec::Replay { dir: dir.into(), looping: false }),
            ("replay-loop", Some(dir)) if !dir.is_empty() => Ok(CameraSpec::Replay { dir: dir.into(), looping: true }),
            ("v4l", Some(rest)) if !rest.is_empty() => {
                let (dev, format) = match rest.rsplit_once('@') {
                    Some((dev, f)) => {
                        let f: [u8; 4] = format!("{f:<4}").into_bytes().try_into().map_err(|_| bad())?;
                        (dev, Some(f))
                    }
                    None => (rest, None),
                };
                if dev.is_empty() {
                    return Err(bad());
                }
                Ok(CameraSpec::V4l { device: dev.into(), format })
            }
            ("v4l", None) => Ok(CameraSpec::V4l { device: "/dev/video0".into(), format: None }),
            ("libcamera", id) => Ok(CameraSpec::Libcamera { id: id.filter(|i| !i.is_empty()).map(str::to_owned) }),
            _ => Err(bad()),
        }
    }
}

/// Opens the backend a spec names: the one place that chooses backends.
pub fn open(spec: &CameraSpec, profile: &sensor_profile::SensorProfile) -> Result<Box<dyn Camera>, CameraError> {
    match spec {
        CameraSpec::Replay { dir, looping } => Ok(Box::new(replay::ReplayCamera::open(dir, *looping)?)),
        #[cfg(feature = "v4l")]
        CameraSpec::V4l { device, format } => {
            Ok(Box::new(v4l_backend::V4lCamera::open(device, profile.clone(), *format)?))
        }
        #[cfg(not(feature = "v4l"))]
        CameraSpec::V4l { .. } => {
            let _ = profile;
            Err(CameraError::NotBuilt { backend: "v4l", feature: "v4l" })
        }
        #[cfg(feature = "libcamera")]
        CameraSpec::Libcamera { id } => {
            Ok(Box::new(libcamera_backend::LibcameraCamera::open(id.clone(), profile.clone())?))
        }
        #[cfg(not(feature = "libcamera"))]
        CameraSpec::Libcamera { .. } => Err(CameraError::NotBuilt { backend: "libcamera", feature: "libcamera" }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse() {
        assert_eq!("replay:/x".parse::<CameraSpec>().unwrap(), CameraSpec::Replay { dir: "/x".into(), looping: false });
        assert_eq!(
            "v4l".parse::<CameraSpec>().unwrap(),
            CameraSpec::V4l { device: "/dev/video0".into(), format: None }
        );
        assert_eq!(
            "v4l:/dev/video3@YUYV".parse::<CameraSpec>().unwrap(),
            CameraSpec::V4l { device: "/dev/video3".into(), format: Some(*b"YUYV") }
        );
        // A short FourCC is padded with spaces, as V4L2 spells `Y10 `.
        assert_eq!(
            "v4l:/dev/video0@Y10".parse::<CameraSpec>().unwrap(),
            CameraSpec::V4l { device: "/dev/video0".into(), format: Some(*b"Y10 ") }
        );
        for bad in ["v4l:@YUYV", "v4l:/dev/video0@TOOLONG"] {
            assert!(bad.parse::<CameraSpec>().is_err(), "{bad}");
        }
        assert_eq!("libcamera".parse::<CameraSpec>().unwrap(), CameraSpec::Libcamera { id: None });
        assert!("replay:".parse::<CameraSpec>().is_err());
        assert!("webcam".parse::<CameraSpec>().is_err());
    }

    #[test]
    fn an_empty_recording_is_no_camera() {
        let dir = tempfile::tempdir().unwrap();
        let spec = CameraSpec::Replay { dir: dir.path().into(), looping: false };
        match open(&spec, &sensor_profile::SensorProfile::generic()) {
            Err(CameraError::NoCamera { backend: "replay", .. }) => {}
            other => panic!("expected no camera, got {:?}", other.map(|c| c.describe())),
        }
    }

    /// Without its feature, a hardware backend says how to build it in (with it, tests/hil.rs
    /// checks the "no camera found" answers against the real libraries).
    #[cfg(not(feature = "libcamera"))]
    #[test]
    fn libcamera_not_built_in_says_which_feature_builds_it() {
        let r = open(&CameraSpec::Libcamera { id: None }, &sensor_profile::SensorProfile::generic());
        let err = r.err().expect("libcamera is not built in");
        assert!(matches!(err, CameraError::NotBuilt { feature: "libcamera", .. }), "{err:?}");
        assert!(err.to_string().contains("--features libcamera"), "{err}");
    }

    #[cfg(not(feature = "v4l"))]
    #[test]
    fn v4l_not_built_in_says_which_feature_builds_it() {
        let spec = CameraSpec::V4l { device: "/dev/video-probelight-none".into(), format: None };
        let err = open(&spec, &sensor_profile::SensorProfile::generic()).err().expect("v4l is not built in");
        assert!(matches!(err, CameraError::NotBuilt { feature: "v4l", .. }), "{err:?}");
    }

    #[test]
    fn a_raw_frame_demosaiced_within_a_box_is_the_whole_demosaic_there_and_black_elsewhere() {
        use crate::base::Rect;
        let profile = sensor_profile::SensorProfile {
            cfa: sensor_profile::Cfa::Bggr,
            ..sensor_profile::SensorProfile::generic()
        };
        let (width, height) = (23, 19);
        let codes = (0..width * height).map(|i| (64 + (i * 37) % 960) as u16).collect();
        let raw = RawMosaic { width, height, codes, profile, gains: [1.7, 1.3] };
        let frame = Frame { pixels: Pixels::Raw(raw.clone()), meta: FrameMeta::default() };
        let whole = frame.rgb().into_owned();
        for rect in
            [Rect { x: 5, y: 4, w: 9, h: 7 }, Rect { x: 0, y: 0, w: 4, h: 19 }, Rect { x: 20, y: 15, w: 10, h: 10 }]
        {
            let part = frame.rgb_within(rect);
            for y in 0..height {
                for x in 0..width {
                    let inside = x >= rect.x && x < rect.x + rect.w && y >= rect.y && y < rect.y + rect.h;
                    let want = if inside { whole.pixel(x, y) } else { [0.0; 3] };
                    assert_eq!(part.pixel(x, y), want, "({x}, {y}) of {rect:?}");
                }
            }
        }
        assert_eq!(frame.size(), (width, height));
        assert_eq!(frame.raw(), Some(&raw));
    }
}
