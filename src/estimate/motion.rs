//! The robot's drive/stand/back-off habits, learned over the run from the frames whose
//! visual step says how it moved. Vision only, on a faint wall the step is absent for
//! stretches of many frames (docs/accuracy.md: 60–75 % of frames on the faint looks), and
//! the filter's motion there is this model alone. With fixed rates (a stop every 10 s, half
//! a second long) it drove on at cruise speed through stops of several seconds: on seed 11
//! the estimate gained 3.2 m on the truth over the frames without a step. And a back-off
//! read as a stand (as the first, two-regime model read it) puts the estimate ahead by
//! the distance backed: the robot backed 12–27 s of a run at about 0.12 m/s on the dev
//! renders, 0.2–0.5 m a time (docs/accuracy.md, twenty-fourth session).
//!
//! So the motion is a continuous-time Markov chain over three regimes — driving at a
//! cruise speed, standing, backing off — whose rates, and the speed a back-off goes at,
//! are properties of the run and its crew, seen in the frames that do have a step. Each
//! rate is a Poisson rate with a Gamma prior (the profile's rate, worth `PRIOR_S` seconds
//! of observation of its regime), updated by the regime changes seen between consecutive
//! frames with a step and the time spent in each regime.

/// What the robot is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Regime {
    Drive,
    Stand,
    Back,
}

impl Regime {
    const ALL: [Regime; 3] = [Regime::Drive, Regime::Stand, Regime::Back];

    fn index(self) -> usize {
        match self {
            Regime::Drive => 0,
            Regime::Stand => 1,
            Regime::Back => 2,
        }
    }

    /// The regime a measured speed says, m/s: within `STANDING_M_S` of zero it stands.
    pub fn of_speed(v: f64) -> Regime {
        if v.abs() < STANDING_M_S {
            Regime::Stand
        } else if v < 0.0 {
            Regime::Back
        } else {
            Regime::Drive
        }
    }
}

/// Within this speed of zero a frame counts as standing, m/s: about one row of the
/// unrolled wall a frame.
const STANDING_M_S: f64 = 0.03;
/// Seconds of observation the profile's rates are worth: driving, standing, backing.
const PRIOR_S: [f64; 3] = [30.0, 6.0, 3.0];
/// A back-off ends (the robot stands again) at this rate per second, before the run
/// says otherwise: the operator backs a little to look again.
const BACK_END_RATE: f64 = 0.5;

/// The profile's view of the crew's habits, per second (the chain's prior).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Habits {
    /// A driving robot stops.
    pub stop_rate: f64,
    /// A standing robot drives on.
    pub restart_rate: f64,
    /// A standing robot backs off, and how fast, m/s.
    pub reverse_rate: f64,
    pub reverse_speed_m_s: f64,
}

/// Learned regime-change rates and back-off speed.
#[derive(Debug, Clone, PartialEq)]
pub struct StopGo {
    /// Changes seen from regime i to regime j (the prior's pseudo-counts included).
    changes: [[f64; 3]; 3],
    /// Seconds spent in each regime (the prior's included).
    seconds: [f64; 3],
    /// Metres and seconds backed (the prior's included): the back-off speed.
    backed_m: f64,
    backed_s: f64,
    /// The previous frame's regime when it had a step.
    last: Option<Regime>,
}

impl StopGo {
    pub fn new(h: Habits) -> Self {
        let mut changes = [[0.0; 3]; 3];
        changes[0][1] = h.stop_rate * PRIOR_S[0];
        changes[1][0] = h.restart_rate * PRIOR_S[1];
        changes[1][2] = h.reverse_rate * PRIOR_S[1];
        changes[2][1] = BACK_END_RATE * PRIOR_S[2];
        StopGo {
            changes,
            seconds: PRIOR_S,
            backed_m: h.reverse_speed_m_s * PRIOR_S[2],
            backed_s: PRIOR_S[2],
            last: None,
        }
    }

    /// One frame of `dt_s` seconds with a visual step of `step_m` (None: no step, which
    /// breaks the chain of changes: what happened in between is unknown).
    pub fn observe(&mut self, dt_s: f64, step_m: Option<f64>) {
        let Some(d) = step_m.filter(|_| dt_s > 0.0) else {
            self.last = None;
            return;
        };
        let now = Regime::of_speed(d / dt_s);
        if now == Regime::Back {
            self.backed_m -= d;
            self.backed_s += dt_s;
        }
        if let Some(was) = self.last {
            self.seconds[was.index()] += dt_s;
            if was != now {
                self.changes[was.index()][now.index()] += 1.0;
            }
        }
        self.last = Some(now);
    }

    /// Changes from `from` to `to` per second spent in `from`.
    pub fn rate(&self, from: Regime, to: Regime) -> f64 {
        self.changes[from.index()][to.index()] / self.seconds[from.index()]
    }

    /// Every regime's exit rate summed, per second: a bound on how often any one
    /// hypothesis changes regime (the smoother's switch).
    pub fn total_rate(&self) -> f64 {
        Regime::ALL
            .iter()
            .map(|&r| Regime::ALL.iter().map(|&s| self.rate(r, s)).sum::<f64>())
            .sum()
    }

