//! `config get` / `config set` on the console: the keys, in one table, and what each takes.

use crate::board::{Board, SweepMode};
use crate::console::command::parse_u32_saturating;
use crate::console::{Code, Reply};

/// A settable key and the values it takes (as `config set` lists them).
pub struct Key {
    pub name: &'static str,
    pub values: &'static str,
}

pub const KEYS: &[Key] = &[
    Key { name: "sweep.interval_ms", values: "N" },
    Key { name: "sweep.captures", values: "N" },
    Key { name: "sweep.mode", values: "continuous|step" },
    Key { name: "echo", values: "on|off" },
    Key { name: "camera.allow_unlocked_exposure", values: "on|off" },
];

/// The settings the keys reach: the board's sweep, whether a camera without an exposure
/// control may be used (taken when the camera is next opened), and the console's echo.
pub struct Settings<'a> {
    pub board: &'a mut Board,
    pub echo: &'a mut bool,
}

impl Settings<'_> {
    pub fn get(&self, key: &str) -> Reply {
        match key {
            "sweep.interval_ms" => Reply::ok(self.board.sweep.interval_ms.to_string()),
            "sweep.captures" => Reply::ok(self.board.sweep.captures.to_string()),
            "sweep.mode" => Reply::ok(format!("{:?}", self.board.sweep.mode).to_lowercase()),
            "echo" => Reply::ok(if *self.echo { "on" } else { "off" }),
            "camera.allow_unlocked_exposure" => {
                Reply::ok(if self.board.camera.allow_unlocked_exposure { "on" } else { "off" })
            }
            other => Reply::err(
                Code::Key,
                format!(
                    "unknown key `{}` ({})",
                    other.chars().take(32).collect::<String>(),
                    KEYS.iter().map(|k| k.name).collect::<Vec<_>>().join(" ")
                ),
            ),
        }
    }

    pub fn set(&mut self, key: &str, value: &str) -> Reply {
        match (key, value) {
            ("sweep.interval_ms", v) => match parse_u32_saturating(v) {
                Some(ms) if ms > 0 => {
                    self.board.sweep.interval_ms = u64::from(ms);
                    Reply::ok(format!("sweep.interval_ms={ms}"))
                }
                _ => Reply::err(Code::Range, "sweep.interval_ms must be a positive whole number"),
            },
            ("sweep.captures", v) => match parse_u32_saturating(v) {
                Some(n) if n >= 3 => {
                    self.board.sweep.captures = n as usize;
                    Reply::ok(format!("sweep.captures={n}"))
                }
                _ => Reply::err(Code::Range, "sweep.captures must be at least 3"),
            },
            ("sweep.mode", "continuous") => {
                self.board.sweep.mode = SweepMode::Continuous;
                Reply::ok("sweep.mode=continuous")
            }
            ("sweep.mode", "step") => {
                self.board.sweep.mode = SweepMode::Step;
                Reply::ok("sweep.mode=step")
            }
            ("echo", "on" | "off") => {
                *self.echo = value == "on";
                Reply::ok(format!("echo={value}"))
            }
            ("camera.allow_unlocked_exposure", "on" | "off") => {
                self.board.camera.allow_unlocked_exposure = value == "on";
                Reply::ok(format!("camera.allow_unlocked_exposure={value}"))
            }
            _ => Reply::err(
                Code::Key,
                format!(
                    "settable: {}",
                    KEYS.iter().map(|k| format!("{} {}", k.name, k.values)).collect::<Vec<_>>().join(", ")
                ),
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_key_in_the_table_can_be_read_and_written_back() {
        let mut board = Board::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("board/sim.toml")).unwrap();
        let mut echo = true;
        let mut s = Settings { board: &mut board, echo: &mut echo };
        for k in KEYS {
            let Reply::Ok(v) = s.get(k.name) else { panic!("{} cannot be read", k.name) };
            assert!(matches!(s.set(k.name, &v), Reply::Ok(_)), "{} = {v} cannot be set back", k.name);
            assert_eq!(s.get(k.name), Reply::Ok(v));
        }
        assert!(matches!(s.get("nope"), Reply::Err { code: Code::Key, .. }));
        let Reply::Err { message, .. } = s.set("nope", "1") else { panic!() };
        assert_eq!(
            message,
            "settable: sweep.interval_ms N, sweep.captures N, sweep.mode continuous|step, echo on|off, camera.allow_unlocked_exposure on|off"
        );
        assert!(matches!(s.set("camera.allow_unlocked_exposure", "on"), Reply::Ok(_)));
        assert!(s.board.camera_settings().allow_unlocked, "the next camera opened may be unlocked");
        assert!(matches!(s.set("sweep.captures", "2"), Reply::Err { code: Code::Range, .. }));
    }
}
