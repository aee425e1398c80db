//! Device drivers: the only code that knows register numbers, scalings and frame layouts.
//! Each driver turns typed set-points (rpm, mm, degrees) into Modbus transactions or CAN frames
//! and decodes answers into typed states with named faults. Drivers do not decide whether a
//! command is safe (that is `gate`) nor when to send it (that is `robot`).

use std::sync::Arc;
use std::time::Duration;

use serde::Serialize;
use tokio::sync::{mpsc, oneshot};

use super::can::{CanBus, CanFrame};
use super::rs485::{BusError, BusErrorKind, ModbusOp, Priority, Rs485Handle};
use crate::profile::hardware::{
    ActuatorConfig, ActuatorRegisters, CutterConfig, FaultBit, GimbalConfig, HubConfig,
    HubRegisters, RollConfig,
};

/// A fault decoded from a status word or frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NamedFault {
    pub name: String,
    pub fatal: bool,
}

pub fn decode_faults(word: u16, bits: &[FaultBit]) -> Vec<NamedFault> {
    let mut out = Vec::new();
    let mut known = 0u16;
    for b in bits {
        known |= b.mask;
        if word & b.mask != 0 {
            out.push(NamedFault {
                name: b.name.clone(),
                fatal: b.fatal,
            });
        }
    }
    let unknown = word & !known;
    if unknown != 0 {
        out.push(NamedFault {
            name: format!("unknown fault bits 0x{unknown:04X}"),
            fatal: true,
        });
    }
    out
}

/// A watchdog time as a 16-bit ms register value (0 = off; the profile keeps it ≤ 32767).
fn watchdog_register_value(ms: Option<u32>) -> u16 {
    ms.unwrap_or(0).min(u32::from(u16::MAX)) as u16
}

fn to_i16_counts(value: f64, unit: f64) -> u16 {
    let c = (value / unit)
        .round()
        .clamp(i16::MIN as f64, i16::MAX as f64) as i16;
    c as u16
}

fn to_u32_words(value: f64, unit: f64) -> [u16; 2] {
    let c = (value / unit).round().clamp(0.0, u32::MAX as f64) as u32;
    [(c >> 16) as u16, (c & 0xFFFF) as u16]
}

fn words_i32(hi: u16, lo: u16) -> i32 {
    ((u32::from(hi) << 16) | u32::from(lo)) as i32
}

/// Read a set of registers in as few transactions as their spread allows (≤ 16 words apart:
/// one read). Returns a lookup `addr -> word`.
async fn read_set(
    bus: &Rs485Handle,
    device: &Arc<str>,
    slave: u8,
    addrs: &[u16],
) -> Result<Vec<(u16, u16)>, BusError> {
    let lo = addrs.iter().copied().min().unwrap_or(0);
    let hi = addrs.iter().copied().max().unwrap_or(0);
    if hi - lo < 16 {
        let count = hi - lo + 1;
        let words = bus
            .call(
                Priority::Normal,
                device,
                slave,
                ModbusOp::Read { addr: lo, count },
            )
            .await?;
        Ok((lo..=hi).zip(words).collect())
    } else {
        let mut out = Vec::new();
        for a in addrs {
            let w = bus
                .call(
                    Priority::Normal,
                    device,
                    slave,
                    ModbusOp::Read { addr: *a, count: 1 },
                )
                .await?;
            out.push((*a, w.first().copied().unwrap_or(0)));
        }
        Ok(out)
    }
}

fn word(set: &[(u16, u16)], addr: u16) -> u16 {
    set.iter().find(|(a, _)| *a == addr).map_or(0, |(_, w)| *w)
}

/// Write consecutive words with one FC16 when addresses are consecutive, else one FC06 each.
async fn write_words(
    bus: &Rs485Handle,
    prio: Priority,
    device: &Arc<str>,
    slave: u8,
    words: &[(u16, u16)],
) -> Result<(), BusError> {
    let consecutive = words.windows(2).all(|w| w[1].0 == w[0].0 + 1);
    if words.len() > 1 && consecutive {
        bus.call(
            prio,
            device,
            slave,
            ModbusOp::WriteMany {
                addr: words[0].0,
                values: words.iter().map(|w| w.1).collect(),
            },
        )
        .await?;
    } else {
        for (addr, value) in words {
            bus.call(
                prio,
                device,
                slave,
                ModbusOp::WriteOne {
                    addr: *addr,
                    value: *value,
                },
            )
            .await?;
        }
    }
    Ok(())
}

