//! The survey log (CONTRACT section 3): JSON Lines, one record per line, append-only and
//! crash-safe. This module owns the record types, the writer (whole lines, flushed as
//! written, fsync at events and at least once a second) and the reader used by replay,
//! `eval` and reports. It knows nothing of cameras, estimators or terminals.

mod reader;
mod shared;
mod writer;

pub use reader::{parse_log, read_log, LogReadError, SurveyLogContents};
pub use shared::LogHandle;
pub use writer::{default_log_path, new_default_log_path, LogSink, MemorySink, SurveyLogWriter};

use serde::{Deserialize, Serialize};

/// What moved the chainage estimate at a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Evidence {
    /// Start of the survey: the origin from the profile.
    Origin,
    /// A counted joint placed the estimate at a joint chainage.
    Joint,
    /// Odometry advanced the estimate between joints (re-scaled at the last joints).
    Odometry,
    /// The joint ring's image radius advanced the estimate (vision only).
    Ring,
    /// No fresh evidence: the estimate held or coasted at the last speed.
    Hold,
    /// The wall's image motion (visual odometry) advanced the estimate (no odometry).
    Visual,
    /// A recognised manhole snapped the estimate to its profile chainage.
    Manhole,
    /// The ring seen was the pipe's mouth at a manhole chamber (vision only): the camera
    /// is put where that mouth lies, by the profile's manhole chainage.
    ChamberMouth,
}

impl Evidence {
    /// How a person reads it ("by chamber mouth").
    pub fn label(self) -> &'static str {
        match self {
            Evidence::Origin => "origin",
            Evidence::Joint => "joint",
            Evidence::Odometry => "odometry",
            Evidence::Ring => "ring",
            Evidence::Hold => "hold",
            Evidence::Visual => "visual odometry",
            Evidence::Manhole => "manhole",
            Evidence::ChamberMouth => "chamber mouth",
        }
    }
}

/// One line of the log. `type` is the tag; unknown types read back as [`Record::Other`].
/// What a `defect` line from the detector carries beyond CONTRACT section 3's fields: the
/// PACP code, the best view's box (image pixels, x0 y0 x1 y1), the chainages where a
/// continuous defect starts and finishes, the snapshot's path (relative to the log's
/// directory) and the views it was seen in (for ranging it from two of them later).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct DetectedDefect {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pacp: Option<String>,
    #[serde(default, rename = "box", skip_serializing_if = "Option::is_none")]
    pub bbox: Option<[f64; 4]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_chainage_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finish_chainage_m: Option<f64>,
    /// The best view's image file, relative to the log's directory (or absolute).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub snapshot: Option<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub views: Vec<DefectView>,
    /// How far the defect intrudes into the bore, % of the diameter.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intrusion_pct: Option<f64>,
    /// The defect lies at a pipe joint (when the detector or operator says so; reports
    /// otherwise judge it from the joints counted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at_joint: Option<bool>,
    /// The two-view measurement's result: the defect in the camera frame of `range_frame`
    /// (x right, y down, z forward, m), when measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_m: Option<[f64; 3]>,
    /// The frame whose camera `depth_m` and `position_m` are measured from, and the other
    /// frame of the pair.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range_frame: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range_second_frame: Option<u64>,
    /// How the range was combined from pairs of views, and the pipe ruler beside it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range_pairs: Option<RangePairs>,
    /// Why the defect was not ranged (depth_m, position_m and intrusion_pct are then null).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range_failure: Option<RangeFailure>,
}

/// A defect's range from several pairs of views: how many pairs were tried, ranged and
/// agree with the median (the reported range is the median's), the largest distance of an
/// agreeing pair's place from it along the pipe (m), and the pipe ruler's range along the
/// same line of sight (where it meets the wall; a defect reaching into the bore is nearer).
/// `depth_m` is always the two-view range; the ruler only vets it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RangePairs {
    pub tried: u64,
    pub ranged: u64,
    pub agreeing: u64,
    pub spread_m: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ruler_range_m: Option<f64>,
}

