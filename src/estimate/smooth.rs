//! Smoothing after the survey: forward filtering, backward smoothing (FFBSm, Doucet,
//! Godsill & Andrieu 2000). The forward filter's weighted particle sets are re-weighted
//! from the last frame back to the first by how well each explains the smoothed set that
//! followed it, so every frame's chainage uses everything seen after it too — the end
//! manhole included. The transition density: each hypothesis moves by its own speed
//! (vision only) or odometry scale, as the filter moved it, with the motion noise widened
//! by a kernel bandwidth so that the finite particle sets overlap. O(N·k) per frame with a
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

/// One backward step: the smoothed weights of frame t from the filter weights of frame t
/// and the smoothed weights of frame t + 1.
fn backward_step(now: &Snapshot, next: &Snapshot, next_smoothed: &[f64]) -> Vec<f64> {
    let n = now.x.len();
    let w_now: Vec<f64> = now.w.iter().map(|w| *w as f64).collect();
    let (_, spread) = moments(&now.x, &w_now);
    // Silverman's bandwidth, capped: the set may hold separate modes (other joint phases),
    // which a kernel as wide as their distance would blur together.
    let bandwidth = (1.06 * spread * (n.max(1) as f64).powf(-0.2)).min(MAX_BANDWIDTH_M);
    let sd = (next.step_sd_m.powi(2) + bandwidth.powi(2))
        .sqrt()
        .max(0.002);
    // Where each hypothesis of this frame would be in the next, by its own speed or scale.
    let ahead: Vec<f64> = (0..n)
        .map(|i| {
            let step = match (next.odometry_step_m, next.visual_step_m) {
                (Some(d), _) => now.scale[i] as f64 * d,
                (None, Some(d)) => d,
                (None, None) => now.v[i] as f64 * next.dt_s,
            };
            now.x[i] as f64 + step
        })
        .collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|a, b| ahead[*a].total_cmp(&ahead[*b]));
    let sorted: Vec<f64> = order.iter().map(|i| ahead[*i]).collect();
    let kernel = |r: f64| (-0.5 * (r / sd).powi(2)).exp();
    let mut out = vec![0.0; n];
    let mut any = false;
    for (j, x_next) in next.x.iter().enumerate() {
        let ws = next_smoothed[j];
        if ws <= 0.0 {
            continue;
        }
        let y = *x_next as f64;
        let lo = sorted.partition_point(|v| *v < y - 5.0 * sd);
        let hi = sorted.partition_point(|v| *v <= y + 5.0 * sd);
        let denom: f64 = (lo..hi)
            .map(|s| w_now[order[s]] * kernel(y - sorted[s]))
            .sum();
        if denom <= 0.0 {
            continue;
        }
        any = true;
        for s in lo..hi {
            let i = order[s];
            out[i] += ws * w_now[i] * kernel(y - sorted[s]) / denom;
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
            dt_s: dt,
            odometry_step_m: None,
            step_sd_m: 0.01,
            visual_step_m: None,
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
