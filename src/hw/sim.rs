//! Software twins of the button and the indicator.

use super::{Button, HwError, Indicator, Press, Signal};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Records every signal; clones share the record.
#[derive(Debug, Clone, Default)]
pub struct SimIndicator {
    pub log: Arc<Mutex<Vec<Signal>>>,
}

impl SimIndicator {
    pub fn signals(&self) -> Vec<Signal> {
        self.log.lock().map(|l| l.clone()).unwrap_or_default()
    }
}

impl Indicator for SimIndicator {
    fn signal(&mut self, s: Signal) -> Result<(), HwError> {
        self.log
            .lock()
            .map_err(|_| HwError::Indicator { name: "sim".into(), source: "record poisoned".into() })?
            .push(s);
        tracing::debug!(?s, "indicator");
        Ok(())
    }
}

/// The sim button of a running appliance: SIGUSR1 is a short press, SIGUSR2 a long one.
pub struct SignalButton {
    short: Arc<std::sync::atomic::AtomicUsize>,
    long: Arc<std::sync::atomic::AtomicUsize>,
}

impl SignalButton {
    pub fn install() -> Result<Self, HwError> {
        let short = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let long = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let err = |e: std::io::Error| HwError::Button { name: "sim".into(), source: e.into() };
        signal_hook::flag::register_usize(signal_hook::consts::SIGUSR1, short.clone(), 1).map_err(err)?;
        signal_hook::flag::register_usize(signal_hook::consts::SIGUSR2, long.clone(), 1).map_err(err)?;
        Ok(SignalButton { short, long })
    }
}

impl Button for SignalButton {
    fn poll(&mut self, _wait: Duration) -> Result<Option<Press>, HwError> {
        use std::sync::atomic::Ordering;
        if self.long.swap(0, Ordering::SeqCst) > 0 {
            return Ok(Some(Press::Long));
        }
        if self.short.swap(0, Ordering::SeqCst) > 0 {
            return Ok(Some(Press::Short));
        }
        Ok(None)
    }
}
