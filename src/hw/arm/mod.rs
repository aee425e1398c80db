//! The SCR arm: actuator geometry ([`geometry`], SCR equations 1–4), D-H kinematics
//! ([`kinematics`], equation 13 and a derived inverse) and wall clearance ([`clearance`]).
//! [`Arm`] ties them to a profile and turns a target point or a jog into the gate commands of
//! a pose, refusing before anything reaches the safety gate when the point is out of reach,
//! outside a joint limit or too close to the pipe wall. No bus, no clock: plain values.
//! The frames and parameters are drawn in docs/arm.md.

pub mod clearance;
pub mod geometry;
pub mod kinematics;

pub use clearance::{ClearanceError, PipeSection};
pub use kinematics::{ArmModel, IkError, JointsDeg};

use super::gate::OperatorCommand;
use super::robot::RobotState;
use crate::profile::Profile;
use nalgebra::{Point3, Vector3};

/// Why the arm will not go somewhere.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArmError {
    #[error(transparent)]
    Ik(#[from] IkError),
    #[error(transparent)]
    Clearance(#[from] ClearanceError),
    #[error(transparent)]
    Geometry(#[from] geometry::GeometryError),
    #[error("the profile has {found} arm pitch joints (hardware.arm_pitch); the SCR arm has 2")]
    JointCount { found: usize },
    #[error("{joint} has no reading yet")]
    NoReading { joint: String },
    #[error("{joint} at {angle_deg:.2}° is outside its {min_deg}..{max_deg}°")]
    OutsideLimit {
        joint: String,
        angle_deg: f64,
        min_deg: f64,
        max_deg: f64,
    },
    #[error(
        "{joint} to {angle_deg:.2}° is outside its {min_deg}..{max_deg}° and no nearer to them"
    )]
    JogOutsideLimit {
        joint: String,
        angle_deg: f64,
        min_deg: f64,
        max_deg: f64,
    },
    #[error("no arm joint #{0} (J1, J2, J3 are 0, 1, 2)")]
    NoJoint(usize),
}

/// The arm of one profile in one pipe section.
#[derive(Debug, Clone, PartialEq)]
pub struct Arm {
    pub model: ArmModel,
    pub section: PipeSection,
    pub path_step_deg: f64,
    pub park_deg: JointsDeg,
    pub pose_tolerance_deg: f64,
    joints: Vec<crate::profile::hardware::ArmJointConfig>,
}

impl Arm {
    /// The arm in the pipe at `chainage_m` (the segment's diameter, else `[pipe]`'s).
    pub fn at(profile: &Profile, chainage_m: f64) -> Result<Arm, ArmError> {
        let hw = &profile.hardware;
        let a = &profile.arm;
        let [j2, j3] = hw.arm_pitch.as_slice() else {
            return Err(ArmError::JointCount {
                found: hw.arm_pitch.len(),
            });
        };
        let diameter_mm = profile
            .segment_at(chainage_m)
            .map_or(profile.pipe.diameter_mm, |s| s.diameter_mm);
        let radius_mm = diameter_mm / 2.0;
        Ok(Arm {
            model: ArmModel {
                j2_zero: a.j2_zero,
                l1_mm: a.l1_mm,
                l2_mm: a.l2_mm,
                l3_mm: a.l3_mm,
                limits_deg: [
                    (hw.roll.min_angle_deg, hw.roll.max_angle_deg),
                    (j2.min_angle_deg, j2.max_angle_deg),
                    (j3.min_angle_deg, j3.max_angle_deg),
                ],
                names: [
                    hw.roll.name.clone(),
                    j2.actuator.name.clone(),
                    j3.actuator.name.clone(),
                ],
            },
            section: PipeSection {
                radius_mm,
                wall_margin_mm: a.wall_margin_mm,
                base_up_mm: a.base_above_invert_mm - radius_mm,
                base_right_mm: a.base_right_mm,
            },
            path_step_deg: a.path_step_deg,
            park_deg: [
                0.0_f64.clamp(hw.roll.min_angle_deg, hw.roll.max_angle_deg),
                j2.park_deg,
                j3.park_deg,
            ],
            pose_tolerance_deg: a.pose_tolerance_deg,
            joints: vec![j2.clone(), j3.clone()],
        })
    }

