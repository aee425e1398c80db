//! Forward and inverse kinematics of the 3-DoF arm (SCR section 3.3, Figure 8, equation 13),
//! with nalgebra. Standard Denavit–Hartenberg parameters, link i = Rz(θi)·Tz(di)·Tx(ai)·Rx(αi):
//!
//! | link | θ  | d  | a  | α   |
//! |------|----|----|----|-----|
//! | 1    | θ1 | l1 | 0  | 90° |
//! | 2    | θ2 | 0  | l2 | 0   |
//! | 3    | θ3 | 0  | l3 | 0   |
//!
//! which gives equation 13's position column: x = c1·(l2·c2 + l3·c23), y = s1·(l2·c2 + l3·c23),
//! z = l1 + l2·s2 + l3·s23. Frame 0 (the arm base): z0 along the roll axis J1, pointing the
//! robot's forward way; x0 towards 12 o'clock at θ1 = 0; y0 = z0 × x0 towards 3 o'clock looking
//! forward. The inverse is derived here (the paper's equations 15–17 are garbled in our copy);
//! see docs/arm.md. Angles in degrees at the API, radians inside.

use nalgebra::{Matrix4, Point3, Vector3};

pub use crate::profile::arm::J2Zero;

/// The arm's geometry and joint limits (J1 = roll, J2 = `arm_pitch[0]`, J3 = `arm_pitch[1]`).
#[derive(Debug, Clone, PartialEq)]
pub struct ArmModel {
    /// Where J2 = 0 points the arm (`arm.j2_zero`): along the roll axis (the default) or
    /// radially out from it.
    pub j2_zero: J2Zero,
    pub l1_mm: f64,
    pub l2_mm: f64,
    pub l3_mm: f64,
    /// (min, max) of J1, J2, J3 in degrees.
    pub limits_deg: [(f64, f64); 3],
    /// The joints' names as refusals and the drives screen write them.
    pub names: [String; 3],
}

/// Joint angles J1, J2, J3 in degrees.
pub type JointsDeg = [f64; 3];

/// Why a point has no pose inside the limits.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    #[error(
        "({x_mm:.1}, {y_mm:.1}, {z_mm:.1}) mm is out of the arm's reach: {distance_mm:.1} mm from \
         J2 in the arm's plane, the arm reaches {min_mm:.1}..{max_mm:.1} mm"
    )]
    Unreachable {
        x_mm: f64,
        y_mm: f64,
        z_mm: f64,
        distance_mm: f64,
        min_mm: f64,
        max_mm: f64,
    },
    #[error(
        "({x_mm:.1}, {y_mm:.1}, {z_mm:.1}) mm needs {joint} at {angle_deg:.2}°, outside its \
         {min_deg}..{max_deg}° (no other solution is inside the limits)"
    )]
    OutsideLimit {
        x_mm: f64,
        y_mm: f64,
        z_mm: f64,
        joint: String,
        angle_deg: f64,
        min_deg: f64,
        max_deg: f64,
    },
    #[error("the target ({x_mm}, {y_mm}, {z_mm}) mm is not a finite point")]
    NotFinite { x_mm: f64, y_mm: f64, z_mm: f64 },
}

/// Numerical slack at the limits: a pose computed back from a point at a limit may land a
/// hair outside it; it is clamped in (1e-6° moves the tool by < 1e-5 mm).
const LIMIT_SLACK_DEG: f64 = 1e-6;