// ------------------------------------------------------------------ hub motors

#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct WheelState {
    /// Forward positive (mounting inversion already applied).
    pub speed_rpm: f64,
    /// Forward positive.
    pub encoder_counts: i64,
    pub faults: Vec<NamedFault>,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct HubState {
    pub left: WheelState,
    pub right: WheelState,
}

pub struct HubDriver {
    pub name: Arc<str>,
    pub cfg: HubConfig,
    pub bus: Rs485Handle,
}

impl HubDriver {
    fn sign_l(&self) -> f64 {
        if self.cfg.invert_left {
            -1.0
        } else {
            1.0
        }
    }
    fn sign_r(&self) -> f64 {
        if self.cfg.invert_right {
            -1.0
        } else {
            1.0
        }
    }

    /// Velocity mode, ramp times, the drive-side watchdog (if the model has one; 0 turns it
    /// off), speed 0, clear alarm, enable.
    pub async fn init(&self, watchdog_ms: Option<u32>) -> Result<(), BusError> {
        let r = &self.cfg.registers;
        let s = self.cfg.slave;
        let n = &self.name;
        let t = self.cfg.drive_accel_time_ms;
        write_words(
            &self.bus,
            Priority::Normal,
            n,
            s,
            &[(r.mode, r.mode_velocity)],
        )
        .await?;
        for reg in [
            r.accel_time_left,
            r.accel_time_right,
            r.decel_time_left,
            r.decel_time_right,
        ] {
            write_words(&self.bus, Priority::Normal, n, s, &[(reg, t)]).await?;
        }
        if let Some(reg) = r.comm_timeout {
            let ms = watchdog_register_value(watchdog_ms);
            write_words(&self.bus, Priority::Normal, n, s, &[(reg, ms)]).await?;
        }
        self.set_speed(0.0, 0.0, Priority::Normal).await?;
        self.control(r.cmd_clear_alarm, Priority::Normal).await?;
        self.control(r.cmd_enable, Priority::Normal).await
    }

    pub async fn control(&self, word: u16, prio: Priority) -> Result<(), BusError> {
        let r = &self.cfg.registers;
        write_words(
            &self.bus,
            prio,
            &self.name,
            self.cfg.slave,
            &[(r.control, word)],
        )
        .await
    }

    /// Wheel speeds, forward positive, in rpm.
    pub async fn set_speed(
        &self,
        left_rpm: f64,
        right_rpm: f64,
        prio: Priority,
    ) -> Result<(), BusError> {
        let r = &self.cfg.registers;
        let u = r.target_speed_unit_rpm;
        let words = [
            (
                r.target_speed_left,
                to_i16_counts(left_rpm * self.sign_l(), u),
            ),
            (
                r.target_speed_right,
                to_i16_counts(right_rpm * self.sign_r(), u),
            ),
        ];
        write_words(&self.bus, prio, &self.name, self.cfg.slave, &words).await
    }

    /// E-stop: the driver's emergency-stop control word, one frame. The targets are zeroed
    /// by [`HubDriver::init`] before the drive is enabled again.
    pub async fn estop(&self, prio: Priority) -> Result<(), BusError> {
        self.control(self.cfg.registers.cmd_estop, prio).await
    }

    /// The registers [`HubDriver::poll`] reads.
    pub fn poll_registers(r: &HubRegisters) -> [u16; 8] {
        [
            r.actual_speed_left,
            r.actual_speed_right,
            r.fault_left,
            r.fault_right,
            r.encoder_left_hi,
            r.encoder_left_hi + 1,
            r.encoder_right_hi,
            r.encoder_right_hi + 1,
        ]
    }

