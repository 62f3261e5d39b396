//! The console's commands: a const table with help text, and a parser from a line to a
//! [`Command`]. Numbers saturate rather than overflow; names are checked so that no path built
//! from them can leave the session directory.

/// A row of the command table.
#[derive(Debug, Clone, Copy)]
pub struct Spec {
    pub name: &'static str,
    pub usage: &'static str,
    pub help: &'static str,
}

pub const COMMANDS: &[Spec] = &[
    Spec { name: "help", usage: "help [COMMAND]", help: "list the commands, or explain one" },
    Spec { name: "status", usage: "status", help: "sweep state, captures, rejected frames, session, η" },
    Spec {
        name: "sweep",
        usage: "sweep start [continuous MS|step] [n N] | sweep pause|resume|stop",
        help: "run a sweep",
    },
    Spec { name: "capture", usage: "capture", help: "take one capture (step mode)" },
    Spec {
        name: "probe",
        usage: "probe box X Y SIZE | probe box X,Y,SIZE | probe box auto",
        help: "set where the ball is in the frame (a square, top-left corner and side in pixels)",
    },
    Spec {
        name: "train",
        usage: "train [rank K]",
        help: "learn the prior and the factors of the session (rank chosen by leave-one-out unless given)",
    },
    Spec {
        name: "relight",
        usage: "relight light X Y Z [SPREAD_DEG] | relight light X,Y,Z[:SPREAD_DEG] | relight envmap venice-sunset|royal-esplanade|NAME | relight last-probe",
        help: "relight the target; writes a file into the session",
    },
    Spec {
        name: "eta",
        usage: "eta session|gcv|V",
        help: "η: the one training chose (default: two-fold for photos, leave-one-out for lights and maps), GCV per probe, or V relative to σ₁²",
    },
    Spec { name: "sessions", usage: "sessions", help: "list the sessions" },
    Spec { name: "session", usage: "session select|delete NAME", help: "choose or remove a session" },
    Spec { name: "config", usage: "config get KEY | config set KEY VALUE", help: "read or change a setting" },
    Spec { name: "coverage", usage: "coverage", help: "share of the probe lit so far; writes coverage.png" },
];

/// Longest session or file name.
pub const MAX_NAME: usize = 64;

use super::Code;
use crate::pipeline::relight::EtaChoice;

#[derive(Debug, Clone, PartialEq)]
pub enum SweepCmd {
    Start { interval_ms: Option<u32>, step: bool, captures: Option<u32> },
    Pause,
    Resume,
    Stop,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    Help(Option<String>),
    Status,
    Sweep(SweepCmd),
    Capture,
    Rect(Option<[u32; 4]>),
    Train { rank: Option<u32> },
    RelightLight { direction: [f64; 3], spread_deg: Option<f64> },
    RelightEnvmap(String),
    RelightLastProbe,
    Eta(crate::pipeline::relight::EtaChoice),
    Sessions,
    SessionSelect(String),
    SessionDelete(String),
    ConfigGet(String),
    ConfigSet(String, String),
    Coverage,
}

/// A parse failure: the reply's code and message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseError {
    pub code: Code,
    pub message: String,
}

fn err(code: Code, message: impl Into<String>) -> ParseError {
    ParseError { code, message: message.into() }
}

/// Decimal digits to u32, saturating at `u32::MAX`.
pub fn parse_u32_saturating(s: &str) -> Option<u32> {
    if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    Some(s.bytes().fold(0u32, |acc, b| acc.saturating_mul(10).saturating_add(u32::from(b - b'0'))))
}

fn number(s: &str) -> Result<f64, ParseError> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(err(Code::Syntax, format!("`{s}` is not a finite number"))),
    }
}

fn count(s: &str, what: &str) -> Result<u32, ParseError> {
    parse_u32_saturating(s).ok_or_else(|| err(Code::Syntax, format!("{what} must be a whole number, got `{s}`")))
}

/// A session or file name: 1–64 of `A-Z a-z 0-9 . _ -`, not starting with a dot.
pub fn valid_name(s: &str) -> Result<String, ParseError> {
    let ok = !s.is_empty()
        && s.len() <= MAX_NAME
        && !s.starts_with('.')
        && s.bytes().all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'));
    if ok {
        Ok(s.to_owned())
    } else {
        Err(err(
            Code::Name,
            format!("`{s}` is not a valid name (1–{MAX_NAME} of A-Z a-z 0-9 . _ -, not starting with a dot)"),
        ))
    }
}

