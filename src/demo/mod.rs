//! `probelight demo`: the main job on its embedded default. Renders a synthetic sweep, imports
//! it, trains, evaluates against the ground truth, relights under novel illuminations (probe
//! photos of held-out lights, a synthetic light, each environment map), and writes previews, a
//! contact sheet and the fidelity table.

pub mod contact;

use crate::appliance::sweep::{Mode, Sweep};
use crate::appliance::{run_sweep, Rig, SimClock};
use crate::base::transfer::Transfer;
use crate::base::{LinearImage, Rect};
use crate::camera::lock::ExposureLock;
use crate::camera::replay::ReplayCamera;
use crate::camera::{Camera, CameraSettings, CameraSpec};
use crate::figure;
use crate::hw::sim::SimIndicator;
use crate::image_io;
use crate::pipeline::eval::{self, EvalReport};
use crate::pipeline::relight::{self, ProbeSource, Trained};
use crate::pipeline::train::{self, TrainOptions};
use crate::session::Session;
use crate::synth::{self, SynthOptions};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

pub type DemoResult<T> = Result<T, Box<dyn std::error::Error + Send + Sync>>;

#[derive(Debug, Clone)]
pub struct DemoOptions {
    pub out: PathBuf,
    pub captures: usize,
    pub scene: String,
    pub width: u32,
    pub height: u32,
}

/// What the demo wrote.
pub struct DemoOutput {
    pub contact_sheet: PathBuf,
    pub table: PathBuf,
    pub report: EvalReport,
}

/// Renders the fidelity tables as Markdown.
pub fn format_report(r: &EvalReport) -> String {
    let mut s = String::new();
    write_choices(&mut s, r);
    let _ = writeln!(s, "## Leave-one-out over the {} captures ({} target pixels)\n", r.n, r.pixels);
    let _ = writeln!(s, "| method | mean PSNR (dB) | worst PSNR (dB) |\n|---|---|---|");
    for row in &r.loo {
        let _ = writeln!(s, "| {} | {:.2} | {:.2} |", row.method, row.psnr, row.worst);
    }
    if !r.truth.is_empty() {
        write_truth_table(&mut s, r);
    }
    s
}

/// What training chose, each with the curve it was chosen on: the rank and η, the clipped
/// values' η, and λ's η along relight's route.
fn write_choices(s: &mut String, r: &EvalReport) {
    if r.rank_curve.is_empty() {
        let _ = writeln!(s, "Rank {} (given to `train`).\n", r.rank);
    } else {
        let best = r.rank_curve.iter().map(|p| p.loo).fold(f64::INFINITY, f64::min);
        let _ = writeln!(
            s,
            "Rank {} and η chosen together by `train`, by leave-one-out over the captures:\n\n| rank | best η (σ₁²) | leave-one-out error against the best rank (dB) |\n|---|---|---|",
            r.rank
        );
        for p in &r.rank_curve {
            let mark = if p.rank == r.rank { " (chosen)" } else { "" };
            let _ = writeln!(s, "| {}{mark} | {:.1e} | {:+.2} |", p.rank, p.eta, 10.0 * (best / p.loo).log10());
        }
        let _ = writeln!(s);
    }
    if let Some(eta) = r.clip_eta {
        let best = r.clip_curve.iter().map(|p| p.rms).fold(f64::INFINITY, f64::min);
        let curve: Vec<String> = r
            .clip_curve
            .iter()
            .step_by(2)
            .map(|p| format!("{:.0e}: {:+.0} %", p.eta, 100.0 * (p.rms / best - 1.0)))
            .collect();
        let _ = writeln!(
            s,
            "Clipped values predicted at η = {eta:.1e} σ₁², the least RMS shortfall of the predictions below the clipped values (against the least, every other grid η: {}).\n",
            curve.join(", ")
        );
    }
    if let (Some(eta), false) = (r.session_eta, r.eta_curve.is_empty()) {
        let best = r.eta_curve.iter().map(|p| p.psnr).fold(f64::NEG_INFINITY, f64::max);
        let curve: Vec<String> = r
            .eta_curve
            .iter()
            .step_by(2)
            .filter(|p| p.eta <= 0.1)
            .map(|p| format!("{:.0e}: {:+.2}", p.eta, p.psnr - best))
            .collect();
        let _ = writeln!(
            s,
            "λ's η = {eta:.1e} σ₁², chosen by two-fold cross-validation along the route `relight` takes: each half of the captures relit from the other under relight's sum rule, clipped values filled, output clipped; mean PSNR {best:.2} dB over the held-out captures (dB against it, every other grid η: {}). Leave-one-out chose {}.\n",
            curve.join(", "),
            r.loo_eta_trained.map_or("no η".to_owned(), |e| format!("{e:.1e}"))
        );
    }
}

