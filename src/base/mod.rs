//! The ground floor: types every other floor shares, and nothing else.
//!
//! [`Rect`] (a rectangle in frame pixels), [`LinearImage`] (linear RGB, interleaved),
//! [`transfer`] (sRGB and linear encodings), the probe grid's size ([`PROBE_RES`],
//! [`PROBE_LEN`]), the geometry's [`Vec3`] and the two-thread band split ([`bands`]). This module imports no other
//! module of the crate.

pub mod bands;
mod image;
mod rect;
pub mod transfer;

/// `count` indices of `0..n` spread evenly from the first to the last (all of them when
/// `n ≤ count`): the frames a pass samples of a sweep.
pub fn evenly(n: usize, count: usize) -> Vec<usize> {
    if n <= count {
        return (0..n).collect();
    }
    (0..count).map(|i| i * (n - 1) / (count - 1).max(1)).collect()
}

pub use image::LinearImage;
pub use rect::{BadRect, Rect};
pub use transfer::Transfer;

/// A point, direction or normal in camera space (x right, y up, z towards the camera):
/// nalgebra's 3-vector, so geometry reads as `a.dot(&b)`, `a.cross(&b)`, `a.normalize()`.
pub type Vec3 = nalgebra::Vector3<f64>;

/// Side of the resampled probe grid: every probe (captured, painted or rendered) is resampled
/// to `PROBE_RES × PROBE_RES` pixels.
pub const PROBE_RES: usize = 64;
/// Number of values in a probe vector: 64 × 64 × 3, interleaved `(y, x, c)`.
pub const PROBE_LEN: usize = PROBE_RES * PROBE_RES * 3;

#[cfg(test)]
mod tests {
    use super::*;

    /// Files written before the geometry moved to nalgebra hold directions as `[x, y, z]`; they
    /// must still read, and new files must look the same.
    #[test]
    fn a_vec3_is_stored_as_a_plain_json_array() {
        let v = Vec3::new(0.25, -1.5, 3.0);
        assert_eq!(serde_json::to_string(&v).unwrap(), "[0.25,-1.5,3.0]");
        assert_eq!(serde_json::from_str::<Vec3>("[0.25, -1.5, 3]").unwrap(), v);
        assert!(serde_json::from_str::<Vec3>("[1, 2]").is_err());
    }
}
