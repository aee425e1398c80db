//! Direct hardware control of the SCR robot: RS485 (Modbus RTU) and CAN drivers, the safety
//! gate, wheel odometry and a byte-exact simulated robot. No ROS, no vendor GUI.
//!
//! Data flows one way: operator intent ([`OperatorCommand`]) → [`SafetyGate`] → device
//! drivers ([`devices`]) → bus schedulers ([`rs485`], [`can`]) → bytes. Only the drivers know
//! registers and frames; everything above sees typed states in physical units
//! ([`RobotState`]: `speed_rpm`, `stroke_mm`, `angle_deg`, named faults, link health).
//!
//! The API the TUI, the survey and `main.rs` use:
//!
//! ```ignore
//! let robot = Robot::start_simulated(&profile, Some(log.clone())).await?; // or Robot::start(&profile.hardware, log)
//! robot.send(OperatorCommand::Drive { left_rpm: 30.0, right_rpm: 30.0 }); // -> Verdict
//! robot.send(OperatorCommand::Heartbeat);       // at least every operator_timeout_ms / 2
//! let report = robot.estop("key").await;        // latched; OperatorCommand::ClearEStop releases
//! let mut rx = robot.state();                   // watch::Receiver<RobotState>, one per tick
//! let odometry_m = robot.odometry_m();          // for the frames of a live survey (run.csv)
//! ```
//!
//! `run_sim_hw(&profile)` runs the simulated robot alone on pty pairs (for `pipescout sim-hw`).
//! Stopping: the e-stop (key, command, any fatal fault) sends urgent stop frames on every bus;
//! a device that stops answering latches the e-stop; a quiet operator link halts motion;
//! `Robot::install_panic_estop` covers panics; when the process is killed only the drivers'
//! own comm-loss timeouts remain (see docs/hardware.md for which devices have one).

pub mod arm;
pub mod can;
pub mod cleaning;
mod control;
pub mod devices;
pub mod exit;
pub mod gate;
pub mod intent;
pub mod odometry;
pub mod plausibility;
pub mod robot;
pub mod rs485;
pub mod sim;
pub mod sim_control;

pub use gate::{DeviceCommand, GateInputs, OperatorCommand, SafetyGate, UnansweredStops, Verdict};
pub use robot::{
    DeviceReading, EstopReport, HwError, LinkHealth, Robot, RobotState, SharedLog, Transports,
};
pub use sim::{BusEvent, SimFault, SimHandle, SimRobot};

/// Seconds on the clock that keeps counting while the process is stopped (SIGSTOP) and while
/// the machine is suspended (CLOCK_BOOTTIME): how the control loop knows it was frozen.
pub fn boot_clock_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec into the valid pointer given; no other effect.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_BOOTTIME, &mut ts) };
    if rc != 0 {
        // Not available: the wall clock, which at least keeps counting through a freeze.
        return std::time::UNIX_EPOCH
            .elapsed()
            .map_or(0.0, |d| d.as_secs_f64());
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// `pipescout sim-hw --profile P`: start the simulated robot on pty pairs, print the port
/// names a live survey's profile should point at, and run until Ctrl-C or SIGTERM. Fault
/// specs and the control socket: [`sim_control::run_sim_hw_with`].
pub fn run_sim_hw(profile: &crate::profile::Profile) -> anyhow::Result<()> {
    sim_control::run_sim_hw_with(profile, &sim_control::SimHwOptions::default())
}
