//! The session's calibrated probe, `calibration.json`: the ball's outline refined from the frames,
//! the camera's focal length if known, and the ball's material and per-capture lights (see
//! [`crate::probe::calibrate`]). `train` writes it first; `probelight calibrate` re-runs it.

use super::typed_light;
use super::typed_route::TypedRoute;
use crate::probe;
use crate::probe::calibrate::{self, CalibError, CalibOptions, Calibration};
use crate::probe::geometry::{BallView, CameraModel, Circle, Cone};
use crate::probe::outline::{sphere_of, Outline, Window};
use crate::session::{atomic, Session, SessionError};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Instant;

pub const FILE: &str = "calibration.json";
/// Below this RMS misfit of a typed light ([`SessionCalibration::exposure`]) its measured gain
/// sets the exposure of typed lights.
pub const EXPOSURE_MISFIT: f64 = 0.1;
/// Frames the outline is refined from (spread over the sweep).
const OUTLINE_FRAMES: usize = 48;

#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error("calibrating the probe of {path}: {source}")]
    Fit { path: PathBuf, source: CalibError },
}

/// What `calibration.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionCalibration {
    /// The ball's outline in frame pixels; `None` for probes shot in separate pictures.
    pub circle: Option<Circle>,
    /// RMS distance of the outline's edge points from the circle, pixels.
    pub outline_rms_px: Option<f64>,
    /// The sphere through the outline's edge rays (with a known focal length).
    #[serde(default)]
    pub cone: Option<Cone>,
    /// The box the session was captured with, for comparison.
    pub captured_box: Option<crate::base::Rect>,
    pub focal_px: Option<f64>,
    pub ball: Calibration,
    /// `δ²`, how far the probe of a typed light lies from the captured one ([`typed_light`]).
    #[serde(default)]
    pub typed_light_misfit: Option<f64>,
    /// The exposure of a typed light relative to the captures ([`typed_light::TypedLightCheck`]).
    #[serde(default)]
    pub typed_light_gain: Option<f64>,
    /// The ball learnt from the captures ([`crate::probe::learnt`]), fitted by `train`.
    #[serde(default)]
    pub learnt: Option<crate::probe::learnt::LearntBall>,
    /// The route typed lights take and its η, as `train`'s leave-one-out chose
    /// ([`super::typed_route`]); `None`: the model ball.
    #[serde(default)]
    pub typed_route: Option<super::typed_route::RouteChoice>,
    pub seconds: f64,
}

impl SessionCalibration {
    /// The relative error `δ²` of a synthetic probe: a typed light's misfit if measured, else the
    /// calibration's own (which its per-capture lights fit, so smaller).
    pub fn probe_misfit(&self) -> f64 {
        self.typed_light_misfit.unwrap_or_else(|| self.ball.model_misfit())
    }

    /// The power a unit typed light (`--light`) is rendered at, relative to the fitted lights'
    /// median: the measured exposure gain ([`typed_light::TypedLightCheck::gain`]) where a
    /// capture's reduced light renders its probe's shape closely (`δ <` [`EXPOSURE_MISFIT`]),
    /// else 1. A glossy ball shows each light's own shape, which a disc does not have, so its gain
    /// measures the shapes' overlap more than the exposure; its fitted powers need no correction
    /// (the highlight pins each light down), unlike a matte ball's. Maps are broad, like the
    /// fitted lights whose power they are scaled to, and are not corrected (on the synthetic
    /// gray ball the correction cost a map 1.6 dB and gained a typed light 2.4 dB).
    pub fn exposure(&self) -> f64 {
        match (self.typed_light_gain, self.typed_light_misfit) {
            (Some(g), Some(d2)) if d2.sqrt() < EXPOSURE_MISFIT && g.is_finite() && g > 0.0 => g,
            _ => 1.0,
        }
    }

    /// The route a typed light takes ([`super::typed_route`]): the model ball unless `train`
    /// chose another (and, for the learnt ball, fitted it).
    pub fn route(&self) -> TypedRoute {
        match &self.typed_route {
            Some(c) if c.route == TypedRoute::Learnt && self.learnt.is_none() => TypedRoute::Model,
            Some(c) => c.route,
            None => TypedRoute::Model,
        }
    }

