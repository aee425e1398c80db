//! The console's link to the hardware layer ([`crate::hw`]): operator intents become
//! [`OperatorCommand`]s through the robot's safety gate, the robot's watched
//! [`RobotState`] becomes the [`RobotView`] the drives panel draws, and the UI loop's
//! heartbeat keeps the gate's operator watchdog fed (a frozen console halts the robot).
//! It never opens a bus; the [`Robot`] handle does.

use super::app::AppEvent;
use super::intent::{IntentSink, OperatorIntent};
use super::view::{ActuatorView, CutterState, DeviceView, LinkHealth, RobotView, Tool};
use crate::hw::intent::IntentContext;
pub use crate::hw::intent::{roll_for_clock_deg, wheel_rpm};
use crate::hw::{self, OperatorCommand, Robot, RobotState, Verdict};
use crate::profile::hardware::HardwareConfig;
use crate::profile::Profile;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The tool on the arm: the hardware cannot tell, so the console keeps it and shares it
/// with the state forwarder.
pub type ToolCell = Arc<Mutex<Tool>>;

fn tool_of(t: &ToolCell) -> Tool {
    // A poisoned lock holds a plain enum; use it.
    *t.lock().unwrap_or_else(|p| p.into_inner())
}

fn ground_speed_m_s(rpm: f64, hw: &HardwareConfig) -> f64 {
    let d_m = hw
        .hubs
        .first()
        .map_or(0.165, |h| h.wheel_diameter_mm / 1000.0);
    rpm * std::f64::consts::PI * d_m / 60.0
}

/// The safety gate of a running [`Robot`], as the console's intent sink.
pub struct HwGate {
    pub robot: Arc<Robot>,
    /// The profile the robot works by (hardware, arm, cleaning table).
    pub profile: Arc<Profile>,
    pub tool: ToolCell,
}

impl HwGate {
    pub fn new(robot: Arc<Robot>, profile: Arc<Profile>) -> HwGate {
        HwGate {
            robot,
            profile,
            tool: Arc::new(Mutex::new(Tool::Camera)),
        }
    }

    /// The commands an intent stands for, given the latest state (the rules are the
    /// hardware layer's: [`crate::hw::intent::commands_for`]).
    pub fn commands(
        &self,
        intent: &OperatorIntent,
        s: &RobotState,
    ) -> Result<Vec<OperatorCommand>, String> {
        let ctx = IntentContext {
            profile: &self.profile,
            tool: tool_of(&self.tool),
        };
        crate::hw::intent::commands_for(intent, s, &ctx)
    }
}

impl IntentSink for HwGate {
    fn send(&mut self, intent: OperatorIntent) -> Result<(), String> {
        let state = self.robot.state().borrow().clone();
        let cmds = self.commands(&intent, &state)?;
        for c in cmds {
            if let Verdict::Refused(why) = self.robot.send(c) {
                return Err(why);
            }
        }
        if let OperatorIntent::SelectTool(t) = intent {
            *self.tool.lock().unwrap_or_else(|p| p.into_inner()) = t;
        }
        Ok(())
    }

    fn heartbeat(&mut self) {
        let _ = self.robot.send(OperatorCommand::Heartbeat);
    }
}

fn link(l: hw::LinkHealth) -> LinkHealth {
    match l {
        hw::LinkHealth::Ok => LinkHealth::Ok,
        hw::LinkHealth::Lost => LinkHealth::Lost,
        hw::LinkHealth::Unknown => LinkHealth::Degraded,
    }
}

fn device<S>(
    r: &hw::DeviceReading<S>,
    bus: String,
    faults: impl Fn(&S) -> Vec<String>,
    all: &[String],
) -> DeviceView {
    let mut f: Vec<String> = r.state.as_ref().map(&faults).unwrap_or_default();
    let prefix = format!("{}: ", r.name);
    for line in all {
        if let Some(rest) = line.strip_prefix(&prefix) {
            if !f.iter().any(|x| x == rest) {
                f.push(rest.to_string());
            }
        }
    }
    if r.link == hw::LinkHealth::Lost {
        if let Some(e) = &r.last_error {
            f.push(e.clone());
        }
    }
    DeviceView {
        name: r.name.clone(),
        bus,
        link: link(r.link),
        faults: f,
    }
}

