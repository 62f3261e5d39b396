//! Photos of one probe at several exposures merged into one (light-probe photography's HDR).
//!
//! Photo `e` of exposure time `t_e` records `v_e = min(t_e L / t_0, white)` of the radiance `L`
//! the first photo would record at `t_0`. Where a photo clipped (`v_e ≥` [`CENSOR_LEVEL`]) it says
//! nothing but a bound; elsewhere `v_e t_0 / t_e` estimates `L`, with photon noise of variance
//! proportional to `1/t_e`, so the weights `t_e` give the least-variance mean:
//!
//! `L = t_0 Σ_{e unclipped} v_e / Σ_{e unclipped} t_e`.
//!
//! A value clipped in every photo keeps the shortest photo's bound, `v t_0 / t_min`, which is at
//! least [`CENSOR_LEVEL`] `· t_0 / t_min` ([`clip_level`]); every other merged value lies below
//! that level (each `v_e < CENSOR_LEVEL` and `Σ t_e ≥ t_min` per photo), so the level tells the
//! relight's solve which values are still lower bounds. The merged probe is in the first photo's
//! units: the first photo sets the level, the others fill in where it clipped.

use super::model::CENSOR_LEVEL;
use crate::base::LinearImage;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BracketError {
    #[error(
        "a bracket needs at least two photos and one exposure time for each, got {photos} photos and {exposures} times"
    )]
    Count { photos: usize, exposures: usize },
    #[error("exposure time {value} is not a finite time > 0 (give seconds, such as 0.004 or 1/250)")]
    BadExposure { value: f64 },
    #[error("photo {index} of the bracket is {got_w}x{got_h}, the first is {want_w}x{want_h}")]
    Size { index: usize, got_w: u32, got_h: u32, want_w: u32, want_h: u32 },
}

/// The level at or above which a value of the merged probe of `exposures` is a lower bound.
pub fn clip_level(exposures: &[f64]) -> f32 {
    let t_min = exposures.iter().copied().fold(f64::INFINITY, f64::min);
    match exposures.first() {
        Some(&t0) if t_min > 0.0 => (f64::from(CENSOR_LEVEL) * t0 / t_min) as f32,
        _ => CENSOR_LEVEL,
    }
}

/// Merges `photos` (linear, relative to white) taken at `exposures` (any one unit) into one
/// image in the first photo's units (module docs).
pub fn merge(photos: &[LinearImage], exposures: &[f64]) -> Result<LinearImage, BracketError> {
    if photos.len() < 2 || photos.len() != exposures.len() {
        return Err(BracketError::Count { photos: photos.len(), exposures: exposures.len() });
    }
    if let Some(&value) = exposures.iter().find(|t| !(t.is_finite() && **t > 0.0)) {
        return Err(BracketError::BadExposure { value });
    }
    let first = &photos[0];
    for (index, p) in photos.iter().enumerate() {
        if (p.width, p.height) != (first.width, first.height) {
            return Err(BracketError::Size {
                index,
                got_w: p.width,
                got_h: p.height,
                want_w: first.width,
                want_h: first.height,
            });
        }
    }
    let t0 = exposures[0];
    let shortest = (0..exposures.len()).min_by(|&a, &b| exposures[a].total_cmp(&exposures[b])).unwrap_or(0);
    let mut out = LinearImage::new(first.width, first.height);
    for (i, o) in out.data.iter_mut().enumerate() {
        let (mut sum_v, mut sum_t) = (0.0f64, 0.0f64);
        for (p, &t) in photos.iter().zip(exposures) {
            let v = p.data[i];
            if v < CENSOR_LEVEL {
                sum_v += f64::from(v);
                sum_t += t;
            }
        }
        *o = if sum_t > 0.0 {
            (t0 * sum_v / sum_t) as f32
        } else {
            (f64::from(photos[shortest].data[i]) * t0 / exposures[shortest]) as f32
        };
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The photo a camera takes of `radiance` (in the first photo's units) at `t / t0`.
    fn shoot(radiance: &[f32], rel: f64) -> LinearImage {
        let data = radiance.iter().map(|&l| ((f64::from(l) * rel) as f32).min(1.0)).collect();
        LinearImage { width: radiance.len() as u32 / 3, height: 1, data }
    }

    #[test]
    fn a_bracket_recovers_the_radiance_its_first_photo_clipped() {
        let radiance: Vec<f32> = vec![0.1, 0.5, 0.9, 1.5, 3.0, 7.0, 20.0, 0.0, 0.97];
        let times = [1.0 / 60.0, 1.0 / 240.0, 1.0 / 960.0];
        let photos: Vec<LinearImage> = times.iter().map(|t| shoot(&radiance, t / times[0])).collect();
        let merged = merge(&photos, &times).unwrap();
        let level = clip_level(&times);
        assert!((level - 0.98 * 16.0).abs() < 1e-4, "{level}");
        for (i, (&got, &want)) in merged.data.iter().zip(&radiance).enumerate() {
            if want < 0.98 * 16.0 {
                assert!((got - want).abs() < 1e-5 * want.max(1.0), "value {i}: {got} vs {want}");
                assert!(got < level, "value {i} below the shortest photo's clip is not a bound");
            } else {
                // 20 clipped even at 1/16: the shortest photo's bound, 16 × white.
                assert!((got - 16.0).abs() < 1e-4 && got >= level, "value {i}: {got}");
            }
        }
    }

    #[test]
    fn longer_exposures_weigh_more_and_bad_brackets_are_refused() {
        // Two unclipped readings of one radiance: 0.5 at t and 0.2 at t/2 (noisy: 0.4 expected);
        // the merged value weighs them 2:1 in the first photo's units, (0.5 + 0.2)/(1 + 0.5) · 1.
        let a = LinearImage { width: 1, height: 1, data: vec![0.5, 0.5, 0.5] };
        let b = LinearImage { width: 1, height: 1, data: vec![0.2, 0.2, 0.2] };
        let merged = merge(&[a.clone(), b.clone()], &[1.0, 0.5]).unwrap();
        assert!((merged.data[0] - 0.7 / 1.5).abs() < 1e-6, "{}", merged.data[0]);
        assert_eq!(merge(std::slice::from_ref(&a), &[1.0]), Err(BracketError::Count { photos: 1, exposures: 1 }));
        assert_eq!(merge(&[a.clone(), b.clone()], &[1.0]), Err(BracketError::Count { photos: 2, exposures: 1 }));
        assert_eq!(merge(&[a.clone(), b], &[1.0, 0.0]), Err(BracketError::BadExposure { value: 0.0 }));
        let wide = LinearImage::new(2, 1);
        assert!(matches!(merge(&[a, wide], &[1.0, 0.5]), Err(BracketError::Size { index: 1, .. })));
    }
}