/// The truth table: a row a method, a column a truth light, and the mean.
fn write_truth_table(s: &mut String, r: &EvalReport) {
    let _ = writeln!(s, "\n## Fidelity against ground truth (PSNR in dB, peak = sensor white)\n");
    if let Some(c) = r.clip {
        let _ = writeln!(
            s,
            "{:.1} % of the target's pixels clip in at least one capture ({:.1} captures on average where they do).\n",
            100.0 * c.fraction(),
            c.mean_captures()
        );
    }
    let methods: Vec<&str> = r.truth[0].scores.iter().map(|x| x.method.as_str()).collect();
    let _ = write!(s, "| method |");
    for l in &r.truth {
        let _ = write!(s, " {} |", l.light);
    }
    let _ = write!(s, " mean |\n|---|");
    for _ in &r.truth {
        let _ = write!(s, "---|");
    }
    let _ = writeln!(s, "---|");
    for (i, m) in methods.iter().enumerate() {
        let _ = write!(s, "| {m} |");
        for l in &r.truth {
            let v = l.scores[i].psnr;
            let _ = if v.is_nan() { write!(s, " – |") } else { write!(s, " {v:.2} |") };
        }
        let _ = writeln!(s, " {} |", mean_cell(r.truth.iter().map(|l| l.scores[i].psnr)));
    }
}

/// The mean of a row's scores over the lights that have one, with their count when some lack
/// one (a rendered probe exists only for the lights given as a direction or a built-in map).
fn mean_cell(row: impl Iterator<Item = f64>) -> String {
    let all: Vec<f64> = row.collect();
    let have: Vec<f64> = all.iter().copied().filter(|v| !v.is_nan()).collect();
    match have.len() {
        0 => "–".into(),
        k if k == all.len() => format!("**{:.2}**", have.iter().sum::<f64>() / k as f64),
        k => format!("{:.2} (of {k})", have.iter().sum::<f64>() / k as f64),
    }
}

/// Runs the demo; `step(name)` announces each stage, `progress(done, total)` reports long ones.
pub fn run(
    opts: &DemoOptions,
    mut step: impl FnMut(&str),
    mut progress: impl FnMut(usize, usize),
) -> DemoResult<DemoOutput> {
    let capture = opts.out.join("capture");
    let session_dir = opts.out.join("session");
    let relit_dir = opts.out.join("relit");
    for d in [&capture, &session_dir] {
        if d.exists() {
            std::fs::remove_dir_all(d)?;
        }
    }
    std::fs::create_dir_all(&relit_dir)?;
    step("rendering the synthetic sweep");
    let synth_opts = SynthOptions {
        scene: opts.scene.clone(),
        captures: opts.captures,
        width: opts.width,
        height: opts.height,
        seed: 1,
        bayer: false,
        ball: crate::probe::calibrate::BallPreset::Snooker,
        rig: Default::default(),
        extra_truth: 0,
    };
    let out = synth::synthesize(&synth_opts, &capture, &mut progress)?;
    step("sweeping through the replay camera, as the box would");
    let session = sweep_recording(&capture, &session_dir, &out, &mut progress)?;
    step("training");
    let report = train::train(&session, &TrainOptions::default())?;
    step(&format!(
        "trained rank {} in {:.0} ms (prior) + {:.2} s (factors)",
        report.meta.k,
        report.prior_seconds * 1e3,
        report.factor_seconds
    ));
    let trained = Trained::load(&session)?;
    step("evaluating against the ground truth");
    let eval = eval::evaluate_rows(&session, &trained, eval::LooEta::Chosen, eval::Rows::Brief)?;
    let table = opts.out.join("fidelity.md");
    std::fs::write(&table, format_report(&eval))?;

    step("relighting");
    let env_dir = opts.out.join("envmaps");
    std::fs::create_dir_all(&env_dir)?;
    let sources = relight_sources(&capture, &env_dir, &out)?;
    let region = trained.meta.region;
    let mut rows = vec![sweep_row(&session, region)?];
    let mut relit = Vec::new();
    for (i, (name, source, truth)) in sources.iter().enumerate() {
        let path = relit_dir.join(format!("{name}.png"));
        let mut row = relit_row(&session, &trained, source, truth.as_deref(), &path)?;
        row.label = name.clone();
        if i == 0 {
            row.titles =
                vec!["probe used".into(), "relit, PSNR below".into(), "ground truth".into(), "|relit - truth|".into()];
        }
        rows.push(row);
        relit.push(path);
        progress(i + 1, sources.len());
    }
    let sheet = opts.out.join("contact-sheet.png");
    let tile_h = 160;
    let tile_w = (tile_h as f64 * f64::from(region.w) / f64::from(region.h)).round() as u32;
    let bar = contact::error_bar(tile_w, ERROR_SCALE);
    contact::save_sheet(&sheet, &rows, tile_w, tile_h, Some(&bar))?;
    Ok(DemoOutput { contact_sheet: sheet, table, report: eval })
}

