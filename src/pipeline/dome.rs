//! A virtual dome: the target relit under N distant lights spread over the hemisphere facing
//! the camera, written as images plus a RelightLab / RTIBuilder `.lp` file, so RTI tools can fit
//! PTM, HSH or RBF to probelight's captures and publish them (OpenLIME).
//!
//! The directions are a Fibonacci spiral on the cap `z ≥ sin 15°` (camera space, +Z towards the
//! camera): `z_i = 1 − (i + ½)(1 − z_min)/N`, `φ_i = i·π(3 − √5)`, equal areas per light, none at
//! grazing angles that domes do not reach either.

use crate::base::Vec3;
use crate::image_io;
use crate::pipeline::relight::{self, ProbeSource, RelightError, Trained};
use crate::session::{atomic, Session};
use std::path::{Path, PathBuf};

/// Lowest light elevation of the dome, degrees above the object's plane.
pub const MIN_ELEVATION_DEG: f64 = 15.0;
/// The light file's name in the dome's folder.
pub const LP_NAME: &str = "dome.lp";

/// N unit directions on the cap above [`MIN_ELEVATION_DEG`].
pub fn directions(n: usize) -> Vec<Vec3> {
    let z_min = MIN_ELEVATION_DEG.to_radians().sin();
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - (i as f64 + 0.5) * (1.0 - z_min) / n as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = i as f64 * golden;
            Vec3::new(r * phi.cos(), r * phi.sin(), z)
        })
        .collect()
}

/// What [`export`] wrote.
#[derive(Debug, Clone)]
pub struct Dome {
    pub lp: PathBuf,
    pub images: Vec<PathBuf>,
    /// The largest share of a light's probe outside the captured span.
    pub worst_outside: f64,
    /// How many lights were more than [`relight::LIGHT_CUT_WARNING`] left out
    /// ([`relight::light_cut`]): below the table or where the sweep never went, so their
    /// images show the object (partly) dark, as a real dome light there would.
    pub cut: usize,
}

/// Relights `session` under `n` dome lights into `out` (`dome_NNN.jpg` and [`LP_NAME`]).
/// `out` must not hold files already.
pub fn export(
    session: &Session,
    trained: &Trained,
    n: usize,
    out: &Path,
    mut progress: impl FnMut(usize, usize),
) -> Result<Dome, RelightError> {
    let io = |p: &Path, e: std::io::Error| RelightError::Write { path: p.to_owned(), source: e };
    if out.exists() && std::fs::read_dir(out).map_err(|e| io(out, e))?.next().is_some() {
        return Err(RelightError::Write {
            path: out.to_owned(),
            source: std::io::Error::other("the dome's folder is not empty; give a new --out"),
        });
    }
    std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
    let mut lp = Vec::with_capacity(n);
    let mut images = Vec::new();
    let mut worst_outside = 0f64;
    let mut cut = 0;
    let opts = relight::RelightOptions::default();
    for (i, d) in directions(n).into_iter().enumerate() {
        progress(i, n);
        let source = ProbeSource::Light { direction: [d.x, d.y, d.z], spread_deg: 0.0 };
        let grid = relight::probe_grid(session, trained, &source)?;
        worst_outside = worst_outside.max(trained.outside_span(&grid));
        let solved = relight::solve_source(session, trained, &source, &grid, &opts)?;
        cut += usize::from(solved.cut > relight::LIGHT_CUT_WARNING);
        let solutions = solved.solutions;
        let img = relight::relight_image(session, trained, &opts, &solutions)?;
        let name = format!("dome_{:03}.jpg", i + 1);
        let path = out.join(&name);
        let tmp = atomic::temp_keeping_extension(&path);
        image_io::save_linear(&tmp, &img)?;
        atomic::publish(&tmp, &path).map_err(|e| io(&path, e))?;
        lp.push((name, d));
        images.push(path);
    }
    progress(n, n);
    let lp_path = out.join(LP_NAME);
    let text = crate::session::lp::format(lp.iter().map(|(n, d)| (n.as_str(), *d)));
    atomic::write_bytes(&lp_path, text.as_bytes()).map_err(|e| io(&lp_path, e))?;
    Ok(Dome { lp: lp_path, images, worst_outside, cut })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dome_directions_are_unit_above_the_lowest_elevation_and_spread_evenly() {
        let n = 64;
        let d = directions(n);
        assert_eq!(d.len(), n);
        let z_min = MIN_ELEVATION_DEG.to_radians().sin();
        for v in &d {
            assert!((v.norm() - 1.0).abs() < 1e-12);
            assert!(v.z >= z_min - 1e-12, "{v:?}");
        }
        // Even: every direction's nearest neighbour lies within a factor 2 of the mean spacing.
        let nearest: Vec<f64> = d
            .iter()
            .enumerate()
            .map(|(i, a)| {
                d.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, b)| a.angle(b)).fold(f64::INFINITY, f64::min)
            })
            .collect();
        let mean = nearest.iter().sum::<f64>() / n as f64;
        assert!(nearest.iter().all(|&x| x > 0.5 * mean && x < 2.0 * mean), "{nearest:?}");
        // The cap's solid angle over n, as a spacing: the spiral reaches it.
        let cap = 2.0 * std::f64::consts::PI * (1.0 - z_min);
        assert!((mean - (cap / n as f64).sqrt()).abs() < 0.3 * mean, "mean spacing {mean}");
    }
}
