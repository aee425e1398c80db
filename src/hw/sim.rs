//! The simulated SCR robot: Modbus RTU slaves and an SLCAN adapter with an RMD-X motor that
//! speak the same bytes as the real devices, over pty pairs (or any byte stream). Motion takes
//! time (wheel acceleration, actuator and gimbal speed, roll speed limit), encoders count, and
//! faults can be injected per device: no answer, garbage, CRC errors, fault bits,
//! over-current, a slipping wheel, frozen (stale) values. Every drive-side watchdog the devices
//! are given is honoured (hub/actuator/cutter comm-timeout registers, the RMD-X 0xB3 timeout).
//! The register maps come from the same profile the drivers read. Randomness (garbage bytes)
//! is a seeded generator; the physics step is fixed (5 ms).

use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

use super::arm::geometry::stroke_for_angle_mm;
use super::can::{slcan_decode, slcan_encode, CanFrame};
use super::devices::{
    RMD_ABS_POSITION, RMD_COMM_TIMEOUT, RMD_MOTOR_OFF, RMD_STATUS1, RMD_STATUS2, RMD_STOP,
};
use crate::profile::hardware::{
    ActuatorConfig, ArmJointConfig, CutterConfig, GimbalConfig, HardwareConfig, HubConfig,
};

/// ZLAC8015D "communication offline time" register (ms, 0 = off): on expiry both channels
/// decelerate to 0 and the drive stays disabled until an enable control word arrives.
pub const ZLAC_COMM_TIMEOUT_REG: u16 = 0x2000;

/// Physics step of the simulated devices.
pub const SIM_STEP: Duration = Duration::from_millis(5);

/// The longest stretch of time [`SimWorld::advance_to_now`] replays in one call.
const MAX_CATCH_UP_S: f64 = 1.0;

/// A fault to inject into one simulated device.
#[derive(Debug, Clone, PartialEq)]
pub enum SimFault {
    /// The device's link is cut: it neither hears nor answers (its own watchdog runs).
    Silent,
    /// It answers with random bytes.
    Garbage,
    /// Its answers carry a wrong CRC.
    BadCrc,
    /// Fault bits set in its status word (left channel for hub drivers).
    FaultBits(u16),
    /// Current far above normal, with the over-current bit where the map has one.
    OverCurrent,
    /// Hub drivers: the left wheel's encoder counts `factor` times its true travel.
    SlipLeft(f64),
    /// It keeps answering well-formed frames, but with the values frozen at the moment the
    /// fault was injected (encoders, speed, position stop changing; the physics goes on).
    Stale,
    /// It obeys every frame and answers its polls, but its reply to a stop frame (a hub
    /// driver's e-stop word, an actuator's stop word) is lost on the line.
    StopReplyLost,
}

pub fn modbus_crc(data: &[u8]) -> u16 {
    crc::Crc::<u16>::new(&crc::CRC_16_MODBUS).checksum(data)
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Hub,
    Actuator,
    Gimbal,
    Cutter,
}

/// One simulated Modbus slave: a register file plus the behaviour behind it.
struct SimSlave {
    name: String,
    kind: Kind,
    regs: BTreeMap<u16, u16>,
    faults: Vec<SimFault>,
    /// Hub: per channel (actual rpm ×1.0, true counts, enabled, estopped).
    hub: [HubChannel; 2],
    hub_enabled: bool,
    /// Actuator / gimbal / cutter physical value (mm, deg, rpm) and moving flag.
    value: f64,
    moving: bool,
    since_traffic_s: f64,
    /// The register file as it was when `Stale` was injected (reads answer from it).
    frozen: Option<BTreeMap<u16, u16>>,
}

#[derive(Debug, Clone, Copy, Default)]
struct HubChannel {
    rpm: f64,
    counts: f64,
}

/// The whole simulated robot's state, shared by the bus tasks and the physics task.
pub struct SimWorld {
    hw: HardwareConfig,
    /// (bus name, slave id) → slave.
    slaves: HashMap<(String, u8), SimSlave>,
    roll: SimRoll,
    rng: ChaCha8Rng,
    /// Emulate the wire time of each frame at this baud rate (None: as fast as the pty).
    pub emulate_baud: Option<u32>,
    pub transactions: u64,
    /// Every register write that reached a simulated slave, and every CAN frame to the
    /// motor, while `record_bus` is on (off by default: `sim-hw` runs for hours).
    pub bus_log: Vec<BusEvent>,
    /// The same events with the time they arrived (seconds since the world was created).
    pub timed_bus_log: Vec<(f64, BusEvent)>,
    pub record_bus: bool,
    /// The world's monotonic clock starts here.
    start: Instant,
    /// How far (seconds on that clock) the physics has been advanced by [`Self::advance_to_now`].
    stepped_to_s: f64,
}

/// What reached a simulated device, decoded from the bytes on its bus.
#[derive(Debug, Clone, PartialEq)]
pub enum BusEvent {
    Write {
        device: String,
        addr: u16,
        value: u16,
    },
    Can(CanFrame),
}

#[derive(Debug, Clone, Default)]
struct SimRoll {
    angle_deg: f64,
    target_deg: f64,
    speed_limit_dps: f64,
    speed_dps: f64,
    running: bool,
    temperature_c: f64,
    current_a: f64,
    faults: Vec<SimFault>,
    /// Last 0xB3 value it was given (ms; 0 = off), None before any.
    comm_timeout_ms: Option<u32>,
    /// Seconds since the last CAN frame addressed to the motor.
    since_frame_s: f64,
    /// The motor as it was when `Stale` was injected (status replies repeat it).
    frozen: Option<Box<SimRoll>>,
}

impl SimRoll {
    /// The roll motor (CAN): turns to its target at its speed limit; a lapsed frame
    /// watchdog stops it and holds the angle until a new motion command.
    fn step(&mut self, dt_s: f64) {
        self.since_frame_s += dt_s;
        if let Some(ms) = self.comm_timeout_ms.filter(|ms| *ms > 0) {
            if self.running && self.since_frame_s * 1000.0 > f64::from(ms) {
                // Comm interruption: stop and hold until a new motion command.
                self.running = false;
                self.target_deg = self.angle_deg;
            }
        }
        if self.running {
            let step = self.speed_limit_dps * dt_s;
            let before = self.angle_deg;
            self.angle_deg += (self.target_deg - self.angle_deg).clamp(-step, step);
            self.speed_dps = (self.angle_deg - before) / dt_s.max(1e-9);
        } else {
            self.speed_dps = 0.0;
        }
        self.current_a = if self.faults.contains(&SimFault::OverCurrent) {
            30.0
        } else if self.speed_dps.abs() > 0.0 {
            1.2
        } else {
            0.2
        };
    }
}