/// What the demo relights, each with its name and ground truth: every truth light's photo (and
/// its bracket where it clipped), each typed light, and the built-in maps (written to `env_dir`)
/// beside their photos.
fn relight_sources(
    capture: &Path,
    env_dir: &Path,
    out: &synth::SynthOutput,
) -> DemoResult<Vec<(String, ProbeSource, Option<PathBuf>)>> {
    let mut sources: Vec<(String, ProbeSource, Option<PathBuf>)> = Vec::new();
    for t in out.truth.iter().filter(|t| t.envmap.is_none()) {
        let truth = Some(capture.join(&t.target));
        sources.push((format!("{}-photo", t.name), ProbeSource::Photo(capture.join(&t.frame)), truth.clone()));
        if !t.brackets.is_empty() {
            // Where the photo's highlight clipped: the photo and two shorter ones, merged.
            let photos = std::iter::once(&t.frame).chain(t.brackets.iter().map(|b| &b.frame));
            let exposures = std::iter::once(1.0).chain(t.brackets.iter().map(|b| b.exposure)).collect();
            let bracket = ProbeSource::Bracket { photos: photos.map(|f| capture.join(f)).collect(), exposures };
            sources.push((format!("{}-bracketed", t.name), bracket, truth));
        }
    }
    for t in &out.truth {
        if let Some(spec) = t.light {
            sources.push((
                format!("{}-light", t.name),
                ProbeSource::Light { direction: spec.direction, spread_deg: spec.spread_deg },
                Some(capture.join(&t.target)),
            ));
        }
    }
    for (name, bytes) in crate::probe::envmap::BUILTIN {
        let path = env_dir.join(format!("{name}.hdr"));
        std::fs::write(&path, bytes)?;
        let truth = out.truth.iter().find(|t| t.name == *name).map(|t| capture.join(&t.target));
        sources.push((format!("{name}-envmap"), ProbeSource::Envmap { path, yaw: 0.0 }, truth.clone()));
        if let Some(t) = out.truth.iter().find(|t| t.name == *name) {
            sources.push((format!("{name}-photo"), ProbeSource::Photo(capture.join(&t.frame)), truth));
        }
    }
    Ok(sources)
}

/// The contact sheet's first row: four captures spread over the sweep, cropped to the region.
fn sweep_row(session: &Session, region: Rect) -> DemoResult<contact::Row> {
    let n = session.captures.len();
    let tiles = (0..4)
        .map(|i| {
            let idx = i * (n - 1) / 3;
            session.frame_reader(idx).and_then(|mut r| Ok(r.read_all()?)).map(|f| contact::Tile {
                image: f.crop(region.x, region.y, region.w, region.h),
                caption: format!("capture {} of {n}", idx + 1),
            })
        })
        .collect::<Result<_, _>>()?;
    Ok(contact::Row { label: "the sweep: some of the captures".into(), titles: Vec::new(), tiles })
}

