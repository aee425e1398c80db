//! Smoothing after the survey: forward filtering, backward smoothing (FFBSm, Doucet,
//! Godsill & Andrieu 2000). The forward filter's weighted particle sets are re-weighted
//! from the last frame back to the first by how well each explains the smoothed set that
//! followed it, so every frame's chainage uses everything seen after it too — the end
//! manhole included. The transition density: each hypothesis moves by its own speed (no
//! step), visual-step scale or odometry scale, as the filter moved it, with the motion
//! noise widened by a kernel bandwidth so that the finite particle sets overlap. O(N·k) per frame with a
//! sorted search (k: neighbours within five spreads).

use super::filter::Snapshot;

/// Widest kernel the transition density is widened by, m.
const MAX_BANDWIDTH_M: f64 = 0.05;

/// The smoothed chainage of one frame: weighted mean and standard deviation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Smoothed {
    pub chainage_m: f64,
    pub sigma_m: f64,
}

fn moments(x: &[f32], w: &[f64]) -> (f64, f64) {
    let total: f64 = w.iter().sum();
    if total <= 0.0 {
        return (0.0, 0.0);
    }
    let mean = x.iter().zip(w).map(|(x, w)| *x as f64 * w).sum::<f64>() / total;
    let var = x
        .iter()
        .zip(w)
        .map(|(x, w)| w * (*x as f64 - mean).powi(2))
        .sum::<f64>()
        / total;
    (mean, var.max(0.0).sqrt())
}

/// The transition density from frame t's hypotheses into frame t + 1, as a mixture: the
/// move each hypothesis's own speed, step or scale predicts (Gaussian, widened by the
/// kernel bandwidth), and, with the snapshot's `switch_prob`, a switched move anywhere in
/// its reach (uniform from a quarter of it back to all of it ahead: a stop, a restart, a
/// new speed, a slip, an outlier step). Without the second part a hypothesis that stopped
/// or restarted has no forward path into the next frame, and the backward weights collapse
/// onto the few that never switched — an over-confident smoother.
struct Transition {
    /// Each hypothesis's predicted position in t + 1, sorted, with its index.
    ahead: Vec<(f64, usize)>,
    /// Each hypothesis's position in t, sorted, with its index.
    from: Vec<(f64, usize)>,
    sd: f64,
    switch: f64,
    reach: f64,
}

impl Transition {
    fn new(now: &Snapshot, next: &Snapshot, w_now: &[f64]) -> Transition {
        let n = now.x.len();
        let (_, spread) = moments(&now.x, w_now);
        // Silverman's bandwidth, capped: the set may hold separate modes (other joint
        // phases), which a kernel as wide as their distance would blur together.
        let bandwidth = (1.06 * spread * (n.max(1) as f64).powf(-0.2)).min(MAX_BANDWIDTH_M);
        let sd = (next.step_sd_m.powi(2) + bandwidth.powi(2))
            .sqrt()
            .max(0.002);
        let mut ahead: Vec<(f64, usize)> = (0..n)
            .map(|i| {
                let step = match (next.odometry_step_m, next.visual_step_m) {
                    (Some(d), _) => now.scale[i] as f64 * d,
                    (None, Some(d)) => now.visual_scale[i] as f64 * d,
                    (None, None) => now.v[i] as f64 * next.dt_s,
                };
                (now.x[i] as f64 + step, i)
            })
            .collect();
        ahead.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut from: Vec<(f64, usize)> = (0..n).map(|i| (now.x[i] as f64, i)).collect();
        from.sort_by(|a, b| a.0.total_cmp(&b.0));
        Transition {
            ahead,
            from,
            sd,
            switch: next.switch_prob.clamp(0.0, 1.0),
            reach: next.reach_m.max(1e-3),
        }
    }

    /// Every (hypothesis, density) with a non-negligible density of moving to `y`.
    fn densities(&self, y: f64, out: &mut Vec<(usize, f64)>) {
        out.clear();
        let (sd, keep) = (self.sd, 1.0 - self.switch);
        let lo = self.ahead.partition_point(|v| v.0 < y - 5.0 * sd);
        let hi = self.ahead.partition_point(|v| v.0 <= y + 5.0 * sd);
        let norm = 1.0 / (sd * std::f64::consts::TAU.sqrt());
        for &(a, i) in &self.ahead[lo..hi] {
            out.push((i, keep * norm * (-0.5 * ((y - a) / sd).powi(2)).exp()));
        }
        if self.switch > 0.0 {
            // y − x within [−reach/4, reach]: x within [y − reach, y + reach/4].
            let uniform = self.switch / (1.25 * self.reach);
            let lo = self.from.partition_point(|v| v.0 < y - self.reach);
            let hi = self.from.partition_point(|v| v.0 <= y + 0.25 * self.reach);
            out.extend(self.from[lo..hi].iter().map(|&(_, i)| (i, uniform)));
        }
    }
}

