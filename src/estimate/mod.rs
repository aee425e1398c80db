//! Estimation: turns per-frame perception (rings and their range, the joint and manhole
//! windows, odometry) into a chainage with its standard deviation, and decides the survey
//! log's events (joints counted, manholes recognised or passed), each a typed record.
//!
//! One model, no special cases: a particle filter ([`filter`]) over the pipe's landmark
//! map ([`map`]) — chamber mouths, joints with spacing L and an unknown phase per segment,
//! manholes. Evans et al.'s X = X₀ + N·L is what it reduces to with perfect joint flags;
//! odometry, the ring's range f·R/r and the manhole classifier are further evidence of the
//! same state. Why a particle filter and not an HMM over the landmark index:
//! docs/architecture.md. [`smooth`] re-estimates a finished survey with all its evidence.
//! It never touches a camera, a bus or a file: records come back for the caller to log.

pub mod filter;
pub mod map;
pub mod misses;
pub mod motion;
pub mod relocate;
pub mod smooth;
pub mod window;

use crate::perception::flow::FlowParams;
use crate::profile::Profile;
use crate::surveylog::{Evidence, Record};
use filter::{ChamberEdge, ParticleFilter, Sight, Snapshot};
use map::{JointLayout, PipeMap};

/// What the estimator is told about one frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Observation {
    pub frame: u64,
    pub t_s: f64,
    pub odometry_m: Option<f64>,
    /// Rising edge of the windowed joint flag R_k.
    pub joint_edge: bool,
    /// R_k itself.
    pub joint_flag: bool,
    /// Distance to the ring in view, from its image radius; `ring_in_band` when it lies in
    /// the counting band.
    pub ring_distance_m: Option<f64>,
    /// That ring's grey level just inside over just outside it: a chamber's mouth reads
    /// dark, a joint does not (perception::ring::inside).
    pub ring_inside: Option<f64>,
    pub ring_in_band: bool,
    /// Rising and falling edges of the windowed manhole flag, and the flag.
    pub manhole_edge: bool,
    pub manhole_fall: bool,
    pub manhole_flag: bool,
    /// The camera's step since the previous frame from the wall's image motion (visual
    /// odometry), m, and its standard deviation.
    pub visual_step_m: Option<f64>,
    pub visual_sd_m: Option<f64>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    pub chainage_m: f64,
    /// Standard deviation of the chainage, m.
    pub sigma_m: f64,
    pub evidence: Evidence,
    pub upstream: String,
    pub downstream: String,
    pub from_upstream_m: f64,
    pub joint_count: u64,
    pub joint_spacing_m: Option<f64>,
}

/// Why a joint edge was not counted (logged as `joint_rejected` with this reason).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// The ring is a joint already counted (seen again while stopped or reversing).
    AlreadyCounted,
    /// The ring is a chamber's pipe mouth.
    ChamberMouth,
    /// No ring is expected there: a lateral, a stain, a partial ring.
    Unexpected,
}

impl Rejection {
    pub fn code(self) -> &'static str {
        match self {
            Rejection::AlreadyCounted => "already_counted",
            Rejection::ChamberMouth => "chamber_mouth",
            Rejection::Unexpected => "unexpected_ring",
        }
    }
}

/// A joint is inferred (passed unseen) once this share of the weight agrees it was passed.
const INFER_JOINT_PROBABILITY: f64 = 0.9;
/// ... and their chainages for it agree to this fraction of L.
const INFER_JOINT_SPREAD: f64 = 0.15;
/// A joint edge is counted when this share of the weight explains it as a joint.
const COUNT_JOINT_PROBABILITY: f64 = 0.5;
/// A manhole is recognised when this share of the weight puts the camera at its chamber.
const RECOGNISE_PROBABILITY: f64 = 0.5;
/// A manhole is logged as passed when this share of the weight is inside its chamber or beyond.
const PASSED_PROBABILITY: f64 = 0.95;
/// ... and, when the survey ends, when more of it is there than not: no evidence is to
/// come that could take the claim back, so the likelier answer is the one to log (a survey
/// ends in its last chamber, where the live estimate, its cloud straddling the chamber's
/// mouth, seldom reaches the 95 % above).
const PASSED_AT_END_PROBABILITY: f64 = 0.5;

