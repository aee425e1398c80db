//! The survey's defect stage: the detector on the frames it is due on, the tracker on its
//! detections with the estimator's chainage, one `defect` log line per finished track, a
//! snapshot of the track's best view written beside the log. The detector does not run on
//! every frame: a defect is in view for a metre or more of travel, so once every
//! [`Cadence::min_move_m`] of estimated travel (or every [`Cadence::max_frames`] frames when
//! the estimate stands still) sees it many times at a fraction of the cost. When a track
//! ends, two of its views with parallax (`geometry::pair::choose`) are triangulated
//! (`geometry::two_view`) for the defect's range and intrusion; the grey frames this needs
//! are kept for the last [`FRAMES_KEPT`] detector runs only (bounded memory), and a defect
//! that cannot be ranged says why in its line.

use super::defect_track::{DefectEvent, DefectTracker, TrackGeometry, TrackParams};
use crate::estimate::round3;
use crate::perception::defects::{DefectDetector, DefectError};
use crate::perception::geometry::bore::{intrusion, wall_range_m, PipeAxis};
use crate::perception::geometry::pair::{self, PairFailure, PairParams, TrackView};
use crate::perception::geometry::two_view::{self, BoxMatching, TwoViewFailure, TwoViewParams};
use crate::perception::geometry::{CameraModel, PixelBox};
use crate::profile::Profile;
use crate::survey::codes::CodeTable;
use crate::surveylog::{
    DefectView, DetectedDefect, RangeFailure, RangeFailureKind, RangePairs, Record,
};
use opencv::core::{Mat, Rect, Scalar, Vector};
use opencv::prelude::*;
use std::collections::{HashMap, VecDeque};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// When the detector runs.
#[derive(Debug, Clone, Copy)]
pub struct Cadence {
    pub min_move_m: f64,
    pub max_frames: u64,
}

impl Default for Cadence {
    fn default() -> Self {
        // 5 cm: at 0.3 m/s and 10 frames/s about every other frame, 20+ views of a defect
        // between 2.5 m and 0.4 m ahead; 10 frames: a stopped robot still looks now and then.
        Cadence {
            min_move_m: 0.05,
            max_frames: 10,
        }
    }
}

/// At most this many views go into a defect line (evenly spread, the best always among
/// them): enough to pick two with parallax from, without lines of many kilobytes.
const MAX_VIEWS_LOGGED: usize = 24;

/// Grey frames kept for ranging, one per detector run: at the default cadence (5 cm) 64
/// runs are 3.2 m of travel, a track's whole life (seen from 2.5 m to 0.3 m ahead, ended
/// 1 m later), in 64 × 77 kB at 320×240.
pub const FRAMES_KEPT: usize = 64;

/// A defect's measured place, as its log line carries it.
#[derive(Debug, Clone, PartialEq)]
struct Ranged {
    range_m: f64,
    position_m: [f64; 3],
    frame: u64,
    second_frame: u64,
    intrusion_pct: Option<f64>,
    pairs: RangePairs,
}

pub struct DefectStage {
    detector: DefectDetector,
    tracker: Option<DefectTracker>,
    radius_m: f64,
    camera: crate::profile::Camera,
    /// The profile's ring detector parameters: the joint rings in view are masked out of
    /// the tracks the camera's motion is fitted to (`TwoViewParams::joint_mask`).
    joint_ring: crate::profile::RingParams,
    codes: CodeTable,
    cadence: Cadence,
    last_run: Option<(u64, f64)>,
    /// Where snapshots go (a directory beside the log), and how the log names it.
    snapshots: Option<(PathBuf, String)>,
    /// The best view of each open track, as JPEG with its box drawn.
    best_jpeg: HashMap<u64, Vec<u8>>,
    /// The grey frames of the last [`FRAMES_KEPT`] detector runs with their camera
    /// chainage, oldest first.
    frames: VecDeque<(u64, f64, Mat)>,
    pub logged: u64,
    /// Defects logged with a measured range.
    pub ranged: u64,
    pub runs: u64,
    pub time: Duration,
}

