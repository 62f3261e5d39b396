//! V4L2 / UVC cameras through the `v4l` crate.
//!
//! Format negotiation prefers raw Bayer (demosaiced with the sensor profile), then YUYV, then
//! 24-bit RGB, then MJPEG, at the requested size (or the format the camera spec names,
//! `v4l:/dev/videoN@FOURCC`). Exposure and white balance are set manually through V4L2
//! controls; UVC reports no per-frame exposure, so after every frame the controls are read back
//! and reported as the frame's metadata, which the exposure lock then checks.
//!
//! A camera without an exposure control (`V4L2_CID_EXPOSURE_ABSOLUTE`; the kernel's `vivid`
//! has none) cannot hold its brightness over a sweep: it is refused
//! ([`CameraError::NoExposureControl`]) unless the settings allow an unlocked exposure. Gain
//! (with auto gain off) and white balance are set where the camera has them and read back.

use super::decode::{self, RawPacking};
use super::sensor_profile::{Cfa, SensorProfile};
use super::{Camera, CameraError, CameraSettings, Frame, FrameMeta, Pixels, RawMosaic};
use std::path::{Path, PathBuf};
use std::time::Duration;
use v4l::buffer::Type;
use v4l::control::{Control, Value};
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::{Device, FourCC};

// V4L2 control ids (linux/v4l2-controls.h).
const CID_EXPOSURE_AUTO: u32 = 0x009a_0901;
const CID_EXPOSURE_ABSOLUTE: u32 = 0x009a_0902; // units of 100 µs
const CID_AUTO_WHITE_BALANCE: u32 = 0x0098_090c;
const CID_RED_BALANCE: u32 = 0x0098_090e;
const CID_BLUE_BALANCE: u32 = 0x0098_090f;
const CID_AUTOGAIN: u32 = 0x0098_0912;
const CID_GAIN: u32 = 0x0098_0913;
const EXPOSURE_MANUAL: i64 = 1;

/// V4L2 gain codes per unit of analogue gain (drivers differ; 16 is the common fixed-point
/// choice, and 1.0 stays inside vivid's and most UVC cameras' 0–255 range).
const GAIN_UNIT: f64 = 16.0;

fn gain_code(gain: f64) -> i64 {
    (gain * GAIN_UNIT).round() as i64
}

#[derive(Clone, Copy)]
enum Encoding {
    Bayer(RawPacking, u32, Cfa),
    Yuyv,
    /// Packed 24-bit RGB; `true` for B, G, R byte order.
    Rgb24(bool),
    Mjpeg,
}

/// How a FourCC is decoded, if it can be.
fn encoding(fourcc: &[u8; 4]) -> Option<Encoding> {
    match fourcc {
        b"YUYV" => Some(Encoding::Yuyv),
        b"RGB3" => Some(Encoding::Rgb24(false)),
        b"BGR3" => Some(Encoding::Rgb24(true)),
        b"MJPG" => Some(Encoding::Mjpeg),
        other => bayer(other).map(|(p, b, c)| Encoding::Bayer(p, b, c)),
    }
}

pub struct V4lCamera {
    path: PathBuf,
    device: Device,
    profile: SensorProfile,
    stream: Option<v4l::io::mmap::Stream<'static>>,
    format: Option<(v4l::Format, Encoding)>,
    settings: Option<CameraSettings>,
    /// The FourCC the spec asks for, if any.
    want: Option<[u8; 4]>,
    /// Started without an exposure control (allowed by the settings).
    unlocked: bool,
    /// Gain was set (so it is read back into each frame's metadata).
    gain_set: bool,
    delivered: u64,
}

