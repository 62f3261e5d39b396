//! Probe calibration on a synthetic sweep: the refined outline, the `.lp` export, synthetic
//! probes relit with the calibrated ball against the ground truth.

use probelight::base::transfer::Transfer;
use probelight::pipeline::calib;
use probelight::pipeline::import::{self, ImportOptions, ProbeLocation};
use probelight::pipeline::relight::{self, EtaChoice, ProbeSource, RelightOptions, Trained};
use probelight::pipeline::train::{self, TrainOptions};
use probelight::pipeline::{eval, known_lights, rti};
use probelight::probe::calibrate::{BallPreset, CalibOptions};
use probelight::probe::geometry::Circle;
use probelight::synth::{self, scene::Scene, SynthOptions};

fn options() -> TrainOptions {
    TrainOptions {
        rank: train::Rank::Fixed(24),
        calibration: CalibOptions { fit_captures: 24, light_iterations: 100, ..CalibOptions::default() },
        ..TrainOptions::default()
    }
}

/// Intersection over union of the pixels inside `c` and the ball's own pixels in the scene.
fn pixel_iou(width: u32, height: u32, c: &Circle) -> f64 {
    let scene = Scene::named("still-life", width, height).unwrap();
    let (mut inter, mut union) = (0u32, 0u32);
    for y in 0..height {
        for x in 0..width {
            let ball = scene.intersect(scene.eye, scene.ray(x, y)).is_some_and(|(i, _)| scene.objects[i].is_probe);
            let inside = (f64::from(x) + 0.5 - c.cx).hypot(f64::from(y) + 0.5 - c.cy) <= c.r;
            inter += u32::from(ball && inside);
            union += u32::from(ball || inside);
        }
    }
    f64::from(inter) / f64::from(union)
}