impl DefectStage {
    /// `log` is the survey log's path: snapshots go in `<log stem>.defects/` beside it.
    pub fn new(
        detector: DefectDetector,
        profile: &Profile,
        log: Option<&std::path::Path>,
    ) -> DefectStage {
        let snapshots = log.map(|p| {
            let stem = p.file_stem().map_or_else(
                || "survey".to_string(),
                |s| s.to_string_lossy().into_owned(),
            );
            let name = format!("{stem}.defects");
            (p.with_file_name(&name), name)
        });
        DefectStage {
            detector,
            tracker: None,
            radius_m: profile.pipe.diameter_mm / 2000.0,
            camera: profile.camera.clone(),
            joint_ring: profile.detection.ring.clone(),
            codes: CodeTable::en13508_2(),
            cadence: Cadence::default(),
            last_run: None,
            snapshots,
            best_jpeg: HashMap::new(),
            frames: VecDeque::new(),
            logged: 0,
            ranged: 0,
            runs: 0,
            time: Duration::ZERO,
        }
    }

    pub fn set_cadence(&mut self, c: Cadence) {
        self.cadence = c;
    }

    fn due(&self, frame: u64, chainage_m: f64) -> bool {
        match self.last_run {
            None => true,
            Some((f, z)) => {
                (chainage_m - z).abs() >= self.cadence.min_move_m
                    || frame.saturating_sub(f) >= self.cadence.max_frames
            }
        }
    }

    /// The tracker for frames of this size: the profile camera scaled to it.
    fn tracker_for(&mut self, image: &Mat) -> &mut DefectTracker {
        let (w, h) = (image.cols(), image.rows());
        let (cam, radius_m) = (&self.camera, self.radius_m);
        self.tracker.get_or_insert_with(|| {
            let s = w as f64 / cam.width.max(1) as f64;
            DefectTracker::new(
                TrackGeometry {
                    fy_px: cam.fy * s,
                    cx_px: cam.cx * s,
                    cy_px: cam.cy * s,
                    width: w,
                    height: h,
                    radius_m,
                },
                TrackParams::default(),
            )
        })
    }

    /// One frame: detect if due, track, and the `defect` lines of tracks that ended.
    pub fn process(
        &mut self,
        image: &Mat,
        frame: u64,
        t_s: f64,
        chainage_m: f64,
    ) -> Result<Vec<Record>, DefectError> {
        if !self.due(frame, chainage_m) {
            return Ok(Vec::new());
        }
        let started = Instant::now();
        self.last_run = Some((frame, chainage_m));
        let dets = self.detector.detect(image)?;
        self.keep_frame(image, frame, chainage_m)?;
        let update = self
            .tracker_for(image)
            .update(frame, t_s, chainage_m, &dets);
        for (track, bbox) in update.new_best {
            if self.snapshots.is_some() {
                self.best_jpeg.insert(track, snapshot_jpeg(image, &bbox)?);
            }
        }
        let records = self.records_of(update.finished);
        self.runs += 1;
        self.time += started.elapsed();
        Ok(records)
    }

    /// The source is exhausted: every open track becomes its event.
    pub fn finish(&mut self) -> Vec<Record> {
        let events = self
            .tracker
            .as_mut()
            .map(|t| t.finish())
            .unwrap_or_default();
        self.records_of(events)
    }

    /// A grey copy of a frame the detector ran on, the oldest dropped past [`FRAMES_KEPT`].
    fn keep_frame(&mut self, image: &Mat, frame: u64, chainage_m: f64) -> opencv::Result<()> {
        let grey = if image.channels() == 1 {
            image.try_clone()?
        } else {
            let mut g = Mat::default();
            opencv::imgproc::cvt_color_def(image, &mut g, opencv::imgproc::COLOR_BGR2GRAY)?;
            g
        };
        if self.frames.len() >= FRAMES_KEPT {
            self.frames.pop_front();
        }
        self.frames.push_back((frame, chainage_m, grey));
        Ok(())
    }

