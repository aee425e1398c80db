//! Estimation: turns per-frame joint and manhole flags, ring distances and odometry into
//! a chainage, as Evans et al. (X = X₀ + N·L) and then better: odometry re-scaled at every
//! joint, joints too soon rejected and plainly missed ones inserted, smooth interpolation
//! between joints (odometry, or the ring's f·R/r when there is none), L learned when the
//! profile lacks it, and snapping to a manhole only when the estimate makes it plausible
//! (and then only an estimate outside the stretch before it where its chamber can be
//! recognised: the joints place the robot better than a recognition can).
//! Vision only, a manhole chamber's two pipe mouths are seen as rings like joints; they are
//! used as fixes at the manhole's chainage ∓ `estimator.chamber_half_m` (this assumes the
//! mouths are visible, as a pipe's end at the benching wall nearly always is; a chamber
//! whose mouths show no ring is crossed on coasting and the manhole snap alone).
//! It never touches a camera, a bus or a file: records come back for the caller to log.

pub mod window;

use crate::profile::Profile;
use crate::surveylog::{Evidence, Record};

/// A ring in the band this much further away than the last edge's ring came is another.
const RING_MOVED_ON: f64 = 1.05;

/// A joint is laid at least this far short of a manhole; one nearer is the chamber itself.
const JOINT_CLEAR_OF_MANHOLE_M: f64 = 0.3;

/// A ring event taken: a joint counted (with any inserted before it), or a chamber's
/// pipe mouth used as a fix.
enum Placed {
    Joint(Vec<Record>),
    Mouth(Record),
}

/// What the estimator is told about one frame.
#[derive(Debug, Clone, Default)]
pub struct Observation {
    pub frame: u64,
    pub t_s: f64,
    pub odometry_m: Option<f64>,
    /// Rising edge of the windowed joint flag R_k.
    pub joint_edge: bool,
    /// R_k itself.
    pub joint_flag: bool,
    /// Distance to the ring in view, from its image radius; `ring_in_band` when it lies in
    /// the counting band (the joint counted at the last edge), else it is the next joint.
    pub ring_distance_m: Option<f64>,
    pub ring_in_band: bool,
    /// Rising edge of the windowed manhole flag, and the flag.
    pub manhole_edge: bool,
    pub manhole_flag: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    pub chainage_m: f64,
    pub evidence: Evidence,
    pub upstream: String,
    pub downstream: String,
    pub from_upstream_m: f64,
    pub joint_count: u64,
    pub joint_spacing_m: Option<f64>,
}

struct Manholes {
    ids: Vec<String>,
    chainage: Vec<f64>,
}

pub struct Estimator {
    profile: Profile,
    mh: Manholes,
    x: f64,
    started: bool,
    seg: usize,
    seg_start_m: f64,
    seg_joints: u32,
    count: u64,
    /// Odometry anchor: chainage and reading at the last fix.
    anchor: Option<(f64, f64)>,
    scale: f64,
    /// Odometry reading and chainage of the camera at the last joint event.
    last_joint_odo: Option<f64>,
    last_joint_cam: Option<(f64, f64)>,
    speed_m_s: Option<f64>,
    last_t: f64,
    learned_l: Option<f64>,
    odo_intervals: Vec<f64>,
    last_manhole: Option<usize>,
    /// Ring events still to be taken for the chamber's mouth, not a joint (vision only: a
    /// survey that starts in a chamber sees the pipe's mouth as a ring before joint 1).
    mouth_rings: u32,
    /// Vision only: the chamber being crossed (manhole index) and whether its near-side
    /// mouth was seen; until the segment's first joint, a ring may be one of its mouths.
    chamber: Option<(usize, bool)>,
    /// Vision only: the ring of the last joint edge, as the nearest it has been seen in the
    /// band and whether it has been seen again since its edge, until a ring further away
    /// shows in the band (`None`): a stopped robot's ring flickering at the band's edge
    /// raises edges that are not new joints.
    last_ring: Option<(f64, bool)>,
    /// Distance ahead at which a ring enters the counting band (f·R / r_lo).
    band_far_m: f64,
    band_near_m: f64,
}