    pub async fn poll(&self) -> Result<HubState, BusError> {
        let r = &self.cfg.registers;
        let addrs = HubDriver::poll_registers(r);
        let set = read_set(&self.bus, &self.name, self.cfg.slave, &addrs).await?;
        let u = r.actual_speed_unit_rpm;
        let wheel = |speed: u16, fault: u16, hi: u16, sign: f64| WheelState {
            speed_rpm: f64::from(word(&set, speed) as i16) * u * sign,
            encoder_counts: i64::from(words_i32(word(&set, hi), word(&set, hi + 1))) * sign as i64,
            faults: decode_faults(word(&set, fault), &r.fault_bits),
        };
        Ok(HubState {
            left: wheel(
                r.actual_speed_left,
                r.fault_left,
                r.encoder_left_hi,
                self.sign_l(),
            ),
            right: wheel(
                r.actual_speed_right,
                r.fault_right,
                r.encoder_right_hi,
                self.sign_r(),
            ),
        })
    }
}

// ------------------------------------------------------------------ linear actuators

#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ActuatorState {
    pub stroke_mm: f64,
    pub current_a: f64,
    pub faults: Vec<NamedFault>,
}

pub struct ActuatorDriver {
    pub name: Arc<str>,
    pub cfg: ActuatorConfig,
    pub bus: Rs485Handle,
}

impl ActuatorDriver {
    /// The drive-side watchdog, when the map has one (0 turns it off).
    pub async fn init(&self, watchdog_ms: Option<u32>) -> Result<(), BusError> {
        if let Some(reg) = self.cfg.registers.comm_timeout {
            write_words(
                &self.bus,
                Priority::Normal,
                &self.name,
                self.cfg.slave,
                &[(reg, watchdog_register_value(watchdog_ms))],
            )
            .await?;
        }
        Ok(())
    }

    pub async fn move_to(&self, stroke_mm: f64, speed_mm_s: f64) -> Result<(), BusError> {
        let r = &self.cfg.registers;
        let [hi, lo] = to_u32_words(stroke_mm, r.position_unit_mm);
        let speed = (speed_mm_s / r.speed_unit_mm_s).round().clamp(0.0, 65535.0) as u16;
        let (n, s) = (&self.name, self.cfg.slave);
        let p = Priority::Motion;
        if r.speed == r.target_position_hi + 2 {
            write_words(
                &self.bus,
                p,
                n,
                s,
                &[
                    (r.target_position_hi, hi),
                    (r.target_position_hi + 1, lo),
                    (r.speed, speed),
                ],
            )
            .await?;
        } else {
            write_words(
                &self.bus,
                p,
                n,
                s,
                &[(r.target_position_hi, hi), (r.target_position_hi + 1, lo)],
            )
            .await?;
            write_words(&self.bus, p, n, s, &[(r.speed, speed)]).await?;
        }
        write_words(&self.bus, p, n, s, &[(r.control, r.cmd_move)]).await
    }

    pub async fn stop(&self, prio: Priority) -> Result<(), BusError> {
        let r = &self.cfg.registers;
        write_words(
            &self.bus,
            prio,
            &self.name,
            self.cfg.slave,
            &[(r.control, r.cmd_stop)],
        )
        .await
    }

    /// The registers [`ActuatorDriver::poll`] reads.
    pub fn poll_registers(r: &ActuatorRegisters) -> [u16; 4] {
        [
            r.actual_position_hi,
            r.actual_position_hi + 1,
            r.fault,
            r.current,
        ]
    }

    pub async fn poll(&self) -> Result<ActuatorState, BusError> {
        let r = &self.cfg.registers;
        let addrs = ActuatorDriver::poll_registers(r);
        let set = read_set(&self.bus, &self.name, self.cfg.slave, &addrs).await?;
        let counts = words_i32(
            word(&set, r.actual_position_hi),
            word(&set, r.actual_position_hi + 1),
        ) as u32;
        Ok(ActuatorState {
            stroke_mm: f64::from(counts) * r.position_unit_mm,
            current_a: f64::from(word(&set, r.current) as i16) * r.current_unit_a,
            faults: decode_faults(word(&set, r.fault), &r.fault_bits),
        })
    }
}

// ------------------------------------------------------------------ gimbal

#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct GimbalState {
    pub tilt_deg: f64,
    pub faults: Vec<NamedFault>,
}

pub struct GimbalDriver {
    pub name: Arc<str>,
    pub cfg: GimbalConfig,
    pub bus: Rs485Handle,
}