fn bayer(fourcc: &[u8; 4]) -> Option<(RawPacking, u32, Cfa)> {
    // 8-bit: RGGB BA81 (BGGR) GRBG GBRG; 10/12-bit in 16-bit containers: RG10 BG10 BA10 (GRBG)
    // GB10 …; 16-bit: RG16 BYR2 (BGGR) GR16 GB16; MIPI-packed: pRAA …
    let cfa_of = |s: &[u8]| match s {
        b"RG" => Some(Cfa::Rggb),
        b"BG" => Some(Cfa::Bggr),
        b"GR" | b"BA" => Some(Cfa::Grbg),
        b"GB" => Some(Cfa::Gbrg),
        _ => None,
    };
    match fourcc {
        b"RGGB" => Some((RawPacking::Eight, 8, Cfa::Rggb)),
        b"BGGR" | b"BA81" => Some((RawPacking::Eight, 8, Cfa::Bggr)),
        b"BYR2" => Some((RawPacking::Sixteen, 16, Cfa::Bggr)),
        b"GRBG" => Some((RawPacking::Eight, 8, Cfa::Grbg)),
        b"GBRG" => Some((RawPacking::Eight, 8, Cfa::Gbrg)),
        [a, b, b'1', b'0'] => cfa_of(&[*a, *b]).map(|c| (RawPacking::Sixteen, 10, c)),
        [a, b, b'1', b'2'] => cfa_of(&[*a, *b]).map(|c| (RawPacking::Sixteen, 12, c)),
        [a, b, b'1', b'6'] => cfa_of(&[*a, *b]).map(|c| (RawPacking::Sixteen, 16, c)),
        b"pRAA" => Some((RawPacking::Csi2P10, 10, Cfa::Rggb)),
        b"pBAA" => Some((RawPacking::Csi2P10, 10, Cfa::Bggr)),
        b"pRCC" => Some((RawPacking::Csi2P12, 12, Cfa::Rggb)),
        _ => None,
    }
}

impl V4lCamera {
    /// The format to capture in: the one the board asks for (refused when the camera does not
    /// offer it or it cannot be decoded), else the first raw Bayer, then YUYV, 24-bit RGB, MJPEG.
    fn pick_format(&self) -> Result<([u8; 4], Encoding), CameraError> {
        let available = self.device.enum_formats().map_err(|e| CameraError::Device(e.into()))?;
        let offered = |f: &[u8; 4]| available.iter().any(|d| &d.fourcc.repr == f);
        Ok(match self.want {
            Some(want) => {
                let enc = encoding(&want).ok_or_else(|| {
                    CameraError::Settings(format!("cannot decode {}", String::from_utf8_lossy(&want)).into())
                })?;
                if !offered(&want) {
                    let names: Vec<String> = available.iter().map(|d| d.fourcc.to_string()).collect();
                    return Err(CameraError::Settings(
                        format!(
                            "{} is not offered; the camera offers {}",
                            String::from_utf8_lossy(&want),
                            names.join(" ")
                        )
                        .into(),
                    ));
                }
                (want, enc)
            }
            None => available
                .iter()
                .find_map(|d| bayer(&d.fourcc.repr).map(|b| (d.fourcc.repr, Encoding::Bayer(b.0, b.1, b.2))))
                .or_else(|| {
                    [*b"YUYV", *b"RGB3", *b"BGR3", *b"MJPG"]
                        .into_iter()
                        .find(|f| offered(f))
                        .and_then(|f| encoding(&f).map(|e| (f, e)))
                })
                .ok_or_else(|| {
                    CameraError::Settings("the camera offers no raw Bayer, YUYV, 24-bit RGB or MJPEG format".into())
                })?,
        })
    }

