//! The camera's motion over a long baseline as the sum of its short steps: the frames
//! taken between the two views (a survey keeps every detector run's) split the way into
//! steps of about [`super::two_view::TwoViewParams::chain_step_m`], the motion of each
//! step is fitted from the whole frame's tracks as a short pair's is, and the steps'
//! motions are composed.
//!
//! Why: between two views 0.3–0.6 m apart only the picture's centre is seen in both, and
//! there the wall's texture is faint and far, so 7–19 of 400 tracks survived and the
//! direction of travel was a degree or more off (5–15 % of range at 1.5 m, measured in
//! docs/defects-geometry.md). Over 0.1–0.15 m the whole wall round the vanishing point is
//! tracked. A direction error δ moves a point r px from the epipole by f·δ, which is
//! f·δ / r of its range whatever the baseline, so the composed direction (the steps'
//! errors averaged) is as good as a short step's while the box's points keep the long
//! baseline's parallax. This module holds the choice of steps and the composition; the
//! fitting is [`super::two_view`]'s, which also steps round a frame that gives no motion
//! (it ends that step at a neighbouring frame on the way rather than fail the pair).

use nalgebra::{Matrix3, Vector3};

/// The motion of one step, x_to = r·x_from + t·length_m (|t| = 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMotion {
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
    pub length_m: f64,
    /// Standard deviation of the step's direction of travel, radians (NaN: unknown).
    pub travel_sd_rad: f64,
}

/// Which of the frames between the views (their distances from the first view, metres,
/// ascending) to step through: the way split into ⌈travelled / `step_m`⌉ equal steps, and
/// for each split the frame nearest it (beyond the last one taken), so that no step is much
/// shorter than the others (a step of a few centimetres gives a poor direction). Empty when
/// the whole way is one step (then nothing is chained).
pub fn stops(between_m: &[f64], travelled_m: f64, step_m: f64) -> Vec<usize> {
    let tol = 1e-6;
    if step_m.is_nan() || step_m <= 0.0 || travelled_m <= step_m + tol {
        return Vec::new();
    }
    let n = (travelled_m / step_m - tol).ceil() as usize;
    let mut out: Vec<usize> = Vec::new();
    let mut at_m = 0.0;
    for k in 1..n {
        let target_m = travelled_m * k as f64 / n as f64;
        let nearest = (0..between_m.len())
            .filter(|&i| between_m[i] > at_m + tol && between_m[i] < travelled_m - tol)
            .min_by(|&a, &b| {
                (between_m[a] - target_m)
                    .abs()
                    .total_cmp(&(between_m[b] - target_m).abs())
            });
        if let Some(i) = nearest {
            out.push(i);
            at_m = between_m[i];
        }
    }
    out
}

/// The steps' motions composed: x_last = R·x_first + T, returned as (R, T/|T|, |T| in
/// metres, the direction's standard deviation in radians). The direction's σ: each step's
/// direction error moves T by its length times its σ across it, independently, so
/// σ = √(Σ (lₖ·σₖ)²) / |T|.
pub fn compose(steps: &[StepMotion]) -> Option<(Matrix3<f64>, Vector3<f64>, f64, f64)> {
    let (mut r, mut t) = (Matrix3::identity(), Vector3::zeros());
    let mut var = 0.0;
    for s in steps {
        t = s.r * t + s.t * s.length_m;
        r = s.r * r;
        var += (s.length_m * s.travel_sd_rad).powi(2);
    }
    let len_m = t.norm();
    (len_m > 0.0 && len_m.is_finite()).then(|| (r, t / len_m, len_m, var.sqrt() / len_m))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stops_split_the_way_into_steps_no_longer_than_asked() {
        // Frames every 0.05 m between views 0.45 m apart, steps of at most 0.15 m.
        let between: Vec<f64> = (1..9).map(|k| 0.05 * k as f64).collect();
        let at = |travelled_m: f64| -> Vec<f64> {
            stops(&between, travelled_m, 0.15)
                .iter()
                .map(|&i| between[i])
                .collect()
        };
        let got = at(0.45);
        assert_eq!(got.len(), 2, "{got:?}");
        assert!((got[0] - 0.15).abs() < 1e-9 && (got[1] - 0.30).abs() < 1e-9);
        // 0.18 m: two steps of about half, not 0.15 m and 3 cm.
        assert_eq!(at(0.18).len(), 1);
        assert!((at(0.18)[0] - 0.10).abs() < 1e-9, "{:?}", at(0.18));
        // A short pair is one step; with no frame near a split the nearest one is taken.
        assert!(at(0.15).is_empty());
        assert_eq!(stops(&[0.3], 0.5, 0.15), vec![0]);
        assert!(stops(&[], 0.5, 0.15).is_empty());
    }

    #[test]
    fn composed_steps_give_the_whole_motion() {
        // Three steps of a camera that drifts sideways and turns a little each step: the
        // composition must agree with the motion of the points themselves.
        let turn = nalgebra::Rotation3::new(Vector3::new(0.002, -0.001, 0.0005)).into_inner();
        let step_t = Vector3::new(0.01, 0.0, -1.0).normalize();
        let steps = [StepMotion {
            r: turn,
            t: step_t,
            length_m: 0.12,
            travel_sd_rad: 0.01,
        }; 3];
        let (r, t, len_m, sd) = compose(&steps).unwrap();
        let p = Vector3::new(0.1, -0.2, 1.5);
        let mut q = p;
        for s in &steps {
            q = s.r * q + s.t * s.length_m;
        }
        let got = r * p + t * len_m;
        assert!((got - q).norm() < 1e-12, "{got:?} against {q:?}");
        assert!((len_m - 0.36).abs() < 1e-3, "{len_m}");
        // Three equal independent steps: σ shrinks by √3.
        assert!((sd - 0.01 / 3f64.sqrt()).abs() < 1e-4, "{sd}");
    }
}
