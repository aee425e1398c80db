//! The report's plain types: what a client's inspection report holds, per segment, with no
//! knowledge of how it is written out. Built by [`super::build`]; read by every export.

use serde::Serialize;

/// Which coding standard the observation codes are in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Standard {
    /// EN 13508-2 (Europe; ISYBAU and the EN exchange text use it).
    En13508,
    /// NASSCO PACP (North America).
    Pacp,
}

impl Standard {
    pub fn label(self) -> &'static str {
        match self {
            Standard::En13508 => "EN 13508-2",
            Standard::Pacp => "NASSCO PACP",
        }
    }
}

/// Where the report's chainages come from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ChainageSource {
    /// The live (forward) estimate the survey logged.
    Live,
    /// `pipescout relocalize`'s smoothed estimate (all the evidence, before and after).
    Smoothed { method: String, from_log: String },
}

impl ChainageSource {
    /// A sentence for the report's header.
    pub fn describe(&self) -> String {
        match self {
            ChainageSource::Live => {
                "live estimate as surveyed (not smoothed: run `pipescout relocalize` first for \
                 the smoothed chainages)"
                    .to_string()
            }
            ChainageSource::Smoothed { method, from_log } => {
                format!("smoothed estimate ({method}) relocalized from {from_log}")
            }
        }
    }
}

/// Direction of the survey against the flow.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SurveyDirection {
    /// With the flow (from the upstream manhole).
    Downstream,
    /// Against the flow (from the downstream manhole).
    Upstream,
}

impl SurveyDirection {
    pub fn label(self) -> &'static str {
        match self {
            SurveyDirection::Downstream => "downstream (with the flow)",
            SurveyDirection::Upstream => "upstream (against the flow)",
        }
    }
}

/// What a client reads at the top of a segment's report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentHeader {
    /// `MH1-MH2`.
    pub id: String,
    /// The manhole the survey entered the segment from, and the one it went towards.
    pub start_node: String,
    pub finish_node: String,
    /// By the flow (the profile's `flow`): equal to start/finish when surveying downstream.
    pub upstream_manhole: String,
    pub downstream_manhole: String,
    /// None when the profile does not say which way the sewage flows.
    pub direction: Option<SurveyDirection>,
    pub diameter_mm: f64,
    pub material: Option<String>,
    pub joint_length_m: Option<f64>,
    /// Chainage of the start node, m (observation distances are from here).
    pub start_chainage_m: f64,
    /// Manhole to manhole, from the profile, m.
    pub length_m: f64,
    /// How far the survey went in this segment, m.
    pub length_surveyed_m: f64,
    /// `YYYY-MM-DD` and `HH:MM:SS` of the survey's start (the log header's UTC time).
    pub date: String,
    pub time: String,
    pub operator: Option<String>,
    pub profile: String,
}

/// Who made an observation.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ObservationSource {
    /// A survey start or finish at a node, made by the report from the log.
    Node,
    /// The defect detector, with its confidence (0–1).
    Detector { class: String, confidence: f64 },
    /// Entered by the operator.
    Operator,
}

/// Start or finish of a defect that runs along the pipe; `number` pairs them (S01 … F01).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ContinuousMark {
    pub finish: bool,
    pub number: u32,
}

impl ContinuousMark {
    /// EN 13508-2 style: `S01`, `F01`.
    pub fn code(self) -> String {
        format!("{}{:02}", if self.finish { 'F' } else { 'S' }, self.number)
    }
}

/// One row of a segment's observation table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Observation {
    /// Longitudinal position from the start node, m.
    pub distance_m: f64,
    /// The same position as a pipe chainage, m.
    pub chainage_m: f64,
    /// The code in the report's standard, and its name from the code table.
    pub code: String,
    pub name: String,
    /// Characterisation letters that came with the log's code (EN: `BABA` → `A`).
    pub characterisation1: Option<String>,
    pub characterisation2: Option<String>,
    /// Clock position, hours 1–12 (12 = crown).
    pub clock_from: Option<u8>,
    pub clock_to: Option<u8>,
    pub at_joint: bool,
    pub continuous: Option<ContinuousMark>,
    /// Intrusion into the bore, % of the diameter (quantification 1 where the log has it).
    pub intrusion_pct: Option<f64>,
    /// Camera-to-defect range when it was measured, m.
    pub range_m: Option<f64>,
    pub remark: Option<String>,
    /// The best view's image, as a path the report can open.
    pub snapshot: Option<String>,
    /// Seconds from the survey's start (the video counter).
    pub video_time_s: f64,
    pub frame: Option<u64>,
    pub source: ObservationSource,
}

impl Observation {
    /// `HH:MM:SS` of the video time.
    pub fn video_hms(&self) -> String {
        hms(self.video_time_s)
    }
}

/// `HH:MM:SS` of a number of seconds (negative is shown as zero).
pub fn hms(seconds: f64) -> String {
    let s = seconds.max(0.0).floor() as u64;
    format!("{:02}:{:02}:{:02}", s / 3600, (s / 60) % 60, s % 60)
}

/// A segment's report: header and observations in distance order.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentReport {
    pub header: SegmentHeader,
    pub observations: Vec<Observation>,
    /// Chainages of the joints counted in this segment (for the pipe strip), m.
    pub joints_m: Vec<f64>,
}

/// A manhole on the map, from the profile.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ManholePoint {
    pub id: String,
    pub chainage_m: f64,
    pub easting: Option<f64>,
    pub northing: Option<f64>,
    pub depth_m: Option<f64>,
}

/// One pose of the survey: estimated chainage against time, beside the odometry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrackPoint {
    pub t_s: f64,
    pub chainage_m: f64,
    pub odometry_m: Option<f64>,
    pub sigma_m: Option<f64>,
}

/// A manhole the localization met: recognised (and the correction it made) or passed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ManholeEvidence {
    pub id: String,
    pub t_s: f64,
    pub chainage_m: f64,
    pub correction_m: Option<f64>,
    pub how: Option<String>,
}

/// What the localization rested on.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct LocalizationEvidence {
    pub joints_detected: u64,
    /// Joints missed by the detector but plainly passed (inserted by odometry).
    pub joints_inserted: u64,
    pub joints_rejected: u64,
    pub manholes: Vec<ManholeEvidence>,
    /// Joint spacing learned from odometry when the profile did not give it, m.
    pub learned_joint_spacing_m: Option<f64>,
    pub frames: u64,
}

/// The whole report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub profile: String,
    pub standard: Standard,
    pub chainages: ChainageSource,
    /// The log header's `started_at` (RFC 3339) and the tool that wrote the log.
    pub started_at: String,
    pub log_tool: String,
    pub segments: Vec<SegmentReport>,
    pub manholes: Vec<ManholePoint>,
    /// The profile's map coordinate system of the manholes (`EPSG:N`).
    pub crs: Option<String>,
    pub track: Vec<TrackPoint>,
    pub evidence: LocalizationEvidence,
    /// Things the client should know that are not errors (a continuous defect with no
    /// finish logged, say).
    pub notes: Vec<String>,
}
