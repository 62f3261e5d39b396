//! Physically based synthetic captures: the frames a real capture box would record, with ground
//! truth under novel lights.
//!
//! * Illumination is distant radiance on a [`DirectionSet`] of [`DIRECTIONS`] directions; images
//!   are linear in it ([`render`]).
//! * The sweep: a spotlight pointed at the walls and ceiling of a white room makes smooth patches
//!   of light, `L(d) ∝ (1 − (θ/r)²)²` for `θ < r` around the patch centre, largest first (r from
//!   55° down to 15°), each carrying the same irradiance, plus weak uniform ambient light.
//! * The camera is fixed, with the [`sensor::Sensor`] model (exposure locked from the first
//!   capture, shot and read noise, 12-bit quantisation, clipping).
//! * Output: `frame_NNNN.ppm` (16-bit linear) and `frame_NNNN.json` (exposure, gain, sequence,
//!   timestamp) per capture, `scene.json`, and `truth/` with `lights.json`, for each novel light a
//!   frame as the camera sees it, the noise-free target (`.exr`) and the clean probe image.

mod extra_truth;
pub mod render;
pub mod rig;
pub mod scene;
pub mod sensor;

use crate::base::LinearImage;
use crate::base::Rect;
use crate::base::Vec3;
use crate::image_io::{self, ImageIoError};
use crate::probe::brdf::{Material, Specular};
use crate::probe::calibrate::BallPreset;
use crate::probe::directions::DirectionSet;
use crate::probe::{self, envmap};
use crate::session::truth::{BracketFrame, LightSpec, TruthLight};
use render::Prepared;
use scene::Scene;
use sensor::{Rng, Sensor};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Directions of the illumination.
pub const DIRECTIONS: usize = 2048;
/// Ambient radiance relative to the patch irradiance.
pub const AMBIENT: f32 = 0.01;

use crate::probe::envmap::BUILTIN as ENVMAPS;

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("unknown scene `{name}`; choose one of: {}", scene::SCENES.join(", "))]
    UnknownScene { name: String },
    #[error("need at least 3 captures, got {0}")]
    TooFew(usize),
    #[error("at {width}x{height} the ball is {side} px across, under the {min} px a probe needs; render at least {need_w}x{need_h}")]
    TooSmall { width: u32, height: u32, side: u32, min: u32, need_w: u32, need_h: u32 },
    #[error(transparent)]
    Image(#[from] ImageIoError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Envmap(#[from] crate::probe::envmap::BuiltinError),
}

#[derive(Debug, Clone)]
pub struct SynthOptions {
    pub scene: String,
    pub captures: usize,
    pub width: u32,
    pub height: u32,
    pub seed: u64,
    /// Write the sweep's frames as raw RGGB mosaics (16-bit PGM of 12-bit sensor codes), as a raw
    /// sensor delivers them; the replay camera demosaics them. Ground truth stays RGB.
    pub bayer: bool,
    /// The probe ball (`auto` renders the snooker ball).
    pub ball: BallPreset,
    /// How the captures are lit.
    pub rig: rig::LightRig,
    /// Truth lights after the eight built-in ones (`extra_truth::lights`).
    pub extra_truth: usize,
}

/// `scene.json`: what an import needs to know.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SceneInfo {
    pub scene: String,
    pub width: u32,
    pub height: u32,
    pub captures: usize,
    pub probe_box: Rect,
    pub target_box: Rect,
    pub sensor: Sensor,
    pub seed: u64,
    /// The camera's focal length in pixels (principal point at the frame centre).
    #[serde(default)]
    pub focal_px: Option<f64>,
    /// The probe ball.
    #[serde(default)]
    pub ball: Option<BallPreset>,
    /// How the captures were lit; their true directions are in `lights.lp`.
    #[serde(default)]
    pub rig: rig::LightRig,
}