pub struct Estimator {
    filter: ParticleFilter,
    x0: f64,
    started: bool,
    last_t: f64,
    last_odometry: Option<f64>,
    count: u64,
    /// Chainages of the joints counted (detected or inferred), in the order counted.
    counted: Vec<f64>,
    /// How often this pipe's joints go unseen, from the joints counted so far.
    misses: misses::JointMisses,
    /// Per manhole: recognised (or passed) already, or the start.
    done: Vec<bool>,
    spacing_logged: Vec<bool>,
    band_near_m: f64,
    band_far_m: f64,
    history: Option<Vec<Snapshot>>,
}

impl Estimator {
    pub fn new(profile: &Profile) -> Estimator {
        let map = PipeMap::from_profile(profile);
        let half_h = profile.camera.height as f64 / 2.0;
        let focal_radius = profile.camera.fy * profile.pipe.diameter_mm / 2000.0;
        let band = profile.detection.ring.band_frac;
        let x0 = profile.start_chainage_m();
        let done = map.manhole_m.iter().map(|c| (c - x0).abs() < 0.5).collect();
        let spacing_logged = vec![false; map.segments.len()];
        let sight = Sight {
            focal_radius,
            band_near_m: focal_radius / (band[1] * half_h),
            band_far_m: focal_radius / (band[0] * half_h),
            lead_m: profile.detection.manhole.lead_m,
            lead_sd_m: profile.detection.manhole.lead_sd_m,
            lead_max_m: profile.detection.manhole.lead_max_m,
            wall_near_m: focal_radius / (FlowParams::default().max_radius_frac * half_h),
        };
        Estimator {
            filter: ParticleFilter::new(map, &profile.estimator, sight),
            x0,
            started: false,
            last_t: 0.0,
            last_odometry: None,
            count: 0,
            counted: Vec::new(),
            misses: misses::JointMisses::new(profile.estimator.joint_miss_prob),
            done,
            spacing_logged,
            band_near_m: sight.band_near_m,
            band_far_m: sight.band_far_m,
            history: None,
        }
    }

    /// Keep the weighted particle set of every frame, for [`smooth`].
    pub fn keep_history(&mut self) {
        self.history = Some(Vec::new());
    }

    pub fn take_history(&mut self) -> Vec<Snapshot> {
        self.history.take().unwrap_or_default()
    }

    /// The filter's hypotheses (for diagnostics and tests).
    pub fn hypotheses(&self) -> (&[filter::Particle], Vec<f64>) {
        (&self.filter.particles, self.filter.weights())
    }

    /// Distance ahead at which a ring enters the counting band.
    pub fn band_far_m(&self) -> f64 {
        self.band_far_m
    }

    /// The survey ended after frame `frame` at `t_s`: the manholes the camera more likely
    /// reached than not, and not logged yet, as `passed` records.
    pub fn finish(&mut self, frame: u64, t_s: f64) -> Vec<Record> {
        let mut records = Vec::new();
        if self.started {
            self.passed_manholes(frame, t_s, PASSED_AT_END_PROBABILITY, &mut records);
        }
        records
    }

    pub fn update(&mut self, ob: &Observation) -> (Estimate, Vec<Record>) {
        let mut records = Vec::new();
        let mut evidence = self.move_filter(ob, &mut records);
        let weight = self.filter.params().ring_weight;
        let relocated = self.filter.observe_ring(
            ob.ring_distance_m,
            ob.ring_in_band,
            ob.ring_inside,
            weight,
            self.misses.prob(),
        );
        if let Some(r) = relocated {
            self.log_relocation(ob, r, &mut records);
        }
        if ob.ring_distance_m.is_some() && ob.odometry_m.is_none() && evidence == Evidence::Hold {
            evidence = Evidence::Ring;
        }
        let before = self.filter.moments(|q| q.x).0;
        if ob.manhole_edge {
            self.filter.observe_chamber(ChamberEdge::Rise);
        }
        if ob.manhole_fall {
            self.filter.observe_chamber(ChamberEdge::Fall);
        }
        if ob.joint_edge {
            if let Some(e) = self.joint_edge(ob, &mut records) {
                evidence = e;
            }
        }
        self.infer_passed_joint(ob, &mut records);
        if ob.manhole_edge && self.recognise_manhole(ob, before, &mut records) {
            evidence = Evidence::Manhole;
        }
        self.passed_manholes(ob.frame, ob.t_s, PASSED_PROBABILITY, &mut records);
        self.learned_spacing(ob, &mut records);
        if records.iter().any(|r| matches!(r, Record::Joint { .. })) {
            evidence = Evidence::Joint;
        }
        if let Some(h) = &mut self.history {
            h.push(self.filter.snapshot());
        }
        let estimate = self.estimate(evidence);
        self.filter.maybe_resample();
        (estimate, records)
    }

