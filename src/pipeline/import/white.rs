//! The sensor's white: the code at which it clips, in the files' own units.
//!
//! A sensor of b bits whose codes are written into 16-bit files by a shift (code · 2^(16−b))
//! clips at w_b = 65536 − 2^(16−b): 65472 for 10 bits, 65520 for 12, 65532 for 14. What it
//! clipped piles up on w_b, the largest code of every frame the light saturated, and nothing lies
//! above it. Left at the format's 65535, those samples would be relit as if they had been
//! measured. So, when no `--white` is given, the import samples frames evenly over the sweep and
//! takes w_b as the white when the evidence is strong: no sampled frame holds a code above w_b,
//! and at least [`MIN_PILED_FRAMES`] of them (and an eighth of those sampled) have w_b as their
//! largest code with a pile-up there ([`PLATEAU_SHARE`] of their samples). Weaker evidence — one
//! frame, or a code of another form — is only noted ([`Plateau`]).
//!
//! A white w < 65535 scales every sample by 65535 / w and clamps at 1, so that what sat at w is
//! stored at the largest code, which training marks as clipped ([`crate::session::clip_map`]);
//! relighting is linear, so the scale cancels.

use super::{ImportError, Transfer};
use crate::base::LinearImage;
use crate::image_io;
use std::path::{Path, PathBuf};

/// Sensor depths whose shifted white is looked for.
pub const SENSOR_BITS: [u32; 3] = [10, 12, 14];

/// Frames sampled for the white, evenly over the sweep (all of them when fewer).
pub const WHITE_SAMPLE: usize = 24;

/// Fewest sampled frames piled up on a shifted white for it to be taken.
pub const MIN_PILED_FRAMES: usize = 3;

/// Fewest samples on one code, as a share of the frame's samples, taken as a pile-up.
pub const PLATEAU_SHARE: f64 = 5e-4;

/// The code at which a `bits`-bit sensor shifted into 16-bit files clips: 65536 − 2^(16−bits).
pub fn shifted_white(bits: u32) -> u32 {
    65536 - (1 << (16 - bits))
}

/// The linear value a `white` code decodes to in files of `largest` codes; 1.0 for the
/// format's own largest code.
pub fn white_level(white: u32, largest: u32, transfer: Transfer) -> f32 {
    let code = white as f32 / largest as f32;
    if image_io::decodes_as_srgb(transfer, largest) {
        crate::base::transfer::srgb_decode(code)
    } else {
        code
    }
}

/// Scales `img` so that `level` becomes 1 and clamps above: what was at or above the sensor's
/// white is at the stored frame's largest code.
pub(super) fn apply_white(img: &mut LinearImage, level: f32) {
    if level < 1.0 {
        img.data.iter_mut().for_each(|v| *v = (*v / level).min(1.0));
    }
}

/// The level of the white `code` for `path`'s files, checked against what the file can hold.
pub(super) fn white_for(path: &Path, code: Option<u32>, transfer: Transfer) -> Result<f32, ImportError> {
    let Some(white) = code else { return Ok(1.0) };
    match image_io::largest_code(path) {
        None => Err(ImportError::WhiteOnFloat { path: path.to_owned(), white }),
        Some(largest) if white == 0 || white > largest => {
            Err(ImportError::WhiteTooLarge { path: path.to_owned(), white, largest })
        }
        Some(largest) => Ok(white_level(white, largest, transfer)),
    }
}

/// A frame's brightest code, in the file's units, and how many samples hold it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Top {
    pub code: u32,
    pub samples: usize,
    /// All the frame's samples.
    pub of: usize,
}

impl Top {
    /// Whether enough of the frame's samples sit on its top code to be a pile-up.
    pub fn piled(&self) -> bool {
        self.code > 0 && (self.samples as f64) >= (PLATEAU_SHARE * self.of as f64).max(16.0)
    }
}

/// The brightest code of `img`, decoded from files of `largest` codes under `transfer`.
pub fn top(img: &LinearImage, largest: u32, transfer: Transfer) -> Top {
    let top = img.data.iter().copied().filter(|v| v.is_finite()).fold(0.0f32, f32::max);
    let samples = img.data.iter().filter(|&&v| v == top).count();
    let coded =
        if image_io::decodes_as_srgb(transfer, largest) { crate::base::transfer::srgb_encode(top) } else { top };
    Top { code: (coded.clamp(0.0, 1.0) * largest as f32).round() as u32, samples, of: img.data.len() }
}

/// A frame whose brightest samples pile up on one code below the format's largest: the mark of a
/// sensor that clips below the file's white, which `--white CODE` tells the import.
#[derive(Debug, Clone, PartialEq)]
pub struct Plateau {
    pub frame: PathBuf,
    /// The code, in the file's units.
    pub code: u32,
    /// Samples at it.
    pub samples: usize,
}