/// Which directions reach the probe ball's centre past the other objects (the floor it rests on
/// blocks the lower half, the backdrop the back).
pub fn probe_visibility(scene: &Scene, set: &DirectionSet) -> Vec<bool> {
    let Some((i, o)) = scene.objects.iter().enumerate().find(|(_, o)| o.is_probe) else {
        return vec![true; set.len()];
    };
    let centre = match o.shape {
        scene::Shape::Sphere { centre, .. } => centre,
        scene::Shape::Plane { .. } => return vec![true; set.len()],
    };
    set.dirs.iter().map(|&d| !scene.occluded(centre, d, i)).collect()
}

/// Power of `radiance` that reaches the ball (mean over channels).
pub fn received_power(radiance: &[[f32; 3]], visible: &[bool], set: &DirectionSet) -> f64 {
    radiance
        .iter()
        .zip(visible)
        .filter(|(_, &v)| v)
        .map(|(r, _)| r.iter().map(|&x| f64::from(x)).sum::<f64>() / 3.0)
        .sum::<f64>()
        * set.solid_angle
}

/// A smooth patch of light around `centre` of angular radius `radius`, carrying irradiance `power`.
pub fn patch(set: &DirectionSet, centre: Vec3, radius: f64, colour: [f64; 3], power: f64) -> Vec<[f32; 3]> {
    set.disc_light(centre, radius, colour, power)
}

/// A random patch centre on the walls and ceiling in front of the scene (where the operator can
/// point the spotlight: elevation −5° to 85°, not behind the backdrop).
pub(crate) fn wall_direction(rng: &mut Rng) -> Vec3 {
    let elev = (-5.0 + 90.0 * rng.uniform()).to_radians();
    let az = (-100.0 + 200.0 * rng.uniform()).to_radians();
    Vec3::new(elev.cos() * az.sin(), elev.sin(), elev.cos() * az.cos())
}

pub(crate) fn add(a: &[[f32; 3]], b: &[[f32; 3]]) -> Vec<[f32; 3]> {
    a.iter().zip(b).map(|(x, y)| [x[0] + y[0], x[1] + y[1], x[2] + y[2]]).collect()
}

/// A novel light: name, radiance, the environment map it came from (name, gain), its light spec.
pub(crate) type NovelLight = (String, Vec<[f32; 3]>, Option<(String, f64)>, Option<LightSpec>);

/// The material of a probe ball preset (`auto`: the snooker ball).
pub fn ball_material(ball: BallPreset) -> Material {
    match ball {
        BallPreset::Gray => Material { diffuse: [0.5, 0.5, 0.5], specular: Specular::None, exponent: 1.0 },
        BallPreset::Chrome => {
            Material { diffuse: [0.0; 3], specular: Specular::Metal { f0: [0.9, 0.9, 0.88] }, exponent: 3000.0 }
        }
        BallPreset::Snooker | BallPreset::Auto => Material::SNOOKER_BALL,
    }
}

/// What a synthetic capture produced.
pub struct SynthOutput {
    pub info: SceneInfo,
    pub truth: Vec<TruthLight>,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SynthError + '_ {
    move |source| SynthError::Io { path: path.to_owned(), source }
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), SynthError> {
    std::fs::write(path, serde_json::to_vec_pretty(value).expect("serialises")).map_err(io_err(path))
}

