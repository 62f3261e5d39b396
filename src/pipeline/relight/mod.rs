//! Relighting a trained session for a novel probe: where the probe comes from ([`ProbeSource`],
//! [`probe_grid`]; [`synthetic`] renders lights and maps on the session's ball), how it is solved
//! ([`solve`], the sum rule [`sum_rule`], per-call [`options`]) on the loaded session
//! ([`trained`]), the relit image streamed from the factors band by band ([`stream`], the pixels
//! that clipped in some captures relit without them by [`clip_relight`]) and written with its
//! preview, probe and coefficients ([`output`]), and what it warns of ([`warnings`]).

pub mod clip_relight;
pub mod mosaic;
pub mod options;
pub mod output;
pub mod predictors;
pub mod solve;
pub mod stream;
pub mod sum_rule;
pub mod synthetic;
pub mod trained;
pub mod warnings;

use crate::base::LinearImage;
use crate::image_io::{self, ImageIoError};
pub use crate::pipeline::clip_eta::ClipEta;
pub use crate::pipeline::relight::clip_relight::{ClipMode, ClipRelight, ClipStats};
pub use crate::pipeline::relight::options::RelightOptions;
pub use crate::pipeline::relight::solve::{solve_source, EtaChoice, Solved};
pub use crate::pipeline::relight::synthetic::{
    envmap_grid, light_cut, solve_at_power, solve_on_ball, source_route, synthetic_grid,
};
pub use crate::pipeline::relight::trained::{Censored, Trained};
pub use crate::pipeline::relight::warnings::{
    clipped_cells, clipped_warning, probe_warning, span_warning, CLIPPED_PROBE_WARNING, LIGHT_CUT_WARNING,
};
use crate::probe::{self, ProbeError};
use crate::session::{Session, SessionError};
use crate::solver::{MapSolution, SolverError};
pub use output::{relight_to_file, write_coefficients, write_probe, Written};
use std::path::{Path, PathBuf};
pub use stream::{relight_image, relight_stream, Streamed};

/// One relight carried out: what `relight` on the command line and on the console both print.
#[derive(Debug, Clone)]
pub struct Relit {
    pub written: Written,
    /// The probe actually used, beside the output (`NAME.probe.png`).
    pub probe: PathBuf,
    /// The probe solved: its coefficients, what chose η and the sum rule, the share of a typed
    /// light cut, and how a photo's clipped values entered.
    pub solved: Solved,
    /// Share of the probe outside what the captures span ([`Trained::outside_span`]).
    pub outside: f64,
    /// Cells of a probe photo or picture at white ([`clipped_cells`]); 0 for rendered probes.
    pub clipped: usize,
}

impl Relit {
    /// The warning to show when the probe lies mostly outside the captured span, a typed light
    /// was partly cut, or a probe photo's highlight clipped.
    pub fn warning(&self) -> Option<String> {
        match (clipped_warning(self.clipped), probe_warning(self.outside, self.solved.cut)) {
            (Some(a), Some(b)) => Some(format!("{a}; {b}")),
            (a, b) => a.or(b),
        }
    }

    /// η per channel, relative to σ₁², as `a/b/c`.
    pub fn etas(&self) -> String {
        etas(&self.solved.solutions)
    }
}

/// η per channel, relative to σ₁², as `a/b/c`.
pub fn etas(solutions: &[MapSolution]) -> String {
    solutions.iter().map(|s| format!("{:.3e}", s.eta_relative)).collect::<Vec<_>>().join("/")
}

/// Relights the session for the probe `grid` (made from `source` by [`probe_grid`], or a stored
/// capture's probe) into `out`, and writes the probe used beside it.
pub fn relight_grid(
    session: &Session,
    trained: &Trained,
    source: &ProbeSource,
    grid: &[f32],
    opts: &RelightOptions,
    out: &Path,
) -> Result<Relit, RelightError> {
    let solved = solve_source(session, trained, source, grid, opts)?;
    let written = relight_to_file(session, trained, opts, &solved.solutions, out)?;
    let probe = write_probe(out, grid)?;
    let outside = trained.outside_span(grid);
    let clipped = source.clip_level().map_or(0, |level| clipped_cells(grid, level));
    Ok(Relit { written, probe, solved, outside, clipped })
}

