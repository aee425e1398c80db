//! The profile's `[arm]` and `[cleaning]` sections: the arm's link lengths and where its base
//! sits in the pipe, the wall margin the tool keeps, and the cleaning workflow's table of
//! defect classes ↔ fitted tool ↔ pressing mechanism. Only data, defaults and range checks
//! live here; the geometry, kinematics and the workflow that read it are in `crate::hw::arm`
//! and `crate::hw::cleaning`. The joint limits are not repeated here: J1 is `hardware.roll`,
//! J2 and J3 are `hardware.arm_pitch[0]` and `[1]`.

use super::hardware::{invalid, range};
use super::schema::Invalid;
use serde::{Deserialize, Serialize};

/// The tools the robot can carry at the arm's end (the operator says which is fitted: the
/// hardware cannot tell).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Tool {
    /// Camera only: survey.
    #[default]
    Camera,
    /// Milling cutter (roots, intruding connections).
    Cutter,
    /// Brush head (loose deposits).
    Brush,
    /// Grinding head (hard deposits, concrete, obstacles).
    Grinder,
}

impl Tool {
    pub const ALL: [Tool; 4] = [Tool::Camera, Tool::Cutter, Tool::Brush, Tool::Grinder];

    pub fn word(self) -> &'static str {
        match self {
            Tool::Camera => "camera",
            Tool::Cutter => "cutter",
            Tool::Brush => "brush",
            Tool::Grinder => "grinder",
        }
    }

    pub fn next(self) -> Tool {
        match self {
            Tool::Camera => Tool::Cutter,
            Tool::Cutter => Tool::Brush,
            Tool::Brush => Tool::Grinder,
            Tool::Grinder => Tool::Camera,
        }
    }

    /// The tool is spun by the end-effector motor (the gate's "cutter" device).
    pub fn spins(self) -> bool {
        !matches!(self, Tool::Camera)
    }
}

/// Where the arm points at J2 = 0. SCR's J2 "lifts" the arm 0..40° and the robot works in
/// pipes of 280..780 mm: the arm lies forward along the roll axis at J2 = 0 and lifts away
/// from it (docs/arm.md). `radial` is the reading with J2 = 0 pointing out from the axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum J2Zero {
    #[default]
    AlongAxis,
    Radial,
}

/// The 3-DoF arm of SCR Figure 8 (D-H, equation 13): J1 rolls about the robot's long axis,
/// J2 and J3 pitch, driven by the linear actuators of `hardware.arm_pitch`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmConfig {
    /// Where J2 = 0 points the arm: `along_axis` (default) or `radial`.
    pub j2_zero: J2Zero,
    /// D-H offset d1 along the roll axis from the base to J2 (SCR: 0 mm).
    pub l1_mm: f64,
    /// J2 → J3 link (SCR: 358 mm).
    pub l2_mm: f64,
    /// J3 → tool point (SCR: 147 mm).
    pub l3_mm: f64,
    /// Height of the roll axis above the pipe invert (the robot stands on the invert).
    pub base_above_invert_mm: f64,
    /// Sideways offset of the roll axis from the pipe's vertical centre line, + = right
    /// looking along the robot's forward direction.
    pub base_right_mm: f64,
    /// How far the arm base is ahead of the camera whose chainage the estimate gives.
    pub base_ahead_of_camera_mm: f64,
    /// Every point of the arm (elbow, tool) stays at least this far inside the pipe wall,
    /// for each target and along the path to it.
    pub wall_margin_mm: f64,
    /// A move's joint-space path is checked at least every this many degrees of any joint.
    pub path_step_deg: f64,
    /// A joint counts as at its set-point within this many degrees (the devices' report).
    pub pose_tolerance_deg: f64,
}

impl Default for ArmConfig {
    fn default() -> Self {
        ArmConfig {
            j2_zero: J2Zero::AlongAxis,
            l1_mm: 0.0,
            l2_mm: 358.0,
            l3_mm: 147.0,
            // The axis of SCR's largest pipe (780 mm); measure it on the robot.
            base_above_invert_mm: 390.0,
            base_right_mm: 0.0,
            base_ahead_of_camera_mm: 0.0,
            wall_margin_mm: 25.0,
            path_step_deg: 1.0,
            pose_tolerance_deg: 1.0,
        }
    }
}

impl ArmConfig {
    pub fn validate(&self) -> Vec<Invalid> {
        let mut e = Vec::new();
        range("arm.l1_mm", self.l1_mm, 0.0, 2000.0, &mut e);
        range("arm.l2_mm", self.l2_mm, 1.0, 2000.0, &mut e);
        range("arm.l3_mm", self.l3_mm, 1.0, 2000.0, &mut e);
        range(
            "arm.base_above_invert_mm",
            self.base_above_invert_mm,
            0.0,
            5000.0,
            &mut e,
        );
        range(
            "arm.base_right_mm",
            self.base_right_mm,
            -2500.0,
            2500.0,
            &mut e,
        );
        range(
            "arm.base_ahead_of_camera_mm",
            self.base_ahead_of_camera_mm,
            -5000.0,
            5000.0,
            &mut e,
        );
        range(
            "arm.wall_margin_mm",
            self.wall_margin_mm,
            0.0,
            500.0,
            &mut e,
        );
        range("arm.path_step_deg", self.path_step_deg, 0.01, 10.0, &mut e);
        range(
            "arm.pose_tolerance_deg",
            self.pose_tolerance_deg,
            0.01,
            10.0,
            &mut e,
        );
        e
    }
}

