//! The η of the clip-aware pass's predictions, chosen at train time from the clip map by
//! censored leave-group-out ([`crate::solver::censored`]), and how `relight` picks it.

use crate::session::clip_map::{ClipMeta, ClipReader};
use crate::session::SessionError;
use crate::solver::censored::{self, CensoredSample, ShortfallPoint};
use crate::solver::factors::CHANNELS;
use crate::solver::ChannelPrior;
use std::path::Path;

/// Clip-map pixels the criterion reads at most, evenly spaced over the map: between 800 and 4000
/// pixels the curve's minimum moved by at most half a decade on the three synthetic scenes.
pub const SAMPLE_PIXELS: u64 = 2000;

/// The criterion's curve over [`censored::clip_grid`] and its choice, from the clip map in
/// `factors_dir`. `None` when no pixel clipped.
pub fn choose(
    factors_dir: &Path,
    meta: ClipMeta,
    priors: &[ChannelPrior],
) -> Result<Option<(ShortfallPoint, Vec<ShortfallPoint>)>, SessionError> {
    if meta.pixels == 0 {
        return Ok(None);
    }
    let n = priors[0].n;
    let stride = meta.pixels.div_ceil(SAMPLE_PIXELS);
    let mut reader = ClipReader::open(factors_dir, meta, n)?;
    let mut samples = Vec::new();
    let mut index = 0u64;
    reader.until(u32::MAX, |e| {
        if index.is_multiple_of(stride) {
            for c in 0..CHANNELS {
                let excluded: Vec<u16> = e.clipped_in(c).collect();
                if !excluded.is_empty() {
                    samples.push(CensoredSample {
                        channel: c,
                        excluded,
                        values: e.values[c * n..(c + 1) * n].to_vec(),
                    });
                }
            }
        }
        index += 1;
    })?;
    reader.finish()?;
    let curve = censored::shortfall_curve(priors, &samples, &censored::clip_grid());
    Ok(censored::choose(&curve).map(|best| (best, curve)))
}

/// Which η the clip-aware pass predicts clipped values at (`relight --clip-eta`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum ClipEta {
    /// The one training chose ([`choose`]); λ's η for sessions trained before it.
    #[default]
    Session,
    /// λ's own η (the pass before the choice existed).
    Same,
    /// This η, relative to σ₁².
    Given(f64),
}

impl ClipEta {
    /// The relative η for the pass, or `None` for λ's own.
    pub fn resolve(self, recorded: Option<f64>) -> Option<f64> {
        match self {
            ClipEta::Session => recorded,
            ClipEta::Same => None,
            ClipEta::Given(v) => Some(v),
        }
    }
}

impl std::str::FromStr for ClipEta {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "session" => Ok(ClipEta::Session),
            "same" => Ok(ClipEta::Same),
            other => match other.parse::<f64>() {
                Ok(v) if v.is_finite() && v > 0.0 => Ok(ClipEta::Given(v)),
                _ => Err(format!("the clip η is `session`, `same` or a number > 0 (relative to σ₁²), got `{other}`")),
            },
        }
    }
}

impl std::fmt::Display for ClipEta {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ClipEta::Session => f.write_str("session"),
            ClipEta::Same => f.write_str("same"),
            ClipEta::Given(v) => write!(f, "{v:e}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_option_parses_and_resolves() {
        assert_eq!("session".parse::<ClipEta>(), Ok(ClipEta::Session));
        assert_eq!("same".parse::<ClipEta>(), Ok(ClipEta::Same));
        assert_eq!("1e-5".parse::<ClipEta>(), Ok(ClipEta::Given(1e-5)));
        for bad in ["0", "-1", "NaN", "inf", "auto", ""] {
            assert!(bad.parse::<ClipEta>().is_err(), "{bad}");
        }
        assert_eq!(ClipEta::Session.resolve(Some(3e-5)), Some(3e-5));
        assert_eq!(ClipEta::Session.resolve(None), None);
        assert_eq!(ClipEta::Same.resolve(Some(3e-5)), None);
        assert_eq!(ClipEta::Given(1e-4).resolve(Some(3e-5)), Some(1e-4));
        assert_eq!(ClipEta::Given(1e-4).to_string().parse::<ClipEta>(), Ok(ClipEta::Given(1e-4)));
    }
}
