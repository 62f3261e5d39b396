//! Importing a folder of photographs as a session.
//!
//! Frames are the folder's images in name order. The probe is either in each frame (a probe box)
//! or in separate pictures of the ball alone (a probe folder, matched to the frames by sorted
//! name). The session is built in `SESSION.importing/` and renamed into place only when complete,
//! so a failed import leaves nothing behind.

use super::{CaptureMeta, Manifest, Session, SessionError, FORMAT_VERSION};
use crate::base::{Rect, Transfer};
use crate::image_io::{self, ImageIoError};
use crate::probe::{self, ProbeError};
use crate::solver::MIN_CAPTURES;
use std::path::{Path, PathBuf};

/// Extensions taken as images.
pub const IMAGE_EXTENSIONS: &[&str] = &["png", "tif", "tiff", "jpg", "jpeg", "exr", "hdr", "ppm", "pgm", "pnm"];

#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Image(#[from] ImageIoError),
    #[error("{path}: {source}")]
    Probe { path: PathBuf, source: ProbeError },
    #[error("{path} holds no images ({}); point at the folder of captures", IMAGE_EXTENSIONS.join(", "))]
    Empty { path: PathBuf },
    #[error("{path} is {got_w}x{got_h} but the first frame is {want_w}x{want_h}: all frames must come from the same fixed camera")]
    MixedSizes { path: PathBuf, got_w: u32, got_h: u32, want_w: u32, want_h: u32 },
    #[error("{frames} frames but {probes} probe pictures in {probe_dir}: they are matched by sorted name, one each")]
    ProbeCount { frames: usize, probes: usize, probe_dir: PathBuf },
    #[error("only {got} captures in {path}; at least {min} are needed")]
    TooFew { path: PathBuf, got: usize, min: usize },
    #[error("{0}")]
    TargetBox(ProbeError),
    #[error("cannot list {path}: {source}")]
    List { path: PathBuf, source: std::io::Error },
    #[error("{path}: the probe box {bx} is not square, so the ball would be squashed; give a square box around the ball (--probe-box X,Y,S,S)")]
    NotSquare { path: PathBuf, bx: Rect },
    #[error("{path}: no ball found in the probe pictures, and they are {width}x{height}, not square; give the ball's box in them with --probe-box X,Y,S,S")]
    BallNotFound { path: PathBuf, width: u32, height: u32 },
}

/// Where the probe of each capture comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum ProbeLocation {
    InFrame(Rect),
    /// Pictures of the probe in a folder, one per frame by sorted name, the ball in `probe_box`
    /// of each (found in the pictures when `None`).
    Separate {
        dir: PathBuf,
        probe_box: Option<Rect>,
    },
}

/// Probe pictures the ball is looked for in, when no box is given.
const LOCATE_PICTURES: usize = 8;

/// A ball images as a circle: a box off square by more than this (pixels, or 2 % of its side)
/// would squash it on the square probe grid.
fn check_square(bx: Rect, path: &Path) -> Result<(), ImportError> {
    let (w, h) = (bx.w.max(bx.h), bx.w.min(bx.h));
    if w - h > 1.max(w / 50) {
        return Err(ImportError::NotSquare { path: path.to_owned(), bx });
    }
    Ok(())
}

#[derive(Debug, Clone)]
pub struct ImportOptions {
    pub probe: ProbeLocation,
    pub target_box: Option<Rect>,
    pub transfer: Transfer,
    /// The camera's focal length in pixels, when known (a synthetic recording's hints carry
    /// it: [`crate::camera::Hints`]); calibration then sees the ball in perspective.
    pub focal_px: Option<f64>,
}

/// Images in a folder, sorted by file name.
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>, ImportError> {
    let entries = std::fs::read_dir(dir).map_err(|source| ImportError::List { path: dir.to_owned(), source })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
        })
        .collect();
    files.sort();
    Ok(files)
}

