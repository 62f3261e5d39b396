//! Relighting for the page. The last session asked for stays loaded: its prior, calibration and
//! preview factors ([`Preview`], averaged to at most [`PREVIEW_SIDE`] pixels a side), so a drag
//! of the light costs a probe render, a MAP solve and one pass over the preview factors. A
//! retrained session is noticed by its factor checksums and loaded again.

use super::images;
use super::message::Response;
use super::routes::{Light, RelightSpec, Size};
use crate::base::LinearImage;
use crate::image_io::{self, ImageIoError};
use crate::pipeline::preview::{self, Preview};
use crate::pipeline::relight::{self, ProbeSource, RelightError, Trained};
use crate::probe;
use crate::session::store::Store;
use crate::session::{Session, SessionError};
use std::collections::HashMap;
use std::path::Path;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

/// Longest side of a preview relight.
pub const PREVIEW_SIDE: u32 = 360;

/// A session ready to relight.
struct Loaded {
    name: String,
    crcs: (u32, u32, u32),
    trained: Trained,
    preview: Preview,
}

/// The loaded session and the decoded maps.
#[derive(Default)]
pub struct Cache {
    loaded: Mutex<Option<Arc<Loaded>>>,
    maps: Mutex<HashMap<String, Arc<LinearImage>>>,
}

/// The `.hdr` maps in the store's `envmaps/` whose names the console takes.
pub fn stored_envmaps(store: &Store) -> Vec<String> {
    let Ok(rd) = std::fs::read_dir(store.root().join("envmaps")) else { return Vec::new() };
    let mut names: Vec<String> = rd
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().into_string().ok())
        .filter_map(|n| n.strip_suffix(".hdr").map(str::to_owned))
        .filter(|n| crate::console::command::valid_name(n).is_ok())
        .collect();
    names.sort();
    names
}

