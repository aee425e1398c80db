//! The running robot: owns the drivers, the safety gate and the control loop (command, poll,
//! watch, publish, once per `control_period_ms`). It stops motion on an e-stop (key, command,
//! fatal fault), when a device stops answering and when the operator link goes quiet, and logs
//! every command, refusal and fault. It never interprets bytes (drivers do) and never decides
//! a limit (the gate does).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures::future::join_all;
use serde::Serialize;
use tokio::sync::watch;

use super::can::{CanBus, SlcanBus, SocketCanBus};
use super::devices::*;
use super::gate::{DeviceCommand, GateInputs, OperatorCommand, SafetyGate, Verdict};
use super::odometry::WheelOdometry;
use super::rs485::{open_serial, PortSpec, Priority, Rs485Handle, Rs485Settings};
use super::sim::{SimHandle, SimRobot};
use crate::profile::hardware::{angle_for_stroke_deg, CanKind, HardwareConfig};
use crate::profile::Profile;
use crate::surveylog::{Record, SurveyLogWriter};

/// The survey log, shared with whoever else writes it (the survey).
pub type SharedLog = Arc<Mutex<SurveyLogWriter>>;

#[derive(Debug, thiserror::Error)]
pub enum HwError {
    #[error("{bus}: {message}")]
    Port { bus: String, message: String },
    #[error("simulator: {0}")]
    Sim(String),
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkHealth {
    #[default]
    Unknown,
    Ok,
    Lost,
}

/// One device's latest reading, link health and faults.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DeviceReading<S> {
    pub name: String,
    pub link: LinkHealth,
    pub state: Option<S>,
    pub last_error: Option<String>,
}

/// Everything the TUI, the survey and the log see of the robot, in physical units.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RobotState {
    pub t_s: f64,
    pub hubs: Vec<DeviceReading<HubState>>,
    /// Wheel odometry since start, metres (median of the wheels).
    pub odometry_m: f64,
    pub press: DeviceReading<ActuatorState>,
    pub arm: Vec<DeviceReading<ActuatorState>>,
    pub joint_angles_deg: Vec<Option<f64>>,
    pub roll: DeviceReading<RollState>,
    pub cutter: DeviceReading<CutterState>,
    pub cutter_armed: bool,
    pub gimbal: DeviceReading<GimbalState>,
    pub wheel_setpoint_rpm: (f64, f64),
    /// Why the e-stop is latched, if it is.
    pub estop: Option<String>,
    /// Active faults, `device: fault`.
    pub faults: Vec<String>,
    pub loop_hz: f64,
    pub ticks: u64,
}

/// How long the e-stop took to reach every device.
#[derive(Debug, Clone, Serialize)]
pub struct EstopReport {
    /// From the call to the last stop frame answered (or failed) on every bus.
    pub elapsed_ms: f64,
    pub failures: Vec<String>,
}

/// The buses a robot runs on, when the caller opens them (tests, peers).
pub struct Transports {
    pub rs485: Vec<(String, PortSpec)>,
    pub can: Box<dyn CanBus>,
}

struct Inner {
    hw: HardwareConfig,
    hubs: Vec<HubDriver>,
    press: ActuatorDriver,
    arm: Vec<ActuatorDriver>,
    cutter: CutterDriver,
    gimbal: GimbalDriver,
    roll: RollDriver,
    gate: Mutex<SafetyGate>,
    log: Option<SharedLog>,
    t0: Instant,
    last_operator: Mutex<Instant>,
    state_tx: watch::Sender<RobotState>,
    buses: Vec<Rs485Handle>,
}