impl Estimator {
    pub fn new(profile: &Profile) -> Estimator {
        let x0 = profile.start_chainage_m();
        let mh = Manholes {
            ids: profile.manholes.iter().map(|m| m.id.clone()).collect(),
            chainage: profile.manholes.iter().map(|m| m.chainage_m).collect(),
        };
        let seg = mh.chainage.windows(2).position(|w| x0 < w[1]).unwrap_or(0);
        let half_h = profile.camera.height as f64 / 2.0;
        let r = profile.pipe.diameter_mm / 2000.0;
        let band = profile.detection.ring.band_frac;
        Estimator {
            profile: profile.clone(),
            x: x0,
            started: false,
            seg,
            seg_start_m: mh.chainage.get(seg).copied().unwrap_or(x0),
            mh,
            seg_joints: 0,
            count: 0,
            anchor: None,
            scale: 1.0,
            last_joint_odo: None,
            last_joint_cam: None,
            speed_m_s: None,
            last_t: 0.0,
            learned_l: None,
            odo_intervals: Vec::new(),
            last_manhole: None,
            mouth_rings: 0,
            chamber: None,
            last_ring: None,
            band_far_m: profile.camera.fy * r / (band[0] * half_h),
            band_near_m: profile.camera.fy * r / (band[1] * half_h),
        }
    }

    fn spacing(&self) -> Option<f64> {
        self.profile
            .joint_spacing_at(self.seg_start_m + 0.01)
            .or(self.learned_l)
    }

    fn downstream_m(&self) -> f64 {
        self.mh
            .chainage
            .get(self.seg + 1)
            .copied()
            .unwrap_or(f64::INFINITY)
    }

    fn odo_position(&self, odo: Option<f64>) -> Option<f64> {
        let (x_a, o_a) = self.anchor?;
        Some(x_a + self.scale * (odo? - o_a))
    }

