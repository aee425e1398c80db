//! The robot's control loop, once per `control_period_ms`: notice a freeze, feed the
//! operator watchdog, send the gate's set-points, re-send unanswered stops, poll every
//! device, judge health and plausibility (stopping motion on a lost link, a fatal fault or
//! implausible answers), publish the state. Each step is a method of [`ControlLoop`].

use std::collections::HashMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use futures::future::join_all;
use tokio::sync::watch;

use super::arm::geometry::angle_for_stroke_deg;
use super::boot_clock_s;
use super::devices::*;
use super::gate::{DeviceCommand, GateInputs};
use super::odometry::WheelOdometry;
use super::plausibility::WheelCheck;
use super::robot::{
    can_news, lock, news, DeviceReading, Inner, LinkHealth, RobotState, StopTarget, SKIPPED,
};
use super::rs485::Priority;
use crate::surveylog::Record;

/// An unchanged wheel set-point is re-sent every this many ticks: a keep-alive for drives
/// whose watchdog counts only writes, leaving the bus to the polls in between.
const WHEEL_KEEPALIVE_TICKS: u64 = 5;
/// A lost device is polled, and an unanswered stop re-sent, every this many ticks, so its
/// timeouts do not take the bus from the devices that answer.
const LOST_RETRY_TICKS: u64 = 10;
const STOP_RETRY_TICKS: u64 = 5;

#[derive(Default)]
struct Health {
    failures: u32,
    lost: bool,
    faults: Vec<String>,
    last_error: Option<String>,
}

/// One poll's news of a device: (newly lost, a new fatal fault, its link just came back).
type Outcome = (bool, Option<String>, bool);

/// What one poll of every device returned (`Err(SKIPPED)`: not this device's turn).
struct Polls {
    hubs: Vec<Result<HubState, String>>,
    /// The pressing mechanism first, then the arm's actuators.
    actuators: Vec<Result<ActuatorState, String>>,
    roll: Result<RollState, String>,
    cutter: Result<CutterState, String>,
    gimbal: Result<GimbalState, String>,
}

struct ControlLoop {
    inner: Arc<Inner>,
    health: HashMap<String, Health>,
    odometry: WheelOdometry,
    plausibility: Vec<WheelCheck>,
    prev: RobotState,
    ticks: u64,
    rate_t: Instant,
    rate_ticks: u64,
    loop_hz: f64,
    last_wheels_sent: Option<(f64, f64)>,
    roll_flags: Vec<NamedFault>,
    last_tick_boot_s: Option<f64>,
    /// A gap between ticks longer than this means the program was frozen.
    stall_limit_s: f64,
    /// The loop's own clock, for the gate's ramps and the plausibility windows: it never
    /// jumps (the log's clock may be re-aligned by the survey, see `Robot::align_clock`).
    started: Instant,
}

pub(super) async fn run(inner: Arc<Inner>, mut shutdown: watch::Receiver<bool>) {
    init_devices(&inner).await;
    let hw = inner.hw.clone();
    let mut iv = tokio::time::interval(Duration::from_millis(hw.control_period_ms));
    iv.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut l = ControlLoop::new(inner);
    loop {
        tokio::select! {
            _ = iv.tick() => {}
            _ = shutdown.changed() => break,
        }
        l.tick().await;
    }
}

/// Every device's start: drive modes, ramps and the drive-side watchdog. Failures show up
/// as lost links on the first polls.
async fn init_devices(inner: &Inner) {
    let inits = join_all(inner.hubs.iter().map(|h| h.init(inner.watchdog(&h.name)))).await;
    for (h, r) in inner.hubs.iter().zip(inits) {
        if let Err(e) = r {
            inner.fault(&h.name, format!("init failed: {e}"));
        }
    }
    for a in inner.actuators() {
        if let Err(e) = a.init(inner.watchdog(&a.name)).await {
            inner.fault(&a.name, format!("init failed: {e}"));
        }
    }
    if let Err(e) = inner.cutter.init(inner.watchdog(&inner.cutter.name)).await {
        inner.fault(&inner.cutter.name, format!("init failed: {e}"));
    }
    if let Err(e) = inner.roll.init(inner.watchdog(&inner.roll.name)).await {
        inner.fault(&inner.roll.name, format!("init failed: {e}"));
    }
}

