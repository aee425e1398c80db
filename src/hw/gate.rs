//! The safety gate: every operator command passes through [`SafetyGate::check`], and only the
//! gate's output ([`DeviceCommand`]s from [`SafetyGate::tick`]) reaches the drivers. It holds
//! the profile's limits (wheel speed and acceleration, strokes, joint ranges, roll, gimbal,
//! cutter), the e-stop latch and the cutter's arming and interlocks. It is a plain value with
//! time passed in (`now_s`): no bus, no clock, no task, so it is tested without hardware.

use serde::Serialize;

use super::arm::geometry::stroke_for_angle_mm;
use crate::profile::hardware::HardwareConfig;

/// What an operator (key, TUI, script) asks for.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "cmd", rename_all = "snake_case")]
pub enum OperatorCommand {
    /// Skid steer: wheel speeds of the left and right side, forward positive.
    Drive {
        left_rpm: f64,
        right_rpm: f64,
    },
    /// Bring the wheels to rest (ramped) and stop the cutter.
    Stop,
    Press {
        stroke_mm: f64,
    },
    /// Pitch joint `joint` (0 = DoF 2, 1 = DoF 3) to an angle.
    Joint {
        joint: usize,
        angle_deg: f64,
    },
    Roll {
        angle_deg: f64,
        speed_dps: Option<f64>,
    },
    Gimbal {
        tilt_deg: f64,
    },
    ArmCutter,
    DisarmCutter,
    Cutter {
        speed_rpm: f64,
    },
    EStop,
    /// Release the e-stop latch (refused while a device is lost or reports a fatal fault, and
    /// while a stop sent to a device has not been answered).
    ClearEStop,
    /// "The operator is still there": keeps the operator watchdog fed.
    Heartbeat,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Verdict {
    Accepted,
    Refused(String),
}

impl Verdict {
    pub fn is_accepted(&self) -> bool {
        matches!(self, Verdict::Accepted)
    }
}

/// A set-point the gate lets through to a driver. Values are within the profile's limits.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum DeviceCommand {
    /// All hub drivers: left and right side speeds, forward positive.
    Wheels {
        left_rpm: f64,
        right_rpm: f64,
    },
    Actuator {
        device: String,
        stroke_mm: f64,
        speed_mm_s: f64,
    },
    Roll {
        angle_deg: f64,
        speed_dps: f64,
    },
    Gimbal {
        tilt_deg: f64,
    },
    Cutter {
        enabled: bool,
        speed_rpm: f64,
    },
    /// After an e-stop is cleared: clear alarms and enable the drives again.
    EnableDrives,
}

/// What the gate needs to know of the robot (from the latest polled state).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GateInputs {
    /// Largest |wheel speed| measured.
    pub max_wheel_rpm: f64,
    pub press_stroke_mm: Option<f64>,
    /// Every device answers and none reports a fatal fault.
    pub all_devices_ok: bool,
    /// The devices lost or reporting a fatal fault, by name (what a refusal names).
    pub unhealthy_devices: Vec<String>,
    /// Each pitch joint's angle as its actuator reports it (a joint found outside its
    /// limits may be moved back towards them).
    pub joint_angles_deg: Vec<Option<f64>>,
}

/// The stops the robot sent and has not had answered, as it last told the gate (see
/// [`SafetyGate::stops_unanswered`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UnansweredStops {
    /// An e-stop's stop frames are still going out: their answers are not all in yet.
    pub in_flight: bool,
    /// Devices whose stop got no answer; the control loop re-sends it until they answer.
    pub devices: Vec<String>,
}

#[derive(Debug, Clone)]
pub struct SafetyGate {
    hw: HardwareConfig,
    estop: Option<String>,
    cutter_armed: bool,
    cutter_rpm: f64,
    wheel_target: (f64, f64),
    wheel_out: (f64, f64),
    last_tick_s: Option<f64>,
    pending: Vec<DeviceCommand>,
    inputs: GateInputs,
    unanswered_stops: UnansweredStops,
    notes: Vec<String>,
}

fn finite(name: &str, v: f64) -> Result<(), String> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(format!("{name} must be a number, found {v}"))
    }
}

