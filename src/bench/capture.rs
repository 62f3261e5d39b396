//! `probelight bench --capture`: what one capture costs the box, from the camera's buffer to a
//! durable file, and the capture rate a card's write speed allows.
//!
//! The frame is a 12-bit RGGB sensor frame of a white room under a hand-held spotlight: a
//! bright pool on dim walls, an object with texture, photon shot noise (a full well of
//! [`FULL_WELL`] electrons at white) and [`READ_NOISE`] electrons of read noise. Noise is what
//! a lossless code cannot remove, so its level sets the coded size; a real frame's figures
//! differ with its scene and gain.

use crate::base::transfer::{srgb8_table, srgb_encode8};
use crate::base::Rect;
use crate::camera::decode::{self, RawPacking};
use crate::camera::sensor_profile::{Cfa, SensorProfile};
use crate::camera::RawMosaic;
use crate::rng::Rng;
use crate::session::packed_frame::{self, Source};
use std::io::{self, Write};
use std::path::Path;
use std::time::{Duration, Instant};

/// Electrons at sensor white.
pub const FULL_WELL: f64 = 10_000.0;
/// Read noise, electrons RMS.
pub const READ_NOISE: f64 = 3.0;

/// A 12-bit sensor (black 256, white 4095), as the board's raw cameras are.
pub fn sensor() -> SensorProfile {
    SensorProfile {
        name: "bench 12-bit".into(),
        bits: 12,
        black_level: 256.0,
        white_level: 4095.0,
        cfa: Cfa::Rggb,
        colour_matrix: None,
    }
}

/// The spotlit room as the sensor records it (see the module docs), the spotlight's pool centred
/// at `spot` (fractions of the width and height).
pub fn sensor_frame(width: u32, height: u32, seed: u64, spot: (f64, f64)) -> RawMosaic {
    let profile = sensor();
    let mut rng = Rng::new(seed);
    let (w, h) = (f64::from(width), f64::from(height));
    let codes_per_e = (profile.white_level - profile.black_level) / FULL_WELL;
    let tint = [0.9, 1.0, 0.75];
    let codes = (0..width * height)
        .map(|i| {
            let (x, y) = (i % width, i / width);
            let (u, v) = (f64::from(x) / w, f64::from(y) / h);
            let spot = 0.55 * (-((u - spot.0).powi(2) + (v - spot.1).powi(2)) / 0.02).exp();
            let inside = (0.35..0.75).contains(&u) && (0.3..0.8).contains(&v);
            let texture = if inside { 0.5 + 0.5 * (40.0 * u).sin() * (23.0 * v).cos() } else { 0.35 };
            let linear = (0.03 + spot) * texture * tint[profile.cfa.colour_at(x, y)];
            let e = (linear * FULL_WELL).max(0.0);
            let noisy = e + rng.normal() * (e + READ_NOISE * READ_NOISE).sqrt();
            (profile.black_level + noisy * codes_per_e).round().clamp(0.0, profile.white_level) as u16
        })
        .collect();
    RawMosaic { width, height, codes, profile, gains: [1.0, 1.0] }
}

/// A writer that takes `n / rate` seconds for every `n` bytes, as a slow card does: a write
/// returns once the device has absorbed it, and time the device sat idle is not banked.
pub struct Throttled<W> {
    inner: W,
    rate: f64,
    free_at: Instant,
}

impl<W: Write> Throttled<W> {
    pub fn new(inner: W, rate: f64) -> Self {
        Throttled { inner, rate, free_at: Instant::now() }
    }
}

impl<W: Write> Write for Throttled<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.free_at = self.free_at.max(Instant::now()) + Duration::from_secs_f64(n as f64 / self.rate);
        if let Some(wait) = self.free_at.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

/// Median seconds of `reps` runs.
fn timed<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..reps.max(1) {
        let t0 = Instant::now();
        last = Some(f());
        times.push(t0.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], last.expect("at least one run"))
}

