//! Which request is which, with every parameter checked before anything runs: names as the
//! console takes them (no path ever comes from a request), numbers finite and in range, formats
//! from a fixed list. Pure: a request head in, a [`Route`] or a refusal out.

use super::message::{refuse, Head, Method, Refusal};
use crate::console::command::valid_name;
use crate::pipeline::relight::EtaChoice;

/// Largest probe photo or probe picture taken as an upload.
pub const MAX_UPLOAD: usize = 24 << 20;
/// Largest light power taken (1 is the median captured light).
const MAX_POWER: f64 = 1e3;

#[derive(Debug, Clone, PartialEq)]
pub enum Route {
    /// A file of the page: `index.html`, `app.js`, `style.css`.
    Asset(&'static str),
    Status,
    /// The status as server-sent events, one each time it changes.
    Events,
    Coverage,
    /// The thumbnail of the current session's last capture.
    LastCapture,
    Sessions,
    Session(String),
    /// A capture's thumbnail (the last without `i`).
    Thumb {
        session: String,
        capture: Option<usize>,
    },
    Envmaps,
    Relight {
        session: String,
        spec: RelightSpec,
    },
    Action(Action),
}

/// What changes state: needs the token and a running appliance.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Action {
    SweepStart,
    SweepStop,
    Train,
    Select(String),
    Delete(String),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Size {
    /// Box-averaged factors held in memory ([`crate::pipeline::preview`]).
    Preview,
    /// The full relit region, streamed from the factors.
    Full,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Jpeg,
    /// 16-bit linear PNG.
    Png,
    Exr,
}

impl Format {
    pub fn extension(self) -> &'static str {
        match self {
            Format::Jpeg => "jpg",
            Format::Png => "png",
            Format::Exr => "exr",
        }
    }
}

/// Where the relight's light comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum Light {
    /// A distant light: direction (camera space), angular radius, colour, power.
    Typed { direction: [f64; 3], spread_deg: f64, colour: [f64; 3], power: f64 },
    /// A built-in map or one in the store's `envmaps/`, turned by `yaw_deg`.
    Envmap { name: String, yaw_deg: f64, power: f64 },
    /// The request's body: a full frame from the session's camera (`photo`) or a picture of
    /// the ball alone.
    Upload { photo: bool },
}

#[derive(Debug, Clone, PartialEq)]
pub struct RelightSpec {
    pub light: Light,
    pub size: Size,
    pub format: Format,
    /// The probe used, instead of the relit image.
    pub probe_only: bool,
    pub eta: EtaChoice,
}

fn bad(why: impl Into<String>) -> Refusal {
    refuse(400, why)
}

/// A finite number in `range`, or the default when absent.
fn number(head: &Head, name: &str, default: f64, range: std::ops::RangeInclusive<f64>) -> Result<f64, Refusal> {
    match head.param(name) {
        None => Ok(default),
        Some(v) => match v.parse::<f64>() {
            Ok(x) if x.is_finite() && range.contains(&x) => Ok(x),
            _ => Err(bad(format!("`{name}` must be a number from {} to {}", range.start(), range.end()))),
        },
    }
}

/// Three finite numbers `a,b,c`.
fn triple(
    head: &Head,
    name: &str,
    default: [f64; 3],
    range: std::ops::RangeInclusive<f64>,
) -> Result<[f64; 3], Refusal> {
    let Some(v) = head.param(name) else { return Ok(default) };
    let parts: Vec<f64> = v.split(',').filter_map(|x| x.trim().parse().ok()).collect();
    match parts[..] {
        [a, b, c] if v.split(',').count() == 3 && parts.iter().all(|x| x.is_finite() && range.contains(x)) => {
            Ok([a, b, c])
        }
        _ => Err(bad(format!("`{name}` must be three numbers X,Y,Z from {} to {}", range.start(), range.end()))),
    }
}

fn name(s: &str) -> Result<String, Refusal> {
    valid_name(s).map_err(|e| refuse(404, e.message))
}

