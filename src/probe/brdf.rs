//! The reflectance model shared by synthetic probes and the scene renderer.
//!
//! Outgoing radiance towards `v` at a point with normal `n` under incident radiance `L(l)`:
//!
//! `L_o = ρ_d/π ∫ L(l) (n·l) dl + F(n·v) ∫ (e+1)/(2π) max(r·l, 0)^e L(l) dl`, `r = 2(n·v)n − v`,
//!
//! a Lambertian term plus a normalised Phong lobe around the mirror direction: the lobe integrates
//! to one, so under uniform radiance `L` the specular term is exactly `F L` (a mirror's), and a low
//! exponent spreads it like an extended light. `F` is the unpolarised Fresnel reflectance of a
//! dielectric of refractive index `ior` (0.04 at normal incidence for 1.5), or, for metals, Schlick's
//! approximation around a coloured `F0`.

pub use crate::base::Vec3;

/// Mirror direction of `v` about `n` (both unit, pointing away from the surface): `2(n·v)n − v`.
pub fn reflect(v: Vec3, n: Vec3) -> Vec3 {
    2.0 * n.dot(&v) * n - v
}

/// Unpolarised Fresnel reflectance of a dielectric for the cosine of the incidence angle.
pub fn fresnel_dielectric(cos_i: f64, ior: f64) -> f64 {
    let cos_i = cos_i.clamp(0.0, 1.0);
    let sin_t2 = (1.0 - cos_i * cos_i) / (ior * ior);
    if sin_t2 >= 1.0 {
        return 1.0;
    }
    let cos_t = (1.0 - sin_t2).sqrt();
    let rs = (cos_i - ior * cos_t) / (cos_i + ior * cos_t);
    let rp = (ior * cos_i - cos_t) / (ior * cos_i + cos_t);
    0.5 * (rs * rs + rp * rp)
}

/// How a surface's specular lobe is weighted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Specular {
    None,
    Dielectric {
        ior: f64,
    },
    /// Schlick: `F = F0 + (1 − F0)(1 − cos)^5`, per channel.
    Metal {
        f0: [f64; 3],
    },
    /// A calibrated lobe: the dielectric Fresnel curve of index `ior` times a per-channel `tint`
    /// (which also carries the camera's channel gains and the light's scale).
    Tinted {
        ior: f64,
        tint: [f64; 3],
    },
}

/// A material of the model above.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    pub diffuse: [f64; 3],
    pub specular: Specular,
    pub exponent: f64,
}

impl Material {
    /// The probe: a black snooker ball (diffuse 0.02, varnish of index 1.5, glossy).
    pub const SNOOKER_BALL: Material =
        Material { diffuse: [0.02, 0.02, 0.02], specular: Specular::Dielectric { ior: 1.5 }, exponent: 400.0 };

    /// Fresnel weight of the lobe per channel for `cos = n·v`.
    pub fn fresnel(&self, cos_v: f64) -> [f64; 3] {
        match self.specular {
            Specular::None => [0.0; 3],
            Specular::Dielectric { ior } => [fresnel_dielectric(cos_v, ior); 3],
            Specular::Tinted { ior, tint } => tint.map(|t| t * fresnel_dielectric(cos_v, ior)),
            Specular::Metal { f0 } => {
                let t = (1.0 - cos_v.clamp(0.0, 1.0)).powi(5);
                [f0[0] + (1.0 - f0[0]) * t, f0[1] + (1.0 - f0[1]) * t, f0[2] + (1.0 - f0[2]) * t]
            }
        }
    }

    /// The `r·l` below which the lobe is under `LOBE_FLOOR` of its peak: `c^e < ε` for
    /// `c < ε^(1/e)`. Renders skip those directions (the `powf` is most of a render's time).
    pub fn lobe_cutoff(&self) -> f64 {
        if self.exponent > 0.0 {
            (LOBE_FLOOR.ln() / self.exponent).exp()
        } else {
            0.0
        }
    }

    /// Normalised lobe value `(e+1)/(2π) max(r·l, 0)^e`.
    pub fn lobe(&self, r: Vec3, l: Vec3) -> f64 {
        let c = r.dot(&l);
        if c <= 0.0 {
            0.0
        } else {
            (self.exponent + 1.0) / (2.0 * std::f64::consts::PI) * c.powf(self.exponent)
        }
    }
}

/// Lobe values below this share of the lobe's peak are taken as zero ([`Material::lobe_cutoff`]).
pub const LOBE_FLOOR: f64 = 1e-9;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fresnel_at_normal_incidence_is_four_percent() {
        assert!((fresnel_dielectric(1.0, 1.5) - 0.04).abs() < 1e-12);
        // Grazing incidence reflects everything; the curve rises monotonically.
        assert!(fresnel_dielectric(1e-6, 1.5) > 0.99);
        assert!(fresnel_dielectric(0.5, 1.5) < fresnel_dielectric(0.2, 1.5));
    }

    #[test]
    fn lobe_integrates_to_one() {
        // Midpoint rule over the hemisphere around r = +z.
        let m = Material { exponent: 20.0, ..Material::SNOOKER_BALL };
        let (nt, np) = (2000, 64);
        let mut sum = 0.0;
        for i in 0..nt {
            let theta = (i as f64 + 0.5) / nt as f64 * std::f64::consts::FRAC_PI_2;
            let d_omega =
                theta.sin() * (std::f64::consts::FRAC_PI_2 / nt as f64) * (2.0 * std::f64::consts::PI / np as f64);
            sum += np as f64 * m.lobe(Vec3::z(), Vec3::new(theta.sin(), 0.0, theta.cos())) * d_omega;
        }
        assert!((sum - 1.0).abs() < 1e-4, "∫ lobe = {sum}");
    }

    #[test]
    fn the_lobe_below_its_cutoff_is_under_the_floor_and_above_it_is_not() {
        for e in [1.0, 7.5, 100.0, 400.0, 1e4] {
            let m = Material { exponent: e, ..Material::SNOOKER_BALL };
            let c = m.lobe_cutoff();
            let peak = m.lobe(Vec3::z(), Vec3::z());
            let at = |cos: f64| m.lobe(Vec3::z(), Vec3::new((1.0 - cos * cos).sqrt(), 0.0, cos));
            assert!(at(c * (1.0 - 1e-9)) <= LOBE_FLOOR * peak * (1.0 + 1e-6), "e = {e}");
            assert!(at((c * (1.0 + 1e-6)).min(1.0)) >= LOBE_FLOOR * peak * (1.0 - 1e-3), "e = {e}");
        }
    }
}
