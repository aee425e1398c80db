//! Linear actuator length ↔ pitch-joint angle (SCR equations 1–4): the actuator of a pitch
//! joint is one side `l` of a triangle whose other sides `m`, `n` are fixed parts of the arm;
//! the angle between `m` and `n` is `φ + θ`, so `l² = m² + n² − 2·m·n·cos(φ + θ)`. The
//! actuator's length is its retracted length plus its stroke. Both directions, and a checked
//! form that refuses an angle the stroke cannot reach, naming the reachable range. The
//! numbers (m, n, φ, strokes, limits) come from `hardware.arm_pitch[i]`.

use crate::profile::hardware::ArmJointConfig;

/// An angle or stroke the actuator cannot give.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    #[error(
        "{joint} at {angle_deg:.2}° needs a stroke of {stroke_mm:.1} mm, outside its \
         {min_stroke_mm}..{max_stroke_mm} mm; the stroke reaches {min_deg:.2}..{max_deg:.2}°"
    )]
    StrokeOutOfRange {
        joint: String,
        angle_deg: f64,
        stroke_mm: f64,
        min_stroke_mm: f64,
        max_stroke_mm: f64,
        min_deg: f64,
        max_deg: f64,
    },
    #[error(
        "{joint}: φ + θ = {triangle_deg:.2}° (θ = {angle_deg:.2}°) is no triangle; it must lie \
         strictly between 0 and 180°"
    )]
    NoTriangle {
        joint: String,
        angle_deg: f64,
        triangle_deg: f64,
    },
    #[error(
        "{joint}: a stroke of {stroke_mm:.1} mm is outside the actuator's \
         {min_stroke_mm}..{max_stroke_mm} mm"
    )]
    StrokeOutsideActuator {
        joint: String,
        stroke_mm: f64,
        min_stroke_mm: f64,
        max_stroke_mm: f64,
    },
}

/// Actuator length (mm, retracted length included) for a joint angle: SCR equation 2 / 4.
pub fn length_for_angle_mm(j: &ArmJointConfig, angle_deg: f64) -> f64 {
    let a = (j.phi_deg + angle_deg).to_radians();
    let l2 = j.m_mm * j.m_mm + j.n_mm * j.n_mm - 2.0 * j.m_mm * j.n_mm * a.cos();
    l2.max(0.0).sqrt()
}

/// Joint angle for an actuator length: SCR equation 1 / 3 solved for θ, on the branch
/// 0 < φ + θ < 180° (the triangle the mechanism can form). Lengths the triangle cannot have
/// give the nearest end of that branch.
pub fn angle_for_length_deg(j: &ArmJointConfig, length_mm: f64) -> f64 {
    let c = (j.m_mm * j.m_mm + j.n_mm * j.n_mm - length_mm * length_mm) / (2.0 * j.m_mm * j.n_mm);
    c.clamp(-1.0, 1.0).acos().to_degrees() - j.phi_deg
}

/// Stroke (mm beyond retracted) for a joint angle, unchecked: what the gate and the
/// simulator use once the angle is known to be within the joint's limits.
pub fn stroke_for_angle_mm(j: &ArmJointConfig, angle_deg: f64) -> f64 {
    length_for_angle_mm(j, angle_deg) - j.retracted_length_mm
}

/// Joint angle for a stroke, unchecked (the inverse of [`stroke_for_angle_mm`]).
pub fn angle_for_stroke_deg(j: &ArmJointConfig, stroke_mm: f64) -> f64 {
    angle_for_length_deg(j, j.retracted_length_mm + stroke_mm)
}

/// The joint angles the actuator's stroke reaches, low to high (the length grows with
/// φ + θ on 0..180°, so the ends of the stroke are the ends of the range).
pub fn reachable_deg(j: &ArmJointConfig) -> (f64, f64) {
    (
        angle_for_stroke_deg(j, j.actuator.min_stroke_mm),
        angle_for_stroke_deg(j, j.actuator.max_stroke_mm),
    )
}