/// Where the novel illumination comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum ProbeSource {
    /// A full frame from the session's camera; cropped with the session's probe box.
    Photo(PathBuf),
    /// Full frames of one probe at several exposure times (seconds, one each), merged into one
    /// probe in the first photo's units ([`probe::bracket`]): the others fill in where it clipped.
    Bracket { photos: Vec<PathBuf>, exposures: Vec<f64> },
    /// A picture of the probe alone; its extent is the ball's bounding box.
    Image(PathBuf),
    /// A distant light towards `direction` (camera space: +X right, +Y up, +Z towards the
    /// camera) of angular radius `spread_deg` (0: as small as the direction set resolves).
    Light { direction: [f64; 3], spread_deg: f64 },
    /// An equirectangular HDR map, turned by `yaw` radians.
    Envmap { path: PathBuf, yaw: f64 },
    /// One of the maps built in ([`crate::probe::envmap::BUILTIN`]), decoded from memory.
    BuiltinEnvmap { name: String, yaw: f64 },
}

impl ProbeSource {
    /// The photos of a probe shot at `exposures` (seconds; `None`: from each photo's EXIF): one
    /// photo without times is [`ProbeSource::Photo`], several a [`ProbeSource::Bracket`].
    pub fn photos(photos: Vec<PathBuf>, exposures: Option<Vec<f64>>) -> Result<Self, RelightError> {
        match (photos.len(), exposures) {
            (1, None) => Ok(ProbeSource::Photo(photos.into_iter().next().unwrap_or_default())),
            (_, Some(exposures)) if exposures.len() == photos.len() && photos.len() > 1 => {
                Ok(ProbeSource::Bracket { photos, exposures })
            }
            (count, Some(exposures)) => Err(RelightError::Bracket(probe::bracket::BracketError::Count {
                photos: count,
                exposures: exposures.len(),
            })),
            (_, None) => {
                let exposures = photos
                    .iter()
                    .map(|p| image_io::exposure_time(p)?.ok_or_else(|| RelightError::NoExposure { path: p.clone() }))
                    .collect::<Result<Vec<_>, _>>()?;
                Ok(ProbeSource::Bracket { photos, exposures })
            }
        }
    }

    /// The level at or above which a probe photo's values are lower bounds of the light (what
    /// the camera clipped, [`crate::probe::model::CENSOR_LEVEL`], or a bracket's merged clip,
    /// [`probe::bracket::clip_level`]); `None` for rendered probes, which do not clip.
    pub fn clip_level(&self) -> Option<f32> {
        match self {
            ProbeSource::Photo(_) | ProbeSource::Image(_) => Some(probe::model::CENSOR_LEVEL),
            ProbeSource::Bracket { exposures, .. } => Some(probe::bracket::clip_level(exposures)),
            ProbeSource::Light { .. } | ProbeSource::Envmap { .. } | ProbeSource::BuiltinEnvmap { .. } => None,
        }
    }
}

/// An exposure time that is not one.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("an exposure time is seconds > 0, such as 1/250 or 0.004, got `{given}`")]
pub struct ExposureError {
    pub given: String,
}

/// An exposure time in seconds as a camera states it: `1/250`, `0.004` or `4e-3`.
pub fn parse_exposure(s: &str) -> Result<f64, ExposureError> {
    let value = match s.split_once('/') {
        Some((a, b)) => a.trim().parse::<f64>().ok().zip(b.trim().parse::<f64>().ok()).map(|(a, b)| a / b),
        None => s.trim().parse::<f64>().ok(),
    };
    value.filter(|t| t.is_finite() && *t > 0.0).ok_or_else(|| ExposureError { given: s.to_owned() })
}

