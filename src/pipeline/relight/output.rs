//! A relight on disk: the image (16-bit PNG streamed, TIFF/PPM/EXR through memory), its 8-bit
//! sRGB preview, the probe used and the coefficients, each written atomically.

use super::{relight_stream, ClipStats, RelightError, RelightOptions, Streamed, Trained};
use crate::base::LinearImage;
use crate::image_io::{self, ImageIoError};
use crate::probe;
use crate::session::Session;
use crate::solver::factors::CHANNELS;
use crate::solver::MapSolution;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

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
    opts: &RelightOptions,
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
        streamed = relight_stream(session, trained, opts, solutions, 16, |y, rows| {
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
