//! Distant illumination as radiance on a set of directions.
//!
//! The directions are a spherical Fibonacci set of N points, each standing for the solid angle
//! `4π/N`. Radiance between samples is represented by smooth basis lobes: direction `d_k` carries a
//! normalised Phong lobe of exponent [`DirectionSet::basis_exponent`] (width about the sample
//! spacing), so a light is a vector `L ∈ R^{N×3}` and every image is linear in it. A BRDF lobe of
//! exponent `e` seen through a basis lobe of exponent `E` is a lobe of exponent `eE/(e+E)`
//! (variances of the two near-Gaussian lobes add), which keeps sharp highlights smooth rather than
//! aliased.

use crate::base::Vec3;

#[derive(Debug, Clone, PartialEq)]
pub struct DirectionSet {
    pub dirs: Vec<Vec3>,
    /// `4π / N`.
    pub solid_angle: f64,
    pub basis_exponent: f64,
}

impl DirectionSet {
    /// N directions (N ≥ 1000 for any use beyond tests).
    pub fn fibonacci(n: usize) -> Self {
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let dirs = (0..n)
            .map(|i| {
                let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let r = (1.0 - y * y).max(0.0).sqrt();
                let phi = golden * i as f64;
                Vec3::new(r * phi.cos(), y, r * phi.sin())
            })
            .collect();
        let solid_angle = 4.0 * std::f64::consts::PI / n as f64;
        // Spacing θ ≈ √(4π/N); a lobe of exponent E has angular spread ≈ 1/√E.
        let basis_exponent = 1.0 / solid_angle;
        DirectionSet { dirs, solid_angle, basis_exponent }
    }

    pub fn len(&self) -> usize {
        self.dirs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.dirs.is_empty()
    }

    /// Effective exponent of a BRDF lobe `e` seen through the basis.
    pub fn effective_exponent(&self, e: f64) -> f64 {
        e * self.basis_exponent / (e + self.basis_exponent)
    }

    /// Index of the direction nearest to `d`.
    pub fn nearest(&self, d: Vec3) -> usize {
        let mut best = (0, f64::NEG_INFINITY);
        for (i, &x) in self.dirs.iter().enumerate() {
            let c = x.dot(&d);
            if c > best.1 {
                best = (i, c);
            }
        }
        best.0
    }

    /// Angular spacing of the directions, radians (`√(4π/N)`).
    pub fn spacing(&self) -> f64 {
        self.solid_angle.sqrt()
    }

    /// A smooth disc of light around `towards` of angular radius `radius` (radians), carrying
    /// power `power · colour` (`Σ_k L_k Δω`): weights `(1 − (θ/r)²)²` for `θ < r`. A radius below
    /// the spacing is widened to it, so a point light interpolates between its nearest directions
    /// instead of snapping to one.
    pub fn disc_light(&self, towards: Vec3, radius: f64, colour: [f64; 3], power: f64) -> Vec<[f32; 3]> {
        let c = towards.normalize();
        let r = radius.max(self.spacing());
        let w: Vec<f64> = self
            .dirs
            .iter()
            .map(|&d| {
                let t = d.dot(&c).clamp(-1.0, 1.0).acos() / r;
                if t < 1.0 {
                    (1.0 - t * t).powi(2)
                } else {
                    0.0
                }
            })
            .collect();
        let total: f64 = w.iter().sum::<f64>() * self.solid_angle;
        w.iter().map(|&x| colour.map(|ch| (x / total.max(1e-30) * power * ch) as f32)).collect()
    }

    /// A light lobe around `towards` of exponent `exponent`, carrying irradiance `power · colour` at
    /// normal incidence, as radiance on the set (normalised so the sampled lobe keeps its power).
    #[cfg(test)]
    pub fn lobe_light(&self, towards: Vec3, exponent: f64, colour: [f64; 3], power: f64) -> Vec<[f32; 3]> {
        let c = towards.normalize();
        let e = exponent.max(0.0);
        let weights: Vec<f64> = self.dirs.iter().map(|&d| d.dot(&c).max(0.0).powf(e)).collect();
        let total: f64 = weights.iter().sum::<f64>() * self.solid_angle;
        let mut out = vec![[0.0f32; 3]; self.len()];
        if total <= 0.0 {
            out[self.nearest(c)] = colour.map(|x| (x * power / self.solid_angle) as f32);
            return out;
        }
        for (o, w) in out.iter_mut().zip(&weights) {
            for ch in 0..3 {
                o[ch] = (w / total * power * colour[ch]) as f32;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fibonacci_points_are_unit_and_balanced() {
        let set = DirectionSet::fibonacci(2048);
        let mut mean = [0.0; 3];
        for d in &set.dirs {
            assert!((d.norm_squared() - 1.0).abs() < 1e-12);
            for c in 0..3 {
                mean[c] += d[c] / 2048.0;
            }
        }
        assert!(mean.iter().all(|m| m.abs() < 1e-3), "{mean:?}");
        // Solid angles add up to the sphere, and the nearest direction is close.
        assert!((set.solid_angle * 2048.0 - 4.0 * std::f64::consts::PI).abs() < 1e-9);
        let probe = Vec3::new(0.3, 0.5, -0.8).normalize();
        assert!((set.dirs[set.nearest(probe)]).dot(&probe) > (0.1f64).cos());
    }

    #[test]
    fn a_disc_keeps_its_power_and_centre_however_small() {
        let set = DirectionSet::fibonacci(2048);
        for radius in [0.0, 0.02, 0.3] {
            let towards = Vec3::new(0.3, 0.6, 0.7).normalize();
            let l = set.disc_light(towards, radius, [1.0, 1.0, 1.0], 1.5);
            let total: f64 = l.iter().map(|x| f64::from(x[0])).sum::<f64>() * set.solid_angle;
            assert!((total - 1.5).abs() < 1e-5, "{total}");
            let mean: Vec3 = l.iter().zip(&set.dirs).map(|(x, d)| f64::from(x[0]) * d).sum();
            let angle = mean.normalize().dot(&towards).min(1.0).acos().to_degrees();
            assert!(angle < 1.0, "radius {radius}: centre off by {angle}°");
        }
    }

    #[test]
    fn lobe_light_keeps_its_power() {
        let set = DirectionSet::fibonacci(1024);
        let l = set.lobe_light(Vec3::y(), 30.0, [1.0, 0.5, 0.25], 2.0);
        let total: f64 = l.iter().map(|x| f64::from(x[1])).sum::<f64>() * set.solid_angle;
        assert!((total - 1.0).abs() < 1e-5);
    }
}
