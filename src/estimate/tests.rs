//! The estimator on simulated observations: a truth trajectory through a pipe whose joints
//! lie where the test puts them (not at k·L), turned into what perception would report —
//! the range to the nearest visible ring ahead from its (noisy) image radius, the band
//! flags, manhole windows, odometry with scale error and slips. Each test is one thing the
//! model must get right without a rule for it.

use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The world a simulated survey drives through.
struct World {
    joints: Vec<f64>,
    /// Joints the detector never sees (faint, under water).
    hidden: Vec<f64>,
    mouths: Vec<f64>,
    manholes: Vec<f64>,
    /// Rings that are no landmark (laterals), chainage.
    clutter: Vec<f64>,
    /// A manhole classifier's window rises before each chamber (false: no model).
    classifier: bool,
}

struct Sim {
    est: Estimator,
    rng: ChaCha8Rng,
    band: (f64, f64),
    frame: u64,
    in_band: bool,
    manhole_up: bool,
    /// A visual step every frame (vision only), reading this share of the true move while
    /// the wall it reads lies in the chamber ahead (None: no visual step).
    visual_in_chamber: Option<f64>,
    last_x: Option<f64>,
}

const FOCAL_RADIUS: f64 = 230.0 * 0.225;

impl Sim {
    fn new(profile: &Profile, seed: u64) -> Sim {
        let est = Estimator::new(profile);
        let band = (est.band_near_m, est.band_far_m);
        Sim {
            est,
            rng: ChaCha8Rng::seed_from_u64(seed),
            band,
            frame: 0,
            in_band: false,
            manhole_up: false,
            visual_in_chamber: None,
            last_x: None,
        }
    }

    /// One frame with the camera truly at `x`; returns the estimate and the records.
    fn step(&mut self, w: &World, x: f64, odometry: Option<f64>) -> (Estimate, Vec<Record>) {
        // The nearest ring ahead in the band, or beyond it: a clean sensor (the rendered
        // runs of tests/localization_accuracy.rs bring the detector's own faults). Its
        // inside reads as the renders' do (perception::ring::inside, the dev medians): dark
        // (0.1) when a chamber lies behind it (a pipe's downstream mouth), 1.06 for a pipe's
        // upstream mouth (seen from its chamber), 0.64 for a joint or clutter.
        let chamber_behind = |z: f64| w.manholes.iter().any(|m| *m > z && *m - z < 1.0);
        let look = |z: f64| {
            if chamber_behind(z) {
                0.1
            } else if w.mouths.contains(&z) {
                1.06
            } else {
                0.64
            }
        };
        let nearest = w
            .joints
            .iter()
            .filter(|j| !w.hidden.contains(j))
            .chain(&w.mouths)
            .chain(&w.clutter)
            .map(|z| (z - x, look(*z)))
            .filter(|(d, _)| *d >= self.band.0 && *d <= 4.0)
            .min_by(|a, b| a.0.total_cmp(&b.0));
        let ring = nearest.map(|n| n.0);
        // The range from a radius measured to ±1.5 px.
        let ring_m = ring.map(|d| {
            let r = FOCAL_RADIUS / d + self.rng.gen_range(-1.5..1.5);
            round3(FOCAL_RADIUS / r)
        });
        let in_band = ring.is_some_and(|d| d <= self.band.1);
        let edge = in_band && !self.in_band;
        self.in_band = in_band;
        let near_manhole = w.classifier && w.manholes.iter().any(|m| x > m - 1.0 && x < m + 0.6);
        let manhole_edge = near_manhole && !self.manhole_up;
        let manhole_fall = !near_manhole && self.manhole_up;
        self.manhole_up = near_manhole;
        // The visual step reads the wall from 0.2 m before a chamber's entry mouth to its
        // manhole short (the renders': scripts/chamber-steps.py).
        let reads_chamber = w.mouths.iter().any(|m| {
            w.manholes
                .iter()
                .any(|c| c > m && c - m < 1.0 && x > m - 0.2 && x < *c)
        });
        let visual_step_m = match (self.visual_in_chamber, self.last_x) {
            (Some(share), Some(last)) => {
                let read = if reads_chamber { share } else { 1.0 };
                Some((x - last) * read + 0.001 * self.rng.gen_range(-1.0..1.0))
            }
            _ => None,
        };
        self.last_x = Some(x);
        let ob = Observation {
            frame: self.frame,
            t_s: self.frame as f64 * 0.1,
            odometry_m: odometry,
            joint_edge: edge,
            joint_flag: in_band,
            ring_distance_m: ring_m,
            ring_inside: nearest.map(|n| n.1),
            ring_in_band: in_band,
            manhole_edge,
            manhole_fall,
            manhole_flag: near_manhole,
            visual_step_m,
            visual_sd_m: visual_step_m.map(|_| 0.002),
        };
        self.frame += 1;
        self.est.update(&ob)
    }
}