/// Stroke for a joint angle, refused when the triangle cannot form or the stroke is outside
/// the actuator's travel (with the angles the travel does reach).
pub fn checked_stroke_for_angle_mm(
    j: &ArmJointConfig,
    angle_deg: f64,
) -> Result<f64, GeometryError> {
    let joint = j.actuator.name.clone();
    let triangle_deg = j.phi_deg + angle_deg;
    if !(triangle_deg > 0.0 && triangle_deg < 180.0) {
        return Err(GeometryError::NoTriangle {
            joint,
            angle_deg,
            triangle_deg,
        });
    }
    let stroke_mm = stroke_for_angle_mm(j, angle_deg);
    let (lo, hi) = (j.actuator.min_stroke_mm, j.actuator.max_stroke_mm);
    // A hair of slack: the limits' own strokes, computed back and forth, must pass.
    if stroke_mm < lo - 1e-9 || stroke_mm > hi + 1e-9 {
        let (min_deg, max_deg) = reachable_deg(j);
        return Err(GeometryError::StrokeOutOfRange {
            joint,
            angle_deg,
            stroke_mm,
            min_stroke_mm: lo,
            max_stroke_mm: hi,
            min_deg,
            max_deg,
        });
    }
    Ok(stroke_mm)
}

/// Joint angle for a stroke, refused outside the actuator's travel.
pub fn checked_angle_for_stroke_deg(
    j: &ArmJointConfig,
    stroke_mm: f64,
) -> Result<f64, GeometryError> {
    let (lo, hi) = (j.actuator.min_stroke_mm, j.actuator.max_stroke_mm);
    if !stroke_mm.is_finite() || stroke_mm < lo - 1e-9 || stroke_mm > hi + 1e-9 {
        return Err(GeometryError::StrokeOutsideActuator {
            joint: j.actuator.name.clone(),
            stroke_mm,
            min_stroke_mm: lo,
            max_stroke_mm: hi,
        });
    }
    Ok(angle_for_stroke_deg(j, stroke_mm))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::hardware::HardwareConfig;

    #[test]
    fn stroke_and_angle_are_inverse_over_each_joints_range() {
        for j in HardwareConfig::default().arm_pitch {
            let mut a = j.min_angle_deg;
            while a <= j.max_angle_deg {
                let s = checked_stroke_for_angle_mm(&j, a).expect("inside the limits");
                let back = checked_angle_for_stroke_deg(&j, s).expect("inside the travel");
                assert!(
                    (back - a).abs() < 1e-6,
                    "{}: {a}° -> {s} mm -> {back}°",
                    j.actuator.name
                );
                a += 0.25;
            }
        }
    }

    #[test]
    fn law_of_cosines_matches_hand_computed_triangles() {
        let j = ArmJointConfig {
            phi_deg: 90.0,
            retracted_length_mm: 0.0,
            m_mm: 3.0,
            n_mm: 4.0,
            ..ArmJointConfig::default()
        };
        // Right angle: 3-4-5.
        assert!((length_for_angle_mm(&j, 0.0) - 5.0).abs() < 1e-12);
        // 60°: l² = 9 + 16 − 12 = 13.
        assert!((length_for_angle_mm(&j, -30.0) - 13f64.sqrt()).abs() < 1e-12);
        assert!((angle_for_length_deg(&j, 13f64.sqrt()) + 30.0).abs() < 1e-9);
    }

    #[test]
    fn an_angle_beyond_the_stroke_is_refused_with_the_reachable_range() {
        let j = HardwareConfig::default().arm_pitch[0].clone();
        let (lo, hi) = reachable_deg(&j);
        let err = checked_stroke_for_angle_mm(&j, hi + 5.0).unwrap_err();
        match &err {
            GeometryError::StrokeOutOfRange {
                stroke_mm,
                min_deg,
                max_deg,
                ..
            } => {
                assert!(*stroke_mm > j.actuator.max_stroke_mm);
                assert_eq!((*min_deg, *max_deg), (lo, hi));
            }
            other => panic!("{other:?}"),
        }
        let text = err.to_string();
        assert!(text.starts_with("arm-dof2 at "), "{text}");
        assert!(text.contains(&format!("{lo:.2}..{hi:.2}°")), "{text}");
        assert!(matches!(
            checked_stroke_for_angle_mm(&j, 200.0),
            Err(GeometryError::NoTriangle { .. })
        ));
        assert!(matches!(
            checked_angle_for_stroke_deg(&j, j.actuator.max_stroke_mm + 1.0),
            Err(GeometryError::StrokeOutsideActuator { .. })
        ));
    }
}
