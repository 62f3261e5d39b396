//! The serial indicator: one configured line per signal, written to a serial port (for a
//! microcontroller in the hand-held light). A signal without a line is not sent.

use super::{HwError, Indicator, Signal};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::time::Duration;

pub struct SerialIndicator {
    name: String,
    port: Box<dyn serialport::SerialPort>,
    lines: BTreeMap<Signal, String>,
}

impl SerialIndicator {
    pub fn open(device: &Path, baud: u32, lines: BTreeMap<Signal, String>) -> Result<Self, HwError> {
        let name = device.display().to_string();
        let port = serialport::new(name.clone(), baud).timeout(Duration::from_millis(200)).open().map_err(|e| {
            HwError::Indicator {
                name: name.clone(),
                source: format!("{e} (is the service user in the `dialout` group?)").into(),
            }
        })?;
        Ok(SerialIndicator { name, port, lines })
    }
}

impl Indicator for SerialIndicator {
    fn signal(&mut self, s: Signal) -> Result<(), HwError> {
        let Some(line) = self.lines.get(&s) else { return Ok(()) };
        let mut bytes = line.as_bytes().to_vec();
        bytes.extend_from_slice(b"\r\n");
        self.port
            .write_all(&bytes)
            .and_then(|_| self.port.flush())
            .map_err(|e| HwError::Indicator { name: self.name.clone(), source: e.into() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serialport::SerialPort;
    use std::io::Read;

    #[test]
    fn signals_become_the_configured_lines_on_a_pty() {
        // qemu-user does not emulate every terminal ioctl serialport uses, and says so
        // differently by version (7.2: ENOSYS, 10.0: ENOTTY), and under `qemu-aarch64 -L ROOT`
        // /dev/ptmx is the root's, with no devpts behind it (ENODEV); the cross run sets
        // PROBELIGHT_EMULATED, and any failure to make or open the pty is skipped there. On
        // real hardware (and on the host) this must work.
        let emulated = std::env::var_os("PROBELIGHT_EMULATED").is_some();
        let (mut master, slave) = match serialport::TTYPort::pair() {
            Ok(p) => p,
            Err(e) if emulated => return eprintln!("skipped under emulation: {e}"),
            Err(e) => panic!("a pseudo-terminal pair: {e}"),
        };
        let path = slave.name().expect("the pty has a name");
        let lines = BTreeMap::from([(Signal::HoldStill, "HOLD".to_owned()), (Signal::Done, "DONE".to_owned())]);
        let mut ind = match SerialIndicator::open(Path::new(&path), 115_200, lines) {
            Err(e) if emulated => {
                eprintln!("skipped under emulation: {e}");
                return;
            }
            other => other.unwrap(),
        };
        ind.signal(Signal::HoldStill).unwrap();
        ind.signal(Signal::MoveOn).unwrap(); // no line configured: nothing sent
        ind.signal(Signal::Done).unwrap();
        let mut got = Vec::new();
        let mut buf = [0u8; 64];
        master.set_timeout(Duration::from_millis(500)).unwrap();
        while got.len() < 12 {
            match master.read(&mut buf) {
                Ok(n) if n > 0 => got.extend_from_slice(&buf[..n]),
                _ => break,
            }
        }
        assert_eq!(String::from_utf8_lossy(&got), "HOLD\r\nDONE\r\n");
        drop(slave);
    }

    #[test]
    fn a_missing_port_is_a_clear_error() {
        let err = SerialIndicator::open(Path::new("/dev/ttyPROBELIGHT-none"), 9600, BTreeMap::new())
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("/dev/ttyPROBELIGHT-none"), "{err}");
    }
}