/// One standard D-H link transform.
fn dh(theta_rad: f64, d_mm: f64, a_mm: f64, alpha_rad: f64) -> Matrix4<f64> {
    let (st, ct) = theta_rad.sin_cos();
    let (sa, ca) = alpha_rad.sin_cos();
    Matrix4::new(
        ct,
        -st * ca,
        st * sa,
        a_mm * ct,
        st,
        ct * ca,
        -ct * sa,
        a_mm * st,
        0.0,
        sa,
        ca,
        d_mm,
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

impl ArmModel {
    /// The base-to-frame transforms T¹₀, T²₀, T³₀ (the last is the tool, SCR's T⁴₀: the
    /// paper's extra frame 4 is the tool point on link 3, with no further joint).
    pub fn frames(&self, q_deg: &JointsDeg) -> [Matrix4<f64>; 3] {
        let [t1, t2, t3] = self.dh_deg(q_deg).map(f64::to_radians);
        let a1 = dh(t1, self.l1_mm, 0.0, std::f64::consts::FRAC_PI_2);
        let a2 = dh(t2, 0.0, self.l2_mm, 0.0);
        let a3 = dh(t3, 0.0, self.l3_mm, 0.0);
        let t01 = a1;
        let t02 = t01 * a2;
        let t03 = t02 * a3;
        [t01, t02, t03]
    }

    /// The D-H angles θ1, θ2, θ3 of the joints' angles. With J2 = 0 along the roll axis,
    /// θ2 = 90° − J2 (the D-H zero is radial) and θ3 = −J3 (J3 turns the tool outwards).
    pub fn dh_deg(&self, q_deg: &JointsDeg) -> [f64; 3] {
        match self.j2_zero {
            J2Zero::AlongAxis => [q_deg[0], 90.0 - q_deg[1], -q_deg[2]],
            J2Zero::Radial => *q_deg,
        }
    }

    /// The joints' angles of D-H angles (the inverse of [`ArmModel::dh_deg`]; it is its own).
    pub fn joints_of_dh(&self, dh_deg: &[f64; 3]) -> JointsDeg {
        self.dh_deg(dh_deg)
    }

    /// The tool point in the base frame (mm).
    pub fn forward(&self, q_deg: &JointsDeg) -> Point3<f64> {
        origin_of(&self.frames(q_deg)[2])
    }

    /// The arm's points from base to tool: J2 (on the roll axis), J3 (the elbow), the tool.
    pub fn points(&self, q_deg: &JointsDeg) -> [Point3<f64>; 3] {
        let [t01, t02, t03] = self.frames(q_deg);
        [origin_of(&t01), origin_of(&t02), origin_of(&t03)]
    }

    /// Whether every joint is inside its limits.
    pub fn within_limits(&self, q_deg: &JointsDeg) -> bool {
        q_deg
            .iter()
            .zip(&self.limits_deg)
            .all(|(a, (lo, hi))| *a >= *lo && *a <= *hi)
    }

    /// Every pose inside the limits that puts the tool at `p`, unordered.
    pub fn inverse_all(
        &self,
        p: &Point3<f64>,
        current: &JointsDeg,
    ) -> Result<Vec<JointsDeg>, IkError> {
        let (x, y, z) = (p.x, p.y, p.z);
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            return Err(IkError::NotFinite {
                x_mm: x,
                y_mm: y,
                z_mm: z,
            });
        }
        let (l2, l3) = (self.l2_mm, self.l3_mm);
        let r = x.hypot(y);
        let h = z - self.l1_mm;
        // J1 turns the arm's plane; the arm reaches the point either leaning towards it
        // (ρ = +r) or, turned half a turn, leaning back over the roll axis (ρ = −r). On the
        // roll axis itself J1 is free: keep it where it is.
        let planes: Vec<(f64, f64)> = if r < 1e-9 {
            vec![(current[0].to_radians(), 0.0)]
        } else {
            let t1 = y.atan2(x);
            vec![(t1, r), (t1 + std::f64::consts::PI, -r)]
        };
        let distance = r.hypot(h);
        let (min_mm, max_mm) = ((l2 - l3).abs(), l2 + l3);
        let tol = 1e-9 * max_mm;
        if distance > max_mm + tol || distance < min_mm - tol {
            return Err(IkError::Unreachable {
                x_mm: x,
                y_mm: y,
                z_mm: z,
                distance_mm: distance,
                min_mm,
                max_mm,
            });
        }
        // Law of cosines in the triangle J2–J3–tool: cos θ3 = (ρ² + h² − l2² − l3²) / (2·l2·l3);
        // then θ2 = atan2(h, ρ) − atan2(l3·sin θ3, l2 + l3·cos θ3) (elbow either way).
        let c3 = ((r * r + h * h - l2 * l2 - l3 * l3) / (2.0 * l2 * l3)).clamp(-1.0, 1.0);
        let t3 = c3.acos();
        let mut inside = Vec::new();
        let mut outside: Option<(usize, f64, f64)> = None;
        for (t1, rho) in planes {
            for t3 in [t3, -t3] {
                let t2 = h.atan2(rho) - (l3 * t3.sin()).atan2(l2 + l3 * t3.cos());
                let raw = self.joints_of_dh(&[t1, t2, t3].map(f64::to_degrees));
                match self.turned_into_limits(&raw, current) {
                    Ok(q) => inside.push(q),
                    Err((joint, angle, miss)) => {
                        if outside.is_none_or(|(_, _, m)| miss < m) {
                            outside = Some((joint, angle, miss));
                        }
                    }
                }
            }
        }
        if inside.is_empty() {
            let (joint, angle_deg, _) = outside.unwrap_or((0, f64::NAN, 0.0));
            let (min_deg, max_deg) = self.limits_deg[joint];
            return Err(IkError::OutsideLimit {
                x_mm: x,
                y_mm: y,
                z_mm: z,
                joint: self.names[joint].clone(),
                angle_deg,
                min_deg,
                max_deg,
            });
        }
        Ok(inside)
    }

    /// The pose for `p` inside the limits nearest to `current` (sum of squared joint moves).
    pub fn inverse(&self, p: &Point3<f64>, current: &JointsDeg) -> Result<JointsDeg, IkError> {
        let all = self.inverse_all(p, current)?;
        let cost =
            |q: &JointsDeg| -> f64 { q.iter().zip(current).map(|(a, b)| (a - b) * (a - b)).sum() };
        Ok(all
            .into_iter()
            .min_by(|a, b| cost(a).total_cmp(&cost(b)))
            // inverse_all returns at least one pose or an error.
            .unwrap_or(*current))
    }

    /// Each angle moved by whole turns into its limits (the turn nearest `current` when
    /// several fit), or the joint that cannot be, its angle and how far outside it is.
    fn turned_into_limits(
        &self,
        raw: &JointsDeg,
        current: &JointsDeg,
    ) -> Result<JointsDeg, (usize, f64, f64)> {
        let mut q = [0.0; 3];
        for i in 0..3 {
            let (lo, hi) = self.limits_deg[i];
            let base = wrap_180(raw[i]);
            let mut best: Option<f64> = None;
            let mut miss = f64::INFINITY;
            let mut nearest = base;
            for k in -2..=2 {
                let a = base + 360.0 * f64::from(k);
                let out = (lo - a).max(a - hi).max(0.0);
                if out <= LIMIT_SLACK_DEG {
                    let a = a.clamp(lo, hi);
                    if best.is_none_or(|b| (a - current[i]).abs() < (b - current[i]).abs()) {
                        best = Some(a);
                    }
                } else if out < miss {
                    miss = out;
                    nearest = a;
                }
            }
            match best {
                Some(a) => q[i] = a,
                None => return Err((i, nearest, miss)),
            }
        }
        Ok(q)
    }
}

fn origin_of(t: &Matrix4<f64>) -> Point3<f64> {
    Point3::from(Vector3::new(t[(0, 3)], t[(1, 3)], t[(2, 3)]))
}

/// An angle in −180..180°.
fn wrap_180(a: f64) -> f64 {
    let w = (a + 180.0).rem_euclid(360.0) - 180.0;
    if w == -180.0 && a > 0.0 {
        180.0
    } else {
        w
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// SCR's arm with the D-H zero radial, as the hand-computed poses below are written.
    pub(crate) fn scr() -> ArmModel {
        ArmModel {
            j2_zero: J2Zero::Radial,
            l1_mm: 0.0,
            l2_mm: 358.0,
            l3_mm: 147.0,
            limits_deg: [(-180.0, 180.0), (0.0, 40.0), (0.0, 90.0)],
            names: ["roll".into(), "arm-dof2".into(), "arm-dof3".into()],
        }
    }

    fn close(p: Point3<f64>, q: [f64; 3]) -> bool {
        (p.x - q[0]).abs() < 1e-9 && (p.y - q[1]).abs() < 1e-9 && (p.z - q[2]).abs() < 1e-9
    }

    #[test]
    fn forward_matches_hand_computed_poses() {
        let m = scr();
        // Stretched out towards 12 o'clock: 358 + 147 along x0.
        assert!(close(m.forward(&[0.0, 0.0, 0.0]), [505.0, 0.0, 0.0]));
        // Rolled to 3 o'clock: the same reach along y0.
        assert!(close(m.forward(&[90.0, 0.0, 0.0]), [0.0, 505.0, 0.0]));
        // Tool axis folded forward: 358 out, 147 ahead.
        assert!(close(m.forward(&[0.0, 0.0, 90.0]), [358.0, 0.0, 147.0]));
        // J2 = 30°, J3 = 60°: 358·cos30 out, 358·sin30 + 147 ahead.
        let p = m.forward(&[0.0, 30.0, 60.0]);
        assert!(
            close(p, [358.0 * 3f64.sqrt() / 2.0, 0.0, 179.0 + 147.0]),
            "{p}"
        );
        // Rolled to 9 o'clock, J2 = 40°, J3 = 90°: c130 = −sin40.
        let (s40, c40) = 40f64.to_radians().sin_cos();
        let rho = 358.0 * c40 - 147.0 * s40;
        let p = m.forward(&[-90.0, 40.0, 90.0]);
        assert!(close(p, [0.0, -rho, 358.0 * s40 + 147.0 * c40]), "{p}");
        // The elbow is l2 along the arm.
        let [j2, elbow, _] = m.points(&[0.0, 30.0, 60.0]);
        assert!(close(j2, [0.0, 0.0, 0.0]));
        assert!(close(elbow, [358.0 * 3f64.sqrt() / 2.0, 0.0, 179.0]));
    }

    #[test]
    fn with_j2_zero_along_the_axis_the_arm_lies_forward_and_lifts() {
        let mut m = scr();
        m.j2_zero = J2Zero::AlongAxis;
        // Folded flat: 505 mm straight ahead on the roll axis.
        assert!(close(m.forward(&[0.0, 0.0, 0.0]), [0.0, 0.0, 505.0]));
        // J2 = 30° lifts the arm towards 12 o'clock; J3 = 60° turns the tool straight out.
        let p = m.forward(&[0.0, 30.0, 60.0]);
        assert!(
            close(p, [179.0 + 147.0, 0.0, 358.0 * 3f64.sqrt() / 2.0]),
            "{p}"
        );
        // Rolled to 3 o'clock, J2 = 40°, J3 = 50°: the farthest out, 358·sin40 + 147.
        let p = m.forward(&[90.0, 40.0, 50.0]);
        let (s40, c40) = 40f64.to_radians().sin_cos();
        assert!(close(p, [0.0, 358.0 * s40 + 147.0, 358.0 * c40]), "{p}");
        let back = m.inverse(&p, &[80.0, 30.0, 40.0]).expect("reachable");
        for (a, b) in back.iter().zip([90.0, 40.0, 50.0]) {
            assert!((a - b).abs() < 1e-6, "{back:?}");
        }
    }

    #[test]
    fn inverse_returns_the_pose_back() {
        let m = scr();
        for q in [
            [0.0, 20.0, 45.0],
            [-170.0, 5.0, 80.0],
            [135.0, 40.0, 0.0],
            [180.0, 0.0, 90.0],
        ] {
            let back = m.inverse(&m.forward(&q), &q).expect("reachable");
            // 1e-5°: with the arm stretched (J3 = 0) acos loses half the digits.
            for i in 0..3 {
                assert!((back[i] - q[i]).abs() < 1e-5, "{q:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn unreachable_and_out_of_limit_targets_are_refused_with_the_reason() {
        let m = scr();
        let far = m
            .inverse(&Point3::new(600.0, 0.0, 0.0), &[0.0; 3])
            .unwrap_err();
        assert!(matches!(far, IkError::Unreachable { .. }), "{far}");
        assert!(far.to_string().contains("211.0..505.0 mm"), "{far}");
        // Behind the base (z < 0) needs J2 < 0.
        let behind = m
            .inverse(&Point3::new(400.0, 0.0, -100.0), &[0.0; 3])
            .unwrap_err();
        match &behind {
            IkError::OutsideLimit { joint, .. } => assert_eq!(joint, "arm-dof2", "{behind}"),
            other => panic!("{other}"),
        }
        let nan = m
            .inverse(&Point3::new(f64::NAN, 0.0, 0.0), &[0.0; 3])
            .unwrap_err();
        assert!(matches!(nan, IkError::NotFinite { .. }));
    }

    #[test]
    fn the_preferred_solution_is_the_one_nearest_the_current_pose() {
        // With J2 free over ±90 and J3 over ±90, a point has two elbows.
        let mut m = scr();
        m.limits_deg = [(-180.0, 180.0), (-90.0, 90.0), (-90.0, 90.0)];
        let up = [0.0, 10.0, 40.0];
        let p = m.forward(&up);
        let all = m.inverse_all(&p, &up).unwrap();
        assert_eq!(all.len(), 2, "{all:?}");
        let other = *all
            .iter()
            .find(|q| (q[2] + 40.0).abs() < 1e-6)
            .expect("elbow down");
        assert!((m.inverse(&p, &up).unwrap()[2] - 40.0).abs() < 1e-6);
        assert!((m.inverse(&p, &other).unwrap()[2] + 40.0).abs() < 1e-6);
    }
}