/// What the drives panel shows of a robot state.
pub fn robot_view(s: &RobotState, hw: &HardwareConfig, tool: Tool) -> RobotView {
    let names =
        |v: &[hw::devices::NamedFault]| v.iter().map(|f| f.name.clone()).collect::<Vec<_>>();
    let mean = |side: fn(&hw::devices::HubState) -> f64| {
        let v: Vec<f64> = s
            .hubs
            .iter()
            .filter_map(|h| h.state.as_ref().map(side))
            .collect();
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let left = mean(|h| h.left.speed_rpm);
    let right = mean(|h| h.right.speed_rpm);
    let act = |r: &hw::DeviceReading<hw::devices::ActuatorState>, max: f64| ActuatorView {
        name: r.name.clone(),
        stroke_mm: r.state.as_ref().map_or(0.0, |a| a.stroke_mm),
        max_stroke_mm: max,
        current_a: r.state.as_ref().map_or(0.0, |a| a.current_a),
    };
    let mut actuators = vec![act(&s.press, hw.press.max_stroke_mm)];
    for (i, a) in s.arm.iter().enumerate() {
        let max = hw
            .arm_pitch
            .get(i)
            .map_or(100.0, |j| j.actuator.max_stroke_mm);
        actuators.push(act(a, max));
    }
    let arm_joints_deg = s
        .joint_angles_deg
        .iter()
        .enumerate()
        .map(|(i, a)| (hw.arm_joint_name(i), a.unwrap_or(0.0)))
        .collect();
    let cutter_running = s
        .cutter
        .state
        .as_ref()
        .is_some_and(|c| c.enabled && c.speed_rpm > 0.0);
    let cutter = if cutter_running {
        CutterState::Running
    } else if s.cutter_armed {
        CutterState::Armed
    } else {
        CutterState::Safe
    };
    let rs485 = |bus: &str, slave: u8| format!("{bus} #{slave}");
    let mut devices: Vec<DeviceView> = s
        .hubs
        .iter()
        .zip(&hw.hubs)
        .map(|(r, c)| {
            device(
                r,
                rs485(&c.bus, c.slave),
                |h| {
                    let mut v = names(&h.left.faults);
                    v.extend(names(&h.right.faults));
                    v
                },
                &s.faults,
            )
        })
        .collect();
    devices.push(device(
        &s.press,
        rs485(&hw.press.bus, hw.press.slave),
        |a| names(&a.faults),
        &s.faults,
    ));
    for (r, c) in s.arm.iter().zip(&hw.arm_pitch) {
        devices.push(device(
            r,
            rs485(&c.actuator.bus, c.actuator.slave),
            |a| names(&a.faults),
            &s.faults,
        ));
    }
    devices.push(device(
        &s.gimbal,
        rs485(&hw.gimbal.bus, hw.gimbal.slave),
        |g| names(&g.faults),
        &s.faults,
    ));
    devices.push(device(
        &s.cutter,
        rs485(&hw.cutter.bus, hw.cutter.slave),
        |c| names(&c.faults),
        &s.faults,
    ));
    devices.push(device(
        &s.roll,
        format!("{} 0x{:x}", hw.roll.bus, hw.roll.motor_id),
        |r| names(&r.faults),
        &s.faults,
    ));
    RobotView {
        left_wheel_rpm: left,
        right_wheel_rpm: right,
        speed_m_s: ground_speed_m_s((left + right) / 2.0, hw),
        actuators,
        arm_joints_deg,
        roll_angle_deg: s.roll.state.as_ref().map_or(0.0, |r| r.angle_deg),
        roll_temperature_c: s.roll.state.as_ref().map_or(0.0, |r| r.temperature_c),
        roll_current_a: s.roll.state.as_ref().map_or(0.0, |r| r.current_a),
        cutter,
        cutter_speed_rpm: s.cutter.state.as_ref().map_or(0.0, |c| c.speed_rpm),
        gimbal_tilt_deg: s.gimbal.state.as_ref().map_or(0.0, |g| g.tilt_deg),
        tool,
        estop_engaged: s.estop.is_some(),
        devices,
    }
}

/// Forward the robot's state to the console, at most 10 times a second, until `stop`: the
/// drives view, and the full state for the cleaning workflow.
pub fn spawn_state_forwarder(
    robot: Arc<Robot>,
    hw: HardwareConfig,
    tool: ToolCell,
    tx: Sender<AppEvent>,
    stop: Arc<AtomicBool>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("tui-robot-state".into())
        .spawn(move || {
            let mut rx = robot.state();
            while !stop.load(Ordering::Relaxed) {
                if rx.has_changed().unwrap_or(false) {
                    let s = rx.borrow_and_update().clone();
                    let view = AppEvent::Robot(robot_view(&s, &hw, tool_of(&tool)));
                    if tx.send(view).is_err() || tx.send(AppEvent::RobotState(Arc::new(s))).is_err()
                    {
                        return;
                    }
                }
                std::thread::sleep(Duration::from_millis(100));
            }
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clock_positions_map_to_the_short_way_round() {
        assert_eq!(roll_for_clock_deg(12.0), 0.0);
        assert_eq!(roll_for_clock_deg(3.0), 90.0);
        assert_eq!(roll_for_clock_deg(9.0), -90.0);
        assert_eq!(roll_for_clock_deg(6.0), 180.0);
    }

    #[test]
    fn ground_speed_and_wheel_speed_round_trip() {
        let hw = HardwareConfig::default();
        let rpm = wheel_rpm(0.3, &hw);
        assert!((ground_speed_m_s(rpm, &hw) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn a_lost_device_and_its_faults_show_in_the_view() {
        let hw = HardwareConfig::default();
        let mut s = RobotState::default();
        s.roll.name = hw.roll.name.clone();
        s.roll.link = hw::LinkHealth::Lost;
        s.roll.last_error = Some("no answer after 3 tries".into());
        s.faults = vec![format!("{}: over temperature", hw.roll.name)];
        s.estop = Some("device lost".into());
        let v = robot_view(&s, &hw, Tool::Camera);
        let roll = v.devices.iter().find(|d| d.name == hw.roll.name).unwrap();
        assert_eq!(roll.link, LinkHealth::Lost);
        assert_eq!(
            roll.faults,
            vec!["over temperature", "no answer after 3 tries"]
        );
        assert!(v.estop_engaged);
    }
}