    fn frame(&self, frame: u64) -> Option<&Mat> {
        self.frames
            .iter()
            .find(|(f, _, _)| *f == frame)
            .map(|(_, _, m)| m)
    }

    /// The defect's range and intrusion from pairs of its views, or why not: every suitable
    /// pair ([`pair::candidates`], at most [`MAX_PAIRS`]) is measured, each vetted by the
    /// pipe ruler, and the survivors combined ([`combine`]).
    fn range(&self, e: &DefectEvent) -> Result<Ranged, RangeFailure> {
        let views: Vec<&super::defect_track::View> = e
            .views
            .iter()
            .filter(|v| self.frame(v.frame).is_some())
            .collect();
        let Some((w, h)) = self.frames.back().map(|(_, _, m)| (m.cols(), m.rows())) else {
            return Err(failure(
                RangeFailureKind::FramesGone,
                "no frames kept".into(),
            ));
        };
        let track: Vec<TrackView> = views
            .iter()
            .map(|v| TrackView {
                frame: v.frame,
                bbox: pixel_box(&v.bbox),
                chainage_m: v.camera_chainage_m,
            })
            .collect();
        let cam = CameraModel::of(&self.camera, w);
        let params = pair_params();
        let pairs = pair::candidates(&track, w, h, &params, MAX_PAIRS);
        if pairs.is_empty() {
            let why = match pair::choose(&track, w, h, &params) {
                Err(p) => p,
                Ok(_) => PairFailure::TooFewViews(track.len()),
            };
            let kind = match why {
                PairFailure::TooFewViews(_) if views.len() < e.views.len() => {
                    RangeFailureKind::FramesGone
                }
                _ => RangeFailureKind::NoPair,
            };
            return Err(failure(kind, why.to_string()));
        }
        let mut measured = Vec::new();
        let mut last = failure(RangeFailureKind::NoPair, "no pair tried".into());
        for pair in &pairs {
            let (a, b) = (&track[pair.first], &track[pair.second]);
            match self.measure_pair(a, b, pair.travelled_m, &cam) {
                Ok(m) => measured.push(m),
                Err(f) => last = f,
            }
        }
        if measured.is_empty() {
            return Err(last);
        }
        combine(measured, pairs.len(), self.radius_m)
    }

    /// Triangulate the defect from two of its views, and put the pipe ruler beside it.
    fn measure_pair(
        &self,
        a: &TrackView,
        b: &TrackView,
        travelled_m: f64,
        cam: &CameraModel,
    ) -> Result<PairRange, RangeFailure> {
        let (ga, gb) = match (self.frame(a.frame), self.frame(b.frame)) {
            (Some(ga), Some(gb)) => (ga, gb),
            _ => {
                return Err(failure(
                    RangeFailureKind::FramesGone,
                    "frames dropped".into(),
                ))
            }
        };
        let view = |grey, b: &TrackView| two_view::View {
            grey,
            bbox: Some(b.bbox),
        };
        // Every frame kept between the two: the camera's motion is composed of short steps
        // through them (`geometry::chain`).
        let between: Vec<two_view::Waypoint> = self
            .frames
            .iter()
            .filter(|(f, _, _)| *f > a.frame && *f < b.frame)
            .map(|(_, c, g)| two_view::Waypoint {
                grey: g,
                from_first_m: (c - a.chainage_m).abs(),
            })
            .collect();
        let p = two_view::measure_through(
            (view(ga, a), &between, view(gb, b)),
            cam,
            travelled_m,
            &TwoViewParams {
                matching: SURVEY_MATCHING,
                sway: SURVEY_SWAY,
                bore_radius_m: Some(self.radius_m),
                joint_mask: Some(self.joint_ring.clone()),
                ..TwoViewParams::default()
            },
        )
        .map_err(|f| failure(kind_of(&f), f.to_string()))?;
        // The pipe's axis runs along the direction the camera travelled, through the
        // camera's mount offset (profile `camera.mount_offset_m`).
        let [right_m, below_m] = self.camera.mount_offset_m;
        let axis = PipeAxis {
            direction: p.motion_dir,
            ..PipeAxis::camera_parallel(right_m, below_m)
        };
        let ruler_m = wall_range_m(&axis, &p.position_m, self.radius_m);
        let intrusion_pct =
            intrusion(&p.points_m, &axis, 2.0 * self.radius_m).map(|i| i.percent_of_diameter);
        Ok(PairRange {
            ahead_m: p.position_m.dot(&p.motion_dir) + a.chainage_m,
            position_m: p.position_m,
            along: p.motion_dir,
            frame: a.frame,
            second_frame: b.frame,
            intrusion_pct,
            ruler_m,
        })
    }

