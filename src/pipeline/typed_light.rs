//! How far a typed light's probe is from what the camera saw: the error level of `--light` and
//! `--envmap` probes, from which their η follows ([`Trained::solve_synthetic`]).
//!
//! A rendered probe is never the probe the camera would have seen: the ball's model, its outline
//! and the light itself are approximations. For captures spread over the sweep, the calibrated
//! ball is rendered under *the light the calibration estimated for the capture, reduced to what
//! `--light` takes* (direction, angular radius, colour and power: [`LightEstimate`]), exactly as
//! `relight --light` renders (clipping, the session's crop), and compared with the
//! captured probe on the ball's cells:
//!
//! `δ² = median_j ‖W(Ŝ_j − S_j)‖² / ‖W S_j‖²`.
//!
//! The reduced light is not fitted to the capture beyond its six numbers, so `δ` is the error of
//! the kind a typed light carries (for a glossy ball, mostly the light's shape: a spotlight on a
//! wall is no disc), unlike the calibration's own misfit, which its per-capture lights fit.
//!
//! [`Trained::solve_synthetic`]: crate::pipeline::relight::Trained::solve_synthetic

use crate::pipeline::calib::SessionCalibration;
use crate::pipeline::relight::synthetic_grid;
use crate::probe::light_estimate::median_of;
use crate::probe::{self, calibrate::LightEstimate, calibrate::RENDER_DIRECTIONS, directions::DirectionSet};
use crate::session::Session;
use crate::solver::factors::CHANNELS;

/// At most this many captures are compared.
const COMPARED: usize = 32;

/// The probe `relight --light` renders for an estimated light: a disc of angular radius twice the
/// estimate's RMS spread (a disc of weights `(1 − (θ/r)²)²` has RMS radius `r/2`), in its colour,
/// at its power relative to the median capture.
pub fn typed_light_probe(
    session: &Session,
    cal: &SessionCalibration,
    set: &DirectionSet,
    light: &LightEstimate,
) -> Vec<f32> {
    let radiance = set.disc_light(light.direction, 2.0 * light.spread_deg.to_radians(), light.colour, light.power);
    synthetic_grid(session, cal, set, &radiance, false)
}

/// What a typed light's render of a capture's estimated light shows against the captured probe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TypedLightCheck {
    /// `δ²` (module docs).
    pub misfit: f64,
    /// `g = median_j ⟨Ŝ_j, S_j⟩ / ‖Ŝ_j‖²` on the ball's cells: the exposure of a typed light
    /// relative to the captures. A capture's light reduced to a disc at its fitted power renders
    /// at `1/g` of the captured brightness; a matte ball's fit spreads part of each light's power
    /// over directions it barely sees (near and behind the limb), which the disc concentrates.
    pub gain: f64,
}

/// `δ²` and the exposure gain over the captured probe grids `grids` (see the module docs);
/// `None` without lights.
pub fn check(session: &Session, cal: &SessionCalibration, grids: &[Vec<f32>]) -> Option<TypedLightCheck> {
    if cal.ball.lights.len() != grids.len() || grids.is_empty() {
        return None;
    }
    let keep = crate::pipeline::calib::ball_rows(session, cal);
    let mask = probe::mask_indices();
    let set = DirectionSet::fibonacci(RENDER_DIRECTIONS);
    let (shares, gains): (Vec<f64>, Vec<f64>) = crate::base::evenly(grids.len(), COMPARED)
        .into_iter()
        .map(|j| {
            let rendered = typed_light_probe(session, cal, &set, &cal.ball.lights[j]);
            let (mut miss, mut energy, mut cross, mut own) = (0.0, 0.0, 0.0, 0.0);
            for c in 0..CHANNELS {
                let (a, b) = (probe::channel_vector(&rendered, &mask, c), probe::channel_vector(&grids[j], &mask, c));
                for (_, (x, y)) in a.iter().zip(&b).enumerate().filter(|(r, _)| keep[*r]) {
                    miss += (x - y) * (x - y);
                    energy += y * y;
                    cross += x * y;
                    own += x * x;
                }
            }
            (miss / energy.max(1e-300), if own > 0.0 { cross / own } else { 1.0 })
        })
        .unzip();
    Some(TypedLightCheck { misfit: median_of(&shares), gain: median_of(&gains) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compared_captures_are_spread_over_the_sweep() {
        let h = crate::base::evenly(120, COMPARED);
        assert_eq!(h.len(), COMPARED);
        assert_eq!((h[0], h[COMPARED - 1]), (0, 119));
        assert!(h.windows(2).all(|w| w[1] > w[0]));
        assert_eq!(crate::base::evenly(5, COMPARED), vec![0, 1, 2, 3, 4]);
    }
}