impl GimbalDriver {
    pub async fn set_tilt(&self, tilt_deg: f64) -> Result<(), BusError> {
        let v = to_i16_counts(tilt_deg, self.cfg.angle_unit_deg);
        write_words(
            &self.bus,
            Priority::Normal,
            &self.name,
            self.cfg.slave,
            &[(self.cfg.reg_target, v)],
        )
        .await
    }

    pub async fn poll(&self) -> Result<GimbalState, BusError> {
        let c = &self.cfg;
        let set = read_set(&self.bus, &self.name, c.slave, &[c.reg_actual, c.reg_fault]).await?;
        let f = word(&set, c.reg_fault);
        Ok(GimbalState {
            tilt_deg: f64::from(word(&set, c.reg_actual) as i16) * c.angle_unit_deg,
            faults: if f != 0 {
                vec![NamedFault {
                    name: format!("gimbal fault 0x{f:04X}"),
                    fatal: false,
                }]
            } else {
                Vec::new()
            },
        })
    }
}

// ------------------------------------------------------------------ cutter

#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct CutterState {
    pub enabled: bool,
    pub speed_rpm: f64,
    pub current_a: f64,
    pub faults: Vec<NamedFault>,
}

pub struct CutterDriver {
    pub name: Arc<str>,
    pub cfg: CutterConfig,
    pub bus: Rs485Handle,
}

impl CutterDriver {
    /// The drive-side watchdog, when the map has one (0 turns it off), and the motor off.
    pub async fn init(&self, watchdog_ms: Option<u32>) -> Result<(), BusError> {
        if let Some(reg) = self.cfg.comm_timeout {
            write_words(
                &self.bus,
                Priority::Normal,
                &self.name,
                self.cfg.slave,
                &[(reg, watchdog_register_value(watchdog_ms))],
            )
            .await?;
        }
        self.set(false, 0.0, Priority::Normal).await
    }

    pub async fn set(&self, enabled: bool, speed_rpm: f64, prio: Priority) -> Result<(), BusError> {
        let c = &self.cfg;
        let speed = speed_rpm.round().clamp(0.0, 65535.0) as u16;
        // Disable before zeroing the speed; set the speed before enabling.
        let words = if enabled {
            [(c.reg_speed, speed), (c.reg_enable, 1)]
        } else {
            [(c.reg_enable, 0), (c.reg_speed, 0)]
        };
        let mut sorted = words;
        sorted.sort_by_key(|w| w.0);
        // One FC16 when the two registers are neighbours (the order inside a frame is atomic).
        if sorted[1].0 == sorted[0].0 + 1 {
            write_words(&self.bus, prio, &self.name, c.slave, &sorted).await
        } else {
            for w in words {
                write_words(&self.bus, prio, &self.name, c.slave, &[w]).await?;
            }
            Ok(())
        }
    }

    pub async fn stop(&self, prio: Priority) -> Result<(), BusError> {
        self.set(false, 0.0, prio).await
    }

    pub async fn poll(&self) -> Result<CutterState, BusError> {
        let c = &self.cfg;
        let addrs = [c.reg_enable, c.reg_actual_speed, c.reg_fault, c.reg_current];
        let set = read_set(&self.bus, &self.name, c.slave, &addrs).await?;
        Ok(CutterState {
            enabled: word(&set, c.reg_enable) != 0,
            speed_rpm: f64::from(word(&set, c.reg_actual_speed)),
            current_a: f64::from(word(&set, c.reg_current)) * c.current_unit_a,
            faults: decode_faults(word(&set, c.reg_fault), &c.fault_bits),
        })
    }
}

// ------------------------------------------------------------------ CAN scheduler

/// A failed CAN exchange, naming device, bus and command.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{device} ({bus}, id 0x{id:03X}): {what}")]
pub struct CanDeviceError {
    pub device: String,
    pub bus: String,
    pub id: u32,
    pub what: String,
    pub kind: BusErrorKind,
}

struct CanTransaction {
    device: Arc<str>,
    frame: CanFrame,
    /// Reply id and first byte to wait for.
    expect: Option<(u32, u8)>,
    single_try: bool,
    motion: bool,
    queued_at_s: f64,
    reply: oneshot::Sender<Result<Option<CanFrame>, CanDeviceError>>,
}