/// Relights `source` as `relight` does into `path` and makes its row: the probe used, the
/// relit image and, where there is a `truth`, its PSNR, the truth and the error.
fn relit_row(
    session: &Session,
    trained: &Trained,
    source: &ProbeSource,
    truth: Option<&Path>,
    path: &Path,
) -> DemoResult<contact::Row> {
    let grid = relight::probe_grid(session, trained, source)?;
    // The session's η scores better than per-probe GCV (see fidelity.md).
    let opts = relight::RelightOptions::default();
    let sols = relight::solve_source(session, trained, source, &grid, &opts)?.solutions;
    relight::relight_to_file(session, trained, &opts, &sols, path)?;
    let img = image_io::load(path, Transfer::Linear)?;
    let mut tiles = vec![contact::Tile { image: crate::probe::grid_image(&grid), caption: "probe".into() }];
    match truth {
        Some(t) => {
            // Scored as `eval` scores it: the truth clipped at sensor white, as the camera clips.
            let mut t = image_io::load(t, Transfer::Linear)?;
            t.data.iter_mut().for_each(|x| *x = x.clamp(0.0, 1.0));
            let psnr = eval::psnr_of(mean_squared(&img, &t));
            tiles.push(contact::Tile { image: img.clone(), caption: format!("{psnr:.1} dB") });
            tiles.push(contact::Tile { image: t.clone(), caption: "truth".into() });
            tiles.push(contact::Tile { image: figure::error_tile(&img, &t, ERROR_SCALE), caption: "error".into() });
        }
        None => tiles.push(contact::Tile { image: img, caption: "relit".into() }),
    }
    Ok(contact::Row { label: String::new(), titles: Vec::new(), tiles })
}

/// The error tiles' full scale, in units of sensor white.
const ERROR_SCALE: f32 = 0.1;

/// Mean squared difference over all values of two images of one size.
fn mean_squared(a: &LinearImage, b: &LinearImage) -> f64 {
    let n = a.data.len().max(1) as f64;
    a.data.iter().zip(&b.data).map(|(x, y)| f64::from(x - y).powi(2)).sum::<f64>() / n
}

/// Captures the recording with the replay camera and the sweep state machine (continuous mode,
/// simulated clock, sim indicator), exactly as `probelight sweep` on a box does.
fn sweep_recording(
    recording: &Path,
    session_dir: &Path,
    out: &synth::SynthOutput,
    progress: &mut impl FnMut(usize, usize),
) -> DemoResult<Session> {
    let info = &out.info;
    let spec = CameraSpec::Replay { dir: recording.to_owned(), looping: false };
    let mut session = crate::appliance::setup::open_or_create(
        session_dir,
        (info.width, info.height),
        &spec,
        Some(info.probe_box),
        Some(info.target_box),
        format!("demo sweep of {}", recording.display()),
        "the recording's scene.json gives it",
    )?;
    let settings = CameraSettings {
        width: info.width,
        height: info.height,
        exposure_us: 10_000.0,
        analogue_gain: 1.0,
        colour_gains: [1.0, 1.0],
        allow_unlocked: false,
    };
    let mut camera = ReplayCamera::open(recording, false)?;
    camera.start(&settings)?;
    let mut indicator = SimIndicator::default();
    let mut rig = Rig {
        camera: &mut camera,
        indicator: &mut indicator,
        session: &mut session,
        lock: ExposureLock::new(settings),
        probe_box: info.probe_box,
        max_rejected: 8,
        frame_timeout: std::time::Duration::from_secs(2),
    };
    let mut sweep = Sweep::new(Mode::Continuous { interval_ms: 250 }, info.captures, 0);
    let total = info.captures;
    let report =
        run_sweep(&mut rig, &mut sweep, &mut SimClock::default(), || None, |r| progress(r.seq as usize, total))?;
    if let Some(e) = report.error {
        return Err(e.into());
    }
    Ok(session)
}

#[cfg(test)]
mod tests {
    use super::mean_cell;

    #[test]
    fn a_rows_mean_says_how_many_lights_it_covers() {
        assert_eq!(mean_cell([30.0, 20.0].into_iter()), "**25.00**");
        assert_eq!(mean_cell([f64::NAN, 30.0, 20.0, f64::NAN].into_iter()), "25.00 (of 2)");
        assert_eq!(mean_cell([f64::NAN, f64::NAN].into_iter()), "–");
    }
}