    pub fn update(&mut self, ob: &Observation) -> (Estimate, Vec<Record>) {
        let mut records = Vec::new();
        let mut evidence = Evidence::Hold;
        let dt = (ob.t_s - self.last_t).max(0.0);
        self.last_t = ob.t_s;
        if !self.started {
            self.started = true;
            evidence = Evidence::Origin;
            self.last_joint_cam = Some((ob.t_s, self.x));
            let start_mh = self
                .mh
                .chainage
                .iter()
                .position(|c| (c - self.x).abs() < 0.5);
            if let Some(i) = start_mh {
                // The robot is put in at this manhole: it is known, not recognised.
                self.last_manhole = Some(i);
            }
            records.push(Record::Origin {
                frame: ob.frame,
                t_s: ob.t_s,
                chainage_m: round3(self.x),
                manhole: start_mh.map(|i| self.mh.ids[i].clone()),
            });
            if let Some(o) = ob.odometry_m {
                self.anchor = Some((self.x, o));
                self.last_joint_odo = Some(o);
            }
        } else if self.anchor.is_none() {
            if let Some(o) = ob.odometry_m {
                self.anchor = Some((self.x, o));
            }
        }
        let l = self.spacing();
        let odo_x = self.odo_position(ob.odometry_m);
        // In the first second, a ring seen less than L/2 ahead cannot be joint 1 (which lies
        // L from the manhole): it is the mouth of the pipe at the start chamber. Only a mouth
        // still beyond the counting band will cross it and raise a joint edge; one already
        // nearer never will, and the first edge is then joint 1.
        if ob.odometry_m.is_none() && ob.t_s < 1.0 && self.count == 0 && !ob.ring_in_band {
            if let (Some(d), Some(l)) = (ob.ring_distance_m, l) {
                if self.x + d < self.seg_start_m + 0.5 * l && d > self.band_far_m {
                    self.mouth_rings = 1;
                }
            }
        }

        // Manholes first: a recognised chamber resets the segment and its joint count. Its
        // plausibility is judged at where odometry says the robot is now.
        if ob.manhole_edge {
            if let Some(x) = odo_x {
                self.x = x;
            }
            if let Some(rec) = self.try_snap(ob) {
                records.push(rec);
                evidence = Evidence::Manhole;
            }
        }

        // Vision only, a new ring enters the band further away than the last one was last
        // seen; an edge with no such ring since the last is that ring again.
        let same_ring = match (ob.odometry_m, self.last_ring, ob.ring_distance_m) {
            (None, Some((n, true)), Some(d)) => (d <= RING_MOVED_ON * n).then_some((d, n)),
            _ => None,
        };
        let mut joint_placed = false;
        if let (true, Some((d, n))) = (ob.joint_edge, same_ring) {
            records.push(Record::JointRejected {
                frame: ob.frame,
                t_s: ob.t_s,
                reason: format!(
                    "the ring taken last, again: {d:.2} m ahead, no further than it came after it was taken ({n:.2} m)"
                ),
            });
        } else if ob.joint_edge && evidence != Evidence::Manhole {
            let crossing = self
                .chamber
                .is_some_and(|(mh, _)| mh == self.seg && self.seg_joints == 0);
            if ob.manhole_flag && (crossing || self.ring_at_a_mouth(ob, l, odo_x)) {
                // A ring while the chamber is in view is one of its mouths: near, then far.
                self.chamber = match self.chamber {
                    Some((mh, false)) if mh == self.seg => Some((mh, true)),
                    Some((mh, true)) if mh == self.seg => None,
                    other => other,
                };
                // At the start chamber, that mouth is the ring the start token stands for:
                // the first ring after the chamber leaves view may be joint 1.
                if self.count == 0 && self.seg_joints == 0 {
                    self.mouth_rings = 0;
                }
                records.push(Record::JointRejected {
                    frame: ob.frame,
                    t_s: ob.t_s,
                    reason: "inside a manhole chamber".into(),
                });
            } else {
                match self.place_joint(ob, l, odo_x) {
                    Ok(Placed::Joint(rec)) => {
                        records.extend(rec);
                        evidence = Evidence::Joint;
                        joint_placed = true;
                    }
                    Ok(Placed::Mouth(rec)) => {
                        records.push(rec);
                        evidence = Evidence::ChamberMouth;
                        joint_placed = true;
                    }
                    Err(reason) => records.push(Record::JointRejected {
                        frame: ob.frame,
                        t_s: ob.t_s,
                        reason,
                    }),
                }
            }
        }

        if !joint_placed && evidence != Evidence::Manhole {
            // A joint plainly passed by odometry but never seen: count it.
            if let (Some(l), Some(o), Some(lo)) = (l, ob.odometry_m, self.last_joint_odo) {
                let travelled = self.scale * (o - lo);
                let next_j = self.seg_start_m + (self.seg_joints + 1) as f64 * l;
                if travelled > self.profile.estimator.missed_joint_frac * l
                    && !ob.joint_flag
                    && next_j < self.downstream_m() - JOINT_CLEAR_OF_MANHOLE_M
                {
                    self.seg_joints += 1;
                    self.count += 1;
                    self.last_joint_odo = Some(lo + l / self.scale);
                    if let Some((t0, x0)) = self.last_joint_cam {
                        self.last_joint_cam = Some((t0, x0 + l));
                    }
                    records.push(Record::Joint {
                        frame: ob.frame,
                        t_s: ob.t_s,
                        chainage_m: round3(next_j),
                        count: self.count,
                        how: Some("inserted".into()),
                    });
                }
            }
            match odo_x {
                Some(x) => {
                    self.x = x;
                    if evidence == Evidence::Hold {
                        evidence = Evidence::Odometry;
                    }
                }
                None => {
                    if let Some(x) = self.vision_between_joints(ob, l, dt) {
                        self.x = x.0;
                        if evidence == Evidence::Hold {
                            evidence = x.1;
                        }
                    }
                }
            }
        }
        match (ob.ring_in_band, ob.ring_distance_m) {
            (true, Some(d)) if ob.joint_edge && same_ring.is_none() => {
                self.last_ring = Some((d, false));
            }
            (true, Some(d)) => {
                self.last_ring = self
                    .last_ring
                    .filter(|(n, _)| d <= RING_MOVED_ON * n)
                    .map(|(n, _)| (n.min(d), true));
            }
            _ => {}
        }
        let up = self.mh.ids.get(self.seg).cloned().unwrap_or_default();
        let down = self
            .mh
            .ids
            .get(self.seg + 1)
            .cloned()
            .unwrap_or_else(|| up.clone());
        let est = Estimate {
            chainage_m: self.x,
            evidence,
            from_upstream_m: self.x - self.mh.chainage.get(self.seg).copied().unwrap_or(0.0),
            upstream: up,
            downstream: down,
            joint_count: self.count,
            joint_spacing_m: l,
        };
        (est, records)
    }