/// One CAN bus's request/reply scheduler (urgent frames first, timeouts, bounded retries).
#[derive(Clone)]
pub struct CanHandle {
    name: Arc<str>,
    urgent: mpsc::UnboundedSender<CanTransaction>,
    normal: mpsc::Sender<CanTransaction>,
    /// Set while the e-stop is latched: motion requests are dropped at the queue's head.
    motion_inhibited: Arc<std::sync::atomic::AtomicBool>,
    /// As [`Rs485Handle::mark_decision_time`].
    decided_at: Arc<std::sync::atomic::AtomicU64>,
}

impl CanHandle {
    pub fn spawn(mut bus: Box<dyn CanBus>, timeout: Duration, retries: u32) -> CanHandle {
        let (utx, mut urx) = mpsc::unbounded_channel::<CanTransaction>();
        let (ntx, mut nrx) = mpsc::channel::<CanTransaction>(64);
        let name: Arc<str> = bus.describe().into();
        let bus_name = name.clone();
        let motion_inhibited = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let inhibited = motion_inhibited.clone();
        tokio::spawn(async move {
            loop {
                let (t, urgent) = tokio::select! {
                    biased;
                    Some(t) = urx.recv() => (t, true),
                    Some(t) = nrx.recv() => (t, false),
                    else => break,
                };
                let err = |what: String, kind| CanDeviceError {
                    device: t.device.to_string(),
                    bus: bus_name.to_string(),
                    id: t.frame.id,
                    what,
                    kind,
                };
                if t.motion && inhibited.load(std::sync::atomic::Ordering::SeqCst) {
                    let what = "dropped, the e-stop is latched".to_string();
                    let _ = t.reply.send(Err(err(what, BusErrorKind::Preempted)));
                    continue;
                }
                let waited_s = super::boot_clock_s() - t.queued_at_s;
                if !urgent && waited_s > super::rs485::STALE_AFTER_S {
                    // Queued before a freeze: too old to send (see rs485::STALE_AFTER_S).
                    let what = format!("dropped, {:.0} ms old in the queue", waited_s * 1e3);
                    let _ = t.reply.send(Err(err(what, BusErrorKind::Preempted)));
                    continue;
                }
                let mut result = Err(err("not sent".into(), BusErrorKind::NoAnswer));
                let tries = if t.single_try { 1 } else { retries + 1 };
                // A motion frame is not sent again once it is that old: a freeze while it
                // waits for its answer must not re-send it on waking (see rs485::send_by_s).
                let send_by_s = super::rs485::send_by_s(t.motion, t.queued_at_s);
                for attempt in 0..tries {
                    let now_s = super::boot_clock_s();
                    if now_s > send_by_s {
                        let what = format!(
                            "dropped before try {}, decided {:.0} ms ago",
                            attempt + 1,
                            (now_s - t.queued_at_s) * 1e3
                        );
                        result = Err(err(what, BusErrorKind::Preempted));
                        break;
                    }
                    if let Err(e) = bus.send_by(t.frame, send_by_s).await {
                        result = Err(err(format!("send failed: {e}"), BusErrorKind::Link));
                        tokio::time::sleep(timeout).await;
                        continue;
                    }
                    let Some((id, first)) = t.expect else {
                        result = Ok(None);
                        break;
                    };
                    let wait = async {
                        loop {
                            match bus.recv().await {
                                Ok(f) if f.id == id && f.len >= 1 && f.data[0] == first => {
                                    return Ok(f)
                                }
                                Ok(_) => continue,
                                Err(e) => return Err(e),
                            }
                        }
                    };
                    match tokio::time::timeout(timeout, wait).await {
                        Ok(Ok(f)) => {
                            result = Ok(Some(f));
                            break;
                        }
                        Ok(Err(e)) => {
                            result = Err(err(format!("receive failed: {e}"), BusErrorKind::Link));
                            tokio::time::sleep(timeout).await;
                        }
                        Err(_) => {
                            result = Err(err(
                                format!(
                                    "no answer to command 0x{:02X} after {} tries",
                                    t.frame.data[0], tries
                                ),
                                BusErrorKind::NoAnswer,
                            ))
                        }
                    }
                }
                let _ = t.reply.send(result);
            }
        });
        CanHandle {
            name,
            urgent: utx,
            normal: ntx,
            motion_inhibited,
            decided_at: Arc::new(std::sync::atomic::AtomicU64::new(0)),
        }
    }

