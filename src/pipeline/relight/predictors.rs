//! What the clip-aware pass computes once: the predictors of clipped captures (on two threads),
//! and the predictions they make, kept for every relight of a loaded session.
//!
//! For a pixel that clipped in the captures `S` of channel c, the clip-aware pass
//! ([`super::clip_relight`]) predicts each excluded value from the captures outside S,
//! `Î_s = P_aᵀ I` with `P = −(αM) E_S (E_Sᵀ αM E_S)⁻¹`
//! ([`crate::solver::clipped::Restriction::predictors`]): `|S|` columns of an n × n matrix and a
//! `|S| × |S|` Cholesky per pattern, kept per relight in a [`Local`] (neighbouring pixels of a
//! highlight share patterns). The predictions `Î_s` depend on the captures, the channel's prior
//! and η only, not on the novel probe: a loaded session ([`super::Trained`]) keeps the last
//! relight's in an [`EstimateCache`], so the next relight at the same η (an evaluation's many, the
//! demo's rows) only weighs them by its own λ.

use crate::base::bands;
use crate::solver::clipped::Restriction;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, PoisonError};

/// A channel's clipping pattern: the channel and the captures clipped there, in stored order.
pub type Pattern = (usize, Vec<u16>);

/// Bytes of predictors one relight keeps before emptying them (a pattern of q captures takes
/// `4nq`: 4.4 kB for q = 4 at n = 272).
pub const LOCAL_BYTES: usize = 16 << 20;

/// Bytes of predictions a loaded session keeps for its next relights (4 per clipped value of the
/// clip map: the demo's session, 120 captures with most of its target clipping somewhere, needs
/// 31 MB).
pub const ESTIMATE_BYTES: usize = 64 << 20;

/// One relight's predictors: the patterns it has met, each computed once.
pub struct Local {
    /// One per channel.
    restrictions: Vec<Restriction>,
    map: HashMap<Pattern, Option<Vec<f32>>>,
    bytes: usize,
    /// Distinct patterns computed.
    pub computed: u64,
}

impl Local {
    pub fn new(restrictions: Vec<Restriction>) -> Self {
        Local { restrictions, map: HashMap::new(), bytes: 0, computed: 0 }
    }

    /// Makes sure every pattern of `needed` is held, computing the missing ones on two threads.
    /// Ask [`Local::get`] for them before the next `prepare`.
    pub fn prepare(&mut self, needed: impl IntoIterator<Item = Pattern>) {
        if self.bytes > LOCAL_BYTES {
            self.map.clear();
            self.bytes = 0;
        }
        let mut todo: Vec<Pattern> = Vec::new();
        for p in needed {
            if !self.map.contains_key(&p) {
                // Held empty until computed, so a pattern met twice is computed once.
                self.map.insert(p.clone(), None);
                todo.push(p);
            }
        }
        let computed = compute(&self.restrictions, &todo);
        self.computed += todo.len() as u64;
        for (p, pred) in todo.into_iter().zip(computed) {
            self.bytes += 4 * pred.as_ref().map_or(0, Vec::len) + 2 * p.1.len() + 64;
            self.map.insert(p, pred);
        }
    }

    /// The predictors (n × |S| f32, column a for capture `S[a]`) of a pattern [`Local::prepare`]
    /// was given; `None` where the restricted system has no answer (every capture clipped).
    pub fn get(&self, p: &Pattern) -> Option<&[f32]> {
        self.map.get(p).and_then(|x| x.as_deref())
    }
}

/// The predictors of `todo`, in order, half on each of two threads (the patterns are
/// independent; a second thread only when there is enough work for it).
fn compute(restrictions: &[Restriction], todo: &[Pattern]) -> Vec<Option<Vec<f32>>> {
    let one = |p: &Pattern| {
        let r = &restrictions[p.0];
        let mut scratch = vec![0.0f64; r.n() * p.1.len()];
        r.predictors(&p.1, &mut scratch).ok().map(|()| scratch.iter().map(|&x| x as f32).collect())
    };
    let mut out: Vec<Option<Vec<f32>>> = vec![None; todo.len()];
    let fill = |(o, t): (&mut [Option<Vec<f32>>], &[Pattern])| o.iter_mut().zip(t).for_each(|(o, p)| *o = one(p));
    if todo.len() < 16 {
        fill((&mut out, todo));
    } else {
        let half = bands::first_half(todo.len());
        let (a, b) = out.split_at_mut(half);
        let (ta, tb) = todo.split_at(half);
        bands::on_two_threads(((a, ta), (b, tb)), fill);
    }
    out
}

