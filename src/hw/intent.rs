//! What the operator asks for, as typed intents, and the robot's rules for turning each into
//! safety-gate commands ([`commands_for`]): relative jogs made absolute from the latest state
//! and checked by the arm's limits and wall clearance, ground speed to wheel speed, the fitted
//! tool checked against the profile's cleaning table. The cleaning workflow's steps are
//! planned in [`crate::hw::cleaning`] and pass through here as ready commands. The console only sends intents and
//! draws state; the gate then decides limits and interlocks.

use super::arm::{pose_commands, Arm};
use super::gate::OperatorCommand;
use super::robot::RobotState;
use crate::profile::hardware::HardwareConfig;
use crate::profile::Profile;
use nalgebra::Vector3;

pub use crate::profile::arm::Tool;

/// Which way a manual arm jog moves: one joint (0 = J1 roll, 1 = J2, 2 = J3) by degrees, or
/// the tool along one axis of the arm's base frame (0 = x0 towards 12 o'clock, 1 = y0
/// towards 3 o'clock, 2 = z0 forward along the pipe) by millimetres.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JogAxis {
    Joint(usize),
    Cartesian(usize),
}

impl JogAxis {
    /// Every axis a console cycles through: the three joints, then x, y, z.
    pub const ALL: [JogAxis; 6] = [
        JogAxis::Joint(0),
        JogAxis::Joint(1),
        JogAxis::Joint(2),
        JogAxis::Cartesian(0),
        JogAxis::Cartesian(1),
        JogAxis::Cartesian(2),
    ];

    /// The step one key press jogs: 2° for a joint, 10 mm for a Cartesian axis.
    pub fn step(self) -> f64 {
        match self {
            JogAxis::Joint(_) => 2.0,
            JogAxis::Cartesian(_) => 10.0,
        }
    }

    pub fn unit(self) -> &'static str {
        match self {
            JogAxis::Joint(_) => "°",
            JogAxis::Cartesian(_) => " mm",
        }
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
    /// Jog the arm by one step (degrees for a joint, mm for a Cartesian axis), checked
    /// against the limits and the wall of the pipe at `chainage_m` before the gate.
    ArmJog {
        axis: JogAxis,
        delta: f64,
        chainage_m: f64,
    },
    /// Tilt the camera gimbal by an angle (positive = up).
    GimbalTilt {
        delta_deg: f64,
    },
    SelectTool(Tool),
    /// Arm the cutter (confirmed on the console first).
    ArmCutter,
    DisarmCutter,
    /// Gate commands the cleaning workflow ([`crate::hw::cleaning`]) planned for a step
    /// (already checked against its preconditions and the arm's clearance), with its words.
    Cleaning {
        words: String,
        commands: Vec<OperatorCommand>,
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
            OperatorIntent::ArmJog { axis, delta, .. } => {
                let name = match axis {
                    JogAxis::Joint(j) => arm_joints
                        .get(*j)
                        .cloned()
                        .unwrap_or_else(|| format!("arm joint #{j}")),
                    JogAxis::Cartesian(i) => format!("tool {}", ["x", "y", "z"][*i % 3]),
                };
                format!("{name} {delta:+.1}{}", axis.unit())
            }
            OperatorIntent::GimbalTilt { delta_deg } => format!("gimbal {delta_deg:+.1}°"),
            OperatorIntent::SelectTool(t) => format!("tool: {}", t.word()),
            OperatorIntent::ArmCutter => "cutter ARMED".into(),
            OperatorIntent::DisarmCutter => "cutter disarmed".into(),
            OperatorIntent::Cleaning { words, .. } => format!("cleaning: {words}"),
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

/// What the rules need besides the intent and the robot's state: the profile (hardware,
/// arm, cleaning table) and the tool the operator says is fitted (the hardware cannot tell).
#[derive(Debug, Clone, Copy)]
pub struct IntentContext<'a> {
    pub profile: &'a Profile,
    pub tool: Tool,
}

/// The gate commands an intent stands for, given the latest state (jogs are relative).
/// `Err` is a refusal in crew words, before anything reaches the gate.
pub fn commands_for(
    intent: &OperatorIntent,
    s: &RobotState,
    ctx: &IntentContext,
) -> Result<Vec<OperatorCommand>, String> {
    let hw = &ctx.profile.hardware;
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
        OperatorIntent::ArmJog {
            axis,
            delta,
            chainage_m,
        } => jog_commands(ctx.profile, s, *axis, *delta, *chainage_m)?,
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
            arming_allowed(ctx)?;
            vec![OperatorCommand::ArmCutter]
        }
        OperatorIntent::DisarmCutter => vec![OperatorCommand::DisarmCutter],
        OperatorIntent::Cleaning { commands, .. } => commands.clone(),
    })
}

