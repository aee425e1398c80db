use super::*;

/// A robot driving at 0.3 m/s through the demo pipe (L = 2 m, manholes at 0, 20, 40), with
/// the joint flag raised when a joint enters the band, as perception would.
struct Drive {
    est: Estimator,
    band_far: f64,
    frame: u64,
}

impl Drive {
    fn new(profile: &Profile) -> Drive {
        let est = Estimator::new(profile);
        let band_far = est.band_far_m;
        Drive {
            est,
            band_far,
            frame: 0,
        }
    }

    fn step(
        &mut self,
        x_true: f64,
        odo: Option<f64>,
        joint_edge: bool,
        manhole_edge: bool,
    ) -> (Estimate, Vec<Record>) {
        let ob = Observation {
            frame: self.frame,
            t_s: self.frame as f64 * 0.1,
            odometry_m: odo,
            joint_edge,
            joint_flag: joint_edge,
            ring_distance_m: joint_edge.then_some(self.band_far),
            ring_in_band: joint_edge,
            manhole_edge,
            manhole_flag: manhole_edge,
        };
        let _ = x_true;
        self.frame += 1;
        self.est.update(&ob)
    }
}

fn joints_in(records: &[Record]) -> Vec<(f64, String)> {
    records
        .iter()
        .filter_map(|r| match r {
            Record::Joint {
                chainage_m, how, ..
            } => Some((*chainage_m, how.clone().unwrap_or_default())),
            _ => None,
        })
        .collect()
}

/// Drive from 0 to `end` at 3 cm a frame; a joint edge fires when a true joint is
/// `band_far` ahead, unless `hide` says it was not seen; odometry reads `scale`·x.
fn drive(
    profile: &Profile,
    end: f64,
    scale: Option<f64>,
    hide: &[f64],
    extra_edges_at: &[f64],
) -> (Vec<(f64, f64)>, Vec<Record>) {
    let mut d = Drive::new(profile);
    let joints: Vec<f64> = (1..)
        .map(|k| k as f64 * 2.0)
        .take_while(|j| *j < end + 3.0)
        .filter(|j| (*j % 20.0).abs() > 1e-9)
        .collect();
    let mut out = Vec::new();
    let mut recs = Vec::new();
    let mut x = 0.0;
    while x < end {
        let edge = joints
            .iter()
            .any(|j| !hide.contains(j) && (j - d.band_far - x).abs() < 0.015)
            || extra_edges_at.iter().any(|e| (e - x).abs() < 0.015);
        let (e, r) = d.step(x, scale.map(|s| s * x), edge, false);
        out.push((x, e.chainage_m));
        recs.extend(r);
        x += 0.03;
    }
    (out, recs)
}

fn demo() -> Profile {
    Profile::demo()
}

#[test]
fn odometry_rescaled_at_joints_tracks_the_true_chainage() {
    // Odometry over-reads by 8 %: joints must pull it back.
    let (track, recs) = drive(&demo(), 38.0, Some(1.08), &[], &[]);
    let worst = track.iter().map(|(t, e)| (t - e).abs()).fold(0.0, f64::max);
    assert!(worst < 0.35, "worst error {worst:.2} m");
    let joints = joints_in(&recs);
    assert_eq!(joints.len(), 18, "{joints:?}");
    assert!(joints.iter().all(|(_, how)| how == "detected"));
}

#[test]
fn joint_too_soon_by_odometry_is_rejected() {
    // A spurious edge 0.4 m after a real one.
    let (_, recs) = drive(&demo(), 9.0, Some(1.0), &[], &[4.0 - 0.96 + 0.4]);
    assert!(recs
        .iter()
        .any(|r| matches!(r, Record::JointRejected { .. })));
    assert_eq!(joints_in(&recs).len(), 4);
}

#[test]
fn plainly_missed_joint_is_inserted_from_odometry() {
    let (track, recs) = drive(&demo(), 12.0, Some(1.0), &[6.0], &[]);
    let joints = joints_in(&recs);
    assert!(
        joints
            .iter()
            .any(|(c, how)| (*c - 6.0).abs() < 1e-6 && how == "inserted"),
        "{joints:?}"
    );
    let worst = track.iter().map(|(t, e)| (t - e).abs()).fold(0.0, f64::max);
    assert!(worst < 0.35, "worst error {worst:.2} m");
}