impl SimWorld {
    pub fn new(hw: &HardwareConfig, seed: u64) -> SimWorld {
        let mut slaves = HashMap::new();
        for h in &hw.hubs {
            let r = &h.registers;
            let mut regs = BTreeMap::new();
            for a in [
                r.mode,
                r.control,
                r.accel_time_left,
                r.accel_time_right,
                r.decel_time_left,
                r.decel_time_right,
                r.target_speed_left,
                r.target_speed_right,
                r.actual_speed_left,
                r.actual_speed_right,
                r.fault_left,
                r.fault_right,
                r.encoder_left_hi,
                r.encoder_left_hi + 1,
                r.encoder_right_hi,
                r.encoder_right_hi + 1,
            ] {
                regs.insert(a, 0);
            }
            for a in r.accel_time_left..=r.decel_time_right {
                regs.insert(a, 500);
            }
            if let Some(a) = hub_watchdog_reg(h) {
                regs.insert(a, 0);
            }
            slaves.insert(
                (h.bus.clone(), h.slave),
                SimSlave::new(&h.name, Kind::Hub, regs),
            );
        }
        // The press starts retracted; each arm joint at its park angle, as a crew leaves the
        // arm: a retracted arm actuator would put the joint outside its limits, where the
        // gate refuses every jog.
        let mut actuators = vec![(&hw.press, hw.press.min_stroke_mm.max(0.0))];
        actuators.extend(
            hw.arm_pitch
                .iter()
                .map(|j| (&j.actuator, parked_stroke_mm(j))),
        );
        for (a, start_mm) in actuators {
            let r = &a.registers;
            let mut regs = BTreeMap::new();
            for x in [
                r.control,
                r.target_position_hi,
                r.target_position_hi + 1,
                r.speed,
                r.actual_position_hi,
                r.actual_position_hi + 1,
                r.fault,
                r.current,
            ] {
                regs.insert(x, 0);
            }
            if let Some(x) = r.comm_timeout {
                regs.insert(x, 0);
            }
            let counts = (start_mm / r.position_unit_mm).round().max(0.0) as u32;
            for hi in [r.target_position_hi, r.actual_position_hi] {
                regs.insert(hi, (counts >> 16) as u16);
                regs.insert(hi + 1, (counts & 0xFFFF) as u16);
            }
            let mut slave = SimSlave::new(&a.name, Kind::Actuator, regs);
            slave.value = start_mm;
            slaves.insert((a.bus.clone(), a.slave), slave);
        }
        let g = &hw.gimbal;
        let regs = [g.reg_target, g.reg_actual, g.reg_fault]
            .into_iter()
            .map(|a| (a, 0))
            .collect();
        slaves.insert(
            (g.bus.clone(), g.slave),
            SimSlave::new(&g.name, Kind::Gimbal, regs),
        );
        let c = &hw.cutter;
        let mut regs: BTreeMap<u16, u16> = [
            c.reg_enable,
            c.reg_speed,
            c.reg_actual_speed,
            c.reg_fault,
            c.reg_current,
        ]
        .into_iter()
        .map(|a| (a, 0))
        .collect();
        if let Some(a) = c.comm_timeout {
            regs.insert(a, 0);
        }
        slaves.insert(
            (c.bus.clone(), c.slave),
            SimSlave::new(&c.name, Kind::Cutter, regs),
        );
        SimWorld {
            hw: hw.clone(),
            slaves,
            roll: SimRoll {
                temperature_c: 30.0,
                ..SimRoll::default()
            },
            rng: ChaCha8Rng::seed_from_u64(seed),
            emulate_baud: None,
            transactions: 0,
            bus_log: Vec::new(),
            timed_bus_log: Vec::new(),
            record_bus: false,
            start: Instant::now(),
            stepped_to_s: 0.0,
        }
    }

    /// Seconds since this world was created (monotonic).
    pub fn now_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn log_event(&mut self, ev: BusEvent) {
        if self.record_bus {
            let t = self.now_s();
            self.timed_bus_log.push((t, ev.clone()));
            self.bus_log.push(ev);
        }
    }

    /// The hardware section this world simulates.
    pub fn hardware(&self) -> &HardwareConfig {
        &self.hw
    }

    /// Names of every simulated device: hubs, press, arm joints, gimbal, cutter, roll motor.
    pub fn device_names(&self) -> Vec<String> {
        let hw = &self.hw;
        let mut v: Vec<String> = hw.hubs.iter().map(|h| h.name.clone()).collect();
        v.push(hw.press.name.clone());
        v.extend(hw.arm_pitch.iter().map(|j| j.actuator.name.clone()));
        v.push(hw.gimbal.name.clone());
        v.push(hw.cutter.name.clone());
        v.push(hw.roll.name.clone());
        v
    }

    /// Whether a hub driver is enabled (None: no such hub).
    pub fn hub_enabled(&self, device: &str) -> Option<bool> {
        self.slaves
            .values()
            .find(|s| s.name == device && s.kind == Kind::Hub)
            .map(|s| s.hub_enabled)
    }

    /// Whether the cutter's enable register is set.
    pub fn cutter_enabled(&self) -> bool {
        let c = &self.hw.cutter;
        self.slaves
            .get(&(c.bus.clone(), c.slave))
            .is_some_and(|s| s.reg(c.reg_enable) != 0)
    }

    /// The watchdog (comm-loss timeout, ms) a device was last given: `None` for an unknown
    /// device, `Some(None)` for one without a watchdog, `Some(Some(0))` when off / never set.
    pub fn watchdog_ms(&self, device: &str) -> Option<Option<u32>> {
        let hw = &self.hw;
        if device == hw.roll.name {
            return Some(Some(self.roll.comm_timeout_ms.unwrap_or(0)));
        }
        let s = self.slaves.values().find(|s| s.name == device)?;
        let reg = match s.kind {
            Kind::Hub => hw
                .hubs
                .iter()
                .find(|h| h.name == device)
                .and_then(hub_watchdog_reg),
            Kind::Actuator => std::iter::once(&hw.press)
                .chain(hw.arm_pitch.iter().map(|j| &j.actuator))
                .find(|a| a.name == device)
                .and_then(|a| a.registers.comm_timeout),
            Kind::Cutter => hw.cutter.comm_timeout,
            Kind::Gimbal => None,
        };
        Some(reg.map(|a| u32::from(s.reg(a))))
    }

    fn slave_by_name(&mut self, name: &str) -> Option<&mut SimSlave> {
        self.slaves.values_mut().find(|s| s.name == name)
    }

    pub fn inject(&mut self, device: &str, fault: SimFault) -> bool {
        if device == self.hw.roll.name {
            let r = &mut self.roll;
            if fault == SimFault::Stale && r.frozen.is_none() {
                let mut snap = r.clone();
                snap.frozen = None;
                r.frozen = Some(Box::new(snap));
            }
            r.faults.push(fault);
            return true;
        }
        match self.slave_by_name(device) {
            Some(s) => {
                if fault == SimFault::Stale && s.frozen.is_none() {
                    s.frozen = Some(s.regs.clone());
                }
                s.faults.push(fault);
                true
            }
            None => false,
        }
    }

