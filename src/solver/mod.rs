//! The numerical core of Bayesian Relighting (Fuchs, Blanz, Seidel 2005), per colour channel.
//!
//! Notation (the paper's): `S_i` (i = 1..n) are the probe vectors of the captures (m pixels of the
//! masked, resampled probe, linear radiance), `I_i` the target images of the same captures.
//!
//! * Prior: `S̄ = (1/n) Σ S_i`, `A = [S_1 − S̄ … S_n − S̄]` (m × n), thin SVD `A = U W Vᵀ`,
//!   `σ_i = w_i / √n` ([`prior`]).
//! * MAP coefficients for a novel probe `S` with noise variance `η = σ_N²`:
//!   `c = diag(σ_i² / (σ_i² + η)) Uᵀ(S − S̄)` (eq. 14),
//!   `c̃ = V diag((1/√n) σ_i / (σ_i² + η)) Uᵀ(S − S̄)` (eq. 16),
//!   `λ_i = c̃_i + (1/n)(1 − Σ_k c̃_k)` (eq. 17), relit target `I = Σ λ_i I_i` (eq. 18) ([`map`]).
//! * `η` is exposed relative to `σ_1²` and can be chosen by generalised cross-validation ([`gcv`])
//!   or by the closed-form leave-one-lighting-out error of the targets ([`loo`]).
//! * Low-rank target factors: `I = (1 − 1ᵀc̃) Ī + B d` with `d = diag((1/√n) σ/(σ²+η)) Uᵀ(S − S̄)`,
//!   `B = [I_1 … I_n] V_k` ([`factors`]); exact for the kept components.
//! * Probe vectors are stored in fixed point ([`fixed`]).
//! * A pixel that clipped in the captures `S` is relit from `λ' = λ − M E_S (E_SᵀME_S)⁻¹ λ_S`, the
//!   MAP with those captures left out ([`clipped`]).
//!
//! Nothing here does I/O: callers stream data in and own the scratch memory.

#[cfg(target_arch = "x86_64")]
mod avx2;
pub mod bounded;
pub mod censored;
mod chol;
pub mod clipped;
pub mod factors;
pub mod fixed;
pub mod gcv;
pub mod gram;
pub mod loo;
pub mod map;
pub mod masked;
pub mod prior;
pub(crate) mod testutil;
pub mod twofold;

pub use map::{Eta, MapOptions, MapSolution, SumRule, ETA_AUTO_RETIRED};
pub use prior::{ChannelPrior, PcaMethod, PriorParams, PriorWorkspace};

/// Errors of the numerical core. Shape mismatches are programming errors and are asserted;
/// these are the failures data can cause.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum SolverError {
    #[error("need at least {min} captures to learn a probe prior, got {got}")]
    TooFewCaptures { got: usize, min: usize },
    #[error("probe vector {capture} holds a non-finite value at element {element}")]
    NonFinite { capture: usize, element: usize },
    #[error("the probe vectors do not vary (all captures show the same probe); nothing to learn")]
    NoVariance,
    #[error("the eigen decomposition of the probe Gram matrix did not converge")]
    EigenFailed,
    #[error("the singular value decomposition of the probe matrix did not converge")]
    SvdFailed,
    #[error("the novel probe holds a non-finite value at element {element}")]
    NonFiniteProbe { element: usize },
    #[error("too few probe pixels are kept to fit the prior's components (η = 0 with a masked probe)")]
    MaskedSingular,
}

/// Minimum number of captures: with fewer, the prior has at most one direction and
/// leave-one-out has nothing to hold out.
pub const MIN_CAPTURES: usize = 3;

/// `Σ a_i b_i` with four independent accumulators, so the loop vectorises.
#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    let mut acc = [0.0f64; 4];
    let ca = a.chunks_exact(4);
    let cb = b.chunks_exact(4);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}
