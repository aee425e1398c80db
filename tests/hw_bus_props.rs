//! Property test at the bus: random operator input sequences sent to a running robot (real
//! drivers, Modbus RTU and SLCAN bytes over ptys); every register write and CAN frame that
//! reached the simulated devices is decoded and checked against the profile's limits.

use std::time::Duration;

use pipescout::hw::{BusEvent, OperatorCommand, Robot, SimFault};
use pipescout::profile::Profile;
use proptest::prelude::*;

fn any_value() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -4000.0..4000.0f64,
        3 => -150.0..150.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
    ]
}

fn any_command() -> impl Strategy<Value = OperatorCommand> {
    use OperatorCommand as C;
    prop_oneof![
        4 => (any_value(), any_value()).prop_map(|(l, r)| C::Drive { left_rpm: l, right_rpm: r }),
        1 => Just(C::Stop),
        2 => any_value().prop_map(|s| C::Press { stroke_mm: s }),
        2 => (0usize..2, any_value()).prop_map(|(j, a)| C::Joint { joint: j, angle_deg: a }),
        2 => (any_value(), proptest::option::of(any_value()))
            .prop_map(|(a, s)| C::Roll { angle_deg: a, speed_dps: s }),
        1 => any_value().prop_map(|t| C::Gimbal { tilt_deg: t }),
        2 => Just(C::ArmCutter),
        2 => any_value().prop_map(|s| C::Cutter { speed_rpm: s }),
        1 => Just(C::EStop),
        2 => Just(C::ClearEStop),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 6, ..ProptestConfig::default() })]

    #[test]
    fn no_operator_input_sequence_puts_an_out_of_limit_value_on_a_bus(
        cmds in proptest::collection::vec((any_command(), 0u64..40), 10..40)
    ) {
        let rt = tokio::runtime::Runtime::new().unwrap();
        let log = rt.block_on(async {
            let profile = Profile::demo();
            let robot = Robot::start_simulated(&profile, None).await.unwrap();
            let sim = robot.sim().unwrap().clone();
            sim.record_bus(true);
            for (c, wait_ms) in cmds {
                robot.send(c);
                tokio::time::sleep(Duration::from_millis(wait_ms)).await;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
            let log = sim.take_bus_log();
            robot.shutdown().await;
            log
        });
        let hw = Profile::demo().hardware;
        let mut actuator_hi: std::collections::HashMap<String, u16> = Default::default();
        let mut speed_writes = 0;
        for e in log {
            match e {
                BusEvent::Write { device, addr, value } => {
                    if let Some(h) = hw.hubs.iter().find(|h| h.name == device) {
                        let r = &h.registers;
                        if addr == r.target_speed_left || addr == r.target_speed_right {
                            speed_writes += 1;
                            let rpm = f64::from(value as i16) * r.target_speed_unit_rpm;
                            prop_assert!(rpm.abs() <= h.max_speed_rpm, "{device} {rpm} rpm");
                        }
                    }
                    let acts = std::iter::once(&hw.press).chain(hw.arm_pitch.iter().map(|j| &j.actuator));
                    for a in acts.filter(|a| a.name == device) {
                        let r = &a.registers;
                        if addr == r.target_position_hi {
                            actuator_hi.insert(device.clone(), value);
                        }
                        if addr == r.target_position_hi + 1 {
                            let hi = actuator_hi.get(&device).copied().unwrap_or(0);
                            let mm = f64::from((u32::from(hi) << 16) | u32::from(value)) * r.position_unit_mm;
                            prop_assert!(mm >= a.min_stroke_mm - 0.01 && mm <= a.max_stroke_mm + 0.01, "{device} {mm} mm");
                        }
                        if addr == r.speed {
                            prop_assert!(f64::from(value) * r.speed_unit_mm_s <= a.max_speed_mm_s + 0.1);
                        }
                    }
                    if device == hw.cutter.name && addr == hw.cutter.reg_speed {
                        prop_assert!(f64::from(value) <= hw.cutter.max_speed_rpm);
                    }
                    if device == hw.gimbal.name && addr == hw.gimbal.reg_target {
                        let deg = f64::from(value as i16) * hw.gimbal.angle_unit_deg;
                        prop_assert!(deg >= hw.gimbal.min_tilt_deg && deg <= hw.gimbal.max_tilt_deg, "{deg}");
                    }
                }
                BusEvent::Can(f) => {
                    if f.data[0] == 0xA4 {
                        let speed = f64::from(u16::from_le_bytes([f.data[2], f.data[3]]));
                        let deg = f64::from(i32::from_le_bytes([f.data[4], f.data[5], f.data[6], f.data[7]])) / 100.0;
                        prop_assert!(speed <= hw.roll.max_speed_dps && speed > 0.0);
                        prop_assert!(deg >= hw.roll.min_angle_deg && deg <= hw.roll.max_angle_deg, "{deg}");
                    }
                }
            }
        }
        // Not vacuous: the init and the gate's set-points were on the wire.
        prop_assert!(speed_writes >= 4, "{speed_writes} speed writes seen");
    }
}