/// Renders a sweep and its ground truth into `out`; `progress(done, total)` after each image.
pub fn synthesize(
    opts: &SynthOptions,
    out: &Path,
    mut progress: impl FnMut(usize, usize),
) -> Result<SynthOutput, SynthError> {
    if opts.captures < 3 {
        return Err(SynthError::TooFew(opts.captures));
    }
    let mut scene = Scene::named(&opts.scene, opts.width, opts.height)
        .ok_or_else(|| SynthError::UnknownScene { name: opts.scene.clone() })?;
    scene.set_probe_material(ball_material(opts.ball));
    let focal_px = (f64::from(opts.height) / 2.0) / (scene.fov / 2.0).tan();
    let set = DirectionSet::fibonacci(DIRECTIONS);
    let prepared = Prepared::new(&scene, set.clone());
    let (px, py, pw, ph) = prepared.probe_bounds().expect("every scene has a probe");
    let probe_box = Rect { x: px, y: py, w: pw, h: ph };
    check_probe_side(opts, pw.min(ph))?;
    std::fs::create_dir_all(out.join("truth")).map_err(io_err(out))?;
    let target_box = Rect { x: 0, y: 0, w: px.saturating_sub(4).max(16), h: opts.height };
    let mut rng = Rng::new(opts.seed);
    let rigged = rig::lights(opts.rig, &set, opts.captures, &mut rng);
    let names: Vec<String> =
        (1..=opts.captures).map(|i| format!("frame_{i:04}.{}", if opts.bayer { "pgm" } else { "ppm" })).collect();
    let directions: Vec<Vec3> = rigged.iter().map(|l| l.direction).collect();
    let lp = out.join("lights.lp");
    std::fs::write(&lp, rig::lp_text(&names, &directions)).map_err(io_err(&lp))?;
    let lights: Vec<Vec<[f32; 3]>> = rigged.into_iter().map(|l| l.radiance).collect();
    let total = opts.captures + 8 + opts.extra_truth;

    // Lock the exposure on the first (largest) capture: its brightest target pixels at 0.8 white.
    let first = prepared.render(&lights[0]);
    let target = first.crop(target_box.x, target_box.y, target_box.w, target_box.h);
    let mut values: Vec<f32> = target.data.clone();
    values.sort_by(f32::total_cmp);
    let p99 = f64::from(values[values.len() * 99 / 100]).max(1e-6);
    let sensor = Sensor { full_well: 9000.0, read_noise: 3.0, bits: 12, exposure: 0.8 / p99 };
    for (i, light) in lights.iter().enumerate() {
        let clean = if i == 0 { first.clone() } else { prepared.render(light) };
        let frame = LinearImage { data: sensor.expose(&clean.data, &mut rng), ..clean };
        write_capture(out, i, &frame, &sensor, opts.bayer)?;
        progress(i + 1, total);
    }

    let novel = novel_lights(&scene, &set, &lights, opts)?;
    let shoot = Shoot { out, prepared: &prepared, sensor, probe_box, target_box, seed: opts.seed };
    let mut truth = Vec::new();
    for (j, light) in novel.into_iter().enumerate() {
        truth.push(shoot.truth_light(j, light, &mut rng)?);
        progress(opts.captures + j + 1, total);
    }
    write_json(&out.join("truth/lights.json"), &truth)?;
    let info = SceneInfo {
        scene: opts.scene.clone(),
        width: opts.width,
        height: opts.height,
        captures: opts.captures,
        probe_box,
        target_box,
        sensor,
        seed: opts.seed,
        focal_px: Some(focal_px),
        ball: Some(opts.ball),
        rig: opts.rig,
    };
    write_json(&out.join("scene.json"), &info)?;
    Ok(SynthOutput { info, truth })
}

/// Refuses a frame whose ball is smaller than a probe box may be, saying the size that works.
fn check_probe_side(opts: &SynthOptions, side: u32) -> Result<(), SynthError> {
    if side >= probe::MIN_BOX_SIDE {
        return Ok(());
    }
    let scale = |v: u32| (u64::from(v) * u64::from(probe::MIN_BOX_SIDE)).div_ceil(u64::from(side.max(1))) as u32;
    Err(SynthError::TooSmall {
        width: opts.width,
        height: opts.height,
        side,
        min: probe::MIN_BOX_SIDE,
        need_w: scale(opts.width),
        need_h: scale(opts.height),
    })
}

