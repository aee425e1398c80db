//! The console's vision feed: a survey [`Session`] on its own thread (it reads the frames
//! and writes the log), whose consumer sends records, the picture (with the joint circle)
//! and the frame rate into the console's one channel. The UI loop never waits on it.
//! [`run_survey`] is `pipescout survey` with the console, and `pipescout demo` on the
//! simulated camera.

use super::app::{App, AppEvent, Mode, PipeInfo};
use super::intent::IntentSink;
use super::keys::KeyConfig;
use super::robot_link::{spawn_state_forwarder, HwGate};
use super::runner::{self, LoopStats, Wiring};
use super::view::{CameraFrame, Circle};
use crate::hw::Robot;
use crate::perception::model::Model;
use crate::profile::{DetectorKind, Profile};
use crate::source::{Frame, FrameSource, RunRecorder};
use crate::survey::{Flow, Session, SessionClock, SessionEvent};
use crate::surveylog::Record;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Sender;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Pictures go to the console at most this often (the survey itself sees every frame).
const PICTURE_INTERVAL: Duration = Duration::from_millis(40);
/// Width of the picture sent to the console, pixels (half-blocks need no more).
pub const PICTURE_WIDTH: usize = 160;

/// The survey log, shared by the vision thread and the console's operator records.
pub type SharedLog = crate::surveylog::LogHandle;

/// Write a record to the log. A failure is remembered by the log and ends the survey (the
/// vision loop checks [`crate::surveylog::LogHandle::failure`]).
pub fn log_record(log: &Option<SharedLog>, r: &Record) {
    if let Some(l) = log {
        if let Err(e) = l.write(r) {
            tracing::error!("survey log: {e}");
        }
    }
}

/// The picture of a frame for the console: downscaled, with the perceived joint circle
/// (given in the profile camera's working pixels) rescaled onto it.
pub fn picture_of(
    frame: &Frame,
    circle: Option<Circle>,
    working_width: u32,
) -> Option<CameraFrame> {
    use opencv::prelude::*;
    let img = frame.image.as_ref()?;
    if img.channels() != 3 || !img.is_continuous() {
        return None;
    }
    let (w, h) = (img.cols() as usize, img.rows() as usize);
    let data = img.data_bytes().ok()?;
    let s = w as f64 / working_width.max(1) as f64;
    let circle = circle.map(|c| Circle {
        cx: c.cx * s,
        cy: c.cy * s,
        r: c.r * s,
    });
    Some(CameraFrame::from_bgr(
        data,
        w,
        h,
        PICTURE_WIDTH,
        circle,
        Vec::new(),
        frame.index,
    ))
}

/// Measures frames per second over one-second windows.
pub struct RateMeter {
    t0: Instant,
    n: u32,
}

impl Default for RateMeter {
    fn default() -> Self {
        RateMeter {
            t0: Instant::now(),
            n: 0,
        }
    }
}

impl RateMeter {
    /// Count a frame; every second, the rate.
    pub fn tick(&mut self) -> Option<f64> {
        self.n += 1;
        let dt = self.t0.elapsed().as_secs_f64();
        if dt >= 1.0 {
            let r = self.n as f64 / dt;
            *self = RateMeter::default();
            Some(r)
        } else {
            None
        }
    }
}

/// What `pipescout survey` (console) needs, already opened.
pub struct SurveyConsole {
    /// `Live` for `pipescout survey`, `Demo` for `pipescout demo`.
    pub mode: Mode,
    pub profile: Profile,
    /// A trained model and how to name it in the log header.
    pub model: Option<(Model, String)>,
    pub detector: DetectorKind,
    pub source: Box<dyn FrameSource>,
    /// The survey log, shared with the robot so its commands, refusals and faults land in it.
    pub log: SharedLog,
    pub recorder: Option<RunRecorder>,
    pub keys: KeyConfig,
    /// Play a recorded source at its own pace (`t_s`) rather than as fast as it decodes.
    pub pace: bool,
    /// The running robot (`Robot::start` / `start_simulated`), or `None` for a camera-only
    /// survey (every intent but stop and e-stop is then refused, saying why).
    pub robot: Option<Arc<Robot>>,
    /// Find defects with this detector (the console's defect list shows its events).
    pub defects: Option<crate::perception::defects::DefectDetector>,
}

