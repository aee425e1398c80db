//! `pipescout arm fk` and `pipescout arm ik`: the arm's kinematics from the command line, for
//! crews checking a pose and for scripts. Both read the profile's arm (`[arm]`, the roll and
//! pitch joints of `[hardware]`); `ik` also keeps the tool the wall margin inside the pipe at
//! the chainage given (default: the survey's start) and plans from the park pose.

use crate::hw::arm::{Arm, ArmError};
use crate::profile::Profile;
use nalgebra::Point3;
use serde_json::json;

/// The tool point for joint angles J1 J2 J3 (degrees), refused outside a joint's limits or
/// an actuator's stroke. The wall is not checked: `fk` answers where a pose puts the tool.
pub fn fk(profile: &Profile, deg: [f64; 3]) -> Result<serde_json::Value, ArmError> {
    let arm = Arm::at(profile, profile.start_chainage_m())?;
    let p = arm.forward_within_limits(&deg)?;
    Ok(json!({ "x_mm": round(p.x), "y_mm": round(p.y), "z_mm": round(p.z) }))
}

/// The preferred joint angles for a tool point (mm, base frame), planned from the park pose:
/// refused when out of reach, outside a limit, or too close to the pipe wall (there or on
/// the way).
pub fn ik(
    profile: &Profile,
    mm: [f64; 3],
    chainage_m: Option<f64>,
) -> Result<serde_json::Value, ArmError> {
    let arm = Arm::at(profile, chainage_m.unwrap_or(profile.start_chainage_m()))?;
    let q = arm.plan_to(&Point3::new(mm[0], mm[1], mm[2]), &arm.park_deg)?;
    Ok(json!({ "deg": q.map(round) }))
}

/// Micrometres and micro-degrees are plenty; fewer digits keep the output readable.
fn round(v: f64) -> f64 {
    let r = (v * 1e6).round() / 1e6;
    if r == 0.0 {
        0.0
    } else {
        r
    }
}
