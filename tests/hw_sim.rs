//! End-to-end tests of the hardware stack on the simulated robot: real drivers, real Modbus
//! RTU and SLCAN bytes over pty pairs, simulated devices with injected faults.

mod common;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pipescout::hw::{OperatorCommand, Robot, RobotState, SimFault, Verdict};
use pipescout::profile::Profile;
use pipescout::surveylog::{LogHandle, MemorySink, SurveyLogWriter};

struct Rig {
    robot: Robot,
    lines: Arc<Mutex<Vec<String>>>,
    log: LogHandle,
}

async fn rig() -> Rig {
    let lines = Arc::new(Mutex::new(Vec::new()));
    let log = SurveyLogWriter::with_sink(Box::new(MemorySink(lines.clone())));
    // Twice the profile's per-try timeouts: a loaded CI machine must not lose a device by
    // accident (the measured figures use the profile's own values).
    let mut profile = Profile::demo();
    profile.hardware.rs485[0].timeout_ms = 60;
    profile.hardware.can.timeout_ms = 60;
    // A quicker press keeps the cutter test short.
    profile.hardware.press.max_speed_mm_s = 100.0;
    let log = LogHandle::spawn(log).unwrap();
    let robot = Robot::start_simulated(&profile, Some(log.clone()))
        .await
        .expect("simulated robot starts");
    Rig { robot, lines, log }
}

impl Rig {
    /// Whether the log holds a line matching `pred` (after the writer thread wrote what was
    /// queued).
    fn log_has(&self, pred: impl Fn(&serde_json::Value) -> bool) -> bool {
        self.log.sync().expect("log writes");
        self.lines
            .lock()
            .unwrap()
            .iter()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .any(|v| pred(&v))
    }

    /// Wait (feeding the operator heartbeat) until the state satisfies `pred`.
    async fn wait_for(&self, what: &str, timeout: Duration, pred: impl Fn(&RobotState) -> bool) {
        common::heartbeat_until(&self.robot, what, timeout, Duration::from_millis(10), pred).await
    }

    /// ClearEStop (accepted), then drive at 10 rpm until hub `hub` turns.
    async fn clear_and_drive_slowly(&self, hub: usize) {
        assert_eq!(
            self.robot.send(OperatorCommand::ClearEStop),
            Verdict::Accepted
        );
        self.robot.send(OperatorCommand::Drive {
            left_rpm: 10.0,
            right_rpm: 10.0,
        });
        self.wait_for("moving again after clear", Duration::from_secs(5), |s| {
            s.hubs[hub]
                .state
                .as_ref()
                .is_some_and(|w| w.left.speed_rpm > 5.0)
        })
        .await;
    }

    async fn ready(&self) {
        self.wait_for("all devices answering", Duration::from_secs(5), |s| {
            s.ticks > 2 && s.faults.is_empty() && s.hubs.iter().all(|h| h.state.is_some())
        })
        .await;
        // A start-up hiccup on a busy machine may have latched the e-stop: start clean.
        assert_eq!(
            self.robot.send(OperatorCommand::ClearEStop),
            Verdict::Accepted
        );
    }
}