fn relight_spec(head: &Head) -> Result<RelightSpec, Refusal> {
    let upload = head.method == Method::Post;
    let light = match (head.param("light"), head.param("envmap"), upload) {
        (Some(_), None, false) => {
            let direction = triple(head, "light", [0.0, 0.0, 1.0], -1e6..=1e6)?;
            if direction.iter().all(|&x| x == 0.0) {
                return Err(bad("`light` must be a non-zero direction"));
            }
            Light::Typed {
                direction,
                spread_deg: number(head, "spread", 0.0, 0.0..=90.0)?,
                colour: triple(head, "colour", [1.0; 3], 0.0..=1.0)?,
                power: number(head, "power", 1.0, 0.0..=MAX_POWER)?,
            }
        }
        (None, Some(map), false) => Light::Envmap {
            name: name(map)?,
            yaw_deg: number(head, "yaw", 0.0, -360.0..=360.0)?,
            power: number(head, "power", 1.0, 0.0..=MAX_POWER)?,
        },
        (None, None, true) => match head.param("kind").unwrap_or("photo") {
            "photo" => Light::Upload { photo: true },
            "ball" => Light::Upload { photo: false },
            _ => return Err(bad("`kind` must be `photo` (a frame from this camera) or `ball` (the ball alone)")),
        },
        (_, _, true) => return Err(bad("an upload carries its probe in the body; give no `light` or `envmap`")),
        _ => return Err(bad("give `light=X,Y,Z` or `envmap=NAME` (or POST a probe photo)")),
    };
    let size = match head.param("size").unwrap_or("preview") {
        "preview" => Size::Preview,
        "full" => Size::Full,
        _ => return Err(bad("`size` must be `preview` or `full`")),
    };
    let format = match head.param("format").unwrap_or("jpg") {
        "jpg" | "jpeg" => Format::Jpeg,
        "png" => Format::Png,
        "exr" => Format::Exr,
        _ => return Err(bad("`format` must be `jpg`, `png` (16-bit linear) or `exr`")),
    };
    let probe_only = match head.param("what").unwrap_or("image") {
        "image" => false,
        "probe" => true,
        _ => return Err(bad("`what` must be `image` or `probe`")),
    };
    let eta = match head.param("eta") {
        None => EtaChoice::Session,
        Some(v) => v.parse::<EtaChoice>().map_err(bad)?,
    };
    Ok(RelightSpec { light, size, format, probe_only, eta })
}

/// The route for a request head.
pub fn route(head: &Head) -> Result<Route, Refusal> {
    let segments: Vec<&str> = head.path.split('/').skip(1).collect();
    let get = matches!(head.method, Method::Get | Method::Head);
    let post = head.method == Method::Post;
    let wrong = || refuse(405, "wrong method for this path");
    let r = match segments[..] {
        [""] | ["index.html"] => Route::Asset("index.html"),
        ["app.js"] => Route::Asset("app.js"),
        ["style.css"] => Route::Asset("style.css"),
        ["api", "status"] => Route::Status,
        ["api", "events"] => Route::Events,
        ["api", "coverage.png"] => Route::Coverage,
        ["api", "last.jpg"] => Route::LastCapture,
        ["api", "sessions"] => Route::Sessions,
        ["api", "envmaps"] => Route::Envmaps,
        ["api", "sessions", s] => Route::Session(name(s)?),
        ["api", "sessions", s, "thumb.jpg"] => {
            let capture = match head.param("i") {
                None => None,
                Some(v) => Some(v.parse::<usize>().map_err(|_| bad("`i` must be a capture number"))?),
            };
            Route::Thumb { session: name(s)?, capture }
        }
        ["api", "sessions", s, "relight"] => {
            return Ok(Route::Relight { session: name(s)?, spec: relight_spec(head)? });
        }
        ["api", "sweep", "start"] => Route::Action(Action::SweepStart),
        ["api", "sweep", "stop"] => Route::Action(Action::SweepStop),
        ["api", "train"] => Route::Action(Action::Train),
        ["api", "sessions", s, "select"] => Route::Action(Action::Select(name(s)?)),
        ["api", "sessions", s, "delete"] => Route::Action(Action::Delete(name(s)?)),
        _ => return Err(refuse(404, format!("no page `{}`", head.path.chars().take(80).collect::<String>()))),
    };
    match (&r, get, post) {
        (Route::Action(_), _, true) => Ok(r),
        (Route::Action(_), _, false) => Err(wrong()),
        (_, true, _) => Ok(r),
        _ => Err(wrong()),
    }
}