/// Handle on the running robot. Dropping it stops the control loop and sends stops.
pub struct Robot {
    inner: Arc<Inner>,
    state_rx: watch::Receiver<RobotState>,
    shutdown: watch::Sender<bool>,
    rt: tokio::runtime::Handle,
    sim: Option<SimRobot>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A poisoned lock means a panic elsewhere already; the data (a gate, a log) stays usable.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Robot {
    /// Open the profile's ports (RS485 serial ports, SLCAN port or SocketCAN interface).
    pub async fn start(hw: &HardwareConfig, log: Option<SharedLog>) -> Result<Robot, HwError> {
        let mut rs485 = Vec::new();
        for b in &hw.rs485 {
            rs485.push((
                b.name.clone(),
                PortSpec::Path {
                    path: b.port.clone(),
                    baud: b.baud,
                },
            ));
        }
        let port_err = |m: String| HwError::Port {
            bus: hw.can.name.clone(),
            message: m,
        };
        let can: Box<dyn CanBus> = match hw.can.kind {
            CanKind::Slcan => {
                let s = open_serial(&hw.can.port, 115_200).map_err(|e| port_err(e.to_string()))?;
                Box::new(
                    SlcanBus::open(s, hw.can.bitrate, &hw.can.port)
                        .await
                        .map_err(|e| port_err(e.to_string()))?,
                )
            }
            CanKind::Socketcan => Box::new(
                SocketCanBus::open(&hw.can.interface).map_err(|e| port_err(e.to_string()))?,
            ),
            CanKind::Memory => {
                return Err(port_err(
                    "an in-memory CAN bus must be passed in (Robot::start_with)".into(),
                ))
            }
        };
        Robot::start_with(hw, Transports { rs485, can }, log)
    }

    /// Start the simulated robot on pty pairs and a robot driving it through those ports.
    pub async fn start_simulated(
        profile: &Profile,
        log: Option<SharedLog>,
    ) -> Result<Robot, HwError> {
        let sim = SimRobot::start(&profile.hardware, 1).map_err(|e| HwError::Sim(e.to_string()))?;
        let hw = sim.hardware_config(&profile.hardware);
        let mut robot = Robot::start(&hw, log).await?;
        robot.sim = Some(sim);
        Ok(robot)
    }

    /// Start on buses the caller opened. Must be called inside a tokio runtime.
    pub fn start_with(
        hw: &HardwareConfig,
        transports: Transports,
        log: Option<SharedLog>,
    ) -> Result<Robot, HwError> {
        let mut buses: HashMap<String, Rs485Handle> = HashMap::new();
        for (name, spec) in transports.rs485 {
            let cfg = hw
                .rs485
                .iter()
                .find(|b| b.name == name)
                .ok_or_else(|| HwError::Port {
                    bus: name.clone(),
                    message: "no such bus in the profile".into(),
                })?;
            buses.insert(name, Rs485Handle::spawn(Rs485Settings::from(cfg), spec));
        }
        let bus = |name: &str| {
            buses.get(name).cloned().ok_or_else(|| HwError::Port {
                bus: name.to_string(),
                message: "no transport for this bus".into(),
            })
        };
        let hubs = hw
            .hubs
            .iter()
            .map(|h| {
                Ok(HubDriver {
                    name: h.name.as_str().into(),
                    cfg: h.clone(),
                    bus: bus(&h.bus)?,
                })
            })
            .collect::<Result<Vec<_>, HwError>>()?;
        let actuator = |a: &crate::profile::hardware::ActuatorConfig| {
            Ok::<_, HwError>(ActuatorDriver {
                name: a.name.as_str().into(),
                cfg: a.clone(),
                bus: bus(&a.bus)?,
            })
        };
        let press = actuator(&hw.press)?;
        let arm = hw
            .arm_pitch
            .iter()
            .map(|j| actuator(&j.actuator))
            .collect::<Result<Vec<_>, _>>()?;
        let cutter = CutterDriver {
            name: hw.cutter.name.as_str().into(),
            cfg: hw.cutter.clone(),
            bus: bus(&hw.cutter.bus)?,
        };
        let gimbal = GimbalDriver {
            name: hw.gimbal.name.as_str().into(),
            cfg: hw.gimbal.clone(),
            bus: bus(&hw.gimbal.bus)?,
        };
        let can = CanHandle::spawn(
            transports.can,
            Duration::from_millis(hw.can.timeout_ms),
            hw.can.retries,
        );
        let roll = RollDriver {
            name: hw.roll.name.as_str().into(),
            cfg: hw.roll.clone(),
            bus: can,
        };
        let (state_tx, state_rx) = watch::channel(RobotState::default());
        let inner = Arc::new(Inner {
            hw: hw.clone(),
            hubs,
            press,
            arm,
            cutter,
            gimbal,
            roll,
            gate: Mutex::new(SafetyGate::new(hw)),
            log,
            t0: Instant::now(),
            last_operator: Mutex::new(Instant::now()),
            state_tx,
            buses: buses.into_values().collect(),
        });
        let (shutdown, shutdown_rx) = watch::channel(false);
        tokio::spawn(control_loop(inner.clone(), shutdown_rx));
        Ok(Robot {
            inner,
            state_rx,
            shutdown,
            rt: tokio::runtime::Handle::current(),
            sim: None,
        })
    }

    /// Pass an operator command through the safety gate. An accepted command is sent on the
    /// next control tick; an e-stop is sent at once.
    pub fn send(&self, cmd: OperatorCommand) -> Verdict {
        *lock(&self.inner.last_operator) = Instant::now();
        let verdict = lock(&self.inner.gate).check(&cmd);
        let t_s = self.inner.now_s();
        if cmd != OperatorCommand::Heartbeat {
            let command = serde_json::to_string(&cmd).unwrap_or_else(|_| format!("{cmd:?}"));
            let device = command_device(&self.inner.hw, &cmd);
            match &verdict {
                Verdict::Accepted => self.inner.log(Record::Command {
                    t_s,
                    device,
                    command,
                    detail: None,
                }),
                Verdict::Refused(reason) => {
                    tracing::warn!(%reason, "command refused");
                    self.inner.log(Record::Refused {
                        t_s,
                        device,
                        command,
                        reason: reason.clone(),
                    })
                }
            }
        }
        if cmd == OperatorCommand::EStop {
            let inner = self.inner.clone();
            self.rt.spawn(async move { inner.stop_all().await });
        }
        verdict
    }

    /// E-stop (key or program): latch, stop every drive and the cutter now, report timing.
    pub async fn estop(&self, reason: &str) -> EstopReport {
        self.inner.log(Record::Operator {
            t_s: self.inner.now_s(),
            action: format!("e-stop: {reason}"),
        });
        self.inner.estop(reason).await
    }

    /// Latest state; `changed().await` on it to follow every tick.
    pub fn state(&self) -> watch::Receiver<RobotState> {
        self.state_rx.clone()
    }

    pub fn odometry_m(&self) -> f64 {
        self.state_rx.borrow().odometry_m
    }

    /// Give a live camera frame the robot's wheel odometry (when the source has none), so the
    /// run recorded from a live survey carries `odometry_m` and replays like any run.
    pub fn stamp_frame(&self, frame: &mut crate::source::Frame) {
        if frame.odometry_m.is_none() {
            frame.odometry_m = Some(self.odometry_m());
        }
    }

    /// The simulated robot's handle (fault injection), when started with `start_simulated`.
    pub fn sim(&self) -> Option<&SimHandle> {
        self.sim.as_ref().map(|s| &s.handle)
    }

    /// Port names of the simulator, when simulated: (bus, path) and the SLCAN port.
    pub fn sim_ports(&self) -> Option<(Vec<(String, String)>, String)> {
        self.sim
            .as_ref()
            .map(|s| (s.rs485_ports.clone(), s.slcan_port.clone()))
    }

    /// RS485 bus statistics: (bus name, transactions, failures, busy µs).
    pub fn bus_stats(&self) -> Vec<(String, u64, u64, u64)> {
        use std::sync::atomic::Ordering::Relaxed;
        self.inner
            .buses
            .iter()
            .map(|b| {
                (
                    b.name().to_string(),
                    b.stats.transactions.load(Relaxed),
                    b.stats.failures.load(Relaxed),
                    b.stats.busy_us.load(Relaxed),
                )
            })
            .collect()
    }

    /// On a panic anywhere in the program: e-stop (best effort, waits up to 200 ms).
    pub fn install_panic_estop(&self) {
        let inner = self.inner.clone();
        let rt = self.rt.clone();
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            previous(info);
            let inner = inner.clone();
            let (tx, rx) = std::sync::mpsc::channel();
            rt.spawn(async move {
                inner.estop("program panicked").await;
                let _ = tx.send(());
            });
            let _ = rx.recv_timeout(Duration::from_millis(200));
        }));
    }

    /// Stop the control loop after sending stops to every device.
    pub async fn shutdown(self) {
        self.inner.stop_all().await;
        let _ = self.shutdown.send(true);
    }
}

