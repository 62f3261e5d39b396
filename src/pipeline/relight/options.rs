//! How one relight is carried out: the choices a call makes (the command line's flags, the
//! console's `eta`, the page's form), kept apart from the trained session they apply to
//! ([`crate::pipeline::relight::trained::Trained`]), so asking for another route copies a few words
//! rather than the priors.

use crate::pipeline::clip_eta::ClipEta;
use crate::pipeline::relight::clip_relight::ClipMode;
use crate::pipeline::relight::solve::EtaChoice;
use crate::pipeline::relight::sum_rule::SumChoice;
use crate::session::factors::FactorMeta;

/// The per-call choices of a relight; [`Default`] is what `relight` does without flags.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelightOptions {
    /// How η is chosen ([`EtaChoice`]).
    pub eta: EtaChoice,
    /// A second pass at this relative η after the first, for probe photos
    /// ([`crate::solver::map::MapOptions::second_pass`]).
    pub second_pass: Option<f64>,
    /// Whether a probe photo keeps `Σλ = 1` ([`crate::pipeline::relight::sum_rule`]).
    pub sum: SumChoice,
    /// How pixels that clipped in some captures are relit ([`ClipMode`]; `relight
    /// --no-clip-aware` is [`ClipMode::Off`]). Without a clip map every mode relights them
    /// through the factors.
    pub clip_mode: ClipMode,
    /// The η the clip-aware pass predicts clipped values at ([`ClipEta`]).
    pub clip_eta: ClipEta,
    /// Whether a probe photo's clipped cells are lower bounds of the light (censored,
    /// [`crate::solver::bounded`]) rather than values; `eval` turns it off to measure it.
    pub censor_probe: bool,
}

impl Default for RelightOptions {
    fn default() -> Self {
        RelightOptions {
            eta: EtaChoice::Session,
            second_pass: None,
            sum: SumChoice::default(),
            clip_mode: ClipMode::default(),
            clip_eta: ClipEta::default(),
            censor_probe: true,
        }
    }
}

impl RelightOptions {
    /// The relative η for the clip-aware pass's predictions on a session trained as `meta`
    /// says, `None` for λ's own.
    pub fn clip_eta_for(&self, meta: &FactorMeta) -> Option<f64> {
        self.clip_eta.resolve(meta.clip_eta)
    }
}
