//! Raw Bayer formats as libcamera names them, which one a sweep asks for, and whether the one a
//! pipeline granted can be relit from.
//!
//! A libcamera raw stream is named `S{CFA}{BITS}` (one sample in a little-endian 16-bit
//! container, e.g. `SRGGB12`; `SRGGB8` one byte a sample), `S{CFA}{BITS}_CSI2P` (MIPI CSI-2
//! packing: four 10-bit samples in five bytes, two 12-bit samples in three) or, on a Raspberry
//! Pi 5, `{CFA}_PISP_COMP1`/`COMP2`: a lossy compression to 8 bits a sample. The Pi 5's PiSP
//! front end cannot write the CSI-2 packed formats and grants a request for one as `PISP_COMP1`
//! without an error, while an unpacked request is honoured losslessly by the Pi 4 (`SRGGB12`,
//! samples 0–4095) and the Pi 5 (`SBGGR16`, the sensor's bits at the top of 16). So the sweep
//! asks for the unpacked form of the sensor's default ([`unpacked_request`]) and refuses, at
//! configure time, a grant it cannot relight from without loss ([`check_granted`]).
//!
//! The colour filter order is the granted name's, not the sensor profile's: a pipeline that
//! flips the image moves it (an IMX477 advertises `SRGGB12_CSI2P` and delivers `SBGGR16` on a
//! Pi 5).

use super::decode::RawPacking;
use super::sensor_profile::{Cfa, SensorProfile};

/// A raw Bayer layout probelight decodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawFormat {
    pub cfa: Cfa,
    /// Bits a sample carries in its container (16 for `S…16`, whatever the sensor's depth).
    pub bits: u32,
    pub packing: RawPacking,
}

/// What a libcamera pixel format name is, as far as a raw sweep cares.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FormatKind {
    /// Lossless Bayer probelight decodes.
    Bayer(RawFormat),
    /// A lossy compressed Bayer format (the Pi 5's `PISP_COMP1`, `PISP_COMP2`).
    Compressed,
    /// Bayer in a packing probelight does not read (e.g. Intel's `_IPU3`, 14-bit CSI-2).
    UnreadableBayer,
    /// Not a Bayer format (YUV, RGB, MJPEG): the processed stream's business.
    NotBayer,
}

fn cfa_of(letters: &str) -> Option<Cfa> {
    match letters {
        "RGGB" => Some(Cfa::Rggb),
        "BGGR" => Some(Cfa::Bggr),
        "GRBG" => Some(Cfa::Grbg),
        "GBRG" => Some(Cfa::Gbrg),
        _ => None,
    }
}

fn cfa_letters(cfa: Cfa) -> &'static str {
    match cfa {
        Cfa::Rggb => "RGGB",
        Cfa::Bggr => "BGGR",
        Cfa::Grbg => "GRBG",
        Cfa::Gbrg => "GBRG",
    }
}

/// Classifies a libcamera pixel format name (`PixelFormat::to_string`).
pub fn classify(name: &str) -> FormatKind {
    if name.contains("_PISP_COMP") {
        return FormatKind::Compressed;
    }
    let Some(rest) = name.strip_prefix('S') else { return FormatKind::NotBayer };
    let Some(cfa) = rest.get(..4).and_then(cfa_of) else { return FormatKind::NotBayer };
    let rest = &rest[4..];
    let (depth, suffix) = rest.split_at(rest.find(|c: char| !c.is_ascii_digit()).unwrap_or(rest.len()));
    let Ok(bits) = depth.parse::<u32>() else { return FormatKind::NotBayer };
    let packing = match (bits, suffix) {
        (8, "") => RawPacking::Eight,
        (10 | 12 | 14 | 16, "") => RawPacking::Sixteen,
        (10, "_CSI2P") => RawPacking::Csi2P10,
        (12, "_CSI2P") => RawPacking::Csi2P12,
        _ => return FormatKind::UnreadableBayer,
    };
    FormatKind::Bayer(RawFormat { cfa, bits, packing })
}

/// The lossless format to ask a raw stream for, given the stream's default (`default`) and the
/// formats it lists (`offered`, possibly empty when the pipeline lists none): the unpacked form
/// at the default's depth (`SRGGB12` for `SRGGB12_CSI2P`), else an unpacked 16-bit form of the
/// same pattern when that is what is listed, else the default itself when it is lossless Bayer.
/// `None`: the default is not Bayer (the stream is not raw).
pub fn unpacked_request(default: &str, offered: &[String]) -> Option<String> {
    let (cfa, bits) = match classify(default) {
        FormatKind::Bayer(f) => (f.cfa, f.bits),
        // A compressed default (a Pi 5 stream generated for its sensor's packed mode) names no
        // depth: ask for the 16-bit container, which the PiSP front end fills losslessly.
        FormatKind::Compressed => {
            let letters = default.get(..4)?;
            (cfa_of(letters)?, 16)
        }
        FormatKind::UnreadableBayer | FormatKind::NotBayer => return None,
    };
    let letters = cfa_letters(cfa);
    let unpacked = format!("S{letters}{bits}");
    let sixteen = format!("S{letters}16");
    if offered.is_empty() || offered.contains(&unpacked) {
        return Some(unpacked);
    }
    if offered.contains(&sixteen) {
        return Some(sixteen);
    }
    match classify(default) {
        FormatKind::Bayer(_) => Some(default.to_owned()),
        _ => Some(unpacked),
    }
}

/// Why a granted raw format is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RawFormatError {
    #[error(
        "the pipeline granted the raw format {granted} when {asked} was asked for: a lossy compression, and probelight does not relight from lossy raw data; Raspberry Pi 4 and 5 pipelines grant the unpacked format losslessly, so update libcamera (on Raspberry Pi OS: `sudo apt full-upgrade`)"
    )]
    Compressed { granted: String, asked: String },
    #[error(
        "the pipeline granted the raw format {granted} when {asked} was asked for, a packing probelight cannot read"
    )]
    Unreadable { granted: String, asked: String },
}

/// The granted raw format's layout, or why it is refused (`asked`: what was asked for, for the
/// message). A granted non-Bayer format is `Ok(None)`: the pipeline gave a processed stream.
pub fn check_granted(asked: &str, granted: &str) -> Result<Option<RawFormat>, RawFormatError> {
    let pair = || (granted.to_owned(), asked.to_owned());
    match classify(granted) {
        FormatKind::Bayer(f) => Ok(Some(f)),
        FormatKind::NotBayer => Ok(None),
        FormatKind::Compressed => {
            let (granted, asked) = pair();
            Err(RawFormatError::Compressed { granted, asked })
        }
        FormatKind::UnreadableBayer => {
            let (granted, asked) = pair();
            Err(RawFormatError::Unreadable { granted, asked })
        }
    }
}

impl RawFormat {
    /// The sensor profile for samples in this format: its colour filter order, and its black
    /// and white levels moved to this container's depth. A container deeper than the sensor
    /// holds the sensor's bits at its top (a 12-bit sample `v` arrives as `v · 16` in a 16-bit
    /// container), so the levels scale by `2^(bits − sensor bits)`.
    pub fn profile(&self, sensor: &SensorProfile) -> SensorProfile {
        let scale = f64::from(1u32 << self.bits) / f64::from(1u32 << sensor.bits);
        SensorProfile {
            cfa: self.cfa,
            bits: self.bits,
            black_level: sensor.black_level * scale,
            white_level: sensor.white_level * scale,
            ..sensor.clone()
        }
    }
}

#[cfg(test)]
mod tests;
