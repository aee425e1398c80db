//! The running robot: owns the drivers, the safety gate and the control loop (command, poll,
//! watch, publish, once per `control_period_ms`). It stops motion on an e-stop (key, command,
//! fatal fault), when a device stops answering and when the operator link goes quiet, and logs
//! every command, refusal and fault. It never interprets bytes (drivers do) and never decides
//! a limit (the gate does).

use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures::future::join_all;
use serde::Serialize;
use tokio::sync::watch;

use super::can::{CanBus, SlcanBus, SocketCanBus};
use super::devices::*;
use super::gate::{DeviceCommand, OperatorCommand, SafetyGate, UnansweredStops, Verdict};
use super::rs485::{open_serial, BusErrorKind, PortSpec, Priority, Rs485Handle, Rs485Settings};
use super::sim::{SimHandle, SimRobot};
use crate::profile::hardware::{CanKind, HardwareConfig};
use crate::profile::Profile;
use crate::surveylog::Record;

/// The survey log, shared with whoever else writes it (the survey): its one writer thread.
pub type SharedLog = crate::surveylog::LogHandle;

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
    /// From the call to the end of the first round: one stop frame to every device, each
    /// tried once, so a dead device delays the others by one timeout at most.
    pub first_round_ms: f64,
    /// From the call to the last stop frame answered (or failed) on every bus, retries
    /// included.
    pub elapsed_ms: f64,
    pub failures: Vec<String>,
    /// Devices whose stop got no answer: the control loop re-sends it until they answer.
    pub unanswered: Vec<String>,
}

/// The buses a robot runs on, when the caller opens them (tests, peers).
pub struct Transports {
    pub rs485: Vec<(String, PortSpec)>,
    pub can: Box<dyn CanBus>,
}

pub(super) struct Inner {
    pub(super) hw: HardwareConfig,
    pub(super) hubs: Vec<HubDriver>,
    pub(super) press: ActuatorDriver,
    pub(super) arm: Vec<ActuatorDriver>,
    pub(super) cutter: CutterDriver,
    pub(super) gimbal: GimbalDriver,
    pub(super) roll: RollDriver,
    pub(super) gate: Mutex<SafetyGate>,
    log: Option<SharedLog>,
    /// The origin of every `t_s` the robot logs (the survey session aligns it with its own).
    t0: Mutex<Instant>,
    pub(super) last_operator: Mutex<Instant>,
    pub(super) state_tx: watch::Sender<RobotState>,
    buses: Vec<Rs485Handle>,
    /// Each device's drive-side watchdog, as the profile gives it (None: it has none).
    pub(super) watchdogs: HashMap<String, Option<u32>>,
    /// Devices whose link is lost (their stop frames go out last).
    pub(super) lost: Mutex<HashSet<String>>,
    /// Devices whose last stop frame was not answered: re-sent until it is. The e-stop
    /// latch is not released while it holds a device (see [`Inner::unanswered_stops_now`]).
    pub(super) unanswered_stops: Mutex<BTreeSet<String>>,
    /// E-stops whose stop frames are still going out (their answers not all in).
    stops_in_flight: Arc<AtomicUsize>,
}

/// One e-stop's stop frames going out, from the latch (taken under the gate's lock, so no
/// ClearEStop comes between) until [`Inner::stop_all`] has settled `unanswered_stops`.
struct StopsInFlight(Arc<AtomicUsize>);

impl StopsInFlight {
    fn new(count: &Arc<AtomicUsize>) -> StopsInFlight {
        count.fetch_add(1, Ordering::SeqCst);
        StopsInFlight(count.clone())
    }
}

impl Drop for StopsInFlight {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// A device a stop frame goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum StopTarget {
    Hub(usize),
    /// 0 is the pressing mechanism, 1.. the arm's actuators.
    Actuator(usize),
    Cutter,
    Roll,
}

/// Handle on the running robot. Dropping it stops the control loop and sends stops.
pub struct Robot {
    inner: Arc<Inner>,
    state_rx: watch::Receiver<RobotState>,
    shutdown: watch::Sender<bool>,
    rt: tokio::runtime::Handle,
    sim: Option<SimRobot>,
}

