//! When the estimate is lost, a chamber's mouth finds it again.
//!
//! A particle filter cannot recover from a cloud that has drifted away from the truth
//! with a small spread: evidence only re-weighs the hypotheses it has, and when none is
//! near the camera every ring is explained as clutter or as a joint of a segment whose
//! phase is unknown. Vision only, this happens where nothing measures the motion — a
//! chamber's crossing, where the visual step reads short or falls silent, a slip with
//! odometry — and it is what made the estimate end short of the last manhole.
//!
//! The one landmark the map places absolutely, and that the camera recognises by its
//! look alone, is a pipe's downstream mouth: the dark chamber behind it (its inside over
//! outside grey ratio is about e^−2.3 where a joint's is e^−0.45). So two models are compared,
//! frame by frame, while such a ring is in view: the cloud as it stands, and "the cloud is
//! lost and the camera is anywhere within `REACH_M` of it" — under which the ring is one
//! of the map's downstream mouths in that reach. The log Bayes factor of the second is
//! summed over the frames of one sighting (a CUSUM: never below zero, Page 1954) and,
//! once it outweighs the prior odds of being lost, that posterior share of the particles
//! is drawn afresh at the mouth the ring is (sensor resetting, Lenser & Veloso 2000; the
//! mixture proposal of Thrun et al.'s Mixture-MCL). Nothing here knows particles: the
//! filter supplies the two likelihoods and does the drawing.

/// Prior chance that the cloud is lost when a ring that looks like a mouth into a chamber
/// is in view: on 6 of the 46 chamber approaches of the 23 vision-only development runs
/// (filter seed 1) the estimate was more than half a metre off 0.5 m before the entry
/// mouth (docs/accuracy.md, twenty-third session).
pub const LOST_PRIOR: f64 = 0.13;

/// How far from the cloud's mean a lost camera may be, m. The lost estimates of those
/// development approaches were 0.5–1.2 m off; 3 m keeps one lost by two pipe lengths in
/// reach, while a wider reach thins the lost model's density and so its evidence.
pub const REACH_M: f64 = 3.0;

/// A sighting has ended after more than this many frames without a mouth-looking ring.
const SIGHTING_GAP_FRAMES: u32 = 3;

/// The running test of "the cloud is lost" against "the cloud is right".
#[derive(Debug, Clone, Default)]
pub struct LostTest {
    /// Log Bayes factor of "lost" summed over the current sighting, ≥ 0.
    log_factor: f64,
    /// Frames since a mouth-looking ring was last in view.
    gap: u32,
}

impl LostTest {
    /// One frame with a mouth-looking ring in view: `lost` and `cloud` are the ring's
    /// marginal likelihoods under the two models, `weight` the tempering of evidence
    /// repeated over consecutive frames. Returns the posterior share of "lost" when it
    /// exceeds a half (and starts a new test), else None.
    pub fn observe(&mut self, lost: f64, cloud: f64, weight: f64) -> Option<f64> {
        self.gap = 0;
        let ratio = (lost.max(1e-300) / cloud.max(1e-300)).ln();
        self.log_factor = (self.log_factor + weight * ratio).max(0.0);
        let log_odds = self.log_factor + (LOST_PRIOR / (1.0 - LOST_PRIOR)).ln();
        if log_odds <= 0.0 {
            return None;
        }
        self.log_factor = 0.0;
        Some(1.0 / (1.0 + (-log_odds).exp()))
    }

    /// A frame with no mouth-looking ring: after a few, the sighting is over.
    pub fn quiet(&mut self) {
        self.gap = self.gap.saturating_add(1);
        if self.gap > SIGHTING_GAP_FRAMES {
            self.log_factor = 0.0;
        }
    }
}

/// The ring's likelihood if the camera is lost, and the part of it that is a mouth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LostLikelihood {
    pub total: f64,
    pub mouth: f64,
}