    pub fn clear_faults(&mut self, device: &str) {
        if device == self.hw.roll.name {
            self.roll.faults.clear();
            self.roll.frozen = None;
        } else if let Some(s) = self.slave_by_name(device) {
            s.faults.clear();
            s.frozen = None;
        }
    }

    /// True wheel speed (rpm, channel as wired) of a hub driver, for tests.
    pub fn hub_rpm(&self, device: &str) -> Option<[f64; 2]> {
        self.slaves
            .values()
            .find(|s| s.name == device)
            .map(|s| [s.hub[0].rpm, s.hub[1].rpm])
    }

    /// Physical value of an actuator (mm), gimbal (deg) or cutter (rpm), for tests.
    pub fn value(&self, device: &str) -> Option<f64> {
        if device == self.hw.roll.name {
            return Some(self.roll.angle_deg);
        }
        self.slaves
            .values()
            .find(|s| s.name == device)
            .map(|s| s.value)
    }

    /// Advance the physics to the world's clock in steps of at most [`SIM_STEP`]. Called by
    /// the physics task and before every answer on a bus, so the encoders a driver reads
    /// always reflect the time that passed, however late the physics task was scheduled on
    /// a loaded machine (a starved task otherwise left the counts frozen for several polls,
    /// and the driver's plausibility check rightly called that stale answers and stopped).
    /// A gap over [`MAX_CATCH_UP_S`] (a suspended process) is skipped, not replayed.
    pub fn advance_to_now(&mut self) {
        let now = self.now_s();
        let behind = now - self.stepped_to_s;
        let mut left = behind.min(MAX_CATCH_UP_S);
        let step_s = SIM_STEP.as_secs_f64();
        while left > 1e-9 {
            let dt = left.min(step_s);
            self.step(dt);
            left -= dt;
        }
        self.stepped_to_s = now;
    }

    /// Advance the physics by `dt_s`.
    pub fn step(&mut self, dt_s: f64) {
        let hw = self.hw.clone();
        for ((bus, slave), s) in self.slaves.iter_mut() {
            s.since_traffic_s += dt_s;
            match s.kind {
                Kind::Hub => {
                    if let Some(h) = hw.hubs.iter().find(|h| &h.bus == bus && h.slave == *slave) {
                        step_hub(s, h, dt_s);
                    }
                }
                Kind::Actuator => {
                    let mut all = vec![&hw.press];
                    all.extend(hw.arm_pitch.iter().map(|j| &j.actuator));
                    if let Some(a) = all.into_iter().find(|a| &a.bus == bus && a.slave == *slave) {
                        step_actuator(s, a, dt_s);
                    }
                }
                Kind::Gimbal => step_gimbal(s, &hw.gimbal, dt_s),
                Kind::Cutter => step_cutter(s, &hw.cutter, dt_s),
            }
        }
        self.roll.step(dt_s);
    }

    /// Answer one complete Modbus RTU request frame (CRC checked by the caller).
    fn modbus_answer(&mut self, bus: &str, frame: &[u8]) -> Option<Vec<u8>> {
        let slave_id = frame[0];
        let fc = frame[1];
        let hw = self.hw.clone();
        let s = self.slaves.get_mut(&(bus.to_string(), slave_id))?;
        // Silent is a cut link: the device hears nothing either, so its watchdog runs.
        if s.faults.contains(&SimFault::Silent) {
            return None;
        }
        s.since_traffic_s = 0.0;
        let be = |i: usize| u16::from_be_bytes([frame[i], frame[i + 1]]);
        let mut pdu = vec![slave_id];
        match fc {
            0x03 => {
                let (addr, count) = (be(2), be(4));
                let mut words = Vec::new();
                // Stale: the values read are the ones frozen when the fault was injected.
                let regs = s.frozen.as_ref().unwrap_or(&s.regs);
                for a in addr..addr.saturating_add(count) {
                    match regs.get(&a) {
                        Some(w) => words.push(*w),
                        None => {
                            pdu.extend([0x83, 0x02]);
                            return Some(pdu);
                        }
                    }
                }
                pdu.extend([0x03, (2 * count) as u8]);
                for w in words {
                    pdu.extend(w.to_be_bytes());
                }
            }
            0x06 | 0x10 => {
                let addr = be(2);
                let values: Vec<u16> = if fc == 0x06 {
                    vec![be(4)]
                } else {
                    let n = be(4) as usize;
                    // Register count and byte count must agree (never index past the frame).
                    if usize::from(frame[6]) != 2 * n || frame.len() < 7 + 2 * n {
                        pdu.extend([fc | 0x80, 0x03]);
                        return Some(pdu);
                    }
                    (0..n).map(|i| be(7 + 2 * i)).collect()
                };
                for (i, _) in values.iter().enumerate() {
                    if !s.regs.contains_key(&(addr + i as u16)) {
                        pdu.extend([fc | 0x80, 0x02]);
                        return Some(pdu);
                    }
                }
                let mut stop = false;
                for (i, v) in values.iter().enumerate() {
                    stop |= s.write(&hw, addr + i as u16, *v);
                }
                let reply_lost = stop && s.faults.contains(&SimFault::StopReplyLost);
                let device = s.name.clone();
                for (i, v) in values.iter().enumerate() {
                    self.log_event(BusEvent::Write {
                        device: device.clone(),
                        addr: addr + i as u16,
                        value: *v,
                    });
                }
                if reply_lost {
                    return None;
                }
                pdu.extend(&frame[1..6]);
                if fc == 0x06 {
                    pdu.truncate(6);
                }
            }
            _ => {
                pdu.extend([fc | 0x80, 0x01]);
            }
        }
        Some(pdu)
    }

    fn corrupt(&mut self, bus: &str, slave_id: u8, mut reply: Vec<u8>) -> Vec<u8> {
        let faults = self
            .slaves
            .get(&(bus.to_string(), slave_id))
            .map(|s| s.faults.clone())
            .unwrap_or_default();
        if faults.contains(&SimFault::Garbage) {
            let n = self.rng.gen_range(3..12);
            return (0..n).map(|_| self.rng.gen()).collect();
        }
        let crc = modbus_crc(&reply);
        let crc = if faults.contains(&SimFault::BadCrc) {
            crc ^ 0x5A5A
        } else {
            crc
        };
        reply.extend(crc.to_le_bytes());
        reply
    }

