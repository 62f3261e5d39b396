//! `probelight relight` and `probelight export`: a trained session's output.

use super::args::{parse_light, ExportArgs, RelightArgs};
use super::commands::{advance, progress_bar};
use super::CliResult;
use probelight::pipeline::calib;
use probelight::pipeline::relight::{self, ProbeSource, Trained};
use probelight::session::Session;
use std::path::PathBuf;

/// `probelight export`: the captures for RTI tools, or a dome of typed lights relit.
pub(super) fn export(args: ExportArgs) -> CliResult {
    let ExportArgs { session, lp, images, dome, out } = args;
    let s = Session::open_read_only(&session)?;
    if let Some(lp) = lp {
        let cal = calib::load(&s)?
            .ok_or_else(|| format!("{} has no calibration: run `probelight calibrate` first", session.display()))?;
        let bar = progress_bar("captures");
        let e = probelight::pipeline::rti::export(&s, &cal, &lp, images, advance(&bar))?;
        bar.finish_and_clear();
        println!(
            "wrote {} and {} images beside it (directions in camera space: x right, y up, z towards the camera)",
            e.lp.display(),
            e.images.len()
        );
    }
    if let (Some(n), Some(out)) = (dome, out) {
        let trained = Trained::load(&s)?;
        let bar = progress_bar("dome");
        let d = probelight::pipeline::dome::export(&s, &trained, n as usize, &out, advance(&bar))?;
        bar.finish_and_clear();
        println!(
            "wrote {} images and {} (directions in camera space: x right, y up, z towards the camera)",
            d.images.len(),
            d.lp.display()
        );
        if let Some(w) = relight::span_warning(d.worst_outside) {
            eprintln!("warning: the lowest dome lights: {w}");
        }
        if d.cut > 0 {
            eprintln!(
                "warning: {} of the {} dome lights come mostly from where no captured light reached the ball (below the table or where the sweep never went); their images show the object dark",
                d.cut,
                d.images.len()
            );
        }
    }
    Ok(())
}

/// `probelight relight`.
pub(super) fn relight_cmd(args: RelightArgs) -> CliResult {
    let RelightArgs {
        session,
        probe_photo,
        exposures,
        probe_image,
        light,
        envmap,
        yaw,
        eta,
        second_pass,
        out,
        coefficients,
        clip_aware,
        no_clip_aware,
        clip_eta,
        sum,
    } = args;
    let source = source(probe_photo, exposures, probe_image, light, envmap, yaw)?;
    let s = Session::open_read_only(&session)?;
    let trained = Trained::load(&s)?;
    if let Some(p) = second_pass {
        if !(p.is_finite() && p > 0.0) {
            return Err(format!("--second-pass must be a finite factor > 0, got {p}").into());
        }
    }
    let opts = relight::RelightOptions {
        eta,
        second_pass,
        sum,
        clip_mode: if no_clip_aware { relight::ClipMode::Off } else { clip_aware },
        clip_eta,
        censor_probe: true,
    };
    let grid = relight::probe_grid(&s, &trained, &source)?;
    let relit = relight::relight_grid(&s, &trained, &source, &grid, &opts, &out)?;
    if let Some(csv) = coefficients {
        relight::write_coefficients(&csv, &s, &trained, &relit.solved.solutions)?;
    }
    report(&relit, sum != Default::default());
    Ok(())
}

/// The probe `relight` was given: one of a photo (or a bracket), a probe picture, a typed
/// light or a map.
fn source(
    probe_photo: Vec<PathBuf>,
    exposures: Option<Vec<f64>>,
    probe_image: Option<PathBuf>,
    light: Option<String>,
    envmap: Option<PathBuf>,
    yaw: Option<f64>,
) -> Result<ProbeSource, Box<dyn std::error::Error + Send + Sync>> {
    Ok(if !probe_photo.is_empty() {
        ProbeSource::photos(probe_photo, exposures)?
    } else if let Some(p) = probe_image {
        ProbeSource::Image(p)
    } else if let Some(l) = light {
        let (direction, spread_deg) = parse_light(&l)?;
        ProbeSource::Light { direction, spread_deg }
    } else if let Some(p) = envmap {
        if probelight::image_io::is_eight_bit_file(&p) {
            eprintln!(
                "warning: {} is an 8-bit picture, not radiance: its bright parts (the sun, lamps) are clipped, so the light it gives is flat",
                p.display()
            );
        }
        ProbeSource::Envmap { path: p, yaw: yaw.unwrap_or(0.0).to_radians() }
    } else {
        return Err("give one of --probe-photo, --probe-image, --light or --envmap".into());
    })
}

/// What `relight` did, in the lines it prints: the files, η, the sum rule where it is not the
/// default's or was asked for, the clip-aware pass, the censored probe values, and a warning.
fn report(relit: &relight::Relit, sum_asked: bool) {
    println!(
        "wrote {}, {} and the probe used, {} (η/σ₁² per channel {} by {}, storage error ≤ {:.1e})",
        relit.written.image.display(),
        relit.written.preview.display(),
        relit.probe.display(),
        relit.etas(),
        relit.solved.eta_by,
        relit.written.error_bound.iter().cloned().fold(0.0, f64::max)
    );
    if relit.solved.sum == probelight::solver::SumRule::Free || sum_asked {
        let sums: Vec<String> =
            relit.solved.solutions.iter().map(|s| format!("{:.3}", s.mean_weight + s.c_sum)).collect();
        println!("{} (Σλ per channel {})", relit.solved.sum_by, sums.join("/"));
    }
    if let Some(c) = relit.written.clip {
        println!(
            "{} pixels that clipped in some captures relit without them ({} restricted solves at η = {:.2e} σ₁²{})",
            c.pixels,
            c.solves,
            c.eta_relative,
            if c.none_left > 0 { format!(", {} clipped in every capture", c.none_left) } else { String::new() }
        );
    }
    if relit.solved.censored.bounds > 0 {
        println!(
            "{} probe values at the clip taken as lower bounds of the light; the fit puts {} of them above it",
            relit.solved.censored.bounds, relit.solved.censored.raised
        );
    }
    if let Some(w) = relit.warning() {
        eprintln!("warning: {w}");
    }
}
