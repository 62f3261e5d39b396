use super::*;
use std::path::Path;

const UNIT: &str = include_str!("../../../systemd/probelight.service");
const RULES: &str = include_str!("../../../board/udev/99-probelight.rules");
const SYSUSERS: &str = include_str!("../../../systemd/probelight.sysusers");

fn shipped(name: &str) -> Board {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("board").join(name);
    Board::load(&path).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// `DeviceAllow=` entries of the unit, without their access mode.
fn allowed() -> Vec<&'static str> {
    UNIT.lines().filter_map(|l| l.strip_prefix("DeviceAllow=")).filter_map(|v| v.split_whitespace().next()).collect()
}

/// The groups the service runs with: its own, the supplementary ones, and those sysusers puts
/// the user in.
fn groups() -> Vec<&'static str> {
    let mut g: Vec<&str> = UNIT
        .lines()
        .filter_map(|l| l.strip_prefix("SupplementaryGroups=").or_else(|| l.strip_prefix("Group=")))
        .flat_map(str::split_whitespace)
        .collect();
    g.extend(SYSUSERS.lines().filter_map(|l| l.strip_prefix("m probelight ")).map(str::trim));
    g
}

/// A udev rule's `KEY=="VALUE"` matches and its `GROUP="…"`.
struct Rule {
    kernel: Option<&'static str>,
    subsystem: Option<&'static str>,
    group: Option<&'static str>,
}

fn rules() -> Vec<Rule> {
    let value = |line: &'static str, key: &str| {
        let start = line.find(key)? + key.len();
        let rest = &line[start..];
        Some(&rest[..rest.find('"')?])
    };
    RULES
        .lines()
        .filter(|l| !l.trim_start().starts_with('#') && !l.trim().is_empty())
        .map(|l| Rule {
            kernel: value(l, "KERNEL==\""),
            subsystem: value(l, "SUBSYSTEM==\""),
            group: value(l, "GROUP=\""),
        })
        .collect()
}

/// udev's glob: `*`, `?` and one `[a-z0-9]` class at a time.
fn glob(pattern: &str, name: &str) -> bool {
    match (pattern.as_bytes().first(), name.as_bytes().first()) {
        (None, None) => true,
        (Some(b'*'), _) => glob(&pattern[1..], name) || (!name.is_empty() && glob(pattern, &name[1..])),
        (Some(b'['), Some(&c)) => {
            let Some(end) = pattern.find(']') else { return false };
            let class = &pattern.as_bytes()[1..end];
            let hit = class.windows(3).any(|w| w[1] == b'-' && (w[0]..=w[2]).contains(&c)) || class.contains(&c);
            hit && glob(&pattern[end + 1..], &name[1..])
        }
        (Some(b'?'), Some(_)) => glob(&pattern[1..], &name[1..]),
        (Some(p), Some(c)) => p == c && glob(&pattern[1..], &name[1..]),
        _ => false,
    }
}

#[test]
fn globs_match_as_udev_does() {
    assert!(glob("gpiomem*", "gpiomem") && glob("gpiomem*", "gpiomem0"));
    assert!(glob("ttyGS[0-9]*", "ttyGS0") && !glob("ttyGS[0-9]*", "ttyGSx"));
    assert!(!glob("gpiochip*", "gpiomem0") && glob("video?", "video3") && !glob("video?", "video"));
}

/// What the issue measured: on a Pi 5 rppal maps the RP1's registers through /dev/gpiomem0, on
/// a Pi 4 through /dev/gpiomem; each profile's list says so, and both need the GPIO chips.
#[test]
fn each_board_lists_the_gpio_node_its_soc_has() {
    let gpiomem =
        |b: &Board| b.device_nodes().into_iter().filter(|n| n.by == "gpio").map(|n| n.path).collect::<Vec<_>>();
    assert_eq!(gpiomem(&shipped("rpi5.toml")), ["/dev/gpiomem0", "/dev/gpiochip*"]);
    assert_eq!(gpiomem(&shipped("rpi4.toml")), ["/dev/gpiomem", "/dev/gpiochip*"]);
    assert_eq!(gpiomem(&shipped("zero2w.toml")), ["/dev/gpiomem", "/dev/gpiochip*"]);
    let rpi5 = shipped("rpi5.toml").device_nodes();
    for want in ["/dev/media*", "/dev/video*", "/dev/v4l-subdev*", "/dev/dma_heap/*", "/dev/ttyGS0"] {
        assert!(rpi5.iter().any(|n| n.path == want), "{want} missing from {rpi5:?}");
    }
    assert!(shipped("sim.toml").device_nodes().is_empty(), "the sim board opens no device");
}

/// Every node of every shipped profile is allowed by the unit, given to a group the service is
/// in, and (where the distribution does not) given that group by our udev rule.
#[test]
fn the_unit_and_the_udev_rule_cover_every_node_of_every_board() {
    let (allowed, groups, rules) = (allowed(), groups(), rules());
    for name in ["rpi4.toml", "rpi5.toml", "zero2w.toml", "sim.toml"] {
        for n in shipped(name).device_nodes() {
            let need = match n.allow {
                Allow::Class(c) => format!("char-{c}"),
                Allow::Path => n.path.clone(),
            };
            assert!(allowed.contains(&need.as_str()), "{name}: {} needs DeviceAllow={need} in the unit", n.path);
            assert!(
                groups.contains(&n.group),
                "{name}: {} is for group {}, which the service is not in",
                n.path,
                n.group
            );
            if n.group_by == GroupBy::OurRule {
                let covered = rules.iter().any(|r| {
                    let by_name = r.kernel.is_none_or(|k| glob(k, &n.example));
                    let by_subsystem = r.subsystem.is_none_or(|s| s == n.subsystem);
                    (r.kernel.is_some() || r.subsystem.is_some()) && by_name && by_subsystem && r.group == Some(n.group)
                });
                assert!(covered, "{name}: no udev rule gives {} ({}) to group {}", n.path, n.example, n.group);
            }
        }
    }
}

/// The unit's list holds nothing no board needs (a stale entry is an open door).
#[test]
fn the_unit_allows_no_device_that_no_board_opens() {
    let needed: Vec<String> = ["rpi4.toml", "rpi5.toml", "zero2w.toml"]
        .iter()
        .flat_map(|name| shipped(name).device_nodes())
        .map(|n| match n.allow {
            Allow::Class(c) => format!("char-{c}"),
            Allow::Path => n.path,
        })
        .collect();
    // Serial lights and consoles on USB adapters (ttyUSB, ttyACM) are a maker's choice no
    // shipped profile makes; the unit keeps them, as board/README.md offers them.
    let offered = ["char-ttyUSB", "char-ttyACM"];
    for a in allowed() {
        assert!(needed.iter().any(|n| n == a) || offered.contains(&a), "the unit allows {a}, which no board opens");
    }
}