/// Writes capture `i` as a camera would leave it: the frame (a 16-bit RGGB mosaic `.pgm` at
/// the sensor's codes, or an RGB `.ppm`) and its metadata sidecar.
fn write_capture(out: &Path, i: usize, frame: &LinearImage, sensor: &Sensor, bayer: bool) -> Result<(), SynthError> {
    let name = format!("frame_{:04}", i + 1);
    let cfa = crate::sensor::profile::Cfa::Rggb;
    if bayer {
        let white = sensor.white_code();
        let codes: Vec<u16> = (0..frame.width * frame.height)
            .map(|p| {
                let c = cfa.colour_at(p % frame.width, p / frame.width);
                (f64::from(frame.data[p as usize * 3 + c]) * white).round() as u16
            })
            .collect();
        let path = out.join(format!("{name}.pgm"));
        image::ImageBuffer::<image::Luma<u16>, _>::from_raw(frame.width, frame.height, codes)
            .expect("buffer length matches dimensions")
            .save(&path)
            .map_err(|source| ImageIoError::Write { path, source })?;
    } else {
        image_io::save_linear(&out.join(format!("{name}.ppm")), frame)?;
    }
    let info = crate::camera::replay::Sidecar {
        sequence: Some(i as u64 + 1),
        timestamp_ns: Some(i as u64 * 250_000_000),
        // The shutter is locked at 10 ms; `sensor.exposure` scales the light, not the shutter.
        exposure_us: Some(10_000.0),
        analogue_gain: Some(1.0),
        colour_gains: Some([1.0, 1.0]),
        bit_depth: Some(sensor.bits),
        cfa: bayer.then_some(cfa),
        black_level: bayer.then_some(0.0),
        white_level: bayer.then(|| sensor.white_code()),
    };
    write_json(&out.join(format!("{name}.json")), &info)
}

/// The novel lights of the ground truth: four wall patches (two held out, two colours, a narrow
/// one), two distant lights as `relight --light` makes them, the built-in maps, and any extra.
/// Lights and maps carry, at the ball, the median power the sweep's `lights` brought there:
/// what `relight` puts a synthetic probe at.
fn novel_lights(
    scene: &Scene,
    set: &DirectionSet,
    lights: &[Vec<[f32; 3]>],
    opts: &SynthOptions,
) -> Result<Vec<NovelLight>, SynthError> {
    let visible = probe_visibility(scene, set);
    let mut received: Vec<f64> = lights.iter().map(|l| received_power(l, &visible, set)).collect();
    received.sort_by(f64::total_cmp);
    let capture_power = received[received.len() / 2];
    let at_capture_power = |l: Vec<[f32; 3]>| -> (Vec<[f32; 3]>, f64) {
        let gain = capture_power / received_power(&l, &visible, set).max(1e-30);
        (l.iter().map(|r| r.map(|x| (f64::from(x) * gain) as f32)).collect(), gain)
    };
    let ambient = vec![[AMBIENT; 3]; set.len()];
    let mut trng = Rng::new(opts.seed.wrapping_add(1000));
    let white_patch = |centre: Vec3, deg: f64| add(&patch(set, centre, deg.to_radians(), [1.0; 3], 1.0), &ambient);
    let mut novel: Vec<NovelLight> = Vec::new();
    novel.push(("held-out-wide".into(), white_patch(wall_direction(&mut trng), 35.0), None, None));
    novel.push(("held-out-small".into(), white_patch(wall_direction(&mut trng), 18.0), None, None));
    let red = patch(set, Vec3::new(-0.7, 0.5, 0.5), 25f64.to_radians(), [1.0, 0.25, 0.1], 0.7);
    let blue = patch(set, Vec3::new(0.7, 0.4, 0.6), 25f64.to_radians(), [0.1, 0.3, 1.0], 0.7);
    novel.push(("two-colours".into(), add(&add(&red, &blue), &ambient), None, None));
    novel.push(("narrow".into(), white_patch(Vec3::new(0.3, 0.8, 0.5), 8.0), None, None));
    // Distant lights as `relight --light` makes them: a point light and a 20° disc.
    for (name, spec) in [
        ("light-upper-left", LightSpec { direction: [-0.5, 0.7, 0.5], spread_deg: 0.0 }),
        ("light-right-20deg", LightSpec { direction: [0.8, 0.35, 0.5], spread_deg: 20.0 }),
    ] {
        let (l, _) =
            at_capture_power(set.disc_light(spec.direction.into(), spec.spread_deg.to_radians(), [1.0; 3], 1.0));
        novel.push((name.into(), l, None, Some(spec)));
    }
    for (name, bytes) in ENVMAPS {
        let map = crate::probe::envmap::decode_builtin(name, bytes)?;
        let raw = envmap::to_directions(&map, set, 0.0, 1.0);
        let (scaled, gain) = at_capture_power(raw);
        novel.push((name.to_string(), scaled, Some((name.to_string(), gain)), None));
    }
    novel.extend(extra_truth::lights(set, &ambient, opts.extra_truth, opts.seed, at_capture_power));
    Ok(novel)
}