    /// Is the ring in view near one of a chamber's pipe mouths (within L/2 of a manhole's
    /// chainage ∓ `estimator.chamber_half_m`)? A chamber may be recognised metres before it,
    /// and a ring seen then, well short of its mouth, is a joint.
    fn ring_at_a_mouth(&self, ob: &Observation, l: Option<f64>, odo_x: Option<f64>) -> bool {
        let Some(l) = l else { return true };
        let half = self.profile.estimator.chamber_half_m;
        let seen = odo_x.unwrap_or(self.x) + ob.ring_distance_m.unwrap_or(self.band_far_m);
        self.mh
            .chainage
            .iter()
            .any(|c| (seen - (c - half)).abs().min((seen - (c + half)).abs()) <= 0.5 * l)
    }

    /// The joint after `k` more joints from the current count, rolling over into the next
    /// segment past a manhole: (segment, joints counted in it, chainage).
    fn joint_ahead(&self, k: u32, l: f64) -> Option<(usize, u32, f64)> {
        let (mut seg, mut n) = (self.seg, self.seg_joints);
        let mut start = self.seg_start_m;
        let mut j = start;
        for _ in 0..k {
            j = start + (n + 1) as f64 * l;
            n += 1;
            let down = self
                .mh
                .chainage
                .get(seg + 1)
                .copied()
                .unwrap_or(f64::INFINITY);
            if j > down - JOINT_CLEAR_OF_MANHOLE_M {
                // Past the segment's last joint: through the chamber into the next segment.
                if seg + 2 >= self.mh.chainage.len() {
                    return None;
                }
                seg += 1;
                start = self.mh.chainage[seg];
                n = 1;
                j = start + l;
            }
        }
        Some((seg, n, j))
    }

