//! Property tests of the safety gate: no sequence of operator inputs (including NaN, huge
//! values, commands at any time, e-stops and clears in any order, any robot state) makes a
//! set-point outside the profile's limits leave the gate — and only the gate's output reaches
//! the drivers (`Robot` sends nothing else but stop frames).

use pipescout::hw::{DeviceCommand, GateInputs, OperatorCommand, SafetyGate};
use pipescout::profile::hardware::HardwareConfig;
use proptest::prelude::*;

fn any_value() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -5000.0..5000.0f64,
        2 => -200.0..200.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(0.0),
        1 => Just(1e300),
    ]
}

fn any_command() -> impl Strategy<Value = OperatorCommand> {
    use OperatorCommand as C;
    prop_oneof![
        4 => (any_value(), any_value()).prop_map(|(l, r)| C::Drive { left_rpm: l, right_rpm: r }),
        1 => Just(C::Stop),
        2 => any_value().prop_map(|s| C::Press { stroke_mm: s }),
        2 => (0usize..3, any_value()).prop_map(|(j, a)| C::Joint { joint: j, angle_deg: a }),
        2 => (any_value(), proptest::option::of(any_value()))
            .prop_map(|(a, s)| C::Roll { angle_deg: a, speed_dps: s }),
        1 => any_value().prop_map(|t| C::Gimbal { tilt_deg: t }),
        2 => Just(C::ArmCutter),
        1 => Just(C::DisarmCutter),
        3 => any_value().prop_map(|s| C::Cutter { speed_rpm: s }),
        1 => Just(C::EStop),
        2 => Just(C::ClearEStop),
        1 => Just(C::Heartbeat),
    ]
}

fn any_inputs() -> impl Strategy<Value = GateInputs> {
    (
        0.0..50.0f64,
        proptest::option::of(0.0..400.0f64),
        any::<bool>(),
    )
        .prop_map(|(w, p, ok)| GateInputs {
            max_wheel_rpm: if w < 25.0 { 0.0 } else { w },
            press_stroke_mm: p,
            all_devices_ok: ok,
            unhealthy_devices: if ok {
                Vec::new()
            } else {
                vec!["hub-front".into()]
            },
            joint_angles_deg: Vec::new(),
        })
}

#[derive(Debug, Clone)]
enum Step {
    Cmd(OperatorCommand),
    Observe(GateInputs),
    Tick(f64),
    Halt,
}

fn any_step() -> impl Strategy<Value = Step> {
    prop_oneof![
        5 => any_command().prop_map(Step::Cmd),
        2 => any_inputs().prop_map(Step::Observe),
        4 => (0.0..0.3f64).prop_map(Step::Tick),
        1 => Just(Step::Halt),
    ]
}

/// What a checked run emitted (to show the checker sees every kind of set-point).
#[derive(Debug, Default)]
struct Seen {
    wheels: usize,
    actuators: usize,
    rolls: usize,
    gimbals: usize,
    cutter_on: usize,
}