    /// As [`Rs485Handle::mark_decision_time`].
    pub fn mark_decision_time(&self, boot_s: f64) {
        self.decided_at
            .store(boot_s.to_bits(), std::sync::atomic::Ordering::SeqCst);
    }

    /// While set, [`Priority::Motion`] requests are dropped unsent (the e-stop latch).
    pub fn inhibit_motion(&self, on: bool) {
        self.motion_inhibited
            .store(on, std::sync::atomic::Ordering::SeqCst);
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub async fn call(
        &self,
        prio: Priority,
        device: &Arc<str>,
        frame: CanFrame,
        expect: Option<(u32, u8)>,
    ) -> Result<Option<CanFrame>, CanDeviceError> {
        let (tx, rx) = oneshot::channel();
        let t = CanTransaction {
            device: device.clone(),
            frame,
            expect,
            single_try: prio == Priority::UrgentOnce,
            motion: prio == Priority::Motion,
            queued_at_s: match (
                prio,
                self.decided_at.load(std::sync::atomic::Ordering::SeqCst),
            ) {
                (Priority::Motion, bits) if bits != 0 => f64::from_bits(bits),
                _ => super::boot_clock_s(),
            },
            reply: tx,
        };
        let closed = || CanDeviceError {
            device: device.to_string(),
            bus: self.name.to_string(),
            id: frame.id,
            what: "CAN scheduler stopped".into(),
            kind: BusErrorKind::Closed,
        };
        let ok = match prio {
            Priority::Urgent | Priority::UrgentOnce => self.urgent.send(t).is_ok(),
            Priority::Normal | Priority::Motion => self.normal.send(t).await.is_ok(),
        };
        if !ok {
            return Err(closed());
        }
        rx.await.unwrap_or_else(|_| Err(closed()))
    }
}

// ------------------------------------------------------------------ roll motor (RMD-X)

pub const RMD_MOTOR_OFF: u8 = 0x80;
pub const RMD_STOP: u8 = 0x81;
pub const RMD_STATUS1: u8 = 0x9A;
pub const RMD_STATUS2: u8 = 0x9C;
pub const RMD_ABS_POSITION: u8 = 0xA4;
/// Communication interruption protection time: u32 ms little-endian in bytes 4–7, 0 = off.
/// When no frame arrives for that long the motor cuts its output and locks the brake
/// (2b-t/myactuator_rmd `SetTimeoutRequest`; docs/hardware.md). The reply echoes the frame.
pub const RMD_COMM_TIMEOUT: u8 = 0xB3;

/// 0xB3 with the protection time in ms (0 turns it off).
pub fn rmd_comm_timeout_frame(cmd_id: u32, ms: u32) -> CanFrame {
    let t = ms.to_le_bytes();
    CanFrame::new(cmd_id, &[RMD_COMM_TIMEOUT, 0, 0, 0, t[0], t[1], t[2], t[3]])
}

/// 0xA4 absolute position: max speed u16 deg/s in bytes 2–3, angle i32 0.01° in bytes 4–7.
pub fn rmd_position_frame(cmd_id: u32, angle_deg: f64, max_speed_dps: f64) -> CanFrame {
    let speed = max_speed_dps.round().clamp(0.0, 65535.0) as u16;
    let angle = (angle_deg * 100.0)
        .round()
        .clamp(i32::MIN as f64, i32::MAX as f64) as i32;
    let s = speed.to_le_bytes();
    let a = angle.to_le_bytes();
    CanFrame::new(
        cmd_id,
        &[RMD_ABS_POSITION, 0, s[0], s[1], a[0], a[1], a[2], a[3]],
    )
}

pub fn rmd_simple_frame(cmd_id: u32, cmd: u8) -> CanFrame {
    CanFrame::new(cmd_id, &[cmd, 0, 0, 0, 0, 0, 0, 0])
}

#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RollState {
    pub angle_deg: f64,
    pub speed_dps: f64,
    pub current_a: f64,
    pub temperature_c: f64,
    pub faults: Vec<NamedFault>,
}

