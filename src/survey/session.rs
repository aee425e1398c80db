//! One survey session: the only loop that reads frames. It owns source → pipeline → log,
//! the recorder and the robot link (pace, heartbeat, odometry, the headless drive), and
//! tells its consumer what happened through one callback of typed [`SessionEvent`]s. The
//! headless survey prints progress from them, the console forwards them to its channel;
//! both get the same log from the same run because the same code writes it.
//!
//! One clock: the session's origin is the first frame's time. A recording keeps its own
//! `t_s`; a live frame (camera) is stamped on the session clock; the robot's records are put
//! on the same clock ([`crate::hw::Robot::align_clock`]), and so are the console's operator
//! records ([`SessionClock`]). Replay seeks by `t_s` and lands where things happened.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::{header, FrameOutput, InjectedFailure, Pipeline, StageTimes, SurveySummary};
use crate::hw::exit::ExitRequest;
use crate::hw::{OperatorCommand, Robot, Verdict};
use crate::perception::model::Model;
use crate::profile::{DetectorKind, Profile};
use crate::source::{Frame, FramePlace, FrameSource, RunRecorder};
use crate::surveylog::{LogHandle, Record};

/// The survey's clock: seconds on the timeline of the log.
#[derive(Clone)]
pub struct SessionClock {
    origin: Arc<Mutex<Instant>>,
}

impl Default for SessionClock {
    fn default() -> Self {
        SessionClock {
            origin: Arc::new(Mutex::new(Instant::now())),
        }
    }
}

impl SessionClock {
    pub fn now_s(&self) -> f64 {
        self.origin
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .elapsed()
            .as_secs_f64()
    }

    /// Make "now" read `t_s`.
    fn set_now(&self, t_s: f64) -> Instant {
        let now = Instant::now();
        let origin = now
            .checked_sub(Duration::from_secs_f64(t_s.max(0.0)))
            .unwrap_or(now);
        *self.origin.lock().unwrap_or_else(|p| p.into_inner()) = origin;
        origin
    }
}

/// What the session tells its consumer.
pub enum SessionEvent<'a> {
    /// A record the session wrote to the log (header, a note of its own, the summary).
    Record(&'a Record),
    /// A frame went through the pipeline; its records are already in the log.
    Frame {
        frame: &'a Frame,
        output: &'a FrameOutput,
    },
}

/// Whether the consumer wants the session to go on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Continue,
    Stop,
}

/// Everything a session runs on.
pub struct Session<'a> {
    pub profile: &'a Profile,
    pub model: Option<(&'a Model, &'a str)>,
    pub detector: DetectorKind,
    pub source: &'a mut dyn FrameSource,
    pub log: LogHandle,
    pub recorder: Option<RunRecorder>,
    /// Take recorded frames at their own pace (`t_s`), not as fast as they decode.
    pub pace: bool,
    pub robot: Option<Arc<Robot>>,
    /// Drive forward at this wheel speed from the first frame (the headless crawl); the
    /// robot is commanded once, so whatever stops it keeps it stopped.
    pub drive_rpm: Option<f64>,
    pub inject: Option<InjectedFailure>,
    pub clock: SessionClock,
    /// Set by whoever wants the session to end (the console closing).
    pub stop: Arc<AtomicBool>,
    /// A terminating signal's request to end.
    pub exit: Option<ExitRequest>,
    /// Find defects with this detector (None: the survey logs none).
    pub defects: Option<crate::perception::defects::DefectDetector>,
}

