//! The line editor: a state machine fed one byte at a time over a fixed buffer.
//!
//! Printable ASCII is kept and echoed; backspace (0x08) and delete (0x7f) erase; CR, LF and CRLF
//! end a line (CRLF counts once); Ctrl-C drops the line; ANSI escape sequences (`ESC [ … final`,
//! arrow keys from a terminal) and every other control or non-ASCII byte are swallowed, except
//! that CR and LF end a line even inside an unfinished escape sequence. A line
//! longer than the buffer is not grown: the rest of it is discarded and its end reports
//! [`Step::TooLong`], once.

/// Longest command line accepted, in bytes.
pub const MAX_LINE: usize = 160;

/// What one byte did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    Nothing,
    /// Echo this byte.
    Echo(u8),
    /// Erase one character on the terminal (`BS SP BS`).
    Erase,
    /// A line is complete: read it with [`LineEditor::line`].
    Line,
    /// The line was too long and has been discarded.
    TooLong,
    /// Ctrl-C: the line was dropped.
    Cancelled,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    Normal,
    AfterCr,
    Escape,
    Csi,
    Overflow,
}

#[derive(Debug)]
pub struct LineEditor {
    buf: heapless::Vec<u8, MAX_LINE>,
    mode: Mode,
    ready: bool,
}

impl Default for LineEditor {
    fn default() -> Self {
        LineEditor { buf: heapless::Vec::new(), mode: Mode::Normal, ready: false }
    }
}

impl LineEditor {
    pub fn feed(&mut self, byte: u8) -> Step {
        if self.ready {
            self.buf.clear();
            self.ready = false;
        }
        let after_cr = self.mode == Mode::AfterCr;
        if after_cr {
            self.mode = Mode::Normal;
        }
        // CR and LF always end the line: an escape sequence left open by line noise or an
        // unplugged terminal must not swallow it (nor the command after it).
        if matches!(self.mode, Mode::Escape | Mode::Csi) && (byte == b'\r' || byte == b'\n') {
            self.mode = Mode::Normal;
        }
        match self.mode {
            Mode::Escape => {
                self.mode = if byte == b'[' { Mode::Csi } else { Mode::Normal };
                return Step::Nothing;
            }
            Mode::Csi => {
                if (0x40..=0x7e).contains(&byte) {
                    self.mode = Mode::Normal;
                }
                return Step::Nothing;
            }
            Mode::Overflow => {
                if byte == b'\r' || byte == b'\n' {
                    self.mode = if byte == b'\r' { Mode::AfterCr } else { Mode::Normal };
                    self.buf.clear();
                    return Step::TooLong;
                }
                return Step::Nothing;
            }
            Mode::Normal | Mode::AfterCr => {}
        }
        match byte {
            b'\n' if after_cr => Step::Nothing,
            b'\r' | b'\n' => {
                if byte == b'\r' {
                    self.mode = Mode::AfterCr;
                }
                self.ready = true;
                Step::Line
            }
            0x08 | 0x7f => {
                if self.buf.pop().is_some() {
                    Step::Erase
                } else {
                    Step::Nothing
                }
            }
            0x03 => {
                self.buf.clear();
                Step::Cancelled
            }
            0x1b => {
                self.mode = Mode::Escape;
                Step::Nothing
            }
            0x20..=0x7e => {
                if self.buf.push(byte).is_err() {
                    self.mode = Mode::Overflow;
                    Step::Nothing
                } else {
                    Step::Echo(byte)
                }
            }
            _ => Step::Nothing,
        }
    }

    /// The completed line (valid after [`Step::Line`] until the next byte).
    pub fn line(&self) -> &str {
        // Only printable ASCII is ever stored.
        std::str::from_utf8(&self.buf).unwrap_or("")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(bytes: &[u8]) -> Vec<String> {
        let mut e = LineEditor::default();
        let mut out = Vec::new();
        for &b in bytes {
            match e.feed(b) {
                Step::Line => out.push(e.line().to_owned()),
                Step::TooLong => out.push("<too long>".into()),
                _ => {}
            }
        }
        out
    }

    #[test]
    fn endings_editing_and_escapes() {
        assert_eq!(lines(b"status\r\nhelp\nx\r"), ["status", "help", "x"]);
        assert_eq!(lines(b"\r\n\r\n"), ["", ""]);
        // "stat" ⌫ → "sta", "us" → "staus", ⌫ → "stau", "s" → "staus".
        assert_eq!(lines(b"stat\x7fus\x08s\r"), ["staus"]);
        assert_eq!(lines(b"ab\x7f\x7f\x7fcd\r"), ["cd"]);
        assert_eq!(lines(b"st\x1b[Aat\x1b[1;5Dus\r"), ["status"]);
        assert_eq!(lines(b"sta\x03status\r"), ["status"]);
        assert_eq!(lines(b"\xff\xfestatus\x00\r"), ["status"]);
    }

    #[test]
    fn an_escape_left_open_does_not_swallow_the_line_end() {
        // A terminal unplugged mid-sequence: the CR/LF still end the line, the next command is
        // whole, whether the sequence stopped after ESC or inside its parameters.
        assert_eq!(lines(b"status \x1b[\r\nhelp\r\n"), ["status ", "help"]);
        assert_eq!(lines(b"status\x1b\rhelp\n"), ["status", "help"]);
        assert_eq!(lines(b"status\x1b[12;\nhelp\r"), ["status", "help"]);
    }

    #[test]
    fn an_overlong_line_is_one_error_and_the_next_line_works() {
        let mut input = vec![b'a'; MAX_LINE + 50];
        input.extend_from_slice(b"\r\nstatus\r\n");
        assert_eq!(lines(&input), ["<too long>", "status"]);
        let exact = vec![b'b'; MAX_LINE];
        assert_eq!(lines(&[exact.clone(), b"\n".to_vec()].concat()), [String::from_utf8(exact).unwrap()]);
    }
}