    fn records_of(&mut self, events: Vec<DefectEvent>) -> Vec<Record> {
        let mut out = Vec::new();
        for e in events {
            let jpeg = self.best_jpeg.remove(&e.track);
            let ranged = self.range(&e);
            if ranged.is_ok() {
                self.ranged += 1;
            }
            out.push(self.record_of(&e, jpeg, ranged));
        }
        self.logged += out.len() as u64;
        out
    }

    fn record_of(
        &self,
        e: &DefectEvent,
        jpeg: Option<Vec<u8>>,
        ranged: Result<Ranged, RangeFailure>,
    ) -> Record {
        let class = self.detector.classes().classes.get(e.class_id);
        let name = class.map_or_else(|| format!("class{}", e.class_id), |c| c.name.clone());
        let code = class.map_or_else(String::new, |c| c.en13508.clone());
        let continuous = self.codes.lookup(&code).is_ok_and(|c| c.continuous);
        let snapshot = jpeg.and_then(|bytes| self.write_snapshot(e, &bytes));
        let b = |bb: &crate::perception::defects::decode::BoxPx| {
            [bb.x0, bb.y0, bb.x1, bb.y1].map(|v| (v as f64 * 10.0).round() / 10.0)
        };
        let step = e.views.len().div_ceil(MAX_VIEWS_LOGGED).max(1);
        let views = e
            .views
            .iter()
            .enumerate()
            .filter(|(i, v)| i % step == 0 || v.frame == e.best.frame)
            .map(|(_, v)| DefectView {
                frame: v.frame,
                chainage_m: round3(v.camera_chainage_m),
                bbox: b(&v.bbox),
                confidence: round3(v.confidence as f64),
            })
            .collect();
        Record::Defect {
            frame: e.best.frame,
            t_s: e.best.t_s,
            class: name,
            confidence: round3(e.best.confidence as f64),
            chainage_m: round3(e.chainage_m),
            depth_m: ranged.as_ref().ok().map(|r| r.range_m),
            code,
            clock: Some((e.clock_h * 10.0).round() / 10.0),
            source: None,
            remark: None,
            continuous: None,
            detected: Box::new(DetectedDefect {
                pacp: class.map(|c| c.pacp.clone()),
                bbox: Some(b(&e.best.bbox)),
                start_chainage_m: continuous.then(|| round3(e.start_m)),
                finish_chainage_m: continuous.then(|| round3(e.finish_m)),
                snapshot,
                views,
                intrusion_pct: ranged.as_ref().ok().and_then(|r| r.intrusion_pct),
                at_joint: None,
                position_m: ranged.as_ref().ok().map(|r| r.position_m),
                range_frame: ranged.as_ref().ok().map(|r| r.frame),
                range_second_frame: ranged.as_ref().ok().map(|r| r.second_frame),
                range_pairs: ranged.as_ref().ok().map(|r| r.pairs.clone()),
                range_failure: ranged.err(),
            }),
        }
    }