/// The body a request may carry: uploads to a relight, nothing else.
pub fn max_body(head: &Head) -> usize {
    if head.method == Method::Post && head.path.ends_with("/relight") {
        MAX_UPLOAD
    } else {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn head(line: &str) -> Head {
        let (method, target) = line.split_once(' ').unwrap();
        Head::from_parts(method, target, []).unwrap()
    }

    fn status(line: &str) -> u16 {
        match route(&head(line)) {
            Ok(r) => panic!("{line}: taken as {r:?}"),
            Err(e) => e.status,
        }
    }

    #[test]
    fn routes_take_what_the_page_sends() {
        assert_eq!(route(&head("GET /")).unwrap(), Route::Asset("index.html"));
        assert_eq!(route(&head("HEAD /api/status")).unwrap(), Route::Status);
        assert_eq!(route(&head("GET /api/events")).unwrap(), Route::Events);
        assert_eq!(route(&head("POST /api/sessions/s1/delete")).unwrap(), Route::Action(Action::Delete("s1".into())));
        let r = route(&head(
            "GET /api/sessions/s1/relight?light=0,1,1&spread=10&colour=1,0.5,0.2&power=2&size=full&format=exr",
        ))
        .unwrap();
        let Route::Relight { session, spec } = r else { panic!() };
        assert_eq!(session, "s1");
        assert_eq!(
            spec.light,
            Light::Typed { direction: [0.0, 1.0, 1.0], spread_deg: 10.0, colour: [1.0, 0.5, 0.2], power: 2.0 }
        );
        assert_eq!(
            (spec.size, spec.format, spec.probe_only, spec.eta),
            (Size::Full, Format::Exr, false, EtaChoice::Session)
        );
        let r = route(&head("GET /api/sessions/s1/relight?envmap=venice-sunset&yaw=-90&what=probe&eta=1e-3")).unwrap();
        let Route::Relight { spec, .. } = r else { panic!() };
        assert_eq!(spec.light, Light::Envmap { name: "venice-sunset".into(), yaw_deg: -90.0, power: 1.0 });
        assert!(spec.probe_only);
        assert_eq!(spec.eta, EtaChoice::Given(1e-3));
        let r = route(&head("POST /api/sessions/s1/relight?kind=ball")).unwrap();
        let Route::Relight { spec, .. } = r else { panic!() };
        assert_eq!(spec.light, Light::Upload { photo: false });
    }

    #[test]
    fn every_bad_parameter_is_refused_before_anything_runs() {
        // Paths outside the store, however spelled.
        for line in [
            "GET /api/sessions/..",
            "GET /api/sessions/%2e%2e/relight?light=0,0,1",
            "GET /api/sessions/.hidden",
            "GET /api/sessions/a%2fb/thumb.jpg",
            "GET /api/sessions/a%00b",
            "GET /api/sessions/../../etc/passwd",
            "GET /api/sessions/s/relight?envmap=../../x",
            "GET /etc/passwd",
            "GET /app.js/..",
        ] {
            assert_eq!(status(line), 404, "{line}");
        }
        for line in [
            "GET /api/sessions/s/relight",
            "GET /api/sessions/s/relight?light=0,0,0",
            "GET /api/sessions/s/relight?light=0,0",
            "GET /api/sessions/s/relight?light=0,0,1,2",
            "GET /api/sessions/s/relight?light=NaN,0,1",
            "GET /api/sessions/s/relight?light=inf,0,1",
            "GET /api/sessions/s/relight?light=0,0,1&spread=91",
            "GET /api/sessions/s/relight?light=0,0,1&spread=-1",
            "GET /api/sessions/s/relight?light=0,0,1&colour=2,0,0",
            "GET /api/sessions/s/relight?light=0,0,1&power=1e9",
            "GET /api/sessions/s/relight?light=0,0,1&size=huge",
            "GET /api/sessions/s/relight?light=0,0,1&format=gif",
            "GET /api/sessions/s/relight?light=0,0,1&what=both",
            "GET /api/sessions/s/relight?light=0,0,1&eta=-1",
            "GET /api/sessions/s/relight?light=0,0,1&envmap=x",
            "GET /api/sessions/s/relight?envmap=x&yaw=1000",
            "POST /api/sessions/s/relight?light=0,0,1",
            "POST /api/sessions/s/relight?kind=video",
            "GET /api/sessions/s/thumb.jpg?i=-1",
        ] {
            assert_eq!(status(line), 400, "{line}");
        }
        for line in
            ["GET /api/sweep/start", "GET /api/train", "POST /api/status", "POST /", "GET /api/sessions/s/delete"]
        {
            assert_eq!(status(line), 405, "{line}");
        }
    }

    #[test]
    fn only_relight_posts_carry_a_body() {
        assert_eq!(max_body(&head("POST /api/sessions/s/relight")), MAX_UPLOAD);
        assert_eq!(max_body(&head("POST /api/train")), 0);
        assert_eq!(max_body(&head("GET /api/sessions/s/relight")), 0);
    }
}
