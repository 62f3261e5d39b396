//! The camera thread's frames: one decoded frame per completed request, with the metadata the
//! sensor reported, until the sweep stops or the camera does.

use super::{device, Command, Configured, FIRST_FRAME};
use crate::camera::decode;
use crate::camera::sensor_profile::SensorProfile;
use crate::camera::{CameraError, Frame, FrameMeta, Pixels, RawMosaic};
use libcamera::camera::ActiveCamera;
use libcamera::controls;
use libcamera::framebuffer::AsFrameBuffer;
use libcamera::framebuffer_allocator::FrameBuffer;
use libcamera::framebuffer_map::MemoryMappedFrameBuffer;
use libcamera::request::{Request, RequestStatus, ReuseFlag};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender};
use std::time::Duration;

/// Hands over one decoded frame per completed request until told to stop, the receiver is
/// gone, or the camera stops completing requests.
pub(super) fn stream_frames(
    active: &ActiveCamera<'_>,
    configured: &Configured,
    completed: &Receiver<Request>,
    commands: &Receiver<Command>,
    frames: &SyncSender<Result<Frame, CameraError>>,
    profile: &SensorProfile,
    gains: [f64; 2],
) {
    let mut delivered = 0u64;
    let mut waited = Duration::ZERO;
    loop {
        if let Ok(Command::Stop) = commands.try_recv() {
            return;
        }
        let wait = Duration::from_millis(200);
        let mut req = match completed.recv_timeout(wait) {
            Ok(r) => r,
            Err(RecvTimeoutError::Timeout) => {
                // A camera unplugged mid-sweep stops completing requests.
                waited += wait;
                if delivered == 0 && waited >= FIRST_FRAME {
                    let _ = frames.send(Err(CameraError::Timeout(FIRST_FRAME)));
                    return;
                }
                continue;
            }
            Err(RecvTimeoutError::Disconnected) => {
                let _ = frames.send(Err(CameraError::Vanished { after: delivered }));
                return;
            }
        };
        waited = Duration::ZERO;
        if req.status() == RequestStatus::Cancelled {
            let _ = frames.send(Err(CameraError::Vanished { after: delivered }));
            return;
        }
        let result = decode_request(&req, configured, profile, gains);
        delivered += 1;
        if frames.send(result).is_err() {
            return;
        }
        req.reuse(ReuseFlag::REUSE_BUFFERS);
        if active.queue_request(req).is_err() {
            let _ = frames.send(Err(CameraError::Vanished { after: delivered }));
            return;
        }
    }
}

/// A completed request's frame and the metadata the sensor reported.
fn decode_request(
    req: &Request,
    configured: &Configured,
    profile: &SensorProfile,
    gains: [f64; 2],
) -> Result<Frame, CameraError> {
    let md = req.metadata();
    let meta = FrameMeta {
        sequence: u64::from(req.sequence()),
        timestamp_ns: md.get::<controls::SensorTimestamp>().map_or(0, |t| t.0.max(0) as u64),
        exposure_us: md.get::<controls::ExposureTime>().ok().map(|e| f64::from(e.0)),
        analogue_gain: md.get::<controls::AnalogueGain>().ok().map(|g| f64::from(g.0)),
        colour_gains: md.get::<controls::ColourGains>().ok().map(|g| [f64::from(g.0[0]), f64::from(g.0[1])]),
    };
    let Configured { size, stride, raw, format, .. } = configured;
    let pixels = req.buffer::<MemoryMappedFrameBuffer<FrameBuffer>>(&configured.stream).and_then(|fb| {
        let planes = fb.data();
        let used = fb.metadata().and_then(|m| m.planes().get(0)).map_or(usize::MAX, |p| p.bytes_used as usize);
        let data = planes.first()?;
        let data = &data[..used.min(data.len())];
        let (w, h) = (size.width, size.height);
        match (raw, format.as_str()) {
            (Some(raw), _) => {
                let codes = decode::unpack_raw(data, w, h, *stride, raw.packing)?;
                Some(Pixels::Raw(RawMosaic { width: w, height: h, codes, profile: raw.profile(profile), gains }))
            }
            (None, "YUYV") => decode::yuyv(data, w, h).map(Pixels::Rgb),
            (None, "MJPEG") => decode::mjpeg(data).ok().map(Pixels::Rgb),
            // libcamera's BGR888 is R, G, B in memory (DRM's little-endian naming); RGB888 is B, G, R.
            (None, "BGR888") => decode::rgb24(data, w, h, *stride, false).map(Pixels::Rgb),
            (None, "RGB888") => decode::rgb24(data, w, h, *stride, true).map(Pixels::Rgb),
            (None, _) => None,
        }
    });
    let pixels = pixels.ok_or_else(|| {
        device(format!("cannot decode a {format} frame of {}x{} (stride {stride})", size.width, size.height))
    })?;
    Ok(Frame { pixels, meta })
}