#[test]
fn snaps_to_manhole_only_when_plausible() {
    let p = demo();
    let lead = p.detection.manhole.lead_m;
    let mut d = Drive::new(&p);
    d.step(0.0, Some(0.0), false, false);
    // At 8 m no manhole is within the tolerance: no snap.
    let (e, r) = d.step(8.0, Some(8.0), false, true);
    assert!(
        r.iter().all(|r| !matches!(r, Record::Manhole { .. })),
        "{r:?}"
    );
    assert!((e.chainage_m - 8.0).abs() < 1e-9);
    // At 18.6 m, MH2 (20 m) is plausible and the estimate lies in the window where its
    // chamber can be recognised: the segment changes, the estimate stands.
    let (e, r) = d.step(18.6, Some(18.6), false, true);
    let m = r.iter().find_map(|r| match r {
        Record::Manhole {
            id, correction_m, ..
        } => Some((id.clone(), *correction_m)),
        _ => None,
    });
    assert_eq!(m, Some(("MH2".to_string(), Some(0.0))));
    assert!((e.chainage_m - 18.6).abs() < 1e-9);
    assert_eq!(e.upstream, "MH2");
    assert_eq!(e.downstream, "MH3");
    // Odometry over-reading puts the camera past MH2 before it is recognised: snapped back
    // to where recognitions come.
    let mut d = Drive::new(&p);
    d.step(0.0, Some(0.0), false, false);
    let (e, r) = d.step(19.0, Some(20.9), false, true);
    assert!(r
        .iter()
        .any(|r| matches!(r, Record::Manhole { id, .. } if id == "MH2")));
    assert!((e.chainage_m - (20.0 - lead)).abs() < 1e-9, "{e:?}");
}

/// Vision only, the survey ends at the last manhole (MH3, 40 m), recognised 2.5 m early:
/// the estimate stays, and a ring seen after it (the chamber's mouth) is not taken for the final
/// segment's first joint (which would put the camera back 18 m).
#[test]
fn the_last_manhole_ends_the_count() {
    let p = demo();
    let mut d = Drive::new(&p);
    let mut x: f64 = 0.0;
    let mut recs = Vec::new();
    let mut worst: f64 = 0.0;
    while x < 40.0 {
        let joint = (1..20).any(|k| k != 10 && (2.0 * k as f64 - d.band_far - x).abs() < 0.015);
        let mouth = [19.45, 20.55, 39.45]
            .iter()
            .any(|m| (m - d.band_far - x).abs() < 0.015);
        let recognised = (x - 19.0).abs() < 0.015 || (x - 37.5).abs() < 0.015;
        let (e, r) = d.step(x, None, joint || mouth, recognised);
        recs.extend(r);
        if x > 37.5 {
            worst = worst.max((e.chainage_m - x).abs());
        }
        x += 0.03;
    }
    assert!(recs
        .iter()
        .any(|r| matches!(r, Record::Manhole { id, .. } if id == "MH3")));
    let got: Vec<f64> = joints_in(&recs).iter().map(|j| j.0).collect();
    assert_eq!(got.last(), Some(&38.0), "{got:?}");
    // The chamber's mouth is the last fix: from it the estimate coasts at the last speed.
    assert!(worst < 0.3, "worst error after MH3 {worst:.2} m");
    assert!(recs
        .iter()
        .any(|r| matches!(r, Record::JointRejected { reason, .. }
        if reason.contains("near side of MH3"))));
}

#[test]
fn learns_the_joint_spacing_from_odometry_when_the_profile_lacks_it() {
    let mut p = demo();
    p.pipe.joint_spacing_m = None;
    let (_, recs) = drive(&p, 12.0, Some(1.0), &[], &[]);
    let learned = recs.iter().find_map(|r| match r {
        Record::JointSpacing {
            joint_spacing_m, ..
        } => Some(*joint_spacing_m),
        _ => None,
    });
    let l = learned.expect("a joint_spacing record");
    assert!((l - 2.0).abs() < 0.1, "learned {l}");
}