/// Decode a status-2 layout reply (0x9C, and the replies to 0xA1/0xA2/0xA4).
pub fn rmd_decode_status2(f: &CanFrame, current_unit_a: f64) -> RollState {
    let d = f.data;
    RollState {
        temperature_c: f64::from(d[1] as i8),
        current_a: f64::from(i16::from_le_bytes([d[2], d[3]])) * current_unit_a,
        speed_dps: f64::from(i16::from_le_bytes([d[4], d[5]])),
        angle_deg: f64::from(i16::from_le_bytes([d[6], d[7]])),
        faults: Vec::new(),
    }
}

pub struct RollDriver {
    pub name: Arc<str>,
    pub cfg: RollConfig,
    pub bus: CanHandle,
}

impl RollDriver {
    fn cmd_id(&self) -> u32 {
        u32::from(self.cfg.command_base_id) + u32::from(self.cfg.motor_id)
    }
    fn reply_id(&self) -> u32 {
        u32::from(self.cfg.reply_base_id) + u32::from(self.cfg.motor_id)
    }

    pub async fn move_to(&self, angle_deg: f64, max_speed_dps: f64) -> Result<(), CanDeviceError> {
        let f = rmd_position_frame(self.cmd_id(), angle_deg, max_speed_dps);
        self.bus
            .call(
                Priority::Motion,
                &self.name,
                f,
                Some((self.reply_id(), RMD_ABS_POSITION)),
            )
            .await
            .map(|_| ())
    }

    /// The drive-side watchdog (0xB3), checked against the motor's echo.
    pub async fn init(&self, watchdog_ms: Option<u32>) -> Result<(), CanDeviceError> {
        let ms = watchdog_ms.unwrap_or(0);
        let f = rmd_comm_timeout_frame(self.cmd_id(), ms);
        let reply = self
            .bus
            .call(
                Priority::Normal,
                &self.name,
                f,
                Some((self.reply_id(), RMD_COMM_TIMEOUT)),
            )
            .await?;
        match reply {
            Some(r) if r.data[4..8] == f.data[4..8] => Ok(()),
            other => Err(CanDeviceError {
                device: self.name.to_string(),
                bus: self.bus.name().to_string(),
                id: self.cmd_id(),
                what: format!(
                    "protection time {ms} ms (0xB3) not confirmed: the reply was {:?}",
                    other.map(|r| r.data)
                ),
                kind: BusErrorKind::Exception,
            }),
        }
    }

    pub async fn stop(&self, prio: Priority) -> Result<(), CanDeviceError> {
        self.urgent_command(RMD_STOP, prio).await
    }

    pub async fn off(&self) -> Result<(), CanDeviceError> {
        self.urgent_command(RMD_MOTOR_OFF, Priority::Urgent).await
    }

    /// A one-byte command sent ahead of normal traffic, answered by the same command byte.
    async fn urgent_command(&self, cmd: u8, prio: Priority) -> Result<(), CanDeviceError> {
        let f = rmd_simple_frame(self.cmd_id(), cmd);
        self.bus
            .call(prio, &self.name, f, Some((self.reply_id(), cmd)))
            .await
            .map(|_| ())
    }

    /// Error flags from status 1 (0x9A): bytes 6–7, u16 little-endian.
    pub async fn read_error_flags(&self) -> Result<Vec<NamedFault>, CanDeviceError> {
        let f = rmd_simple_frame(self.cmd_id(), RMD_STATUS1);
        let reply = self
            .bus
            .call(
                Priority::Normal,
                &self.name,
                f,
                Some((self.reply_id(), RMD_STATUS1)),
            )
            .await?;
        let flags = reply.map_or(0, |r| u16::from_le_bytes([r.data[6], r.data[7]]));
        Ok(decode_faults(flags, &self.cfg.fault_bits))
    }

