//! Transfer functions between encoded pixel values and linear radiance.
//!
//! sRGB (IEC 61966-2-1): `L = V/12.92` for `V ≤ 0.04045`, else `((V + 0.055)/1.055)^2.4`.

/// How stored values map to linear radiance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Transfer {
    /// sRGB for 8-bit input, linear for 16-bit and float input.
    Auto,
    Linear,
    Srgb,
}

impl std::str::FromStr for Transfer {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "auto" => Ok(Transfer::Auto),
            "linear" => Ok(Transfer::Linear),
            "srgb" => Ok(Transfer::Srgb),
            _ => Err(format!("transfer must be auto, linear or srgb, got `{s}`")),
        }
    }
}

/// sRGB-encoded value in [0, 1] to linear.
pub fn srgb_decode(v: f32) -> f32 {
    if v <= 0.040_45 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear value to sRGB-encoded, clamped to [0, 1].
pub fn srgb_encode(l: f32) -> f32 {
    let l = l.clamp(0.0, 1.0);
    if l <= 0.003_130_8 {
        l * 12.92
    } else {
        1.055 * l.powf(1.0 / 2.4) - 0.055
    }
}

/// A linear value as an 8-bit sRGB code (clamped to [0, 1] first): what previews and pictures
/// people look at store.
pub fn srgb_encode8(l: f32) -> u8 {
    (srgb_encode(l) * 255.0).round() as u8
}

/// Decoding table for 8-bit sRGB.
pub fn srgb8_table() -> [f32; 256] {
    let mut t = [0.0; 256];
    for (i, x) in t.iter_mut().enumerate() {
        *x = srgb_decode(i as f32 / 255.0);
    }
    t
}

/// The inverse of [`srgb8_table`] on its own values: which 8-bit code, if any, decodes to exactly
/// a given f32. Values are bucketed by their top 16 bits (exponent and 7 mantissa bits: 0.78 %
/// wide), and neighbouring codes lie at least 0.94 % apart, so a bucket's first code at or above
/// its lower edge, or the next, is the only candidate.
pub struct Srgb8Inverse {
    table: [f32; 256],
    first: Vec<u8>,
}

impl Srgb8Inverse {
    /// Buckets up to and including 1.0 (`0x3F80_0000 >> 16`).
    const BUCKETS: u32 = (0x3F80_0000 >> 16) + 1;

    pub fn new() -> Self {
        let table = srgb8_table();
        let mut first = Vec::with_capacity(Self::BUCKETS as usize);
        let mut c = 0usize;
        for b in 0..Self::BUCKETS {
            let lower = f32::from_bits(b << 16);
            while c < 255 && table[c] < lower {
                c += 1;
            }
            first.push(c as u8);
        }
        Srgb8Inverse { table, first }
    }

    /// The code that decodes to exactly `v`.
    #[inline]
    pub fn code(&self, v: f32) -> Option<u8> {
        let c = usize::from(*self.first.get((v.to_bits() >> 16) as usize)?);
        if self.table[c] == v {
            Some(c as u8)
        } else if c < 255 && self.table[c + 1] == v {
            Some(c as u8 + 1)
        } else {
            None
        }
    }
}

impl Default for Srgb8Inverse {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_inverse_finds_every_code_and_nothing_between() {
        let inv = Srgb8Inverse::new();
        let t = srgb8_table();
        for c in 0..256 {
            assert_eq!(inv.code(t[c]), Some(c as u8), "code {c}");
            if c < 255 {
                let mid = 0.5 * (t[c] + t[c + 1]);
                assert_eq!(inv.code(mid), None);
                assert_eq!(inv.code(f32::from_bits(t[c].to_bits() + 1)), None);
            }
        }
        // Neighbouring codes are further apart than a bucket is wide, as the lookup assumes.
        assert!((2..256).all(|c| t[c] / t[c - 1] > 1.0 + 1.0 / 128.0));
        for v in [f32::NAN, -0.5, 1.0000001, 2.0, f32::INFINITY] {
            assert_eq!(inv.code(v), None, "{v}");
        }
    }

    #[test]
    fn srgb_round_trips_and_hits_reference_points() {
        for i in 0..=1000 {
            let l = i as f32 / 1000.0;
            assert!((srgb_decode(srgb_encode(l)) - l).abs() < 1e-5);
        }
        // 50 % grey in sRGB is 21.4 % linear; the knee is continuous.
        assert!((srgb_decode(0.5) - 0.214_041).abs() < 1e-5);
        assert!((srgb_decode(0.040_45) - 0.040_45 / 12.92).abs() < 1e-7);
    }
}