impl ControlLoop {
    fn new(inner: Arc<Inner>) -> ControlLoop {
        let hw = &inner.hw;
        let plausibility = hw
            .hubs
            .iter()
            .map(|h| WheelCheck::new(&hw.plausibility, h.counts_per_rev))
            .collect();
        // A freeze longer than the operator timeout (and than the shortest motion watchdog,
        // which has then stopped the drive by itself) makes whatever was commanded before
        // stale. Shorter gaps are a busy machine's scheduling, not a freeze: the drives'
        // watchdogs cover them and motion goes on.
        let shortest_ms = hw
            .hubs
            .iter()
            .filter_map(|h| inner.watchdog(&h.name))
            .min()
            .map_or(0, u64::from);
        let stall_limit_s = shortest_ms
            .max(hw.operator_timeout_ms)
            .max(3 * hw.control_period_ms) as f64
            / 1000.0;
        ControlLoop {
            odometry: WheelOdometry::from_profile(hw),
            plausibility,
            inner,
            health: HashMap::new(),
            prev: RobotState::default(),
            ticks: 0,
            rate_t: Instant::now(),
            rate_ticks: 0,
            loop_hz: 0.0,
            last_wheels_sent: None,
            roll_flags: Vec::new(),
            last_tick_boot_s: None,
            stall_limit_s,
            started: Instant::now(),
        }
    }

    async fn tick(&mut self) {
        self.ticks += 1;
        let now_s = self.inner.now_s();
        let loop_s = self.started.elapsed().as_secs_f64();
        let tick_boot_s = boot_clock_s();
        self.notice_freeze(tick_boot_s);
        self.inner.mark_decision_time(tick_boot_s);
        self.operator_watchdog();
        self.send_setpoints(loop_s, now_s, tick_boot_s).await;
        self.resend_unanswered_stops().await;
        let polls = self.poll().await;
        let stop_reason = self.judge(&polls, loop_s).await;
        if let Some(reason) = stop_reason {
            if lock(&self.inner.gate).estopped().is_none() {
                let report = self.inner.estop_for_fault(&reason).await;
                tracing::warn!(elapsed_ms = report.elapsed_ms, "stopped: {reason}");
            }
        }
        self.publish(now_s, polls);
    }

    /// A gap between ticks longer than the shortest drive watchdog: the process was stopped
    /// (SIGSTOP, a debugger) or the machine suspended. Whatever was commanded before is
    /// stale: stop, and let nothing move until the operator commands it again.
    fn notice_freeze(&mut self, tick_boot_s: f64) {
        let gap_s = self.last_tick_boot_s.map_or(0.0, |t| tick_boot_s - t);
        self.last_tick_boot_s = Some(tick_boot_s);
        if gap_s <= self.stall_limit_s {
            return;
        }
        let reason = format!(
            "control loop frozen for {:.0} ms (limit {:.0} ms): motion stopped; command it again",
            gap_s * 1000.0,
            self.stall_limit_s * 1000.0
        );
        lock(&self.inner.gate).stalled(&reason);
        for p in &mut self.plausibility {
            p.reset();
        }
        self.inner.fault("robot", reason);
    }

    /// No operator command or heartbeat for `operator_timeout_ms`: stop motion (an SSH drop
    /// freezes the console's heartbeats).
    fn operator_watchdog(&self) {
        let timeout = Duration::from_millis(self.inner.hw.operator_timeout_ms);
        let quiet = lock(&self.inner.last_operator).elapsed();
        let mut g = lock(&self.inner.gate);
        if g.in_motion() && quiet > timeout {
            g.halt(&format!(
                "operator link quiet for {} ms (limit {} ms)",
                quiet.as_millis(),
                timeout.as_millis()
            ));
            drop(g);
            self.inner
                .fault("operator", "operator link quiet: motion stopped".into());
        }
    }

