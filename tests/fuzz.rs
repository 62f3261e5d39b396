//! Bounded mutation fuzzing, run as ordinary tests: the console (line editor and command parser)
//! with hostile byte streams, and the readers of images, frames, the manifest and the capture log
//! with damaged files derived from valid ones. Inputs come from a seeded generator, so a failure
//! is reproducible from its seed; `PROBELIGHT_FUZZ_ITERS` multiplies the rounds for a longer run.
//! Anything that ever made one of them panic is kept in `tests/fuzz-regressions/` and replayed
//! first.
//!
//! Invariants: nothing panics; the console answers every line with exactly one `ok …` or
//! `err CODE …` line, whatever the chunking; a reader returns a value or an error.

mod common;

use probelight::base::transfer::Transfer;
use probelight::base::LinearImage;
use probelight::image_io;
use probelight::session::{frame::FrameReader, CaptureMeta, Session};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use probelight::rng::Rng;

fn rounds(base: usize) -> usize {
    let k = std::env::var("PROBELIGHT_FUZZ_ITERS").ok().and_then(|v| v.parse::<usize>().ok()).unwrap_or(1);
    base * k.max(1)
}

fn regressions(kind: &str) -> Vec<Vec<u8>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz-regressions").join(kind);
    let mut files: Vec<PathBuf> =
        std::fs::read_dir(&dir).map(|rd| rd.filter_map(|e| e.ok()).map(|e| e.path()).collect()).unwrap_or_default();
    files.retain(|p| !p.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.')));
    files.sort();
    files.iter().map(|p| std::fs::read(p).unwrap()).collect()
}

/// Damages `seed` in one to four ways: bit flips, bytes set to edge values, a cut, a copied
/// run, random bytes inserted.
fn mutate(seed: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut v = seed.to_vec();
    for _ in 0..1 + rng.below(4) {
        if v.is_empty() {
            v.push(rng.next_u64() as u8);
        }
        match rng.below(5) {
            0 => {
                let i = rng.below(v.len());
                v[i] ^= 1 << rng.below(8);
            }
            1 => {
                let i = rng.below(v.len());
                v[i] = [0x00, 0xff, 0x7f, 0x80][rng.below(4)];
            }
            2 => {
                let at = rng.below(v.len() + 1);
                v.truncate(at);
            }
            3 => {
                let a = rng.below(v.len());
                let len = rng.below(64.min(v.len() - a) + 1);
                let run: Vec<u8> = v[a..a + len].to_vec();
                let at = rng.below(v.len() + 1);
                v.splice(at..at, run);
            }
            _ => {
                let at = rng.below(v.len() + 1);
                let junk: Vec<u8> = (0..1 + rng.below(16)).map(|_| rng.next_u64() as u8).collect();
                v.splice(at..at, junk);
            }
        }
    }
    v
}

use common::console_replies as console_out;

/// Pieces a hostile or confused sender sends.
const PIECES: &[&[u8]] = &[
    b"status",
    b"help",
    b"sweep start",
    b"sweep stop",
    b"relight light 0 1 1 40",
    b"relight envmap ",
    b"probe box 1 2 3 4",
    b"session select ",
    b"session delete ",
    b"eta 1e-3",
    b"eta nan",
    b"train rank 99999999999",
    b"config set echo off",
    b" ",
    b"\t",
    b"\r",
    b"\n",
    b"\r\n",
    b"\x1b[",
    b"\x1b[A",
    b"\x1bO",
    b"\x1b[1;5C",
    b"\x03",
    b"\x7f",
    b"\x08",
    b"\x00",
    b"\xff",
    b"\xc3",
    b"\xa9",
    b"\xe2\x82\xac",
    b"\xf0\x9f",
    b"../../etc/passwd",
    b"-1",
    b"inf",
    b"1e309",
    b"0x10",
];

