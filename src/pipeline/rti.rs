//! The captures for RTI tools (RelightLab, RTIBuilder, relight-fitting scripts): every
//! capture's frame written as an image those tools open, beside a light file that names it, so
//! the folder opens as it is.
//!
//! The light file is the `.lp` format those tools share: the number of lights on the first
//! line, then one line per image, `filename x y z`, the file name relative to the `.lp` and
//! (x, y, z) the unit direction towards the light in camera space (x right, y up, z towards the
//! camera), here the direction the ball's calibration found for that capture. The images are
//! named after the `.lp` (`NAME_0001.jpg` for `NAME.lp`), in capture order.

use crate::image_io::{self, ImageIoError};
use crate::pipeline::calib::SessionCalibration;
use crate::session::{atomic, Session, SessionError};
use std::path::{Path, PathBuf};

/// The image format the captures are written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageFormat {
    /// 8-bit sRGB JPEG: what every RTI tool reads.
    Jpg,
    /// 16-bit linear PNG (1.0 = the sensor's white at 65535): for fitting on linear data.
    Png,
    /// 16-bit linear TIFF.
    Tif,
}

impl std::str::FromStr for ImageFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "jpg" | "jpeg" => Ok(ImageFormat::Jpg),
            "png" => Ok(ImageFormat::Png),
            "tif" | "tiff" => Ok(ImageFormat::Tif),
            _ => Err(format!("unknown image format `{s}`: choose jpg, png (16-bit linear) or tif (16-bit linear)")),
        }
    }
}

impl ImageFormat {
    pub fn extension(self) -> &'static str {
        match self {
            ImageFormat::Jpg => "jpg",
            ImageFormat::Png => "png",
            ImageFormat::Tif => "tif",
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RtiError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Image(#[from] ImageIoError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path} exists: the export writes only new files; give --lp in another folder or remove it")]
    Exists { path: PathBuf },
    #[error("the calibration has {lights} lights for {captures} captures: run `probelight calibrate` again")]
    Mismatch { lights: usize, captures: usize },
}

/// What [`export`] wrote.
#[derive(Debug, Clone)]
pub struct RtiExport {
    pub lp: PathBuf,
    pub images: Vec<PathBuf>,
}

/// The file name of capture `i` (0-based) for the light file `lp`.
pub fn image_name(lp: &Path, i: usize, format: ImageFormat) -> String {
    let stem = lp.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "capture".into());
    format!("{stem}_{:04}.{}", i + 1, format.extension())
}

/// Writes each capture of `session` as an image in `lp`'s folder (created if missing) and the
/// light file `lp` naming them with the calibrated directions. Nothing that exists is
/// overwritten: every name is checked before the first image is written, and the light file
/// comes last, so an interrupted export leaves no `.lp` naming missing images.
pub fn export(
    session: &Session,
    cal: &SessionCalibration,
    lp: &Path,
    format: ImageFormat,
    mut progress: impl FnMut(usize, usize),
) -> Result<RtiExport, RtiError> {
    let n = session.captures.len();
    if cal.ball.lights.len() != n {
        return Err(RtiError::Mismatch { lights: cal.ball.lights.len(), captures: n });
    }
    let dir = atomic::parent_dir(lp);
    std::fs::create_dir_all(dir).map_err(|source| RtiError::Io { path: dir.to_owned(), source })?;
    let paths: Vec<PathBuf> = (0..n).map(|i| dir.join(image_name(lp, i, format))).collect();
    if let Some(taken) = std::iter::once(lp).chain(paths.iter().map(PathBuf::as_path)).find(|p| p.exists()) {
        return Err(RtiError::Exists { path: taken.to_owned() });
    }
    let mut listed = Vec::with_capacity(n);
    for (i, (path, light)) in paths.iter().zip(&cal.ball.lights).enumerate() {
        progress(i, n);
        let img = session.frame_reader(i)?.read_all().map_err(SessionError::from)?;
        let tmp = atomic::temp_keeping_extension(path);
        image_io::save_linear(&tmp, &img)?;
        atomic::publish(&tmp, path).map_err(|source| RtiError::Io { path: path.clone(), source })?;
        let d = light.direction;
        listed.push((image_name(lp, i, format), d));
    }
    progress(n, n);
    let text = crate::session::lp::format(listed.iter().map(|(name, d)| (name.as_str(), *d)));
    atomic::write_bytes(lp, text.as_bytes()).map_err(|source| RtiError::Io { path: lp.to_owned(), source })?;
    Ok(RtiExport { lp: lp.to_owned(), images: paths })
}