    /// Write the best view's snapshot; its path as the log names it (None if it could not
    /// be written: the defect is logged all the same, and the log says why in a warning).
    fn write_snapshot(&self, e: &DefectEvent, jpeg: &[u8]) -> Option<String> {
        let (dir, name) = self.snapshots.as_ref()?;
        let file = format!("defect-{:06}-{}.jpg", e.best.frame, e.track);
        let written =
            std::fs::create_dir_all(dir).and_then(|_| std::fs::write(dir.join(&file), jpeg));
        match written {
            Ok(()) => Some(format!("{name}/{file}")),
            Err(err) => {
                tracing::warn!("defect snapshot {}: {err}", dir.join(&file).display());
                None
            }
        }
    }
}

/// The pairs a track is ranged from: 0.1–0.5 m apart with the box grown ×1.08–×1.6
/// (below, too little parallax; beyond, the defect's look changes past matching).
fn pair_params() -> PairParams {
    PairParams {
        min_baseline_m: 0.1,
        max_baseline_m: 0.5,
        max_growth: 1.6,
        ..PairParams::default()
    }
}

/// How the survey matches a box's points: the epipolar search, with the frame's tracks
/// unzoomed by the wall's prediction (the profile's radius) and the sway fit below.
/// Measured on the seed-21 survey (docs/defects-geometry.md, 2026-12-22): the ORB chain
/// (R = I) ranged 2 of 6 within the test's tolerance and read the obstacle's and settled
/// deposit's intrusion as 0 % (the renderer raises them 12.5 / 12.2 % of D off the invert);
/// this chain ranges more of them and reads 11.4 / 15.6 %.
const SURVEY_MATCHING: BoxMatching = BoxMatching::Epipolar;

/// The camera's sway (0.1–0.3° between views on the synthetic rig) is fitted with the
/// direction of travel.
const SURVEY_SWAY: bool = true;

/// Pairs measured per track at most: each costs two ORB passes over the whole frame, or
/// with frames between its views a Lucas–Kanade pass per step of about 0.15 m.
pub const MAX_PAIRS: usize = 8;

/// A pair's range this far beyond the pipe ruler's (the wall along the same line of sight)
/// puts the defect outside the pipe: the pair is refused.
const RULER_TOLERANCE: f64 = 0.15;

/// Pairs agree when their places along the pipe lie within this fraction of the range of
/// the combined median; fewer than half agreeing refuses the defect.
const PAIR_AGREEMENT: f64 = 0.10;

/// One pair's measurement, in terms that compare across pairs.
#[derive(Debug, Clone)]
struct PairRange {
    /// The defect's place along the direction of travel: the camera's chainage at the
    /// first view plus the point's distance ahead of it, metres.
    ahead_m: f64,
    /// In the first view's camera frame, m; `along` the direction of travel there.
    position_m: nalgebra::Vector3<f64>,
    along: nalgebra::Vector3<f64>,
    frame: u64,
    second_frame: u64,
    intrusion_pct: Option<f64>,
    /// The pipe ruler along the same line of sight, m.
    ruler_m: Option<f64>,
}

