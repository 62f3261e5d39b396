//! The replay camera: recorded frames with their metadata, in sequence order.
//!
//! A recording is a folder of `frame_NNNN.ppm` (or `.png`/`.tif`, 16-bit linear) with optional
//! `frame_NNNN.json` ([`Sidecar`]: sequence, timestamp_ns, exposure_us, analogue_gain,
//! colour_gains, and for raw mosaics the CFA and levels; every field optional). Running out of frames is [`CameraError::Exhausted`] (a sweep over it ends there, done), not a camera
//! unplugged mid-sweep would be; `looping` starts over instead (sequence numbers keep growing).

use super::{Camera, CameraError, CameraSettings, Frame, FrameMeta, Pixels, RawMosaic};
use crate::base::transfer::Transfer;
use crate::image_io;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A recorded frame's metadata, `frame_NNNN.json` (what `probelight synth` writes; a missing
/// field takes the replay's default).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Sidecar {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sequence: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timestamp_ns: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exposure_us: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub analogue_gain: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub colour_gains: Option<[f64; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bit_depth: Option<u32>,
    /// For raw mosaics: the CFA pattern and the levels of the codes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cfa: Option<super::sensor_profile::Cfa>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub black_level: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub white_level: Option<f64>,
}

/// The part of a recording's `scene.json` a camera user needs (the rest describes the render).
#[derive(serde::Deserialize)]
struct RecordedScene {
    probe_box: crate::base::Rect,
    target_box: crate::base::Rect,
    #[serde(default)]
    focal_px: Option<f64>,
}

/// What the recording in `dir` carries (see [`super::Hints`]).
pub fn hints(dir: &Path) -> super::Hints {
    let scene: Option<RecordedScene> =
        std::fs::read(dir.join("scene.json")).ok().and_then(|b| serde_json::from_slice(&b).ok());
    let truth = dir.join("truth");
    super::Hints {
        probe_box: scene.as_ref().map(|s| s.probe_box),
        target_box: scene.as_ref().map(|s| s.target_box),
        focal_px: scene.as_ref().and_then(|s| s.focal_px),
        truth: (scene.is_some() && truth.join("lights.json").exists())
            .then(|| std::fs::canonicalize(&truth).unwrap_or(truth)),
        recorded: true,
    }
}

pub struct ReplayCamera {
    dir: PathBuf,
    frames: Vec<PathBuf>,
    next: usize,
    delivered: u64,
    looping: bool,
    started: bool,
}

impl ReplayCamera {
    pub fn open(dir: &Path, looping: bool) -> Result<Self, CameraError> {
        let entries = std::fs::read_dir(dir).map_err(|source| CameraError::Io { path: dir.to_owned(), source })?;
        let mut frames: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
                name.starts_with("frame_")
                    && [".ppm", ".pgm", ".png", ".tif", ".tiff"].iter().any(|e| name.ends_with(e))
            })
            .collect();
        frames.sort();
        if frames.is_empty() {
            return Err(CameraError::NoCamera {
                backend: "replay",
                hint: format!("{} holds no frame_NNNN.ppm recordings", dir.display()),
            });
        }
        Ok(ReplayCamera { dir: dir.to_owned(), frames, next: 0, delivered: 0, looping, started: false })
    }

    /// The size of the recorded frames (the first one's header); a raw mosaic is demosaicked to
    /// the same size.
    pub fn frame_size(&self) -> Option<(u32, u32)> {
        image::image_dimensions(&self.frames[0]).ok()
    }
}

/// A raw mosaic recording (a one-channel image of sensor codes with its CFA and levels in the
/// sidecar), demosaiced as a raw sensor's frames are.
fn raw_frame(path: &Path, sidecar: &Sidecar, cfa: super::sensor_profile::Cfa) -> Result<RawMosaic, CameraError> {
    let bad = |why: String| CameraError::Frame { path: path.to_owned(), source: why.into() };
    let img =
        image::open(path).map_err(|e| CameraError::Frame { path: path.to_owned(), source: e.into() })?.into_luma16();
    let bits = sidecar.bit_depth.unwrap_or(16).clamp(1, 16);
    let profile = super::sensor_profile::SensorProfile {
        name: "recording".into(),
        bits,
        black_level: sidecar.black_level.unwrap_or(0.0),
        white_level: sidecar.white_level.unwrap_or(f64::from((1u32 << bits) - 1)),
        cfa,
        colour_matrix: None,
    };
    if profile.white_level <= profile.black_level {
        return Err(bad("white_level must exceed black_level".into()));
    }
    let (width, height) = img.dimensions();
    let gains = sidecar.colour_gains.unwrap_or([1.0, 1.0]);
    Ok(RawMosaic { width, height, codes: img.into_raw(), profile, gains })
}

