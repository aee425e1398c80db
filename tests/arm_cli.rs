//! `pipescout arm fk` / `arm ik` run as the real binary: the JSON they print, and a non-zero
//! exit with the reason for targets out of reach, outside a limit or too near the wall.

mod common;

use serde_json::Value;
use std::path::Path;
use std::process::Command;

/// SCR's largest pipe (780 mm), the arm's roll axis on the pipe axis (the default height).
const PIPE_780: &str = r#"
[pipe]
name = "SCR 780"
diameter_mm = 780.0
joint_spacing_m = 2.5
length_m = 40.0

[[manholes]]
id = "MH1"
chainage_m = 0.0

[[manholes]]
id = "MH2"
chainage_m = 40.0

[camera]
fx = 400.0
fy = 400.0
cx = 320.0
cy = 240.0
"#;

fn run(profile: &Path, args: &[&str]) -> (bool, Value, String) {
    let out = Command::new(common::BIN)
        .arg("arm")
        .args(&args[..1])
        .arg("--profile")
        .arg(profile)
        .args(&args[1..])
        .output()
        .expect("pipescout runs");
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let v = serde_json::from_str(stdout.trim()).unwrap_or(Value::Null);
    (
        out.status.success(),
        v,
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

fn num(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("{key} in {v}"))
}

#[test]
fn fk_prints_the_tool_point_of_a_hand_computed_pose() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("p.toml");
    std::fs::write(&p, PIPE_780).unwrap();
    // J2 = 30° lifts the arm off the roll axis, J3 = 60° turns the tool straight out:
    // 358·sin30° + 147 out (rolled to 3 o'clock: y), 358·cos30° ahead (z).
    let (ok, v, err) = run(&p, &["fk", "--deg", "90", "30", "60"]);
    assert!(ok, "{err}");
    assert!(num(&v, "x_mm").abs() < 1e-5, "{v}");
    assert!((num(&v, "y_mm") - 326.0).abs() < 1e-5, "{v}");
    assert!(
        (num(&v, "z_mm") - 358.0 * 3f64.sqrt() / 2.0).abs() < 1e-5,
        "{v}"
    );
    assert_eq!(v.as_object().map(|o| o.len()), Some(3), "{v}");
    let (ok, _, err) = run(&p, &["fk", "--deg", "-90", "45", "10"]);
    assert!(!ok);
    assert!(
        err.contains("arm-dof2 at 45.00° is outside its 0..40°"),
        "{err}"
    );
}

#[test]
fn ik_prints_the_preferred_pose_and_fk_takes_it_back() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("p.toml");
    std::fs::write(&p, PIPE_780).unwrap();
    let (ok, v, err) = run(&p, &["ik", "--mm", "0", "-300", "330"]);
    assert!(ok, "{err}");
    let deg: Vec<f64> = v["deg"]
        .as_array()
        .unwrap_or_else(|| panic!("{v}"))
        .iter()
        .map(|d| d.as_f64().unwrap())
        .collect();
    assert_eq!(deg.len(), 3);
    assert!(
        (deg[0] + 90.0).abs() < 1e-6,
        "9 o'clock is J1 = −90°: {deg:?}"
    );
    let args: Vec<String> = deg.iter().map(|d| d.to_string()).collect();
    let (ok, back, err) = run(&p, &["fk", "--deg", &args[0], &args[1], &args[2]]);
    assert!(ok, "{err}");
    for (key, want) in [("x_mm", 0.0), ("y_mm", -300.0), ("z_mm", 330.0)] {
        assert!((num(&back, key) - want).abs() < 1e-4, "{key}: {back}");
    }
}

#[test]
fn ik_exits_non_zero_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("p.toml");
    std::fs::write(&p, PIPE_780).unwrap();
    for (mm, reason) in [
        (["900", "0", "0"], "out of the arm's reach"),
        (
            ["400", "0", "100"],
            "needs arm-dof2 at 55.48°, outside its 0..40°",
        ),
        // Reachable (J2 = 40°, J3 ≈ 40°) but 375 mm from the axis: 10 mm into the margin.
        (["375", "0", "299"], "too close to the pipe wall"),
    ] {
        let (ok, v, err) = run(&p, &["ik", "--mm", mm[0], mm[1], mm[2]]);
        assert!(!ok, "{mm:?} answered {v}");
        assert_eq!(v, Value::Null, "nothing on stdout for a refusal");
        assert!(err.contains(reason), "{mm:?}: {err}");
    }
}

#[test]
fn a_bad_number_is_a_clear_error() {
    let (ok, _, err) = run(&common::demo_profile(), &["fk", "--deg", "0", "ten", "5"]);
    assert!(!ok);
    assert!(err.contains("ten"), "{err}");
}