impl Drop for Robot {
    fn drop(&mut self) {
        let _ = self.shutdown.send(true);
        let inner = self.inner.clone();
        self.rt.spawn(async move { inner.stop_all().await });
    }
}

fn command_device(hw: &HardwareConfig, cmd: &OperatorCommand) -> String {
    use OperatorCommand as C;
    match cmd {
        C::Drive { .. } | C::Stop => "hubs".into(),
        C::Press { .. } => hw.press.name.clone(),
        C::Joint { joint, .. } => hw
            .arm_pitch
            .get(*joint)
            .map_or("arm".into(), |j| j.actuator.name.clone()),
        C::Roll { .. } => hw.roll.name.clone(),
        C::Gimbal { .. } => hw.gimbal.name.clone(),
        C::ArmCutter | C::DisarmCutter | C::Cutter { .. } => hw.cutter.name.clone(),
        C::EStop | C::ClearEStop | C::Heartbeat => "robot".into(),
    }
}

impl Inner {
    fn now_s(&self) -> f64 {
        self.t0.elapsed().as_secs_f64()
    }

    fn log(&self, r: Record) {
        if let Some(l) = &self.log {
            if let Err(e) = lock(l).write(&r) {
                tracing::error!("survey log: {e}");
            }
        }
    }

    fn fault(&self, device: &str, fault: String) {
        tracing::warn!(device, %fault, "fault");
        self.log(Record::Fault {
            t_s: self.now_s(),
            device: device.to_string(),
            fault,
        });
    }