/// The ball's box: `X Y SIZE` (a square), or the command line's `X,Y,SIZE`; `X Y W H` and
/// `X,Y,W,H` as before. `None` when it has not 3 or 4 numbers.
fn probe_box(args: &[&str]) -> Option<Result<Command, ParseError>> {
    let parts: Vec<&str> = args.iter().flat_map(|a| a.split(',')).filter(|p| !p.is_empty()).collect();
    let names = ["X", "Y", "SIZE", "H"];
    let v = match parts.iter().zip(names).map(|(p, what)| count(p, what)).collect::<Result<Vec<u32>, _>>() {
        Ok(v) => v,
        Err(e) => return Some(Err(e)),
    };
    let (x, y, w, h) = match (parts.len(), v.as_slice()) {
        (3, &[x, y, size]) => (x, y, size, size),
        (4, &[x, y, w, h]) => (x, y, w, h),
        _ => return None,
    };
    Some(if w == 0 || h == 0 {
        Err(err(Code::Range, "the box needs a positive size"))
    } else {
        Ok(Command::Rect(Some([x, y, w, h])))
    })
}

/// `relight light`: a direction that is not zero and a spread of 0 to 90 degrees.
fn relight_light([x, y, z]: [&str; 3], spread: Option<&str>) -> Result<Command, ParseError> {
    let direction = [number(x)?, number(y)?, number(z)?];
    if direction.iter().all(|c| *c == 0.0) {
        return Err(err(Code::Range, "the light direction must not be zero"));
    }
    let spread = spread.map(number).transpose()?;
    if spread.is_some_and(|e| !(0.0..=90.0).contains(&e)) {
        return Err(err(Code::Range, "the spread must be 0 to 90 degrees"));
    }
    Ok(Command::RelightLight { direction, spread_deg: spread })
}

pub fn parse(line: &str) -> Result<Command, ParseError> {
    let words: Vec<&str> = line.split_whitespace().collect();
    let usage = |name: &str| {
        let spec = COMMANDS.iter().find(|s| s.name == name).map_or("", |s| s.usage);
        err(Code::Syntax, format!("usage: {spec}"))
    };
    let Some((&head, rest)) = words.split_first() else {
        return Err(err(Code::Syntax, "empty line; type `help`"));
    };
    match (head, rest) {
        ("help", []) => Ok(Command::Help(None)),
        ("help", [topic]) => Ok(Command::Help(Some((*topic).to_owned()))),
        ("status", []) => Ok(Command::Status),
        ("capture", []) => Ok(Command::Capture),
        ("sessions", []) => Ok(Command::Sessions),
        ("coverage", []) => Ok(Command::Coverage),
        ("sweep", ["pause"]) => Ok(Command::Sweep(SweepCmd::Pause)),
        ("sweep", ["resume"]) => Ok(Command::Sweep(SweepCmd::Resume)),
        ("sweep", ["stop"]) => Ok(Command::Sweep(SweepCmd::Stop)),
        ("sweep", ["start", opts @ ..]) => sweep_start(opts).ok_or_else(|| usage("sweep"))?,
        ("probe", ["box", "auto"]) => Ok(Command::Rect(None)),
        ("probe", ["box", numbers @ ..]) => probe_box(numbers).ok_or_else(|| usage("probe"))?,
        ("train", []) => Ok(Command::Train { rank: None }),
        ("train", ["rank", k]) => match count(k, "the rank")? {
            0 => Err(err(Code::Range, "the rank must be at least 1")),
            k => Ok(Command::Train { rank: Some(k) }),
        },
        ("relight", ["light", x, y, z, e @ ..]) if e.len() <= 1 => relight_light([x, y, z], e.first().copied()),
        // The command line's spelling, X,Y,Z[:SPREAD].
        ("relight", ["light", spec]) => relight_spec(spec).ok_or_else(|| usage("relight"))?,
        ("relight", ["envmap", name]) => Ok(Command::RelightEnvmap(valid_name(name)?)),
        ("relight", ["last-probe"]) => Ok(Command::RelightLastProbe),
        ("eta", ["gcv"]) => Ok(Command::Eta(EtaChoice::Gcv)),
        ("eta", ["auto"]) => Err(err(
            Code::Range,
            "`auto` is retired as an η (GCV per probe relit below the session's η on every scene measured): `eta session` (the default) or `eta gcv`",
        )),
        ("eta", ["session"]) => Ok(Command::Eta(EtaChoice::Session)),
        ("eta", [v]) => match number(v)? {
            v if v >= 0.0 => Ok(Command::Eta(EtaChoice::Given(v))),
            _ => Err(err(Code::Range, "η must be ≥ 0")),
        },
        ("session", ["select", name]) => Ok(Command::SessionSelect(valid_name(name)?)),
        ("session", ["delete", name]) => Ok(Command::SessionDelete(valid_name(name)?)),
        ("config", ["get", key]) => Ok(Command::ConfigGet((*key).to_owned())),
        ("config", ["set", key, value]) => Ok(Command::ConfigSet((*key).to_owned(), (*value).to_owned())),
        (name, _) if COMMANDS.iter().any(|s| s.name == name) => Err(usage(name)),
        (name, _) => Err(err(
            Code::Unknown,
            format!("unknown command `{}`; type `help`", name.chars().take(32).collect::<String>()),
        )),
    }
}

