//! Building the [`Report`] from a survey log's records and the profile: segments from the
//! profile's manholes, observations from the log's defect lines (detector and operator), the
//! survey's start and finish at the nodes, and the localization evidence. No I/O: the
//! records are read by the caller.

use super::codes::{resolve, Codes};
use super::model::*;
use crate::profile::{FlowDirection, Profile};
use crate::surveylog::Record;
use std::collections::HashMap;
use thiserror::Error;

/// A defect this close to a counted joint (m) is reported "at joint" when the log does not
/// say: joints are a few centimetres wide, and the counted joint's chainage carries the
/// estimate's error at that moment (a few centimetres right after the joint placed it).
pub const AT_JOINT_TOLERANCE_M: f64 = 0.15;

#[derive(Debug, Error, PartialEq)]
pub enum ReportError {
    #[error("{log}: no header line; not a survey log")]
    NoHeader { log: String },
    #[error("{log}: header started_at {value:?} is not an RFC 3339 time")]
    BadStart { log: String, value: String },
    #[error("{log}: no pose lines: the survey never estimated a chainage")]
    NoPoses { log: String },
    #[error("{log}: the profile needs at least two manholes to make segments")]
    NoSegments { log: String },
    #[error("{log}: {what}: {reason}")]
    Refused {
        log: String,
        what: String,
        reason: String,
    },
}

/// What the command line adds to the log and the profile.
#[derive(Debug, Clone)]
pub struct ReportOptions {
    pub standard: Standard,
    pub operator: Option<String>,
    /// How the log is named in errors and in the report.
    pub log_name: String,
}

/// One defect line of the log, as the builder needs it.
#[derive(Clone)]
struct DefectLine<'a> {
    frame: u64,
    t_s: f64,
    chainage_m: f64,
    code: &'a str,
    class: &'a str,
    confidence: f64,
    depth_m: Option<f64>,
    clock: Option<f64>,
    operator: bool,
    remark: Option<&'a str>,
    continuous: Option<&'a str>,
    snapshot: Option<&'a str>,
    intrusion_pct: Option<f64>,
    at_joint: Option<bool>,
}

impl DefectLine<'_> {
    fn describe(&self) -> String {
        format!(
            "defect {} at frame {} ({:.1} s, {:.2} m)",
            self.code, self.frame, self.t_s, self.chainage_m
        )
    }
}

/// Everything the log says, sorted by kind.
struct LogParts<'a> {
    started_at: String,
    tool: String,
    chainages: ChainageSource,
    track: Vec<TrackPoint>,
    joints: Vec<f64>,
    defects: Vec<DefectLine<'a>>,
    evidence: LocalizationEvidence,
}

