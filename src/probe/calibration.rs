//! What a probe calibration found ([`super::calibrate`]): the ball's material, its misfit, and
//! each capture's light.

use super::ball_preset::BallPreset;
use super::brdf::{fresnel_dielectric, Material, Specular, Vec3};
use super::calibrate::VARNISH_F0;
use super::directions::DirectionSet;
use super::light_estimate::{in_region, median_of};
use serde::{Deserialize, Serialize};

/// One capture's light as the fit sees it (camera space: +X right, +Y up, +Z towards the camera).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LightEstimate {
    pub direction: Vec3,
    /// RMS angular radius of the light around `direction`, degrees.
    pub spread_deg: f64,
    /// Relative colour (largest channel 1).
    pub colour: [f64; 3],
    /// `Σ_k L_k Δω`, relative to the median capture.
    pub power: f64,
    /// Share of this probe's energy the model explains.
    pub explained: f64,
}

/// The calibrated ball.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// The preset the fit started from (the best one, for `auto`).
    pub preset: BallPreset,
    /// `a_c`: the diffuse weight per channel.
    pub diffuse: [f64; 3],
    /// `b_c`: the lobe's weight per channel.
    pub tint: [f64; 3],
    pub ior: f64,
    pub exponent: f64,
    /// Share of the captured probes' energy `Σ‖S_i‖²` the model explains.
    pub explained: f64,
    /// Share of their variance about the mean probe `Σ‖S_i − S̄‖²` it explains (stricter).
    pub explained_variance: f64,
    pub directions: usize,
    pub lights: Vec<LightEstimate>,
    /// Per direction of the set, 0 or 1: whether it lies in the lit region (`region`), for
    /// the coverage map.
    #[serde(default)]
    pub coverage: Vec<f32>,
    /// The region the sweep lit the ball from, as the normals of its bounding half-spaces
    /// ([`lit_region`]): environment maps are cut to it. Empty: the whole sphere.
    #[serde(default)]
    pub region: Vec<Vec3>,
}

impl Calibration {
    /// `δ²`: the median over the captures of the share of a probe's energy the model misses,
    /// `‖S_i − Ŝ_i‖² / ‖S_i‖²`. A probe the calibrated ball renders is known to about this
    /// relative error (see `Trained::solve_synthetic`).
    pub fn model_misfit(&self) -> f64 {
        let missed: Vec<f64> = self.lights.iter().map(|l| (1.0 - l.explained).clamp(0.0, 1.0)).collect();
        if missed.is_empty() {
            1.0 - self.explained.clamp(0.0, 1.0)
        } else {
            median_of(&missed)
        }
    }

    /// The material that renders a unit-power light at the captured probes' exposure.
    pub fn material(&self) -> Material {
        Material {
            diffuse: self.diffuse,
            specular: Specular::Tinted { ior: self.ior, tint: self.tint },
            exponent: self.exponent,
        }
    }

    /// Diffuse albedo for a varnish of the usual 4 % reflectance at normal incidence. What the
    /// probes pin down is the diffuse weight against the lobe's weight at normal incidence
    /// (`a_c / (b_c F0)`); the Fresnel curve's shape, and so the index, is a weaker fit. `None`
    /// for a ball with no measurable lobe (a matte ball's albedo cannot be told from its lights).
    pub fn albedo(&self) -> Option<[f64; 3]> {
        let f0 = self.f0();
        (self.tint.iter().all(|&t| t * f0 > 1e-6 * self.diffuse.iter().cloned().fold(1e-30, f64::max)))
            .then(|| [0, 1, 2].map(|c| VARNISH_F0 * self.diffuse[c] / (self.tint[c] * f0)))
    }

    /// Fresnel reflectance at normal incidence of the fitted index.
    pub fn f0(&self) -> f64 {
        fresnel_dielectric(1.0, self.ior)
    }

    /// `radiance` (on `set`) cut to the lit region (`region`; a calibration older than it
    /// falls back to its coverage of the nearest calibration direction), and the share of its
    /// power kept.
    pub fn covered(&self, set: &DirectionSet, radiance: &[[f32; 3]]) -> (Vec<[f32; 3]>, f64) {
        let weights: Vec<f32> = if !self.region.is_empty() {
            set.dirs.iter().map(|&d| if in_region(&self.region, d) { 1.0 } else { 0.0 }).collect()
        } else if self.coverage.len() == self.directions && !self.coverage.is_empty() {
            let own = DirectionSet::fibonacci(self.directions);
            set.dirs.iter().map(|&d| self.coverage[own.nearest(d)]).collect()
        } else {
            return (radiance.to_vec(), 1.0);
        };
        let (mut kept, mut total) = (0.0, 0.0);
        let out = radiance
            .iter()
            .zip(&weights)
            .map(|(r, &w)| {
                let p: f64 = r.iter().map(|&x| f64::from(x)).sum();
                total += p;
                kept += p * f64::from(w);
                r.map(|x| x * w)
            })
            .collect();
        (out, if total > 0.0 { kept / total } else { 1.0 })
    }

    /// A line for the user.
    pub fn summary(&self) -> String {
        let albedo = match self.albedo() {
            Some(a) => format!("albedo {:.3}/{:.3}/{:.3} (for a 4 % varnish)", a[0], a[1], a[2]),
            None => "no specular lobe".into(),
        };
        format!(
            "ball ({} start): {albedo}, lobe exponent {:.0}, Fresnel index {:.2} (F0 {:.3}); explains {:.1} % of the probes' energy, {:.1} % of their variance",
            self.preset,
            self.exponent,
            self.ior,
            self.f0(),
            100.0 * self.explained,
            100.0 * self.explained_variance
        )
    }
}