    /// Handle one CAN frame to the roll motor; returns its reply.
    fn can_answer(&mut self, f: &CanFrame) -> Option<CanFrame> {
        let current_unit_a = self.hw.roll.current_unit_a;
        let cfg = &self.hw.roll;
        let cmd_id = u32::from(cfg.command_base_id) + u32::from(cfg.motor_id);
        let reply_id = u32::from(cfg.reply_base_id) + u32::from(cfg.motor_id);
        if f.id != cmd_id || f.len < 1 {
            return None;
        }
        self.log_event(BusEvent::Can(*f));
        let r = &mut self.roll;
        // Silent is a cut link: the motor hears nothing either, so its watchdog runs.
        if r.faults.contains(&SimFault::Silent) {
            return None;
        }
        r.since_frame_s = 0.0;
        let d = f.data;
        match d[0] {
            RMD_COMM_TIMEOUT => {
                r.comm_timeout_ms = Some(u32::from_le_bytes([d[4], d[5], d[6], d[7]]));
            }
            RMD_ABS_POSITION => {
                r.speed_limit_dps = f64::from(u16::from_le_bytes([d[2], d[3]]));
                r.target_deg = f64::from(i32::from_le_bytes([d[4], d[5], d[6], d[7]])) / 100.0;
                r.running = true;
            }
            RMD_STOP | RMD_MOTOR_OFF => {
                r.running = false;
                r.target_deg = r.angle_deg;
            }
            RMD_STATUS2 | RMD_STATUS1 => {}
            _ => return None,
        }
        let mut out = [0u8; 8];
        out[0] = d[0];
        if d[0] == RMD_COMM_TIMEOUT {
            out = d;
        }
        let garbage = r.faults.contains(&SimFault::Garbage);
        // Stale: the status fields repeat the motor as it was when the fault was injected.
        let r: &SimRoll = r.frozen.as_deref().unwrap_or(r);
        if d[0] == RMD_STATUS1 {
            out[1] = r.temperature_c.round() as i8 as u8;
            out[4..6].copy_from_slice(&480u16.to_le_bytes());
            let flags = r.faults.iter().fold(0u16, |a, f| match f {
                SimFault::FaultBits(b) => a | b,
                SimFault::OverCurrent => a | 0x0010,
                _ => a,
            });
            out[6..8].copy_from_slice(&flags.to_le_bytes());
        }
        if matches!(d[0], RMD_STATUS2 | RMD_ABS_POSITION) {
            out[1] = r.temperature_c.round() as i8 as u8;
            let cur = (r.current_a / current_unit_a).round() as i16;
            out[2..4].copy_from_slice(&cur.to_le_bytes());
            out[4..6].copy_from_slice(&(r.speed_dps.round() as i16).to_le_bytes());
            out[6..8].copy_from_slice(&(r.angle_deg.round() as i16).to_le_bytes());
        }
        if garbage {
            out = self.rng.gen();
        }
        Some(CanFrame::new(reply_id, &out))
    }
}

/// The stroke at which an arm joint stands at its park angle (`park_deg`, kept within the
/// limits), within the actuator's travel.
fn parked_stroke_mm(j: &ArmJointConfig) -> f64 {
    let angle = j.park_deg.clamp(j.min_angle_deg, j.max_angle_deg);
    stroke_for_angle_mm(j, angle).clamp(j.actuator.min_stroke_mm, j.actuator.max_stroke_mm)
}

impl SimSlave {
    fn new(name: &str, kind: Kind, regs: BTreeMap<u16, u16>) -> SimSlave {
        SimSlave {
            name: name.to_string(),
            kind,
            regs,
            faults: Vec::new(),
            hub: [HubChannel::default(); 2],
            hub_enabled: false,
            value: 0.0,
            moving: false,
            since_traffic_s: 0.0,
            frozen: None,
        }
    }

    fn reg(&self, a: u16) -> u16 {
        self.regs.get(&a).copied().unwrap_or(0)
    }

    /// Store one register write and act on it; whether it was a stop frame (a hub driver's
    /// e-stop word, an actuator's stop word).
    fn write(&mut self, hw: &HardwareConfig, addr: u16, v: u16) -> bool {
        self.regs.insert(addr, v);
        match self.kind {
            Kind::Hub => {
                let Some(h) = hw.hubs.iter().find(|h| h.name == self.name) else {
                    return false;
                };
                let r = &h.registers;
                if addr == r.control {
                    if v == r.cmd_enable {
                        self.hub_enabled = true;
                    } else if v == r.cmd_disable {
                        self.hub_enabled = false;
                    } else if v == r.cmd_estop {
                        self.hub_enabled = false;
                        for c in &mut self.hub {
                            c.rpm = 0.0;
                        }
                        return true;
                    }
                }
                false
            }
            Kind::Actuator => {
                let mut all = vec![&hw.press];
                all.extend(hw.arm_pitch.iter().map(|j| &j.actuator));
                let Some(a) = all.into_iter().find(|a| a.name == self.name) else {
                    return false;
                };
                if addr == a.registers.control {
                    self.moving = v == a.registers.cmd_move;
                    return v == a.registers.cmd_stop;
                }
                false
            }
            Kind::Gimbal | Kind::Cutter => false,
        }
    }
}

/// A ZLAC-style hub: both wheels ramp to their set-points, encoders count, a lapsed
/// watchdog disables the drive.
fn step_hub(s: &mut SimSlave, h: &HubConfig, dt_s: f64) {
    let r = &h.registers;
    let timeout_ms = hub_watchdog_reg(h).map_or(0, |a| s.reg(a));
    if timeout_ms > 0 && s.since_traffic_s * 1000.0 > f64::from(timeout_ms) {
        // ZLAC: offline → ramp down at the decel time, disabled until enabled.
        s.hub_enabled = false;
    }
    let targets = [r.target_speed_left, r.target_speed_right];
    let accel = [r.accel_time_left, r.accel_time_right];
    let decel = [r.decel_time_left, r.decel_time_right];
    let slip = s.faults.iter().find_map(|f| match f {
        SimFault::SlipLeft(k) => Some(*k),
        _ => None,
    });
    for ch in 0..2 {
        let target = if s.hub_enabled {
            f64::from(s.reg(targets[ch]) as i16) * r.target_speed_unit_rpm
        } else {
            0.0
        };
        // Accel / decel time registers: ms between 0 and 3000 rpm (ZLAC
        // convention); decel while the speed's magnitude goes down.
        let slowing = s.hub[ch].rpm != 0.0 && (target - s.hub[ch].rpm) * s.hub[ch].rpm < 0.0;
        let reg = if slowing { decel[ch] } else { accel[ch] };
        let t_ms = f64::from(s.reg(reg).max(1));
        let rate = 3000.0 / (t_ms / 1000.0);
        let c = &mut s.hub[ch];
        let step = rate * dt_s;
        let next = c.rpm + (target - c.rpm).clamp(-step, step);
        // Slowing through zero stops at zero for this step (then accelerates).
        c.rpm = if slowing && next * c.rpm < 0.0 {
            0.0
        } else {
            next
        };
        let k = if ch == 0 { slip.unwrap_or(1.0) } else { 1.0 };
        c.counts += c.rpm / 60.0 * h.counts_per_rev * dt_s * k;
        let v = (c.rpm / r.actual_speed_unit_rpm).round() as i16 as u16;
        let cnt = c.counts.round() as i64 as i32 as u32;
        let (sp, hi) = if ch == 0 {
            (r.actual_speed_left, r.encoder_left_hi)
        } else {
            (r.actual_speed_right, r.encoder_right_hi)
        };
        s.regs.insert(sp, v);
        s.regs.insert(hi, (cnt >> 16) as u16);
        s.regs.insert(hi + 1, (cnt & 0xFFFF) as u16);
    }
    let (fl, _) = fault_word(&s.faults, 0x0004);
    s.regs.insert(r.fault_left, fl);
}