fn split_log<'a>(records: &'a [Record], log: &str) -> Result<LogParts<'a>, ReportError> {
    let Some(Record::Header {
        tool, started_at, ..
    }) = records.first()
    else {
        return Err(ReportError::NoHeader { log: log.into() });
    };
    let mut p = LogParts {
        started_at: started_at.clone(),
        tool: tool.clone(),
        chainages: ChainageSource::Live,
        track: Vec::new(),
        joints: Vec::new(),
        defects: Vec::new(),
        evidence: LocalizationEvidence::default(),
    };
    for r in records {
        match r {
            Record::Smoothed {
                from_log, method, ..
            } => {
                p.chainages = ChainageSource::Smoothed {
                    method: method.clone(),
                    from_log: from_log.clone(),
                }
            }
            Record::Pose {
                t_s,
                chainage_m,
                odometry_m,
                sigma_m,
                ..
            } => p.track.push(TrackPoint {
                t_s: *t_s,
                chainage_m: *chainage_m,
                odometry_m: *odometry_m,
                sigma_m: *sigma_m,
            }),
            Record::Joint {
                chainage_m, how, ..
            } => {
                p.joints.push(*chainage_m);
                if how.as_deref() == Some("inserted") {
                    p.evidence.joints_inserted += 1;
                } else {
                    p.evidence.joints_detected += 1;
                }
            }
            Record::JointRejected { .. } => p.evidence.joints_rejected += 1,
            Record::JointSpacing {
                joint_spacing_m, ..
            } => p.evidence.learned_joint_spacing_m = Some(*joint_spacing_m),
            Record::Manhole {
                t_s,
                id,
                chainage_m,
                correction_m,
                how,
                ..
            } => p.evidence.manholes.push(ManholeEvidence {
                id: id.clone(),
                t_s: *t_s,
                chainage_m: *chainage_m,
                correction_m: *correction_m,
                how: how.clone(),
            }),
            Record::Defect {
                frame,
                t_s,
                class,
                confidence,
                chainage_m,
                depth_m,
                code,
                clock,
                source,
                remark,
                continuous,
                detected,
            } => {
                let line = DefectLine {
                    frame: *frame,
                    t_s: *t_s,
                    chainage_m: *chainage_m,
                    code,
                    class,
                    confidence: *confidence,
                    depth_m: *depth_m,
                    clock: *clock,
                    operator: source.as_deref() == Some("operator"),
                    remark: remark.as_deref(),
                    continuous: continuous.as_deref(),
                    snapshot: detected.snapshot.as_deref(),
                    intrusion_pct: detected.intrusion_pct,
                    at_joint: detected.at_joint,
                };
                // The detector logs a continuous defect once, with where it starts and
                // finishes: a start row and a finish row, as an operator's two lines give.
                match (detected.start_chainage_m, detected.finish_chainage_m) {
                    (Some(start), Some(finish)) if line.continuous.is_none() => {
                        p.defects.push(DefectLine {
                            chainage_m: start,
                            continuous: Some("start"),
                            ..line.clone()
                        });
                        p.defects.push(DefectLine {
                            chainage_m: finish,
                            continuous: Some("finish"),
                            snapshot: None,
                            ..line
                        });
                    }
                    _ => p.defects.push(line),
                }
            }
            _ => {}
        }
    }
    p.evidence.frames = p.track.len() as u64;
    if p.track.is_empty() {
        return Err(ReportError::NoPoses { log: log.into() });
    }
    Ok(p)
}

/// The report of a survey: `records` as read from its log, under `profile`.
pub fn build_report(
    records: &[Record],
    profile: &Profile,
    opts: &ReportOptions,
) -> Result<Report, ReportError> {
    let log = opts.log_name.as_str();
    let parts = split_log(records, log)?;
    if profile.manholes.len() < 2 {
        return Err(ReportError::NoSegments { log: log.into() });
    }
    let started = chrono::DateTime::parse_from_rfc3339(&parts.started_at).map_err(|_| {
        ReportError::BadStart {
            log: log.into(),
            value: parts.started_at.clone(),
        }
    })?;
    let codes = Codes::new(opts.standard);
    let survey = Survey {
        profile,
        opts,
        codes: &codes,
        parts: &parts,
        date: started.format("%Y-%m-%d").to_string(),
        time: started.format("%H:%M:%S").to_string(),
        forward: forward(&parts.track),
    };
    let mut notes = Vec::new();
    let mut segments = Vec::new();
    let mut placed = vec![false; parts.defects.len()];
    for idx in survey.segment_order() {
        if let Some(seg) = survey.segment(idx, &mut placed, &mut notes)? {
            segments.push(seg);
        }
    }
    if let Some(i) = placed.iter().position(|p| !p) {
        let d = &parts.defects[i];
        return Err(ReportError::Refused {
            log: log.into(),
            what: d.describe(),
            reason: "lies in a segment the survey never entered (no pose there)".into(),
        });
    }
    Ok(Report {
        profile: profile.pipe.name.clone(),
        standard: opts.standard,
        chainages: parts.chainages.clone(),
        started_at: parts.started_at.clone(),
        log_tool: parts.tool.clone(),
        segments,
        manholes: profile
            .manholes
            .iter()
            .map(|m| ManholePoint {
                id: m.id.clone(),
                chainage_m: m.chainage_m,
                easting: m.easting,
                northing: m.northing,
                depth_m: m.depth_m,
            })
            .collect(),
        crs: profile.pipe.crs.clone(),
        track: parts.track.clone(),
        evidence: parts.evidence.clone(),
        notes,
    })
}