    /// The gate's set-points of this tick to the drivers (`loop_s` on the loop's clock,
    /// `now_s` on the log's).
    async fn send_setpoints(&mut self, loop_s: f64, now_s: f64, tick_boot_s: f64) {
        let (cmds, notes) = {
            let mut g = lock(&self.inner.gate);
            (g.tick(loop_s), g.take_notes())
        };
        for n in notes {
            self.inner.fault("safety-gate", n);
        }
        for c in &cmds {
            if let DeviceCommand::Wheels {
                left_rpm,
                right_rpm,
            } = c
            {
                let unchanged = Some((*left_rpm, *right_rpm)) == self.last_wheels_sent;
                if unchanged && !self.ticks.is_multiple_of(WHEEL_KEEPALIVE_TICKS) {
                    continue;
                }
                // A freeze inside this tick makes the set-point stale: the next tick stops.
                let moving = *left_rpm != 0.0 || *right_rpm != 0.0;
                if moving && boot_clock_s() - tick_boot_s > self.stall_limit_s {
                    continue;
                }
                self.last_wheels_sent = Some((*left_rpm, *right_rpm));
            }
            self.log_setpoint(now_s, c);
            for (dev, e) in self.inner.apply(c).await {
                // A command that gets no answer counts like a failed poll: it can mark the
                // device lost and stop motion now rather than after the next poll.
                let (lost, _, _) = self.track(&dev, &Err::<(), _>(e.clone()), &[]);
                if !lost {
                    self.inner.fault(&dev, e);
                } else if lock(&self.inner.gate).estopped().is_none() {
                    self.inner
                        .estop_for_fault(&format!("{dev} stopped answering"))
                        .await;
                }
            }
        }
    }

    /// Set-points other than wheel ramp steps are logged; of the ramp, only its end at rest.
    fn log_setpoint(&self, now_s: f64, c: &DeviceCommand) {
        let is_wheels = matches!(c, DeviceCommand::Wheels { .. });
        let at_rest = is_wheels && lock(&self.inner.gate).wheel_output() == (0.0, 0.0);
        if !is_wheels || at_rest {
            self.inner.log(Record::Command {
                t_s: now_s,
                device: "gate".into(),
                command: serde_json::to_string(c).unwrap_or_default(),
                detail: Some("sent to drivers".into()),
            });
        }
    }

    /// A stop that got no answer is sent again until the device answers it. The e-stop
    /// latch holds meanwhile (the gate refuses ClearEStop, naming the device), so a repeat
    /// never meets drives the operator has enabled again.
    async fn resend_unanswered_stops(&mut self) {
        if !self.ticks.is_multiple_of(STOP_RETRY_TICKS) {
            return;
        }
        let pending: Vec<String> = lock(&self.inner.unanswered_stops).iter().cloned().collect();
        for device in pending {
            let Some(target) = self.inner.stop_target(&device) else {
                continue;
            };
            if self
                .inner
                .stop_one(target, Priority::UrgentOnce)
                .await
                .is_ok()
            {
                lock(&self.inner.unanswered_stops).remove(&device);
                self.inner
                    .fault(&device, "stop delivered: the device answered it".into());
            }
        }
    }

    /// Whether `name` sits this tick out: the slow devices take turns, a lost one is tried
    /// only every [`LOST_RETRY_TICKS`].
    fn skip(&self, name: &str, slow: &[&str]) -> bool {
        if self.health.get(name).is_some_and(|h| h.lost) {
            return !self.ticks.is_multiple_of(LOST_RETRY_TICKS);
        }
        match slow.iter().position(|n| *n == name) {
            Some(i) => self.ticks % slow.len() as u64 != i as u64,
            None => false,
        }
    }

    /// Poll: hub drivers and the roll motor (own bus) every tick, the cutter every tick while
    /// it runs; the rest take turns, one per tick.
    async fn poll(&mut self) -> Polls {
        let inner = self.inner.clone();
        let cutter_running = lock(&inner.gate).cutter_running();
        let mut slow: Vec<&str> = inner.actuators().map(|a| &*a.name).collect();
        slow.push(&inner.gimbal.name);
        if !cutter_running {
            slow.push(&inner.cutter.name);
        }
        let skipped = || Err::<(), String>(SKIPPED.into());
        let hub_polls = join_all(inner.hubs.iter().map(|h| {
            let s = self.skip(&h.name, &slow);
            async move {
                if s {
                    skipped().map(|_| HubState::default())
                } else {
                    news(h.poll().await)
                }
            }
        }));
        let act_polls = join_all(inner.actuators().map(|a| {
            let s = self.skip(&a.name, &slow);
            async move {
                if s {
                    skipped().map(|_| ActuatorState::default())
                } else {
                    news(a.poll().await)
                }
            }
        }));
        let roll_skip = self.skip(&inner.roll.name, &slow);
        let cut_skip = self.skip(&inner.cutter.name, &slow);
        let gim_skip = self.skip(&inner.gimbal.name, &slow);
        let read_flags = self.ticks.is_multiple_of(10);
        let roll_flags = &mut self.roll_flags;
        let (hubs, actuators, roll, cutter, gimbal) = tokio::join!(
            hub_polls,
            act_polls,
            async {
                if roll_skip {
                    return skipped().map(|_| RollState::default());
                }
                let mut r = can_news(inner.roll.poll().await);
                // Error flags (status 1) are read every 10th tick and held in between.
                if let (Ok(_), true) = (&r, read_flags) {
                    match inner.roll.read_error_flags().await {
                        Ok(f) => *roll_flags = f,
                        Err(e) => r = Err(e.to_string()),
                    }
                }
                if let Ok(s) = &mut r {
                    s.faults.extend(roll_flags.iter().cloned());
                }
                r
            },
            async {
                if cut_skip {
                    skipped().map(|_| CutterState::default())
                } else {
                    news(inner.cutter.poll().await)
                }
            },
            async {
                if gim_skip {
                    skipped().map(|_| GimbalState::default())
                } else {
                    news(inner.gimbal.poll().await)
                }
            }
        );
        Polls {
            hubs,
            actuators,
            roll,
            cutter,
            gimbal,
        }
    }

