//! Importing a folder of photographs as a session.
//!
//! Frames are the folder's images in name order. The probe is either in each frame (a probe box)
//! or in separate pictures of the ball alone (a probe folder, matched to the frames by sorted
//! name). The session is built in `SESSION.importing/` and renamed into place only when complete,
//! so a failed import leaves nothing behind.

use crate::base::{LinearImage, Rect, Transfer};
use crate::image_io::{self, ImageIoError};
use crate::probe::{self, ProbeError};
use crate::session::{CaptureMeta, Manifest, Session, SessionError, FORMAT_VERSION};
use crate::solver::MIN_CAPTURES;
use std::path::{Path, PathBuf};

pub mod white;
use white::{apply_white, white_for};
pub use white::{plateau, DetectedWhite, Plateau};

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
    #[error("{path}: the probe box {bx} is not square, so the ball would be squashed; give a square box around the ball (--probe-box X,Y,SIZE)")]
    NotSquare { path: PathBuf, bx: Rect },
    #[error("{path}: --white {white} is given, but the file holds floating-point radiance (EXR, HDR), which has no white level; leave out --white")]
    WhiteOnFloat { path: PathBuf, white: u32 },
    #[error("{path}: --white {white} is above the file's largest code {largest}; give the code at which the sensor clips, 1 to {largest}")]
    WhiteTooLarge { path: PathBuf, white: u32, largest: u32 },
    #[error("{path}: no ball found in the probe pictures, and they are {width}x{height}, not square; give the ball's box in them with --probe-box X,Y,SIZE")]
    BallNotFound { path: PathBuf, width: u32, height: u32 },
    #[error("{path}: no ball found in the first frames; give its box with --probe-box X,Y,SIZE (the top-left corner and side of a square around it)")]
    NoBallInFrames { path: PathBuf },
}

/// Where the probe of each capture comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum ProbeLocation {
    InFrame(Rect),
    /// In the frames, where the ball finder and the outline fit put it in the first few.
    FindInFrames,
    /// Pictures of the probe in a folder, one per frame by sorted name, the ball in `probe_box`
    /// of each (found in the pictures when `None`).
    Separate {
        dir: PathBuf,
        probe_box: Option<Rect>,
    },
}

/// Frames (or probe pictures) the ball is looked for in, when no box is given.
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
    /// The code at which the sensor clips, in the files' own units (`--white`): a 12-bit sensor
    /// written into 16-bit files clips at 65520 or 4095, not 65535. Samples at or above it are
    /// stored at the frame's largest code, which training marks as clipped
    /// ([`crate::session::clip_map`]), and every sample is scaled by the same factor (relighting is
    /// linear, so the scale cancels). `None`: the shifted sensor white the frames give strong
    /// evidence of ([`white`]), else the format's largest code.
    pub white: Option<u32>,
}

/// An import done: the session, the white taken from the frames when no `--white` was given,
/// and otherwise the largest plateau seen, for a note.
#[derive(Debug)]
pub struct Imported {
    pub session: Session,
    pub white: Option<DetectedWhite>,
    pub plateau: Option<Plateau>,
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
) -> Result<Imported, ImportError> {
    match import_once(dir, session_dir, opts, true, &mut progress)? {
        Ok(imported) => Ok(imported),
        // A frame the sample missed holds a code above the white taken from the others: the
        // files use their whole range after all, so the import runs again at the format's white.
        Err(WhiteContradicted) => match import_once(dir, session_dir, opts, false, &mut progress)? {
            Ok(imported) => Ok(imported),
            Err(WhiteContradicted) => unreachable!("no white is detected on the second run"),
        },
    }
}

/// A frame above the detected white.
struct WhiteContradicted;

