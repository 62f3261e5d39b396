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

/// Decoding table for 8-bit sRGB.
pub fn srgb8_table() -> [f32; 256] {
    let mut t = [0.0; 256];
    for (i, x) in t.iter_mut().enumerate() {
        *x = srgb_decode(i as f32 / 255.0);
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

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
