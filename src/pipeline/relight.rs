//! Relighting a trained session for a novel probe, streaming the factors band by band.

use crate::base::LinearImage;
use crate::image_io::{self, ImageIoError};
pub use crate::pipeline::clip_eta::ClipEta;
pub use crate::pipeline::clip_relight::{ClipMode, ClipRelight, ClipStats};
pub use crate::pipeline::solve::{solve_source, EtaChoice, Solved};
use crate::pipeline::synthetic::typed_light;
pub use crate::pipeline::synthetic::{envmap_grid, light_cut, solve_at_power, solve_on_ball, synthetic_grid};
pub use crate::pipeline::trained::{Censored, Trained};
pub use crate::pipeline::warnings::{
    clipped_cells, clipped_warning, probe_warning, span_warning, CLIPPED_PROBE_WARNING, LIGHT_CUT_WARNING,
    OUTSIDE_SPAN_WARNING,
};
use crate::probe::{self, ProbeError};
use crate::session::clip_map::ClipDamaged;
use crate::session::factors;
use crate::session::{Session, SessionError};
use crate::solver::factors::{FactorBasis, Relighter, CHANNELS};
use crate::solver::map::SumRule;
use crate::solver::{MapSolution, SolverError};
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// One relight carried out: what `relight` on the command line and on the console both print.
#[derive(Debug, Clone)]
pub struct Relit {
    pub written: Written,
    /// The probe actually used, beside the output (`NAME.probe.png`).
    pub probe: PathBuf,
    pub solutions: Vec<MapSolution>,
    /// How η was chosen ("the session's leave-one-out", "GCV", ...).
    pub eta_by: &'static str,
    pub sum: SumRule,
    /// Why the sum rule is what it is.
    pub sum_by: String,
    /// Share of the probe outside what the captures span ([`Trained::outside_span`]).
    pub outside: f64,
    /// Share of a typed light's power left out, coming from where no captured light reached
    /// the ball ([`light_cut`]).
    pub cut: f64,
    /// Cells of a probe photo or picture at white ([`clipped_cells`]); 0 for rendered probes.
    pub clipped: usize,
    /// How the clipped values entered the solve, as lower bounds ([`Trained::solve_photo`]).
    pub censored: Censored,
}

impl Relit {
    /// The warning to show when the probe lies mostly outside the captured span, a typed light
    /// was partly cut, or a probe photo's highlight clipped.
    pub fn warning(&self) -> Option<String> {
        match (clipped_warning(self.clipped), probe_warning(self.outside, self.cut)) {
            (Some(a), Some(b)) => Some(format!("{a}; {b}")),
            (a, b) => a.or(b),
        }
    }

