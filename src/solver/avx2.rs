//! The relight loop compiled for AVX2 and FMA on x86-64, chosen at run time. The loop itself is
//! the portable one ([`super::factors`]), inlined here under wider target features: measured
//! 9.4 GB/s of factors on one core against 3.3 GB/s for the same blocked loop built for the
//! x86-64 baseline (SSE2). aarch64 needs no such entry point: NEON is its baseline.

use super::factors::{relight_rows as portable, Relighter};

#[target_feature(enable = "avx2,fma")]
fn relight_rows_avx2(r: &Relighter, b: &[i16], mean: &[f32], out: &mut [f32], width: usize) {
    portable(r, b, mean, out, width);
}

/// Runs the AVX2 build of the loop if this CPU has AVX2 and FMA; returns whether it ran.
pub(super) fn relight_rows(r: &Relighter, b: &[i16], mean: &[f32], out: &mut [f32], width: usize) -> bool {
    if !(std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")) {
        return false;
    }
    // SAFETY: `relight_rows_avx2` needs only the AVX2 and FMA instructions, and the CPU has both
    // (checked just above); its arguments are ordinary safe references.
    unsafe { relight_rows_avx2(r, b, mean, out, width) };
    true
}