#[derive(Debug, thiserror::Error)]
pub enum RelightError {
    #[error("bracketed probe photos: {0}")]
    Bracket(#[from] probe::bracket::BracketError),
    #[error("probe photo {path} records no exposure time (EXIF ExposureTime): give --exposures T1,T2,… in seconds, one for each photo")]
    NoExposure { path: PathBuf },
    #[error("no built-in environment map `{name}` (built in: venice-sunset, royal-esplanade)")]
    UnknownEnvmap { name: String },
    #[error(transparent)]
    Builtin(#[from] probe::envmap::BuiltinError),
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Image(#[from] ImageIoError),
    #[error("probe photo {path}: {source}")]
    Probe { path: PathBuf, source: ProbeError },
    #[error("probe photo {path} is {got_w}x{got_h}; the session's frames are {want_w}x{want_h} (use --probe-image for a picture of the ball alone)")]
    PhotoSize { path: PathBuf, got_w: u32, got_h: u32, want_w: u32, want_h: u32 },
    #[error("session {path} has no probe box (its probes were shot separately): use --probe-image")]
    NoProbeBox { path: PathBuf },
    #[error("solving channel {channel}: {source}")]
    Solver { channel: usize, source: SolverError },
    #[error("factor file {path} is damaged ({why}); run `probelight train` again")]
    Factors { path: PathBuf, why: &'static str },
    #[error("{path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
    #[error("the light direction must be a non-zero finite vector X,Y,Z and its spread 0 to 90 degrees")]
    BadLight,
    #[error("session {path} has no probe calibration: run `probelight calibrate {path}` (or train it again)")]
    NotCalibrated { path: PathBuf },
}

/// The probe grid (64 × 64 × 3) for a source. Photos are cropped with the probe box; lights and
/// maps are rendered with the calibrated ball at unit power,
/// which is the median captured light's power.
pub fn probe_grid(session: &Session, trained: &Trained, source: &ProbeSource) -> Result<Vec<f32>, RelightError> {
    let m = &session.manifest;
    let calibrated =
        || trained.calibration.as_ref().ok_or_else(|| RelightError::NotCalibrated { path: session.dir.clone() });
    match source {
        ProbeSource::Photo(path) => {
            let img = load_frame(session, path)?;
            let bx = m.probe_box.ok_or_else(|| RelightError::NoProbeBox { path: session.dir.clone() })?;
            probe::extract(&img, bx).map_err(|source| RelightError::Probe { path: path.clone(), source })
        }
        ProbeSource::Bracket { photos, exposures } => {
            let bx = m.probe_box.ok_or_else(|| RelightError::NoProbeBox { path: session.dir.clone() })?;
            let frames = photos.iter().map(|p| load_frame(session, p)).collect::<Result<Vec<_>, _>>()?;
            let merged = probe::bracket::merge(&frames, exposures)?;
            probe::extract(&merged, bx).map_err(|source| RelightError::Probe { path: photos[0].clone(), source })
        }
        ProbeSource::Image(path) => {
            let img = image_io::load(path, m.transfer)?;
            probe::extract_whole(&img).map_err(|source| RelightError::Probe { path: path.clone(), source })
        }
        ProbeSource::Light { direction, spread_deg } => {
            synthetic::typed_light_grid(session, trained, *direction, *spread_deg)
        }
        ProbeSource::Envmap { path, yaw } => {
            let map = image_io::load(path, crate::base::transfer::Transfer::Linear)?;
            let cal = calibrated()?;
            Ok(envmap_grid(session, cal, &map, *yaw))
        }
        ProbeSource::BuiltinEnvmap { name, yaw } => {
            let cal = calibrated()?;
            let map =
                probe::envmap::builtin(name).ok_or_else(|| RelightError::UnknownEnvmap { name: name.clone() })??;
            Ok(envmap_grid(session, cal, &map, *yaw))
        }
    }
}

/// A full frame of the session's size from `path`, linear.
fn load_frame(session: &Session, path: &Path) -> Result<LinearImage, RelightError> {
    let m = &session.manifest;
    image_io::load_sized(path, m.transfer, Some((m.width, m.height))).map_err(|e| match e {
        ImageIoError::WrongSize { path, width, height, want_w, want_h } => {
            RelightError::PhotoSize { path, got_w: width, got_h: height, want_w, want_h }
        }
        other => RelightError::Image(other),
    })
}