/// A linear actuator: moves to its target at its set speed, stops when its link lapses.
fn step_actuator(s: &mut SimSlave, a: &ActuatorConfig, dt_s: f64) {
    let r = &a.registers;
    let timeout_ms = r.comm_timeout.map_or(0, |x| s.reg(x));
    if timeout_ms > 0 && s.since_traffic_s * 1000.0 > f64::from(timeout_ms) {
        s.moving = false;
    }
    let target = f64::from(
        (u32::from(s.reg(r.target_position_hi)) << 16) | u32::from(s.reg(r.target_position_hi + 1)),
    ) * r.position_unit_mm;
    let speed = f64::from(s.reg(r.speed)) * r.speed_unit_mm_s;
    if s.moving {
        let step = speed * dt_s;
        s.value += (target - s.value).clamp(-step, step);
        if (target - s.value).abs() < 1e-9 {
            s.moving = false;
        }
    }
    let counts = (s.value / r.position_unit_mm).round().max(0.0) as u32;
    s.regs.insert(r.actual_position_hi, (counts >> 16) as u16);
    s.regs
        .insert(r.actual_position_hi + 1, (counts & 0xFFFF) as u16);
    let (fl, over_current) = fault_word(&s.faults, 0x0001);
    let amps = match (over_current, s.moving) {
        (true, _) => 25.0,
        (false, true) => 1.5,
        (false, false) => 0.1,
    };
    s.regs.insert(r.fault, fl);
    s.regs
        .insert(r.current, (amps / r.current_unit_a).round() as u16);
}

/// The gimbal: tilts to its target at 30 °/s.
fn step_gimbal(s: &mut SimSlave, g: &GimbalConfig, dt_s: f64) {
    let target = f64::from(s.reg(g.reg_target) as i16) * g.angle_unit_deg;
    let step = 30.0 * dt_s;
    s.value += (target - s.value).clamp(-step, step);
    s.regs.insert(
        g.reg_actual,
        (s.value / g.angle_unit_deg).round() as i16 as u16,
    );
    // The gimbal has no current sensing: an over-current shows as nothing.
    let (fl, _) = fault_word(&s.faults, 0);
    s.regs.insert(g.reg_fault, fl);
}

/// The cutter's motor: spins up to its set speed while enabled, off when its link lapses.
fn step_cutter(s: &mut SimSlave, c: &CutterConfig, dt_s: f64) {
    let timeout_ms = c.comm_timeout.map_or(0, |x| s.reg(x));
    if timeout_ms > 0 && s.since_traffic_s * 1000.0 > f64::from(timeout_ms) {
        s.regs.insert(c.reg_enable, 0);
    }
    let target = if s.reg(c.reg_enable) != 0 {
        f64::from(s.reg(c.reg_speed))
    } else {
        0.0
    };
    let step = 6000.0 * dt_s;
    s.value += (target - s.value).clamp(-step, step);
    s.regs
        .insert(c.reg_actual_speed, s.value.round().max(0.0) as u16);
    let (fl, over_current) = fault_word(&s.faults, 0x0001);
    let amps = if over_current {
        40.0
    } else {
        s.value / 3000.0 * 20.0
    };
    s.regs.insert(c.reg_fault, fl);
    s.regs
        .insert(c.reg_current, (amps / c.current_unit_a).round() as u16);
}

/// A device's fault register under the injected faults: their bits, and
/// `over_current_bit` when an over-current is injected (also returned as a flag, for the
/// current reading).
fn fault_word(faults: &[SimFault], over_current_bit: u16) -> (u16, bool) {
    faults.iter().fold((0, false), |(bits, over), f| match f {
        SimFault::FaultBits(b) => (bits | b, over),
        SimFault::OverCurrent => (bits | over_current_bit, true),
        _ => (bits, over),
    })
}

/// The register a hub driver's comm-loss watchdog lives in: the profile's, else the
/// ZLAC8015D's "communication offline time" (0x2000), which that drive always has.
fn hub_watchdog_reg(h: &crate::profile::hardware::HubConfig) -> Option<u16> {
    h.registers
        .comm_timeout
        .or((h.model == "zlac8015d").then_some(ZLAC_COMM_TIMEOUT_REG))
}

/// Shared handle on the simulated world, for tests and `sim-hw`.
#[derive(Clone)]
pub struct SimHandle {
    pub world: Arc<Mutex<SimWorld>>,
}

impl SimHandle {
    pub fn new(hw: &HardwareConfig, seed: u64) -> SimHandle {
        SimHandle {
            world: Arc::new(Mutex::new(SimWorld::new(hw, seed))),
        }
    }

    fn with<T>(&self, f: impl FnOnce(&mut SimWorld) -> T) -> T {
        // A panic while holding the lock would already have failed a test; recover the data.
        let mut g = self.world.lock().unwrap_or_else(|p| p.into_inner());
        f(&mut g)
    }

    pub fn inject(&self, device: &str, fault: SimFault) -> bool {
        self.with(|w| w.inject(device, fault))
    }

    pub fn clear_faults(&self, device: &str) {
        self.with(|w| w.clear_faults(device))
    }

    pub fn hub_rpm(&self, device: &str) -> Option<[f64; 2]> {
        self.with(|w| w.hub_rpm(device))
    }

    pub fn value(&self, device: &str) -> Option<f64> {
        self.with(|w| w.value(device))
    }

    /// Take the log of writes and CAN frames that reached the simulated devices.
    pub fn record_bus(&self, on: bool) {
        self.with(|w| w.record_bus = on)
    }

    pub fn take_bus_log(&self) -> Vec<BusEvent> {
        self.with(|w| std::mem::take(&mut w.bus_log))
    }

    /// Take the same log with each event's time (seconds since the world was created).
    /// The two logs are kept apart: each take drains only its own.
    pub fn take_timed_bus_log(&self) -> Vec<(f64, BusEvent)> {
        self.with(|w| std::mem::take(&mut w.timed_bus_log))
    }

    /// Seconds since the simulated world was created (monotonic).
    pub fn now_s(&self) -> f64 {
        self.with(|w| w.now_s())
    }

    pub fn hub_enabled(&self, device: &str) -> Option<bool> {
        self.with(|w| w.hub_enabled(device))
    }

    pub fn cutter_enabled(&self) -> bool {
        self.with(|w| w.cutter_enabled())
    }

    /// See [`SimWorld::watchdog_ms`].
    pub fn watchdog_ms(&self, device: &str) -> Option<Option<u32>> {
        self.with(|w| w.watchdog_ms(device))
    }

    pub fn device_names(&self) -> Vec<String> {
        self.with(|w| w.device_names())
    }

