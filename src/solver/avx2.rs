//! The relight loop for x86-64 CPUs with AVX2, chosen at run time, in integers.
//!
//! The f32 loop ([`super::factors::relight_rows`]), built for AVX2, is compute-bound on a stream:
//! its sign extension, conversion, multiply and add for every 8 values kept a core at 7.7 GB/s of
//! factors from memory, against 12.4 GB/s for a plain sum over the same buffer, and 21–25 GB/s
//! with the factors in cache. The time of the two adds up, as if they did not overlap.
//! This loop takes the stored pairs `(B_j, B_{j+1})` of a lane in one `pmaddwd` against the
//! integer weights `(q_j, q_{j+1})` ([`Relighter`]), converts the pair's i32 sum and adds it in
//! f32: three instructions for 16 values, where the f32 loop takes ten. It also asks for the
//! block [`PREFETCH_BLOCKS`] ahead into L2.
//! Measured at 2592×1944, k = 64, two threads: 100–103 ms for 2.0 GB, 82–85 % of a plain sum's
//! bandwidth over the same buffer, against 128–153 ms (56–65 %) for the f32 loop.
//! aarch64 needs no such entry point: its f32 loop is NEON, the baseline.

use super::factors::plane::{self, for_each_plane_block, Cell};
use super::factors::{block_len, for_each_block, stored_rank, Relighter, CHANNELS, LANES};
use std::arch::x86_64::{
    __m256i, _mm256_add_ps, _mm256_cvtepi32_ps, _mm256_loadu_si256, _mm256_madd_epi16, _mm256_mul_ps,
    _mm256_set1_epi32, _mm256_set1_ps, _mm256_setzero_ps, _mm256_storeu_ps, _mm_prefetch, _MM_HINT_T1,
};

/// How many blocks (3 KB each at k = 64) ahead the loop asks for the factors.
const PREFETCH_BLOCKS: usize = 16;

/// `Σ_j B[lane, c, j] e_cj ≈ t_c Σ_j B[lane, c, j] q_cj` for one block.
#[target_feature(enable = "avx2")]
fn block_dots(r: &Relighter, block: &[i16]) -> [[f32; LANES]; CHANNELS] {
    let pairs = stored_rank(r.k) / 2;
    assert_eq!(block.len(), block_len(r.k));
    let mut out = [[0.0f32; LANES]; CHANNELS];
    for (c, out_c) in out.iter_mut().enumerate() {
        *out_c = channel_dots(r, &block[c * pairs * 2 * LANES..(c + 1) * pairs * 2 * LANES], c);
    }
    out
}

/// `t_c Σ_j B[lane, j] q_cj` for the 8 lanes of one channel's rows of a block (`rows`: the
/// stored rank's pairs, 16 i16 each).
#[target_feature(enable = "avx2")]
fn channel_dots(r: &Relighter, rows: &[i16], c: usize) -> [f32; LANES] {
    let pairs = stored_rank(r.k) / 2;
    assert_eq!(rows.len(), pairs * 2 * LANES);
    assert_eq!(r.q_pairs.len(), CHANNELS * pairs);
    let ptr = rows.as_ptr().cast::<__m256i>();
    let q = &r.q_pairs[c * pairs..(c + 1) * pairs];
    let (mut a0, mut a1) = (_mm256_setzero_ps(), _mm256_setzero_ps());
    let mut p = 0;
    // SAFETY (both loads): row `p < pairs` is the 16 i16 (32 bytes) at `p · 16` of `rows`,
    // inside it (its length is asserted above); `loadu` has no alignment requirement.
    while p + 1 < pairs {
        let x0 = _mm256_madd_epi16(unsafe { _mm256_loadu_si256(ptr.add(p)) }, _mm256_set1_epi32(q[p]));
        let x1 = _mm256_madd_epi16(unsafe { _mm256_loadu_si256(ptr.add(p + 1)) }, _mm256_set1_epi32(q[p + 1]));
        a0 = _mm256_add_ps(a0, _mm256_cvtepi32_ps(x0));
        a1 = _mm256_add_ps(a1, _mm256_cvtepi32_ps(x1));
        p += 2;
    }
    if p < pairs {
        let x0 = _mm256_madd_epi16(unsafe { _mm256_loadu_si256(ptr.add(p)) }, _mm256_set1_epi32(q[p]));
        a0 = _mm256_add_ps(a0, _mm256_cvtepi32_ps(x0));
    }
    let sum = _mm256_mul_ps(_mm256_add_ps(a0, a1), _mm256_set1_ps(r.q_step[c]));
    let mut out = [0.0f32; LANES];
    // SAFETY: `out` is 8 f32, the 32 bytes stored; `storeu` has no alignment requirement.
    unsafe { _mm256_storeu_ps(out.as_mut_ptr(), sum) };
    out
}

