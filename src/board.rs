//! Board profiles, `board/NAME.toml`: camera backend and settings, the sweep, the indicator,
//! storage and memory budget. Validated when loaded; every error names the key and the fix.

use crate::camera::sensor_profile::{ProfileError, SensorProfile};
use crate::camera::{CameraSettings, CameraSpec};
use crate::hw::{ButtonSpec, IndicatorSpec};
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSection {
    /// `libcamera[:ID]`, `v4l:/dev/videoN` or `replay:DIR`.
    pub backend: String,
    /// Sensor profile, relative to the board file's folder.
    #[serde(default)]
    pub sensor: Option<PathBuf>,
    pub width: u32,
    pub height: u32,
    pub exposure_us: f64,
    pub analogue_gain: f64,
    pub colour_gains: [f64; 2],
    /// Frames a capture may reject for a broken exposure lock before the sweep fails.
    #[serde(default = "default_max_rejected")]
    pub max_rejected: u32,
    #[serde(default = "default_frame_timeout_ms")]
    pub frame_timeout_ms: u64,
    /// Capture with a camera that has no exposure control (see
    /// [`CameraSettings::allow_unlocked`]).
    #[serde(default)]
    pub allow_unlocked_exposure: bool,
}

fn default_max_rejected() -> u32 {
    8
}
fn default_frame_timeout_ms() -> u64 {
    2000
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SweepMode {
    Continuous,
    Step,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSection {
    pub mode: SweepMode,
    /// Milliseconds between captures in continuous mode.
    #[serde(default = "default_interval")]
    pub interval_ms: u64,
    /// Captures in a full sweep.
    pub captures: usize,
}

fn default_interval() -> u64 {
    500
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StorageSection {
    /// Where sessions live.
    pub sessions: PathBuf,
    /// Bytes the training bands may use, in MiB.
    #[serde(default = "default_budget")]
    pub band_budget_mib: usize,
}

fn default_budget() -> usize {
    16
}

/// Where the console is: `stdin` (development) or a serial device (e.g. /dev/ttyGS0).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConsoleSection {
    pub device: String,
    #[serde(default = "default_baud")]
    pub baud: u32,
}

fn default_baud() -> u32 {
    115_200
}

/// The page on the box (`probelight serve`'s web server).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WebSection {
    /// ADDR:PORT to listen on; ADDR may be a network interface's name (`usb0`, the USB gadget
    /// link). Empty: no page.
    #[serde(default = "default_listen")]
    pub listen: Vec<String>,
    /// The token actions need; without one, a new token is made at each start and shown on
    /// the console.
    #[serde(default)]
    pub token: Option<String>,
}

fn default_listen() -> Vec<String> {
    vec!["127.0.0.1:8080".into(), "usb0:8080".into()]
}

impl Default for WebSection {
    fn default() -> Self {
        WebSection { listen: default_listen(), token: None }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Board {
    pub name: String,
    pub camera: CameraSection,
    pub sweep: SweepSection,
    pub indicator: IndicatorSpec,
    pub button: ButtonSpec,
    pub console: ConsoleSection,
    pub storage: StorageSection,
    #[serde(default)]
    pub web: WebSection,
}

#[derive(Debug, thiserror::Error)]
pub enum BoardError {
    #[error("board profile {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("board profile {path}: {source}")]
    Parse { path: PathBuf, source: toml::de::Error },
    #[error("board profile {path}: `{key}` {why}")]
    Invalid { path: PathBuf, key: &'static str, why: String },
    #[error(transparent)]
    Sensor(#[from] ProfileError),
}

impl Board {
    pub fn load(path: &Path) -> Result<Self, BoardError> {
        let text = std::fs::read_to_string(path).map_err(|source| BoardError::Io { path: path.to_owned(), source })?;
        let board: Board =
            toml::from_str(&text).map_err(|source| BoardError::Parse { path: path.to_owned(), source })?;
        board.validate(path)?;
        Ok(board)
    }

    fn validate(&self, path: &Path) -> Result<(), BoardError> {
        let invalid = |key, why: &str| Err(BoardError::Invalid { path: path.to_owned(), key, why: why.to_owned() });
        let c = &self.camera;
        if c.backend.parse::<CameraSpec>().is_err() {
            return invalid("camera.backend", "must be libcamera[:ID], v4l:/dev/videoN or replay:DIR");
        }
        if c.width == 0 || c.height == 0 || c.width > 16384 || c.height > 16384 {
            return invalid("camera.width/height", "must be between 1 and 16384");
        }
        if !(c.exposure_us.is_finite() && c.exposure_us > 0.0) {
            return invalid("camera.exposure_us", "must be a positive number of microseconds");
        }
        if !(c.analogue_gain.is_finite() && c.analogue_gain >= 1.0) {
            return invalid("camera.analogue_gain", "must be ≥ 1");
        }
        if c.colour_gains.iter().any(|g| !(g.is_finite() && *g > 0.0)) {
            return invalid("camera.colour_gains", "must be two positive numbers [red, blue]");
        }
        if self.sweep.captures < crate::solver::MIN_CAPTURES {
            return invalid("sweep.captures", "must be at least 3");
        }
        if self.sweep.mode == SweepMode::Continuous && self.sweep.interval_ms == 0 {
            return invalid("sweep.interval_ms", "must be positive in continuous mode");
        }
        if let ButtonSpec::Gpio { pin, debounce_ms, long_press_ms } = self.button {
            if pin > 27 {
                return invalid("button.pin", "must be a BCM GPIO number 0–27");
            }
            if debounce_ms == 0 || long_press_ms <= debounce_ms {
                return invalid("button.long_press_ms", "must exceed button.debounce_ms (> 0)");
            }
        }
        if let IndicatorSpec::Gpio { pin } = self.indicator {
            if pin > 27 {
                return invalid("indicator.pin", "must be a BCM GPIO number 0–27");
            }
        }
        if matches!(&self.button, ButtonSpec::Gpio { pin: b, .. } if matches!(self.indicator, IndicatorSpec::Gpio { pin: i } if i == *b))
        {
            return invalid("indicator.pin", "must differ from button.pin");
        }
        if self.console.device != "stdin" && !self.console.device.starts_with("/dev/") {
            return invalid("console.device", "must be `stdin` or a device path such as /dev/ttyGS0");
        }
        if let Some(t) = &self.web.token {
            let ok =
                (16..=128).contains(&t.len()) && t.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
            if !ok {
                return invalid("web.token", "must be 16 to 128 characters of letters, digits, `-` or `_`");
            }
        }
        if self.storage.band_budget_mib == 0 {
            return invalid("storage.band_budget_mib", "must be positive");
        }
        Ok(())
    }

    /// The camera backend; a relative replay folder is relative to the board file's folder.
    pub fn camera_spec(&self, board_path: &Path) -> Result<CameraSpec, crate::camera::CameraError> {
        let spec: CameraSpec = self.camera.backend.parse()?;
        Ok(match spec {
            CameraSpec::Replay { dir, looping } if dir.is_relative() => {
                CameraSpec::Replay { dir: board_path.parent().unwrap_or(Path::new(".")).join(dir), looping }
            }
            other => other,
        })
    }

    /// The locked camera settings.
    pub fn camera_settings(&self) -> CameraSettings {
        let c = &self.camera;
        CameraSettings {
            width: c.width,
            height: c.height,
            exposure_us: c.exposure_us,
            analogue_gain: c.analogue_gain,
            colour_gains: c.colour_gains,
            allow_unlocked: c.allow_unlocked_exposure,
        }
    }

    /// The sensor profile (generic if the board names none), relative to the board file.
    pub fn sensor_profile(&self, board_path: &Path) -> Result<SensorProfile, BoardError> {
        match &self.camera.sensor {
            None => Ok(SensorProfile::generic()),
            Some(p) => Ok(SensorProfile::load(&board_path.parent().unwrap_or(Path::new(".")).join(p))?),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("board").join(name)
    }

    #[test]
    fn shipped_profiles_load_with_their_sensors() {
        for name in ["rpi4.toml", "rpi5.toml", "zero2w.toml", "sim.toml"] {
            let path = shipped(name);
            let b = Board::load(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
            b.sensor_profile(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }

    #[test]
    fn errors_name_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let text = std::fs::read_to_string(shipped("sim.toml")).unwrap();
        let cases = [
            ("exposure_us = 10000.0", "exposure_us = -1.0", "camera.exposure_us"),
            ("captures = 120", "captures = 2", "sweep.captures"),
            ("backend = \"replay:", "backend = \"webcam:", "camera.backend"),
        ];
        for (from, to, key) in cases {
            assert!(text.contains(from), "sim.toml lacks `{from}`");
            let p = dir.path().join("b.toml");
            std::fs::write(&p, text.replacen(from, to, 1)).unwrap();
            let err = Board::load(&p).unwrap_err().to_string();
            assert!(err.contains(key), "{err}");
        }
        let p = dir.path().join("c.toml");
        std::fs::write(&p, text.replacen("[sweep]", "[sweep]\nspeed = 3", 1)).unwrap();
        let err = Board::load(&p).unwrap_err().to_string();
        assert!(err.contains("speed"), "{err}");
    }
}
