//! The button and the light indicator: one trait per role, backends chosen in one place
//! ([`open_indicator`], [`open_button`]). The sim backends are always built: the sim indicator
//! records what it was told so tests assert the sequence, the sim button takes presses as
//! signals (SIGUSR1 short, SIGUSR2 long). GPIO goes through `rppal` (feature `gpio`); the serial
//! indicator writes configured lines to a port (e.g. a microcontroller in the hand-held light).
//! Pins and ports come from the board profile, never from literals in code.

#[cfg(feature = "gpio")]
mod gpio;
pub mod serial;
pub mod sim;

use std::collections::BTreeMap;
use std::path::PathBuf;

use std::time::Duration;

/// What the person holding the light is told.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Signal {
    /// A capture is being taken: keep the light where it is.
    HoldStill,
    /// The capture is stored: move the light to the next patch.
    MoveOn,
    /// The sweep is paused.
    Paused,
    /// The sweep finished.
    Done,
    /// Something went wrong; see status.
    Error,
    /// A new session could not find the ball in the camera's view: put it in view and press
    /// again.
    NoBall,
    /// Nothing to do.
    Idle,
}

/// The cause under a hardware error: the backend's own error, or a message where it has none.
pub type BoxError = Box<dyn std::error::Error + Send + Sync>;

#[derive(Debug, thiserror::Error)]
pub enum HwError {
    #[error("indicator {name}: {source}")]
    Indicator { name: String, source: BoxError },
    #[error("button {name}: {source}")]
    Button { name: String, source: BoxError },
    #[error("the {backend} backend is not built in; rebuild with `--features {feature}`")]
    NotBuilt { backend: &'static str, feature: &'static str },
}

/// The hand-held light's indicator.
pub trait Indicator: Send {
    fn signal(&mut self, s: Signal) -> Result<(), HwError>;
}

/// A press of the button, classified after debouncing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Press {
    Short,
    Long,
}

/// The capture button.
pub trait Button: Send {
    /// A completed press, if one happened since the last poll.
    fn poll(&mut self, wait: Duration) -> Result<Option<Press>, HwError>;
}

/// Which indicator backend, from the board profile.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "backend", rename_all = "kebab-case", deny_unknown_fields)]
pub enum IndicatorSpec {
    Sim,
    /// An LED on a GPIO pin (BCM numbering): steady for hold-still, blinking patterns otherwise.
    Gpio {
        pin: u8,
    },
    /// Lines written to a serial port, one per signal (e.g. `hold-still = "H"`).
    Serial {
        device: PathBuf,
        baud: u32,
        lines: BTreeMap<Signal, String>,
    },
}

/// Which button backend, from the board profile.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "backend", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ButtonSpec {
    /// Presses arrive as signals: SIGUSR1 short, SIGUSR2 long.
    Sim,
    /// A push button to ground on a GPIO pin (BCM), with the internal pull-up.
    Gpio { pin: u8, debounce_ms: u64, long_press_ms: u64 },
}

/// Opens an indicator: the one place that chooses indicator backends.
pub fn open_indicator(spec: &IndicatorSpec) -> Result<Box<dyn Indicator>, HwError> {
    match spec {
        IndicatorSpec::Sim => Ok(Box::new(sim::SimIndicator::default())),
        IndicatorSpec::Serial { device, baud, lines } => {
            Ok(Box::new(serial::SerialIndicator::open(device, *baud, lines.clone())?))
        }
        #[cfg(feature = "gpio")]
        IndicatorSpec::Gpio { pin } => Ok(Box::new(gpio::GpioIndicator::open(*pin)?)),
        #[cfg(not(feature = "gpio"))]
        IndicatorSpec::Gpio { .. } => Err(HwError::NotBuilt { backend: "gpio", feature: "gpio" }),
    }
}

/// Opens a button: the one place that chooses button backends.
pub fn open_button(spec: &ButtonSpec) -> Result<Box<dyn Button>, HwError> {
    match spec {
        ButtonSpec::Sim => Ok(Box::new(sim::SignalButton::install()?)),
        #[cfg(feature = "gpio")]
        ButtonSpec::Gpio { pin, debounce_ms, long_press_ms } => Ok(Box::new(gpio::GpioButton::open(
            *pin,
            Duration::from_millis(*debounce_ms),
            Duration::from_millis(*long_press_ms),
        )?)),
        #[cfg(not(feature = "gpio"))]
        ButtonSpec::Gpio { .. } => Err(HwError::NotBuilt { backend: "gpio", feature: "gpio" }),
    }
}
