//! What each subcommand does.

use super::args::{Command, DemoArgs, EvalArgs, ImportArgs, SweepArgs, SynthArgs, TrainArgs};
use super::CliResult;
use probelight::base::Rect;
use probelight::demo::{self, DemoOptions};
use probelight::pipeline::calib::{self, SessionCalibration};
use probelight::pipeline::import::{self, ImportOptions, ProbeLocation};
use probelight::pipeline::relight::Trained;
use probelight::pipeline::train::{self, SessionEtaBy, TrainOptions};
use probelight::pipeline::{eval, known_lights};
use probelight::probe::calibrate::CalibOptions;
use probelight::session::Session;
use probelight::solver::twofold;
use probelight::synth::{self, SynthOptions};

pub fn dispatch(cmd: Command) -> CliResult {
    match cmd {
        Command::Import(args) => import_dir(args),
        Command::Calibrate { session, ball, directions } => {
            let s = Session::open_read_only(&session)?;
            let opts = CalibOptions { preset: ball, directions, ..CalibOptions::default() };
            let (cal, _) = calib::calibrate_session(&s, &opts)?;
            print_calibration(&cal);
            println!("(retrain with `probelight train` so the prior uses the refined probe crop)");
            Ok(())
        }
        Command::Export(args) => super::relight::export(args),
        Command::View { session, listen } => super::web::view(&session, &listen),
        Command::Train(args) => train_cmd(args),
        Command::Relight(args) => super::relight::relight_cmd(args),
        Command::Sweep(args) => sweep_cmd(args),
        Command::Board { board } => super::board::show(&board),
        Command::Serve { board, console, sessions, camera, listen } => serve(&board, console, sessions, camera, listen),
        Command::Bench { store, clip: true, .. } => super::bench::clip(&store.unwrap_or_else(std::env::temp_dir)),
        Command::Bench { store, capture: true, width, height, .. } => {
            super::bench::capture(&store.unwrap_or_else(std::env::temp_dir), width, height)
        }
        Command::Bench { store, capture: false, clip: false, captures, width, height, raw } => {
            super::bench::compute()?;
            match store {
                Some(dir) => super::bench::store(&dir, captures, width, height, raw),
                None => Ok(()),
            }
        }
        Command::BenchPhase { phase, dir, captures, width, height, raw } => {
            super::bench::phase(&phase, &dir, captures, width, height, raw)
        }
        Command::Synth(args) => synth_cmd(args),
        Command::Eval(args) => evaluate(args),
        Command::Demo(args) => demo_cmd(args),
    }
}

/// `probelight demo`.
fn demo_cmd(args: DemoArgs) -> CliResult {
    let DemoArgs { out, captures } = args;
    let t0 = std::time::Instant::now();
    let bar = progress_bar("demo");
    let opts = DemoOptions { out: out.clone(), captures, scene: "still-life".into(), width: 400, height: 300 };
    // Each stage from its announcement to the next (a "trained …" line reports, it starts
    // nothing).
    let mut stages: Vec<(String, f64)> = Vec::new();
    let result = demo::run(
        &opts,
        |step| {
            if !step.starts_with("trained ") {
                stages.push((step.to_owned(), t0.elapsed().as_secs_f64()));
            }
            let line = format!("[{:6.1} s] {step}", t0.elapsed().as_secs_f64());
            // A hidden bar (output not a terminal) drops println: say it on stderr then.
            if bar.is_hidden() {
                eprintln!("{line}");
            } else {
                bar.println(line);
            }
        },
        advance(&bar),
    )?;
    bar.finish_and_clear();
    print!("{}", demo::format_report(&result.report));
    println!("\nrelit images: {}", out.join("relit").display());
    println!("contact sheet: {}", result.contact_sheet.display());
    println!("fidelity table: {}", result.table.display());
    let end = t0.elapsed().as_secs_f64();
    let took: Vec<String> = stages
        .iter()
        .enumerate()
        .map(|(i, (name, start))| {
            let next = stages.get(i + 1).map_or(end, |s| s.1);
            format!("{:.1} s {}", next - start, name.split(&[' ', ','][..]).next().unwrap_or(name))
        })
        .collect();
    println!("done in {end:.1} s ({})", took.join(", "));
    Ok(())
}

