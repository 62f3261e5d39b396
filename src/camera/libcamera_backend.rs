//! libcamera sensors through the `libcamera` crate (0.7, against libcamera 0.4 to 0.7; the
//! `libcamera-rpi` feature for Raspberry Pi OS's fork adds its vendor controls).
//!
//! libcamera's camera borrows its manager, so one thread owns both for the camera's whole life
//! and hands decoded frames over a channel. The sweep asks for the raw stream where the sensor
//! offers one, in the unpacked form of the sensor's format ([`raw_format::unpacked_request`]),
//! reads back what the pipeline granted after `configure`, logs it, and refuses a compressed
//! grant there, never per frame ([`raw_format::check_granted`]). Every request carries the
//! locked exposure: `ExposureTimeMode` and `AnalogueGainMode` manual (libcamera ≥ 0.5) or
//! `AeEnable` off (0.4), a fixed `ExposureTime` and `AnalogueGain`, `AwbEnable` off and fixed
//! `ColourGains`, each only where the camera lists the control; each completed request's
//! metadata reports what the sensor did.
//!
//! A camera whose control list has no `ExposureTime` (the kernel's `vimc`) cannot lock its
//! exposure and is refused with [`CameraError::NoExposureControl`] unless the settings allow an
//! unlocked exposure.

use super::raw_format::{self, RawFormat};
use super::sensor_profile::SensorProfile;
use super::{Camera, CameraError, CameraSettings, Frame};
use libcamera::camera::{ActiveCamera, CameraConfiguration};
use libcamera::camera_manager::CameraManager;
use libcamera::control::ControlInfoMap;
use libcamera::control_value::ControlValue;
use libcamera::controls;
use libcamera::framebuffer_allocator::FrameBufferAllocator;
use libcamera::framebuffer_map::MemoryMappedFrameBuffer;
use libcamera::geometry::Size;
use libcamera::pixel_format::PixelFormat;
use libcamera::request::Request;
use libcamera::stream::{Stream, StreamRole};
use std::collections::HashMap;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender, SyncSender};
use std::time::Duration;

mod frames;
use frames::stream_frames;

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

const HINT: &str = "libcamera lists no cameras: check the ribbon cable, `camera_auto_detect=1` (or the sensor's dtoverlay) in /boot/firmware/config.txt, that `rpicam-hello --list-cameras` sees it, and that the service user is in the `video` group";