/// [`import`], with the white detected from the frames when `detect` and no `--white` is given.
fn import_once(
    dir: &Path,
    session_dir: &Path,
    opts: &ImportOptions,
    detect: bool,
    progress: &mut impl FnMut(usize, usize),
) -> Result<Result<Imported, WhiteContradicted>, ImportError> {
    let frames = list_images(dir)?;
    if frames.is_empty() {
        return Err(ImportError::Empty { path: dir.to_owned() });
    }
    if frames.len() < MIN_CAPTURES {
        return Err(ImportError::TooFew { path: dir.to_owned(), got: frames.len(), min: MIN_CAPTURES });
    }
    let (probe, pictures) = locate_probes(&frames, opts)?;
    if session_dir.exists()
        && std::fs::read_dir(session_dir).map_err(|e| SessionError::io(session_dir, e))?.next().is_some()
    {
        return Err(SessionError::Exists { path: session_dir.to_owned() }.into());
    }
    let largest = image_io::largest_code(&frames[0]);
    let detected = match (detect, opts.white, largest) {
        (true, None, Some(65535)) => detect_white(&frames, opts.transfer)?,
        _ => None,
    };
    let white_code = opts.white.or(detected.map(|d| d.code));
    let white = white_for(&frames[0], white_code, opts.transfer)?;
    let mut first = image_io::load(&frames[0], opts.transfer)?;
    apply_white(&mut first, white);
    if let Some(bx) = probe {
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
        probe_box: probe,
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
    let probe_white = match &pictures {
        // A detected white holds for probe pictures of the same 16-bit kind.
        Some((p, _)) if opts.white.is_none() && image_io::largest_code(&p[0]) != Some(65535) => 1.0,
        Some((p, _)) => white_for(&p[0], white_code, opts.transfer)?,
        None => white,
    };
    let fill = Fill { frames: &frames, first, pictures, opts, white, probe_white, detected, largest };
    let found = match fill.into(&staging, manifest, progress) {
        Ok(Ok(found)) => found,
        Ok(Err(contradicted)) => {
            let _ = std::fs::remove_dir_all(&staging);
            return Ok(Err(contradicted));
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staging);
            return Err(e);
        }
    };
    if session_dir.exists() {
        std::fs::remove_dir(session_dir).map_err(|e| SessionError::io(session_dir, e))?;
    }
    std::fs::rename(&staging, session_dir).map_err(|e| SessionError::io(session_dir, e))?;
    Ok(Ok(Imported { session: Session::open(session_dir)?, white: detected, plateau: found }))
}

/// Probe pictures apart from the frames, and the ball's box in them.
type Pictures = Option<(Vec<PathBuf>, Rect)>;

/// Where each capture's probe comes from: the ball's box in the frames (found there when
/// asked), or the probe pictures of another folder, one per frame, and the box in them.
fn locate_probes(frames: &[PathBuf], opts: &ImportOptions) -> Result<(Option<Rect>, Pictures), ImportError> {
    match &opts.probe {
        ProbeLocation::FindInFrames => {
            let bx = find_box(frames, opts.transfer)?
                .ok_or_else(|| ImportError::NoBallInFrames { path: frames[0].clone() })?;
            check_square(bx, &frames[0])?;
            Ok((Some(bx), None))
        }
        ProbeLocation::InFrame(bx) => {
            check_square(*bx, &frames[0])?;
            Ok((Some(*bx), None))
        }
        ProbeLocation::Separate { dir: pdir, probe_box } => {
            let p = list_images(pdir)?;
            if p.len() != frames.len() {
                return Err(ImportError::ProbeCount { frames: frames.len(), probes: p.len(), probe_dir: pdir.clone() });
            }
            let bx = picture_box(&p, *probe_box, opts.transfer)?;
            Ok((None, Some((p, bx))))
        }
    }
}

/// The frames and probes of an import, as they go into the staging session.
struct Fill<'a> {
    frames: &'a [PathBuf],
    /// The first frame, loaded and scaled to its white.
    first: LinearImage,
    pictures: Pictures,
    opts: &'a ImportOptions,
    /// Relative value of the frames' white, and of the probe pictures'.
    white: f32,
    probe_white: f32,
    detected: Option<DetectedWhite>,
    /// The first frame's largest code, where its format has codes.
    largest: Option<u32>,
}

