//! Verifying the exposure lock frame by frame.
//!
//! Auto exposure and white balance are switched off when a sweep starts, but a sensor may still
//! deliver a frame taken before the settings applied, or drift. Every frame's reported exposure,
//! gain and colour gains are compared with the locked values (relative tolerance); a frame that
//! deviates is rejected and re-taken. A value the backend cannot report is not checked.

use super::{CameraSettings, FrameMeta};

/// The locked values and the tolerance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExposureLock {
    pub settings: CameraSettings,
    /// Largest accepted relative deviation (sensors round exposure to whole lines).
    pub tolerance: f64,
}

/// Why a frame was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("frame {sequence}: {what} is {got}, locked at {want}")]
pub struct Deviation {
    pub sequence: u64,
    pub what: &'static str,
    pub got: f64,
    pub want: f64,
}

impl ExposureLock {
    pub fn new(settings: CameraSettings) -> Self {
        ExposureLock { settings, tolerance: 0.02 }
    }

    /// Checks one frame's metadata.
    pub fn check(&self, meta: &FrameMeta) -> Result<(), Deviation> {
        let s = &self.settings;
        let mut pairs: Vec<(&'static str, Option<f64>, f64)> = vec![
            ("exposure (µs)", meta.exposure_us, s.exposure_us),
            ("analogue gain", meta.analogue_gain, s.analogue_gain),
        ];
        if let Some([r, b]) = meta.colour_gains {
            pairs.push(("red gain", Some(r), s.colour_gains[0]));
            pairs.push(("blue gain", Some(b), s.colour_gains[1]));
        }
        for (what, got, want) in pairs {
            if let Some(got) = got {
                if !got.is_finite() || (got - want).abs() > self.tolerance * want.abs().max(1e-12) {
                    return Err(Deviation { sequence: meta.sequence, what, got, want });
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lock() -> ExposureLock {
        ExposureLock::new(CameraSettings {
            width: 8,
            height: 8,
            exposure_us: 10_000.0,
            analogue_gain: 2.0,
            colour_gains: [1.8, 1.4],
            allow_unlocked: false,
        })
    }

    #[test]
    fn matching_and_unknown_values_pass_deviations_fail() {
        let l = lock();
        let ok = FrameMeta {
            sequence: 1,
            exposure_us: Some(10_050.0),
            analogue_gain: Some(2.0),
            colour_gains: Some([1.8, 1.4]),
            ..FrameMeta::default()
        };
        assert_eq!(l.check(&ok), Ok(()));
        assert_eq!(l.check(&FrameMeta::default()), Ok(()));
        let bright = FrameMeta { exposure_us: Some(12_000.0), ..ok.clone() };
        assert_eq!(l.check(&bright).unwrap_err().what, "exposure (µs)");
        let awb = FrameMeta { colour_gains: Some([1.8, 1.9]), ..ok.clone() };
        assert_eq!(l.check(&awb).unwrap_err().what, "blue gain");
        let nan = FrameMeta { analogue_gain: Some(f64::NAN), ..ok };
        assert!(l.check(&nan).is_err());
    }
}