/// The demo pipe (manholes 0, 20, 40; mouths 0.6 m either side; L = 2 m) laid with rocker
/// pipes: the first joint `first[s]` past segment s's upstream mouth.
fn world(first: [f64; 2], l: f64) -> World {
    let mut joints = Vec::new();
    for (s, a) in [0.0, 20.0].iter().enumerate() {
        let mut z = a + 0.6 + first[s];
        while z < a + 20.0 - 0.9 {
            joints.push(z);
            z += l;
        }
    }
    World {
        joints,
        hidden: Vec::new(),
        mouths: vec![0.6, 19.4, 20.6, 39.4],
        manholes: vec![0.0, 20.0, 40.0],
        clutter: Vec::new(),
        classifier: true,
    }
}

struct Outcome {
    errors: Vec<f64>,
    sigmas: Vec<f64>,
    records: Vec<Record>,
}

impl Outcome {
    fn mae(&self) -> f64 {
        self.errors.iter().map(|e| e.abs()).sum::<f64>() / self.errors.len() as f64
    }
    fn joints(&self) -> Vec<(f64, String)> {
        self.records
            .iter()
            .filter_map(|r| match r {
                Record::Joint {
                    chainage_m, how, ..
                } => Some((*chainage_m, how.clone().unwrap_or_default())),
                _ => None,
            })
            .collect()
    }
    fn manholes(&self) -> Vec<String> {
        self.records
            .iter()
            .filter_map(|r| match r {
                Record::Manhole { id, .. } => Some(id.clone()),
                _ => None,
            })
            .collect()
    }
}

/// Drive the truth trajectory `xs` (one chainage per frame) through the world.
fn drive(profile: &Profile, w: &World, xs: &[f64], odometry: Option<&[f64]>) -> Outcome {
    let mut sim = Sim::new(profile, 7);
    let mut out = Outcome {
        errors: Vec::new(),
        sigmas: Vec::new(),
        records: Vec::new(),
    };
    for (k, x) in xs.iter().enumerate() {
        let (e, r) = sim.step(w, *x, odometry.map(|o| o[k]));
        if std::env::var("EST_DEBUG").is_ok() && k % 20 == 0 {
            let (ps, ws) = sim.est.hypotheses();
            let mut hist = std::collections::BTreeMap::new();
            for (q, w) in ps.iter().zip(&ws) {
                *hist.entry(((q.x - x) * 4.0).round() as i64).or_insert(0.0) += w;
            }
            let h: Vec<String> = hist
                .iter()
                .filter(|(_, w)| **w > 0.02)
                .map(|(k, w)| format!("{:+.2}:{:.2}", *k as f64 / 4.0, w))
                .collect();
            let (ph, _) = sim.est.filter.moments(|q| q.h.phase_m);
            let (l, lsd) = sim.est.filter.moments(|q| q.h.spacing_m);
            eprint!("L {l:.3}±{lsd:.3} ");
            let (v, _) = sim.est.filter.moments(|q| q.v);
            eprintln!("x {x:6.2} phase {ph:.2} v {v:.3} {}", h.join(" "));
        }
        out.errors.push(e.chainage_m - x);
        out.sigmas.push(e.sigma_m);
        out.records.extend(r);
    }
    out
}

