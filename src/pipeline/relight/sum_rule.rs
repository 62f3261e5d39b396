//! Whether a probe keeps the paper's `Σλ = 1` (eq. 17).
//!
//! `Σλ = 1` says the novel light has the captures' power: true of a probe taken in the same
//! sweep, false of a photo of the ball in another room or at another exposure, where it holds the
//! relit image near the captures' brightness whatever the probe says. Dropping it
//! ([`SumRule::Free`], [`crate::solver::map`]) makes the relight scale with the probe, and the
//! fitted `Σλ` is then the probe's power relative to the captures'.
//!
//! [`SumChoice::Auto`] solves with the sum free first and keeps that solve when the fitted `Σλ`
//! (the mean over the channels) lies more than [`TOLERANCE`] from 1; within it, the light has
//! about the captures' power, and the rule's information is worth more than the bias it brings,
//! so it solves again with `Σλ = 1`. On the synthetic scenes of docs/history.md the choice is
//! flat between 10 % and 35 %; a per-channel range rule (the probe's brightness and colour ratios
//! against the captured probes') missed half-power probes, whose brightness lies inside the
//! sweep's wide range, and lost 3.4 dB on a two-coloured light.

use crate::solver::map::SumRule;
use crate::solver::MapSolution;

/// How far the fitted `Σλ` must lie from 1 (as a share) before [`SumChoice::Auto`] keeps it.
pub const TOLERANCE: f64 = 0.25;

/// The sum rule a relight asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SumChoice {
    /// `Σλ` fitted when the fit puts it more than [`TOLERANCE`] from 1, `Σλ = 1` otherwise.
    #[default]
    Auto,
    /// Always `Σλ = 1` (the paper).
    One,
    /// Always fitted.
    Free,
}

impl std::fmt::Display for SumChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SumChoice::Auto => "auto",
            SumChoice::One => "one",
            SumChoice::Free => "free",
        })
    }
}

impl std::str::FromStr for SumChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(SumChoice::Auto),
            "one" | "1" => Ok(SumChoice::One),
            "free" => Ok(SumChoice::Free),
            _ => Err(format!("the sum rule is auto, one or free, got `{s}`")),
        }
    }
}

/// `Σλ` of a solve, averaged over the channels.
pub fn mean_sum(solutions: &[MapSolution]) -> f64 {
    crate::solver::map::mean_sum(solutions)
}

/// Whether [`SumChoice::Auto`] keeps a free solve whose mean `Σλ` is `fitted` (a NaN sum is
/// kept free: the constrained solve would not make it sound).
pub fn keeps_free(fitted: f64) -> bool {
    crate::solver::map::keeps_free(fitted, TOLERANCE)
}

/// Why the rule is what it is, for the user.
pub fn explain(choice: SumChoice, rule: SumRule, fitted: f64) -> String {
    match (choice, rule) {
        (SumChoice::One, _) => "Σλ = 1 (asked)".into(),
        (SumChoice::Free, _) => format!("Σλ fitted (asked): the probe has {fitted:.2}× the captures' power"),
        (SumChoice::Auto, SumRule::Free) => {
            format!(
                "Σλ fitted: the probe has {fitted:.2}× the captures' power, more than {:.0} % off",
                100.0 * TOLERANCE
            )
        }
        (SumChoice::Auto, SumRule::One) => {
            format!("Σλ = 1: the probe has {fitted:.2}× the captures' power, within {:.0} %", 100.0 * TOLERANCE)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tolerance_splits_the_fitted_sums() {
        for s in [1.0, 0.8, 1.2, 0.75, 1.25] {
            assert!(!keeps_free(s), "{s}");
        }
        for s in [0.7, 1.3, 0.5, 2.0, 0.0, -1.0, f64::NAN] {
            assert!(keeps_free(s), "{s}");
        }
        assert!(explain(SumChoice::Auto, SumRule::Free, 0.5).contains("0.50×"));
        assert!(explain(SumChoice::Auto, SumRule::One, 1.1).contains("within 25 %"));
    }

    #[test]
    fn choices_parse_and_print() {
        for s in ["auto", "one", "free"] {
            assert_eq!(s.parse::<SumChoice>().unwrap().to_string(), s);
        }
        assert!("none".parse::<SumChoice>().is_err());
    }
}