/// The pairs' measurements combined: those beyond the wall refused (the ruler), the median
/// of the rest's places along the pipe, the pairs that agree with it counted; refused when
/// fewer than half agree. Reported in the camera frame of the pair nearest the median,
/// moved along its line of travel to the median place.
fn combine(measured: Vec<PairRange>, tried: usize, radius_m: f64) -> Result<Ranged, RangeFailure> {
    let n_measured = measured.len();
    let inside: Vec<PairRange> = measured
        .into_iter()
        .filter(|m| {
            m.ruler_m
                .is_none_or(|r| m.position_m.norm() <= r * (1.0 + RULER_TOLERANCE))
        })
        .collect();
    if inside.is_empty() {
        return Err(failure(
            RangeFailureKind::BeyondWall,
            format!(
                "all {n_measured} ranged pairs put the defect more than {:.0} % beyond the \
                 pipe wall (R = {radius_m} m) along its line of sight",
                RULER_TOLERANCE * 100.0
            ),
        ));
    }
    let mut aheads: Vec<f64> = inside.iter().map(|m| m.ahead_m).collect();
    aheads.sort_by(f64::total_cmp);
    let median = aheads[aheads.len() / 2];
    let reference = inside
        .iter()
        .min_by(|a, b| {
            (a.ahead_m - median)
                .abs()
                .total_cmp(&(b.ahead_m - median).abs())
        })
        .cloned()
        .ok_or_else(|| failure(RangeFailureKind::NoPair, "no pair".into()))?;
    let position = reference.position_m + reference.along * (median - reference.ahead_m);
    let range_m = position.norm();
    let agree: Vec<&PairRange> = inside
        .iter()
        .filter(|m| (m.ahead_m - median).abs() <= PAIR_AGREEMENT * range_m)
        .collect();
    if agree.len() * 2 < inside.len() {
        return Err(failure(
            RangeFailureKind::PairsDisagree,
            format!(
                "{} of {} pairs agree within {:.0} % of the range ({range_m:.2} m): places \
                 along the pipe {:.2}–{:.2} m",
                agree.len(),
                inside.len(),
                PAIR_AGREEMENT * 100.0,
                aheads[0],
                aheads[aheads.len() - 1]
            ),
        ));
    }
    let spread_m = agree
        .iter()
        .map(|m| (m.ahead_m - median).abs())
        .fold(0.0, f64::max);
    let mut intr: Vec<f64> = agree.iter().filter_map(|m| m.intrusion_pct).collect();
    intr.sort_by(f64::total_cmp);
    let ruler = reference
        .ruler_m
        .map(|r| r * range_m / reference.position_m.norm());
    Ok(Ranged {
        range_m: round3(range_m),
        position_m: [position.x, position.y, position.z].map(round3),
        frame: reference.frame,
        second_frame: reference.second_frame,
        intrusion_pct: intr.get(intr.len() / 2).map(|v| (v * 10.0).round() / 10.0),
        pairs: RangePairs {
            tried: tried as u64,
            ranged: n_measured as u64,
            agreeing: agree.len() as u64,
            spread_m: round3(spread_m),
            ruler_range_m: ruler.map(round3),
        },
    })
}

fn failure(kind: RangeFailureKind, message: String) -> RangeFailure {
    RangeFailure { kind, message }
}

fn kind_of(f: &TwoViewFailure) -> RangeFailureKind {
    match f {
        TwoViewFailure::BadInput(_) => RangeFailureKind::BadInput,
        TwoViewFailure::NoBaseline { .. } => RangeFailureKind::NoBaseline,
        TwoViewFailure::TooFewEdges { .. } => RangeFailureKind::TooFewEdges,
        TwoViewFailure::TooFewMatches { .. } => RangeFailureKind::TooFewMatches,
        TwoViewFailure::TooFewInliers { .. } => RangeFailureKind::TooFewInliers,
        TwoViewFailure::DegenerateMotion(_) => RangeFailureKind::DegenerateMotion,
        TwoViewFailure::BehindCamera { .. } => RangeFailureKind::BehindCamera,
        TwoViewFailure::OpenCv(_) => RangeFailureKind::OpenCv,
    }
}

fn pixel_box(b: &crate::perception::defects::decode::BoxPx) -> PixelBox {
    PixelBox::new(
        b.x0 as f64,
        b.y0 as f64,
        (b.x1 - b.x0) as f64,
        (b.y1 - b.y0) as f64,
    )
}

/// The frame as JPEG with the defect's box drawn in.
fn snapshot_jpeg(
    image: &Mat,
    b: &crate::perception::defects::decode::BoxPx,
) -> opencv::Result<Vec<u8>> {
    let mut img = image.try_clone()?;
    let r = Rect::new(
        b.x0 as i32,
        b.y0 as i32,
        b.width().max(1.0) as i32,
        b.height().max(1.0) as i32,
    );
    opencv::imgproc::rectangle(
        &mut img,
        r,
        Scalar::new(0.0, 0.0, 255.0, 0.0),
        1,
        opencv::imgproc::LINE_8,
        0,
    )?;
    let mut out = Vector::<u8>::new();
    opencv::imgcodecs::imencode(".jpg", &img, &mut out, &Vector::new())?;
    Ok(out.to_vec())
}