#[test]
fn vision_only_follows_the_ring_between_joints() {
    let p = demo();
    let mut d = Drive::new(&p);
    d.step(0.0, None, false, false);
    // Three seconds later (the robot could have come that far), the first joint at 2 m
    // enters the band at 2 - band_far.
    d.frame = 30;
    let x0 = 2.0 - d.band_far;
    let (e, _) = d.step(x0, None, true, false);
    assert!((e.chainage_m - x0).abs() < 0.05);
    // The ring keeps growing: distance shrinks, the estimate moves forward with it.
    let mut last = e.chainage_m;
    for k in 1..10 {
        let x = x0 + k as f64 * 0.05;
        let ob = Observation {
            frame: 30 + k,
            t_s: 3.1 + k as f64 * 0.1,
            odometry_m: None,
            joint_flag: true,
            ring_distance_m: Some(2.0 - x),
            ring_in_band: true,
            ..Observation::default()
        };
        let (e, _) = d.est.update(&ob);
        assert!(e.chainage_m >= last - 1e-9, "moved backwards");
        last = e.chainage_m;
    }
    assert!((last - (x0 + 0.45)).abs() < 0.1, "ended at {last}");
}

/// Vision only through MH2's chamber (20 m), unrecognised: its two pipe mouths (at 20 m ∓
/// the chamber's half-length) are seen as rings like joints. Neither is counted; each is
/// a fix, and the joints after the chamber keep their chainages.
#[test]
fn vision_only_chamber_mouths_are_fixes_not_joints() {
    let p = demo();
    let half = p.estimator.chamber_half_m;
    let bf = Estimator::new(&p).band_far_m;
    let mouths = [20.0 - half - bf, 20.0 + half - bf];
    let (track, recs) = drive(&p, 30.0, None, &[], &mouths);
    let joints = joints_in(&recs);
    let want: Vec<f64> = [2, 4, 6, 8, 10, 12, 14, 16, 18, 22, 24, 26, 28, 30]
        .iter()
        .map(|j| *j as f64)
        .collect();
    let got: Vec<f64> = joints.iter().map(|j| j.0).collect();
    assert_eq!(got, want, "{recs:#?}");
    let mouth_fixes: Vec<&String> = recs
        .iter()
        .filter_map(|r| match r {
            Record::JointRejected { reason, .. } if reason.contains("mouth") => Some(reason),
            _ => None,
        })
        .collect();
    assert_eq!(mouth_fixes.len(), 2, "{mouth_fixes:?}");
    assert!(mouth_fixes[0].contains("near side of MH2"));
    assert!(mouth_fixes[1].contains("far side of MH2"));
    let worst = track
        .iter()
        .filter(|(x, _)| *x > 2.0)
        .map(|(t, e)| (t - e).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1.0, "worst error {worst:.2} m");
}

/// Vision only, MH2 recognised before its chamber: rings while the chamber is in view are
/// its mouths (rejected), and the segment's first joint after it is counted, not mistaken
/// for a mouth still to come.
#[test]
fn vision_only_mouths_seen_while_the_manhole_is_in_view_are_not_expected_again() {
    let p = demo();
    let mut d = Drive::new(&p);
    let half = p.estimator.chamber_half_m;
    let bf = d.band_far;
    let lead = p.detection.manhole.lead_m;
    let mut recs = Vec::new();
    let mut x: f64 = 0.0;
    let mut last = None;
    while x < 25.0 {
        let near = |target: f64| (target - x).abs() < 0.015;
        let joint = (1..13).any(|k| k != 10 && near(2.0 * k as f64 - bf));
        let mouth = near(20.0 - half - bf) || near(20.0 + half - bf);
        let in_view = x > 20.0 - lead - 0.1 && x < 20.0 + half;
        let ob = Observation {
            frame: d.frame,
            t_s: d.frame as f64 * 0.1,
            joint_edge: joint || mouth,
            joint_flag: joint || mouth,
            ring_distance_m: (joint || mouth).then_some(bf),
            ring_in_band: joint || mouth,
            manhole_edge: near(20.0 - lead - 0.1),
            manhole_flag: in_view,
            ..Observation::default()
        };
        d.frame += 1;
        let (e, r) = d.est.update(&ob);
        recs.extend(r);
        last = Some((x, e.chainage_m));
        x += 0.03;
    }
    let got: Vec<f64> = joints_in(&recs).iter().map(|j| j.0).collect();
    assert_eq!(got.last(), Some(&24.0), "{got:?}");
    assert!(got.contains(&22.0), "{got:?}");
    assert!(recs
        .iter()
        .any(|r| matches!(r, Record::Manhole { id, .. } if id == "MH2")));
    let (x, e) = last.unwrap();
    assert!((x - e).abs() < 1.0, "at {x:.2} the estimate is {e:.2}");
}

