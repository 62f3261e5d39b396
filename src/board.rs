//! Board profiles, `board/NAME.toml`: camera backend and settings, the sweep, the indicator,
//! storage and memory budget. Validated when loaded; every error names the key and the fix. A
//! board file may instead name a shipped profile, or `auto` for the Raspberry Pi it runs on,
//! with overrides ([`select`]).

pub mod devices;
pub mod select;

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
    /// The folder relative paths in the profile (sensor, replay recording) are relative to:
    /// the profile's own, also when a selector file named it.
    #[serde(skip)]
    pub dir: PathBuf,
    /// How a selector file chose this profile (`board auto: Raspberry Pi 5 … → rpi5 (…)`).
    #[serde(skip)]
    pub chosen: Option<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum BoardError {
    #[error("board profile {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("board profile {path}: {source}")]
    Parse { path: PathBuf, source: toml::de::Error },
    #[error("board profile {path}: `{key}` {why}")]
    Invalid { path: PathBuf, key: &'static str, why: &'static str },
    #[error("board file {path}: {source}")]
    Select { path: PathBuf, source: select::SelectError },
    #[error(transparent)]
    Sensor(#[from] ProfileError),
}

impl Board {
    /// Loads a profile, or the shipped profile a selector file names (`board = "auto"` reads
    /// the machine's model from [`select::MODEL_PATH`]).
    pub fn load(path: &Path) -> Result<Self, BoardError> {
        Self::load_with_model(path, || std::fs::read_to_string(select::MODEL_PATH))
    }

    /// [`Board::load`] with the device-tree model read by `model`.
    pub fn load_with_model(path: &Path, model: impl FnOnce() -> std::io::Result<String>) -> Result<Self, BoardError> {
        let mut table = read_table(path)?;
        let folder = path.parent().unwrap_or(Path::new(".")).to_owned();
        let (profile_path, chosen) = match table.remove("board") {
            None => (path.to_owned(), None),
            Some(name) => {
                let select_err = |source| BoardError::Select { path: path.to_owned(), source };
                let name = name
                    .as_str()
                    .map(str::to_owned)
                    .ok_or_else(|| select_err(select::SelectError::BadName { name: name.to_string() }))?;
                let profiles = match table.remove("profiles") {
                    Some(p) => folder.join(p.as_str().unwrap_or_default()),
                    None => folder.clone(),
                };
                let choice = select::choose(&name, &profiles, model).map_err(select_err)?;
                let mut base = read_table(&choice.path)?;
                select::overlay(&mut base, table);
                table = base;
                (choice.path, Some(choice.how))
            }
        };
        let mut board: Board =
            toml::Table::try_into(table).map_err(|source| BoardError::Parse { path: profile_path.clone(), source })?;
        board.dir = profile_path.parent().unwrap_or(Path::new(".")).to_owned();
        board.chosen = chosen;
        board.validate(path)?;
        Ok(board)
    }

    fn validate(&self, path: &Path) -> Result<(), BoardError> {
        let invalid = |key, why| Err(BoardError::Invalid { path: path.to_owned(), key, why });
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

    /// The camera backend; a relative replay folder is relative to the profile's folder.
    pub fn camera_spec(&self) -> Result<CameraSpec, crate::camera::CameraError> {
        let spec: CameraSpec = self.camera.backend.parse()?;
        Ok(match spec {
            CameraSpec::Replay { dir, looping } if dir.is_relative() => {
                CameraSpec::Replay { dir: self.dir.join(dir), looping }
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

    /// The sensor profile (generic if the board names none), relative to the profile's folder.
    pub fn sensor_profile(&self) -> Result<SensorProfile, BoardError> {
        match &self.camera.sensor {
            None => Ok(SensorProfile::generic()),
            Some(p) => Ok(SensorProfile::load(&self.dir.join(p))?),
        }
    }
}

fn read_table(path: &Path) -> Result<toml::Table, BoardError> {
    let text = std::fs::read_to_string(path).map_err(|source| BoardError::Io { path: path.to_owned(), source })?;
    toml::from_str(&text).map_err(|source| BoardError::Parse { path: path.to_owned(), source })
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
            b.sensor_profile().unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }

    /// The package's `/etc/probelight/board.toml`: `auto` picks the Pi's profile from the
    /// device tree, and the file's own keys replace the profile's.
    #[test]
    fn a_selector_file_loads_the_named_profile_with_its_overrides() {
        let dir = tempfile::tempdir().unwrap();
        let sel = dir.path().join("board.toml");
        let profiles = shipped("rpi5.toml").parent().unwrap().to_owned();
        let text = format!("board = \"auto\"\nprofiles = {:?}\n[button]\npin = 27\n", profiles.display().to_string());
        std::fs::write(&sel, text).unwrap();
        let b = Board::load_with_model(&sel, || Ok("Raspberry Pi 5 Model B Rev 1.0\0".into())).unwrap();
        assert_eq!(b.name, "rpi5");
        assert!(matches!(b.button, ButtonSpec::Gpio { pin: 27, debounce_ms: 30, .. }), "{:?}", b.button);
        assert_eq!(b.sensor_profile().unwrap().name, "imx477", "the sensor is the profile's, beside it");
        assert!(b.chosen.as_deref().is_some_and(|c| c.contains("rpi5")), "{:?}", b.chosen);
        let b = Board::load_with_model(&sel, || Ok("Raspberry Pi 4 Model B Rev 1.4".into())).unwrap();
        assert_eq!(b.name, "rpi4");
        let err = Board::load_with_model(&sel, || Err(std::io::ErrorKind::NotFound.into())).unwrap_err().to_string();
        assert!(err.contains("not a Raspberry Pi") && err.contains(&sel.display().to_string()), "{err}");
        // A key the profile does not have is refused by name, as in a whole profile.
        std::fs::write(
            &sel,
            format!("board = \"rpi4\"\nprofiles = {:?}\n[button]\nspeed = 3\n", profiles.display().to_string()),
        )
        .unwrap();
        let err = Board::load(&sel).unwrap_err().to_string();
        assert!(err.contains("speed"), "{err}");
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
