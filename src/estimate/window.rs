//! Algorithm 2 of Evans et al.: a joint flag R_k raised from a window of n_w single-frame
//! detections J_k with hysteresis, and the same windowing for manhole detections.

use crate::perception::Circle;
use crate::profile::{ManholeParams, WindowParams};
use std::collections::VecDeque;

pub struct WindowedJointDetector {
    p: WindowParams,
    window: VecDeque<Option<Circle>>,
    at_joint: bool,
}

/// Sum of the variances of x and y (σ_c²) and the variance of r (σ_r²) of the detections.
fn variances(dets: &[Circle]) -> (f64, f64) {
    let n = dets.len() as f64;
    if n < 2.0 {
        return (0.0, 0.0);
    }
    let (mx, my, mr) = dets
        .iter()
        .fold((0.0, 0.0, 0.0), |a, c| (a.0 + c.cx, a.1 + c.cy, a.2 + c.r));
    let (mx, my, mr) = (mx / n, my / n, mr / n);
    let vc = dets
        .iter()
        .map(|c| (c.cx - mx).powi(2) + (c.cy - my).powi(2))
        .sum::<f64>()
        / n;
    let vr = dets.iter().map(|c| (c.r - mr).powi(2)).sum::<f64>() / n;
    (vc, vr)
}

impl WindowedJointDetector {
    pub fn new(p: &WindowParams) -> Self {
        WindowedJointDetector {
            p: p.clone(),
            window: VecDeque::new(),
            at_joint: false,
        }
    }

    /// Feed J_k (with its circle when J_k = 1); returns (R_k, rising edge).
    pub fn update(&mut self, detection: Option<Circle>) -> (bool, bool) {
        self.window.push_back(detection);
        while self.window.len() > self.p.n_w as usize {
            self.window.pop_front();
        }
        let dets: Vec<Circle> = self.window.iter().flatten().copied().collect();
        let count = dets.len() as u32;
        let (vc, vr) = variances(&dets);
        let was = self.at_joint;
        self.at_joint = if !was {
            count > self.p.zeta && vc <= self.p.eta1 && vr <= self.p.eta2
        } else {
            !(count <= self.p.kappa || (vc >= self.p.lambda1 && vr >= self.p.lambda2))
        };
        (self.at_joint, self.at_joint && !was)
    }

    pub fn reset(&mut self) {
        self.window.clear();
        self.at_joint = false;
    }
}

pub struct WindowedManholeDetector {
    p: ManholeParams,
    window: VecDeque<bool>,
    up: bool,
}

impl WindowedManholeDetector {
    pub fn new(p: &ManholeParams) -> Self {
        WindowedManholeDetector {
            p: p.clone(),
            window: VecDeque::new(),
            up: false,
        }
    }

    /// Feed one frame's classification; returns (flag, rising edge, falling edge).
    pub fn update(&mut self, positive: bool) -> (bool, bool, bool) {
        self.window.push_back(positive);
        while self.window.len() > self.p.n_w as usize {
            self.window.pop_front();
        }
        let n = self.window.iter().filter(|b| **b).count() as u32;
        let was = self.up;
        self.up = if was {
            n > self.p.lower
        } else {
            n >= self.p.raise
        };
        (self.up, self.up && !was, was && !self.up)
    }

    /// Feed one frame's classifier score (its SVM margin; None when no model ran): a
    /// positive margin is a manhole frame. The survey and `tune` both read the window this
    /// way, so the rises `tune` measures are the ones the survey sees.
    pub fn update_from_score(&mut self, manhole_score: Option<f64>) -> (bool, bool, bool) {
        self.update(manhole_score.is_some_and(|s| s > 0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(r: f64) -> Option<Circle> {
        Some(Circle {
            cx: 160.0,
            cy: 120.0,
            r,
        })
    }

    #[test]
    fn raises_once_per_run_of_detections_and_lowers_after() {
        let mut w = WindowedJointDetector::new(&WindowParams::default());
        let mut edges = 0;
        let seq: Vec<Option<Circle>> = (0..10)
            .map(|i| c(60.0 + i as f64))
            .chain((0..10).map(|_| None))
            .chain((0..10).map(|i| c(60.0 + i as f64)))
            .collect();
        for d in seq {
            if w.update(d).1 {
                edges += 1;
            }
        }
        assert_eq!(edges, 2);
    }

    #[test]
    fn a_single_spurious_detection_does_not_raise() {
        let mut w = WindowedJointDetector::new(&WindowParams::default());
        for i in 0..30 {
            let (r, _) = w.update(if i == 10 { c(70.0) } else { None });
            assert!(!r);
        }
    }

    #[test]
    fn scattered_circles_do_not_raise() {
        let p = WindowParams {
            eta1: 100.0,
            ..WindowParams::default()
        };
        let mut w = WindowedJointDetector::new(&p);
        for i in 0..20 {
            let x = if i % 2 == 0 { 60.0 } else { 260.0 };
            assert!(
                !w.update(Some(Circle {
                    cx: x,
                    cy: 120.0,
                    r: 70.0
                }))
                .0
            );
        }
    }
}
