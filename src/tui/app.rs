//! The console's state and how events change it. Everything the screen shows lives in
//! [`App`]; it changes only through [`App::handle`], fed from one channel (keys, ticks,
//! survey-log records, camera frames, robot state). Key presses become typed
//! [`OperatorIntent`]s and replay controls returned as [`Effect`]s; the caller hands them on.
//! Time comes in with the events, so a test can build any state exactly.

use super::intent::OperatorIntent;
use super::keys::{Action, KeyConfig, KeyMap};
use super::view::{CameraFrame, RobotView, Tool};
use crate::hw::cleaning::{stage_word, Cleaning as Work, CleaningStep, Outcome};
use crate::hw::intent::JogAxis;
use crate::hw::RobotState;
use crate::profile::Profile;
use crate::surveylog::{Evidence, Record};
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::collections::VecDeque;
use std::sync::Arc;

/// Which command the console runs for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// `pipescout survey`: the real robot.
    Live,
    /// `pipescout demo`: simulated robot, synthetic pipe.
    Demo,
    /// `pipescout replay RUN`: a recorded survey, no robot.
    Replay,
}

impl Mode {
    pub fn word(self) -> &'static str {
        match self {
            Mode::Live => "LIVE",
            Mode::Demo => "DEMO",
            Mode::Replay => "REPLAY",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Screen {
    Survey,
    Camera,
    Defects,
    Drives,
    Events,
}

impl Screen {
    pub const ALL: [Screen; 5] = [
        Screen::Survey,
        Screen::Camera,
        Screen::Defects,
        Screen::Drives,
        Screen::Events,
    ];
    pub fn title(self) -> &'static str {
        match self {
            Screen::Survey => "Survey",
            Screen::Camera => "Camera",
            Screen::Defects => "Defects",
            Screen::Drives => "Drives",
            Screen::Events => "Events",
        }
    }
    pub fn index(self) -> usize {
        Screen::ALL.iter().position(|s| *s == self).unwrap_or(0)
    }
}

/// Replay position and pace, as the replay feed reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayStatus {
    pub paused: bool,
    pub speed: f64,
    pub position_s: f64,
    pub length_s: f64,
}

/// What the caller must do after an event.
#[derive(Debug, Clone, PartialEq)]
pub enum Effect {
    /// Hand this to the safety gate.
    Robot(OperatorIntent),
    /// Tell the replay feed.
    Replay(ReplayControl),
    /// Write an `operator` record to the survey log.
    LogOperator(String),
    /// Write this record to the survey log (an observation the operator entered).
    LogRecord(Record),
}

/// An observation the operator is typing: code (from the code table), clock position,
/// remark, and for a defect running along the pipe its start or finish.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ObservationEntry {
    pub code: String,
    pub clock: String,
    pub remark: String,
    pub continuous: String,
    /// Which field the keys type into (0 code … 3 continuous).
    pub field: usize,
    /// Why the last Enter was refused.
    pub error: Option<String>,
}

