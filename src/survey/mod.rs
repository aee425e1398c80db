//! The survey pipeline: frame → perception → windowing → estimator → log records. A
//! [`Pipeline`] processes one frame at a time and returns what to log and show; the
//! headless runner ([`run_headless`]) drives it from a source into a survey log. Views (TUI,
//! progress, reports) only consume what it returns.

use crate::estimate::window::{WindowedJointDetector, WindowedManholeDetector};
use crate::estimate::{round1, round3, Estimate, Estimator, Observation};
use crate::perception::model::Model;
use crate::perception::{Circle, FramePerception, Geometry, Perceiver, PerceptionError};
use crate::profile::{DetectorKind, Profile};
use crate::source::{Frame, FrameSource, RunRecorder};
use crate::surveylog::Record;
use std::io::IsTerminal;
use std::time::Instant;

pub mod codes;
pub mod defect_stage;
pub mod defect_track;
pub mod overlay;
pub mod session;
pub mod stages;
pub use session::{Flow, Session, SessionClock, SessionEvent};
pub use stages::StageTimes;

/// What one frame produced.
#[derive(Debug, Clone)]
pub struct FrameOutput {
    pub frame: u64,
    pub t_s: f64,
    pub estimate: Estimate,
    pub perception: FramePerception,
    pub joint_flag: bool,
    pub manhole_flag: bool,
    /// The records to append to the survey log, in order (the pose line last).
    pub records: Vec<Record>,
}

/// To 0.1 mm: a visual step is a few centimetres.
fn round4(v: f64) -> f64 {
    (v * 1e4).round() / 1e4
}

/// The pose line's record of what the estimator was told.
pub fn seen_of(ob: &Observation, manhole_score: Option<f64>) -> crate::surveylog::Seen {
    crate::surveylog::Seen {
        ring_m: ob.ring_distance_m,
        ring_inside: ob.ring_inside,
        in_band: ob.ring_in_band,
        joint_flag: ob.joint_flag,
        joint_edge: ob.joint_edge,
        manhole_flag: ob.manhole_flag,
        manhole_edge: ob.manhole_edge,
        manhole_fall: ob.manhole_fall,
        manhole_score: manhole_score.map(round3),
        vo_m: ob.visual_step_m,
        vo_sd_m: ob.visual_sd_m,
    }
}

/// The observation a pose line records (the inverse of [`seen_of`]).
pub fn observation_of(
    frame: u64,
    t_s: f64,
    odometry_m: Option<f64>,
    seen: &crate::surveylog::Seen,
) -> Observation {
    Observation {
        frame,
        t_s,
        odometry_m,
        joint_edge: seen.joint_edge,
        joint_flag: seen.joint_flag,
        ring_distance_m: seen.ring_m,
        ring_inside: seen.ring_inside,
        ring_in_band: seen.in_band,
        manhole_edge: seen.manhole_edge,
        manhole_fall: seen.manhole_fall,
        manhole_flag: seen.manhole_flag,
        visual_step_m: seen.vo_m,
        visual_sd_m: seen.vo_sd_m,
    }
}

pub struct Pipeline {
    perceiver: Perceiver,
    joints: WindowedJointDetector,
    manholes: WindowedManholeDetector,
    estimator: Estimator,
    detector: DetectorKind,
    pub frames: u64,
    pub joints_counted: u64,
    pub manholes_recognised: u64,
    pub last_chainage_m: f64,
    last_t_s: f64,
    /// The last frame processed.
    last_frame: u64,
    estimator_time: std::time::Duration,
    defects: Option<defect_stage::DefectStage>,
    /// The estimator weighs the visual step with odometry too (else it is not computed where
    /// odometry is read).
    visual_with_odometry: bool,
}