/// One row of the table of what the crew cleans with what.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CleaningTargetConfig {
    /// A defect class as the detector writes it (`roots`, `attached_deposit`, …).
    pub class: String,
    /// The tool that treats it.
    pub tool: Tool,
    /// Raise the pressing mechanism against the wall before the tool runs.
    pub press: bool,
}

/// The cleaning workflow: how the robot drives to a defect and where the arm works. The
/// standoff (how far short of the defect the robot stops) is not a key: it is where the arm
/// reaches both the approach pose and the target in this pipe (`crate::hw::cleaning`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CleaningConfig {
    /// Ground speed of "go to work area" far from the work position.
    pub travel_speed_m_s: f64,
    /// …and within `slow_within_m` of it.
    pub approach_speed_m_s: f64,
    pub slow_within_m: f64,
    /// The robot counts as at the work position within this distance of it (estimate).
    pub stop_tolerance_m: f64,
    /// The approach pose is this much nearer the pipe axis than the target.
    pub approach_back_mm: f64,
    /// The end-effector motor's speed while the tool works.
    pub tool_speed_rpm: f64,
    pub targets: Vec<CleaningTargetConfig>,
}

fn target(class: &str, tool: Tool, press: bool) -> CleaningTargetConfig {
    CleaningTargetConfig {
        class: class.into(),
        tool,
        press,
    }
}

impl Default for CleaningConfig {
    fn default() -> Self {
        CleaningConfig {
            travel_speed_m_s: 0.2,
            approach_speed_m_s: 0.05,
            slow_within_m: 1.0,
            stop_tolerance_m: 0.05,
            approach_back_mm: 60.0,
            tool_speed_rpm: 2400.0,
            targets: vec![
                target("roots", Tool::Cutter, true),
                target("intruding_connection", Tool::Cutter, true),
                target("attached_deposit", Tool::Grinder, true),
                target("obstacle", Tool::Grinder, true),
                target("settled_deposit", Tool::Brush, false),
            ],
        }
    }
}

impl CleaningConfig {
    /// The row for a defect class, if the crew cleans it at all.
    pub fn target_for(&self, class: &str) -> Option<&CleaningTargetConfig> {
        self.targets.iter().find(|t| t.class == class)
    }

    pub fn validate(&self) -> Vec<Invalid> {
        let mut e = Vec::new();
        range(
            "cleaning.travel_speed_m_s",
            self.travel_speed_m_s,
            0.01,
            2.0,
            &mut e,
        );
        range(
            "cleaning.approach_speed_m_s",
            self.approach_speed_m_s,
            0.005,
            self.travel_speed_m_s.max(0.005),
            &mut e,
        );
        range(
            "cleaning.slow_within_m",
            self.slow_within_m,
            0.0,
            50.0,
            &mut e,
        );
        range(
            "cleaning.stop_tolerance_m",
            self.stop_tolerance_m,
            0.001,
            1.0,
            &mut e,
        );
        range(
            "cleaning.approach_back_mm",
            self.approach_back_mm,
            0.0,
            1000.0,
            &mut e,
        );
        range(
            "cleaning.tool_speed_rpm",
            self.tool_speed_rpm,
            1.0,
            65_535.0,
            &mut e,
        );
        for (i, t) in self.targets.iter().enumerate() {
            let k = format!("cleaning.targets[{i}]");
            if !super::DEFECT_CLASSES.iter().any(|(c, _)| *c == t.class) {
                let known: Vec<&str> = super::DEFECT_CLASSES.iter().map(|(c, _)| *c).collect();
                e.push(invalid(
                    format!("{k}.class"),
                    format!(
                        "{k}.class {:?} is not a defect class (known: {})",
                        t.class,
                        known.join(", ")
                    ),
                ));
            }
            if self.targets[..i].iter().any(|o| o.class == t.class) {
                e.push(invalid(
                    format!("{k}.class"),
                    format!("{k}.class {:?} appears twice", t.class),
                ));
            }
            if !t.tool.spins() {
                e.push(invalid(
                    format!("{k}.tool"),
                    format!("{k}.tool: the camera cleans nothing; name cutter, grinder or brush"),
                ));
            }
        }
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid() {
        assert!(ArmConfig::default().validate().is_empty());
        assert!(CleaningConfig::default().validate().is_empty());
    }

    #[test]
    fn an_unknown_class_in_the_table_is_named() {
        let mut c = CleaningConfig::default();
        c.targets.push(target("rootz", Tool::Cutter, true));
        let e = c.validate();
        assert_eq!(e.len(), 1, "{e:?}");
        assert_eq!(e[0].key, "cleaning.targets[5].class");
        assert!(e[0].message.contains("\"rootz\""), "{}", e[0].message);
    }
}