#[test]
fn the_console_answers_every_line_once_whatever_it_is_sent() {
    let mut rng = Rng::new(0x9e37_79b9_7f4a_7c15);
    let mut inputs: Vec<Vec<u8>> = regressions("console");
    for _ in 0..rounds(3000) {
        let mut input = Vec::new();
        for _ in 0..1 + rng.below(24) {
            if rng.below(40) == 0 {
                // A run longer than any line the console takes.
                input.extend(std::iter::repeat_n(b'a' + rng.below(26) as u8, 300 + rng.below(900)));
            } else {
                input.extend_from_slice(PIECES[rng.below(PIECES.len())]);
            }
        }
        inputs.push(input);
    }
    for (n, input) in inputs.iter().enumerate() {
        let whole = catch_unwind(|| console_out(&[input])).unwrap_or_else(|_| panic!("input {n} panics: {input:?}"));
        let text = String::from_utf8(whole.clone()).unwrap_or_else(|_| panic!("input {n}: replies are not UTF-8"));
        assert!(text.is_empty() || text.ends_with("\r\n"), "input {n}: {text:?}");
        for line in text.split_terminator("\r\n") {
            assert!(line.starts_with("ok") || line.starts_with("err "), "input {n}: reply {line:?}");
            assert!(!line.contains('\r') && !line.contains('\n') && line.len() < 4096, "input {n}: {line:?}");
        }
        // No more replies than line ends, and the same replies however the bytes arrive.
        let ends = input.iter().filter(|&&b| b == b'\r' || b == b'\n').count();
        let overlong = input.split(|&b| b == b'\r' || b == b'\n').filter(|l| l.len() > 256).count();
        assert!(text.matches("\r\n").count() <= ends + overlong, "input {n}: {text:?}");
        let cut = rng.below(input.len() + 1);
        let (a, b) = input.split_at(cut);
        assert_eq!(console_out(&[a, b]), whole, "input {n}: split at {cut} changes the replies");
    }
}

#[test]
fn the_command_parser_refuses_or_accepts_any_line_without_panicking() {
    let mut rng = Rng::new(42);
    let words: Vec<&str> = "relight light envmap probe box session select delete sweep start stop continuous n train rank eta auto gcv loo help status config set echo on off 0 1 -1 1e-3 nan inf 1e400 4294967296 x ../ é"
        .split(' ')
        .collect();
    for _ in 0..rounds(20_000) {
        let line: Vec<&str> = (0..rng.below(8)).map(|_| words[rng.below(words.len())]).collect();
        let line = line.join(" ");
        let parsed = catch_unwind(|| probelight::console::command::parse(&line));
        assert!(parsed.is_ok(), "parse panics on {line:?}");
    }
}

/// Valid images of every format read, written by the project's own writers and the image crate.
fn image_seeds(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut img = LinearImage::new(12, 9);
    for (i, x) in img.data.iter_mut().enumerate() {
        *x = (i % 17) as f32 / 16.0;
    }
    let mut seeds = Vec::new();
    for ext in ["png", "tif", "ppm", "exr"] {
        let p = dir.join(format!("seed.{ext}"));
        image_io::save_linear(&p, &img).unwrap();
        seeds.push((ext.to_owned(), std::fs::read(&p).unwrap()));
    }
    let rgb = image::RgbImage::from_fn(12, 9, |x, y| image::Rgb([(x * 20) as u8, (y * 25) as u8, 99]));
    for (ext, format) in [("jpg", image::ImageFormat::Jpeg), ("png", image::ImageFormat::Png)] {
        let mut out = std::io::Cursor::new(Vec::new());
        rgb.write_to(&mut out, format).unwrap();
        seeds.push((ext.to_owned(), out.into_inner()));
    }
    let hdr = image::Rgb32FImage::from_fn(12, 9, |x, y| image::Rgb([x as f32 * 0.1, y as f32 * 0.2, 1.5]));
    let mut out = std::io::Cursor::new(Vec::new());
    image::DynamicImage::ImageRgb32F(hdr).write_to(&mut out, image::ImageFormat::Hdr).unwrap();
    seeds.push(("hdr".to_owned(), out.into_inner()));
    seeds
}

