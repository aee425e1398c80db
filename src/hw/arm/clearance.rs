//! Keeping the arm off the pipe wall: the SCR crew saw the tool stray into the wall while
//! grinding. Every point of the arm (J2 on the roll axis, the elbow J3, the tool) must stay
//! `arm.wall_margin_mm` inside the pipe's radius, at the target and at every sample of the
//! joint-space path to it; the links are straight and the bore is convex, so their end points
//! suffice. The pipe's diameter is the segment's (or `[pipe]`'s); where the arm base sits in
//! the cross-section is `arm.base_above_invert_mm` / `arm.base_right_mm`. A pose already too
//! close (a crew's manual jog, a fault) may still move when the move takes it back inwards.

use super::kinematics::{ArmModel, JointsDeg};
use nalgebra::Point3;

/// The pipe's cross-section as the arm sees it: the bore and where the arm base sits in it.
#[derive(Debug, Clone, PartialEq)]
pub struct PipeSection {
    pub radius_mm: f64,
    pub wall_margin_mm: f64,
    /// The roll axis's position relative to the pipe axis: up (towards 12 o'clock), right.
    pub base_up_mm: f64,
    pub base_right_mm: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ClearanceError {
    #[error(
        "too close to the pipe wall: the {point} {at} would be {distance_mm:.1} mm from the \
         pipe axis, more than the {allowed_mm:.1} mm allowed ({radius_mm:.0} mm radius less \
         the {margin_mm:.0} mm wall margin) at J = [{:.1}, {:.1}, {:.1}]°",
        pose_deg[0], pose_deg[1], pose_deg[2]
    )]
    TooCloseToWall {
        point: &'static str,
        /// "at the target" or "on the way".
        at: &'static str,
        distance_mm: f64,
        allowed_mm: f64,
        radius_mm: f64,
        margin_mm: f64,
        pose_deg: JointsDeg,
    },
}

const POINT_NAMES: [&str; 3] = ["arm base", "elbow", "tool"];

impl PipeSection {
    /// The radius every arm point must stay within.
    pub fn allowed_mm(&self) -> f64 {
        self.radius_mm - self.wall_margin_mm
    }

    /// A point of the base frame (x0 up, y0 right) in the pipe's cross-section: its distance
    /// from the pipe axis (the robot's long axis is taken parallel to the pipe's).
    pub fn distance_from_axis_mm(&self, p: &Point3<f64>) -> f64 {
        (self.base_up_mm + p.x).hypot(self.base_right_mm + p.y)
    }

    /// A base-frame point for a place in the bore: `clock` (12 = crown, 3 = right looking
    /// forward), `radius_mm` from the pipe axis, `ahead_mm` of the arm base along the pipe.
    pub fn point_at_clock(&self, clock: f64, radius_mm: f64, ahead_mm: f64) -> Point3<f64> {
        let a = (clock * 30.0).to_radians();
        Point3::new(
            radius_mm * a.cos() - self.base_up_mm,
            radius_mm * a.sin() - self.base_right_mm,
            ahead_mm,
        )
    }

    /// How far the arm's worst point lies beyond the allowed radius (≤ 0: clear), and which.
    fn excess(&self, model: &ArmModel, q: &JointsDeg) -> (f64, usize, f64) {
        let mut worst = (f64::NEG_INFINITY, 0, 0.0);
        for (i, p) in model.points(q).iter().enumerate() {
            let d = self.distance_from_axis_mm(p);
            let e = d - self.allowed_mm();
            if e > worst.0 {
                worst = (e, i, d);
            }
        }
        worst
    }

    fn refusal(&self, i: usize, at: &'static str, d: f64, q: &JointsDeg) -> ClearanceError {
        ClearanceError::TooCloseToWall {
            point: POINT_NAMES[i],
            at,
            distance_mm: d,
            allowed_mm: self.allowed_mm(),
            radius_mm: self.radius_mm,
            margin_mm: self.wall_margin_mm,
            pose_deg: *q,
        }
    }

    /// A pose is clear of the wall.
    pub fn check_pose(&self, model: &ArmModel, q: &JointsDeg) -> Result<(), ClearanceError> {
        let (e, i, d) = self.excess(model, q);
        if e > 0.0 {
            return Err(self.refusal(i, "at the target", d, q));
        }
        Ok(())
    }