/// Vision only, starting in MH1's chamber of a small pipe (its downstream mouth first seen
/// beyond the counting band, so a ring is expected before joint 1). The robot pauses in the
/// chamber, and the mouth's ring crosses the band while the chamber is still recognised:
/// that ring was the mouth, so the first ring after the chamber is joint 1, not a mouth.
#[test]
fn vision_only_start_mouth_seen_while_in_the_chamber_is_not_expected_again() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/pipe3-150mm-30m.toml");
    let p = Profile::load(&path).unwrap();
    let l = p.pipe.joint_spacing_m.unwrap();
    let half = p.estimator.chamber_half_m;
    let mut d = Drive::new(&p);
    let bf = d.band_far;
    assert!(
        half > bf && half < 0.5 * l,
        "the set-up needs the mouth beyond the band"
    );
    let mut recs = Vec::new();
    let mut x: f64 = 0.0;
    let mut last = None;
    let mut frame = 0u64;
    while x < 5.0 {
        let near = |target: f64| (target - x).abs() < 0.011;
        // Ring in view: the mouth until the camera is past it, then the next joint.
        let ring_at = if x < half {
            half
        } else {
            (x / l).floor() * l + l
        };
        let edge = near(half - bf) || (1..4).any(|k| near(k as f64 * l - bf));
        let ob = Observation {
            frame,
            t_s: frame as f64 * 0.1,
            joint_edge: edge,
            joint_flag: ring_at - x <= bf,
            ring_distance_m: Some(ring_at - x),
            ring_in_band: ring_at - x <= bf,
            manhole_edge: frame == 0,
            manhole_flag: x < half + 0.1,
            ..Observation::default()
        };
        let (e, r) = d.est.update(&ob);
        recs.extend(r);
        last = Some((x, e.chainage_m));
        frame += 1;
        // A 3 s pause in the chamber, then 2 cm a frame.
        if !(20..50).contains(&frame) {
            x += 0.02;
        }
    }
    let got: Vec<f64> = joints_in(&recs).iter().map(|j| j.0).collect();
    assert_eq!(got, vec![l, 2.0 * l, 3.0 * l], "{recs:?}");
    let (x, e) = last.unwrap();
    assert!((x - e).abs() < 0.5 * l, "at {x:.2} the estimate is {e:.2}");
}

/// With odometry, the last chamber (MH3, 40 m) shows from 5 m away and is recognised 3 m
/// early: the joints at 36 and 38 m, seen while it is in view but far short of its mouth,
/// are still counted where they are, and nothing after them.
#[test]
fn joints_seen_while_a_far_chamber_is_in_view_are_counted() {
    let p = demo();
    let mut d = Drive::new(&p);
    let bf = d.band_far;
    let mut recs = Vec::new();
    let mut x: f64 = 0.0;
    while x < 40.0 {
        let near = |target: f64| (target - x).abs() < 0.015;
        let joint = (1..20).any(|k| k != 10 && near(2.0 * k as f64 - bf));
        let mouth = [19.45, 20.55, 39.45].iter().any(|m| near(m - bf));
        let in_view = (18.6..20.6).contains(&x) || x > 34.9;
        let ob = Observation {
            frame: d.frame,
            t_s: d.frame as f64 * 0.1,
            odometry_m: Some(x),
            joint_edge: joint || mouth,
            joint_flag: joint || mouth,
            ring_distance_m: (joint || mouth).then_some(bf),
            ring_in_band: joint || mouth,
            manhole_edge: near(18.7) || near(37.0),
            manhole_flag: in_view,
        };
        d.frame += 1;
        recs.extend(d.est.update(&ob).1);
        x += 0.03;
    }
    let got = joints_in(&recs);
    let tail: Vec<(f64, &str)> = got
        .iter()
        .rev()
        .take(3)
        .rev()
        .map(|(c, h)| (*c, h.as_str()))
        .collect();
    assert_eq!(
        tail,
        vec![(34.0, "detected"), (36.0, "detected"), (38.0, "detected")],
        "{recs:?}"
    );
    assert!(recs
        .iter()
        .any(|r| matches!(r, Record::Manhole { id, correction_m: Some(c), .. } if id == "MH3" && c.abs() < 0.05)));
}

