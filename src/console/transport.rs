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
pub struct SerialConsole {
    port: Box<dyn serialport::SerialPort>,
}

impl SerialConsole {
    pub fn open(device: &str, baud: u32) -> Result<Self, serialport::Error> {
        Ok(SerialConsole { port: serialport::new(device, baud).timeout(Duration::from_millis(20)).open()? })
    }
}

impl ConsoleIo for SerialConsole {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<Option<usize>> {
        let _ = self.port.set_timeout(timeout);
        match io::Read::read(&mut self.port, buf) {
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
            Err(e) => Err(e),
        }
    }
    fn write(&mut self, bytes: &[u8]) -> io::Result<()> {
        io::Write::write_all(&mut self.port, bytes)?;
        io::Write::flush(&mut self.port)
    }
}
