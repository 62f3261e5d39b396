//! The ground truth a synthetic recording carries (`truth/lights.json`): what `eval` scores
//! against. `probelight synth` writes it; a camera's recording never has one.

use serde::{Deserialize, Serialize};

/// One novel light of the ground truth, an entry of `truth/lights.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TruthLight {
    pub name: String,
    /// The frame as the camera sees it (noise, clipping): use with `--probe-photo`.
    pub frame: String,
    /// Noise-free linear target region at the capture exposure (EXR).
    pub target: String,
    /// Noise-free probe grid (64 × 64, 16-bit PNG, linear): use with `--probe-image`.
    pub probe: String,
    /// For environment maps: the embedded map's name and the gain applied (novel lights are
    /// scaled so the ball receives the median power the sweep's lights brought it).
    #[serde(default)]
    pub envmap: Option<(String, f64)>,
    /// For distant lights: what `relight --light` is given for it.
    #[serde(default)]
    pub light: Option<LightSpec>,
    /// Where the frame's probe clipped, the same frame at shorter exposures: a bracket for
    /// `relight --probe-photo FRAME,A,B --exposures 1,TA,TB` (times relative to the frame's).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub brackets: Vec<BracketFrame>,
}

/// One shorter exposure of a ground-truth frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BracketFrame {
    pub frame: String,
    /// The exposure time relative to the frame's.
    pub exposure: f64,
}

/// A distant light as `relight --light X,Y,Z:SPREAD` gives it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LightSpec {
    pub direction: [f64; 3],
    /// Angular radius in degrees (0: as small as the direction set resolves).
    pub spread_deg: f64,
}
