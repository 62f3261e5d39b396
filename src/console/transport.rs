//! Console transports: where console bytes come from and go to (stdin/stdout, a serial port).

use std::io;
use std::time::Duration;

/// Where console bytes come from and go to.
pub trait ConsoleIo {
    /// Bytes read within `timeout` (0 on timeout); `None` once the console is closed.
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<Option<usize>>;
    fn write(&mut self, bytes: &[u8]) -> io::Result<()>;
}

/// Standard input and output (development, pipes).
pub struct StdioConsole {
    rx: std::sync::mpsc::Receiver<Vec<u8>>,
}

impl Default for StdioConsole {
    fn default() -> Self {
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            use std::io::Read;
            let mut buf = [0u8; 256];
            let mut stdin = io::stdin();
            while let Ok(n) = stdin.read(&mut buf) {
                if n == 0 || tx.send(buf[..n].to_vec()).is_err() {
                    break;
                }
            }
        });
        StdioConsole { rx }
    }
}

impl ConsoleIo for StdioConsole {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<Option<usize>> {
        match self.rx.recv_timeout(timeout) {
            Ok(bytes) => {
                let n = bytes.len().min(buf.len());
                buf[..n].copy_from_slice(&bytes[..n]);
                Ok(Some(n))
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => Ok(Some(0)),
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => Ok(None),
        }
    }
    fn write(&mut self, bytes: &[u8]) -> io::Result<()> {
        use std::io::Write;
        let mut out = io::stdout();
        out.write_all(bytes)?;
        out.flush()
    }
}

/// A serial device through the `serialport` crate (a USB gadget port, a UART, a pty in tests).
///
/// The box must work without anyone at the console, and a console that is not there yet (a
/// USB gadget port that appears after the service starts, a cable pulled and plugged again)
/// must not stop the button and the page: while the device cannot be opened, reads wait and
/// find nothing and writes are dropped, and opening is tried again every [`REOPEN`].
pub struct SerialConsole {
    device: String,
    baud: u32,
    port: Option<Box<dyn serialport::SerialPort>>,
    next_try: std::time::Instant,
}

/// How often a console that cannot be opened is tried again.
pub const REOPEN: Duration = Duration::from_secs(3);

impl SerialConsole {
    /// The console on `device`, opened now if it can be (the error says why it cannot; the
    /// console is tried again later either way).
    pub fn open(device: &str, baud: u32) -> (Self, Option<serialport::Error>) {
        let mut c = SerialConsole { device: device.to_owned(), baud, port: None, next_try: std::time::Instant::now() };
        let err = c.try_open().err();
        (c, err)
    }

    #[cfg(test)]
    pub fn is_open(&self) -> bool {
        self.port.is_some()
    }

    fn try_open(&mut self) -> Result<(), serialport::Error> {
        self.next_try = std::time::Instant::now() + REOPEN;
        let port = serialport::new(&self.device, self.baud).timeout(Duration::from_millis(20)).open()?;
        self.port = Some(port);
        Ok(())
    }

    /// The port, reopened when it is gone and a try is due.
    fn port(&mut self) -> Option<&mut Box<dyn serialport::SerialPort>> {
        if self.port.is_none() && std::time::Instant::now() >= self.next_try {
            match self.try_open() {
                Ok(()) => tracing::info!(device = %self.device, "console opened"),
                Err(e) => tracing::debug!(device = %self.device, %e, "console still not there"),
            }
        }
        self.port.as_mut()
    }

    fn lose(&mut self, e: &io::Error) {
        tracing::warn!(device = %self.device, %e, "console lost; trying again every {} s", REOPEN.as_secs());
        self.port = None;
    }
}

impl ConsoleIo for SerialConsole {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<Option<usize>> {
        let Some(port) = self.port() else {
            std::thread::sleep(timeout);
            return Ok(Some(0));
        };
        let _ = port.set_timeout(timeout);
        match io::Read::read(port, buf) {
            Ok(n) => Ok(Some(n)),
            // A signal (the sim button, SIGTERM) interrupts the wait: not an error.
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                ) =>
            {
                Ok(Some(0))
            }
            Err(e) => {
                self.lose(&e);
                Ok(Some(0))
            }
        }
    }
    fn write(&mut self, bytes: &[u8]) -> io::Result<()> {
        let Some(port) = self.port() else { return Ok(()) };
        let result = io::Write::write_all(port, bytes).and_then(|_| io::Write::flush(port));
        if let Err(e) = result {
            self.lose(&e);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A console device that is missing at start neither fails nor blocks: reads find nothing,
    /// writes vanish, and once the device is there it is opened and answers.
    #[test]
    fn a_console_that_appears_later_is_opened_then() {
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("ttyGS0");
        let (mut console, err) = SerialConsole::open(link.to_str().unwrap(), 115_200);
        assert!(err.is_some() && !console.is_open());
        let mut buf = [0u8; 16];
        assert_eq!(console.read(&mut buf, Duration::from_millis(5)).unwrap(), Some(0));
        console.write(b"lost\r\n").unwrap();
        use serialport::SerialPort;
        let (mut master, slave) = match serialport::TTYPort::pair() {
            Ok(p) => p,
            // qemu-user cannot open pseudo-terminals for serialport (see hw::serial's tests).
            Err(e) if std::env::var_os("PROBELIGHT_EMULATED").is_some() => return eprintln!("skipped: {e}"),
            Err(e) => panic!("a pty pair: {e}"),
        };
        std::os::unix::fs::symlink(slave.name().unwrap(), &link).unwrap();
        console.next_try = std::time::Instant::now();
        console.write(b"hello\r\n").unwrap();
        assert!(console.is_open());
        let mut got = [0u8; 7];
        std::io::Read::read_exact(&mut master, &mut got).unwrap();
        assert_eq!(&got, b"hello\r\n");
    }
}