    /// The tool point of a pose inside the joint limits and the actuators' strokes (the
    /// wall is not checked: this says where a pose puts the tool).
    pub fn forward_within_limits(&self, q: &JointsDeg) -> Result<Point3<f64>, ArmError> {
        for (i, (a, (lo, hi))) in q.iter().zip(&self.model.limits_deg).enumerate() {
            if !(a >= lo && a <= hi) {
                return Err(ArmError::OutsideLimit {
                    joint: self.model.names[i].clone(),
                    angle_deg: *a,
                    min_deg: *lo,
                    max_deg: *hi,
                });
            }
        }
        self.strokes_mm(q)?;
        Ok(self.model.forward(q))
    }

    /// The preferred pose for a tool point (nearest `from`), refused when out of reach,
    /// outside a limit or stroke, or when it or the path from `from` comes too near the wall.
    pub fn plan_to(&self, p: &Point3<f64>, from: &JointsDeg) -> Result<JointsDeg, ArmError> {
        let q = self.model.inverse(p, from)?;
        self.strokes_mm(&q)?;
        self.section
            .check_path(&self.model, from, &q, self.path_step_deg)?;
        Ok(q)
    }

    /// A joint-space move to `q`, checked like [`Arm::plan_to`]; a joint outside its limits
    /// may move back towards them (a jog from outside), never further out.
    pub fn plan_pose(&self, q: &JointsDeg, from: &JointsDeg) -> Result<JointsDeg, ArmError> {
        for i in 0..3 {
            let (lo, hi) = self.model.limits_deg[i];
            let out = |a: f64| (lo - a).max(a - hi).max(0.0);
            if !q[i].is_finite() || (out(q[i]) > 0.0 && out(q[i]) >= out(from[i])) {
                return Err(ArmError::JogOutsideLimit {
                    joint: self.model.names[i].clone(),
                    angle_deg: q[i],
                    min_deg: lo,
                    max_deg: hi,
                });
            }
        }
        self.section
            .check_path(&self.model, from, q, self.path_step_deg)?;
        Ok(*q)
    }

    /// Jog one joint (0 = J1 roll, 1 = J2, 2 = J3) by an angle from the current pose.
    pub fn jog_joint(
        &self,
        from: &JointsDeg,
        joint: usize,
        delta_deg: f64,
    ) -> Result<JointsDeg, ArmError> {
        if joint > 2 {
            return Err(ArmError::NoJoint(joint));
        }
        let mut q = *from;
        q[joint] += delta_deg;
        self.plan_pose(&q, from)
    }

    /// Jog the tool by a Cartesian step in the base frame (mm), keeping the nearest pose.
    pub fn jog_cartesian(
        &self,
        from: &JointsDeg,
        step_mm: Vector3<f64>,
    ) -> Result<JointsDeg, ArmError> {
        let p = self.model.forward(from) + step_mm;
        self.plan_to(&p, from)
    }

    /// The actuator strokes of J2 and J3 for a pose (refused outside their travel).
    pub fn strokes_mm(&self, q: &JointsDeg) -> Result<[f64; 2], ArmError> {
        Ok([
            geometry::checked_stroke_for_angle_mm(&self.joints[0], q[1])?,
            geometry::checked_stroke_for_angle_mm(&self.joints[1], q[2])?,
        ])
    }

    /// The arm's pose as the devices report it.
    pub fn pose_of(&self, s: &RobotState) -> Result<JointsDeg, ArmError> {
        let roll = s.roll.state.as_ref().map(|r| r.angle_deg);
        let j = |i: usize| s.joint_angles_deg.get(i).copied().flatten();
        let named = |i: usize| ArmError::NoReading {
            joint: self.model.names[i].clone(),
        };
        Ok([
            roll.ok_or_else(|| named(0))?,
            j(0).ok_or_else(|| named(1))?,
            j(1).ok_or_else(|| named(2))?,
        ])
    }

    /// Whether the devices report the arm at `q` (within `arm.pose_tolerance_deg`).
    pub fn at_pose(&self, s: &RobotState, q: &JointsDeg) -> bool {
        self.pose_of(s).is_ok_and(|now| {
            now.iter()
                .zip(q)
                .all(|(a, b)| (a - b).abs() <= self.pose_tolerance_deg)
        })
    }
}

/// The gate commands that move the arm to a (checked) pose: roll, then the pitch joints.
pub fn pose_commands(q: &JointsDeg) -> Vec<OperatorCommand> {
    vec![
        OperatorCommand::Roll {
            angle_deg: q[0],
            speed_dps: None,
        },
        OperatorCommand::Joint {
            joint: 0,
            angle_deg: q[1],
        },
        OperatorCommand::Joint {
            joint: 1,
            angle_deg: q[2],
        },
    ]
}
