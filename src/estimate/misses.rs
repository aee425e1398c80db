//! How often this pipe's joints go unseen, learned over the run. A hypothesis that moves
//! through the counting band where it expects a joint and is shown none loses weight by the
//! chance that a joint is missed altogether: the lower that chance, the harder a cloud that
//! drives on through a silent stand is pulled back by the joints it should have seen. What
//! it is depends on the pipe, not on the model: the synthetic renders' detector ranged a
//! ring on every passage but 2 of 279, while on the real plastic pipe four faint
//! joints went unseen in a row. So the chance is a Beta–Bernoulli estimate over the joints
//! the estimator has counted — detected by the ring, or inferred because every hypothesis
//! agreed the camera had passed one the detector never showed — starting from the
//! profile's `joint_miss_prob`, worth [`PRIOR_JOINTS`] joints of experience.

/// Joints' worth of experience the profile's chance counts as: a run's own first segment
/// (a handful of joints) outweighs it.
const PRIOR_JOINTS: f64 = 4.0;

/// The learned chance that a joint is missed altogether.
#[derive(Debug, Clone, PartialEq)]
pub struct JointMisses {
    /// Joints inferred without a detection, and all joints counted (pseudo-counts included).
    missed: f64,
    joints: f64,
}

impl JointMisses {
    /// Start from the profile's chance `prior` (0–1).
    pub fn new(prior: f64) -> Self {
        JointMisses {
            missed: prior.clamp(0.0, 1.0) * PRIOR_JOINTS,
            joints: PRIOR_JOINTS,
        }
    }

    /// A joint was counted: `detected` by its ring, or inferred as passed unseen.
    pub fn counted(&mut self, detected: bool) {
        self.joints += 1.0;
        if !detected {
            self.missed += 1.0;
        }
    }

    /// The chance that the next joint is missed altogether.
    pub fn prob(&self) -> f64 {
        self.missed / self.joints
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn before_any_joint_the_profiles_chance_holds() {
        assert_eq!(JointMisses::new(0.2).prob(), 0.2);
    }

    #[test]
    fn joints_all_detected_lower_the_chance_and_misses_raise_it() {
        let mut clean = JointMisses::new(0.2);
        let mut faint = JointMisses::new(0.2);
        for k in 0..12 {
            clean.counted(true);
            // One joint in four never shown (the plastic pipe).
            faint.counted(k % 4 != 0);
        }
        assert!((clean.prob() - 0.05).abs() < 1e-9, "{}", clean.prob());
        assert!((faint.prob() - 0.2375).abs() < 1e-9, "{}", faint.prob());
    }
}