impl Pipeline {
    pub fn new(
        profile: &Profile,
        model: Option<&Model>,
        detector: DetectorKind,
    ) -> Result<Pipeline, PerceptionError> {
        Ok(Pipeline {
            perceiver: Perceiver::new(profile, model, detector)?,
            joints: WindowedJointDetector::new(&profile.detection.window),
            manholes: WindowedManholeDetector::new(&profile.detection.manhole),
            estimator: Estimator::new(profile),
            detector,
            frames: 0,
            joints_counted: 0,
            manholes_recognised: 0,
            last_chainage_m: profile.start_chainage_m(),
            last_t_s: 0.0,
            last_frame: 0,
            estimator_time: std::time::Duration::ZERO,
            defects: None,
            visual_with_odometry: profile.estimator.visual_with_odometry,
        })
    }

    /// Also find defects, with this stage (detector, tracker, snapshots).
    pub fn with_defects(mut self, stage: defect_stage::DefectStage) -> Pipeline {
        self.defects = Some(stage);
        self
    }

    /// The defect stage's figures: lines logged, detector runs, time spent.
    pub fn defect_stage(&self) -> Option<&defect_stage::DefectStage> {
        self.defects.as_ref()
    }

    /// The source is exhausted: the manholes the estimate more likely reached than not
    /// (see [`Estimator::finish`]), none when no frame was processed.
    pub fn finish_estimate(&mut self) -> Vec<Record> {
        if self.frames == 0 {
            return Vec::new();
        }
        let recs = self.estimator.finish(self.last_frame, self.last_t_s);
        self.count_events(&recs);
        recs
    }

    /// Joints and manholes (recognised or passed) for the summary, counted the same way
    /// during the survey and at its end.
    fn count_events(&mut self, recs: &[Record]) {
        for r in recs {
            match r {
                Record::Joint { .. } => self.joints_counted += 1,
                Record::Manhole { .. } => self.manholes_recognised += 1,
                _ => {}
            }
        }
    }

    /// The source is exhausted: the `defect` lines of the tracks still open.
    pub fn finish_defects(&mut self) -> Vec<Record> {
        self.defects
            .as_mut()
            .map(|d| d.finish())
            .unwrap_or_default()
    }

    pub fn detector(&self) -> DetectorKind {
        self.detector
    }

    pub fn process(&mut self, frame: &Frame) -> Result<FrameOutput, PerceptionError> {
        let mut records = Vec::new();
        self.perceiver
            .want_visual_step(frame.odometry_m.is_none() || self.visual_with_odometry);
        let perception = match &frame.image {
            Some(img) => self.perceiver.perceive(img)?,
            None => {
                records.push(Record::FrameSkipped {
                    frame: frame.index,
                    reason: frame.problem.clone().unwrap_or_else(|| "no image".into()),
                });
                FramePerception::default()
            }
        };
        let mut out = self.process_perception(
            frame.index,
            frame.t_s,
            frame.odometry_m,
            perception,
            records,
        );
        if let (Some(stage), Some(img)) = (self.defects.as_mut(), frame.image.as_ref()) {
            let found = stage
                .process(img, frame.index, frame.t_s, out.estimate.chainage_m)
                .map_err(|e| PerceptionError::Defects(e.to_string()))?;
            // Before the pose line, which stays last.
            let at = out.records.len().saturating_sub(1);
            out.records.splice(at..at, found);
        }
        Ok(out)
    }