impl LibcameraCamera {
    pub fn open(id: Option<String>, profile: SensorProfile) -> Result<Self, CameraError> {
        let (cmd_tx, cmd_rx) = mpsc::channel();
        let (frame_tx, frame_rx) = mpsc::sync_channel(4);
        let (init_tx, init_rx) = mpsc::sync_channel(1);
        let thread = std::thread::Builder::new()
            .name("libcamera".into())
            .spawn(move || camera_thread(id, profile, init_tx, cmd_rx, frame_tx))
            .map_err(|e| CameraError::Device(e.into()))?;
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

fn device(why: String) -> CameraError {
    CameraError::Device(why.into())
}

/// The camera's controls by name (the names are the same in every libcamera version; their
/// numbers and the set of them are not).
fn control_ids(map: &ControlInfoMap) -> HashMap<String, u32> {
    map.into_iter().filter_map(|(id, _)| Some((controls::ControlId::from_id(id)?.name(), id))).collect()
}

/// What the configured stream delivers.
struct Configured {
    /// Kept for the stream's life, as libcamera's own applications keep it.
    _config: CameraConfiguration,
    stream: Stream,
    size: Size,
    stride: usize,
    /// libcamera's name of the granted format.
    format: String,
    /// `Some` for a raw stream.
    raw: Option<RawFormat>,
}

/// Generates the raw (else still) stream at the sweep's size, asks a raw stream for the
/// unpacked form of its format, configures, and checks what was granted.
fn configure(active: &mut ActiveCamera<'_>, settings: &CameraSettings) -> Result<Configured, CameraError> {
    let (mut cfgs, raw_role) = match active.generate_configuration(&[StreamRole::Raw]) {
        Some(c) => (c, true),
        None => (
            active
                .generate_configuration(&[StreamRole::StillCapture])
                .ok_or_else(|| device("the camera offers no raw or still stream".into()))?,
            false,
        ),
    };
    let mut asked = None;
    if let Some(mut sc) = cfgs.get_mut(0) {
        sc.set_size(Size { width: settings.width, height: settings.height });
        let default = sc.get_pixel_format().to_string();
        let offered: Vec<String> = sc.formats().pixel_formats().into_iter().map(|f| f.to_string()).collect();
        if raw_role {
            if let Some(name) = raw_format::unpacked_request(&default, &offered) {
                if let Some(format) = PixelFormat::parse(&name) {
                    sc.set_pixel_format(format);
                }
                asked = Some(name);
            }
        }
    }
    if cfgs.validate().is_invalid() {
        return Err(CameraError::Settings(
            format!("{}x{} is not a valid configuration", settings.width, settings.height).into(),
        ));
    }
    active.configure(&mut cfgs).map_err(|e| CameraError::Settings(e.into()))?;
    let missing = || device("the configured stream is missing".into());
    let (format, size, stride, stream) = {
        let sc = cfgs.get(0).ok_or_else(missing)?;
        (sc.get_pixel_format().to_string(), sc.get_size(), sc.get_stride() as usize, sc.stream().ok_or_else(missing)?)
    };
    let asked = asked.unwrap_or_else(|| format.clone());
    let raw = raw_format::check_granted(&asked, &format)?;
    tracing::info!(asked, granted = %format, width = size.width, height = size.height, stride, "libcamera stream");
    Ok(Configured { _config: cfgs, stream, size, stride, format, raw })
}

/// The locked exposure, set in `req` where the camera lists each control. Returns whether the
/// exposure can be locked at all (the camera lists `ExposureTime`).
fn lock_exposure(req: &mut Request, ids: &HashMap<String, u32>, settings: &CameraSettings) -> bool {
    const MANUAL: i32 = 1; // ExposureTimeMode and AnalogueGainMode: 0 auto, 1 manual
    let has = |name: &str| ids.get(name).copied();
    let c = req.controls_mut();
    let mut refused = false;
    for mode in ["ExposureTimeMode", "AnalogueGainMode"] {
        if let Some(id) = has(mode) {
            refused |= c.set_raw(id, ControlValue::from(MANUAL)).is_err();
        }
    }
    if has("AeEnable").is_some() {
        refused |= c.set(controls::AeEnable(false)).is_err();
    }
    if has("ExposureTime").is_some() {
        refused |= c.set(controls::ExposureTime(settings.exposure_us.round() as i32)).is_err();
    }
    if has("AnalogueGain").is_some() {
        refused |= c.set(controls::AnalogueGain(settings.analogue_gain as f32)).is_err();
    }
    if has("AwbEnable").is_some() {
        refused |= c.set(controls::AwbEnable(false)).is_err();
    }
    if has("ColourGains").is_some() {
        let gains = [settings.colour_gains[0] as f32, settings.colour_gains[1] as f32];
        refused |= c.set(controls::ColourGains(gains)).is_err();
    }
    if refused {
        tracing::warn!("the camera refused some exposure controls; the frame check will reject drifting frames");
    }
    has("ExposureTime").is_some()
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
            let hint = format!("cannot start the camera manager ({e}); {HINT}");
            let _ = init.send(Err(CameraError::NoCamera { backend: "libcamera", hint }));
            return;
        }
    };
    let cameras = mgr.cameras();
    let cam =
        (0..cameras.len()).filter_map(|i| cameras.get(i)).find(|c| id.as_deref().is_none_or(|want| c.id() == want));
    let Some(cam) = cam else {
        let hint = match &id {
            Some(want) => format!("no camera with id `{want}` among the {} libcamera lists (`cam -l`)", cameras.len()),
            None => HINT.to_owned(),
        };
        let _ = init.send(Err(CameraError::NoCamera { backend: "libcamera", hint }));
        return;
    };
    tracing::info!(version = mgr.version(), camera = cam.id(), "libcamera");
    let _ = init.send(Ok(cam.id().to_owned()));
    let Ok(Command::Start(settings, started)) = commands.recv() else { return };
    let ids = control_ids(cam.controls());
    let lockable = ids.contains_key("ExposureTime");
    if !lockable && !settings.allow_unlocked {
        let camera = format!("libcamera {}", cam.id());
        let _ = started.send(Err(CameraError::NoExposureControl { camera, control: "ExposureTime" }));
        return;
    }
    let mut active = match cam.acquire() {
        Ok(a) => a,
        Err(e) => {
            let why = format!("cannot acquire {} (in use by another program, such as rpicam-apps?): {e}", cam.id());
            let _ = started.send(Err(device(why)));
            return;
        }
    };
    match start_streaming(&mut active, &ids, &settings) {
        Ok((configured, completed)) => {
            let _ = started.send(Ok(lockable));
            stream_frames(&active, &configured, &completed, &commands, &frames, &profile, settings.colour_gains);
        }
        Err(e) => {
            let _ = started.send(Err(e));
        }
    }
    let _ = active.stop();
}

/// Configures the stream, allocates and maps its buffers, queues one request for each with
/// the locked controls, and starts; completed requests arrive on the returned channel.
fn start_streaming(
    active: &mut ActiveCamera<'_>,
    ids: &HashMap<String, u32>,
    settings: &CameraSettings,
) -> Result<(Configured, Receiver<Request>), CameraError> {
    let configured = configure(active, settings)?;
    let mut alloc = FrameBufferAllocator::new(active);
    let buffers = alloc.alloc(&configured.stream).map_err(|e| device(format!("cannot allocate frame buffers: {e}")))?;
    let mut requests = Vec::with_capacity(buffers.len());
    for (i, buf) in buffers.into_iter().enumerate() {
        let mapped =
            MemoryMappedFrameBuffer::new(buf).map_err(|e| device(format!("cannot map a frame buffer: {e}")))?;
        let mut req = active.create_request(Some(i as u64)).ok_or_else(|| device("cannot create a request".into()))?;
        req.add_buffer(&configured.stream, mapped).map_err(|e| device(format!("cannot add a buffer: {e}")))?;
        lock_exposure(&mut req, ids, settings);
        requests.push(req);
    }
    let completed = active.subscribe_request_completed();
    active.start(None).map_err(|e| device(format!("cannot start streaming: {e}")))?;
    for req in requests {
        active.queue_request(req).map_err(|(_, e)| device(format!("cannot queue a request: {e}")))?;
    }
    Ok((configured, completed))
}