/// `sweep start [continuous MS | step] [n N]`; `None` where the words are not of that form.
fn sweep_start(opts: &[&str]) -> Option<Result<Command, ParseError>> {
    let (mut interval_ms, mut step, mut captures) = (None, false, None);
    let mut i = 0;
    while i < opts.len() {
        match (opts[i], opts.get(i + 1)) {
            ("continuous", Some(t)) => {
                interval_ms = Some(match count(t, "the interval (ms)") {
                    Ok(v) => v,
                    Err(e) => return Some(Err(e)),
                });
                i += 2;
            }
            ("step", _) => {
                step = true;
                i += 1;
            }
            ("n", Some(n)) => {
                captures = Some(match count(n, "the number of captures") {
                    Ok(v) => v,
                    Err(e) => return Some(Err(e)),
                });
                i += 2;
            }
            _ => return None,
        }
    }
    Some(if step && interval_ms.is_some() {
        Err(err(Code::Syntax, "choose continuous MS or step, not both"))
    } else if interval_ms == Some(0) {
        Err(err(Code::Range, "the interval must be at least 1 ms"))
    } else {
        Ok(Command::Sweep(SweepCmd::Start { interval_ms, step, captures }))
    })
}

/// `relight light X,Y,Z[:SPREAD]`, the command line's spelling; `None` where it is not of that
/// form.
fn relight_spec(spec: &str) -> Option<Result<Command, ParseError>> {
    let (dir, spread) = match spec.split_once(':') {
        Some((d, e)) => (d, Some(e)),
        None => (spec, None),
    };
    match dir.split(',').collect::<Vec<_>>()[..] {
        [x, y, z] => Some(relight_light([x, y, z], spread)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_parse() {
        assert_eq!(parse("status"), Ok(Command::Status));
        assert_eq!(
            parse("  sweep   start continuous 400 n 272 "),
            Ok(Command::Sweep(SweepCmd::Start { interval_ms: Some(400), step: false, captures: Some(272) }))
        );
        assert_eq!(
            parse("sweep start step"),
            Ok(Command::Sweep(SweepCmd::Start { interval_ms: None, step: true, captures: None }))
        );
        assert_eq!(parse("probe box 1 2 30"), Ok(Command::Rect(Some([1, 2, 30, 30]))));
        assert_eq!(parse("probe box 1,2,30"), Ok(Command::Rect(Some([1, 2, 30, 30]))));
        assert_eq!(parse("probe box 1 2 30 30"), Ok(Command::Rect(Some([1, 2, 30, 30]))));
        assert_eq!(parse("probe box 1,2,30,30"), Ok(Command::Rect(Some([1, 2, 30, 30]))));
        assert_eq!(parse("probe box 1 2 30 40"), Ok(Command::Rect(Some([1, 2, 30, 40]))));
        assert!(matches!(parse("probe box 1 2 0"), Err(e) if e.message.contains("positive")));
        assert!(matches!(parse("probe box 1 2"), Err(e) if e.message.contains("usage: probe box X Y SIZE")));
        assert!(matches!(parse("probe box 1 2 3 4 5"), Err(e) if e.message.contains("usage")));
        assert_eq!(parse("probe box auto"), Ok(Command::Rect(None)));
        assert_eq!(
            parse("relight light 0 1 1 40"),
            Ok(Command::RelightLight { direction: [0.0, 1.0, 1.0], spread_deg: Some(40.0) })
        );
        // The command line's spelling too, with the same checks.
        assert_eq!(
            parse("relight light 0,1,1:40"),
            Ok(Command::RelightLight { direction: [0.0, 1.0, 1.0], spread_deg: Some(40.0) })
        );
        assert_eq!(
            parse("relight light -0.5,0.7,0.5"),
            Ok(Command::RelightLight { direction: [-0.5, 0.7, 0.5], spread_deg: None })
        );
        assert_eq!(parse("relight light 0,0,0").unwrap_err().code.as_str(), "range");
        assert_eq!(parse("relight light 0,1,1:95").unwrap_err().code.as_str(), "range");
        assert!(matches!(parse("relight light 0,1"), Err(e) if e.message.starts_with("usage: relight")));
        assert_eq!(parse("eta 1e-3"), Ok(Command::Eta(EtaChoice::Given(1e-3))));
        assert_eq!(parse("eta gcv"), Ok(Command::Eta(EtaChoice::Gcv)));
        assert!(matches!(parse("eta auto"), Err(e) if e.message.contains("retired")));
        assert_eq!(parse("eta session"), Ok(Command::Eta(EtaChoice::Session)));
        assert_eq!(parse("train rank 32"), Ok(Command::Train { rank: Some(32) }));
        assert_eq!(parse("session select kitchen-2"), Ok(Command::SessionSelect("kitchen-2".into())));
    }

    /// `help relight` names every map `relight envmap` takes without a file.
    #[test]
    fn the_relight_usage_names_the_built_in_maps() {
        let usage = COMMANDS.iter().find(|s| s.name == "relight").map(|s| s.usage).unwrap_or_default();
        for (name, _) in crate::probe::envmap::BUILTIN {
            assert!(usage.contains(name), "{name} is missing from `{usage}`");
        }
    }

    #[test]
    fn bad_lines_get_codes() {
        assert_eq!(parse("frobnicate").unwrap_err().code.as_str(), "unknown");
        assert_eq!(parse("sweep sideways").unwrap_err().code.as_str(), "syntax");
        assert_eq!(parse("sweep start continuous 0").unwrap_err().code.as_str(), "range");
        assert_eq!(parse("relight light 0 0 0").unwrap_err().code.as_str(), "range");
        assert_eq!(parse("eta NaN").unwrap_err().code.as_str(), "syntax");
        assert_eq!(parse("eta -1").unwrap_err().code.as_str(), "range");
        assert_eq!(parse("").unwrap_err().code.as_str(), "syntax");
        for hostile in ["../etc", "a/b", ".hidden", "x\\y", "", &"n".repeat(65)] {
            assert_eq!(valid_name(hostile).unwrap_err().code.as_str(), "name", "{hostile:?}");
        }
        assert_eq!(parse("session delete ../../etc").unwrap_err().code.as_str(), "name");
    }

    #[test]
    fn numbers_saturate() {
        assert_eq!(parse_u32_saturating("99999999999999999999"), Some(u32::MAX));
        assert_eq!(parse_u32_saturating("12"), Some(12));
        assert_eq!(parse_u32_saturating("-1"), None);
        assert_eq!(parse_u32_saturating("1e3"), None);
        assert_eq!(
            parse("sweep start n 99999999999999999999"),
            Ok(Command::Sweep(SweepCmd::Start { interval_ms: None, step: false, captures: Some(u32::MAX) }))
        );
    }

    #[test]
    fn every_command_has_help() {
        for s in COMMANDS {
            assert!(!s.help.is_empty() && s.usage.starts_with(s.name));
        }
    }
}