/// Why a relight for the page failed: the relight, or encoding its image.
#[derive(Debug, thiserror::Error)]
enum PageError {
    #[error(transparent)]
    Relight(#[from] RelightError),
    #[error(transparent)]
    Encode(#[from] images::EncodeError),
}

fn failed(e: PageError) -> Response {
    let e = match e {
        PageError::Relight(e) => e,
        PageError::Encode(e) => return Response::text(500, e.to_string()),
    };
    let status = match &e {
        RelightError::Session(SessionError::NotTrained { .. }) | RelightError::NotCalibrated { .. } => 409,
        RelightError::Image(_) | RelightError::Probe { .. } | RelightError::PhotoSize { .. } => 422,
        RelightError::NoProbeBox { .. } | RelightError::BadLight | RelightError::UnknownEnvmap { .. } => 400,
        _ => 500,
    };
    let text = match &e {
        RelightError::Session(SessionError::NotTrained { .. }) => {
            "this session is not trained yet: train it first".into()
        }
        other => other.to_string(),
    };
    Response::text(status, text)
}

impl Cache {
    /// Drops a session (deleted).
    pub fn forget(&self, name: &str) {
        let mut l = self.loaded.lock().unwrap_or_else(PoisonError::into_inner);
        if l.as_ref().is_some_and(|x| x.name == name) {
            *l = None;
        }
    }

    fn load(&self, session: &Session, name: &str) -> Result<Arc<Loaded>, RelightError> {
        let meta = crate::session::factors::load_meta(&session.dir)?;
        let crcs = (meta.b_crc, meta.mean_crc, meta.prior_crc);
        let mut l = self.loaded.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(x) = l.as_ref().filter(|x| x.name == name && x.crcs == crcs) {
            return Ok(x.clone());
        }
        let trained = Trained::load(session)?;
        let region = trained.meta.region;
        let preview = Preview::load(session, &trained, preview::factor_for(region.w, region.h, PREVIEW_SIDE))?;
        tracing::info!(session = name, bytes = preview.bytes(), factor = preview.factor, "web preview loaded");
        let x = Arc::new(Loaded { name: name.to_owned(), crcs, trained, preview });
        *l = Some(x.clone());
        Ok(x)
    }

    fn map(&self, store: &Store, name: &str) -> Result<Arc<LinearImage>, RelightError> {
        let mut maps = self.maps.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(m) = maps.get(name) {
            return Ok(m.clone());
        }
        let map = match probe::envmap::builtin(name) {
            Some(decoded) => decoded?,
            None => {
                let path = store.root().join("envmaps").join(format!("{name}.hdr"));
                if !path.exists() {
                    return Err(RelightError::UnknownEnvmap { name: name.to_owned() });
                }
                image_io::load(&path, crate::base::transfer::Transfer::Linear)?
            }
        };
        // Kept at the resolution the projection onto the ball's directions samples
        // ([`probe::envmap::to_directions`] averages to 256 pixels wide; the same average done
        // once here leaves it nothing to do), so a yaw drag does not shrink the map each time.
        let map = probe::envmap::downsample(&map, (map.width / 256).max(1));
        if maps.len() >= 4 {
            maps.clear();
        }
        let m = Arc::new(map);
        maps.insert(name.to_owned(), m.clone());
        Ok(m)
    }

    /// The probe a spec asks for, and the source it stands for (which decides how η is chosen).
    fn probe(
        &self,
        store: &Store,
        session: &Session,
        trained: &Trained,
        light: &Light,
        body: &[u8],
    ) -> Result<(Vec<f32>, ProbeSource), RelightError> {
        let calibrated =
            || trained.calibration.as_ref().ok_or_else(|| RelightError::NotCalibrated { path: session.dir.clone() });
        match light {
            Light::Typed { direction, spread_deg, colour, power } => {
                let source = ProbeSource::Light { direction: *direction, spread_deg: *spread_deg };
                let mut grid = relight::probe_grid(session, trained, &source)?;
                tint(&mut grid, colour.map(|c| c * power));
                Ok((grid, source))
            }
            Light::Envmap { name, yaw_deg, power } => {
                let map = self.map(store, name)?;
                let yaw = yaw_deg.to_radians();
                let mut grid = relight::envmap_grid(session, calibrated()?, &map, yaw);
                tint(&mut grid, [*power; 3]);
                Ok((grid, ProbeSource::BuiltinEnvmap { name: name.clone(), yaw }))
            }
            Light::Upload { photo } => {
                let m = &session.manifest;
                let shown = Path::new("the uploaded picture");
                let expect = photo.then_some((m.width, m.height));
                let img = image_io::decode(shown, body, m.transfer, expect).map_err(|e| match e {
                    ImageIoError::WrongSize { path, width, height, want_w, want_h } => {
                        RelightError::PhotoSize { path, got_w: width, got_h: height, want_w, want_h }
                    }
                    other => RelightError::Image(other),
                })?;
                let probe_err = |source| RelightError::Probe { path: shown.to_owned(), source };
                if *photo {
                    let bx = m.probe_box.ok_or_else(|| RelightError::NoProbeBox { path: session.dir.clone() })?;
                    Ok((probe::extract(&img, bx).map_err(probe_err)?, ProbeSource::Photo(shown.to_owned())))
                } else {
                    Ok((probe::extract_whole(&img).map_err(probe_err)?, ProbeSource::Image(shown.to_owned())))
                }
            }
        }
    }

    /// Relights `session` as `spec` says; the image (or the probe used) with what chose η.
    pub fn relight(&self, store: &Store, session: &Session, name: &str, spec: &RelightSpec, body: &[u8]) -> Response {
        let t0 = Instant::now();
        let result = (|| -> Result<Response, PageError> {
            let loaded = self.load(session, name)?;
            let trained = &loaded.trained;
            let opts = relight::RelightOptions { eta: spec.eta, ..relight::RelightOptions::default() };
            let (grid, source) = self.probe(store, session, trained, &spec.light, body)?;
            if spec.probe_only {
                let bytes = images::png8(&probe::grid_image(&grid))?;
                return Ok(Response::new(200, "image/png", bytes));
            }
            let relight::Solved { solutions, eta_by, sum_by, cut, .. } =
                relight::solve_source(session, trained, &source, &grid, &opts)?;
            let img = match spec.size {
                Size::Preview => loaded.preview.relight(&solutions),
                Size::Full => relight::relight_image(session, trained, &opts, &solutions)?,
            };
            let bytes = images::encode(&img, spec.format)?;
            let outside = trained.outside_span(&grid);
            let content = match spec.format {
                super::routes::Format::Jpeg => "image/jpeg",
                super::routes::Format::Png => "image/png",
                super::routes::Format::Exr => "image/x-exr",
            };
            let mut r = Response::new(200, content, bytes)
                .with("X-Eta", relight::etas(&solutions))
                .with("X-Eta-By", eta_by)
                .with("X-Sum-By", sum_by)
                .with("X-Outside-Span", format!("{outside:.3}"))
                .with("X-Size", format!("{}x{}", img.width, img.height))
                .with("X-Relight-Ms", format!("{:.1}", t0.elapsed().as_secs_f64() * 1e3));
            if spec.size == Size::Full {
                r = r.with(
                    "Content-Disposition",
                    format!("attachment; filename=\"{name}-relit.{}\"", spec.format.extension()),
                );
            }
            if cut > 0.0 {
                r = r.with("X-Light-Cut", format!("{cut:.3}"));
            }
            if let Some(w) = relight::probe_warning(outside, cut) {
                r = r.with("X-Warning", w);
            }
            Ok(r)
        })();
        result.unwrap_or_else(failed)
    }
}

/// Scales each channel of a probe grid (a light's colour times its power).
fn tint(grid: &mut [f32], gain: [f64; 3]) {
    for px in grid.chunks_exact_mut(3) {
        for c in 0..3 {
            px[c] = (f64::from(px[c]) * gain[c]) as f32;
        }
    }
}