pub(super) fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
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
        let watchdogs = hw
            .drive_watchdogs()
            .into_iter()
            .map(|w| (w.device, w.ms))
            .collect();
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
            t0: Mutex::new(Instant::now()),
            last_operator: Mutex::new(Instant::now()),
            state_tx,
            buses: buses.into_values().collect(),
            watchdogs,
            lost: Mutex::new(HashSet::new()),
            unanswered_stops: Mutex::new(BTreeSet::new()),
            stops_in_flight: Arc::new(AtomicUsize::new(0)),
        });
        let (shutdown, shutdown_rx) = watch::channel(false);
        tokio::spawn(super::control::run(inner.clone(), shutdown_rx));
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
        let mut in_flight = None;
        let verdict = {
            let mut g = lock(&self.inner.gate);
            if cmd == OperatorCommand::ClearEStop {
                g.stops_unanswered(self.inner.unanswered_stops_now());
            }
            let v = g.check(&cmd);
            // Under the gate's lock, so no motion request slips between latch and inhibit,
            // and no ClearEStop between latch and stop frames.
            match &cmd {
                OperatorCommand::EStop => {
                    self.inner.inhibit_motion(true);
                    in_flight = Some(StopsInFlight::new(&self.inner.stops_in_flight));
                }
                OperatorCommand::ClearEStop if v.is_accepted() && g.estopped().is_none() => {
                    self.inner.inhibit_motion(false)
                }
                _ => {}
            }
            v
        };
        // The stop frames go out before anything is written to the log.
        if let Some(in_flight) = in_flight {
            let inner = self.inner.clone();
            self.rt.spawn(async move {
                inner.stop_all().await;
                drop(in_flight);
            });
        }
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
        verdict
    }

    /// E-stop (key or program): latch, stop every drive and the cutter now, report timing.
    pub async fn estop(&self, reason: &str) -> EstopReport {
        let t_s = self.inner.now_s();
        let report = self.inner.estop(reason).await;
        self.inner.log(Record::Operator {
            t_s,
            action: format!("e-stop: {reason}"),
        });
        report
    }

    /// E-stop from outside the runtime (an exit path, a signal thread) and wait up to
    /// `wait` for the answers. `None` when they did not all come in time (or the runtime is
    /// gone). Inside the runtime it cannot wait: it sends the stop and returns `None`.
    pub fn stop_blocking(&self, reason: &str, wait: Duration) -> Option<EstopReport> {
        let inner = self.inner.clone();
        let reason = reason.to_string();
        let (tx, rx) = std::sync::mpsc::channel();
        self.rt.spawn(async move {
            let _ = tx.send(inner.estop(&reason).await);
        });
        if tokio::runtime::Handle::try_current().is_ok() {
            return None;
        }
        rx.recv_timeout(wait).ok()
    }

    /// End the control loop (after the stops: see [`super::exit::LiveRobot`]).
    pub fn end_control(&self) {
        let _ = self.shutdown.send(true);
    }

    /// Put the origin of the robot's `t_s` at `origin`, so its records share the survey's
    /// clock (one timeline in the log: replay seeks by it).
    pub fn align_clock(&self, origin: Instant) {
        *lock(&self.inner.t0) = origin;
    }

    /// Seconds on the robot's clock (see [`Robot::align_clock`]).
    pub fn now_s(&self) -> f64 {
        self.inner.now_s()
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

    /// On a panic anywhere in the program: e-stop, waiting up to [`super::exit::STOP_WAIT`]
    /// for the answers.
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
            let _ = rx.recv_timeout(super::exit::STOP_WAIT);
        }));
    }

    /// Stop the control loop after sending stops to every device.
    pub async fn shutdown(self) {
        self.inner.stop_all().await;
        let _ = self.shutdown.send(true);
    }
}