/// Whether the survey went up the chainages (the usual case: from the first manhole).
fn forward(track: &[TrackPoint]) -> bool {
    match (track.first(), track.last()) {
        (Some(a), Some(b)) => b.chainage_m >= a.chainage_m,
        _ => true,
    }
}

struct Survey<'a> {
    profile: &'a Profile,
    opts: &'a ReportOptions,
    codes: &'a Codes,
    parts: &'a LogParts<'a>,
    date: String,
    time: String,
    forward: bool,
}

/// A segment's bounds, in the direction of the survey.
struct Bounds {
    lo_m: f64,
    hi_m: f64,
    last: bool,
}

impl Bounds {
    /// Chainages before the first manhole belong to the first segment (`lo_m` is -inf),
    /// those past the last manhole to the last one.
    fn holds(&self, x: f64) -> bool {
        x >= self.lo_m && (x < self.hi_m || self.last)
    }
}

impl Survey<'_> {
    fn segment_order(&self) -> Vec<usize> {
        let n = self.profile.manholes.len() - 1;
        if self.forward {
            (0..n).collect()
        } else {
            (0..n).rev().collect()
        }
    }

    fn bounds(&self, idx: usize) -> Bounds {
        let m = &self.profile.manholes;
        let n = m.len() - 1;
        Bounds {
            lo_m: if idx == 0 {
                f64::NEG_INFINITY
            } else {
                m[idx].chainage_m
            },
            hi_m: m[idx + 1].chainage_m,
            last: idx + 1 == n,
        }
    }

    /// Distance from the start node in the direction of the survey.
    fn distance(&self, start_m: f64, x: f64) -> f64 {
        if self.forward {
            x - start_m
        } else {
            start_m - x
        }
    }

    fn segment(
        &self,
        idx: usize,
        placed: &mut [bool],
        notes: &mut Vec<String>,
    ) -> Result<Option<SegmentReport>, ReportError> {
        let b = self.bounds(idx);
        let poses: Vec<&TrackPoint> = self
            .parts
            .track
            .iter()
            .filter(|p| b.holds(p.chainage_m))
            .collect();
        let (Some(first), Some(last)) = (poses.first(), poses.last()) else {
            return Ok(None);
        };
        let reached_m = poses
            .iter()
            .map(|p| p.chainage_m)
            .fold(f64::NEG_INFINITY, f64::max);
        let reached_m = if self.forward {
            reached_m
        } else {
            poses
                .iter()
                .map(|p| p.chainage_m)
                .fold(f64::INFINITY, f64::min)
        };
        let header = self.header(idx, reached_m, last);
        let mut observations = vec![self.start_node(&header, first)];
        let mut cont = Continuity::default();
        for (i, d) in self.parts.defects.iter().enumerate() {
            if !b.holds(d.chainage_m) {
                continue;
            }
            placed[i] = true;
            observations.push(self.observation(d, &header, &mut cont)?);
        }
        for (code, number) in cont.open() {
            notes.push(format!(
                "{}: continuous {code} S{number:02} has no finish logged in the segment",
                header.id
            ));
        }
        observations.push(self.finish_node(&header, last));
        observations.sort_by(|a, b| a.distance_m.total_cmp(&b.distance_m));
        let joints_m = self
            .parts
            .joints
            .iter()
            .copied()
            .filter(|j| b.holds(*j))
            .collect();
        Ok(Some(SegmentReport {
            header,
            observations,
            joints_m,
        }))
    }

    /// `reached_m`: the furthest chainage the survey got to in the segment.
    fn header(&self, idx: usize, reached_m: f64, last: &TrackPoint) -> SegmentHeader {
        let m = &self.profile.manholes;
        let (up, down) = (&m[idx], &m[idx + 1]);
        let (start, finish) = if self.forward { (up, down) } else { (down, up) };
        let view = self
            .profile
            .segment_at((up.chainage_m + down.chainage_m) / 2.0);
        let flow = self
            .profile
            .segments
            .iter()
            .find(|s| s.from == up.id && s.to == down.id)
            .and_then(|s| s.flow)
            .or(self.profile.pipe.flow);
        // `flow = "with"`: the sewage flows up the chainages.
        let direction = flow.map(|f| match (f, self.forward) {
            (FlowDirection::With, true) | (FlowDirection::Against, false) => {
                SurveyDirection::Downstream
            }
            _ => SurveyDirection::Upstream,
        });
        let (upstream, downstream) = match direction {
            Some(SurveyDirection::Upstream) => (finish, start),
            _ => (start, finish),
        };
        let length_m = (down.chainage_m - up.chainage_m).abs();
        let reached = self.distance(start.chainage_m, reached_m);
        let complete = self.completed(finish, last);
        SegmentHeader {
            id: format!("{}-{}", up.id, down.id),
            start_node: start.id.clone(),
            finish_node: finish.id.clone(),
            upstream_manhole: upstream.id.clone(),
            downstream_manhole: downstream.id.clone(),
            direction,
            diameter_mm: view
                .as_ref()
                .map_or(self.profile.pipe.diameter_mm, |v| v.diameter_mm),
            material: view.as_ref().and_then(|v| v.material.clone()),
            joint_length_m: view
                .as_ref()
                .and_then(|v| v.joint_spacing_m)
                .or(self.parts.evidence.learned_joint_spacing_m),
            start_chainage_m: start.chainage_m,
            length_m,
            length_surveyed_m: if complete {
                length_m
            } else {
                reached.clamp(0.0, length_m)
            },
            date: self.date.clone(),
            time: self.time.clone(),
            operator: self.opts.operator.clone(),
            profile: self.profile.pipe.name.clone(),
        }
    }

    /// The survey reached the finish node: it was recognised or passed, or the last pose
    /// lies within the chamber's half length of it (the camera stops at the mouth).
    fn completed(&self, finish: &crate::profile::Manhole, last: &TrackPoint) -> bool {
        let half = self.profile.estimator.chamber_half_m;
        self.parts
            .evidence
            .manholes
            .iter()
            .any(|m| m.id == finish.id)
            || self.distance(finish.chainage_m, last.chainage_m) >= -half
    }

    fn node_observation(&self, code_en: &str, distance_m: f64, t: &TrackPoint) -> Observation {
        let (code, name) = self.codes.node(code_en);
        Observation {
            distance_m,
            chainage_m: t.chainage_m,
            code,
            name,
            characterisation1: None,
            characterisation2: None,
            clock_from: None,
            clock_to: None,
            at_joint: false,
            continuous: None,
            intrusion_pct: None,
            range_m: None,
            remark: None,
            snapshot: None,
            video_time_s: t.t_s,
            frame: None,
            source: ObservationSource::Node,
        }
    }

    fn start_node(&self, h: &SegmentHeader, first: &TrackPoint) -> Observation {
        let d = self.distance(h.start_chainage_m, first.chainage_m);
        // A segment entered from its start node (the survey began there, within the
        // chamber, or came from the segment before) starts at distance 0.
        let at_node = d <= self.profile.estimator.chamber_half_m;
        let mut o = self.node_observation("BCD", if at_node { 0.0 } else { d }, first);
        o.remark = Some(if at_node {
            format!("start node {}", h.start_node)
        } else {
            format!("survey started {d:.2} m from {}", h.start_node)
        });
        o
    }

    fn finish_node(&self, h: &SegmentHeader, last: &TrackPoint) -> Observation {
        if (h.length_surveyed_m - h.length_m).abs() < 1e-9 {
            let mut o = self.node_observation("BCE", h.length_m, last);
            o.remark = Some(format!("finish node {}", h.finish_node));
            o
        } else {
            let mut o = self.node_observation("BDC", h.length_surveyed_m, last);
            o.remark = Some(format!(
                "survey ended {:.2} m before {}",
                h.length_m - h.length_surveyed_m,
                h.finish_node
            ));
            o
        }
    }

    fn observation(
        &self,
        d: &DefectLine,
        h: &SegmentHeader,
        cont: &mut Continuity,
    ) -> Result<Observation, ReportError> {
        let refuse = |reason: String| ReportError::Refused {
            log: self.opts.log_name.clone(),
            what: d.describe(),
            reason,
        };
        let c = resolve(self.codes, d.code).map_err(refuse)?;
        let continuous = match d.continuous {
            None => None,
            Some(kind) => Some(cont.mark(&c.code, kind).map_err(refuse)?),
        };
        let at_joint = d.at_joint.unwrap_or_else(|| {
            self.parts
                .joints
                .iter()
                .any(|j| (j - d.chainage_m).abs() <= AT_JOINT_TOLERANCE_M)
        });
        let remark = [d.remark.map(str::to_string), c.remark]
            .into_iter()
            .flatten()
            .collect::<Vec<_>>()
            .join("; ");
        Ok(Observation {
            distance_m: self
                .distance(h.start_chainage_m, d.chainage_m)
                .clamp(0.0, h.length_m),
            chainage_m: d.chainage_m,
            code: c.code,
            name: c.name,
            characterisation1: c.characterisation1,
            characterisation2: c.characterisation2,
            clock_from: d.clock.map(clock_hour),
            clock_to: None,
            at_joint,
            continuous,
            intrusion_pct: d.intrusion_pct,
            range_m: d.depth_m,
            remark: Some(remark).filter(|r| !r.is_empty()),
            snapshot: d.snapshot.map(str::to_string),
            video_time_s: d.t_s,
            frame: Some(d.frame),
            source: if d.operator {
                ObservationSource::Operator
            } else {
                ObservationSource::Detector {
                    class: d.class.to_string(),
                    confidence: d.confidence,
                }
            },
        })
    }
}

