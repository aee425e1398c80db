//! The survey's defect stage: the detector on the frames it is due on, the tracker on its
//! detections with the estimator's chainage, one `defect` log line per finished track, a
//! snapshot of the track's best view written beside the log. The detector does not run on
//! every frame: a defect is in view for a metre or more of travel, so once every
//! [`Cadence::min_move_m`] of estimated travel (or every [`Cadence::max_frames`] frames when
//! the estimate stands still) sees it many times at a fraction of the cost.

use super::defect_track::{DefectEvent, DefectTracker, TrackGeometry, TrackParams};
use crate::estimate::round3;
use crate::perception::defects::{DefectDetector, DefectError};
use crate::profile::Profile;
use crate::survey::codes::CodeTable;
use crate::surveylog::{DefectView, DetectedDefect, Record};
use opencv::core::{Mat, Rect, Scalar, Vector};
use opencv::prelude::*;
use std::collections::HashMap;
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

pub struct DefectStage {
    detector: DefectDetector,
    tracker: Option<DefectTracker>,
    radius_m: f64,
    camera: crate::profile::Camera,
    codes: CodeTable,
    cadence: Cadence,
    last_run: Option<(u64, f64)>,
    /// Where snapshots go (a directory beside the log), and how the log names it.
    snapshots: Option<(PathBuf, String)>,
    /// The best view of each open track, as JPEG with its box drawn.
    best_jpeg: HashMap<u64, Vec<u8>>,
    pub logged: u64,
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
            codes: CodeTable::en13508_2(),
            cadence: Cadence::default(),
            last_run: None,
            snapshots,
            best_jpeg: HashMap::new(),
            logged: 0,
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

    fn records_of(&mut self, events: Vec<DefectEvent>) -> Vec<Record> {
        let mut out = Vec::new();
        for e in events {
            let jpeg = self.best_jpeg.remove(&e.track);
            out.push(self.record_of(&e, jpeg));
        }
        self.logged += out.len() as u64;
        out
    }

    fn record_of(&self, e: &DefectEvent, jpeg: Option<Vec<u8>>) -> Record {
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
            // The range is measured by the two-view stage, not here: null until then.
            depth_m: None,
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
                // Measured by the two-view stage when it runs; unknown until then.
                intrusion_pct: None,
                at_joint: None,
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