/// Vision only, 3 cm a frame, stopping where `stops` says (frame ranges); rings are seen
/// as perception sees them: in the band from `band_far` down to `band_near` ahead, and an
/// edge when one enters it (plus the edges in `extra_edges`, frame numbers), and beyond
/// the band only if `far_seen`. Returns the records and the worst error.
fn drive_vision(
    p: &Profile,
    end: f64,
    rings: &[f64],
    stops: &[std::ops::Range<u64>],
    extra_edges: &[u64],
    far_seen: bool,
    in_view: impl Fn(f64) -> bool,
) -> (Vec<Record>, f64) {
    let mut d = Drive::new(p);
    let (bf, bn) = (d.band_far, d.est.band_near_m);
    let (mut x, mut frame, mut worst) = (0.0f64, 0u64, 0.0f64);
    let mut recs = Vec::new();
    let mut last_in_band: Option<f64> = None;
    while x < end {
        let ahead = rings.iter().map(|r| r - x).find(|d| *d >= bn);
        let in_band = ahead.filter(|d| *d <= bf);
        let entered = in_band.is_some_and(|d| last_in_band.is_none_or(|l| d > l + 0.05));
        last_in_band = in_band;
        let ob = Observation {
            frame,
            t_s: frame as f64 * 0.1,
            joint_edge: entered || extra_edges.contains(&frame),
            joint_flag: in_band.is_some(),
            ring_distance_m: ahead.filter(|d| *d < if far_seen { 2.0 * bf } else { bf }),
            ring_in_band: in_band.is_some(),
            manhole_edge: false,
            manhole_flag: in_view(x),
            ..Observation::default()
        };
        let (e, r) = d.est.update(&ob);
        recs.extend(r);
        worst = worst.max((e.chainage_m - x).abs());
        frame += 1;
        if !stops.iter().any(|s| s.contains(&frame)) {
            x += 0.03;
        }
    }
    (recs, worst)
}

/// The robot stops for 5 s with joint 3's ring just inside the band, and the ring's edge is
/// raised a second time (the detector flickered): one joint, not two.
#[test]
fn vision_only_a_ring_raised_twice_while_stopped_is_one_joint() {
    let p = demo();
    let bf = Drive::new(&p).band_far;
    let joints: Vec<f64> = (1..9).map(|k| 2.0 * k as f64).collect();
    // Joint 3 (6 m) enters the band at x = 6 - bf: frame of that, then stop right after.
    let enter = ((6.0 - bf) / 0.03).ceil() as u64;
    let stop = enter + 1..enter + 51;
    let (recs, worst) = drive_vision(&p, 12.0, &joints, &[stop], &[enter + 30], true, |_| false);
    let got: Vec<f64> = joints_in(&recs).iter().map(|j| j.0).collect();
    assert_eq!(got, vec![2.0, 4.0, 6.0, 8.0, 10.0, 12.0], "{recs:?}");
    assert!(recs
        .iter()
        .any(|r| matches!(r, Record::JointRejected { reason, .. }
        if reason.contains("the ring taken last, again"))));
    assert!(worst < 1.0, "worst error {worst:.2} m");
}

/// The robot stops for 20 s just after MH2's near mouth (MH2 at 20 m, not recognised): the
/// estimate may not coast past the far mouth, so the far mouth's ring is taken as the mouth
/// and the joint after it as joint 22 m.
#[test]
fn vision_only_a_stop_in_a_chamber_does_not_carry_the_estimate_past_its_far_mouth() {
    let p = demo();
    let half = p.estimator.chamber_half_m;
    let mut rings: Vec<f64> = (1..14)
        .map(|k| 2.0 * k as f64)
        .filter(|j| *j != 20.0)
        .collect();
    rings.extend([20.0 - half, 20.0 + half]);
    rings.sort_by(f64::total_cmp);
    // Between the near mouth leaving the band and the far one entering it: no ring seen.
    let stop_at = (19.2 / 0.03) as u64;
    // Nothing is seen beyond the band in the chamber: only coasting moves the estimate.
    let stop = stop_at..stop_at + 200;
    let (recs, _) = drive_vision(&p, 25.0, &rings, &[stop], &[], false, |_| false);
    let got: Vec<f64> = joints_in(&recs).iter().map(|j| j.0).collect();
    assert_eq!(got.last(), Some(&24.0), "{got:?}");
    assert!(got.contains(&22.0), "{got:?}");
    assert!(!got.contains(&26.0), "{got:?}");
}
