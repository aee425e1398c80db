//! What the operator asks for, as typed intents, and the robot's rules for turning each into
//! safety-gate commands ([`commands_for`]): relative jogs made absolute from the latest state,
//! ground speed to wheel speed, the fitted tool checked. The console only sends intents and
//! draws state; the gate then decides limits and interlocks.

use super::gate::OperatorCommand;
use super::robot::RobotState;
use crate::profile::hardware::HardwareConfig;

pub use crate::profile::arm::Tool;

/// A step of the cleaning workflow at a targeted defect, in the order a crew works.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CleaningStep {
    /// Drive to the defect's chainage and stop.
    Approach,
    /// Extend the pressing mechanism so the robot cannot move while cutting.
    Clamp,
    /// Roll and aim the arm at the defect's clock position.
    Align,
    /// Run the (armed) cutter.
    Cut,
    /// Stop the cutter, retract the arm and release the press.
    Release,
}

impl CleaningStep {
    pub const ALL: [CleaningStep; 5] = [
        CleaningStep::Approach,
        CleaningStep::Clamp,
        CleaningStep::Align,
        CleaningStep::Cut,
        CleaningStep::Release,
    ];
    pub fn word(self) -> &'static str {
        match self {
            CleaningStep::Approach => "approach",
            CleaningStep::Clamp => "clamp",
            CleaningStep::Align => "align",
            CleaningStep::Cut => "cut",
            CleaningStep::Release => "release",
        }
    }
    pub fn index(self) -> usize {
        CleaningStep::ALL
            .iter()
            .position(|s| *s == self)
            .unwrap_or(0)
    }
}

/// One operator request to the robot.
#[derive(Debug, Clone, PartialEq)]
pub enum OperatorIntent {
    /// Cut all motion now and latch (the gate's e-stop).
    EStop,
    /// Release the e-stop latch (confirmed on the console first).
    ReleaseEStop,
    /// Drive at this ground speed (negative = back upstream).
    Drive {
        speed_m_s: f64,
    },
    /// Stop the drives (not a latch: driving may resume).
    StopMotion,
    /// Move the pressing mechanism by this much stroke (positive = extend against the wall).
    Press {
        delta_mm: f64,
    },
    /// Jog one arm joint by an angle.
    ArmJog {
        joint: usize,
        delta_deg: f64,
    },
    /// Tilt the camera gimbal by an angle (positive = up).
    GimbalTilt {
        delta_deg: f64,
    },
    SelectTool(Tool),
    /// Arm the cutter (confirmed on the console first).
    ArmCutter,
    DisarmCutter,
    /// Carry out one step of the cleaning workflow at a defect's chainage and clock.
    Cleaning {
        step: CleaningStep,
        chainage_m: f64,
        clock: Option<f64>,
    },
}

impl OperatorIntent {
    /// Short words for the events panel and the survey log's `operator` records; an arm
    /// joint by its name in `arm_joints` (the device names, [`HardwareConfig::arm_joint_name`]).
    pub fn describe(&self, arm_joints: &[String]) -> String {
        match self {
            OperatorIntent::EStop => "E-STOP pressed".into(),
            OperatorIntent::ReleaseEStop => "e-stop released".into(),
            OperatorIntent::Drive { speed_m_s } => format!("drive {speed_m_s:+.2} m/s"),
            OperatorIntent::StopMotion => "stop".into(),
            OperatorIntent::Press { delta_mm } => format!("press {delta_mm:+.0} mm"),
            OperatorIntent::ArmJog { joint, delta_deg } => {
                let name = arm_joints
                    .get(*joint)
                    .cloned()
                    .unwrap_or_else(|| format!("arm joint #{joint}"));
                format!("{name} {delta_deg:+.1}°")
            }
            OperatorIntent::GimbalTilt { delta_deg } => format!("gimbal {delta_deg:+.1}°"),
            OperatorIntent::SelectTool(t) => format!("tool: {}", t.word()),
            OperatorIntent::ArmCutter => "cutter ARMED".into(),
            OperatorIntent::DisarmCutter => "cutter disarmed".into(),
            OperatorIntent::Cleaning {
                step, chainage_m, ..
            } => format!("cleaning: {} at {chainage_m:.2} m", step.word()),
        }
    }
}

/// Ground speed to wheel speed for the profile's wheels.
pub fn wheel_rpm(speed_m_s: f64, hw: &HardwareConfig) -> f64 {
    let d_m = hw
        .hubs
        .first()
        .map_or(0.165, |h| h.wheel_diameter_mm / 1000.0);
    speed_m_s / (std::f64::consts::PI * d_m.max(1e-3)) * 60.0
}

/// Roll angle for a clock position (12 o'clock = 0°, clockwise looking downstream), in
/// −180..180 so the roll takes the short way.
pub fn roll_for_clock_deg(clock: f64) -> f64 {
    let a = (clock % 12.0) * 30.0;
    if a > 180.0 {
        a - 360.0
    } else {
        a
    }
}