    pub async fn poll(&self) -> Result<RollState, CanDeviceError> {
        let f = rmd_simple_frame(self.cmd_id(), RMD_STATUS2);
        let reply = self
            .bus
            .call(
                Priority::Normal,
                &self.name,
                f,
                Some((self.reply_id(), RMD_STATUS2)),
            )
            .await?;
        let Some(r) = reply else {
            return Err(CanDeviceError {
                device: self.name.to_string(),
                bus: self.bus.name().to_string(),
                id: self.cmd_id(),
                what: "status request got no frame".into(),
                kind: BusErrorKind::NoAnswer,
            });
        };
        let mut s = rmd_decode_status2(&r, self.cfg.current_unit_a);
        if s.temperature_c > self.cfg.max_temperature_c {
            s.faults.push(NamedFault {
                name: format!(
                    "over-temperature {:.0} °C (limit {:.0})",
                    s.temperature_c, self.cfg.max_temperature_c
                ),
                fatal: true,
            });
        }
        if s.current_a.abs() > self.cfg.max_current_a {
            s.faults.push(NamedFault {
                name: format!(
                    "over-current {:.2} A (limit {:.1})",
                    s.current_a, self.cfg.max_current_a
                ),
                fatal: true,
            });
        }
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `frame` sent as `prio` to a motor that never answers (tries of 300 ms, `retries`
    /// retries), its set-points decided `decided_ago_s` before: the error, and how many
    /// frames went out.
    async fn call_a_silent_motor(
        retries: u32,
        prio: Priority,
        frame: CanFrame,
        decided_ago_s: f64,
    ) -> (CanDeviceError, usize) {
        let (ours, mut device) = crate::hw::can::memory_pair();
        let bus = CanHandle::spawn(Box::new(ours), Duration::from_millis(300), retries);
        bus.mark_decision_time(crate::hw::boot_clock_s() - decided_ago_s);
        let roll: Arc<str> = "roll-test".into();
        let expect = Some((0x241, frame.data[0]));
        let e = bus.call(prio, &roll, frame, expect).await.unwrap_err();
        let mut heard = 0;
        while let Ok(Ok(_)) = tokio::time::timeout(Duration::from_millis(200), device.recv()).await
        {
            heard += 1;
        }
        (e, heard)
    }

    /// As the RS485 bus's test of the same name: a motion frame whose tries outlast
    /// [`super::super::rs485::STALE_AFTER_S`] (as a freeze while waiting for its answer
    /// does) is not sent again.
    #[tokio::test]
    async fn a_set_point_that_grows_stale_unanswered_is_not_tried_again() {
        let frame = rmd_position_frame(0x141, 90.0, 100.0);
        let (e, heard) = call_a_silent_motor(5, Priority::Motion, frame, 0.3).await;
        assert_eq!(e.kind, BusErrorKind::Preempted, "{e}");
        assert_eq!(heard, 1, "the set-point went out more than once");
    }

    /// A poll keeps every try however long they take: a silent motor fails as "no answer".
    #[tokio::test]
    async fn a_poll_of_a_silent_motor_uses_every_try_and_fails_as_no_answer() {
        let status = CanFrame::new(0x141, &[0x9C, 0, 0, 0, 0, 0, 0, 0]);
        let (e, heard) = call_a_silent_motor(2, Priority::Normal, status, 0.0).await;
        assert_eq!(e.kind, BusErrorKind::NoAnswer, "{e}");
        assert_eq!(heard, 3);
    }

    #[test]
    fn rmd_position_frame_matches_the_protocol_layout() {
        // 90.00° at 100 deg/s: angle 9000 = 0x2328 little-endian, speed 100 = 0x0064.
        let f = rmd_position_frame(0x141, 90.0, 100.0);
        assert_eq!(f.id, 0x141);
        assert_eq!(f.data, [0xA4, 0x00, 0x64, 0x00, 0x28, 0x23, 0x00, 0x00]);
        let n = rmd_position_frame(0x141, -1.5, 10.0);
        assert_eq!(&n.data[4..8], &(-150i32).to_le_bytes());
    }

    #[test]
    fn status2_decodes_signed_fields() {
        let f = CanFrame::new(0x241, &[0x9C, 0xF6, 0x38, 0xFF, 0x0A, 0x00, 0xB4, 0xFF]);
        let s = rmd_decode_status2(&f, 0.01);
        assert_eq!(s.temperature_c, -10.0);
        assert!((s.current_a + 2.0).abs() < 1e-9);
        assert_eq!(s.speed_dps, 10.0);
        assert_eq!(s.angle_deg, -76.0);
    }

    #[test]
    fn fault_words_decode_to_names_and_unknown_bits_are_kept() {
        let bits = crate::profile::hardware::HubRegisters::default().fault_bits;
        let f = decode_faults(0x0004 | 0x8000, &bits);
        assert_eq!(f[0].name, "over-current");
        assert!(f[1].name.contains("0x8000"));
        assert!(decode_faults(0, &bits).is_empty());
    }
}