/// The end-effector motor may be armed for a tool the profile's cleaning table uses.
fn arming_allowed(ctx: &IntentContext) -> Result<(), String> {
    if !ctx.tool.spins() {
        return Err("the camera is fitted: select the tool on the arm first".into());
    }
    let table = &ctx.profile.cleaning.targets;
    if !table.iter().any(|t| t.tool == ctx.tool) {
        return Err(format!(
            "the {} cleans nothing in the cleaning table ([[cleaning.targets]]): not armed",
            ctx.tool.word()
        ));
    }
    Ok(())
}

/// A manual jog from the reported pose, through the arm's limit and wall-clearance checks
/// (a joint outside its limits may jog back towards them); only the joints that move.
fn jog_commands(
    profile: &Profile,
    s: &RobotState,
    axis: JogAxis,
    delta: f64,
    chainage_m: f64,
) -> Result<Vec<OperatorCommand>, String> {
    let arm = Arm::at(profile, chainage_m).map_err(|e| e.to_string())?;
    let from = arm.pose_of(s).map_err(|e| e.to_string())?;
    let q = match axis {
        JogAxis::Joint(j) => arm.jog_joint(&from, j, delta),
        JogAxis::Cartesian(i) => {
            let mut step = Vector3::zeros();
            step[i.min(2)] = delta;
            arm.jog_cartesian(&from, step)
        }
    }
    .map_err(|e| e.to_string())?;
    Ok(pose_commands(&q)
        .into_iter()
        .zip(q.iter().zip(&from))
        .filter(|(_, (a, b))| (*a - *b).abs() > 1e-9)
        .map(|(c, _)| c)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hw::devices::{ActuatorState, RollState};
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

    /// The demo's arm parked, as the devices report it.
    fn parked(p: &Profile) -> RobotState {
        let arm = Arm::at(p, 1.0).unwrap();
        RobotState {
            roll: DeviceReading {
                state: Some(RollState {
                    angle_deg: arm.park_deg[0],
                    ..RollState::default()
                }),
                ..DeviceReading::default()
            },
            joint_angles_deg: vec![Some(arm.park_deg[1]), Some(arm.park_deg[2])],
            ..RobotState::default()
        }
    }

    fn ctx(p: &Profile, tool: Tool) -> IntentContext<'_> {
        IntentContext { profile: p, tool }
    }

    #[test]
    fn press_jogs_are_made_absolute_from_the_state_and_kept_in_range() {
        let p = Profile::demo();
        let hw = &p.hardware;
        let s = state_with_press(398.0);
        let c = commands_for(
            &OperatorIntent::Press { delta_mm: 5.0 },
            &s,
            &ctx(&p, Tool::Camera),
        );
        assert_eq!(
            c,
            Ok(vec![OperatorCommand::Press {
                stroke_mm: hw.press.max_stroke_mm
            }])
        );
        let jog = OperatorIntent::ArmJog {
            axis: JogAxis::Joint(2),
            delta: 2.0,
            chainage_m: 1.0,
        };
        let no_reading = commands_for(&jog, &s, &ctx(&p, Tool::Camera));
        assert!(no_reading.unwrap_err().contains("no reading yet"));
    }

    #[test]
    fn arm_jogs_move_only_their_joint_and_are_refused_past_a_limit_or_the_wall() {
        let p = Profile::demo();
        let s = parked(&p);
        let jog = |axis, delta| {
            commands_for(
                &OperatorIntent::ArmJog {
                    axis,
                    delta,
                    chainage_m: 1.0,
                },
                &s,
                &ctx(&p, Tool::Camera),
            )
        };
        let park = Arm::at(&p, 1.0).unwrap().park_deg;
        assert_eq!(
            jog(JogAxis::Joint(1), 2.0),
            Ok(vec![OperatorCommand::Joint {
                joint: 0,
                angle_deg: park[1] + 2.0
            }])
        );
        let e = jog(JogAxis::Joint(1), -park[1] - 5.0).unwrap_err();
        assert!(e.contains("outside its 0..40°"), "{e}");
        // A straight reach up from park runs into the crown of the 450 mm pipe.
        let e = jog(JogAxis::Cartesian(0), 400.0).unwrap_err();
        assert!(e.contains("wall") || e.contains("reach"), "{e}");
        let c = jog(JogAxis::Cartesian(0), 10.0).expect("a small step up is clear");
        assert!(!c.is_empty());
    }

    #[test]
    fn the_motor_is_armed_for_a_tool_in_the_cleaning_table_only() {
        let mut p = Profile::demo();
        let s = state_with_press(0.0);
        let arm = |p: &Profile, t| commands_for(&OperatorIntent::ArmCutter, &s, &ctx(p, t));
        assert!(arm(&p, Tool::Camera)
            .unwrap_err()
            .contains("camera is fitted"));
        assert_eq!(arm(&p, Tool::Cutter), Ok(vec![OperatorCommand::ArmCutter]));
        // The default table brushes settled deposits: the brush is armed.
        assert_eq!(arm(&p, Tool::Brush), Ok(vec![OperatorCommand::ArmCutter]));
        p.cleaning.targets.retain(|t| t.tool != Tool::Brush);
        let e = arm(&p, Tool::Brush).unwrap_err();
        assert!(e.contains("the brush cleans nothing"), "{e}");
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