/// Asks for the block `PREFETCH_BLOCKS` ahead of `start` (blocks of `len`) into L2.
#[inline(always)]
fn prefetch_ahead(b: &[i16], start: usize, len: usize) {
    let ahead = start + PREFETCH_BLOCKS * len;
    if ahead + len <= b.len() {
        for off in (ahead..ahead + len).step_by(32) {
            // SAFETY: `off < b.len()`; a prefetch only hints and never faults.
            unsafe { _mm_prefetch::<_MM_HINT_T1>(b.as_ptr().add(off).cast()) };
        }
    }
}

#[target_feature(enable = "avx2")]
fn relight_rows_avx2(r: &Relighter, b: &[i16], mean: &[f32], out: &mut [f32], width: usize) {
    let len = block_len(r.k);
    for_each_block(r, b, mean, out, width, |block, start| {
        prefetch_ahead(b, start, len);
        block_dots(r, block)
    });
}

#[target_feature(enable = "avx2")]
fn relight_plane_rows_avx2(r: &Relighter, b: &[i16], mean: &[f32], out: &mut [f32], width: usize, cell: Cell) {
    let len = plane::block_len(r.k);
    for_each_plane_block(r, b, mean, out, width, cell, |block, start, c| {
        prefetch_ahead(b, start, len);
        channel_dots(r, block, c)
    });
}

/// The mosaic's loop ([`Relighter::relight_plane`]) if this CPU has AVX2; returns whether it ran.
pub(super) fn relight_plane_rows(
    r: &Relighter,
    b: &[i16],
    mean: &[f32],
    out: &mut [f32],
    width: usize,
    cell: Cell,
) -> bool {
    if !std::arch::is_x86_feature_detected!("avx2") {
        return false;
    }
    // SAFETY: as for `relight_rows`: AVX2 only, checked just above; safe references.
    unsafe { relight_plane_rows_avx2(r, b, mean, out, width, cell) };
    true
}

/// Runs the AVX2 loop if this CPU has AVX2; returns whether it ran.
pub(super) fn relight_rows(r: &Relighter, b: &[i16], mean: &[f32], out: &mut [f32], width: usize) -> bool {
    if !std::arch::is_x86_feature_detected!("avx2") {
        return false;
    }
    // SAFETY: `relight_rows_avx2` needs only the AVX2 instructions, and the CPU has them (checked
    // just above); its arguments are ordinary safe references.
    unsafe { relight_rows_avx2(r, b, mean, out, width) };
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::factors::{b_index, b_len};
    use crate::solver::testutil::Lcg;

    /// The integer loop computes `w Ī + t_c Σ_j B_j q_j` exactly up to f32 rounding, for even
    /// and odd ranks, with rows ending in a padded block and bands longer than the prefetch.
    #[test]
    fn the_integer_loop_sums_the_integer_weights() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            eprintln!("skipped: this CPU has no AVX2");
            return;
        }
        let mut rng = Lcg::new(7);
        for (k, width, rows) in [(1usize, 13usize, 2usize), (6, 9, 3), (67, 21, 40)] {
            let kp = stored_rank(k);
            let mut e: Vec<f32> = (0..CHANNELS * kp).map(|_| (rng.uniform() as f32 - 0.5) * 1e-4).collect();
            for c in 0..CHANNELS {
                for j in k..kp {
                    e[c * kp + j] = 0.0;
                }
            }
            let r = Relighter::from_weights(k, e, [0.25, 1.0, -0.5], [0.0; CHANNELS]);
            let b: Vec<i16> = (0..b_len(rows, width, k)).map(|_| ((rng.uniform() - 0.5) * 65534.0) as i16).collect();
            let mean: Vec<f32> = (0..rows * width * CHANNELS).map(|_| rng.uniform() as f32).collect();
            let mut out = vec![0.0f32; mean.len()];
            assert!(relight_rows(&r, &b, &mean, &mut out, width));
            for row in 0..rows {
                for col in 0..width {
                    for c in 0..CHANNELS {
                        let q = |j: usize| {
                            let pair = r.q_pairs[c * kp / 2 + j / 2];
                            i64::from(if j.is_multiple_of(2) { pair as i16 } else { (pair >> 16) as i16 })
                        };
                        let sum: i64 = (0..kp).map(|j| i64::from(b[b_index(row, col, width, c, j, k)]) * q(j)).sum();
                        let at = (row * width + col) * CHANNELS + c;
                        let want =
                            f64::from(r.mean_weight[c]) * f64::from(mean[at]) + f64::from(r.q_step[c]) * sum as f64;
                        let got = f64::from(out[at]);
                        assert!(
                            (got - want).abs() <= 1e-5 * (1.0 + want.abs()),
                            "k {k} ({row}, {col}, {c}): {got} vs {want}"
                        );
                    }
                }
            }
            // The integer weights are the f32 weights to within their bound.
            assert!(r.error_bound().iter().all(|&x| x > 0.0 && x <= 32767.0 * kp as f64 * 1e-4 / 32767.0));
        }
    }
}