    fn place_joint(
        &mut self,
        ob: &Observation,
        l: Option<f64>,
        odo_x: Option<f64>,
    ) -> Result<Placed, String> {
        let mut out = Vec::new();
        let delta = ob
            .ring_distance_m
            .unwrap_or(self.band_far_m)
            .clamp(self.band_near_m * 0.5, self.band_far_m * 1.5);
        if let (Some(o), Some(lo), Some(l)) = (ob.odometry_m, self.last_joint_odo, l) {
            let travelled = self.scale * (o - lo);
            if self.seg_joints > 0 && travelled < self.profile.estimator.min_joint_gap_frac * l {
                return Err(format!(
                    "only {travelled:.2} m by odometry since the last joint (L = {l} m)"
                ));
            }
        }
        let tol = self.profile.estimator.joint_agreement_frac;
        let j = match l {
            Some(l) => {
                let (seg, n, j) = match odo_x {
                    // Odometry says where we are: take the joint (this one or, if one was
                    // missed, the one after) that puts the camera where odometry does.
                    Some(xo) => {
                        let mut pick = None;
                        for k in 1..=2 {
                            if let Some(c) = self.joint_ahead(k, l) {
                                if (c.2 - delta - xo).abs() <= tol * l {
                                    pick = Some((k, c));
                                    break;
                                }
                            }
                        }
                        let Some((k, c)) = pick else {
                            let Some(next) = self.joint_ahead(1, l) else {
                                return Err("a joint here would pass the last manhole".into());
                            };
                            return Err(format!(
                                "a joint here would put the camera at {:.2} m, odometry says {xo:.2} m",
                                next.2 - delta
                            ));
                        };
                        if k == 2 {
                            if let Some(m) = self.joint_ahead(1, l) {
                                self.count += 1;
                                out.push(Record::Joint {
                                    frame: ob.frame,
                                    t_s: ob.t_s,
                                    chainage_m: round3(m.2),
                                    count: self.count,
                                    how: Some("inserted".into()),
                                });
                            }
                        }
                        c
                    }
                    None => {
                        let Some(c) = self.joint_ahead(1, l) else {
                            // Past the survey's last joint: the ring may be the last
                            // chamber's near mouth, a fix like any other mouth.
                            let last = self.mh.chainage.len() - 1;
                            let mouth =
                                self.mh.chainage[last] - self.profile.estimator.chamber_half_m;
                            if self.chamber != Some((last, true))
                                && (self.x + delta - mouth).abs() <= 0.5 * l
                            {
                                let end = (last, 0, f64::INFINITY);
                                if let Some(m) = self.chamber_mouth(ob, end, delta, l) {
                                    return Ok(Placed::Mouth(m));
                                }
                            }
                            return Err("a joint here would pass the last manhole".into());
                        };
                        if let Some(m) = self.chamber_mouth(ob, c, delta, l) {
                            return Ok(Placed::Mouth(m));
                        }
                        if self.mouth_rings > 0 {
                            self.mouth_rings -= 1;
                            // At the recent speed, has the robot had time to reach joint 1?
                            // If not, this ring is the chamber's pipe mouth. With no speed
                            // known (the start), it is the mouth.
                            let early = match (self.speed_m_s, self.last_joint_cam) {
                                (Some(v), Some((t0, x0))) => {
                                    v * (ob.t_s - t0) < 0.6 * (c.2 - delta - x0)
                                }
                                _ => true,
                            };
                            if early {
                                return Err("the ring is the mouth of the pipe at a manhole chamber, not a joint".into());
                            }
                        }
                        // Vision only: the robot cannot have gone further than its top speed
                        // allows since the last fix.
                        if let Some((t0, x0)) = self.last_joint_cam {
                            let reach =
                                x0 + self.profile.estimator.max_speed_m_s * (ob.t_s - t0) + tol * l;
                            if c.2 - delta > reach {
                                return Err(format!(
                                    "a joint here would put the camera at {:.2} m, beyond reach ({reach:.2} m) since the last fix",
                                    c.2 - delta
                                ));
                            }
                        }
                        c
                    }
                };
                self.seg = seg;
                self.seg_start_m = self
                    .mh
                    .chainage
                    .get(seg)
                    .copied()
                    .unwrap_or(self.seg_start_m);
                self.seg_joints = n - 1;
                j
            }
            None => odo_x.unwrap_or(self.x) + delta,
        };
        let cam = j - delta;
        if let (Some(o), Some(lo)) = (ob.odometry_m, self.last_joint_odo) {
            let raw = o - lo;
            if let Some(l) = l {
                // Joints give the scale, odometry the fine position between them.
                if let Some((_, x0)) = self.last_joint_cam {
                    if raw > 0.5 * l && cam > x0 {
                        let s = ((cam - x0) / raw).clamp(0.6, 1.6);
                        self.scale = 0.6 * self.scale + 0.4 * s;
                    }
                }
            } else if self.count > 0 && raw > 0.05 {
                self.odo_intervals.push(raw);
                if self.odo_intervals.len() >= 3 {
                    let mut v = self.odo_intervals.clone();
                    v.sort_by(|a, b| a.total_cmp(b));
                    let learned = v[v.len() / 2];
                    self.learned_l = Some(learned);
                    out.push(Record::JointSpacing {
                        frame: ob.frame,
                        joint_spacing_m: round3(learned),
                        from_joints: v.len() as u64,
                    });
                }
            }
        }
        if let Some((t0, x0)) = self.last_joint_cam {
            if ob.t_s > t0 + 0.1 && cam > x0 {
                let v = (cam - x0) / (ob.t_s - t0);
                self.speed_m_s = Some(self.speed_m_s.map_or(v, |s| 0.5 * s + 0.5 * v));
            }
        }
        self.seg_joints += 1;
        self.count += 1;
        self.x = cam;
        self.chamber = None;
        if let Some(o) = ob.odometry_m {
            self.anchor = Some((cam, o));
            self.last_joint_odo = Some(o);
        }
        self.last_joint_cam = Some((ob.t_s, cam));
        let pos = out
            .iter()
            .take_while(|r| matches!(r, Record::Joint { .. }))
            .count();
        out.insert(
            pos,
            Record::Joint {
                frame: ob.frame,
                t_s: ob.t_s,
                chainage_m: round3(j),
                count: self.count,
                how: Some("detected".into()),
            },
        );
        Ok(Placed::Joint(out))
    }

