//! The profile's `[hardware]` section: presets, overrides (another driver model is a profile
//! change) and validation errors that point at file:line:col.

use pipescout::profile::{Profile, DEMO_PROFILE_TOML};

fn with_hardware(section: &str) -> String {
    DEMO_PROFILE_TOML.replace("[hardware]\nsimulated = true", section)
}

#[test]
fn hardware_defaults_are_the_scr_robot_with_zlac_presets() {
    let p = Profile::demo();
    let hw = &p.hardware;
    assert_eq!(hw.hubs.len(), 2);
    assert_eq!(hw.hubs[0].registers.target_speed_left, 0x2088);
    assert_eq!(hw.hubs[0].registers.actual_speed_unit_rpm, 0.1);
    assert_eq!(hw.arm_pitch.len(), 2);
    assert_eq!(hw.roll.command_base_id, 0x140);
}

#[test]
fn another_driver_model_is_a_register_override() {
    let text = with_hardware(
        r#"[hardware]
simulated = false

[[hardware.rs485]]
name = "rs485-a"
port = "/dev/ttyUSB3"

[[hardware.hubs]]
name = "hub-front"
slave = 1
wheel_diameter_mm = 200.0

[hardware.hubs.registers]
actual_speed_left = 0x3000
actual_speed_right = 0x3001
actual_speed_unit_rpm = 1.0
"#,
    );
    let p = Profile::from_toml_str(&text, "pipe.toml").expect("valid");
    let h = &p.hardware.hubs[0];
    assert_eq!(h.registers.actual_speed_left, 0x3000);
    assert_eq!(
        h.registers.target_speed_left, 0x2088,
        "unset keys keep the preset"
    );
    assert_eq!(p.hardware.hubs.len(), 1);
    assert_eq!(p.hardware.rs485[0].port, "/dev/ttyUSB3");
    assert_eq!(p.hardware.rs485[0].baud, 115_200);
}

#[test]
fn hardware_errors_point_at_the_line_of_the_bad_key() {
    let text = with_hardware(
        r#"[hardware]
simulated = true

[[hardware.hubs]]
name = "hub-front"
bus = "rs485-b"
slave = 0
"#,
    );
    let err = Profile::from_toml_str(&text, "pipe.toml")
        .expect_err("invalid")
        .to_string();
    let line_of = |needle: &str| {
        text.lines()
            .position(|l| l.starts_with(needle))
            .map(|i| i + 1)
            .unwrap()
    };
    assert!(
        err.contains(&format!(
            "pipe.toml:{}:7: hardware.hubs[0].bus \"rs485-b\" is not an RS485 bus of this profile (buses: rs485-a)",
            line_of("bus = ")
        )),
        "{err}"
    );
    assert!(
        err.contains(&format!(
            "pipe.toml:{}:9: hardware.hubs[0].slave must be 1..247, found 0",
            line_of("slave = ")
        )),
        "{err}"
    );
}

#[test]
fn joint_range_the_actuator_cannot_reach_is_refused_at_load() {
    let text = with_hardware(
        r#"[hardware]
simulated = true

[[hardware.arm_pitch]]
max_angle_deg = 110.0
"#,
    );
    let err = Profile::from_toml_str(&text, "pipe.toml")
        .expect_err("invalid")
        .to_string();
    assert!(err.contains("hardware.arm_pitch[0]"), "{err}");
}

#[test]
fn misspelt_hardware_key_suggests_the_near_match() {
    let text = with_hardware("[hardware]\nsimulatd = true\n");
    let err = Profile::from_toml_str(&text, "pipe.toml")
        .expect_err("invalid")
        .to_string();
    assert!(err.contains("did you mean `simulated`"), "{err}");
}
