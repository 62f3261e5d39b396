//! The serial console: bytes in ([`line`](mod@line)), commands parsed ([`command`]), one reply line out.
//!
//! Replies are a single line, `ok …` or `err CODE message`; asynchronous events are lines that
//! start with `evt`. Lines end in CRLF so that picocom and minicom show them right; a script
//! reading lines sees the same text. Echo can be switched off for scripts (`config set echo off`).

pub mod command;
pub mod line;
pub mod transport;

use command::{Command, ParseError};
use line::{LineEditor, Step};

/// The code of an `err` reply: the kind of failure, for scripts to branch on. The words are
/// part of the console's interface (README, recorded transcripts).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Code {
    /// The line does not parse.
    Syntax,
    /// No such command.
    Unknown,
    /// The line is longer than the console keeps.
    TooLong,
    /// A number or value out of its range.
    Range,
    /// No such configuration key.
    Key,
    /// No such session or environment map.
    Name,
    /// Not now: the sweep or session is in the wrong state.
    State,
    Camera,
    /// The ball was not found.
    Probe,
    /// A file could not be read or written.
    Io,
    Train,
    Relight,
}

impl Code {
    pub const fn as_str(self) -> &'static str {
        match self {
            Code::Syntax => "syntax",
            Code::Unknown => "unknown",
            Code::TooLong => "toolong",
            Code::Range => "range",
            Code::Key => "key",
            Code::Name => "name",
            Code::State => "state",
            Code::Camera => "camera",
            Code::Probe => "probe",
            Code::Io => "io",
            Code::Train => "train",
            Code::Relight => "relight",
        }
    }
}

impl std::fmt::Display for Code {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A reply to one line.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    Ok(String),
    Err { code: Code, message: String },
}

impl Reply {
    pub fn ok(text: impl Into<String>) -> Self {
        Reply::Ok(text.into())
    }
    pub fn err(code: Code, message: impl Into<String>) -> Self {
        Reply::Err { code, message: message.into() }
    }
}

impl std::fmt::Display for Reply {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // One line, whatever a message holds.
        let clean = |s: &str| s.replace(['\r', '\n'], " ");
        match self {
            Reply::Ok(t) if t.is_empty() => write!(f, "ok"),
            Reply::Ok(t) => write!(f, "ok {}", clean(t)),
            Reply::Err { code, message } => write!(f, "err {code} {}", clean(message)),
        }
    }
}

impl From<ParseError> for Reply {
    fn from(e: ParseError) -> Self {
        Reply::Err { code: e.code, message: e.message }
    }
}

/// Whoever carries out commands.
pub trait Handler {
    fn handle(&mut self, cmd: Command) -> Reply;
}

/// Help replies come from the table, not from the handler.
pub fn help(topic: Option<&str>) -> Reply {
    match topic {
        None => {
            Reply::ok(format!("commands: {}", command::COMMANDS.iter().map(|s| s.name).collect::<Vec<_>>().join(" ")))
        }
        Some(t) => match command::COMMANDS.iter().find(|s| s.name == t) {
            Some(s) => Reply::ok(format!("{} -- {}", s.usage, s.help)),
            None => Reply::err(Code::Unknown, format!("no command `{}`", t.chars().take(32).collect::<String>())),
        },
    }
}

#[derive(Debug)]
pub struct Console {
    editor: LineEditor,
    pub echo: bool,
}

impl Default for Console {
    fn default() -> Self {
        Console { editor: LineEditor::default(), echo: true }
    }
}

impl Console {
    /// Feeds received bytes; echo and replies are appended to `out`.
    pub fn feed(&mut self, bytes: &[u8], handler: &mut impl Handler, out: &mut Vec<u8>) {
        for &b in bytes {
            match self.editor.feed(b) {
                Step::Nothing => {}
                Step::Echo(c) => {
                    if self.echo {
                        out.push(c);
                    }
                }
                Step::Erase => {
                    if self.echo {
                        out.extend_from_slice(b"\x08 \x08");
                    }
                }
                Step::Cancelled => {
                    if self.echo {
                        out.extend_from_slice(b"^C\r\n");
                    }
                }
                Step::TooLong => {
                    if self.echo {
                        out.extend_from_slice(b"\r\n");
                    }
                    let reply =
                        Reply::err(Code::TooLong, format!("line longer than {} bytes, ignored", line::MAX_LINE));
                    out.extend_from_slice(format!("{reply}\r\n").as_bytes());
                }
                Step::Line => {
                    if self.echo {
                        out.extend_from_slice(b"\r\n");
                    }
                    let text = self.editor.line().trim().to_owned();
                    if text.is_empty() {
                        continue;
                    }
                    let reply = match command::parse(&text) {
                        Ok(Command::Help(topic)) => help(topic.as_deref()),
                        Ok(cmd) => handler.handle(cmd),
                        Err(e) => e.into(),
                    };
                    out.extend_from_slice(format!("{reply}\r\n").as_bytes());
                }
            }
        }
    }
}