/// The median seconds of reading the stored frame `bytes` (written to `path`) back as the
/// factor pass does: the mosaic's values, 8 rows a band.
fn mosaic_read_seconds(path: &Path, bytes: &[u8], width: u32, height: u32) -> io::Result<f64> {
    std::fs::write(path, bytes)?;
    let (s, done) = timed(5, || -> Result<(), crate::session::frame::FrameError> {
        let mut r = packed_frame::PackedReader::open(path, None)?;
        let (mut values, mut clipped) = (vec![0.0f32; 8 * width as usize], vec![0u8; 8 * width as usize]);
        for y in (0..height).step_by(8) {
            let rows = 8.min(height - y) as usize * width as usize;
            r.read_mosaic(y, y + (rows / width as usize) as u32, 0, width, &mut values[..rows], &mut clipped[..rows])?;
        }
        std::hint::black_box(&values);
        Ok(())
    });
    done.map_err(io::Error::other)?;
    Ok(s)
}

/// The capture's lattice file ([`crate::session::lattice`]) over `region` of the frame written
/// from `raw` storing `rects`, formed from the mosaic in memory as the session forms it after
/// each capture.
fn lattice_file(raw: &RawMosaic, rects: &[Rect], region: Rect) -> Vec<u8> {
    use crate::session::lattice;
    let key = lattice::Key { stride: lattice::stride_for(region, lattice::LATTICE_PIXELS), region, frame_crc: 0 };
    let read = |y, row: &mut [f32], bits: &mut [u8]| {
        packed_frame::read_rows_of_mosaic(raw, rects, Rect { x: region.x, y, w: region.w, h: 1 }, row, bits).ok_or(())
    };
    lattice::bytes(key, read).unwrap_or_default()
}

/// The sustained capture rates at a few storage speeds, capture then store one after the
/// other: `cpu` seconds besides the coding, then each of the whole frame and the half-frame box
/// as (bytes stored, seconds to code).
fn sustained_rates(cpu: f64, [whole, half]: [(usize, f64); 2], emit: &mut impl FnMut(&str, String)) {
    for mb in [10.0, 20.0, 40.0] {
        let per = |(bytes, code): (usize, f64)| cpu + code + bytes as f64 / (mb * 1e6);
        let (w, h) = (1.0 / per(whole), 1.0 / per(half));
        emit(
            &format!("sustained rate at {mb:.0} MB/s of storage (capture then store, one after the other)"),
            format!("{w:.2} captures/s whole frame, {h:.2} with the half-frame box"),
        );
    }
}

/// What the lattice file of a capture storing `rects` costs: the seconds to form it over
/// `region`, its bytes, and the median write and fsync seconds in `dir`.
fn lattice_cost(dir: &Path, raw: &RawMosaic, rects: &[Rect], region: Rect) -> io::Result<(f64, Vec<u8>, (f64, f64))> {
    let (seconds, bytes) = timed(5, || lattice_file(raw, rects, region));
    let path = dir.join("bench-capture.lattice");
    let written = median_write(&path, &bytes, 5)?;
    let _ = std::fs::remove_file(&path);
    Ok((seconds, bytes, written))
}

/// Writes `bytes` to `path` and fsyncs it: (write seconds, fsync seconds).
fn write_synced(path: &Path, bytes: &[u8]) -> io::Result<(f64, f64)> {
    let t0 = Instant::now();
    let mut f = std::fs::File::create(path)?;
    f.write_all(bytes)?;
    let t1 = Instant::now();
    f.sync_all()?;
    Ok(((t1 - t0).as_secs_f64(), t1.elapsed().as_secs_f64()))
}