    /// Health, faults, plausibility: the first reason to stop motion, if there is one. A
    /// device whose link has just come back is sent its stop before anything else.
    async fn judge(&mut self, p: &Polls, loop_s: f64) -> Option<String> {
        let inner = self.inner.clone();
        let mut outcomes: Vec<(Outcome, Arc<str>)> = Vec::new();
        let mut implausible: Option<String> = None;
        let setpoint = lock(&inner.gate).wheel_output();
        let now_s = loop_s;
        for (i, (h, r)) in inner.hubs.iter().zip(&p.hubs).enumerate() {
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
            outcomes.push((self.track(&h.name, r, &f), h.name.clone()));
            match r {
                Ok(s) => {
                    if let Some(why) = self.plausibility[i].update(now_s, setpoint, s) {
                        inner.fault(&h.name, why.clone());
                        implausible.get_or_insert(format!("{}: {why}", h.name));
                    }
                }
                Err(e) if e != SKIPPED => self.plausibility[i].reset(),
                Err(_) => {}
            }
        }
        for (a, r) in inner.actuators().zip(&p.actuators) {
            let f = r.as_ref().map(|s| s.faults.clone()).unwrap_or_default();
            outcomes.push((self.track(&a.name, r, &f), a.name.clone()));
        }
        let f = p
            .roll
            .as_ref()
            .map(|s| s.faults.clone())
            .unwrap_or_default();
        outcomes.push((
            self.track(&inner.roll.name, &p.roll, &f),
            inner.roll.name.clone(),
        ));
        let f = p
            .cutter
            .as_ref()
            .map(|s| s.faults.clone())
            .unwrap_or_default();
        outcomes.push((
            self.track(&inner.cutter.name, &p.cutter, &f),
            inner.cutter.name.clone(),
        ));
        // A gimbal fault is reported but does not stop motion.
        let f = p
            .gimbal
            .as_ref()
            .map(|s| s.faults.clone())
            .unwrap_or_default();
        let _ = self.track(&inner.gimbal.name, &p.gimbal, &f);
        let mut stop_reason: Option<String> = None;
        for ((lost, fatal, back), name) in outcomes {
            if lost && stop_reason.is_none() {
                stop_reason = Some(format!("{name} stopped answering"));
            }
            if let Some(f) = fatal {
                stop_reason.get_or_insert(f);
            }
            if back {
                self.stop_recovered(&name).await;
            }
        }
        stop_reason.or(implausible)
    }

    /// A device answers again after its link was lost: whatever it last heard may be a
    /// motion command, so its stop goes first (and it stays stopped while the latch holds).
    async fn stop_recovered(&self, name: &str) {
        let Some(target) = self.inner.stop_target(name) else {
            return;
        };
        match self.inner.stop_one(target, Priority::Urgent).await {
            Ok(()) => {
                lock(&self.inner.unanswered_stops).remove(name);
                if let StopTarget::Hub(i) = target {
                    // Zero set-points too, so enabling it later does not resume old motion.
                    let _ = self.inner.hubs[i]
                        .set_speed(0.0, 0.0, Priority::Urgent)
                        .await;
                }
            }
            Err(e) => {
                lock(&self.inner.unanswered_stops).insert(name.to_string());
                self.inner
                    .fault(name, format!("stop after link restored: {e}"));
            }
        }
    }