#[test]
fn a_synthetic_sweep_calibrates_its_ball_and_relights_synthetic_lights() {
    let tmp = tempfile::tempdir().unwrap();
    let cap = tmp.path().join("cap");
    let opts = SynthOptions {
        scene: "still-life".into(),
        captures: 28,
        width: 240,
        height: 180,
        seed: 11,
        bayer: false,
        ball: BallPreset::Snooker,
        rig: Default::default(),
        extra_truth: 0,
    };
    let out = synth::synthesize(&opts, &cap, |_, _| {}).unwrap();
    // A rough box, as the ball finder gives one: off by a few pixels and too small.
    let exact = out.info.probe_box;
    let rough = probelight::base::Rect { x: exact.x + 3, y: exact.y.saturating_sub(2), w: exact.w - 5, h: exact.h - 5 };
    let imp = ImportOptions {
        probe: ProbeLocation::InFrame(rough),
        target_box: Some(out.info.target_box),
        transfer: Transfer::Linear,
        focal_px: probelight::camera::replay::hints(&cap).focal_px,
        white: None,
    };
    let session = import::import(&cap, &tmp.path().join("s"), &imp, |_, _| {}).unwrap().session;
    assert!(session.manifest.focal_px.is_some(), "the recording's focal length reaches the manifest");
    let report = train::train(&session, &options()).unwrap();
    let cal = &report.calibration;

    // The outline: refined from the rough box to the ball. The ball images as an ellipse (it sits
    // off the optical axis): the best any circle reaches here is a pixel IoU of 0.972.
    let fitted = cal.circle.unwrap();
    let (iou, before) = (pixel_iou(240, 180, &fitted), pixel_iou(240, 180, &Circle::inscribed(rough)));
    let exact_iou = pixel_iou(240, 180, &Circle::inscribed(exact));
    assert!(
        iou >= 0.955 && iou > exact_iou,
        "IoU {iou:.3} (rough box {before:.3}, exact box {exact_iou:.3}): {fitted:?}"
    );
    assert!(cal.outline_rms_px.unwrap() < 0.6, "{:?}", cal.outline_rms_px);
    // The sphere itself, as the cone of rays from the camera: its axis within a quarter pixel of
    // the true centre's (the contact with the floor, left in, moved it by 0.6 px here).
    let scene = Scene::named("still-life", 240, 180).unwrap();
    let (centre, radius) = scene
        .objects
        .iter()
        .find_map(|o| match (o.is_probe, &o.shape) {
            (true, probelight::synth::scene::Shape::Sphere { centre, radius }) => Some((*centre, *radius)),
            _ => None,
        })
        .unwrap();
    let to: Vec<f64> = (0..3).map(|k| centre[k] - scene.eye[k]).collect();
    let dist = to.iter().map(|x| x * x).sum::<f64>().sqrt();
    let cone = cal.cone.expect("a focal length gives the cone");
    let cos = (0..3).map(|k| cone.axis[k] * to[k] / dist).sum::<f64>().clamp(-1.0, 1.0);
    let focal = cal.focal_px.unwrap();
    let off_px = cos.acos() * focal;
    assert!(off_px < 0.25, "cone axis {off_px:.2} px off the ball's centre: {cone:?}");
    assert!(((radius / dist).asin() - cone.alpha).abs() * focal < 0.25, "{cone:?}");

    // A black varnished ball: dark diffuse, a sharp lobe, and the model explains the probes.
    let ball = &cal.ball;
    assert_eq!(ball.preset, BallPreset::Snooker, "{}", ball.summary());
    let albedo = ball.albedo().unwrap();
    assert!(albedo.iter().all(|&a| a > 0.005 && a < 0.06), "{}", ball.summary());
    assert!(ball.explained > 0.98, "{}", ball.summary());
    assert_eq!(ball.lights.len(), 28);
    // The sweep lit the ball from the walls in front, above the table: the lit region holds
    // every capture's direction and none from below the table or behind the backdrop, and a
    // map is kept whole in it and fades out over the reach margin past it.
    use probelight::probe::light_estimate::in_region;
    assert!(!ball.region.is_empty(), "the lit region is bounded");
    assert!(ball.lights.iter().all(|l| in_region(&ball.region, l.direction)));
    for below in [[0.0, -0.5, 0.87], [0.5, -0.3, 0.81], [0.0, 0.5, -0.87]] {
        let d = probelight::base::Vec3::from(below).normalize();
        assert!(!in_region(&ball.region, d), "{below:?} lies outside what the sweep lit");
    }
    let set = probelight::probe::directions::DirectionSet::fibonacci(512);
    let (cut, kept) = ball.covered(&set, &vec![[1.0f32; 3]; set.len()]);
    assert!(kept > 0.05 && kept < 0.5, "a uniform map keeps {kept} of its power");
    let margin = ball.reach_margin();
    for (d, r) in set.dirs.iter().zip(&cut) {
        if in_region(&ball.region, *d) {
            assert_eq!(r[0], 1.0, "{d:?} lies in the lit region");
        } else if !probelight::probe::light_estimate::near_region(&ball.region, *d, margin) {
            assert_eq!(r[0], 0.0, "{d:?} lies past the reach margin");
        } else {
            assert!(r[0] < 1.0, "{d:?} lies past the lit region: {}", r[0]);
        }
    }

    // The captures for RTI tools, read as they read them: the count, then `filename x y z` with
    // the file beside the `.lp`; each names an image that opens at the session's size, in
    // capture order, with a unit direction.
    let lp = tmp.path().join("rti/s.lp");
    let export = rti::export(&session, cal, &lp, rti::ImageFormat::Jpg, |_, _| {}).unwrap();
    let text = std::fs::read_to_string(&lp).unwrap();
    let mut lines = text.lines();
    let count: usize = lines.next().unwrap().trim().parse().unwrap();
    let rows: Vec<&str> = lines.collect();
    assert_eq!((count, rows.len(), export.images.len()), (28, 28, 28));
    for (i, row) in rows.iter().enumerate() {
        let parts: Vec<&str> = row.split_whitespace().collect();
        assert_eq!(parts.len(), 4, "{row}");
        assert_eq!(parts[0], format!("s_{:04}.jpg", i + 1));
        let img = image::open(lp.parent().unwrap().join(parts[0])).unwrap();
        assert_eq!((img.width(), img.height()), (session.manifest.width, session.manifest.height));
        let d: Vec<f64> = parts[1..].iter().map(|x| x.parse().unwrap()).collect();
        assert!((d.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-4, "{row}");
        assert!(d.iter().zip(cal.ball.lights[i].direction.iter()).all(|(a, b)| (a - b).abs() < 1e-5), "{row}");
    }
    // Exporting there again refuses, naming what it would overwrite, and changes nothing.
    let err = rti::export(&session, cal, &lp, rti::ImageFormat::Jpg, |_, _| {}).unwrap_err().to_string();
    assert!(err.contains("s.lp exists"), "{err}");
    assert_eq!(std::fs::read_to_string(&lp).unwrap(), text);
    // 16-bit linear for fitting on linear data: the pixels are the frame's own, to 1/65535.
    let png = tmp.path().join("rti16/s.lp");
    let export16 = rti::export(&session, cal, &png, rti::ImageFormat::Png, |_, _| {}).unwrap();
    let img = image::open(&export16.images[3]).unwrap().to_rgb16();
    let frame = session.frame_reader(3).unwrap().read_all().unwrap();
    let worst = img
        .as_raw()
        .iter()
        .zip(&frame.data)
        .map(|(&c, &v)| (c as f32 / 65535.0 - v.clamp(0.0, 1.0)).abs())
        .fold(0f32, f32::max);
    assert!(worst <= 0.5 / 65535.0 + 1e-6, "a 16-bit export differs from the frame by {worst}");

    // Synthetic lights and maps against the truth: scored (the demo's fidelity table has them).
    let trained = Trained::load(&session).unwrap();
    assert!(trained.meta.session_eta.is_some());
    // A typed light's probe is measured against the captured ones: its error is real, not zero.
    let d2 = cal.typed_light_misfit.expect("measured at calibration");
    assert!(d2 > 1e-5 && d2 < 1.0, "δ² = {d2}");
    // The exposure of a typed light is measured too; it is used only where the disc renders the
    // captured probes' shape closely (a matte ball), not on this glossy one.
    let g = cal.typed_light_gain.expect("measured at calibration");
    assert!(g > 0.5 && g < 2.0, "gain {g}");
    assert_eq!(cal.exposure() == g, d2.sqrt() < calib::EXPOSURE_MISFIT, "exposure {} gain {g}", cal.exposure());
    let table = eval::evaluate(&session, &trained, eval::LooEta::Chosen).unwrap();
    for light in &table.truth {
        let is_synthetic = out.truth.iter().any(|t| t.name == light.light && (t.light.is_some() || t.envmap.is_some()));
        for row in [eval::SYNTHETIC_ROW, eval::SYNTHETIC_DEFAULT_ROW] {
            let synthetic = light.scores.iter().find(|s| s.method == row).unwrap().psnr;
            assert_eq!(!synthetic.is_nan(), is_synthetic, "{}: {row}", light.light);
            assert!(!is_synthetic || synthetic.is_finite(), "{}: {row}", light.light);
        }
    }

    // In probe space the calibrated ball, seen from where the camera sees it, matches a photo of
    // the same light far better than the built-in ball seen head-on and scaled to the mean
    // probe's energy (what relighting did before calibration).
    let keep = calib::ball_rows(&session, trained.calibration.as_ref().unwrap());
    let mask = probelight::probe::mask_indices();
    let rel_err = |a: &[f32], b: &[f32]| {
        let (mut e, mut n) = (0.0, 0.0);
        for (_, &cell) in mask.iter().enumerate().filter(|(j, _)| keep[*j]) {
            for c in 0..3 {
                e += f64::from(a[cell * 3 + c] - b[cell * 3 + c]).powi(2);
                n += f64::from(b[cell * 3 + c]).powi(2);
            }
        }
        (e / n).sqrt()
    };
    for t in out.truth.iter().filter(|t| t.light.is_some()) {
        let spec = t.light.unwrap();
        let photo = relight::probe_grid(&session, &trained, &ProbeSource::Photo(cap.join(&t.frame))).unwrap();
        // The calibrated model ball's render (whatever route `train` chose for typed lights).
        let mut model = trained.clone();
        if let Some(cal) = model.calibration.as_mut() {
            cal.typed_route = None;
        }
        let ours = relight::probe_grid(
            &session,
            &model,
            &ProbeSource::Light { direction: spec.direction, spread_deg: spec.spread_deg },
        )
        .unwrap();
        let set = probelight::probe::directions::DirectionSet::fibonacci(2048);
        let mut old = probelight::probe::ball::render_ball(
            &probelight::probe::brdf::Material::SNOOKER_BALL,
            &set,
            &set.disc_light(spec.direction.into(), spec.spread_deg.to_radians(), [1.0; 3], 1.0),
        );
        let mean: f64 = trained.priors.iter().map(|p| p.mean.iter().sum::<f64>()).sum();
        let have: f64 = old.iter().map(|&x| f64::from(x)).sum();
        old.iter_mut().for_each(|x| *x *= (mean / have) as f32);
        let (new_err, old_err) = (rel_err(&ours, &photo), rel_err(&old, &photo));

        assert!(
            new_err < 0.4 && new_err < 0.5 * old_err,
            "{}: probe error {new_err:.3} (built-in ball {old_err:.3}); {}",
            t.name,
            ball.summary()
        );
    }

    // `relight --light` writes the probe it used, rendered with the calibrated ball.
    let source = ProbeSource::Light { direction: [-0.5, 0.7, 0.5], spread_deg: 0.0 };
    let grid = relight::probe_grid(&session, &trained, &source).unwrap();
    // By default it takes the session's leave-one-out η (photos take the two-fold one); under
    // `auto`, the discrepancy principle, never below leave-one-out's.
    let floor = trained.meta.rendered_eta().unwrap();
    assert_eq!(trained.meta.loo_eta, Some(floor));
    // Off the model ball, the route's own η, under either choice.
    let routed = trained.calibration.as_ref().and_then(|c| c.route_eta());
    for eta in [EtaChoice::Gcv, EtaChoice::Session] {
        let s = relight::solve_source(
            &session,
            &trained,
            &source,
            &grid,
            &RelightOptions { eta, ..RelightOptions::default() },
        )
        .unwrap();
        if let Some(v) = routed {
            assert!(s.solutions.iter().all(|x| (x.eta_relative - v).abs() <= 1e-12 * v), "{}", s.eta_by);
        }
    }
    // On the model ball:
    let mut trained = trained.clone();
    if let Some(cal) = trained.calibration.as_mut() {
        cal.typed_route = None;
    }
    let relight::Solved { solutions: auto, eta_by: which, sum, .. } = relight::solve_source(
        &session,
        &trained,
        &source,
        &grid,
        &RelightOptions { eta: EtaChoice::Gcv, ..RelightOptions::default() },
    )
    .unwrap();
    assert_eq!(sum, probelight::solver::SumRule::One, "a rendered probe keeps Σλ = 1");
    assert!(which.contains("discrepancy"), "{which}");
    assert!(auto.iter().all(|s| s.eta_relative >= floor && s.eta_relative <= 1.0), "η {}", auto[0].eta_relative);
    let relight::Solved { solutions: sols, eta_by: which, .. } =
        relight::solve_source(&session, &trained, &source, &grid, &RelightOptions::default()).unwrap();
    assert!(which.contains("leave-one-out"), "{which}");
    assert!(sols.iter().all(|s| (s.eta_relative - floor).abs() <= 1e-12 * floor), "η {}", sols[0].eta_relative);
    // One η for all channels, so the light's colour is not bent by the regularisation.
    assert!(sols.iter().all(|s| s.eta_relative == sols[0].eta_relative));
    let png = tmp.path().join("light.png");
    relight::relight_to_file(&session, &trained, &RelightOptions::default(), &sols, &png).unwrap();
    let probe = relight::write_probe(&png, &grid).unwrap();
    assert!(probe.ends_with("light.probe.png") && probe.exists());
    // An uncalibrated session says how to calibrate.
    std::fs::remove_file(session.dir.join(calib::FILE)).unwrap();
    let bare = Trained::load(&session).unwrap();
    let err = relight::probe_grid(&session, &bare, &source).unwrap_err();
    assert!(err.to_string().contains("probelight calibrate"), "{err}");
}

#[test]
fn a_dome_of_known_lights_is_found_and_relit_by_direction() {
    let tmp = tempfile::tempdir().unwrap();
    let cap = tmp.path().join("dome");
    let opts = SynthOptions {
        scene: "still-life".into(),
        captures: 12,
        width: 200,
        height: 150,
        seed: 5,
        bayer: false,
        ball: BallPreset::Chrome,
        rig: probelight::synth::rig::LightRig::Dome,
        extra_truth: 0,
    };
    let out = synth::synthesize(&opts, &cap, |_, _| {}).unwrap();
    let imp = ImportOptions {
        probe: ProbeLocation::InFrame(out.info.probe_box),
        target_box: Some(out.info.target_box),
        transfer: Transfer::Linear,
        focal_px: probelight::camera::replay::hints(&cap).focal_px,
        white: None,
    };
    let dir = tmp.path().join("s");
    import::import(&cap, &dir, &imp, |_, _| {}).unwrap();
    let session = probelight::session::Session::open(&dir).unwrap();
    let calibration =
        CalibOptions { preset: BallPreset::Chrome, directions: 512, light_iterations: 150, ..CalibOptions::default() };
    train::train(&session, &TrainOptions { rank: train::Rank::Fixed(11), calibration, ..TrainOptions::default() })
        .unwrap();
    let trained = Trained::load(&session).unwrap();

    // The synthetic capture wrote its true directions as an RTI light file; every capture is in it.
    let lp = cap.join("lights.lp");
    let lights = known_lights::parse_lp(&std::fs::read_to_string(&lp).unwrap(), &lp).unwrap();
    let truth = known_lights::directions_for(&session, &lights, &lp).unwrap();
    assert_eq!(truth.len(), 12);

    // Point lights on a mirror ball: each estimated direction within 5° of the true one.
    let cal = trained.calibration.as_ref().unwrap();
    for (i, (est, want)) in cal.ball.lights.iter().zip(&truth).enumerate() {
        let cos: f64 = est.direction.iter().zip(want).map(|(a, b)| a * b).sum();
        let deg = cos.clamp(-1.0, 1.0).acos().to_degrees();
        assert!(deg < 5.0, "capture {i}: estimated {:?}, true {want:?}, {deg:.1}° apart", est.direction);
    }

    // Leave-one-out by known direction: every route scored, and each of the informed routes
    // beats the mean of the other captures.
    let report = known_lights::evaluate(&session, &trained, &truth, &calibration).unwrap();
    assert!(report.psnr.iter().all(|r| r.len() == 12 && r.iter().all(|v| v.is_finite())));
    let mean = report.mean(4);
    for route in 0..3 {
        assert!(report.mean(route) > mean + 1.0, "{}\n{}", known_lights::ROUTES[route], report.table());
    }
    // `--light` is the row of the route `train` chose for typed lights, which is named in it.
    let own = match cal.route() {
        probelight::pipeline::typed_route::TypedRoute::Model => 5,
        probelight::pipeline::typed_route::TypedRoute::Learnt => 6,
        probelight::pipeline::typed_route::TypedRoute::Captured => 7,
    };
    assert_eq!(report.psnr[1], report.psnr[own]);
    assert!(report.table().contains(&format!("known direction ({})", cal.route().describe())));
    // A file that lists another capture set is refused with the capture it lacks.
    let other = tmp.path().join("other.lp");
    std::fs::write(&other, "1\nelsewhere.ppm 0 0 1\n").unwrap();
    let parsed = known_lights::parse_lp(&std::fs::read_to_string(&other).unwrap(), &other).unwrap();
    let err = known_lights::directions_for(&session, &parsed, &other).unwrap_err().to_string();
    assert!(err.contains("frame_0001.ppm"), "{err}");
}