    /// The η `train` chose for typed lights off the model ball; `None` on the model ball (which
    /// keeps the session's rendered-probe η).
    pub fn route_eta(&self) -> Option<f64> {
        self.typed_route.as_ref().filter(|_| self.route() != TypedRoute::Model).map(|c| c.eta)
    }

    /// How the camera sees the ball.
    pub fn view(&self, session: &Session) -> BallView {
        view_of(session, self.circle.as_ref(), self.focal_px, self.cone.as_ref())
    }
}

fn camera_of(session: &Session, focal_px: Option<f64>) -> CameraModel {
    CameraModel { width: session.manifest.width, height: session.manifest.height, focal_px }
}

/// The ball as its outline (and cone) says, sampled through the session's probe crop.
fn view_of(session: &Session, circle: Option<&Circle>, focal_px: Option<f64>, cone: Option<&Cone>) -> BallView {
    let camera = camera_of(session, focal_px);
    match (circle, session.manifest.probe_box) {
        (Some(outline), Some(bx)) => BallView::with_outline(&Circle::inscribed(bx), &camera, outline, cone),
        _ => BallView::orthographic(),
    }
}

pub fn load(session: &Session) -> Result<Option<SessionCalibration>, SessionError> {
    let path = session.dir.join(FILE);
    if !path.exists() {
        return Ok(None);
    }
    let bytes = std::fs::read(&path).map_err(|e| SessionError::io(&path, e))?;
    serde_json::from_slice(&bytes).map(Some).map_err(|source| SessionError::BadManifest {
        path,
        why: crate::session::BadFile::JsonFix { source, fix: "run `probelight calibrate` again" },
    })
}

pub(crate) fn save(session: &Session, cal: &SessionCalibration) -> Result<(), SessionError> {
    let path = session.dir.join(FILE);
    let bytes = serde_json::to_vec_pretty(cal).expect("calibration serialises");
    atomic::write_bytes(&path, &bytes).map_err(|e| SessionError::io(&path, e))
}

/// The ball's outline refined from up to `OUTLINE_FRAMES` frames; `None` without a probe box
/// or when no consistent outline is found (the captured box is kept then).
pub fn refine_outline(session: &Session) -> Result<Option<Outline>, SessionError> {
    let m = &session.manifest;
    let Some(bx) = m.probe_box else { return Ok(None) };
    let rough = Circle::inscribed(bx);
    let mut win = Window::around(&rough, m.width, m.height);
    let n = session.captures.len();
    let mut rows = vec![0.0f32; win.w * win.h * 3];
    for i in crate::base::evenly(n, OUTLINE_FRAMES) {
        session.frame_reader(i)?.read_rows(win.y0, win.y0 + win.h as u32, win.x0, win.w as u32, &mut rows)?;
        win.add(&rows);
    }
    Ok(win
        .fit(&rough)
        .filter(|o| o.circle.inside(m.width, m.height) && 2.0 * o.circle.r >= f64::from(probe::MIN_BOX_SIDE)))
}

/// Calibrates the session's probe and writes `calibration.json`; returns it with the probe grids
/// it was fitted on (the stored ones), which training reuses.
pub fn calibrate_session(
    session: &Session,
    opts: &CalibOptions,
) -> Result<(SessionCalibration, Vec<Vec<f32>>), CalibrateError> {
    let t0 = Instant::now();
    let outline = refine_outline(session)?;
    let focal_px = session.manifest.focal_px;
    // The sphere without the arc where the ball meets its support (see `probe::outline`).
    let sphere = outline.as_ref().map(|o| sphere_of(o, &camera_of(session, focal_px)));
    let circle = sphere.map(|(c, _)| c).or_else(|| session.manifest.probe_box.map(Circle::inscribed));
    let cone = sphere.and_then(|(_, cone)| cone);
    // The probes stay as captured, cropped with the session's box: the crop's rim holds some of
    // the scene around the ball, which tells the photos' relighting about the light (cropping
    // to the outline instead cost 1.4 to 3 dB on the recorded fixture). Synthetic probes are
    // rendered through the same crop and solved on the cells the ball fills.
    let grids = (0..session.captures.len()).map(|i| session.probe(i)).collect::<Result<Vec<_>, _>>()?;
    let view = view_of(session, circle.as_ref(), focal_px, cone.as_ref());
    let ball: Calibration = calibrate::calibrate(&grids, &view, opts)
        .map_err(|source| CalibrateError::Fit { path: session.dir.clone(), source })?;
    let mut cal = SessionCalibration {
        circle,
        outline_rms_px: outline.as_ref().map(|o| o.rms),
        cone,
        captured_box: session.manifest.probe_box,
        focal_px,
        ball,
        typed_light_misfit: None,
        typed_light_gain: None,
        learnt: None,
        typed_route: None,
        seconds: 0.0,
    };
    let check = typed_light::check(session, &cal, &grids);
    cal.typed_light_misfit = check.map(|c| c.misfit);
    cal.typed_light_gain = check.map(|c| c.gain);
    cal.seconds = t0.elapsed().as_secs_f64();
    save(session, &cal)?;
    Ok((cal, grids))
}

