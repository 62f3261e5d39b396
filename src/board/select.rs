//! A board file that names a shipped profile instead of spelling one out, as the package's
//! `/etc/probelight/board.toml` does:
//!
//! ```toml
//! board = "auto"                          # or "rpi4", "rpi5", "zero2w"
//! profiles = "/usr/share/probelight/board" # where the named profiles live (default: beside this file)
//!
//! [button]                                # optional: keys of the chosen profile, replaced
//! pin = 27
//! ```
//!
//! `auto` reads the machine's device-tree model (`/sys/firmware/devicetree/base/model`, which
//! `/proc/device-tree/model` links to; the service's `ProcSubset=pid` hides the `/proc` name)
//! and picks the profile of that Raspberry Pi ([`MODELS`]). Every other table or key in the file
//! replaces the profile's own, key by key, so a maker's change survives package upgrades of the
//! profiles.

use std::path::{Path, PathBuf};

/// Where the device tree names the machine.
pub const MODEL_PATH: &str = "/sys/firmware/devicetree/base/model";

/// A Raspberry Pi model probelight ships a profile for, and the GPIO nodes that `rppal` opens
/// on it (read from rppal 0.22's source: `gpio/gpiomem/bcm.rs` and `rp1.rs` map the registers
/// through the named node, `gpio/ioctl.rs` finds the pin's interrupts on the `/dev/gpiochipN`
/// labelled `pinctrl-bcm2835`, `-bcm2711` or `-rp1`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Model {
    /// The profile's name (`board/NAME.toml`).
    pub profile: &'static str,
    /// How the device tree's model string begins on this board.
    pub names: &'static [&'static str],
    pub soc: &'static str,
    /// The node rppal maps the GPIO registers through.
    pub gpiomem: &'static str,
}

pub const MODELS: &[Model] = &[
    Model {
        profile: "rpi5",
        names: &["Raspberry Pi 5", "Raspberry Pi 500", "Raspberry Pi Compute Module 5"],
        soc: "BCM2712",
        gpiomem: "/dev/gpiomem0",
    },
    Model {
        profile: "rpi4",
        names: &["Raspberry Pi 4", "Raspberry Pi 400", "Raspberry Pi Compute Module 4"],
        soc: "BCM2711",
        gpiomem: "/dev/gpiomem",
    },
    Model { profile: "zero2w", names: &["Raspberry Pi Zero 2"], soc: "BCM2837", gpiomem: "/dev/gpiomem" },
];

/// The model whose device-tree name `model` is (trailing NUL and revision ignored).
pub fn model_named(model: &str) -> Option<&'static Model> {
    let model = model.trim_end_matches('\0').trim();
    MODELS.iter().find(|m| m.names.iter().any(|n| model.starts_with(n)))
}

/// The shipped model a profile name belongs to.
pub fn model_of_profile(profile: &str) -> Option<&'static Model> {
    MODELS.iter().find(|m| m.profile == profile)
}

#[derive(Debug, thiserror::Error)]
pub enum SelectError {
    #[error(
        "`board = \"auto\"` cannot read the machine's model from {MODEL_PATH} ({source}): this is not a Raspberry Pi; name a profile (`board = \"rpi5\"`) or write a whole profile (see /usr/share/probelight/board/)"
    )]
    NoModel { source: std::io::Error },
    #[error("`board = \"auto\"`: this machine is a \"{model}\", which has no shipped profile ({}); name one or write a whole profile", known())]
    UnknownModel { model: String },
    #[error("`board` must be \"auto\" or a profile name of letters, digits and `-` ({known}), got \"{name}\"", known = known())]
    BadName { name: String },
}

fn known() -> String {
    MODELS.iter().map(|m| m.profile).collect::<Vec<_>>().join(", ")
}

/// The profile a selector file names, and the line that says how it was chosen.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Choice {
    pub path: PathBuf,
    pub how: String,
}

