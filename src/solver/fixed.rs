//! Fixed-point probe vectors.
//!
//! Q format: unsigned 16-bit, `x = v / 65535` (UQ0.16 with full-scale 65535), where `x` is linear
//! radiance relative to the sensor's white level (1.0 = white, the largest value a capture can hold).
//! Encoding rounds to nearest and saturates: `v = round(clamp(x, 0, 1) · 65535)`. For `x ∈ [0, 1]`
//! the round trip error is at most `1 / (2 · 65535) ≈ 7.63e-6`; values outside `[0, 1]` come back
//! clamped and are counted. NaN is refused, never encoded.
//!
//! A vector holds the 64 × 64 probe grid for three channels, interleaved `(y, x, c)`, in a fixed-size
//! boxed array: its size never depends on input.

use std::fmt;

use crate::base::{PROBE_LEN, PROBE_RES};
/// Full scale of the Q format.
pub const Q_ONE: f64 = 65535.0;
/// Largest round-trip error for values in `[0, 1]`.
#[cfg(test)]
pub const Q_ERROR_BOUND: f64 = 0.5 / Q_ONE;

/// Encoding refused a value.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("probe value at element {element} is not a number")]
pub struct NotANumber {
    pub element: usize,
}

/// A probe vector in fixed point.
#[derive(Clone, PartialEq, Eq)]
pub struct ProbeVector {
    values: Box<[u16; PROBE_LEN]>,
}

impl fmt::Debug for ProbeVector {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "ProbeVector({PROBE_RES}x{PROBE_RES}x3)")
    }
}

/// Result of an encoding: the vector and how many values were clamped into `[0, 1]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Encoded {
    pub vector: ProbeVector,
    pub clamped: usize,
}

impl ProbeVector {
    pub fn zeros() -> Self {
        ProbeVector { values: Box::new([0u16; PROBE_LEN]) }
    }

    /// Encodes linear values (length [`PROBE_LEN`]).
    pub fn encode(linear: &[f32]) -> Result<Encoded, NotANumber> {
        assert_eq!(linear.len(), PROBE_LEN, "a probe vector has {PROBE_LEN} values");
        let mut vector = ProbeVector::zeros();
        let mut clamped = 0;
        for (element, (dst, &x)) in vector.values.iter_mut().zip(linear).enumerate() {
            if x.is_nan() {
                return Err(NotANumber { element });
            }
            if !(0.0..=1.0).contains(&x) {
                clamped += 1;
            }
            *dst = (f64::from(x).clamp(0.0, 1.0) * Q_ONE).round() as u16;
        }
        Ok(Encoded { vector, clamped })
    }

    #[cfg(test)]
    pub fn raw(&self) -> &[u16] {
        &self.values[..]
    }

    /// Decoded value of element i.
    #[cfg(test)]
    pub fn get(&self, i: usize) -> f64 {
        f64::from(self.values[i]) / Q_ONE
    }

    /// Decodes to linear values.
    pub fn decode(&self) -> Vec<f32> {
        self.values.iter().map(|&v| (f64::from(v) / Q_ONE) as f32).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_within_the_bound() {
        let linear: Vec<f32> = (0..PROBE_LEN).map(|i| ((i * 7919) % 100_003) as f32 / 100_003.0).collect();
        let enc = ProbeVector::encode(&linear).unwrap();
        assert_eq!(enc.clamped, 0);
        let mut worst = 0.0f64;
        for (i, &x) in linear.iter().enumerate() {
            worst = worst.max((enc.vector.get(i) - f64::from(x)).abs());
        }
        assert!(worst <= Q_ERROR_BOUND + 1e-12, "worst {worst}");
        // The bound is tight: some value comes within 10 % of it.
        assert!(worst > 0.9 * Q_ERROR_BOUND, "worst {worst}");
        // Decoding an encoded vector and encoding again is the identity.
        let again = ProbeVector::encode(&enc.vector.decode()).unwrap();
        assert_eq!(again.vector, enc.vector);
    }

    #[test]
    fn out_of_range_saturates_and_nan_is_refused() {
        let mut linear = vec![0.5f32; PROBE_LEN];
        linear[0] = -3.0;
        linear[1] = 7.0;
        linear[2] = f32::INFINITY;
        let enc = ProbeVector::encode(&linear).unwrap();
        assert_eq!(enc.clamped, 3);
        assert_eq!(&enc.vector.raw()[..3], &[0, 65535, 65535]);
        linear[5] = f32::NAN;
        assert_eq!(ProbeVector::encode(&linear), Err(NotANumber { element: 5 }));
    }
}