impl ObservationEntry {
    pub const FIELDS: [&'static str; 4] = ["code", "clock (1-12)", "remark", "continuous (S/F)"];

    pub fn value(&self, field: usize) -> &str {
        match field {
            0 => &self.code,
            1 => &self.clock,
            2 => &self.remark,
            _ => &self.continuous,
        }
    }

    fn current(&mut self) -> &mut String {
        match self.field {
            0 => &mut self.code,
            1 => &mut self.clock,
            2 => &mut self.remark,
            _ => &mut self.continuous,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReplayControl {
    TogglePause,
    Step,
    /// Multiply the pace by this.
    Speed(f64),
    SeekBy(f64),
}

/// A key press with its modifiers (crossterm's, so the runner passes them straight in).
pub type KeyPress = KeyEvent;

/// Everything that reaches the UI loop, through one channel.
#[derive(Debug, Clone)]
pub enum AppEvent {
    Key(KeyPress),
    /// A key with the instant the key reader read it (the runner measures latency).
    KeyAt(KeyPress, std::time::Instant),
    /// Forget the survey so far (replay seeking back re-sends the records up to a point).
    Reset,
    /// A clock tick: monotonic seconds since start, and the wall clock for the status bar.
    Tick {
        mono_s: f64,
        wall: String,
    },
    /// A survey-log record the survey produced (or the replay read).
    Record(Record),
    Camera(CameraFrame),
    Robot(RobotView),
    /// The robot's full state as the devices report it (the cleaning workflow checks its
    /// preconditions against it and moves on when the devices report a step done).
    RobotState(Arc<RobotState>),
    /// The vision pipeline's measured rate.
    FrameRate(f64),
    Replay(ReplayStatus),
    /// The frame source is exhausted (replay end, recorded run end).
    SourceEnded,
    /// SIGTERM / SIGHUP / terminal gone: stop motion and quit.
    Hangup(String),
    Resize(u16, u16),
}

/// Kind of a line in the events panel (drives its colour and mark).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    Joint,
    Manhole,
    Defect,
    Fault,
    Refused,
    Operator,
    Info,
}

#[derive(Debug, Clone, PartialEq)]
pub struct EventLine {
    pub t_s: f64,
    pub kind: EventKind,
    pub text: String,
}

/// Where a defect is in the crew's work on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DefectStatus {
    Found,
    Targeted,
    Cleaned,
    Abandoned,
}

impl DefectStatus {
    pub fn word(self) -> &'static str {
        match self {
            DefectStatus::Found => "found",
            DefectStatus::Targeted => "targeted",
            DefectStatus::Cleaned => "cleaned",
            DefectStatus::Abandoned => "abandoned",
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct DefectRow {
    /// The frame of the `defect` line (what a `cleaning` record names it by).
    pub frame: u64,
    pub class: String,
    pub code: String,
    pub chainage_m: f64,
    pub clock: Option<f64>,
    /// Camera to defect, m (the log's `depth_m`), and how far it reaches into the bore, %
    /// of the diameter; None when not measured.
    pub range_m: Option<f64>,
    pub intrusion_pct: Option<f64>,
    pub confidence: f64,
    pub status: DefectStatus,
}

/// A manhole as (id, chainage_m).
pub type NamedPoint<'a> = &'a (String, f64);

/// The pipe as the distance strip needs it, from the profile.
#[derive(Debug, Clone, PartialEq)]
pub struct PipeInfo {
    pub name: String,
    pub diameter_mm: f64,
    pub material: Option<String>,
    pub manholes: Vec<(String, f64)>,
    /// Per segment (index = upstream manhole index): the joint spacing, if known.
    pub joint_spacing_m: Vec<Option<f64>>,
    /// Per segment: the flow relative to the survey, if the profile says.
    pub flow: Vec<Option<crate::profile::FlowDirection>>,
    pub start_chainage_m: f64,
}

impl PipeInfo {
    pub fn from_profile(p: &Profile) -> PipeInfo {
        let manholes: Vec<(String, f64)> = p
            .manholes
            .iter()
            .map(|m| (m.id.clone(), m.chainage_m))
            .collect();
        let mids: Vec<f64> = p
            .manholes
            .windows(2)
            .map(|w| (w[0].chainage_m + w[1].chainage_m) / 2.0)
            .collect();
        let joint_spacing_m = mids.iter().map(|&c| p.joint_spacing_at(c)).collect();
        let flow = mids
            .iter()
            .map(|&c| crate::survey::overlay::flow_at(p, c))
            .collect();
        PipeInfo {
            name: p.pipe.name.clone(),
            diameter_mm: p.pipe.diameter_mm,
            material: p.pipe.material.clone(),
            manholes,
            joint_spacing_m,
            flow,
            start_chainage_m: p.start_chainage_m(),
        }
    }

    /// The segment containing a chainage: (index, upstream, downstream), clamped to the ends.
    pub fn segment_at(&self, chainage_m: f64) -> Option<(usize, NamedPoint<'_>, NamedPoint<'_>)> {
        if self.manholes.len() < 2 {
            return None;
        }
        let i = self
            .manholes
            .windows(2)
            .position(|w| chainage_m < w[1].1)
            .unwrap_or(self.manholes.len() - 2);
        Some((i, &self.manholes[i], &self.manholes[i + 1]))
    }
}

/// A yes/no question on screen; nothing else but e-stop works while it is open.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Confirm {
    ArmCutter,
    ReleaseEStop,
    /// `q` while the robot is moving in a live survey.
    QuitWhileMoving,
    /// The cleaning workflow's move of the tool onto the target.
    ToTarget,
}

/// The cleaning workflow at one targeted defect ([`crate::hw::cleaning`] holds the rules).
#[derive(Debug, Clone)]
pub struct Cleaning {
    pub defect: usize,
    pub work: Work,
}

/// How long the "at a joint" / "manhole correction" banners stay up, seconds.
pub const BANNER_S: f64 = 3.0;
/// The events panel keeps this many lines.
pub const EVENTS_KEPT: usize = 500;

pub struct App {
    pub mode: Mode,
    pub screen: Screen,
    pub show_help: bool,
    pub confirm: Option<Confirm>,
    pub keys: KeyConfig,
    keymap: KeyMap,
    /// Colour off (NO_COLOR): meaning is carried by words, bold and reverse instead.
    pub no_color: bool,
    pub pipe: PipeInfo,
    pub log_file: Option<String>,
    /// The robot is pipescout's built-in simulator, not hardware: said on every screen.
    pub simulated_robot: bool,
    /// The observation being entered, if the entry form is open.
    pub entry: Option<ObservationEntry>,
    /// The codes an observation may carry.
    pub codes: crate::survey::codes::CodeTable,

    /// The current estimate; `None` until the survey has a fix.
    pub chainage_m: Option<f64>,
    /// The estimate's standard deviation, m, when the log gives it.
    pub sigma_m: Option<f64>,
    pub evidence: Option<Evidence>,
    pub segment: Option<String>,
    pub frame: u64,
    pub t_s: f64,
    pub joints_counted: u64,
    pub joint_chainages_m: Vec<f64>,
    /// (t_s, chainage) of the last joint counted, for the "at joint" banner.
    pub last_joint: Option<(f64, f64)>,
    /// (t_s, manhole id, correction) of the last manhole recognised.
    pub last_manhole: Option<(f64, String, Option<f64>)>,
    pub events: VecDeque<EventLine>,
    pub defects: Vec<DefectRow>,
    pub selected_defect: Option<usize>,
    pub cleaning: Option<Cleaning>,
    /// Why the last cleaning request was refused (shown until a step is accepted).
    pub cleaning_refusal: Option<String>,
    /// The profile the robot works by (arm, cleaning table); `None` in replay.
    pub profile: Option<Arc<Profile>>,
    /// The robot's state as last reported (the cleaning workflow's input).
    pub robot_state: Option<Arc<RobotState>>,

    pub camera: Option<CameraFrame>,
    pub robot: Option<RobotView>,
    /// E-stop as the console knows it: latched at once on the key, cleared only by the
    /// robot reporting it released (or, with no robot, by the confirmed release).
    pub estop: bool,
    pub speed_setpoint_m_s: f64,
    /// The jog axis the arrow keys move: an index into [`JogAxis::ALL`] (J1, J2, J3, x, y, z).
    pub arm_joint: usize,
    pub tool: Tool,
    pub frame_rate: Option<f64>,
    pub replay: Option<ReplayStatus>,
    pub source_ended: bool,
    /// Seconds since start and the wall clock from the last tick.
    pub mono_s: f64,
    pub wall: String,
    /// The survey's date for the video overlay (set by the console's runner; empty in tests).
    pub date: String,
    pub should_quit: bool,
    pub quit_reason: Option<String>,
}

/// Speed step per key press, m/s, and the limit the console asks for.
pub const SPEED_STEP_M_S: f64 = 0.05;
pub const SPEED_MAX_M_S: f64 = 0.5;

impl App {
    /// A console for a pipe. Fails only if the key configuration is inconsistent.
    pub fn new(
        mode: Mode,
        pipe: PipeInfo,
        keys: KeyConfig,
        no_color: bool,
    ) -> Result<App, super::keys::KeyError> {
        let keymap = KeyMap::new(&keys)?;
        Ok(App {
            mode,
            screen: Screen::Survey,
            show_help: false,
            confirm: None,
            keys,
            keymap,
            no_color,
            chainage_m: None,
            sigma_m: None,
            evidence: None,
            segment: None,
            frame: 0,
            t_s: 0.0,
            joints_counted: 0,
            joint_chainages_m: Vec::new(),
            last_joint: None,
            last_manhole: None,
            events: VecDeque::new(),
            defects: Vec::new(),
            selected_defect: None,
            cleaning: None,
            cleaning_refusal: None,
            profile: None,
            robot_state: None,
            camera: None,
            robot: None,
            estop: false,
            speed_setpoint_m_s: 0.0,
            arm_joint: 0,
            tool: Tool::Camera,
            frame_rate: None,
            replay: None,
            source_ended: false,
            mono_s: 0.0,
            wall: String::new(),
            date: String::new(),
            should_quit: false,
            quit_reason: None,
            log_file: None,
            simulated_robot: false,
            entry: None,
            codes: crate::survey::codes::CodeTable::en13508_2(),
            pipe,
        })
    }

    /// True while the "at a joint" banner shows.
    pub fn at_joint(&self) -> bool {
        self.last_joint
            .is_some_and(|(t, _)| self.t_s - t <= BANNER_S && self.t_s >= t)
    }

    /// The manhole correction banner, while it shows.
    pub fn recent_manhole(&self) -> Option<(&str, Option<f64>)> {
        self.last_manhole
            .as_ref()
            .filter(|(t, _, _)| self.t_s - t <= BANNER_S && self.t_s >= *t)
            .map(|(_, id, c)| (id.as_str(), *c))
    }

    /// Add a line to the events panel at the current survey time.
    pub fn note(&mut self, kind: EventKind, text: String) {
        self.push_event(self.t_s, kind, text);
    }

    /// New faults, lost links and an e-stop the robot latched itself go to the events panel.
    fn note_robot_changes(&mut self, r: &RobotView) {
        use super::view::LinkHealth;
        let before = self.robot.take();
        for d in &r.devices {
            let old = before
                .as_ref()
                .and_then(|b| b.devices.iter().find(|o| o.name == d.name));
            for f in &d.faults {
                if !old.is_some_and(|o| o.faults.contains(f)) {
                    self.note(EventKind::Fault, format!("FAULT {}: {f}", d.name));
                }
            }
            let was_lost = old.is_some_and(|o| o.link == LinkHealth::Lost);
            if d.link == LinkHealth::Lost && !was_lost {
                self.note(
                    EventKind::Fault,
                    format!("LINK LOST: {} ({})", d.name, d.bus),
                );
            } else if d.link == LinkHealth::Ok && was_lost {
                self.note(EventKind::Info, format!("link back: {}", d.name));
            }
        }
        let was = before.as_ref().is_some_and(|b| b.estop_engaged);
        if r.estop_engaged && !was && !self.estop {
            self.note(EventKind::Fault, "E-STOP latched by the robot".into());
        }
        self.robot = before;
    }

    /// Forget the survey's progress (chainage, joints, events, defects, cleaning).
    fn reset_survey(&mut self) {
        self.chainage_m = None;
        self.evidence = None;
        self.segment = None;
        self.frame = 0;
        self.t_s = 0.0;
        self.joints_counted = 0;
        self.joint_chainages_m.clear();
        self.last_joint = None;
        self.last_manhole = None;
        self.events.clear();
        self.defects.clear();
        self.selected_defect = None;
        self.cleaning = None;
        self.cleaning_refusal = None;
        self.camera = None;
        self.source_ended = false;
    }

    /// Add an event line where its time puts it in the newest-first list. Most arrive in
    /// time order and go on top; a defect is logged when its track ends, after the joints
    /// passed meanwhile, and goes below them at the time of its best view.
    pub(super) fn push_event(&mut self, t_s: f64, kind: EventKind, text: String) {
        let at = self
            .events
            .iter()
            .position(|e| e.t_s <= t_s)
            .unwrap_or(self.events.len());
        self.events.insert(at, EventLine { t_s, kind, text });
        self.events.truncate(EVENTS_KEPT);
    }

    /// Apply one event; the returned effects must be carried out in order.
    pub fn handle(&mut self, ev: AppEvent) -> Vec<Effect> {
        match ev {
            AppEvent::Key(k) | AppEvent::KeyAt(k, _) => return self.key(k),
            AppEvent::Reset => self.reset_survey(),
            AppEvent::Tick { mono_s, wall } => {
                self.mono_s = mono_s;
                self.wall = wall;
            }
            AppEvent::Record(r) => self.record(r),
            AppEvent::Camera(c) => self.camera = Some(c),
            AppEvent::Robot(r) => {
                self.note_robot_changes(&r);
                self.estop = r.estop_engaged || (self.estop && self.robot.is_none());
                self.tool = r.tool;
                self.robot = Some(r);
            }
            AppEvent::RobotState(s) => {
                self.robot_state = Some(s);
                return self.tick_cleaning();
            }
            AppEvent::FrameRate(f) => self.frame_rate = Some(f),
            AppEvent::Replay(s) => self.replay = Some(s),
            AppEvent::SourceEnded => {
                if !self.source_ended {
                    self.source_ended = true;
                    // A live survey has nothing left to see: the robot does not drive on blind.
                    if self.mode != Mode::Replay && self.robot.is_some() {
                        self.speed_setpoint_m_s = 0.0;
                        let words = "end of the recording: robot stopped".to_string();
                        self.push_event(self.t_s, EventKind::Operator, words.clone());
                        return vec![
                            Effect::Robot(OperatorIntent::StopMotion),
                            Effect::LogOperator(words),
                        ];
                    }
                    self.push_event(self.t_s, EventKind::Info, "end of the recording".into());
                }
            }
            AppEvent::Hangup(why) => return self.quit(why),
            AppEvent::Resize(..) => {}
        }
        Vec::new()
    }

    pub(super) fn record(&mut self, r: Record) {
        match r {
            Record::Pose {
                frame,
                t_s,
                chainage_m,
                evidence,
                segment,
                sigma_m,
                ..
            } => {
                self.frame = frame;
                self.t_s = t_s;
                self.chainage_m = Some(chainage_m);
                self.sigma_m = sigma_m;
                self.evidence = evidence;
                self.segment = segment;
            }
            Record::Joint {
                t_s,
                chainage_m,
                count,
                how,
                ..
            } => {
                self.t_s = self.t_s.max(t_s);
                self.joints_counted = count;
                self.joint_chainages_m.push(chainage_m);
                self.last_joint = Some((t_s, chainage_m));
                let how = match how.as_deref() {
                    Some("inserted") => " (missed, counted by odometry)",
                    _ => "",
                };
                self.push_event(
                    t_s,
                    EventKind::Joint,
                    format!("joint {count} at {chainage_m:.2} m{how}"),
                );
            }
            Record::Manhole {
                t_s,
                id,
                chainage_m,
                correction_m,
                ..
            } => {
                self.t_s = self.t_s.max(t_s);
                let text = match correction_m {
                    Some(c) if c.abs() >= 0.005 => {
                        format!("manhole {id} at {chainage_m:.2} m, corrected {c:+.2} m")
                    }
                    _ => format!("manhole {id} at {chainage_m:.2} m"),
                };
                self.last_manhole = Some((t_s, id, correction_m));
                self.push_event(t_s, EventKind::Manhole, text);
            }
            Record::Defect {
                frame,
                t_s,
                class,
                confidence,
                chainage_m,
                depth_m,
                code,
                clock,
                detected,
                ..
            } => {
                let at = clock
                    .map(|c| format!(" at {c:.0} o'clock"))
                    .unwrap_or_default();
                self.push_event(
                    t_s,
                    EventKind::Defect,
                    format!(
                        "defect {code} {} at {chainage_m:.2} m{at}",
                        class.replace('_', " ")
                    ),
                );
                self.defects.push(DefectRow {
                    frame,
                    class,
                    code,
                    chainage_m,
                    clock,
                    range_m: depth_m,
                    intrusion_pct: detected.intrusion_pct,
                    confidence,
                    status: DefectStatus::Found,
                });
                if self.selected_defect.is_none() {
                    self.selected_defect = Some(self.defects.len() - 1);
                }
            }
            other => {
                if let Some((t_s, kind, text)) = event_line(other, self.t_s) {
                    self.push_event(t_s, kind, text);
                }
            }
        }
    }

    /// A key while the observation form is open: type, move between fields, log, cancel.
    fn entry_key(&mut self, k: KeyPress) -> Vec<Effect> {
        let Some(e) = self.entry.as_mut() else {
            return Vec::new();
        };
        if matches!(k.code, KeyCode::Char(_) | KeyCode::Backspace) {
            e.error = None;
        }
        match k.code {
            KeyCode::Esc => self.entry = None,
            KeyCode::Tab | KeyCode::Down => e.field = (e.field + 1) % 4,
            KeyCode::BackTab | KeyCode::Up => e.field = (e.field + 3) % 4,
            KeyCode::Backspace => {
                e.current().pop();
            }
            // The space bar is the e-stop everywhere (also here): `_` types a space.
            KeyCode::Char('_') if e.current().chars().count() < 60 => e.current().push(' '),
            KeyCode::Char(c) if e.current().chars().count() < 60 => e.current().push(c),
            KeyCode::Enter => return self.submit_observation(),
            _ => {}
        }
        Vec::new()
    }

    /// Check the form against the code table; log it as a `defect` line from the operator.
    fn submit_observation(&mut self) -> Vec<Effect> {
        let Some(e) = self.entry.clone() else {
            return Vec::new();
        };
        let checked = (|| {
            let entry = self.codes.lookup(&e.code)?.clone();
            let clock = match e.clock.trim() {
                "" => None,
                c => match c.parse::<f64>() {
                    Ok(h) if (1.0..=12.0).contains(&h) => Some(h),
                    _ => {
                        return Err(format!(
                            "clock {c:?}: give an hour 1 to 12, or leave it empty"
                        ))
                    }
                },
            };
            let continuous = match e.continuous.trim().to_ascii_lowercase().as_str() {
                "" => None,
                "s" | "start" => Some("start"),
                "f" | "finish" => Some("finish"),
                other => {
                    return Err(format!(
                        "continuous {other:?}: S (start), F (finish) or empty"
                    ))
                }
            };
            if continuous.is_some() && !entry.continuous {
                return Err(format!(
                    "{} {} is not a continuous defect",
                    entry.code, entry.name
                ));
            }
            Ok((entry, clock, continuous))
        })();
        let (entry, clock, continuous) = match checked {
            Ok(v) => v,
            Err(why) => {
                if let Some(open) = self.entry.as_mut() {
                    open.error = Some(why);
                }
                return Vec::new();
            }
        };
        self.entry = None;
        let r = Record::Defect {
            frame: self.frame,
            t_s: self.t_s,
            class: entry.name.replace(' ', "_"),
            confidence: 1.0,
            chainage_m: self.chainage_m.unwrap_or(self.pipe.start_chainage_m),
            depth_m: None,
            code: entry.code.clone(),
            clock,
            source: Some("operator".into()),
            remark: Some(e.remark.trim().to_string()).filter(|s| !s.is_empty()),
            continuous: continuous.map(str::to_string),
            detected: Default::default(),
        };
        self.record(r.clone());
        vec![Effect::LogRecord(r)]
    }

    /// A live robot is moving or commanded to (quitting would stop it: ask first).
    pub fn robot_moving(&self) -> bool {
        if self.mode == Mode::Replay {
            return false;
        }
        let measured = self
            .robot
            .as_ref()
            .is_some_and(|r| r.left_wheel_rpm.abs() > 0.5 || r.right_wheel_rpm.abs() > 0.5);
        measured || (self.robot.is_some() && self.speed_setpoint_m_s != 0.0)
    }

    /// Stop motion first, then quit.
    fn quit(&mut self, why: String) -> Vec<Effect> {
        self.should_quit = true;
        self.quit_reason = Some(why.clone());
        let mut out = Vec::new();
        if self.mode != Mode::Replay {
            self.speed_setpoint_m_s = 0.0;
            out.push(Effect::Robot(OperatorIntent::StopMotion));
            if self
                .robot
                .as_ref()
                .is_some_and(|r| r.cutter != super::view::CutterState::Safe)
            {
                out.push(Effect::Robot(OperatorIntent::DisarmCutter));
            }
        }
        out.push(Effect::LogOperator(format!("quit ({why})")));
        out
    }

    /// An intent in words, naming arm joints as the drives screen does.
    pub fn describe(&self, intent: &OperatorIntent) -> String {
        // J1 is the roll motor; J2 and J3 the pitch joints the drives screen lists.
        let roll = self
            .profile
            .as_ref()
            .map_or("roll".to_string(), |p| p.hardware.roll.name.clone());
        let joints: Vec<String> = std::iter::once(roll)
            .chain(
                self.robot
                    .iter()
                    .flat_map(|r| r.arm_joints_deg.iter().map(|(name, _)| name.clone())),
            )
            .collect();
        intent.describe(&joints)
    }

    pub(super) fn operator(&mut self, intent: OperatorIntent) -> Vec<Effect> {
        let words = self.describe(&intent);
        self.push_event(self.t_s, EventKind::Operator, words.clone());
        vec![Effect::LogOperator(words), Effect::Robot(intent)]
    }

    /// The effect of a key press.
    fn key(&mut self, k: KeyPress) -> Vec<Effect> {
        // Ctrl-C always quits (with motion stopped), whatever the bindings say.
        if k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL) {
            return self.quit("ctrl-c".into());
        }
        let replay = self.mode == Mode::Replay;
        let action = self.keymap.action(&k, replay);
        // E-stop works from every screen, over help and over a question.
        if action == Some(Action::EStop) {
            return self.estop_key();
        }
        if self.entry.is_some() {
            return self.entry_key(k);
        }
        if let Some(q) = self.confirm {
            return self.answer(q, k);
        }
        let Some(action) = action else {
            if k.code == KeyCode::Esc {
                self.show_help = false;
            }
            return Vec::new();
        };
        self.act(action)
    }

    /// The e-stop key: latch at once, drop any question, halt a cleaning step.
    fn estop_key(&mut self) -> Vec<Effect> {
        self.confirm = None;
        self.estop = true;
        self.speed_setpoint_m_s = 0.0;
        if let Some(c) = self.cleaning.as_mut() {
            // Nothing resumes by itself when the e-stop is released.
            c.work.halt();
        }
        self.operator(OperatorIntent::EStop)
    }

    /// A key pressed while a yes/no question is on screen.
    fn answer(&mut self, q: Confirm, k: KeyPress) -> Vec<Effect> {
        match k.code {
            KeyCode::Char('y') | KeyCode::Char('Y') => {
                self.confirm = None;
                match q {
                    Confirm::ArmCutter => self.operator(OperatorIntent::ArmCutter),
                    Confirm::ReleaseEStop => {
                        if self.robot.is_none() {
                            self.estop = false;
                        }
                        self.operator(OperatorIntent::ReleaseEStop)
                    }
                    Confirm::QuitWhileMoving => self.quit("q pressed, robot stopped".into()),
                    Confirm::ToTarget => self.cleaning_step(CleaningStep::ToTarget),
                }
            }
            KeyCode::Char('n') | KeyCode::Char('N') | KeyCode::Esc => {
                self.confirm = None;
                Vec::new()
            }
            _ => Vec::new(),
        }
    }

    /// An action of the key map, outside any question or text entry.
    fn act(&mut self, action: Action) -> Vec<Effect> {
        match action {
            Action::EStop => Vec::new(),
            Action::Quit if self.robot_moving() => {
                self.confirm = Some(Confirm::QuitWhileMoving);
                Vec::new()
            }
            Action::Quit => self.quit("q pressed".into()),
            Action::Help => {
                self.show_help = !self.show_help;
                Vec::new()
            }
            Action::ReleaseEStop => {
                if self.estop {
                    self.confirm = Some(Confirm::ReleaseEStop);
                }
                Vec::new()
            }
            Action::NextScreen | Action::PrevScreen => {
                let n = Screen::ALL.len();
                let i = self.screen.index();
                let j = if action == Action::NextScreen {
                    (i + 1) % n
                } else {
                    (i + n - 1) % n
                };
                self.screen = Screen::ALL[j];
                Vec::new()
            }
            Action::ScreenSurvey => self.go(Screen::Survey),
            Action::ScreenCamera => self.go(Screen::Camera),
            Action::ScreenDefects => self.go(Screen::Defects),
            Action::ScreenDrives => self.go(Screen::Drives),
            Action::ScreenEvents => self.go(Screen::Events),
            Action::ReplayPause => vec![Effect::Replay(ReplayControl::TogglePause)],
            Action::ReplayStep => vec![Effect::Replay(ReplayControl::Step)],
            Action::ReplayFaster => vec![Effect::Replay(ReplayControl::Speed(2.0))],
            Action::ReplaySlower => vec![Effect::Replay(ReplayControl::Speed(0.5))],
            Action::ReplaySeekBack => vec![Effect::Replay(ReplayControl::SeekBy(-10.0))],
            Action::ReplaySeekForward => vec![Effect::Replay(ReplayControl::SeekBy(10.0))],
            Action::DefectPrev | Action::DefectNext => {
                if !self.defects.is_empty() {
                    let n = self.defects.len();
                    let i = self.selected_defect.unwrap_or(0);
                    self.selected_defect = Some(if action == Action::DefectNext {
                        (i + 1).min(n - 1)
                    } else {
                        i.saturating_sub(1)
                    });
                }
                Vec::new()
            }
            _ if self.estop => {
                // Motion keys do nothing while the e-stop is latched; say so once per press.
                self.push_event(
                    self.t_s,
                    EventKind::Refused,
                    "e-stop is engaged: release it (R) before moving".into(),
                );
                Vec::new()
            }
            _ => self.motion_action(action),
        }
    }

    /// An action that moves something or works the cleaning; `act` has refused these
    /// while the e-stop is latched.
    fn motion_action(&mut self, action: Action) -> Vec<Effect> {
        match action {
            Action::Faster | Action::Slower => {
                let d = if action == Action::Faster {
                    SPEED_STEP_M_S
                } else {
                    -SPEED_STEP_M_S
                };
                let s = ((self.speed_setpoint_m_s + d) * 100.0).round() / 100.0;
                self.speed_setpoint_m_s = s.clamp(-SPEED_MAX_M_S, SPEED_MAX_M_S);
                self.operator(OperatorIntent::Drive {
                    speed_m_s: self.speed_setpoint_m_s,
                })
            }
            Action::Stop => {
                self.speed_setpoint_m_s = 0.0;
                self.operator(OperatorIntent::StopMotion)
            }
            Action::PressExtend => self.operator(OperatorIntent::Press { delta_mm: 5.0 }),
            Action::PressRetract => self.operator(OperatorIntent::Press { delta_mm: -5.0 }),
            Action::ArmJointNext => {
                self.arm_joint = (self.arm_joint + 1) % JogAxis::ALL.len();
                Vec::new()
            }
            Action::ArmJogPlus => self.jog(1.0),
            Action::ArmJogMinus => self.jog(-1.0),
            Action::GimbalUp => self.operator(OperatorIntent::GimbalTilt { delta_deg: 5.0 }),
            Action::GimbalDown => self.operator(OperatorIntent::GimbalTilt { delta_deg: -5.0 }),
            Action::ToolNext => self.next_tool(),
            Action::ArmCutter => {
                self.confirm = Some(Confirm::ArmCutter);
                Vec::new()
            }
            Action::DisarmCutter => self.operator(OperatorIntent::DisarmCutter),
            Action::Observe => {
                self.entry = Some(ObservationEntry::default());
                Vec::new()
            }
            Action::TargetDefect => self.target_defect(),
            Action::StepNext => {
                let Some(c) = &self.cleaning else {
                    return self.refuse_cleaning("no defect targeted: select one and press enter");
                };
                match c.work.next_step() {
                    Some(CleaningStep::ToTarget) => {
                        self.confirm = Some(Confirm::ToTarget);
                        Vec::new()
                    }
                    Some(step) => self.cleaning_step(step),
                    None => {
                        let why = format!("waiting for the devices ({})", stage_word(c.work.stage));
                        self.refuse_cleaning(&why)
                    }
                }
            }
            Action::StepBack => {
                if self.cleaning.is_none() {
                    return self.refuse_cleaning("no defect targeted");
                }
                self.cleaning_step(CleaningStep::Finish(Outcome::Abandoned))
            }
            // Screen, replay and selection actions are `act`'s and never reach here.
            _ => Vec::new(),
        }
    }

    fn go(&mut self, s: Screen) -> Vec<Effect> {
        self.screen = s;
        Vec::new()
    }
}

/// What the event list says of a record that changes nothing else on screen (None: it
/// says nothing). `now_t_s` stamps records that carry no time of their own.
fn event_line(r: Record, now_t_s: f64) -> Option<(f64, EventKind, String)> {
    match r {
        Record::Header { profile, .. } => {
            Some((0.0, EventKind::Info, format!("survey of {profile} started")))
        }
        Record::Origin {
            t_s,
            chainage_m,
            manhole,
            ..
        } => {
            let at = manhole.map(|m| format!("{m}, ")).unwrap_or_default();
            Some((
                t_s,
                EventKind::Info,
                format!("survey starts at {at}{chainage_m:.2} m"),
            ))
        }
        Record::JointRejected { t_s, reason, .. } => {
            Some((t_s, EventKind::Info, format!("joint not counted: {reason}")))
        }
        Record::Relocated {
            t_s,
            manhole,
            correction_m,
            ..
        } => Some((
            t_s,
            EventKind::Info,
            format!("estimate re-placed at {manhole}'s mouth ({correction_m:+.2} m)"),
        )),
        Record::JointSpacing {
            joint_spacing_m, ..
        } => Some((
            now_t_s,
            EventKind::Info,
            format!("joint spacing learned: {joint_spacing_m:.2} m"),
        )),
        Record::FrameSkipped { frame, reason } => Some((
            now_t_s,
            EventKind::Info,
            format!("frame {frame} skipped: {reason}"),
        )),
        Record::Command { .. }
        | Record::Actuators { .. }
        | Record::Smoothed { .. }
        | Record::Other
        | Record::Pose { .. }
        | Record::Joint { .. }
        | Record::Manhole { .. }
        | Record::Defect { .. } => None,
        Record::Refused {
            t_s,
            device,
            command,
            reason,
        } => Some((
            t_s,
            EventKind::Refused,
            format!("refused {command} on {device}: {reason}"),
        )),
        Record::Fault { t_s, device, fault } => {
            Some((t_s, EventKind::Fault, format!("FAULT {device}: {fault}")))
        }
        Record::Operator { t_s, action } => Some((t_s, EventKind::Operator, action)),
        Record::Cleaning {
            t_s,
            class,
            chainage_m,
            outcome,
            tool,
            duration_s,
            ..
        } => Some((
            t_s,
            EventKind::Operator,
            format!("{class} at {chainage_m:.2} m {outcome} ({tool}, {duration_s:.0} s)"),
        )),
        Record::Summary {
            joints,
            defects,
            final_chainage_m,
            ..
        } => Some((
            now_t_s,
            EventKind::Info,
            format!("survey done: {final_chainage_m:.2} m, {joints} joints, {defects} defects"),
        )),
    }
}
