//! The a-contrario accept test for a ring (Desolneux, Moisan and Morel's "number of false
//! alarms"): a ring is claimed only when so many sectors agree on it that a frame of wall
//! texture alone would produce that much agreement less than `max_false_alarms` times in all
//! the hypotheses tried (every centre, radius and polarity). Searching more hypotheses
//! raises the bar by itself, so the threshold needs no retuning when the search grows.
//! Sectors that cannot be seen at a radius (off the image) are left out of the trial count,
//! so a ring hidden in part is judged on the part that could be seen.

/// ln k! for k in 0..=n, to evaluate binomial tails exactly for the few dozen sectors.
#[derive(Debug, Clone)]
pub struct LnFactorials(Vec<f64>);

impl LnFactorials {
    pub fn new(n: usize) -> LnFactorials {
        let mut v = Vec::with_capacity(n + 1);
        let mut acc = 0.0;
        v.push(0.0);
        for k in 1..=n {
            acc += (k as f64).ln();
            v.push(acc);
        }
        LnFactorials(v)
    }

    fn ln_choose(&self, n: usize, k: usize) -> f64 {
        self.0[n] - self.0[k] - self.0[n - k]
    }

    /// ln P(K ≥ k) for K ~ Binomial(n, p).
    pub fn ln_binomial_tail(&self, n: usize, k: usize, p: f64) -> f64 {
        if k == 0 {
            return 0.0;
        }
        if k > n || n >= self.0.len() {
            return f64::NEG_INFINITY;
        }
        let p = p.clamp(1e-6, 1.0 - 1e-6);
        let (lp, lq) = (p.ln(), (1.0 - p).ln());
        // Sum in log space relative to the largest term: terms fall fast past the mode.
        // The terms are computed twice rather than kept (no allocation per call).
        let term = |i: usize| self.ln_choose(n, i) + i as f64 * lp + (n - i) as f64 * lq;
        let top = (k..=n).map(term).fold(f64::NEG_INFINITY, f64::max);
        top + (k..=n).map(|i| (term(i) - top).exp()).sum::<f64>().ln()
    }
}

/// ln NFA of `hits` agreeing sectors out of `trials` seen, each agreeing by chance with
/// probability `p_chance`, among `hypotheses` tests.
pub fn ln_false_alarms(
    f: &LnFactorials,
    hypotheses: usize,
    trials: usize,
    hits: usize,
    p_chance: f64,
) -> f64 {
    (hypotheses.max(1) as f64).ln() + f.ln_binomial_tail(trials, hits, p_chance)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binomial_tail_matches_a_hand_computed_value() {
        let f = LnFactorials::new(64);
        // P(K ≥ 2 | n = 3, p = 0.5) = 4/8.
        assert!((f.ln_binomial_tail(3, 2, 0.5).exp() - 0.5).abs() < 1e-12);
        // P(K ≥ 0) = 1 and P(K ≥ n + 1) = 0.
        assert_eq!(f.ln_binomial_tail(10, 0, 0.3), 0.0);
        assert_eq!(f.ln_binomial_tail(10, 11, 0.3), f64::NEG_INFINITY);
    }

    #[test]
    fn more_hypotheses_need_more_agreement() {
        let f = LnFactorials::new(64);
        let few = ln_false_alarms(&f, 10, 32, 12, 0.15);
        let many = ln_false_alarms(&f, 10_000, 32, 12, 0.15);
        assert!(many > few);
        assert!((many - few - (1000f64).ln()).abs() < 1e-9);
    }

    #[test]
    fn a_partial_ring_is_still_far_beyond_chance() {
        // 20 of 32 sectors (the bottom third hidden) at a 15 % chance rate.
        let f = LnFactorials::new(64);
        assert!(ln_false_alarms(&f, 5_000, 32, 20, 0.15) < (1e-3f64).ln());
        // while 9 of 32 is what texture alone gives now and then.
        assert!(ln_false_alarms(&f, 5_000, 32, 9, 0.15) > 0.0);
    }
}