    /// Record one poll outcome.
    fn track<S>(
        &mut self,
        name: &str,
        result: &Result<S, String>,
        faults: &[NamedFault],
    ) -> Outcome {
        let mut out = (false, None, false);
        if matches!(result, Err(e) if e == SKIPPED) {
            return out;
        }
        let inner = &self.inner;
        let h = self.health.entry(name.to_string()).or_default();
        match result {
            Ok(_) => {
                if h.lost {
                    out.2 = true;
                    lock(&inner.lost).remove(name);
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
                    lock(&inner.lost).insert(name.to_string());
                    inner.fault(name, e.clone());
                }
            }
        }
        out
    }

    /// Odometry, the gate's inputs and the published state.
    fn publish(&mut self, now_s: f64, p: Polls) {
        let inner = self.inner.clone();
        let hw = &inner.hw;
        let mut counts = Vec::new();
        for r in &p.hubs {
            match r {
                Ok(s) => {
                    counts.push(Some(s.left.encoder_counts));
                    counts.push(Some(s.right.encoder_counts));
                }
                Err(_) => counts.extend([None, None]),
            }
        }
        self.odometry.update(&counts);
        let mut unhealthy: Vec<String> = self
            .health
            .iter()
            .filter(|(_, h)| h.lost || !h.faults.is_empty())
            .map(|(name, _)| name.clone())
            .collect();
        unhealthy.sort();
        let all_ok =
            unhealthy.is_empty() && self.health.len() >= inner.hubs.len() + inner.arm.len() + 4;
        let max_wheel_rpm = p
            .hubs
            .iter()
            .filter_map(|r| r.as_ref().ok())
            .flat_map(|s| [s.left.speed_rpm.abs(), s.right.speed_rpm.abs()])
            .fold(0.0, f64::max);
        self.rate_ticks += 1;
        if self.rate_t.elapsed() >= Duration::from_secs(1) {
            self.loop_hz = self.rate_ticks as f64 / self.rate_t.elapsed().as_secs_f64();
            self.rate_t = Instant::now();
            self.rate_ticks = 0;
        }
        let health = &self.health;
        let prev = &self.prev;
        let arm: Vec<DeviceReading<ActuatorState>> = inner
            .arm
            .iter()
            .zip(p.actuators.iter().skip(1))
            .enumerate()
            .map(|(i, (a, r))| {
                reading(
                    &a.name,
                    health,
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
        let state = RobotState {
            t_s: now_s,
            hubs: inner
                .hubs
                .iter()
                .zip(&p.hubs)
                .enumerate()
                .map(|(i, (h, r))| {
                    reading(
                        &h.name,
                        health,
                        r,
                        prev.hubs.get(i).and_then(|d| d.state.as_ref()),
                    )
                })
                .collect(),
            odometry_m: self.odometry.odometry_m(),
            press: reading(
                &inner.press.name,
                health,
                &p.actuators[0],
                prev.press.state.as_ref(),
            ),
            arm,
            joint_angles_deg,
            roll: reading(&inner.roll.name, health, &p.roll, prev.roll.state.as_ref()),
            cutter: reading(
                &inner.cutter.name,
                health,
                &p.cutter,
                prev.cutter.state.as_ref(),
            ),
            cutter_armed,
            gimbal: reading(
                &inner.gimbal.name,
                health,
                &p.gimbal,
                prev.gimbal.state.as_ref(),
            ),
            wheel_setpoint_rpm,
            estop,
            faults: self.fault_list(),
            loop_hz: self.loop_hz,
            ticks: self.ticks,
        };
        lock(&inner.gate).observe(GateInputs {
            max_wheel_rpm,
            press_stroke_mm: state.press.state.as_ref().map(|s| s.stroke_mm),
            all_devices_ok: all_ok,
            unhealthy_devices: unhealthy,
            joint_angles_deg: state.joint_angles_deg.clone(),
        });
        if self.ticks.is_multiple_of(10) {
            inner.log(Record::Actuators {
                t_s: now_s,
                state: serde_json::to_value(&state).unwrap_or_default(),
            });
        }
        self.prev = state.clone();
        let _ = inner.state_tx.send(state);
    }

    /// Active faults, `device: fault`, devices in name order.
    fn fault_list(&self) -> Vec<String> {
        let mut faults = Vec::new();
        let mut names: Vec<&String> = self.health.keys().collect();
        names.sort();
        for n in names {
            let h = &self.health[n];
            for f in &h.faults {
                faults.push(format!("{n}: {f}"));
            }
            if h.lost {
                faults.push(format!("{n}: not answering"));
            }
        }
        faults
    }
}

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