/// The gate commands an intent stands for, given the latest state (jogs are relative) and
/// the tool the operator says is fitted (the hardware cannot tell). `Err` is a refusal in
/// crew words, before anything reaches the gate.
pub fn commands_for(
    intent: &OperatorIntent,
    s: &RobotState,
    hw: &HardwareConfig,
    tool: Tool,
) -> Result<Vec<OperatorCommand>, String> {
    let press_now = s.press.state.as_ref().map_or(0.0, |p| p.stroke_mm);
    Ok(match intent {
        OperatorIntent::EStop => vec![OperatorCommand::EStop],
        OperatorIntent::ReleaseEStop => vec![OperatorCommand::ClearEStop],
        OperatorIntent::StopMotion => vec![OperatorCommand::Stop],
        OperatorIntent::Drive { speed_m_s } => {
            let rpm = wheel_rpm(*speed_m_s, hw);
            vec![OperatorCommand::Drive {
                left_rpm: rpm,
                right_rpm: rpm,
            }]
        }
        OperatorIntent::Press { delta_mm } => vec![OperatorCommand::Press {
            stroke_mm: (press_now + delta_mm).clamp(hw.press.min_stroke_mm, hw.press.max_stroke_mm),
        }],
        OperatorIntent::ArmJog { joint, delta_deg } => {
            let now = s
                .joint_angles_deg
                .get(*joint)
                .copied()
                .flatten()
                .ok_or_else(|| format!("{} has no reading yet", hw.arm_joint_name(*joint)))?;
            vec![OperatorCommand::Joint {
                joint: *joint,
                angle_deg: now + delta_deg,
            }]
        }
        OperatorIntent::GimbalTilt { delta_deg } => {
            let now = s.gimbal.state.as_ref().map_or(0.0, |g| g.tilt_deg);
            vec![OperatorCommand::Gimbal {
                tilt_deg: (now + delta_deg).clamp(hw.gimbal.min_tilt_deg, hw.gimbal.max_tilt_deg),
            }]
        }
        OperatorIntent::SelectTool(_) => {
            if s.cutter_armed {
                return Err("disarm the cutter before changing tools".into());
            }
            Vec::new()
        }
        OperatorIntent::ArmCutter => {
            if tool != Tool::Cutter {
                return Err("select the cutter tool first".into());
            }
            vec![OperatorCommand::ArmCutter]
        }
        OperatorIntent::DisarmCutter => vec![OperatorCommand::DisarmCutter],
        OperatorIntent::Cleaning { step, clock, .. } => match step {
            CleaningStep::Approach => vec![OperatorCommand::Stop],
            CleaningStep::Clamp => vec![OperatorCommand::Press {
                stroke_mm: (hw.press.engaged_stroke_mm + 20.0).min(hw.press.max_stroke_mm),
            }],
            CleaningStep::Align => vec![OperatorCommand::Roll {
                angle_deg: roll_for_clock_deg(clock.unwrap_or(12.0)),
                speed_dps: None,
            }],
            CleaningStep::Cut => vec![OperatorCommand::Cutter {
                speed_rpm: hw.cutter.max_speed_rpm * 0.8,
            }],
            CleaningStep::Release => vec![
                OperatorCommand::Cutter { speed_rpm: 0.0 },
                OperatorCommand::Press {
                    stroke_mm: hw.press.min_stroke_mm,
                },
            ],
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hw::devices::ActuatorState;
    use crate::hw::robot::DeviceReading;

    fn state_with_press(stroke_mm: f64) -> RobotState {
        RobotState {
            press: DeviceReading {
                state: Some(ActuatorState {
                    stroke_mm,
                    ..ActuatorState::default()
                }),
                ..DeviceReading::default()
            },
            joint_angles_deg: vec![Some(10.0), None],
            ..RobotState::default()
        }
    }

    #[test]
    fn jogs_are_made_absolute_from_the_state_and_kept_in_range() {
        let hw = HardwareConfig::default();
        let s = state_with_press(398.0);
        let c = commands_for(
            &OperatorIntent::Press { delta_mm: 5.0 },
            &s,
            &hw,
            Tool::Camera,
        );
        assert_eq!(
            c,
            Ok(vec![OperatorCommand::Press {
                stroke_mm: hw.press.max_stroke_mm
            }])
        );
        let c = commands_for(
            &OperatorIntent::ArmJog {
                joint: 0,
                delta_deg: 2.0,
            },
            &s,
            &hw,
            Tool::Camera,
        );
        assert_eq!(
            c,
            Ok(vec![OperatorCommand::Joint {
                joint: 0,
                angle_deg: 12.0
            }])
        );
        let no_reading = commands_for(
            &OperatorIntent::ArmJog {
                joint: 1,
                delta_deg: 2.0,
            },
            &s,
            &hw,
            Tool::Camera,
        );
        assert!(no_reading.unwrap_err().contains("no reading yet"));
    }

    #[test]
    fn the_cutter_is_armed_only_with_the_cutter_fitted() {
        let hw = HardwareConfig::default();
        let s = state_with_press(0.0);
        let refused = commands_for(&OperatorIntent::ArmCutter, &s, &hw, Tool::Brush);
        assert_eq!(refused, Err("select the cutter tool first".into()));
        let ok = commands_for(&OperatorIntent::ArmCutter, &s, &hw, Tool::Cutter);
        assert_eq!(ok, Ok(vec![OperatorCommand::ArmCutter]));
    }

    #[test]
    fn ground_speed_and_clock_positions_convert_as_the_robot_needs() {
        let hw = HardwareConfig::default();
        let rpm = wheel_rpm(0.3, &hw);
        let d = hw.hubs[0].wheel_diameter_mm / 1000.0;
        assert!((rpm * std::f64::consts::PI * d / 60.0 - 0.3).abs() < 1e-12);
        assert_eq!(roll_for_clock_deg(3.0), 90.0);
        assert_eq!(roll_for_clock_deg(9.0), -90.0);
    }
}
