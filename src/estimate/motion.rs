//! The robot's stop/go habits, learned over the run from the frames whose visual step says
//! how it moved. Vision only, on a faint wall the step is absent for stretches of many
//! frames (docs/accuracy.md: 60–75 % of frames on the faint looks), and the filter's motion
//! there is its stop/go model alone. With fixed rates (a stop every 10 s, half a second
//! long) that model drove on at cruise speed through stops of several seconds: on seed 11
//! the estimate gained 3.2 m on the truth over the frames without a step. How often this
//! crew stops and how long it stands is a property of the run, seen in the frames that do
//! have a step, so the rates are learned: each is a Poisson rate with a Gamma prior (the
//! profile's rate, worth `PRIOR_S` seconds of observation), updated by the transitions seen
//! between consecutive frames with a step and the time spent in each state.

/// Below this speed a frame counts as standing (the model's stop includes the short
/// back-offs a stop may have), m/s: about one row of the unrolled wall a frame.
const STANDING_M_S: f64 = 0.03;
/// Seconds of observation the profile's rates are worth, moving and standing.
const PRIOR_S: (f64, f64) = (30.0, 6.0);

/// Learned stop and restart rates, per second.
#[derive(Debug, Clone, PartialEq)]
pub struct StopGo {
    /// Stops seen and seconds spent moving (the prior's pseudo-counts included).
    stops: f64,
    moving_s: f64,
    /// Restarts seen and seconds spent standing.
    restarts: f64,
    standing_s: f64,
    /// Whether the previous frame had a step, and if so whether it stood.
    last: Option<bool>,
}

impl StopGo {
    /// Start from the profile's rates `stop_rate`, `restart_rate` (per second).
    pub fn new(stop_rate: f64, restart_rate: f64) -> Self {
        StopGo {
            stops: stop_rate * PRIOR_S.0,
            moving_s: PRIOR_S.0,
            restarts: restart_rate * PRIOR_S.1,
            standing_s: PRIOR_S.1,
            last: None,
        }
    }

    /// One frame of `dt_s` seconds with a visual step of `step_m` (None: no step, which
    /// breaks the chain of transitions: what happened in between is unknown).
    pub fn observe(&mut self, dt_s: f64, step_m: Option<f64>) {
        let Some(d) = step_m.filter(|_| dt_s > 0.0) else {
            self.last = None;
            return;
        };
        let standing = d / dt_s < STANDING_M_S;
        if let Some(was) = self.last {
            if was {
                self.standing_s += dt_s;
                self.restarts += f64::from(u8::from(!standing));
            } else {
                self.moving_s += dt_s;
                self.stops += f64::from(u8::from(standing));
            }
        }
        self.last = Some(standing);
    }

    /// Stops per second of moving.
    pub fn stop_rate(&self) -> f64 {
        self.stops / self.moving_s
    }

    /// Restarts per second of standing.
    pub fn restart_rate(&self) -> f64 {
        self.restarts / self.standing_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_follow_the_run_and_start_from_the_prior() {
        let mut m = StopGo::new(0.1, 0.5);
        assert!((m.stop_rate() - 0.1).abs() < 1e-12);
        assert!((m.restart_rate() - 0.5).abs() < 1e-12);
        // A crew that drives 5 s and stands 3 s, over and over (frames of 0.125 s):
        // 0.2 stops a second of moving, 1/3 restarts a second of standing.
        for _ in 0..100 {
            for _ in 0..40 {
                m.observe(0.125, Some(0.035));
            }
            for _ in 0..24 {
                m.observe(0.125, Some(0.0));
            }
        }
        assert!((m.stop_rate() - 0.2).abs() < 0.01, "{m:?}");
        assert!((m.restart_rate() - 1.0 / 3.0).abs() < 0.02, "{m:?}");
    }

    #[test]
    fn frames_without_a_step_teach_nothing() {
        let mut m = StopGo::new(0.1, 0.5);
        for k in 0..200 {
            // Alternate step and no step: no two consecutive frames with a step.
            m.observe(0.125, (k % 2 == 0).then_some(0.0));
            m.observe(0.125, None);
        }
        assert_eq!(m, {
            let mut fresh = StopGo::new(0.1, 0.5);
            fresh.last = None;
            fresh
        });
    }
}