    /// Locks what the camera lets us lock: the exposure (or, where allowed, records that it
    /// cannot), then gain and white balance where it has them.
    fn lock_controls(&mut self, settings: &CameraSettings) -> Result<(), CameraError> {
        let controls: Vec<u32> = self.device.query_controls().unwrap_or_default().iter().map(|c| c.id).collect();
        let has = |id: u32| controls.contains(&id);
        self.unlocked = false;
        if has(CID_EXPOSURE_ABSOLUTE) {
            if has(CID_EXPOSURE_AUTO) {
                self.set(CID_EXPOSURE_AUTO, EXPOSURE_MANUAL)?;
            }
            self.set(CID_EXPOSURE_ABSOLUTE, (settings.exposure_us / 100.0).round() as i64)?;
        } else if settings.allow_unlocked {
            tracing::warn!(camera = %self.describe(), "no exposure control: capturing with an unlocked exposure");
            self.unlocked = true;
        } else {
            return Err(CameraError::NoExposureControl {
                camera: self.describe(),
                control: "exposure_time_absolute (V4L2_CID_EXPOSURE_ABSOLUTE)",
            });
        }
        // Gain and white balance are optional; a camera without them keeps its fixed values.
        if has(CID_AUTOGAIN) {
            self.set(CID_AUTOGAIN, 0)?;
        }
        self.gain_set = has(CID_GAIN);
        if self.gain_set {
            self.set(CID_GAIN, gain_code(settings.analogue_gain))?;
        }
        if has(CID_AUTO_WHITE_BALANCE) {
            self.set(CID_AUTO_WHITE_BALANCE, 0)?;
        }
        if has(CID_RED_BALANCE) && has(CID_BLUE_BALANCE) {
            self.set(CID_RED_BALANCE, (settings.colour_gains[0] * 256.0).round() as i64)?;
            self.set(CID_BLUE_BALANCE, (settings.colour_gains[1] * 256.0).round() as i64)?;
        }
        Ok(())
    }

    pub fn open(path: &Path, profile: SensorProfile, want: Option<[u8; 4]>) -> Result<Self, CameraError> {
        if !path.exists() {
            return Err(CameraError::NoCamera {
                backend: "v4l",
                hint: format!(
                    "{} does not exist: plug in the camera, or check `ls /dev/video*` and the udev rules in board/",
                    path.display()
                ),
            });
        }
        let device = Device::with_path(path).map_err(|e| CameraError::NoCamera {
            backend: "v4l",
            hint: format!("cannot open {} ({e}); is the service user in the `video` group?", path.display()),
        })?;
        Ok(V4lCamera {
            path: path.to_owned(),
            device,
            profile,
            stream: None,
            format: None,
            settings: None,
            want,
            unlocked: false,
            gain_set: false,
            delivered: 0,
        })
    }

    fn set(&self, id: u32, value: i64) -> Result<(), CameraError> {
        self.device
            .set_control(Control { id, value: Value::Integer(value) })
            .map_err(|e| CameraError::Settings(format!("control {id:#x} = {value}: {e}").into()))
    }

    fn read(&self, id: u32) -> Option<i64> {
        match self.device.control(id).ok()?.value {
            Value::Integer(v) => Some(v),
            Value::Boolean(b) => Some(i64::from(b)),
            _ => None,
        }
    }
}

impl Camera for V4lCamera {
    fn start(&mut self, settings: &CameraSettings) -> Result<(), CameraError> {
        let pick = self.pick_format()?;
        let mut fmt = self.device.format().map_err(|e| CameraError::Device(e.into()))?;
        fmt.width = settings.width;
        fmt.height = settings.height;
        fmt.fourcc = FourCC::new(&pick.0);
        let got = self.device.set_format(&fmt).map_err(|e| CameraError::Settings(e.into()))?;
        if (got.width, got.height) != (settings.width, settings.height) {
            let sizes: Vec<String> = self
                .device
                .enum_framesizes(FourCC::new(&pick.0))
                .unwrap_or_default()
                .into_iter()
                .flat_map(|f| f.size.to_discrete())
                .map(|d| format!("{}x{}", d.width, d.height))
                .collect();
            return Err(CameraError::Settings(
                format!(
                    "asked for {}x{}, the camera gives {}x{} in {} (it offers {}); set width and height under [camera] in the board profile",
                    settings.width,
                    settings.height,
                    got.width,
                    got.height,
                    String::from_utf8_lossy(&pick.0),
                    if sizes.is_empty() { "no discrete sizes".to_owned() } else { sizes.join(" ") }
                )
                .into(),
            ));
        }
        self.lock_controls(settings)?;
        let mut stream = v4l::io::mmap::Stream::with_buffers(&self.device, Type::VideoCapture, 4)
            .map_err(|e| CameraError::Device(format!("cannot map buffers: {e}").into()))?;
        stream.set_timeout(Duration::from_secs(2));
        self.stream = Some(stream);
        self.format = Some((got, pick.1));
        self.settings = Some(*settings);
        Ok(())
    }