fn fault_for(v: &serde_json::Value, device: &str, needle: &str) -> bool {
    v["type"] == "fault"
        && v["device"] == device
        && v["fault"].as_str().is_some_and(|f| f.contains(needle))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn drives_the_simulated_robot_and_counts_odometry() {
    let r = rig().await;
    r.ready().await;
    let v = r.robot.send(OperatorCommand::Drive {
        left_rpm: 60.0,
        right_rpm: 60.0,
    });
    assert_eq!(v, Verdict::Accepted);
    r.wait_for("wheels at 60 rpm", Duration::from_secs(5), |s| {
        s.hubs.iter().all(|h| {
            h.state.as_ref().is_some_and(|w| {
                (w.left.speed_rpm - 60.0).abs() < 1.0 && (w.right.speed_rpm - 60.0).abs() < 1.0
            })
        })
    })
    .await;
    // The simulated right motors run backwards (mirrored mounting, inverted in the driver).
    let raw = r.robot.sim().unwrap().hub_rpm("hub-front").unwrap();
    assert!(raw[0] > 59.0 && raw[1] < -59.0, "{raw:?}");
    r.wait_for("odometry past 0.3 m", Duration::from_secs(5), |s| {
        s.odometry_m > 0.3
    })
    .await;
    // Too fast for the profile: refused and logged, never sent.
    let v = r.robot.send(OperatorCommand::Drive {
        left_rpm: 1000.0,
        right_rpm: 0.0,
    });
    assert!(matches!(v, Verdict::Refused(_)));
    assert!(r.log_has(|v| v["type"] == "refused" && v["device"] == "hubs"));
    assert!(r.log_has(|v| v["type"] == "command" && v["device"] == "hubs"));
    assert!(r.log_has(|v| v["type"] == "actuators"));
    r.robot.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn estop_reaches_every_bus_within_500ms_and_latches() {
    let r = rig().await;
    r.ready().await;
    r.robot.send(OperatorCommand::Drive {
        left_rpm: 50.0,
        right_rpm: 50.0,
    });
    r.wait_for("moving", Duration::from_secs(5), |s| {
        s.hubs[0]
            .state
            .as_ref()
            .is_some_and(|w| w.left.speed_rpm > 20.0)
    })
    .await;
    let report = r.robot.estop("test key").await;
    println!("e-stop: {:.2} ms to the last stop frame", report.elapsed_ms);
    assert!(report.failures.is_empty(), "{:?}", report.failures);
    assert!(report.elapsed_ms < 500.0);
    let sim = r.robot.sim().unwrap();
    assert_eq!(sim.hub_rpm("hub-front").unwrap(), [0.0, 0.0]);
    assert_eq!(sim.hub_rpm("hub-rear").unwrap(), [0.0, 0.0]);
    let v = r.robot.send(OperatorCommand::Drive {
        left_rpm: 10.0,
        right_rpm: 10.0,
    });
    assert!(
        matches!(v, Verdict::Refused(ref why) if why.contains("e-stop")),
        "{v:?}"
    );
    r.clear_and_drive_slowly(0).await;
    r.robot.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn silent_hub_driver_stops_motion_is_named_and_reconnects() {
    let r = rig().await;
    r.ready().await;
    r.robot.send(OperatorCommand::Drive {
        left_rpm: 40.0,
        right_rpm: 40.0,
    });
    r.wait_for("moving", Duration::from_secs(5), |s| {
        s.hubs[0]
            .state
            .as_ref()
            .is_some_and(|w| w.left.speed_rpm > 20.0)
    })
    .await;
    let sim = r.robot.sim().unwrap().clone();
    let t = Instant::now();
    sim.inject("hub-rear", SimFault::Silent);
    // The other drive is stopped by the robot; the silent one relies on its own comm timeout.
    while sim.hub_rpm("hub-front").unwrap() != [0.0, 0.0] {
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "hub-front never stopped"
        );
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    println!(
        "device silent -> motion stopped: {:.1} ms",
        t.elapsed().as_secs_f64() * 1e3
    );
    assert!(t.elapsed() < Duration::from_millis(500));
    r.wait_for("e-stop latched", Duration::from_secs(2), |s| {
        s.estop.is_some()
    })
    .await;
    // Whichever transaction met the silence first (the poll or the wheel set-point) names it.
    assert!(r.log_has(|v| fault_for(v, "hub-rear", "no answer to ")));
    assert!(r.log_has(|v| fault_for(v, "hub-rear", "slave 2")));
    // Still running; the device comes back and the link is restored.
    sim.clear_faults("hub-rear");
    r.wait_for("hub-rear back", Duration::from_secs(5), |s| {
        s.faults.is_empty()
    })
    .await;
    assert!(r.log_has(|v| fault_for(v, "hub-rear", "link restored")));
    assert_eq!(r.robot.send(OperatorCommand::ClearEStop), Verdict::Accepted);
    r.robot.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_and_crc_errors_are_reported_with_the_device_name_and_recovered() {
    for fault in [SimFault::Garbage, SimFault::BadCrc] {
        let r = rig().await;
        r.ready().await;
        let sim = r.robot.sim().unwrap().clone();
        sim.inject("press", fault.clone());
        r.wait_for("press lost", Duration::from_secs(3), |s| {
            s.faults.iter().any(|f| f.starts_with("press"))
        })
        .await;
        r.wait_for("e-stop", Duration::from_secs(2), |s| s.estop.is_some())
            .await;
        assert!(
            r.log_has(|v| fault_for(v, "press", "slave 3")),
            "{fault:?}: {:?}",
            r.lines.lock().unwrap()
        );
        sim.clear_faults("press");
        r.wait_for("press back", Duration::from_secs(5), |s| {
            s.faults.is_empty()
        })
        .await;
        r.robot.shutdown().await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fault_bits_and_over_current_are_named_and_stop_motion() {
    let r = rig().await;
    r.ready().await;
    let sim = r.robot.sim().unwrap().clone();
    sim.inject("hub-front", SimFault::FaultBits(0x0400));
    r.wait_for("e-stop on over-temperature", Duration::from_secs(2), |s| {
        s.estop
            .as_deref()
            .is_some_and(|e| e.contains("over-temperature"))
    })
    .await;
    assert!(r.log_has(|v| fault_for(v, "hub-front", "over-temperature")));
    // A fault still present keeps the latch.
    assert!(matches!(
        r.robot.send(OperatorCommand::ClearEStop),
        Verdict::Refused(_)
    ));
    sim.clear_faults("hub-front");
    sim.inject("cutter", SimFault::OverCurrent);
    r.wait_for("cutter over-current named", Duration::from_secs(2), |s| {
        s.faults.iter().any(|f| f == "cutter: over-current")
    })
    .await;
    assert!(r.log_has(|v| fault_for(v, "cutter", "over-current")));
    r.robot.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slipping_wheel_does_not_carry_the_odometry_away() {
    let r = rig().await;
    r.ready().await;
    let sim = r.robot.sim().unwrap().clone();
    sim.inject("hub-front", SimFault::SlipLeft(3.0));
    r.robot.send(OperatorCommand::Drive {
        left_rpm: 80.0,
        right_rpm: 80.0,
    });
    r.wait_for("0.5 m", Duration::from_secs(10), |s| s.odometry_m > 0.5)
        .await;
    r.robot.send(OperatorCommand::Stop);
    r.wait_for("stopped", Duration::from_secs(5), |s| {
        s.hubs.iter().all(|h| {
            h.state
                .as_ref()
                .is_some_and(|w| w.left.speed_rpm == 0.0 && w.right.speed_rpm == 0.0)
        })
    })
    .await;
    let s = r.robot.state().borrow().clone();
    let front = s.hubs[0].state.as_ref().unwrap();
    let rear = s.hubs[1].state.as_ref().unwrap();
    // The slipping wheel counted about three times as far as the others.
    assert!(front.left.encoder_counts > 2 * rear.left.encoder_counts);
    let h = &Profile::demo().hardware.hubs[1];
    let m_per_count = std::f64::consts::PI * h.wheel_diameter_mm / 1000.0 / h.counts_per_rev;
    let true_m = rear.left.encoder_counts as f64 * m_per_count;
    assert!(
        (s.odometry_m - true_m).abs() < 0.05 * true_m,
        "{} vs {}",
        s.odometry_m,
        true_m
    );
    r.robot.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn quiet_operator_link_stops_the_wheels() {
    let r = rig().await;
    r.ready().await;
    r.robot.send(OperatorCommand::Drive {
        left_rpm: 40.0,
        right_rpm: 40.0,
    });
    r.wait_for("moving", Duration::from_secs(5), |s| {
        s.hubs[0]
            .state
            .as_ref()
            .is_some_and(|w| w.left.speed_rpm > 20.0)
    })
    .await;
    // No heartbeats from here on (the demo profile's operator_timeout_ms is 500).
    let t = Instant::now();
    let mut rx = r.robot.state();
    loop {
        rx.changed().await.unwrap();
        if rx.borrow().wheel_setpoint_rpm == (0.0, 0.0) {
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(3));
    }
    assert!(t.elapsed() >= Duration::from_millis(400));
    assert!(r.log_has(|v| fault_for(v, "operator", "quiet")));
    r.robot.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cutter_runs_only_armed_at_rest_with_the_press_engaged() {
    let r = rig().await;
    r.ready().await;
    let cut = OperatorCommand::Cutter { speed_rpm: 1500.0 };
    assert!(
        matches!(r.robot.send(cut.clone()), Verdict::Refused(ref w) if w.contains("not armed"))
    );
    r.robot.send(OperatorCommand::ArmCutter);
    assert!(matches!(r.robot.send(cut.clone()), Verdict::Refused(ref w) if w.contains("pressing")));
    assert_eq!(
        r.robot.send(OperatorCommand::Press { stroke_mm: 200.0 }),
        Verdict::Accepted
    );
    r.wait_for("press engaged", Duration::from_secs(15), |s| {
        s.press.state.as_ref().is_some_and(|p| p.stroke_mm >= 199.9)
    })
    .await;
    assert_eq!(r.robot.send(cut.clone()), Verdict::Accepted);
    r.wait_for("cutter spinning", Duration::from_secs(3), |s| {
        s.cutter
            .state
            .as_ref()
            .is_some_and(|c| c.speed_rpm > 1400.0)
    })
    .await;
    // Driving while cutting is refused.
    assert!(!r
        .robot
        .send(OperatorCommand::Drive {
            left_rpm: 5.0,
            right_rpm: 5.0
        })
        .is_accepted());
    r.robot.send(OperatorCommand::EStop);
    r.wait_for("cutter stopped", Duration::from_secs(3), |s| {
        s.cutter
            .state
            .as_ref()
            .is_some_and(|c| !c.enabled && c.speed_rpm == 0.0)
    })
    .await;
    r.robot.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn roll_motor_error_flags_and_silence_on_can_are_named() {
    let r = rig().await;
    r.ready().await;
    assert_eq!(
        r.robot.send(OperatorCommand::Roll {
            angle_deg: 30.0,
            speed_dps: Some(60.0)
        }),
        Verdict::Accepted
    );
    r.wait_for("roll at 30°", Duration::from_secs(5), |s| {
        s.roll
            .state
            .as_ref()
            .is_some_and(|x| (x.angle_deg - 30.0).abs() < 1.0)
    })
    .await;
    let sim = r.robot.sim().unwrap().clone();
    sim.inject("roll", SimFault::FaultBits(0x1000));
    r.wait_for("roll over-temperature", Duration::from_secs(3), |s| {
        s.estop
            .as_deref()
            .is_some_and(|e| e.contains("roll: over-temperature"))
    })
    .await;
    sim.clear_faults("roll");
    sim.inject("roll", SimFault::Silent);
    r.wait_for("roll lost", Duration::from_secs(3), |s| {
        s.faults.iter().any(|f| f == "roll: not answering")
    })
    .await;
    assert!(r.log_has(|v| fault_for(v, "roll", "slcan") && fault_for(v, "roll", "0x141")));
    sim.clear_faults("roll");
    r.wait_for("roll back", Duration::from_secs(5), |s| s.faults.is_empty())
        .await;
    r.robot.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_actuator_stops_on_its_own_comm_timeout_when_the_program_dies() {
    use pipescout::hw::devices::ActuatorDriver;
    use pipescout::hw::rs485::{PortSpec, Rs485Handle, Rs485Settings};
    let hw = Profile::demo().hardware;
    let sim = pipescout::hw::SimRobot::start(&hw, 7).unwrap();
    let bus = Rs485Handle::spawn(
        Rs485Settings::from(&hw.rs485[0]),
        PortSpec::Path {
            path: sim.rs485_ports[0].1.clone(),
            baud: 115_200,
        },
    );
    let press = ActuatorDriver {
        name: "press".into(),
        cfg: hw.press.clone(),
        bus,
    };
    press.init(Some(200)).await.unwrap();
    press.move_to(300.0, 20.0).await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    // "Killed": no frame ever again.
    drop(press);
    let at_kill = sim.handle.value("press").unwrap();
    assert!(at_kill > 1.0, "{at_kill}");
    tokio::time::sleep(Duration::from_millis(600)).await;
    let later = sim.handle.value("press").unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(
        sim.handle.value("press").unwrap(),
        later,
        "still moving after the timeout"
    );
    // 200 ms timeout at 20 mm/s: at most ~4 mm (+ a poll period) past the last frame.
    assert!(later - at_kill < 6.0, "{at_kill} -> {later}");
}

/// The demo's arm starts inside its joint limits, so a jog is accepted; a jog past a limit
/// is refused before the gate, naming the joint as the drives screen does, numbers to at most
/// two decimals.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn demo_arm_jogs_and_a_refused_jog_names_the_joint_as_the_drives_screen() {
    use pipescout::hw::intent::{commands_for, IntentContext, JogAxis, OperatorIntent, Tool};
    let r = rig().await;
    r.ready().await;
    let profile = Profile::demo();
    let hw = &profile.hardware;
    let ctx = IntentContext {
        profile: &profile,
        tool: Tool::Camera,
    };
    r.wait_for("every arm joint read", Duration::from_secs(5), |s| {
        s.joint_angles_deg.len() == hw.arm_pitch.len()
            && s.joint_angles_deg.iter().all(Option::is_some)
            && s.roll.state.is_some()
    })
    .await;
    let state = r.robot.state().borrow().clone();
    for (i, (a, j)) in state.joint_angles_deg.iter().zip(&hw.arm_pitch).enumerate() {
        let a = a.unwrap();
        assert!(
            (j.min_angle_deg..=j.max_angle_deg).contains(&a),
            "joint {i} starts at {a}°, outside {}..{}°",
            j.min_angle_deg,
            j.max_angle_deg
        );
    }
    let drives = pipescout::tui::robot_link::robot_view(&state, hw, Tool::Camera);
    // J1 is the roll motor; then the pitch joints as the drives screen lists them.
    let names: Vec<String> = std::iter::once(hw.roll.name.clone())
        .chain(drives.arm_joints_deg.iter().map(|(n, _)| n.clone()))
        .collect();
    for joint in 0..hw.arm_pitch.len() {
        let jog = OperatorIntent::ArmJog {
            axis: JogAxis::Joint(joint + 1),
            delta: 2.0,
            chainage_m: 1.0,
        };
        let cmds = commands_for(&jog, &state, &ctx).expect("a jog is made");
        assert_eq!(cmds.len(), 1, "{cmds:?}");
        for c in cmds {
            assert_eq!(
                r.robot.send(c),
                Verdict::Accepted,
                "{}",
                jog.describe(&names)
            );
        }
        assert_eq!(jog.describe(&names), format!("{} +2.0°", names[joint + 1]));
    }

    // Just below the top limit (an awkward reading), one more jog goes past it.
    let mut near_top = state.clone();
    near_top.joint_angles_deg[1] = Some(hw.arm_pitch[1].max_angle_deg - 0.876_543_21);
    let jog = OperatorIntent::ArmJog {
        axis: JogAxis::Joint(2),
        delta: 2.0,
        chainage_m: 1.0,
    };
    let why = commands_for(&jog, &near_top, &ctx).expect_err("a jog past the limit is refused");
    let shown = format!("refused {}: {why}", jog.describe(&names));
    assert!(
        why.starts_with(&format!("{} ", names[2])),
        "the refusal names the joint as the drives screen ({}): {shown}",
        names[2]
    );
    for number in shown
        .split(|c: char| !(c.is_ascii_digit() || c == '.'))
        .filter(|w| w.contains('.'))
    {
        let decimals = number.split('.').nth(1).map_or(0, str::len);
        assert!(decimals <= 2, "{number} in {shown:?}");
    }
}

/// The control loop latches the e-stop mid-tick when a device stops answering, and only
/// tells the gate that the device is lost at the tick's end, after the stop frames. A
/// ClearEStop in between was judged on the previous tick's "every device answers" and
/// released the latch with hub-rear lost: the robot then drove on one hub (found by
/// `hw_bus_props`). The operator clears here as fast as keys repeat, from the fault on.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_clear_during_a_fault_latch_cannot_release_it_before_the_fault_is_known() {
    let r = rig().await;
    r.ready().await;
    // Every device polled at least once (the slow ones take turns): the gate knows them all.
    let ticks = r.robot.state().borrow().ticks;
    r.wait_for("every device polled", Duration::from_secs(5), |s| {
        s.ticks > ticks + 12 && s.faults.is_empty()
    })
    .await;
    let sim = r.robot.sim().unwrap().clone();
    sim.inject("hub-rear", SimFault::BadCrc);
    let t = Instant::now();
    let mut lost_since: Option<Instant> = None;
    while lost_since.is_none_or(|s| s.elapsed() < Duration::from_millis(200)) {
        assert!(t.elapsed() < Duration::from_secs(5), "hub-rear never lost");
        r.robot.send(OperatorCommand::ClearEStop);
        r.robot.send(OperatorCommand::Heartbeat);
        let lost = r.robot.state().borrow().hubs[1].link == pipescout::hw::LinkHealth::Lost;
        if lost && lost_since.is_none() {
            lost_since = Some(Instant::now());
        }
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    let state = r.robot.state().borrow().clone();
    assert!(state.estop.is_some(), "latch released with hub-rear lost");
    let v = r.robot.send(OperatorCommand::Drive {
        left_rpm: 10.0,
        right_rpm: 10.0,
    });
    assert!(matches!(v, Verdict::Refused(_)), "{v:?}");
    r.robot.shutdown().await;
}

/// A device that answers its polls but not its stop stays in the stops the control loop
/// re-sends. Were the latch released, the drives would be enabled and a later repeat of that
/// old stop would e-stop hub-rear under a gate that believes it is driving. So ClearEStop is
/// refused, naming the device, until the device has answered its stop.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_clear_is_refused_while_a_stop_is_unanswered_and_the_refusal_names_the_device() {
    let r = rig().await;
    r.ready().await;
    let sim = r.robot.sim().unwrap().clone();
    sim.inject("hub-rear", SimFault::StopReplyLost);
    let report = r.robot.estop("test key").await;
    assert_eq!(
        report.unanswered,
        vec!["hub-rear".to_string()],
        "{report:?}"
    );
    // Its polls are answered all along: no device is lost or faulted.
    let ticks = r.robot.state().borrow().ticks;
    r.wait_for("a few healthy polls", Duration::from_secs(2), |s| {
        s.ticks > ticks + 3 && s.faults.is_empty()
    })
    .await;
    let v = r.robot.send(OperatorCommand::ClearEStop);
    assert!(
        matches!(&v, Verdict::Refused(why) if why.contains("hub-rear") && why.contains("stop")),
        "{v:?}"
    );
    assert!(r.robot.state().borrow().estop.is_some());
    assert!(r
        .log_has(|v| v["type"] == "refused"
            && v["reason"].as_str().is_some_and(|w| w.contains("hub-rear"))));
    // The re-sent stop is answered once the line is mended: the operator may clear.
    sim.clear_faults("hub-rear");
    r.wait_for("hub-rear's stop answered", Duration::from_secs(2), |_| {
        r.log_has(|v| fault_for(v, "hub-rear", "stop delivered"))
    })
    .await;
    r.clear_and_drive_slowly(1).await;
    r.robot.shutdown().await;
}
