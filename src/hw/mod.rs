//! The button and the light indicator: one trait per role, backends chosen in one place
//! ([`open_indicator`], [`open_button`]). The sim backends are always built and record what they
//! were told, so tests assert the sequence; GPIO (`rppal`) and serial backends arrive with the
//! appliance (see the board profiles).

pub mod sim;

use std::time::Duration;

/// What the person holding the light is told.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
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
    /// Nothing to do.
    Idle,
}

#[derive(Debug, thiserror::Error)]
pub enum HwError {
    #[error("indicator {name}: {why}")]
    Indicator { name: String, why: String },
    #[error("button {name}: {why}")]
    Button { name: String, why: String },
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
}

/// Opens an indicator: the one place that chooses indicator backends.
pub fn open_indicator(spec: &IndicatorSpec) -> Result<Box<dyn Indicator>, HwError> {
    match spec {
        IndicatorSpec::Sim => Ok(Box::new(sim::SimIndicator::default())),
    }
}
