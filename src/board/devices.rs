//! The device nodes a board's backends open, so that the service can be given exactly those:
//! `systemd/probelight.service` allows them (`DevicePolicy=closed` and `DeviceAllow=`), and
//! `board/udev/99-probelight.rules` (or the distribution's own rules) gives each to a group the
//! service user is in. The tests check both files against every shipped profile; `probelight
//! board` prints the list for a maker's own.
//!
//! What each backend opens, read from its crate:
//! * gpio (`rppal` 0.22): the register window, `/dev/gpiomem` on a BCM2835/6/7 or BCM2711 and
//!   `/dev/gpiomem0` on a Pi 5's RP1 (`gpio/gpiomem/bcm.rs`, `rp1.rs`), and the `/dev/gpiochipN`
//!   labelled `pinctrl-bcm2835`, `-bcm2711` or `-rp1` for the button's interrupts
//!   (`gpio/ioctl.rs`); the model from `/sys/firmware/devicetree/base/compatible` when
//!   `/proc/cpuinfo` is hidden (the unit's `ProcSubset=pid`).
//! * libcamera: the media controller (`/dev/media*`), the video and sub-device nodes
//!   (`/dev/video*`, `/dev/v4l-subdev*`, both the kernel's video4linux class) and the DMA heaps
//!   it allocates from (`/dev/dma_heap/vidbuf_cached`, `linux,cma`, `system`).
//! * v4l: the named `/dev/videoN`.
//! * serial console and serial indicator: the named tty.

use super::Board;
use crate::camera::CameraSpec;
use crate::hw::{ButtonSpec, IndicatorSpec};

/// How the unit must allow a node.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Allow {
    /// By the kernel's device class (`DeviceAllow=char-CLASS`, the name in `/proc/devices`).
    Class(&'static str),
    /// By its path (the class name differs between kernels).
    Path,
}

/// Who gives a node its group.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GroupBy {
    /// `board/udev/99-probelight.rules`.
    OurRule,
    /// The distribution's default udev rules (systemd's `50-udev-default.rules`: ttys to
    /// `dialout`, video4linux to `video`).
    Distribution,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Node {
    /// The node, or a glob of them (`/dev/video*`).
    pub path: String,
    /// One kernel name the node has (`video0`), as udev's `KERNEL==` matches it.
    pub example: String,
    /// Its kernel subsystem, as udev's `SUBSYSTEM==` matches it (empty: match by name).
    pub subsystem: &'static str,
    pub allow: Allow,
    /// The group that may open it.
    pub group: &'static str,
    pub group_by: GroupBy,
    /// Which backend opens it, for the listing.
    pub by: &'static str,
}

impl Node {
    fn new(path: impl Into<String>, example: &str, subsystem: &'static str, allow: Allow, group: &'static str) -> Self {
        let (path, example) = (path.into(), example.to_owned());
        Node { path, example, subsystem, allow, group, group_by: GroupBy::OurRule, by: "" }
    }

    fn by(self, by: &'static str) -> Self {
        Node { by, ..self }
    }

    fn grouped_by_distribution(self) -> Self {
        Node { group_by: GroupBy::Distribution, ..self }
    }
}

/// A tty by its name: allowed by its driver's class, in `dialout` by the distribution's rules,
/// except the USB gadget's (`ttyGS`, ours). `/dev/serial0` is the Pi's link to `ttyAMA0` or
/// `ttyS0`, so it needs both.
fn tty(path: &str, by: &'static str) -> Vec<Node> {
    let name = path.rsplit('/').next().unwrap_or(path);
    let classes: &[(&'static str, &str)] = match name {
        n if n.starts_with("ttyGS") => &[("ttyGS", "ttyGS0")],
        n if n.starts_with("ttyAMA") => &[("ttyAMA", "ttyAMA0")],
        n if n.starts_with("ttyUSB") => &[("ttyUSB", "ttyUSB0")],
        n if n.starts_with("ttyACM") => &[("ttyACM", "ttyACM0")],
        n if n.starts_with("ttyS") => &[("ttyS", "ttyS0")],
        n if n.starts_with("serial") => &[("ttyAMA", "ttyAMA0"), ("ttyS", "ttyS0")],
        _ => &[],
    };
    let of = |allow, example| {
        let n = Node::new(path, example, "tty", allow, "dialout").by(by);
        if name.starts_with("ttyGS") {
            n
        } else {
            n.grouped_by_distribution()
        }
    };
    if classes.is_empty() {
        return vec![of(Allow::Path, name)];
    }
    classes.iter().map(|&(class, example)| of(Allow::Class(class), example)).collect()
}

impl Board {
    /// Every device node this board's camera, button, indicator and console open.
    pub fn device_nodes(&self) -> Vec<Node> {
        let mut nodes = Vec::new();
        match self.camera.backend.parse::<CameraSpec>() {
            Ok(CameraSpec::Libcamera { .. }) => nodes.extend(
                [
                    Node::new("/dev/media*", "media0", "media", Allow::Class("media"), "video"),
                    Node::new("/dev/video*", "video0", "video4linux", Allow::Class("video4linux"), "video"),
                    Node::new("/dev/v4l-subdev*", "v4l-subdev0", "video4linux", Allow::Class("video4linux"), "video"),
                    Node::new("/dev/dma_heap/*", "linux,cma", "dma_heap", Allow::Class("dma_heap"), "video"),
                ]
                .map(|n| n.by("libcamera")),
            ),
            Ok(CameraSpec::V4l { device, .. }) => {
                let path = device.display().to_string();
                let name = path.rsplit('/').next().unwrap_or("video0").to_owned();
                let n = Node::new(path, &name, "video4linux", Allow::Class("video4linux"), "video");
                nodes.push(n.by("v4l").grouped_by_distribution());
            }
            Ok(CameraSpec::Replay { .. }) | Err(_) => {}
        }
        let gpio =
            matches!(self.button, ButtonSpec::Gpio { .. }) || matches!(self.indicator, IndicatorSpec::Gpio { .. });
        if gpio {
            let gpiomem = super::select::model_of_profile(&self.name).map_or("/dev/gpiomem", |m| m.gpiomem);
            let name = gpiomem.trim_start_matches("/dev/");
            nodes.push(Node::new(gpiomem, name, "", Allow::Path, "gpio").by("gpio"));
            nodes.push(Node::new("/dev/gpiochip*", "gpiochip0", "gpio", Allow::Class("gpiochip"), "gpio").by("gpio"));
        }
        if let IndicatorSpec::Serial { device, .. } = &self.indicator {
            nodes.extend(tty(&device.display().to_string(), "serial indicator"));
        }
        if self.console.device != "stdin" {
            nodes.extend(tty(&self.console.device, "console"));
        }
        nodes
    }
}

#[cfg(test)]
mod tests;