/// Steady driving at `speed` m/s from 0 to `end`, 10 frames a second.
fn steady(end: f64, speed: f64) -> Vec<f64> {
    let n = (end / (speed * 0.1)) as usize;
    (0..=n).map(|k| k as f64 * speed * 0.1).collect()
}

fn joints_match(counted: &[(f64, String)], truth: &[f64], tol: f64) -> (usize, usize) {
    let tp = truth
        .iter()
        .filter(|t| counted.iter().any(|(c, _)| (c - *t).abs() < tol))
        .count();
    (tp, counted.len())
}

/// Every true joint counted within 0.3 m, and nothing else.
fn every_joint_once(o: &Outcome, w: &World) -> bool {
    let all = w.joints.len();
    joints_match(&o.joints(), &w.joints, 0.3) == (all, all)
}

/// One drive with odometry under filter seeds 1–9: the median MAE, and on how many seeds
/// every joint was counted once and nothing else. One filter seed's count is a draw: the
/// estimator of the twentieth session counted a joint too many (a mouth, a lateral) on five
/// of nine seeds of the rocker case and four of the chamber case, and lost or doubled one
/// on four of the slips case, while passing all three on seed 1 (docs/accuracy.md,
/// twenty-first session);
/// so the model is judged on most seeds, not on one lucky or unlucky one. The outcomes come
/// back in seed order for the case's own checks.
fn over_filter_seeds(w: &World, xs: &[f64], odo: &[f64]) -> (f64, usize, Vec<Outcome>) {
    let outcomes: Vec<Outcome> = (1..=9)
        .map(|seed| {
            let mut p = Profile::demo();
            p.estimator.seed = seed;
            drive(&p, w, xs, Some(odo))
        })
        .collect();
    let mut maes: Vec<f64> = outcomes.iter().map(|o| o.mae()).collect();
    maes.sort_by(f64::total_cmp);
    let once = outcomes.iter().filter(|o| every_joint_once(o, w)).count();
    (maes[maes.len() / 2], once, outcomes)
}

/// Most of nine filter seeds.
const MOST_SEEDS: usize = 5;

#[test]
fn rocker_pipes_the_phase_is_estimated_not_assumed() {
    let w = world([1.35, 0.55], 2.0);
    let xs = steady(39.0, 0.25);
    let odo: Vec<f64> = xs.iter().map(|x| 1.04 * x).collect();
    let (mae, once, o) = over_filter_seeds(&w, &xs, &odo);
    assert!(mae < 0.1, "median MAE {mae:.3} m");
    assert!(once >= MOST_SEEDS, "every joint once on {once} of 9 seeds");
    assert_eq!(o[0].manholes(), vec!["MH2".to_string()]);
}

