//! Sensor constants as data (`board/sensors/NAME.toml`), not code: black and white level, bit
//! depth, CFA pattern, and an optional camera-to-linear-sRGB colour matrix.

use std::path::{Path, PathBuf};

/// Bayer pattern of the top-left 2 × 2 cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum Cfa {
    Rggb,
    Bggr,
    Grbg,
    Gbrg,
}

impl Cfa {
    /// Colour (0 R, 1 G, 2 B) at (x, y).
    pub fn colour_at(self, x: u32, y: u32) -> usize {
        let (ox, oy) = ((x & 1) as usize, (y & 1) as usize);
        let cell = match self {
            Cfa::Rggb => [[0, 1], [1, 2]],
            Cfa::Bggr => [[2, 1], [1, 0]],
            Cfa::Grbg => [[1, 0], [2, 1]],
            Cfa::Gbrg => [[1, 2], [0, 1]],
        };
        cell[oy][ox]
    }
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorProfile {
    pub name: String,
    pub bits: u32,
    pub black_level: f64,
    pub white_level: f64,
    pub cfa: Cfa,
    /// Row-major 3 × 3 camera RGB → linear sRGB; identity when absent.
    #[serde(default)]
    pub colour_matrix: Option<[[f64; 3]; 3]>,
}

#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {source}")]
    Parse { path: PathBuf, source: toml::de::Error },
    #[error("{path}: {key} {why}")]
    Invalid { path: PathBuf, key: &'static str, why: String },
}

impl SensorProfile {
    /// A generic 10-bit RGGB sensor (used when a board names none).
    pub fn generic() -> Self {
        SensorProfile {
            name: "generic".into(),
            bits: 10,
            black_level: 64.0,
            white_level: 1023.0,
            cfa: Cfa::Rggb,
            colour_matrix: None,
        }
    }

    pub fn load(path: &Path) -> Result<Self, ProfileError> {
        let text =
            std::fs::read_to_string(path).map_err(|source| ProfileError::Io { path: path.to_owned(), source })?;
        let p: SensorProfile =
            toml::from_str(&text).map_err(|source| ProfileError::Parse { path: path.to_owned(), source })?;
        let invalid = |key, why: String| ProfileError::Invalid { path: path.to_owned(), key, why };
        if !(1..=16).contains(&p.bits) {
            return Err(invalid("bits", format!("must be 1..16, got {}", p.bits)));
        }
        let max = f64::from((1u32 << p.bits) - 1);
        if !(0.0..max).contains(&p.black_level) {
            return Err(invalid("black_level", format!("must lie in [0, {max}), got {}", p.black_level)));
        }
        if !(p.white_level > p.black_level && p.white_level <= max) {
            return Err(invalid("white_level", format!("must lie in (black_level, {max}], got {}", p.white_level)));
        }
        Ok(p)
    }

    /// Linear value relative to white of a raw code.
    pub fn normalise(&self, code: f64) -> f32 {
        ((code - self.black_level) / (self.white_level - self.black_level)).clamp(0.0, 1.0) as f32
    }
}
