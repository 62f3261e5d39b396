//! The manifest, `manifest.json`: what a session is (frame size, probe and target boxes,
//! transfer, ground truth), read with a check of its format version and written atomically.

use super::{atomic, SessionError, FORMAT_VERSION};
use crate::base::{Rect, Transfer};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub(crate) const MANIFEST: &str = "manifest.json";

/// The manifest, `manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format_version: u32,
    pub width: u32,
    pub height: u32,
    /// Where the probe sits in each frame; `None` when the probe was shot in separate pictures.
    pub probe_box: Option<Rect>,
    /// The region that is relit; `None` is the whole frame.
    pub target_box: Option<Rect>,
    pub transfer: Transfer,
    /// Free text: where the captures came from.
    pub source: String,
    /// A folder of ground truth (synthetic sessions), if any.
    #[serde(default)]
    pub truth: Option<PathBuf>,
    /// The camera's focal length in pixels at this frame size (principal point at the centre),
    /// if known: synthetic probes then see the ball from where the camera does.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub focal_px: Option<f64>,
    /// Some captures were taken by a camera whose exposure could not be locked (their
    /// brightness may differ by more than the light does).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub exposure_unlocked: bool,
}

impl Manifest {
    /// A session filled by a camera: linear frames of `width × height` with the probe at
    /// `probe_box`, no ground truth.
    pub fn for_camera(width: u32, height: u32, probe_box: Rect, target_box: Option<Rect>, source: String) -> Self {
        Manifest {
            format_version: FORMAT_VERSION,
            width,
            height,
            probe_box: Some(probe_box),
            target_box,
            transfer: Transfer::Linear,
            source,
            truth: None,
            focal_px: None,
            exposure_unlocked: false,
        }
    }

    /// The relit region (target box or whole frame).
    pub fn region(&self) -> Rect {
        self.target_box.unwrap_or(Rect { x: 0, y: 0, w: self.width, h: self.height })
    }

    /// What a frame stores when the session has a target box: the box, and the ball with as much
    /// around it as its outline fit reads ([`crate::probe::outline::Window::around`] grows the
    /// inscribed circle by half its size; this grows the box by its size). `None`: the whole frame.
    pub fn stored_regions(&self) -> Option<Vec<Rect>> {
        let target = self.target_box?;
        let mut keep = vec![target];
        if let Some(b) = self.probe_box {
            let (x0, y0) = (b.x.saturating_sub(b.w), b.y.saturating_sub(b.h));
            let (x1, y1) = ((b.x + 2 * b.w).min(self.width), (b.y + 2 * b.h).min(self.height));
            keep.push(Rect { x: x0, y: y0, w: x1.saturating_sub(x0), h: y1.saturating_sub(y0) });
        }
        Some(keep)
    }
}

pub(super) fn read_manifest(dir: &Path) -> Result<Manifest, SessionError> {
    let mpath = dir.join(MANIFEST);
    if !mpath.exists() {
        return Err(SessionError::NotASession { path: dir.to_owned() });
    }
    let bytes = std::fs::read(&mpath).map_err(|e| SessionError::io(&mpath, e))?;
    let value: serde_json::Value =
        serde_json::from_slice(&bytes).map_err(|e| SessionError::BadManifest { path: mpath.clone(), why: e.into() })?;
    let found = value.get("format_version").and_then(|v| v.as_u64()).unwrap_or(0) as u32;
    if found > FORMAT_VERSION {
        return Err(SessionError::NewerFormat { path: dir.to_owned(), found });
    }
    let manifest: Manifest =
        serde_json::from_value(value).map_err(|e| SessionError::BadManifest { path: mpath.clone(), why: e.into() })?;
    Ok(manifest)
}

pub(super) fn write_manifest(dir: &Path, manifest: &Manifest) -> Result<(), SessionError> {
    let path = dir.join(MANIFEST);
    let bytes = serde_json::to_vec_pretty(manifest).expect("manifest serialises");
    atomic::write_bytes(&path, &bytes).map_err(|e| SessionError::io(&path, e))
}
