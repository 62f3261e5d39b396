//! libcamera sensors through the `libcamera` crate (0.3, against libcamera 0.3.x).
//!
//! libcamera's camera borrows its manager, so one thread owns both for the camera's whole life
//! and hands decoded frames over a channel. The sweep asks for the raw stream where the sensor
//! offers one and sets AeEnable off, a fixed ExposureTime and AnalogueGain, AwbEnable off and fixed
//! ColourGains in every request; each completed request's metadata reports what the sensor did.
//!
//! libcamera 0.3's Rust binding cannot list a camera's controls, so whether the exposure can be
//! locked is read from the first completed request: a pipeline that controls exposure reports
//! `ExposureTime` in its metadata. One that does not (the kernel's `vimc`) is refused with
//! [`CameraError::NoExposureControl`] unless the settings allow an unlocked exposure.

use super::decode::{self, RawPacking};
use super::sensor_profile::{Cfa, SensorProfile};
use super::{Camera, CameraError, CameraSettings, Frame, FrameMeta, Pixels, RawMosaic};
use libcamera::camera_manager::CameraManager;
use libcamera::controls;
use libcamera::framebuffer::AsFrameBuffer;
use libcamera::framebuffer_allocator::{FrameBuffer, FrameBufferAllocator};
use libcamera::framebuffer_map::MemoryMappedFrameBuffer;
use libcamera::geometry::Size;
use libcamera::request::ReuseFlag;
use libcamera::stream::StreamRole;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender, SyncSender};
use std::time::Duration;

enum Command {
    /// Start streaming; the reply says whether the exposure is locked.
    Start(CameraSettings, SyncSender<Result<bool, CameraError>>),
    Stop,
}

pub struct LibcameraCamera {
    commands: Sender<Command>,
    frames: Receiver<Result<Frame, CameraError>>,
    id: String,
    started: bool,
    locked: bool,
    /// The thread that owns the camera manager; joined on drop so that libcamera is torn down
    /// before the process can exit (exiting during its teardown crashes).
    thread: Option<std::thread::JoinHandle<()>>,
}

/// How long the first frame may take after streaming starts.
const FIRST_FRAME: Duration = Duration::from_secs(5);

const HINT: &str = "libcamera lists no cameras: check the ribbon cable, `camera_auto_detect=1` (or the sensor's dtoverlay) in /boot/firmware/config.txt, and that the service user is in the `video` group";

impl LibcameraCamera {
    pub fn open(id: Option<String>, profile: SensorProfile) -> Result<Self, CameraError> {
        let (cmd_tx, cmd_rx) = mpsc::channel();
        let (frame_tx, frame_rx) = mpsc::sync_channel(4);
        let (init_tx, init_rx) = mpsc::sync_channel(1);
        let thread = std::thread::Builder::new()
            .name("libcamera".into())
            .spawn(move || camera_thread(id, profile, init_tx, cmd_rx, frame_tx))
            .map_err(|e| CameraError::Device(e.to_string().into()))?;
        let chosen = match init_rx.recv() {
            Ok(Ok(id)) => id,
            Ok(Err(e)) => {
                // The thread is dropping the camera manager: wait for it.
                let _ = thread.join();
                return Err(e);
            }
            Err(_) => {
                let _ = thread.join();
                return Err(CameraError::Device("the libcamera thread ended".into()));
            }
        };
        Ok(LibcameraCamera {
            commands: cmd_tx,
            frames: frame_rx,
            id: chosen,
            started: false,
            locked: true,
            thread: Some(thread),
        })
    }
}