    async fn estop(&self, reason: &str) -> EstopReport {
        lock(&self.gate).estop(reason);
        self.fault("robot", format!("e-stop: {reason}"));
        self.stop_all().await
    }

    /// Urgent stop frames to every drive, actuator, the roll motor and the cutter, in parallel.
    async fn stop_all(&self) -> EstopReport {
        let t = Instant::now();
        let mut failures = Vec::new();
        let hubs = join_all(self.hubs.iter().map(|h| h.estop()));
        let acts = join_all(
            std::iter::once(&self.press)
                .chain(self.arm.iter())
                .map(|a| a.stop()),
        );
        // Futures are polled in this order, so the urgent queue gets hubs, cutter, actuators.
        let (hubs, cutter, acts, roll) =
            tokio::join!(hubs, self.cutter.stop(), acts, self.roll.stop());
        for r in hubs.into_iter().chain(acts).chain(std::iter::once(cutter)) {
            if let Err(e) = r {
                failures.push(e.to_string());
            }
        }
        if let Err(e) = roll {
            failures.push(e.to_string());
        }
        EstopReport {
            elapsed_ms: t.elapsed().as_secs_f64() * 1000.0,
            failures,
        }
    }

    async fn apply(&self, cmd: &DeviceCommand) -> Vec<(String, String)> {
        let mut errs = Vec::new();
        match cmd {
            DeviceCommand::Wheels {
                left_rpm,
                right_rpm,
            } => {
                let r = join_all(
                    self.hubs
                        .iter()
                        .map(|h| h.set_speed(*left_rpm, *right_rpm, Priority::Normal)),
                )
                .await;
                for (h, r) in self.hubs.iter().zip(r) {
                    if let Err(e) = r {
                        errs.push((h.name.to_string(), e.to_string()));
                    }
                }
            }
            DeviceCommand::Actuator {
                device,
                stroke_mm,
                speed_mm_s,
            } => {
                let a = std::iter::once(&self.press)
                    .chain(self.arm.iter())
                    .find(|a| &*a.name == device);
                if let Some(a) = a {
                    if let Err(e) = a.move_to(*stroke_mm, *speed_mm_s).await {
                        errs.push((device.clone(), e.to_string()));
                    }
                }
            }
            DeviceCommand::Roll {
                angle_deg,
                speed_dps,
            } => {
                if let Err(e) = self.roll.move_to(*angle_deg, *speed_dps).await {
                    errs.push((self.roll.name.to_string(), e.to_string()));
                }
            }
            DeviceCommand::Gimbal { tilt_deg } => {
                if let Err(e) = self.gimbal.set_tilt(*tilt_deg).await {
                    errs.push((self.gimbal.name.to_string(), e.to_string()));
                }
            }
            DeviceCommand::Cutter { enabled, speed_rpm } => {
                let p = if *enabled {
                    Priority::Normal
                } else {
                    Priority::Urgent
                };
                if let Err(e) = self.cutter.set(*enabled, *speed_rpm, p).await {
                    errs.push((self.cutter.name.to_string(), e.to_string()));
                }
            }
            DeviceCommand::EnableDrives => {
                let ms = self.device_comm_timeout_ms();
                let r = join_all(self.hubs.iter().map(|h| h.init(ms))).await;
                for (h, r) in self.hubs.iter().zip(r) {
                    if let Err(e) = r {
                        errs.push((h.name.to_string(), e.to_string()));
                    }
                }
            }
        }
        errs
    }