    /// A move from `from` to `to` keeps clear of the wall at every `step_deg` of joint
    /// travel and at the end. The devices do not move in step (the roll motor and each
    /// actuator have their own speeds), so besides the straight joint-space line every order
    /// of "one joint finishes first" is checked too: the paths at the corners of the box the
    /// real motion stays in. From a pose already too close, the move is allowed when no
    /// sample goes further out than the start and the end is clear or nearer in than the
    /// start (backing off the wall).
    pub fn check_path(
        &self,
        model: &ArmModel,
        from: &JointsDeg,
        to: &JointsDeg,
        step_deg: f64,
    ) -> Result<(), ClearanceError> {
        let (start_excess, _, _) = self.excess(model, from);
        let (end_excess, i, d) = self.excess(model, to);
        if end_excess > 0.0 && end_excess >= start_excess {
            return Err(self.refusal(i, "at the target", d, to));
        }
        let worst_allowed = start_excess.max(0.0) + 1e-9;
        let mut legs: Vec<Vec<(JointsDeg, JointsDeg)>> = vec![vec![(*from, *to)]];
        for order in [
            [0, 1, 2],
            [0, 2, 1],
            [1, 0, 2],
            [1, 2, 0],
            [2, 0, 1],
            [2, 1, 0],
        ] {
            let mut at = *from;
            let mut path = Vec::new();
            for j in order {
                let mut next = at;
                next[j] = to[j];
                path.push((at, next));
                at = next;
            }
            legs.push(path);
        }
        for (a, b) in legs.into_iter().flatten() {
            let largest = (0..3).map(|i| (b[i] - a[i]).abs()).fold(0.0, f64::max);
            let steps = (largest / step_deg.max(1e-3)).ceil() as usize;
            for k in 1..=steps {
                let t = k as f64 / steps as f64;
                let q: JointsDeg = std::array::from_fn(|i| a[i] + t * (b[i] - a[i]));
                let (e, i, d) = self.excess(model, &q);
                if e > worst_allowed {
                    return Err(self.refusal(i, "on the way", d, &q));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hw::arm::kinematics::tests::scr;

    /// SCR's largest pipe (780 mm), the arm's base on its axis.
    fn pipe_780() -> PipeSection {
        PipeSection {
            radius_mm: 390.0,
            wall_margin_mm: 25.0,
            base_up_mm: 0.0,
            base_right_mm: 0.0,
        }
    }

    #[test]
    fn a_target_beyond_the_margin_is_refused_naming_the_point() {
        let m = scr();
        let pipe = pipe_780();
        // J2 = J3 = 0 reaches 505 mm: through the wall.
        let err = pipe.check_pose(&m, &[0.0, 0.0, 0.0]).unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("the tool at the target would be 505.0 mm"),
            "{text}"
        );
        assert!(text.contains("365.0 mm allowed"), "{text}");
        assert!(pipe.check_pose(&m, &[0.0, 40.0, 90.0]).is_ok());
        // In a 600 mm pipe even the elbow (358·cos J2 ≥ 274 mm out) is too close.
        let small = PipeSection {
            radius_mm: 300.0,
            ..pipe_780()
        };
        let text = small
            .check_pose(&m, &[0.0, 30.0, 90.0])
            .unwrap_err()
            .to_string();
        assert!(text.contains("the elbow at the target"), "{text}");
    }

    #[test]
    fn a_path_that_sweeps_through_the_wall_is_refused_though_both_ends_are_clear() {
        let m = scr();
        let pipe = pipe_780();
        pipe.check_path(&m, &[0.0, 40.0, 90.0], &[0.0, 40.0, 50.0], 1.0)
            .expect("this one stays in");
        // Tool 358 mm out at one end, 348 at the other, ≈ 374 half way.
        let (from, to) = ([0.0, 0.0, 90.0], [0.0, 40.0, 20.0]);
        pipe.check_pose(&m, &from).unwrap();
        pipe.check_pose(&m, &to).unwrap();
        let err = pipe.check_path(&m, &from, &to, 1.0).unwrap_err();
        assert!(err.to_string().contains("tool on the way"), "{err}");
        let err = pipe
            .check_path(&m, &from, &[0.0, 0.0, 0.0], 1.0)
            .unwrap_err();
        assert!(err.to_string().contains("tool at the target"), "{err}");
    }

    #[test]
    fn from_too_close_a_move_back_inwards_is_allowed_and_one_further_out_is_not() {
        let m = scr();
        let pipe = pipe_780();
        let stuck = [0.0, 10.0, 60.0]; // tool ≈ 403 mm out: past 365.
        assert!(pipe.check_pose(&m, &stuck).is_err());
        pipe.check_path(&m, &stuck, &[0.0, 11.0, 62.0], 1.0)
            .expect("backs off");
        assert!(pipe.check_path(&m, &stuck, &[0.0, 9.0, 58.0], 1.0).is_err());
    }

    #[test]
    fn clock_positions_map_into_the_base_frame_around_an_offset_base() {
        let pipe = PipeSection {
            base_up_mm: -50.0,
            ..pipe_780()
        };
        let crown = pipe.point_at_clock(12.0, 275.0, 100.0);
        assert!((crown - Point3::new(325.0, 0.0, 100.0)).norm() < 1e-9);
        assert!((pipe.distance_from_axis_mm(&crown) - 275.0).abs() < 1e-9);
        let right = pipe.point_at_clock(3.0, 275.0, 0.0);
        assert!((right - Point3::new(50.0, 275.0, 0.0)).norm() < 1e-9);
    }
}