    fn log_relocation(&self, ob: &Observation, r: filter::Relocation, records: &mut Vec<Record>) {
        let after = self.filter.moments(|q| q.x).0;
        let manhole = self
            .filter
            .map
            .segments
            .get(r.segment)
            .map(|s| s.downstream.clone())
            .unwrap_or_default();
        records.push(Record::Relocated {
            frame: ob.frame,
            t_s: ob.t_s,
            manhole,
            chainage_m: round3(after),
            correction_m: round3(after - r.before_m),
            share: round3(r.share),
        });
    }

    /// Start the filter at the origin, or move it by the time and odometry since the last
    /// frame. Returns the evidence this gives.
    fn move_filter(&mut self, ob: &Observation, records: &mut Vec<Record>) -> Evidence {
        if !self.started {
            self.started = true;
            self.filter.start_at(self.x0, 0.03);
            self.last_t = ob.t_s;
            self.last_odometry = ob.odometry_m;
            let start = self.done.iter().position(|d| *d);
            records.push(Record::Origin {
                frame: ob.frame,
                t_s: ob.t_s,
                chainage_m: round3(self.x0),
                manhole: start.map(|i| self.filter.map.manhole_ids[i].clone()),
            });
            return Evidence::Origin;
        }
        let dt = (ob.t_s - self.last_t).max(0.0);
        self.last_t = ob.t_s;
        let step = match (ob.odometry_m, self.last_odometry) {
            (Some(now), Some(then)) => Some(now - then),
            _ => None,
        };
        if ob.odometry_m.is_some() {
            self.last_odometry = ob.odometry_m;
        }
        let visual = match (ob.visual_step_m, ob.visual_sd_m) {
            (Some(d), Some(sd)) if self.filter.params().visual_odometry => Some((d, sd)),
            _ => None,
        };
        self.filter.predict(dt, step, visual);
        if step.is_some() {
            Evidence::Odometry
        } else if visual.is_some() {
            Evidence::Visual
        } else {
            Evidence::Hold
        }
    }

    /// Joint spacing of the segment a chainage is in, as the filter believes it.
    fn spacing_near(&self, x: f64) -> f64 {
        let seg = self.filter.map.segment_index(x).unwrap_or(0);
        self.filter
            .moments_in_segment(seg, |q| q.h.spacing_m)
            .map(|m| m.0)
            .unwrap_or(2.0)
    }

    /// The windowed joint flag rose: count the joint the ring is, or say why not.
    fn joint_edge(&mut self, ob: &Observation, records: &mut Vec<Record>) -> Option<Evidence> {
        let d = ob
            .ring_distance_m
            .unwrap_or((self.band_near_m + self.band_far_m) / 2.0);
        let e = self.filter.explain_ring(d, ob.ring_inside);
        let reject = |r: Rejection, records: &mut Vec<Record>| {
            records.push(Record::JointRejected {
                frame: ob.frame,
                t_s: ob.t_s,
                reason: r.code().into(),
            })
        };
        match e.joint_m {
            Some(z) if e.joint >= COUNT_JOINT_PROBABILITY => {
                // The same joint, not its neighbour: nearer than 0.4 of the way to the
                // next joint (a rocker's joint may be a fraction of L from its neighbour).
                let gap = e.joint_gap_m.unwrap_or(f64::INFINITY);
                let same = 0.4 * self.spacing_near(z).min(gap);
                if self.counted.iter().any(|c| (c - z).abs() < same) {
                    reject(Rejection::AlreadyCounted, records);
                    None
                } else {
                    self.count_joint(ob, z, "detected", records);
                    Some(Evidence::Joint)
                }
            }
            _ if e.mouth > e.clutter => {
                reject(Rejection::ChamberMouth, records);
                Some(Evidence::ChamberMouth)
            }
            _ => {
                reject(Rejection::Unexpected, records);
                None
            }
        }
    }