/// One backward step: the smoothed weights of frame t from the filter weights of frame t
/// and the smoothed weights of frame t + 1.
fn backward_step(now: &Snapshot, next: &Snapshot, next_smoothed: &[f64]) -> Vec<f64> {
    let n = now.x.len();
    let w_now: Vec<f64> = now.w.iter().map(|w| *w as f64).collect();
    let tr = Transition::new(now, next, &w_now);
    let mut out = vec![0.0; n];
    let mut any = false;
    let mut dens = Vec::new();
    for (j, x_next) in next.x.iter().enumerate() {
        let ws = next_smoothed[j];
        if ws <= 0.0 {
            continue;
        }
        tr.densities(*x_next as f64, &mut dens);
        let denom: f64 = dens.iter().map(|(i, f)| w_now[*i] * f).sum();
        if denom <= 0.0 {
            continue;
        }
        any = true;
        for (i, f) in &dens {
            out[*i] += ws * w_now[*i] * f / denom;
        }
    }
    if !any {
        return w_now;
    }
    let total: f64 = out.iter().sum();
    out.iter_mut().for_each(|w| *w /= total);
    out
}

/// Smooth a forward pass: one result per snapshot, in order.
pub fn smooth(history: &[Snapshot]) -> Vec<Smoothed> {
    let Some(last) = history.last() else {
        return Vec::new();
    };
    let mut weights: Vec<f64> = last.w.iter().map(|w| *w as f64).collect();
    let mut out = vec![
        Smoothed {
            chainage_m: 0.0,
            sigma_m: 0.0
        };
        history.len()
    ];
    for t in (0..history.len()).rev() {
        if t + 1 < history.len() {
            weights = backward_step(&history[t], &history[t + 1], &weights);
        }
        let (_, s) = moments(&history[t].x, &weights);
        // The weighted median, as the live estimate: split hypotheses give no mean.
        let mut pairs: Vec<(f64, f64)> = history[t]
            .x
            .iter()
            .zip(&weights)
            .map(|(x, w)| (*x as f64, *w))
            .collect();
        out[t] = Smoothed {
            chainage_m: super::weighted_median(&mut pairs),
            sigma_m: s,
        };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hypotheses at `xs` with weights `ws`, each driving at 1 m/s; the step into this
    /// frame took `dt` seconds.
    fn snap(xs: &[f32], ws: &[f32], dt: f64) -> Snapshot {
        Snapshot {
            x: xs.to_vec(),
            w: ws.to_vec(),
            v: vec![1.0; xs.len()],
            scale: vec![1.0; xs.len()],
            visual_scale: vec![1.0; xs.len()],
            dt_s: dt,
            odometry_step_m: None,
            step_sd_m: 0.01,
            visual_step_m: None,
            switch_prob: 0.0,
            reach_m: 0.1,
        }
    }

    #[test]
    fn later_evidence_pulls_an_earlier_frame_to_the_hypothesis_that_survived() {
        // Frame 0: two hypotheses, equally likely (1 m and 3 m). Frame 1: both moved by
        // 0.1 m, but only the one at 3.1 m kept weight.
        let h = vec![
            snap(&[1.0, 3.0], &[0.5, 0.5], 0.0),
            snap(&[1.1, 3.1], &[0.0, 1.0], 0.1),
        ];
        let s = smooth(&h);
        assert!((s[1].chainage_m - 3.1).abs() < 1e-6);
        assert!((s[0].chainage_m - 3.0).abs() < 1e-3, "{:?}", s[0]);
        assert!(s[0].sigma_m < 0.01);
    }

    #[test]
    fn a_hypothesis_that_stopped_keeps_weight_through_the_switch() {
        // Frame 0: at 1.0 m and 0.5 m, both driving at 1 m/s. Frame 1, half a second
        // later: one hypothesis at 1.0 m — the one from 0.5 m drove on, or the one at
        // 1.0 m stopped. Without the switched component only the first is a path.
        let mut next = snap(&[1.0], &[1.0], 0.5);
        next.switch_prob = 0.1;
        let h = [snap(&[1.0, 0.5], &[0.5, 0.5], 0.0), next];
        let w = backward_step(&h[0], &h[1], &[1.0]);
        assert!(w[0] > 0.005 && w[0] < w[1], "{w:?}");
        let mut never = h[1].clone();
        never.switch_prob = 0.0;
        let w = backward_step(&h[0], &never, &[1.0]);
        assert!(w[0] < 1e-9, "{w:?}");
    }

    #[test]
    fn with_no_later_evidence_smoothing_keeps_the_filter() {
        let h = vec![
            snap(&[1.0, 2.0], &[0.25, 0.75], 0.0),
            snap(&[1.1, 2.1], &[0.25, 0.75], 0.1),
        ];
        let s = smooth(&h);
        // The weighted median of 1 m (¼) and 2 m (¾).
        assert!((s[0].chainage_m - 2.0).abs() < 1e-3, "{:?}", s[0]);
    }
}