    /// The part after perception; `tune` replays cached perceptions through it.
    pub fn process_perception(
        &mut self,
        frame: u64,
        t_s: f64,
        odometry_m: Option<f64>,
        perception: FramePerception,
        mut records: Vec<Record>,
    ) -> FrameOutput {
        let started = Instant::now();
        let det: Option<Circle> = perception.joint.then_some(perception.circle).flatten();
        let (joint_flag, joint_edge) = self.joints.update(det);
        let (manhole_flag, manhole_edge, manhole_fall) =
            self.manholes.update_from_score(perception.manhole_score);
        let ob = Observation {
            frame,
            t_s,
            odometry_m,
            joint_edge,
            joint_flag,
            ring_distance_m: perception.ring_distance_m.map(round3),
            ring_inside: perception.ring_inside.map(round3),
            ring_in_band: perception.joint,
            manhole_edge,
            manhole_fall,
            manhole_flag,
            // Rounded as the log records them, so relocalize re-runs on the same inputs.
            visual_step_m: perception.visual_step.map(|v| round4(v.step_m)),
            visual_sd_m: perception.visual_step.map(|v| round4(v.sd_m)),
        };
        let (estimate, recs) = self.estimator.update(&ob);
        self.count_events(&recs);
        records.extend(recs);
        records.push(Record::Pose {
            frame,
            t_s,
            chainage_m: round3(estimate.chainage_m),
            evidence: Some(estimate.evidence),
            segment: Some(format!("{}-{}", estimate.upstream, estimate.downstream)),
            from_upstream_m: Some(round3(estimate.from_upstream_m)),
            odometry_m,
            ring: det.map(|c| crate::surveylog::RingSeen {
                cx: round1(c.cx),
                cy: round1(c.cy),
                r: round1(c.r),
            }),
            sigma_m: Some(round3(estimate.sigma_m)),
            seen: Some(seen_of(&ob, perception.manhole_score)),
        });
        self.frames += 1;
        self.last_chainage_m = estimate.chainage_m;
        self.last_t_s = t_s;
        self.last_frame = frame;
        self.estimator_time += started.elapsed();
        FrameOutput {
            frame,
            t_s,
            estimate,
            perception,
            joint_flag,
            manhole_flag,
            records,
        }
    }

    /// Time spent so far in perception and in the estimator (the session adds the rest).
    pub fn stage_times(&self) -> StageTimes {
        StageTimes {
            perception: self.perceiver.times(),
            estimator: self.estimator_time,
            ..StageTimes::default()
        }
    }

    /// The time of the last frame processed.
    pub fn last_t_s(&self) -> f64 {
        self.last_t_s
    }

    pub fn summary(&self) -> Record {
        Record::Summary {
            frames: self.frames,
            joints: self.joints_counted,
            manholes: self.manholes_recognised,
            defects: self.defects.as_ref().map_or(0, |d| d.logged),
            defects_ranged: self.defects.as_ref().map(|d| d.ranged),
            final_chainage_m: round3(self.last_chainage_m),
            joint_spacing_m: None,
        }
    }
}

pub fn header(
    profile: &Profile,
    source: &str,
    detector: DetectorKind,
    model: Option<&str>,
) -> Record {
    Record::Header {
        tool: "pipescout".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        profile: profile.pipe.name.clone(),
        started_at: chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Millis, true),
        source: Some(source.to_string()),
        detector: Some(format!("{detector:?}").to_lowercase()),
        model: model.map(str::to_string),
        robot: None,
        frame_size: Some([profile.camera.width, profile.camera.height]),
    }
}

/// Totals of a finished headless survey.
#[derive(Debug, Clone)]
pub struct SurveySummary {
    pub frames: u64,
    pub joints: u64,
    pub manholes: u64,
    /// `defect` lines the detector logged.
    pub defects: u64,
    pub final_chainage_m: f64,
    pub seconds: f64,
    /// A terminating signal that ended the survey early (`SIGTERM`, …), if one did.
    pub ended_by: Option<String>,
    /// Where the survey thread's time went.
    pub stages: StageTimes,
}

/// A headless survey that drives the robot: forward at `wheel_rpm` from the first frame,
/// frames taken at the recording's own pace, the operator heartbeat sent with each. The
/// robot is commanded once: if anything stops it (a fault, a freeze) it stays stopped.
pub struct HeadlessDrive {
    pub robot: std::sync::Arc<crate::hw::Robot>,
    pub exit: crate::hw::exit::ExitRequest,
    pub wheel_rpm: f64,
}