/// An event line.
pub fn event(text: &str) -> Vec<u8> {
    format!("evt {}\r\n", text.replace(['\r', '\n'], " ")).into_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Records commands and answers `ok N`.
    #[derive(Default)]
    struct Echoer(Vec<Command>);

    impl Handler for Echoer {
        fn handle(&mut self, cmd: Command) -> Reply {
            self.0.push(cmd);
            Reply::ok(format!("{}", self.0.len()))
        }
    }

    fn run(chunks: &[&[u8]], echo: bool) -> (String, usize) {
        let mut c = Console { echo, ..Console::default() };
        let mut h = Echoer::default();
        let mut out = Vec::new();
        for ch in chunks {
            c.feed(ch, &mut h, &mut out);
        }
        (String::from_utf8(out).unwrap(), h.0.len())
    }

    /// A recorded session: what a person at picocom typed (with a typo and an arrow key).
    const SESSION: &[u8] = b"help\r\nstaus\x7f\x7ftus\r\nsweep start continuous 400 n 20\r\n\x1b[Acapture\r\nbogus\r\n\r\neta 1e-3\rtrain rank 16\n";

    #[test]
    fn a_recorded_session_gives_the_same_replies_split_at_every_byte() {
        let (whole, n) = run(&[SESSION], false);
        assert_eq!(n, 5);
        assert_eq!(
            whole,
            "ok commands: help status sweep capture probe train relight eta sessions session config coverage\r\n\
             ok 1\r\nok 2\r\nok 3\r\nerr unknown unknown command `bogus`; type `help`\r\nok 4\r\nok 5\r\n"
        );
        for cut in 0..=SESSION.len() {
            let (a, b) = SESSION.split_at(cut);
            assert_eq!(run(&[a, b], false).0, whole, "split at {cut}");
        }
        let bytes: Vec<&[u8]> = SESSION.chunks(1).collect();
        assert_eq!(run(&bytes, false).0, whole);
        // With echo, the typed text comes back and the replies are unchanged.
        let (echoed, _) = run(&[SESSION], true);
        assert!(echoed.contains("help\r\nok commands"));
        assert!(echoed.contains("staus\x08 \x08\x08 \x08tus"));
    }

    #[test]
    fn hostile_input_leaves_the_console_answering() {
        // 10,000 lines of random bytes, overlong lines, and partial escapes; then a real command.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut c = Console { echo: false, ..Console::default() };
        let mut h = Echoer::default();
        let mut out = Vec::new();
        let mut lines = 0;
        for i in 0..10_000 {
            let len = (next() % if i % 10 == 0 { 600 } else { 40 }) as usize;
            let mut l: Vec<u8> = (0..len).map(|_| (next() % 256) as u8).filter(|&b| b != b'\r' && b != b'\n').collect();
            if i % 7 == 0 {
                l.extend_from_slice(b"\x1b[");
            }
            l.extend_from_slice(b"\r\n");
            c.feed(&l, &mut h, &mut out);
            lines += 1;
        }
        out.clear();
        c.feed(b"\x1bxstatus\r\n", &mut h, &mut out);
        let reply = String::from_utf8(out).unwrap();
        assert!(reply.starts_with("ok ") || reply.starts_with("err "), "{reply:?}");
        assert!(lines == 10_000);
        out = Vec::new();
        c.feed(b"status\r\n", &mut h, &mut out);
        assert!(String::from_utf8(out).unwrap().starts_with("ok "));
    }

    #[test]
    fn replies_are_single_lines() {
        assert_eq!(Reply::err(Code::Io, "a\r\nb").to_string(), "err io a  b");
        assert_eq!(event("captured 3"), b"evt captured 3\r\n");
    }
}