/// Runs the capture bench in `dir` (a scratch folder on the storage to measure), reporting each
/// figure through `emit(what, value)`.
pub fn run(dir: &Path, width: u32, height: u32, mut emit: impl FnMut(&str, String)) -> io::Result<()> {
    let raw = sensor_frame(width, height, 11, (0.3, 0.4));
    let size = format!("{width}x{height}");
    let full = Rect { x: 0, y: 0, w: width, h: height };
    // A target box over half the frame, and the ball beside it.
    let target = Rect { x: width / 4, y: 0, w: width / 2, h: height };
    let ball_side = height / 8;
    let ball = Rect { x: width / 16, y: height / 2, w: ball_side, h: ball_side };
    let half = packed_frame::stored_rects(width, height, Some(&[target, ball]));
    let encode = |rects: &[Rect]| {
        let mut bytes = Vec::new();
        packed_frame::write(&mut bytes, &Source::Bayer(&raw), rects).map(|_| bytes)
    };
    let (code_s, whole) = timed(5, || encode(&[full]));
    let whole = whole?;
    let (half_code_s, halved) = timed(5, || encode(&half));
    let halved = halved?;
    let ppm = 2 * 3 * u64::from(width) * u64::from(height) + 19;
    let packed = (u64::from(width) * u64::from(height) * 12).div_ceil(8);
    emit(&format!("bytes per {size} capture"), format!("{}", whole.len()));
    emit(&format!("bytes per {size} capture with a half-frame target box"), format!("{}", halved.len()));
    emit(
        "against",
        format!(
            "16-bit RGB PPM {ppm} (format 1), 12-bit packed without coding {packed} ({:.2} of packed coded)",
            whole.len() as f64 / packed as f64
        ),
    );

    eight_bit_camera(&raw, full, &size, &mut emit)?;

    // The camera's buffer (16-bit little-endian containers, as V4L2 gives RG12) to codes.
    let buffer: Vec<u8> = raw.codes.iter().flat_map(|c| c.to_le_bytes()).collect();
    let (unpack_s, _) =
        timed(5, || decode::unpack_raw(&buffer, width, height, 2 * width as usize, RawPacking::Sixteen));
    let (whole_demosaic_s, _) = timed(3, || raw.demosaic());
    let (demosaic_s, image) = timed(5, || raw.demosaic_within(ball));
    let (probe_s, _) = timed(5, || crate::probe::extract(&image, ball));
    let path = dir.join("bench-capture.plf");
    let decode_s = mosaic_read_seconds(&path, &whole, width, height)?;
    let (write_s, sync_s) = median_write(&path, &halved, 5)?;
    let (lattice_s, lattice, (lattice_write_s, lattice_sync_s)) = lattice_cost(dir, &raw, &half, target)?;
    let ms = |s: f64| format!("{:.1} ms", s * 1e3);
    emit("CPU per capture: unpack the camera's buffer", ms(unpack_s));
    emit("CPU per capture: demosaic the probe box (the probe is cropped from it)", ms(demosaic_s));
    emit("  (demosaicing the whole frame, as the appliance did before, takes", format!("{})", ms(whole_demosaic_s)));
    emit("CPU per capture: crop the probe", ms(probe_s));
    emit("CPU per capture: pack + code, whole frame", ms(code_s));
    emit("CPU per capture: pack + code, half-frame target box", ms(half_code_s));
    emit("CPU per capture: read + decode the whole frame's mosaic, 8 rows a band (what training reads)", ms(decode_s));
    emit(
        "CPU per capture: training's lattice of the half-frame capture, from the mosaic in memory",
        format!("{} ({} bytes)", ms(lattice_s), lattice.len()),
    );
    emit(
        &format!("write + fsync of the half-frame capture and its lattice file to {}", dir.display()),
        format!("{} + {}, {} + {}", ms(write_s), ms(sync_s), ms(lattice_write_s), ms(lattice_sync_s)),
    );
    let cpu = unpack_s + demosaic_s + probe_s + half_code_s + lattice_s;
    // Capture then store, one after the other: the CPU before coding, the coding, the bytes.
    let before_code = unpack_s + demosaic_s + probe_s + lattice_s;
    let coded = [(whole.len() + lattice.len(), code_s), (halved.len() + lattice.len(), half_code_s)];
    sustained_rates(before_code, coded, &mut emit);
    // The figure checked for real: captures through a writer held to 20 MB/s, fsynced each.
    let measured = throttled_rate(&raw, (ball, &half, target), &buffer, &path, || encode(&half), 20e6, 6)?;
    let stored = (halved.len() + lattice.len()) as f64;
    let predicted = 1.0 / (cpu + stored / 20e6 + write_s + sync_s + lattice_write_s + lattice_sync_s);
    emit(
        "checked: half-frame captures through a writer held to 20 MB/s, fsynced",
        format!("{measured:.2} captures/s measured over 6, {predicted:.2} predicted"),
    );
    let _ = std::fs::remove_file(&path);
    Ok(())
}

