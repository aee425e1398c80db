//! Helpers shared by the integration tests: the binary and demo profile, a short rendered
//! run, and waiting on the robot while keeping its operator heartbeat alive. Each test crate
//! uses only some of them.
#![allow(dead_code)]

pub mod sim_hw;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use pipescout::hw::{OperatorCommand, Robot, RobotState};

pub const BIN: &str = env!("CARGO_BIN_EXE_pipescout");

pub fn demo_profile() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/demo.toml")
}

/// The short world-variation pipe the accuracy and ring tests render.
pub fn accuracy_profile() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/profiles/accuracy-short.toml")
}

/// What a command printed.
pub struct Said {
    pub stdout: String,
    pub stderr: String,
}

impl Said {
    /// Both streams, stdout first.
    pub fn all(&self) -> String {
        self.stdout.clone() + &self.stderr
    }
}

/// Run pipescout with `args` and insist it succeeds (its stderr in the panic otherwise).
pub fn run_ok(args: &[&str]) -> Said {
    let out = Command::new(BIN).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "pipescout {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    Said {
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// Render 8 m of the demo pipe at 5 frames a second into `out` (joints, the start
/// chamber, a defect): a run short enough to survey many times in one test.
pub fn synth_short_run(out: &Path, seed: u32) {
    let res = Command::new(BIN)
        .args(["synth", "--max-length", "8", "--fps", "5", "--seed"])
        .arg(seed.to_string())
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        res.status.success(),
        "synth: {}",
        String::from_utf8_lossy(&res.stderr)
    );
}

/// Wait until the robot's state satisfies `pred`, sending the operator heartbeat every
/// `poll` (without it the safety gate stops the motors); panics with the state after
/// `timeout`.
pub async fn heartbeat_until(
    robot: &Robot,
    what: &str,
    timeout: Duration,
    poll: Duration,
    pred: impl Fn(&RobotState) -> bool,
) {
    let t = Instant::now();
    loop {
        robot.send(OperatorCommand::Heartbeat);
        if pred(&robot.state().borrow()) {
            return;
        }
        if t.elapsed() > timeout {
            panic!(
                "timed out waiting for {what}; state: {:#?}",
                robot.state().borrow()
            );
        }
        tokio::time::sleep(poll).await;
    }
}

/// Wait (up to 5 s, heartbeat alive) until the simulated robot has ticked a few times with
/// no fault and every device has answered: the hubs, the roll, the press and each arm joint.
pub async fn devices_ready(robot: &Robot) {
    heartbeat_until(
        robot,
        "devices",
        Duration::from_secs(5),
        Duration::from_millis(10),
        |s| {
            s.ticks > 2
                && s.faults.is_empty()
                && s.hubs.iter().all(|h| h.state.is_some())
                && s.roll.state.is_some()
                && s.press.state.is_some()
                && s.joint_angles_deg.iter().all(Option::is_some)
        },
    )
    .await;
}