impl Camera for LibcameraCamera {
    fn start(&mut self, settings: &CameraSettings) -> Result<(), CameraError> {
        let (tx, rx) = mpsc::sync_channel(1);
        self.commands.send(Command::Start(*settings, tx)).map_err(|_| CameraError::Vanished { after: 0 })?;
        self.locked = rx.recv().map_err(|_| CameraError::Vanished { after: 0 })??;
        self.started = true;
        Ok(())
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, CameraError> {
        if !self.started {
            return Err(CameraError::NotStarted);
        }
        match self.frames.recv_timeout(timeout) {
            Ok(frame) => frame,
            Err(RecvTimeoutError::Timeout) => Err(CameraError::Timeout(timeout)),
            Err(RecvTimeoutError::Disconnected) => Err(CameraError::Vanished { after: 0 }),
        }
    }

    fn stop(&mut self) -> Result<(), CameraError> {
        self.started = false;
        let _ = self.commands.send(Command::Stop);
        Ok(())
    }

    fn describe(&self) -> String {
        format!("libcamera {}", self.id)
    }

    fn exposure_locked(&self) -> bool {
        self.locked
    }
}

impl Drop for LibcameraCamera {
    fn drop(&mut self) {
        let _ = self.commands.send(Command::Stop);
        // Unblock a thread waiting to hand over a frame, then wait for it to release the camera.
        while self.frames.try_recv().is_ok() {}
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// (packing, bits, CFA) of a Bayer fourcc, e.g. `RG10`; `None` for other formats.
fn bayer_format(fourcc: u32, modifier: u64) -> Option<(RawPacking, u32, Cfa)> {
    let b = fourcc.to_le_bytes();
    let cfa = match &b[..2] {
        b"RG" => Cfa::Rggb,
        b"BG" => Cfa::Bggr,
        b"GR" => Cfa::Grbg,
        b"GB" => Cfa::Gbrg,
        _ => return None,
    };
    let packed = modifier == 0x0a00_0000_0000_0001; // MIPI_FORMAT_MOD_CSI2_PACKED
    match (&b[2..], packed) {
        (b"GB", _) | (b"BG", _) | (b"RG", _) | (b"GR", _) => Some((RawPacking::Eight, 8, cfa)),
        (b"10", false) => Some((RawPacking::Sixteen, 10, cfa)),
        (b"10", true) => Some((RawPacking::Csi2P10, 10, cfa)),
        (b"12", false) => Some((RawPacking::Sixteen, 12, cfa)),
        (b"12", true) => Some((RawPacking::Csi2P12, 12, cfa)),
        (b"16", _) => Some((RawPacking::Sixteen, 16, cfa)),
        _ => None,
    }
}

fn camera_thread(
    id: Option<String>,
    profile: SensorProfile,
    init: SyncSender<Result<String, CameraError>>,
    commands: Receiver<Command>,
    frames: SyncSender<Result<Frame, CameraError>>,
) {
    let mgr = match CameraManager::new() {
        Ok(m) => m,
        Err(e) => {
            let _ = init.send(Err(CameraError::NoCamera {
                backend: "libcamera",
                hint: format!("cannot start the camera manager ({e}); {HINT}"),
            }));
            return;
        }
    };
    let cameras = mgr.cameras();
    let cam =
        (0..cameras.len()).filter_map(|i| cameras.get(i)).find(|c| id.as_deref().is_none_or(|want| c.id() == want));
    let Some(cam) = cam else {
        let hint = match &id {
            Some(want) => format!("no camera with id `{want}` among {} found", cameras.len()),
            None => HINT.to_owned(),
        };
        let _ = init.send(Err(CameraError::NoCamera { backend: "libcamera", hint }));
        return;
    };
    let _ = init.send(Ok(cam.id().to_owned()));
    let Ok(Command::Start(settings, started)) = commands.recv() else { return };
    let fail = |why: String| CameraError::Device(why.into());
    let mut active = match cam.acquire() {
        Ok(a) => a,
        Err(e) => {
            let _ = started.send(Err(fail(format!("cannot acquire {} (in use by another program?): {e}", cam.id()))));
            return;
        }
    };
    let Some(mut cfgs) = active
        .generate_configuration(&[StreamRole::Raw])
        .or_else(|| active.generate_configuration(&[StreamRole::StillCapture]))
    else {
        let _ = started.send(Err(fail("the camera offers no raw or still stream".into())));
        return;
    };
    if let Some(mut sc) = cfgs.get_mut(0) {
        sc.set_size(Size { width: settings.width, height: settings.height });
    }
    if cfgs.validate().is_invalid() {
        let _ = started.send(Err(CameraError::Settings(
            format!("{}x{} is not a valid configuration", settings.width, settings.height).into(),
        )));
        return;
    }
    if let Err(e) = active.configure(&mut cfgs) {
        let _ = started.send(Err(CameraError::Settings(e.into())));
        return;
    }
    let Some(sc) = cfgs.get(0) else { return };
    let (format, size, stride) = (sc.get_pixel_format(), sc.get_size(), sc.get_stride() as usize);
    let Some(stream) = sc.stream() else {
        let _ = started.send(Err(fail("configured stream is missing".into())));
        return;
    };
    let mut alloc = FrameBufferAllocator::new(&active);
    let buffers = match alloc.alloc(&stream) {
        Ok(b) => b,
        Err(e) => {
            let _ = started.send(Err(fail(format!("cannot allocate frame buffers: {e}"))));
            return;
        }
    };
    let mut requests = Vec::new();
    for buf in buffers {
        let Ok(mapped) = MemoryMappedFrameBuffer::new(buf) else {
            let _ = started.send(Err(fail("cannot map a frame buffer".into())));
            return;
        };
        let Some(mut req) = active.create_request(None) else { return };
        if req.add_buffer(&stream, mapped).is_err() {
            return;
        }
        let c = req.controls_mut();
        let set = [
            c.set(controls::AeEnable(false)).is_ok(),
            c.set(controls::ExposureTime(settings.exposure_us.round() as i32)).is_ok(),
            c.set(controls::AnalogueGain(settings.analogue_gain as f32)).is_ok(),
            c.set(controls::AwbEnable(false)).is_ok(),
            c.set(controls::ColourGains([settings.colour_gains[0] as f32, settings.colour_gains[1] as f32])).is_ok(),
        ];
        if set.iter().any(|ok| !ok) {
            tracing::warn!("the camera refused some exposure controls; the frame check will reject drifting frames");
        }
        requests.push(req);
    }
    let (done_tx, done_rx) = mpsc::channel();
    active.on_request_completed(move |req| {
        let _ = done_tx.send(req);
    });
    if let Err(e) = active.start(None) {
        let _ = started.send(Err(fail(format!("cannot start streaming: {e}"))));
        return;
    }
    for req in requests {
        if active.queue_request(req).is_err() {
            let _ = started.send(Err(fail("cannot queue a request".into())));
            return;
        }
    }
    // The first completed request tells whether the pipeline controls exposure.
    let mut first = match done_rx.recv_timeout(FIRST_FRAME) {
        Ok(r) => Some(r),
        Err(_) => {
            let _ = started.send(Err(CameraError::Timeout(FIRST_FRAME)));
            let _ = active.stop();
            return;
        }
    };
    let reports_exposure = first.as_ref().is_some_and(|r| r.metadata().get::<controls::ExposureTime>().is_ok());
    if !reports_exposure && !settings.allow_unlocked {
        let _ = started.send(Err(CameraError::NoExposureControl {
            camera: format!("libcamera {}", cam.id()),
            control: "ExposureTime",
        }));
        let _ = active.stop();
        return;
    }
    let _ = started.send(Ok(reports_exposure));
    let bayer = bayer_format(format.fourcc(), format.modifier());
    let mut delivered = 0u64;
    loop {
        if let Ok(Command::Stop) = commands.try_recv() {
            break;
        }
        let next = match first.take() {
            Some(r) => Ok(r),
            None => done_rx.recv_timeout(Duration::from_millis(200)),
        };
        let mut req = match next {
            Ok(r) => r,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => {
                let _ = frames.send(Err(CameraError::Vanished { after: delivered }));
                break;
            }
        };
        let md = req.metadata();
        let meta = FrameMeta {
            sequence: u64::from(req.sequence()),
            timestamp_ns: md.get::<controls::SensorTimestamp>().map_or(0, |t| t.0.max(0) as u64),
            exposure_us: md.get::<controls::ExposureTime>().ok().map(|e| f64::from(e.0)),
            analogue_gain: md.get::<controls::AnalogueGain>().ok().map(|g| f64::from(g.0)),
            colour_gains: md.get::<controls::ColourGains>().ok().map(|g| [f64::from(g.0[0]), f64::from(g.0[1])]),
        };
        let decoded = req.buffer::<MemoryMappedFrameBuffer<FrameBuffer>>(&stream).and_then(|fb| {
            let planes = fb.data();
            let used = fb.metadata().and_then(|m| m.planes().get(0)).map_or(usize::MAX, |p| p.bytes_used as usize);
            let data = planes.first()?;
            let data = &data[..used.min(data.len())];
            match bayer {
                Some((packing, bits, cfa)) => {
                    let raw = decode::unpack_raw(data, size.width, size.height, stride, packing)?;
                    let scale = f64::from(1u32 << bits) / f64::from(1u32 << profile.bits);
                    let p = SensorProfile {
                        cfa,
                        bits,
                        black_level: profile.black_level * scale,
                        white_level: profile.white_level * scale,
                        ..profile.clone()
                    };
                    Some(Pixels::Raw(RawMosaic {
                        width: size.width,
                        height: size.height,
                        codes: raw,
                        profile: p,
                        gains: settings.colour_gains,
                    }))
                }
                None if format.fourcc() == u32::from_le_bytes(*b"YUYV") => {
                    decode::yuyv(data, size.width, size.height).map(Pixels::Rgb)
                }
                None if format.fourcc() == u32::from_le_bytes(*b"MJPG") => decode::mjpeg(data).ok().map(Pixels::Rgb),
                // DRM's BGR888 is R, G, B in memory; RGB888 is B, G, R.
                None if format.fourcc() == u32::from_le_bytes(*b"BG24") => {
                    decode::rgb24(data, size.width, size.height, stride, false).map(Pixels::Rgb)
                }
                None if format.fourcc() == u32::from_le_bytes(*b"RG24") => {
                    decode::rgb24(data, size.width, size.height, stride, true).map(Pixels::Rgb)
                }
                None => None,
            }
        });
        let result = decoded
            .map(|pixels| Frame { pixels, meta })
            .ok_or_else(|| CameraError::Device(format!("cannot decode pixel format {:08x}", format.fourcc()).into()));
        delivered += 1;
        if frames.send(result).is_err() {
            break;
        }
        req.reuse(ReuseFlag::REUSE_BUFFERS);
        if active.queue_request(req).is_err() {
            let _ = frames.send(Err(CameraError::Vanished { after: delivered }));
            break;
        }
    }
    let _ = active.stop();
}