/// One step of a random session: an operator command, or the simulator breaking or
/// mending a device.
#[derive(Debug, Clone)]
enum Step {
    Operator(OperatorCommand),
    Break(&'static str, SimFault),
    Mend(&'static str),
}

const DEVICES: [&str; 8] = [
    "hub-front",
    "hub-rear",
    "press",
    "arm-dof2",
    "arm-dof3",
    "roll",
    "cutter",
    "gimbal",
];

fn any_fault() -> impl Strategy<Value = SimFault> {
    prop_oneof![
        Just(SimFault::Silent),
        Just(SimFault::Garbage),
        Just(SimFault::BadCrc),
        Just(SimFault::FaultBits(0x0004)),
        Just(SimFault::OverCurrent),
        (0.0..3.0f64).prop_map(SimFault::SlipLeft),
        Just(SimFault::Stale),
        // Obeys every frame but its stop's answer is lost: a clear must wait for it.
        Just(SimFault::StopReplyLost),
    ]
}

fn any_step() -> impl Strategy<Value = Step> {
    prop_oneof![
        8 => any_command().prop_map(Step::Operator),
        // Driving and cutting, often enough that they meet the faults.
        2 => Just(Step::Operator(OperatorCommand::Drive { left_rpm: 35.0, right_rpm: 35.0 })),
        1 => Just(Step::Operator(OperatorCommand::Press { stroke_mm: 200.0 })),
        1 => Just(Step::Operator(OperatorCommand::Cutter { speed_rpm: 1500.0 })),
        2 => (0..DEVICES.len(), any_fault()).prop_map(|(d, f)| Step::Break(DEVICES[d], f)),
        2 => (0..DEVICES.len()).prop_map(|d| Step::Mend(DEVICES[d])),
    ]
}

/// What the wire shows, replayed in order: a hub's e-stop word latches "stopped", an enable
/// word (sent only when the operator clears the e-stop) releases it. While latched no
/// motion request may reach any device; the cutter may never be switched on while a wheel
/// set-point is non-zero, nor a wheel set-point made non-zero while the cutter is on.
fn check_wire(log: &[BusEvent]) -> Result<usize, String> {
    let hw = Profile::demo().hardware;
    let mut latched = false;
    let mut wheel_nonzero: std::collections::HashMap<String, bool> = Default::default();
    let mut cutter_on = false;
    let mut estops = 0;
    for (i, e) in log.iter().enumerate() {
        let at = |what: &str| format!("event {i} ({e:?}): {what}");
        match e {
            BusEvent::Write {
                device,
                addr,
                value,
            } => {
                if let Some(h) = hw.hubs.iter().find(|h| &h.name == device) {
                    let r = &h.registers;
                    if *addr == r.control && *value == r.cmd_estop {
                        latched = true;
                        estops += 1;
                    }
                    if *addr == r.control && *value == r.cmd_enable {
                        latched = false;
                    }
                    if *addr == r.target_speed_left || *addr == r.target_speed_right {
                        let moving = *value != 0;
                        if moving && latched {
                            return Err(at("a wheel set-point while the e-stop is latched"));
                        }
                        if moving && cutter_on {
                            return Err(at("a wheel set-point while the cutter runs"));
                        }
                        wheel_nonzero.insert(format!("{device}/{addr}"), moving);
                    }
                }
                let acts =
                    std::iter::once(&hw.press).chain(hw.arm_pitch.iter().map(|j| &j.actuator));
                for a in acts.filter(|a| &a.name == device) {
                    if *addr == a.registers.control && *value == a.registers.cmd_move && latched {
                        return Err(at("an actuator move while the e-stop is latched"));
                    }
                }
                if device == &hw.cutter.name && *addr == hw.cutter.reg_enable {
                    cutter_on = *value != 0;
                    if cutter_on && latched {
                        return Err(at("the cutter on while the e-stop is latched"));
                    }
                    if cutter_on && wheel_nonzero.values().any(|m| *m) {
                        return Err(at("the cutter on while a wheel set-point is non-zero"));
                    }
                }
            }
            BusEvent::Can(f) => {
                if f.data[0] == 0xA4 && latched {
                    return Err(at("a roll move while the e-stop is latched"));
                }
            }
        }
    }
    Ok(estops)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 8, ..ProptestConfig::default() })]

    /// Random operator keys and random device faults together: whatever happens, nothing
    /// out of limits, nothing moving while latched and no cutting while driving reaches a bus.
    #[test]
    fn no_mix_of_operator_input_and_device_faults_moves_the_robot_unsafely(
        steps in proptest::collection::vec((any_step(), 0u64..60), 15..45)
    ) {
        let rt = tokio::runtime::Runtime::new().unwrap();
        let log = rt.block_on(async {
            let profile = Profile::demo();
            let robot = Robot::start_simulated(&profile, None).await.unwrap();
            let sim = robot.sim().unwrap().clone();
            sim.record_bus(true);
            for (step, wait_ms) in steps {
                match step {
                    Step::Operator(c) => {
                        robot.send(c);
                    }
                    Step::Break(d, f) => {
                        sim.inject(d, f);
                    }
                    Step::Mend(d) => sim.clear_faults(d),
                }
                robot.send(OperatorCommand::Heartbeat);
                tokio::time::sleep(Duration::from_millis(wait_ms)).await;
            }
            for d in DEVICES {
                sim.clear_faults(d);
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
            let log = sim.take_bus_log();
            robot.shutdown().await;
            log
        });
        let checked = check_wire(&log);
        prop_assert!(checked.is_ok(), "{}", checked.unwrap_err());
        // Not vacuous: there was traffic to check.
        prop_assert!(log.len() > 20, "{} bus events", log.len());
    }
}

#[test]
fn the_wire_check_catches_motion_while_latched_and_cutting_while_driving() {
    let w = |device: &str, addr: u16, value: u16| BusEvent::Write {
        device: device.into(),
        addr,
        value,
    };
    // e-stop word, then a speed: caught.
    let log = [w("hub-front", 0x200E, 5), w("hub-front", 0x2088, 20)];
    assert!(check_wire(&log).is_err());
    // e-stop, enable (the operator cleared it), then a speed: fine.
    let log = [
        w("hub-front", 0x200E, 5),
        w("hub-front", 0x200E, 8),
        w("hub-front", 0x2088, 20),
    ];
    assert_eq!(check_wire(&log), Ok(1));
    // Wheels turning, then the cutter on: caught.
    let log = [w("hub-front", 0x2088, 20), w("cutter", 0x0000, 1)];
    assert!(check_wire(&log).is_err());
}
