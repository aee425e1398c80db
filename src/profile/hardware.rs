//! The profile's `[hardware]` section: which devices the robot has, on which bus, with which
//! register map, CAN id, scaling and limit. Every register address and scaling is data with a
//! built-in preset (ZLAC8015D hub drivers, MyActuator RMD-X roll motor, INVENTED maps for the
//! actuator, gimbal and cutter controllers: no source for them has been found yet), so another driver model is a profile change.
//! This module only parses, defaults (to the simulated SCR robot) and validates; the drivers in
//! `crate::hw` read it. It never opens a port.

use super::schema::Invalid;
use serde::{Deserialize, Serialize};

pub(super) fn invalid(key: impl Into<String>, message: impl Into<String>) -> Invalid {
    Invalid {
        key: key.into(),
        message: message.into(),
    }
}

pub(super) fn range(key: &str, v: f64, lo: f64, hi: f64, e: &mut Vec<Invalid>) {
    if !v.is_finite() || v < lo || v > hi {
        e.push(invalid(
            key,
            format!("{key} must be between {lo} and {hi}, found {v}"),
        ));
    }
}

fn ordered(key_lo: &str, lo: f64, key_hi: &str, hi: f64, e: &mut Vec<Invalid>) {
    if lo.is_finite() && hi.is_finite() && lo >= hi {
        e.push(invalid(
            key_hi,
            format!("{key_hi} must be greater than {key_lo} ({lo}), found {hi}"),
        ));
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HardwareConfig {
    /// Run against the built-in simulated robot instead of real ports.
    pub simulated: bool,
    /// Control loop period: every device is polled and commanded once per period.
    pub control_period_ms: u64,
    /// Motion stops when no operator command or heartbeat arrives for this long.
    pub operator_timeout_ms: u64,
    /// Failed transactions in a row after which a device counts as lost (motion stops).
    pub lost_after_failures: u32,
    /// When a drive's answers stop making sense while it is commanded to move.
    pub plausibility: PlausibilityConfig,
    pub rs485: Vec<Rs485BusConfig>,
    pub can: CanBusConfig,
    pub hubs: Vec<HubConfig>,
    pub press: ActuatorConfig,
    pub arm_pitch: Vec<ArmJointConfig>,
    pub roll: RollConfig,
    pub cutter: CutterConfig,
    pub gimbal: GimbalConfig,
}

impl Default for HardwareConfig {
    fn default() -> Self {
        HardwareConfig {
            simulated: true,
            control_period_ms: 20,
            operator_timeout_ms: 500,
            lost_after_failures: 1,
            plausibility: PlausibilityConfig::default(),
            rs485: vec![Rs485BusConfig::default()],
            can: CanBusConfig::default(),
            hubs: vec![
                HubConfig::default(),
                HubConfig {
                    name: "hub-rear".into(),
                    slave: 2,
                    ..HubConfig::default()
                },
            ],
            press: ActuatorConfig::default(),
            arm_pitch: vec![
                ArmJointConfig::default(),
                ArmJointConfig {
                    actuator: ActuatorConfig {
                        name: "arm-dof3".into(),
                        slave: 5,
                        ..ArmJointConfig::default().actuator
                    },
                    m_mm: 420.0,
                    n_mm: 260.0,
                    phi_deg: 58.0,
                    retracted_length_mm: 280.0,
                    // SCR section 3.3: J3 0..90°.
                    min_angle_deg: 0.0,
                    max_angle_deg: 90.0,
                    park_deg: 10.0,
                },
            ],
            roll: RollConfig::default(),
            cutter: CutterConfig::default(),
            gimbal: GimbalConfig::default(),
        }
    }
}

/// Checks that a wheel commanded to turn does turn: a drive that answers with the same
/// encoder count poll after poll (a frozen controller, a seized wheel, a stale gateway) or
/// whose wheels run far from the set-point is a fault that stops motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlausibilityConfig {
    /// Polls in a row with a non-zero wheel set-point and an unchanged encoder count.
    pub stuck_polls: u32,
    /// Measured wheel speed (from the encoders) may differ from the set-point by this much…
    pub speed_tolerance_rpm: f64,
    /// …plus this fraction of the set-point…
    pub speed_tolerance_fraction: f64,
    /// …for at most this long (the drive's own ramp needs some of it).
    pub speed_mismatch_ms: u64,
}

impl Default for PlausibilityConfig {
    fn default() -> Self {
        PlausibilityConfig {
            stuck_polls: 15,
            speed_tolerance_rpm: 8.0,
            speed_tolerance_fraction: 0.3,
            speed_mismatch_ms: 1000,
        }
    }
}

/// One RS485 line (half duplex, one master).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Rs485BusConfig {
    pub name: String,
    pub port: String,
    pub baud: u32,
    /// Time to wait for an answer before a try counts as failed.
    pub timeout_ms: u64,
    /// Further tries after the first fails (reads and writes alike).
    pub retries: u32,
    /// Silence kept between frames (Modbus asks for 3.5 characters; drivers like more).
    pub gap_ms: u64,
    /// An e-stop's first round (one stop frame to every device) waits this long for each
    /// answer: a dead device then delays the others' stops by this, not by its retries.
    /// A device that misses it gets its stop again, with the retries, in the second round.
    pub stop_timeout_ms: u64,
}