    /// What the drivers' own comm-loss timeouts are set to: 20 control periods (the slow
    /// devices are polled every 5th tick or so), 200 ms at least, 2 s at most.
    fn device_comm_timeout_ms(&self) -> u16 {
        (self.hw.control_period_ms * 20).clamp(200, 2000) as u16
    }
}

#[derive(Default)]
struct Health {
    failures: u32,
    lost: bool,
    faults: Vec<String>,
    last_error: Option<String>,
}

/// Record one poll outcome; returns (newly lost, new fatal fault, recovered).
fn track<S>(
    inner: &Inner,
    health: &mut HashMap<String, Health>,
    name: &str,
    result: &Result<S, String>,
    faults: &[NamedFault],
) -> (bool, Option<String>, bool) {
    let mut out = (false, None, false);
    if matches!(result, Err(e) if e == SKIPPED) {
        return out;
    }
    let h = health.entry(name.to_string()).or_default();
    match result {
        Ok(_) => {
            if h.lost {
                out.2 = true;
                inner.fault(name, "link restored: the device answers again".into());
            }
            h.failures = 0;
            h.lost = false;
            h.last_error = None;
            let names: Vec<String> = faults.iter().map(|f| f.name.clone()).collect();
            for f in faults {
                if !h.faults.contains(&f.name) {
                    inner.fault(name, f.name.clone());
                    if f.fatal && out.1.is_none() {
                        out.1 = Some(format!("{name}: {}", f.name));
                    }
                }
            }
            h.faults = names;
        }
        Err(e) => {
            h.failures += 1;
            h.last_error = Some(e.clone());
            if !h.lost && h.failures >= inner.hw.lost_after_failures.max(1) {
                h.lost = true;
                out.0 = true;
                inner.fault(name, e.clone());
            }
        }
    }
    out
}

/// Marks a device not polled this tick (its turn comes later): no news, not a failure.
const SKIPPED: &str = "not polled this tick";

fn reading<S: Clone>(
    name: &str,
    health: &HashMap<String, Health>,
    r: &Result<S, String>,
    prev: Option<&S>,
) -> DeviceReading<S> {
    let h = health.get(name);
    if matches!(r, Err(e) if e == SKIPPED) {
        let lost = h.is_some_and(|h| h.lost);
        return DeviceReading {
            name: name.to_string(),
            link: match (lost, prev.is_some()) {
                (true, _) => LinkHealth::Lost,
                (false, true) => LinkHealth::Ok,
                (false, false) => LinkHealth::Unknown,
            },
            state: prev.cloned(),
            last_error: h.and_then(|h| h.last_error.clone()),
        };
    }
    DeviceReading {
        name: name.to_string(),
        link: match (r, h.is_some_and(|h| h.lost)) {
            (Ok(_), _) => LinkHealth::Ok,
            (Err(_), true) => LinkHealth::Lost,
            (Err(_), false) => LinkHealth::Unknown,
        },
        state: r.as_ref().ok().cloned().or_else(|| prev.cloned()),
        last_error: h.and_then(|h| h.last_error.clone()),
    }
}