    fn count_joint(&mut self, ob: &Observation, z: f64, how: &str, records: &mut Vec<Record>) {
        self.count += 1;
        self.counted.push(z);
        self.misses.counted(how == "detected");
        records.push(Record::Joint {
            frame: ob.frame,
            t_s: ob.t_s,
            chainage_m: round3(z),
            count: self.count,
            how: Some(how.into()),
        });
    }

    /// A joint the camera has plainly passed (by every hypothesis that holds weight) but
    /// no edge counted: count it as inferred, where the hypotheses put it.
    fn infer_passed_joint(&mut self, ob: &Observation, records: &mut Vec<Record>) {
        let last = self.counted.last().copied();
        let near = self.band_near_m;
        let x0 = self.x0;
        let passed = |q: &filter::Particle| -> Option<f64> {
            let seg = self.filter.map.segments.get(q.seg)?;
            let l = q.h.spacing_m;
            let behind = q.x + near - 0.25 * l;
            let (k, j, same) = if seg.downstream_rocker {
                // The hypothesis's next joint after the last counted one: the one after the
                // joint it holds the count to be (a rocker's joint may be a fraction of L
                // from its neighbour), or its first beyond where the count stands.
                let after = last.unwrap_or(x0);
                let (k, j) = seg.nearest_joint(&q.h, after)?;
                let gap = seg.neighbour_gap(&q.h, k);
                (k, j, last.is_some() && (j - after).abs() < 0.4 * l.min(gap))
            } else {
                let (k, j) = seg.nearest_joint(&q.h, last.map_or(x0, |c| c + 0.5 * l))?;
                (k, j, j <= last.map_or(x0, |c| c + 0.5 * l))
            };
            let j = if same || j <= last.unwrap_or(x0) {
                seg.joint(&q.h, k + 1)?
            } else {
                j
            };
            (j < behind).then_some(j)
        };
        let w = self.filter.weights();
        let mut hits: Vec<(f64, f64)> = Vec::new();
        for (q, wi) in self.filter.particles.iter().zip(&w) {
            if let Some(j) = passed(q) {
                hits.push((j, *wi));
            }
        }
        let p: f64 = hits.iter().map(|h| h.1).sum();
        if p < INFER_JOINT_PROBABILITY {
            return;
        }
        // Only where the hypotheses agree where that joint lies: before a segment's phase
        // is settled, "some joint was passed" says nothing about which, or where.
        let mean = hits.iter().map(|(z, w)| z * w).sum::<f64>() / p;
        let sd = (hits
            .iter()
            .map(|(z, w)| w * (z - mean).powi(2))
            .sum::<f64>()
            / p)
            .sqrt();
        let l = self.spacing_near(mean);
        if sd < INFER_JOINT_SPREAD * l {
            let z = weighted_median(&mut hits);
            self.count_joint(ob, z, "inferred", records);
        }
    }

    /// The manhole classifier's window rose: the manhole whose chamber the camera is most
    /// likely at is recognised, and the estimate corrected by the evidence.
    fn recognise_manhole(
        &mut self,
        ob: &Observation,
        before: f64,
        records: &mut Vec<Record>,
    ) -> bool {
        let best = (0..self.done.len())
            .filter(|i| !self.done[*i])
            .map(|i| (i, self.filter.chamber_probability(i)))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        let Some((i, p)) = best else { return false };
        if p < RECOGNISE_PROBABILITY {
            return false;
        }
        self.done[i] = true;
        let after = self.filter.moments(|q| q.x).0;
        records.push(Record::Manhole {
            frame: ob.frame,
            t_s: ob.t_s,
            id: self.filter.map.manhole_ids[i].clone(),
            chainage_m: round3(after),
            correction_m: Some(round3(after - before)),
            how: Some("recognised".into()),
        });
        true
    }