/// How a truth light is photographed: the scene prepared, the locked sensor, the boxes.
struct Shoot<'a> {
    out: &'a Path,
    prepared: &'a Prepared,
    sensor: Sensor,
    probe_box: Rect,
    target_box: Rect,
    seed: u64,
}

impl Shoot<'_> {
    /// Truth light `j`: its frame as the camera records it (noise from `rng`), a bracket where
    /// the probe clipped, the noise-free target and probe at the locked exposure.
    fn truth_light(
        &self,
        j: usize,
        (name, light, env, spec): NovelLight,
        rng: &mut Rng,
    ) -> Result<TruthLight, SynthError> {
        let (out, sensor) = (self.out, self.sensor);
        let clean = self.prepared.render(&light);
        let scaled = LinearImage {
            data: clean.data.iter().map(|&x| (f64::from(x) * sensor.exposure) as f32).collect(),
            ..clean.clone()
        };
        let frame = LinearImage { data: sensor.expose(&clean.data, rng), ..clean.clone() };
        let clipped = crate::pipeline::relight::clipped_cells(
            &probe::extract(&frame, self.probe_box).expect("the probe box lies in the frame"),
            probe::model::CENSOR_LEVEL,
        );
        // A photographer brackets where the highlight clipped: the same frame at 1/4 and 1/16 of
        // the time, with noise of its own (a generator apart, so the other outputs stay as they were).
        let mut brackets = Vec::new();
        if clipped >= crate::pipeline::relight::CLIPPED_PROBE_WARNING {
            let mut bracket_rng = Rng::new(self.seed ^ (0xb7ac_0000 + j as u64));
            for (stops, exposure) in [(2, 0.25), (4, 0.0625)] {
                let short = Sensor { exposure: sensor.exposure * exposure, ..sensor };
                let shot = LinearImage { data: short.expose(&clean.data, &mut bracket_rng), ..clean.clone() };
                let b = BracketFrame { frame: format!("truth/{name}_frame-{stops}ev.ppm"), exposure };
                image_io::save_linear(&out.join(&b.frame), &shot)?;
                brackets.push(b);
            }
        }
        let entry = TruthLight {
            name: name.clone(),
            frame: format!("truth/{name}_frame.ppm"),
            target: format!("truth/{name}_target.exr"),
            probe: format!("truth/{name}_probe.png"),
            envmap: env,
            light: spec,
            brackets,
        };
        image_io::save_linear(&out.join(&entry.frame), &frame)?;
        let t = self.target_box;
        image_io::save_linear(&out.join(&entry.target), &scaled.crop(t.x, t.y, t.w, t.h))?;
        let grid = probe::extract(&scaled, self.probe_box).expect("the probe box lies in the frame");
        image_io::save_linear(&out.join(&entry.probe), &probe::grid_image(&grid))?;
        Ok(entry)
    }
}

#[cfg(test)]
mod probe_tests;
#[cfg(test)]
mod tests;