async fn control_loop(inner: Arc<Inner>, mut shutdown: watch::Receiver<bool>) {
    let hw = inner.hw.clone();
    let ms = inner.device_comm_timeout_ms();
    let mut health: HashMap<String, Health> = HashMap::new();
    // Initialise every device; failures show up as lost links on the first polls.
    let inits = join_all(inner.hubs.iter().map(|h| h.init(ms))).await;
    for (h, r) in inner.hubs.iter().zip(inits) {
        if let Err(e) = r {
            inner.fault(&h.name, format!("init failed: {e}"));
        }
    }
    for a in std::iter::once(&inner.press).chain(inner.arm.iter()) {
        if let Err(e) = a.init(ms).await {
            inner.fault(&a.name, format!("init failed: {e}"));
        }
    }
    if let Err(e) = inner.cutter.init(ms).await {
        inner.fault(&inner.cutter.name, format!("init failed: {e}"));
    }
    let period = Duration::from_millis(hw.control_period_ms);
    let mut iv = tokio::time::interval(period);
    iv.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut odo = WheelOdometry::from_profile(&hw);
    let mut prev = RobotState::default();
    let operator_timeout = Duration::from_millis(hw.operator_timeout_ms);
    let mut ticks: u64 = 0;
    let mut rate_t = Instant::now();
    let mut rate_ticks = 0u64;
    let mut loop_hz = 0.0;
    let mut last_wheels_sent: Option<(f64, f64)> = None;
    let roll_flags: Mutex<Vec<NamedFault>> = Mutex::new(Vec::new());
    loop {
        tokio::select! {
            _ = iv.tick() => {}
            _ = shutdown.changed() => break,
        }
        ticks += 1;
        let now_s = inner.now_s();
        // Operator watchdog (an SSH drop freezes the TUI's heartbeats).
        let quiet = lock(&inner.last_operator).elapsed();
        let halted = {
            let mut g = lock(&inner.gate);
            if g.in_motion() && quiet > operator_timeout {
                g.halt(&format!(
                    "operator link quiet for {} ms (limit {} ms)",
                    quiet.as_millis(),
                    operator_timeout.as_millis()
                ));
                true
            } else {
                false
            }
        };
        if halted {
            inner.fault("operator", "operator link quiet: motion stopped".into());
        }
        let (cmds, notes) = {
            let mut g = lock(&inner.gate);
            (g.tick(now_s), g.take_notes())
        };
        for n in notes {
            inner.fault("safety-gate", n);
        }
        for c in &cmds {
            // An unchanged wheel set-point is re-sent only every 5th tick (a keep-alive for
            // drivers with a comm-loss timeout), leaving the bus to the polls.
            if let DeviceCommand::Wheels {
                left_rpm,
                right_rpm,
            } = c
            {
                if Some((*left_rpm, *right_rpm)) == last_wheels_sent && !ticks.is_multiple_of(5) {
                    continue;
                }
                last_wheels_sent = Some((*left_rpm, *right_rpm));
            }
            let final_wheels = matches!(c, DeviceCommand::Wheels { .. })
                && lock(&inner.gate).wheel_output() == (0.0, 0.0);
            if !matches!(c, DeviceCommand::Wheels { .. }) || final_wheels {
                inner.log(Record::Command {
                    t_s: now_s,
                    device: "gate".into(),
                    command: serde_json::to_string(c).unwrap_or_default(),
                    detail: Some("sent to drivers".into()),
                });
            }
            for (dev, e) in inner.apply(c).await {
                // A command that gets no answer counts like a failed poll: it can mark the
                // device lost and stop motion now rather than after the next poll.
                let (lost, _, _) = track(&inner, &mut health, &dev, &Err::<(), _>(e.clone()), &[]);
                if !lost {
                    inner.fault(&dev, e);
                } else if lock(&inner.gate).estopped().is_none() {
                    inner.estop(&format!("{dev} stopped answering")).await;
                }
            }
        }
        // Poll: hub drivers and the roll motor (own bus) every tick, the cutter every tick
        // while it runs; the rest take turns, one per tick. A lost device is tried every 10th
        // tick so its timeouts do not hog the bus.
        let cutter_running = lock(&inner.gate).cutter_running();
        let mut slow: Vec<&str> = std::iter::once(&inner.press)
            .chain(inner.arm.iter())
            .map(|a| &*a.name)
            .collect();
        slow.push(&inner.gimbal.name);
        if !cutter_running {
            slow.push(&inner.cutter.name);
        }
        let skip = |name: &str| {
            if health.get(name).is_some_and(|h| h.lost) {
                return !ticks.is_multiple_of(10);
            }
            match slow.iter().position(|n| *n == name) {
                Some(i) => ticks % slow.len() as u64 != i as u64,
                None => false,
            }
        };
        let not_polled = || Err::<(), String>(SKIPPED.into());
        let hub_polls = join_all(inner.hubs.iter().map(|h| {
            let s = skip(&h.name);
            async move {
                if s {
                    not_polled().map(|_| HubState::default())
                } else {
                    h.poll().await.map_err(|e| e.to_string())
                }
            }
        }));
        let act_polls = join_all(
            std::iter::once(&inner.press)
                .chain(inner.arm.iter())
                .map(|a| {
                    let s = skip(&a.name);
                    async move {
                        if s {
                            not_polled().map(|_| ActuatorState::default())
                        } else {
                            a.poll().await.map_err(|e| e.to_string())
                        }
                    }
                }),
        );
        let roll_skip = skip(&inner.roll.name);
        let cut_skip = skip(&inner.cutter.name);
        let gim_skip = skip(&inner.gimbal.name);
        let (hubs, acts, roll, cutter, gimbal) = tokio::join!(
            hub_polls,
            act_polls,
            async {
                if roll_skip {
                    not_polled().map(|_| RollState::default())
                } else {
                    let mut r = inner.roll.poll().await.map_err(|e| e.to_string());
                    // Error flags (status 1) are read every 10th tick and held in between.
                    if let (Ok(_), 0) = (&r, ticks % 10) {
                        match inner.roll.read_error_flags().await {
                            Ok(f) => *roll_flags.lock().unwrap_or_else(|p| p.into_inner()) = f,
                            Err(e) => r = Err(e.to_string()),
                        }
                    }
                    if let Ok(s) = &mut r {
                        s.faults
                            .extend(roll_flags.lock().unwrap_or_else(|p| p.into_inner()).clone());
                    }
                    r
                }
            },
            async {
                if cut_skip {
                    not_polled().map(|_| CutterState::default())
                } else {
                    inner.cutter.poll().await.map_err(|e| e.to_string())
                }
            },
            async {
                if gim_skip {
                    not_polled().map(|_| GimbalState::default())
                } else {
                    inner.gimbal.poll().await.map_err(|e| e.to_string())
                }
            }
        );
        // Health, faults, and the reasons to stop.
        let mut stop_reason: Option<String> = None;
        let mut note = |(lost, fatal, _): (bool, Option<String>, bool), name: &str| {
            if lost && stop_reason.is_none() {
                stop_reason = Some(format!("{name} stopped answering"));
            }
            if let Some(f) = fatal {
                stop_reason.get_or_insert(f);
            }
        };
        for (h, r) in inner.hubs.iter().zip(&hubs) {
            let f: Vec<NamedFault> = r
                .as_ref()
                .map(|s| {
                    s.left
                        .faults
                        .iter()
                        .chain(&s.right.faults)
                        .cloned()
                        .collect()
                })
                .unwrap_or_default();
            note(track(&inner, &mut health, &h.name, r, &f), &h.name);
        }
        for (a, r) in std::iter::once(&inner.press)
            .chain(inner.arm.iter())
            .zip(&acts)
        {
            let f = r.as_ref().map(|s| s.faults.clone()).unwrap_or_default();
            note(track(&inner, &mut health, &a.name, r, &f), &a.name);
        }
        let f = roll.as_ref().map(|s| s.faults.clone()).unwrap_or_default();
        note(
            track(&inner, &mut health, &inner.roll.name, &roll, &f),
            &inner.roll.name,
        );
        let f = cutter
            .as_ref()
            .map(|s| s.faults.clone())
            .unwrap_or_default();
        note(
            track(&inner, &mut health, &inner.cutter.name, &cutter, &f),
            &inner.cutter.name,
        );
        let f = gimbal
            .as_ref()
            .map(|s| s.faults.clone())
            .unwrap_or_default();
        // A gimbal fault is reported but does not stop motion.
        let _ = track(&inner, &mut health, &inner.gimbal.name, &gimbal, &f);
        if let Some(reason) = stop_reason {
            if lock(&inner.gate).estopped().is_none() {
                let report = inner.estop(&reason).await;
                tracing::warn!(elapsed_ms = report.elapsed_ms, "stopped: {reason}");
            }
        }
        // Odometry from every wheel that was read.
        let mut counts = Vec::new();
        for r in &hubs {
            match r {
                Ok(s) => {
                    counts.push(Some(s.left.encoder_counts));
                    counts.push(Some(s.right.encoder_counts));
                }
                Err(_) => counts.extend([None, None]),
            }
        }
        odo.update(&counts);
        // Gate inputs and the published state.
        let all_ok = health.values().all(|h| !h.lost && h.faults.is_empty())
            && health.len() >= inner.hubs.len() + inner.arm.len() + 4;
        let max_wheel_rpm = hubs
            .iter()
            .filter_map(|r| r.as_ref().ok())
            .flat_map(|s| [s.left.speed_rpm.abs(), s.right.speed_rpm.abs()])
            .fold(0.0, f64::max);
        rate_ticks += 1;
        if rate_t.elapsed() >= Duration::from_secs(1) {
            loop_hz = rate_ticks as f64 / rate_t.elapsed().as_secs_f64();
            rate_t = Instant::now();
            rate_ticks = 0;
        }
        let arm: Vec<DeviceReading<ActuatorState>> = inner
            .arm
            .iter()
            .zip(acts.iter().skip(1))
            .enumerate()
            .map(|(i, (a, r))| {
                reading(
                    &a.name,
                    &health,
                    r,
                    prev.arm.get(i).and_then(|d| d.state.as_ref()),
                )
            })
            .collect();
        let joint_angles_deg = arm
            .iter()
            .zip(&hw.arm_pitch)
            .map(|(d, j)| {
                d.state
                    .as_ref()
                    .map(|s| angle_for_stroke_deg(j, s.stroke_mm))
            })
            .collect();
        let (estop, cutter_armed, wheel_setpoint_rpm) = {
            let g = lock(&inner.gate);
            (
                g.estopped().map(String::from),
                g.cutter_armed(),
                g.wheel_output(),
            )
        };
        let mut faults = Vec::new();
        let mut names: Vec<&String> = health.keys().collect();
        names.sort();
        for n in names {
            let h = &health[n];
            for f in &h.faults {
                faults.push(format!("{n}: {f}"));
            }
            if h.lost {
                faults.push(format!("{n}: not answering"));
            }
        }
        let state = RobotState {
            t_s: now_s,
            hubs: inner
                .hubs
                .iter()
                .zip(&hubs)
                .enumerate()
                .map(|(i, (h, r))| {
                    reading(
                        &h.name,
                        &health,
                        r,
                        prev.hubs.get(i).and_then(|d| d.state.as_ref()),
                    )
                })
                .collect(),
            odometry_m: odo.odometry_m(),
            press: reading(
                &inner.press.name,
                &health,
                &acts[0],
                prev.press.state.as_ref(),
            ),
            arm,
            joint_angles_deg,
            roll: reading(&inner.roll.name, &health, &roll, prev.roll.state.as_ref()),
            cutter: reading(
                &inner.cutter.name,
                &health,
                &cutter,
                prev.cutter.state.as_ref(),
            ),
            cutter_armed,
            gimbal: reading(
                &inner.gimbal.name,
                &health,
                &gimbal,
                prev.gimbal.state.as_ref(),
            ),
            wheel_setpoint_rpm,
            estop,
            faults,
            loop_hz,
            ticks,
        };
        lock(&inner.gate).observe(GateInputs {
            max_wheel_rpm,
            press_stroke_mm: state.press.state.as_ref().map(|s| s.stroke_mm),
            all_devices_ok: all_ok,
        });
        if ticks.is_multiple_of(10) {
            inner.log(Record::Actuators {
                t_s: now_s,
                state: serde_json::to_value(&state).unwrap_or_default(),
            });
        }
        prev = state.clone();
        let _ = inner.state_tx.send(state);
    }
}