    /// Vision only: is this ring a pipe mouth at a chamber rather than joint `next`
    /// (segment, joints in it, chainage)? Approaching a chamber, once the segment's joints
    /// are all counted (the next would lie past it), the ring is the mouth on its near side.
    /// Crossing one (its near mouth seen or the manhole recognised), until the segment's
    /// first joint, the ring is whichever of the near mouth (if not yet seen), the far
    /// mouth and that joint lies nearest where the ring is seen. A mouth is a fix: the
    /// camera is put `delta` before it, and no joint is counted.
    fn chamber_mouth(
        &mut self,
        ob: &Observation,
        next: (usize, u32, f64),
        delta: f64,
        l: f64,
    ) -> Option<Record> {
        let half = self.profile.estimator.chamber_half_m;
        let seen = self.x + delta;
        let (mh, near) = if next.0 != self.seg {
            (self.seg + 1, true)
        } else {
            let (mh, near_seen) = self.chamber.filter(|c| c.0 == self.seg && next.1 == 1)?;
            let at = self.mh.chainage[mh];
            let mut best = (next.2, None);
            let mut consider = |x: f64, near: bool| {
                if (seen - x).abs() < (seen - best.0).abs() {
                    best = (x, Some(near));
                }
            };
            if !near_seen {
                consider(at - half, true);
            }
            consider(at + half, false);
            let near = best.1?;
            (mh, near)
        };
        let at = self.mh.chainage[mh];
        let cam = if near { at - half } else { at + half } - delta;
        // The same reach bound as for a joint: a mouth beyond it is a ring seen too early.
        if let Some((t0, x0)) = self.last_joint_cam {
            let reach = x0
                + self.profile.estimator.max_speed_m_s * (ob.t_s - t0)
                + self.profile.estimator.joint_agreement_frac * l;
            if cam > reach {
                return None;
            }
        }
        if near && mh + 1 == self.mh.chainage.len() {
            // The last chamber: no segment follows, and its mouth is taken once.
            self.chamber = Some((mh, true));
        } else if near {
            // Into the chamber: the next segment starts here, whether or not the manhole
            // is recognised (its snap, if it comes, confirms this).
            self.seg = mh.min(self.mh.chainage.len().saturating_sub(2));
            self.seg_start_m = self.mh.chainage[self.seg];
            self.seg_joints = 0;
            self.chamber = Some((self.seg, true));
        } else {
            self.chamber = None;
        }
        self.x = cam.max(self.x - 0.5 * l);
        self.last_joint_cam = Some((ob.t_s, self.x));
        Some(Record::JointRejected {
            frame: ob.frame,
            t_s: ob.t_s,
            reason: format!(
                "the ring is the pipe's mouth on the {} side of {}'s chamber, not a joint: camera put at {:.2} m",
                if near { "near" } else { "far" },
                self.mh.ids[mh],
                self.x
            ),
        })
    }

    /// Vision only: follow the ring in view; else coast at the last speed, never past the
    /// point where the next joint would already be in the band.
    fn vision_between_joints(
        &mut self,
        ob: &Observation,
        l: Option<f64>,
        dt: f64,
    ) -> Option<(f64, Evidence)> {
        let l = l?;
        let j_n = self.seg_start_m + self.seg_joints as f64 * l;
        let j_next = j_n + l;
        let half = self.profile.estimator.chamber_half_m;
        let last = self.mh.chainage.len() - 1;
        if self.chamber == Some((last, true)) {
            // In the last chamber: no ring ahead to follow, coast to its far side at most.
            let v = self.speed_m_s?;
            let end = self.mh.chainage[last] + half;
            return Some(((self.x + v * dt).min(end.max(self.x)), Evidence::Hold));
        }
        // Crossing a chamber, the ring ahead is its next mouth, not the first joint.
        let ring_ahead = match self.chamber {
            Some((mh, near_seen)) if mh == self.seg && self.seg_joints == 0 => {
                self.mh.chainage[mh] + if near_seen { half } else { -half }
            }
            _ => j_next,
        };
        // Coasting never passes the point where the next ring would be in the band: a robot
        // that stopped unseen must not be carried past a ring it has yet to reach.
        let cap = ring_ahead - self.band_far_m;
        if self.profile.estimator.ring_interpolation {
            if let Some(d) = ob.ring_distance_m {
                let target = if ob.ring_in_band && ob.joint_flag {
                    j_n - d
                } else {
                    ring_ahead - d
                };
                if (target - self.x).abs() < 0.5 * l && target <= cap + 0.05 * l {
                    let x = self.x + 0.5 * (target - self.x);
                    return Some((x.max(self.x - 0.05 * l), Evidence::Ring));
                }
            }
        }
        let v = self.speed_m_s?;
        let x = (self.x + v * dt).min(cap.max(self.x));
        Some((x, Evidence::Hold))
    }