/// The median write and fsync times (s) of `bytes` to `path` over `times` writes.
fn median_write(path: &Path, bytes: &[u8], times: usize) -> io::Result<(f64, f64)> {
    let (mut write_s, mut sync_s) = (Vec::new(), Vec::new());
    for _ in 0..times {
        let (w, s) = write_synced(path, bytes)?;
        write_s.push(w);
        sync_s.push(s);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Ok((median(&mut write_s), median(&mut sync_s)))
}

/// An 8-bit camera (YUYV, MJPEG) of the same size and scene: sRGB codes, decoded as the camera
/// backends decode them; and the same frame with one value off the codes, which keeps it at 16
/// bits as every RGB frame was before.
fn eight_bit_camera(raw: &RawMosaic, full: Rect, size: &str, emit: &mut impl FnMut(&str, String)) -> io::Result<()> {
    let table = srgb8_table();
    let mut rgb8 = raw.demosaic();
    rgb8.data.iter_mut().for_each(|v| *v = table[usize::from(srgb_encode8(*v))]);
    let encode_rgb = |img: &crate::base::LinearImage| {
        let mut bytes = Vec::new();
        packed_frame::write(&mut bytes, &Source::Rgb(img), &[full]).map(|_| bytes)
    };
    let (code8_s, eight) = timed(3, || encode_rgb(&rgb8));
    let eight = eight?;
    rgb8.data[0] += 1e-4;
    let (code16_s, sixteen) = timed(3, || encode_rgb(&rgb8));
    let sixteen = sixteen?;
    emit(
        &format!("bytes per {size} capture from an 8-bit RGB camera"),
        format!(
            "{} as 8-bit sRGB codes (check + code {:.1} ms), against {} at 16 bits ({:.1} ms)",
            eight.len(),
            code8_s * 1e3,
            sixteen.len(),
            code16_s * 1e3
        ),
    );
    Ok(())
}

/// Captures a second through a writer held to `rate` bytes a second, each fsynced: the buffer
/// unpacked, the ball demosaiced and cropped, the frame coded by `encode` (storing `half`), then
/// its lattice over `target` formed and written, over `count` captures.
fn throttled_rate(
    raw: &RawMosaic,
    (ball, half, target): (Rect, &[Rect], Rect),
    buffer: &[u8],
    path: &Path,
    encode: impl Fn() -> io::Result<Vec<u8>>,
    rate: f64,
    count: u32,
) -> io::Result<f64> {
    let (width, height) = (raw.width, raw.height);
    let t0 = Instant::now();
    for _ in 0..count {
        let _ = decode::unpack_raw(buffer, width, height, 2 * width as usize, RawPacking::Sixteen);
        let image = raw.demosaic_within(ball);
        let _ = crate::probe::extract(&image, ball);
        let bytes = encode()?;
        let mut out = Throttled::new(std::fs::File::create(path)?, rate);
        // In 64 kB writes, as the session's buffered writer makes them.
        for chunk in bytes.chunks(1 << 16) {
            out.write_all(chunk)?;
        }
        out.inner.sync_all()?;
        let lattice = lattice_file(raw, half, target);
        let mut out = Throttled::new(std::fs::File::create(path.with_extension("lattice"))?, rate);
        for chunk in lattice.chunks(1 << 16) {
            out.write_all(chunk)?;
        }
        out.inner.sync_all()?;
    }
    let _ = std::fs::remove_file(path.with_extension("lattice"));
    Ok(f64::from(count) / t0.elapsed().as_secs_f64())
}
