//! Shared by the console tests: a handler that answers `ok <parsed command>`, so replies pin
//! down parsing, editing and error replies.

use probelight::console::command::Command;
use probelight::console::{Console, Handler, Reply};

pub struct Parsed;

impl Handler for Parsed {
    fn handle(&mut self, cmd: Command) -> Reply {
        Reply::ok(format!("{cmd:?}"))
    }
}

/// The console's replies (echo off) to `chunks` fed one after the other.
pub fn console_replies(chunks: &[&[u8]]) -> Vec<u8> {
    let mut console = Console::default();
    console.echo = false;
    let mut out = Vec::new();
    for c in chunks {
        console.feed(c, &mut Parsed, &mut out);
    }
    out
}