    pub fn hardware(&self) -> HardwareConfig {
        self.with(|w| w.hw.clone())
    }

    pub fn set_emulate_baud(&self, baud: Option<u32>) {
        self.with(|w| w.emulate_baud = baud)
    }

    /// Step the physics every [`SIM_STEP`] until the handle's world is dropped elsewhere.
    pub fn spawn_physics(&self) -> tokio::task::JoinHandle<()> {
        let h = self.clone();
        tokio::spawn(async move {
            let mut iv = tokio::time::interval(SIM_STEP);
            iv.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                iv.tick().await;
                h.with(|w| w.advance_to_now());
            }
        })
    }

    /// Serve the Modbus slaves of `bus` on a byte stream (the master end of a pty pair).
    pub async fn serve_modbus<T: AsyncRead + AsyncWrite + Unpin>(&self, bus: &str, mut io: T) {
        let mut buf: Vec<u8> = Vec::new();
        let mut tmp = [0u8; 512];
        loop {
            let n = match tokio::time::timeout(Duration::from_millis(20), io.read(&mut tmp)).await {
                Ok(Ok(0)) | Ok(Err(_)) => {
                    // The other side closed (or a pty slave is not open): wait and retry.
                    tokio::time::sleep(Duration::from_millis(20)).await;
                    continue;
                }
                Ok(Ok(n)) => n,
                Err(_) => {
                    // A silent interval ends any partial frame (Modbus RTU framing).
                    buf.clear();
                    continue;
                }
            };
            buf.extend_from_slice(&tmp[..n]);
            while let Some(len) = request_len(&buf) {
                if buf.len() < len {
                    break;
                }
                let frame: Vec<u8> = buf.drain(..len).collect();
                let crc = u16::from_le_bytes([frame[len - 2], frame[len - 1]]);
                if modbus_crc(&frame[..len - 2]) != crc {
                    // A real slave ignores a bad frame; resynchronise on the next silence.
                    buf.clear();
                    break;
                }
                let (reply, baud) = self.with(|w| {
                    w.advance_to_now();
                    w.transactions += 1;
                    let r = w
                        .modbus_answer(bus, &frame[..len - 2])
                        .map(|r| w.corrupt(bus, frame[0], r));
                    (r, w.emulate_baud)
                });
                if let Some(reply) = reply {
                    if let Some(b) = baud {
                        let bits = (frame.len() + reply.len()) as f64 * 10.0;
                        tokio::time::sleep(Duration::from_secs_f64(bits / f64::from(b))).await;
                    }
                    if io.write_all(&reply).await.is_err() {
                        break;
                    }
                    let _ = io.flush().await;
                }
            }
            if buf.len() > 512 {
                buf.clear();
            }
        }
    }

    /// Serve an SLCAN adapter with the roll motor behind it on a byte stream.
    pub async fn serve_slcan<T: AsyncRead + AsyncWrite + Unpin>(&self, mut io: T) {
        let mut buf: Vec<u8> = Vec::new();
        let mut tmp = [0u8; 512];
        let mut open = false;
        loop {
            let n = match io.read(&mut tmp).await {
                Ok(0) | Err(_) => {
                    tokio::time::sleep(Duration::from_millis(20)).await;
                    continue;
                }
                Ok(n) => n,
            };
            buf.extend_from_slice(&tmp[..n]);
            while let Some(end) = buf.iter().position(|b| *b == b'\r') {
                let line: Vec<u8> = buf.drain(..=end).collect();
                let body = &line[..line.len() - 1];
                let mut out: Vec<u8> = Vec::new();
                match body.first() {
                    Some(b'S') | Some(b'C') => {
                        open = body[0] != b'C' && open;
                        out.push(b'\r');
                    }
                    Some(b'O') => {
                        open = true;
                        out.push(b'\r');
                    }
                    Some(b't') | Some(b'T') if open => match slcan_decode(body) {
                        Some(f) => {
                            out.push(b'\r');
                            if let Some(r) = self.with(|w| {
                                w.advance_to_now();
                                w.can_answer(&f)
                            }) {
                                out.extend(slcan_encode(&r).into_bytes());
                            }
                        }
                        None => out.push(0x07),
                    },
                    _ => out.push(0x07),
                }
                if io.write_all(&out).await.is_err() {
                    break;
                }
                let _ = io.flush().await;
            }
            if buf.len() > 1024 {
                buf.clear();
            }
        }
    }
}

/// Length of the RTU request at the front of `buf`, once enough of it is there to tell.
fn request_len(buf: &[u8]) -> Option<usize> {
    let fc = *buf.get(1)?;
    match fc {
        0x01..=0x06 => Some(8),
        0x10 | 0x0F => buf.get(6).map(|n| 9 + *n as usize),
        // Unknown function: take what is there (answered with an exception when CRC fits).
        _ => Some(buf.len().max(4)),
    }
}

/// A simulated robot running on pty pairs: one per RS485 bus and one for the SLCAN adapter.
pub struct SimRobot {
    pub handle: SimHandle,
    /// (bus name, pty path the driver side opens).
    pub rs485_ports: Vec<(String, String)>,
    pub slcan_port: String,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    /// The pty slave ends, held open so the master ends never read EIO between users.
    _held: Vec<tokio_serial::SerialStream>,
}

impl SimRobot {
    /// Start on the current tokio runtime.
    pub fn start(hw: &HardwareConfig, seed: u64) -> std::io::Result<SimRobot> {
        use tokio_serial::SerialPort;
        let handle = SimHandle::new(hw, seed);
        let mut tasks = vec![handle.spawn_physics()];
        let mut held = Vec::new();
        let mut rs485_ports = Vec::new();
        let pair =
            || tokio_serial::SerialStream::pair().map_err(|e| std::io::Error::other(e.to_string()));
        for b in &hw.rs485 {
            let (master, slave) = pair()?;
            let name = slave
                .name()
                .ok_or_else(|| std::io::Error::other("pty without a name"))?;
            rs485_ports.push((b.name.clone(), name));
            held.push(slave);
            let h = handle.clone();
            let bus = b.name.clone();
            tasks.push(tokio::spawn(
                async move { h.serve_modbus(&bus, master).await },
            ));
        }
        let (master, slave) = pair()?;
        let slcan_port = slave
            .name()
            .ok_or_else(|| std::io::Error::other("pty without a name"))?;
        held.push(slave);
        let h = handle.clone();
        tasks.push(tokio::spawn(async move { h.serve_slcan(master).await }));
        Ok(SimRobot {
            handle,
            rs485_ports,
            slcan_port,
            tasks,
            _held: held,
        })
    }

    /// The profile's hardware section pointed at this simulator's ports.
    pub fn hardware_config(&self, hw: &HardwareConfig) -> HardwareConfig {
        let mut hw = hw.clone();
        for b in &mut hw.rs485 {
            if let Some((_, p)) = self.rs485_ports.iter().find(|(n, _)| *n == b.name) {
                b.port = p.clone();
            }
        }
        hw.can.kind = crate::profile::hardware::CanKind::Slcan;
        hw.can.port = self.slcan_port.clone();
        hw
    }
}