impl Fill<'_> {
    /// Creates the session at `staging` and adds every capture; a frame above a white taken
    /// from the sample stops it ([`WhiteContradicted`]). Returns the largest pile-up below a
    /// frame's largest code, for the note on a white not taken.
    fn into(
        self,
        staging: &Path,
        manifest: Manifest,
        progress: &mut impl FnMut(usize, usize),
    ) -> Result<Result<Option<Plateau>, WhiteContradicted>, ImportError> {
        let (frames, opts) = (self.frames, self.opts);
        let mut session = Session::create(staging, manifest)?;
        let probe_box = session.manifest.probe_box;
        let mut found: Option<Plateau> = None;
        for (i, path) in frames.iter().enumerate() {
            progress(i, frames.len());
            let img = if i == 0 {
                self.first.clone()
            } else {
                let size = Some((self.first.width, self.first.height));
                let mut img = image_io::load_sized(path, opts.transfer, size).map_err(|e| match e {
                    ImageIoError::WrongSize { path, width, height, want_w, want_h } => {
                        ImportError::MixedSizes { path, got_w: width, got_h: height, want_w, want_h }
                    }
                    other => ImportError::Image(other),
                })?;
                if let Some(d) = self.detected {
                    if white::top(&img, 65535, opts.transfer).code > d.code {
                        return Ok(Err(WhiteContradicted));
                    }
                }
                apply_white(&mut img, self.white);
                img
            };
            if let (None, None, Some(l)) = (opts.white, self.detected, self.largest) {
                if let Some(p) = plateau(&img, path, l, opts.transfer) {
                    if found.as_ref().is_none_or(|f| p.samples > f.samples) {
                        found = Some(p);
                    }
                }
            }
            let grid = match (probe_box, &self.pictures) {
                (Some(bx), _) => {
                    probe::extract(&img, bx).map_err(|source| ImportError::Probe { path: path.clone(), source })?
                }
                (None, Some((p, bx))) => {
                    let mut pimg = image_io::load(&p[i], opts.transfer)?;
                    apply_white(&mut pimg, self.probe_white);
                    probe::extract(&pimg, *bx).map_err(|source| ImportError::Probe { path: p[i].clone(), source })?
                }
                (None, None) => unreachable!("a probe box or probe pictures, from locate_probes"),
            };
            let meta = CaptureMeta { origin: path.display().to_string(), ..CaptureMeta::default() };
            session.add_capture(&img, &grid, meta)?;
        }
        progress(frames.len(), frames.len());
        Ok(Ok(found))
    }
}

/// The shifted sensor white that frames sampled over the sweep give strong evidence of
/// ([`white::detect`]), for 16-bit files.
fn detect_white(frames: &[PathBuf], transfer: Transfer) -> Result<Option<DetectedWhite>, ImportError> {
    let tops = white::sample_indices(frames.len())
        .into_iter()
        .map(|i| image_io::load(&frames[i], transfer).map(|img| white::top(&img, 65535, transfer)))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(white::detect(&tops))
}

/// The ball's square box in the first [`LOCATE_PICTURES`] of `images`: the ball finder's rough
/// box, refined by the ball's outline fitted over them (`None`: no ball found).
fn find_box(images: &[PathBuf], transfer: Transfer) -> Result<Option<Rect>, ImportError> {
    let some: Vec<crate::base::LinearImage> =
        images.iter().take(LOCATE_PICTURES).map(|p| image_io::load(p, transfer)).collect::<Result<_, _>>()?;
    let Some(found) = probe::locate::locate(&some) else { return Ok(None) };
    let (w, h) = (some[0].width, some[0].height);
    let rough = crate::probe::geometry::Circle::inscribed(found);
    Ok(Some(crate::probe::outline::fit_outline(&some, &rough).and_then(|o| o.circle.square_box(w, h)).unwrap_or(found)))
}

/// The ball's box in the probe pictures: the one given (checked against the first picture), else
/// found in the first few, else the whole picture if it is square.
fn picture_box(pictures: &[PathBuf], given: Option<Rect>, transfer: Transfer) -> Result<Rect, ImportError> {
    let first = image_io::load(&pictures[0], transfer)?;
    let bx = match given {
        Some(b) => b,
        None => match find_box(pictures, transfer)? {
            Some(found) => found,
            None if first.width == first.height => Rect { x: 0, y: 0, w: first.width, h: first.height },
            None => {
                return Err(ImportError::BallNotFound {
                    path: pictures[0].clone(),
                    width: first.width,
                    height: first.height,
                })
            }
        },
    };
    probe::check_probe_box(bx, first.width, first.height)
        .map_err(|source| ImportError::Probe { path: pictures[0].clone(), source })?;
    check_square(bx, &pictures[0])?;
    Ok(bx)
}