/// Imports `dir` into a new session at `session_dir`; `progress(i, n)` is called per frame.
pub fn import(
    dir: &Path,
    session_dir: &Path,
    opts: &ImportOptions,
    mut progress: impl FnMut(usize, usize),
) -> Result<Session, ImportError> {
    let frames = list_images(dir)?;
    if frames.is_empty() {
        return Err(ImportError::Empty { path: dir.to_owned() });
    }
    if frames.len() < MIN_CAPTURES {
        return Err(ImportError::TooFew { path: dir.to_owned(), got: frames.len(), min: MIN_CAPTURES });
    }
    let probes = match &opts.probe {
        ProbeLocation::Separate { dir: pdir, probe_box } => {
            let p = list_images(pdir)?;
            if p.len() != frames.len() {
                return Err(ImportError::ProbeCount { frames: frames.len(), probes: p.len(), probe_dir: pdir.clone() });
            }
            let bx = picture_box(&p, *probe_box, opts.transfer)?;
            Some((p, bx))
        }
        ProbeLocation::InFrame(bx) => {
            check_square(*bx, &frames[0])?;
            None
        }
    };
    if session_dir.exists()
        && std::fs::read_dir(session_dir).map_err(|e| SessionError::io(session_dir, e))?.next().is_some()
    {
        return Err(SessionError::Exists { path: session_dir.to_owned() }.into());
    }
    let first = image_io::load(&frames[0], opts.transfer)?;
    if let ProbeLocation::InFrame(bx) = opts.probe {
        probe::check_probe_box(bx, first.width, first.height)
            .map_err(|source| ImportError::Probe { path: frames[0].clone(), source })?;
    }
    if let Some(t) = opts.target_box {
        probe::check_target_box(t, first.width, first.height).map_err(ImportError::TargetBox)?;
    }
    let truth = dir.join("truth");
    let manifest = Manifest {
        format_version: FORMAT_VERSION,
        width: first.width,
        height: first.height,
        probe_box: match opts.probe {
            ProbeLocation::InFrame(b) => Some(b),
            ProbeLocation::Separate { .. } => None,
        },
        target_box: opts.target_box,
        transfer: opts.transfer,
        source: dir.display().to_string(),
        truth: truth.join("lights.json").exists().then(|| std::fs::canonicalize(&truth).unwrap_or(truth)),
        focal_px: opts.focal_px.filter(|f| f.is_finite() && *f > 0.0),
        exposure_unlocked: false,
    };
    let mut staging = session_dir.as_os_str().to_owned();
    staging.push(".importing");
    let staging = PathBuf::from(staging);
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(|e| SessionError::io(&staging, e))?;
    }
    let result = (|| -> Result<(), ImportError> {
        let mut session = Session::create(&staging, manifest)?;
        for (i, path) in frames.iter().enumerate() {
            progress(i, frames.len());
            let img = if i == 0 {
                first.clone()
            } else {
                image_io::load_sized(path, opts.transfer, Some((first.width, first.height))).map_err(|e| match e {
                    ImageIoError::WrongSize { path, width, height, want_w, want_h } => {
                        ImportError::MixedSizes { path, got_w: width, got_h: height, want_w, want_h }
                    }
                    other => ImportError::Image(other),
                })?
            };
            let grid = match (&opts.probe, &probes) {
                (ProbeLocation::InFrame(bx), _) => {
                    probe::extract(&img, *bx).map_err(|source| ImportError::Probe { path: path.clone(), source })?
                }
                (ProbeLocation::Separate { .. }, Some((p, bx))) => {
                    let pimg = image_io::load(&p[i], opts.transfer)?;
                    probe::extract(&pimg, *bx).map_err(|source| ImportError::Probe { path: p[i].clone(), source })?
                }
                (ProbeLocation::Separate { .. }, None) => {
                    unreachable!("probe pictures were listed above")
                }
            };
            let meta = CaptureMeta { origin: path.display().to_string(), ..CaptureMeta::default() };
            session.add_capture(&img, &grid, meta)?;
        }
        progress(frames.len(), frames.len());
        Ok(())
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_dir_all(&staging);
        return Err(e);
    }
    if session_dir.exists() {
        std::fs::remove_dir(session_dir).map_err(|e| SessionError::io(session_dir, e))?;
    }
    std::fs::rename(&staging, session_dir).map_err(|e| SessionError::io(session_dir, e))?;
    Ok(Session::open(session_dir)?)
}

/// The ball's box in the probe pictures: the one given (checked against the first picture), else
/// found in the first few, else the whole picture if it is square.
fn picture_box(pictures: &[PathBuf], given: Option<Rect>, transfer: Transfer) -> Result<Rect, ImportError> {
    let first = image_io::load(&pictures[0], transfer)?;
    let bx = match given {
        Some(b) => b,
        None => {
            let some: Vec<crate::base::LinearImage> = std::iter::once(Ok(first.clone()))
                .chain(pictures.iter().skip(1).take(LOCATE_PICTURES - 1).map(|p| image_io::load(p, transfer)))
                .collect::<Result<_, _>>()?;
            match probe::locate::locate(&some) {
                // The finder's box is rough: the ball's outline, fitted over the pictures, gives it.
                Some(found) => {
                    let rough = crate::probe::geometry::Circle::inscribed(found);
                    crate::probe::outline::fit_outline(&some, &rough)
                        .and_then(|o| o.circle.square_box(first.width, first.height))
                        .unwrap_or(found)
                }
                None if first.width == first.height => Rect { x: 0, y: 0, w: first.width, h: first.height },
                None => {
                    return Err(ImportError::BallNotFound {
                        path: pictures[0].clone(),
                        width: first.width,
                        height: first.height,
                    })
                }
            }
        }
    };
    probe::check_probe_box(bx, first.width, first.height)
        .map_err(|source| ImportError::Probe { path: pictures[0].clone(), source })?;
    check_square(bx, &pictures[0])?;
    Ok(bx)
}