impl Session<'_> {
    /// Run to the end of the source (or a stop). The summary is in the log when it returns;
    /// `Err` when the survey could not go on (the log could not be written, the source
    /// failed, the robot refused to drive), after a fault record saying so where possible.
    pub fn run(
        mut self,
        on: &mut dyn FnMut(SessionEvent<'_>) -> Flow,
    ) -> anyhow::Result<SurveySummary> {
        let mut pipeline = Pipeline::new(self.profile, self.model.map(|m| m.0), self.detector)?;
        if let Some(d) = self.defects.take() {
            let stage = super::defect_stage::DefectStage::new(d, self.profile, self.log.path());
            pipeline = pipeline.with_defects(stage);
        }
        let mut h = header(
            self.profile,
            &self.source.describe(),
            self.detector,
            self.model.map(|m| m.1),
        );
        if let Record::Header { robot, .. } = &mut h {
            // Said in the log too: a simulated survey must never pass for a real one.
            *robot = self.robot.as_ref().map(|r| {
                if r.sim().is_some() {
                    "simulated".to_string()
                } else {
                    "hardware".to_string()
                }
            });
        }
        self.write(&h)?;
        on(SessionEvent::Record(&h));
        let start = Instant::now();
        let mut first_t_s: Option<f64> = None;
        let mut ended_by = None;
        let mut failure: Option<anyhow::Error> = None;
        let mut times = StageTimes::default();
        while !self.stop.load(Ordering::Relaxed) {
            if let Some(why) = self.exit.as_ref().and_then(|e| e.requested()) {
                ended_by = Some(why);
                break;
            }
            let asked = Instant::now();
            let next = self.source.next_frame();
            times.source += asked.elapsed();
            let Some(next) = next else {
                break;
            };
            let mut frame = match next {
                Ok(f) => f,
                Err(e) => {
                    failure = Some(anyhow::anyhow!("frame source: {e}"));
                    break;
                }
            };
            if first_t_s.is_none() {
                self.start_clock(&mut first_t_s, &frame)?;
            }
            self.take(&mut frame, first_t_s.unwrap_or(0.0), start);
            match self.inject {
                Some(InjectedFailure::Panic(at)) if at == frame.index => {
                    panic!("injected panic at frame {at} (--inject-failure)")
                }
                Some(InjectedFailure::Error(at)) if at == frame.index => {
                    failure = Some(anyhow::anyhow!(
                        "injected error at frame {at} (--inject-failure)"
                    ));
                    break;
                }
                _ => {}
            }
            let processed = pipeline.process(&frame);
            // Recorded after the pipeline so a burnt-in overlay shows this frame's place.
            let place = processed.as_ref().ok().and_then(|o| {
                o.records.iter().rev().find_map(|r| match r {
                    Record::Pose {
                        segment,
                        chainage_m,
                        ..
                    } => Some(FramePlace {
                        segment: segment.as_deref(),
                        chainage_m: Some(*chainage_m),
                    }),
                    _ => None,
                })
            });
            self.record_frame(&frame, place.unwrap_or_default(), &mut on_note(on));
            let output = match processed {
                Ok(o) => o,
                Err(e) => {
                    // One unreadable picture is a skipped frame, not the end of the survey.
                    let r = Record::FrameSkipped {
                        frame: frame.index,
                        reason: format!("perception failed: {e}"),
                    };
                    self.write(&r)?;
                    on(SessionEvent::Record(&r));
                    continue;
                }
            };
            let queued = Instant::now();
            for r in &output.records {
                self.write(r)?;
            }
            times.log_queue += queued.elapsed();
            if on(SessionEvent::Frame {
                frame: &frame,
                output: &output,
            }) == Flow::Stop
            {
                break;
            }
        }
        self.finish(&mut pipeline, &ended_by, &failure, on)?;
        if let Some(e) = failure {
            return Err(e);
        }
        Ok(SurveySummary {
            frames: pipeline.frames,
            joints: pipeline.joints_counted,
            manholes: pipeline.manholes_recognised,
            defects: pipeline.defect_stage().map_or(0, |d| d.logged),
            final_chainage_m: pipeline.last_chainage_m,
            seconds: start.elapsed().as_secs_f64(),
            ended_by,
            stages: StageTimes {
                source: times.source,
                log_queue: times.log_queue,
                ..pipeline.stage_times()
            },
        })
    }

    /// The first frame: the session's clock starts at its time, the robot's records join
    /// that clock, and the headless drive begins.
    fn start_clock(&mut self, first_t_s: &mut Option<f64>, frame: &Frame) -> anyhow::Result<()> {
        let t0 = if self.source.is_live() {
            0.0
        } else {
            frame.t_s
        };
        *first_t_s = Some(t0);
        let origin = self.clock.set_now(t0);
        if let Some(r) = &self.robot {
            r.align_clock(origin);
            if let Some(rpm) = self.drive_rpm {
                let cmd = OperatorCommand::Drive {
                    left_rpm: rpm,
                    right_rpm: rpm,
                };
                if let Verdict::Refused(why) = r.send(cmd) {
                    anyhow::bail!("the robot refused to drive: {why}");
                }
            }
        }
        Ok(())
    }

    /// Pace a recording, stamp a live frame, keep the operator watchdog fed while driving.
    fn take(&self, frame: &mut Frame, first_t_s: f64, start: Instant) {
        if self.source.is_live() {
            frame.t_s = self.clock.now_s();
        } else if self.pace {
            let due = Duration::from_secs_f64((frame.t_s - first_t_s).max(0.0));
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        if let Some(r) = &self.robot {
            if self.drive_rpm.is_some() {
                r.send(OperatorCommand::Heartbeat);
            }
            // A live frame carries the wheel odometry; a recording keeps its own (or none:
            // a vision-only run must not gain the idle robot's zeros).
            if self.source.is_live() || self.drive_rpm.is_some() {
                r.stamp_frame(frame);
            }
        }
    }

    /// `--record`: a failure stops the recording (said in the log), not the survey.
    fn record_frame(
        &mut self,
        frame: &Frame,
        place: FramePlace<'_>,
        note: &mut dyn FnMut(&Record),
    ) {
        let Some(rec) = self.recorder.as_mut() else {
            return;
        };
        if let Err(e) = rec.record(frame, place) {
            self.recorder = None;
            let r = Record::Fault {
                t_s: frame.t_s,
                device: "survey".into(),
                fault: format!("recording stopped: {e}"),
            };
            if self.log.write(&r).is_ok() {
                note(&r);
            }
        }
    }

    fn finish(
        &self,
        pipeline: &mut Pipeline,
        ended_by: &Option<String>,
        failure: &Option<anyhow::Error>,
        on: &mut dyn FnMut(SessionEvent<'_>) -> Flow,
    ) -> anyhow::Result<()> {
        let mut tail = Vec::new();
        if let Some(why) = ended_by {
            tail.push(Record::Operator {
                t_s: pipeline.last_t_s(),
                action: format!("survey ended by {why}"),
            });
        }
        if let Some(e) = failure {
            tail.push(Record::Fault {
                t_s: pipeline.last_t_s(),
                device: "survey".into(),
                fault: format!("survey stopped: {}", crate::error_line(e)),
            });
        }
        tail.extend(pipeline.finish_estimate());
        tail.extend(pipeline.finish_defects());
        tail.push(pipeline.summary());
        for r in &tail {
            // After a log failure there is nothing more to write; the error says why.
            if self.log.write(r).is_ok() {
                on(SessionEvent::Record(r));
            }
        }
        self.log.sync().map_err(anyhow::Error::msg)
    }

    fn write(&self, r: &Record) -> anyhow::Result<()> {
        self.log.write(r).map_err(anyhow::Error::msg)
    }
}

/// The consumer's callback as a plain "a record was written" note.
fn on_note<'b>(on: &'b mut dyn FnMut(SessionEvent<'_>) -> Flow) -> impl FnMut(&Record) + 'b {
    move |r| {
        on(SessionEvent::Record(r));
    }
}