    /// The regime a hypothesis in `from` changes to in `dt_s` seconds for the uniform draw
    /// `u`, or None when it stays.
    pub fn change(&self, from: Regime, dt_s: f64, u: f64) -> Option<Regime> {
        let mut edge = 0.0;
        for to in Regime::ALL {
            edge += self.rate(from, to) * dt_s;
            if u < edge {
                return Some(to);
            }
        }
        None
    }

    /// How fast the robot backs off, m/s.
    pub fn back_speed(&self) -> f64 {
        self.backed_m / self.backed_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HABITS: Habits = Habits {
        stop_rate: 0.1,
        restart_rate: 0.5,
        reverse_rate: 0.1,
        reverse_speed_m_s: 0.1,
    };

    #[test]
    fn rates_follow_the_run_and_start_from_the_prior() {
        let mut m = StopGo::new(HABITS);
        assert!((m.rate(Regime::Drive, Regime::Stand) - 0.1).abs() < 1e-12);
        assert!((m.rate(Regime::Stand, Regime::Drive) - 0.5).abs() < 1e-12);
        assert!((m.rate(Regime::Stand, Regime::Back) - 0.1).abs() < 1e-12);
        assert!((m.back_speed() - 0.1).abs() < 1e-12);
        // A crew that drives 5 s, stands 1.5 s, backs 1.5 s at 0.2 m/s, stands 1.5 s, over
        // and over (frames of 0.125 s): 0.2 stops a second of driving, a stand ends half
        // the time in a back-off and half in driving on (1/3 a second each), a back-off
        // ends at 2/3 a second.
        for _ in 0..100 {
            for (frames, step) in [(40, 0.035), (12, 0.0), (12, -0.025), (12, 0.0)] {
                for _ in 0..frames {
                    m.observe(0.125, Some(step));
                }
            }
        }
        let near = |a: f64, b: f64, tol: f64| (a - b).abs() < tol;
        assert!(
            near(m.rate(Regime::Drive, Regime::Stand), 0.2, 0.01),
            "{m:?}"
        );
        assert!(
            near(m.rate(Regime::Stand, Regime::Drive), 1.0 / 3.0, 0.02),
            "{m:?}"
        );
        assert!(
            near(m.rate(Regime::Stand, Regime::Back), 1.0 / 3.0, 0.02),
            "{m:?}"
        );
        assert!(
            near(m.rate(Regime::Back, Regime::Stand), 2.0 / 3.0, 0.03),
            "{m:?}"
        );
        assert!(near(m.back_speed(), 0.2, 0.005), "{m:?}");
        assert_eq!(m.rate(Regime::Drive, Regime::Back), 0.0);
    }

    #[test]
    fn frames_without_a_step_teach_no_rate() {
        let mut m = StopGo::new(HABITS);
        for k in 0..200 {
            // Alternate step and no step: no two consecutive frames with a step, so no
            // change of regime is seen (each step stands, drives or backs).
            let step = [0.0, 0.035, -0.025][k % 3];
            m.observe(0.125, Some(step));
            m.observe(0.125, None);
        }
        let fresh = StopGo::new(HABITS);
        for from in Regime::ALL {
            for to in Regime::ALL {
                assert_eq!(m.rate(from, to), fresh.rate(from, to), "{from:?} → {to:?}");
            }
        }
        // A backing frame still says how fast the robot backs: 66 of them at 0.2 m/s take
        // the speed from the prior's 0.1 to (0.3 + 66 · 0.025) / (3 + 66 · 0.125).
        assert!((m.back_speed() - 0.1736).abs() < 0.001, "{m:?}");
    }

    #[test]
    fn a_change_is_drawn_in_proportion_to_its_rate() {
        let m = StopGo::new(HABITS);
        // Standing for a second: drives on (0.5) for u < 0.5, backs (0.1) for u in
        // [0.5, 0.6), stays otherwise.
        assert_eq!(m.change(Regime::Stand, 1.0, 0.49), Some(Regime::Drive));
        assert_eq!(m.change(Regime::Stand, 1.0, 0.55), Some(Regime::Back));
        assert_eq!(m.change(Regime::Stand, 1.0, 0.61), None);
        assert_eq!(m.change(Regime::Back, 1.0, 0.49), Some(Regime::Stand));
        assert_eq!(m.change(Regime::Drive, 0.125, 0.5), None);
        assert!((m.total_rate() - (0.1 + 0.5 + 0.1 + 0.5)).abs() < 1e-12);
    }

    #[test]
    fn a_speed_names_its_regime() {
        assert_eq!(Regime::of_speed(0.0), Regime::Stand);
        assert_eq!(Regime::of_speed(-0.02), Regime::Stand);
        assert_eq!(Regime::of_speed(-0.1), Regime::Back);
        assert_eq!(Regime::of_speed(0.25), Regime::Drive);
    }
}