    /// Manholes the camera has plainly passed without the classifier saying so (no model,
    /// or a chamber it missed): logged as passed, where the estimate put them.
    fn passed_manholes(
        &mut self,
        frame: u64,
        t_s: f64,
        probability: f64,
        records: &mut Vec<Record>,
    ) {
        for i in 0..self.done.len() {
            if self.done[i] {
                continue;
            }
            // Inside the chamber (past its near mouth) counts: a survey ends in the last one.
            let near = self.filter.map.manhole_m[i] - self.filter.map.chamber_half_m + 0.1;
            if self.filter.probability(|q| q.x > near) >= probability {
                self.done[i] = true;
                records.push(Record::Manhole {
                    frame,
                    t_s,
                    id: self.filter.map.manhole_ids[i].clone(),
                    chainage_m: round3(self.filter.map.manhole_m[i]),
                    correction_m: None,
                    how: Some("passed".into()),
                });
            }
        }
    }

    /// A segment whose spacing the profile lacks: once the hypotheses agree on it, say so.
    fn learned_spacing(&mut self, ob: &Observation, records: &mut Vec<Record>) {
        let (x, _) = self.filter.moments(|q| q.x);
        let Some(seg) = self.filter.map.segment_index(x) else {
            return;
        };
        let unknown = matches!(
            self.filter.map.segments[seg].joints,
            JointLayout::Spaced {
                spacing_m: None,
                ..
            }
        );
        if !unknown || self.spacing_logged[seg] {
            return;
        }
        let Some((l, sd)) = self.filter.moments_in_segment(seg, |q| q.h.spacing_m) else {
            return;
        };
        let seg_model = &self.filter.map.segments[seg];
        let in_seg = self
            .counted
            .iter()
            .filter(|c| **c > seg_model.start_m && **c < seg_model.end_m)
            .count() as u64;
        if in_seg >= 3 && sd < 0.01 * l {
            self.spacing_logged[seg] = true;
            records.push(Record::JointSpacing {
                frame: ob.frame,
                joint_spacing_m: round3(l),
                from_joints: in_seg,
            });
        }
    }

    fn estimate(&self, evidence: Evidence) -> Estimate {
        // The weighted median, not the mean: when the hypotheses split (a joint missed or
        // not), the mean would lie between them, where no hypothesis puts the robot.
        let (_, sd) = self.filter.moments(|q| q.x);
        let mut xs: Vec<(f64, f64)> = self
            .filter
            .particles
            .iter()
            .zip(self.filter.weights())
            .map(|(q, w)| (q.x, w))
            .collect();
        let x = weighted_median(&mut xs);
        let map = &self.filter.map;
        let seg = map.segment_index(x);
        let (upstream, downstream, start) = match seg.and_then(|s| map.segments.get(s)) {
            Some(s) => (s.upstream.clone(), s.downstream.clone(), s.start_m),
            None => (
                map.manhole_ids.first().cloned().unwrap_or_default(),
                map.manhole_ids.last().cloned().unwrap_or_default(),
                self.x0,
            ),
        };
        let spacing = seg.and_then(|s| match &map.segments[s].joints {
            JointLayout::Spaced {
                spacing_m: Some(l), ..
            } => Some(*l),
            _ => self
                .filter
                .moments_in_segment(s, |q| q.h.spacing_m)
                .map(|m| m.0),
        });
        Estimate {
            chainage_m: x,
            sigma_m: sd,
            evidence,
            upstream,
            downstream,
            from_upstream_m: x - start,
            joint_count: self.count,
            joint_spacing_m: spacing,
        }
    }
}

/// The weighted median of (value, weight) pairs (sorted in place).
pub fn weighted_median(v: &mut [(f64, f64)]) -> f64 {
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = v.iter().map(|p| p.1).sum();
    let mut acc = 0.0;
    for (x, w) in v.iter() {
        acc += w;
        if acc >= total / 2.0 {
            return *x;
        }
    }
    v.last().map(|p| p.0).unwrap_or(0.0)
}

pub fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

pub fn round1(v: f64) -> f64 {
    (v * 10.0).round() / 10.0
}

#[cfg(test)]
mod tests;
