//! The relighting pipeline over a session store ([`crate::session`]): no devices, no store format.
//!
//! [`import`] fills a session from a folder of photographs; [`train`] calibrates the ball
//! ([`calib`], checked by [`typed_light`]), learns the probe prior, chooses the rank and η
//! ([`fold_eta`] for the two-fold η along relight's route, [`clip_eta`] for the clipped values')
//! and writes the factors; [`relight`] makes a novel probe, solves it on the loaded session and
//! streams the relit image (its parts are its own submodules); [`preview`] keeps the page's small
//! factors; [`eval`] (with [`known_lights`]) scores it against ground truth and known light
//! directions; [`dome`] and [`rti`] export for RTI tools. Every pass over the stored frames is a
//! [`frames::Pass`]; the target Grams that train and eval share are [`grams`].

pub mod calib;
pub mod clip_eta;
pub mod dome;
pub mod eval;
pub mod fold_eta;
pub mod frames;
pub mod grams;
pub mod import;
pub mod known_lights;
pub mod preview;
pub mod relight;
pub mod rti;
pub mod train;
pub mod typed_light;
pub mod typed_route;
