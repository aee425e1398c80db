//! Property tests of the arm's kinematics over the whole workspace of the SCR arm (the demo
//! profile's limits: J1 −180..180°, J2 0..40°, J3 0..90°): the inverse puts the tool back where
//! the forward kinematics had it, inside the limits, and returns the pose it came from (or an
//! equivalent one) when asked from that pose.

use nalgebra::Point3;
use pipescout::hw::arm::{Arm, ArmModel, IkError};
use pipescout::profile::Profile;
use proptest::prelude::*;

fn model() -> ArmModel {
    Arm::at(&Profile::demo(), 0.0).expect("the demo arm").model
}

fn pose() -> impl Strategy<Value = [f64; 3]> {
    let m = model();
    let [(a0, b0), (a1, b1), (a2, b2)] = m.limits_deg;
    (a0..=b0, a1..=b1, a2..=b2).prop_map(|(x, y, z)| [x, y, z])
}

fn dist(a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    (a - b).norm()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn fk_of_ik_is_the_point_over_the_whole_workspace(q in pose(), start in pose()) {
        let m = model();
        let p = m.forward(&q);
        let back = m.inverse(&p, &start).expect("a point the arm reached is reachable");
        prop_assert!(m.within_limits(&back), "{back:?}");
        prop_assert!(dist(&m.forward(&back), &p) < 1e-6, "{q:?} -> {p} -> {back:?}");
    }

    #[test]
    fn ik_of_fk_returns_the_pose_or_an_equivalent(q in pose()) {
        let m = model();
        let p = m.forward(&q);
        let back = m.inverse(&p, &q).expect("reachable");
        // From the pose itself the nearest solution is the pose (to acos's precision at J3 = 0).
        for i in 0..3 {
            prop_assert!((back[i] - q[i]).abs() < 1e-4, "{q:?} -> {back:?}");
        }
        // Every other solution reaches the same point.
        for other in m.inverse_all(&p, &q).expect("reachable") {
            prop_assert!(dist(&m.forward(&other), &p) < 1e-6, "{other:?}");
        }
    }

    #[test]
    fn points_out_of_reach_are_refused_never_answered(
        x in -700.0..700.0f64, y in -700.0..700.0f64, z in -700.0..700.0f64
    ) {
        let m = model();
        let p = Point3::new(x, y, z);
        match m.inverse(&p, &[0.0; 3]) {
            Ok(q) => {
                prop_assert!(m.within_limits(&q));
                prop_assert!(dist(&m.forward(&q), &p) < 1e-6);
            }
            // Out of reach means out of the annulus l2−l3..l2+l3 around J2.
            Err(IkError::Unreachable { distance_mm, min_mm, max_mm, .. }) => {
                prop_assert!(distance_mm < min_mm || distance_mm > max_mm);
                prop_assert!((x.hypot(y).hypot(z - m.l1_mm) - distance_mm).abs() < 1e-9);
            }
            Err(IkError::OutsideLimit { angle_deg, min_deg, max_deg, .. }) => {
                prop_assert!(angle_deg < min_deg || angle_deg > max_deg, "{angle_deg}");
            }
            Err(e) => prop_assert!(false, "{e}"),
        }
    }
}