/// Resolves `board` (the selector's value) to a profile file under `profiles`; `model` reads the
/// device-tree model (only called for `auto`).
pub fn choose(
    board: &str,
    profiles: &Path,
    model: impl FnOnce() -> std::io::Result<String>,
) -> Result<Choice, SelectError> {
    if board == "auto" {
        let text = model().map_err(|source| SelectError::NoModel { source })?;
        let text = text.trim_end_matches('\0').trim().to_owned();
        let m = model_named(&text).ok_or_else(|| SelectError::UnknownModel { model: text.clone() })?;
        let path = profiles.join(format!("{}.toml", m.profile));
        let how = format!("board auto: {text} → {} ({})", m.profile, path.display());
        return Ok(Choice { path, how });
    }
    if board.is_empty() || !board.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-') {
        return Err(SelectError::BadName { name: board.chars().take(40).collect() });
    }
    let path = profiles.join(format!("{board}.toml"));
    let how = format!("board {board} ({})", path.display());
    Ok(Choice { path, how })
}

/// `overrides` laid over `base`: tables merge key by key, anything else replaces.
pub fn overlay(base: &mut toml::Table, overrides: toml::Table) {
    for (key, value) in overrides {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => overlay(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_tree_models_pick_their_profiles() {
        for (model, profile) in [
            ("Raspberry Pi 5 Model B Rev 1.0\0", "rpi5"),
            ("Raspberry Pi Compute Module 5 Rev 1.0", "rpi5"),
            ("Raspberry Pi 4 Model B Rev 1.5\0", "rpi4"),
            ("Raspberry Pi 400 Rev 1.1", "rpi4"),
            ("Raspberry Pi Zero 2 W Rev 1.0\0", "zero2w"),
        ] {
            assert_eq!(model_named(model).map(|m| m.profile), Some(profile), "{model}");
        }
        for other in ["Raspberry Pi 3 Model B Plus Rev 1.3", "QEMU Virtual Machine", ""] {
            assert_eq!(model_named(other), None, "{other}");
        }
    }

    #[test]
    fn auto_names_what_it_chose_and_refuses_other_machines() {
        let dir = Path::new("/usr/share/probelight/board");
        let c = choose("auto", dir, || Ok("Raspberry Pi 5 Model B Rev 1.0\0".into())).unwrap();
        assert_eq!(c.path, dir.join("rpi5.toml"));
        assert!(c.how.contains("Raspberry Pi 5 Model B Rev 1.0") && c.how.contains("rpi5"), "{}", c.how);
        let missing = || Err(std::io::Error::from(std::io::ErrorKind::NotFound));
        let e = choose("auto", dir, missing).unwrap_err();
        assert!(matches!(e, SelectError::NoModel { .. }), "{e}");
        assert!(std::error::Error::source(&e).is_some(), "the read's error is kept as the source");
        assert!(e.to_string().contains("board = \"rpi5\""), "{e}");
        let e = choose("auto", dir, || Ok("Raspberry Pi 3 Model B Rev 1.2".into())).unwrap_err();
        assert!(matches!(&e, SelectError::UnknownModel { model } if model == "Raspberry Pi 3 Model B Rev 1.2"), "{e}");
        assert_eq!(choose("rpi4", dir, missing).unwrap().path, dir.join("rpi4.toml"));
        assert!(matches!(choose("../etc/passwd", dir, missing), Err(SelectError::BadName { .. })));
    }

    #[test]
    fn overrides_replace_key_by_key() {
        let mut base: toml::Table = toml::from_str("name = \"rpi5\"\n[button]\npin = 17\ndebounce_ms = 30\n").unwrap();
        let over: toml::Table = toml::from_str("[button]\npin = 27\n[web]\nlisten = []\n").unwrap();
        overlay(&mut base, over);
        assert_eq!(base["button"]["pin"].as_integer(), Some(27));
        assert_eq!(base["button"]["debounce_ms"].as_integer(), Some(30));
        assert_eq!(base["web"]["listen"].as_array().map(Vec::len), Some(0));
        assert_eq!(base["name"].as_str(), Some("rpi5"));
    }
}