fn within(name: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<(), String> {
    finite(name, v)?;
    if v < lo || v > hi {
        return Err(format!(
            "{name} {}{unit} is outside the profile's {}..{}{unit}",
            short(v),
            short(lo),
            short(hi)
        ));
    }
    Ok(())
}

/// A number as an operator reads it: at most two decimals, no trailing zeros.
fn short(v: f64) -> String {
    let s = format!("{v:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.into()
    }
}

impl SafetyGate {
    pub fn new(hw: &HardwareConfig) -> SafetyGate {
        SafetyGate {
            hw: hw.clone(),
            estop: None,
            cutter_armed: false,
            cutter_rpm: 0.0,
            wheel_target: (0.0, 0.0),
            wheel_out: (0.0, 0.0),
            last_tick_s: None,
            pending: Vec::new(),
            inputs: GateInputs::default(),
            unanswered_stops: UnansweredStops::default(),
            notes: Vec::new(),
        }
    }

    pub fn estopped(&self) -> Option<&str> {
        self.estop.as_deref()
    }

    pub fn cutter_armed(&self) -> bool {
        self.cutter_armed
    }

    pub fn cutter_running(&self) -> bool {
        self.cutter_rpm > 0.0
    }

    /// Wheels commanded to move (target or ramp not at rest) or cutter running.
    pub fn in_motion(&self) -> bool {
        self.wheel_target != (0.0, 0.0) || self.wheel_out != (0.0, 0.0) || self.cutter_running()
    }

    pub fn observe(&mut self, inputs: GateInputs) {
        self.inputs = inputs;
    }

    /// What the robot knows of its stops now, told just before a ClearEStop is checked (the
    /// stops go out and are answered between ticks, so the tick's `observe` would be late).
    pub fn stops_unanswered(&mut self, stops: UnansweredStops) {
        self.unanswered_stops = stops;
    }

    /// Explanations of what the gate did on its own (cutter interlock tripped …) since last call.
    pub fn take_notes(&mut self) -> Vec<String> {
        std::mem::take(&mut self.notes)
    }

    fn max_wheel_rpm(&self) -> f64 {
        self.hw
            .hubs
            .iter()
            .map(|h| h.max_speed_rpm)
            .fold(f64::INFINITY, f64::min)
    }

    fn max_accel(&self) -> f64 {
        self.hw
            .hubs
            .iter()
            .map(|h| h.max_accel_rpm_s)
            .fold(f64::INFINITY, f64::min)
    }

    fn press_engaged(&self) -> bool {
        self.inputs
            .press_stroke_mm
            .is_some_and(|s| s >= self.hw.press.engaged_stroke_mm)
    }

    fn robot_stopped(&self) -> bool {
        self.wheel_target == (0.0, 0.0)
            && self.wheel_out == (0.0, 0.0)
            && self.inputs.max_wheel_rpm.abs() < self.hw.cutter.stopped_below_rpm
    }

    /// Why the cutter may not run now, if it may not.
    fn cutter_blocked(&self) -> Option<String> {
        let c = &self.hw.cutter;
        if c.require_stopped && !self.robot_stopped() {
            return Some("the robot is moving (the cutter runs only at rest)".into());
        }
        if c.require_press_engaged && !self.press_engaged() {
            return Some(format!(
                "the pressing mechanism is not engaged (stroke {} < {} mm)",
                self.inputs
                    .press_stroke_mm
                    .map_or("unknown".to_string(), |s| format!("{s:.1}")),
                self.hw.press.engaged_stroke_mm
            ));
        }
        None
    }

    /// Decide on one operator command. Accepted set-points are emitted by the next `tick`.
    pub fn check(&mut self, cmd: &OperatorCommand) -> Verdict {
        match self.check_inner(cmd) {
            Ok(()) => Verdict::Accepted,
            Err(r) => Verdict::Refused(r),
        }
    }

    fn check_inner(&mut self, cmd: &OperatorCommand) -> Result<(), String> {
        use OperatorCommand as C;
        let moving_cmd = !matches!(
            cmd,
            C::Stop | C::EStop | C::ClearEStop | C::Heartbeat | C::DisarmCutter | C::Gimbal { .. }
        );
        if let (Some(why), true) = (&self.estop, moving_cmd) {
            return Err(format!("e-stop is latched ({why}); clear it first"));
        }
        match cmd {
            C::Heartbeat => Ok(()),
            C::Drive {
                left_rpm,
                right_rpm,
            } => self.check_drive(*left_rpm, *right_rpm),
            C::Stop => {
                self.wheel_target = (0.0, 0.0);
                self.stop_cutter();
                Ok(())
            }
            C::Press { stroke_mm } => self.check_press(*stroke_mm),
            C::Joint { joint, angle_deg } => self.check_joint(*joint, *angle_deg),
            C::Roll {
                angle_deg,
                speed_dps,
            } => self.check_roll(*angle_deg, *speed_dps),
            C::Gimbal { tilt_deg } => self.check_gimbal(*tilt_deg),
            C::ArmCutter => {
                if !self.robot_stopped() {
                    return Err(
                        "the robot is moving; bring it to rest before arming the cutter".into(),
                    );
                }
                self.cutter_armed = true;
                Ok(())
            }
            C::DisarmCutter => {
                self.cutter_armed = false;
                self.stop_cutter();
                Ok(())
            }
            C::Cutter { speed_rpm } => self.check_cutter(*speed_rpm),
            C::EStop => {
                self.estop("e-stop command");
                Ok(())
            }
            C::ClearEStop => self.clear_estop(),
        }
    }

    fn check_drive(&mut self, left_rpm: f64, right_rpm: f64) -> Result<(), String> {
        let max = self.max_wheel_rpm();
        within("left wheel speed", left_rpm, -max, max, " rpm")?;
        within("right wheel speed", right_rpm, -max, max, " rpm")?;
        if self.cutter_running() && (left_rpm != 0.0 || right_rpm != 0.0) {
            return Err("the cutter is running; stop it before driving".into());
        }
        self.wheel_target = (left_rpm, right_rpm);
        Ok(())
    }

    fn check_press(&mut self, stroke_mm: f64) -> Result<(), String> {
        let p = &self.hw.press;
        within(
            "press stroke",
            stroke_mm,
            p.min_stroke_mm,
            p.max_stroke_mm,
            " mm",
        )?;
        if self.cutter_running()
            && self.hw.cutter.require_press_engaged
            && stroke_mm < p.engaged_stroke_mm
        {
            return Err("the cutter is running; the press must stay engaged".into());
        }
        self.pending.push(DeviceCommand::Actuator {
            device: p.name.clone(),
            stroke_mm,
            speed_mm_s: p.max_speed_mm_s,
        });
        Ok(())
    }

    fn check_joint(&mut self, joint: usize, angle_deg: f64) -> Result<(), String> {
        let Some(j) = self.hw.arm_pitch.get(joint) else {
            return Err(format!("no {}", self.hw.arm_joint_name(joint)));
        };
        if let Err(why) = within(
            &format!("{} angle", j.actuator.name),
            angle_deg,
            j.min_angle_deg,
            j.max_angle_deg,
            "°",
        ) {
            // A joint found outside its limits (moved by hand, a fault) may go back
            // towards them, never further out; the stroke check below still holds.
            let out = |a: f64| (j.min_angle_deg - a).max(a - j.max_angle_deg);
            let now = self.inputs.joint_angles_deg.get(joint).copied().flatten();
            let back = angle_deg.is_finite()
                && now.is_some_and(|n| out(n) > 0.0 && out(angle_deg) < out(n));
            if !back {
                return Err(why);
            }
        }
        let stroke = stroke_for_angle_mm(j, angle_deg);
        within(
            &format!("{} stroke", j.actuator.name),
            stroke,
            j.actuator.min_stroke_mm,
            j.actuator.max_stroke_mm,
            " mm",
        )?;
        self.pending.push(DeviceCommand::Actuator {
            device: j.actuator.name.clone(),
            stroke_mm: stroke,
            speed_mm_s: j.actuator.max_speed_mm_s,
        });
        Ok(())
    }

    fn check_roll(&mut self, angle_deg: f64, speed_dps: Option<f64>) -> Result<(), String> {
        let r = &self.hw.roll;
        within(
            "roll angle",
            angle_deg,
            r.min_angle_deg,
            r.max_angle_deg,
            "°",
        )?;
        let speed = speed_dps.unwrap_or(r.max_speed_dps);
        within("roll speed", speed, 0.1, r.max_speed_dps, " °/s")?;
        self.pending.push(DeviceCommand::Roll {
            angle_deg,
            speed_dps: speed,
        });
        Ok(())
    }

    fn check_gimbal(&mut self, tilt_deg: f64) -> Result<(), String> {
        let g = &self.hw.gimbal;
        within("gimbal tilt", tilt_deg, g.min_tilt_deg, g.max_tilt_deg, "°")?;
        self.pending.push(DeviceCommand::Gimbal { tilt_deg });
        Ok(())
    }

    fn check_cutter(&mut self, speed_rpm: f64) -> Result<(), String> {
        within(
            "cutter speed",
            speed_rpm,
            0.0,
            self.hw.cutter.max_speed_rpm,
            " rpm",
        )?;
        if speed_rpm == 0.0 {
            self.stop_cutter();
            return Ok(());
        }
        if !self.cutter_armed {
            return Err("the cutter is not armed by the operator".into());
        }
        if let Some(why) = self.cutter_blocked() {
            return Err(format!("cutter refused: {why}"));
        }
        if !self.inputs.all_devices_ok {
            return Err("cutter refused: a device is lost or faulted".into());
        }
        self.cutter_rpm = speed_rpm;
        self.pending.push(DeviceCommand::Cutter {
            enabled: true,
            speed_rpm,
        });
        Ok(())
    }

    /// Release the e-stop latch, only once every stop has been answered and every device
    /// is healthy again.
    fn clear_estop(&mut self) -> Result<(), String> {
        if self.estop.is_none() {
            return Ok(());
        }
        // A device that has not answered its stop is re-sent it until it does: were
        // the latch released, that repeat would e-stop the drive under a gate that
        // believes it is driving.
        let stops = &self.unanswered_stops;
        if stops.in_flight {
            return Err(
                "e-stop stays latched: its stop frames are still going out; \
                        clear it again once the devices have answered them"
                    .into(),
            );
        }
        if !stops.devices.is_empty() {
            return Err(format!(
                "e-stop stays latched: no answer yet to the stop sent to {} (re-sent \
                 until it answers; check its link if this persists)",
                stops.devices.join(", ")
            ));
        }
        if !self.inputs.all_devices_ok {
            return Err(match self.inputs.unhealthy_devices.as_slice() {
                [] => "e-stop stays latched: the devices have not all answered since \
                       the fault"
                    .into(),
                names => format!(
                    "e-stop stays latched: {} lost or reporting a fault",
                    names.join(", ")
                ),
            });
        }
        self.estop = None;
        self.pending.push(DeviceCommand::EnableDrives);
        Ok(())
    }

    fn stop_cutter(&mut self) {
        if self.cutter_rpm > 0.0 || !self.pending.is_empty() {
            self.pending
                .retain(|c| !matches!(c, DeviceCommand::Cutter { .. }));
        }
        self.cutter_rpm = 0.0;
        self.pending.push(DeviceCommand::Cutter {
            enabled: false,
            speed_rpm: 0.0,
        });
    }

    /// Latch the e-stop: wheels to zero at once (no ramp), cutter off and disarmed, queued
    /// set-points dropped. The robot sends the drivers' stop frames itself, urgently.
    pub fn estop(&mut self, reason: &str) {
        if self.estop.is_none() {
            self.estop = Some(reason.to_string());
        }
        self.halt_inner();
    }

    /// Latch for a fault the control loop has just found in a device (lost, a fatal fault,
    /// implausible wheels). The gate's device inputs are still the last tick's, which do not
    /// show it: until the next [`SafetyGate::observe`] the devices count as not all ok, so a
    /// ClearEStop in between is refused instead of being judged on news older than the fault.
    pub fn estop_for_fault(&mut self, reason: &str) {
        self.estop(reason);
        self.inputs.all_devices_ok = false;
    }

    /// Stop motion without latching (operator link quiet): same as an e-stop's set-points.
    pub fn halt(&mut self, reason: &str) {
        self.notes.push(format!("motion stopped: {reason}"));
        self.halt_inner();
    }

    /// The control loop did not run for longer than a drive-side watchdog (the process was
    /// frozen or the machine suspended): the drives may have stopped by themselves, and
    /// whatever was commanded before is stale. Stop, and enable the drives again at rest, so
    /// nothing moves until the operator commands motion anew.
    pub fn stalled(&mut self, reason: &str) {
        self.halt(reason);
        if self.estop.is_none() {
            self.pending.push(DeviceCommand::EnableDrives);
        }
    }

    fn halt_inner(&mut self) {
        self.wheel_target = (0.0, 0.0);
        self.wheel_out = (0.0, 0.0);
        self.cutter_armed = false;
        self.pending.clear();
        self.cutter_rpm = 0.0;
        self.pending.push(DeviceCommand::Wheels {
            left_rpm: 0.0,
            right_rpm: 0.0,
        });
        self.pending.push(DeviceCommand::Cutter {
            enabled: false,
            speed_rpm: 0.0,
        });
    }

    /// Set-points to send now: queued ones, the cutter interlock, and the wheel ramp
    /// (stepping toward the target by at most the profile's acceleration × elapsed time).
    pub fn tick(&mut self, now_s: f64) -> Vec<DeviceCommand> {
        let dt = self
            .last_tick_s
            .map_or(0.0, |t| (now_s - t).clamp(0.0, 1.0));
        self.last_tick_s = Some(now_s);
        if self.cutter_running() {
            if let Some(why) = self.cutter_blocked() {
                self.notes.push(format!("cutter stopped: {why}"));
                self.cutter_armed = false;
                self.stop_cutter();
            }
        }
        let mut out = std::mem::take(&mut self.pending);
        let step = self.max_accel() * dt;
        let ramp = |cur: f64, target: f64| cur + (target - cur).clamp(-step, step);
        let next = (
            ramp(self.wheel_out.0, self.wheel_target.0),
            ramp(self.wheel_out.1, self.wheel_target.1),
        );
        let wheel_in_out = out
            .iter()
            .any(|c| matches!(c, DeviceCommand::Wheels { .. }));
        if wheel_in_out {
            // A halt's stop is queued: it goes out as it is, and the ramp to whatever was
            // commanded since starts from standstill at the next tick. Ramping now would
            // replace the stop with a step from the old speed (a reversal, even).
            return out;
        }
        if next != self.wheel_out || self.wheel_target != (0.0, 0.0) {
            self.wheel_out = next;
            out.push(DeviceCommand::Wheels {
                left_rpm: next.0,
                right_rpm: next.1,
            });
        }
        out
    }

    /// The wheel set-point last emitted.
    pub fn wheel_output(&self) -> (f64, f64) {
        self.wheel_out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gate() -> SafetyGate {
        let mut g = SafetyGate::new(&HardwareConfig::default());
        g.observe(GateInputs {
            max_wheel_rpm: 0.0,
            press_stroke_mm: Some(0.0),
            all_devices_ok: true,
            unhealthy_devices: Vec::new(),
            joint_angles_deg: Vec::new(),
        });
        g
    }

    #[test]
    fn a_joint_outside_its_limits_may_move_back_towards_them_only() {
        let mut g = gate();
        let joint = |angle_deg: f64| OperatorCommand::Joint {
            joint: 0,
            angle_deg,
        };
        // No reading: the limits hold.
        assert!(!g.check(&joint(-1.0)).is_accepted());
        g.observe(GateInputs {
            press_stroke_mm: Some(0.0),
            all_devices_ok: true,
            joint_angles_deg: vec![Some(-3.0), Some(45.0)],
            ..GateInputs::default()
        });
        assert_eq!(g.check(&joint(-1.0)), Verdict::Accepted);
        assert_eq!(g.check(&joint(5.0)), Verdict::Accepted);
        assert!(!g.check(&joint(-3.0)).is_accepted(), "no nearer");
        assert!(!g.check(&joint(-4.0)).is_accepted(), "further out");
        assert!(!g.check(&joint(50.0)).is_accepted(), "out the other side");
        assert!(!g.check(&joint(f64::NAN)).is_accepted());
    }

    #[test]
    fn refusals_print_numbers_as_an_operator_reads_them() {
        let mut g = gate();
        let v = g.check(&OperatorCommand::Joint {
            joint: 0,
            angle_deg: -19.168847832627551,
        });
        let Verdict::Refused(why) = v else {
            panic!("accepted")
        };
        assert!(why.contains("-19.17°") && why.contains("0..40°"), "{why}");
        assert_eq!(short(3.0), "3");
        assert_eq!(short(-0.001), "0");
    }

    #[test]
    fn the_cutter_cannot_be_armed_while_the_wheels_turn() {
        let mut g = gate();
        assert!(g
            .check(&OperatorCommand::Drive {
                left_rpm: 20.0,
                right_rpm: 20.0
            })
            .is_accepted());
        let v = g.check(&OperatorCommand::ArmCutter);
        assert!(
            matches!(&v, Verdict::Refused(r) if r.contains("moving")),
            "{v:?}"
        );
        // At rest but a wheel still measured turning: refused too.
        g.check(&OperatorCommand::Stop);
        g.tick(0.0);
        g.tick(1.0);
        g.observe(GateInputs {
            max_wheel_rpm: 12.0,
            press_stroke_mm: Some(0.0),
            all_devices_ok: true,
            unhealthy_devices: Vec::new(),
            joint_angles_deg: Vec::new(),
        });
        assert!(!g.check(&OperatorCommand::ArmCutter).is_accepted());
        g.observe(GateInputs {
            max_wheel_rpm: 0.0,
            press_stroke_mm: Some(0.0),
            all_devices_ok: true,
            unhealthy_devices: Vec::new(),
            joint_angles_deg: Vec::new(),
        });
        assert!(g.check(&OperatorCommand::ArmCutter).is_accepted());
    }

    #[test]
    fn a_stall_stops_the_wheels_and_nothing_resumes_by_itself() {
        let mut g = gate();
        g.check(&OperatorCommand::Drive {
            left_rpm: 30.0,
            right_rpm: 30.0,
        });
        for i in 0..20 {
            g.tick(i as f64 * 0.02);
        }
        assert!(g.wheel_output().0 > 0.0);
        g.stalled("frozen 3000 ms");
        let out = g.tick(3.5);
        assert!(out.contains(&DeviceCommand::Wheels {
            left_rpm: 0.0,
            right_rpm: 0.0
        }));
        assert!(out.contains(&DeviceCommand::EnableDrives));
        // No new operator command: every later tick keeps the wheels at rest.
        for i in 0..50 {
            for c in g.tick(3.52 + i as f64 * 0.02) {
                if let DeviceCommand::Wheels {
                    left_rpm,
                    right_rpm,
                } = c
                {
                    assert_eq!((left_rpm, right_rpm), (0.0, 0.0));
                }
            }
        }
        // A stall while latched does not enable the drives.
        g.estop("key");
        g.stalled("frozen");
        assert!(!g.tick(10.0).contains(&DeviceCommand::EnableDrives));
    }

    #[test]
    fn drive_faster_than_the_profile_allows_is_refused() {
        let mut g = gate();
        let v = g.check(&OperatorCommand::Drive {
            left_rpm: 500.0,
            right_rpm: 0.0,
        });
        assert!(matches!(v, Verdict::Refused(r) if r.contains("outside")));
    }

    /// Found by tests/hw_gate_props.rs: driving back at -14 rpm, a halt, then forward. The
    /// halt's stop used to be replaced, in the same tick, by a ramp step to +15 rpm.
    #[test]
    fn a_halt_sends_its_stop_and_the_next_drive_ramps_from_standstill() {
        let mut g = gate();
        g.tick(0.0);
        let drive = |l: f64| OperatorCommand::Drive {
            left_rpm: l,
            right_rpm: 0.0,
        };
        assert!(g.check(&drive(-27.0)).is_accepted());
        g.tick(0.07);
        assert!(g.wheel_output().0 < -13.0);
        g.halt("test");
        assert!(g.check(&drive(15.0)).is_accepted());
        let stop = DeviceCommand::Wheels {
            left_rpm: 0.0,
            right_rpm: 0.0,
        };
        let out = g.tick(0.17);
        assert!(out.contains(&stop), "{out:?}");
        assert!(
            !out.iter()
                .any(|c| matches!(c, DeviceCommand::Wheels { left_rpm, .. } if *left_rpm != 0.0)),
            "{out:?}"
        );
        // 200 rpm/s × 0.05 s from standstill.
        let out = g.tick(0.22);
        assert!(
            out.iter()
                .any(|c| matches!(c, DeviceCommand::Wheels { left_rpm, .. }
            if (*left_rpm - 10.0).abs() < 1e-9)),
            "{out:?}"
        );
    }

    #[test]
    fn wheel_speed_ramps_at_the_profile_acceleration() {
        let mut g = gate();
        g.tick(0.0);
        assert!(g
            .check(&OperatorCommand::Drive {
                left_rpm: 100.0,
                right_rpm: 100.0
            })
            .is_accepted());
        let out = g.tick(0.1);
        // 200 rpm/s × 0.1 s = 20 rpm.
        assert_eq!(
            out,
            vec![DeviceCommand::Wheels {
                left_rpm: 20.0,
                right_rpm: 20.0
            }]
        );
    }

    #[test]
    fn cutter_needs_arming_rest_and_an_engaged_press() {
        let mut g = gate();
        let cut = OperatorCommand::Cutter { speed_rpm: 1000.0 };
        assert!(matches!(g.check(&cut), Verdict::Refused(r) if r.contains("not armed")));
        g.check(&OperatorCommand::ArmCutter);
        assert!(matches!(g.check(&cut), Verdict::Refused(r) if r.contains("pressing")));
        g.observe(GateInputs {
            max_wheel_rpm: 0.0,
            press_stroke_mm: Some(200.0),
            all_devices_ok: true,
            unhealthy_devices: Vec::new(),
            joint_angles_deg: Vec::new(),
        });
        assert!(g.check(&cut).is_accepted());
        let drive = OperatorCommand::Drive {
            left_rpm: 10.0,
            right_rpm: 10.0,
        };
        assert!(!g.check(&drive).is_accepted());
    }

    #[test]
    fn a_fault_latch_holds_until_the_devices_are_observed_again() {
        let mut g = gate();
        g.estop_for_fault("hub-rear stopped answering");
        // The inputs observed before the fault said every device answers: not enough.
        let v = g.check(&OperatorCommand::ClearEStop);
        assert!(
            matches!(&v, Verdict::Refused(r) if r.contains("latched")),
            "{v:?}"
        );
        let devices_ok = |all_devices_ok: bool| GateInputs {
            max_wheel_rpm: 0.0,
            press_stroke_mm: Some(0.0),
            all_devices_ok,
            unhealthy_devices: if all_devices_ok {
                Vec::new()
            } else {
                vec!["hub-rear".into()]
            },
            joint_angles_deg: Vec::new(),
        };
        g.observe(devices_ok(false));
        // The refusal names the device, as the drives screen does.
        let v = g.check(&OperatorCommand::ClearEStop);
        assert!(
            matches!(&v, Verdict::Refused(r) if r.contains("hub-rear lost or reporting")),
            "{v:?}"
        );
        // The device answers again, observed after the latch: the operator may clear.
        g.observe(devices_ok(true));
        assert!(g.check(&OperatorCommand::ClearEStop).is_accepted());
        assert!(g.estopped().is_none());
    }

    #[test]
    fn a_clear_is_refused_while_a_stop_is_unanswered_and_names_the_device() {
        let mut g = gate();
        g.estop("e-stop command");
        g.stops_unanswered(UnansweredStops {
            in_flight: true,
            devices: Vec::new(),
        });
        let v = g.check(&OperatorCommand::ClearEStop);
        assert!(
            matches!(&v, Verdict::Refused(r) if r.contains("still going out")),
            "{v:?}"
        );
        g.stops_unanswered(UnansweredStops {
            in_flight: false,
            devices: vec!["hub-rear".into(), "press".into()],
        });
        let v = g.check(&OperatorCommand::ClearEStop);
        assert!(
            matches!(&v, Verdict::Refused(r) if r.contains("hub-rear, press")),
            "{v:?}"
        );
        assert!(g.estopped().is_some());
        g.stops_unanswered(UnansweredStops::default());
        assert!(g.check(&OperatorCommand::ClearEStop).is_accepted());
        assert!(g.tick(0.0).contains(&DeviceCommand::EnableDrives));
    }

    #[test]
    fn estop_latches_until_cleared_and_zeroes_wheels_at_once() {
        let mut g = gate();
        g.tick(0.0);
        g.check(&OperatorCommand::Drive {
            left_rpm: 50.0,
            right_rpm: 50.0,
        });
        g.tick(1.0);
        g.check(&OperatorCommand::EStop);
        assert!(g.tick(1.01).contains(&DeviceCommand::Wheels {
            left_rpm: 0.0,
            right_rpm: 0.0
        }));
        assert!(!g
            .check(&OperatorCommand::Drive {
                left_rpm: 1.0,
                right_rpm: 1.0
            })
            .is_accepted());
        assert!(g.check(&OperatorCommand::ClearEStop).is_accepted());
        assert!(g
            .check(&OperatorCommand::Drive {
                left_rpm: 1.0,
                right_rpm: 1.0
            })
            .is_accepted());
    }
}