/// The plateau of a 16-bit frame (see [`Plateau`]), if its largest sample is below the format's
/// largest code and at least [`PLATEAU_SHARE`] of its samples sit there.
pub fn plateau(img: &LinearImage, path: &Path, largest: u32, transfer: Transfer) -> Option<Plateau> {
    if largest != 65535 {
        return None;
    }
    let t = top(img, largest, transfer);
    (t.code < largest && t.piled()).then(|| Plateau { frame: path.to_owned(), code: t.code, samples: t.samples })
}

/// A white taken from the frames (see the module's doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DetectedWhite {
    /// The code, in the files' units.
    pub code: u32,
    /// The sensor depth it belongs to.
    pub bits: u32,
    /// Sampled frames piled up on it.
    pub piled: usize,
    /// Frames sampled.
    pub sampled: usize,
}

/// The frames sampled of `n`: [`WHITE_SAMPLE`] spread evenly from the first to the last.
pub fn sample_indices(n: usize) -> Vec<usize> {
    crate::base::evenly(n, WHITE_SAMPLE)
}

/// The shifted white the sampled frames' tops give strong evidence of (see the module's doc),
/// for 16-bit files.
pub fn detect(tops: &[Top]) -> Option<DetectedWhite> {
    let highest = tops.iter().map(|t| t.code).max()?;
    let bits = SENSOR_BITS.into_iter().find(|&b| shifted_white(b) == highest)?;
    let piled = tops.iter().filter(|t| t.code == highest && t.piled()).count();
    let needed = MIN_PILED_FRAMES.max(tops.len().div_ceil(8));
    (piled >= needed).then_some(DetectedWhite { code: highest, bits, piled, sampled: tops.len() })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(code: u32, samples: usize) -> Top {
        Top { code, samples, of: 10_000 }
    }

    #[test]
    fn shifted_whites_are_the_codes_a_shifted_sensor_clips_at() {
        assert_eq!(SENSOR_BITS.map(shifted_white), [65472, 65520, 65532]);
        // A b-bit sensor's largest code 2^b − 1, shifted by 16 − b.
        for b in SENSOR_BITS {
            assert_eq!(((1u32 << b) - 1) << (16 - b), shifted_white(b));
        }
    }

    #[test]
    fn a_white_is_taken_only_on_strong_evidence() {
        let piled = t(65520, 40);
        let dark = t(31000, 1);
        let detected = detect(&[piled, dark, piled, dark, piled, dark]).expect("three of six piled");
        assert_eq!((detected.code, detected.bits, detected.piled, detected.sampled), (65520, 12, 3, 6));
        // Two frames are not many.
        assert_eq!(detect(&[piled, dark, piled, dark]), None);
        // A single sample at the code is no pile-up.
        assert_eq!(detect(&[t(65520, 1), t(65520, 1), t(65520, 1)]), None);
        // One frame above it: the file's range is used, the sensor does not clip there.
        assert_eq!(detect(&[piled, piled, piled, t(65535, 2)]), None);
        // A pile-up at a code of no shifted sensor (a gain, a processed file) is only noted.
        assert_eq!(detect(&[t(60000, 40); 5]), None);
        // With 24 sampled, an eighth (3) suffices; 14- and 10-bit whites are found the same way.
        let mut tops = vec![dark; 21];
        tops.extend([t(65532, 40); 3]);
        assert_eq!(detect(&tops).map(|d| d.bits), Some(14));
        assert_eq!(detect(&[t(65472, 40); 3]).map(|d| d.bits), Some(10));
        assert_eq!(detect(&[]), None);
    }

    #[test]
    fn the_sample_spans_the_sweep() {
        assert_eq!(sample_indices(5), vec![0, 1, 2, 3, 4]);
        let s = sample_indices(150);
        assert_eq!((s.len(), s[0], s[WHITE_SAMPLE - 1]), (WHITE_SAMPLE, 0, 149));
        assert!(s.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn the_top_is_read_in_the_files_codes() {
        let mut img = LinearImage { width: 4, height: 4, data: vec![0.25; 48] };
        img.data[..20].fill(65520.0 / 65535.0);
        assert_eq!(top(&img, 65535, Transfer::Linear), Top { code: 65520, samples: 20, of: 48 });
        assert!(top(&img, 65535, Transfer::Linear).piled());
        let mut lit = img.clone();
        apply_white(&mut lit, white_level(65520, 65535, Transfer::Linear));
        assert!(lit.data[..20].iter().all(|&v| v == 1.0));
        assert!((lit.data[30] - 0.25 * 65535.0 / 65520.0).abs() < 1e-6);
    }
}
