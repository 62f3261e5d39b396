//! What `sweep`, `serve` and the demo all do before the first capture: open the session, or
//! create it with the right frame size and boxes. A replayed recording has its own frame size,
//! and one from `probelight synth` carries its boxes, its camera's focal length and its ground
//! truth ([`crate::camera::Hints`]), which the session keeps so that calibration sees the ball
//! in perspective and `eval` can score against the truth; a camera delivers the board's size.

use crate::base::Rect;
use crate::camera::{replay::ReplayCamera, Camera, CameraError, CameraSpec};
use crate::probe::{self, ProbeError};
use crate::session::{Manifest, Session, SessionError};
use std::path::Path;
use std::time::Duration;

/// Frames looked at to find the ball (`--probe-box auto`, `probe box auto`).
pub const LOCATE_FRAMES: usize = 8;

/// The ball found in the camera's next [`LOCATE_FRAMES`] frames (`None`: not found).
pub fn locate_probe(cam: &mut dyn Camera, frame_timeout: Duration) -> Result<Option<Rect>, CameraError> {
    let frames = (0..LOCATE_FRAMES)
        .map(|_| cam.next_frame(frame_timeout).map(|f| f.rgb().into_owned()))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(crate::probe::locate::locate(&frames))
}

#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Camera(#[from] CameraError),
    #[error(transparent)]
    Box(#[from] ProbeError),
    #[error("the new session needs a probe box (where the ball is in the frame): {how}")]
    NoProbeBox { how: &'static str },
    #[error("cannot read the size of the first recorded frame in {dir}")]
    FrameSize { dir: String },
}

/// The frames' size: the recording's own for a replay, `camera` (the board's) otherwise.
pub fn frame_size(spec: &CameraSpec, camera: (u32, u32)) -> Result<(u32, u32), SetupError> {
    match spec {
        CameraSpec::Replay { dir, looping } => ReplayCamera::open(dir, *looping)?
            .frame_size()
            .ok_or_else(|| SetupError::FrameSize { dir: dir.display().to_string() }),
        _ => Ok(camera),
    }
}

/// Opens the session at `dir`, or creates it: the probe box is `probe_box`, else the
/// recording's; the target box `target_box`, else the recording's, else the whole frame.
/// `camera` is the size a real camera delivers (the board's). `how` says, in the caller's terms,
/// how to give a probe box.
pub fn open_or_create(
    dir: &Path,
    camera: (u32, u32),
    spec: &CameraSpec,
    probe_box: Option<Rect>,
    target_box: Option<Rect>,
    source: String,
    how: &'static str,
) -> Result<Session, SetupError> {
    if crate::session::store::is_session(dir) {
        return Ok(Session::open(dir)?);
    }
    let hints = spec.hints();
    let probe_box = probe_box.or(hints.probe_box).ok_or(SetupError::NoProbeBox { how })?;
    let (width, height) = frame_size(spec, camera)?;
    probe::check_probe_box(probe_box, width, height)?;
    let target_box = target_box.or(hints.target_box);
    if let Some(t) = target_box {
        probe::check_target_box(t, width, height)?;
    }
    let mut manifest = Manifest::for_camera(width, height, probe_box, target_box, source);
    manifest.focal_px = hints.focal_px;
    manifest.truth = hints.truth;
    Ok(Session::create(dir, manifest)?)
}
/// Records in the session that `camera` (started) cannot lock its exposure, if so; returns
/// whether it is unlocked.
pub fn note_exposure(session: &mut Session, camera: &dyn Camera) -> Result<bool, SessionError> {
    if camera.exposure_locked() {
        return Ok(false);
    }
    session.mark_exposure_unlocked()?;
    Ok(true)
}