impl Drop for Robot {
    /// The last handle going: stop every device (waiting for the answers when called from
    /// outside the runtime), then end the control loop.
    fn drop(&mut self) {
        let _ = self.stop_blocking("the robot handle was dropped", super::exit::STOP_WAIT);
        let _ = self.shutdown.send(true);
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
    pub(super) fn now_s(&self) -> f64 {
        lock(&self.t0).elapsed().as_secs_f64()
    }

    pub(super) fn log(&self, r: Record) {
        if let Some(l) = &self.log {
            if let Err(e) = l.write(&r) {
                tracing::error!("survey log: {e}");
            }
        }
    }

    pub(super) fn fault(&self, device: &str, fault: String) {
        tracing::warn!(device, %fault, "fault");
        self.log(Record::Fault {
            t_s: self.now_s(),
            device: device.to_string(),
            fault,
        });
    }

    /// Latch, send the stop frames, then (only then) log why.
    pub(super) async fn estop(&self, reason: &str) -> EstopReport {
        self.latch_and_stop(reason, SafetyGate::estop).await
    }

    /// As [`Inner::estop`], for a fault the control loop has just found in a device: the
    /// gate refuses ClearEStop until it has observed the devices since (see
    /// [`SafetyGate::estop_for_fault`]).
    pub(super) async fn estop_for_fault(&self, reason: &str) -> EstopReport {
        self.latch_and_stop(reason, SafetyGate::estop_for_fault)
            .await
    }

    async fn latch_and_stop(&self, reason: &str, latch: fn(&mut SafetyGate, &str)) -> EstopReport {
        // Inhibited first, so motion stops at the queues even if the gate's lock is held
        // (a panic hook); and again under the lock, as `Robot::send` does: a ClearEStop that
        // came between (the gate not yet latched) must not leave the latch uninhibited.
        self.inhibit_motion(true);
        let in_flight = {
            let mut g = lock(&self.gate);
            latch(&mut g, reason);
            self.inhibit_motion(true);
            StopsInFlight::new(&self.stops_in_flight)
        };
        let report = self.stop_all().await;
        drop(in_flight);
        self.fault("robot", format!("e-stop: {reason}"));
        for d in &report.unanswered {
            self.fault(
                d,
                "stop not answered: re-sent until the device answers".into(),
            );
        }
        report
    }

    /// The stops not answered yet, for the gate to judge a ClearEStop on: an e-stop's frames
    /// still going out, and the devices that did not answer theirs.
    pub(super) fn unanswered_stops_now(&self) -> UnansweredStops {
        UnansweredStops {
            in_flight: self.stops_in_flight.load(Ordering::SeqCst) > 0,
            devices: lock(&self.unanswered_stops).iter().cloned().collect(),
        }
    }

    /// Drop motion requests at every bus queue's head (while the e-stop is latched), or let
    /// them through again.
    pub(super) fn inhibit_motion(&self, on: bool) {
        for b in &self.buses {
            b.inhibit_motion(on);
        }
        self.roll.bus.inhibit_motion(on);
    }

    /// Tell every bus when this tick's set-points were decided (see
    /// [`Rs485Handle::mark_decision_time`]).
    pub(super) fn mark_decision_time(&self, boot_s: f64) {
        for b in &self.buses {
            b.mark_decision_time(boot_s);
        }
        self.roll.bus.mark_decision_time(boot_s);
    }

    pub(super) fn actuators(&self) -> impl Iterator<Item = &ActuatorDriver> {
        std::iter::once(&self.press).chain(self.arm.iter())
    }

    /// Every device a stop goes to, in the order the stops go out on a shared line: wheels
    /// first, then the cutter, then the actuators; the roll motor has its own bus.
    pub(super) fn stop_targets(&self) -> Vec<(StopTarget, Arc<str>)> {
        let mut v: Vec<(StopTarget, Arc<str>)> = (0..self.hubs.len())
            .map(|i| (StopTarget::Hub(i), self.hubs[i].name.clone()))
            .collect();
        v.push((StopTarget::Cutter, self.cutter.name.clone()));
        v.extend(
            self.actuators()
                .enumerate()
                .map(|(i, a)| (StopTarget::Actuator(i), a.name.clone())),
        );
        v.push((StopTarget::Roll, self.roll.name.clone()));
        v
    }

    pub(super) fn stop_target(&self, device: &str) -> Option<StopTarget> {
        self.stop_targets()
            .into_iter()
            .find(|(_, n)| &**n == device)
            .map(|(t, _)| t)
    }

    /// One device's stop frame: the hub's e-stop word, the actuator's stop word, cutter off,
    /// RMD 0x81.
    pub(super) async fn stop_one(&self, target: StopTarget, prio: Priority) -> Result<(), String> {
        match target {
            StopTarget::Hub(i) => self.hubs[i].estop(prio).await.map_err(|e| e.to_string()),
            StopTarget::Actuator(i) => match self.actuators().nth(i) {
                Some(a) => a.stop(prio).await.map_err(|e| e.to_string()),
                None => Ok(()),
            },
            StopTarget::Cutter => self.cutter.stop(prio).await.map_err(|e| e.to_string()),
            StopTarget::Roll => self.roll.stop(prio).await.map_err(|e| e.to_string()),
        }
    }

    /// Stop frames to every device, on every bus at once. First round: one frame each,
    /// tried once, devices already known lost last, so nobody waits for a dead device's
    /// retries. Second round: the ones that did not answer, with the bus's retries. Those
    /// still silent are re-sent their stop by the control loop until they answer.
    pub(super) async fn stop_all(&self) -> EstopReport {
        let t = Instant::now();
        let lost = lock(&self.lost).clone();
        let mut order = self.stop_targets();
        order.sort_by_key(|(_, name)| lost.contains(&**name));
        let first = self.stop_round(&order, Priority::UrgentOnce).await;
        let first_round_ms = t.elapsed().as_secs_f64() * 1000.0;
        let again: Vec<(StopTarget, Arc<str>)> = order
            .into_iter()
            .filter(|(_, n)| first.contains_key(&**n))
            .collect();
        let second = self.stop_round(&again, Priority::Urgent).await;
        {
            let mut u = lock(&self.unanswered_stops);
            for (_, n) in self.stop_targets() {
                if second.contains_key(&*n) {
                    u.insert(n.to_string());
                } else {
                    u.remove(&*n);
                }
            }
        }
        EstopReport {
            first_round_ms,
            elapsed_ms: t.elapsed().as_secs_f64() * 1000.0,
            failures: second.values().cloned().collect(),
            unanswered: second.keys().cloned().collect(),
        }
    }

    /// Stop frames to `targets` in parallel; the ones that failed, with why.
    async fn stop_round(
        &self,
        targets: &[(StopTarget, Arc<str>)],
        prio: Priority,
    ) -> BTreeMap<String, String> {
        // join_all polls in order, so each bus's urgent queue takes the frames in this order.
        let results = join_all(targets.iter().map(|(t, _)| self.stop_one(*t, prio))).await;
        targets
            .iter()
            .zip(results)
            .filter_map(|((_, n), r)| r.err().map(|e| (n.to_string(), e)))
            .collect()
    }

    pub(super) async fn apply(&self, cmd: &DeviceCommand) -> Vec<(String, String)> {
        let mut errs = Vec::new();
        let mut note = |name: &str, r: Result<(), String>| {
            if let Err(e) = r {
                errs.push((name.to_string(), e));
            }
        };
        match cmd {
            DeviceCommand::Wheels {
                left_rpm,
                right_rpm,
            } => {
                let prio = if (*left_rpm, *right_rpm) == (0.0, 0.0) {
                    Priority::Normal
                } else {
                    Priority::Motion
                };
                let r = join_all(
                    self.hubs
                        .iter()
                        .map(|h| h.set_speed(*left_rpm, *right_rpm, prio)),
                )
                .await;
                for (h, r) in self.hubs.iter().zip(r) {
                    note(&h.name, news(r));
                }
            }
            DeviceCommand::Actuator {
                device,
                stroke_mm,
                speed_mm_s,
            } => {
                if let Some(a) = self.actuators().find(|a| &*a.name == device) {
                    note(device, news(a.move_to(*stroke_mm, *speed_mm_s).await));
                }
            }
            DeviceCommand::Roll {
                angle_deg,
                speed_dps,
            } => {
                let r = self.roll.move_to(*angle_deg, *speed_dps).await;
                note(&self.roll.name, can_news(r));
            }
            DeviceCommand::Gimbal { tilt_deg } => {
                note(
                    &self.gimbal.name,
                    news(self.gimbal.set_tilt(*tilt_deg).await),
                );
            }
            DeviceCommand::Cutter { enabled, speed_rpm } => {
                let p = if *enabled {
                    Priority::Motion
                } else {
                    Priority::Urgent
                };
                let r = self.cutter.set(*enabled, *speed_rpm, p).await;
                note(&self.cutter.name, news(r));
            }
            DeviceCommand::EnableDrives => {
                let r = join_all(self.hubs.iter().map(|h| h.init(self.watchdog(&h.name)))).await;
                for (h, r) in self.hubs.iter().zip(r) {
                    note(&h.name, news(r));
                }
            }
        }
        errs.retain(|(_, e)| e != SKIPPED);
        errs
    }

    /// The drive-side watchdog a device is given at every start.
    pub(super) fn watchdog(&self, device: &str) -> Option<u32> {
        self.watchdogs.get(device).copied().flatten()
    }
}

/// A bus result as the control loop sees it: a request that gave way to a stop (or went
/// stale in the queue while the program was frozen) is no news about the device, not a
/// failure of it.
pub(super) fn news<S>(r: Result<S, super::rs485::BusError>) -> Result<S, String> {
    r.map_err(|e| {
        if e.kind == BusErrorKind::Preempted {
            SKIPPED.to_string()
        } else {
            e.to_string()
        }
    })
}

pub(super) fn can_news<S>(r: Result<S, CanDeviceError>) -> Result<S, String> {
    r.map_err(|e| {
        if e.kind == BusErrorKind::Preempted {
            SKIPPED.to_string()
        } else {
            e.to_string()
        }
    })
}

/// Marks a device not polled this tick (its turn comes later): no news, not a failure.
pub(super) const SKIPPED: &str = "not polled this tick";