/// The predictions of one whole clip-aware pass, in the clip map's order (entry, channel,
/// excluded capture; NaN where the pixel clipped in every capture), with the η of each channel
/// they were made at.
#[derive(Debug)]
pub struct Estimates {
    pub etas: Vec<f64>,
    pub values: Vec<f32>,
}

/// A loaded session's last [`Estimates`], shared by its clones.
#[derive(Debug, Default)]
pub struct EstimateCache {
    last: Mutex<Option<Arc<Estimates>>>,
}

impl EstimateCache {
    /// The predictions made at exactly these per-channel η, if they are the ones kept.
    pub fn get(&self, etas: &[f64]) -> Option<Arc<Estimates>> {
        let last = self.last.lock().unwrap_or_else(PoisonError::into_inner);
        last.as_ref().filter(|e| same_etas(&e.etas, etas)).map(Arc::clone)
    }

    /// Keeps `e` in place of the last, when it fits [`ESTIMATE_BYTES`].
    pub fn put(&self, e: Estimates) {
        if 4 * e.values.len() <= ESTIMATE_BYTES {
            *self.last.lock().unwrap_or_else(PoisonError::into_inner) = Some(Arc::new(e));
        }
    }
}

/// Whether two η lists are the same values, bit for bit.
fn same_etas(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::testutil::{random_probes, Lcg};
    use crate::solver::{ChannelPrior, PcaMethod, PriorParams, PriorWorkspace};

    #[test]
    fn patterns_met_twice_are_computed_once_and_the_two_threads_match_one() {
        let (m, n) = (30, 20);
        let mut rng = Lcg::new(7);
        let s = random_probes(m, n, 6, &mut rng);
        let params = PriorParams { method: PcaMethod::Gram, max_rank: 6, ..PriorParams::default() };
        let prior = ChannelPrior::train(&s, m, n, &params, &mut PriorWorkspace::new(m, n)).unwrap();
        let eta = 1e-3 * prior.sigma[0].powi(2);
        // 40 patterns (enough for two threads), each met twice, and one of every capture.
        let mut patterns: Vec<Pattern> =
            (0..40u16).map(|k| (usize::from(k % 2), vec![k % 20, (k * 7 + 3) % 20])).collect();
        patterns.dedup();
        patterns.push((0, (0..20).collect()));
        let mut local = Local::new(vec![Restriction::new(&prior, eta), Restriction::new(&prior, eta)]);
        local.prepare(patterns.iter().chain(&patterns).cloned());
        let distinct: std::collections::HashSet<&Pattern> = patterns.iter().collect();
        assert_eq!(local.computed, distinct.len() as u64);
        let one = Restriction::new(&prior, eta);
        for p in &patterns {
            let mut want = vec![0.0; n * p.1.len()];
            match one.predictors(&p.1, &mut want) {
                Ok(()) => {
                    let got = local.get(p).expect("held");
                    assert!(got.iter().zip(&want).all(|(g, w)| g.to_bits() == (*w as f32).to_bits()), "{p:?}");
                }
                Err(_) => assert!(local.get(p).is_none(), "every capture clipped: nothing to predict from"),
            }
        }
        local.prepare(patterns.iter().cloned());
        assert_eq!(local.computed, distinct.len() as u64, "held patterns are not computed again");
    }

    #[test]
    fn the_cache_keeps_one_set_of_predictions_for_exactly_its_etas() {
        let cache = EstimateCache::default();
        cache.put(Estimates { etas: vec![1e-3, 2e-3], values: vec![0.5; 8] });
        assert!(cache.get(&[1e-3, 2e-3]).is_some_and(|e| e.values.len() == 8));
        assert!(cache.get(&[1e-3, 2.000001e-3]).is_none());
        assert!(cache.get(&[1e-3]).is_none());
        cache.put(Estimates { etas: vec![5e-3], values: vec![0.0; ESTIMATE_BYTES / 4 + 1] });
        assert!(cache.get(&[5e-3]).is_none(), "too large to keep");
        assert!(cache.get(&[1e-3, 2e-3]).is_some(), "the last that fitted stays");
    }
}