/// What a headless survey does besides surveying.
#[derive(Default)]
pub struct HeadlessOptions {
    /// Also store every frame received as a recorded run.
    pub recorder: Option<RunRecorder>,
    pub drive: Option<HeadlessDrive>,
    pub inject: Option<InjectedFailure>,
    /// Find defects with this detector.
    pub defects: Option<crate::perception::defects::DefectDetector>,
    /// No progress on stderr even when it is a terminal.
    pub quiet: bool,
}

/// A failure made on purpose at a frame, to test that every way out stops the robot
/// (`survey --inject-failure`, hidden from the help).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InjectedFailure {
    Panic(u64),
    Error(u64),
}

impl std::str::FromStr for InjectedFailure {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (kind, at) = s
            .split_once('@')
            .ok_or_else(|| format!("{s:?}: expected panic@FRAME or error@FRAME"))?;
        let at: u64 = at
            .parse()
            .map_err(|_| format!("{s:?}: {at:?} is not a frame number"))?;
        match kind {
            "panic" => Ok(InjectedFailure::Panic(at)),
            "error" => Ok(InjectedFailure::Error(at)),
            _ => Err(format!("{s:?}: {kind:?} is not panic or error")),
        }
    }
}

/// Run a survey without a terminal UI: a [`Session`] whose consumer prints progress on
/// stderr when it is a terminal. With `drive`, the robot is driven along (see
/// [`HeadlessDrive`]); stopping it at the end is the caller's [`crate::hw::exit::LiveRobot`].
pub fn run_headless(
    profile: &Profile,
    model: Option<(&Model, &str)>,
    detector: DetectorKind,
    source: &mut dyn FrameSource,
    log: &crate::surveylog::LogHandle,
    opts: HeadlessOptions,
) -> anyhow::Result<SurveySummary> {
    let total = source.len_hint();
    let tty = !opts.quiet && std::io::stderr().is_terminal();
    let start = Instant::now();
    let mut last_progress = Instant::now();
    let (robot, exit, drive_rpm) = match opts.drive {
        Some(d) => (Some(d.robot), Some(d.exit), Some(d.wheel_rpm)),
        None => (None, None, None),
    };
    let pace = drive_rpm.is_some();
    // Nothing but the pipeline looks at the picture: decode straight to grey, reduced
    // when the frames are twice the working width or more. The defect detector wants
    // colour, and so does a recording with the overlay burnt in.
    if opts.defects.is_none() && !opts.recorder.as_ref().is_some_and(|r| r.burns_overlay()) {
        source.want_grey_at_least(Geometry::for_profile(profile).width.max(0) as u32);
    }
    let session = Session {
        profile,
        model,
        detector,
        source,
        log: log.clone(),
        recorder: opts.recorder,
        pace,
        robot,
        drive_rpm,
        inject: opts.inject,
        clock: SessionClock::default(),
        stop: Default::default(),
        exit,
        defects: opts.defects,
    };
    let mut frames = 0u64;
    let summary = session.run(&mut |ev| {
        if let SessionEvent::Frame { output, .. } = ev {
            frames += 1;
            if tty && last_progress.elapsed().as_millis() >= 250 {
                last_progress = Instant::now();
                print_progress(frames, output.estimate.chainage_m, total, start);
            }
        }
        Flow::Continue
    });
    if tty {
        eprintln!();
    }
    summary
}

fn print_progress(frames: u64, chainage_m: f64, total: Option<u64>, start: Instant) {
    let fps = frames as f64 / start.elapsed().as_secs_f64().max(1e-9);
    let eta = total
        .map(|t| {
            format!(
                ", ETA {:.0} s",
                (t.saturating_sub(frames)) as f64 / fps.max(1e-9)
            )
        })
        .unwrap_or_default();
    eprint!(
        "\r  frame {frames}{}  {chainage_m:>8.2} m  {fps:.0} frames/s{eta}   ",
        total.map(|t| format!("/{t}")).unwrap_or_default(),
    );
}
