//! How a ring looks under each of its causes, measured on labelled runs: the log of the grey
//! level just inside a ring over just outside it (perception::ring::inside) for the rings the
//! runs' truth says are joints, a pipe's downstream mouth seen from the pipe, and a pipe's
//! upstream mouth seen from inside its chamber. The estimator weighs a ring's cause by these
//! densities (`estimator.ring_look_*`); the defaults are the synthetic renders', and a real
//! pipe's joints, chambers and lamp are what a crew should tune on.

use crate::perception::flow::median;
use std::collections::HashMap;

/// Fewer rings of a cause than this teach nothing: the profile's look stays.
pub const MIN_RINGS: usize = 10;
/// A ring this near a true joint is that joint, m.
const SAME_JOINT_M: f64 = 0.1;
/// Where a chamber's mouths may lie about the manhole's nominal mouth (chambers differ), m.
const MOUTH_SPREAD_M: f64 = 0.5;
/// The training runs are a few pipes, and looks differ between pipes more than within one
/// (the held-out renders' mouths seen from a chamber read 1.59 at the median, the dev
/// renders' 1.06): the measured spread is widened by this, and never below `MIN_SD`.
const WIDEN: f64 = 1.5;
const MIN_SD: f64 = 0.1;

/// What a ring in the counting band truly was.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LookCause {
    /// A pipe's downstream mouth, the camera in the pipe: the chamber behind it.
    IntoChamber,
    Joint,
    /// A pipe's upstream mouth, the camera inside its chamber.
    FromChamber,
}

/// One cause's look: the median and (widened) spread of ln(inside / outside), and how many
/// rings it was measured on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredLook {
    pub mean: f64,
    pub sd: f64,
    pub rings: usize,
}

/// The cause of a ring at chainage `ring_m` seen from a camera at `camera_m`, from the true
/// joints and the manholes (chamber half-length `half_m`); None when it is none of the
/// three (clutter, a lateral) or too near two to say.
pub fn ring_cause(
    ring_m: f64,
    camera_m: f64,
    joints: &[f64],
    manholes: &[f64],
    half_m: f64,
) -> Option<LookCause> {
    if joints.iter().any(|j| (ring_m - j).abs() <= SAME_JOINT_M) {
        return Some(LookCause::Joint);
    }
    manholes.iter().find_map(|m| {
        let (up, down) = (m - half_m, m + half_m);
        if (ring_m - up).abs() <= MOUTH_SPREAD_M && ring_m < *m && camera_m < ring_m {
            Some(LookCause::IntoChamber)
        } else if (ring_m - down).abs() <= MOUTH_SPREAD_M && ring_m > *m && camera_m > up {
            Some(LookCause::FromChamber)
        } else {
            None
        }
    })
}

/// Each cause's look from `(cause, inside ratio)` pairs; None for a cause seen on fewer
/// than [`MIN_RINGS`] rings. Median and MAD, so a ring taken for the wrong cause (a
/// clutter ring near a mouth) moves them little.
pub fn measured_looks(rings: &[(LookCause, f64)]) -> HashMap<LookCause, MeasuredLook> {
    let mut by: HashMap<LookCause, Vec<f64>> = HashMap::new();
    for (cause, r) in rings {
        if *r > 0.0 && r.is_finite() {
            by.entry(*cause).or_default().push(r.ln());
        }
    }
    let two = |v: f64| (v * 100.0).round() / 100.0;
    by.into_iter()
        .filter(|(_, v)| v.len() >= MIN_RINGS)
        .map(|(cause, mut v)| {
            let mean = median(&mut v);
            let mut dev: Vec<f64> = v.iter().map(|x| (x - mean).abs()).collect();
            let sd = (1.4826 * median(&mut dev) * WIDEN).max(MIN_SD);
            let look = MeasuredLook {
                mean: two(mean),
                sd: two(sd),
                rings: v.len(),
            };
            (cause, look)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rings_are_told_apart_by_the_truth_and_the_map() {
        let (joints, manholes, half) = ([1.5, 3.0, 9.2], [0.0, 10.0], 0.6);
        let cause = |ring, camera| ring_cause(ring, camera, &joints, &manholes, half);
        assert_eq!(cause(3.05, 2.5), Some(LookCause::Joint));
        // A mouth before the manhole, the camera in the pipe; a joint near it stays a joint.
        assert_eq!(cause(9.45, 8.9), Some(LookCause::IntoChamber));
        assert_eq!(cause(9.25, 8.8), Some(LookCause::Joint));
        // The next pipe's mouth seen from inside the chamber; from the pipe behind the
        // entry mouth it would not be the ring in view.
        assert_eq!(cause(10.7, 10.2), Some(LookCause::FromChamber));
        assert_eq!(cause(10.7, 9.0), None);
        // Nothing there: clutter.
        assert_eq!(cause(5.6, 5.0), None);
    }

    #[test]
    fn each_causes_look_is_its_median_and_a_widened_spread() {
        let mut rings = Vec::new();
        for k in 0..40 {
            let wobble = 1.0 + 0.05 * ((k % 5) as f64 - 2.0);
            rings.push((LookCause::Joint, 0.64 * wobble));
            if k < 12 {
                rings.push((LookCause::IntoChamber, 0.1 * wobble));
            }
            if k < 5 {
                rings.push((LookCause::FromChamber, 1.1));
            }
        }
        // A clutter ring taken for a joint barely moves the joints' look.
        rings.push((LookCause::Joint, 0.1));
        let looks = measured_looks(&rings);
        let joint = looks[&LookCause::Joint];
        assert_eq!(joint.rings, 41);
        assert!((joint.mean - 0.64f64.ln()).abs() < 0.01, "{joint:?}");
        assert!((0.1..0.2).contains(&joint.sd), "{joint:?}");
        assert!((looks[&LookCause::IntoChamber].mean - 0.1f64.ln()).abs() < 0.03);
        // Five rings are too few to say.
        assert!(!looks.contains_key(&LookCause::FromChamber));
        assert!(
            measured_looks(&[(LookCause::Joint, f64::NAN), (LookCause::Joint, -1.0)]).is_empty()
        );
    }
}
