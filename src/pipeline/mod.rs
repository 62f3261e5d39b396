//! The relighting pipeline over a session store ([`crate::session`]): no devices, no store format.
//!
//! [`import`] fills a session from a folder of photographs; [`train`] calibrates the ball
//! ([`calib`], checked by [`typed_light`]), learns the probe prior, chooses the rank and η
//! ([`fold_eta`] for the two-fold η along relight's route, [`clip_eta`] for the clipped values')
//! and writes the factors; [`relight`] makes a novel probe ([`synthetic`] for lights and maps),
//! solves it ([`solve`], [`sum_rule`]) on the loaded session ([`trained`]) and streams the relit
//! image, the clipped pixels relit without the captures that clipped there ([`clip_relight`]),
//! with what it warns of ([`warnings`]); [`preview`] keeps the page's small factors; [`eval`] and
//! [`known_lights`] score it against ground truth and known light directions; [`dome`] and
//! [`rti`] export for RTI tools.

pub mod calib;
pub mod clip_eta;
pub mod clip_relight;
pub mod dome;
pub mod eval;
pub mod fold_eta;
pub mod import;
pub mod known_lights;
pub mod preview;
pub mod relight;
pub mod rti;
pub mod solve;
pub mod sum_rule;
pub mod synthetic;
pub mod train;
pub mod trained;
pub mod typed_light;
pub mod warnings;
