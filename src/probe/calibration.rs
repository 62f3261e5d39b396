//! What a probe calibration found ([`super::calibrate`]): the ball's material, its misfit, and
//! each capture's light.

use super::ball_preset::BallPreset;
use super::brdf::{fresnel_dielectric, Material, Specular, Vec3};
use super::calibrate::VARNISH_F0;
use super::directions::DirectionSet;
use super::light_estimate::{angle_past_region, median_of, near_region};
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
    /// ([`lit_region`](super::light_estimate::lit_region)): environment maps are weighted by it
    /// ([`Self::covered`]). Empty: the whole sphere.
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

    /// `radiance` (on `set`) weighted by how surely the sweep lit the ball from each direction,
    /// and the share of its power kept: 1 in the lit region (`region`), fading linearly to 0 at
    /// [`Self::reach_margin`] past it, `w(d) = clamp(1 − θ(d)/margin, 0, 1)` with `θ(d)` the
    /// angle by which `d` lies outside the region ([`angle_past_region`]). A calibration older
    /// than the region falls back to its coverage of the nearest calibration direction.
    ///
    /// Why a fade: the region is the hull of the lights' centres, and the lights reached
    /// further, so the edge of what lit the ball lies somewhere in the margin. On the texture
    /// sweep the hull missed 90 of the 513 directions the table and backdrop leave open. A hard
    /// cut 0–10° past the hull moved one map's relit target between 31.5 and 45.7 dB, as a
    /// bright part of the map fell in or out. Over two maps on five synthetic sweeps the fade
    /// beat the cut at the hull by 2.6 dB on average (docs/history.md).
    pub fn covered(&self, set: &DirectionSet, radiance: &[[f32; 3]]) -> (Vec<[f32; 3]>, f64) {
        match self.region_weights(set) {
            Some(weights) => weighted(radiance, &weights),
            None => (radiance.to_vec(), 1.0),
        }
    }

    /// How far past the lit region ([`lit_region`](super::light_estimate::lit_region), the
    /// hull of the captures' dominant directions) the captured lights still reached the ball,
    /// radians: the larger of `MIN_REACH_MARGIN_DEG` (the hull is drawn through the lights'
    /// centres, their edges lie further out) and twice the median angle between a light and
    /// its nearest neighbour (a sparse rig, a dome of a dozen lights, leaves gaps that wide, and
    /// a light one spacing past its outermost ones is still the captures' to relight). The
    /// lights' fitted spreads are not used: a matte ball blurs them to 15° and more whatever
    /// the light.
    ///
    /// Measured (docs/history.md): on 150-capture sweeps the margin is 10° and a light
    /// 1.5° under the table's horizon lies 15–18° past the hull; on domes of 12, 24 and 48
    /// lights, each held out in turn lies at most 29°, 19° and 14° past its neighbours' hull,
    /// inside their margins of 42°, 33° and 24°.
    pub fn reach_margin(&self) -> f64 {
        let dirs: Vec<Vec3> = self.lights.iter().map(|l| l.direction).collect();
        let angle = |a: &Vec3, b: &Vec3| a.dot(b).clamp(-1.0, 1.0).acos();
        let nearest: Vec<f64> = (0..dirs.len())
            .map(|i| {
                (0..dirs.len())
                    .filter(|&j| j != i)
                    .map(|j| angle(&dirs[i], &dirs[j]))
                    .fold(std::f64::consts::PI, f64::min)
            })
            .collect();
        let spacing = if dirs.len() > 1 { 2.0 * median_of(&nearest) } else { 0.0 };
        MIN_REACH_MARGIN_DEG.to_radians().max(spacing)
    }

    /// `radiance` (on `set`) cut to where the captured lights reached: the lit region widened by
    /// [`Self::reach_margin`].
    /// Light from further out (below the table the ball rests on, behind a backdrop, or far
    /// from anywhere the sweep went) never lit the ball in any capture, so no combination of
    /// captures reproduces it. The power left is not brought back up: a typed light half
    /// hidden by the table lights the object half as much. Returns the share of the power kept.
    /// A calibration with no region (older than it, or lit from over a hemisphere) cuts nothing.
    pub fn reached(&self, set: &DirectionSet, radiance: &[[f32; 3]]) -> (Vec<[f32; 3]>, f64) {
        if self.region.is_empty() {
            return (radiance.to_vec(), 1.0);
        }
        let margin = self.reach_margin();
        let weights: Vec<f32> =
            set.dirs.iter().map(|&d| if near_region(&self.region, d, margin) { 1.0 } else { 0.0 }).collect();
        weighted(radiance, &weights)
    }

    /// Per direction of `set`, the weight [`Self::covered`] gives it (1 inside the lit region,
    /// fading to 0 at the reach margin past it); `None` when nothing bounds the region.
    fn region_weights(&self, set: &DirectionSet) -> Option<Vec<f32>> {
        if !self.region.is_empty() {
            let margin = self.reach_margin();
            Some(
                set.dirs
                    .iter()
                    .map(|&d| (1.0 - angle_past_region(&self.region, d) / margin).clamp(0.0, 1.0) as f32)
                    .collect(),
            )
        } else if self.coverage.len() == self.directions && !self.coverage.is_empty() {
            let own = DirectionSet::fibonacci(self.directions);
            Some(set.dirs.iter().map(|&d| self.coverage[own.nearest(d)]).collect())
        } else {
            None
        }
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

#[cfg(test)]
impl Calibration {
    /// A calibration for tests: the diffuse and lobe weights, index 1.5, everything explained,
    /// no lights and no region.
    pub(crate) fn for_tests(preset: BallPreset, diffuse: [f64; 3], tint: [f64; 3], exponent: f64) -> Calibration {
        Calibration {
            preset,
            diffuse,
            tint,
            ior: 1.5,
            exponent,
            explained: 1.0,
            explained_variance: 1.0,
            directions: 64,
            lights: Vec::new(),
            coverage: Vec::new(),
            region: Vec::new(),
        }
    }
}

/// The least margin of [`Calibration::reach_margin`] past the captured lights, degrees.
pub const MIN_REACH_MARGIN_DEG: f64 = 10.0;

/// `radiance` times a weight per direction, and the share of its power kept.
fn weighted(radiance: &[[f32; 3]], weights: &[f32]) -> (Vec<[f32; 3]>, f64) {
    let (mut kept, mut total) = (0.0, 0.0);
    let out = radiance
        .iter()
        .zip(weights)
        .map(|(r, &w)| {
            let p: f64 = r.iter().map(|&x| f64::from(x)).sum();
            total += p;
            kept += p * f64::from(w);
            r.map(|x| x * w)
        })
        .collect();
    (out, if total > 0.0 { kept / total } else { 1.0 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::probe::light_estimate::lit_region;

    fn dir(elevation_deg: f64, azimuth_deg: f64) -> Vec3 {
        let (e, a) = (elevation_deg.to_radians(), azimuth_deg.to_radians());
        Vec3::new(e.cos() * a.sin(), e.sin(), e.cos() * a.cos())
    }

    /// A calibration whose captures' lights have these centres and RMS spread.
    fn lit_by(centres: &[Vec3], spread_deg: f64) -> Calibration {
        let lights = centres
            .iter()
            .map(|&d| LightEstimate { direction: d, spread_deg, colour: [1.0; 3], power: 1.0, explained: 1.0 })
            .collect();
        Calibration {
            lights,
            region: lit_region(centres),
            ..Calibration::for_tests(BallPreset::Snooker, [0.02; 3], [1.0; 3], 400.0)
        }
    }

    /// A sweep over the front walls and ceiling of a room: 256 light centres from 5° to 80°
    /// above the table's horizon, azimuth −70° to 70° about the camera axis, each 12° in RMS
    /// spread.
    fn swept() -> Calibration {
        let centres: Vec<Vec3> = (0..16)
            .flat_map(|i| (0..16).map(move |j| dir(5.0 + 5.0 * i as f64, -70.0 + 140.0 * j as f64 / 15.0)))
            .collect();
        lit_by(&centres, 12.0)
    }

    fn power(r: &[[f32; 3]], set: &DirectionSet) -> f64 {
        r.iter().map(|x| f64::from(x[0])).sum::<f64>() * set.solid_angle
    }

    #[test]
    fn a_typed_light_is_cut_where_no_captured_light_reached_and_keeps_its_power_elsewhere() {
        let cal = swept();
        // Light centres 5° apart: the margin is the 10° floor.
        assert!((cal.reach_margin().to_degrees() - 10.0).abs() < 1e-6, "{}", cal.reach_margin().to_degrees());
        let set = DirectionSet::fibonacci(4096);
        let light = |d: Vec3, spread: f64| set.disc_light(d, spread.to_radians(), [1.0; 3], 1.0);
        // Within the sweep, and a little past its outermost light centres (5° under the lowest,
        // 5° past the outermost azimuth): all of it, at its own power.
        for d in [dir(40.0, 0.0), dir(0.0, 30.0), dir(85.0, 0.0), dir(20.0, 75.0)] {
            let (kept_light, kept) = cal.reached(&set, &light(d, 3.0));
            assert!((kept - 1.0).abs() < 1e-9, "{d:?}: kept {kept}");
            assert!((power(&kept_light, &set) - 1.0).abs() < 1e-3);
        }
        // Below the table, and behind the ball where the sweep never went: nothing of it.
        for d in [dir(-20.0, 0.0), dir(-60.0, 40.0), dir(30.0, 180.0)] {
            let (kept_light, kept) = cal.reached(&set, &light(d, 3.0));
            assert!(kept < 1e-9 && power(&kept_light, &set) < 1e-9, "{d:?}: kept {kept}");
        }
        // A broad light across the horizon keeps its upper part, not brought back up to unit power.
        let (kept_light, kept) = cal.reached(&set, &light(dir(-7.0, 0.0), 25.0));
        assert!(kept > 0.2 && kept < 0.8, "kept {kept}");
        assert!((power(&kept_light, &set) - kept).abs() < 1e-3);
        // Environment maps fade out over the margin past the hull: the same broad light loses
        // more there.
        let (_, in_hull) = cal.covered(&set, &light(dir(-7.0, 0.0), 25.0));
        assert!(in_hull < kept, "{in_hull} against {kept}");
        // A dome of 12 point lights, each held out in turn: the light it gave lies outside its
        // neighbours' hull (up to 29° for the lowest), within their reach, and is kept whole.
        let dome = crate::synth::rig::dome_directions(12);
        for j in 0..dome.len() {
            let rest: Vec<Vec3> = dome.iter().enumerate().filter(|&(i, _)| i != j).map(|(_, &d)| d).collect();
            let (_, kept) = lit_by(&rest, 1.0).reached(&set, &light(dome[j], 0.0));
            assert!((kept - 1.0).abs() < 1e-9, "dome light {j}: kept {kept}");
        }
        // A calibration with no region cuts nothing.
        let whole = Calibration { region: Vec::new(), ..cal };
        assert_eq!(whole.reached(&set, &light(dir(-60.0, 0.0), 3.0)).1, 1.0);
    }

    #[test]
    fn an_environment_map_fades_out_over_the_reach_margin_past_the_lit_region() {
        let cal = swept();
        let set = DirectionSet::fibonacci(4096);
        let uniform = vec![[1.0f32; 3]; set.len()];
        let (weights, kept) = cal.covered(&set, &uniform);
        let weight = |d: Vec3| weights[set.nearest(d)][0];
        // Inside the hull of the light centres: all of it.
        for d in [dir(40.0, 0.0), dir(20.0, 60.0), dir(75.0, -30.0)] {
            assert!((weight(d) - 1.0).abs() < 1e-6, "{d:?}: {}", weight(d));
        }
        // Down through the lowest centres (5° above the horizon) and on under the table: the
        // weight falls steadily, about half at 5° past the hull, nothing from 10° past it.
        let down: Vec<f32> = (0..=40).map(|k| weight(dir(15.0 - 0.75 * k as f64, 0.0))).collect();
        assert!(down.windows(2).all(|w| w[1] <= w[0] + 1e-6), "{down:?}");
        let at = |e: f64| weight(dir(e, 0.0));
        assert!(at(0.0) > 0.3 && at(0.0) < 0.7, "5° past the hull: {}", at(0.0));
        assert!(at(-3.0) > 0.0 && at(-3.0) < at(0.0), "8° past the hull: {}", at(-3.0));
        assert_eq!(at(-7.0), 0.0);
        assert_eq!(at(-12.0), 0.0);
        assert_eq!(weight(dir(30.0, 180.0)), 0.0);
        // The share kept is the weights' mean power: more than the hull's own share of the sphere,
        // less than the reach's.
        let (_, reach) = cal.reached(&set, &uniform);
        let hull = set.dirs.iter().filter(|&&d| crate::probe::light_estimate::in_region(&cal.region, d)).count() as f64
            / set.len() as f64;
        assert!(kept > hull && kept < reach, "hull {hull}, fade {kept}, reach {reach}");
    }
}