/// `probelight synth`.
fn synth_cmd(args: SynthArgs) -> CliResult {
    let SynthArgs { scene, captures, out, seed, width, height, bayer, ball, rig, extra_truth } = args;
    let bar = progress_bar("render");
    let opts = SynthOptions { scene, captures, width, height, seed, bayer, ball, rig, extra_truth };
    let o = synth::synthesize(&opts, &out, advance(&bar))?;
    bar.finish_and_clear();
    println!(
        "wrote {} frames and {} truth lights to {}; import with --probe-box {} --target-box {}",
        o.info.captures,
        o.truth.len(),
        out.display(),
        o.info.probe_box,
        o.info.target_box
    );
    Ok(())
}

/// `probelight import`.
fn import_dir(args: ImportArgs) -> CliResult {
    let ImportArgs { dir, probe_box, probe_dir, session, target_box, transfer, white } = args;
    let hints = probelight::camera::replay::hints(&dir);
    let recorded = hints.probe_box.zip(hints.target_box);
    let probe_box = match probe_box.as_deref() {
        None => None,
        Some("auto") => Some(None),
        Some(text) => Some(Some(Rect::parse_square(text)?)),
    };
    let (probe, target_box) = match (probe_box, probe_dir, recorded) {
        (b, Some(d), _) => (ProbeLocation::Separate { dir: d, probe_box: b.flatten() }, target_box),
        (Some(Some(b)), None, _) => (ProbeLocation::InFrame(b), target_box),
        (Some(None), None, _) => (ProbeLocation::FindInFrames, target_box),
        (None, None, Some((recorded_probe, recorded_target))) => {
            let target = target_box.unwrap_or(recorded_target);
            println!(
                "using the boxes recorded with {}: --probe-box {recorded_probe} --target-box {target}",
                dir.display()
            );
            (ProbeLocation::InFrame(recorded_probe), Some(target))
        }
        (None, None, None) => {
            return Err(
                "give --probe-box X,Y,SIZE (where the ball is in the frames), --probe-box auto or --probe-dir DIR"
                    .into(),
            )
        }
    };
    let finding = probe == ProbeLocation::FindInFrames;
    let bar = progress_bar("import");
    let imported = import::import(
        &dir,
        &session,
        &ImportOptions { probe, target_box, transfer, focal_px: hints.focal_px, white },
        advance(&bar),
    )?;
    bar.finish_and_clear();
    let s = imported.session;
    println!(
        "imported {} captures of {}x{} into {}",
        s.captures.len(),
        s.manifest.width,
        s.manifest.height,
        session.display()
    );
    if let (true, Some(bx)) = (finding, s.manifest.probe_box) {
        println!("found the ball at {bx} (X,Y,W,H; correct it with --probe-box X,Y,SIZE if it is off)");
    }
    if let Some(w) = imported.white {
        println!(
            "white: code {}, where a {}-bit sensor written into 16-bit files clips (the largest code of {} of {} frames sampled, piled up in each); what sits there is relit as clipped (--white 65535 keeps the files' own)",
            w.code, w.bits, w.piled, w.sampled
        );
    }
    if let Some(p) = imported.plateau {
        println!(
            "note: {} samples of {} sit at code {}, its largest, below the format's 65535; if the sensor clips there, import again with --white {} so those pixels are relit as clipped",
            p.samples,
            p.frame.display(),
            p.code,
            p.code
        );
    }
    Ok(())
}