/// Why a defect has no measured position: a kind a script can switch on, and the words.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RangeFailure {
    pub kind: RangeFailureKind,
    pub message: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RangeFailureKind {
    /// No two views of the track suit triangulation (too few whole views, or no parallax).
    NoPair,
    /// The chosen views' frames were no longer kept (the track outlived the frame store).
    FramesGone,
    NoBaseline,
    TooFewEdges,
    TooFewMatches,
    TooFewInliers,
    DegenerateMotion,
    BehindCamera,
    /// Every ranged pair put the defect beyond the pipe wall (the pipe ruler's vet).
    BeyondWall,
    /// The pairs' ranges disagree beyond their agreement tolerance.
    PairsDisagree,
    BadInput,
    OpenCv,
}

/// One frame a detected defect was seen in: the frame, the camera's chainage then, the box.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DefectView {
    pub frame: u64,
    pub chainage_m: f64,
    #[serde(rename = "box")]
    pub bbox: [f64; 4],
    pub confidence: f64,
}

/// A joint ring in image pixels, as a pose line carries it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RingSeen {
    pub cx: f64,
    pub cy: f64,
    pub r: f64,
}

fn is_false(b: &bool) -> bool {
    !*b
}

/// What perception told the estimator at a frame, on the pose line, so that `relocalize`
/// re-runs the estimation from the log alone (every input recorded).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Seen {
    /// Range to the ring in view from its image radius, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ring_m: Option<f64>,
    /// That ring's grey level just inside over just outside (a chamber's mouth reads dark).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ring_inside: Option<f64>,
    /// The ring lies in the counting band (J_k).
    #[serde(default, skip_serializing_if = "is_false")]
    pub in_band: bool,
    /// The windowed joint flag R_k, and its rising edge.
    #[serde(default, skip_serializing_if = "is_false")]
    pub joint_flag: bool,
    #[serde(default, skip_serializing_if = "is_false")]
    pub joint_edge: bool,
    /// The windowed manhole flag, its rising and falling edges.
    #[serde(default, skip_serializing_if = "is_false")]
    pub manhole_flag: bool,
    #[serde(default, skip_serializing_if = "is_false")]
    pub manhole_edge: bool,
    #[serde(default, skip_serializing_if = "is_false")]
    pub manhole_fall: bool,
    /// The manhole SVM's decision value, when a model is loaded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub manhole_score: Option<f64>,
    /// The visual odometry's step since the previous frame and its standard deviation, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vo_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vo_sd_m: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Record {
    Header {
        tool: String,
        version: String,
        profile: String,
        started_at: String,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        source: Option<String>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        detector: Option<String>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        model: Option<String>,
        /// The robot the survey drove: `"simulated"` (pipescout's built-in simulator) or
        /// `"hardware"`; absent when no robot was connected.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        robot: Option<String>,
        /// The frames' size (width, height) the survey worked with: the profile's camera
        /// size, or the frames' own when the profile gave none (so `relocalize` re-runs the
        /// estimator with the same camera).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        frame_size: Option<[u32; 2]>,
    },
    Pose {
        frame: u64,
        t_s: f64,
        chainage_m: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        evidence: Option<Evidence>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        segment: Option<String>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        from_upstream_m: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        odometry_m: Option<f64>,
        /// The joint ring seen in this frame (J_k), image pixels: replay draws it.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        ring: Option<RingSeen>,
        /// Standard deviation of the chainage estimate, m.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        sigma_m: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        seen: Option<Seen>,
    },
    Joint {
        frame: u64,
        t_s: f64,
        chainage_m: f64,
        count: u64,
        /// "detected", "inserted" (missed but plainly passed, by odometry).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        how: Option<String>,
    },
    /// Where the survey starts: the start node (a manhole) or a given chainage.
    Origin {
        frame: u64,
        t_s: f64,
        chainage_m: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        manhole: Option<String>,
    },
    JointRejected {
        frame: u64,
        t_s: f64,
        reason: String,
    },
    Manhole {
        frame: u64,
        t_s: f64,
        id: String,
        chainage_m: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        correction_m: Option<f64>,
        /// "recognised" (the classifier saw its chamber) or "passed" (the estimate went
        /// past it without a recognition).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        how: Option<String>,
    },
    Defect {
        frame: u64,
        t_s: f64,
        class: String,
        confidence: f64,
        chainage_m: f64,
        depth_m: Option<f64>,
        code: String,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        clock: Option<f64>,
        /// Who found it: `"operator"` for an observation entered by hand (else the detector).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        source: Option<String>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        remark: Option<String>,
        /// A defect running along the pipe: `"start"` or `"finish"` of it.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        continuous: Option<String>,
        /// What the detector adds (nothing on an operator's line); boxed, as most
        /// records are not defects.
        #[serde(flatten)]
        detected: Box<DetectedDefect>,
    },
    /// The estimate was lost and a ring that looks like a chamber's mouth re-placed part
    /// of it there (estimate::relocate): the manhole whose chamber it is, the estimate
    /// after, how far it moved, and the share of the hypotheses drawn afresh.
    Relocated {
        frame: u64,
        t_s: f64,
        manhole: String,
        chainage_m: f64,
        correction_m: f64,
        share: f64,
    },
    /// The estimator learned the joint spacing from odometry (the profile did not give it).
    JointSpacing {
        frame: u64,
        joint_spacing_m: f64,
        from_joints: u64,
    },
    FrameSkipped {
        frame: u64,
        reason: String,
    },
    /// A command sent to, or refused by, the safety gate; a device fault; an operator action.
    Command {
        t_s: f64,
        device: String,
        command: String,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        detail: Option<String>,
    },
    Refused {
        t_s: f64,
        device: String,
        command: String,
        reason: String,
    },
    Fault {
        t_s: f64,
        device: String,
        fault: String,
    },
    Actuators {
        t_s: f64,
        state: serde_json::Value,
    },
    Operator {
        t_s: f64,
        action: String,
    },
    /// The outcome of the cleaning workflow at a defect (`crate::hw::cleaning`): the defect by
    /// its frame, class, code and chainage; `outcome` is `cleaned` or `abandoned`.
    Cleaning {
        t_s: f64,
        defect_frame: u64,
        class: String,
        code: String,
        chainage_m: f64,
        outcome: String,
        tool: String,
        duration_s: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        reason: Option<String>,
    },
    Summary {
        frames: u64,
        joints: u64,
        manholes: u64,
        defects: u64,
        /// Of `defects`, how many carry a measured range (absent without a detector).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        defects_ranged: Option<u64>,
        final_chainage_m: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        joint_spacing_m: Option<f64>,
    },
    /// This log was made by `pipescout relocalize` from another: every chainage is the
    /// smoothed estimate (all the survey's evidence, before and after each frame).
    Smoothed {
        from_log: String,
        method: String,
        frames: u64,
        mean_shift_m: f64,
        max_shift_m: f64,
    },
    #[serde(other)]
    Other,
}

impl Record {
    /// A pose line with only its frame, time and chainage, every optional field absent (as
    /// replays and tests build them).
    pub fn pose(frame: u64, t_s: f64, chainage_m: f64) -> Record {
        Record::Pose {
            frame,
            t_s,
            chainage_m,
            evidence: None,
            segment: None,
            from_upstream_m: None,
            odometry_m: None,
            ring: None,
            sigma_m: None,
            seen: None,
        }
    }

    /// Events are fsynced at once; poses ride on the once-a-second sync.
    pub fn is_event(&self) -> bool {
        !matches!(self, Record::Pose { .. } | Record::Actuators { .. })
    }
}
