//! How the synthetic captures are lit: the hand-held sweep over the walls of a white room, or an
//! RTI dome's fixed, known point lights. Each rig records the true light directions as an RTI
//! light file (`lights.lp`), so estimated directions and known-direction methods (PTM) can be
//! checked against them.

use super::{patch, wall_direction, AMBIENT};
use crate::base::Vec3;
use crate::probe::directions::DirectionSet;
use serde::{Deserialize, Serialize};

/// The lights of a synthetic capture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LightRig {
    /// A spotlight swept over the walls and ceiling: soft patches from 55° down to 15° across,
    /// plus weak ambient light.
    #[default]
    Sweep,
    /// Point lights at known directions on the upper front of the scene, as an RTI dome or a
    /// photometric-stereo rig has them, in a dark room.
    Dome,
}

impl std::str::FromStr for LightRig {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "sweep" => Ok(LightRig::Sweep),
            "dome" | "rti" => Ok(LightRig::Dome),
            _ => Err(format!("unknown light rig `{s}`: choose sweep or dome")),
        }
    }
}

/// One capture's light: its radiance on the set and its dominant direction.
pub struct RigLight {
    pub radiance: Vec<[f32; 3]>,
    pub direction: Vec3,
}

/// The `n` lights of `rig` on `set`.
pub fn lights(rig: LightRig, set: &DirectionSet, n: usize, rng: &mut super::sensor::Rng) -> Vec<RigLight> {
    match rig {
        LightRig::Sweep => (0..n)
            .map(|i| {
                let t = i as f64 / (n.max(2) - 1) as f64;
                let radius = (55.0 - 40.0 * t).to_radians();
                let direction = wall_direction(rng);
                let radiance =
                    patch(set, direction, radius, [1.0; 3], 1.0).into_iter().map(|r| r.map(|x| x + AMBIENT)).collect();
                RigLight { radiance, direction }
            })
            .collect(),
        LightRig::Dome => dome_directions(n)
            .into_iter()
            .map(|direction| RigLight { radiance: set.disc_light(direction, 0.0, [1.0; 3], 1.0), direction })
            .collect(),
    }
}

/// `n` directions spread over the cap the dome covers, elevation above the table 10° to 75° and
/// within 80° of the camera's axis sideways: a Fibonacci lattice on (elevation, azimuth), the
/// elevation rising with `i`, the azimuth stepping by the golden ratio, so any `n` covers the cap
/// evenly.
pub fn dome_directions(n: usize) -> Vec<Vec3> {
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    (0..n)
        .map(|i| {
            let t = (i as f64 + 0.5) / n as f64;
            let elev = (10.0f64 + 65.0 * t).to_radians();
            let az = ((i as f64 * phi).fract() - 0.5) * 160f64.to_radians();
            Vec3::new(elev.cos() * az.sin(), elev.sin(), elev.cos() * az.cos()).normalize()
        })
        .collect()
}

/// The RTI light file ([`crate::session::lp::format`]) for captures `names` lit from `directions`.
pub fn lp_text(names: &[String], directions: &[Vec3]) -> String {
    crate::session::lp::format(names.iter().map(String::as_str).zip(directions.iter().copied()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dome_lights_lie_on_the_upper_front_cap_and_are_distinct() {
        let d = dome_directions(12);
        for (i, a) in d.iter().enumerate() {
            assert!((a.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-12);
            assert!(a[1] > 0.17 && a[1] < 0.97 && a[2] > 0.0, "{a:?}");
            for b in &d[i + 1..] {
                let cos: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
                assert!(cos < 0.98, "{a:?} and {b:?} nearly coincide");
            }
        }
    }

    #[test]
    fn the_lp_file_lists_each_capture() {
        let text = lp_text(&["a.ppm".into(), "b.ppm".into()], &[Vec3::y(), Vec3::new(0.6, 0.0, 0.8)]);
        assert_eq!(text, "2\na.ppm 0.000000 1.000000 0.000000\nb.ppm 0.600000 0.000000 0.800000\n");
    }
}