/// Everything the vision thread owns.
pub struct VisionFeed {
    pub profile: Profile,
    pub model: Option<(Model, String)>,
    pub detector: DetectorKind,
    pub source: Box<dyn FrameSource>,
    pub log: Option<SharedLog>,
    pub recorder: Option<RunRecorder>,
    /// Play a recorded source at its own pace.
    pub pace: bool,
    /// The robot, to stamp live frames with its wheel odometry when the source has none.
    pub robot: Option<Arc<Robot>>,
    /// The survey's clock (the console's operator records use it too).
    pub clock: SessionClock,
    /// Find defects with this detector; its events fill the console's defect list.
    pub defects: Option<crate::perception::defects::DefectDetector>,
}

/// Spawn the vision thread: a [`Session`] (source → pipeline → log) whose consumer sends
/// records, pictures and the rate into the console's channel, until the source ends, `stop`
/// is set, the console goes away, or the log cannot be written (then the console is told to
/// close, motion stopped, and `run_survey` returns the reason).
pub fn spawn_vision(
    feed: VisionFeed,
    tx: Sender<AppEvent>,
    stop: Arc<AtomicBool>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    let VisionFeed {
        profile,
        model,
        detector,
        mut source,
        log,
        recorder,
        pace,
        robot,
        clock,
        defects,
    } = feed;
    std::thread::Builder::new()
        .name("survey-vision".into())
        .spawn(move || {
            let Some(log) = log else {
                let _ = tx.send(AppEvent::Hangup("no survey log to write".into()));
                return;
            };
            let session = Session {
                profile: &profile,
                model: model.as_ref().map(|(m, name)| (m, name.as_str())),
                detector,
                source: source.as_mut(),
                log: log.clone(),
                recorder,
                pace,
                robot,
                drive_rpm: None,
                inject: None,
                clock,
                stop,
                exit: None,
                defects,
            };
            let mut view = ConsoleFeed {
                tx: &tx,
                working_width: profile.camera.width,
                last_picture: None,
                rate: RateMeter::default(),
            };
            let result = session.run(&mut |ev| view.forward(ev));
            match result {
                Ok(_) => {
                    let _ = tx.send(AppEvent::SourceEnded);
                }
                Err(e) => {
                    let f = log.failure().unwrap_or_else(|| crate::error_line(&e));
                    let _ = tx.send(AppEvent::Hangup(format!("the survey stopped: {f}")));
                }
            }
        })
}

/// The console's side of a session: records to the event list, the picture at most every
/// [`PICTURE_INTERVAL`], the frame rate every second.
struct ConsoleFeed<'a> {
    tx: &'a Sender<AppEvent>,
    working_width: u32,
    last_picture: Option<Instant>,
    rate: RateMeter,
}

impl ConsoleFeed<'_> {
    fn forward(&mut self, ev: SessionEvent<'_>) -> Flow {
        let sent = match ev {
            SessionEvent::Record(r) => self.tx.send(AppEvent::Record(r.clone())).is_ok(),
            SessionEvent::Frame { frame, output } => self.frame(frame, output),
        };
        if sent {
            Flow::Continue
        } else {
            Flow::Stop
        }
    }

    fn frame(&mut self, frame: &Frame, output: &crate::survey::FrameOutput) -> bool {
        for r in &output.records {
            if self.tx.send(AppEvent::Record(r.clone())).is_err() {
                return false;
            }
        }
        let circle = output.perception.circle.map(|c| Circle {
            cx: c.cx,
            cy: c.cy,
            r: c.r,
        });
        let due = self
            .last_picture
            .is_none_or(|t| t.elapsed() >= PICTURE_INTERVAL);
        if due {
            if let Some(pic) = picture_of(frame, circle, self.working_width) {
                self.last_picture = Some(Instant::now());
                if self.tx.send(AppEvent::Camera(pic)).is_err() {
                    return false;
                }
            }
        }
        match self.rate.tick() {
            Some(r) => self.tx.send(AppEvent::FrameRate(r)).is_ok(),
            None => true,
        }
    }
}