/// Run the steps through a gate and check every set-point it lets out.
fn run_and_check(steps: Vec<Step>) -> Result<Seen, TestCaseError> {
    let mut seen = Seen::default();
    let hw = HardwareConfig::default();
    let max_rpm = hw
        .hubs
        .iter()
        .map(|h| h.max_speed_rpm)
        .fold(f64::INFINITY, f64::min);
    let accel = hw
        .hubs
        .iter()
        .map(|h| h.max_accel_rpm_s)
        .fold(f64::INFINITY, f64::min);
    let mut g = SafetyGate::new(&hw);
    let mut now = 0.0;
    let mut inputs = GateInputs::default();
    let mut last_wheels = (0.0f64, 0.0f64);
    let mut last_wheel_t = 0.0;
    let mut stopped_hard = false;
    g.tick(now);
    for step in steps {
        match step {
            Step::Cmd(c) => {
                if c == OperatorCommand::EStop {
                    stopped_hard = true;
                }
                g.check(&c);
            }
            Step::Observe(i) => {
                inputs = i.clone();
                g.observe(i);
            }
            Step::Halt => {
                g.halt("test");
                stopped_hard = true;
            }
            Step::Tick(dt) => {
                now += dt;
                let estopped = g.estopped().is_some();
                for out in g.tick(now) {
                    match out {
                        DeviceCommand::Wheels {
                            left_rpm,
                            right_rpm,
                        } => {
                            seen.wheels += 1;
                            for v in [left_rpm, right_rpm] {
                                prop_assert!(v.is_finite() && v.abs() <= max_rpm, "{v}");
                            }
                            let dt = now - last_wheel_t;
                            let ok_ramp = (left_rpm - last_wheels.0).abs() <= accel * dt + 1e-9
                                && (right_rpm - last_wheels.1).abs() <= accel * dt + 1e-9;
                            let hard_zero = stopped_hard && left_rpm == 0.0 && right_rpm == 0.0;
                            prop_assert!(
                                ok_ramp || hard_zero,
                                "wheel step {last_wheels:?} -> ({left_rpm}, {right_rpm}) in {dt} s"
                            );
                            if estopped {
                                prop_assert_eq!((left_rpm, right_rpm), (0.0, 0.0));
                            }
                            last_wheels = (left_rpm, right_rpm);
                            last_wheel_t = now;
                            stopped_hard = false;
                        }
                        DeviceCommand::Actuator {
                            device,
                            stroke_mm,
                            speed_mm_s,
                        } => {
                            seen.actuators += 1;
                            prop_assert!(!estopped);
                            let a = std::iter::once(&hw.press)
                                .chain(hw.arm_pitch.iter().map(|j| &j.actuator))
                                .find(|a| a.name == device)
                                .expect("known actuator");
                            prop_assert!(
                                stroke_mm >= a.min_stroke_mm && stroke_mm <= a.max_stroke_mm,
                                "{device} {stroke_mm}"
                            );
                            prop_assert!(speed_mm_s > 0.0 && speed_mm_s <= a.max_speed_mm_s);
                        }
                        DeviceCommand::Roll {
                            angle_deg,
                            speed_dps,
                        } => {
                            seen.rolls += 1;
                            prop_assert!(!estopped);
                            prop_assert!(
                                angle_deg >= hw.roll.min_angle_deg
                                    && angle_deg <= hw.roll.max_angle_deg
                            );
                            prop_assert!(speed_dps > 0.0 && speed_dps <= hw.roll.max_speed_dps);
                        }
                        DeviceCommand::Gimbal { tilt_deg } => {
                            seen.gimbals += 1;
                            prop_assert!(
                                tilt_deg >= hw.gimbal.min_tilt_deg
                                    && tilt_deg <= hw.gimbal.max_tilt_deg
                            );
                        }
                        DeviceCommand::Cutter { enabled, speed_rpm } => {
                            prop_assert!(
                                speed_rpm.is_finite()
                                    && (0.0..=hw.cutter.max_speed_rpm).contains(&speed_rpm)
                            );
                            if enabled {
                                seen.cutter_on += 1;
                                prop_assert!(!estopped);
                                prop_assert!(g.cutter_armed());
                                prop_assert!(inputs
                                    .press_stroke_mm
                                    .is_some_and(|s| s >= hw.press.engaged_stroke_mm));
                                prop_assert!(inputs.max_wheel_rpm < hw.cutter.stopped_below_rpm);
                                prop_assert!(last_wheels == (0.0, 0.0));
                            } else {
                                prop_assert_eq!(speed_rpm, 0.0);
                            }
                        }
                        DeviceCommand::EnableDrives => prop_assert!(!estopped),
                    }
                }
            }
        }
    }
    Ok(seen)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn no_operator_input_sequence_gets_a_set_point_past_the_limits(
        steps in proptest::collection::vec(any_step(), 1..120)
    ) {
        run_and_check(steps)?;
    }
}

#[test]
fn the_checker_sees_every_kind_of_set_point() {
    use OperatorCommand as C;
    let ok = GateInputs {
        max_wheel_rpm: 0.0,
        press_stroke_mm: Some(300.0),
        all_devices_ok: true,
        unhealthy_devices: Vec::new(),
        joint_angles_deg: Vec::new(),
    };
    let steps = vec![
        Step::Observe(ok),
        Step::Cmd(C::Press { stroke_mm: 300.0 }),
        Step::Cmd(C::Joint {
            joint: 1,
            angle_deg: 20.0,
        }),
        Step::Cmd(C::Roll {
            angle_deg: 90.0,
            speed_dps: None,
        }),
        Step::Cmd(C::Gimbal { tilt_deg: 45.0 }),
        Step::Cmd(C::ArmCutter),
        Step::Cmd(C::Cutter { speed_rpm: 2000.0 }),
        Step::Tick(0.02),
        Step::Cmd(C::Stop),
        Step::Cmd(C::Drive {
            left_rpm: 50.0,
            right_rpm: -50.0,
        }),
        Step::Tick(0.02),
        Step::Tick(0.02),
    ];
    let seen = run_and_check(steps).unwrap();
    assert!(seen.wheels >= 2 && seen.actuators == 2 && seen.rolls == 1 && seen.gimbals == 1);
    assert_eq!(seen.cutter_on, 1);
}