/// `probelight train`.
fn train_cmd(args: TrainArgs) -> CliResult {
    let TrainArgs { session, rank, ball, directions, rgb_factors } = args;
    let s = Session::open_read_only(&session)?;
    let calibration = CalibOptions { preset: ball, directions, ..CalibOptions::default() };
    let opts = TrainOptions { rank, calibration, mosaic: !rgb_factors, ..TrainOptions::default() };
    let report = train::train(&s, &opts)?;
    print_calibration(&report.calibration);
    super::route::print_route(&report.calibration, report.route_seconds);
    let m = &report.meta;
    if m.rank_curve.is_empty() {
        println!("η = {:.2e} σ₁² by leave-one-out over the captures ({:.2} s)", report.loo_eta, report.eta_seconds);
    } else {
        let best = m.rank_curve.iter().map(|p| p.loo).fold(f64::INFINITY, f64::min);
        let curve: Vec<String> =
            m.rank_curve.iter().map(|p| format!("{}: {:+.2} dB", p.rank, 10.0 * (best / p.loo).log10())).collect();
        println!(
            "rank {} and η = {:.2e} σ₁² chosen by leave-one-out over the captures (ranks up to {}; error against the best rank: {}; {:.2} s)",
            m.k,
            report.loo_eta,
            report.rank_cap,
            curve.join(", "),
            report.eta_seconds
        );
    }
    println!(
        "trained {} captures: rank {} (per channel {:?}, variance kept {}), prior {:.1} ms, factors {:.2} s ({} rows a band{})",
        m.n,
        m.k,
        m.ranks,
        m.energy.iter().map(|e| format!("{:.4}", e)).collect::<Vec<_>>().join("/"),
        report.prior_seconds * 1e3,
        report.factor_seconds,
        report.band_rows,
        if m.mosaic.is_some() { ", in the sensor's mosaic: one value a sample" } else { "" }
    );
    if let Some(eta) = m.clip_eta {
        let clip = m.clip.map(|c| c.fraction() * 100.0).unwrap_or(0.0);
        let what = if m.mosaic.is_some() { "samples" } else { "pixels" };
        println!(
            "clipped values ({clip:.1} % of {what} clip in some capture) predicted at η = {eta:.2e} σ₁² (least shortfall below the clipped values, {:.2} s)",
            report.clip_eta_seconds
        );
    }
    if let Some(best) = twofold::choose(&m.eta_curve).map(|p| p.psnr) {
        println!(
            "session η = {:.2e} σ₁² for `relight`, by two-fold cross-validation along its route (each half of the captures relit from the other: mean PSNR {best:.2} dB; leave-one-out's η {:.2e} scores {:.2} dB; {:.2} s)",
            report.session_eta,
            report.loo_eta,
            twofold::psnr_near(&m.eta_curve, report.loo_eta).unwrap_or(f64::NAN),
            report.fold_seconds
        );
    } else {
        let why = match &report.eta_by {
            SessionEtaBy::HalvesUnusable(e) => {
                format!("two-fold cross-validation could not learn a half's prior: {e}")
            }
            _ => "too few captures to split".to_owned(),
        };
        println!("session η = {:.2e} σ₁² for `relight` (leave-one-out: {why})", report.session_eta);
    }
    Ok(())
}

/// `probelight export`.
/// `probelight sweep`.
fn sweep_cmd(args: SweepArgs) -> CliResult {
    let SweepArgs { board, session, camera, probe_box, target_box, captures, realtime, allow_unlocked_exposure } = args;
    let probe_box = match probe_box.as_deref() {
        None => super::sweep::BoxChoice::Default,
        Some("auto") => super::sweep::BoxChoice::Auto,
        Some(text) => super::sweep::BoxChoice::Given(Rect::parse_square(text)?),
    };
    super::sweep::run(super::sweep::SweepArgs {
        board,
        session,
        camera,
        probe_box,
        target_box,
        captures,
        realtime,
        allow_unlocked_exposure,
    })
}

/// `probelight eval`.
fn evaluate(args: EvalArgs) -> CliResult {
    let EvalArgs { session, eta, lp } = args;
    let s = Session::open_read_only(&session)?;
    let trained = Trained::load(&s)?;
    if let Some(path) = lp {
        let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let lights = known_lights::parse_lp(&text, &path)?;
        let dirs = known_lights::directions_for(&s, &lights, &path)?;
        let report = known_lights::evaluate(&s, &trained, &dirs, &CalibOptions::default())?;
        print!("{}", report.table());
        println!("(PSNR over the relit region after one best gain; each route sees only the other captures)");
        return Ok(());
    }
    let report = eval::evaluate(&s, &trained, eta)?;
    print!("{}", demo::format_report(&report));
    // Training chose the session's η; a given one replaces it.
    if let eval::LooEta::Given(given) = eta {
        eval::record_session_eta(&s, given)?;
        println!("\nrecorded η = {given:.2e} for `relight --eta session`");
    }
    Ok(())
}