/// Per element of the channel probe vectors, whether it lies on the calibrated ball (the cells
/// the calibration fitted, which synthetic probes are solved on).
pub fn ball_rows(session: &Session, cal: &SessionCalibration) -> Vec<bool> {
    let cells: std::collections::HashSet<usize> =
        crate::probe::calibrate::fit_cells(&cal.view(session)).into_iter().collect();
    probe::mask_indices().iter().map(|c| cells.contains(c)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::probe::calibrate::{BallPreset, Calibration};

    fn with(misfit: Option<f64>, gain: Option<f64>) -> SessionCalibration {
        SessionCalibration {
            circle: None,
            outline_rms_px: None,
            cone: None,
            captured_box: None,
            focal_px: None,
            ball: Calibration::for_tests(BallPreset::Gray, [0.5; 3], [0.0; 3], 1.0),
            typed_light_misfit: misfit,
            typed_light_gain: gain,
            learnt: None,
            typed_route: None,
            seconds: 0.0,
        }
    }

    #[test]
    fn the_exposure_gain_is_used_only_where_a_disc_renders_the_probes_shape() {
        // A matte ball: 7 % misfit, the gain is the exposure.
        assert_eq!(with(Some(0.07f64.powi(2)), Some(0.96)).exposure(), 0.96);
        // A glossy ball: the disc misses a third of the probe, so the gain is the shapes' overlap.
        assert_eq!(with(Some(0.35f64.powi(2)), Some(0.81)).exposure(), 1.0);
        // Unmeasured, or nonsense: unit power.
        assert_eq!(with(None, None).exposure(), 1.0);
        assert_eq!(with(Some(1e-4), Some(f64::NAN)).exposure(), 1.0);
        assert_eq!(with(Some(1e-4), Some(-1.0)).exposure(), 1.0);
        // A calibration written before the gain existed still loads, at unit exposure.
        let mut json = serde_json::to_value(with(Some(1e-3), Some(0.9))).unwrap();
        json.as_object_mut().unwrap().remove("typed_light_gain");
        json["ball"].as_object_mut().unwrap().remove("region");
        let old: SessionCalibration = serde_json::from_value(json).unwrap();
        assert_eq!((old.exposure(), old.ball.region.len()), (1.0, 0));
        // A calibration from before the learnt ball takes the model ball.
        assert_eq!((old.route(), old.route_eta()), (TypedRoute::Model, None));
    }

    #[test]
    fn the_learnt_route_needs_its_ball_and_the_model_route_keeps_the_sessions_eta() {
        use crate::pipeline::typed_route::RouteChoice;
        let choose = |route| Some(RouteChoice { route, eta: 3e-2, held_out: 12, scores: Vec::new() });
        let mut cal = with(None, None);
        cal.typed_route = choose(TypedRoute::Learnt);
        assert_eq!((cal.route(), cal.route_eta()), (TypedRoute::Model, None), "no learnt ball was stored");
        cal.typed_route = choose(TypedRoute::Captured);
        assert_eq!((cal.route(), cal.route_eta()), (TypedRoute::Captured, Some(3e-2)));
        cal.typed_route = choose(TypedRoute::Model);
        assert_eq!(cal.route_eta(), None);
    }
}