impl LostLikelihood {
    /// Of a posterior share `lost` of "lost", the part whose ring is a mouth: only those
    /// hypotheses are re-placed at it (the rest explain the ring as a joint of unknown
    /// phase or as clutter, which says nothing of where the camera is).
    pub fn at_a_mouth(&self, lost: f64) -> f64 {
        lost * self.mouth / self.total.max(1e-300)
    }
}

/// The ring's likelihood if the camera is anywhere within `REACH_M` of the cloud: one of
/// `mouths` downstream mouths in that reach (each showing with `visible`, looking
/// `look_into`), a joint at any phase (`look_joint` over spacing `spacing_m`), or clutter
/// (`floor`, as the filter's own likelihood has it). `keep` is 1 − the clutter share.
pub fn lost_likelihood(
    mouths: usize,
    visible: f64,
    (look_into, look_joint): (f64, f64),
    spacing_m: f64,
    keep: f64,
    floor: f64,
) -> LostLikelihood {
    let uniform = 1.0 / (2.0 * REACH_M);
    let mouth = keep * visible * look_into * mouths as f64 * uniform;
    LostLikelihood {
        total: floor + mouth + keep * look_joint / spacing_m,
        mouth,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ring_the_cloud_explains_never_moves_it() {
        let mut t = LostTest::default();
        for _ in 0..50 {
            assert_eq!(t.observe(0.05, 2.0, 0.2), None);
        }
    }

    #[test]
    fn a_sighting_the_cloud_cannot_explain_re_places_it_after_a_few_frames() {
        let mut t = LostTest::default();
        // ln 60 ≈ 4.1 a frame, tempered to 0.82: the prior odds 13:87 (ln −1.9) are
        // outweighed on the third frame.
        let shares: Vec<Option<f64>> = (0..3).map(|_| t.observe(0.06, 0.001, 0.2)).collect();
        assert!(shares[..2].iter().all(Option::is_none), "{shares:?}");
        let share = shares[2].expect("the third frame re-places the cloud");
        assert!(share > 0.6 && share < 0.7, "{share}");
        // The test starts again after a relocation.
        assert_eq!(t.observe(0.06, 0.001, 0.2), None);
    }

    #[test]
    fn one_sighting_ends_after_a_gap_and_its_evidence_with_it() {
        let mut t = LostTest::default();
        for _ in 0..2 {
            assert_eq!(t.observe(0.06, 0.001, 0.2), None);
        }
        for _ in 0..=SIGHTING_GAP_FRAMES {
            t.quiet();
        }
        assert_eq!(t.observe(0.06, 0.001, 0.2), None);
    }

    #[test]
    fn the_lost_likelihood_counts_the_mouths_in_reach() {
        let one = lost_likelihood(1, 0.6, (0.45, 0.02), 1.5, 0.95, 0.001);
        let two = lost_likelihood(2, 0.6, (0.45, 0.02), 1.5, 0.95, 0.001);
        let none = lost_likelihood(0, 0.6, (0.45, 0.02), 1.5, 0.95, 0.001);
        assert!(two.total > one.total && one.total > none.total);
        assert!((none.total - (0.001 + 0.95 * 0.02 / 1.5)).abs() < 1e-12);
        assert_eq!(none.mouth, 0.0);
        assert_eq!(none.at_a_mouth(0.8), 0.0);
    }

    #[test]
    fn only_the_mouths_part_of_a_lost_share_is_re_placed() {
        let l = lost_likelihood(1, 0.6, (0.45, 0.02), 1.5, 0.95, 0.001);
        // By hand: the mouth 0.95 · 0.6 · 0.45 / 6 = 0.04275, the joint 0.95 · 0.02 / 1.5
        // = 0.012667, the floor 0.001: of 0.7 lost, 0.7 · 0.04275 / 0.056417 at a mouth.
        let share = l.at_a_mouth(0.7);
        assert!((share - 0.530428).abs() < 1e-5, "{share}");
    }
}
