//! What a new user types: the binary's arguments, outputs and error messages, on the recorded
//! 16-capture fixture.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn probelight(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_probelight")).args(args).current_dir(dir).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A trained session of the recorded fixture in `dir/s` (imported with the boxes its scene.json
/// records, since none are given).
fn trained(dir: &Path) {
    let fixture = root().join("tests/fixtures/still-life-16");
    let out = probelight(dir, &["import", fixture.to_str().unwrap(), "--session", "s"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(String::from_utf8_lossy(&out.stdout).contains("using the boxes recorded"), "{out:?}");
    let out = probelight(dir, &["train", "s", "--rank", "8"]);
    assert!(out.status.success(), "{}", stderr(&out));
}

#[test]
fn outputs_are_what_common_readers_take_and_errors_name_the_users_paths() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    trained(dir);
    let light = ["relight", "s", "--light", "-0.3,0.7,0.6:20"];
    // Binary PPM, P6 with a 16-bit maxval.
    let out = probelight(dir, &[&light[..], &["--out", "x.ppm"]].concat());
    assert!(out.status.success(), "{}", stderr(&out));
    let ppm = std::fs::read(dir.join("x.ppm")).unwrap();
    assert!(ppm.starts_with(b"P6") && String::from_utf8_lossy(&ppm[..20]).contains("65535"), "{:?}", &ppm[..20]);
    // A linear PNG says it is linear (gAMA 1.0, cHRM); the preview says sRGB.
    let out = probelight(dir, &[&light[..], &["--out", "x.png"]].concat());
    assert!(out.status.success(), "{}", stderr(&out));
    let png = std::fs::read(dir.join("x.png")).unwrap();
    let gama = png.windows(4).position(|w| w == b"gAMA").expect("a gAMA chunk");
    assert_eq!(u32::from_be_bytes(png[gama + 4..gama + 8].try_into().unwrap()), 100_000, "gamma 1.0");
    assert!(png.windows(4).any(|w| w == b"cHRM"));
    let preview = std::fs::read(dir.join("x.preview.png")).unwrap();
    assert!(preview.windows(4).any(|w| w == b"sRGB"));
    // JPEG to share.
    let out = probelight(dir, &[&light[..], &["--out", "x.jpg"]].concat());
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(&std::fs::read(dir.join("x.jpg")).unwrap()[..2], &[0xFF, 0xD8]);
    // A directory that does not exist is named as the user gave it, not as a temporary file.
    let out = probelight(dir, &[&light[..], &["--out", "nodir/y.png"]].concat());
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains("nodir/y.png") && !err.contains(".tmp"), "{err}");
    let out = probelight(dir, &[&light[..], &["--out", "y.bmp"]].concat());
    assert!(stderr(&out).contains("y.bmp") && stderr(&out).contains(".jpg"), "{}", stderr(&out));
}