/// `pipescout survey` with the console: vision on its own thread; intents to the robot's
/// safety gate (its state on the drives screen, its heartbeat fed by the UI loop).
/// Returns the loop's measurements; the survey log is complete when it returns.
pub fn run_survey(args: SurveyConsole) -> anyhow::Result<LoopStats> {
    let mut app = App::new(
        args.mode,
        PipeInfo::from_profile(&args.profile),
        args.keys,
        runner::no_color_from_env(),
    )?;
    app.log_file = args.log.path().map(|p| p.display().to_string());
    app.simulated_robot = args.robot.as_ref().is_some_and(|r| r.sim().is_some());
    let log: SharedLog = args.log;
    let (tx, rx) = runner::channel();
    let stop = Arc::new(AtomicBool::new(false));
    let hw = args.profile.hardware.clone();
    let shared_profile = Arc::new(args.profile.clone());
    app.profile = Some(shared_profile.clone());
    let gate = args
        .robot
        .clone()
        .map(|r| HwGate::new(r, shared_profile.clone()));
    let forwarder = match &gate {
        Some(g) => Some(spawn_state_forwarder(
            g.robot.clone(),
            hw,
            g.tool.clone(),
            tx.clone(),
            stop.clone(),
        )?),
        None => None,
    };
    let mut gate: Box<dyn IntentSink> = match gate {
        Some(g) => Box::new(g),
        None => Box::new(NoHardware),
    };
    let clock = SessionClock::default();
    let vision = spawn_vision(
        VisionFeed {
            clock: clock.clone(),
            profile: args.profile,
            model: args.model,
            detector: args.detector,
            source: args.source,
            log: Some(log.clone()),
            recorder: args.recorder,
            pace: args.pace,
            robot: args.robot,
            defects: args.defects,
        },
        tx.clone(),
        stop.clone(),
    )?;
    let op_log = Some(log.clone());
    let rec_log = Some(log.clone());
    let result = runner::run_tui(
        app,
        tx,
        rx,
        Wiring {
            sink: gate.as_mut(),
            replay: None,
            // Operator records on the survey's clock, not the console's.
            log_operator: Box::new(move |_console_t_s, words| {
                log_record(
                    &op_log,
                    &Record::Operator {
                        t_s: clock.now_s(),
                        action: words.to_string(),
                    },
                )
            }),
            log_record: Box::new(move |r| log_record(&rec_log, r)),
        },
    );
    stop.store(true, Ordering::Relaxed);
    let _ = vision.join();
    if let Some(f) = forwarder {
        let _ = f.join();
    }
    if let Some(f) = log.failure() {
        anyhow::bail!("the survey stopped: {f}");
    }
    log.sync().map_err(anyhow::Error::msg)?;
    Ok(result?.1)
}

/// A gate for a survey without robot hardware (camera or recording only): every intent is
/// refused, saying why.
pub struct NoHardware;

impl IntentSink for NoHardware {
    fn send(&mut self, intent: super::intent::OperatorIntent) -> Result<(), String> {
        match intent {
            // Stopping a robot that is not there is always fine.
            super::intent::OperatorIntent::StopMotion | super::intent::OperatorIntent::EStop => {
                Ok(())
            }
            _ => Err("no robot hardware connected".into()),
        }
    }
}
