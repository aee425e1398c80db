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

pub mod can;
pub mod devices;
pub mod gate;
pub mod odometry;
pub mod robot;
pub mod rs485;
pub mod sim;

pub use gate::{DeviceCommand, GateInputs, OperatorCommand, SafetyGate, Verdict};
pub use robot::{
    DeviceReading, EstopReport, HwError, LinkHealth, Robot, RobotState, SharedLog, Transports,
};
pub use sim::{BusEvent, SimFault, SimHandle, SimRobot};

/// `pipescout sim-hw --profile P`: start the simulated robot on pty pairs, print the port
/// names a live survey's profile should point at, and run until Ctrl-C.
pub fn run_sim_hw(profile: &crate::profile::Profile) -> anyhow::Result<()> {
    use std::io::Write;
    let rt = tokio::runtime::Runtime::new()?;
    rt.block_on(async {
        let sim = SimRobot::start(&profile.hardware, 1)?;
        let mut out = std::io::stdout().lock();
        writeln!(
            out,
            "simulated robot running; point the profile's [hardware] at:"
        )?;
        for (bus, port) in &sim.rs485_ports {
            writeln!(out, "  rs485 bus {bus:?}: port = {port:?}")?;
        }
        writeln!(
            out,
            "  can bus {:?}: kind = \"slcan\", port = {:?}",
            profile.hardware.can.name, sim.slcan_port
        )?;
        writeln!(out, "press Ctrl-C to stop")?;
        out.flush()?;
        drop(out);
        tokio::signal::ctrl_c().await?;
        drop(sim);
        Ok(())
    })
}