    fn next_frame(&mut self, _timeout: Duration) -> Result<Frame, CameraError> {
        let (fmt, enc) = self.format.ok_or(CameraError::NotStarted)?;
        let settings = self.settings.ok_or(CameraError::NotStarted)?;
        let stream = self.stream.as_mut().ok_or(CameraError::NotStarted)?;
        let (buf, md) = stream.next().map_err(|_| CameraError::Vanished { after: self.delivered })?;
        let data = &buf[..(md.bytesused as usize).min(buf.len())];
        let pixels = match enc {
            Encoding::Bayer(packing, bits, cfa) => {
                let raw = decode::unpack_raw(data, fmt.width, fmt.height, fmt.stride as usize, packing)
                    .ok_or_else(|| CameraError::Device("short raw frame".into()))?;
                let scale = f64::from(1u32 << bits) / f64::from(1u32 << self.profile.bits);
                let p = SensorProfile {
                    cfa,
                    bits,
                    black_level: self.profile.black_level * scale,
                    white_level: self.profile.white_level * scale,
                    ..self.profile.clone()
                };
                Pixels::Raw(RawMosaic {
                    width: fmt.width,
                    height: fmt.height,
                    codes: raw,
                    profile: p,
                    gains: settings.colour_gains,
                })
            }
            Encoding::Yuyv => Pixels::Rgb(
                decode::yuyv(data, fmt.width, fmt.height)
                    .ok_or_else(|| CameraError::Device("short YUYV frame".into()))?,
            ),
            Encoding::Rgb24(bgr) => Pixels::Rgb(
                decode::rgb24(data, fmt.width, fmt.height, fmt.stride as usize, bgr)
                    .ok_or_else(|| CameraError::Device("short RGB frame".into()))?,
            ),
            Encoding::Mjpeg => Pixels::Rgb(
                decode::mjpeg(data).map_err(|e| CameraError::Device(format!("bad MJPEG frame: {e}").into()))?,
            ),
        };
        let sequence = u64::from(md.sequence);
        let timestamp_ns = (md.timestamp.sec as u64) * 1_000_000_000 + (md.timestamp.usec as u64) * 1000;
        self.delivered += 1;
        let auto = self.read(CID_EXPOSURE_AUTO);
        let exposure = self.read(CID_EXPOSURE_ABSOLUTE).map(|v| v as f64 * 100.0);
        let meta = FrameMeta {
            sequence,
            timestamp_ns,
            // A camera back in auto exposure reports an exposure the lock will refuse.
            exposure_us: if auto.is_some_and(|a| a != EXPOSURE_MANUAL) { Some(f64::NAN) } else { exposure },
            analogue_gain: if self.gain_set { self.read(CID_GAIN).map(|g| g as f64 / GAIN_UNIT) } else { None },
            colour_gains: None,
        };
        Ok(Frame { pixels, meta })
    }

    fn stop(&mut self) -> Result<(), CameraError> {
        self.stream = None;
        Ok(())
    }

    fn describe(&self) -> String {
        format!("V4L2 camera {}", self.path.display())
    }

    fn exposure_locked(&self) -> bool {
        !self.unlocked
    }
}