impl Camera for ReplayCamera {
    fn start(&mut self, _settings: &CameraSettings) -> Result<(), CameraError> {
        self.started = true;
        Ok(())
    }

    fn next_frame(&mut self, _timeout: Duration) -> Result<Frame, CameraError> {
        if !self.started {
            return Err(CameraError::NotStarted);
        }
        if self.next >= self.frames.len() {
            if !self.looping {
                return Err(CameraError::Exhausted { after: self.delivered });
            }
            self.next = 0;
        }
        let path = &self.frames[self.next];
        self.next += 1;
        let sidecar: Sidecar = match std::fs::read(path.with_extension("json")) {
            Ok(bytes) => serde_json::from_slice(&bytes)
                .map_err(|e| CameraError::Frame { path: path.with_extension("json"), source: e.into() })?,
            Err(_) => Sidecar::default(),
        };
        let pixels = match sidecar.cfa {
            Some(cfa) => Pixels::Raw(raw_frame(path, &sidecar, cfa)?),
            None => Pixels::Rgb(
                image_io::load(path, Transfer::Linear)
                    .map_err(|e| CameraError::Frame { path: path.clone(), source: e.into() })?,
            ),
        };
        self.delivered += 1;
        let meta = FrameMeta {
            sequence: if self.looping { self.delivered } else { sidecar.sequence.unwrap_or(self.delivered) },
            timestamp_ns: sidecar.timestamp_ns.unwrap_or(0),
            exposure_us: sidecar.exposure_us,
            analogue_gain: sidecar.analogue_gain,
            colour_gains: sidecar.colour_gains,
        };
        Ok(Frame { pixels, meta })
    }

    fn stop(&mut self) -> Result<(), CameraError> {
        self.started = false;
        Ok(())
    }

    fn describe(&self) -> String {
        format!("replay of {} frames from {}", self.frames.len(), self.dir.display())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_damaged_sidecar_is_an_error_that_keeps_its_cause() {
        let tmp = tempfile::tempdir().unwrap();
        let img = crate::base::LinearImage::new(8, 6);
        crate::image_io::save_linear(&tmp.path().join("frame_0001.ppm"), &img).unwrap();
        std::fs::write(tmp.path().join("frame_0001.json"), b"{\"sequence\": ").unwrap();
        let mut cam = ReplayCamera::open(tmp.path(), false).unwrap();
        cam.started = true;
        let err = cam.next_frame(Duration::from_millis(10)).unwrap_err();
        assert!(matches!(err, CameraError::Frame { .. }), "{err}");
        assert!(err.to_string().contains("frame_0001.json"), "{err}");
        let cause = std::error::Error::source(&err).expect("the JSON error is kept as the source");
        assert!(cause.downcast_ref::<serde_json::Error>().is_some(), "{cause}");
    }
}

#[cfg(test)]
mod hint_tests {
    use crate::base::Rect;
    use crate::camera::{CameraSpec, Hints};

    #[test]
    fn a_recording_tells_its_boxes_focal_length_and_truth_and_a_live_camera_nothing() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        // A folder of frames alone: recorded, nothing more known.
        let plain = CameraSpec::Replay { dir: dir.to_owned(), looping: false }.hints();
        assert_eq!(plain, Hints { recorded: true, ..Hints::default() });
        // With the scene `probelight synth` writes (extra fields are the renderer's own).
        std::fs::write(
            dir.join("scene.json"),
            br#"{"scene":"x","probe_box":{"x":1,"y":2,"w":30,"h":30},"target_box":{"x":0,"y":0,"w":40,"h":50},"focal_px":490.5,"seed":3}"#,
        )
        .unwrap();
        std::fs::create_dir_all(dir.join("truth")).unwrap();
        std::fs::write(dir.join("truth/lights.json"), b"[]").unwrap();
        let h = CameraSpec::Replay { dir: dir.to_owned(), looping: false }.hints();
        assert_eq!(h.probe_box, Some(Rect { x: 1, y: 2, w: 30, h: 30 }));
        assert_eq!(h.target_box, Some(Rect { x: 0, y: 0, w: 40, h: 50 }));
        assert_eq!(h.focal_px, Some(490.5));
        assert_eq!(h.truth, Some(std::fs::canonicalize(dir.join("truth")).unwrap()));
        assert!(h.recorded);
        // A damaged scene is no scene: the frames still replay, with nothing assumed.
        std::fs::write(dir.join("scene.json"), b"{\"probe_box\": 3").unwrap();
        let damaged = CameraSpec::Replay { dir: dir.to_owned(), looping: false }.hints();
        assert_eq!(damaged, Hints { recorded: true, ..Hints::default() });
        assert_eq!(CameraSpec::V4l { device: "/dev/video0".into(), format: None }.hints(), Hints::default());
    }
}
