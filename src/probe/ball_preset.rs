//! The balls a probe calibration starts from ([`super::calibrate`]): snooker, gray, chrome, or
//! `auto` (try the glossy and the mirror start, keep the better fit).

use serde::{Deserialize, Serialize};

/// The index whose dielectric Fresnel curve stands for a metal's (flat: 0.85 at normal incidence).
pub(super) const METAL_IOR: f64 = 25.0;

/// Where the fit starts, and what it prefers when the data cannot tell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BallPreset {
    /// A black snooker ball: 2 % diffuse, varnish of index 1.5, glossy.
    Snooker,
    /// A matte gray sphere.
    Gray,
    /// A chrome (mirror) ball.
    Chrome,
    /// Try each and keep the one that explains the captures best.
    Auto,
}

impl std::str::FromStr for BallPreset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "snooker" | "black" => Ok(BallPreset::Snooker),
            "gray" | "grey" | "matte" => Ok(BallPreset::Gray),
            "chrome" | "mirror" => Ok(BallPreset::Chrome),
            "auto" => Ok(BallPreset::Auto),
            _ => Err(format!("unknown ball `{s}`: choose snooker, gray, chrome or auto")),
        }
    }
}

impl std::fmt::Display for BallPreset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            BallPreset::Snooker => "snooker",
            BallPreset::Gray => "gray",
            BallPreset::Chrome => "chrome",
            BallPreset::Auto => "auto",
        })
    }
}

/// A starting material: diffuse relative to the lobe weight, lobe weight, exponent, index.
#[derive(Debug, Clone, Copy)]
pub(super) struct Start {
    pub(super) preset: BallPreset,
    pub(super) diffuse: f64,
    pub(super) spec: f64,
    pub(super) exponent: f64,
    /// The Fresnel index, kept: 1.5 for varnish and plastic, a flat (metal-like) curve for chrome.
    pub(super) ior: f64,
}

impl BallPreset {
    pub(super) fn starts(self) -> Vec<Start> {
        let one = |preset| match preset {
            BallPreset::Snooker => Start { preset, diffuse: 0.02, spec: 1.0, exponent: 400.0, ior: 1.5 },
            BallPreset::Gray => Start { preset, diffuse: 0.5, spec: 0.02, exponent: 10.0, ior: 1.5 },
            _ => Start { preset: BallPreset::Chrome, diffuse: 0.0, spec: 1.0, exponent: 2000.0, ior: METAL_IOR },
        };
        match self {
            BallPreset::Auto => vec![one(BallPreset::Snooker), one(BallPreset::Chrome)],
            p => vec![one(p)],
        }
    }
}