fn print_calibration(cal: &SessionCalibration) {
    if let Some(c) = cal.circle {
        println!(
            "probe outline: centre {:.2},{:.2} radius {:.2} px{} (captured box {})",
            c.cx,
            c.cy,
            c.r,
            cal.outline_rms_px.map(|r| format!(", edge RMS {r:.2} px")).unwrap_or_else(|| ", not refined".into()),
            cal.captured_box.map(|b| b.to_string()).unwrap_or_default()
        );
    }
    println!("{} ({:.1} s)", cal.ball.summary(), cal.seconds);
    if let Some(d2) = cal.typed_light_misfit {
        println!(
            "a typed --light of a capture's estimated light misses {:.1} % of its probe (RMS); under --eta gcv, --light and --envmap are fitted no closer",
            100.0 * d2.sqrt()
        );
    }
    if let Some(g) = cal.typed_light_gain {
        if cal.exposure() == g {
            println!("--light is rendered at {g:.3} of the fitted lights' median power: the captures' exposure");
        } else {
            println!(
                "--light is rendered at the fitted lights' median power (the measured gain {g:.3} is not used: a disc misses this ball's light shapes)"
            );
        }
    }
}

/// A progress callback `(done, total)` that moves `bar`.
pub(super) fn advance(bar: &indicatif::ProgressBar) -> impl FnMut(usize, usize) + '_ {
    move |i, n| {
        bar.set_length(n as u64);
        bar.set_position(i as u64);
    }
}

pub(super) fn progress_bar(what: &'static str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix:>8} [{bar:40}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_prefix(what);
    bar
}

fn serve(
    board_path: &std::path::Path,
    console: Option<String>,
    sessions: Option<std::path::PathBuf>,
    camera: Option<String>,
    listen: Vec<String>,
) -> CliResult {
    use probelight::appliance::notify::Notifier;
    use probelight::appliance::{serve, Appliance};
    use probelight::console::transport::{ConsoleIo, SerialConsole, StdioConsole};
    use std::sync::atomic::AtomicBool;
    use std::sync::Arc;
    let board = probelight::board::Board::load(board_path)?;
    let spec = match camera {
        Some(c) => c.parse()?,
        None => board.camera_spec()?,
    };
    let sessions = sessions.unwrap_or_else(|| board.storage.sessions.clone());
    let device = console.unwrap_or_else(|| board.console.device.clone());
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, stop.clone())?;
    }
    let indicator = probelight::hw::open_indicator(&board.indicator)?;
    let mut button = probelight::hw::open_button(&board.button)?;
    let baud = board.console.baud;
    let mut io: Box<dyn ConsoleIo> = if device == "stdin" {
        Box::new(StdioConsole::default())
    } else {
        let (console, err) = SerialConsole::open(&device, baud);
        if let Some(e) = err {
            tracing::warn!(
                "console {device}: {e} (is the service user in the `dialout` group?); running without it, trying again every {} s",
                probelight::console::transport::REOPEN.as_secs()
            );
        }
        Box::new(console)
    };
    let listen = match &listen[..] {
        [] => board.web.listen.clone(),
        [none] if none == "none" => Vec::new(),
        given => given.to_vec(),
    };
    let token = board.web.token.clone();
    let mut app = Appliance::new(board, sessions.clone(), spec, indicator)?;
    let (mut live, page) = super::web::start_for_serve(&mut app, &sessions, &listen, token)?;
    let mut notifier = Notifier::from_env();
    let result = serve::run(&mut app, io.as_mut(), button.as_mut(), &mut notifier, &stop, live.as_mut());
    if let Some(p) = page {
        p.shutdown();
    }
    result?;
    Ok(())
}