#[test]
fn a_light_from_below_the_table_is_left_out_and_said_so() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    trained(dir);
    let mean = |name: &str| {
        let img = probelight::image_io::load(&dir.join(name), probelight::base::transfer::Transfer::Linear).unwrap();
        img.data.iter().map(|&x| f64::from(x)).sum::<f64>() / img.data.len() as f64
    };
    // From above, in the sweep: relit, and nothing said about it.
    let out = probelight(dir, &["relight", "s", "--light", "-0.3,0.7,0.6", "--out", "above.exr"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(!stderr(&out).contains("left out"), "{}", stderr(&out));
    // From under the table the ball rests on: no capture was lit from there. The light is cut,
    // the probe written beside the output is black, the object is left dark, and the user is told.
    let out = probelight(dir, &["relight", "s", "--light", "0.2,-1,0.3", "--out", "below.exr"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(err.contains("100 % of this light") && err.contains("left out"), "{err}");
    assert_eq!(mean("below.probe.png"), 0.0);
    let (above, below) = (mean("above.exr"), mean("below.exr"));
    assert!(above > 0.01 && below < 0.02 * above, "{above} {below}");
}

#[test]
fn bad_arguments_are_refused_with_what_to_give() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    // Rank 0 would train rank 1 and overwrite the factors.
    let out = probelight(dir, &["train", "s", "--rank", "0"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--rank"), "{}", stderr(&out));
    // An unknown η lists what is accepted, `session` first.
    let out = probelight(dir, &["relight", "s", "--light", "0,1,1", "--eta", "banana", "--out", "x.png"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("`session`") && stderr(&out).contains("`gcv`"), "{}", stderr(&out));
    // Options that contradict or do nothing are refused, naming both.
    let out = probelight(dir, &["relight", "s", "--light", "0,1,1", "--yaw", "30", "--out", "x.png"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--yaw") && stderr(&out).contains("--envmap"), "{}", stderr(&out));
    let clip = ["relight", "s", "--light", "0,1,1", "--clip-aware", "restricted", "--no-clip-aware", "--out", "x.png"];
    let out = probelight(dir, &clip);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--no-clip-aware") && stderr(&out).contains("--clip-aware"), "{}", stderr(&out));
    // `auto` read as "the best the program can do" and was not: refused, naming what to say.
    for args in
        [&["relight", "s", "--light", "0,1,1", "--eta", "auto", "--out", "x.png"][..], &["eval", "s", "--eta", "auto"]]
    {
        let out = probelight(dir, args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains("retired"), "{args:?}: {}", stderr(&out));
    }
    // A target box outside the frame is called a target box.
    let fixture = root().join("tests/fixtures/still-life-16");
    let out = probelight(
        dir,
        &[
            "import",
            fixture.to_str().unwrap(),
            "--session",
            "t",
            "--probe-box",
            "71,37,23,23",
            "--target-box",
            "50,0,67,72",
        ],
    );
    assert!(!out.status.success());
    assert!(stderr(&out).contains("target box 50,0,67,72"), "{}", stderr(&out));
    assert!(!dir.join("t").exists(), "a refused import leaves no session");
    // A folder with no recorded boxes asks for them.
    std::fs::create_dir(dir.join("photos")).unwrap();
    let out = probelight(dir, &["import", "photos", "--session", "u"]);
    assert!(stderr(&out).contains("--probe-box"), "{}", stderr(&out));
}

#[test]
fn a_reader_that_stops_early_ends_the_command_quietly() {
    let tmp = tempfile::tempdir().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_probelight"))
        .args(["synth", "--captures", "3", "--width", "80", "--height", "60", "--out"])
        .arg(tmp.path().join("cap"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // the reader is gone before anything is printed
    let out = child.wait_with_output().unwrap();
    let err = stderr(&out);
    assert!(!err.contains("panicked") && !err.contains("failed printing"), "{err}");
    use std::os::unix::process::ExitStatusExt;
    assert!(out.status.success() || out.status.signal() == Some(libc::SIGPIPE), "{:?}", out.status);
}

#[test]
fn a_frame_too_small_for_the_ball_is_refused_with_the_size_that_works() {
    let tmp = tempfile::tempdir().unwrap();
    let out = probelight(tmp.path(), &["synth", "--captures", "3", "--width", "40", "--height", "30", "--out", "cap"]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(err.contains("render at least") && !err.contains("panicked"), "{err}");
    assert!(!tmp.path().join("cap").exists(), "nothing is written");
}

#[test]
fn a_capture_repeated_in_a_small_session_scores_finite_and_eta_stays_on_the_grid() {
    let tmp = tempfile::tempdir().unwrap();
    let fixture = root().join("tests/fixtures/still-life-16");
    let frames = tmp.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    for i in 1..=10 {
        std::fs::copy(fixture.join(format!("frame_{i:04}.ppm")), frames.join(format!("frame_{i:04}.ppm"))).unwrap();
    }
    // The same photograph twice: held out, it is reproduced exactly by its twin.
    std::fs::copy(fixture.join("frame_0003.ppm"), frames.join("frame_0011.ppm")).unwrap();
    let dir = tmp.path();
    let out = probelight(
        dir,
        &["import", "frames", "--session", "s", "--probe-box", "71,37,23,23", "--target-box", "0,0,67,72"],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let out = probelight(dir, &["train", "s", "--rank", "8"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let session_eta = || {
        let s = probelight::session::Session::open_read_only(&dir.join("s")).unwrap();
        probelight::pipeline::relight::trained::Trained::load(&s).unwrap().meta.session_eta
    };
    let trained_eta = session_eta();
    let out = probelight(dir, &["eval", "s"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(!text.contains("inf") && !text.contains("NaN"), "{text}");
    let chosen = text.lines().find(|l| l.contains("(LOO-chosen)")).expect("a chosen η");
    let eta: f64 = chosen.split("η=").nth(1).unwrap().split_whitespace().next().unwrap().parse().unwrap();
    assert!((1e-6..=1.0).contains(&eta), "η {eta} outside the grid the table shows: {text}");
    // `eval` keeps the η training chose for `relight`; a given one replaces it.
    assert_eq!(session_eta(), trained_eta);
    let out = probelight(dir, &["eval", "s", "--eta", "0.02"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("recorded η = 2.00e-2"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert_eq!(session_eta(), Some(0.02));
}

#[test]
fn a_sweep_over_a_recording_takes_its_frame_size_and_ends_done_when_it_runs_out() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    // The sim board's camera is 96x72; this recording is 120x90 and shorter than the board's sweep.
    let out = probelight(dir, &["synth", "--captures", "4", "--width", "120", "--height", "90", "--out", "cap"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let board = root().join("board/sim.toml");
    let out =
        probelight(dir, &["sweep", "--board", board.to_str().unwrap(), "--session", "s", "--camera", "replay:cap"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stderr(&out).contains("ran out after 4 frames"), "{}", stderr(&out));
    let s = probelight::session::Session::open(&dir.join("s")).unwrap();
    assert_eq!((s.manifest.width, s.manifest.height, s.captures.len()), (120, 90, 4));
    // The recording's camera and ground truth come along, as `import` and the demo keep them:
    // calibration sees the ball in perspective and `eval` scores against the truth.
    assert!(s.manifest.focal_px.is_some_and(|f| f > 0.0), "{:?}", s.manifest.focal_px);
    assert!(s.manifest.truth.as_ref().is_some_and(|t| t.join("lights.json").exists()), "{:?}", s.manifest.truth);
}

#[test]
fn probe_pictures_are_cropped_to_the_ball_never_squashed() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let fixture = root().join("tests/fixtures/still-life-16");
    let fx = fixture.to_str().unwrap();
    let run = |args: &[&str]| {
        let out = probelight(dir, args);
        assert!(out.status.success(), "{args:?}: {}", stderr(&out));
    };
    // The frames themselves as the probe pictures (96x72, not square), with the ball's box.
    run(&["import", fx, "--session", "inframe", "--probe-box", "71,37,23,23"]);
    run(&["import", fx, "--session", "boxed", "--probe-dir", fx, "--probe-box", "71,37,23,23"]);
    run(&["import", fx, "--session", "found", "--probe-dir", fx]);
    let open = |name: &str| probelight::session::Session::open(&dir.join(name)).unwrap();
    let (a, b, c) = (open("inframe"), open("boxed"), open("found"));
    for i in 0..a.captures.len() {
        // The same box in the same pictures: the same probe, bit for bit.
        assert_eq!(a.probe(i).unwrap(), b.probe(i).unwrap(), "capture {i}");
        // Found by the ball finder: close to it (the box found differs by a pixel or two).
        let (pa, pc) = (a.probe(i).unwrap(), c.probe(i).unwrap());
        let num: f32 = pa.iter().zip(&pc).map(|(x, y)| (x - y).powi(2)).sum();
        let den: f32 = pa.iter().map(|x| x * x).sum();
        assert!((num / den).sqrt() < 0.1, "capture {i}: {}", (num / den).sqrt());
    }
    // A box that is not square would squash the ball: refused, with what to give.
    let out =
        probelight(dir, &["import", fx, "--session", "squashed", "--probe-dir", fx, "--probe-box", "71,37,23,30"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("not square"), "{}", stderr(&out));
    assert!(!dir.join("squashed").exists());
}

#[test]
fn bench_capture_reports_the_stored_bytes_of_a_raw_capture_and_the_rate_they_allow() {
    let tmp = tempfile::tempdir().unwrap();
    let out =
        probelight(tmp.path(), &["bench", "--capture", "--width", "512", "--height", "384", "--store", "scratch"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let bytes = |prefix: &str| -> u64 {
        let line = text
            .lines()
            .find(|l| l.trim_start().starts_with(prefix))
            .unwrap_or_else(|| panic!("no `{prefix}` in {text}"));
        line.rsplit(' ').next().unwrap().parse().unwrap_or_else(|e| panic!("{line}: {e}"))
    };
    let whole = bytes("bytes per 512x384 capture:");
    let half = bytes("bytes per 512x384 capture with a half-frame target box:");
    let packed = 512 * 384 * 3 / 2;
    // Coded below its 12-bit packing (itself a quarter of 16-bit RGB), and a half-frame box
    // keeps about half of that.
    assert!(whole < packed, "{whole} bytes against {packed} packed");
    assert!(half < whole * 6 / 10 && half > whole / 4, "{half} of {whole}");
    for rate in ["10", "20", "40"] {
        assert!(text.contains(&format!("sustained rate at {rate} MB/s")), "{text}");
    }
    assert!(text.contains("measured over 6"), "{text}");
    assert!(!tmp.path().join("scratch/bench-capture.plf").exists(), "the scratch frame is removed");
}

/// The package's board file on a machine that is no Raspberry Pi (this one, CI's): `board` says
/// so and how to mend it, with the exit status the service unit does not restart on.
#[test]
fn board_auto_off_a_raspberry_pi_is_a_configuration_error_that_says_what_to_do() {
    if std::path::Path::new(probelight::board::select::MODEL_PATH).exists() {
        return; // a device tree: this machine may be a Pi, whose profile `auto` would pick
    }
    let tmp = tempfile::tempdir().unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let conf = std::fs::read_to_string(root.join("debian/board.toml"))
        .unwrap()
        .replace("/usr/share/probelight/board", &root.join("board").display().to_string());
    std::fs::write(tmp.path().join("board.toml"), conf).unwrap();
    let out = probelight(tmp.path(), &["board", "--board", "board.toml"]);
    assert_eq!(out.status.code(), Some(78), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(err.contains("not a Raspberry Pi") && err.contains("board = \"rpi5\""), "{err}");
    std::fs::write(
        tmp.path().join("board.toml"),
        std::fs::read_to_string(tmp.path().join("board.toml")).unwrap().replace("\"auto\"", "\"rpi4\""),
    )
    .unwrap();
    let out = probelight(tmp.path(), &["board", "--board", "board.toml"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.starts_with("board rpi4") && text.contains("/dev/gpiomem ") && text.contains("DeviceAllow=char-gpiochip"),
        "{text}"
    );
}

/// The ball's box on the command line is a square by its side, or found: `--probe-box auto` on
/// frames without their scene.json finds the ball where the recording put it.
#[test]
fn import_takes_the_balls_box_by_its_side_or_finds_it() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let cap = dir.join("cap");
    std::fs::create_dir(&cap).unwrap();
    for e in std::fs::read_dir(root().join("tests/fixtures/still-life-16")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "ppm") {
            std::fs::copy(&p, cap.join(p.file_name().unwrap())).unwrap();
        }
    }
    let out = probelight(dir, &["import", "cap", "--session", "found", "--probe-box", "auto"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let line = text.lines().find(|l| l.starts_with("found the ball at ")).unwrap_or_else(|| panic!("{text}"));
    let b: Vec<i64> =
        line["found the ball at ".len()..].split(' ').next().unwrap().split(',').map(|v| v.parse().unwrap()).collect();
    // The recording's ball: the box (71, 37) with side 23 (its scene.json, which import never saw).
    let (cx, cy) = (b[0] as f64 + b[2] as f64 / 2.0, b[1] as f64 + b[3] as f64 / 2.0);
    assert!((cx - 82.5).abs() <= 3.0 && (cy - 48.5).abs() <= 3.0 && b[2] == b[3], "{line}");

    let out = probelight(dir, &["import", "cap", "--session", "given", "--probe-box", "71,37,23"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let manifest = std::fs::read_to_string(dir.join("given/manifest.json")).unwrap();
    let m: serde_json::Value = serde_json::from_str(&manifest).unwrap();
    assert_eq!(m["probe_box"], serde_json::json!({"x": 71, "y": 37, "w": 23, "h": 23}));

    let out = probelight(dir, &["import", "cap", "--session", "bad", "--probe-box", "71,37"]);
    assert!(!out.status.success() && stderr(&out).contains("X,Y,SIZE"), "{}", stderr(&out));
}

/// `photo` (a 16-bit PPM) rewritten as a 16-bit PNG at `times` its exposure, with an eXIf chunk
/// recording `exposure` as a camera does (ExposureTime, a rational in seconds).
fn png_with_exposure(photo: &Path, times: f32, out: &Path, exposure: (u32, u32)) {
    let img = image::open(photo).unwrap().into_rgb16();
    let (w, h) = img.dimensions();
    let bytes: Vec<u8> =
        img.as_raw().iter().flat_map(|&v| ((f32::from(v) * times).min(65535.0).round() as u16).to_be_bytes()).collect();
    let field = exif::Field {
        tag: exif::Tag::ExposureTime,
        ifd_num: exif::In::PRIMARY,
        value: exif::Value::Rational(vec![exif::Rational { num: exposure.0, denom: exposure.1 }]),
    };
    let mut blob = std::io::Cursor::new(Vec::new());
    let mut writer = exif::experimental::Writer::new();
    writer.push_field(&field);
    writer.write(&mut blob, false).unwrap();
    let mut enc = png::Encoder::new(std::io::BufWriter::new(std::fs::File::create(out).unwrap()), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Sixteen);
    let mut png = enc.write_header().unwrap();
    png.write_chunk(png::chunk::ChunkType(*b"eXIf"), blob.get_ref()).unwrap();
    png.write_image_data(&bytes).unwrap();
    png.finish().unwrap();
}

#[test]
fn a_bracket_of_probe_photos_is_merged_with_its_times_from_exif_or_as_given() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    trained(dir);
    let photo = root().join("tests/fixtures/still-life-16/truth/held-out-wide_frame.ppm");
    // The photo 20× overexposed at 1/15 s, and at 1/60 and 1/240 s.
    for (name, times, t) in [("a.png", 20.0, (1, 15)), ("b.png", 5.0, (1, 60)), ("c.png", 1.25, (1, 240))] {
        png_with_exposure(&photo, times, &dir.join(name), t);
    }
    let relight = |photos: &str, extra: &[&str]| {
        probelight(dir, &[&["relight", "s", "--probe-photo", photos, "--out", "o.png"][..], extra].concat())
    };
    let alone = relight("a.png", &[]);
    assert!(alone.status.success(), "{}", stderr(&alone));
    let said = String::from_utf8_lossy(&alone.stdout).into_owned();
    assert!(said.contains("taken as lower bounds of the light"), "{said}");
    assert!(stderr(&alone).contains("cells of the probe photo are clipped"), "{}", stderr(&alone));
    // The times from EXIF: the bracket fills in the clipped cells, so fewer are left, if any.
    let from_exif = relight("a.png,b.png,c.png", &[]);
    assert!(from_exif.status.success(), "{}", stderr(&from_exif));
    let clipped = |o: &Output| -> usize {
        let err = stderr(o);
        err.split("warning: ").nth(1).and_then(|w| w.split(' ').next()).and_then(|n| n.parse().ok()).unwrap_or(0)
    };
    assert!(
        clipped(&alone) >= 4 && clipped(&from_exif) * 4 < clipped(&alone),
        "{} then {}",
        stderr(&alone),
        stderr(&from_exif)
    );
    let exif_image = std::fs::read(dir.join("o.png")).unwrap();
    // The same times given: the same image. Wrong counts and files without times are refused.
    let given = relight("a.png,b.png,c.png", &["--exposures", "1/15,1/60,1/240"]);
    assert!(given.status.success(), "{}", stderr(&given));
    assert_eq!(std::fs::read(dir.join("o.png")).unwrap(), exif_image);
    let short = relight("a.png,b.png,c.png", &["--exposures", "1/15,1/60"]);
    assert!(stderr(&short).contains("3 photos and 2 times"), "{}", stderr(&short));
    let ppm = photo.to_str().unwrap().to_owned();
    let no_time = relight(&format!("a.png,{ppm}"), &[]);
    assert!(
        stderr(&no_time).contains("records no exposure time") && stderr(&no_time).contains("--exposures"),
        "{}",
        stderr(&no_time)
    );
    let bad = relight("a.png,b.png", &["--exposures", "1/15,-2"]);
    assert!(stderr(&bad).contains("seconds > 0"), "{}", stderr(&bad));
    let alone_times = probelight(dir, &["relight", "s", "--light", "0,0,1", "--exposures", "1", "--out", "o.png"]);
    assert!(stderr(&alone_times).contains("--probe-photo"), "{}", stderr(&alone_times));
}

#[test]
fn the_store_bench_prints_the_factor_bytes_and_the_relight_for_scripts() {
    let tmp = tempfile::tempdir().unwrap();
    let (w, h) = (128u32, 96u32);
    let size = ["--captures", "24", "--width", "128", "--height", "96"];
    let mut text = String::new();
    for phase in ["setup", "train", "relight"] {
        let mut args = vec!["bench-phase", phase, "--raw", "--dir", "scratch"];
        args.extend(size);
        let out = probelight(tmp.path(), &args);
        assert!(out.status.success(), "{phase}: {}", stderr(&out));
        text += &String::from_utf8_lossy(&out.stdout);
    }
    let value = |prefix: &str| -> f64 {
        let line = text
            .lines()
            .find(|l| l.trim_start().starts_with(prefix))
            .unwrap_or_else(|| panic!("no `{prefix}` in {text}"));
        line[line.find(':').unwrap() + 1..].split_whitespace().next().unwrap().parse().unwrap()
    };
    // What a relight streams: the raw session's factors in its mosaic, `B` at the rank trained
    // (n − 1 = 23, stored as 24) over every sample (128 wide: two phases of 64, whole blocks of
    // 8), and `Ī` in f32, one value a sample: a third of three channels a pixel.
    let k = 24.0;
    let samples = f64::from(w * h);
    assert_eq!(value("factor bytes:"), samples * k * 2.0 + samples * 4.0, "{text}");
    assert!(value(&format!("relight {w}x{h}:")) > 0.0, "{text}");
    let first: f64 = std::fs::read_to_string(tmp.path().join("scratch/first-image.seconds")).unwrap().parse().unwrap();
    assert!(first > 0.0 && tmp.path().join("scratch/relit.png").exists());
}
