//! How far a measured defect reaches into the bore: the distance of its triangulated points
//! from the pipe's axis against the pipe's radius, as a percentage of the diameter (what
//! EN 13508-2 and PACP record for roots, deposits and intruding connections). The axis is
//! given in the camera's frame; where the camera sits in the pipe is the caller's knowledge
//! (the robot's mount), never guessed here.

use nalgebra::Vector3;

/// The pipe's axis as the camera sees it: a point on it and its direction, camera frame
/// (x right, y down, z forward), metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PipeAxis {
    pub point_m: Vector3<f64>,
    pub direction: Vector3<f64>,
}

impl PipeAxis {
    /// A camera looking straight down the pipe, `right_m` right of and `below_m` below the
    /// axis (a robot's camera usually sits a little under it).
    pub fn camera_parallel(right_m: f64, below_m: f64) -> PipeAxis {
        PipeAxis {
            point_m: Vector3::new(-right_m, -below_m, 0.0),
            direction: Vector3::new(0.0, 0.0, 1.0),
        }
    }

    /// Distance of a point from the axis, metres.
    pub fn distance_m(&self, p: &Vector3<f64>) -> f64 {
        let d = self.direction.normalize();
        let v = p - self.point_m;
        (v - d * v.dot(&d)).norm()
    }
}

/// The pipe ruler: how far the line of sight `dir` (camera frame) runs from the camera
/// before it meets the wall of a pipe of `radius_m` about `axis`, metres. A point on the
/// wall at image radius r from the pipe's centre lies at d = f·R/r; this is the same for
/// any bearing and any camera offset. None when the camera is outside the pipe or the ray
/// runs along the axis. A defect that reaches into the bore is nearer than this, never
/// farther: a two-view range well beyond it is a wrong measurement.
pub fn wall_range_m(axis: &PipeAxis, dir: &Vector3<f64>, radius_m: f64) -> Option<f64> {
    let a = axis.direction.try_normalize(1e-12)?;
    let u = dir.try_normalize(1e-12)?;
    let across = |v: Vector3<f64>| v - a * v.dot(&a);
    let (v, w) = (across(u), across(-axis.point_m));
    let (qa, qb, qc) = (v.dot(&v), 2.0 * v.dot(&w), w.dot(&w) - radius_m * radius_m);
    if qa < 1e-12 || qc > 0.0 {
        return None;
    }
    let t = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
    (t.is_finite() && t > 0.0).then_some(t)
}

/// How far into the bore, and how the figure was made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrusion {
    /// (R − distance of the defect's surface from the axis) / D × 100, at least 0: a defect
    /// on the wall intrudes 0 %.
    pub percent_of_diameter: f64,
    /// The defect surface's distance from the axis used (the median of its points), metres.
    pub surface_from_axis_m: f64,
}

/// The intrusion of a defect whose points are `points_m` in a pipe of `diameter_m`. None
/// when there are no points or the diameter is not positive.
pub fn intrusion(points_m: &[Vector3<f64>], axis: &PipeAxis, diameter_m: f64) -> Option<Intrusion> {
    if points_m.is_empty() || diameter_m.is_nan() || diameter_m <= 0.0 {
        return None;
    }
    let mut d: Vec<f64> = points_m.iter().map(|p| axis.distance_m(p)).collect();
    d.sort_by(f64::total_cmp);
    // The median: single mismatched points triangulate anywhere, the surface does not.
    let surface = d[d.len() / 2];
    let r = diameter_m / 2.0;
    Some(Intrusion {
        percent_of_diameter: ((r - surface) / diameter_m * 100.0).max(0.0),
        surface_from_axis_m: surface,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_on_the_wall_intrudes_nothing_and_one_on_the_axis_half_the_diameter() {
        let axis = PipeAxis::camera_parallel(0.0, 0.03);
        // Axis through (0, -0.03) in the camera frame; radius 0.3.
        let wall = [Vector3::new(0.0, 0.27, 2.0)];
        let on_axis = [Vector3::new(0.0, -0.03, 1.0)];
        let a = intrusion(&wall, &axis, 0.6).unwrap();
        assert!(a.percent_of_diameter.abs() < 1e-9, "{a:?}");
        let b = intrusion(&on_axis, &axis, 0.6).unwrap();
        assert!((b.percent_of_diameter - 50.0).abs() < 1e-9, "{b:?}");
        // A deposit whose top lies 0.12 m above the invert: 20 % of a 0.6 m bore.
        let deposit = [Vector3::new(0.05, 0.15, 1.5); 3];
        let c = intrusion(&deposit, &axis, 0.6).unwrap();
        let expect = (0.3 - (0.05f64.hypot(0.18))) / 0.6 * 100.0;
        assert!((c.percent_of_diameter - expect).abs() < 1e-9, "{c:?}");
        assert!(intrusion(&[], &axis, 0.6).is_none());
        // The ruler: from 0.03 m below the axis, straight down, the wall is 0.27 m away;
        // a ray 45° up and forward meets it where 0.33 = t·sin 45°.
        let down = wall_range_m(&axis, &Vector3::new(0.0, 1.0, 0.0), 0.3).unwrap();
        assert!((down - 0.27).abs() < 1e-9, "{down}");
        let up = wall_range_m(&axis, &Vector3::new(0.0, -1.0, 1.0), 0.3).unwrap();
        assert!((up - 0.33 * 2f64.sqrt()).abs() < 1e-9, "{up}");
        assert!(wall_range_m(&axis, &Vector3::new(0.0, 0.0, 1.0), 0.3).is_none());
        assert!(intrusion(&wall, &axis, 0.0).is_none());
    }
}