    /// η per channel, relative to σ₁², as `a/b/c`.
    pub fn etas(&self) -> String {
        etas(&self.solutions)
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
    choice: EtaChoice,
    second_pass: Option<f64>,
    out: &Path,
) -> Result<Relit, RelightError> {
    let Solved { solutions, eta_by, sum, sum_by, cut, censored } =
        solve_source(session, trained, source, grid, choice, second_pass)?;
    let written = relight_to_file(session, trained, &solutions, out)?;
    let probe = write_probe(out, grid)?;
    let outside = trained.outside_span(grid);
    let clipped = source.clip_level().map_or(0, |level| clipped_cells(grid, level));
    Ok(Relit { written, probe, solutions, eta_by, sum, sum_by, outside, cut, clipped, censored })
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

/// An exposure time in seconds as a camera states it: `1/250`, `0.004` or `4e-3`.
pub fn parse_exposure(s: &str) -> Result<f64, String> {
    let value = match s.split_once('/') {
        Some((a, b)) => a.trim().parse::<f64>().ok().zip(b.trim().parse::<f64>().ok()).map(|(a, b)| a / b),
        None => s.trim().parse::<f64>().ok(),
    };
    value
        .filter(|t| t.is_finite() && *t > 0.0)
        .ok_or_else(|| format!("an exposure time is seconds > 0, such as 1/250 or 0.004, got `{s}`"))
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
            let cal = calibrated()?;
            let (set, radiance, _) = typed_light(cal, *direction, *spread_deg)?;
            Ok(synthetic_grid(session, cal, &set, &radiance, false))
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

/// The probe's path beside an output: `out.png` → `out.probe.png`.
pub fn probe_path(out: &Path) -> PathBuf {
    let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    out.with_file_name(format!("{stem}.probe.png"))
}

/// Writes the probe a relight used (linear 16-bit PNG, 64 × 64) next to its output.
pub fn write_probe(out: &Path, grid: &[f32]) -> Result<PathBuf, RelightError> {
    let path = probe_path(out);
    image_io::save_linear(&path, &probe::grid_image(grid))?;
    Ok(path)
}

/// What a streamed relight did besides its pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Streamed {
    /// The i16 error bound of the factors' pixels, per channel.
    pub error_bound: [f64; CHANNELS],
    /// The clip-aware pass ([`crate::pipeline::clip_relight`]), when it ran.
    pub clip: Option<ClipStats>,
}

/// Streams the relit region, band by band, to `sink(first_row, rows_rgb)`. Pixels that clipped
/// in some captures are relit without those captures when the session has a clip map and
/// [`Trained::clip_mode`] is not [`ClipMode::Off`].
pub fn relight_stream(
    session: &Session,
    trained: &Trained,
    solutions: &[MapSolution],
    band_rows: u32,
    mut sink: impl FnMut(u32, &[f32]) -> Result<(), RelightError>,
) -> Result<Streamed, RelightError> {
    let meta = &trained.meta;
    let basis = FactorBasis::new(&trained.priors);
    let relighter = Relighter::new(&basis, solutions);
    let mut reader = factors::FactorReader::open(&session.dir, meta)?;
    let mut clip = match meta.clip.filter(|_| trained.clip_mode != ClipMode::Off) {
        Some(cm) => {
            Some(ClipRelight::new(session, cm, &trained.priors, solutions, trained.clip_mode, trained.clip_eta())?)
        }
        None => None,
    };
    let clip_damaged = |d: ClipDamaged| RelightError::Session(SessionError::ClipMap(d));
    let (w, h) = (meta.region.w as usize, meta.region.h);
    let mut b = Vec::new();
    let mut mean = Vec::new();
    let mut out = Vec::new();
    let damaged = |d: factors::Damaged| RelightError::Factors { path: d.path, why: d.why };
    let mut y = 0;
    while y < h {
        let rows = band_rows.max(1).min(h - y) as usize;
        let vals = rows * w * CHANNELS;
        reader.read_band(rows, &mut b, &mut mean).map_err(damaged)?;
        out.resize(vals, 0.0);
        relighter.relight_band_par(&b, &mean, &mut out, w);
        if let Some(c) = clip.as_mut() {
            c.patch(y * w as u32, &mut out).map_err(clip_damaged)?;
        }
        sink(y, &out)?;
        y += rows as u32;
    }
    reader.finish().map_err(damaged)?;
    let clip = clip.map(ClipRelight::finish).transpose().map_err(clip_damaged)?;
    Ok(Streamed { error_bound: relighter.error_bound(), clip })
}

/// The whole relit region in memory (for encoders that take an image, and the dome).
pub fn relight_image(
    session: &Session,
    trained: &Trained,
    solutions: &[MapSolution],
) -> Result<LinearImage, RelightError> {
    let region = trained.meta.region;
    let mut img = LinearImage::new(region.w, region.h);
    let row = region.w as usize * CHANNELS;
    relight_stream(session, trained, solutions, 32, |y, rows| {
        let start = y as usize * row;
        img.data[start..start + rows.len()].copy_from_slice(rows);
        Ok(())
    })?;
    Ok(img)
}

/// Output of a relight on disk.
#[derive(Debug, Clone)]
pub struct Written {
    pub image: PathBuf,
    pub preview: PathBuf,
    pub error_bound: [f64; CHANNELS],
    /// The clip-aware pass, when it ran.
    pub clip: Option<ClipStats>,
}

/// The preview's path beside an output: `out.png` → `out.preview.png`.
pub fn preview_path(out: &Path) -> PathBuf {
    let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    out.with_file_name(format!("{stem}.preview.png"))
}

/// Relights into `out` (PNG streamed as 16-bit; TIFF/PPM/EXR through memory) plus an 8-bit sRGB
/// preview. Both are written atomically (temp, fsync, rename).
pub fn relight_to_file(
    session: &Session,
    trained: &Trained,
    solutions: &[MapSolution],
    out: &Path,
) -> Result<Written, RelightError> {
    let region = trained.meta.region;
    if !image_io::writable(out) {
        return Err(RelightError::Image(ImageIoError::UnknownExtension { path: out.to_owned() }));
    }
    let preview = preview_path(out);
    let is_png = out.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("png"));
    let wr = |p: &Path, e: std::io::Error| RelightError::Write { path: p.to_owned(), source: e };
    let mut full = (!is_png).then(|| LinearImage::new(region.w, region.h));
    let mut streamed = Streamed { error_bound: [0.0; CHANNELS], clip: None };
    let out_tmp = crate::session::atomic::temp_keeping_extension(out);
    let prev_tmp = crate::session::atomic::temp_keeping_extension(&preview);
    let result = (|| -> Result<(), RelightError> {
        let mut main =
            if is_png { Some(png_stream(&out_tmp, out, region.w, region.h, png::BitDepth::Sixteen)?) } else { None };
        let mut prev = png_stream(&prev_tmp, &preview, region.w, region.h, png::BitDepth::Eight)?;
        streamed = relight_stream(session, trained, solutions, 16, |y, rows| {
            if let Some(stream) = main.as_mut() {
                let bytes: Vec<u8> = rows.iter().flat_map(|&x| image_io::to_u16(x).to_be_bytes()).collect();
                stream.write_all(&bytes).map_err(|e| wr(out, e))?;
            }
            if let Some(img) = full.as_mut() {
                let start = y as usize * region.w as usize * CHANNELS;
                img.data[start..start + rows.len()].copy_from_slice(rows);
            }
            let bytes: Vec<u8> = rows.iter().map(|&x| crate::base::transfer::srgb_encode8(x)).collect();
            prev.write_all(&bytes).map_err(|e| wr(&preview, e))
        })?;
        if let Some(stream) = main {
            finish_png(stream).map_err(|e| wr(out, e))?;
        }
        finish_png(prev).map_err(|e| wr(&preview, e))?;
        if let Some(img) = full.as_ref() {
            image_io::save_linear(&out_tmp, img).map_err(|e| match e {
                ImageIoError::Write { source, .. } => {
                    RelightError::Write { path: out.to_owned(), source: std::io::Error::other(source) }
                }
                other => RelightError::Image(other),
            })?;
        }
        crate::session::atomic::publish(&out_tmp, out).map_err(|e| wr(out, e))?;
        crate::session::atomic::publish(&prev_tmp, &preview).map_err(|e| wr(&preview, e))?;
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&out_tmp);
        let _ = std::fs::remove_file(&prev_tmp);
    }
    result?;
    Ok(Written { image: out.to_owned(), preview, error_bound: streamed.error_bound, clip: streamed.clip })
}

type PngStream = png::StreamWriter<'static, std::io::BufWriter<File>>;

/// A PNG stream into `path`, whose errors name `shown` (the user's path, not the temporary one).
fn png_stream(path: &Path, shown: &Path, w: u32, h: u32, depth: png::BitDepth) -> Result<PngStream, RelightError> {
    let wr = |e: std::io::Error| RelightError::Write { path: shown.to_owned(), source: e };
    let file = File::create(path).map_err(wr)?;
    let linear = depth == png::BitDepth::Sixteen;
    let enc = image_io::png_encoder(std::io::BufWriter::new(file), w, h, depth, linear);
    let writer = enc.write_header().map_err(|e| wr(std::io::Error::other(e)))?;
    writer.into_stream_writer().map_err(|e| wr(std::io::Error::other(e)))
}

fn finish_png(stream: PngStream) -> std::io::Result<()> {
    stream.finish().map_err(std::io::Error::other)
}

/// Writes λ per capture and channel as CSV.
pub fn write_coefficients(
    path: &Path,
    session: &Session,
    trained: &Trained,
    solutions: &[MapSolution],
) -> Result<(), RelightError> {
    let lambdas: Vec<Vec<f64>> = solutions.iter().zip(&trained.priors).map(|(s, p)| s.lambda(p)).collect();
    let mut text = String::from("capture,seq,lambda_r,lambda_g,lambda_b\n");
    for (i, rec) in session.captures.iter().enumerate().take(trained.meta.n) {
        text.push_str(&format!("{i},{},{:.9e},{:.9e},{:.9e}\n", rec.seq, lambdas[0][i], lambdas[1][i], lambdas[2][i]));
    }
    crate::session::atomic::write_bytes(path, text.as_bytes())
        .map_err(|e| RelightError::Write { path: path.to_owned(), source: e })
}