    fn try_snap(&mut self, ob: &Observation) -> Option<Record> {
        // A chamber recognised further than this from where the estimate expects it is more
        // likely a false recognition (far chambers seen down small pipes) than drift.
        let tol = self.profile.detection.manhole.snap_tolerance_m;
        let lead = self.profile.detection.manhole.lead_m;
        let idx = (0..self.mh.chainage.len())
            // Only manholes ahead of the last one passed: the robot surveys one way.
            .filter(|&i| self.last_manhole.is_none_or(|m| i > m))
            .filter(|&i| (self.mh.chainage[i] - lead - self.x).abs() <= tol)
            .min_by(|&a, &b| {
                (self.mh.chainage[a] - self.x)
                    .abs()
                    .total_cmp(&(self.mh.chainage[b] - self.x).abs())
            })?;
        let at = self.mh.chainage[idx];
        // A chamber is recognised anywhere from `lead_max_m` before it (a large, lit pipe
        // shows it early) until the camera reaches it. An estimate inside that window
        // stands: the joints placed it better than a recognition can. One outside it (the
        // count or odometry wrong) is put where recognitions typically come, `lead_m`.
        let lead_max = self.profile.detection.manhole.lead_max_m;
        let stands = self.x >= at - lead_max && self.x <= at;
        let target = if stands { self.x } else { at - lead };
        let correction = target - self.x;
        self.x = target;
        self.last_manhole = Some(idx);
        // Recognised early, with a joint of the segment still to come before the chamber:
        // the count goes on as it is, and the chamber is entered at its near mouth or at
        // the segment's end.
        let joint_to_come = self.spacing().is_some_and(|l| {
            self.seg + 1 == idx
                && self
                    .joint_ahead(1, l)
                    .is_some_and(|(seg, _, j)| seg == self.seg && j - self.band_far_m > self.x)
        });
        if stands && joint_to_come {
            return Some(self.manhole_record(ob, idx, target, correction));
        }
        let last = self.mh.chainage.len().saturating_sub(1);
        self.seg = idx.min(last.saturating_sub(1));
        self.seg_start_m = self.mh.chainage[self.seg];
        // At the last manhole the survey's pipe ends: the final segment's joints are all
        // behind (none may be counted past it), not about to start again from its upstream end.
        self.seg_joints = match self.spacing() {
            Some(l) if idx == last && idx > 0 => {
                ((at - JOINT_CLEAR_OF_MANHOLE_M - self.seg_start_m) / l)
                    .floor()
                    .max(0.0) as u32
            }
            _ => 0,
        };
        // Crossing this chamber: its near mouth is behind if that ring was already taken.
        let near_seen = self.chamber.is_some_and(|c| c == (self.seg, true));
        self.chamber = (idx != last || idx == 0).then_some((self.seg, near_seen));
        if let Some(o) = ob.odometry_m {
            self.anchor = Some((target, o));
            // The manhole stands for a joint at its chainage (the next lies L beyond it):
            // odometry's count of travel since a joint starts where that one would have
            // been seen entering the band (ahead of the camera, if it is not there yet).
            let since = target - (at - self.band_far_m);
            self.last_joint_odo = Some(o - since / self.scale);
        }
        self.last_joint_cam = Some((ob.t_s, target));
        Some(self.manhole_record(ob, idx, target, correction))
    }

    fn manhole_record(&self, ob: &Observation, idx: usize, at_m: f64, correction: f64) -> Record {
        Record::Manhole {
            frame: ob.frame,
            t_s: ob.t_s,
            id: self.mh.ids[idx].clone(),
            chainage_m: round3(at_m),
            correction_m: Some(round3(correction)),
        }
    }
}

pub fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

pub fn round1(v: f64) -> f64 {
    (v * 10.0).round() / 10.0
}

#[cfg(test)]
mod tests;