impl Drop for SimRobot {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn simulated_slaves_never_panic_on_any_request_bytes(
            slave in 1u8..8, fc in any::<u8>(), rest in proptest::collection::vec(any::<u8>(), 2..40)
        ) {
            let hw = HardwareConfig::default();
            let mut w = SimWorld::new(&hw, 3);
            let mut frame = vec![slave, fc];
            frame.extend(rest);
            if let Some(len) = request_len(&frame) {
                if frame.len() >= len && len >= 4 {
                    let _ = w.modbus_answer("rs485-a", &frame[..len - 2]);
                }
            }
            let _ = slcan_decode(&frame);
        }
    }

    fn write_reg(w: &mut SimWorld, bus: &str, slave: u8, addr: u16, v: u16) {
        let mut f = vec![slave, 0x06];
        f.extend(addr.to_be_bytes());
        f.extend(v.to_be_bytes());
        let r = w.modbus_answer(bus, &f).expect("an answer");
        assert_eq!(r, f, "write echoed");
    }

    fn read_regs(w: &mut SimWorld, bus: &str, slave: u8, addr: u16, n: u16) -> Vec<u16> {
        let mut f = vec![slave, 0x03];
        f.extend(addr.to_be_bytes());
        f.extend(n.to_be_bytes());
        let r = w.modbus_answer(bus, &f).expect("an answer");
        assert_eq!(&r[..3], &[slave, 0x03, (2 * n) as u8], "{r:?}");
        r[3..]
            .chunks(2)
            .map(|c| u16::from_be_bytes([c[0], c[1]]))
            .collect()
    }

    fn run_for(w: &mut SimWorld, secs: f64) {
        for _ in 0..(secs / 0.005).round() as usize {
            w.step(0.005);
        }
    }

    fn roll_frame(hw: &HardwareConfig, data: [u8; 8]) -> CanFrame {
        CanFrame::new(
            u32::from(hw.roll.command_base_id) + u32::from(hw.roll.motor_id),
            &data,
        )
    }

    fn roll_position(hw: &HardwareConfig, deg: f64, dps: u16) -> CanFrame {
        let mut d = [RMD_ABS_POSITION, 0, 0, 0, 0, 0, 0, 0];
        d[2..4].copy_from_slice(&dps.to_le_bytes());
        d[4..8].copy_from_slice(&((deg * 100.0) as i32).to_le_bytes());
        roll_frame(hw, d)
    }

    #[test]
    fn rmd_comm_timeout_is_echoed_and_its_expiry_stops_the_roll_until_a_motion_command() {
        let hw = HardwareConfig::default();
        let mut w = SimWorld::new(&hw, 1);
        // The 2b-t/myactuator_rmd SetTimeoutRequest vector: 1000 ms.
        let req = [RMD_COMM_TIMEOUT, 0, 0, 0, 0xE8, 0x03, 0, 0];
        let reply = w.can_answer(&roll_frame(&hw, req)).expect("a reply");
        assert_eq!(reply.data, req);
        assert_eq!(
            reply.id,
            u32::from(hw.roll.reply_base_id) + u32::from(hw.roll.motor_id)
        );
        assert_eq!(w.watchdog_ms(&hw.roll.name), Some(Some(1000)));

        let ms100 = [RMD_COMM_TIMEOUT, 0, 0, 0, 100, 0, 0, 0];
        w.can_answer(&roll_frame(&hw, ms100)).expect("a reply");
        w.can_answer(&roll_position(&hw, 90.0, 60))
            .expect("a reply");
        // Fed every 50 ms: it keeps turning past the 100 ms timeout.
        for _ in 0..10 {
            run_for(&mut w, 0.05);
            w.can_answer(&roll_frame(&hw, [RMD_STATUS2, 0, 0, 0, 0, 0, 0, 0]));
        }
        let fed = w.roll.angle_deg;
        assert!(
            (fed - 30.0).abs() < 1.0,
            "turned at 60 deg/s while fed: {fed}"
        );
        // Frames stop: it stops shortly after 100 ms and holds.
        run_for(&mut w, 0.2);
        let stopped = w.roll.angle_deg;
        assert!(!w.roll.running && w.roll.speed_dps == 0.0);
        assert!(
            stopped - fed < 60.0 * 0.11,
            "stopped after ~100 ms: {fed} -> {stopped}"
        );
        run_for(&mut w, 1.0);
        assert_eq!(w.roll.angle_deg, stopped, "holds after expiry");
        // Status traffic alone does not restart it; a new motion command does.
        w.can_answer(&roll_frame(&hw, [RMD_STATUS2, 0, 0, 0, 0, 0, 0, 0]));
        run_for(&mut w, 0.05);
        assert_eq!(w.roll.angle_deg, stopped);
        w.can_answer(&roll_position(&hw, 90.0, 60))
            .expect("a reply");
        run_for(&mut w, 0.05);
        assert!(w.roll.running && w.roll.angle_deg > stopped);
        // 0 turns the watchdog off.
        w.can_answer(&roll_frame(&hw, [RMD_COMM_TIMEOUT, 0, 0, 0, 0, 0, 0, 0]));
        w.can_answer(&roll_position(&hw, 90.0, 60));
        run_for(&mut w, 0.5);
        assert!(w.roll.running, "no timeout when 0");
    }

    #[test]
    fn hub_watchdog_expiry_ramps_both_channels_down_at_decel_time_and_stays_disabled() {
        let hw = HardwareConfig::default();
        let h = hw.hubs[0].clone();
        let r = &h.registers;
        let (bus, id) = (h.bus.as_str(), h.slave);
        let mut w = SimWorld::new(&hw, 1);
        write_reg(&mut w, bus, id, ZLAC_COMM_TIMEOUT_REG, 100);
        assert_eq!(w.watchdog_ms(&h.name), Some(Some(100)));
        // Fast up (100 ms to 3000 rpm), slow down (30 s to 3000 rpm = 100 rpm/s).
        for (a, v) in [
            (r.accel_time_left, 100),
            (r.accel_time_right, 100),
            (r.decel_time_left, 30000),
            (r.decel_time_right, 30000),
            (r.control, r.cmd_enable),
            (r.target_speed_left, 60),
            (r.target_speed_right, (-60i16) as u16),
        ] {
            write_reg(&mut w, bus, id, a, v);
        }
        for _ in 0..10 {
            run_for(&mut w, 0.05);
            read_regs(&mut w, bus, id, r.actual_speed_left, 1);
        }
        assert_eq!(w.hub_rpm(&h.name), Some([60.0, -60.0]));
        assert_eq!(w.hub_enabled(&h.name), Some(true));
        // Traffic stops: offline after 100 ms, then 100 rpm/s down on both channels.
        run_for(&mut w, 0.1 + 0.3);
        let [l, rr] = w.hub_rpm(&h.name).unwrap();
        assert_eq!(w.hub_enabled(&h.name), Some(false));
        assert!((25.0..=40.0).contains(&l), "left ramps at decel time: {l}");
        assert!(
            (-40.0..=-25.0).contains(&rr),
            "right ramps at decel time: {rr}"
        );
        run_for(&mut w, 0.5);
        assert_eq!(w.hub_rpm(&h.name), Some([0.0, 0.0]));
        // Traffic again (reads, even a new target) does not re-enable it; enable does.
        read_regs(&mut w, bus, id, r.actual_speed_left, 1);
        write_reg(&mut w, bus, id, r.target_speed_left, 60);
        run_for(&mut w, 0.05);
        assert_eq!(w.hub_rpm(&h.name), Some([0.0, 0.0]));
        assert_eq!(w.hub_enabled(&h.name), Some(false));
        write_reg(&mut w, bus, id, r.control, r.cmd_enable);
        run_for(&mut w, 0.05);
        assert_eq!(w.hub_enabled(&h.name), Some(true));
        assert!(w.hub_rpm(&h.name).unwrap()[0] > 0.0);
    }

    /// A world whose first hub was enabled and set to 30 on both wheels a second ago (the
    /// ramp is over).
    fn hub_at_speed(hw: &HardwareConfig, h: &crate::profile::hardware::HubConfig) -> SimWorld {
        let r = &h.registers;
        let mut w = SimWorld::new(hw, 1);
        for (a, v) in [
            (r.control, r.cmd_enable),
            (r.target_speed_left, 30),
            (r.target_speed_right, 30),
        ] {
            write_reg(&mut w, &h.bus, h.slave, a, v);
        }
        run_for(&mut w, 1.0);
        w
    }

    #[test]
    fn advancing_to_now_replays_the_time_a_starved_physics_task_missed() {
        let hw = HardwareConfig::default();
        let h = hw.hubs[0].clone();
        let (bus, id) = (h.bus.as_str(), h.slave);
        let mut w = hub_at_speed(&hw, &h);
        w.advance_to_now();
        let counts = |w: &SimWorld| w.slaves[&(bus.to_string(), id)].hub[0].counts;
        let (c0, t0) = (counts(&w), w.now_s());
        // No physics task ran meanwhile: the time is replayed at the next answer.
        std::thread::sleep(Duration::from_millis(120));
        w.advance_to_now();
        let (c1, t1) = (counts(&w), w.now_s());
        let rpm = w.hub_rpm(&h.name).expect("a hub")[0];
        let expected = rpm / 60.0 * h.counts_per_rev * (t1 - t0);
        assert!(rpm > 1.0, "{rpm}");
        assert!(
            (c1 - c0 - expected).abs() < 0.05 * expected,
            "{} counts for {expected:.0} expected",
            c1 - c0
        );
        // A suspended process's long gap is skipped, not replayed as a jump.
        w.stepped_to_s -= 30.0;
        let c2 = counts(&w);
        w.advance_to_now();
        let jump = counts(&w) - c2;
        assert!(jump < rpm / 60.0 * h.counts_per_rev * 1.2, "{jump}");
    }

    #[test]
    fn stale_freezes_encoder_and_speed_registers_while_the_physics_goes_on() {
        let hw = HardwareConfig::default();
        let h = hw.hubs[0].clone();
        let r = &h.registers;
        let (bus, id) = (h.bus.as_str(), h.slave);
        let mut w = hub_at_speed(&hw, &h);
        let enc = |w: &mut SimWorld| read_regs(w, bus, id, r.encoder_left_hi, 4);
        let speed = |w: &mut SimWorld| read_regs(w, bus, id, r.actual_speed_left, 2);
        assert!(w.inject(&h.name, SimFault::Stale));
        let (e0, s0) = (enc(&mut w), speed(&mut w));
        let counts0 = w.slaves[&(bus.to_string(), id)].hub[0].counts;
        run_for(&mut w, 0.5);
        assert_eq!(enc(&mut w), e0, "encoders frozen");
        assert_eq!(speed(&mut w), s0, "speed frozen");
        assert!(w.slaves[&(bus.to_string(), id)].hub[0].counts > counts0 + 1000.0);
        // Writes still act: a new target changes the true speed, not what is read.
        write_reg(&mut w, bus, id, r.target_speed_left, 0);
        run_for(&mut w, 1.0);
        assert_eq!(w.hub_rpm(&h.name).unwrap()[0], 0.0);
        assert_eq!(speed(&mut w), s0);
        w.clear_faults(&h.name);
        assert_ne!(enc(&mut w), e0, "live again after clear");

        // The roll motor's status replies repeat the frozen values.
        w.can_answer(&roll_position(&hw, 90.0, 60));
        run_for(&mut w, 0.5);
        assert!(w.inject(&hw.roll.name, SimFault::Stale));
        let status = [RMD_STATUS2, 0, 0, 0, 0, 0, 0, 0];
        let a = w.can_answer(&roll_frame(&hw, status)).unwrap();
        run_for(&mut w, 0.5);
        let b = w.can_answer(&roll_frame(&hw, status)).unwrap();
        assert_eq!(a.data, b.data);
        assert!(w.roll.angle_deg > 55.0, "the motor kept turning");
        w.clear_faults(&hw.roll.name);
        let c = w.can_answer(&roll_frame(&hw, status)).unwrap();
        assert_ne!(c.data[6..8], a.data[6..8]);
    }

    #[test]
    fn the_timed_bus_log_carries_monotonic_times() {
        let hw = HardwareConfig::default();
        let h = hw.hubs[0].clone();
        let mut w = SimWorld::new(&hw, 1);
        write_reg(&mut w, &h.bus, h.slave, h.registers.target_speed_left, 1);
        assert!(w.timed_bus_log.is_empty(), "nothing while not recording");
        w.record_bus = true;
        write_reg(&mut w, &h.bus, h.slave, h.registers.target_speed_left, 2);
        std::thread::sleep(Duration::from_millis(5));
        w.can_answer(&roll_frame(&hw, [RMD_STATUS2, 0, 0, 0, 0, 0, 0, 0]));
        assert_eq!(w.bus_log.len(), 2);
        let t: Vec<f64> = w.timed_bus_log.iter().map(|(t, _)| *t).collect();
        assert_eq!(t.len(), 2);
        assert!(
            t[0] >= 0.0 && t[1] >= t[0] + 0.004 && t[1] <= w.now_s(),
            "{t:?}"
        );
        assert_eq!(
            w.timed_bus_log[0].1,
            BusEvent::Write {
                device: h.name.clone(),
                addr: h.registers.target_speed_left,
                value: 2
            }
        );
    }

    #[test]
    fn modbus_crc_matches_the_reference_vector() {
        // 01 03 00 00 00 01 -> CRC 0x0A84 (sent 84 0A).
        assert_eq!(modbus_crc(&[1, 3, 0, 0, 0, 1]), 0x0A84);
    }
}