#[test]
fn damaged_images_are_refused_or_read_never_a_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let seeds = image_seeds(tmp.path());
    let mut rng = Rng::new(7);
    let mut cases: Vec<(String, Vec<u8>)> = regressions("image").into_iter().map(|b| ("bin".to_owned(), b)).collect();
    for _ in 0..rounds(1500) {
        let (ext, seed) = &seeds[rng.below(seeds.len())];
        cases.push((ext.clone(), mutate(seed, &mut rng)));
    }
    for (n, (ext, bytes)) in cases.iter().enumerate() {
        let path = PathBuf::from(format!("case-{n}.{ext}"));
        let result = catch_unwind(|| image_io::decode(&path, bytes, Transfer::Auto, None));
        match result {
            Err(_) => panic!("case {n} ({ext}, {} bytes) panics; keep it in tests/fuzz-regressions/image", bytes.len()),
            Ok(Ok(img)) => {
                assert_eq!(img.data.len(), img.width as usize * img.height as usize * 3, "case {n}");
                assert!(img.data.iter().all(|x| x.is_finite()), "case {n}: non-finite values accepted");
            }
            Ok(Err(e)) => assert!(e.to_string().contains(&format!("case-{n}")), "case {n}: {e}"),
        }
    }
}

#[test]
fn damaged_sessions_open_or_say_why_never_a_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let good = tmp.path().join("good");
    let manifest = probelight::session::Manifest {
        format_version: probelight::session::FORMAT_VERSION,
        width: 16,
        height: 12,
        probe_box: Some(probelight::base::Rect { x: 0, y: 0, w: 8, h: 8 }),
        target_box: None,
        transfer: Transfer::Linear,
        source: "fuzz".into(),
        truth: None,
        focal_px: None,
        exposure_unlocked: false,
    };
    let mut s = Session::create(&good, manifest).unwrap();
    let mut frame = LinearImage::new(16, 12);
    frame.data.iter_mut().enumerate().for_each(|(i, x)| *x = (i % 9) as f32 / 8.0);
    let probe = vec![0.25f32; probelight::base::PROBE_LEN];
    for _ in 0..3 {
        s.add_capture(&frame, &probe, CaptureMeta::default()).unwrap();
    }
    let files = ["manifest.json", "captures.log", "frames/000002.plf", "probes/000001.ppm"];
    let originals: Vec<Vec<u8>> = files.iter().map(|f| std::fs::read(good.join(f)).unwrap()).collect();
    let mut rng = Rng::new(99);
    let work = tmp.path().join("work");
    copy_dir(&good, &work);
    for round in 0..rounds(400) {
        let which = rng.below(files.len());
        let damaged = mutate(&originals[which], &mut rng);
        std::fs::write(work.join(files[which]), &damaged).unwrap();
        let opened = catch_unwind(AssertUnwindSafe(|| {
            let s = Session::open(&work)?;
            for i in 0..s.captures.len() {
                // Either reads or says why; the log's CRCs guard the frames.
                let _ = s.frame_reader(i).and_then(|mut r| Ok(r.read_all()?));
                let _ = s.probe(i);
            }
            let _ = FrameReader::open(&work.join("frames/000002.plf"), vec![]).and_then(|mut r| r.read_all());
            Ok::<usize, probelight::session::SessionError>(s.captures.len())
        }));
        match opened {
            Err(_) => panic!("round {round}: damaged {} ({} bytes) panics", files[which], damaged.len()),
            Ok(Ok(n)) => assert!(n <= 3, "round {round}: {n} captures from 3"),
            Ok(Err(e)) => assert!(!e.to_string().is_empty()),
        }
        std::fs::write(work.join(files[which]), &originals[which]).unwrap();
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.path().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), &target).unwrap();
        }
    }
}