#[test]
fn vision_only_missed_joints_are_recovered_by_the_joints_after_them() {
    let mut w = world([1.1, 1.7], 2.0);
    // Four joints never seen (the plastic pipe of the issue).
    w.hidden = vec![w.joints[2], w.joints[5], w.joints[11], w.joints[14]];
    let visible = w.joints.len() - w.hidden.len();
    let xs = steady(39.0, 0.2);
    // Without odometry or a visual step, one filter seed's MAE is a draw from a wide
    // spread (0.15–0.49 m over twelve seeds, twelfth session): judge the model by the
    // median over nine seeds, not by one lucky or unlucky seed.
    let (mut maes, mut worsts, mut counted) = (Vec::new(), Vec::new(), Vec::new());
    for seed in 1..=9 {
        let mut p = Profile::demo();
        p.estimator.seed = seed;
        let o = drive(&p, &w, &xs, None);
        maes.push(o.mae());
        worsts.push(o.errors.iter().map(|e| e.abs()).fold(0.0, f64::max));
        // Joints counted where they lie, the unseen ones inferred included.
        counted.push(joints_match(&o.joints(), &w.joints, 0.5).0 as f64);
        assert!(o.manholes().contains(&"MH2".to_string()), "seed {seed}");
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let mae = median(&mut maes);
    assert!(mae < 0.3, "median MAE {mae:.3} m: {maes:.3?}");
    let worst = median(&mut worsts);
    assert!(worst < 2.0, "median worst error {worst:.2} m: {worsts:.2?}");
    let tp = median(&mut counted);
    assert!(
        tp >= visible as f64,
        "{tp} of {visible} visible joints: {counted:?}"
    );
}

#[test]
fn chamber_mouths_and_laterals_are_not_counted_as_joints() {
    let mut w = world([0.9, 1.2], 2.0);
    w.clutter = vec![5.5, 26.2];
    let xs = steady(39.0, 0.25);
    let odo: Vec<f64> = xs.iter().map(|x| 0.97 * x).collect();
    let (_, once, o) = over_filter_seeds(&w, &xs, &odo);
    assert!(once >= MOST_SEEDS, "every joint once on {once} of 9 seeds");
    let rejected = o[0]
        .records
        .iter()
        .filter(|r| matches!(r, Record::JointRejected { .. }))
        .count();
    assert!(rejected >= 3, "mouths and laterals rejected: {rejected}");
}

#[test]
fn slips_and_a_reversal_do_not_lose_the_count() {
    let w = world([1.6, 0.4], 2.0);
    // Forward to 12 m, back 0.3 m, on to 39 m; the wheels slip 0.5 m near 8 m.
    let mut xs = steady(12.0, 0.25);
    xs.extend((1..=12).map(|k| 12.0 - k as f64 * 0.025));
    let back = *xs.last().unwrap();
    xs.extend(steady(39.0 - back, 0.25).iter().skip(1).map(|x| back + x));
    let odo: Vec<f64> = xs
        .iter()
        .map(|x| x * 1.02 + if *x > 8.0 { 0.5 } else { 0.0 })
        .collect();
    let (mae, once, _) = over_filter_seeds(&w, &xs, &odo);
    assert!(mae < 0.15, "median MAE {mae:.3} m");
    assert!(once >= MOST_SEEDS, "every joint once on {once} of 9 seeds");
}

#[test]
fn a_stopped_robot_with_a_flickering_ring_counts_one_joint() {
    let p = Profile::demo();
    let w = world([1.5, 1.5], 2.0);
    // Stop for 20 s with the first joint (2.1 m) at the band's edge.
    let stop_at = 2.1 - 0.95;
    let mut xs = steady(stop_at, 0.25);
    for k in 0..200 {
        xs.push(stop_at + if k % 7 < 3 { 0.012 } else { 0.0 });
    }
    let end = *xs.last().unwrap();
    xs.extend(steady(8.0, 0.25).iter().map(|x| end + x));
    let o = drive(&p, &w, &xs, None);
    let j = o.joints();
    let near_first = j.iter().filter(|(z, _)| (z - 2.1).abs() < 0.5).count();
    assert_eq!(near_first, 1, "{j:?}");
}

#[test]
fn the_joint_spacing_is_learned_when_the_profile_lacks_it() {
    let mut p = Profile::demo();
    p.pipe.joint_spacing_m = None;
    let w = world([1.2, 0.7], 2.4);
    // Both segments: with the downstream rocker its own unknown, the first segment's
    // joints leave L at about ±1.2 % (docs/accuracy.md, eleventh session); the spacing
    // carries into the second, whose joints settle it.
    let xs = steady(39.0, 0.25);
    let odo: Vec<f64> = xs.iter().map(|x| 1.01 * x).collect();
    let o = drive(&p, &w, &xs, Some(&odo));
    let learned: Vec<f64> = o
        .records
        .iter()
        .filter_map(|r| match r {
            Record::JointSpacing {
                joint_spacing_m, ..
            } => Some(*joint_spacing_m),
            _ => None,
        })
        .collect();
    // One record per segment at most, each when L is known to 1 %.
    assert!((1..=2).contains(&learned.len()), "{learned:?}");
    assert!(learned.iter().all(|l| (l - 2.4).abs() < 0.1), "{learned:?}");
}

#[test]
fn the_same_observations_give_the_same_log() {
    let p = Profile::demo();
    let w = world([1.0, 1.0], 2.0);
    let xs = steady(10.0, 0.25);
    let a = drive(&p, &w, &xs, None);
    let b = drive(&p, &w, &xs, None);
    assert_eq!(a.records, b.records);
    assert_eq!(a.errors, b.errors);
}

#[test]
fn sigma_is_calibrated_on_a_vision_only_survey() {
    let p = Profile::demo();
    let w = world([0.8, 1.9], 2.0);
    let xs = steady(39.0, 0.2);
    let o = drive(&p, &w, &xs, None);
    let within = o
        .errors
        .iter()
        .zip(&o.sigmas)
        .filter(|(e, s)| e.abs() <= s.max(0.01))
        .count() as f64
        / o.errors.len() as f64;
    assert!(
        (0.45..=0.95).contains(&within),
        "{:.0} % within 1σ",
        within * 100.0
    );
}

#[test]
fn smoothing_uses_what_was_seen_after() {
    let p = Profile::demo();
    let mut w = world([1.1, 1.7], 2.0);
    w.hidden = vec![w.joints[2], w.joints[5], w.joints[11], w.joints[14]];
    let xs = steady(39.0, 0.2);
    let mut sim = Sim::new(&p, 7);
    sim.est.keep_history();
    let mut live = Vec::new();
    for x in &xs {
        live.push(sim.step(&w, *x, None).0.chainage_m - x);
    }
    let smoothed = smooth::smooth(&sim.est.take_history());
    let mae_live = live.iter().map(|e| e.abs()).sum::<f64>() / live.len() as f64;
    let mae_smooth = smoothed
        .iter()
        .zip(&xs)
        .map(|(s, x)| (s.chainage_m - x).abs())
        .sum::<f64>()
        / xs.len() as f64;
    assert!(
        mae_smooth < mae_live,
        "smoothed {mae_smooth:.3} vs live {mae_live:.3}"
    );
}

#[test]
fn a_survey_ending_in_the_last_chamber_logs_its_manhole_and_one_ending_midway_does_not() {
    // Vision only, no manhole classifier: the last manhole can only be "passed". The run
    // ends just past the last chamber's near mouth (39.4 m), where the cloud straddles it.
    let p = Profile::demo();
    let w = world([1.1, 1.7], 2.0);
    for (end, expect) in [(39.8, 1), (30.0, 0)] {
        let mut sim = Sim::new(&p, 7);
        let mut records = Vec::new();
        for x in steady(end, 0.2) {
            records.extend(sim.step(&w, x, None).1);
        }
        let last = sim.est.filter.map.manhole_ids.last().cloned();
        let logged_live = records
            .iter()
            .any(|r| matches!(r, Record::Manhole { id, .. } if Some(id) == last.as_ref()));
        let at_end = sim.est.finish(sim.frame, 0.0);
        let logged_at_end = at_end
            .iter()
            .filter(|r| matches!(r, Record::Manhole { id, .. } if Some(id) == last.as_ref()))
            .count();
        assert_eq!(
            usize::from(logged_live) + logged_at_end,
            expect,
            "run ending at {end} m: live {logged_live}, at the end {at_end:?}"
        );
    }
}

#[test]
fn a_measured_lead_keeps_a_false_rise_well_before_a_chamber_from_recognising_it() {
    // Odometry (exact), the demo pipe; the simulated classifier's window rises 1.0 m
    // before the chambers it sees. A false alarm: it sees a "chamber" at 17.5 m, so it
    // rises at 16.5 m, 3.5 m before MH2 (20 m). Unmeasured (a rise anywhere from
    // `lead_max_m` = 3.5 m before), that rise recognises MH2 there; with the lead measured
    // (1.0 ± 0.25 m, as `tune` does) it does not, and the true rise still does.
    let recognised = |lead_sd_m: Option<f64>, chamber_seen_at: f64| {
        let mut w = world([1.1, 1.7], 2.0);
        w.manholes = vec![chamber_seen_at];
        let xs = steady(19.8, 0.2);
        let mut p = Profile::demo();
        p.detection.manhole.lead_m = 1.0;
        p.detection.manhole.lead_sd_m = lead_sd_m;
        let o = drive(&p, &w, &xs, Some(&xs));
        o.records
            .iter()
            .filter_map(|r| match r {
                Record::Manhole {
                    id,
                    chainage_m,
                    how,
                    ..
                } if how.as_deref() == Some("recognised") => Some((id.clone(), *chainage_m)),
                _ => None,
            })
            .collect::<Vec<_>>()
    };
    let false_unmeasured = recognised(None, 17.5);
    assert!(
        false_unmeasured
            .iter()
            .any(|(id, x)| id == "MH2" && *x < 17.5),
        "{false_unmeasured:?}"
    );
    let false_measured = recognised(Some(0.25), 17.5);
    assert!(false_measured.is_empty(), "{false_measured:?}");
    let true_measured = recognised(Some(0.25), 20.0);
    assert!(
        true_measured
            .iter()
            .any(|(id, x)| id == "MH2" && (x - 19.0).abs() < 0.3),
        "{true_measured:?}"
    );
}

#[test]
fn a_lost_estimate_is_re_placed_at_the_dark_mouth_of_the_chamber_ahead() {
    // No manhole classifier. The odometer stops counting for 2.5 m from 14 m (a loose
    // encoder), where no joint is seen until the chamber: the cloud reaches MH2 2.5 m
    // behind the camera, where no landmark it expects explains the chamber's mouth (less
    // than L behind, the segment's last joint, a rocker's length short of the mouth, would
    // explain it, dark look and all), and the next segment's joints could not take that
    // back (their phase is unknown). MH2's downstream mouth (19.4 m), dark with the
    // chamber behind it, is where the map says.
    let mut w = world([1.1, 1.7], 2.0);
    w.classifier = false;
    w.hidden = w
        .joints
        .iter()
        .copied()
        .filter(|j| *j > 12.0 && *j < 19.4)
        .collect();
    let xs = steady(30.0, 0.2);
    let odo: Vec<f64> = xs.iter().map(|x| x - (x - 14.0).clamp(0.0, 2.5)).collect();
    let past_mh2 = |relocate: bool| -> (Vec<f64>, usize) {
        let mut maes = Vec::new();
        let mut relocated_on = 0;
        for seed in 1..=5 {
            let mut p = Profile::demo();
            p.estimator.seed = seed;
            p.estimator.relocate_at_mouths = relocate;
            let o = drive(&p, &w, &xs, Some(&odo));
            let back = o.records.iter().any(|r| {
                matches!(r, Record::Relocated { manhole, correction_m, .. }
                    if manhole == "MH2" && *correction_m > 0.3)
            });
            relocated_on += usize::from(back);
            let after: Vec<f64> = xs
                .iter()
                .zip(&o.errors)
                .filter(|(x, _)| **x > 22.0)
                .map(|(_, e)| e.abs())
                .collect();
            maes.push(after.iter().sum::<f64>() / after.len() as f64);
        }
        maes.sort_by(f64::total_cmp);
        (maes, relocated_on)
    };
    let (with, relocated_on) = past_mh2(true);
    let (without, _) = past_mh2(false);
    eprintln!("past MH2: with {with:.3?} ({relocated_on} re-placed), without {without:.3?}");
    assert!(
        relocated_on >= 3,
        "re-placed back on {relocated_on} of 5 seeds"
    );
    assert!(
        with[2] < 0.3,
        "median MAE past MH2 {:.3} m: {with:.3?}",
        with[2]
    );
    assert!(without[2] > 0.6, "the case needs the mouth: {without:.3?}");
}

#[test]
fn a_visual_step_that_reads_the_chamber_short_does_not_leave_the_estimate_behind() {
    // Vision only, no classifier, a visual step every frame that reads half the move from
    // 0.2 m before MH2's entry mouth (19.4 m) to the manhole, as the step does when the
    // wall it reads is the chamber's (the renders': 0.2–0.8). The survey ends in that
    // chamber, 0.5 m past the mouth: taken at its word the step puts the estimate 0.3 m
    // short there (0.29–0.37 on these five filter seeds), the last manhole then logged
    // only at the run's end.
    let w = world([1.1, 1.7], 2.0);
    let w = World {
        classifier: false,
        ..w
    };
    let mut ends = Vec::new();
    let mut logged = 0;
    for seed in 1..=5 {
        let mut p = Profile::demo();
        p.estimator.seed = seed;
        let mut sim = Sim::new(&p, 7);
        sim.visual_in_chamber = Some(0.5);
        let mut records = Vec::new();
        let mut last = (0.0, 0.0);
        for x in steady(19.9, 0.2) {
            let (e, r) = sim.step(&w, x, None);
            records.extend(r);
            last = (x, e.chainage_m);
        }
        records.extend(sim.est.finish(sim.frame, 0.0));
        logged += usize::from(
            records
                .iter()
                .any(|r| matches!(r, Record::Manhole { id, .. } if id == "MH2")),
        );
        ends.push(last.1 - last.0);
    }
    ends.sort_by(f64::total_cmp);
    eprintln!("error at the end: {ends:.3?}, MH2 logged on {logged} of 5");
    assert!(
        ends[2].abs() < 0.15,
        "median error at the end {:.3} m: {ends:.3?}",
        ends[2]
    );
    assert!(logged >= 4, "MH2 logged on {logged} of 5 seeds");
}

#[test]
fn back_offs_in_the_motion_carry_the_estimate_through_a_silent_wall() {
    // The motion model alone (no rings). The crew drives 4 s at 0.25 m/s, stands 1.5 s,
    // backs 1.5 s at 0.12 m/s, stands 1.5 s, over and over (8.5 s a round, 0.82 m); the
    // visual step reads every frame for six rounds and 2 s of driving, then falls silent
    // (a faint wall) for four rounds, in which the robot truly moves 3.28 m. The profile's
    // rates are this crew's (the learning of rates is `motion::tests`'), so what is
    // checked is that the silent rounds are predicted with the back-offs in them: with
    // every back-off read as a stand (as the two-regime model read them) the cloud moved
    // 4.13 m, 0.85 m too far (docs/accuracy.md, twenty-fourth session).
    let round = [(40, 0.25), (15, 0.0), (15, -0.12), (15, 0.0)];
    let speeds: Vec<f64> = round
        .iter()
        .flat_map(|(frames, v)| std::iter::repeat_n(*v, *frames))
        .collect();
    let (seen, silent) = (6 * speeds.len() + 20, 4 * speeds.len());
    let mut moved = Vec::new();
    for seed in 1..=5 {
        let mut p = Profile::demo();
        p.estimator.seed = seed;
        p.estimator.stop_rate = 0.25;
        p.estimator.restart_rate = 1.0 / 3.0;
        p.estimator.reverse_rate = 1.0 / 3.0;
        let mut f = Estimator::new(&p).filter;
        f.start_at(0.0, 0.01);
        for k in 0..seen {
            let v = speeds[k % speeds.len()];
            f.predict(0.1, None, Some((v * 0.1, 0.002)));
        }
        let before = f.moments(|q| q.x).0;
        for _ in 0..silent {
            f.predict(0.1, None, None);
        }
        moved.push(f.moments(|q| q.x).0 - before);
    }
    moved.sort_by(f64::total_cmp);
    eprintln!("moved over four silent rounds: {moved:.3?} (truly 3.28 m)");
    assert!(
        (moved[2] - 3.28).abs() < 0.5,
        "median {:.3} m: {moved:.3?}",
        moved[2]
    );
}