impl Default for Rs485BusConfig {
    fn default() -> Self {
        Rs485BusConfig {
            name: "rs485-a".into(),
            port: "/dev/ttyUSB0".into(),
            baud: 115_200,
            timeout_ms: 30,
            // Two tries: a lost device is noticed in 60 ms, so a silent device on its
            // round-robin turn (every 100 ms) still stops the robot within 200 ms.
            retries: 1,
            gap_ms: 1,
            stop_timeout_ms: 10,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CanKind {
    /// Linux SocketCAN interface (`interface`).
    Socketcan,
    /// Lawicel SLCAN adapter on a serial port (`port`).
    Slcan,
    /// In-process bus (tests).
    Memory,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CanBusConfig {
    pub name: String,
    pub kind: CanKind,
    pub interface: String,
    pub port: String,
    pub bitrate: u32,
    pub timeout_ms: u64,
    pub retries: u32,
}

impl Default for CanBusConfig {
    fn default() -> Self {
        CanBusConfig {
            name: "can0".into(),
            kind: CanKind::Slcan,
            interface: "can0".into(),
            port: "/dev/ttyACM0".into(),
            bitrate: 1_000_000,
            timeout_ms: 30,
            retries: 2,
        }
    }
}

/// A named fault bit of a status register.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultBit {
    pub mask: u16,
    pub name: String,
    /// A fatal fault stops all motion (the e-stop path); others are reported.
    #[serde(default = "yes")]
    pub fatal: bool,
}

fn yes() -> bool {
    true
}

fn bits(list: &[(u16, &str, bool)]) -> Vec<FaultBit> {
    list.iter()
        .map(|(mask, name, fatal)| FaultBit {
            mask: *mask,
            name: (*name).into(),
            fatal: *fatal,
        })
        .collect()
}

/// Register map of a dual-channel hub-motor servo driver. Default: ZLTECH ZLAC8015D.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HubRegisters {
    pub mode: u16,
    pub control: u16,
    pub accel_time_left: u16,
    pub accel_time_right: u16,
    pub decel_time_left: u16,
    pub decel_time_right: u16,
    pub target_speed_left: u16,
    pub target_speed_right: u16,
    pub actual_speed_left: u16,
    pub actual_speed_right: u16,
    pub fault_left: u16,
    pub fault_right: u16,
    /// Encoder counts, int32 as high word then low word.
    pub encoder_left_hi: u16,
    pub encoder_right_hi: u16,
    /// Driver-side communication-loss timeout register (ms), when the model has one.
    pub comm_timeout: Option<u16>,
    pub target_speed_unit_rpm: f64,
    pub actual_speed_unit_rpm: f64,
    pub mode_velocity: u16,
    pub cmd_estop: u16,
    pub cmd_clear_alarm: u16,
    pub cmd_disable: u16,
    pub cmd_enable: u16,
    pub fault_bits: Vec<FaultBit>,
}

impl Default for HubRegisters {
    fn default() -> Self {
        HubRegisters {
            mode: 0x200D,
            control: 0x200E,
            accel_time_left: 0x2080,
            accel_time_right: 0x2081,
            decel_time_left: 0x2082,
            decel_time_right: 0x2083,
            target_speed_left: 0x2088,
            target_speed_right: 0x2089,
            actual_speed_left: 0x20AB,
            actual_speed_right: 0x20AC,
            fault_left: 0x20A5,
            fault_right: 0x20A6,
            encoder_left_hi: 0x20A7,
            encoder_right_hi: 0x20A9,
            // "Communication offline time", ms, 0..32767 (0 = off): three public drivers and
            // the ZLAC8030L object table agree on 0x2000; the factory default is reported as
            // 0 by one and 1000 by others, so it is written at every start (docs/hardware.md).
            comm_timeout: Some(0x2000),
            target_speed_unit_rpm: 1.0,
            actual_speed_unit_rpm: 0.1,
            mode_velocity: 3,
            cmd_estop: 0x05,
            cmd_clear_alarm: 0x06,
            cmd_disable: 0x07,
            cmd_enable: 0x08,
            fault_bits: bits(&[
                (0x0001, "over-voltage", true),
                (0x0002, "under-voltage", true),
                (0x0004, "over-current", true),
                (0x0008, "overload", true),
                (0x0010, "current out of tolerance", true),
                (0x0020, "encoder out of tolerance", true),
                (0x0040, "motor fault", true),
                (0x0080, "reference-voltage error", true),
                (0x0100, "EEPROM error", true),
                (0x0200, "Hall error", true),
                (0x0400, "over-temperature", true),
            ]),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HubConfig {
    pub name: String,
    pub model: String,
    pub bus: String,
    pub slave: u8,
    pub wheel_diameter_mm: f64,
    pub counts_per_rev: f64,
    /// The right channel's motor is mounted mirrored: forward is negative rpm.
    pub invert_right: bool,
    pub invert_left: bool,
    pub max_speed_rpm: f64,
    pub max_accel_rpm_s: f64,
    /// Acceleration / deceleration time programmed into the driver (ms to full speed).
    pub drive_accel_time_ms: u16,
    /// Drive-side watchdog: the driver stops by itself when pipescout's traffic stops for
    /// this long (written to `registers.comm_timeout` at every start; 0 = none). Default:
    /// see [`HardwareConfig::drive_watchdogs`].
    pub watchdog_ms: Option<u32>,
    pub registers: HubRegisters,
}

impl Default for HubConfig {
    fn default() -> Self {
        HubConfig {
            name: "hub-front".into(),
            model: "zlac8015d".into(),
            bus: "rs485-a".into(),
            slave: 1,
            wheel_diameter_mm: 165.0,
            // 16384 per rev: the public ZLAC8015D driver uses 16385 (docs/hardware.md).
            counts_per_rev: 16384.0,
            invert_right: true,
            invert_left: false,
            max_speed_rpm: 100.0,
            max_accel_rpm_s: 200.0,
            drive_accel_time_ms: 500,
            watchdog_ms: None,
            registers: HubRegisters::default(),
        }
    }
}

/// Register map of an RS485 linear-actuator controller. There is no common standard; the
/// default is an INVENTED map (32-bit big-endian positions in 0.01 mm; no source found yet)
/// that the simulator speaks. Set the real controller's map here.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorRegisters {
    /// Control word: `cmd_move` starts a move to the target, `cmd_stop` stops at once.
    pub control: u16,
    pub target_position_hi: u16,
    pub speed: u16,
    pub actual_position_hi: u16,
    pub fault: u16,
    pub current: u16,
    pub comm_timeout: Option<u16>,
    pub position_unit_mm: f64,
    pub speed_unit_mm_s: f64,
    pub current_unit_a: f64,
    pub cmd_move: u16,
    pub cmd_stop: u16,
    pub fault_bits: Vec<FaultBit>,
}

impl Default for ActuatorRegisters {
    fn default() -> Self {
        ActuatorRegisters {
            control: 0x0001,
            target_position_hi: 0x0010,
            speed: 0x0012,
            actual_position_hi: 0x0020,
            fault: 0x0022,
            current: 0x0023,
            comm_timeout: Some(0x0030),
            position_unit_mm: 0.01,
            speed_unit_mm_s: 0.1,
            current_unit_a: 0.01,
            cmd_move: 1,
            cmd_stop: 0,
            fault_bits: bits(&[
                (0x0001, "over-current", true),
                (0x0002, "stall", true),
                (0x0004, "limit switch", false),
                (0x0008, "sync error", true),
            ]),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorConfig {
    pub name: String,
    pub bus: String,
    pub slave: u8,
    pub min_stroke_mm: f64,
    pub max_stroke_mm: f64,
    pub max_speed_mm_s: f64,
    /// Pressing mechanism only: at or beyond this stroke it presses on the pipe wall.
    pub engaged_stroke_mm: f64,
    /// Drive-side watchdog (ms, written to `registers.comm_timeout`; 0 = none).
    pub watchdog_ms: Option<u32>,
    pub registers: ActuatorRegisters,
}

impl Default for ActuatorConfig {
    fn default() -> Self {
        ActuatorConfig {
            name: "press".into(),
            bus: "rs485-a".into(),
            slave: 3,
            min_stroke_mm: 0.0,
            max_stroke_mm: 400.0,
            max_speed_mm_s: 20.0,
            engaged_stroke_mm: 150.0,
            watchdog_ms: None,
            registers: ActuatorRegisters::default(),
        }
    }
}

/// A pitch joint driven by (a synchronous pair of) linear actuators: `arm_pitch[0]` is J2
/// (arm elevation), `arm_pitch[1]` J3 (tool axis). Actuator length
/// `l = retracted_length_mm + stroke_mm` and joint angle θ obey the law of cosines in the
/// triangle (m, n, l): `l² = m² + n² − 2·m·n·cos(φ + θ)` (`crate::hw::arm::geometry`).
/// The m, n, φ and retracted lengths are not in the SCR paper: the defaults are a plausible
/// mechanism whose 0..400 mm stroke covers the paper's joint ranges, until measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmJointConfig {
    pub actuator: ActuatorConfig,
    pub m_mm: f64,
    pub n_mm: f64,
    /// The triangle's angle at the pivot when the joint angle is 0.
    pub phi_deg: f64,
    pub retracted_length_mm: f64,
    pub min_angle_deg: f64,
    pub max_angle_deg: f64,
    /// Where the joint is stowed while the robot drives (and where the simulator starts
    /// it): inside the limits, off their ends, with the arm folded clear of the wall.
    pub park_deg: f64,
}

impl Default for ArmJointConfig {
    fn default() -> Self {
        ArmJointConfig {
            actuator: ActuatorConfig {
                name: "arm-dof2".into(),
                slave: 4,
                max_speed_mm_s: 25.0,
                ..ActuatorConfig::default()
            },
            m_mm: 500.0,
            n_mm: 300.0,
            phi_deg: 62.7,
            retracted_length_mm: 350.0,
            // SCR section 3.3: J2 0..40°.
            min_angle_deg: 0.0,
            max_angle_deg: 40.0,
            park_deg: 5.0,
        }
    }
}

/// MyActuator RMD-X (protocol V3) roll motor on CAN.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RollConfig {
    pub name: String,
    pub model: String,
    pub bus: String,
    pub motor_id: u16,
    pub command_base_id: u16,
    pub reply_base_id: u16,
    pub min_angle_deg: f64,
    pub max_angle_deg: f64,
    pub max_speed_dps: f64,
    pub max_temperature_c: f64,
    pub max_current_a: f64,
    pub current_unit_a: f64,
    /// Drive-side watchdog: the RMD-X "communication interruption protection time" (command
    /// 0xB3), sent at every start; 0 = none (motors without the command).
    pub watchdog_ms: Option<u32>,
    /// Error flags of the status-1 reply (0x9A, bytes 6–7).
    pub fault_bits: Vec<FaultBit>,
}

impl Default for RollConfig {
    fn default() -> Self {
        RollConfig {
            name: "roll".into(),
            model: "rmd-x-v3".into(),
            bus: "can0".into(),
            motor_id: 1,
            command_base_id: 0x140,
            reply_base_id: 0x240,
            min_angle_deg: -180.0,
            max_angle_deg: 180.0,
            max_speed_dps: 60.0,
            max_temperature_c: 70.0,
            max_current_a: 10.0,
            current_unit_a: 0.01,
            watchdog_ms: None,
            fault_bits: bits(&[
                (0x0002, "motor stall", true),
                (0x0004, "low voltage", true),
                (0x0008, "over-voltage", true),
                (0x0010, "over-current", true),
                (0x0040, "power overrun", true),
                (0x0100, "speeding", true),
                (0x1000, "over-temperature", true),
                (0x2000, "encoder calibration error", true),
            ]),
        }
    }
}

/// The cutting motor's driver behind an RS485 I/O module (INVENTED register map: no source found yet).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CutterConfig {
    pub name: String,
    pub bus: String,
    pub slave: u8,
    pub max_speed_rpm: f64,
    /// The cutter may run only while all wheels stand still (|speed| below this).
    pub require_stopped: bool,
    pub stopped_below_rpm: f64,
    /// The cutter may run only while the pressing mechanism is engaged.
    pub require_press_engaged: bool,
    pub max_current_a: f64,
    pub reg_enable: u16,
    pub reg_speed: u16,
    pub reg_actual_speed: u16,
    pub reg_fault: u16,
    pub reg_current: u16,
    pub comm_timeout: Option<u16>,
    /// Drive-side watchdog (ms, written to `comm_timeout`; 0 = none).
    pub watchdog_ms: Option<u32>,
    pub current_unit_a: f64,
    pub fault_bits: Vec<FaultBit>,
}

impl Default for CutterConfig {
    fn default() -> Self {
        CutterConfig {
            name: "cutter".into(),
            bus: "rs485-a".into(),
            slave: 7,
            max_speed_rpm: 3000.0,
            require_stopped: true,
            stopped_below_rpm: 1.0,
            require_press_engaged: true,
            max_current_a: 30.0,
            reg_enable: 0x0000,
            reg_speed: 0x0001,
            reg_actual_speed: 0x0002,
            reg_fault: 0x0003,
            reg_current: 0x0004,
            comm_timeout: Some(0x0010),
            watchdog_ms: None,
            current_unit_a: 0.1,
            fault_bits: bits(&[(0x0001, "over-current", true), (0x0002, "stall", true)]),
        }
    }
}

/// The camera gimbal's DC servo (INVENTED register map, 0.1° units: no source found yet).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GimbalConfig {
    pub name: String,
    pub bus: String,
    pub slave: u8,
    pub min_tilt_deg: f64,
    pub max_tilt_deg: f64,
    pub reg_target: u16,
    pub reg_actual: u16,
    pub reg_fault: u16,
    pub angle_unit_deg: f64,
}

impl Default for GimbalConfig {
    fn default() -> Self {
        GimbalConfig {
            name: "gimbal".into(),
            bus: "rs485-a".into(),
            slave: 6,
            min_tilt_deg: 0.0,
            max_tilt_deg: 90.0,
            reg_target: 0x0000,
            reg_actual: 0x0001,
            reg_fault: 0x0002,
            angle_unit_deg: 0.1,
        }
    }
}

/// A motion device's drive-side watchdog: the device stops by itself when pipescout's
/// traffic stops for `ms` (pipescout killed, frozen, cable cut). `ms: None` means the device
/// cannot be given one (its map has no such register, or the profile set 0): it keeps its
/// last set-point until power is cut, and `profile check` and the start say so.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct DriveWatchdog {
    pub device: String,
    /// The profile key that sets it.
    pub key: String,
    pub ms: Option<u32>,
    /// Shortest safe value: a few of the periods at which pipescout talks to the device.
    pub min_ms: u32,
}

impl HardwareConfig {
    /// The one name of arm joint `joint` (0-based): its actuator's device name
    /// (`arm-dof2`), as the drives screen, refusals and the log all write it.
    pub fn arm_joint_name(&self, joint: usize) -> String {
        self.arm_pitch.get(joint).map_or_else(
            || {
                format!(
                    "arm joint #{joint} (the profile has {})",
                    self.arm_pitch.len()
                )
            },
            |j| j.actuator.name.clone(),
        )
    }

    /// Devices pipescout talks to only in turn (one per control tick, round-robin): the
    /// pressing mechanism, the arm's actuators, the gimbal and the cutter.
    pub fn round_robin_devices(&self) -> usize {
        3 + self.arm_pitch.len()
    }

    /// Every motion device's drive-side watchdog. Defaults (key left out): the hub drivers
    /// and the roll motor, which hear from pipescout every control period, 7 periods
    /// (≥ 100 ms; 140 ms at 20 ms); the round-robin devices 3 of their turns. A device's watchdog must be at
    /// least 3 of its traffic periods or it would trip while pipescout runs normally.
    pub fn drive_watchdogs(&self) -> Vec<DriveWatchdog> {
        let period = self.control_period_ms.min(u64::from(u32::MAX)) as u32;
        let every_tick_min = 3 * period;
        let every_tick_default = (7 * period).max(100);
        let turn = period.saturating_mul(self.round_robin_devices() as u32);
        let slow_min = 3 * turn;
        let slow_default = slow_min.max(every_tick_default);
        let pick = |set: Option<u32>, supported: bool, default: u32| match set {
            Some(0) => None,
            _ if !supported => None,
            Some(ms) => Some(ms),
            None => Some(default),
        };
        let mut v = Vec::new();
        for (i, h) in self.hubs.iter().enumerate() {
            v.push(DriveWatchdog {
                device: h.name.clone(),
                key: format!("hardware.hubs[{i}].watchdog_ms"),
                ms: pick(
                    h.watchdog_ms,
                    h.registers.comm_timeout.is_some(),
                    every_tick_default,
                ),
                min_ms: every_tick_min,
            });
        }
        v.push(DriveWatchdog {
            device: self.roll.name.clone(),
            key: "hardware.roll.watchdog_ms".into(),
            ms: pick(self.roll.watchdog_ms, true, every_tick_default),
            min_ms: every_tick_min,
        });
        let mut actuators = vec![("hardware.press".to_string(), &self.press)];
        for (i, j) in self.arm_pitch.iter().enumerate() {
            actuators.push((format!("hardware.arm_pitch[{i}].actuator"), &j.actuator));
        }
        for (k, a) in actuators {
            v.push(DriveWatchdog {
                device: a.name.clone(),
                key: format!("{k}.watchdog_ms"),
                ms: pick(
                    a.watchdog_ms,
                    a.registers.comm_timeout.is_some(),
                    slow_default,
                ),
                min_ms: slow_min,
            });
        }
        v.push(DriveWatchdog {
            device: self.cutter.name.clone(),
            key: "hardware.cutter.watchdog_ms".into(),
            ms: pick(
                self.cutter.watchdog_ms,
                self.cutter.comm_timeout.is_some(),
                slow_default,
            ),
            min_ms: slow_min,
        });
        v.push(DriveWatchdog {
            device: self.gimbal.name.clone(),
            key: "hardware.gimbal".into(),
            ms: None,
            min_ms: slow_min,
        });
        v
    }

    /// The motion devices that do not stop by themselves when pipescout stops talking.
    pub fn without_drive_side_stop(&self) -> Vec<String> {
        self.drive_watchdogs()
            .into_iter()
            .filter(|w| w.ms.is_none())
            .map(|w| w.device)
            .collect()
    }

    /// Every RS485 device: (key, name, bus, slave).
    fn rs485_devices(&self) -> Vec<(String, &str, &str, u8)> {
        let mut v = Vec::new();
        for (i, h) in self.hubs.iter().enumerate() {
            v.push((format!("hardware.hubs[{i}]"), &*h.name, &*h.bus, h.slave));
        }
        v.push((
            "hardware.press".into(),
            &*self.press.name,
            &*self.press.bus,
            self.press.slave,
        ));
        for (i, j) in self.arm_pitch.iter().enumerate() {
            v.push((
                format!("hardware.arm_pitch[{i}].actuator"),
                &*j.actuator.name,
                &*j.actuator.bus,
                j.actuator.slave,
            ));
        }
        v.push((
            "hardware.cutter".into(),
            &*self.cutter.name,
            &*self.cutter.bus,
            self.cutter.slave,
        ));
        v.push((
            "hardware.gimbal".into(),
            &*self.gimbal.name,
            &*self.gimbal.bus,
            self.gimbal.slave,
        ));
        v
    }

    /// Semantic checks of `[hardware]`, in file order: one method per sub-section, each
    /// pushing onto the same list.
    pub fn validate(&self) -> Vec<Invalid> {
        let mut e = Vec::new();
        self.validate_timing(&mut e);
        self.validate_plausibility(&mut e);
        self.validate_rs485_buses(&mut e);
        self.validate_rs485_devices(&mut e);
        self.validate_hubs(&mut e);
        validate_actuator("hardware.press", &self.press, &mut e);
        range(
            "hardware.press.engaged_stroke_mm",
            self.press.engaged_stroke_mm,
            self.press.min_stroke_mm,
            self.press.max_stroke_mm,
            &mut e,
        );
        for (i, j) in self.arm_pitch.iter().enumerate() {
            validate_arm_joint(&format!("hardware.arm_pitch[{i}]"), j, &mut e);
        }
        self.validate_roll(&mut e);
        self.validate_cutter_gimbal(&mut e);
        e
    }

    /// The control period, the operator timeout and each drive-side watchdog against them.
    fn validate_timing(&self, e: &mut Vec<Invalid>) {
        range(
            "hardware.control_period_ms",
            self.control_period_ms as f64,
            2.0,
            1000.0,
            e,
        );
        range(
            "hardware.operator_timeout_ms",
            self.operator_timeout_ms as f64,
            50.0,
            60_000.0,
            e,
        );
        for w in self.drive_watchdogs() {
            if let Some(ms) = w.ms {
                let max = if w.key.starts_with("hardware.roll") {
                    u32::MAX
                } else {
                    32_767
                };
                if ms < w.min_ms || ms > max {
                    e.push(invalid(
                        w.key.clone(),
                        format!(
                            "{} must be 0 (none) or {}..{max} ms (at least 3 of the periods at which \
                             {} hears from pipescout, or it trips while all is well), found {ms}",
                            w.key, w.min_ms, w.device
                        ),
                    ));
                }
            }
        }
    }

    /// `[hardware.plausibility]`: the stuck-wheel and speed-mismatch limits.
    fn validate_plausibility(&self, e: &mut Vec<Invalid>) {
        let pl = &self.plausibility;
        let k = "hardware.plausibility";
        range(
            &format!("{k}.stuck_polls"),
            pl.stuck_polls as f64,
            2.0,
            10_000.0,
            e,
        );
        range(
            &format!("{k}.speed_tolerance_rpm"),
            pl.speed_tolerance_rpm,
            0.0,
            3000.0,
            e,
        );
        range(
            &format!("{k}.speed_tolerance_fraction"),
            pl.speed_tolerance_fraction,
            0.0,
            10.0,
            e,
        );
        range(
            &format!("{k}.speed_mismatch_ms"),
            pl.speed_mismatch_ms as f64,
            self.control_period_ms as f64,
            60_000.0,
            e,
        );
    }

    /// `[[hardware.rs485]]`: at least one bus, unique names, plausible baud and timeouts.
    fn validate_rs485_buses(&self, e: &mut Vec<Invalid>) {
        if self.rs485.is_empty() {
            e.push(invalid(
                "hardware.rs485",
                "hardware.rs485 needs at least one bus",
            ));
        }
        for (i, b) in self.rs485.iter().enumerate() {
            let k = format!("hardware.rs485[{i}]");
            if b.name.trim().is_empty() {
                e.push(invalid(
                    format!("{k}.name"),
                    format!("{k}.name must not be empty"),
                ));
            }
            if self.rs485[..i].iter().any(|o| o.name == b.name) {
                e.push(invalid(
                    format!("{k}.name"),
                    format!("{k}.name {:?} is used by another bus", b.name),
                ));
            }
            range(&format!("{k}.baud"), b.baud as f64, 1200.0, 4_000_000.0, e);
            range(
                &format!("{k}.timeout_ms"),
                b.timeout_ms as f64,
                2.0,
                5000.0,
                e,
            );
            range(&format!("{k}.retries"), b.retries as f64, 0.0, 10.0, e);
            range(
                &format!("{k}.stop_timeout_ms"),
                b.stop_timeout_ms as f64,
                2.0,
                b.timeout_ms.max(2) as f64,
                e,
            );
        }
    }

    /// Every RS485 device: on a bus of this profile, a valid slave id that no other device
    /// on that bus uses, a name no other device has.
    fn validate_rs485_devices(&self, e: &mut Vec<Invalid>) {
        let devs = self.rs485_devices();
        for (i, (key, name, bus, slave)) in devs.iter().enumerate() {
            if !self.rs485.iter().any(|b| b.name == *bus) {
                let names: Vec<&str> = self.rs485.iter().map(|b| b.name.as_str()).collect();
                e.push(invalid(
                    format!("{key}.bus"),
                    format!(
                        "{key}.bus {bus:?} is not an RS485 bus of this profile (buses: {})",
                        names.join(", ")
                    ),
                ));
            }
            if *slave == 0 || *slave > 247 {
                e.push(invalid(
                    format!("{key}.slave"),
                    format!("{key}.slave must be 1..247, found {slave}"),
                ));
            }
            if let Some((k2, n2, _, _)) = devs[..i]
                .iter()
                .find(|(_, _, b2, s2)| b2 == bus && s2 == slave)
            {
                e.push(invalid(
                    format!("{key}.slave"),
                    format!("{key}.slave {slave} on bus {bus:?} is already used by {n2} ({k2})"),
                ));
            }
            if devs[..i].iter().any(|(_, n2, _, _)| n2 == name) || *name == self.roll.name {
                e.push(invalid(
                    format!("{key}.name"),
                    format!("{key}.name {name:?} names two devices"),
                ));
            }
        }
    }

    /// `[[hardware.hubs]]`: at least one, a known model, wheel and speed figures, register
    /// scalings.
    fn validate_hubs(&self, e: &mut Vec<Invalid>) {
        if self.hubs.is_empty() {
            e.push(invalid(
                "hardware.hubs",
                "hardware.hubs needs at least one driver",
            ));
        }
        for (i, h) in self.hubs.iter().enumerate() {
            let k = format!("hardware.hubs[{i}]");
            if h.model != "zlac8015d" {
                e.push(invalid(
                    format!("{k}.model"),
                    format!(
                        "{k}.model {:?} has no preset (known: zlac8015d); keep \"zlac8015d\" and \
                         set [..registers] for another model",
                        h.model
                    ),
                ));
            }
            for (name, v, lo, hi) in [
                ("wheel_diameter_mm", h.wheel_diameter_mm, 10.0, 2000.0),
                ("counts_per_rev", h.counts_per_rev, 1.0, 1e7),
                ("max_speed_rpm", h.max_speed_rpm, 0.1, 3000.0),
                ("max_accel_rpm_s", h.max_accel_rpm_s, 0.1, 100_000.0),
                (
                    "registers.target_speed_unit_rpm",
                    h.registers.target_speed_unit_rpm,
                    1e-4,
                    1e4,
                ),
                (
                    "registers.actual_speed_unit_rpm",
                    h.registers.actual_speed_unit_rpm,
                    1e-4,
                    1e4,
                ),
            ] {
                range(&format!("{k}.{name}"), v, lo, hi, e);
            }
        }
    }

    /// `[hardware.roll]`: angle limits in order, speed, motor id, on the profile's CAN bus.
    fn validate_roll(&self, e: &mut Vec<Invalid>) {
        let r = &self.roll;
        range_ordered(
            "hardware.roll.min_angle_deg",
            r.min_angle_deg,
            "hardware.roll.max_angle_deg",
            r.max_angle_deg,
            (-36_000.0, 36_000.0),
            e,
        );
        range(
            "hardware.roll.max_speed_dps",
            r.max_speed_dps,
            0.1,
            65_535.0,
            e,
        );
        range("hardware.roll.motor_id", r.motor_id as f64, 1.0, 32.0, e);
        if r.bus != self.can.name {
            e.push(invalid(
                "hardware.roll.bus",
                format!(
                    "hardware.roll.bus {:?} is not the profile's CAN bus {:?}",
                    r.bus, self.can.name
                ),
            ));
        }
    }

    /// `[hardware.cutter]`'s top speed and `[hardware.gimbal]`'s tilt limits.
    fn validate_cutter_gimbal(&self, e: &mut Vec<Invalid>) {
        range(
            "hardware.cutter.max_speed_rpm",
            self.cutter.max_speed_rpm,
            1.0,
            65_535.0,
            e,
        );
        let g = &self.gimbal;
        range_ordered(
            "hardware.gimbal.min_tilt_deg",
            g.min_tilt_deg,
            "hardware.gimbal.max_tilt_deg",
            g.max_tilt_deg,
            (-180.0, 180.0),
            e,
        );
    }
}

/// A pair of limits: each within `bounds`, then the upper above the lower.
fn range_ordered(
    key_lo: &str,
    lo: f64,
    key_hi: &str,
    hi: f64,
    bounds: (f64, f64),
    e: &mut Vec<Invalid>,
) {
    range(key_lo, lo, bounds.0, bounds.1, e);
    range(key_hi, hi, bounds.0, bounds.1, e);
    ordered(key_lo, lo, key_hi, hi, e);
}

/// A linear actuator under `key` (the press, an arm joint's): stroke limits in order, speed,
/// register scalings.
fn validate_actuator(k: &str, a: &ActuatorConfig, e: &mut Vec<Invalid>) {
    range_ordered(
        &format!("{k}.min_stroke_mm"),
        a.min_stroke_mm,
        &format!("{k}.max_stroke_mm"),
        a.max_stroke_mm,
        (0.0, 5000.0),
        e,
    );
    range(
        &format!("{k}.max_speed_mm_s"),
        a.max_speed_mm_s,
        0.01,
        1000.0,
        e,
    );
    range(
        &format!("{k}.registers.position_unit_mm"),
        a.registers.position_unit_mm,
        1e-6,
        100.0,
        e,
    );
    range(
        &format!("{k}.registers.speed_unit_mm_s"),
        a.registers.speed_unit_mm_s,
        1e-6,
        100.0,
        e,
    );
}

/// One `[[hardware.arm_pitch]]` joint under `k`: its actuator, link lengths, angle range
/// and park angle, and that the actuator's stroke reaches both ends of the range.
fn validate_arm_joint(k: &str, j: &ArmJointConfig, e: &mut Vec<Invalid>) {
    validate_actuator(&format!("{k}.actuator"), &j.actuator, e);
    range(&format!("{k}.m_mm"), j.m_mm, 1.0, 5000.0, e);
    range(&format!("{k}.n_mm"), j.n_mm, 1.0, 5000.0, e);
    range_ordered(
        &format!("{k}.min_angle_deg"),
        j.min_angle_deg,
        &format!("{k}.max_angle_deg"),
        j.max_angle_deg,
        (-180.0, 180.0),
        e,
    );
    range(
        &format!("{k}.park_deg"),
        j.park_deg,
        j.min_angle_deg,
        j.max_angle_deg,
        e,
    );
    let lo = j.phi_deg + j.min_angle_deg;
    let hi = j.phi_deg + j.max_angle_deg;
    if lo <= 0.0 || hi >= 180.0 {
        e.push(invalid(
            format!("{k}.phi_deg"),
            format!(
                "{k}: phi_deg + joint angle must stay within 0..180° over the joint range, \
                 found {lo:.1}..{hi:.1}°"
            ),
        ));
        return;
    }
    for (name, angle) in [
        ("min_angle_deg", j.min_angle_deg),
        ("max_angle_deg", j.max_angle_deg),
    ] {
        let s = crate::hw::arm::geometry::stroke_for_angle_mm(j, angle);
        if s < j.actuator.min_stroke_mm - 1e-6 || s > j.actuator.max_stroke_mm + 1e-6 {
            e.push(invalid(
                format!("{k}.{name}"),
                format!(
                    "{k}.{name} = {angle}° needs an actuator stroke of {s:.1} mm, outside \
                     the actuator's {}..{} mm",
                    j.actuator.min_stroke_mm, j.actuator.max_stroke_mm
                ),
            ));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_hardware_is_valid() {
        assert!(HardwareConfig::default().validate().is_empty());
    }
}