/// The clock hour 1–12 of a clock position in hours (12 = crown; 0 reads as 12).
fn clock_hour(clock: f64) -> u8 {
    let h = (clock.round() as i64).rem_euclid(12) as u8;
    if h == 0 {
        12
    } else {
        h
    }
}

/// Pairs continuous defects' starts and finishes per code within a segment.
#[derive(Default)]
struct Continuity {
    next: u32,
    open: HashMap<String, Vec<u32>>,
}

impl Continuity {
    fn mark(&mut self, code: &str, kind: &str) -> Result<ContinuousMark, String> {
        match kind {
            "start" => {
                self.next += 1;
                self.open.entry(code.into()).or_default().push(self.next);
                Ok(ContinuousMark {
                    finish: false,
                    number: self.next,
                })
            }
            "finish" => {
                let open = self.open.get_mut(code).filter(|v| !v.is_empty());
                let Some(open) = open else {
                    return Err(format!(
                        "continuous finish of {code} with no start of it earlier in the segment"
                    ));
                };
                Ok(ContinuousMark {
                    finish: true,
                    number: open.remove(0),
                })
            }
            other => Err(format!(
                "continuous must be \"start\" or \"finish\", found {other:?}"
            )),
        }
    }

    fn open(&self) -> Vec<(String, u32)> {
        let mut v: Vec<(String, u32)> = self
            .open
            .iter()
            .flat_map(|(c, ns)| ns.iter().map(move |n| (c.clone(), *n)))
            .collect();
        v.sort_by_key(|(_, n)| *n);
        v
    }
}
