//! Software twins of the button and the indicator.

use super::{Button, HwError, Indicator, Press, Signal};
use std::collections::VecDeque;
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
        self.log.lock().map_err(|_| HwError::Indicator { name: "sim".into(), why: "record poisoned".into() })?.push(s);
        tracing::debug!(?s, "indicator");
        Ok(())
    }
}

/// Plays scripted presses; clones share the script.
#[derive(Debug, Clone, Default)]
pub struct SimButton {
    pub presses: Arc<Mutex<VecDeque<Press>>>,
}

impl SimButton {
    pub fn press(&self, p: Press) {
        if let Ok(mut q) = self.presses.lock() {
            q.push_back(p);
        }
    }
}

impl Button for SimButton {
    fn poll(&mut self, _wait: Duration) -> Result<Option<Press>, HwError> {
        Ok(self.presses.lock().ok().and_then(|mut q| q.pop_front()))
    }
}
